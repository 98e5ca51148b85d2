"""The work of the tick that asks for a move or a retarget, counted (not timed: docs/controller.md,
"Planning inside the tick", has the wall-clock figures from ``scara bench tick``).

A rest-to-rest move is closed form: one S-curve per axis and one shaper design, whatever the move.
A retarget searches roots (``controller.retarget._boundary``): its work is bounded by the searches'
cap, and the measured counts over random states are printed against that bound.
"""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from test_retarget import _limits, _state

import controller.loop as loop
import controller.retarget as retarget
from controller import config as ccfg
from controller.trajectory import AxisLimits
from sim_backend.physics.robots import ROBOT1
from tools.runners.standard import base_config

#: Velocity changes one axis's retarget may evaluate: ``_fastest`` once (two trial peaks of two
#: each, then a root search of two per step, then the profile's two) and ``_with_duration`` (a
#: root search of two per step), each search capped at ``BISECT_STEPS`` steps.
PER_AXIS_BOUND = (4 + 2 * retarget.BISECT_STEPS + 2) + 2 * retarget.BISECT_STEPS


def _counting(monkeypatch, module, name):
    calls = [0]
    real = getattr(module, name)

    def counted(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_retarget_does_bounded_work(monkeypatch):
    calls = _counting(monkeypatch, retarget, "_velocity_change")
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    counts = []
    for _ in range(500):
        lims = [_limits(rng), _limits(rng)]
        states = [_state(rng, x) for x in lims]
        targets = [rng.uniform(-150, 150), rng.uniform(-150, 150)]
        calls[0] = 0
        retarget.plan_synchronized_from(states, targets, lims)
        counts.append(calls[0])
    c = np.array(counts)
    print(f"seed {seed}: velocity changes per two-axis retarget p50 {np.median(c):.0f}, max {c.max()}")
    assert c.max() <= 2 * PER_AXIS_BOUND, f"seed {seed}: {c.max()} > {2 * PER_AXIS_BOUND}"
    # the search ends at rounding long before its cap: within two bisections to a double's 64 bits
    # per axis (measured at most 235 in 3000 draws), and the regula falsi's median is under the
    # plain bisection's (53 against 115 measured: docs/controller.md)
    assert c.max() <= 2 * (6 + 2 * 2 * 64), f"seed {seed}: {c.max()}"
    assert np.median(c) <= 80, f"seed {seed}: median {np.median(c)}"


def test_planning_a_move_is_closed_form(monkeypatch):
    """Whatever the move and shaper: one S-curve per axis, no profile evaluated at planning."""
    scurves = _counting(monkeypatch, loop, "plan_synchronized")
    import controller.trajectory as trajectory

    samples = _counting(monkeypatch, trajectory.SCurve, "sample")
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    for method in ("none", "zvd+zvd", "ei2+ei2", "kernel"):
        d = ccfg.apply_preset(base_config(ROBOT1), "original")
        sched = {"schedule_r_rad": [0.0, 100.0], "schedule_f1_hz": [17.0, 18.0], "schedule_z1": [0.03, 0.03]}
        sched |= {"schedule_f2_hz": [31.0, 32.0], "schedule_z2": [0.06, 0.06]}
        if method == "kernel":
            sched |= {"kernel_times_s": [0.0, 0.02, 0.05], "kernel_amplitudes": [0.25, 0.5, 0.25]}
        d["shaper"] = {"method": method, **sched}
        cfg = ccfg.from_dict(d)
        for _ in range(20):
            scurves[0] = samples[0] = 0
            starts = [rng.uniform(-100, 100), rng.uniform(10, 90)]
            targets = (rng.uniform(-100, 100), rng.uniform(10, 90))
            lims = [AxisLimits(rng.uniform(50, 300), rng.uniform(500, 5000), rng.uniform(1e4, 1e5))] * 2
            loop.plan_move(cfg, starts, targets, lims)
            assert (scurves[0], samples[0]) == (1, 0), f"seed {seed}: {method} {scurves[0]} {samples[0]}"


def _smoothed_config(form: str) -> ccfg.ControllerConfig:
    d = ccfg.apply_preset(base_config(ROBOT1), "smoother_pid", form)
    return ccfg.from_dict(d)


def _random_point(rng, cfg):
    return tuple(rng.uniform(a.min_rad + 0.1 * (a.max_rad - a.min_rad), a.max_rad) for a in cfg.axes)


def test_planning_an_iir_smoothed_move_is_closed_form(monkeypatch):
    """The paper's IIR smoother finds its landing tick without running its recursion: no tick of
    the smoothed command is computed at planning (the search it replaced computed every tick to
    the landing: 1286 in a move of this test run on the old code), and the S-curve is sampled
    once per constant-jerk piece at most (``controller.shaping._geometric_sum``)."""
    import controller.shaping as shaping
    import controller.trajectory as trajectory

    steps = _counting(monkeypatch, shaping.AccelerationSmoother, "_advance")
    samples = _counting(monkeypatch, trajectory.SCurve, "sample")
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    cfg = _smoothed_config("iir")
    for _ in range(50):
        steps[0] = samples[0] = 0
        start, target = _random_point(rng, cfg), _random_point(rng, cfg)
        moves = loop.plan_move(cfg, list(start), target)
        [m.sample(0) for m in moves]  # the accepting tick's command
        assert steps[0] == 0, f"seed {seed}: {steps[0]} recursion steps at planning"
        assert samples[0] <= 2 * trajectory.SEGMENT_COUNT, f"seed {seed}: {samples[0]} S-curve samples"
        assert all(m.ticks >= m.raw_ticks for m in moves), f"seed {seed}"


@pytest.mark.parametrize("form", ["iir", "truncated"])
def test_a_smoothed_retarget_resumes_its_move(monkeypatch, form):
    """The tick that retargets a smoothed move: the recursion resumes at the move's state
    (``AccelerationSmoother(..., resume=(move, k))``), so the tick computes at most one tick of
    the old command (the retarget's own) and samples the raw profiles a bounded number of
    times, wherever in the move it comes (before, the smoother ran again from the start: k
    ticks, and for the IIR every tick to the new landing)."""
    import controller.shaping as shaping

    steps = _counting(monkeypatch, shaping.AccelerationSmoother, "_advance")
    raw = [_counting(monkeypatch, retarget.JerkProfile, "sample")]
    import controller.trajectory as trajectory

    raw.append(_counting(monkeypatch, trajectory.SCurve, "sample"))
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    cfg = _smoothed_config(form)
    worst = 0
    for _ in range(30):
        start, target, other = (_random_point(rng, cfg) for _ in range(3))
        moves = loop.plan_move(cfg, list(start), target)
        k = int(rng.integers(1, max(m.ticks for m in moves) + 20))
        for i in range(k):  # the loop sampled every tick before the retarget's
            [m.sample(i) for m in moves]
        steps[0] = raw[0][0] = raw[1][0] = 0
        new = loop.retarget_moves(cfg, moves, k, other, loop.move_limits(cfg, target))
        [m.sample(k) for m in new]
        assert steps[0] <= len(moves), f"seed {seed}: {steps[0]} recursion steps (k {k})"
        worst = max(worst, raw[0][0] + raw[1][0])
        # per axis: the retarget's state, two raw positions, the old move's tick k, one per
        # constant-jerk piece of the new profile (at most 7 segments) and the chain's junction
        assert raw[0][0] + raw[1][0] <= len(moves) * (1 + 2 + 1 + 8), f"seed {seed}: {raw} (k {k})"
    print(f"seed {seed}: at most {worst} raw samples in a two-axis smoothed retarget ({form})")
