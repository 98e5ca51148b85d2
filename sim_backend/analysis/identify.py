"""Identification of c1, c2, k1, k2 of Eq. (5) from free decays after the arm stops (Sec. 3.2).

The paper fits Eq. (6) with U = 0 to the laser outputs theta2 and theta2 + thetat with MATLAB's
PEM, the initial state of each record estimated with the parameters. Here the same output-error
problem is solved by nonlinear least squares (``scipy.optimize.least_squares``) on the exact
discretization of Eq. (5) (``arm.discretize`` of ``arm.state_space`` at each run's phi)::

    x_{k+1} = Ad(phi_r; c, k) x_k,   y_k = [x3, x3 + x4]_k = C x_k,   x_0 = x0_r (per run)

    min over (c1, c2, k1, k2, x0_1 .. x0_N)  sum_r sum_k || y_rk - C Ad_r^k x0_r ||^2

The outputs are linear in each run's x0 for given belts, so the x0 are eliminated exactly by
linear least squares inside the residual (variable projection, Golub and Pereyra 1973): the outer
search runs over the four belt parameters only (in log, which keeps them positive), and the
Gauss-Newton covariance from the Jacobian of the projected residual is the marginal covariance of
the belt parameters in the full problem, which gives the standard errors.

The data are a free decay only from some time on: right after motion completion the motors are
still settling, and the plant's excitation model drives the arm with the motor acceleration. The
fit starts ``FIT_START_S`` after completion (a stated choice, checked in docs/diagnosis.md by the
recovery error against the start).

How the search is started, from the data alone: the two modes (frequency, damping) are
estimated from the training runs by ESPRIT (a subspace Prony method on the stacked Hankel
matrices of every run and channel), the monic characteristic polynomial they define is equated
with det(M(phi) s^2 + C s + K) / det M, and the four equations are solved for c1, c2, k1, k2. The
equations have two solutions (which belt is the stiffer one); both are refined and the one with
the lower cost is kept.

Validation (Fig. 5): back validation on the training runs with their fitted x0; cross validation
on held-out runs with x0 estimated from the first ``X0_WINDOW_S`` of each held-out record only,
the model then predicting the rest. fit % = 100 (1 - ||y - yhat|| / ||y - mean(y)||) per run and
channel, averaged over runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy import optimize, signal

from sim_backend.measurement import MeasurementSet
from sim_backend.physics.arm import ArmGeometry, BeltParams, inverse_mass_matrices, mass_matrix, state_matrix

FIT_START_S = 0.06  # free decay from here on: the motors have settled (docs/diagnosis.md)
FIT_END_S = 1.0
X0_WINDOW_S = 0.10  # cross validation: held-out initial state from this much data only
TRAIN_FRACTION = 0.75
ESPRIT_WINDOW = 80  # samples per Hankel row (longer than one period of a 17 Hz mode at 1 kHz)
ESPRIT_ROW_STEP = 2
#: Outputs of Eq. (6): theta2 = x3, and the laser's theta2 + thetat = x3 + x4 (Fig. 5).
C_OUT = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
PARAM_NAMES = ("c1", "c2", "k1", "k2")
#: Motor torque commands, when recorded: T axis and R axis (docs/diagnosis.md).
INPUT_COLUMNS = ("torque_cmd_t", "torque_cmd")
#: How the motors drive the arm (the excitation model of sim_backend/plant.py): a joint
#: acceleration a_T of the column turns the whole arm, q'' += -[a_T, 0]; an R acceleration a_R
#: turns L2 by -beta and Lt by +beta, q'' += -[a_R, -a_R]. The accelerations are the torque
#: commands times unknown per-run gains 1/(J N) plus constant offsets (a static torque such as the
#: tooth ripple at the stop position, which the command balances): inputs [tau_T, tau_R, 1, 1].
B_ACCEL = np.array([[-1.0, -1.0, -1.0, -1.0], [0.0, 1.0, 0.0, 1.0], [0, 0, 0, 0], [0, 0, 0, 0]])
FIT_FORMULA = "fit % = 100 (1 - ||y - yhat|| / ||y - mean(y)||), per run and channel, mean over runs"


@dataclass(frozen=True)
class DecayRun:
    """One run from the fit start: y (n, 2) = [theta2, theta_ee] in rad; u (n, 2) the motor torque
    commands [T, R] in N m (u[k] acts over the tick that ends at sample k; u[0] = 0, its effect is
    in the initial state), or None for a pure free decay."""

    run: int
    stop_counts: int
    phi_rad: float
    t_s: np.ndarray  # time since the fit start
    y: np.ndarray
    u: np.ndarray | None = None


def decay_runs(
    mset: MeasurementSet,
    fit_start_s: float = FIT_START_S,
    fit_end_s: float = FIT_END_S,
    use_inputs: bool = True,
) -> list[DecayRun]:
    """The runs of ``mset`` in [fit_start_s, fit_end_s] after completion, sorted by stop position.

    With ``use_inputs`` and both ``INPUT_COLUMNS`` in every run, the motor torques come along.
    """
    with_u = use_inputs and has_inputs(mset)
    out = []
    for r in mset.runs:
        keep = (r.t_s >= fit_start_s - 1e-9) & (r.t_s <= fit_end_s + 1e-9)
        if keep.sum() < 20:
            raise ValueError(
                f"run {r.run}: fewer than 20 samples in the fit window [{fit_start_s:g}, {fit_end_s:g}] s"
            )
        t = r.t_s[keep]
        u = None
        if with_u:
            u = np.column_stack([r.extra[name][keep] for name in INPUT_COLUMNS])
            u[0] = 0.0
        out.append(
            DecayRun(
                r.run,
                r.stop_counts,
                r.phi_rad,
                t - t[0],
                np.column_stack([r.theta2_rad[keep], r.theta_ee_rad[keep]]),
                u,
            )
        )
    return sorted(out, key=lambda d: (d.stop_counts, d.run))


def has_inputs(mset: MeasurementSet) -> bool:
    """Whether every run records both motor torque commands (finite throughout)."""
    return bool(mset.runs) and all(
        name in r.extra and np.all(np.isfinite(r.extra[name])) for r in mset.runs for name in INPUT_COLUMNS
    )


def split_runs(n: int, train_fraction: float = TRAIN_FRACTION) -> tuple[list[int], list[int]]:
    """Indices (into position order) of training and held-out runs; held-out runs interleaved.

    Every m-th run is held out, m = round(1 / (1 - train_fraction)), so held-out positions lie
    between training positions (the position-dependent effects are interpolated, not extrapolated).
    """
    if train_fraction >= 1.0 or n < 4:
        return list(range(n)), []
    m = max(2, round(1.0 / (1.0 - train_fraction)))
    test = [i for i in range(n) if i % m == m // 2]
    return [i for i in range(n) if i not in test], test


# ---------------------------------------------------------------------------------------------
# linear models of the runs, variable projection


def responses(
    a: np.ndarray, c: np.ndarray, dt: float, n: int, b: np.ndarray | None = None, u: np.ndarray | None = None
) -> np.ndarray:
    """Free and forced responses of x_k = Ad x_{k-1} + Bd u_k, y = C x, for a stack of runs.

    a (runs, s, s); c (o, s); b (runs, s, i) or (s, i); u (runs, n, i).  Returns
    (runs, n, o, s + i): columns 0..s-1 are C Ad^k (the response to each initial state), the rest
    sum_{j=1..k} C Ad^(k-j) Bd u_j (the response to each input). Ad = expm(A dt) and
    Bd = int_0^dt expm(A t) dt B (exact zero-order hold) from the eigenvectors of A, which equal
    ``arm.discretize`` (tests compare the two) at a fraction of its cost per run.

    C Ad^k is built by doubling (rows k < m times Ad^m give rows m .. 2m - 1): about log2(n)
    real batched products instead of a complex exponential of every (k, eigenvalue) pair; the
    former form is ``tools/studies/bench_responses.eigen_form`` (``tests/test_vectorised_responses.py``:
    the same within 1e-9).
    """
    lam, v = np.linalg.eig(a)
    vinv = np.linalg.inv(v)
    mu = np.exp(lam * dt)
    free = _free_response_doubling((v @ (mu[..., None] * vinv)).real, c, n)
    if b is None or u is None:
        return free
    b = np.broadcast_to(b, (a.shape[0],) + b.shape[-2:])
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(np.abs(lam) > 1e-12, (mu - 1) / lam, dt)
    bd = (v @ (gain[..., None] * (vinv @ b))).real  # (runs, s, i)
    r, _, o, s = free.shape
    h = (free.reshape(r, n * o, s) @ bd).reshape(r, n, o, -1)
    forced = signal.fftconvolve(h, u[:, :, None, :], axes=1)[:, :n]
    return np.concatenate([free, forced], axis=3)


def _free_response_doubling(ad: np.ndarray, c: np.ndarray, n: int) -> np.ndarray:
    """(runs, n, o, s) C Ad^k, k = 0 .. n-1, for ad (runs, s, s): each block of rows is the
    rows before it times Ad^m, one batched product of (m o, s) by (s, s) matrices per doubling."""
    r, s = ad.shape[0], ad.shape[1]
    o = c.shape[0]
    f = np.empty((r, n * o, s))
    f[:, :o] = c
    m, p = 1, ad
    with np.errstate(all="ignore"):  # a trial model that grows overflows here as it did in exp
        while m < n:
            k = min(m, n - m)
            np.matmul(f[:, : k * o], p, out=f[:, m * o : (m + k) * o])
            m += k
            if m < n:
                p = p @ p
    return f.reshape(r, n, o, s)


def free_response(a: np.ndarray, c: np.ndarray, dt: float, n: int) -> np.ndarray:
    """C Ad^k for one A: (n, outputs, states)."""
    return responses(a[None], c, dt, n)[0]


#: theta -> (A (runs, s, s), C (o, s), B (s, i) or (runs, s, i) or None)
ModelFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | None]]


@dataclass
class ProjectedFit:
    theta: np.ndarray
    cov_theta: np.ndarray
    lin: np.ndarray  # (runs, states + inputs): each run's initial state and input coefficients
    residual_rms: float
    cost: float
    nfev_lm: int  # residual-vector evaluations of Levenberg-Marquardt (its Jacobian's included)
    rss: float
    n_obs: int
    nfev_bfgs: int = 0  # cost evaluations of the BFGS crossing (its gradient's included), if it ran


def solve_x0(basis: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares linear coefficients: basis (runs, n, outputs, k), y (runs, n, outputs).

    The normal equations of the column-scaled basis, with a ridge for a column the data cannot
    see; the Gram matrix and the right-hand side are two batched BLAS products of the unscaled
    basis, scaled afterwards (the same equations as scaling the basis first, without its copy)."""
    r, n, o, s = basis.shape
    g = basis.reshape(r, n * o, s)
    gt = g.transpose(0, 2, 1)
    gram = gt @ g
    scale = np.sqrt(np.diagonal(gram, axis1=1, axis2=2))  # (runs, k): column norms
    scale = np.where(scale == 0, 1.0, scale)
    inv = 1.0 / scale
    gram = gram * inv[:, :, None] * inv[:, None, :] + 1e-12 * np.eye(s)
    rhs = (gt @ y.reshape(r, n * o, 1))[..., 0] * inv
    return np.linalg.solve(gram, rhs[..., None])[..., 0] * inv


def stack_y(runs: Sequence[DecayRun]) -> tuple[np.ndarray, np.ndarray | None]:
    n = {r.y.shape[0] for r in runs}
    if len(n) != 1:
        raise ValueError("runs of one fit must have the same number of samples")
    y = np.stack([r.y for r in runs])
    if any(r.u is None for r in runs):
        return y, None
    u = np.stack([r.u for r in runs if r.u is not None])
    return y, np.concatenate(
        [u, (np.arange(y.shape[1]) > 0)[None, :, None] * np.ones((len(runs), 1, 2))], axis=2
    )  # inputs: torque T, torque R, constant T, constant R


def model_basis(
    theta: np.ndarray, model: ModelFn, y: np.ndarray, u: np.ndarray | None, dt: float
) -> np.ndarray:
    a, c, b = model(theta)
    return responses(a, c, dt, y.shape[1], b if u is not None else None, u)


def projected_residuals(
    theta: np.ndarray, y: np.ndarray, u: np.ndarray | None, model: ModelFn, dt: float, want_lin: bool = False
):
    """Residuals of every run with its linear coefficients eliminated; y (runs, n, outputs)."""
    basis = model_basis(theta, model, y, u, dt)
    lin = solve_x0(basis, y)
    r = (y - predict(basis, lin)).reshape(-1)
    return (r, lin) if want_lin else r


#: Levenberg-Marquardt's residual evaluations before the fit crosses a valley by BFGS
#: (``fit_projected``; ``max_nfev`` of MINPACK, whose count includes the forward-difference
#: Jacobian's: about one more than the parameters per iteration, so a few iterations)
LM_MAX_NFEV = 20
BFGS_GTOL = 1e-5  # on the cost in units of the cost where Levenberg-Marquardt stopped


def fit_projected(runs: Sequence[DecayRun], model: ModelFn, theta0: np.ndarray, dt: float) -> ProjectedFit:
    """Output-error fit of ``theta`` with each run's linear coefficients eliminated (variable projection).

    Levenberg-Marquardt (MINPACK, forward differences) for ``LM_MAX_NFEV`` evaluations; a search that has
    not converged by then is in a curved valley (a payload set fitted by one model: 243 iterations
    crawling from the start's modes to the minimum, the Gauss-Newton model poor where the
    residual is large), which BFGS on the cost crosses in a fraction of the evaluations (its
    curvature estimate includes the residual's second-order term); Levenberg-Marquardt then
    finishes from there with the same tolerances, and its Jacobian gives the covariance. The
    same minimum as Levenberg-Marquardt alone within a small part of the standard errors
    (docs/benchmarks.md, issue 18 session 6; ``tests/test_identify_valley.py``)."""
    y, u = stack_y(runs)
    args = (y, u, model, dt)
    lm = {"method": "lm", "x_scale": "jac", "xtol": 1e-9, "ftol": 1e-11}
    sol = optimize.least_squares(projected_residuals, theta0, args=args, max_nfev=LM_MAX_NFEV, **lm)
    nfev_lm, nfev_bfgs = int(sol.nfev), 0
    if sol.status == 0:  # the evaluations ran out
        unit = max(float(sol.cost), 1e-300)
        cross = optimize.minimize(
            lambda t: 0.5 * float(np.sum(projected_residuals(t, *args) ** 2)) / unit,
            sol.x,
            method="BFGS",
            options={"gtol": BFGS_GTOL},
        )
        sol = optimize.least_squares(projected_residuals, cross.x, args=args, **lm)
        nfev_lm += int(sol.nfev)
        nfev_bfgs = int(cross.nfev)
    r, lin = projected_residuals(sol.x, y, u, model, dt, want_lin=True)
    n_obs = r.size
    dof = max(1, n_obs - sol.x.size - lin.size)
    rss = float(r @ r)
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * rss / dof
    return ProjectedFit(
        sol.x, cov, lin, math.sqrt(rss / n_obs), float(sol.cost), nfev_lm, rss, n_obs, nfev_bfgs
    )


def eq5_model(geoms: Sequence[ArmGeometry], runs: Sequence[DecayRun]) -> ModelFn:
    """Eq. (5) at each run's phi and geometry, driven by joint accelerations; theta = log(c, k)."""
    minv = inverse_mass_matrices(geoms, [r.phi_rad for r in runs])

    def model(theta: np.ndarray):
        c1, c2, k1, k2 = np.exp(theta)
        return state_matrix(minv, np.diag([c1, c2]), np.diag([k1, k2])), C_OUT, B_ACCEL

    return model


# ---------------------------------------------------------------------------------------------
# start from the data: modes by ESPRIT, then c and k from the characteristic polynomial


def esprit_poles(
    signals: Sequence[np.ndarray],
    order: int,
    dt: float,
    window: int = ESPRIT_WINDOW,
    step: int = ESPRIT_ROW_STEP,
) -> np.ndarray:
    """Continuous-time poles shared by ``signals`` (1-D arrays), by ESPRIT on stacked Hankel rows."""
    gram = np.zeros((window, window))
    used = 0
    for s in signals:
        if s.size <= window:
            continue
        idx = np.arange(0, s.size - window + 1, step)
        h = s[idx[:, None] + np.arange(window)]
        gram += h.T @ h
        used += 1
    if not used:
        # every signal shorter than the window (a band search below the record's lowest
        # frequency): no data, no poles. The decomposition of the zero matrix gave only poles at
        # -inf (log 0, no mode) after a full eigensolve of up to 1638 x 1638 (0.3 s).
        return np.zeros(0, dtype=complex)
    # the dominant subspace only (LAPACK ?syevr on the top ``order`` eigenpairs: a fraction of a
    # full decomposition, and it does not depend on how BLAS threads are scheduled)
    k = min(order, window)
    w, u = scipy.linalg.eigh(gram, subset_by_index=[window - k, window - 1])
    us = u[:, np.argsort(w)[::-1]]
    phi, *_ = np.linalg.lstsq(us[:-1], us[1:], rcond=None)
    z = np.linalg.eigvals(phi).astype(complex)
    return np.log(z) / dt


@dataclass(frozen=True)
class ModeEstimate:
    frequency_hz: float
    damping_ratio: float


def modes_of_poles(poles: np.ndarray) -> list[ModeEstimate]:
    """Oscillatory modes (one per complex pair, lowest frequency first)."""
    out = [ModeEstimate(abs(p) / (2 * math.pi), -p.real / abs(p)) for p in poles if p.imag > 1e-6]
    return sorted(out, key=lambda m: m.frequency_hz)


def belts_from_modes(geom: ArmGeometry, phi: float, m1: ModeEstimate, m2: ModeEstimate) -> list[BeltParams]:
    """The (c1, c2, k1, k2) whose Eq. (5) at ``phi`` has modes m1, m2: both solutions.

    det(M s^2 + C s + K) = D s^4 + (m22 c1 + m11 c2) s^3 + (m22 k1 + m11 k2 + c1 c2) s^2
                           + (c1 k2 + c2 k1) s + k1 k2,   D = det M,
    equated with D times the monic polynomial of the modes' poles.
    """
    m = mass_matrix(geom, phi)
    d = float(np.linalg.det(m))
    poles = []
    for mode in (m1, m2):
        w = 2 * math.pi * mode.frequency_hz
        z = min(max(mode.damping_ratio, 1e-5), 0.9)
        poles += [complex(-z * w, w * math.sqrt(1 - z * z)), complex(-z * w, -w * math.sqrt(1 - z * z))]
    _, a3, a2, a1, a0 = np.poly(poles).real
    m11, m22 = m[0, 0], m[1, 1]

    def equations(p):
        c1, c2, k1, k2 = p
        return [
            (m22 * c1 + m11 * c2) / (d * a3) - 1,
            (m22 * k1 + m11 * k2 + c1 * c2) / (d * a2) - 1,
            (c1 * k2 + c2 * k1) / (d * a1) - 1,
            k1 * k2 / (d * a0) - 1,
        ]

    prod, total = d * a0, d * a2
    disc = max(total**2 - 4 * m22 * m11 * prod, 0.0)
    out = []
    for sign in (1.0, -1.0):
        k1 = (total + sign * math.sqrt(disc)) / (2 * m22)
        k2 = prod / k1
        c1, c2 = np.linalg.solve([[m22, m11], [k2, k1]], [d * a3, d * a1])
        guess = [abs(c1) or 1e-3, abs(c2) or 1e-3, k1, k2]
        sol, _, ok, _ = optimize.fsolve(equations, guess, full_output=True)
        p = np.abs(sol) if ok == 1 else np.abs(guess)
        out.append(BeltParams(*[float(x) for x in p]))
    return out


def run_modes(run: DecayRun, dt: float) -> list[ModeEstimate]:
    """The two strongest modes of one run by ESPRIT (order 4) on its two channels."""
    return modes_of_poles(esprit_poles([run.y[:, 0], run.y[:, 1]], 4, dt))


def start_modes(runs: Sequence[DecayRun], dt: float) -> list[ModeEstimate]:
    """The two modes of Eq. (5) as the median over runs of each run's own ESPRIT estimate.

    Per run, not pooled: runs with different inertia (a wafer on some) have different modes, and
    a pooled estimate would return one mode of each group instead of the two of one run.
    """
    per_run = [m for m in (run_modes(r, dt) for r in runs) if len(m) >= 2]
    if not per_run:
        raise ValueError("the data show fewer than two oscillatory modes; Eq. (5) has two")
    return [
        ModeEstimate(
            float(np.median([m[i].frequency_hz for m in per_run])),
            float(np.median([m[i].damping_ratio for m in per_run])),
        )
        for i in range(2)
    ]


# ---------------------------------------------------------------------------------------------
# the identification


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 (1 - ||y - yhat|| / ||y - mean(y)||) of one signal."""
    den = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 0 else float("nan")


@dataclass
class Validation:
    runs: list[int]
    theta_ee: list[float]  # fit % per run
    theta2: list[float]

    @property
    def mean_theta_ee(self) -> float:
        return float(np.mean(self.theta_ee)) if self.theta_ee else float("nan")

    @property
    def mean_theta2(self) -> float:
        return float(np.mean(self.theta2)) if self.theta2 else float("nan")


@dataclass
class Identification:
    belts: BeltParams
    std_errors: dict[str, float]
    fit_start_s: float
    fit_end_s: float
    uses_inputs: bool
    geometry: ArmGeometry
    dt: float
    train: list[DecayRun]
    test: list[DecayRun]
    lin_train: np.ndarray  # (runs, 4 [+ 4]): x0 and, with inputs, the input coefficients
    back: Validation
    cross: Validation
    start: dict = field(default_factory=dict)
    residual_rms_rad: float = 0.0
    nfev_lm: int = 0  # ProjectedFit's: Levenberg-Marquardt's residual evaluations, both stages
    nfev_bfgs: int = 0  # and the BFGS crossing's cost evaluations (0: it did not run)

    @property
    def input_gains(self) -> np.ndarray:
        """Median over training runs of the torque-to-acceleration gains (T, R), 1/(N m s^2)."""
        return np.median(self.lin_train[:, 4:6], axis=0) if self.uses_inputs else np.zeros(2)

    def basis(self, runs: Sequence[DecayRun]) -> np.ndarray:
        y, u = stack_y(runs)
        return model_basis(
            np.log([self.belts.c1, self.belts.c2, self.belts.k1, self.belts.k2]),
            eq5_model([self.geometry] * len(runs), runs),
            y,
            u,
            self.dt,
        )


def held_out_fit(basis: np.ndarray, y: np.ndarray, n_fit: int, gains: np.ndarray | None) -> np.ndarray:
    """Linear coefficients of held-out runs: with inputs the torque gains fixed to ``gains``, the
    initial state and constant offsets estimated from the first ``n_fit`` samples only."""
    k = basis.shape[3]
    lin = np.zeros((basis.shape[0], k))
    free_cols = [i for i in range(k) if gains is None or i not in (4, 5)]
    yy = y.copy()
    if gains is not None and k > 4:
        lin[:, 4:6] = gains
        yy = y - np.einsum("rnoi,i->rno", basis[..., 4:6], gains)
    m = min(n_fit, y.shape[1])
    lin[:, free_cols] = solve_x0(basis[:, :m][..., free_cols], yy[:, :m])
    return lin


def predict(basis: np.ndarray, lin: np.ndarray) -> np.ndarray:
    """Model outputs (runs, n, outputs) from the basis and each run's linear coefficients."""
    r, n, o, k = basis.shape
    return (basis.reshape(r, n * o, k) @ lin[:, :, None]).reshape(r, n, o)


def identify(
    mset: MeasurementSet,
    train_fraction: float = TRAIN_FRACTION,
    fit_start_s: float = FIT_START_S,
    fit_end_s: float = FIT_END_S,
    use_inputs: bool = True,
) -> Identification:
    """Fit c1, c2, k1, k2 on a training subset; back and cross validation (see module doc)."""
    runs = decay_runs(mset, fit_start_s, fit_end_s, use_inputs)
    tr_idx, te_idx = split_runs(len(runs), train_fraction)
    train = [runs[i] for i in tr_idx]
    test = [runs[i] for i in te_idx]
    geom = ArmGeometry(**vars(mset.geometry))
    dt = mset.sample_period_s

    found = start_modes(train, dt)
    phi_mean = float(np.mean([r.phi_rad for r in train]))
    candidates = belts_from_modes(geom, phi_mean, found[0], found[1])
    model = eq5_model([geom] * len(train), train)
    y, u = stack_y(train)
    # The two solutions have the same modes but different mode shapes: the data tell them apart.
    costs = [
        float(np.sum(projected_residuals(np.log([c.c1, c.c2, c.k1, c.k2]), y, u, model, dt) ** 2))
        for c in candidates
    ]
    cand = candidates[int(np.argmin(costs))]
    fit = fit_projected(train, model, np.log([cand.c1, cand.c2, cand.k1, cand.k2]), dt)
    p = np.exp(fit.theta)
    se = p * np.sqrt(np.clip(np.diag(fit.cov_theta), 0, None))
    ident = Identification(
        belts=BeltParams(*[float(x) for x in p]),
        std_errors=dict(zip(PARAM_NAMES, map(float, se), strict=True)),
        fit_start_s=fit_start_s,
        fit_end_s=fit_end_s,
        uses_inputs=train[0].u is not None,
        geometry=geom,
        dt=dt,
        train=train,
        test=test,
        lin_train=fit.lin,
        back=Validation([], [], []),
        cross=Validation([], [], []),
        start={
            "modes": [
                {"frequency_hz": float(m.frequency_hz), "damping_ratio": float(m.damping_ratio)}
                for m in found[:2]
            ],
            "candidates": [vars(c) for c in candidates],
            "candidate_costs": costs,
            "chosen": vars(cand),
        },
        residual_rms_rad=fit.residual_rms,
        nfev_lm=fit.nfev_lm,
        nfev_bfgs=fit.nfev_bfgs,
    )
    y, _ = stack_y(train)
    for run, yi, yh in zip(train, y, predict(ident.basis(train), fit.lin), strict=True):
        _add(ident.back, run, yi, yh)
    if test:
        y, _ = stack_y(test)
        basis = ident.basis(test)
        lin = held_out_fit(
            basis, y, round(X0_WINDOW_S / dt), ident.input_gains if ident.uses_inputs else None
        )
        for run, yi, yh in zip(test, y, predict(basis, lin), strict=True):
            _add(ident.cross, run, yi, yh)
    return ident


def _add(v: Validation, run: DecayRun, y: np.ndarray, yhat: np.ndarray) -> None:
    v.runs.append(run.run)
    v.theta2.append(fit_percent(y[:, 0], yhat[:, 0]))
    v.theta_ee.append(fit_percent(y[:, 1], yhat[:, 1]))
