"""The extended models of a diagnosis: Eq. (5) plus what the findings name, fitted on training runs.

Linear extensions (solved by variable projection like the baseline, ``identify.fit_projected``):

* ``payload_change`` -- the heavier group carries a point mass dm at lt (mt + dm, It + dm lt^2);
* ``extra_mode`` -- a resonance y'' + 2 zeta w y' + w^2 y = -(joint accelerations) that turns the
  whole arm: y adds to theta2 and to theta_ee.

Nonlinear extensions (output-error fit of the global parameters and each training run's
initial state; exponential Euler with the nonlinear torques held over dt / NONLINEAR_SUBSTEPS):

* ``coulomb_friction`` -- a dry-friction torque F_j tanh(q_j' / eps) on each joint; F_j and the
  smoothing eps (one for the arm, within ``FRICTION_EPS_RANGE_RAD_S``) are fitted;
* ``cubic_stiffness`` -- belt torque k_j q_j (1 + kappa q_j^2).

Every extension is built on ``arm.state_matrix`` (Eq. 6 in one place). A fitted model's
dynamics are frozen for the held-out comparison (``gain``), where only each held-out run's
arrival state and offsets are fitted (or predicted from its stop position).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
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

DECIMATE = 3  # the nonlinear fit compares every third sample (the simulation runs at every one)
# Exponential Euler at dt/4 in the extended nonlinear model. With the true belts and friction of
# a noise-free simulator friction set (225049330), each held-out run's arrival, gains and offsets
# fitted, the model leaves 0.37 urad at dt/2, 0.14 at dt/4, 0.022 at dt/10 (the plant's own step)
# of the 9 urad the baseline misses; at dt/2 that residue took a false 52 Hz extra mode (1.03e-4
# of the motion, the MIN_SIGNAL_SHARE floor 1e-4). The compiled loop makes dt/4 cost little more.
NONLINEAR_SUBSTEPS = 4
NONLINEAR_MAX_RUNS = 12  # training runs used to fit the nonlinear extensions (speed)
NONLINEAR_MAX_NFEV = 30
LINEAR_MAX_NFEV = 20
LINEAR_MAX_RUNS = 16  # training runs used to fit the linear extensions (speed)
DIVERGED_RAD = 1.0  # a diverged simulation's output: far off any record (micro-radians)
DIVERGED_STATE = 1e3  # a state beyond this (rad, rad/s) has run away: the simulation diverged
KAPPA_SCALE = 1e5  # rad^-2 per unit of the fitted parameter
FRICTION_SCALE = 1e-3  # N m per unit of the fitted parameter
# The friction's smoothing eps (rad/s) is fitted with its level, log eps bounded to this range by
# a tanh (its fitted parameter 0 is the range's geometric middle, 1e-3). It was the simulator's
# own 1e-3 rad/s; the independent plant smooths at 2e-4, and at 1e-3 what the model lacked
# there took a false extra mode beside the friction (independent set 446365988). Above 1e-2 rad/s
# (the order of the arm's peak joint velocity at the start of a record: 1e-4 rad at 20 Hz) the
# smoothed friction is a viscous damper, not dry friction. Below 1e-4 the explicit step does not
# resolve it: the friction held over dt / NONLINEAR_SUBSTEPS turns a joint's velocity by h F / J,
# about 3e-5 rad/s for 2.5e-4 s, 7e-4 N m and 0.006 kg m^2, a third of 1e-4, so the tanh chatters
# about zero and a free decay's stick-slip amplifies rounding (tests/test_vectorised_simulate.py:
# the NumPy and loop forms 1e-9 apart on 0 of 1500 draws from 1e-4 up, 2 of 360 down to 2e-5).
# The range began at 2e-5 for a while (session 6): on 48-run independent set 3000 eps ran to
# 2.7e-5 (truth 2e-4), the held-out arrival fits failed (-149 %) and the friction was missed;
# from 1e-4 it fits eps 2.07e-4, the friction within 0.7 % and gains 0.695.
FRICTION_EPS_RANGE_RAD_S = (1e-4, 1e-2)
# The smoothing the first stage holds: the geometric middle of the range as it first was
# (2e-5..1e-2), kept when the range began at 1e-4: held at the new middle (1e-3) the first stage's
# levels came out wrong on independent set 2060559021 (0.028 / 0.031 N m for 0.021 / 0.0076).
EPS_START = math.sqrt(2e-5 * 1e-2)  # 4.47e-4 rad/s
EPS_GRID = 7  # starting smoothings tried after the friction levels are fitted (spread in log eps)
# The smallest scale of an input coefficient (an offset: rad/s^2; a torque gain is ~1e2): a
# column of zeros (offsets of a set without static torque) must still be probed and stepped.
INPUT_COEF_FLOOR = 1e-3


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

    def without(self, effect: str) -> ModelSpec:
        if effect == "payload_change":
            return replace(self, heavier_runs=None)
        if effect == "extra_mode":
            return replace(self, extra_mode=None)
        if effect == "coulomb_friction":
            return replace(self, coulomb=False)
        if effect == "cubic_stiffness":
            return replace(self, cubic=False)
        raise ValueError(f"no extension for {effect}")


@dataclass(frozen=True)
class FittedModel:
    """An extended model with its dynamics fitted on the training runs."""

    spec: ModelSpec
    theta: np.ndarray  # the linear part: log(c1, c2, k1, k2) [, dm] [, log f, log zeta]
    friction: tuple[float, float] = (0.0, 0.0)  # N m on theta2, thetat
    kappa: float = 0.0  # rad^-2
    friction_eps: float = EPS_START  # rad/s, fitted with the friction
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
            out["friction_smoothing_rad_s"] = self.friction_eps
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


class _InverseMass:
    """Each run's M^-1 for a payload dm, the last one kept: only dm changes it, and the fits ask
    for the same dm many times (every dm without a payload)."""

    def __init__(self, geom: ArmGeometry, runs: Sequence[DecayRun], heavier: frozenset[int] | None):
        self.geom, self.runs, self.heavier = geom, runs, heavier
        self.dm: float | None = None
        self.minv = np.zeros((0, 2, 2))

    def __call__(self, dm: float) -> np.ndarray:
        if self.dm is None or dm != self.dm:
            geoms = geometries(self.geom, self.runs, self.heavier, dm)
            self.minv = inverse_mass_matrices(geoms, [r.phi_rad for r in self.runs])
            self.dm = dm
        return self.minv


def linear_model(
    geom: ArmGeometry, runs: Sequence[DecayRun], spec: ModelSpec, inverse_mass: _InverseMass | None = None
) -> ModelFn:
    """ModelFn of the linear part: theta = log(c1, c2, k1, k2) [, dm] [, log f, log zeta]."""
    n_runs = len(runs)
    minv_of = inverse_mass or _InverseMass(geom, runs, spec.heavier_runs)

    def model(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        c1, c2, k1, k2 = np.exp(theta[:4])
        i = 4
        dm = 0.0
        if spec.heavier_runs:
            dm = float(theta[i])
            i += 1
        minv = minv_of(dm)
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
    lower, upper = [-np.inf] * 4, [np.inf] * 4
    if spec.heavier_runs:
        theta0.append(start.mass_difference_kg if start is not None and start.spec.heavier_runs else 0.05)
        lower.append(-0.5 * base.geometry.mt)  # the heavier group keeps a positive mass
        upper.append(10 * base.geometry.mt)
    if spec.extra_mode is not None:
        em = start.extra_mode if start is not None and start.extra_mode else spec.extra_mode
        theta0 += [math.log(em[0]), math.log(max(em[1], 1e-3))]
        # a trial step once sent log(zeta) past exp's range (OverflowError): the mode stays
        # between 1 Hz and Nyquist, its damping between 1e-4 and 2
        lower += [0.0, math.log(1e-4)]
        upper += [math.log(0.5 / base.dt), math.log(2.0)]
    lo, hi = np.asarray(lower), np.asarray(upper)
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    theta0 = list(np.clip(theta0, lo + 1e-6 * span, hi - 1e-6 * span))
    sub = _subset(train, LINEAR_MAX_RUNS)
    model = linear_model(base.geometry, sub, spec)
    y, u = stack_y(sub)
    u = stack_inputs(u, spec)

    def raw(theta: np.ndarray) -> np.ndarray:
        basis = model_basis(theta, model, y, u, base.dt)
        return np.asarray((y - predict(basis, solve_x0(basis, y))).reshape(-1))

    unit = _residual_unit(raw(np.asarray(theta0)))

    def resid(theta: np.ndarray) -> np.ndarray:
        return raw(theta) / unit

    sol = optimize.least_squares(
        resid,
        np.asarray(theta0),
        method="trf",
        x_scale="jac",
        xtol=1e-9,
        ftol=1e-11,
        max_nfev=LINEAR_MAX_NFEV,
        bounds=(lo, hi),
    )
    y, u = stack_y(train)
    basis = model_basis(sol.x, linear_model(base.geometry, train, spec), y, stack_inputs(u, spec), base.dt)
    return FittedModel(spec, sol.x, lin_train=solve_x0(basis, y))


def _residual_unit(r0: np.ndarray) -> float:
    """The starting residual's RMS: the fits work in units of it. ``least_squares`` (trf) stops
    when the gradient J^T r is below an absolute ``gtol``; residuals of micro-radians made it stop
    at its first evaluation, the start returned as the fit (a cubic kappa of exactly 0)."""
    rms = float(np.sqrt(np.mean(r0 * r0))) if r0.size else 0.0
    return rms if np.isfinite(rms) and rms > 0 else 1.0


def _subset(runs: Sequence[DecayRun], most: int) -> list[DecayRun]:
    """At most ``most`` runs spread evenly over the stop positions."""
    if len(runs) <= most:
        return list(runs)
    idx = np.linspace(0, len(runs) - 1, most).round().astype(int)
    return [runs[i] for i in idx]


@dataclass(frozen=True)
class _Step:
    """Per-run matrices of one substep of the nonlinear simulation (exponential Euler)."""

    adt: np.ndarray  # (runs, s, s): x_next = x @ adt + ...
    bqt: np.ndarray  # (runs, 2, s): nonlinear joint torques -> state
    drive: np.ndarray  # (runs, n, s): the inputs' part, per substep, held over each tick
    c: np.ndarray  # (o, s)
    fk: np.ndarray  # (runs, 2) N m
    kk: np.ndarray  # (runs, 2) kappa k_j, N m / rad^3
    fe: np.ndarray  # (runs,) the friction's smoothing eps, rad/s
    # (runs, inputs, n, s): each input's part of ``drive`` for a unit coefficient; ``drive`` is
    # linear in the runs' input coefficients (torque gains, offsets), so a fit of them needs no
    # new discretization (``_with_inputs``)
    drive_cols: np.ndarray | None = None
    driven: bool = True  # False: no inputs, ``drive`` is zero (the compiled loop skips it)


def _with_inputs(st: _Step, coefs: np.ndarray) -> _Step:
    """``st`` with each run's input coefficients (runs, inputs) replaced."""
    if st.drive_cols is None or not st.drive_cols.shape[1]:
        return st
    return replace(st, drive=np.einsum("rins,ri->rns", st.drive_cols, coefs))


def _step_matrices(
    base: Identification,
    spec: ModelSpec,
    runs: Sequence[DecayRun],
    lin: np.ndarray,
    theta: np.ndarray,
    friction: tuple[float, float],
    kappa: float,
    eps: float,
    inverse_mass: _InverseMass | None = None,
) -> _Step:
    minv_of = inverse_mass or _InverseMass(base.geometry, runs, spec.heavier_runs)
    model = linear_model(base.geometry, runs, spec, minv_of)
    y, u = stack_y(runs)
    u = stack_inputs(u, spec)
    a, c, b = model(theta)
    s = a.shape[1]
    n_runs, n = y.shape[0], y.shape[1]
    minv = minv_of(float(theta[4]) if spec.heavier_runs else 0.0)  # the model's own, not inverted again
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
    drive = np.zeros((n_runs, n, s))
    drive_cols = None
    if u is not None and b is not None:
        bb = np.broadcast_to(b, (n_runs, s, b.shape[-1]))
        bd_in = (v @ (g[..., None] * (vinv @ bb))).real  # (runs, s, inputs)
        drive_cols = u.transpose(0, 2, 1)[..., None] * bd_in.transpose(0, 2, 1)[:, :, None, :]
        drive = np.einsum("rins,ri->rns", drive_cols, lin[:, s:])  # (runs, n, s)
    driven = u is not None and b is not None
    fk, kk = _friction_rows(friction, n_runs), _kappa_rows(kappa, theta, n_runs)
    fe = np.full(n_runs, float(eps))
    return _Step(ad.transpose(0, 2, 1), bd_q.transpose(0, 2, 1), drive, c, fk, kk, fe, drive_cols, driven)


def _friction_rows(friction: tuple[float, float], n_runs: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(friction, dtype=float), (n_runs, 2))


def _kappa_rows(kappa: float, theta: np.ndarray, n_runs: int) -> np.ndarray:
    """kappa k_j of each run (theta's log k1, log k2)."""
    return np.broadcast_to(kappa * np.exp(theta[2:4]), (n_runs, 2))


def _propagate(steps: Sequence[_Step], x0s: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Run several simulations as one batch (the loop's cost is per step, not per run)."""
    x = np.concatenate(x0s).astype(float)
    use_f = any(bool(np.any(st.fk)) for st in steps)
    use_k = any(bool(np.any(st.kk)) for st in steps)
    kernel = _compiled()
    if kernel is not None:  # the outputs straight from the compiled loop (no state history kept)
        return _propagate_compiled(kernel, steps, x, use_f, use_k)
    adt = np.concatenate([st.adt for st in steps])
    bqt = np.concatenate([st.bqt for st in steps])
    drive = np.concatenate([st.drive for st in steps])
    fk = np.concatenate([st.fk for st in steps])
    kk = np.concatenate([st.kk for st in steps])
    eps = np.concatenate([st.fe for st in steps])
    n = drive.shape[1]
    hist = np.empty((n,) + x.shape)
    with np.errstate(all="ignore"):  # a trial kappa can make the explicit step diverge: nan, judged below
        _loop(x, hist, drive.transpose(1, 0, 2), adt, bqt, fk, kk, use_f, use_k, eps)
    # A run that ran away is held at DIVERGED_RAD from there on, before the output map: huge
    # finite states would overflow the squares of every error computed from them.
    lost = np.logical_or.accumulate(~np.isfinite(hist) | (np.abs(hist) > DIVERGED_STATE), axis=0)
    hist[lost] = DIVERGED_RAD
    out, start = [], 0
    for st in steps:
        r = st.adt.shape[0]
        # one matrix product over every sample and run (a stacked matmul of (n, r, s) is n tiny ones)
        flat = hist[:, start : start + r].reshape(n * r, -1) @ st.c.T
        out.append(flat.reshape(n, r, -1).transpose(1, 0, 2))
        start += r
    return out


def _propagate_compiled(
    kernel: Any, steps: Sequence[_Step], x: np.ndarray, use_f: bool, use_k: bool
) -> list[np.ndarray]:
    """``euler_kernel.euler`` on the batch laid out runs-last (each step's arrays copied into
    place, as the concatenation did); each simulation's outputs (runs, n, o) a view of the result."""
    nb, s = x.shape
    n = steps[0].drive.shape[1]
    o = steps[0].c.shape[0]
    driven = any(st.driven for st in steps)  # a set without torques: no drive to copy or add
    drive = np.empty((n, s, nb) if driven else (1, s, nb))
    adt = np.empty((s, s, nb))
    bqt = np.empty((2, s, nb))
    c = np.empty((o, s, nb))
    fk = np.empty((2, nb))
    kk = np.empty((2, nb))
    fe = np.empty(nb)
    bounds, start = [], 0
    for st in steps:
        end = start + st.adt.shape[0]
        if driven:
            drive[:, :, start:end] = st.drive.transpose(1, 2, 0)
        adt[:, :, start:end] = st.adt.transpose(1, 2, 0)
        bqt[:, :, start:end] = st.bqt.transpose(1, 2, 0)
        c[:, :, start:end] = st.c[:, :, None]
        fk[:, start:end] = st.fk.T
        kk[:, start:end] = st.kk.T
        fe[start:end] = st.fe
        bounds.append((start, end))
        start = end
    out = np.empty((n, o, nb))
    kernel(
        np.ascontiguousarray(x.T),
        out,
        c,
        drive,
        adt,
        bqt,
        fk,
        kk,
        use_f,
        use_k,
        driven,
        fe,
        NONLINEAR_SUBSTEPS,
        DIVERGED_STATE,
        DIVERGED_RAD,
    )
    return [out[:, :, a:b].transpose(2, 0, 1) for a, b in bounds]


_KERNEL: list[Any] = []


def _compiled() -> Any:
    """``euler_kernel.euler`` when Numba is installed (the ``fast`` extra), else None;
    ``SCARA_NUMBA=0`` asks for the NumPy form."""
    if not _KERNEL:
        kernel: Any = None
        if os.environ.get("SCARA_NUMBA", "1") != "0":
            try:
                from sim_backend.analysis.diagnosis import euler_kernel

                kernel = euler_kernel.euler
            except ImportError:
                kernel = None
        _KERNEL.append(kernel)
    return _KERNEL[0]


@contextlib.contextmanager
def numpy_form() -> Iterator[None]:
    """Within it, the simulation runs its NumPy form even where Numba is installed (tests, bench)."""
    _compiled()
    saved = _KERNEL[0]
    _KERNEL[0] = None
    try:
        yield
    finally:
        _KERNEL[0] = saved


def _loop(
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
    """Exponential Euler of every simulation of the batch, ``hist[k]`` the states at sample k.

    The NumPy form of ``euler_kernel.euler`` (used when Numba is not installed).  Its cost is
    Python's per time step, not per simulation: the states are kept runs-last,
    ``z = [x, nonlinear torques]``, so a substep is one product with ``[adt; bqt]`` (one
    ``einsum``) after a handful of in-place ufuncs.  The arithmetic of the loop it replaced
    (``tools/studies/bench_simulate.loop_form``; within rounding, ``tests/test_vectorised_simulate.py``)."""
    n = hist.shape[0]
    nb, s = x.shape
    nonlinear = use_f or use_k
    m = np.concatenate([adt, bqt], axis=1) if nonlinear else adt  # (runs, s [+ 2], s)
    m = np.ascontiguousarray(m.transpose(1, 2, 0))  # (i, j, runs): x_next[j] = sum_i z[i] m[i, j]
    drive = np.ascontiguousarray(dtr.transpose(0, 2, 1))  # (n, s, runs)
    neg_fk = np.ascontiguousarray(-fk.T)
    neg_kk = np.ascontiguousarray(-kk.T)
    eps = np.ascontiguousarray(eps)  # (runs,): each simulation's friction smoothing
    z = np.zeros((m.shape[0], nb))
    z_next = np.zeros_like(z)
    z[:s] = x.T
    cube = np.empty((2, nb))
    for k in range(n):
        hist[k] = z[:s].T
        if k == n - 1:
            break
        dk = drive[k + 1]
        for _ in range(NONLINEAR_SUBSTEPS):
            if nonlinear:
                tq = z[s:]
                if use_f:
                    np.divide(z[0:2], eps, out=tq)
                    np.tanh(tq, out=tq)
                    tq *= neg_fk
                else:
                    tq[...] = 0.0
                if use_k:
                    q = z[2:4]
                    np.multiply(q, q, out=cube)
                    cube *= q
                    cube *= neg_kk
                    tq += cube
            np.einsum("ijr,ir->jr", m, z, out=z_next[:s])
            z_next[:s] += dk
            z, z_next = z_next, z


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
    if not fm.spec.nonlinear:
        y, u = stack_y(runs)
        model = linear_model(base.geometry, runs, fm.spec)
        return predict(model_basis(theta, model, y, stack_inputs(u, fm.spec), base.dt), lin)
    st = _step_matrices(base, fm.spec, runs, lin, theta, friction, kappa, fm.friction_eps)
    return _propagate([st], [lin[:, : fm.spec.n_states]])[0]


def is_stable(base: Identification, fm: FittedModel) -> bool:
    """Every run's linear part decays (eigenvalues in the left half plane): a negative payload
    mass, say, makes it grow, and its simulation of a held-out run overflows."""
    runs = base.train + base.test
    try:
        a, _, _ = linear_model(base.geometry, runs, fm.spec)(fm.theta)
        lam = np.linalg.eigvals(a)
    except (ValueError, np.linalg.LinAlgError):
        return False
    return bool(np.all(np.isfinite(lam)) and np.all(lam.real < 0))


def fit_model(base: Identification, spec: ModelSpec, start: FittedModel | None = None) -> FittedModel:
    """Fit ``spec`` on the training runs; nonlinear parts start from the fitted linear part."""
    lin_spec = replace(spec, coulomb=False, cubic=False)
    if start is not None and start.spec == lin_spec:
        fl = start  # the linear part is the reference model itself
    elif (
        start is not None
        and start.spec.nonlinear
        and replace(start.spec, coulomb=False, cubic=False) == lin_spec
    ):
        fl = replace(start, spec=lin_spec, friction=(0.0, 0.0), kappa=0.0, friction_eps=EPS_START)
    else:
        fl = fit_linear(base, lin_spec, start)
        if not is_stable(base, fl):
            raise ValueError(f"the fitted {'+'.join(spec.effects)} model is unstable: rejected")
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
    k_lin = lin0.shape[1]  # each run's initial state and, with torques, its input coefficients
    glob0 = list(fl.theta)
    n_lin = len(glob0)
    if spec.coulomb:
        f0 = start.friction if start is not None and start.spec.coulomb else (0.1 * FRICTION_SCALE,) * 2
        glob0 += [f0[0] / FRICTION_SCALE, f0[1] / FRICTION_SCALE]
        eps0 = start.friction_eps if start is not None and start.spec.coulomb else EPS_START
        glob0 += [_eps_param(eps0)]
    if spec.cubic:
        glob0 += [start.kappa / KAPPA_SCALE if start is not None and start.spec.cubic else 0.0]
    ng = len(glob0)
    nr = len(runs)
    # The torque gains and offsets are fitted with the states: those of the linear part's fit
    # absorb what it lacks (cubic stiffness on simulator set 5000: gain 433 for the true
    # 1/(J N) = 400, offsets -0.004 rad/s^2 for 0), and held fixed they left 1.13 of the 2.8
    # micro-radians the baseline misses even with the true belts and kappa (0.13 refitted).
    scale_x0 = _coef_scale(lin0, s)
    p0 = np.concatenate([glob0, (lin0 / scale_x0).ravel()])

    def unpack(p: np.ndarray) -> tuple[np.ndarray, tuple[float, float], float, float, np.ndarray]:
        i = n_lin
        fr = (0.0, 0.0)
        kap = 0.0
        eps = EPS_START
        if spec.coulomb:
            fr = (abs(p[i]) * FRICTION_SCALE, abs(p[i + 1]) * FRICTION_SCALE)
            eps = _eps_of(float(p[i + 2]))
            i += 3
        if spec.cubic:
            kap = float(p[i]) * KAPPA_SCALE
        lin = p[ng:].reshape(nr, k_lin) * scale_x0
        return p[:n_lin], fr, kap, eps, lin

    minv_of = _InverseMass(base.geometry, runs, spec.heavier_runs)

    def steps_for(p: np.ndarray) -> tuple[_Step, np.ndarray]:
        th, fr, kap, eps, lin = unpack(p)
        return _step_matrices(base, spec, runs, lin, th, fr, kap, eps, minv_of), lin

    unit = 1.0
    y_dec = y[:, ::DECIMATE]  # the samples compared (only they are subtracted: the same values)

    def residual_of(out: np.ndarray) -> np.ndarray:
        return np.asarray((y_dec - out[:, ::DECIMATE]).reshape(-1)) / unit

    last: dict[bytes, tuple[_Step, np.ndarray, np.ndarray]] = {}  # the last residual's simulation

    def resid(p: np.ndarray) -> np.ndarray:
        st, lin = steps_for(p)
        out = _propagate([st], [lin[:, :s]])[0]
        last.clear()
        last[p.tobytes()] = (st, lin, out)
        return residual_of(out)

    def jac(p: np.ndarray) -> np.ndarray:
        """Forward differences, all columns in one batched simulation: each global parameter
        alone, and each linear coefficient (initial-state component, input coefficient) of every
        run at once (the runs are separate). At the point of the last residual (least_squares
        asks for the Jacobian where it has just accepted a step) that residual's simulation is
        the base column's."""
        seen = last.get(p.tobytes())
        st0, lin00 = (seen[0], seen[1]) if seen is not None else steps_for(p)
        x00 = lin00[:, :s]
        hs = 1e-6 * np.maximum(np.abs(p), 1e-2)
        steps, x0s = [st0], [x00]
        for g in range(ng):
            pp = p.copy()
            pp[g] += hs[g]
            if g < n_lin:
                st, lin = steps_for(pp)
            else:  # a friction, its smoothing or kappa: the same discretization, other torques
                _, fr, kap, eps, lin = unpack(pp)
                st = replace(
                    st0, fk=_friction_rows(fr, nr), kk=_kappa_rows(kap, p[:4], nr), fe=np.full(nr, eps)
                )
            steps.append(st)
            x0s.append(lin[:, :s])
        for k in range(k_lin):
            lin = lin00.copy()
            lin[:, k] += 1e-6 * scale_x0[k]
            steps.append(st0 if k < s else _with_inputs(st0, lin[:, s:]))
            x0s.append(lin[:, :s])
        if seen is not None:  # the base simulation is the residual's: not run again
            outs = [seen[2], *_propagate(steps[1:], x0s[1:])]
        else:
            outs = _propagate(steps, x0s)
        r0 = residual_of(outs[0])
        jm = np.zeros((r0.size, p.size), order="F")  # column by column; least_squares had it so
        for g in range(ng):
            jm[:, g] = (residual_of(outs[1 + g]) - r0) / hs[g]
        rows = np.arange(r0.size)
        run_col = ng + k_lin * (rows // (r0.size // nr))  # each row's run's first coefficient column
        for k in range(k_lin):
            jm[rows, run_col + k] = (
                residual_of(outs[1 + ng + k]) - r0
            ) / 1e-6  # per unit of the scaled parameter
        return jm

    def solve(p_start: np.ndarray, free: np.ndarray) -> np.ndarray:
        """``least_squares`` over the parameters ``free`` (a mask), the others held at p_start."""

        def full(q: np.ndarray) -> np.ndarray:
            pp = p_start.copy()
            pp[free] = q
            return pp

        every_free = bool(free.all())  # then the Jacobian is passed as it is (no column copy: the
        # copy was Fortran-ordered, as jac builds it, so lsmr sums in the same order)
        sol = optimize.least_squares(
            lambda q: resid(full(q)),
            p_start[free],
            jac=lambda q: jac(full(q)) if every_free else jac(full(q))[:, free],
            method="trf",
            tr_solver="lsmr",
            x_scale="jac",
            max_nfev=NONLINEAR_MAX_NFEV,
            xtol=None if spec.coulomb else 1e-8,
            ftol=1e-8,
        )
        return full(sol.x)

    unit = _residual_unit(resid(p0))
    every = np.ones(p0.size, dtype=bool)
    if spec.coulomb and not (start is not None and start.spec.coulomb):
        # The friction's smoothing is fitted in two stages: with the friction near 0 its column of
        # the Jacobian is near 0 too, and x_scale="jac" turned that into a step that threw log eps
        # to a bound of its range, where the tanh holds it (independent set 446365988: eps at
        # 1e-2 rad/s, the training error 5.4 times what eps 2e-4 leaves). First the friction
        # levels with eps held at its start; then eps from the best of a grid over its range
        # (one batched simulation), everything free. Neither stage stops on xtol: a step
        # too small for it ended the first stage after 3 evaluations with the friction still
        # near 0 (a noisy synthetic decay, seed 1908256906 of tests/test_friction_smoothing.py: eps
        # then ran to its bound, 1e-2 for 2.3e-3); they run to ftol or NONLINEAR_MAX_NFEV.
        i_eps = n_lin + 2
        every[i_eps] = False
        p1 = solve(p0, every)
        every[i_eps] = True
        grid = np.linspace(-0.9, 0.9, EPS_GRID)
        trials = [p1.copy() for _ in grid]
        for t, g in zip(trials, grid, strict=True):
            t[i_eps] = math.atanh(g)
        made = [steps_for(t) for t in trials]
        outs = _propagate([m[0] for m in made], [m[1][:, :s] for m in made])
        costs = [float(np.sum(residual_of(o) ** 2)) for o in outs]
        p0 = trials[int(np.argmin(costs))]
    sol_x = solve(p0, every)
    th, fr, kap, eps, lin_fit = unpack(sol_x)
    fm = FittedModel(spec, th, fr, kap, friction_eps=eps)
    start_all = fl.lin_train.copy()
    start_all[idx] = lin_fit
    # every training run's coefficients under the fitted model, torque gains free per run (their
    # median is what the held-out runs use)
    lin_all = arrival_states(base, fm, train, start_all, free=range(k_lin))
    return replace(fm, lin_train=lin_all)


def _eps_of(p: float) -> float:
    """The friction smoothing (rad/s) of its fitted parameter: log eps within
    FRICTION_EPS_RANGE_RAD_S by a tanh, 0 at the range's geometric middle."""
    lo, hi = (math.log(v) for v in FRICTION_EPS_RANGE_RAD_S)
    return math.exp(0.5 * (lo + hi) + 0.5 * (hi - lo) * math.tanh(p))


def _eps_param(eps: float) -> float:
    """The inverse of ``_eps_of`` (a value at a bound maps just inside it)."""
    lo, hi = (math.log(v) for v in FRICTION_EPS_RANGE_RAD_S)
    u = (2 * math.log(eps) - lo - hi) / (hi - lo)
    return math.atanh(min(max(u, -1 + 1e-9), 1 - 1e-9))


def _coef_scale(lin: np.ndarray, n_states: int) -> np.ndarray:
    """Each linear coefficient's scale: its mean magnitude over the runs (inputs at least
    INPUT_COEF_FLOOR)."""
    scale = np.abs(lin).mean(axis=0) + 1e-12
    scale[n_states:] = np.maximum(scale[n_states:], INPUT_COEF_FLOOR)
    return scale


def arrival_states(
    base: Identification,
    fm: FittedModel,
    runs: Sequence[DecayRun],
    lin: np.ndarray,
    steps: int = 6,
    free: Iterable[int] | None = None,
) -> np.ndarray:
    """Each run's linear coefficients under the nonlinear ``fm``: Gauss-Newton from ``lin``.

    Fitted: the columns ``free`` -- by default the initial state and, where the data carry
    torques, the offsets (the torque gains stay as given: the training median for a held-out
    run). Returns every column, those not fitted as given.

    The Jacobian is the nonlinear model's own sensitivity (forward differences, every state
    component of every run in one batched simulation), and a run takes a step only where it
    lowers that run's error. (With the linear part's free response as the Jacobian, a hardening
    of 10-18 % -- the independent plant's -- detuned the phase within a few cycles, Gauss-Newton
    ran off, and a cubic model fitted to 0.5 % of its kappa predicted held-out runs 3.8 times
    worse than the baseline.)"""
    y, _ = stack_y(runs)
    s = fm.spec.n_states
    k_lin = lin.shape[1]
    if free is None:
        gains = set(gain_columns(s, k_lin))
        free = [k for k in range(k_lin) if k not in gains]
    cols = sorted(free)
    st = _step_matrices(base, fm.spec, runs, lin, fm.theta, fm.friction, fm.kappa, fm.friction_eps)
    cur = lin.astype(float).copy()
    h = 1e-6 * _coef_scale(cur, s)

    def sse(out: np.ndarray) -> np.ndarray:
        return np.asarray(np.sum((y - out) ** 2, axis=(1, 2)))

    def probed(c: np.ndarray, st: _Step, base_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Outputs at coefficients c and their sensitivity, in one batched simulation (c,
        c + h_k e_k); ``base_out``: the outputs at c, already simulated."""
        trials = ([] if base_out is not None else [c]) + [c + h[k] * np.eye(k_lin)[k] for k in cols]
        outs = _propagate([_with_inputs(st, t[:, s:]) for t in trials], [t[:, :s] for t in trials])
        if base_out is None:
            base_out, outs = outs[0], outs[1:]
        return base_out, np.stack([(o - base_out) / h[k] for k, o in zip(cols, outs, strict=True)], axis=-1)

    out, jac = probed(cur, st)
    err = sse(out)
    for step in range(steps):
        trial = cur.copy()
        trial[:, cols] += solve_x0(jac, y - out)
        out_t = _propagate([_with_inputs(st, trial[:, s:])], [trial[:, :s]])[0]
        err_t = sse(out_t)
        better = err_t < err
        if not better.any():
            break
        cur[better], out[better], err[better] = trial[better], out_t[better], err_t[better]
        if step < steps - 1:  # the sensitivity at the new point, of the runs that took the step only
            jac[better] = probed(trial[better], _runs_of(st, better), out_t[better])[1]
    return cur


def _runs_of(st: _Step, pick: np.ndarray) -> _Step:
    """``st`` for some of its runs (a boolean mask or indices)."""
    cols = None if st.drive_cols is None else st.drive_cols[pick]
    return replace(
        st,
        adt=st.adt[pick],
        bqt=st.bqt[pick],
        drive=st.drive[pick],
        fk=st.fk[pick],
        kk=st.kk[pick],
        fe=st.fe[pick],
        drive_cols=cols,
    )
