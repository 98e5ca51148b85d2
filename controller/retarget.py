"""Retargeting a move while it runs: jerk-limited profiles from an arbitrary state to rest.

A new target accepted mid-move continues each axis's *raw* (unshaped) profile from its state
(x0, v0, a0) at that instant to (target, 0, 0); the move's shaper then runs on the chained raw
profile (old up to the instant, new after), so the command stays continuous in position,
velocity and acceleration and is shaped like any move.

One axis (``plan_from_state``): the profile accelerates (or brakes) to a peak velocity v_p,
cruises at it, and decelerates to rest::

    (v0, a0) --velocity change--> (v_p, 0) --cruise T_c--> (v_p, 0) --velocity change--> (0, 0)

Each velocity change is the minimum-time jerk-limited one (``_velocity_change``: jerk +-J to a
peak acceleration sqrt(J |dv| + a0^2/2), capped at A and held).  D(v_p), the distance covered
without cruise, rises with v_p; the fastest profile cruises at +-V if the distance allows it,
else solves D(v_p) = distance (``_boundary``: regula falsi, to rounding).  This is Ruckig's
profile family for a target at rest whenever the velocity passes through an extremum; from a
state already braking hard towards a near target it can be slower than Ruckig
(tests/test_retarget.py measures it).

Several axes (``plan_synchronized_from``): every axis is planned alone, then each one faster than
the slowest is given the slowest one's duration by lowering |v_p| (``_boundary`` on the duration);
where no v_p gives that duration the axis keeps its own profile and waits at its target.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from controller.trajectory import AxisLimits, RawProfile, State, _advance

REL_TOL = 1e-9
#: A root search's cap on evaluations (rounding ends it long before: tests/test_plan_work.py).
BISECT_STEPS = 200
Segment = tuple[float, float]  # (jerk, duration)


def _velocity_change(v0: float, a0: float, v1: float, limits: AxisLimits) -> list[Segment]:
    """Minimum-time segments taking (v0, a0) to (v1, 0) under |a| <= A, |j| <= J."""
    a_max, j_max = limits.a_max, limits.j_max
    s = 1.0 if v1 >= v0 + a0 * abs(a0) / (2.0 * j_max) else -1.0
    dv, a = s * (v1 - v0), s * a0
    peak = math.sqrt(max(0.0, j_max * dv + a * a / 2.0))
    if peak <= a_max:
        return [(s * j_max, max(0.0, (peak - a) / j_max)), (-s * j_max, peak / j_max)]
    hold = (dv - (2.0 * a_max * a_max - a * a) / (2.0 * j_max)) / a_max
    return [(s * j_max, (a_max - a) / j_max), (0.0, max(0.0, hold)), (-s * j_max, a_max / j_max)]


def _run(state: State, segments: Sequence[Segment]) -> State:
    for jerk, dt in segments:
        state = _advance(state, jerk, dt)
    return state


@dataclass(frozen=True)
class _Shape:
    peak: float
    cruise: float
    segments: tuple[Segment, ...]

    @property
    def duration(self) -> float:
        return sum(dt for _, dt in self.segments)


def _shape(v0: float, a0: float, distance: float, peak: float, limits: AxisLimits) -> _Shape | None:
    """The profile through ``peak``, cruising for whatever distance is left (None if that
    would be negative, i.e. the profile through ``peak`` alone overshoots)."""
    up = _velocity_change(v0, a0, peak, limits)
    down = _velocity_change(peak, 0.0, 0.0, limits)
    covered = _run((0.0, v0, a0), up)[0] + _run((0.0, peak, 0.0), down)[0]
    rest = distance - covered
    if peak == 0.0:
        cruise = 0.0 if abs(rest) <= REL_TOL * max(1.0, abs(distance)) else -1.0
    else:
        cruise = rest / peak
    if cruise < 0.0:
        return None
    return _Shape(peak, cruise, (*up, (0.0, cruise), *down))


def _covered(v0: float, a0: float, peak: float, limits: AxisLimits) -> float:
    up = _velocity_change(v0, a0, peak, limits)
    down = _velocity_change(peak, 0.0, 0.0, limits)
    return _run((0.0, v0, a0), up)[0] + _run((0.0, peak, 0.0), down)[0]


def _boundary(
    f: Callable[[float], float | None], lo: float, hi: float, f_lo: float | None, f_hi: float
) -> tuple[float, float]:
    """The bracket [lo, hi] around the zero of an increasing ``f`` (f(lo) <= 0 < f(hi); None:
    a point on the low side whose value is unknown), shrunk to rounding.

    Regula falsi with the Illinois halving (Dowell & Jarratt 1971: the end kept twice in a row
    has its value halved, so both ends close in, superlinearly), a bisection step where it has no
    value to use or its point falls outside the bracket; at most ``BISECT_STEPS`` evaluations of
    ``f``.  About a dozen for the retarget's functions, against some 60 for plain bisection.
    """
    kept = 0  # +1: hi was kept by the last step, -1: lo was
    for _ in range(BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        if f_lo is not None and f_hi != f_lo:
            guess = lo - f_lo * (hi - lo) / (f_hi - f_lo)
            if lo < guess < hi:
                mid = guess
        if mid in (lo, hi):
            break
        fm = f(mid)
        if fm is None or fm <= 0.0:
            lo, f_lo = mid, fm
            if kept > 0:
                f_hi *= 0.5
            kept = 1
        else:
            hi, f_hi = mid, fm
            if kept < 0 and f_lo is not None:
                f_lo *= 0.5
            kept = -1
    return lo, hi


def _fastest(v0: float, a0: float, distance: float, limits: AxisLimits) -> _Shape:
    v_max = limits.v_max
    for peak in (v_max, -v_max):
        shape = _shape(v0, a0, distance, peak, limits)
        if shape is not None:
            return shape

    def excess(peak: float) -> float:
        return _covered(v0, a0, peak, limits) - distance

    # D(-V) < distance < D(V) (neither fits with a cruise): to rounding, D(lo) <= distance
    lo, _ = _boundary(excess, -v_max, v_max, excess(-v_max), excess(v_max))
    up = _velocity_change(v0, a0, lo, limits)
    down = _velocity_change(lo, 0.0, 0.0, limits)
    return _Shape(lo, 0.0, (*up, (0.0, 0.0), *down))


def _with_duration(
    v0: float, a0: float, distance: float, limits: AxisLimits, duration: float, best: _Shape
) -> _Shape | None:
    """The profile of this family lasting ``duration`` (lower |v_p|, longer cruise), if any;
    ``best`` is the fastest one (``_fastest``)."""
    if best.duration >= duration * (1.0 - REL_TOL) or best.peak == 0.0:
        return best if best.duration >= duration * (1.0 - REL_TOL) else None
    sign = math.copysign(1.0, best.peak)
    shapes: dict[float, _Shape] = {}

    def spare(peak: float) -> float | None:
        """The time left to ``duration`` through |v_p| = ``peak`` (None: it overshoots)."""
        shape = _shape(v0, a0, distance, sign * peak, limits)
        if shape is None:
            return None
        shapes[peak] = shape
        return duration - shape.duration

    # |peak| from the fastest one's down towards 0 lengthens the cruise
    top = abs(best.peak)
    _, hi = _boundary(spare, 0.0, top, None, duration - best.duration)
    found = shapes.get(hi) if hi < top else None
    if found is None or abs(found.duration - duration) > 1e-6 * max(1.0, duration):
        return None
    # Stretch the cruise by the last rounding so the axes end on the same instant.
    segs = list(found.segments)
    i = len(_velocity_change(v0, a0, found.peak, limits))
    segs[i] = (0.0, max(0.0, segs[i][1] + duration - found.duration))
    return _Shape(found.peak, segs[i][1], tuple(segs))


@dataclass(frozen=True)
class JerkProfile:
    """Piecewise-constant-jerk motion from ``initial`` (x, v, a) to (target, 0, 0) at
    ``duration``; the same members as ``SCurve`` that the shapers read."""

    initial: State
    target: float
    segments: tuple[Segment, ...]
    _times: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _states: tuple[State, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        times, states = [0.0], [self.initial]
        for jerk, dt in self.segments:
            states.append(_advance(states[-1], jerk, dt))
            times.append(times[-1] + dt)
        object.__setattr__(self, "_times", tuple(times))  # frozen: derived fields set once
        object.__setattr__(self, "_states", tuple(states))

    @property
    def start(self) -> float:
        return self.initial[0]

    @property
    def duration(self) -> float:
        return self._times[-1]

    def _segment(self, t: float) -> int:
        return min(bisect_right(self._times, t) - 1, len(self.segments) - 1)

    def sample(self, t: float) -> State:
        """(x, v, a) at t [s]; (target, 0, 0) exactly from ``duration`` on."""
        if t >= self.duration:
            return (self.target, 0.0, 0.0)
        if t <= 0.0:
            return self.initial
        k = self._segment(t)
        return _advance(self._states[k], self.segments[k][0], t - self._times[k])

    def jerk(self, t: float) -> float:
        if not 0.0 <= t < self.duration:
            return 0.0
        return self.segments[self._segment(t)][0]

    @property
    def states(self) -> tuple[State, ...]:
        """(x, v, a) at each segment's start and at the end, as the segments reach it (before
        ``sample``'s snap to (target, 0, 0))."""
        return self._states

    def peaks(self) -> tuple[float, float, float]:
        """(max |v|, max |a|, max |j|) over the profile (v's interior extrema included)."""
        states = self._states
        v_peak = max(abs(v) for _, v, _ in states)
        for (_, v, a), (jerk, dt) in zip(states, self.segments, strict=False):
            if jerk and 0.0 < -a / jerk < dt:  # a crosses zero inside: v is extremal there
                v_peak = max(v_peak, abs(v - a * a / (2.0 * jerk)))
        a_peak = max(abs(a) for _, _, a in states)
        j_peak = max((abs(j) for j, dt in self.segments if dt > 0), default=0.0)
        return v_peak, a_peak, j_peak


def plan_from_state(
    initial: State, target: float, limits: AxisLimits, duration: float | None = None
) -> JerkProfile:
    """One axis from ``initial`` to (target, 0, 0): the fastest profile of the family, or the
    one lasting ``duration`` (then, where none does, the fastest one followed by a wait)."""
    shape = _fastest(initial[1], initial[2], target - initial[0], limits)
    return _profile(initial, target, limits, duration, shape)


def _profile(
    initial: State, target: float, limits: AxisLimits, duration: float | None, shape: _Shape
) -> JerkProfile:
    """``plan_from_state`` with the fastest shape already found (``shape``)."""
    x0, v0, a0 = initial
    distance = target - x0
    if duration is not None and duration > shape.duration:
        timed = _with_duration(v0, a0, distance, limits, duration, shape)
        segs = timed.segments if timed is not None else (*shape.segments, (0.0, duration - shape.duration))
    else:
        segs = shape.segments
    profile = JerkProfile(initial, target, tuple((j, dt) for j, dt in segs if dt > 0.0))
    v, a, j = profile.peaks()
    slack = 1.0 + 1e-6
    if v > limits.v_max * slack or a > limits.a_max * slack or j > limits.j_max * slack:
        raise ArithmeticError(f"retarget planner exceeded {limits}: peaks v {v} a {a} j {j}")
    return profile


def plan_synchronized_from(
    initials: Sequence[State], targets: Sequence[float], limits: Sequence[AxisLimits]
) -> tuple[JerkProfile, ...]:
    """Every axis from its state to its target, all ending together where the family allows
    (each axis's fastest shape found once, then stretched to the slowest one's duration)."""
    axes = list(zip(initials, targets, limits, strict=True))
    shapes = [_fastest(s[1], s[2], t - s[0], lim) for s, t, lim in axes]
    duration = max(sum(dt for _, dt in sh.segments if dt > 0.0) for sh in shapes)
    return tuple(_profile(s, t, lim, duration, sh) for (s, t, lim), sh in zip(axes, shapes, strict=True))


@dataclass(frozen=True)
class Chained:
    """A raw profile that follows ``first`` until ``at`` [s], then ``then`` (whose time 0 is
    ``at``); the same members as ``SCurve`` that the shapers read."""

    first: RawProfile
    at: float
    then: JerkProfile

    @property
    def start(self) -> float:
        return self.first.start

    @property
    def target(self) -> float:
        return self.then.target

    @property
    def duration(self) -> float:
        return self.at + self.then.duration

    def sample(self, t: float) -> State:
        if t < self.at:
            return self.first.sample(t)
        return self.then.sample(t - self.at)

    def jerk(self, t: float) -> float:
        if t < self.at:
            return self.first.jerk(t)
        return self.then.jerk(t - self.at)
