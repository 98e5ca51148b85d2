"""``scara paperfit``: the paper's numbers as measured data; gaps, causes, re-identified model."""

from __future__ import annotations

import json

from tools.errors import UserError
from tools.studies.paperfit import BANDS_MM, format_paperfit, run_paperfit


def register(sub) -> None:
    p = sub.add_parser(
        "paperfit",
        help="fit the model's free parameters to the paper's Table 2; held-out gain",
        description="Table 2's 16 cells as data: the baseline model's gap per cell and its cause, "
        "the free parameters re-identified on the original and smoother rows, and the distance "
        "on the held-out PID rows. Progress on stderr.",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--fit-positions", type=int, default=2, help="arm positions per cell in the fit (2)")
    p.add_argument("--positions", type=int, default=4, help="arm positions per cell in the report (4)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument(
        "--band",
        choices=sorted(BANDS_MM),
        default="half-width",
        help="read Sec. 6.1's 0.12 mm settling threshold as the band's half-width (+-0.12 mm, "
        "scara table2's reading; default) or as its peak-to-peak width (+-0.06 mm)",
    )
    p.add_argument(
        "--extra-mode",
        action="store_true",
        help="also fit an unmodelled mode per robot (frequency and gain; the column / inner-arm "
        "belts the paper names, Sec. 3.2); off in the baseline",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    for name in ("fit_positions", "positions"):
        if not 1 <= getattr(args, name) <= 16:
            raise UserError(f"--{name.replace('_', '-')} must be between 1 and 16")
    doc = run_paperfit(
        args.fit_positions, args.positions, args.workers, band=args.band, extra=args.extra_mode
    )
    print(json.dumps(doc, indent=2) if args.json else format_paperfit(doc))
    return 0
