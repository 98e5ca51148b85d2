"""``scara record``: a measurement set from simulated moves, with effects switched on by option."""

from __future__ import annotations

import json

from controller.config import PRESETS
from sim_backend.physics.robots import PAPER_TOOTH_SPAN_COUNTS, ROBOTS
from tools.errors import UserError
from tools.files import check_output_file, check_output_folder, save_atomic
from tools.progress import Progress
from tools.studies.record import (
    DEFAULT_POSITIONS,
    DEFAULT_RECORD_S,
    DEFAULT_STEP_COUNTS,
    RecordOptions,
    record_set,
    record_truth,
)


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record a measurement set from the simulator (a sweep of stop positions)",
        description="The standard move to a sweep of stop positions; writes meta.json, runs.csv and "
        "samples.csv (docs/measurement-format.md) into a temporary folder renamed whole to "
        "OUTDIR, and, with --truth, what was hidden into a file outside the set. Effects are "
        "off unless switched on here.",
    )
    p.add_argument("outdir", metavar="OUTDIR")
    p.add_argument(
        "--truth", metavar="FILE", help="write what was hidden (belts, effects, payload runs) here, as JSON"
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing OUTDIR (kept as OUTDIR.bak) and --truth"
    )
    p.add_argument("--quiet", action="store_true", help="no progress on standard error")
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--preset", default="original", choices=PRESETS)
    p.add_argument(
        "--positions",
        type=int,
        default=DEFAULT_POSITIONS,
        help=f"stop positions (default {DEFAULT_POSITIONS})",
    )
    p.add_argument(
        "--step-counts",
        type=int,
        default=DEFAULT_STEP_COUNTS,
        help=f"R counts between positions (default {DEFAULT_STEP_COUNTS} = 0.015 in)",
    )
    p.add_argument(
        "--record-s",
        type=float,
        default=DEFAULT_RECORD_S,
        help=f"seconds recorded after motion completion (default {DEFAULT_RECORD_S})",
    )
    p.add_argument(
        "--tooth-strength",
        type=float,
        default=0.0,
        metavar="NM",
        help="R-motor tooth-engagement torque ripple amplitude, N m (default off)",
    )
    p.add_argument(
        "--tooth-period",
        type=float,
        default=PAPER_TOOTH_SPAN_COUNTS,
        metavar="COUNTS",
        help=f"ripple period in R counts (default {PAPER_TOOTH_SPAN_COUNTS:g})",
    )
    p.add_argument("--tooth-phase", type=float, default=0.0, metavar="RAD")
    p.add_argument(
        "--coulomb",
        default="0,0",
        metavar="J1,J2",
        help="dry friction torque on theta2 and thetat, N m (default 0,0)",
    )
    p.add_argument(
        "--cubic",
        type=float,
        default=0.0,
        metavar="KAPPA",
        help="cubic belt stiffness: torque k q (1 + KAPPA q^2), rad^-2",
    )
    p.add_argument(
        "--extra-mode",
        default="",
        metavar="HZ[,ZETA,GAIN]",
        help="an extra resonance driven by the T-joint acceleration "
        "(default zeta 0.02, gain 2e-6 rad per rad/s^2)",
    )
    p.add_argument(
        "--payload",
        type=float,
        default=0.0,
        metavar="KG",
        help="wafer mass on a random subset of runs (point mass at lt)",
    )
    p.add_argument("--payload-fraction", type=float, default=0.5, metavar="F")
    p.add_argument("--noise-mm", type=float, default=0.0, help="laser noise standard deviation, mm")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--workers", type=int, default=None, help="processes (default: the cores no other task is running on)"
    )
    p.set_defaults(func=run)


def _floats(text: str, name: str, n_min: int, n_max: int) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")] if text.strip() else []
    except ValueError:
        raise UserError(f"{name} {text!r}: expected comma-separated numbers") from None
    if not n_min <= len(values) <= n_max:
        raise UserError(f"{name} {text!r}: expected {n_min} to {n_max} numbers")
    return values


def options(args) -> RecordOptions:
    """Check the arguments (ranges named in the message) and build the options."""

    def check(name, value, lo, hi):
        if not lo <= value <= hi:
            raise UserError(f"{name} must be between {lo:g} and {hi:g}, got {value:g}")

    check("--positions", args.positions, 2, 1000)
    check("--step-counts", args.step_counts, 1, 5000)
    check("--record-s", args.record_s, 0.1, 10.0)
    check("--tooth-strength", args.tooth_strength, 0.0, 1.0)
    check("--tooth-period", args.tooth_period, 10.0, 1e5)
    coulomb = _floats(args.coulomb, "--coulomb", 2, 2)
    for c in coulomb:
        check("--coulomb", c, 0.0, 1.0)
    check("--cubic", args.cubic, -1e6, 1e7)
    extra = _floats(args.extra_mode, "--extra-mode", 0, 3)
    hz, zeta, gain = (extra + [0.0, 0.02, 2e-6][len(extra) :]) if extra else (0.0, 0.02, 0.0)
    if extra:
        check("--extra-mode frequency", hz, 0.5, 400.0)
        check("--extra-mode damping", zeta, 1e-4, 0.9)
    check("--payload", args.payload, 0.0, 5.0)
    check("--payload-fraction", args.payload_fraction, 0.0, 1.0)
    check("--noise-mm", args.noise_mm, 0.0, 100.0)
    if args.workers is not None:
        check("--workers", args.workers, 1, 64)
    return RecordOptions(
        robot=args.robot,
        preset=args.preset,
        positions=args.positions,
        step_counts=args.step_counts,
        record_s=args.record_s,
        tooth_strength_nm=args.tooth_strength,
        tooth_period_counts=args.tooth_period,
        tooth_phase_rad=args.tooth_phase,
        coulomb_nm=(coulomb[0], coulomb[1]),
        cubic_stiffness=args.cubic,
        extra_mode_hz=hz,
        extra_mode_damping=zeta,
        extra_mode_gain=gain,
        payload_kg=args.payload,
        payload_fraction=args.payload_fraction,
        noise_mm=args.noise_mm,
        seed=args.seed,
        workers=args.workers,
    )


def run(args) -> int:
    opts = options(args)
    out = check_output_folder(args.outdir, "set", force=args.force)
    truth_path = None
    if args.truth:
        truth_path = check_output_file(args.truth, "--truth", force=args.force)
        if out.resolve() in truth_path.resolve().parents:
            raise UserError(f"--truth {truth_path} is inside the set {out}; the truth goes outside it")
    mset = record_set(opts, out, progress=Progress("scara record", quiet=args.quiet), force=args.force)
    n = sum(r.t_s.size for r in mset.runs)
    note = ""
    if truth_path is not None:
        save_atomic(truth_path, json.dumps(record_truth(opts), indent=2) + "\n")
        note = f"; truth in {truth_path}"
    print(f"wrote {len(mset.runs)} runs ({n} samples) to {out}{note}")
    return 0
