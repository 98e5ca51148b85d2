"""Nonlinear least-squares refinement of chosen poles on the measured FRF (variable projection).

The selected poles start a fit of the sampled modal model (``poles.lsfd_basis``) to H1 of all
outputs over the band: the residues and residual terms are solved linearly inside the residual,
the poles (log frequency, log damping ratio) by ``scipy.optimize.least_squares``, each bounded
to within REFINE_FREQUENCY of its start in frequency and a factor REFINE_DAMPING in damping. Each
output is scaled by its RMS. The standard errors come from the Jacobian at the solution,
cov = s^2 (J'J)^-1 with s^2 the residual variance. The refined poles are kept only if they lower
the cost; two poles that end within TOL_MERGE are one mode (the one stable over more orders).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy import optimize, signal

from .poles import lsfd_basis
from .stabilization import SelectedMode, pole

REFINE_FREQUENCY = 0.02
REFINE_DAMPING = 2.0
TOL_MERGE = 0.002


def _residual(
    x: np.ndarray,
    frequency: np.ndarray,
    h: np.ndarray,
    ts: float,
    fixed: np.ndarray,
    weight: np.ndarray | None = None,
) -> np.ndarray:
    f, z = np.exp(x[0::2]), np.exp(x[1::2])
    s = np.concatenate([[pole(a, b) for a, b in zip(f, z, strict=True)], fixed]).astype(complex)
    basis = lsfd_basis(s, frequency, ts)
    scale = np.linalg.norm(basis, axis=0)
    scale[scale == 0] = 1.0
    a = basis / scale
    if weight is None:  # every output on the same lines: one solve, several right-hand sides
        normal = (a.conj().T @ a).real
        right = (a.conj().T @ h.T).real
        coef, *_ = np.linalg.lstsq(normal, right, rcond=1e-12)
        e = a @ coef - h.T
        return np.concatenate([e.real.ravel(), e.imag.ravel()])
    parts = []
    for ho, wo in zip(h, weight, strict=True):  # each output's own weights: its own solve
        aw = a * wo[:, None]
        coef, *_ = np.linalg.lstsq((aw.conj().T @ aw).real, (aw.conj().T @ (ho * wo)).real, rcond=1e-12)
        e = aw @ coef - ho * wo
        parts += [e.real, e.imag]
    return np.concatenate(parts)


def refine(
    modes: list[SelectedMode],
    frequency: np.ndarray,
    h: np.ndarray,
    ts: float,
    free: list[bool] | None = None,
    weight: np.ndarray | None = None,
    damping_factor: float = REFINE_DAMPING,
) -> list[SelectedMode]:
    """The modes with frequency and damping refined; frequency_std and damping_std then combine
    (root sum of squares) the scatter over orders with the fit's standard error. Only the modes
    marked ``free`` move (default all); the others stay in the model as they are. ``weight``
    (outputs, lines): each line's residual weighted so (1 / standard deviation of H1, a weighted
    least-squares fit); without it each output is scaled by its RMS. Each damping ratio stays
    within ``damping_factor`` of its start."""
    if not modes:
        return []
    free = [True] * len(modes) if free is None else free
    fixed_modes = [m for m, f in zip(modes, free, strict=True) if not f]
    moving = [m for m, f in zip(modes, free, strict=True) if f]
    if not moving:
        return list(modes)
    fixed = np.array([m.s for m in fixed_modes], dtype=complex)
    result = _refine(moving, frequency, np.atleast_2d(h), ts, fixed, weight, damping_factor)
    return sorted(fixed_modes + result, key=lambda m: m.frequency)


def _refine(
    modes: list[SelectedMode],
    frequency: np.ndarray,
    h: np.ndarray,
    ts: float,
    fixed: np.ndarray,
    weight: np.ndarray | None,
    damping_factor: float,
) -> list[SelectedMode]:
    if weight is None:
        rms = np.sqrt(np.mean(np.abs(h) ** 2, axis=1, keepdims=True))
        hs = h / np.where(rms > 0, rms, 1.0)
    else:
        hs = h
    x0 = np.ravel([[math.log(m.frequency), math.log(m.damping_ratio)] for m in modes])
    width = np.tile([math.log(1 + REFINE_FREQUENCY), math.log(damping_factor)], len(modes))
    lower, upper = x0 - width, x0 + width
    upper[1::2] = np.minimum(upper[1::2], math.log(0.99))
    args = (frequency, hs, ts, fixed, weight)
    r0 = _residual(x0, *args)
    try:
        sol = optimize.least_squares(
            _residual, x0, bounds=(lower, upper), args=args, x_scale="jac", max_nfev=30
        )
    except (np.linalg.LinAlgError, ValueError):
        return modes
    if not sol.success and sol.status == 0 and 2 * sol.cost >= float(r0 @ r0):
        return modes
    if 2 * sol.cost >= float(r0 @ r0):
        return modes
    dof = max(1, len(sol.fun) - len(sol.x))
    var = 2 * sol.cost / dof
    try:
        cov = np.linalg.pinv(sol.jac.T @ sol.jac) * var
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        se = np.zeros_like(sol.x)
    refined = _with_fit(modes, sol.x, se)
    kept: list[SelectedMode] = []
    for m in refined:
        if kept and abs(m.frequency - kept[-1].frequency) / m.frequency < TOL_MERGE:
            if m.orders_stable > kept[-1].orders_stable:
                kept[-1] = m
            continue
        kept.append(m)
    return kept


REFINE_DAMPING_TIME = 4.0
TIME_MAX_SAMPLES = 16384
TIME_MAX_MODES = 10


def _time_columns(x: np.ndarray, u: np.ndarray, ts: float) -> np.ndarray:
    """Parallel modal model columns: per mode u and a unit impulse through 1/(1 - 2 Re z q^-1 +
    |z|^2 q^-2), each also delayed by one sample; then u itself (feed-through) and a constant."""
    n = len(u)
    impulse = np.zeros(n)
    impulse[0] = 1.0
    columns = []
    for f, z in zip(np.exp(x[0::2]), np.exp(x[1::2]), strict=True):
        p = np.exp(pole(f, z) * ts)
        a = [1.0, -2 * p.real, abs(p) ** 2]
        for drive in (u, impulse):
            v = signal.lfilter([1.0], a, drive)
            columns += [v, np.concatenate([[0.0], v[:-1]])]
    columns += [u, np.ones(n)]
    return np.column_stack(columns)


def _time_residual(x: np.ndarray, u: np.ndarray, y: np.ndarray, ts: float) -> np.ndarray:
    cols = _time_columns(x, u, ts)
    coef, *_ = np.linalg.lstsq(cols, y.T, rcond=None)
    return np.asarray((cols @ coef - y.T).ravel(order="F"))


def time_response(modes: list[SelectedMode], u: np.ndarray, y: np.ndarray, ts: float) -> np.ndarray:
    """The modes' response (outputs, samples) to ``u``: the parallel modal model of
    ``_time_columns`` with its residues, initial conditions, feed-through and offset fitted to
    ``y`` by linear least squares (the poles as given)."""
    y = np.atleast_2d(y)
    x = np.ravel([[math.log(m.frequency), math.log(m.damping_ratio)] for m in modes])
    cols = _time_columns(x, np.asarray(u, dtype=float), ts)
    coef, *_ = np.linalg.lstsq(cols, y.T, rcond=None)
    return np.asarray((cols @ coef).T)


def refine_time(modes: list[SelectedMode], u: np.ndarray, y: np.ndarray, ts: float) -> list[SelectedMode]:
    """Output-error refinement of the poles on the time records (all outputs, shared poles).

    For a Welch FRF of a short record, whose lines are wider than a lightly damped mode's
    half-power band, the window biases the damping; the time records carry no such bias. The
    model is the parallel modal form of ``_time_columns``, residues and initial conditions solved
    linearly (variable projection), poles bounded to REFINE_FREQUENCY and a factor
    REFINE_DAMPING_TIME of their start; kept only if the cost drops.
    """
    y = np.atleast_2d(y)
    if not modes or len(u) > TIME_MAX_SAMPLES or len(modes) > TIME_MAX_MODES:
        return list(modes)
    y = y / np.maximum(y.std(axis=1, keepdims=True), 1e-300)
    x0 = np.ravel([[math.log(m.frequency), math.log(m.damping_ratio)] for m in modes])
    width = np.tile([math.log(1 + REFINE_FREQUENCY), math.log(REFINE_DAMPING_TIME)], len(modes))
    lower, upper = x0 - width, x0 + width
    upper[1::2] = np.minimum(upper[1::2], math.log(0.99))
    r0 = _time_residual(x0, u, y, ts)
    try:
        sol = optimize.least_squares(
            _time_residual, x0, bounds=(lower, upper), args=(u, y, ts), x_scale="jac", max_nfev=40
        )
    except (np.linalg.LinAlgError, ValueError):
        return list(modes)
    if 2 * sol.cost >= float(r0 @ r0):
        return list(modes)
    var = 2 * sol.cost / max(1, len(sol.fun) - len(sol.x))
    se = np.sqrt(np.clip(np.diag(np.linalg.pinv(sol.jac.T @ sol.jac) * var), 0.0, None))
    return _with_fit(modes, sol.x, se)


def _with_fit(modes: list[SelectedMode], x: np.ndarray, se: np.ndarray) -> list[SelectedMode]:
    """The modes with the fitted log-frequencies and log-damping ratios ``x`` (pairs, in order),
    their standard errors ``se`` added to the order-sweep scatter; sorted by frequency."""
    out = []
    for i, m in enumerate(modes):
        f, z = math.exp(x[2 * i]), math.exp(x[2 * i + 1])
        out.append(
            replace(
                m,
                frequency=f,
                damping_ratio=z,
                frequency_std=math.hypot(m.frequency_std, f * se[2 * i]),
                damping_std=math.hypot(m.damping_std, z * se[2 * i + 1]),
                s=pole(f, z),
            )
        )
    return sorted(out, key=lambda m: m.frequency)
