"""Acceleration feed-forward: the commanded acceleration's torque added inside the PID's clamp."""

import math

import pytest
from controller_fixture import base_dict

from controller import config as ccfg
from controller.loop import AxisFeedback, LoopInputs, Mode, Request, new_state, step
from controller.pid import PidState, pid_step

J_FF = 6.7e-5


def test_feedforward_is_inside_the_clamp():
    s = PidState()
    assert pid_step(s, 0.0, 10.0, 0.0, 0.0, 1000.0, 100.0, feedforward=250.0) == 250.0
    assert not s.saturated
    assert pid_step(s, 0.0, 10.0, 0.0, 0.0, 1000.0, 100.0, feedforward=1500.0) == 1000.0
    assert s.saturated and s.saturated_count == 1
    assert pid_step(PidState(), 20.0, 10.0, 0.0, 0.0, 1000.0, 100.0, feedforward=-1200.0) == -1000.0


def test_config_reads_and_checks_the_feedforward_inertia():
    d = base_dict()
    assert ccfg.from_dict(d).axes[0].ff_inertia_kgm2 is None
    d["axis"]["R"]["ff_inertia_kgm2"] = J_FF
    cfg = ccfg.from_dict(d)
    assert cfg.axes[1].ff_inertia_kgm2 == J_FF
    assert ccfg.from_dict(ccfg.to_dict(cfg)).axes[1].ff_inertia_kgm2 == J_FF
    d["axis"]["R"]["ff_inertia_kgm2"] = -1.0
    with pytest.raises(ccfg.ConfigError, match=r"axis\.R\.ff_inertia_kgm2"):
        ccfg.from_dict(d)


def _fb(pos, tick: int) -> tuple[AxisFeedback, ...]:
    return tuple(AxisFeedback(p, tick, True, False) for p in pos)


def _move_started(ff: float | None, target_r: float):
    """Zero PID gains (the encoder will follow the command exactly), ``ff`` on both axes, enabled
    at rest at (0, 10) rad and a MOVE to (0, ``target_r``) asked at tick 2: (cfg, state, output)."""
    d = base_dict()
    for ax in d["axis"].values():
        ax["kp"], ax["ki"], ax["kd"] = 0.0, 0.0, 0.0
        if ff is not None:
            ax["ff_inertia_kgm2"] = ff
    cfg = ccfg.from_dict(d)
    s = new_state(cfg)
    rest = (0.0, 10.0)
    step(s, LoopInputs(0, _fb(rest, 0), request=Request.ENABLE))
    step(s, LoopInputs(1, _fb(rest, 1)))
    out = step(s, LoopInputs(2, _fb(rest, 2), request=Request.MOVE, move_targets_rad=(0.0, target_r)))
    return cfg, s, out


def _torques(ff: float | None) -> list[tuple[float, float, float]]:
    """(torque R, commanded acceleration R by second differences, mode) over a move with the
    encoder following the command exactly (zero error: the PID adds nothing)."""
    cfg, s, out = _move_started(ff, 12.0)
    cmds, torques = [], []
    tick = 3
    while s.mode is Mode.MOVING and tick < 5000:
        pos = list(out.command_rad)
        cmds.append(pos[1])
        torques.append(out.torque_nm[1])
        out = step(s, LoopInputs(tick, _fb(pos, tick)))
        tick += 1
    dt = cfg.period_s
    return [
        (torques[i], (cmds[i + 1] - 2 * cmds[i] + cmds[i - 1]) / dt**2, 0.0) for i in range(1, len(cmds) - 1)
    ]


def test_the_torque_is_the_inertia_times_the_commanded_acceleration():
    rows = _torques(J_FF)
    peak = max(abs(a) for _, a, _ in rows)
    assert peak > 1000.0  # the move accelerates
    # the S-curve's sampled acceleration against its second difference: equal up to the jerk's
    # change within a tick (j dt = 50 rad/s^2) and the DAC's quantum-free float arithmetic
    worst = max(abs(t - J_FF * a) for t, a, _ in rows)
    assert worst <= J_FF * 60.0, worst
    assert all(t == 0.0 for t, _, _ in _torques(None))


@pytest.mark.parametrize("position_rad", [4.0, 10.37, 33.3, 90.0])
def test_the_ripple_is_cancelled_at_the_encoder_position(position_rad):
    """Holding still with zero PID gains, the R torque is minus the identified ripple there."""
    d = base_dict()
    for ax in d["axis"].values():
        ax["kp"], ax["ki"], ax["kd"] = 0.0, 0.0, 0.0
    d["axis"]["R"].update(ripple_ff_nm=0.04, ripple_period_counts=571.0, ripple_phase_rad=0.3)
    cfg = ccfg.from_dict(d)
    s = new_state(cfg)
    pos = (0.0, position_rad)
    step(s, LoopInputs(0, _fb(pos, 0), request=Request.ENABLE))
    out = step(s, LoopInputs(1, _fb(pos, 1)))
    assert s.mode is Mode.IDLE
    counts = position_rad * cfg.axes[1].counts_per_rad
    want = -0.04 * math.sin(2 * math.pi * counts / 571.0 + 0.3)
    assert out.torque_nm[1] == pytest.approx(want, abs=1e-12)
    assert out.torque_nm[0] == 0.0


def test_a_ripple_without_its_period_is_refused():
    d = base_dict()
    d["axis"]["R"]["ripple_ff_nm"] = 0.04
    with pytest.raises(ccfg.ConfigError, match=r"axis\.R\.ripple_ff_nm needs axis\.R\.ripple_period_counts"):
        ccfg.from_dict(d)


def test_a_controlled_stop_keeps_the_feedforward_continuous():
    """Quick stop mid-move with zero PID gains: the torque follows J x the stop path's
    acceleration, with no step at the request beyond what the stop's jerk allows in a tick."""
    cfg, s, out = _move_started(J_FF, 40.0)
    torques, modes = [], []
    for tick in range(3, 3000):
        pos = list(out.command_rad)
        torques.append(out.torque_nm[1])
        modes.append(s.mode)
        request = Request.QUICK_STOP if tick == 60 else None  # still accelerating at 60 ms
        out = step(s, LoopInputs(tick, _fb(pos, tick), request=request))
        if s.mode is Mode.IDLE:
            break
    assert Mode.STOPPING in modes and s.mode is Mode.IDLE
    first = modes.index(Mode.STOPPING)
    j_step = J_FF * cfg.axes[1].stop_j_max * cfg.period_s  # torque change a tick of jerk allows
    assert abs(torques[first - 1]) > 30 * j_step  # the move was accelerating (at a_max here)
    jumps = [abs(b - a) for a, b in zip(torques[first - 2 :], torques[first - 1 :], strict=False)]
    assert max(jumps) <= 3 * j_step, (max(jumps), j_step)
    assert abs(torques[-1]) <= 3 * j_step  # at rest: no acceleration left to feed forward


def test_while_moving_the_ripple_is_taken_at_the_mid_tick_position():
    """Moving, the ripple is cancelled half a tick ahead of the encoder at the commanded
    velocity (docs/controller.md: "the encoder position plus half a tick at the commanded
    velocity"), not at the encoder itself."""
    d = base_dict()
    for ax in d["axis"].values():
        ax["kp"], ax["ki"], ax["kd"] = 0.0, 0.0, 0.0
    d["axis"]["R"].update(ripple_ff_nm=0.04, ripple_period_counts=571.0, ripple_phase_rad=0.3)
    cfg = ccfg.from_dict(d)
    cpr, dt = cfg.axes[1].counts_per_rad, cfg.period_s
    s = new_state(cfg)
    rest = (0.0, 10.0)
    step(s, LoopInputs(0, _fb(rest, 0), request=Request.ENABLE))
    step(s, LoopInputs(1, _fb(rest, 1)))
    out = step(s, LoopInputs(2, _fb(rest, 2), request=Request.MOVE, move_targets_rad=(0.0, 14.0)))
    tick, apart = 3, 0.0
    while s.mode is Mode.MOVING:
        pos = list(out.command_rad)
        velocity = s.moves[1].sample(tick - s.move_start_tick)[1]
        out = step(s, LoopInputs(tick, _fb(pos, tick)))
        mid = -0.04 * math.sin(2 * math.pi * (pos[1] + 0.5 * dt * velocity) * cpr / 571.0 + 0.3)
        at_encoder = -0.04 * math.sin(2 * math.pi * pos[1] * cpr / 571.0 + 0.3)
        if s.mode is Mode.MOVING:
            assert out.torque_nm[1] == pytest.approx(mid, abs=1e-12), (tick, velocity)
            apart = max(apart, abs(mid - at_encoder))
        tick += 1
    assert apart > 1e-3, apart  # the two positions are told apart by the move
