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

The stop is planned while it runs, a few ticks ahead of the commands (``StopRun``): the work
of one loop tick is bounded (``EVALS_PER_LOOP_TICK`` path evaluations, whatever the move or the
instant), where planning the whole stop at the requesting tick took 4-15 ms of Python, up to
113 ms.  Each planned tick is checked on what the drive will see (the finite differences of the
commanded positions: three ticks of the move before the stop, the stop, the hold after) against
V, A, J; a tick that fails is re-planned from the first tick not yet commanded with every limit
scaled down (``MARGINS``).  The move's own remainder is the stop where the move is already
braking and ends within ``REMAINDER_WITHIN`` of the one-axis bound.  Where no repair has room,
the command is clipped axis by axis to the limits; a clip beyond ``CLIP_LIMIT_COUNTS`` from the
path fails the stop, and the step turns the torque off (``Fault.STOP_PLAN``, the price of a
bounded tick: measured in ``docs/controller.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

#: The limit scales a repair steps down (and then again from the top, up to ``MAX_REPAIRS``).
MARGINS = (1.0, 0.99, 0.95, 0.85, 0.7, 0.5)
#: Finite-difference slack on the check (floating-point rounding of positions ~1e3 rad).
CHECK_SLACK = 1e-6
#: Ticks of the stop planned per loop tick, ahead of the commands (``StopRun.advance``).
PLAN_AHEAD_TICKS = 4
#: Repairs one stop may make (the ladder of ``MARGINS`` several times over).
MAX_REPAIRS = 60
#: The move's own remainder is the stop when it is within this factor of the one-axis bound.
REMAINDER_WITHIN = 3.0
#: A clipped command this far from the path (counts, any axis) ends the stop: the step then
#: latches ``Fault.STOP_PLAN`` (torque off).  The issue's path tolerance is one count.
CLIP_LIMIT_COUNTS = 1.0
#: Ticks a clipped command may take to settle on the rest point once the time law has landed.
MAX_SETTLE_TICKS = 100
#: A stop never takes longer than this many ticks (a guard against a stalled time law).
MAX_STOP_TICKS = 20_000
#: Integration steps of the time law per loop tick.
SUBSTEPS = 4
#: The release is timed on at least this share of the jerk limit (the path's own jerk terms,
#: which take the rest now, fade as the path speed falls).
RELEASE_FLOOR = 0.5
#: Path evaluations (``sample`` or ``exact`` calls) one planned tick may cost: two per step of
#: the time law, one for the position.  A loop tick plans ``PLAN_AHEAD_TICKS`` of them; a
#: stop's first tick also reads the three commands before it.
EVALS_PER_TICK = 2 * SUBSTEPS + 1
#: The bound on one loop tick: ``PLAN_AHEAD_TICKS`` planned (or repaired) ticks, and the ticks
#: planned on the spot where repairs left planning behind what the loop asks for (at most three,
#: on a stop's first tick: its command, the next two for the feed-forward's second difference;
#: one on later ticks), and on the first tick the three commands before the stop.
EVALS_PER_LOOP_TICK = (PLAN_AHEAD_TICKS + 3) * EVALS_PER_TICK + 3


#: The time law's state at a tick: (sigma, w, alpha, tick, done).
Snapshot = tuple[float, float, float, int, bool]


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


def _interval(lo: float, hi: float, d1: float, bias: float, bound: float) -> tuple[float, float]:
    """Intersect [lo, hi] with {x : |bias + d1 x| <= bound}."""
    if d1 == 0.0:
        return lo, hi
    x1, x2 = (-bound - bias) / d1, (bound - bias) / d1
    if x1 > x2:
        x1, x2 = x2, x1
    return max(lo, x1), min(hi, x2)


class _TimeLaw:
    """The time law, one loop tick per ``next_tick`` call (``SUBSTEPS`` steps of constant path
    jerk, each reading the path's derivatives twice: a bounded cost per tick).

    ``limits`` per axis (A, J) in rad per tick^2 and tick^3.  ``done`` once the returned sigma is
    the rest point (the release landed, the path stood still or the move's own end was reached).
    """

    def __init__(
        self,
        path: PathSampler,
        sigma0: float,
        limits: Sequence[tuple[float, float]],
        end_sigma: float,
        hard: Sequence[tuple[float, float]] | None = None,
    ) -> None:
        self.path = path
        self.limits = limits
        self.hard = limits if hard is None else hard  # the unscaled limits, where scaled ones leave no jerk
        self.end_sigma = end_sigma
        self.sigma, self.w, self.alpha = sigma0, 1.0, 0.0
        self.tick = 0  # ticks produced
        self.done = False
        self._release: tuple[float, float, float, float, float, float] | None = None

    def next_tick(self) -> float:
        """sigma at the next tick (units: ticks of the move)."""
        self.tick += 1
        if self._release is not None:
            return self._landing()
        h = 1.0 / SUBSTEPS
        tiny = 1e-15
        for sub in range(SUBSTEPS):
            sigma, w, alpha = self.sigma, self.w, self.alpha
            if sigma >= self.end_sigma:  # ran into the move's own end: it is at rest there
                return self._rest(self.end_sigma)
            ders = self.path.derivatives(sigma)
            if all(abs(d1) <= tiny for _, d1, _, _ in ders):
                return self._rest(sigma)  # the path stands still here: stopped
            # The limits at the step's start and at its predicted end (the path's own jerk may
            # switch within the step): the step's jerk must meet both.
            lo, hi = -math.inf, math.inf
            hard_lo, hard_hi = -math.inf, math.inf
            alpha_low = -math.inf
            cap = math.inf  # the path jerk a release can count on (near rest the path's terms fade)
            limits = list(zip(self.limits, self.hard, strict=True))
            for point in (ders, self.path.derivatives(sigma + h * w)):
                for (_, d1, d2, d3), ((acc, jerk), (_, stiff)) in zip(point, limits, strict=True):
                    own, coupling = d3 * w**3, 3.0 * d2 * w * alpha
                    lo, hi = _interval(lo, hi, d1, own + coupling, jerk)
                    hard_lo, hard_hi = _interval(hard_lo, hard_hi, d1, own + coupling, stiff)
                    a_lo, _ = _interval(-math.inf, math.inf, d1, d2 * w * w, acc)
                    alpha_low = max(alpha_low, a_lo)
                    if abs(d1) > tiny:
                        cap = min(cap, max(RELEASE_FLOOR * jerk, jerk - abs(own + coupling)) / abs(d1))
            if lo > hi:  # the path's own jerk leaves the scaled limits no room: the limits
                lo, hi = hard_lo, hard_hi
            if hi > 0.0:  # a release's jerk starts now, on top of the path's own
                cap = min(cap, hi)
            beta = _clamp((min(0.0, alpha_low) - alpha) / h, lo, hi)
            beta = max(beta, -2.0 * (w + alpha * h) / (h * h))  # never past rest within the step
            beta = min(beta, 2.0 * (1.0 - w - alpha * h) / (h * h))  # nor faster than the move
            w_next = w + h * (alpha + h * beta / 2.0)
            alpha_next = alpha + h * beta
            # Release now if braking on would need more path jerk to land than the release has.
            if alpha < 0.0 and (w_next <= 0.0 or alpha_next * alpha_next > 2.0 * w_next * cap):
                gamma = alpha * alpha / (2.0 * w)
                self._release = (sigma, w, alpha, gamma, self.tick - 1 + sub * h, 2.0 * w / -alpha)
                return self._landing()
            self.sigma = sigma + h * (w + h * (alpha / 2.0 + h * beta / 6.0))
            self.w, self.alpha = w_next, alpha_next
            if self.w <= 0.0:
                return self._rest(self.sigma)
        return self.sigma

    def snapshot(self) -> Snapshot:
        """(sigma, w, alpha, tick, done) at the last tick produced (a release as its state)."""
        if self._release is None or self.done:
            return (self.sigma, self.w, self.alpha, self.tick, self.done)
        sigma, w, alpha, gamma, t_release, _ = self._release
        tau = self.tick - t_release
        return (
            sigma + tau * (w + tau * (alpha / 2.0 + tau * gamma / 6.0)),
            w + tau * (alpha + tau * gamma / 2.0),
            alpha + tau * gamma,
            self.tick,
            False,
        )

    def restore(self, snap: Snapshot, limits: Sequence[tuple[float, float]]) -> None:
        """Continue from ``snap`` with ``limits`` (braking again: a release is decided anew)."""
        self.sigma, self.w, self.alpha, self.tick, self.done = snap
        self.limits = limits
        self._release = None

    def _rest(self, sigma: float) -> float:
        self.done = True
        self.sigma, self.w, self.alpha = sigma, 0.0, 0.0
        return sigma

    def _landing(self) -> float:
        """The last stretch in closed form: alpha rises at gamma = alpha^2 / (2 w) from the
        release and reaches 0 with w, t_end ticks after it."""
        assert self._release is not None
        sigma, w, alpha, gamma, t_release, t_end = self._release
        tau = min(self.tick - t_release, t_end)
        at = min(sigma + tau * (w + tau * (alpha / 2.0 + tau * gamma / 6.0)), self.end_sigma)
        if tau >= t_end:
            return self._rest(at)
        return at


def _clamp(beta: float, lo: float, hi: float) -> float:
    """``beta`` within [lo, hi]; the middle where no jerk meets every limit (the guard decides)."""
    return 0.5 * (lo + hi) if lo > hi else min(max(beta, lo), hi)


class StopRun:
    """A controlled stop planned while it runs: ``advance()`` once per loop tick plans up to
    ``PLAN_AHEAD_TICKS`` more ticks of it (at most ``EVALS_PER_TICK`` path evaluations each);
    ``command(m)`` is the command at stop tick m (m = 0 is the request tick); from ``ticks`` on
    (``None`` while unknown) the command is ``final``.

    Every planned tick is checked as it is made, on the finite differences the drive will see
    (three commands of the move before it, the stop, three ticks of hold after it).  A tick that
    breaks a limit is repaired: the law goes back to the first tick not yet commanded and
    continues from its state there with every limit scaled by the next of ``MARGINS``.  Planning
    runs ahead of the commands by up to ``PLAN_AHEAD_TICKS`` per tick, so a repair usually has
    room; where it has none, the command is clipped to the limits axis by axis
    (``clipped_ticks``; ``max_clip_counts``, how far from the path, thousandths of a count on the
    standard moves).  A clip of more than ``CLIP_LIMIT_COUNTS`` is a failed stop (``failed``: the
    step latches ``Fault.STOP_PLAN``, torque off).  The move's own
    remainder is the stop when it is within ``REMAINDER_WITHIN`` of the slower axis's one-axis
    bound from the request's state (``stop_time_lower_bound``), where no time law is shorter.
    """

    def __init__(
        self,
        sample: Callable[[int], Sequence[float]],
        move_tick: int,
        move_ticks: int,
        limits: Sequence[StopLimits],
        period_s: float,
        exact: Callable[[float], list[tuple[float, float, float, float]]] | None = None,
        counts_per_rad: Sequence[float] | None = None,
    ) -> None:
        self.path = PathSampler(sample, len(limits), exact)
        self.limits = list(limits)
        self.period_s = period_s
        self.sigma_start = float(move_tick - 1)  # the last commanded point, reached on schedule
        self.sigma_end = self.sigma_start
        self._move_tick = move_tick
        self._end = max(move_tick, move_ticks)
        t = period_s
        self._bounds = [(x.v_max * t, x.a_max * t * t, x.j_max * t**3) for x in limits]
        self._cpr = list(counts_per_rad) if counts_per_rad is not None else [1.0] * len(limits)
        self._history = [self.path.at(move_tick - back) for back in (3, 2, 1)]
        self.remainder = self._remainder_is_the_stop(move_ticks - move_tick)
        self.margin = 1.0
        unscaled = self._scaled(1.0)
        self._law = _TimeLaw(self.path, self.sigma_start, unscaled, float(move_ticks), unscaled)
        self.planned: list[tuple[float, ...]] = []  # checked commands, stop tick 0 on
        self._snaps: list[Snapshot] = []  # the law's state after each planned tick
        self.commanded = 0  # ticks handed out (never replanned)
        self.ticks: int | None = None
        self.repairs = 0
        self.failed = False  # a clipped command left the path by more than CLIP_LIMIT_COUNTS
        self._settle = 0
        self.clipped_ticks = 0
        self.max_clip_counts = 0.0

    def _scaled(self, margin: float) -> list[tuple[float, float]]:
        t = self.period_s
        return [(margin * x.a_max * t * t, margin * x.j_max * t**3) for x in self.limits]

    def _remainder_is_the_stop(self, remaining: int) -> bool:
        """The move's own remainder, where it is already braking (the slower axis's velocity and
        acceleration of opposite signs) and ends within ``REMAINDER_WITHIN`` of the one-axis
        bound: there the time law, which cannot brake much harder than the move, would be
        longer (and its release meets the move's own jerk)."""
        t = self.period_s
        x0, x1, x2 = self._history
        lower, braking = 0.0, False
        for i, lim in enumerate(self.limits):
            v = (x2[i] - x1[i]) / t
            a = (x2[i] - 2.0 * x1[i] + x0[i]) / (t * t)
            bound = stop_time_lower_bound(v, a, lim.a_max, lim.j_max)
            if bound > lower:
                lower, braking = bound, v * a < 0.0
        return braking and remaining * t <= REMAINDER_WITHIN * lower

    @property
    def final(self) -> tuple[float, ...] | None:
        return self.planned[self.ticks] if self.ticks is not None else None

    def advance(self) -> None:
        """One loop tick's planning: up to ``PLAN_AHEAD_TICKS`` ticks."""
        for _ in range(PLAN_AHEAD_TICKS):
            if self.ticks is not None or self.failed:
                return
            self._plan_one()

    def command(self, m: int) -> tuple[float, ...]:
        """The command at stop tick ``m``; plans on the spot only if planning fell behind."""
        while self.ticks is None and not self.failed and len(self.planned) <= m:
            self._plan_one()
        if len(self.planned) <= m:  # failed: the last command (the step turns torque off)
            return self.planned[-1] if self.planned else self._history[-1]
        self.commanded = max(self.commanded, m + 1)
        return self.planned[m if self.ticks is None else min(m, self.ticks)]

    def _rows(self, n: int) -> list[tuple[float, ...]]:
        """The three commands before stop tick ``n``."""
        rows = (self._history + self.planned[max(0, n - 3) : n])[-3:]
        return rows

    def _plan_one(self) -> None:
        n = len(self.planned)
        if self.remainder:
            k = min(self._move_tick + n, self._end)
            point, at_rest = self.path.at(k), k >= self._end
            self.sigma_end = float(k)
        elif self._law.done:  # landed; clipped commands on their way to the rest point
            point, at_rest = self.path.position(self.sigma_end), True
            self._settle += 1
            if self._settle > MAX_SETTLE_TICKS:
                self.failed = True
        else:
            sigma = self._law.next_tick()
            point, at_rest = self.path.position(sigma), self._law.done
            self.sigma_end = sigma
        rows = self._rows(n)
        held = [point] * (4 if at_rest else 1)  # at rest: three ticks of hold after it
        if not self._within(rows + held) and not self.remainder and self._repair(n):
            return
        settled = self._within(rows + held)
        if not self._within(rows + [point]):
            point = self._clip(rows, point)
        self.planned.append(point)
        self._snaps.append(self._law.snapshot())
        self.failed = self.failed or len(self.planned) > MAX_STOP_TICKS
        if at_rest and settled:
            self.ticks = n

    def _within(self, rows: Sequence[tuple[float, ...]]) -> bool:
        for i, (vb, ab, jb) in enumerate(self._bounds):
            x = [r[i] for r in rows]
            for j in range(3, len(x)):
                v = x[j] - x[j - 1]
                a = v - (x[j - 1] - x[j - 2])
                jerk = a - (x[j - 1] - 2.0 * x[j - 2] + x[j - 3])
                if abs(v) > vb * (1 + CHECK_SLACK) or abs(a) > ab * (1 + CHECK_SLACK):
                    return False
                if abs(jerk) > jb * (1 + CHECK_SLACK):
                    return False
        return True

    def _repair(self, n: int) -> bool:
        """Go back and plan on at the next margin; False when there is no room (or no margin)."""
        back = self.commanded
        if back >= n or self.repairs >= MAX_REPAIRS:
            return False
        lower = [m for m in MARGINS if m < self.margin]
        self.margin = lower[0] if lower else MARGINS[0]  # the ladder again, from where it stands
        self.repairs += 1
        del self.planned[back:]
        del self._snaps[back:]
        snap = self._snaps[-1] if self._snaps else (self.sigma_start, 1.0, 0.0, 0, False)
        self._law.restore(snap, self._scaled(self.margin))
        return True

    def _clip(self, rows: list[tuple[float, ...]], point: tuple[float, ...]) -> tuple[float, ...]:
        """Each axis's command clipped to the velocity, then acceleration, then jerk limit."""
        x3, x2, x1 = rows
        out = []
        for i, (vb, ab, jb) in enumerate(self._bounds):
            x = point[i]
            centres = (x1[i], 2.0 * x1[i] - x2[i], 3.0 * (x1[i] - x2[i]) + x3[i])
            for centre, bound in zip(centres, (vb, ab, jb), strict=True):
                x = min(max(x, centre - bound), centre + bound)
            out.append(x)
            self.max_clip_counts = max(self.max_clip_counts, abs(x - point[i]) * self._cpr[i])
        self.clipped_ticks += 1
        self.failed = self.failed or self.max_clip_counts > CLIP_LIMIT_COUNTS
        return tuple(out)

    def peaks(self) -> tuple[float, float, float]:
        """(v, a, j) peak ratios of the finite differences: history, stop, three ticks of hold."""
        assert self.ticks is not None
        rows = self._history + self.planned[: self.ticks + 1] + [self.planned[self.ticks]] * 3
        peaks = [0.0, 0.0, 0.0]
        for i, lim in enumerate(self.limits):
            x = [r[i] for r in rows]
            v = [(b - a) / self.period_s for a, b in zip(x, x[1:], strict=False)]
            a = [(q - p) / self.period_s for p, q in zip(v, v[1:], strict=False)]
            j = [(q - p) / self.period_s for p, q in zip(a, a[1:], strict=False)]
            for slot, values, bound in ((0, v, lim.v_max), (1, a, lim.a_max), (2, j, lim.j_max)):
                peaks[slot] = max(peaks[slot], max((abs(z) for z in values), default=0.0) / bound)
        return peaks[0], peaks[1], peaks[2]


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
