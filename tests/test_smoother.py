"""The paper's acceleration smoother: unit DC gain, closed-form step response, exact landing."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.config import PAPER_LANDING_S, PAPER_TAU_S
from controller.shaping import (
    AccelerationSmoother,
    SmootherParams,
    Unshaped,
    iir_filter,
    iir_step_response,
    plan_smoothed,
)
from controller.trajectory import AxisLimits, plan_scurve

T = 1e-3
P = math.exp(-T / PAPER_TAU_S)
PARAMS = SmootherParams(PAPER_TAU_S, PAPER_LANDING_S)


def test_unit_dc_gain():
    out = iir_filter([3.7] * 2000, P)
    assert abs(out[-1] - 3.7) < 1e-12
    # The paper's printed z/(z-p) has DC gain 1/(1-p): ours is that times (1-p).
    assert abs(1 / (1 - P) - 50.50) < 0.01


def test_step_response_matches_closed_form():
    out = iir_filter([1.0] * 300, P)
    ref = iir_step_response(P, 300)
    assert max(abs(a - b) for a, b in zip(out, ref, strict=True)) < 1e-12
    # 63.2 % of the step after tau.
    k = round(PAPER_TAU_S / T)
    assert abs(out[k - 1] - (1 - math.exp(-1))) < 1e-12


def test_standard_like_move_lands_exactly_after_landing_time():
    prof = plan_scurve(0.0, 157.0, AxisLimits(200.0, 2500.0, 50000.0))
    raw = Unshaped(prof, T)
    sm = AccelerationSmoother(prof, T, PARAMS)
    assert sm.ticks - raw.ticks == round(PAPER_LANDING_S / T)
    assert sm.sample(sm.ticks) == (157.0, 0.0, 0.0)
    assert sm.sample(sm.ticks + 100) == (157.0, 0.0, 0.0)
    # The truncated kernel lands on target with only rounding error before the final snap;
    # the last step is tiny (the kernel's last tap times the S-curve's last-tick velocity).
    assert abs(sm.landing_residual[0]) < 1e-9 and abs(sm.landing_residual[1]) < 1e-3
    # The command is continuous at landing: the last step is tiny.
    x_prev, v_prev, a_prev = sm.sample(sm.ticks - 1)
    assert abs(x_prev - 157.0) < 1e-6 and abs(v_prev) < 1e-2
    # And it is really smoothed: the acceleration differs from the raw S-curve's.
    k = round(0.03 / T)  # in the first jerk phase, where the smoother lags
    assert abs(sm.sample(k)[2] - raw.sample(k)[2]) > 1.0


def test_smoothed_velocity_integrates_acceleration():
    prof = plan_scurve(0.0, 50.0, AxisLimits(150.0, 2000.0, 40000.0))
    sm = AccelerationSmoother(prof, T, PARAMS)
    for k in range(1, sm.ticks):
        x0, v0, _ = sm.sample(k - 1)
        x1, v1, a1 = sm.sample(k)
        assert abs(v1 - (v0 + T * a1)) < 1e-9
        assert abs(x1 - (x0 + T * v1)) < 1e-9


@settings(max_examples=60, deadline=None)
@given(
    d=st.floats(0.05, 500.0),
    sign=st.sampled_from([-1.0, 1.0]),
    v=st.floats(10.0, 500.0),
    a=st.floats(100.0, 1e4),
    j=st.floats(1e3, 1e6),
)
def test_smoothed_moves_respect_limits_and_land(d, sign, v, a, j):
    lim = AxisLimits(v, a, j)
    (m,) = plan_smoothed([1.0], [1.0 + sign * d], [lim], T, PARAMS)
    assert m.sample(m.ticks) == (1.0 + sign * d, 0.0, 0.0)
    # A convex combination of the S-curve's samples stays within its limits (the finite
    # differences that measure acceleration and jerk add rounding, hence the tolerance).
    tol = 1 + 1e-6
    assert m.peak_velocity <= v * tol
    assert m.peak_acceleration <= a * tol
    assert m.peak_jerk <= j * tol


# --- the paper's IIR, untruncated, with the landing rule -------------------------------------


def _iir(tol: float, speed: float) -> SmootherParams:
    return SmootherParams(PAPER_TAU_S, PAPER_LANDING_S, "iir", tol, speed)


def test_iir_is_the_printed_filter_until_it_lands():
    prof = plan_scurve(0.0, 157.0, AxisLimits(200.0, 2500.0, 50000.0))
    raw = Unshaped(prof, T)
    sm = AccelerationSmoother(prof, T, _iir(1e-3, 0.1))
    n = sm.ticks
    u = [0.0] + [
        (raw.sample(k)[0] - 2 * raw.sample(k - 1)[0] + (raw.sample(k - 2)[0] if k >= 2 else 0.0)) / T**2
        for k in range(1, n)
    ]
    ref = iir_filter(u, P)
    assert max(abs(sm.sample(k)[2] - ref[k]) for k in range(1, n)) < 1e-6
    # Not truncated: it is still far from the target when the S-curve ends.
    assert 157.0 - sm.sample(raw.ticks)[0] > 1.0
    assert sm.raw_ticks == raw.ticks and sm.ticks > raw.ticks + 100


@settings(max_examples=40, deadline=None)
@given(
    d=st.floats(0.05, 300.0),
    sign=st.sampled_from([-1.0, 1.0]),
    v=st.floats(10.0, 500.0),
    a=st.floats(100.0, 1e4),
    j=st.floats(1e3, 1e6),
    tol=st.floats(1e-4, 0.5),
    speed=st.floats(1e-3, 50.0),
)
def test_iir_lands_by_the_rule_and_respects_limits(d, sign, v, a, j, tol, speed):
    lim = AxisLimits(v, a, j)
    target = 1.0 + sign * d
    (m,) = plan_smoothed([1.0], [target], [lim], T, _iir(tol, speed))
    # Landing: at the landing tick the rule holds (before the snap) and the command is target.
    assert m.sample(m.ticks) == (target, 0.0, 0.0)
    dx, dv = m.landing_residual
    assert abs(dx) <= tol and abs(dv) < speed
    # ... and not one tick earlier (after the S-curve's end).
    if m.ticks - 1 >= m.raw_ticks:
        x1, v1, _ = m.sample(m.ticks - 1)
        assert abs(x1 - target) > tol or abs(v1) >= speed
    assert m.ticks >= m.raw_ticks
    # Limits: a convex combination of past accelerations (velocity: the unit-gain filter of a
    # monotone-bounded profile) stays within the S-curve's.
    tol_lim = 1 + 1e-6
    assert m.peak_acceleration <= a * tol_lim
    assert m.peak_velocity <= v * tol_lim
    assert m.peak_jerk <= j * tol_lim


def test_iir_needs_a_landing_rule():
    with pytest.raises(ValueError, match="landing"):
        SmootherParams(PAPER_TAU_S, PAPER_LANDING_S, "iir", 0.0, 1.0)
    with pytest.raises(ValueError, match="form"):
        SmootherParams(PAPER_TAU_S, PAPER_LANDING_S, "fir", 1.0, 1.0)
