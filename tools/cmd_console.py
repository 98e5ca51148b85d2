"""``scara console``: the Textual tuning console on one backend (tools/console.py, docs/console.md)."""

from __future__ import annotations

import os
import sys

from controller import config as ccfg
from controller.config import PRESETS, ConfigError
from sim_backend.robots import ROBOTS, get_robot
from tools.backends import describe, open_backend
from tools.console import ConsoleApp, ConsoleEngine, ConsoleError, default_options, set_switch_interval
from tools.errors import UserError
from tools.simrun import controller_config, standard_targets, stop_positions_counts

DEFAULT_CONFIG = "scara-console.toml"


def register(sub) -> None:
    p = sub.add_parser("console", help="terminal console to tune, test and record the robot",
                       description=f"Backends: {describe()}. Keys and panels: docs/console.md.")
    p.add_argument("--backend", default="sim")
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--preset", default="original", choices=PRESETS)
    p.add_argument("--config", default=None, metavar="PATH",
                   help="controller configuration (TOML): loaded if it exists (instead of the "
                        f"preset), saved there with ctrl+s (default {DEFAULT_CONFIG})")
    p.add_argument("--captures", default="captures", metavar="DIR",
                   help="folder for the measurement sets written by F9")
    p.add_argument("--lateness-ms", type=float, default=None,
                   help="loop lateness bound before a TIMING fault (default: 1000 on emulated "
                        "backends, the runner's 0.5 on real drives)")
    p.add_argument("--fifo", type=int, default=None, metavar="PRIO",
                   help="ask for SCHED_FIFO for the loop thread")
    p.set_defaults(func=run)


def build_engine(backend: str, robot_name: str, preset: str, config_path: str | None,
                 captures: str = "captures", lateness_ms: float | None = None,
                 fifo: int | None = None) -> ConsoleEngine:
    """Open the backend and start the loop; every bad input is a UserError, before the screen."""
    robot = get_robot(robot_name)
    path = config_path or DEFAULT_CONFIG
    try:
        cfg = ccfg.load(path) if config_path and os.path.exists(path) else \
            controller_config(robot, preset)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    if lateness_ms is not None and not 0.01 <= lateness_ms <= 10000:
        raise UserError(f"--lateness-ms must be between 0.01 and 10000, got {lateness_ms}")
    start, _ = standard_targets(robot, stop_positions_counts(robot)[0])
    try:
        session = open_backend(backend, robot, cfg, start)
    except UserError:
        raise
    except Exception as exc:  # a bus that does not answer, a port that does not open
        raise UserError(f"cannot open backend {backend!r}: {type(exc).__name__}: {exc}") from None
    try:
        engine = ConsoleEngine(session, robot, default_options(backend, lateness_ms, fifo),
                               config_path=path, captures_dir=captures,
                               preset="" if config_path and os.path.exists(path) else preset)
    except (ConfigError, ConsoleError) as exc:
        session.close()
        raise UserError(str(exc)) from None
    engine.start()
    return engine


def run(args) -> int:
    engine = build_engine(args.backend, args.robot, args.preset, args.config, args.captures,
                          args.lateness_ms, args.fifo)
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
