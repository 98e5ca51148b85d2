"""The baseline fit (``identify.fit_projected``, Eq. 5 by variable projection) with an analytic
Jacobian instead of MINPACK's forward differences: tried for issue 18 and left out
(docs/benchmarks.md, "issue 18, session 6"). The sensitivities of the exact discretization
(Daleckii-Krein in A's eigenvectors, the doubling of ``identify.responses`` differentiated) and
Golub and Pereyra's Jacobian of the projected residual agree with central differences
(``tests/test_baseline_jacobian.py``), but the fit takes as many iterations (the payload set's 243:
the search crawls along a curved valley, not on an inexact Jacobian) and one Jacobian costs about
as much as the four residuals it replaces, more with inputs (five-dimensional FFTs).

``python -m tools.studies.baseline_jacobian SET...`` prints both fits of each set's training runs.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
from scipy import optimize, signal

from sim_backend.analysis.identify import (
    DecayRun,
    ModelFn,
    ProjectedFit,
    belts_from_modes,
    decay_runs,
    eq5_model,
    fit_projected,
    model_basis,
    predict,
    projected_residuals,
    solve_x0,
    split_runs,
    stack_y,
    start_modes,
)
from sim_backend.physics.arm import ArmGeometry, inverse_mass_matrices, state_matrix

#: theta -> dA/dtheta (runs, p, s, s) of a ModelFn whose C and B do not depend on theta
ModelDerivativeFn = Callable[[np.ndarray], np.ndarray]


def response_sensitivities(
    a: np.ndarray,
    da: np.ndarray,
    c: np.ndarray,
    dt: float,
    n: int,
    b: np.ndarray | None = None,
    u: np.ndarray | None = None,
) -> np.ndarray:
    """d ``responses`` / d theta_p for dA/dtheta_p = da (runs, p, s, s), C and B constant:
    (runs, p, n, o, s + i).

    dAd (and dBd) by the Daleckii-Krein formula in A's eigenvectors: V (E o (V^-1 dA V)) V^-1 with
    E_ij the divided difference (f(lam_i) - f(lam_j)) / (lam_i - lam_j) of f = exp(. dt) (of
    (exp(. dt) - 1) / . for Bd), f'(lam_i) on the diagonal. d(C Ad^k) by the doubling of
    ``responses`` differentiated (``_sensitivity_doubling``); the forced part is
    d(C Ad^k Bd) = d(C Ad^k) Bd + C Ad^k dBd convolved with the inputs.
    """
    r, p, s = a.shape[0], da.shape[1], a.shape[1]
    o = c.shape[0]
    lam, v = np.linalg.eig(a)
    vinv = np.linalg.inv(v)
    mu = np.exp(lam * dt)
    ad = (v @ (mu[..., None] * vinv)).real
    abar = vinv[:, None] @ da @ v[:, None]  # (runs, p, s, s)
    dl = lam[:, :, None] - lam[:, None, :]
    same = np.abs(dl) <= 1e-9 * np.maximum(np.abs(lam[:, :, None]), 1.0)
    safe = np.where(same, 1.0, dl)
    e = np.where(same, dt * mu[:, :, None], (mu[:, :, None] - mu[:, None, :]) / safe)
    dad = (v[:, None] @ (e[:, None] * abar) @ vinv[:, None]).real  # (runs, p, s, s)
    free, dfree = _sensitivity_doubling(ad, dad, c, n)
    if b is None or u is None:
        return dfree
    b = np.broadcast_to(b, (r,) + b.shape[-2:])
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.abs(lam) <= 1e-12
        gain = np.where(small, dt, (mu - 1) / lam)
        dgain = np.where(small, dt * dt / 2, (dt * mu * lam - (mu - 1)) / (lam * lam))
    g = np.where(same, dgain[:, :, None], (gain[:, :, None] - gain[:, None, :]) / safe)
    bd = (v @ (gain[..., None] * (vinv @ b))).real  # (runs, s, i)
    dbd = (v[:, None] @ (g[:, None] * abar) @ (vinv @ b)[:, None]).real  # (runs, p, s, i)
    dh = (dfree.reshape(r, p, n * o, s) @ bd[:, None]).reshape(r, p, n, o, -1)
    dh += (free.reshape(r, 1, n * o, s) @ dbd).reshape(r, p, n, o, -1)
    dforced = signal.fftconvolve(dh, u[:, None, :, None, :], axes=2)[:, :, :n]
    return np.concatenate([dfree, dforced], axis=4)


def _sensitivity_doubling(
    ad: np.ndarray, dad: np.ndarray, c: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """C Ad^k (runs, n, o, s) and its derivatives d(C Ad^k) (runs, p, n, o, s) for dAd = dad
    (runs, p, s, s): ``_free_response_doubling`` with d(F Ad^m) = dF Ad^m + F d(Ad^m) and
    d(Ad^2m) = d(Ad^m) Ad^m + Ad^m d(Ad^m). (The block-triangular [[Ad, 0], [dAd, Ad]] gives the
    same, but NumPy's batched products of 8 x 8 matrices were 20 times slower than of 4 x 4.)"""
    r, s = ad.shape[0], ad.shape[1]
    p, o = dad.shape[1], c.shape[0]
    f = np.empty((r, n * o, s))
    df = np.empty((r, n * o, p, s))  # rows by parameter: both products below are plain batches
    f[:, :o] = c
    df[:, :o] = 0.0
    m, q, dq = 1, ad, dad
    with np.errstate(all="ignore"):
        while m < n:
            k = min(m, n - m)
            np.matmul(f[:, : k * o], q, out=f[:, m * o : (m + k) * o])
            new = df[:, m * o : (m + k) * o]
            np.matmul(df[:, : k * o].reshape(r, k * o * p, s), q, out=new.reshape(r, k * o * p, s))
            new += (f[:, : k * o] @ dq.transpose(0, 2, 1, 3).reshape(r, s, p * s)).reshape(r, k * o, p, s)
            m += k
            if m < n:
                dq = dq @ q[:, None] + q[:, None] @ dq
                q = q @ q
    return f.reshape(r, n, o, s), df.reshape(r, n, o, p, s).transpose(0, 3, 1, 2, 4)


def projected_jacobian(
    basis: np.ndarray, dbasis: np.ndarray, lin: np.ndarray, resid: np.ndarray
) -> np.ndarray:
    """Jacobian (residuals, p) of the variable-projection residual r = y - Phi lin(theta), lin the
    least-squares coefficients of each run (Golub and Pereyra's full form, not Kaufman's):
    dr/dtheta_p = -(I - Phi Phi^+) dPhi_p lin - Phi (Phi^T Phi)^-1 dPhi_p^T r, per run.

    basis (runs, n, o, k), dbasis (runs, p, n, o, k), lin (runs, k), resid (runs * n * o,).
    The Gram matrix is column-scaled as in ``solve_x0`` (its tiny ridge is left out here)."""
    r, n, o, k = basis.shape
    p = dbasis.shape[1]
    g = basis.reshape(r, n * o, k)
    dg = dbasis.reshape(r, p, n * o, k)
    gt = g.transpose(0, 2, 1)
    gram = gt @ g
    scale = np.sqrt(np.diagonal(gram, axis1=1, axis2=2))
    inv = 1.0 / np.where(scale == 0, 1.0, scale)
    gram = gram * inv[:, :, None] * inv[:, None, :] + 1e-12 * np.eye(k)
    dlin = dg @ lin[:, None, :, None]  # (runs, p, N, 1): dPhi_p lin
    rr = resid.reshape(r, 1, n * o, 1)
    rhs = (gt[:, None] @ dlin)[..., 0] - (dg.transpose(0, 1, 3, 2) @ rr)[..., 0]  # (runs, p, k)
    coef = np.linalg.solve(gram[:, None], (rhs * inv[:, None])[..., None])[..., 0] * inv[:, None]
    jac = (g[:, None] @ coef[..., None] - dlin)[..., 0]  # (runs, p, N)
    return np.ascontiguousarray(jac.transpose(0, 2, 1)).reshape(r * n * o, p)


def model_sensitivities(
    theta: np.ndarray,
    model: ModelFn,
    derivatives: ModelDerivativeFn,
    y: np.ndarray,
    u: np.ndarray | None,
    dt: float,
) -> np.ndarray:
    """d basis / d theta (runs, p, n, o, k) of ``model_basis``."""
    a, c, b = model(theta)
    return response_sensitivities(a, derivatives(theta), c, dt, y.shape[1], b if u is not None else None, u)


def eq5_derivatives(geoms: Sequence[ArmGeometry], runs: Sequence[DecayRun]) -> ModelDerivativeFn:
    """dA/dtheta (runs, 4, 4, 4) of ``eq5_model``: A is affine in (c, k), so the column of
    parameter j is A(e_j p_j) - A(0)."""
    minv = inverse_mass_matrices(geoms, [r.phi_rad for r in runs])
    zero = np.zeros((2, 2))
    a0 = state_matrix(minv, zero, zero)

    def derivatives(theta: np.ndarray) -> np.ndarray:
        p = np.exp(theta)
        out = np.empty((minv.shape[0], 4) + a0.shape[1:])
        for j in range(4):
            d = np.zeros(4)
            d[j] = p[j]
            out[:, j] = state_matrix(minv, np.diag(d[:2]), np.diag(d[2:])) - a0
        return out

    return derivatives


def fit_analytic(
    runs: Sequence[DecayRun],
    model: ModelFn,
    theta0: np.ndarray,
    dt: float,
    derivatives: ModelDerivativeFn,
) -> ProjectedFit:
    """``identify.fit_projected`` with the analytic Jacobian (dA/dtheta = ``derivatives``)."""
    y, u = stack_y(runs)
    jac: Callable[..., np.ndarray] | str = "2-point"
    if derivatives is not None:
        last: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

        def resid(theta: np.ndarray, *_: object) -> np.ndarray:
            basis = model_basis(theta, model, y, u, dt)
            lin = solve_x0(basis, y)
            r = (y - predict(basis, lin)).reshape(-1)
            last.clear()
            last[theta.tobytes()] = (basis, lin, r)
            return r

        def jac_of(theta: np.ndarray, *_: object) -> np.ndarray:
            if theta.tobytes() not in last:  # least_squares asks at its last residual's point
                resid(theta)
            basis, lin, r = last[theta.tobytes()]
            return projected_jacobian(basis, model_sensitivities(theta, model, derivatives, y, u, dt), lin, r)

        fun: Callable[..., np.ndarray] = resid
        jac = jac_of
    else:
        fun = projected_residuals
    sol = optimize.least_squares(
        fun, theta0, jac=jac, args=(y, u, model, dt), method="lm", x_scale="jac", xtol=1e-9, ftol=1e-11
    )
    r, lin = projected_residuals(sol.x, y, u, model, dt, want_lin=True)
    n_obs = r.size
    dof = max(1, n_obs - sol.x.size - lin.size)
    rss = float(r @ r)
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * rss / dof
    return ProjectedFit(sol.x, cov, lin, math.sqrt(rss / n_obs), float(sol.cost), int(sol.nfev), rss, n_obs)


def baseline_problem(path: str) -> tuple[list[DecayRun], ModelFn, ModelDerivativeFn, np.ndarray, float]:
    """The training runs, model, dA/dtheta and start of ``identify.identify`` on the set at ``path``."""
    from sim_backend.measurement import read_set

    mset = read_set(path)
    runs = decay_runs(mset)
    tr, _ = split_runs(len(runs))
    train = [runs[i] for i in tr]
    geom = ArmGeometry(**vars(mset.geometry))
    dt = mset.sample_period_s
    found = start_modes(train, dt)
    cands = belts_from_modes(geom, float(np.mean([r.phi_rad for r in train])), found[0], found[1])
    model = eq5_model([geom] * len(train), train)
    y, u = stack_y(train)
    starts = [np.log([c.c1, c.c2, c.k1, c.k2]) for c in cands]
    costs = [float(np.sum(projected_residuals(t, y, u, model, dt) ** 2)) for t in starts]
    return train, model, eq5_derivatives([geom] * len(train), train), starts[int(np.argmin(costs))], dt


def main(argv: Sequence[str]) -> None:
    for path in argv:
        train, model, der, theta0, dt = baseline_problem(path)
        t0 = time.process_time()
        fd = fit_projected(train, model, theta0, dt)
        t1 = time.process_time()
        an = fit_analytic(train, model, theta0, dt, der)
        t2 = time.process_time()
        p_fd, p_an = np.exp(fd.theta), np.exp(an.theta)
        se = p_fd * np.sqrt(np.diag(fd.cov_theta))
        print(
            f"{path}: forward differences {fd.nfev_lm} evaluations (+ {fd.nfev_bfgs} BFGS) "
            f"{t1 - t0:.2f} s CPU, analytic {an.nfev_lm} "
            f"evaluations {t2 - t1:.2f} s CPU; parameters max relative difference "
            f"{np.max(np.abs(p_an / p_fd - 1)):.1e}, max |difference| / standard error "
            f"{np.max(np.abs(p_an - p_fd) / se):.1e}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
