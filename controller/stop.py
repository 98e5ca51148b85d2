"""Controlled stop (quick stop) along the planned path, from any state of a move.

The synchronised axes of a move are time-scaled, not proportional, so the joint-space path of a
move is a curve, and per-axis stops would leave it.  A stop here is a *time law* on the planned
path instead: the command at stop tick m is ``P(sigma_m)``, with ``P`` the move's own commanded
path and ``sigma`` its path parameter (in ticks of the move), decelerated from the move's own
rate (d sigma/dt = 1, on schedule) to rest.  Every commanded point lies on the planned path by
construction; between the move's ticks the path is the 4-point Lagrange cubic through its
commanded samples (``PathSampler``), which departs from their polyline by far less than a count.

The time law is bang-bang in the path jerk beta = d^3 sigma/dt^3, with the joint limits mapped
through the path derivatives d1 = dP/dsigma, d2, d3 (chain rule, per axis i)::

    v_i = d1 w                      w = d sigma/dt      (ticks of path per tick)
    a_i = d2 w^2 + d1 alpha         alpha = dw/dt
    j_i = d3 w^3 + 3 d2 w alpha + d1 beta

Per tick, beta is the most negative value that keeps every |j_i| <= J_i and drives alpha to the
most negative value with every |a_i| <= A_i; when braking on would leave too little path jerk to
bring alpha and w to zero together, the release starts: alpha rises at the constant path jerk
gamma = alpha^2 / (2 w), which lands w = 0 and alpha = 0 at the same instant (a closed form, so
the stop ends exactly at rest).  That is the minimum-time jerk-limited stop where the path is
straight (both axes cruising); on a curved stretch it is a greedy approximation of it.

The plan is checked before it is handed out, on what the drive will see: the finite differences
of the commanded positions (three ticks of the move before the stop, the stop, the hold after)
must stay within V, A, J.  A plan that does not is made again with every limit scaled down
(``MARGINS`` in turn, then one scale between the first that passes and the last that failed);
``StopPlan.margin`` records the scale used; the move's own remainder is the stop when no time law
is shorter.  Planning costs a pass over the stop's ticks per scale tried, at the tick that asks
for it (``scara stops`` measures it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

#: The limit scales tried in turn until the check passes (then one between that and the last
#: failed one; then the move's own remainder).
MARGINS = (1.0, 0.95, 0.85, 0.7, 0.5, 0.2)
#: Finite-difference slack on the check (floating-point rounding of positions ~1e3 rad).
CHECK_SLACK = 1e-6
#: A stop never takes longer than this many ticks (a guard against a stalled time law).
MAX_STOP_TICKS = 100_000
#: Integration steps of the time law per loop tick.
SUBSTEPS = 4
#: The release is timed on at least this share of the jerk limit (the path's own jerk terms,
#: which take the rest now, fade as the path speed falls).
RELEASE_FLOOR = 0.5


@dataclass(frozen=True)
class StopLimits:
    """One axis's quick-stop limits (motor rad/s, rad/s^2, rad/s^3)."""

    v_max: float
    a_max: float
    j_max: float


class PathSampler:
    """The planned path of every axis as a function of the path parameter sigma (in ticks).

    ``sample(k)`` gives the commanded positions at integer tick k of the move; between ticks the
    path is the move's own continuous command where the shaper has one (``exact``: per axis
    position and derivatives at sigma), else the Lagrange cubic through ticks k-1 .. k+2
    (samples cached, fetched on demand).
    """

    def __init__(
        self,
        sample: Callable[[int], Sequence[float]],
        n_axes: int,
        exact: Callable[[float], list[tuple[float, float, float, float]]] | None = None,
    ) -> None:
        self._sample = sample
        self._exact = exact
        self._cache: dict[int, tuple[float, ...]] = {}
        self.n_axes = n_axes

    def at(self, k: int) -> tuple[float, ...]:
        got = self._cache.get(k)
        if got is None:
            got = tuple(self._sample(k))
            self._cache[k] = got
        return got

    def derivatives(self, sigma: float) -> list[tuple[float, float, float, float]]:
        """Per axis (P, dP/dsigma, d2P/dsigma2, d3P/dsigma3) at ``sigma``."""
        if self._exact is not None:
            return self._exact(sigma)
        k = math.floor(sigma)
        u = sigma - k
        p0, p1, p2, p3 = self.at(k - 1), self.at(k), self.at(k + 1), self.at(k + 2)
        out = []
        for i in range(self.n_axes):
            a, b, c, d = p0[i], p1[i], p2[i], p3[i]
            c1 = -a / 3.0 - b / 2.0 + c - d / 6.0
            c2 = a / 2.0 - b + c / 2.0
            c3 = (d - a) / 6.0 + (b - c) / 2.0
            out.append(
                (
                    b + u * (c1 + u * (c2 + u * c3)),
                    c1 + u * (2.0 * c2 + 3.0 * u * c3),
                    2.0 * c2 + 6.0 * u * c3,
                    6.0 * c3,
                )
            )
        return out

    def position(self, sigma: float) -> tuple[float, ...]:
        if sigma == math.floor(sigma):
            return self.at(int(sigma))
        return tuple(d[0] for d in self.derivatives(sigma))


@dataclass(frozen=True)
class StopPlan:
    """A planned stop: ``positions[m]`` is the command at tick m after the request (m = 0 is the
    request tick); from ``ticks`` on the command is ``positions[-1]`` (standstill)."""

    positions: tuple[tuple[float, ...], ...]
    sigma_start: float  # path parameter (ticks of the move) at the request
    sigma_end: float  # where on the path the stop comes to rest
    margin: float  # the limit scale the plan was made with (1: the limits themselves)
    peak_accel_ratio: float  # max |finite-difference a| / A over the axes, as checked
    peak_jerk_ratio: float
    peak_velocity_ratio: float = 0.0
    remainder: bool = False  # the move's own remainder (no time law was shorter and within limits)

    @property
    def ticks(self) -> int:
        return len(self.positions) - 1

    @property
    def final(self) -> tuple[float, ...]:
        return self.positions[-1]

    def sample(self, m: int) -> tuple[float, ...]:
        return self.positions[min(max(m, 0), len(self.positions) - 1)]


def _interval(lo: float, hi: float, d1: float, bias: float, bound: float) -> tuple[float, float]:
    """Intersect [lo, hi] with {x : |bias + d1 x| <= bound}."""
    if d1 == 0.0:
        return lo, hi
    x1, x2 = (-bound - bias) / d1, (bound - bias) / d1
    if x1 > x2:
        x1, x2 = x2, x1
    return max(lo, x1), min(hi, x2)


def _time_law(
    path: PathSampler,
    sigma0: float,
    limits: Sequence[tuple[float, float]],
    end_sigma: float,
    max_ticks: int = MAX_STOP_TICKS,
) -> list[float] | None:
    """sigma at ticks 0, 1, 2 ... after the request, ending with the rest point (units: ticks);
    None if it would take more than ``max_ticks``.

    ``limits`` per axis (A, J) in rad per tick^2 and tick^3, already scaled by the margin.  The
    law is integrated in ``SUBSTEPS`` steps per tick (constant path jerk on each).
    """
    h = 1.0 / SUBSTEPS
    sigma, w, alpha = sigma0, 1.0, 0.0
    out = [sigma]
    tiny = 1e-15
    for n in range(1, MAX_STOP_TICKS * SUBSTEPS):
        if len(out) > max_ticks + 1:
            return None
        if sigma >= end_sigma:  # ran into the move's own end: it is at rest there
            out.append(end_sigma)
            return out
        ders = path.derivatives(sigma)
        if all(abs(d1) <= tiny for _, d1, _, _ in ders):
            out.append(sigma)
            return out  # the path stands still here: stopped
        # The limits at the step's start and at its predicted end (the path's own jerk may
        # switch within the step): the step's jerk must meet both.
        lo, hi = -math.inf, math.inf
        alpha_low = -math.inf
        cap = math.inf  # the path jerk a release can count on (near rest the path's own terms fade)
        for point in (ders, path.derivatives(sigma + h * w)):
            for (_, d1, d2, d3), (acc, jerk) in zip(point, limits, strict=True):
                own, coupling = d3 * w**3, 3.0 * d2 * w * alpha
                lo, hi = _interval(lo, hi, d1, own + coupling, jerk)
                a_lo, _ = _interval(-math.inf, math.inf, d1, d2 * w * w, acc)
                alpha_low = max(alpha_low, a_lo)
                if abs(d1) > tiny:
                    cap = min(cap, max(RELEASE_FLOOR * jerk, jerk - abs(own + coupling)) / abs(d1))
        beta = _clamp((min(0.0, alpha_low) - alpha) / h, lo, hi)
        beta = max(beta, -2.0 * (w + alpha * h) / (h * h))  # never past rest within the step
        beta = min(beta, 2.0 * (1.0 - w - alpha * h) / (h * h))  # nor faster than the move
        w_next = w + h * (alpha + h * beta / 2.0)
        alpha_next = alpha + h * beta
        # Release now if braking on would need more path jerk to land than the release has.
        if alpha < 0.0 and (w_next <= 0.0 or alpha_next * alpha_next > 2.0 * w_next * cap):
            return _land(out, sigma, w, alpha, (n - 1) * h, end_sigma, max_ticks)
        sigma += h * (w + h * (alpha / 2.0 + h * beta / 6.0))
        w, alpha = w_next, alpha_next
        if w <= 0.0:
            out.append(sigma)
            return out if len(out) <= max_ticks + 1 else None
        if n % SUBSTEPS == 0:
            out.append(sigma)
    raise ArithmeticError("controlled stop: the time law did not come to rest")


def _clamp(beta: float, lo: float, hi: float) -> float:
    """``beta`` within [lo, hi]; the middle where no jerk meets every limit (the check decides)."""
    return 0.5 * (lo + hi) if lo > hi else min(max(beta, lo), hi)


def _land(
    out: list[float], sigma: float, w: float, alpha: float, t_now: float, end_sigma: float, max_ticks: int
) -> list[float] | None:
    """The last stretch in closed form: alpha rises at gamma = alpha^2 / (2 w) and reaches 0
    with w, t_end ticks from ``t_now``; ``out`` gets the ticks up to it and the rest point."""
    gamma = alpha * alpha / (2.0 * w)
    t_end = 2.0 * w / -alpha
    tick = math.floor(t_now + 1e-9) + 1
    while tick - t_now < t_end:
        tau = tick - t_now
        out.append(sigma + tau * (w + tau * (alpha / 2.0 + tau * gamma / 6.0)))
        tick += 1
    out.append(sigma + t_end * (w + t_end * (alpha / 2.0 + t_end * gamma / 6.0)))
    return [min(x, end_sigma) for x in out] if len(out) <= max_ticks + 1 else None


def _check(
    rows: Sequence[Sequence[float]], limits: Sequence[StopLimits], period_s: float
) -> tuple[float, float, float]:
    """(peak v, a, j ratio) of the finite differences of ``rows`` (positions per tick)."""
    peaks = [0.0, 0.0, 0.0]
    for i, lim in enumerate(limits):
        x = [r[i] for r in rows]
        v = [(b - a) / period_s for a, b in zip(x, x[1:], strict=False)]
        a = [(q - p) / period_s for p, q in zip(v, v[1:], strict=False)]
        j = [(q - p) / period_s for p, q in zip(a, a[1:], strict=False)]
        peaks[0] = max(peaks[0], max((abs(z) for z in v), default=0.0) / lim.v_max)
        peaks[1] = max(peaks[1], max((abs(z) for z in a), default=0.0) / lim.a_max)
        peaks[2] = max(peaks[2], max((abs(z) for z in j), default=0.0) / lim.j_max)
    return peaks[0], peaks[1], peaks[2]


def plan_stop(
    sample: Callable[[int], Sequence[float]],
    move_tick: int,
    move_ticks: int,
    limits: Sequence[StopLimits],
    period_s: float,
    exact: Callable[[float], list[tuple[float, float, float, float]]] | None = None,
) -> StopPlan:
    """The controlled stop of a move whose command at tick k is ``sample(k)``, requested at move
    tick ``move_tick`` (the command of that tick is the stop's first sample); ``move_ticks`` is
    the move's commanded completion tick (the path stands still after it); ``exact`` the
    continuous path (``PathSampler``), where the shaper has one."""
    path = PathSampler(sample, len(limits), exact)
    sigma0 = float(move_tick - 1)  # the last commanded point, reached on schedule
    pre = [path.at(move_tick - 3), path.at(move_tick - 2)]
    history = pre + [path.at(move_tick - 1)]
    # The move's own remainder is a stop too (on the path, within the move's limits): the
    # fallback, and the better one late in the move's own deceleration.
    end = max(move_tick, move_ticks)
    remaining = end - move_tick
    t2, t3 = period_s * period_s, period_s**3

    def attempt(margin: float) -> StopPlan | None:
        """The time law at ``margin`` if no longer than the remainder (else None)."""
        scaled = [(margin * lim.a_max * t2, margin * lim.j_max * t3) for lim in limits]
        sigmas = _time_law(path, sigma0, scaled, float(move_ticks), remaining - 1)
        if sigmas is None:
            return None
        positions = [path.position(s) for s in sigmas[1:]]
        return _checked(history, positions, sigma0, sigmas[-1], margin, limits, period_s)

    failed = None
    for margin in MARGINS:
        plan = attempt(margin)
        if plan is None:
            break  # longer than the move's own end (a smaller margin is longer still)
        if _within(plan):
            if failed is not None:  # one step back towards the last failed scale
                between = attempt(0.5 * (margin + failed))
                if between is not None and _within(between) and between.ticks <= plan.ticks:
                    return between
            return plan
        failed = margin
    remainder = [path.at(k) for k in range(move_tick, end + 1)]
    return replace(_checked(history, remainder, sigma0, float(end), 1.0, limits, period_s), remainder=True)


def _within(plan: StopPlan) -> bool:
    return max(plan.peak_velocity_ratio, plan.peak_accel_ratio, plan.peak_jerk_ratio) <= 1.0 + CHECK_SLACK


def _checked(
    history: list[tuple[float, ...]],
    positions: list[tuple[float, ...]],
    sigma0: float,
    sigma_end: float,
    margin: float,
    limits: Sequence[StopLimits],
    period_s: float,
) -> StopPlan:
    """The plan with its peak ratios, checked on the history, the stop and three ticks of hold."""
    rows = history + positions + [positions[-1]] * 3
    vel, acc, jerk = _check(rows, limits, period_s)
    return StopPlan(tuple(positions), sigma0, sigma_end, margin, acc, jerk, vel)


def stop_time_lower_bound(v: float, a: float, a_max: float, j_max: float) -> float:
    """The least time in which one axis at velocity ``v`` and acceleration ``a`` can come to rest
    (v = 0 and a = 0) with |a| <= a_max and |j| <= j_max, whatever its path: a lower bound for a
    stop of that axis along any path.

    Jerk-limited velocity change to zero: first bring a to the braking side; with
    d = v + a|a|/(2 j_max) the velocity at which a jerk ramp alone would zero a, the brake has
    the sign of -d and peak a_p = sqrt(j_max |v_rel| + a^2/2) (capped at a_max, then held)."""
    if v == 0.0 and a == 0.0:
        return 0.0
    s = -1.0 if v + a * abs(a) / (2.0 * j_max) > 0 else 1.0
    dv, a0 = -v * s, a * s  # now a velocity gain dv >= a0|a0|/(2J) with brake jerk positive
    peak = math.sqrt(max(0.0, j_max * dv + a0 * a0 / 2.0))
    if peak <= a_max:
        return (peak - a0) / j_max + peak / j_max
    hold = (dv - (2.0 * a_max * a_max - a0 * a0) / (2.0 * j_max)) / a_max
    return (a_max - a0) / j_max + max(0.0, hold) + a_max / j_max
