"""``scara console``: the Textual tuning console on one backend (tools/console/, docs/console.md)."""

from __future__ import annotations

import sys

from controller.config import PRESETS
from sim_backend.physics.robots import ROBOTS
from tools.backends.registry import add_can_arguments, describe, with_can_flags
from tools.console.engine import DEFAULT_CONFIG, build_engine, set_switch_interval
from tools.extras import require


def register(sub) -> None:
    p = sub.add_parser(
        "console",
        help="terminal console to tune, test and record the robot",
        description=f"Backends: {describe()}. Keys and panels: docs/console.md.",
    )
    p.add_argument("--backend", default="sim")
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--preset", default="original", choices=PRESETS)
    p.add_argument(
        "--config",
        default=None,
        metavar="PATH",
        help="controller configuration (TOML): loaded if it exists (instead of the "
        f"preset), saved there with ctrl+s (default {DEFAULT_CONFIG})",
    )
    p.add_argument(
        "--captures", default="captures", metavar="DIR", help="folder for the measurement sets written by F9"
    )
    p.add_argument(
        "--lateness-ms",
        type=float,
        default=None,
        help="loop lateness bound before a TIMING fault (default: 1000 on emulated "
        "backends, the runner's 0.5 on real drives)",
    )
    p.add_argument(
        "--fifo", type=int, default=None, metavar="PRIO", help="ask for SCHED_FIFO for the loop thread"
    )
    add_can_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    require("console")  # before the backend opens
    from tools.console.app import ConsoleApp

    engine = build_engine(
        with_can_flags(args.backend, args),
        args.robot,
        args.preset,
        args.config,
        args.captures,
        args.lateness_ms,
        args.fifo,
    )
    old = set_switch_interval()
    try:
        ConsoleApp(engine).run()
    finally:
        engine.close()
        sys.setswitchinterval(old)
    if engine.loop_error:
        print(f"scara console: {engine.loop_error}", file=sys.stderr)
        return 1
    return 0
