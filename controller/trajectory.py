"""Jerk-limited ("S-curve", 7-segment) rest-to-rest trajectories for the SCARA axes.

The profile is the one of Tao et al., Fig. 10: piecewise-constant jerk ``j``, a trapezoid-like
acceleration ``a``, an S-shaped velocity ``v`` and position ``x``.  Planning is the closed-form
double-S case analysis of Biagiotti & Melchiorri, "Trajectory Planning for Automatic Machines
and Robots", sec. 3.4, specialised to rest-to-rest moves (v0 = v1 = 0, a0 = a1 = 0), which makes
the deceleration phase the mirror image of the acceleration phase (T_d = T_a).

Segments, with T_j the jerk time, T_a the acceleration-phase time and T_v the cruise time::

    k         0      1           2      3      4      5           6
    length    T_j    T_a - 2T_j  T_j    T_v    T_j    T_a - 2T_j  T_j
    jerk      +J     0           -J     0      -J     0           +J      (times the move sign)

Standard library only: ``SCurve.sample`` runs every tick of the 1 kHz loop, so everything is
precomputed at plan time and a sample is one ``bisect`` over six boundary times plus a cubic.
"""

import math
import numbers
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Protocol

REL_TOL = 1e-9
"""Relative slack allowed on v_max, a_max and j_max for floating-point rounding."""

SEGMENT_COUNT = 7

State = tuple[float, float, float]
"""(x, v, a): position [axis units], velocity [units/s], acceleration [units/s^2]."""


class RawProfile(Protocol):
    """What a shaper reads of a planned (unshaped) profile: ``SCurve``, and the retargeted
    profiles of ``controller.retarget``."""

    @property
    def start(self) -> float: ...
    @property
    def target(self) -> float: ...
    @property
    def duration(self) -> float: ...
    def sample(self, t: float) -> State: ...
    def jerk(self, t: float) -> float: ...


def _require_finite(owner: str, name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{owner}: {name} must be a finite number, got {value!r}")


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Kinematic limits of one axis (SI: motor rad/s, rad/s^2, rad/s^3); all finite and > 0."""

    v_max: float
    a_max: float
    j_max: float

    def __post_init__(self) -> None:
        for name in ("v_max", "a_max", "j_max"):
            value = getattr(self, name)
            _require_finite("AxisLimits", name, value)
            if not value > 0:
                raise ValueError(f"AxisLimits: {name} must be > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class SCurve:
    """A planned 7-segment profile, sampled by time since the move start.

    ``boundary_times[k]`` is the start of segment k (``boundary_times[7] == duration``),
    ``boundary_states[k]`` the state (x, v, a) there and ``jerks[k]`` the constant jerk on
    segment k.  Segments 0-3 (acceleration, cruise) are evaluated forward from their start
    state, segments 4-6 (deceleration) backward from their end state, so that the last segment
    is ``x = target - J*sigma^3/6`` (sigma = time to go): it approaches ``target`` from the move
    side and never overshoots it by rounding.  Within a segment, with tau = t - t_ref (clamped
    to the segment's nominal length)::

        x = x_ref + v_ref*tau + a_ref*tau^2/2 + j*tau^3/6
        v = v_ref + a_ref*tau + j*tau^2/2
        a = a_ref + j*tau
    """

    start: float
    target: float
    duration: float
    boundary_times: tuple[float, ...]
    boundary_states: tuple[State, ...]
    jerks: tuple[float, ...]
    # Derived lookup tables (see __post_init__), not part of the profile's identity.
    _interior_times: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _segments: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)
    _peak_velocity: float = field(init=False, repr=False, compare=False)
    _peak_acceleration: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        times, states = self.boundary_times, self.boundary_states
        if len(times) != SEGMENT_COUNT + 1 or len(states) != SEGMENT_COUNT + 1:
            raise ValueError(f"SCurve: need {SEGMENT_COUNT + 1} boundary times and states")
        if len(self.jerks) != SEGMENT_COUNT:
            raise ValueError(f"SCurve: need {SEGMENT_COUNT} jerks")
        if times[0] != 0.0 or times[-1] != self.duration:
            raise ValueError("SCurve: boundary_times must run from 0 to duration")
        if any(later < earlier for earlier, later in pairwise(times)):
            raise ValueError("SCurve: boundary_times must be non-decreasing")
        if states[0] != (self.start, 0.0, 0.0) or states[-1] != (self.target, 0.0, 0.0):
            raise ValueError("SCurve: the move must start at (start, 0, 0), end at (target, 0, 0)")
        segments = []
        for k, jerk in enumerate(self.jerks):
            forward = k < 4  # deceleration segments are evaluated back from their end
            ref = k if forward else k + 1
            x, v, a = states[ref]
            # The nominal length of a jerk segment, (a_end - a_start)/j, bounds |tau|: the
            # boundary times are rounded running sums, so t - t_ref can exceed it by an ulp
            # of t, which for a short jerk phase late in a long move would push |a| past a_max.
            length = (states[k + 1][2] - states[k][2]) / jerk if jerk else math.inf
            lo, hi = (0.0, length) if forward else (-length, 0.0)
            segments.append((times[ref], lo, hi, x, v, a, 0.5 * a, jerk, 0.5 * jerk, jerk / 6.0))
        set_field = object.__setattr__  # frozen dataclass: derived fields set once, here
        set_field(self, "_interior_times", tuple(times[1:-1]))
        set_field(self, "_segments", tuple(segments))
        # |v| and |a| peak at segment boundaries: a is piecewise linear, and v is extremal
        # only where a = 0, which in these profiles is a boundary.
        set_field(self, "_peak_velocity", max(abs(v) for _, v, _ in states))
        set_field(self, "_peak_acceleration", max(abs(a) for _, _, a in states))

    def sample(self, t: float) -> State:
        """(x, v, a) at time t [s] since the move start.

        t <= 0 gives (start, 0.0, 0.0); t >= duration gives (target, 0.0, 0.0) exactly.
        NaN raises ValueError (a NaN clock must not read as "move finished").
        """
        if t <= 0.0:
            return (self.start, 0.0, 0.0)
        if t < self.duration:
            t_ref, lo, hi, x, v, a, a_half, j, j_half, j_sixth = self._segments[
                bisect_right(self._interior_times, t)
            ]
            tau = t - t_ref
            if tau > hi:
                tau = hi
            elif tau < lo:
                tau = lo
            return (
                x + tau * (v + tau * (a_half + tau * j_sixth)),
                v + tau * (a + tau * j_half),
                a + tau * j,
            )
        if t >= self.duration:
            return (self.target, 0.0, 0.0)
        raise ValueError("SCurve.sample: t is NaN")

    def weighted_sum(self, t: float, pairs: tuple[tuple[float, float], ...]) -> State:
        """sum_i A_i sample(t - t_i) for ``pairs`` (t_i, A_i), summed in their order: the
        input shapers' convolution (``controller.shaping.InputShaped``), the same floats as the
        per-impulse ``sample`` calls it replaces, with the per-call lookups done once."""
        start, target, duration = self.start, self.target, self.duration
        times, segments = self._interior_times, self._segments
        x = v = a = 0.0
        for ti, ai in pairs:
            s = t - ti
            if s <= 0.0:
                xi, vi, acc = start, 0.0, 0.0
            elif s < duration:
                t_ref, lo, hi, xr, vr, ar, a_half, j, j_half, j_sixth = segments[bisect_right(times, s)]
                tau = s - t_ref
                if tau > hi:
                    tau = hi
                elif tau < lo:
                    tau = lo
                xi = xr + tau * (vr + tau * (a_half + tau * j_sixth))
                vi = vr + tau * (ar + tau * j_half)
                acc = ar + tau * j
            elif s >= duration:
                xi, vi, acc = target, 0.0, 0.0
            else:
                raise ValueError("SCurve.sample: t is NaN")
            x += ai * xi
            v += ai * vi
            a += ai * acc
        return (x, v, a)

    def jerk(self, t: float) -> float:
        """Jerk at time t: that of the segment holding t (right-continuous), 0 outside
        [0, duration)."""
        if 0.0 <= t < self.duration:
            return self.jerks[bisect_right(self._interior_times, t)]
        if t == t:
            return 0.0
        raise ValueError("SCurve.jerk: t is NaN")

    @property
    def peak_velocity(self) -> float:
        """Largest |v| reached during the move."""
        return self._peak_velocity

    @property
    def peak_acceleration(self) -> float:
        """Largest |a| reached during the move."""
        return self._peak_acceleration


def _phase_times(distance: float, limits: AxisLimits) -> tuple[float, float, float]:
    """(T_j, T_a, T_v) of the time-optimal rest-to-rest move of length ``distance`` > 0.

    With V, A, J the limits (Biagiotti & Melchiorri sec. 3.4, v0 = v1 = 0):

    1. Assume V is reached.  A is reached on the way if V*J >= A^2::

           T_j = A/J,  T_a = T_j + V/A        if V*J >= A^2
           T_j = sqrt(V/J),  T_a = 2*T_j      otherwise

       The ramp up and down covers V*T_a, so it fits if d >= V*T_a, and T_v = d/V - T_a.
    2. Otherwise the peak velocity v_p < V and T_v = 0, d = v_p*T_a.  If A is still reached
       (T_j = A/J, T_a = T_j + v_p/A), v_p solves v_p^2/A + v_p*A/J - d = 0::

           v_p = (-A^2/J + sqrt(A^4/J^2 + 4*A*d)) / 2

       (evaluated in the cancellation-free form 2*A*d / (A^2/J + sqrt(...))).  This holds for
       v_p >= A^2/J, i.e. d >= 2*A^3/J^2.
    3. Below that, neither limit is reached (triangular acceleration, pure jerk)::

           v_p = (d*sqrt(J)/2)^(2/3),  T_j = sqrt(v_p/J) = (d/(2J))^(1/3),  T_a = 2*T_j

    The cases meet continuously, so no tolerance is needed to choose between them; the
    discriminant A^4/J^2 + 4*A*d is positive for rest-to-rest moves, and the segment times that
    are differences (T_v, T_a - 2*T_j) are clamped at 0 against rounding.
    """
    v_max, a_max, j_max = limits.v_max, limits.a_max, limits.j_max
    v_full_acc = a_max * a_max / j_max  # velocity gained by a jerk-up/jerk-down to a_max
    if v_max >= v_full_acc:
        t_j = a_max / j_max
        t_a = t_j + v_max / a_max
    else:
        t_j = math.sqrt(v_max / j_max)
        t_a = 2.0 * t_j
    if distance >= v_max * t_a:
        return t_j, t_a, max(0.0, distance / v_max - t_a)
    if distance >= 2.0 * a_max * v_full_acc / j_max:
        t_j = a_max / j_max
        root = math.sqrt(max(0.0, v_full_acc * v_full_acc + 4.0 * a_max * distance))
        v_peak = 2.0 * a_max * distance / (v_full_acc + root)
        return t_j, max(2.0 * t_j, t_j + v_peak / a_max), 0.0
    t_j = math.cbrt(distance / (2.0 * j_max))
    return t_j, 2.0 * t_j, 0.0


def _advance(state: State, jerk: float, dt: float) -> State:
    """State after dt at constant jerk (the segment cubic)."""
    x, v, a = state
    return (
        x + dt * (v + dt * (0.5 * a + dt * jerk / 6.0)),
        v + dt * (a + dt * 0.5 * jerk),
        a + dt * jerk,
    )


def _stationary(position: float, duration: float) -> SCurve:
    """Standing still at ``position`` for ``duration`` (all of it in the cruise segment)."""
    return SCurve(
        start=position,
        target=position,
        duration=duration,
        boundary_times=(0.0, 0.0, 0.0, 0.0, duration, duration, duration, duration),
        boundary_states=((position, 0.0, 0.0),) * (SEGMENT_COUNT + 1),
        jerks=(0.0,) * SEGMENT_COUNT,
    )


def _check_within(profile: SCurve, limits: AxisLimits) -> None:
    """Refuse to hand out a profile that breaks a limit by more than rounding (a planner bug)."""
    slack = 1.0 + REL_TOL
    if (
        profile.peak_velocity > limits.v_max * slack
        or profile.peak_acceleration > limits.a_max * slack
        or max(abs(j) for j in profile.jerks) > limits.j_max * slack
    ):
        raise ArithmeticError(f"trajectory planner exceeded {limits}: {profile}")


def plan_scurve(start: float, target: float, limits: AxisLimits) -> SCurve:
    """Time-optimal rest-to-rest jerk-limited move from ``start`` to ``target``.

    Respects |v| <= v_max, |a| <= a_max, |j| <= j_max; the duration is 2*T_a + T_v with
    (T_j, T_a, T_v) from the case analysis in ``_phase_times``.  Negative moves are the
    positive move mirrored; a zero-length move has duration 0.  The acceleration-phase states
    are integrated forward from rest, the deceleration-phase states are their mirror image
    about the target, so the profile ends on (target, 0, 0) by construction.
    """
    _require_finite("plan_scurve", "start", start)
    _require_finite("plan_scurve", "target", target)
    displacement = target - start
    if not math.isfinite(displacement):
        raise ValueError(f"plan_scurve: move {start!r} -> {target!r} overflows")
    if displacement == 0.0:
        return _stationary(target, 0.0)
    sign = math.copysign(1.0, displacement)
    t_j, t_a, t_v = _phase_times(abs(displacement), limits)
    t_const_acc = max(0.0, t_a - 2.0 * t_j)
    lengths = (t_j, t_const_acc, t_j, t_v, t_j, t_const_acc, t_j)
    times = [0.0]
    for length in lengths:
        times.append(times[-1] + length)
    if not math.isfinite(times[-1]):
        raise ValueError(f"plan_scurve: move of {displacement!r} too long for {limits}")

    # Acceleration phase in move-relative coordinates (displacement, speed, acceleration).
    jerk = limits.j_max
    ramp = [(0.0, 0.0, 0.0)]
    for segment_jerk, length in zip((jerk, 0.0, -jerk), lengths[:3], strict=True):
        ramp.append(_advance(ramp[-1], segment_jerk, length))
    states = [(start + sign * s, sign * v, sign * a) for s, v, a in ramp]
    # Deceleration phase: the mirror image, x -> target - s, a -> -a, in reverse order.
    states += [(target - sign * s, sign * v, -sign * a) for s, v, a in reversed(ramp)]
    states[0] = (start, 0.0, 0.0)
    states[-1] = (target, 0.0, 0.0)
    profile = SCurve(
        start=start,
        target=target,
        duration=times[-1],
        boundary_times=tuple(times),
        boundary_states=tuple(states),
        jerks=tuple(sign * j for j in (jerk, 0.0, -jerk, 0.0, -jerk, 0.0, jerk)),
    )
    _check_within(profile, limits)
    return profile


def time_scaled(profile: SCurve, duration: float) -> SCurve:
    """``profile`` slowed down to last ``duration`` [s] (>= profile.duration).

    With lambda = profile.duration / duration <= 1 the new profile is x_new(t) = x(lambda*t),
    so v scales by lambda, a by lambda^2 and j by lambda^3: every limit the original met still
    holds.  A zero-length move becomes standing still for ``duration``.
    """
    _require_finite("time_scaled", "duration", duration)
    if duration < profile.duration:
        raise ValueError(
            f"time_scaled: duration {duration!r} s is shorter than the profile's {profile.duration!r} s"
        )
    if duration == profile.duration:
        return profile
    if profile.duration == 0.0:
        return _stationary(profile.target, duration)
    stretch = duration / profile.duration
    lam = profile.duration / duration
    lam2 = lam * lam
    times = [min(t * stretch, duration) for t in profile.boundary_times[:-1]] + [duration]
    return SCurve(
        start=profile.start,
        target=profile.target,
        duration=duration,
        boundary_times=tuple(times),
        boundary_states=tuple((x, v * lam, a * lam2) for x, v, a in profile.boundary_states),
        jerks=tuple(j * lam2 * lam for j in profile.jerks),
    )


def plan_synchronized(
    starts: Sequence[float], targets: Sequence[float], limits: Sequence[AxisLimits]
) -> tuple[SCurve, ...]:
    """One profile per axis, all of the same duration: each axis is planned time-optimally
    (``plan_scurve``), then every one is ``time_scaled`` to the longest of those durations."""
    if not len(starts) == len(targets) == len(limits):
        raise ValueError(
            f"plan_synchronized: {len(starts)} starts, {len(targets)} targets and "
            f"{len(limits)} limits; need one of each per axis"
        )
    fastest = [plan_scurve(s, t, lim) for s, t, lim in zip(starts, targets, limits, strict=True)]
    duration = max((p.duration for p in fastest), default=0.0)
    return tuple(time_scaled(p, duration) for p in fastest)
