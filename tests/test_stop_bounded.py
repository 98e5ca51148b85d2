"""A controlled stop's planning is bounded per loop tick, and its failures are rare.

The stop is planned while it runs (``controller.stop.StopRun``).  These tests count what one
step costs in path evaluations (the moves' ``sample`` and ``state`` calls, the planner's only
expensive operation) on every tick of stops requested at random instants of random moves, and
hold it to ``EVALS_PER_LOOP_TICK``: a count, not a time (wall-clock speed is `scara stops`'s).
The price of the bound is a stop that may fail (no repair had room and a clip left the path):
torque off with ``Fault.STOP_PLAN``.  Its rate is asserted over fresh draws.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
from controller_fixture import example_config, shaped_config
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_stop import Arm

from controller.faults import Fault
from controller.loop import Mode, Request
from controller.stop import EVALS_PER_LOOP_TICK

CONFIGS = {
    "unshaped": example_config("original"),
    "zvd+zv": shaped_config("zvd+zv"),
    "smoother": example_config("smoother"),
}


def _cfg(name: str, scale: tuple[float, float, float]):
    base = CONFIGS[name]
    axes = tuple(
        replace(a, v_max=a.v_max * scale[0], a_max=a.a_max * scale[1], j_max=a.j_max * scale[2])
        for a in base.axes
    )
    return replace(base, axes=axes)


def _run_stop(cfg, start, target, fraction):
    """(evaluations of every step from the request on, final mode, the latch's first cause)."""
    arm = Arm(cfg, start)
    arm.step(Request.ENABLE)
    arm.step()
    arm.step(Request.MOVE, target)
    if arm.state.mode is not Mode.MOVING:
        return None
    counter = [0]
    k = max(1, min(arm.state.move_ticks, round(fraction * arm.state.move_ticks)))
    while arm.tick < arm.state.move_start_tick + k:
        arm.step()
    for i, m in enumerate(arm.state.moves):
        _count_calls(m, counter, i == 0)
    per_step = []
    out = arm.step(Request.QUICK_STOP)
    per_step.append(counter[0])
    for _ in range(20000):
        if out.stop_complete or out.move_complete or arm.state.mode is Mode.FAULT:
            break
        counter[0] = 0
        out = arm.step()
        per_step.append(counter[0])
        counter[0] = 0
    first = arm.state.latch.first
    return per_step, arm.state.mode, first.fault if first else None


def _count_calls(move, counter: list[int], counts: bool) -> None:
    """Count ``move``'s sample/state calls in place (the loop checks the shaper's class)."""
    for name in ("sample", "state"):
        if hasattr(move, name):
            inner = getattr(move, name)

            def counted(arg, _inner=inner):
                counter[0] += counts
                return _inner(arg)

            setattr(move, name, counted)


moves_st = st.tuples(
    st.floats(-150.0, 150.0),
    st.floats(-150.0, 150.0),
    st.floats(5.0, 90.0),
    st.floats(5.0, 90.0),
    st.floats(0.0, 1.0),
)


@pytest.mark.parametrize("name", sorted(CONFIGS))
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(m=moves_st, scale=st.tuples(st.floats(0.3, 1.0), st.floats(0.3, 1.0), st.floats(0.2, 1.0)))
def test_every_tick_of_a_stop_costs_a_bounded_number_of_path_evaluations(name, m, scale) -> None:
    t0, t1, r0, r1, fraction = m
    assume(abs(t1 - t0) + abs(r1 - r0) > 1e-3)
    got = _run_stop(_cfg(name, scale), (t0, r0), (t1, r1), fraction)
    assume(got is not None)
    per_step, _, _ = got
    worst = max(per_step)
    assert worst <= EVALS_PER_LOOP_TICK, (name, m, scale, worst, per_step[:8])
    assert worst > 0 or len(per_step) <= 2, (name, m, scale, per_step[:8])  # the counter counts


def test_the_bound_is_what_a_stop_costs_at_most() -> None:
    """The bound is met, and nearly reached, on a stop mid-cruise (so it is no loose number)."""
    cfg = CONFIGS["zvd+zv"]
    per_step, mode, _ = _run_stop(cfg, (0.0, 10.0), (150.0, 80.0), 0.5)
    assert mode is Mode.IDLE
    assert EVALS_PER_LOOP_TICK // 2 <= max(per_step) <= EVALS_PER_LOOP_TICK, per_step[:8]


@pytest.mark.slow
def test_failed_stops_are_rare() -> None:
    """Stops at random instants of random moves (random limits) on the three shapers: failed
    (``Fault.STOP_PLAN``) in 9 of 900 draws when measured (1.0 %; up to 1.6 % while the planner
    was developed).  Asserted: at most 9 of 90 fresh draws (P < 1e-5 at 1.6 %)."""
    seed = int(np.random.SeedSequence().entropy % 2**32)
    rng = np.random.default_rng(seed)
    draws = int(os.environ.get("STOP_DRAWS", "90"))  # more to measure the rate (printed)
    failed = total = 0
    names = sorted(CONFIGS)
    while total < draws:
        name = names[total % len(names)]
        t0, t1 = rng.uniform(-150, 150, 2)
        r0, r1 = rng.uniform(5, 90, 2)
        scale = (rng.uniform(0.3, 1), rng.uniform(0.3, 1), rng.uniform(0.2, 1))
        got = _run_stop(_cfg(name, scale), (t0, r0), (t1, r1), rng.uniform())
        if got is None:
            continue
        total += 1
        _, mode, first = got
        if mode is Mode.FAULT:
            assert first is Fault.STOP_PLAN, (seed, first)
            failed += 1
    print(f"failed stops: {failed} of {total} ({failed / total:.2%}), seed {seed}")
    assert failed <= 9 * total / 90, f"seed {seed}: {failed} of {total} stops failed"
