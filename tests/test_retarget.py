"""Retargeting while moving: the one-axis profile from an arbitrary state against Ruckig, and a
new target accepted mid-move by the step (continuous, within the limits, lands on the new target).

States are drawn from a real move (a random S-curve, possibly time-scaled, at a random instant),
planned with 1 % less velocity than the limits so that no state sits on the velocity limit's
boundary (where Ruckig adds a braking pre-trajectory and the comparison is not like for like).
"""

from __future__ import annotations

import os
import secrets
from dataclasses import replace

import numpy as np
import pytest
from controller_fixture import base_dict, example_config
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_stop import CONFIGS, Arm, _enabled, _ratios, _until_move_complete

from controller import config as ccfg
from controller.loop import Mode, Request
from controller.retarget import plan_from_state, plan_synchronized_from
from controller.trajectory import AxisLimits, plan_scurve, time_scaled

SLACK = 1e-6


def _state(rng: np.random.Generator, lim: AxisLimits) -> tuple[float, float, float]:
    p = plan_scurve(rng.uniform(-100, 100), rng.uniform(-100, 100), replace(lim, v_max=0.99 * lim.v_max))
    if rng.random() < 0.5 and p.duration > 0:
        p = time_scaled(p, p.duration * rng.uniform(1, 3))
    return p.sample(rng.uniform(0, p.duration))


def _limits(rng: np.random.Generator) -> AxisLimits:
    return AxisLimits(rng.uniform(50, 300), rng.uniform(500, 5000), rng.uniform(1e4, 1e5))


def _ruckig_duration(ruckig, states, targets, limits) -> float:
    n = len(states)
    inp = ruckig.InputParameter(n)
    inp.current_position = [s[0] for s in states]
    inp.current_velocity = [s[1] for s in states]
    inp.current_acceleration = [s[2] for s in states]
    inp.target_position = list(targets)
    inp.max_velocity = [x.v_max for x in limits]
    inp.max_acceleration = [x.a_max for x in limits]
    inp.max_jerk = [x.j_max for x in limits]
    traj = ruckig.Trajectory(n)
    ruckig.Ruckig(n).calculate(inp, traj)
    return float(traj.duration)


def test_one_axis_profiles_from_any_state_against_ruckig() -> None:
    """Per draw: starts on the state, ends on target at rest, within the limits, and never
    faster than Ruckig (that would break a limit).  Over the draws: the share more than 0.1 %
    slower than Ruckig stays under 3 % (measured: docs/controller.md; ``RETARGET_DRAWS=N`` and
    ``-s`` print it for N draws)."""
    ruckig = pytest.importorskip("ruckig", reason="optional extra: pip install -e '.[ruckig]'")
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    slower, worst, failed = 0, 1.0, 0
    draws = int(os.environ.get("RETARGET_DRAWS", "400"))
    for _ in range(draws):
        lim = _limits(rng)
        state, target = _state(rng, lim), rng.uniform(-150, 150)
        prof = plan_from_state(state, target, lim)
        why = f"seed {seed}: {state} -> {target} under {lim}"
        assert prof.sample(0.0) == state, why
        assert prof.sample(prof.duration) == (target, 0.0, 0.0), why
        end = prof.sample(prof.duration * (1 - 1e-12))
        assert abs(end[0] - target) < 1e-6 and abs(end[1]) < 1e-3, (why, end)
        v, a, j = prof.peaks()
        assert v <= lim.v_max * (1 + SLACK) and a <= lim.a_max * (1 + SLACK) and j <= lim.j_max * (1 + SLACK)
        try:
            reference = _ruckig_duration(ruckig, [state], [target], [lim])
        except ruckig.RuckigError:  # Ruckig's own step 1 fails on a few states: no reference
            failed += 1
            continue
        assert prof.duration >= reference * (1 - SLACK), (why, prof.duration, reference)
        slower += prof.duration > reference * 1.001
        worst = max(worst, prof.duration / reference if reference > 0 else 1.0)
    print(
        f"seed {seed}: {slower} of {draws} draws slower than Ruckig by > 0.1 %, worst {worst:.3f}x; "
        f"Ruckig failed on {failed}"
    )
    assert failed < 0.01 * draws, f"seed {seed}: Ruckig failed on {failed} of {draws} states"
    assert slower / draws < 0.03, f"seed {seed}: {slower} of {draws} draws slower than Ruckig by > 0.1 %"


def test_two_axes_end_together() -> None:
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    together = 0
    for _ in range(200):
        lims = [_limits(rng), _limits(rng)]
        states = [_state(rng, x) for x in lims]
        targets = [rng.uniform(-150, 150), rng.uniform(-150, 150)]
        profiles = plan_synchronized_from(states, targets, lims)
        d = [p.duration for p in profiles]
        assert d[0] == pytest.approx(d[1], rel=1e-9), f"seed {seed}: durations {d}"
        for p, lim in zip(profiles, lims, strict=True):
            v, a, j = p.peaks()
            assert v <= lim.v_max * (1 + SLACK) and a <= lim.a_max * (1 + SLACK), f"seed {seed}"
        # the faster axis arrives with the slower one, not early and then waiting (a profile that
        # waits ends on a segment of zero jerk; the family's own end is a jerk ramp)
        together += all(p.segments[-1][0] != 0.0 for p in profiles)
    print(f"seed {seed}: {together} of 200 draws synchronised without a wait")
    assert together > 150, f"seed {seed}: only {together} of 200 draws synchronised without a wait"


retarget_st = st.tuples(
    st.floats(-150.0, 150.0),
    st.floats(5.0, 90.0),
    st.floats(-150.0, 150.0),
    st.floats(5.0, 90.0),
    st.floats(-150.0, 150.0),
    st.floats(5.0, 90.0),
    st.floats(0.02, 0.98),
)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONFIGS))
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(m=retarget_st)
def test_move_while_moving_continues_within_limits_to_the_new_target(name, m) -> None:
    cfg = CONFIGS[name]
    t0, r0, t1, r1, t2, r2, fraction = m
    assume(abs(t1 - t0) + abs(r1 - r0) > 1e-3)
    arm = _enabled(cfg, (t0, r0))
    arm.step(Request.MOVE, (t1, r1))
    k = max(1, round(fraction * arm.state.move_ticks))
    while arm.tick < arm.state.move_start_tick + k:
        arm.step()
    if arm.state.mode is not Mode.MOVING:
        return
    first = arm.tick
    out = arm.step(Request.MOVE, (t2, r2))
    why = f"{name}: {(t0, r0)} -> {(t1, r1)}, at {fraction:.3f} -> {(t2, r2)}"
    assert out.refused == "", (why, out.refused)
    out = _until_move_complete(arm, out)
    assert out.move_complete and arm.state.mode is Mode.IDLE, why
    cmd = np.array(arm.commands)
    assert np.allclose(cmd[-1], (t2, r2), atol=1e-9, rtol=0), (why, cmd[-1])
    v, a, j = _ratios(cmd[max(0, first - 5) :], cfg)
    assert v <= 1 + SLACK and a <= 1 + SLACK and j <= 1 + SLACK, f"{why}: ratios v {v} a {a} j {j}"


def test_a_retargeted_move_can_be_stopped_on_its_new_path() -> None:
    cfg = example_config("original")
    arm = _enabled(cfg, (0.0, 10.0))
    arm.step(Request.MOVE, (120.0, 70.0))
    for _ in range(300):
        arm.step()
    arm.step(Request.MOVE, (-50.0, 30.0))
    for _ in range(200):
        arm.step()
    req = arm.tick
    out = arm.step(Request.QUICK_STOP)
    while not out.stop_complete:
        out = arm.step()
    rest = arm.tick - 1
    _, a, j = _ratios(np.array(arm.commands)[req - 3 : rest + 3], cfg)
    assert a <= 1 + SLACK and j <= 1 + SLACK and arm.state.mode is Mode.IDLE


def test_a_move_is_refused_while_stopping() -> None:
    arm = _enabled(CONFIGS["unshaped"], (0.0, 10.0))
    arm.step(Request.MOVE, (120.0, 70.0))
    for _ in range(300):
        arm.step()
    arm.step(Request.QUICK_STOP)
    assert arm.step(Request.MOVE, (0.0, 20.0)).refused.startswith("move refused: controller is stopping")


def test_retarget_outside_the_limits_is_refused_and_the_move_goes_on() -> None:
    cfg = ccfg.from_dict(ccfg.apply_preset(base_dict(), "original"))
    arm = Arm(cfg, (0.0, 10.0))
    arm.step(Request.ENABLE)
    arm.step()
    arm.step(Request.MOVE, (120.0, 70.0))
    for _ in range(100):
        arm.step()
    out = arm.step(Request.MOVE, (0.0, 500.0))
    assert out.refused.startswith("move refused: axis R target") and arm.state.mode is Mode.MOVING
