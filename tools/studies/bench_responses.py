"""``scara bench responses``: the linear models' response basis and projection (``identify.responses``,
``solve_x0``, ``predict``: every variable-projection residual of the identification and of the
linear extension fits) against the forms they replaced (issue 18), as ratios measured in one run
(a shared, noisy machine: never a timed test).  The former forms live here, once:
``tests/test_vectorised_responses.py`` checks the new ones give their results within 1e-9."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np
from scipy import signal

from sim_backend.analysis import identify
from tools.studies.bench_simulate import synthetic_decays


def eigen_form(
    a: np.ndarray, c: np.ndarray, dt: float, n: int, b: np.ndarray | None = None, u: np.ndarray | None = None
) -> np.ndarray:
    """The former ``identify.responses``: C Ad^k from the complex exponential of every
    (sample, eigenvalue) pair, the forced part by ``einsum`` and ``fftconvolve``."""
    lam, v = np.linalg.eig(a)
    vinv = np.linalg.inv(v)
    mu = np.exp(lam * dt)
    powers = np.exp(np.arange(n)[None, :, None] * (lam * dt)[:, None, :])  # mu^k, (runs, n, s)
    cv = np.einsum("oi,rij->roj", c.astype(complex), v)
    w = np.einsum("roi,rij->rioj", cv, vinv).reshape(a.shape[0], a.shape[1], -1)
    free = (powers @ w).real.reshape(a.shape[0], n, c.shape[0], a.shape[1])
    if b is None or u is None:
        return free
    b = np.broadcast_to(b, (a.shape[0],) + b.shape[-2:])
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(np.abs(lam) > 1e-12, (mu - 1) / lam, dt)
    bd = (v @ (gain[..., None] * (vinv @ b))).real
    h = np.einsum("rkos,rsi->rkoi", free, bd)
    forced = signal.fftconvolve(h, u[:, :, None, :], axes=1)[:, :n]
    return np.concatenate([free, forced], axis=3)


def scaled_copy_solve(basis: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The former ``identify.solve_x0``: the basis scaled by a copy, ``einsum`` right-hand side."""
    r, n, o, s = basis.shape
    g = basis.reshape(r, n * o, s)
    scale = np.sqrt(np.einsum("rks,rks->rs", g, g))
    scale[scale == 0] = 1.0
    gs = g / scale[:, None, :]
    gram = gs.transpose(0, 2, 1) @ gs + 1e-12 * np.eye(s)
    rhs = np.einsum("rks,rk->rs", gs, y.reshape(r, n * o))
    return np.linalg.solve(gram, rhs[..., None])[..., 0] / scale


def einsum_predict(basis: np.ndarray, lin: np.ndarray) -> np.ndarray:
    """The former ``identify.predict``."""
    return np.einsum("rnoi,ri->rno", basis, lin)


def _best_of(fn: Callable[[], object], repeats: int) -> float:
    """The least CPU time (s) of ``repeats`` calls: this process's own time, which a loaded
    machine's queue does not add to (the wall clock there measures the other jobs)."""
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def example_model(
    rng: np.random.Generator,
    runs: int = 36,
    samples: int = 1340,
    inputs: bool = False,
    extra_mode: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray, float]:
    """(a, c, b, u, y, dt) of a training set as the identification builds it: the paper's arm at
    scattered stop angles, belts within 15 % of the identified ones (``eq5_model``), with torque
    inputs if asked, an extra 6-state resonance if asked; y a decay of random states plus noise."""
    from sim_backend.analysis.diagnosis.extensions import ModelSpec, linear_model
    from sim_backend.physics.arm import IDENTIFIED, TABLE1

    dt = 1e-3
    decay = synthetic_decays(rng, runs, samples, dt, inputs)
    spec = ModelSpec(extra_mode=(rng.uniform(40, 80), rng.uniform(0.01, 0.05)) if extra_mode else None)
    b0 = IDENTIFIED
    theta = np.log([b0.c1, b0.c2, b0.k1, b0.k2]) + rng.uniform(-0.15, 0.15, 4)
    if spec.extra_mode is not None:
        theta = np.concatenate([theta, np.log(spec.extra_mode)])
    a, c, b = linear_model(TABLE1, decay, spec)(theta)
    _, u = identify.stack_y(decay)
    if u is not None and spec.extra_mode is not None:
        u = np.concatenate([u, u], axis=2)
    s = a.shape[1]
    x0 = 5e-4 * rng.standard_normal((runs, s))
    free = eigen_form(a, c, dt, samples)
    y = np.einsum("rnos,rs->rno", free, x0) + 1e-6 * rng.standard_normal((runs, samples, 2))
    return a, c, b if inputs else None, u, y, dt


def bench_responses() -> dict:
    """One variable-projection residual of a 36-run, 1340-sample training set (the independent
    plant's 48-run set): the basis, the projection, the prediction, before and after."""
    rng = np.random.default_rng(0)
    a, c, _, _, y, dt = example_model(rng)
    n = y.shape[1]
    before = {
        "basis": _best_of(lambda: eigen_form(a, c, dt, n), 5),
        "projection": _best_of(lambda: scaled_copy_solve(eigen_form(a, c, dt, n), y), 5),
    }
    basis = identify.responses(a, c, dt, n)
    lin = identify.solve_x0(basis, y)
    before["prediction"] = _best_of(lambda: einsum_predict(basis, lin), 5)
    after = {
        "basis": _best_of(lambda: identify.responses(a, c, dt, n), 5),
        "projection": _best_of(lambda: identify.solve_x0(identify.responses(a, c, dt, n), y), 5),
        "prediction": _best_of(lambda: identify.predict(basis, lin), 5),
    }
    return {
        "load": round(os.getloadavg()[0], 2),
        "clock": "CPU time of the process (time.process_time)",
        "runs": a.shape[0],
        "samples": n,
        "rows": [
            {
                "what": k,
                "before_ms": round(1e3 * before[k], 3),
                "after_ms": round(1e3 * after[k], 3),
                "ratio": round(before[k] / after[k], 1) if after[k] > 0 else None,
            }
            for k in before
        ],
    }
