"""``scara calibrate SET``: identify the model, pick the shaper, write it into the configuration."""

from __future__ import annotations

import numpy as np

from sim_backend.physics.robots import ROBOTS, get_robot
from tools import jsonout
from tools.errors import UserError
from tools.extras import require
from tools.files import check_output_file, check_output_folder, save_atomic, save_folder_atomic
from tools.progress import Progress
from tools.reports.identify import check_inputs, load
from tools.studies.calibrate import CANDIDATES, calibrate, config_text


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="identify a measurement set and choose the command shaper")
    p.add_argument("set", metavar="SET")
    p.add_argument(
        "--robot",
        default="robot1",
        choices=sorted(ROBOTS),
        help="motors, encoders and move of this robot (the belts come from SET)",
    )
    p.add_argument("--config", default="scara.toml", help="configuration to write (default scara.toml)")
    p.add_argument(
        "--report",
        metavar="DIR",
        help="write report.png (modes over the extension, each candidate's residual against the "
        "frequency error, the worst time-to-settled, the chosen one marked) and report.csv",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --config (kept as CONFIG.bak) or --report (kept as DIR.bak)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on standard error")
    p.add_argument("--positions", type=int, default=4, help="positions per prediction (default 4)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    if not 1 <= args.positions <= 64:
        raise UserError(f"--positions must be between 1 and 64, got {args.positions}")
    check_output_file(args.config, "--config", force=args.force)
    if args.report:  # before the simulations: a report that cannot be written is refused at once
        check_output_folder(args.report, "--report", force=args.force)
        require("plots", "--report")
    mset = load(args.set)
    check_inputs(mset, args.set)
    try:
        result = calibrate(
            mset,
            get_robot(args.robot),
            positions=args.positions,
            progress=Progress("scara calibrate", "simulations", quiet=args.quiet),
        )
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise UserError(f"{args.set}: cannot identify: {exc}") from None
    check_output_file(args.config, "--config", force=args.force)  # again: it may have appeared
    save_atomic(args.config, config_text(result))
    doc = {k: v for k, v in result.items() if k != "config"}
    doc["config_path"] = args.config
    if args.report:
        from tools.reports.calibrate import write_report

        save_folder_atomic(
            args.report, lambda tmp: write_report(result, tmp, args.set), force=args.force, what="--report"
        )
        doc["report"] = args.report
    if args.json:
        print(jsonout.dumps(doc, indent=2))
        return 0
    ident = doc["identified"]
    print(
        f"identified: c1={ident['c1']:.4g} c2={ident['c2']:.4g} k1={ident['k1']:.4g} "
        f"k2={ident['k2']:.4g} (cross validation {ident['cross_validation_fit_percent']} %)"
    )
    print(f"{'method':14s} {'worst time-to-settled (s)':>26s}   nominal / -20 % / +20 % amplitude (mm)")
    for m in CANDIDATES:
        p = doc["predicted"][m]
        print(
            f"{m:14s} {doc['worst_time_to_settled_s'][m]:26.3f}   "
            f"{p['nominal']['amplitude_mm']:.3f} / {p['minus20']['amplitude_mm']:.3f} / "
            f"{p['plus20']['amplitude_mm']:.3f}"
        )
    print(f"chosen: {doc['chosen']}; wrote {args.config}" + (f" and {args.report}/" if args.report else ""))
    return 0
