"""The standard wafer move through any backend (``scara run``): figures and link statistics.

Emulated backends (``sim``, ``*-emu``) run in lock-step with their drive in this process.  A
real backend (``can:...``, ``modbus-rtu:...``, ``modbus-tcp:...``: a drive on a bus, or an
emulator in another process) runs on the wall clock (``tools.runners.realtime_move``): the drive
keeps its own time, so the host must keep the link's cycle.  It plans from where the drive
reports the arm, and reports that start.
"""

from __future__ import annotations

import dataclasses

from controller import config as ccfg
from sim_backend.physics.robots import get_robot
from tools.backends.registry import EMULATED, modbus_emulated_spec, open_backend
from tools.errors import UserError
from tools.files import load_config
from tools.runners.lockstep import run_move_on_link
from tools.runners.realtime_move import deployment_options, run_move_realtime
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts
from tools.runners.stops import STOP_KINDS, stop_summary


def run_backend(
    spec: str,
    robot_name: str,
    preset: str,
    position: int,
    config_path: str | None = None,
    can_log: str | None = None,
    connect_s: float = 0.0,
    stop_at_s: float | None = None,
    stop_kind: str = "quick",
    fifo: int | None = None,
) -> dict:
    """``stop_at_s``: a stop of ``stop_kind`` (``tools.runners.stops.STOP_KINDS``) requested that
    long after the move starts; the document then has ``stop`` (its figures)."""
    robot = get_robot(robot_name)
    emu = modbus_emulated_spec(spec)
    lockstep = spec in ("sim", "can-emu") or (emu is not None and not emu[1])
    if stop_at_s is not None and not lockstep:
        raise UserError(
            f"--stop-at runs on the lock-step backends (sim, can-emu, modbus-tcp-emu, modbus-rtu-emu), "
            f"not {spec!r} yet (in profile position the drive runs the move itself; real links run "
            "on the wall clock)"
        )
    stops = stop_positions_counts(robot)
    if not 0 <= position < len(stops):
        raise UserError(f"--position must be between 0 and {len(stops) - 1}, got {position}")
    if config_path:
        try:
            cfg = load_config(config_path)
        except ccfg.ConfigError as exc:
            raise UserError(str(exc)) from None
        preset = config_path
    else:
        cfg = controller_config(robot, preset)
    start, target = standard_targets(robot, stops[position])
    if emu is not None:
        if config_path:
            raise UserError(
                "--config is not supported with the Modbus emulators yet (their drive runs the preset's PID)"
            )
        # The laser samples the arm every 1 ms servo period, not at the link's cycle.
        from tools.backends.modbus import link_config as modbus_link_config
        from tools.backends.modbus import simulate_move_modbus

        rec = simulate_move_modbus(
            emu[0],
            robot,
            preset,
            stops[position],
            profile=emu[1],
            stop_at_s=stop_at_s,
            stop_request=STOP_KINDS[stop_kind],
        )
        has_probe, period = True, rec.stats.get("cycle_ms", 0.0) / 1e3
        stop_cfg = modbus_link_config(cfg, emu[0])
    elif spec not in EMULATED:
        session = open_backend(spec, robot, cfg, start, can_log=can_log, connect_s=connect_s, fifo=fifo)
        try:
            opts = deployment_options(session.cfg.period_s)
            if fifo is not None:  # SCHED_FIFO for the loop, given back after the move
                opts = dataclasses.replace(opts, fifo_priority=fifo, timer_slack_ns=1)
            mv = run_move_realtime(session.link, session.cfg, target, 1.5, opts)
        finally:
            session.close()
        doc = {"backend": spec, "robot": robot.name, "preset": preset, "stop_counts": stops[position]}
        doc.update(mv.as_dict())
        doc.update(amplitude_mm=None, settling_ms=None, settled=None)
        return doc
    else:
        session = open_backend(spec, robot, cfg, start, can_log=can_log)
        session.aim_laser(target)
        try:
            rec = run_move_on_link(
                session.link,
                session.cfg,
                target,
                1.5,
                probe=session.probe,
                stop_at_s=stop_at_s,
                stop_request=STOP_KINDS[stop_kind],
            )
        finally:
            session.close()
        has_probe, period = session.probe is not None, session.cfg.period_s
        stop_cfg = session.cfg
    doc = {
        "backend": spec,
        "robot": robot.name,
        "preset": preset,
        "stop_counts": stops[position],
        "period_s": period,
        "completion_s": round(rec.completion_s, 4),
        "faults": rec.faults,
        "link": rec.stats,
    }
    if stop_at_s is not None:
        doc["stop"] = stop_summary(rec, stop_cfg, has_probe)
        if stop_kind == "estop" and rec.faults.startswith("ESTOP"):
            doc["faults"] = ""  # the e-stop asked for, not a fault of the run
            doc["stop"]["fault"] = rec.faults
    if has_probe and not doc["faults"]:
        res = rec.residual()
        doc.update(
            amplitude_mm=round(res.amplitude_mm, 4),
            settling_ms=round(res.settling_s * 1e3, 1),
            settled=res.settled,
        )
    else:
        doc.update(amplitude_mm=None, settling_ms=None, settled=None)
    return doc
