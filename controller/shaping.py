"""Command shapers: what sits between the S-curve generator and the servo loop.

A shaper turns a planned rest-to-rest ``SCurve`` into a ``ShapedMove``: per loop tick k the
commanded (position, velocity, acceleration), and ``ticks``, the tick of *commanded motion
completion* -- the first tick at which the command is exactly (target, 0, 0) and stays there.
Shapers are planned once per move (at the tick the move is accepted); sampling is a list lookup,
so the per-tick cost does not depend on the shaper.

``Unshaped`` samples the S-curve itself.  ``AccelerationSmoother`` is the paper's Sec. 5.1
smoother; input shapers (issue 7) sit beside it behind the same two members.

The paper's smoother
--------------------
The paper prints U_o(z)/U_i(z) = z / (z - p), p = exp(-T/tau), whose DC gain is 1/(1-p)
(about 50.5 at T = 1 ms, tau = 50 ms).  We implement the unit-DC-gain form

    a[k] = p a[k-1] + (1 - p) u[k]

so that a constant commanded acceleration passes unchanged.  ``u[k]`` is the S-curve's mean
acceleration over tick k, (v(kT) - v((k-1)T)) / T, and the command is integrated from the
smoothed acceleration: v[k] = v[k-1] + T a[k], x[k] = x[k-1] + T v[k].

Landing.  The IIR never finishes: after the S-curve ends, the smoothed acceleration decays as
p^k, and the velocity and position errors with it (for the standard move, hundreds of counts,
taking several hundred ms to fall within one count).  We land the move at a chosen time instead:
``landing_s`` after the S-curve's own end (default 30 ms, the paper's Sec. 6.2 figure).  The
smoothed acceleration is multiplied by a cos^2 taper that falls from 1 to 0 over the last
``taper_s`` (default 2 tau) before landing, and two smooth bumps spanning the whole move,
sin^2(pi s) and sin^2(pi s) cos(pi s) with s = k/K, are added with the weights that make the
integrated command end exactly at the target with zero velocity (two linear equations, solved at
plan time).  The bumps are spread over the whole move so that their amplitude is a small fraction
of the acceleration limit and their spectrum sits far below the belt modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.trajectory import REL_TOL, AxisLimits, SCurve, plan_synchronized


class Unshaped:
    """The S-curve sampled at the loop ticks."""

    def __init__(self, profile: SCurve, period_s: float) -> None:
        self.profile = profile
        self.period_s = period_s
        self.ticks = math.ceil(profile.duration / period_s - 1e-9) if profile.duration > 0 else 0
        self.target = profile.target

    def sample(self, k: int) -> tuple[float, float, float]:
        if k >= self.ticks:
            return (self.target, 0.0, 0.0)
        return self.profile.sample(k * self.period_s)


@dataclass(frozen=True)
class SmootherParams:
    tau_s: float
    landing_s: float
    taper_s: float


class AccelerationSmoother:
    """The paper's acceleration smoother (unit DC gain) with an exact landing; see module doc."""

    def __init__(self, profile: SCurve, period_s: float, params: SmootherParams) -> None:
        self.profile = profile
        self.period_s = period_s
        self.params = params
        self.target = profile.target
        raw = Unshaped(profile, period_s)
        if raw.ticks < 3:
            self._x = [profile.target]
            self._v = [0.0]
            self._a = [0.0]
            self.ticks = raw.ticks
            self._raw = raw
            self.peak_velocity = profile.peak_velocity
            self.peak_acceleration = profile.peak_acceleration
            self.peak_jerk = max(abs(j) for j in profile.jerks)
            return
        self._raw = None
        t = period_s
        p = math.exp(-t / params.tau_s)
        n_raw = raw.ticks
        k_end = n_raw + round(params.landing_s / t)
        m = min(k_end, max(1, round(params.taper_s / t)))
        # u[k]: mean S-curve acceleration over tick k (zero after the S-curve ends).
        v_prev = 0.0
        a_iir = [0.0] * (k_end + 1)
        a = 0.0
        for k in range(1, k_end + 1):
            if k <= n_raw:
                v_now = raw.sample(k)[1]
                u = (v_now - v_prev) / t
                v_prev = v_now
            else:
                u = 0.0
            a = p * a + (1.0 - p) * u
            a_iir[k] = a
        # Taper, bumps, and the two landing equations:
        #   sum_k b_k = 0                                  (final velocity zero)
        #   T^2 sum_k b_k (K - k + 1) = target - start     (final position on target)
        start = profile.start
        s00 = s01 = s10 = s11 = r0 = r1 = 0.0
        b_base = [0.0] * (k_end + 1)
        f1 = [0.0] * (k_end + 1)
        f2 = [0.0] * (k_end + 1)
        k_taper = k_end - m
        for k in range(1, k_end + 1):
            w = 1.0 if k <= k_taper else math.cos(0.5 * math.pi * (k - k_taper) / m) ** 2
            b_base[k] = w * a_iir[k]
            s = k / k_end
            f1[k] = math.sin(math.pi * s) ** 2
            f2[k] = f1[k] * math.cos(math.pi * s)
            wt = k_end - k + 1
            s00 += f1[k]
            s01 += f2[k]
            s10 += f1[k] * wt
            s11 += f2[k] * wt
            r0 += b_base[k]
            r1 += b_base[k] * wt
        rhs0 = -r0
        rhs1 = (self.target - start) / (t * t) - r1
        det = s00 * s11 - s01 * s10
        alpha = (rhs0 * s11 - s01 * rhs1) / det
        beta = (s00 * rhs1 - s10 * rhs0) / det
        xs = [start] * (k_end + 1)
        vs = [0.0] * (k_end + 1)
        acc = [0.0] * (k_end + 1)
        x = start
        v = 0.0
        for k in range(1, k_end + 1):
            b = b_base[k] + alpha * f1[k] + beta * f2[k]
            v += t * b
            x += t * v
            xs[k], vs[k], acc[k] = x, v, b
        xs[k_end], vs[k_end], acc[k_end] = self.target, 0.0, 0.0
        self._x, self._v, self._a = xs, vs, acc
        self.peak_velocity = max(abs(v) for v in vs)
        self.peak_acceleration = max(abs(a) for a in acc)
        self.peak_jerk = max(abs(acc[k] - acc[k - 1]) for k in range(1, k_end + 1)) / t
        self.ticks = k_end
        self.landing_residual = (x - self.target, v)  # before the final snap, for tests

    def sample(self, k: int) -> tuple[float, float, float]:
        if self._raw is not None:
            return self._raw.sample(k)
        if k >= self.ticks:
            return (self.target, 0.0, 0.0)
        if k <= 0:
            return (self.profile.start, 0.0, 0.0)
        return (self._x[k], self._v[k], self._a[k])


MAX_REPLANS = 8


def plan_smoothed(starts: list[float], targets: tuple[float, ...] | list[float],
                  limits: list[AxisLimits], period_s: float, params: SmootherParams
                  ) -> list[AccelerationSmoother]:
    """Synchronised S-curves, smoothed, within every axis's limits.

    Smoothing and landing can raise the peak velocity, acceleration or jerk above the S-curve's
    (short moves, whose duration is comparable to tau, most).  When a shaped axis exceeds a
    limit, every axis is re-planned with its limits lowered by the worst ratio found (at most
    ``MAX_REPLANS`` times), so the command that reaches the servo loop respects the limits.
    """
    scale_v = scale_a = scale_j = 1.0
    for _ in range(MAX_REPLANS + 1):
        lim = [AxisLimits(x.v_max * scale_v, x.a_max * scale_a, x.j_max * scale_j)
               for x in limits]
        moves = [AccelerationSmoother(p, period_s, params)
                 for p in plan_synchronized(starts, targets, lim)]
        rv = max(m.peak_velocity / x.v_max for m, x in zip(moves, limits, strict=True))
        ra = max(m.peak_acceleration / x.a_max for m, x in zip(moves, limits, strict=True))
        rj = max(m.peak_jerk / x.j_max for m, x in zip(moves, limits, strict=True))
        if rv <= 1.0 + REL_TOL and ra <= 1.0 + REL_TOL and rj <= 1.0 + REL_TOL:
            return moves
        # Lower each limit by its own overshoot (with a 2 % margin to converge quickly).
        scale_v *= min(1.0, 0.98 / rv)
        scale_a *= min(1.0, 0.98 / ra)
        scale_j *= min(1.0, 0.98 / rj)
    raise ArithmeticError("smoothed move could not be brought within the axis limits")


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
