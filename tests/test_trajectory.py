"""Invariants of the S-curve generator over random moves (Ruckig-style), and closed forms.

Tolerances: limits are checked at 1e-9 relative (the module's REL_TOL).  Continuity and
monotonicity allow for the floating-point resolution of the inputs: a few ulps of position,
and the motion over a few ulps of the clock (a move of 1e6 s cannot resolve its time finer
than ~1e-10 s).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.trajectory import (
    REL_TOL,
    AxisLimits,
    SCurve,
    plan_scurve,
    plan_synchronized,
    time_scaled,
)

SLACK = 1.0 + REL_TOL
DENSE_SAMPLES = 2000


def log_uniform(lo_exp: float, hi_exp: float) -> st.SearchStrategy[float]:
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0**e)


limits_st = st.builds(AxisLimits, v_max=log_uniform(-2, 3), a_max=log_uniform(-1, 5), j_max=log_uniform(0, 7))
distance_st = st.tuples(st.sampled_from([1.0, -1.0]), log_uniform(-6, 4)).map(lambda sd: sd[0] * sd[1])
start_st = st.one_of(st.just(0.0), st.floats(-1e3, 1e3))


def boundary_times_around(profile: SCurve) -> list[float]:
    """Every segment boundary and the neighbouring floats on either side."""
    times = []
    for t in profile.boundary_times:
        times += [math.nextafter(t, -math.inf), t, math.nextafter(t, math.inf)]
    return times


def dense_times(profile: SCurve) -> list[float]:
    grid = np.linspace(0.0, profile.duration, DENSE_SAMPLES).tolist()
    return sorted(set(grid + boundary_times_around(profile)))


def tolerances(profile: SCurve, limits: AxisLimits) -> tuple[float, float, float]:
    """(x, v, a) slack for comparing samples that should agree: rounding of the values plus
    the motion over a few ulps of the clock."""
    dt = 4.0 * math.ulp(profile.duration)
    scale_x = max(abs(profile.start), abs(profile.target), abs(profile.target - profile.start))
    return (
        limits.v_max * dt + 16.0 * math.ulp(scale_x),
        limits.a_max * dt + 16.0 * math.ulp(limits.v_max),
        limits.j_max * dt + 16.0 * math.ulp(limits.a_max),
    )


def assert_within_limits(profile: SCurve, limits: AxisLimits, times: list[float]) -> None:
    for t in times:
        _, v, a = profile.sample(t)
        assert abs(v) <= limits.v_max * SLACK, (t, v)
        assert abs(a) <= limits.a_max * SLACK, (t, a)
        assert abs(profile.jerk(t)) <= limits.j_max * SLACK, t
    assert profile.peak_velocity <= limits.v_max * SLACK
    assert profile.peak_acceleration <= limits.a_max * SLACK


def assert_lands_exactly(profile: SCurve) -> None:
    assert profile.sample(profile.duration) == (profile.target, 0.0, 0.0)
    for t in (math.nextafter(profile.duration, math.inf), profile.duration + 1.0, 1e300):
        assert profile.sample(t) == (profile.target, 0.0, 0.0)
        assert profile.jerk(t) == 0.0
    for t in (0.0, -1e-9, -1.0):
        assert profile.sample(t) == (profile.start, 0.0, 0.0)


def reference_duration(distance: float, limits: AxisLimits) -> float:
    """Minimum time found by bisection on the peak velocity, not from the closed forms.

    Reaching peak velocity w from rest and stopping again time-optimally takes 2*T_a(w), with
    T_a = w/A + A/J if a_max is reached (w >= A^2/J) and 2*sqrt(w/J) otherwise, and covers
    w*T_a; the fastest move uses the largest w <= v_max that fits, cruising if w = v_max.
    """
    v_max, a_max, j_max = limits.v_max, limits.a_max, limits.j_max

    def ramp_time(w: float) -> float:
        return w / a_max + a_max / j_max if w * j_max >= a_max**2 else 2.0 * math.sqrt(w / j_max)

    if v_max * ramp_time(v_max) <= distance:
        return distance / v_max + ramp_time(v_max)
    lo, hi = 0.0, v_max
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * ramp_time(mid) <= distance else (lo, mid)
    return 2.0 * ramp_time(lo)


@settings(max_examples=150, deadline=None)
@given(start=start_st, distance=distance_st, limits=limits_st)
def test_random_moves_keep_invariants(start: float, distance: float, limits: AxisLimits) -> None:
    target = start + distance
    profile = plan_scurve(start, target, limits)
    times = dense_times(profile)
    tol_x, tol_v, tol_a = tolerances(profile, limits)

    assert_within_limits(profile, limits, times)
    assert_lands_exactly(profile)

    # Monotone in the move direction, and never past the target.
    sign = math.copysign(1.0, target - start)
    xs = [profile.sample(t)[0] for t in times]
    assert all(sign * (b - a) >= -tol_x for a, b in zip(xs, xs[1:], strict=False))
    assert all(sign * (x - target) <= 0.0 for x in xs)

    # Continuity of x, v, a: left and right limits at every boundary agree.
    for t in profile.boundary_times:
        left = profile.sample(math.nextafter(t, -math.inf))
        right = profile.sample(math.nextafter(t, math.inf))
        for lhs, rhs, tol in zip(left, right, (tol_x, tol_v, tol_a), strict=True):
            assert abs(lhs - rhs) <= tol, (t, left, right)

    # Time-optimal: at least one limit is active, and the duration matches an independent
    # bisection and the lower bounds of each limit taken alone.
    d = abs(target - start)
    pure_jerk = 4.0 * math.cbrt(d / (2.0 * limits.j_max))
    assert (
        math.isclose(profile.peak_velocity, limits.v_max, rel_tol=REL_TOL)
        or math.isclose(profile.peak_acceleration, limits.a_max, rel_tol=REL_TOL)
        or math.isclose(profile.duration, pure_jerk, rel_tol=REL_TOL)
    )
    assert math.isclose(profile.duration, reference_duration(d, limits), rel_tol=1e-9)
    lower_bound = max(d / limits.v_max, 2.0 * math.sqrt(d / limits.a_max), pure_jerk)
    assert profile.duration >= lower_bound * (1.0 - 1e-12)


@settings(max_examples=60, deadline=None)
@given(distance=distance_st, limits=limits_st)
def test_integrals_reproduce_position_and_velocity(distance: float, limits: AxisLimits) -> None:
    """Cumulative trapezoid of v gives x and of a gives v, on a grid of 256 steps per segment:
    a is linear within a segment (trapezoid exact up to rounding) and the error on x is
    bounded by sum over jerk segments of h^2/12 * |v''| * length = h^2/12 * j_max * length."""
    profile = plan_scurve(0.0, distance, limits)
    edges = profile.boundary_times
    pieces = [np.linspace(t0, t1, 257) for t0, t1 in zip(edges, edges[1:], strict=False)]
    t = np.unique(np.concatenate(pieces))
    samples = np.array([profile.sample(ti) for ti in t])
    jerks = np.array([profile.jerk(ti) for ti in t[:-1]])
    x, v, a = samples.T
    h = np.diff(t)
    x_int = np.concatenate([[0.0], np.cumsum(0.5 * h * (v[1:] + v[:-1]))])
    v_int = np.concatenate([[0.0], np.cumsum(0.5 * h * (a[1:] + a[:-1]))])
    a_int = np.concatenate([[0.0], np.cumsum(h * jerks)])  # jerk is constant between nodes

    lengths = np.diff(edges)
    bound_x = np.sum((lengths / 256) ** 2 / 12.0 * np.abs(profile.jerks) * lengths)
    # Rounding: each sample may be off by its tolerance (which includes the motion over a few
    # ulps of the clock), weighted by the step it enters the sum with.
    tol_x, tol_v, tol_a = tolerances(profile, limits)
    T = profile.duration
    assert np.all(np.abs(x_int - x) <= 1.01 * bound_x + T * tol_v + len(t) * tol_x)
    assert np.all(np.abs(v_int - v) <= T * tol_a + len(t) * tol_v)
    assert np.all(np.abs(a_int - a) <= len(t) * tol_a)
    assert bound_x <= 1e-5 * abs(distance)  # the bound is tight enough to catch a wrong x


@settings(max_examples=60, deadline=None)
@given(
    moves=st.lists(st.tuples(start_st, distance_st, limits_st), min_size=1, max_size=4),
    zero_axis=st.booleans(),
)
def test_synchronized_axes_finish_together(
    moves: list[tuple[float, float, AxisLimits]], zero_axis: bool
) -> None:
    starts = [s for s, _, _ in moves]
    targets = [s + d for s, d, _ in moves]
    limits = [lim for _, _, lim in moves]
    if zero_axis:
        starts.append(5.0)
        targets.append(5.0)
        limits.append(AxisLimits(1.0, 1.0, 1.0))
    profiles = plan_synchronized(starts, targets, limits)
    fastest = [plan_scurve(s, g, lim) for s, g, lim in zip(starts, targets, limits, strict=True)]
    duration = max(p.duration for p in fastest)

    assert len(profiles) == len(starts)
    assert {p.duration for p in profiles} == {duration}
    assert any(p == f for p, f in zip(profiles, fastest, strict=True))  # slowest unchanged
    for profile, lim, target in zip(profiles, limits, targets, strict=True):
        assert profile.target == target
        assert_lands_exactly(profile)
        grid = np.linspace(0.0, duration, 300).tolist() + boundary_times_around(profile)
        assert_within_limits(profile, lim, grid)


@settings(max_examples=60, deadline=None)
@given(distance=distance_st, limits=limits_st, stretch=st.floats(1.0, 1e3))
def test_time_scaled_is_the_same_path_slower(distance: float, limits: AxisLimits, stretch: float) -> None:
    profile = plan_scurve(1.5, 1.5 + distance, limits)
    slow = time_scaled(profile, profile.duration * stretch)
    lam = profile.duration / slow.duration

    assert slow.duration == profile.duration * stretch
    assert_lands_exactly(slow)
    assert_within_limits(slow, limits, dense_times(slow))
    assert math.isclose(slow.peak_velocity, lam * profile.peak_velocity, rel_tol=1e-12)
    assert math.isclose(slow.peak_acceleration, lam**2 * profile.peak_acceleration, rel_tol=1e-12)
    tol_x, tol_v, tol_a = tolerances(profile, limits)
    for u in np.linspace(0.0, 1.0, 101):
        x, v, a = slow.sample(u * slow.duration)
        x0, v0, a0 = profile.sample(u * profile.duration)
        assert abs(x - x0) <= 4.0 * tol_x
        assert abs(v - lam * v0) <= 4.0 * tol_v
        assert abs(a - lam**2 * a0) <= 4.0 * tol_a


def test_time_scaled_rejects_shorter_or_bad_duration() -> None:
    profile = plan_scurve(0.0, 1.0, AxisLimits(1.0, 1.0, 1.0))
    assert time_scaled(profile, profile.duration) is profile
    for bad in (math.nextafter(profile.duration, 0.0), 0.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="duration"):
            time_scaled(profile, bad)


# Case analysis against closed forms (Biagiotti & Melchiorri sec. 3.4).


@pytest.mark.parametrize("v_max, a_max, j_max", [(3.0, 10.0, 100.0), (0.5, 2.0, 8.0)])
def test_long_move_duration_closed_form(v_max: float, a_max: float, j_max: float) -> None:
    """v_max*j_max >= a_max^2 and room to cruise: T = d/v + v/a + a/j."""
    limits = AxisLimits(v_max, a_max, j_max)
    for d in (10.0, -250.0):
        profile = plan_scurve(0.0, d, limits)
        assert math.isclose(profile.duration, abs(d) / v_max + v_max / a_max + a_max / j_max, rel_tol=1e-12)
        assert math.isclose(profile.peak_velocity, v_max, rel_tol=1e-12)
        assert math.isclose(profile.peak_acceleration, a_max, rel_tol=1e-12)


def test_long_move_without_reaching_a_max() -> None:
    """v_max*j_max < a_max^2: a peaks at sqrt(v*j) < a_max; T = d/v + 2*sqrt(v/j)."""
    limits = AxisLimits(v_max=1.0, a_max=10.0, j_max=4.0)
    profile = plan_scurve(0.0, 20.0, limits)
    assert math.isclose(profile.duration, 20.0 + 2.0 * math.sqrt(1.0 / 4.0), rel_tol=1e-12)
    assert math.isclose(profile.peak_acceleration, 2.0, rel_tol=1e-12)


def test_medium_move_reaches_a_max_but_not_v_max() -> None:
    """T_v = 0 and T_a = (T_j + sqrt(T_j^2 + 4d/a))/2 with T_j = a/j; T = 2*T_a."""
    limits = AxisLimits(v_max=10.0, a_max=2.0, j_max=10.0)
    d = 3.0
    t_j = 2.0 / 10.0
    profile = plan_scurve(0.0, d, limits)
    assert math.isclose(profile.duration, t_j + math.sqrt(t_j**2 + 4.0 * d / 2.0), rel_tol=1e-12)
    assert math.isclose(profile.peak_acceleration, 2.0, rel_tol=1e-12)
    assert profile.peak_velocity < 10.0
    assert profile.boundary_times[3] == profile.boundary_times[4]  # no cruise


@pytest.mark.parametrize("d", [1e-6, 1e-3, -0.02])
def test_short_move_is_pure_jerk(d: float) -> None:
    """Triangular acceleration: T = 4*(d/(2j))^(1/3), v_p = (d*sqrt(j)/2)^(2/3)."""
    limits = AxisLimits(v_max=10.0, a_max=100.0, j_max=1000.0)
    profile = plan_scurve(0.0, d, limits)
    assert math.isclose(profile.duration, 4.0 * (abs(d) / 2000.0) ** (1 / 3), rel_tol=1e-12)
    assert math.isclose(profile.peak_velocity, (abs(d) * math.sqrt(1000.0) / 2.0) ** (2 / 3), rel_tol=1e-12)
    assert profile.peak_acceleration < 100.0


def test_case_boundaries_are_continuous() -> None:
    """The duration is continuous where the planner switches case."""
    v_max, a_max, j_max = 2.0, 4.0, 16.0
    limits = AxisLimits(v_max, a_max, j_max)
    for edge in (2.0 * a_max**3 / j_max**2, v_max * (v_max / a_max + a_max / j_max)):
        below = plan_scurve(0.0, math.nextafter(edge, 0.0), limits).duration
        above = plan_scurve(0.0, math.nextafter(edge, math.inf), limits).duration
        assert math.isclose(below, above, rel_tol=1e-12)


@pytest.mark.parametrize("ratio", [1.0 - 1e-3, 1.0 - 1e-12, 1.0, 1.0 + 1e-12, 1.0 + 1e-3])
def test_knee_where_v_max_just_reaches_a_max(ratio: float) -> None:
    """Around v_max*j_max = a_max^2 the peak acceleration is min(a_max, sqrt(v_max*j_max)) and
    the long-move duration d/v + 2*sqrt(v/j) (= d/v + v/a + a/j at the knee) is continuous."""
    a_max, j_max = 3.0, 7.0
    v_max = ratio * a_max**2 / j_max
    profile = plan_scurve(0.0, 50.0, AxisLimits(v_max, a_max, j_max))
    assert profile.peak_acceleration <= a_max * SLACK
    assert math.isclose(profile.peak_acceleration, min(a_max, math.sqrt(v_max * j_max)), rel_tol=1e-12)
    knee = 50.0 / v_max + 2.0 * math.sqrt(v_max / j_max)
    # Above the knee the two forms differ by (a/j)*(sqrt(ratio) - 1)^2: 3e-9 relative here.
    assert math.isclose(profile.duration, knee, rel_tol=1e-8)


def test_negative_move_mirrors_positive() -> None:
    limits = AxisLimits(2.0, 5.0, 40.0)
    up = plan_scurve(0.0, 3.0, limits)
    down = plan_scurve(0.0, -3.0, limits)
    assert down.duration == up.duration
    for t in np.linspace(0.0, up.duration, 97):
        assert down.sample(t) == tuple(-c for c in up.sample(t))
        assert down.jerk(t) == -up.jerk(t)


def test_zero_move() -> None:
    profile = plan_scurve(2.5, 2.5, AxisLimits(1.0, 1.0, 1.0))
    assert profile.duration == 0.0
    assert profile.peak_velocity == profile.peak_acceleration == 0.0
    for t in (-1.0, 0.0, 1.0):
        assert profile.sample(t) == (2.5, 0.0, 0.0)
        assert profile.jerk(t) == 0.0
    still = time_scaled(profile, 2.0)
    assert still.duration == 2.0
    assert all(still.sample(t) == (2.5, 0.0, 0.0) for t in (0.0, 0.7, 2.0, 3.0))


@pytest.mark.parametrize("stretch_to_ticks", [False, True])
def test_ticks_end_exactly_on_integer_target(stretch_to_ticks: bool) -> None:
    """Sampled every T = 1 ms the position approaches 123456.0 without passing it and then
    holds it exactly, whether or not the duration is a whole number of ticks."""
    period_s = 1e-3
    target = 123456.0
    profile = plan_scurve(0.0, target, AxisLimits(v_max=2e4, a_max=3e4, j_max=2e5))
    if stretch_to_ticks:
        profile = time_scaled(profile, math.ceil(profile.duration / period_s) * period_s)
    last_tick = math.ceil(profile.duration / period_s) + 5
    xs = [profile.sample(k * period_s)[0] for k in range(last_tick + 1)]
    assert all(b >= a for a, b in zip(xs, xs[1:], strict=False))
    assert max(xs) == target
    assert xs[-6:] == [target] * 6
    assert profile.sample(last_tick * period_s) == (target, 0.0, 0.0)


# Input validation.


@pytest.mark.parametrize("name", ["v_max", "a_max", "j_max"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "1.0", True])
def test_axis_limits_name_the_bad_field(name: str, bad: object) -> None:
    values = {"v_max": 1.0, "a_max": 1.0, "j_max": 1.0, name: bad}
    with pytest.raises(ValueError, match=name):
        AxisLimits(**values)


@pytest.mark.parametrize("start, target", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_plan_rejects_non_finite_positions(start: float, target: float) -> None:
    with pytest.raises(ValueError, match="start|target"):
        plan_scurve(start, target, AxisLimits(1.0, 1.0, 1.0))


def test_plan_synchronized_rejects_mismatched_lengths() -> None:
    with pytest.raises(ValueError, match="per axis"):
        plan_synchronized([0.0, 1.0], [1.0], [AxisLimits(1.0, 1.0, 1.0)] * 2)


def test_nan_time_is_refused() -> None:
    profile = plan_scurve(0.0, 1.0, AxisLimits(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="NaN"):
        profile.sample(math.nan)
    with pytest.raises(ValueError, match="NaN"):
        profile.jerk(math.nan)
