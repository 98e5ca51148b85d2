"""The control step: explicit enable, faults latched with their first cause, safe state."""

import dataclasses
import math

from controller_fixture import example_config

from controller.faults import Fault
from controller.loop import AxisFeedback, LoopInputs, Mode, Request, new_state, step
from hal.interface import LinkFault
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOT1

CFG = example_config("original")


def fb(pos, tick, enabled=True, fault=False):
    return tuple(AxisFeedback(p, tick, enabled, fault) for p in pos)


def test_nothing_moves_without_enable():
    s = new_state(CFG)
    out = step(
        s,
        LoopInputs(0, fb([0.0, 10.0], 0, enabled=False), request=Request.MOVE, move_targets_rad=(1.0, 11.0)),
    )
    assert "refused" in out.refused and out.torque_nm == [0.0, 0.0] and not out.drive_enable
    assert s.mode is Mode.DISABLED


def _enabled_state():
    s = new_state(CFG)
    step(s, LoopInputs(0, fb([0.0, 10.0], 0, enabled=False), request=Request.ENABLE))
    out = step(s, LoopInputs(1, fb([0.0, 10.0], 1)))
    assert s.mode is Mode.IDLE and out.drive_enable
    return s


def test_move_target_outside_limits_refused():
    s = _enabled_state()
    out = step(s, LoopInputs(2, fb([0.0, 10.0], 2), request=Request.MOVE, move_targets_rad=(1.0, 1e6)))
    assert "outside" in out.refused and s.mode is Mode.IDLE


def test_following_error_latched_same_tick_with_first_cause():
    s = _enabled_state()
    lim = CFG.axis("R").following_error_limit_counts / CFG.axis("R").counts_per_rad
    out = step(s, LoopInputs(2, fb([0.0, 10.0 + 1.5 * lim], 2)))
    assert s.mode is Mode.FAULT and out.torque_nm == [0.0, 0.0] and out.quick_stop
    assert s.latch.first.fault is Fault.FOLLOWING_ERROR and s.latch.first.axis == "R"
    assert s.latch.first.tick == 2
    # A later, different cause does not overwrite the first.
    step(s, LoopInputs(3, fb([0.0, 10.0], 3, fault=True)))
    assert s.latch.first.fault is Fault.FOLLOWING_ERROR
    assert s.latch.flags & Fault.DRIVE_FAULT


def test_stale_encoder_detected_within_bound():
    s = _enabled_state()
    for tick in range(2, 20):
        step(s, LoopInputs(tick, fb([0.0, 10.0], 1)))
        if s.mode is Mode.FAULT:
            break
    assert s.latch.first.fault is Fault.STALE_ENCODER
    assert s.latch.first.tick - 1 == CFG.stale_limit_ticks + 1


def test_drive_dropping_out_and_link_fault():
    s = _enabled_state()
    step(s, LoopInputs(2, fb([0.0, 10.0], 2, enabled=False)))
    assert s.latch.first.fault is Fault.DRIVE_DISABLED
    s = _enabled_state()
    step(s, LoopInputs(2, fb([0.0, 10.0], 2), link_fault=LinkFault.TIMEOUT, link_fault_detail="no answer"))
    first = s.latch.first
    assert first.fault is Fault.LINK and "TIMEOUT" in first.detail and "no answer" in first.detail
    assert LinkFault(first.link_flags) is LinkFault.TIMEOUT  # the flags cross as flags


def test_runner_fault_enters_through_the_inputs():
    s = _enabled_state()
    out = step(s, LoopInputs(2, fb([0.0, 10.0], 2), runner_fault=Fault.TIMING, runner_fault_detail="late"))
    assert s.mode is Mode.FAULT and out.torque_nm == [0.0, 0.0]
    assert s.latch.first.fault is Fault.TIMING and s.latch.first.detail == "late"


def test_reset_is_explicit_and_needs_new_enable():
    s = _enabled_state()
    step(s, LoopInputs(2, fb([0.0, 10.0], 2), request=Request.ESTOP))
    assert s.mode is Mode.FAULT
    out = step(s, LoopInputs(3, fb([0.0, 10.0], 3), request=Request.ENABLE))
    assert "fault is latched" in out.refused and s.mode is Mode.FAULT
    step(s, LoopInputs(4, fb([0.0, 10.0], 4), request=Request.RESET))
    assert s.mode is Mode.DISABLED and not s.latch.active
    out = step(s, LoopInputs(5, fb([0.0, 10.0], 5)))
    assert out.torque_nm == [0.0, 0.0] and not out.drive_enable


def test_estop_mid_move_on_simulator_removes_torque():
    plant = Plant(ROBOT1)
    # Half a column turn while the wrist extends from 0.10 m to the station (0.30 m).
    start = (0.0, ROBOT1.r_motor_rad(0.10))
    target = (math.pi / 2 * ROBOT1.motor_t.gear_ratio, ROBOT1.r_motor_rad(0.30))
    plant.set_motor_positions(*start)
    link = SimLink(plant)
    s = new_state(CFG)
    req = Request.ENABLE
    targets = None
    for tick in range(600):
        f = link.read(tick)
        if tick == 300:
            req = Request.ESTOP
        out = step(
            s,
            LoopInputs(
                tick,
                tuple(AxisFeedback(a.position_rad, a.sample_tick, a.enabled, a.fault) for a in f.axes),
                request=req,
                move_targets_rad=targets,
            ),
        )
        req, targets = None, None
        if tick == 2:
            req, targets = Request.MOVE, target
        link.write(out.torque_nm, out.drive_enable, out.quick_stop)
        link.sync()
        if tick == 200:
            assert s.mode is Mode.MOVING and abs(plant.motor_speeds[0]) > 1.0
        if tick >= 300:
            # No drive torque: only the disabled amplifiers' dynamic brake, against the motion.
            assert s.mode is Mode.FAULT and out.torque_nm == [0.0, 0.0]
            # (checked while the axis still moves: at rest the tooth ripple rocks it by a hair)
            assert all(
                tq * w <= 0 or abs(w) < 0.5
                for tq, w in zip(plant.torque_applied, (plant.x[1], plant.x[3]), strict=True)
            )
        if tick == 300:
            speed_at_stop = abs(plant.x[1])
    assert s.latch.first.fault is Fault.ESTOP and s.latch.first.tick == 300
    # The brake stops a coasting axis within a few tens of ms instead of letting it run on.
    assert abs(plant.x[1]) < 0.01 * speed_at_stop
    assert math.isfinite(plant.x[0])


def test_enable_timeout_is_in_seconds_on_any_loop_period():
    from dataclasses import replace

    from controller.loop import ENABLE_TIMEOUT_S

    for period in (1e-3, 10e-3):
        cfg = replace(CFG, period_s=period)
        s = new_state(cfg)
        step(s, LoopInputs(0, fb([0.0, 10.0], 0, enabled=False), request=Request.ENABLE))
        tick = 0
        while s.mode is Mode.ENABLING:
            tick += 1
            step(s, LoopInputs(tick, fb([0.0, 10.0], tick, enabled=False)))
        assert s.latch.first.fault is Fault.DRIVE_DISABLED
        assert abs(tick * period - ENABLE_TIMEOUT_S) <= period + 1e-12, (period, tick)


# --- a late sample's following error (docs/controller.md) -----------------------------------

SLOW_LINK = dataclasses.replace(example_config("original"), stale_limit_ticks=40)  # as a slow link's


def _moving(n_ticks: int):
    """A state moving R from 10 to 80 rad (0.5 s at the axis limits), stepped ``n_ticks`` with
    fresh samples on the command; returns (state, the last command)."""
    s = new_state(SLOW_LINK)
    step(s, LoopInputs(0, fb([0.0, 10.0], 0, False), request=Request.ENABLE))
    out = step(s, LoopInputs(1, fb([0.0, 10.0], 1)))
    out = step(s, LoopInputs(2, fb([0.0, 10.0], 2), request=Request.MOVE, move_targets_rad=(0.0, 80.0)))
    assert s.mode is Mode.MOVING and s.move_ticks > 2 * n_ticks, s.move_ticks
    for tick in range(3, 3 + n_ticks):
        out = step(s, LoopInputs(tick, fb(out.command_rad, tick)))
    return s, out.command_rad


def test_a_late_sample_is_checked_against_the_command_of_its_tick():
    """Mid-move the link stops refreshing the encoder (a drive's answers held up on its line):
    the sample of tick k, still handed over ticks later, is as far from the present command as
    the axis moved since, but on the command of tick k: no following error until the staleness
    bound; the same position as a fresh sample is one."""
    lim = SLOW_LINK.axis("R").following_error_limit_counts / SLOW_LINK.axis("R").counts_per_rad
    s, cmd = _moving(150)
    k = 3 + 150 - 1  # the last tick whose sample was fresh
    held = list(cmd)
    late = None
    for tick in range(k + 1, k + 1 + SLOW_LINK.stale_limit_ticks):
        out = step(s, LoopInputs(tick, fb(held, k)))
        late = out.command_rad
        assert s.mode is Mode.MOVING, (tick, s.latch.first)
    assert abs(late[1] - held[1]) > lim, "the move is too slow to test the late sample"
    # the same move, the same position at the same tick, handed over as a fresh sample
    s2, _ = _moving(150 + SLOW_LINK.stale_limit_ticks - 1)
    tick = 3 + 150 + SLOW_LINK.stale_limit_ticks - 1
    step(s2, LoopInputs(tick, fb(held, tick)))
    assert s2.latch.first is not None and s2.latch.first.fault is Fault.FOLLOWING_ERROR, s2.latch.first


def test_a_late_sample_off_its_own_command_is_a_following_error():
    lim = SLOW_LINK.axis("R").following_error_limit_counts / SLOW_LINK.axis("R").counts_per_rad
    s, cmd = _moving(100)
    k = 3 + 100 - 1
    off = [cmd[0], cmd[1] - 1.5 * lim]
    step(s, LoopInputs(k + 1, fb(cmd, k + 1)))
    step(s, LoopInputs(k + 2, fb(off, k + 1)))  # the sample of tick k + 1, off by 1.5 limits
    assert s.latch.first is not None and s.latch.first.fault is Fault.FOLLOWING_ERROR
    assert "the sample's" in s.latch.first.detail and s.latch.first.axis == "R"
