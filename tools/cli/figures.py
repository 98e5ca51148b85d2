"""``scara figures``: the paper's Figs. 6, 7, 8, 10 and 11 redrawn from the simulator, as PNGs."""

from __future__ import annotations

import time
from pathlib import Path

from sim_backend.physics.robots import (
    PAPER_DOMINANT_PERIOD_COUNTS,
    PAPER_TOOTH_SPAN_COUNTS,
    ROBOTS,
    get_robot,
)
from tools.errors import UserError
from tools.studies.figures import (
    DEFAULT_POSITIONS,
    DEFAULT_STEP_COUNTS,
    hidden_period,
    write_figures,
)

MIN_POSITIONS = 8
MAX_POSITIONS = 4096


def register(sub) -> None:
    p = sub.add_parser(
        "figures",
        help="draw the paper's Figs. 6, 7, 8, 10, 11 from the simulator (PNG)",
        description="Command profiles with/without the smoother (Fig. 10), residual vibration "
        "(Fig. 11), the pole-zero map of Eq. (5) (Fig. 6), the amplitude over a "
        f"fine sweep of R stop positions {DEFAULT_STEP_COUNTS} counts apart "
        "(Fig. 7) and its spectrum over position (Fig. 8).",
    )
    p.add_argument("outdir", metavar="OUTDIR", type=Path, help="directory for the PNGs (created if missing)")
    p.add_argument(
        "--robot", choices=sorted(ROBOTS), default="robot1", help="simulated robot (default robot1)"
    )
    p.add_argument(
        "--positions",
        type=int,
        default=DEFAULT_POSITIONS,
        metavar="N",
        help=f"stop positions in the fine sweep (default {DEFAULT_POSITIONS})",
    )
    p.add_argument(
        "--period",
        choices=("paper", "unknown"),
        default="paper",
        help="the simulated tooth period: the paper's 571 counts (an input, so finding it is an "
        "echo), or unknown: drawn by --seed from 400-800 counts, found by the analysis and "
        "revealed only after it",
    )
    p.add_argument("--seed", type=int, default=1, help="seed of the unknown period (default 1)")
    p.set_defaults(func=run)


def _prepare(outdir: Path) -> Path:
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"OUTDIR {outdir} exists and is not a directory")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create OUTDIR {outdir}: {exc.strerror or exc}") from None
    return outdir


def run(args) -> int:
    if not MIN_POSITIONS <= args.positions <= MAX_POSITIONS:
        raise UserError(
            f"--positions must be between {MIN_POSITIONS} and {MAX_POSITIONS}, got {args.positions}"
        )
    outdir = _prepare(args.outdir)
    t0 = time.monotonic()
    robot = get_robot(args.robot)
    known = args.period == "paper"
    if not known:
        robot = robot.with_effects(tooth_period_counts=hidden_period(args.seed))
    try:
        result = write_figures(
            outdir,
            robot,
            positions=args.positions,
            on_written=lambda p: print(f"wrote {p}", flush=True),
            period_known=known,
        )
    except OSError as exc:
        raise UserError(f"cannot write into {outdir}: {exc.strerror or exc}") from None
    period = result.dominant_period_counts
    truth = result.tooth_period_counts
    off = 100.0 * (period / truth - 1.0)
    if known:
        print(
            f"dominant period of the amplitude over R stop position: {period:.1f} counts "
            f"(FFT peak {result.fft_peak_counts:.1f}; the simulated tooth span is an input, "
            f"{PAPER_TOOTH_SPAN_COUNTS:.0f} (set, the paper's), {off:+.1f} %; the paper measured "
            f"{PAPER_DOMINANT_PERIOD_COUNTS:.0f})"
        )
    else:
        print(
            f"dominant period found without the tooth period: {period:.1f} counts "
            f"(FFT peak {result.fft_peak_counts:.1f}); revealed after the analysis: the hidden "
            f"period was {truth:.1f} counts (seed {args.seed}), {off:+.1f} %"
        )
    if result.sweep_span_counts < 1.5 * period:
        print(
            f"note: the sweep spans {result.sweep_span_counts:.0f} counts, under 1.5 periods; "
            f"use more --positions for a trustworthy period"
        )
    print(f"done in {time.monotonic() - t0:.1f} s")
    return 0
