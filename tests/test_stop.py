"""Controlled stops: requested at random instants of random moves, they stay within the stop's
limits and on the planned path, come to rest and hold; the fault reactions; the config keys.

The step is driven with perfect tracking (each tick's encoder reads the previous command), so
what is checked is the command the drives are sent.  Limits are checked on its finite
differences, the path on a fine sampling of the planned move computed here from the move's own
continuous command (or its ticks, for the discrete smoother), not with the planner's own check.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from controller_fixture import base_dict, example_config, shaped_config
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from controller import config as ccfg
from controller.faults import Fault
from controller.loop import (
    AxisFeedback,
    ControllerState,
    LoopInputs,
    LoopOutputs,
    Mode,
    Request,
    move_limits,
    new_state,
    step,
    stop_limits,
)
from controller.shaping import InputShaped, Unshaped
from controller.stop import stop_time_lower_bound

CFG = example_config("original")
SLACK = 1e-6  # relative, on the finite-difference ratios (rounding of positions ~1e2 rad)


CONFIGS = {
    "unshaped": CFG,
    "zvd+zv": shaped_config("zvd+zv"),
    "smoother": example_config("smoother"),
}


class Arm:
    """The step with perfect tracking: the encoders read the previous tick's command."""

    def __init__(self, cfg: ccfg.ControllerConfig, start: tuple[float, ...]) -> None:
        self.state: ControllerState = new_state(cfg)
        self.pos = list(start)
        self.tick = 0
        self.commands: list[list[float]] = []
        self.drive_ok = True

    def step(self, request: Request | None = None, targets=None, **faults) -> LoopOutputs:
        fb = tuple(AxisFeedback(p, self.tick, self.drive_ok, False) for p in self.pos)
        out = step(self.state, LoopInputs(self.tick, fb, request=request, move_targets_rad=targets, **faults))
        self.commands.append(list(out.command_rad))
        if out.drive_enable:
            self.pos = list(out.command_rad)
        self.tick += 1
        return out


def _enabled(cfg: ccfg.ControllerConfig, start: tuple[float, ...]) -> Arm:
    arm = Arm(cfg, start)
    arm.step(Request.ENABLE)
    arm.step()
    assert arm.state.mode is Mode.IDLE
    return arm


def _fine_path(moves: list, period_s: float) -> np.ndarray:
    ticks = max(m.ticks for m in moves) + 2
    if all(isinstance(m, (Unshaped, InputShaped)) for m in moves):
        ts = np.linspace(0.0, ticks * period_s, ticks * 16 + 1)
        return np.array([[m.state(t)[0] for m in moves] for t in ts])
    return np.array([[m.sample(k)[0] for m in moves] for k in range(ticks)])


def _deviation_counts(points: np.ndarray, path: np.ndarray, cpr: float) -> float:
    a, b = path[:-1] * cpr, path[1:] * cpr
    seg = b - a
    worst = 0.0
    for q in points * cpr:
        u = np.clip(((q - a) * seg).sum(1) / np.maximum((seg * seg).sum(1), 1e-30), 0, 1)
        worst = max(worst, float(np.sqrt(((q - a - u[:, None] * seg) ** 2).sum(1)).min()))
    return worst


def _until_move_complete(arm: Arm, out, limit: int = 20000):
    """Step ``arm`` on from the output ``out`` until its move completes (at most ``limit``
    ticks); the last output."""
    for _ in range(limit):
        if out.move_complete:
            break
        out = arm.step()
    return out


def _ratios(rows: np.ndarray, cfg: ccfg.ControllerConfig) -> tuple[float, float, float]:
    t = cfg.period_s
    v = np.abs(np.diff(rows, 1, axis=0)).max(0) / t
    a = np.abs(np.diff(rows, 2, axis=0)).max(0) / t**2
    j = np.abs(np.diff(rows, 3, axis=0)).max(0) / t**3
    return (
        float(max(v[i] / ax.v_max for i, ax in enumerate(cfg.axes))),
        float(max(a[i] / ax.stop_a_max for i, ax in enumerate(cfg.axes))),
        float(max(j[i] / ax.stop_j_max for i, ax in enumerate(cfg.axes))),
    )


def _stop_mid_move(cfg, start, target, fraction, request=Request.QUICK_STOP, allow_failed=False):
    """Move, request ``request`` at ``fraction`` of the move; run to standstill + 5 ticks.  With
    ``allow_failed`` a stop that failed (``Fault.STOP_PLAN``, torque off) returns standstill None."""
    arm = _enabled(cfg, start)
    arm.step(Request.MOVE, target)
    assert arm.state.mode is Mode.MOVING, arm.state.mode
    moves = list(arm.state.moves)
    move_start = arm.state.move_start_tick
    k = max(1, min(arm.state.move_ticks, round(fraction * arm.state.move_ticks)))
    while arm.tick < move_start + k:
        arm.step()
    request_tick = arm.tick
    before = [(m.sample(k - 1)[1], m.sample(k - 1)[2]) for m in moves]
    out = arm.step(request)
    standstill = None
    for _ in range(20000):
        if out.stop_complete or out.move_complete:
            standstill = arm.tick - 1
            break
        if allow_failed and arm.state.latch.flags & Fault.STOP_PLAN:
            return arm, moves, request_tick, None, before
        out = arm.step()
    assert standstill is not None, "the stop did not come to rest"
    for _ in range(5):
        arm.step()
    return arm, moves, request_tick, standstill, before


moves_st = st.tuples(
    st.floats(-150.0, 150.0),
    st.floats(-150.0, 150.0),
    st.floats(5.0, 90.0),
    st.floats(5.0, 90.0),
    st.floats(0.0, 1.0),
)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONFIGS))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(m=moves_st, scale=st.tuples(st.floats(0.3, 1.0), st.floats(0.3, 1.0), st.floats(0.2, 1.0)))
def test_stop_at_a_random_instant_stays_within_limits_and_on_the_path(name, m, scale) -> None:
    base = CONFIGS[name]
    axes = tuple(
        replace(a, v_max=a.v_max * scale[0], a_max=a.a_max * scale[1], j_max=a.j_max * scale[2])
        for a in base.axes
    )
    cfg = replace(base, axes=axes)
    t0, t1, r0, r1, fraction = m
    assume(abs(t1 - t0) + abs(r1 - r0) > 1e-3)  # a move that lasts at least a tick
    arm, moves, req, rest, _ = _stop_mid_move(cfg, (t0, r0), (t1, r1), fraction, allow_failed=True)
    cmd = np.array(arm.commands)
    why = f"{name} move {(t0, r0)} -> {(t1, r1)} stopped at {fraction:.4f}, limits x{scale}"
    if rest is None:  # a failed stop (its rate: test_failed_stops_are_rare): torque off, in limits
        assert arm.state.mode is Mode.FAULT and arm.state.latch.first.fault is Fault.STOP_PLAN, why
        v, a, j = _ratios(cmd[req - 3 : -1], cfg)  # up to the tick that turned the torque off
        assert v <= 1 + SLACK and a <= 1 + SLACK and j <= 1 + SLACK, f"{why}: ratios v {v} a {a} j {j}"
        return
    v, a, j = _ratios(cmd[req - 3 : rest + 5], cfg)
    assert v <= 1 + SLACK and a <= 1 + SLACK and j <= 1 + SLACK, f"{why}: ratios v {v} a {a} j {j}"
    dev = _deviation_counts(cmd[req : rest + 1], _fine_path(moves, cfg.period_s), cfg.axes[0].counts_per_rad)
    assert dev <= 1.0, f"{why}: {dev:.3f} counts off the planned path"
    assert arm.state.mode is Mode.IDLE, why
    assert np.all(cmd[rest:] == cmd[rest]), f"{why}: not held after standstill"


@pytest.mark.parametrize("fraction", [0.3, 0.45, 0.6])
def test_a_stop_while_both_axes_cruise_takes_the_one_axis_minimum_time(fraction) -> None:
    """Cruising, the path is straight: the stop lasts the time-optimal jerk-limited stop of the
    slower-stopping axis (closed form ``stop_time_lower_bound``), to the tick."""
    _, _, req, rest, before = _stop_mid_move(CFG, (0.0, 10.0), (150.0, 80.0), fraction)
    lower = max(
        stop_time_lower_bound(v, a, ax.a_max, ax.j_max) for (v, a), ax in zip(before, CFG.axes, strict=True)
    )
    assert all(abs(a) < 1e-9 for _, a in before), before  # cruising
    assert abs((rest - req + 1) * CFG.period_s - lower) <= 1.001 * CFG.period_s, (rest - req + 1, lower)


def test_stop_time_lower_bound_matches_ruckig() -> None:
    ruckig = pytest.importorskip("ruckig", reason="optional extra: pip install -e '.[ruckig]'")
    rng = np.random.default_rng()
    seed_note = "states drawn fresh (numpy default_rng)"
    for _ in range(200):
        a_max, j_max = rng.uniform(100, 5000), rng.uniform(1e3, 1e5)
        v, a = rng.uniform(-200, 200), rng.uniform(-a_max, a_max)
        inp = ruckig.InputParameter(1)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
        inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1e6], [a_max], [j_max]
        traj = ruckig.Trajectory(1)
        ruckig.Ruckig(1).calculate(inp, traj)
        ours = stop_time_lower_bound(v, a, a_max, j_max)
        assert ours == pytest.approx(traj.duration, rel=1e-6, abs=1e-9), (seed_note, v, a, a_max, j_max)


def test_category1_stop_ends_with_torque_off() -> None:
    arm, _, _, rest, _ = _stop_mid_move(CFG, (0.0, 10.0), (100.0, 60.0), 0.5, Request.STOP_CATEGORY1)
    assert arm.state.mode is Mode.DISABLED and not arm.state.latch.active
    out = arm.step()
    assert not out.drive_enable and out.torque_nm == [0.0, 0.0]


@pytest.mark.parametrize(
    "first, then, mode",
    [
        (Request.QUICK_STOP, Request.STOP_CATEGORY1, Mode.DISABLED),
        (Request.STOP_CATEGORY1, Request.QUICK_STOP, Mode.DISABLED),
        (Request.QUICK_STOP, Request.QUICK_STOP, Mode.IDLE),
    ],
)
def test_a_stop_asked_for_again_ends_in_torque_off_if_either_request_was(first, then, mode) -> None:
    """A quick stop (hold) under way becomes a category 1 stop (torque off at rest) when one is
    asked for; a category 1 stop is never turned back into a hold. The path is not replanned."""
    arm = _enabled(CFG, (0.0, 10.0))
    arm.step(Request.MOVE, (100.0, 60.0))
    for _ in range(arm.state.move_ticks // 2):
        arm.step()
    arm.step(first)
    assert arm.state.mode is Mode.STOPPING, arm.state.mode
    stop = arm.state.stop
    for _ in range(5):
        arm.step()
    out = arm.step(then)
    assert arm.state.mode is Mode.STOPPING and arm.state.stop is stop, (first, then, arm.state.mode)
    for _ in range(20000):
        if out.stop_complete:
            break
        out = arm.step()
    assert out.stop_complete and arm.state.mode is mode and not arm.state.latch.active, (
        first,
        then,
        arm.state.mode,
    )
    out = arm.step()
    assert out.drive_enable is (mode is Mode.IDLE), (first, then, out)


def test_estop_is_torque_off_on_the_same_tick() -> None:
    arm = _enabled(CFG, (0.0, 10.0))
    arm.step(Request.MOVE, (100.0, 60.0))
    for _ in range(200):
        arm.step()
    out = arm.step(Request.ESTOP)
    assert arm.state.mode is Mode.FAULT and not out.drive_enable and out.torque_nm == [0.0, 0.0]


def _run_to_fault(cfg, fault_kwargs, after=0):
    arm = _enabled(cfg, (0.0, 10.0))
    arm.step(Request.MOVE, (100.0, 60.0))
    for _ in range(300):
        arm.step()
    out = arm.step(**fault_kwargs)
    return arm, out


def test_timing_fault_mid_move_ends_in_a_controlled_stop_then_fault() -> None:
    arm, out = _run_to_fault(CFG, {"runner_fault": Fault.TIMING, "runner_fault_detail": "late"})
    assert arm.state.mode is Mode.STOPPING and out.drive_enable, arm.state.mode
    for _ in range(2000):
        out = arm.step()
        if arm.state.mode is not Mode.STOPPING:
            break
    assert arm.state.mode is Mode.FAULT and out.stop_complete and not out.drive_enable
    first = arm.state.latch.first
    assert first is not None and first.fault is Fault.TIMING
    assert arm.step(Request.RESET).refused == ""
    assert arm.state.mode is Mode.DISABLED


def test_reset_is_refused_during_a_faults_controlled_stop() -> None:
    arm, _ = _run_to_fault(CFG, {"runner_fault": Fault.TIMING})
    assert arm.step(Request.RESET).refused.startswith("reset refused")
    assert arm.state.mode is Mode.STOPPING


@pytest.mark.parametrize(
    "kwargs",
    [{"link_fault": 1, "link_fault_detail": "timeout"}, {"runner_fault": Fault.TIMING}],
    ids=["link", "timing-configured-torque-off"],
)
def test_torque_off_faults_act_on_the_same_tick(kwargs) -> None:
    cfg = replace(CFG, faults=ccfg.FaultConfig(controlled_stop=()))
    arm, out = _run_to_fault(cfg, kwargs)
    assert arm.state.mode is Mode.FAULT and not out.drive_enable and out.torque_nm == [0.0, 0.0]


def test_a_torque_off_fault_during_a_controlled_stop_cuts_it_short() -> None:
    arm, _ = _run_to_fault(CFG, {"runner_fault": Fault.TIMING})
    arm.step()
    arm.drive_ok = False  # the drive drops out: DRIVE_DISABLED is torque off
    out = arm.step()
    assert arm.state.mode is Mode.FAULT and not out.drive_enable
    assert arm.state.latch.first is not None and arm.state.latch.first.fault is Fault.TIMING


def test_quick_stop_limits_below_the_move_limits_are_refused() -> None:
    d = ccfg.apply_preset(base_dict(), "original")
    d["axis"]["R"]["quick_stop_a_max"] = 1000.0
    with pytest.raises(ccfg.ConfigError, match=r"axis\.R\.quick_stop_a_max .*>= axis\.R\.a_max"):
        ccfg.from_dict(d)


def test_fault_reaction_names_are_checked_and_round_trip() -> None:
    d = ccfg.apply_preset(base_dict(), "original")
    d["faults"] = {"controlled_stop": ["TIMING", "LINK"]}
    with pytest.raises(
        ccfg.ConfigError, match=r"faults\.controlled_stop\[1\].*one of 'TIMING', 'POSITION_LIMIT'"
    ):
        ccfg.from_dict(d)
    d["faults"] = {"controlled_stop": ["POSITION_LIMIT"]}
    d["axis"]["T"]["quick_stop_j_max"] = 80000.0
    cfg = ccfg.from_dict(d)
    again = ccfg.loads(ccfg.dumps(cfg))
    assert again == cfg and again.faults.controlled_stop == ("POSITION_LIMIT",)
    assert again.axis("T").stop_j_max == 80000.0 and again.axis("R").stop_j_max == again.axis("R").j_max


def test_larger_quick_stop_limits_are_used_to_their_minimum_time() -> None:
    d = ccfg.apply_preset(base_dict(), "original")
    for ax in d["axis"].values():
        ax["quick_stop_a_max"], ax["quick_stop_j_max"] = 2 * ax["a_max"], 2 * ax["j_max"]
    fast = ccfg.from_dict(d)
    arm, _, req1, rest1, before = _stop_mid_move(fast, (0.0, 10.0), (150.0, 80.0), 0.5)
    lower = max(
        stop_time_lower_bound(v, a, x.stop_a_max, x.stop_j_max)
        for (v, a), x in zip(before, fast.axes, strict=True)
    )
    # 200 rad/s under 5000 rad/s^2 and 1e5 rad/s^3: a_max is not reached (v j < a^2), 2 sqrt(v/j)
    assert lower == pytest.approx(2 * math.sqrt(200 / 1e5))
    assert abs((rest1 - req1 + 1) * fast.period_s - lower) <= 1.001 * fast.period_s, (rest1 - req1 + 1, lower)
    _, a, j = _ratios(np.array(arm.commands)[req1 - 3 : rest1 + 5], fast)
    assert a <= 1 + SLACK and j <= 1 + SLACK


def test_a_stop_is_held_to_no_less_than_the_moves_own_limits() -> None:
    """The "jerk" shaper plans its jerk from the mode: at 30 Hz one period would ask a_max f1 =
    75000 rad/s^3, above the axis's 50000, so the jerk phase lasts two periods (37500). The
    stop's limits are the move's where those are higher (``stop_limits``, never lower than the
    axis's), and the move and its stop stay within the axis's limits."""
    d = ccfg.apply_preset(base_dict(), "original")
    d["shaper"] = {
        "method": "jerk",
        "schedule_r_rad": [10.0, 80.0],
        "schedule_f1_hz": [30.0, 30.0],
        "schedule_z1": [0.01, 0.01],
        "schedule_f2_hz": [60.0, 60.0],
        "schedule_z2": [0.02, 0.02],
    }
    cfg = ccfg.from_dict(d)
    target = (100.0, 60.0)
    planned = move_limits(cfg, target)
    assert planned[0].j_max == pytest.approx(37500.0) and planned[0].j_max <= cfg.axes[0].j_max
    limits = stop_limits(cfg, planned)
    assert [lim.j_max for lim in limits] == [a.j_max for a in cfg.axes]
    arm, _, req, rest, _ = _stop_mid_move(cfg, (0.0, 10.0), target, 0.1)
    cmd = np.array(arm.commands)[: rest + 5]
    j = np.abs(np.diff(cmd, 3, axis=0)).max(0) / cfg.period_s**3
    assert all(j[i] <= lim.j_max * (1 + SLACK) for i, lim in enumerate(limits)), (j, limits)
