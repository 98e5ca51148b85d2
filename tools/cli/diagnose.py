"""``scara diagnose``: what Eq. (5) gets wrong in a measurement set, the cause, the extended model, the gain.

The analysis is ``sim_backend.analysis.diagnosis``; this module reads the set, prints the spec's JSON (or a
summary) and writes the ``--report`` folder: report.md with one figure per finding.
"""

from __future__ import annotations

import json

from tools import jsonout
from tools.errors import UserError
from tools.extras import require
from tools.files import check_output_folder, save_folder_atomic

# The analysis (NumPy, SciPy's optimize, signal and stats, Numba: about 1 s of CPU) is imported
# by run(), not here: ``scara diagnose --help`` and a refused ``--report`` answer at once.


def register(sub) -> None:
    p = sub.add_parser(
        "diagnose",
        help="find what the identified Eq. (5) model misses in a measurement set",
        description="Identify Eq. (5), test its residuals across runs for tooth engagement, dry "
        "friction, cubic belt stiffness, an extra mode and a payload change, extend "
        "the model with what is found and measure the gain on held-out runs.",
    )
    p.add_argument("set", metavar="SET", help="measurement set folder")
    p.add_argument("--json", action="store_true", help="print the spec's JSON object")
    p.add_argument("--report", metavar="DIR", help="write report.md and its figures here")
    p.add_argument(
        "--force", action="store_true", help="replace an existing --report folder (kept as DIR.bak)"
    )
    p.add_argument(
        "--train-fraction",
        type=float,
        default=None,
        metavar="F",
        help="share of the runs the models are fitted on (default: the identification's)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the permutation tests")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.report:  # before the fit: a report that cannot be written is refused at once
        check_output_folder(args.report, "--report", force=args.force)
        require("plots", "--report")
    import numpy as np

    from sim_backend.analysis.diagnosis import diagnose
    from sim_backend.analysis.identify import TRAIN_FRACTION
    from tools.reports.diagnose import write_report
    from tools.reports.identify import check_inputs, load

    if args.train_fraction is None:
        args.train_fraction = TRAIN_FRACTION
    mset = load(args.set)
    check_inputs(mset, args.set)
    if not 0.3 <= args.train_fraction < 1.0:
        raise UserError(
            f"--train-fraction must be in [0.3, 1) (held-out runs are needed for the "
            f"gain), got {args.train_fraction:g}"
        )
    if len(mset.runs) < 8:
        raise UserError(f"{args.set}: {len(mset.runs)} runs; a diagnosis needs at least 8")
    try:
        diag = diagnose(mset, args.train_fraction, args.seed)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise UserError(f"{args.set}: cannot diagnose: {exc}") from None
    doc = diag.as_json()
    if args.report:
        save_folder_atomic(
            args.report, lambda tmp: write_report(diag, tmp, args.set), force=args.force, what="--report"
        )
    if args.json:
        print(jsonout.dumps(doc, indent=2))
        return 0
    b = doc["baseline"]
    print(
        f"{args.set}: baseline Eq. (5) c1={b['params']['c1']:.4g} c2={b['params']['c2']:.4g} "
        f"k1={b['params']['k1']:.5g} k2={b['params']['k2']:.5g}, held-out fit {b['fit_percent']:.2f} %"
    )
    if not doc["findings"]:
        print("  no finding: no extension lowers the held-out error significantly; the baseline stands")
    for f in doc["findings"]:
        print(f"  {f['effect']} (confidence {f['confidence']:.4f}): {json.dumps(f['params'])}")
        print(f"    {f['evidence']}")
    e, g = doc["extended"], doc["gain"]
    if e["effects"]:
        print(
            f"  extended model ({', '.join(e['effects'])}): held-out fit {e['fit_percent']:.2f} %; "
            f"error {g['baseline']:.3g} -> {g['extended']:.3g} rad "
            f"({100 * g['relative_improvement']:.1f} % better)"
        )
    return 0


# ---------------------------------------------------------------------------------------------
# the report
