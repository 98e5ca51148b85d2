"""Command shapers: what sits between the S-curve generator and the servo loop.

A shaper turns a planned rest-to-rest ``SCurve`` into a ``ShapedMove``: per loop tick k the
commanded (position, velocity, acceleration), and ``ticks``, the tick of *commanded motion
completion* -- the first tick at which the command is exactly (target, 0, 0) and stays there.
Shapers are planned at the tick that accepts a move (the S-curve, microseconds) and computed on-line
tick by tick after that.

``Unshaped`` samples the S-curve itself.  ``AccelerationSmoother`` is the paper's Sec. 5.1
smoother in one of two forms (below); input shapers sit beside it behind the same members (the
``ShapedMove`` protocol).  Every shaper also has ``raw_ticks``, the tick at which the unsmoothed
S-curve ends.

Two smoother forms (``[smoother] form``)
---------------------------------------
The paper prints U_o(z)/U_i(z) = z / (z - p), p = exp(-T/tau), whose DC gain is 1/(1-p)
(about 50.5 at T = 1 ms, tau = 50 ms).  Both forms use its unit-DC-gain form, so that a
constant commanded acceleration passes unchanged.  ``u[k]`` is the S-curve's acceleration at
tick k, taken as the second difference of its sampled positions, and the command is integrated
from the smoothed acceleration: v[k] = v[k-1] + T a[k], x[k] = x[k-1] + T v[k] (with u the second
difference, this double sum reproduces the S-curve exactly when unsmoothed).

``form = "iir"`` -- the paper's filter as printed, untruncated:

    a[k] = p a[k-1] + (1 - p) u[k]

It never finishes: after the S-curve ends the smoothed acceleration, velocity and position error
all decay as p^k (for the standard move the command is still thousands of counts short of the
target when the S-curve ends).  Commanded motion completion is therefore a *landing rule*, set
in the configuration: the first tick at or after the S-curve's end at which the command is within
``landing_counts`` of the target and the commanded speed below ``landing_speed_counts_s``; at
that tick the command snaps to (target, 0, 0) (a jump of at most ``landing_counts``).  The
landing tick is found at planning in closed form (``AccelerationSmoother._iir_landing_tick``: the
filter's response to the S-curve's constant-jerk pieces, sums of geometric and polynomial terms,
then the tail's exponential decay), one S-curve sample per piece, without running the recursion
(the search it replaced ran it to the landing, about 1300 ticks for the standard move, ms at the
accepting tick; docs/controller.md).  Its peak acceleration stays below a_max (a convex
combination of past accelerations); its mean delay is tau.

``form = "truncated"`` -- a truncated-exponential FIR of L = landing_s / T + 1 taps:

    h_i = c p^i, i = 0..L,  c = (1 - p) / (1 - p^(L+1))
    a[k] = p a[k-1] + c (u[k] - p^(L+1) u[k-L-1])

A finite, unit-gain, positive kernel: the command reaches (target, 0, 0) exactly L ticks after
the S-curve does, so ``landing_s`` *sets* the completion-time increase (it is not a result), and,
being a convex combination of the S-curve's own samples, it never exceeds the S-curve's velocity,
acceleration or jerk limits.  At tau = 50 ms and L = 30 ms the truncated taps weigh
p^(L+1) = 0.54 of the first: the kernel is nearer a 30 ms moving average than the paper's
exponential (at 17.5 Hz its gain is 0.59, the IIR's 0.18; its mean delay 13 ms against 50 ms).
``landing_s`` -> infinity recovers the IIR.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import accumulate
from typing import Protocol

from controller.config import SMOOTHER_FORMS
from controller.retarget import Chained, JerkProfile
from controller.trajectory import AxisLimits, RawProfile, SCurve, plan_synchronized


class ShapedMove(Protocol):
    """What every shaper gives the loop for one axis: ``sample(k)`` is the commanded (position,
    velocity, acceleration) at tick k after the move's start, in motor rad, rad/s, rad/s^2;
    ``ticks`` is the tick of commanded motion completion, from which ``sample`` is (target, 0, 0)."""

    ticks: int
    raw_ticks: int
    target: float
    profile: RawProfile  # the planned (unshaped) profile it shapes

    def sample(self, k: int) -> tuple[float, float, float]: ...


class Unshaped:
    """The S-curve sampled at the loop ticks."""

    def __init__(self, profile: RawProfile, period_s: float) -> None:
        self.profile = profile
        self.period_s = period_s
        self.ticks = math.ceil(profile.duration / period_s - 1e-9) if profile.duration > 0 else 0
        self.raw_ticks = self.ticks
        self.target = profile.target

    def sample(self, k: int) -> tuple[float, float, float]:
        if k >= self.ticks:
            return (self.target, 0.0, 0.0)
        return self.profile.sample(k * self.period_s)

    def state(self, t: float) -> tuple[float, float, float, float]:
        """The continuous command at time t [s] since the start: (x, v, a, jerk)."""
        return (*self.profile.sample(t), self.profile.jerk(t))


@dataclass(frozen=True)
class SmootherParams:
    """``form`` "truncated": ``landing_s`` sets the kernel length.  ``form`` "iir": the landing
    rule, position within ``landing_tol`` of target and speed below ``landing_speed`` (the
    axis's units: rad and rad/s at the motor shaft)."""

    tau_s: float
    landing_s: float
    form: str = "truncated"
    landing_tol: float = 0.0
    landing_speed: float = 0.0

    def __post_init__(self) -> None:
        if self.form not in SMOOTHER_FORMS:
            raise ValueError(f"smoother form {self.form!r} (forms: {', '.join(SMOOTHER_FORMS)})")
        if self.form == "iir" and not (self.landing_tol > 0 and self.landing_speed > 0):
            raise ValueError("the iir smoother needs a landing tolerance and speed threshold above 0")


#: The IIR's landing search gives up after this many seconds past the S-curve (a tolerance
#: that small is a configuration error, not a move).
IIR_MAX_TAIL_S = 60.0


def _moments(p: float, n: int) -> tuple[float, float, float, float]:
    """(S0, S1, S2, S3), S_m = sum_{q=0}^{n-1} q^m p^q, by doubling the run of terms one bit of n
    at a time, S_m(2L) = S_m(L) + p^L sum_i C(m, i) L^(m-i) S_i(L): O(log n) operations, every
    term positive (no cancellation, unlike the closed forms' 1/(1-p)^(m+1) at p near 1)."""
    s0 = s1 = s2 = s3 = 0.0
    length, power = 0, 1.0  # the run's length L and p^L
    for bit in bin(n)[2:] if n > 0 else "":
        n1, n2 = float(length), float(length) * length
        s0, s1, s2, s3 = (
            s0 + power * s0,
            s1 + power * (s1 + n1 * s0),
            s2 + power * (s2 + 2.0 * n1 * s1 + n2 * s0),
            s3 + power * (s3 + 3.0 * n1 * s2 + 3.0 * n2 * s1 + n2 * n1 * s0),
        )
        length, power = 2 * length, power * power
        if bit == "1":  # one more term, q = L
            q = float(length)
            s0, s1, s2, s3 = s0 + power, s1 + power * q, s2 + power * q * q, s3 + power * q * q * q
            length, power = length + 1, power * p
    return s0, s1, s2, s3


def _jerk_breaks(profile: RawProfile, after: float) -> list[float]:
    """The times past ``after`` at which the raw profile's jerk may change (sorted; constant
    jerk between): the S-curve's boundaries, a retarget's segments, a chain's junction, and the
    end (at rest after it: the first profile of a chain can end before its junction)."""
    if isinstance(profile, SCurve):
        return [t for t in profile.boundary_times[1:] if t > after]
    if isinstance(profile, JerkProfile):
        return [t for t in accumulate(dt for _, dt in profile.segments) if t > after]
    if isinstance(profile, Chained):
        at = profile.at
        then = [at + t for t in _jerk_breaks(profile.then, after - at)]
        if after >= at:
            return then
        return [t for t in _jerk_breaks(profile.first, after) if t < at] + [at] + then
    raise TypeError(f"the smoother's landing needs the jerk segments of a {type(profile).__name__}")


def _geometric_sum(profile: RawProfile, period_s: float, p: float, lo: int, hi: int) -> float:
    """sum_{i=lo}^{hi} p^(hi-i) (x_raw(i T) - target), the raw profile sampled at the ticks, in
    closed form: on the ticks of one constant-jerk piece, counted back q ticks from its last
    tick i_b (state X, V, A there, jerk J), x_raw = X - V T q + A (T q)^2 / 2 - J (T q)^3 / 6, so
    the piece's sum is p^(hi-i_b) (X S0 - V T S1 + A T^2 S2 / 2 - J T^3 S3 / 6) (``_moments``):
    one sample and one jerk per piece, whatever the number of ticks."""
    t = period_s
    firsts = [lo]
    for b in _jerk_breaks(profile, lo * t):
        i = math.ceil(b / t)  # the first tick at or after the break: it samples the next piece
        while (i - 1) * t >= b:
            i -= 1
        while i * t < b:
            i += 1
        if i > hi:
            break
        if i > firsts[-1]:
            firsts.append(i)
    total = 0.0
    for i_a, i_b in zip(firsts, [i - 1 for i in firsts[1:]] + [hi], strict=True):
        x, v, a = profile.sample(i_b * t)
        jerk = profile.jerk(i_b * t)
        s0, s1, s2, s3 = _moments(p, i_b - i_a + 1)
        piece = (x - profile.target) * s0 - v * t * s1 + a * t * t * s2 / 2.0 - jerk * t**3 * s3 / 6.0
        total += p ** (hi - i_b) * piece
    return total


class AccelerationSmoother:
    """The paper's acceleration smoother (unit DC gain), IIR or truncated; module doc.

    Computed on-line: ``sample(k)`` for the next tick costs one S-curve sample and the one-line
    recursion (earlier ticks are kept, so any k can be asked for; asking far ahead computes the
    ticks in between).  Planning a move costs the S-curve and, for the IIR's landing tick, one
    sample per constant-jerk piece of it (``_iir_landing_tick``).

    ``resume=(move, k)``: a retarget at tick k of ``move`` (``profile`` is the chained raw
    profile, the same as ``move``'s before k): the recursion continues from ``move``'s state at
    tick k, which is kept, instead of being run again from the start (earlier ticks are
    ``move``'s).
    """

    ticks: int

    def __init__(
        self,
        profile: RawProfile,
        period_s: float,
        params: SmootherParams,
        resume: tuple[AccelerationSmoother, int] | None = None,
    ) -> None:
        self.profile = profile
        self.period_s = period_s
        self.params = params
        self.target = profile.target
        self._raw = Unshaped(profile, period_s)
        self._n_raw = self._raw.ticks
        self.raw_ticks = self._n_raw
        self._p = math.exp(-period_s / params.tau_s)
        self._iir = params.form == "iir"
        if self._iir:
            self._taps = 0
            self._p_taps = 0.0
            self._c = 1.0 - self._p
        else:
            self._taps = round(params.landing_s / period_s) + 1
            self._p_taps = self._p**self._taps
            self._c = (1.0 - self._p) / (1.0 - self._p_taps)
        start = profile.start
        self._prev: AccelerationSmoother | None = None
        if resume is None:
            k0, state = 0, (start, 0.0, 0.0)
            self._raw_prev = (start, start)  # raw positions at k-2, k-1
            before = [0.0] * self._taps  # u at ticks 1 - taps .. 0
        else:
            self._prev, k0 = resume
            state = self._prev.sample(k0)
            self._raw_prev = (self._raw_x(k0 - 1), self._raw_x(k0))
            if k0 < self._prev.ticks:
                before = [self._prev._u_at(i) for i in range(k0 + 1 - self._taps, k0 + 1)]
            elif self._iir:  # landed: the filter goes on from its state unsnapped, as it always did
                state, before = self._prev._unsnapped(k0), []
            else:  # landed: at rest on its target, and so is its raw profile
                self._raw_prev = (state[0], state[0])
                before = [0.0] * self._taps
        self._base = k0  # the tick of the kept lists' first entry
        self._ubase = k0 + 1 - self._taps  # the tick of ``_u``'s first entry
        self._x, self._v, self._a = [state[0]], [state[1]], [state[2]]
        self._u = before
        self.landing_residual: tuple[float, float] | None = None
        self._before_snap = (self.target, 0.0, 0.0)
        if self._n_raw == 0:
            self.ticks = 0
        elif self._iir:
            self.ticks = self._iir_landing_tick(k0, state[0], state[1])
        else:
            self.ticks = self._n_raw + self._taps - 1

    def _raw_x(self, k: int) -> float:
        if k <= 0:
            return self.profile.start
        return self._raw.sample(k)[0] if k < self._n_raw else self.target

    def _u_at(self, k: int) -> float:
        return self._u[k - self._ubase]

    def _unsnapped(self, k: int) -> tuple[float, float, float]:
        """The IIR's state at tick k >= ``ticks`` as its recursion has it without the snap (what
        a retarget after the landing continues, as the smoother run again from the start did),
        in closed form: past the S-curve's last input u (tick n + 1) a decays as p^j, and v, x
        are its sums, v + T a sum_{i=1}^{j} p^i and x + T j v + T^2 a p / (1-p) (j - sum p^i)."""
        x, v, a = self._before_snap
        j = k - self.ticks
        p, t = self._p, self.period_s
        if j and self.ticks == self._n_raw:  # u[n+1] (the S-curve's last sample leaving) first
            a = p * a + self._c * (self._raw_x(self.ticks - 1) - self.target) / (t * t)
            v += t * a
            x += t * v
            j -= 1
        g = p * (1.0 - p**j) / (1.0 - p)
        return (x + t * j * v + t * t * a * p / (1.0 - p) * (j - g), v + t * a * g, a * p**j)

    def _iir_landing_tick(self, k0: int, x0: float, v0: float) -> int:
        """The landing rule's tick, in closed form (bounded work, no recursion run).

        The recursion from a state at rest (or one it reached) is the position filter
        x[k] = p x[k-1] + (1-p) r[k] of the raw samples r (the smoother and the double
        integration are linear and commute), and v[k] = (x[k] - x[k-1]) / T.  So with n the
        S-curve's end (r = target from n on) and e = x[top] - target at top = max(n-1, k0):
        e = p^(top-k0) (x[k0] - target) + (1-p) sum_{i=k0+1}^{top} p^(top-i) (r[i] - target)
        (``_geometric_sum``), and after top, e[top+j] = p^j e and v[top+j] = -(1-p) p^(j-1) e / T,
        both falling with j: the first j that meets the rule is found from logarithms and checked
        against its neighbour (within a step of the estimate: they differ by rounding only).
        """
        tol, speed = self.params.landing_tol, self.params.landing_speed
        p, t, n = self._p, self.period_s, self._n_raw
        if k0 >= n and abs(x0 - self.target) <= tol and abs(v0) < speed:
            self.landing_residual = (x0 - self.target, v0)
            self._before_snap = (x0, v0, self._a[0])
            return k0
        top = max(n - 1, k0)
        e = x0 - self.target
        if top > k0:
            e = p ** (top - k0) * e + (1.0 - p) * _geometric_sum(self.profile, t, p, k0 + 1, top)
        mag = abs(e)

        def lands(j: int) -> bool:
            return p**j * mag <= tol and (1.0 - p) * p ** (j - 1) * mag / t < speed

        j = 1
        if mag > 0.0:
            rate = -math.log(p)
            need = max(math.log(mag / tol), math.log((1.0 - p) * mag / (p * t * speed)))
            j = max(1, math.ceil(need / rate))
            while j > 1 and lands(j - 1):
                j -= 1
            while not lands(j):
                j += 1
        if top + j > n + math.ceil(IIR_MAX_TAIL_S / t) + 1:
            raise ValueError(
                f"iir smoother: no landing within {IIR_MAX_TAIL_S:g} s of the S-curve's end "
                f"(tolerance {tol:g}, speed {speed:g})"
            )
        return top + j

    def _advance(self) -> None:
        """Compute tick k = the next one: u[k], the recursion, the two integrations."""
        k = self._base + len(self._x)
        t = self.period_s
        x0 = self._raw.sample(k)[0] if k < self._n_raw else self.target
        x2, x1 = self._raw_prev
        self._raw_prev = (x1, x0)
        u = (x0 - 2.0 * x1 + x2) / (t * t)
        self._u.append(u)
        old = self._u_at(k - self._taps) if self._taps else 0.0
        a = self._p * self._a[-1] + self._c * (u - self._p_taps * old)
        v = self._v[-1] + t * a
        x = self._x[-1] + t * v
        if k == self.ticks:
            self.landing_residual = (x - self.target, v)  # before the snap, for tests
            self._before_snap = (x, v, a)
            x, v, a = self.target, 0.0, 0.0
        self._x.append(x)
        self._v.append(v)
        self._a.append(a)

    def sample(self, k: int) -> tuple[float, float, float]:
        if k >= self.ticks:
            while self._base + len(self._x) <= self.ticks:
                self._advance()
            return (self.target, 0.0, 0.0)
        if k <= 0:
            return (self.profile.start, 0.0, 0.0)
        if k < self._base and self._prev is not None:
            return self._prev.sample(k)
        while self._base + len(self._x) <= k:
            self._advance()
        i = k - self._base
        return (self._x[i], self._v[i], self._a[i])

    def _commands(self) -> list[tuple[float, float, float]]:
        """The command at ticks 0..ticks; the IIR's last one as the recursion had it before the
        snap (its peaks are the filter's, the snap's jump is ``landing_residual``)."""
        out = [self.sample(k) for k in range(self.ticks + 1)]
        if self._iir and self.ticks:
            out[-1] = self._before_snap
        return out

    @property
    def peak_velocity(self) -> float:
        return max(abs(v) for _, v, _ in self._commands())

    @property
    def peak_acceleration(self) -> float:
        return max(abs(a) for _, _, a in self._commands())

    @property
    def peak_jerk(self) -> float:
        acc = [a for _, _, a in self._commands()]
        return max((abs(acc[k] - acc[k - 1]) for k in range(1, len(acc))), default=0.0) / self.period_s


def plan_smoothed(
    starts: list[float],
    targets: tuple[float, ...] | list[float],
    limits: list[AxisLimits],
    period_s: float,
    params: SmootherParams | list[SmootherParams],
) -> list[AccelerationSmoother]:
    """Synchronised S-curves, each smoothed (``params`` one for all axes, or one per axis); the
    kernel keeps every axis within its limits."""
    profiles = plan_synchronized(starts, targets, limits)
    per_axis = params if isinstance(params, list) else [params] * len(profiles)
    return [AccelerationSmoother(p, period_s, q) for p, q in zip(profiles, per_axis, strict=True)]


def iir_step_response(p: float, n: int) -> list[float]:
    """Closed form of the unit-gain smoother's response to a unit step: 1 - p^(k+1), k = 0..n-1."""
    return [1.0 - p ** (k + 1) for k in range(n)]


def iir_filter(u: list[float], p: float) -> list[float]:
    """The smoother's recurrence a[k] = p a[k-1] + (1-p) u[k] on a sequence (a[-1] = 0)."""
    out = []
    a = 0.0
    for x in u:
        a = p * a + (1.0 - p) * x
        out.append(a)
    return out


# --- input shapers (mode-aware command shaping) ---------------------------------------------


@dataclass(frozen=True)
class Impulses:
    """An input shaper: impulses of amplitude A_i at times t_i (s), sum A_i = 1, t_0 = 0."""

    times_s: tuple[float, ...]
    amplitudes: tuple[float, ...]

    @property
    def duration_s(self) -> float:
        return self.times_s[-1]

    def convolve(self, other: Impulses) -> Impulses:
        """The two-mode shaper: every impulse of one at every impulse of the other."""
        pairs: dict[float, float] = {}
        for t1, a1 in zip(self.times_s, self.amplitudes, strict=True):
            for t2, a2 in zip(other.times_s, other.amplitudes, strict=True):
                key = round(t1 + t2, 12)
                pairs[key] = pairs.get(key, 0.0) + a1 * a2
        times = tuple(sorted(pairs))
        return Impulses(times, tuple(pairs[t] for t in times))

    def residual(self, frequency_hz: float, damping_ratio: float) -> float:
        """Residual vibration ratio V(f, zeta): the shaped over the unshaped response amplitude
        of a mode to an impulse (Singer & Seering's percentage residual vibration / 100)."""
        w = 2 * math.pi * frequency_hz
        wd = w * math.sqrt(max(1e-12, 1 - damping_ratio**2))
        tn = self.times_s[-1]
        c = s = 0.0
        for t, a in zip(self.times_s, self.amplitudes, strict=True):
            e = a * math.exp(-damping_ratio * w * (tn - t))
            c += e * math.cos(wd * t)
            s += e * math.sin(wd * t)
        return math.hypot(c, s)


def _k_factor(damping_ratio: float) -> float:
    return math.exp(-damping_ratio * math.pi / math.sqrt(1 - damping_ratio**2))


def zv_shaper(frequency_hz: float, damping_ratio: float) -> Impulses:
    """Zero vibration (Singer & Seering 1990): two impulses half a damped period apart."""
    k = _k_factor(damping_ratio)
    half = 0.5 / (frequency_hz * math.sqrt(1 - damping_ratio**2))
    return Impulses((0.0, half), (1 / (1 + k), k / (1 + k)))


def zvd_shaper(frequency_hz: float, damping_ratio: float) -> Impulses:
    """Zero vibration and derivative: three impulses, robust to frequency error."""
    k = _k_factor(damping_ratio)
    half = 0.5 / (frequency_hz * math.sqrt(1 - damping_ratio**2))
    d = (1 + k) ** 2
    return Impulses((0.0, half, 2 * half), (1 / d, 2 * k / d, k * k / d))


def ei_shaper(frequency_hz: float, damping_ratio: float, tolerance: float = 0.05) -> Impulses:
    """Extra-insensitive shaper (Singhose, Seering & Singer 1994): residual ``tolerance`` at
    the design frequency, zero at two frequencies either side, so the band where the residual
    stays under ``tolerance`` is wider than ZVD's for the same duration.

    Closed form of the undamped EI, A = ((1+V)/4, (1-V)/2, (1+V)/4) at (0, Td/2, Td), with the
    damped period and each impulse weighted by the decay over its delay (exact at zero damping;
    for the belts' damping ratios, under 0.07, the residual stays within the tolerance band:
    ``tests/test_shapers.py`` checks it on the sensitivity curve).
    """
    v = tolerance
    k = _k_factor(damping_ratio)
    half = 0.5 / (frequency_hz * math.sqrt(1 - damping_ratio**2))
    raw = ((1 + v) / 4, (1 - v) / 2 * k, (1 + v) / 4 * k * k)
    total = sum(raw)
    return Impulses((0.0, half, 2 * half), tuple(a / total for a in raw))


def _decayed(
    times_in_periods: tuple[float, ...], raw: tuple[float, ...], frequency_hz: float, damping_ratio: float
) -> Impulses:
    """Impulses at ``times_in_periods`` damped periods with undamped amplitudes ``raw``, each
    weighted by the mode's decay over its delay, exp(-zeta w t), and renormalised to unit sum
    (the same damped extension as ``ei_shaper``; exact at zero damping)."""
    td = 1.0 / (frequency_hz * math.sqrt(1 - damping_ratio**2))
    w = 2 * math.pi * frequency_hz
    times = tuple(c * td for c in times_in_periods)
    weighted = tuple(a * math.exp(-damping_ratio * w * t) for a, t in zip(raw, times, strict=True))
    total = sum(weighted)
    return Impulses(times, tuple(a / total for a in weighted))


def mzv_shaper(frequency_hz: float, damping_ratio: float) -> Impulses:
    """Modified zero vibration (MZV, Singhose's three-impulse shaper with 3/8-period spacing):
    amplitudes (1 - 1/sqrt 2, sqrt 2 - 1, 1 - 1/sqrt 2) at (0, 3 Td/8, 3 Td/4).  Their phasors
    at the design frequency, at 0, 135 and 270 degrees, sum to zero; it is shorter than ZVD
    (0.75 Td against Td) and more robust than ZV."""
    a = 1.0 - 1.0 / math.sqrt(2.0)
    return _decayed((0.0, 0.375, 0.75), (a, math.sqrt(2.0) - 1.0, a), frequency_hz, damping_ratio)


def ei2_shaper(frequency_hz: float, damping_ratio: float, tolerance: float = 0.05) -> Impulses:
    """Two-hump extra-insensitive shaper (Singhose, Porter, Kenison & Kriikku 1997): four
    impulses half a damped period apart, amplitudes (a, 1/2 - a, 1/2 - a, a) with
    a = (3 X^2 + 2 X + 3 V^2) / (16 X), X = (V^2 (sqrt(1 - V^2) + 1))^(1/3).  The residual is
    zero at the design frequency and rises to exactly ``tolerance`` V on two humps either side:
    the band under V is about 1.8x that of the one-hump EI, for 1.5 Td instead of Td."""
    v2 = tolerance * tolerance
    x = (v2 * (math.sqrt(1.0 - v2) + 1.0)) ** (1.0 / 3.0)
    a = (3 * x * x + 2 * x + 3 * v2) / (16 * x)
    return _decayed((0.0, 0.5, 1.0, 1.5), (a, 0.5 - a, 0.5 - a, a), frequency_hz, damping_ratio)


SHAPER_METHODS = ("zv", "zvd", "mzv", "ei", "ei2")


def design_shaper(
    method: str, f1_hz: float, z1: float, f2_hz: float = 0.0, z2: float = 0.0, ei_tolerance: float = 0.05
) -> Impulses:
    """``zv``, ``zvd``, ``mzv``, ``ei``, ``ei2`` (two-hump EI) on the first mode; ``A+B``
    convolves shaper A on the first mode with shaper B on the second (the two-mode shaper)."""

    def one(name: str, f: float, z: float) -> Impulses:
        if name == "zv":
            return zv_shaper(f, z)
        if name == "zvd":
            return zvd_shaper(f, z)
        if name == "mzv":
            return mzv_shaper(f, z)
        if name == "ei":
            return ei_shaper(f, z, ei_tolerance)
        if name == "ei2":
            return ei2_shaper(f, z, ei_tolerance)
        raise ValueError(f"unknown shaper {name!r} in {method!r}")

    base, _, second = method.partition("+")
    imp = one(base, f1_hz, z1)
    if second:
        if f2_hz <= 0:
            raise ValueError(f"two-mode shaper {method!r} needs a second mode frequency")
        imp = imp.convolve(one(second, f2_hz, z2))
    return imp


class InputShaped:
    """The S-curve convolved with impulses, on-line: x[k] = sum_i A_i x_raw(kT - t_i).

    The S-curve is analytic, so fractional delays are exact; the command is a convex
    combination of S-curve states and so keeps its limits, and it completes (exactly on target)
    at the first tick after the S-curve's end plus the shaper's duration.
    """

    def __init__(self, profile: RawProfile, period_s: float, impulses: Impulses) -> None:
        self.profile = profile
        self.period_s = period_s
        self.impulses = impulses
        self.target = profile.target
        end = profile.duration + impulses.duration_s
        self.ticks = math.ceil(end / period_s - 1e-9) if profile.duration > 0 else 0
        self.raw_ticks = math.ceil(profile.duration / period_s - 1e-9) if profile.duration > 0 else 0
        self._pairs = tuple(zip(impulses.times_s, impulses.amplitudes, strict=True))
        self._scurve = profile if isinstance(profile, SCurve) else None

    def sample(self, k: int) -> tuple[float, float, float]:
        if k >= self.ticks:
            return (self.target, 0.0, 0.0)
        t = k * self.period_s
        if self._scurve is not None:  # the same sum, one call (``SCurve.weighted_sum``)
            return self._scurve.weighted_sum(t, self._pairs)
        x = v = a = 0.0
        prof = self.profile
        for ti, ai in self._pairs:
            xi, vi, acc = prof.sample(t - ti)
            x += ai * xi
            v += ai * vi
            a += ai * acc
        return (x, v, a)

    def state(self, t: float) -> tuple[float, float, float, float]:
        """The continuous command at time t [s] since the start: (x, v, a, jerk)."""
        x = v = a = j = 0.0
        prof = self.profile
        for ti, ai in self._pairs:
            xi, vi, acc = prof.sample(t - ti)
            x += ai * xi
            v += ai * vi
            a += ai * acc
            j += ai * prof.jerk(t - ti)
        return (x, v, a, j)


def jerk_time_limits(limits: AxisLimits, frequency_hz: float, k: int = 1) -> AxisLimits:
    """Limits whose jerk phase lasts a whole number of periods of f (where a_max is reached):
    an acceleration ramp of that length has a spectral zero at f, so the move leaves the mode
    (nearly) still.  The phase lasts k / f, or the fewest whole periods beyond k whose jerk
    a_max f / periods stays within ``limits.j_max`` (a mode above j_max / a_max = 20 Hz at the
    standard limits would otherwise ask for more jerk than the axis allows)."""
    periods = max(k, math.ceil(limits.a_max * frequency_hz / limits.j_max * (1 - 1e-12)))
    return AxisLimits(limits.v_max, limits.a_max, limits.a_max * frequency_hz / periods)
