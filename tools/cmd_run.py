"""``scara run``: the standard wafer move through one backend, with its figures and link statistics."""

from __future__ import annotations

import json

from controller import config as ccfg
from controller.config import PRESETS
from sim_backend.robots import ROBOTS, get_robot
from tools.backends import describe, open_backend
from tools.errors import UserError
from tools.simrun import controller_config, run_move_on_link, standard_targets, stop_positions_counts


def register(sub) -> None:
    p = sub.add_parser("run", help="run the standard wafer move through a backend",
                       description=f"Backends: {describe()}.")
    p.add_argument("--backend", default="sim")
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--preset", default="original", choices=PRESETS)
    p.add_argument("--position", type=int, default=0, help="index of the stop position (0-15)")
    p.add_argument("--config", metavar="TOML", help="controller configuration file (instead of "
                   "--preset), e.g. the one `scara calibrate` writes")
    p.add_argument("--can-log", metavar="PATH", help="record the CAN bus (.asc or .blf); "
                   "`scara replay PATH` reads it back")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run_backend(spec: str, robot_name: str, preset: str, position: int,
                config_path: str | None = None, can_log: str | None = None) -> dict:
    robot = get_robot(robot_name)
    stops = stop_positions_counts(robot)
    if not 0 <= position < len(stops):
        raise UserError(f"--position must be between 0 and {len(stops) - 1}, got {position}")
    if config_path:
        try:
            cfg = ccfg.load(config_path)
        except ccfg.ConfigError as exc:
            raise UserError(str(exc)) from None
        preset = config_path
    else:
        cfg = controller_config(robot, preset)
    start, target = standard_targets(robot, stops[position])
    if spec in ("modbus-tcp-emu", "modbus-rtu-emu"):
        if config_path:
            raise UserError("--config is not supported with the Modbus emulators yet "
                            "(their drive runs the preset's PID)")
        # The laser samples the arm every 1 ms servo period, not at the link's cycle.
        from tools.backend_modbus import simulate_move_modbus

        rec = simulate_move_modbus(spec.split("-")[1], robot, preset, stops[position])
        has_probe, period = True, rec.stats.get("cycle_ms", 0.0) / 1e3
    else:
        session = open_backend(spec, robot, cfg, start, can_log=can_log)
        try:
            rec = run_move_on_link(session.link, session.cfg, target, 1.5, probe=session.probe)
        finally:
            session.close()
        has_probe, period = session.probe is not None, session.cfg.period_s
    doc = {"backend": spec, "robot": robot.name, "preset": preset,
           "stop_counts": stops[position], "period_s": period,
           "completion_s": round(rec.completion_s, 4), "faults": rec.faults,
           "link": rec.stats}
    if has_probe and not rec.faults:
        res = rec.residual()
        doc.update(amplitude_mm=round(res.amplitude_mm, 4),
                   settling_ms=round(res.settling_s * 1e3, 1), settled=res.settled)
    else:
        doc.update(amplitude_mm=None, settling_ms=None, settled=None)
    return doc


def run(args) -> int:
    doc = run_backend(args.backend, args.robot, args.preset, args.position, args.config,
                      args.can_log)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        amp = "n/a (no end-effector sensor)" if doc["amplitude_mm"] is None else \
            f"{doc['amplitude_mm']:.3f} mm p-p, settling {doc['settling_ms']:.0f} ms"
        print(f"{doc['backend']}: {doc['robot']} {doc['preset']} -> stop {doc['stop_counts']}: "
              f"{amp}; completion {doc['completion_s']:.3f} s; cycle {doc['period_s'] * 1e3:g} ms")
        print("link: " + ", ".join(f"{k} {v}" for k, v in doc["link"].items()))
        if doc["faults"]:
            print(f"FAULT: {doc['faults']}")
    return 1 if doc["faults"] else 0
