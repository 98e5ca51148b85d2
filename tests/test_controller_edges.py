"""Edges of the trajectory and the shaped move (issue 19: the controller survivors of `scara
bench mutation`'s seed-24 sample, docs/benchmarks.md)."""

from __future__ import annotations

import math

import pytest
from controller_fixture import base_dict

from controller import config as ccfg
from controller.shaping import Impulses, InputShaped, design_shaper
from controller.trajectory import AxisLimits, plan_scurve


@pytest.mark.parametrize("period_s", [1e-3, 2e-3, 5e-3, 1e-2])
def test_a_move_ending_on_a_tick_completes_on_that_tick(period_s: float) -> None:
    # v = a = j = 1 over 3 rad: jerk phases of 1 s, accelerate 2 s (1 rad), cruise 1 s, decelerate
    # 2 s: exactly 5 s, a whole number of ticks. It completes at that tick, not one later.
    prof = plan_scurve(0.0, 3.0, AxisLimits(1.0, 1.0, 1.0))
    assert prof.duration == 5.0
    m = InputShaped(prof, period_s, Impulses((0.0,), (1.0,)))
    assert m.ticks == round(5.0 / period_s), (m.ticks, period_s)
    assert m.sample(m.ticks) == (3.0, 0.0, 0.0) and m.sample(m.ticks - 1)[0] < 3.0


def test_a_shaped_move_completes_at_the_first_tick_after_its_end() -> None:
    prof = plan_scurve(0.0, 3.0, AxisLimits(1.0, 1.0, 1.0))
    imp = design_shaper("zv", 7.3, 0.02)
    m = InputShaped(prof, 1e-3, imp)
    end = prof.duration + imp.duration_s
    assert (m.ticks - 1) * 1e-3 < end <= m.ticks * 1e-3 + 1e-12, (m.ticks, end)


@pytest.mark.parametrize("v_max", [1e-300, 1e-250])
def test_a_move_too_long_to_time_is_refused(v_max: float) -> None:
    # a finite distance whose cruise time overflows: the last boundary time is infinite
    with pytest.raises(ValueError, match="too long"):
        plan_scurve(0.0, 1e308, AxisLimits(v_max, 1.0, 1.0))
    assert math.isfinite(plan_scurve(0.0, 1e3, AxisLimits(v_max * 1e300, 1.0, 1.0)).duration)


@pytest.mark.parametrize("method", ["zv", "zvd", "ei"])
@pytest.mark.parametrize("distance", [3.0, 2.2345])
def test_a_shaped_moves_raw_ticks_are_where_its_s_curve_ends(method: str, distance: float) -> None:
    """``raw_ticks``: the tick at which the unshaped S-curve ends (module docstring), the first
    tick at or after its duration; exactly duration / T when that is whole (3 rad: 5 s)."""
    prof = plan_scurve(0.0, distance, AxisLimits(1.0, 1.0, 1.0))
    m = InputShaped(prof, 1e-3, design_shaper(method, 7.3, 0.02))
    assert (m.raw_ticks - 1) * 1e-3 < prof.duration <= m.raw_ticks * 1e-3 + 1e-12, (
        m.raw_ticks,
        prof.duration,
    )
    if distance == 3.0:
        assert m.raw_ticks == 5000
    assert m.raw_ticks < m.ticks


@pytest.mark.parametrize("form", ["truncated", "iir"])
def test_a_smoothed_moves_peak_jerk_is_its_largest_acceleration_step_per_tick(form: str) -> None:
    """``peak_jerk`` against the move's own sampled accelerations: the largest change from one
    tick to the next, divided by the period (rad/s^3), within the S-curve's jerk limit."""
    from controller.config import PAPER_LANDING_S, PAPER_TAU_S
    from controller.shaping import AccelerationSmoother, SmootherParams

    limits = AxisLimits(200.0, 2500.0, 50000.0)
    period = 1e-3
    params = SmootherParams(PAPER_TAU_S, PAPER_LANDING_S, form, *((1e-3, 0.1) if form == "iir" else ()))
    m = AccelerationSmoother(plan_scurve(0.0, 157.0, limits), period, params)
    acc = [m.sample(k)[2] for k in range(m.ticks + 2)]
    want = max(abs(b - a) for a, b in zip(acc, acc[1:], strict=False)) / period
    assert want > 1000.0  # the move has jerk
    assert m.peak_jerk == pytest.approx(want, rel=1e-9), (form, m.peak_jerk, want)
    assert m.peak_jerk <= limits.j_max * (1 + 1e-9), (form, m.peak_jerk)


def test_profiles_are_equal_by_their_definition_not_their_lookups() -> None:
    """Two plans of the same move are equal, whatever was read from either (the derived lookup
    tables and peaks are no part of a profile's identity; being functions of it, comparing them
    too would change nothing: trajectory.py:98's mutant is equivalent); another move is not."""
    a, b = plan_scurve(0.0, 3.0, AxisLimits(1.0, 1.0, 1.0)), plan_scurve(0.0, 3.0, AxisLimits(1.0, 1.0, 1.0))
    assert (
        a.peak_acceleration == pytest.approx(1.0)
        and a == b
        and hash(a.boundary_times) == hash(b.boundary_times)
    )
    assert a != plan_scurve(0.0, 3.5, AxisLimits(1.0, 1.0, 1.0))


@pytest.mark.parametrize("extra", [-1, 1])
def test_a_profile_with_a_boundary_too_many_or_too_few_is_refused(extra: int) -> None:
    import dataclasses

    p = plan_scurve(0.0, 3.0, AxisLimits(1.0, 1.0, 1.0))
    times = p.boundary_times[:-1] + (p.duration,) * (1 + extra) if extra > 0 else p.boundary_times[1:]
    with pytest.raises(ValueError, match="boundary times and states"):
        dataclasses.replace(p, boundary_times=times)
    states = p.boundary_states + p.boundary_states[-1:] if extra > 0 else p.boundary_states[1:]
    with pytest.raises(ValueError, match="boundary times and states"):
        dataclasses.replace(p, boundary_states=states)


def test_a_shaper_without_a_schedule_is_refused() -> None:
    """A mode-based shaper needs the modes at each R angle; none given is a configuration error
    naming the method (a survivor of ``scara bench mutation`` seed 1980388997, config.py:397)."""
    d = ccfg.apply_preset(base_dict(), "original")
    d["shaper"] = {"method": "zv"}
    with pytest.raises(ccfg.ConfigError, match="'zv' needs a schedule"):
        ccfg.from_dict(d)
