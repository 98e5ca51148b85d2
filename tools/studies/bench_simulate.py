"""``scara bench simulate``: the diagnosis' nonlinear simulation (``extensions._propagate``, the
finite-difference Jacobians of the friction and cubic-stiffness fits) against the loop form it
replaced (issue 18), as ratios measured in one run (a shared, noisy machine: never a timed test).
The loop form lives here, once: ``tests/test_vectorised_simulate.py`` checks the new one gives its
results."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

import numpy as np

from sim_backend.analysis.diagnosis import extensions
from sim_backend.analysis.diagnosis.extensions import NONLINEAR_SUBSTEPS
from tools.studies.bench_checks import _best_of


def synthetic_decays(rng: np.random.Generator, runs: int, samples: int, dt: float, inputs: bool) -> list:
    """``runs`` decay runs of ``samples`` at ``dt`` for a benchmark: stops 30000 + 71 i, phi drawn
    in 70-120 deg, zero records, and random torques if ``inputs`` (the shape of a measured set)."""
    from sim_backend.analysis.identify import DecayRun

    t = np.arange(samples) * dt
    return [
        DecayRun(
            i + 1,
            30000 + 71 * i,
            float(np.radians(rng.uniform(70, 120))),
            t,
            np.zeros((samples, 2)),
            0.05 * rng.standard_normal((samples, 2)) if inputs else None,
        )
        for i in range(runs)
    ]


def loop_form(
    x: np.ndarray,
    hist: np.ndarray,
    dtr: np.ndarray,
    adt: np.ndarray,
    bqt: np.ndarray,
    fk: np.ndarray,
    kk: np.ndarray,
    use_f: bool,
    use_k: bool,
    eps: np.ndarray,
) -> None:
    """The former ``extensions._loop``: runs-first states, two batched ``matmul`` per substep."""
    n = hist.shape[0]
    for k in range(n):
        hist[k] = x
        if k == n - 1:
            break
        dk = dtr[k + 1]
        for _ in range(NONLINEAR_SUBSTEPS):
            xn = np.matmul(x[:, None, :], adt)[:, 0] + dk
            if use_f or use_k:
                tq = np.zeros((x.shape[0], 2))
                if use_f:
                    tq -= fk * np.tanh(x[:, 0:2] / eps[:, None])
                if use_k:
                    q = x[:, 2:4]
                    tq -= kk * q * q * q
                xn += np.matmul(tq[:, None, :], bqt)[:, 0]
            x = xn


def propagate_loop_form(steps: list[extensions._Step], x0s: list[np.ndarray]) -> list[np.ndarray]:
    """The former ``extensions._propagate``: ``loop_form``, then the divergence hold and the output
    map by ``einsum``."""
    adt = np.concatenate([st.adt for st in steps])
    bqt = np.concatenate([st.bqt for st in steps])
    drive = np.concatenate([st.drive for st in steps])
    fk = np.concatenate([st.fk for st in steps])
    kk = np.concatenate([st.kk for st in steps])
    x = np.concatenate(x0s).astype(float)
    hist = np.empty((drive.shape[1],) + x.shape)
    with np.errstate(all="ignore"):
        loop_form(
            x,
            hist,
            drive.transpose(1, 0, 2),
            adt,
            bqt,
            fk,
            kk,
            bool(np.any(fk)),
            bool(np.any(kk)),
            np.concatenate([st.fe for st in steps]),
        )
    lost = np.logical_or.accumulate(~np.isfinite(hist) | (np.abs(hist) > extensions.DIVERGED_STATE), axis=0)
    hist[lost] = extensions.DIVERGED_RAD
    out, start = [], 0
    for st in steps:
        r = st.adt.shape[0]
        out.append(np.einsum("os,nrs->rno", st.c, hist[:, start : start + r]))
        start += r
    return out


def arrival_states_former(
    base: Any, fm: extensions.FittedModel, runs: list, lin: np.ndarray, steps: int = 6, free: Any = None
) -> np.ndarray:
    """The former ``extensions.arrival_states``: each Gauss-Newton trial simulated with the probes
    of every run, the last step's included (computed and dropped); the mass matrices inverted
    twice per discretization. Kept as the reference of ``tests/test_vectorised_simulate.py``."""
    from sim_backend.analysis.identify import solve_x0, stack_y

    y, _ = stack_y(runs)
    s = fm.spec.n_states
    k_lin = lin.shape[1]
    if free is None:
        gains = set(extensions.gain_columns(s, k_lin))
        free = [k for k in range(k_lin) if k not in gains]
    cols = sorted(free)
    st = extensions._step_matrices(base, fm.spec, runs, lin, fm.theta, fm.friction, fm.kappa, fm.friction_eps)
    cur = lin.astype(float).copy()
    h = 1e-6 * extensions._coef_scale(cur, s)

    def probed(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        trials = [c] + [c + h[k] * np.eye(k_lin)[k] for k in cols]
        outs = extensions._propagate(
            [extensions._with_inputs(st, t[:, s:]) for t in trials], [t[:, :s] for t in trials]
        )
        return outs[0], np.stack([(o - outs[0]) / h[k] for k, o in zip(cols, outs[1:], strict=True)], axis=-1)

    out, jac = probed(cur)
    err = np.sum((y - out) ** 2, axis=(1, 2))
    for _ in range(steps):
        trial = cur.copy()
        trial[:, cols] += solve_x0(jac, y - out)
        out_t, jac_t = probed(trial)
        err_t = np.sum((y - out_t) ** 2, axis=(1, 2))
        better = err_t < err
        if not better.any():
            break
        cur[better], out[better], err[better] = trial[better], out_t[better], err_t[better]
        jac[better] = jac_t[better]
    return cur


def example_steps(
    rng: np.random.Generator,
    runs: int = 12,
    samples: int = 1000,
    dt: float = 1e-3,
    friction: tuple[float, float] = (2e-3, 1e-3),
    kappa: float = 1e5,
    extra_mode: bool = False,
    inputs: bool = True,
    eps: float = 1e-3,
) -> tuple[extensions._Step, np.ndarray]:
    """One batch of the nonlinear simulation as a diagnosis builds it (``_step_matrices``): the
    paper's arm at scattered stop angles, belts within 15 % of the identified ones, random torques
    and arrival states of a fraction of a milliradian (``inputs=False``: no torques, a free decay
    as the independent plant's sets record it)."""
    from types import SimpleNamespace

    from sim_backend.physics.arm import IDENTIFIED, TABLE1

    spec = extensions.ModelSpec(
        extra_mode=(40.0, 0.02) if extra_mode else None, coulomb=any(friction), cubic=kappa != 0.0
    )
    base: Any = SimpleNamespace(geometry=TABLE1, dt=dt)
    decay = synthetic_decays(rng, runs, samples, dt, inputs)
    b = IDENTIFIED
    theta = np.log([b.c1, b.c2, b.k1, b.k2]) + rng.uniform(-0.15, 0.15, 4)
    if extra_mode:
        theta = np.concatenate([theta, [np.log(40.0), np.log(0.02)]])
    s = spec.n_states
    scale = np.array([0.05, 0.05, 5e-4, 5e-4, 0.01, 1e-4])[:s]
    lin = np.concatenate(
        [scale * rng.standard_normal((runs, s)), 1e-2 * rng.standard_normal((runs, 4 if s == 4 else 8))],
        axis=1,
    )
    st = extensions._step_matrices(base, spec, decay, lin, theta, friction, kappa, eps)
    return st, lin[:, :s]


_LIBRARY_TANH: list[Any] = []


def library_tanh_euler() -> Any:
    """``euler_kernel.euler`` as it was before its own ``tanh``: the same loop with the C
    library's ``math.tanh`` (compiled here, once per process, not cached; needs Numba).
    ``tests/test_euler_tanh.py`` and the diagnoses compared in docs/benchmarks.md run it."""
    if not _LIBRARY_TANH:
        import math
        import types

        import numba

        from sim_backend.analysis.diagnosis import euler_kernel

        py = euler_kernel.euler.py_func
        scope = dict(py.__globals__, tanh=numba.njit(inline="always")(lambda z: math.tanh(z)))
        form = types.FunctionType(py.__code__, scope, py.__name__, py.__defaults__)
        _LIBRARY_TANH.append(numba.njit(nogil=True, boundscheck=False, error_model="numpy")(form))
    return _LIBRARY_TANH[0]


@contextlib.contextmanager
def library_tanh() -> Iterator[None]:
    """Within it, the nonlinear simulation runs ``library_tanh_euler`` (the form before)."""
    extensions._compiled()
    saved = extensions._KERNEL[0]
    extensions._KERNEL[0] = library_tanh_euler()
    try:
        yield
    finally:
        extensions._KERNEL[0] = saved


def bench_simulate() -> dict:
    """One Jacobian-sized batch (12 runs x 11 perturbations, 1000 samples): the loop form, the
    NumPy form and (if installed) the compiled form of ``extensions._propagate``."""
    rng = np.random.default_rng(0)
    st, x0 = example_steps(rng)
    steps, x0s = [st] * 11, [x0 * (1 + 1e-6 * k) for k in range(11)]
    kernel = extensions._compiled()
    rows = {"loop form (before)": _best_of(lambda: propagate_loop_form(steps, x0s))}
    with extensions.numpy_form():
        rows["NumPy form"] = _best_of(lambda: extensions._propagate(steps, x0s))
    if kernel is not None:
        extensions._propagate(steps, x0s)  # compile (or load the cached code) first
        with library_tanh():
            extensions._propagate(steps, x0s)  # compile
            rows["compiled, math.tanh (before)"] = _best_of(lambda: extensions._propagate(steps, x0s))
        rows["compiled (Numba)"] = _best_of(lambda: extensions._propagate(steps, x0s))
    before = rows["loop form (before)"]
    return {
        "load": round(os.getloadavg()[0], 2),
        "simulations": 132,
        "samples": 1000,
        "substeps": NONLINEAR_SUBSTEPS,
        "rows": [
            {"form": k, "seconds": round(v, 4), "ratio": round(before / v, 1) if v > 0 else None}
            for k, v in rows.items()
        ],
    }
