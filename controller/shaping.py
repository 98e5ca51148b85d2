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

so that a constant commanded acceleration passes unchanged.  ``u[k]`` is the S-curve's
acceleration at tick k, taken as the second difference of its sampled positions, and the command
is integrated from the smoothed acceleration: v[k] = v[k-1] + T a[k], x[k] = x[k-1] + T v[k]
(with u the second difference, this double sum reproduces the S-curve exactly when unsmoothed).

Commanded motion completion.  The IIR never finishes: after the S-curve ends, the smoothed
acceleration decays as p^k, and the velocity and position errors with it (for the standard move,
hundreds of counts, several hundred ms to fall within one count).  We truncate the smoother's
impulse response instead: its first L + 1 taps, L = landing_s / T, renormalised to unit sum,

    h_i = c p^i, i = 0..L,  c = (1 - p) / (1 - p^(L+1))
    a[k] = p a[k-1] + c (u[k] - p^(L+1) u[k-L-1])        (still one recursive line)

A finite, unit-gain, positive kernel: the command reaches (target, 0, 0) exactly L ticks after
the S-curve does -- that tick is *commanded motion completion* -- and, being a convex
combination of the S-curve's own samples, it never exceeds the S-curve's velocity, acceleration
or jerk limits.  ``landing_s`` defaults to the paper's 30 ms per motion (Sec. 6.2); the
truncated taps weigh p^(L+1) = 0.54 of the first at tau = 50 ms, so the kernel is between the
paper's exponential and a 30 ms moving average.  ``landing_s`` -> infinity recovers the paper's
IIR exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.trajectory import AxisLimits, SCurve, plan_synchronized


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


class AccelerationSmoother:
    """The paper's acceleration smoother (unit DC gain), truncated at ``landing_s``; module doc."""

    def __init__(self, profile: SCurve, period_s: float, params: SmootherParams) -> None:
        self.profile = profile
        self.period_s = period_s
        self.params = params
        self.target = profile.target
        t = period_s
        raw = Unshaped(profile, t)
        n_raw = raw.ticks
        taps = round(params.landing_s / t) + 1
        k_end = n_raw + taps - 1 if n_raw > 0 else 0
        p = math.exp(-t / params.tau_s)
        p_taps = p**taps
        c = (1.0 - p) / (1.0 - p_taps)
        start = profile.start
        xr = [raw.sample(k)[0] for k in range(n_raw + 1)]
        u = [0.0] * (k_end + 1)
        for k in range(1, k_end + 1):
            x0 = xr[k] if k <= n_raw else self.target
            x1 = xr[k - 1] if k - 1 <= n_raw else self.target
            x2 = xr[k - 2] if k >= 2 and k - 2 <= n_raw else (start if k < 2 else self.target)
            u[k] = (x0 - 2.0 * x1 + x2) / (t * t)
        xs = [start] * (k_end + 1)
        vs = [0.0] * (k_end + 1)
        acc = [0.0] * (k_end + 1)
        a = v = 0.0
        x = start
        for k in range(1, k_end + 1):
            old = u[k - taps] if k - taps >= 1 else 0.0
            a = p * a + c * (u[k] - p_taps * old)
            v += t * a
            x += t * v
            xs[k], vs[k], acc[k] = x, v, a
        self.landing_residual = (x - self.target, v)  # before the final snap, for tests
        xs[k_end], vs[k_end], acc[k_end] = self.target, 0.0, 0.0
        self._x, self._v, self._a = xs, vs, acc
        self.ticks = k_end
        self.peak_velocity = max(abs(q) for q in vs)
        self.peak_acceleration = max(abs(q) for q in acc)
        self.peak_jerk = max((abs(acc[k] - acc[k - 1]) for k in range(1, k_end + 1)),
                             default=0.0) / t

    def sample(self, k: int) -> tuple[float, float, float]:
        if k >= self.ticks:
            return (self.target, 0.0, 0.0)
        if k <= 0:
            return (self.profile.start, 0.0, 0.0)
        return (self._x[k], self._v[k], self._a[k])


def plan_smoothed(starts: list[float], targets: tuple[float, ...] | list[float],
                  limits: list[AxisLimits], period_s: float, params: SmootherParams
                  ) -> list[AccelerationSmoother]:
    """Synchronised S-curves, each smoothed; the kernel keeps every axis within its limits."""
    return [AccelerationSmoother(p, period_s, params)
            for p in plan_synchronized(starts, targets, limits)]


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
