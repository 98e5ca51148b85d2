"""Edges of the trajectory and the shaped move (issue 19: the controller survivors of `scara
bench mutation`'s seed-24 sample, docs/benchmarks.md)."""

from __future__ import annotations

import math

import pytest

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
