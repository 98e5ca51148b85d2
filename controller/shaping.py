"""Command shapers: what sits between the S-curve generator and the servo loop.

A shaper turns a planned rest-to-rest ``SCurve`` into a ``ShapedMove``: per loop tick k the
commanded (position, velocity, acceleration), and ``ticks``, the tick of *commanded motion
completion* -- the first tick at which the command is exactly (target, 0, 0) and stays there.
Shapers are planned at the tick that accepts a move (the S-curve, microseconds) and computed on-line
tick by tick after that.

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
    """The paper's acceleration smoother (unit DC gain), truncated at ``landing_s``; module doc.

    Computed on-line: ``sample(k)`` for the next tick costs one S-curve sample and the one-line
    recursion (earlier ticks are kept, so any k can be asked for; asking far ahead computes the
    ticks in between).  Planning a move costs nothing beyond the S-curve.
    """

    def __init__(self, profile: SCurve, period_s: float, params: SmootherParams) -> None:
        self.profile = profile
        self.period_s = period_s
        self.params = params
        self.target = profile.target
        self._raw = Unshaped(profile, period_s)
        self._n_raw = self._raw.ticks
        self._taps = round(params.landing_s / period_s) + 1
        self.ticks = self._n_raw + self._taps - 1 if self._n_raw > 0 else 0
        self._p = math.exp(-period_s / params.tau_s)
        self._p_taps = self._p**self._taps
        self._c = (1.0 - self._p) / (1.0 - self._p_taps)
        start = profile.start
        self._x = [start]
        self._v = [0.0]
        self._a = [0.0]
        self._u = [0.0]
        self._raw_prev = (start, start)  # raw positions at k-2, k-1
        self.landing_residual: tuple[float, float] | None = None

    def _advance(self) -> None:
        """Compute tick k = len(self._x): u[k], the recursion, the two integrations."""
        k = len(self._x)
        t = self.period_s
        x0 = self._raw.sample(k)[0] if k < self._n_raw else self.target
        x2, x1 = self._raw_prev
        self._raw_prev = (x1, x0)
        u = (x0 - 2.0 * x1 + x2) / (t * t)
        self._u.append(u)
        old = self._u[k - self._taps] if k - self._taps >= 1 else 0.0
        a = self._p * self._a[-1] + self._c * (u - self._p_taps * old)
        v = self._v[-1] + t * a
        x = self._x[-1] + t * v
        if k == self.ticks:
            self.landing_residual = (x - self.target, v)  # before the snap, for tests
            x, v, a = self.target, 0.0, 0.0
        self._x.append(x)
        self._v.append(v)
        self._a.append(a)

    def sample(self, k: int) -> tuple[float, float, float]:
        if k >= self.ticks:
            if self.ticks and self.landing_residual is None:
                while len(self._x) <= self.ticks:
                    self._advance()
            return (self.target, 0.0, 0.0)
        if k <= 0:
            return (self.profile.start, 0.0, 0.0)
        while len(self._x) <= k:
            self._advance()
        return (self._x[k], self._v[k], self._a[k])

    def _complete(self) -> None:
        self.sample(self.ticks)

    @property
    def peak_velocity(self) -> float:
        self._complete()
        return max(abs(q) for q in self._v)

    @property
    def peak_acceleration(self) -> float:
        self._complete()
        return max(abs(q) for q in self._a)

    @property
    def peak_jerk(self) -> float:
        self._complete()
        acc = self._a
        return max((abs(acc[k] - acc[k - 1]) for k in range(1, len(acc))),
                   default=0.0) / self.period_s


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
