"""The paper's acceleration smoother: unit DC gain, closed-form step response, exact landing."""

import math
import os
import secrets
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.config import PAPER_LANDING_S, PAPER_TAU_S
from controller.retarget import Chained, plan_synchronized_from
from controller.shaping import (
    AccelerationSmoother,
    SmootherParams,
    Unshaped,
    iir_filter,
    iir_step_response,
    plan_smoothed,
)
from controller.trajectory import AxisLimits, plan_scurve, time_scaled

T = 1e-3
P = math.exp(-T / PAPER_TAU_S)
PARAMS = SmootherParams(PAPER_TAU_S, PAPER_LANDING_S)


@pytest.fixture
def seed() -> int:
    """A fresh seed per test (``SEED=<n>`` replays one), in every assertion message; the
    per-draw failure rates are in docs/testing.md (tests/draw_rates.py)."""
    drawn = int(os.environ.get("SEED", secrets.randbits(32)))
    print(f"seed {drawn} (replay: SEED={drawn})", file=sys.__stderr__)
    return drawn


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


# --- the IIR's landing tick in closed form, against the search it replaced ----------------------


def _searched_landing(profile, period: float, params: SmootherParams) -> tuple[int, float, float]:
    """The search the closed form replaced (controller/shaping.py before s6-17s): the recursion
    run tick by tick from rest to the first tick at or after the S-curve's end within the rule.
    (landing tick, position error and speed there before the snap)."""
    raw = Unshaped(profile, period)
    p = math.exp(-period / params.tau_s)
    x, v, a = profile.start, 0.0, 0.0
    r2 = r1 = profile.start
    k = 0
    while True:
        k += 1
        r0 = raw.sample(k)[0]
        a = p * a + (1.0 - p) * (r0 - 2.0 * r1 + r2) / period**2
        v += period * a
        x += period * v
        r2, r1 = r1, r0
        if k >= raw.ticks and abs(x - profile.target) <= params.landing_tol and abs(v) < params.landing_speed:
            return k, x - profile.target, v


#: Counts per motor radian of both simulated robots (the landing rule is set in counts).
COUNTS_PER_RAD = 4000 / (2 * math.pi)


def _draw_iir_move(rng):
    """A random move and landing rule: v, a, j over the axes' range, 0.05-5 counts, 20-1000
    counts/s, tau 10-200 ms, a 1, 2 or 10 ms tick; a third of the moves slowed (time-scaled)."""
    period = float(rng.choice([1e-3, 1e-3, 2e-3, 1e-2]))
    lim = AxisLimits(rng.uniform(20, 300), rng.uniform(300, 5000), rng.uniform(5e3, 1e5))
    start = rng.uniform(-100, 100)
    prof = plan_scurve(start, start + rng.choice([-1, 1]) * 10 ** rng.uniform(-3, 2.3), lim)
    if rng.random() < 1 / 3:
        prof = time_scaled(prof, prof.duration * rng.uniform(1, 3))
    tol = 10 ** rng.uniform(math.log10(0.05), math.log10(5)) / COUNTS_PER_RAD
    speed = 10 ** rng.uniform(math.log10(20), 3) / COUNTS_PER_RAD
    return prof, period, SmootherParams(rng.uniform(0.01, 0.2), PAPER_LANDING_S, "iir", tol, speed), lim


def test_iir_landing_in_closed_form_is_the_searched_one(seed):
    """The closed-form landing tick (no recursion at planning) is the tick the old search found,
    on random moves and rules, and the recursion's state there is the same to 1e-9 rad (it is
    the same recursion, run on-line). Measured: 0 ticks apart in 4000 moves and 4000 retargets
    (an exploratory script against the old module); the ticks differ only where the rule is
    finer than the recursion's own rounding (4 of 6000 moves, each with a tolerance under 6.5e-6
    rad, 0.004 counts, and 5e4-1e6 ticks: docs/controller.md)."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        prof, period, params, _ = _draw_iir_move(rng)
        sm = AccelerationSmoother(prof, period, params)
        if sm.raw_ticks == 0:
            continue
        k, dx, dv = _searched_landing(prof, period, params)
        assert sm.ticks == k, f"seed {seed}: landing tick {sm.ticks}, the search's {k} ({params})"
        assert sm.sample(sm.ticks) == (prof.target, 0.0, 0.0)
        got_dx, got_dv = sm.landing_residual
        why = f"seed {seed}: {sm.landing_residual} against {dx, dv}"
        assert abs(got_dx - dx) < 1e-9 and abs(got_dv - dv) < 1e-9, why


@pytest.mark.parametrize("form", ["iir", "truncated"])
def test_a_retargeted_smoother_continues_its_move(seed, form):
    """A retarget resumes the move's recursion at its tick (``resume``) instead of running it
    again from the start: the same command, tick for tick, as the smoother run from the start on
    the chained profile, and the same landing tick (the IIR: the search's).  After the old move's
    landing the run from the start takes up the unsnapped filter again, and so does the resumed
    IIR (``_unsnapped``); the truncated FIR resumes at rest on its target, so one or two ticks
    after its landing v and a differ by the last taps' (positions within 1e-9 rad)."""
    rng = np.random.default_rng(seed)
    for _ in range(30):
        prof, period, params, lim = _draw_iir_move(rng)
        if form == "truncated":
            params = SmootherParams(params.tau_s, rng.uniform(0.0, 0.06))
        first = AccelerationSmoother(prof, period, params)
        if first.ticks < 2:
            continue
        k = int(rng.integers(1, first.ticks + 30))
        if rng.random() < 0.2:  # at the landing tick or the one after (the snap's ticks)
            k = first.ticks + int(rng.integers(0, 2))
        for i in range(k):  # the loop has sampled every tick before the retarget's
            first.sample(i)
        t = k * period
        new = plan_synchronized_from([prof.sample(t)], [rng.uniform(-100, 100)], [lim])[0]
        chained = Chained(prof, t, new)
        resumed = AccelerationSmoother(chained, period, params, resume=(first, k))
        again = AccelerationSmoother(chained, period, params)
        landed = k >= first.ticks
        assert resumed.ticks == again.ticks, f"seed {seed}: {resumed.ticks} {again.ticks} (k {k})"
        if form == "iir" and resumed.ticks > k:
            assert resumed.ticks == _searched_landing(chained, period, params)[0], f"seed {seed}"
        ticks = range(k, resumed.ticks + 2)
        if landed and form == "truncated":  # v and a: the snap's jump, which the FIR undoes
            worst = max(abs(resumed.sample(i)[0] - again.sample(i)[0]) for i in ticks)
        else:
            pairs = (zip(resumed.sample(i), again.sample(i), strict=True) for i in ticks)
            worst = max(max(abs(p - q) for p, q in pair) for pair in pairs)
        assert worst <= 1e-9, f"seed {seed}: {worst} (k {k}, landed {landed}, {form})"
        assert [resumed.sample(i) for i in range(k)] == [first.sample(i) for i in range(k)]
