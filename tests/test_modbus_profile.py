"""Modbus profile position (MODE 2): the host sends each move once, as target and limits, and
the drive generates it at its 1 kHz servo rate; the same move then gives the simulator's motion
over every link, where streamed setpoints 10 ms apart filter it (docs/modbus.md, "Mode 2").

Lock-step emulated drives: every figure is deterministic.
"""

from __future__ import annotations

import dataclasses
import re
import time

import pytest

from controller.loop import Mode, Request, new_state
from hal.emulated_drive import EmulatedDrive
from hal.modbus.emulator import ModbusDriveEmulator
from hal.modbus.link import ModbusLink, ModbusLinkConfig, StatusBit
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import get_robot
from tools.backends import modbus as bm
from tools.runners.cycle import run_cycle
from tools.runners.simulated import simulate_move
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

ROBOT = get_robot("robot1")
PRESET = "original"  # unshaped: the residual is the arm mode's
STOPS = stop_positions_counts(ROBOT)


@pytest.mark.parametrize(("kind", "stop"), [("rtu", 0), ("rtu", 8), ("tcp", 8)])
def test_profile_move_gives_the_simulators_residual(kind, stop):
    """Within 10 % of ``simulate_move`` (host loop at 1 kHz).  Measured: RTU 1.005 (stop 0),
    where the interpolated mode gives 0.875 at stop 0 (``scara run --backend modbus-rtu-emu``)."""
    ref = simulate_move(ROBOT, PRESET, STOPS[stop]).residual().amplitude_mm
    seen = {}
    rec = bm.simulate_move_modbus(
        kind, ROBOT, PRESET, STOPS[stop], profile=True, inject=lambda probe, link: seen.update(probe=probe)
    )
    assert rec.faults == ""
    ratio = rec.residual().amplitude_mm / ref
    assert 0.9 <= ratio <= 1.1, (ratio, rec.residual().amplitude_mm, ref)
    # one move handed over, taken back once at its end; the drive ran it to the target
    assert rec.stats["profile_moves"] == 1 and rec.stats["profile_aborts"] == 1, rec.stats
    emulator = seen["probe"].emulator
    assert emulator.profile_moves == 1 and emulator.profile_end_tick is not None
    assert abs(rec.enc_counts[-1] - STOPS[stop]) <= 2


def test_interpolated_mode_stays_the_default_and_filters_the_move():
    """Without ``profile`` the link streams setpoints (no profile traffic), and over RTU's 10 ms
    the residual is visibly filtered: below the profile mode's by more than 5 %."""
    rec = bm.simulate_move_modbus("rtu", ROBOT, PRESET, STOPS[0])
    prof = bm.simulate_move_modbus("rtu", ROBOT, PRESET, STOPS[0], profile=True)
    assert "profile_moves" not in rec.stats
    assert rec.residual().amplitude_mm < 0.95 * prof.residual().amplitude_mm


@pytest.mark.parametrize("second", [Request.MOVE, Request.QUICK_STOP])
def test_the_host_takes_the_motion_back_from_the_drive(second):
    """A retarget (MOVE while moving) or a controlled stop (QUICK_STOP) 20 cycles into a profile
    move: the drive's profile is aborted and the host's command (the retargeted move, the stop
    along the path) is streamed; the arm ends where the host's command ends, without a fault
    (the host checks the following error against that command throughout)."""
    cfg = bm.link_config(controller_config(ROBOT, PRESET), "tcp")
    start, target = standard_targets(ROBOT, STOPS[8])
    other = (target[0] * 0.5, target[1])
    link, probe, close = bm.open_modbus_emulated("tcp", ROBOT, cfg, start=start, profile=True)
    state = new_state(cfg)
    try:
        request, targets, moved_at, second_at = Request.ENABLE, None, None, None
        idle_ticks = 0
        for tick in range(1000):
            fb, out = run_cycle(link, state, tick, request, targets)
            request, targets = None, None
            assert state.mode is not Mode.FAULT, state.latch.first.describe()
            if state.mode is Mode.IDLE and moved_at is None:
                request, targets, moved_at = Request.MOVE, target, tick + 1
            elif moved_at is not None and second_at is None and tick == moved_at + 20:
                assert state.mode is Mode.MOVING
                request, second_at = second, tick + 1
                targets = other if second is Request.MOVE else None
            idle_ticks = idle_ticks + 1 if second_at is not None and state.mode is Mode.IDLE else 0
            if idle_ticks > 300:  # 1.5 s at rest: the arm has settled (as the standard record)
                break
        assert idle_ticks > 300
        stats = link.stats().extra
        assert stats["profile_moves"] == 1 and stats["profile_aborts"] == 1, stats
        assert not link._answer.status & StatusBit.PROFILE_ACTIVE
        end = other if second is Request.MOVE else state.hold_rad
        for i in range(2):
            want = end[i] * cfg.axes[i].counts_per_rad
            assert abs(fb.axes[i].counts - want) <= 3, (i, fb.axes[i].counts, want)
        if second is Request.QUICK_STOP:  # stopped short of the target
            assert abs(state.hold_rad[0] - target[0]) * cfg.axes[0].counts_per_rad > 1000
    finally:
        close()


def test_a_drive_without_a_generator_refuses_profile_mode():
    cfg = bm.link_config(controller_config(ROBOT, PRESET), "tcp")
    plant = Plant(ROBOT, dt=1e-3)
    drive = EmulatedDrive(plant, bm.DrivePositionPid(cfg))  # no profile_generator
    with ModbusDriveEmulator(drive, "tcp") as emulator:
        host, port = emulator.address.rsplit(":", 1)
        opts = {**bm.EMULATED_LINK_OPTIONS, "profile": True}
        lcfg = ModbusLinkConfig("tcp", host=host, tcp_port=int(port), **opts)
        scales = bm._scales(cfg)
        with pytest.raises(ConnectionError, match="exception"):
            ModbusLink(lcfg, scales, cfg.period_s).open()


def test_a_host_stall_mid_profile_keeps_the_reference_on_the_drives_clock():
    """Wall clock: ``scara emulate modbus-tcp`` in another process (a drive on its own clock), the
    real-hardware backend with ``?mode=profile`` and the real-time runner.  The host's loop
    stalls 150 ms, 20 cycles into a profile move; the drive carries on with the move, so the
    runner skips the dropped deadlines in the controller's tick as well
    (``DriveLink.profile_running``).  Without that the host's reference lags the arm by about
    28 cycles and latches a following error of about -16700 counts (the limit is 5546):
    measured, the drive ahead of the host, every time.

    A loaded machine can stall the emulator's servo clock instead (its drive then falls behind
    the host's reference): such an attempt is repeated, up to 3; the host lagging the drive is
    a failure on any attempt."""
    from tools.backends.emulator_process import EmulatorProcess
    from tools.backends.registry import open_backend
    from tools.runners.realtime_move import deployment_options, run_move_realtime

    position = 3
    start, target = standard_targets(ROBOT, STOPS[position])
    cfg0 = controller_config(ROBOT, PRESET)
    faults = []
    with EmulatorProcess("modbus-tcp", None, position) as emu:
        spec = emu.spec + ("&" if "?" in emu.spec else "?") + "timeout_ms=100&watchdog_ms=1000&mode=profile"
        for attempt in range(3):
            session = open_backend(spec, ROBOT, cfg0, start, connect_s=20.0)
            link, cfg = session.link, session.cfg
            # a loaded machine: late past a whole cycle counts, 300 late ticks in 1000 fault
            opts = dataclasses.replace(
                deployment_options(cfg.period_s), lateness_bound_s=cfg.period_s, lateness_faults_after=300
            )
            seen: dict = {}

            def stall(tick, out, seen=seen, link=link) -> None:  # once, 20 cycles into the move
                if out.mode is Mode.MOVING and "at" not in seen:
                    seen["at"] = tick + 20
                if seen.get("at") == tick:
                    seen["stalled"] = link.profile_running()
                    time.sleep(0.150)

            try:
                if attempt:  # back to the start first (the watchdog may have latched: a reset)
                    link.reset()
                    link.sync()
                    link.read(0)
                    run_move_realtime(link, cfg, start, 0.3, opts)
                mv = run_move_realtime(link, cfg, target, 0.5, opts, on_tick=stall)
            finally:
                session.close()
            lag = re.search(r"FOLLOWING_ERROR .*following error (-?\d+) counts", mv.faults)
            assert not (lag and int(lag.group(1)) < 0), f"the host lagged the drive: {mv.faults}"
            if seen.get("stalled") and mv.faults == "":
                break
            faults.append(mv.faults or f"no stall during the profile move: {seen}")
        else:
            pytest.xfail(f"every attempt faulted otherwise (an emulator stall?): {faults}")
    assert mv.link["profile_moves"] >= 1, mv.link
    for i in range(2):
        want = target[i] * cfg.axes[i].counts_per_rad
        assert abs(mv.final_counts[i] - want) <= 50, (i, mv.final_counts, want)
