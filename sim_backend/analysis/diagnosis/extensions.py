"""The extended models of a diagnosis: Eq. (5) plus what the findings name, fitted on training runs.

Linear extensions (solved by variable projection like the baseline, ``identify.fit_projected``):

* ``payload_change`` -- the heavier group carries a point mass dm at lt (mt + dm, It + dm lt^2);
* ``extra_mode`` -- a resonance y'' + 2 zeta w y' + w^2 y = -(joint accelerations) that turns the
  whole arm: y adds to theta2 and to theta_ee.

Nonlinear extensions (output-error fit of the global parameters and each training run's
initial state; exponential Euler with the nonlinear torques held over dt / NONLINEAR_SUBSTEPS):

* ``coulomb_friction`` -- a dry-friction torque F_j tanh(q_j' / eps) on each joint (eps is the
  plant's ``FRICTION_SMOOTHING_RAD_S``);
* ``cubic_stiffness`` -- belt torque k_j q_j (1 + kappa q_j^2).

Every extension is built on ``arm.state_matrix`` (Eq. 6 in one place). A fitted model's
dynamics are frozen for the held-out comparison (``gain``), where only each held-out run's
arrival state and offsets are fitted (or predicted from its stop position).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import optimize

from sim_backend.analysis.identify import (
    B_ACCEL,
    C_OUT,
    DecayRun,
    Identification,
    ModelFn,
    model_basis,
    predict,
    solve_x0,
    stack_y,
)
from sim_backend.physics.arm import ArmGeometry, BeltParams, inverse_mass_matrices, state_matrix
from sim_backend.physics.plant import FRICTION_SMOOTHING_RAD_S

DECIMATE = 3  # the nonlinear fit compares every third sample (the simulation runs at every one)
NONLINEAR_SUBSTEPS = 4  # exponential Euler at dt/4 in the extended nonlinear model
NONLINEAR_MAX_RUNS = 12  # training runs used to fit the nonlinear extensions (speed)
NONLINEAR_MAX_NFEV = 30
KAPPA_SCALE = 1e5  # rad^-2 per unit of the fitted parameter
FRICTION_SCALE = 1e-3  # N m per unit of the fitted parameter


@dataclass(frozen=True)
class ModelSpec:
    """What the model contains beyond Eq. (5)."""

    heavier_runs: frozenset[int] | None = None
    extra_mode: tuple[float, float] | None = None  # (Hz, zeta) start
    coulomb: bool = False
    cubic: bool = False

    @property
    def effects(self) -> tuple[str, ...]:
        out = []
        if self.heavier_runs:
            out.append("payload_change")
        if self.extra_mode is not None:
            out.append("extra_mode")
        if self.coulomb:
            out.append("coulomb_friction")
        if self.cubic:
            out.append("cubic_stiffness")
        return tuple(out)

    @property
    def nonlinear(self) -> bool:
        return self.coulomb or self.cubic

    @property
    def n_states(self) -> int:
        return 6 if self.extra_mode is not None else 4

    def with_effect(self, effect: str, params: Mapping[str, Any]) -> ModelSpec:
        if effect == "payload_change":
            return replace(self, heavier_runs=frozenset(params["heavier_runs"]))
        if effect == "extra_mode":
            return replace(self, extra_mode=(float(params["frequency_hz"]), float(params["damping_ratio"])))
        if effect == "coulomb_friction":
            return replace(self, coulomb=True)
        if effect == "cubic_stiffness":
            return replace(self, cubic=True)
        raise ValueError(f"no extension for {effect}")


@dataclass(frozen=True)
class FittedModel:
    """An extended model with its dynamics fitted on the training runs."""

    spec: ModelSpec
    theta: np.ndarray  # the linear part: log(c1, c2, k1, k2) [, dm] [, log f, log zeta]
    friction: tuple[float, float] = (0.0, 0.0)  # N m on theta2, thetat
    kappa: float = 0.0  # rad^-2
    lin_train: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)), repr=False)

    @property
    def belts(self) -> BeltParams:
        return BeltParams(*[float(v) for v in np.exp(self.theta[:4])])

    @property
    def mass_difference_kg(self) -> float:
        return float(self.theta[4]) if self.spec.heavier_runs else 0.0

    @property
    def extra_mode(self) -> tuple[float, float] | None:
        if self.spec.extra_mode is None:
            return None
        i = 5 if self.spec.heavier_runs else 4
        return float(math.exp(self.theta[i])), float(math.exp(self.theta[i + 1]))

    @property
    def params(self) -> dict[str, Any]:
        b = self.belts
        out: dict[str, Any] = {"c1": b.c1, "c2": b.c2, "k1": b.k1, "k2": b.k2}
        if self.spec.heavier_runs:
            out["mass_difference_kg"] = self.mass_difference_kg
        if self.extra_mode is not None:
            out["extra_mode_hz"], out["extra_mode_damping"] = self.extra_mode
        if self.spec.coulomb:
            out["friction_nm"] = {"theta2": self.friction[0], "thetat": self.friction[1]}
        if self.spec.cubic:
            out["kappa_per_rad2"] = self.kappa
        return out


def baseline_model(base: Identification) -> FittedModel:
    b = base.belts
    return FittedModel(ModelSpec(), np.log([b.c1, b.c2, b.k1, b.k2]), lin_train=base.lin_train)


def geometries(
    geom: ArmGeometry, runs: Sequence[DecayRun], heavier: frozenset[int] | None, dm: float
) -> list[ArmGeometry]:
    if not heavier:
        return [geom] * len(runs)
    heavy = replace(geom, mt=geom.mt + dm, It=geom.It + dm * geom.lt**2)
    return [heavy if r.run in heavier else geom for r in runs]


def linear_model(geom: ArmGeometry, runs: Sequence[DecayRun], spec: ModelSpec) -> ModelFn:
    """ModelFn of the linear part: theta = log(c1, c2, k1, k2) [, dm] [, log f, log zeta]."""
    n_runs = len(runs)

    def model(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        c1, c2, k1, k2 = np.exp(theta[:4])
        i = 4
        dm = 0.0
        if spec.heavier_runs:
            dm = float(theta[i])
            i += 1
        minv = inverse_mass_matrices(geometries(geom, runs, spec.heavier_runs, dm), [r.phi_rad for r in runs])
        a4 = state_matrix(minv, np.diag([c1, c2]), np.diag([k1, k2]))
        if spec.extra_mode is None:
            return a4, C_OUT, B_ACCEL
        w = 2 * math.pi * math.exp(theta[i])
        z = math.exp(theta[i + 1])
        # The extra resonance turns the whole arm (the column / inner-arm belts the paper
        # suspects): y adds to theta2 and theta_ee; it is driven by the same joint accelerations.
        a = np.zeros((n_runs, 6, 6))
        a[:, :4, :4] = a4
        a[:, 4, 4] = -2 * z * w
        a[:, 4, 5] = -w * w
        a[:, 5, 4] = 1.0
        c = np.zeros((2, 6))
        c[:, :4] = C_OUT
        c[:, 5] = 1.0
        b = np.zeros((6, 8))
        b[:4, :4] = B_ACCEL
        b[4, 4:] = [-1.0, -1.0, -1.0, -1.0]
        return a, c, b

    return model


def stack_inputs(u: np.ndarray | None, spec: ModelSpec) -> np.ndarray | None:
    if u is None or spec.extra_mode is None:
        return u
    return np.concatenate([u, u], axis=2)  # the extra mode gets its own input coefficients


def linear_basis(base: Identification, fm: FittedModel, runs: Sequence[DecayRun]) -> np.ndarray:
    """(runs, n, 2, states + inputs) responses of the linear part of ``fm``."""
    y, u = stack_y(runs)
    return model_basis(
        fm.theta, linear_model(base.geometry, runs, fm.spec), y, stack_inputs(u, fm.spec), base.dt
    )


def gain_columns(n_states: int, n_cols: int) -> list[int]:
    """Columns of the torque gains: inputs come in blocks [tau_T, tau_R, const_T, const_R]."""
    return [c for c in range(n_states, n_cols) if (c - n_states) % 4 in (0, 1)]


# ---------------------------------------------------------------------------------------------
# fitting on the training runs


def fit_linear(base: Identification, spec: ModelSpec, start: FittedModel | None = None) -> FittedModel:
    """Variable-projection fit of the linear part of ``spec`` on the training runs."""
    train = base.train
    theta0 = list(start.theta[:4]) if start is not None else list(baseline_model(base).theta)
    if spec.heavier_runs:
        theta0.append(start.mass_difference_kg if start is not None and start.spec.heavier_runs else 0.05)
    if spec.extra_mode is not None:
        em = start.extra_mode if start is not None and start.extra_mode else spec.extra_mode
        theta0 += [math.log(em[0]), math.log(max(em[1], 1e-3))]
    model = linear_model(base.geometry, train, spec)
    y, u = stack_y(train)
    u = stack_inputs(u, spec)

    def resid(theta: np.ndarray) -> np.ndarray:
        basis = model_basis(theta, model, y, u, base.dt)
        return (y - predict(basis, solve_x0(basis, y))).reshape(-1)

    sol = optimize.least_squares(resid, np.asarray(theta0), method="lm", x_scale="jac", xtol=1e-9, ftol=1e-11)
    basis = model_basis(sol.x, model, y, u, base.dt)
    return FittedModel(spec, sol.x, lin_train=solve_x0(basis, y))


def simulate(
    base: Identification,
    fm: FittedModel,
    runs: Sequence[DecayRun],
    lin: np.ndarray,
    friction: tuple[float, float] | None = None,
    kappa: float | None = None,
    theta: np.ndarray | None = None,
) -> np.ndarray:
    """Outputs (runs, n, 2) of ``fm`` for each run's linear coefficients ``lin`` (states, inputs).

    Linear models: the response basis. Nonlinear: exponential Euler of the linear part with the
    dry-friction and cubic belt torques held over dt / NONLINEAR_SUBSTEPS.
    """
    friction = fm.friction if friction is None else friction
    kappa = fm.kappa if kappa is None else kappa
    theta = fm.theta if theta is None else theta
    model = linear_model(base.geometry, runs, fm.spec)
    y, u = stack_y(runs)
    u = stack_inputs(u, fm.spec)
    if not fm.spec.nonlinear:
        return predict(model_basis(theta, model, y, u, base.dt), lin)
    a, c, b = model(theta)
    s = a.shape[1]
    n_runs, n = y.shape[0], y.shape[1]
    dm = float(theta[4]) if fm.spec.heavier_runs else 0.0
    minv = inverse_mass_matrices(
        geometries(base.geometry, runs, fm.spec.heavier_runs, dm), [r.phi_rad for r in runs]
    )
    h = base.dt / NONLINEAR_SUBSTEPS
    b_q = np.zeros((n_runs, s, 2))
    b_q[:, 0:2, :] = minv
    lam, v = np.linalg.eig(a)
    vinv = np.linalg.inv(v)
    mu = np.exp(lam * h)
    ad = (v @ (mu[..., None] * vinv)).real
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(np.abs(lam) > 1e-12, (mu - 1) / lam, h)
    bd_q = (v @ (g[..., None] * (vinv @ b_q))).real
    x = lin[:, :s].copy()
    drive = np.zeros((n_runs, n, s))
    if u is not None and b is not None:
        bb = np.broadcast_to(b, (n_runs, s, b.shape[-1]))
        bd_in = (v @ (g[..., None] * (vinv @ bb))).real
        drive = np.einsum("rsi,rni->rns", bd_in, u * lin[:, None, s:])
    b1 = math.exp(theta[2])
    b2 = math.exp(theta[3])
    kdiag = np.array([b1, b2])
    f = np.asarray(friction, dtype=float)
    out = np.empty((n_runs, n, 2))
    adt = ad.transpose(0, 2, 1)
    bqt = bd_q.transpose(0, 2, 1)
    for k in range(n):
        out[:, k] = x @ c.T if c.ndim == 2 else np.einsum("os,rs->ro", c, x)
        if k == n - 1:
            break
        dk = drive[:, k + 1]
        for _ in range(NONLINEAR_SUBSTEPS):
            q = x[:, 2:4]
            tq = -f * np.tanh(x[:, 0:2] / FRICTION_SMOOTHING_RAD_S) - kappa * kdiag * q**3
            x = np.einsum("rs,rst->rt", x, adt) + dk + np.einsum("rq,rqs->rs", tq, bqt)
    return out


def fit_model(base: Identification, spec: ModelSpec, start: FittedModel | None = None) -> FittedModel:
    """Fit ``spec`` on the training runs; nonlinear parts start from the fitted linear part."""
    lin_spec = replace(spec, coulomb=False, cubic=False)
    fl = fit_linear(base, lin_spec, start)
    if not spec.nonlinear:
        return fl
    return _fit_nonlinear(base, spec, fl, start)


def _fit_nonlinear(
    base: Identification, spec: ModelSpec, fl: FittedModel, start: FittedModel | None
) -> FittedModel:
    train = base.train
    idx = np.arange(len(train))
    if len(train) > NONLINEAR_MAX_RUNS:
        idx = np.linspace(0, len(train) - 1, NONLINEAR_MAX_RUNS).round().astype(int)
    runs = [train[i] for i in idx]
    y, _ = stack_y(runs)
    s = spec.n_states
    lin0 = fl.lin_train[idx]
    glob0 = list(fl.theta)
    n_lin = len(glob0)
    if spec.coulomb:
        f0 = start.friction if start is not None and start.spec.coulomb else (0.1 * FRICTION_SCALE,) * 2
        glob0 += [f0[0] / FRICTION_SCALE, f0[1] / FRICTION_SCALE]
    if spec.cubic:
        glob0 += [start.kappa / KAPPA_SCALE if start is not None and start.spec.cubic else 0.0]
    ng = len(glob0)
    nr = len(runs)
    scale_x0 = np.abs(lin0[:, :s]).mean(axis=0) + 1e-12
    p0 = np.concatenate([glob0, (lin0[:, :s] / scale_x0).ravel()])
    proto = FittedModel(spec, fl.theta)

    def unpack(p: np.ndarray) -> tuple[np.ndarray, tuple[float, float], float, np.ndarray]:
        i = n_lin
        fr = (0.0, 0.0)
        kap = 0.0
        if spec.coulomb:
            fr = (abs(p[i]) * FRICTION_SCALE, abs(p[i + 1]) * FRICTION_SCALE)
            i += 2
        if spec.cubic:
            kap = float(p[i]) * KAPPA_SCALE
        lin = lin0.copy()
        lin[:, :s] = p[ng:].reshape(nr, s) * scale_x0
        return p[:n_lin], fr, kap, lin

    def resid(p: np.ndarray) -> np.ndarray:
        th, fr, kap, lin = unpack(p)
        return (y - simulate(base, proto, runs, lin, fr, kap, th))[:, ::DECIMATE].reshape(-1)

    m = y[:, ::DECIMATE].size
    sparsity = np.zeros((m, p0.size), dtype=bool)
    sparsity[:, :ng] = True
    per = m // nr
    for r in range(nr):
        sparsity[r * per : (r + 1) * per, ng + s * r : ng + s * r + s] = True
    sol = optimize.least_squares(
        resid,
        p0,
        jac_sparsity=sparsity,
        method="trf",
        x_scale="jac",
        max_nfev=NONLINEAR_MAX_NFEV,
        xtol=1e-8,
        ftol=1e-8,
    )
    th, fr, kap, _ = unpack(sol.x)
    fm = FittedModel(spec, th, fr, kap)
    lin_all = fl.lin_train.copy()
    lin_all[:, :s] = arrival_states(base, fm, train, fl.lin_train)
    return replace(fm, lin_train=lin_all)


def arrival_states(
    base: Identification, fm: FittedModel, runs: Sequence[DecayRun], lin: np.ndarray, steps: int = 3
) -> np.ndarray:
    """Each run's initial state under the nonlinear ``fm`` (Gauss-Newton from the linear one)."""
    y, _ = stack_y(runs)
    s = fm.spec.n_states
    x0 = lin[:, :s].copy()
    scale = np.abs(x0).mean(axis=0) + 1e-12
    cur = lin.copy()
    for _ in range(steps):
        cur[:, :s] = x0
        out = simulate(base, fm, runs, cur)
        cols = []
        for j in range(s):
            xp = cur.copy()
            xp[:, j] += 1e-3 * scale[j]
            cols.append((simulate(base, fm, runs, xp) - out) / (1e-3 * scale[j]))
        x0 = x0 + solve_x0(np.stack(cols, axis=3), y - out)
    return x0
