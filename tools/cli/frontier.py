"""``scara frontier``: the smoother's amplitude reduction against its completion cost."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tools.errors import UserError
from tools.extras import require
from tools.studies.frontier import format_frontier, plot_frontier, run_frontier


def register(sub) -> None:
    p = sub.add_parser(
        "frontier",
        help="the smoother's frontier: amplitude reduction against completion cost",
        description="The IIR over landing tolerances and the truncated FIR over kernel lengths, "
        "with the paper's point (-45 %% at +3.45 %%).",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG", help="write the plot")
    p.add_argument("--positions", type=int, default=4, help="arm positions per point (default 4)")
    p.add_argument(
        "--workers", type=int, default=None, help="processes (default: the cores no other task is running on)"
    )
    p.set_defaults(func=run)


def run(args) -> int:
    if not 1 <= args.positions <= 64:
        raise UserError(f"--positions must be between 1 and 64, got {args.positions}")
    if args.plot is not None:
        require("plots", "--plot")

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\r  {done}/{total} runs", end="", file=sys.stderr, flush=True)

    doc = run_frontier(positions=args.positions, workers=args.workers, progress=progress)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    if args.plot is not None:
        plot_frontier(doc, str(args.plot))
    print(json.dumps(doc, indent=2) if args.json else format_frontier(doc))
    return 0
