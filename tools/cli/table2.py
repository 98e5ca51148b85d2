"""``scara table2``: the paper's Table 2 protocol on the simulated robots."""

from __future__ import annotations

from controller.config import SMOOTHER_FORMS
from tools import jsonout
from tools.errors import UserError
from tools.progress import Progress
from tools.studies.table2 import format_table, run_table2


def register(sub) -> None:
    p = sub.add_parser(
        "table2",
        help="run the paper's Table 2 test protocol on the simulator",
        description="Two simulated robots, the standard wafer move to 16 arm "
        "positions 0.015 in apart, four controller configurations.",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--positions", type=int, default=16, help="arm positions (default 16)")
    p.add_argument(
        "--workers", type=int, default=None, help="processes (default: the cores no other task is running on)"
    )
    p.add_argument(
        "--smoother",
        choices=SMOOTHER_FORMS,
        default="truncated",
        help="the smoother's form: iir (the paper's filter, landing rule) or truncated "
        "(the truncated-exponential FIR of landing_s; default)",
    )
    p.add_argument(
        "--ki",
        type=float,
        default=None,
        help="the servo card's integral gain on both axes, PID units per count-sample (default: "
        "the standard 1; the paper does not give it): to see what the integrator does to PID tuning",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on standard error")
    p.set_defaults(func=run)


def run(args) -> int:
    if not 1 <= args.positions <= 1000:
        raise UserError(f"--positions must be between 1 and 1000, got {args.positions}")
    if args.workers is not None and not 1 <= args.workers <= 64:
        raise UserError(f"--workers must be between 1 and 64, got {args.workers}")

    if args.ki is not None and not 0.0 <= args.ki <= 100.0:
        raise UserError(f"--ki must be between 0 and 100, got {args.ki:g}")
    progress = Progress("scara table2", quiet=args.quiet)

    doc = run_table2(
        positions=args.positions, workers=args.workers, progress=progress, form=args.smoother, ki=args.ki
    )
    if args.json:
        print(jsonout.dumps(doc, indent=2))
    else:
        print(format_table(doc))
    return 0
