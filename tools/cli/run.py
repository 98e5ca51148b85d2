"""``scara run``: the standard wafer move through one backend, with its figures and link statistics."""

from __future__ import annotations

from controller.config import PRESETS
from sim_backend.physics.robots import ROBOTS
from tools import jsonout
from tools.backends.registry import add_can_arguments, describe, with_can_flags
from tools.errors import UserError
from tools.runners.backend_move import run_backend
from tools.runners.stops import STOP_KINDS


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run the standard wafer move through a backend", description=f"Backends: {describe()}."
    )
    p.add_argument("--backend", default="sim")
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--preset", default="original", choices=PRESETS)
    p.add_argument("--position", type=int, default=0, help="index of the stop position (0-15)")
    p.add_argument(
        "--config",
        metavar="TOML",
        help="controller configuration file (instead of --preset), e.g. the one `scara calibrate` writes",
    )
    p.add_argument(
        "--can-log",
        metavar="PATH",
        help="record the CAN bus (.asc or .blf); `scara replay PATH` reads it back",
    )
    p.add_argument(
        "--stop-at",
        type=float,
        metavar="S",
        help="request a stop S seconds after the move starts (sim and can-emu backends)",
    )
    p.add_argument(
        "--stop-kind",
        default="quick",
        choices=sorted(STOP_KINDS),
        help="quick: controlled stop along the path, then hold; category1: then torque off; "
        "estop: torque off at once",
    )
    p.add_argument("--json", action="store_true")
    add_can_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    if args.stop_at is not None and not args.stop_at > 0:
        raise UserError(f"--stop-at must be a positive number of seconds, got {args.stop_at}")
    doc = run_backend(
        with_can_flags(args.backend, args),
        args.robot,
        args.preset,
        args.position,
        args.config,
        args.can_log,
        stop_at_s=args.stop_at,
        stop_kind=args.stop_kind,
    )
    if args.json:
        print(jsonout.dumps(doc, indent=2))
    else:
        amp = (
            "n/a (no end-effector sensor)"
            if doc["amplitude_mm"] is None
            else f"{doc['amplitude_mm']:.3f} mm p-p, settling {doc['settling_ms']:.0f} ms"
        )
        print(
            f"{doc['backend']}: {doc['robot']} {doc['preset']} -> stop {doc['stop_counts']}: "
            f"{amp}; completion {doc['completion_s']:.3f} s; cycle {doc['period_s'] * 1e3:g} ms"
        )
        print("link: " + ", ".join(f"{k} {v}" for k, v in doc["link"].items()))
        if "stop" in doc:
            print("stop: " + ", ".join(f"{k} {v}" for k, v in doc["stop"].items()))
        if doc["faults"]:
            print(f"FAULT: {doc['faults']}")
    return 1 if doc["faults"] else 0
