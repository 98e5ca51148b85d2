"""The robust time-optimal bound of the standard move: the shortest command of free shape, within
the motors' ratings, whose belt vibration at the end of the move stays within the target over the
+-20 % belt conditions (issue 17, part 2).

The rated kernel (``tools/studies/kernel.py``) is one family of commands: a non-negative kernel
convolved with a rated S-curve.  This study drops the family.  Its variables are T's jerk at
every control period, j[k] (k = 0 .. n-1, held over a tick of ``PERIOD_S``), with T's
acceleration and velocity at the ticks; the command is their exact integral from rest:

    a[k+1] = a[k] + j dt,  v[k+1] = v[k] + a dt + j dt^2/2,  p[k+1] = p[k] + v dt + a dt^2/2 + j dt^3/6

R runs a fixed smooth path (``r_command``: a quintic over the move, far inside R's ratings).  It
sets phi over the move, so the arm's matrices are known at every tick and everything below is
linear in T's command, exactly.  Constraints:

- T's ratings at every tick: |j| <= j_max, |a| <= a_max, |v| <= v_max (``rated_limits``: rated
  speed, peak torque over the worst extension's inertia with both axes accelerating at once, the
  servo card's torque rise), and |v| <= v_max at every tick's midpoint too;
- rest to rest over the move's distance: a[n] = v[n] = 0, p[n] = T's distance;
- the belts' residual at the end of the move.  The arm (Eq. 5) is driven by the rigid motion's
  accelerations, q'' = -q_r'' + M(phi)^-1 (-C q' - K q), q_r'' = G [a_T, a_R] (plant.py's
  excitation model, perfect tracking: the motors follow the command).  The acceleration is
  linear within a tick (the held jerk's) and the arm's matrix is the one at the tick's phi
  (``final_state_map``: exact discretisation), so the arm's state at the end, x_n, is affine in
  T's accelerations for each belt condition.  The conditions are the belt stiffness scaled by
  s^2 for ``BAND_POINTS`` frequency factors s over [0.8, 1.2] (compare's x0.64 .. x1.44 and the
  conditions between).  After the move the arm rests at the destination and the laser's belt
  share y(t) = c exp(A t) x_n (mm) is a free response.  Two measures of it:

  * ``modal`` (sufficient): y = sum_m 2 Re(beta_m e^{lambda_m t}); its peak to peak is at most
    2 sum_m 2|beta_m|.  |beta| <= e_m / cos(pi/P) when its projections on ``PHASES`` directions
    are at most e_m, so the programme bounds the peak to peak by 4 sum_m e_m / cos(pi/P).
  * ``samples`` (necessary): the peak to peak of y at every ``SAMPLE_TICKS``-th tick of the first
    ``HORIZON_S`` after the move (ymax - ymin of the samples, two variables per condition).

For a move time T = n dt the programme minimises the worst residual over the conditions (an
epigraph variable); ``shortest`` bisects on n for the shortest move whose optimum is within the
target.  With the ``modal`` measure the command meets the target on the sampled conditions in
this model: the figure is a command that exists (R's path is chosen, not optimised), an upper
bound on the shortest move of this kind.  Not in the model: the servo's tracking error, the
tooth ripple, the motors' friction and the arm's reaction on them; ``play`` runs the command on
the simulated robot, where they are.

With ``servo`` (``--servo``) the arm is driven by the closed loop instead (``servo_maps``: the
plant's exact zero-order hold closed by the servo card's PID and the feed-forward), and the laser
is bounded through the servo's transient after the move as well.  ``table_entry`` /
``design_table`` (``--table FILE``) write the commands as the controller's "table" shaper reads
them (``controller/table.py``), one entry per stop; ``play`` plays a command through that
shaper.  That full servo programme stalls HiGHS (over ten minutes); ``servo_correction``
(``--correct-servo F``) instead corrects a perfect-tracking command, designed at F of T's
acceleration and jerk ratings for room, for the closed loop over ``SERVO_BASIS`` half-sines of
T's jerk: a small programme (seconds).

``python -m tools.studies.robust_bound ROBOT... [--ticks budget,N] [--span-ms MS] [--check] [--play]
[--model-check] [--servo] [--table FILE --match-counts M [--correct-servo F] [--workers N]]``
(docs/shaping.md).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.sparse
from scipy.optimize import linprog

from sim_backend.physics.arm import inverse_mass_matrices, mass_matrix, state_matrix, stiffness_damping
from sim_backend.physics.ratings import rated_limits, rigid_jacobian
from sim_backend.physics.robots import RobotParams, get_robot
from tools.runners.standard import PERIOD_S, STANDARD_MOVE, standard_targets

#: The residual target (mm peak to peak, issue 17) and the conditions' frequency factors.
TARGET_MM = 0.05
TOLERANCE = 0.2
BAND_POINTS = 21
PHASES = 8
#: The ``samples`` measure's record after the move (s) and its step (ticks).
HORIZON_S = 0.3
SAMPLE_TICKS = 2


@dataclass(frozen=True, slots=True)
class Limits:
    """One axis's ratings at the motor shaft (rad/s, rad/s^2, rad/s^3)."""

    v_max: float
    a_max: float
    j_max: float


@dataclass(frozen=True, slots=True)
class Servo:
    """One axis's position loop as ``controller.loop`` runs it: the servo card's PID gains (units
    per count, ``controller.pid``), the encoder's counts per rad, N m per PID unit, and the
    inertia of the acceleration feed-forward (kg m^2, 0: none)."""

    kp: float
    ki: float
    kd: float
    counts_per_rad: float
    torque_per_unit: float
    ff_inertia: float


@dataclass(frozen=True, slots=True)
class Problem:
    """A rest-to-rest move of both axes from ``start`` to ``target`` (motor rad) within ``limits``,
    its residual measured on ``robot``'s belts scaled over the frequency factors ``factors``."""

    robot: RobotParams
    start: tuple[float, float]
    target: tuple[float, float]
    limits: tuple[Limits, Limits]
    factors: tuple[float, ...]
    measure: str = "modal"
    period_s: float = PERIOD_S
    #: The motors' position loops (T, R) as the controller runs them; None: perfect tracking
    #: (the motors follow the command exactly).  With them the programme's arm is driven by
    #: what the motors do, not by what they are told (``servo_maps``).
    servo: tuple[Servo, Servo] | None = None
    #: Where in each tick the perfect-tracking model reads the arm's matrices: "mid" (R's
    #: path at the tick's midpoint) or "start" (at its start, as the simulator's plant holds them).
    phi_at: str = "mid"
    #: R's quintic lasts this many ticks from the start, then R rests (0: the whole move).
    r_ticks: int = 0


@dataclass(frozen=True)
class Command:
    """The programme's command at ``n`` ticks: jerk, acceleration, velocity and position of each
    axis (arrays (2, n) for the jerk, (2, n + 1) for the rest), and its worst residual (mm) as the
    programme measures it."""

    n: int
    period_s: float
    jerk: np.ndarray
    accel: np.ndarray
    velocity: np.ndarray
    position: np.ndarray
    residual_mm: float

    @property
    def duration_s(self) -> float:
        return self.n * self.period_s


def integrators(n: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ma, Mv, Mp), each (n + 1, n): acceleration, velocity and position at ticks 0..n of a
    jerk held over each tick, from rest at 0."""
    ma = np.zeros((n + 1, n))
    mv = np.zeros((n + 1, n))
    mp = np.zeros((n + 1, n))
    for k in range(n):
        ma[k + 1] = ma[k]
        ma[k + 1, k] += dt
        mv[k + 1] = mv[k] + dt * ma[k]
        mv[k + 1, k] += dt * dt / 2
        mp[k + 1] = mp[k] + dt * mv[k] + dt * dt / 2 * ma[k]
        mp[k + 1, k] += dt**3 / 6
    return ma, mv, mp


def arm_matrices(robot: RobotParams, phis: np.ndarray, factor: float) -> np.ndarray:
    """A (len(phis), 4, 4) of Eq. (6) at each phi, the belts' stiffness scaled by ``factor``^2."""
    belts = robot.belts.scaled(stiffness=factor * factor)
    k, c = stiffness_damping(belts)
    minv = inverse_mass_matrices([robot.geometry] * len(phis), list(phis))
    return state_matrix(minv, c, k)


def _laser_row(robot: RobotParams) -> np.ndarray:
    """The laser's belt share (mm) of the arm state [q1', q2', q1, q2]: (q1 + q2) on the lever arm."""
    return np.array([0.0, 0.0, 1.0, 1.0]) * robot.laser_radius_m * 1000.0


def final_state_map(robot: RobotParams, phis: np.ndarray, factor: float, dt: float) -> np.ndarray:
    """(4, 2, n + 1): the arm's state at the end of n ticks per unit rigid acceleration q_r'' at
    each tick 0..n, the acceleration linear between ticks (a held jerk), tick k's arm matrix at
    ``phis[k]``, from rest.  Exact: expm of [[A, B, 0], [0, 0, I], [0, 0, 0]] dt gives the state's
    response to the tick's start value and to its slope."""
    n = len(phis)
    a = arm_matrices(robot, phis, factor)
    aug = np.zeros((n, 8, 8))
    aug[:, :4, :4] = a
    aug[:, 0, 4] = aug[:, 1, 5] = -1.0  # q'' = -q_r'' + ...
    aug[:, 4, 6] = aug[:, 5, 7] = 1.0  # the input's slope
    e = scipy.linalg.expm(aug * dt)
    ad, g0, g1 = e[:, :4, :4], e[:, :4, 4:6], e[:, :4, 6:8] / dt
    # x[k+1] = Ad x[k] + G0 u[k] + G1 (u[k+1] - u[k])
    out = np.zeros((4, 2, n + 1))
    w = np.eye(4)
    for k in range(n - 1, -1, -1):
        out[:, :, k] += w @ (g0[k] - g1[k])
        out[:, :, k + 1] += w @ g1[k]
        w = w @ ad[k]
    return out


def free_response(robot: RobotParams, phi: float, factor: float, dt: float, ticks: int) -> np.ndarray:
    """(ticks, 4): the laser's belt share at 0, dt, .. per unit of each arm state at rest at ``phi``."""
    a = arm_matrices(robot, np.array([phi]), factor)[0]
    step = scipy.linalg.expm(a * dt)
    c = _laser_row(robot)
    rows, m = [], np.eye(4)
    for _ in range(ticks):
        rows.append(c @ m)
        m = step @ m
    return np.array(rows)


def modal_rows(robot: RobotParams, phi: float, factor: float) -> np.ndarray:
    """(2, 4) complex: beta_m per arm state, y(t) = sum_m 2 Re(beta_m e^{lambda_m t}), lowest mode first."""
    a = arm_matrices(robot, np.array([phi]), factor)[0]
    lam, vec = np.linalg.eig(a)
    inv = np.linalg.inv(vec)
    c = _laser_row(robot)
    up = [i for i in np.argsort(np.abs(lam)) if lam[i].imag > 0]
    return np.array([(c @ vec[:, i]) * inv[i] for i in up])


@dataclass(frozen=True)
class ServoMaps:
    """One condition's closed loop (plant of ``sim_backend.physics.plant``, the servo card's PID,
    the feed-forward) over a move of n ticks, in deviations from rest at the target.  The state
    z = [plant state, integrator T, R, previous error T, R]; the inputs at tick k are
    [command T, command R, commanded acceleration T, R] (the commands as deviations from the
    target).  ``response`` (nz, 4, n): z at tick n per unit of each input at each tick;
    ``initial`` (nz, nz): z at tick n per unit of z at tick 0.  After the move, the command held
    at the target: ``real_rows`` (H, nz) the laser at ticks n .. n + H - 1 per unit of z_n (the
    servo's transient, H = ``SERVO_SETTLE_TICKS``), ``complex_rows`` (2, nz) the belts' modes
    from n + H on, y = sum_m 2 Re(beta_m e^{lambda_m t}), beta = row @ z_n."""

    response: np.ndarray
    initial: np.ndarray
    complex_rows: np.ndarray
    real_rows: np.ndarray


#: Ticks the command is held at the target before the belts' modes are read (``servo_maps``).
SERVO_SETTLE_TICKS = 60
#: The transient's laser is bounded at every SERVO_SAMPLE_TICKS-th tick of it.
SERVO_SAMPLE_TICKS = 2


def _plant(p: Problem, factor: float, dt: float):  # noqa: ANN202 - the simulator's Plant
    from sim_backend.physics.plant import Plant

    return Plant(replace(p.robot, belts=p.robot.belts.scaled(stiffness=factor * factor)), dt)


def _closed_loop(
    p: Problem, factor: float, phis: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """(Phi (len(phis), nz, nz), Gamma (len(phis), nz, 4), plant states) of the closed loop at
    each phi: the plant's exact zero-order hold over a tick (the torque held), closed by
    u = kp e + ki I + kd (e - e_prev) + ff, e = counts_per_rad (command - encoder), I including e
    (``controller.pid.pid_step`` without its clamps), tau = torque_per_unit u + J_ff a_cmd."""
    assert p.servo is not None
    plant = _plant(p, factor, dt)
    npl = plant.n
    aug = np.zeros((len(phis), npl + 2, npl + 2))
    for i, phi in enumerate(phis):
        a, b = plant.continuous(float(phi))
        aug[i, :npl, :npl] = a
        aug[i, :npl, npl:] = b[:, :2]
    e = scipy.linalg.expm(aug * dt)
    ad, bd = e[:, :npl, :npl], e[:, :npl, npl:]
    nz = npl + 4
    kp = np.array([s.kp for s in p.servo])
    ki = np.array([s.ki for s in p.servo])
    kd = np.array([s.kd for s in p.servo])
    cpr = np.array([s.counts_per_rad for s in p.servo])
    tpu = np.array([s.torque_per_unit for s in p.servo])
    jff = np.array([s.ff_inertia for s in p.servo])
    sel = np.zeros((2, npl))
    sel[0, 0] = sel[1, 2] = 1.0  # the motor angles theta_T, theta_R
    # tau = tpu ((kp + ki + kd) cpr (cmd - theta) + ki I - kd e_prev) + jff a
    k_theta = (tpu * (kp + ki + kd) * cpr)[:, None] * sel  # (2, npl)
    phi_m = np.zeros((len(phis), nz, nz))
    phi_m[:, :npl, :npl] = ad - bd @ k_theta
    phi_m[:, :npl, npl : npl + 2] = bd * (tpu * ki)[None, None, :]
    phi_m[:, :npl, npl + 2 :] = -bd * (tpu * kd)[None, None, :]
    phi_m[:, npl : npl + 2, :npl] = -cpr[:, None] * sel
    phi_m[:, npl : npl + 2, npl : npl + 2] = np.eye(2)
    phi_m[:, npl + 2 :, :npl] = -cpr[:, None] * sel
    gam = np.zeros((len(phis), nz, 4))
    gam[:, :npl, :2] = bd * (tpu * (kp + ki + kd) * cpr)[None, None, :]
    gam[:, :npl, 2:] = bd * jff[None, None, :]
    gam[:, npl : npl + 2, :2] = np.diag(cpr)
    gam[:, npl + 2 :, :2] = np.diag(cpr)
    return phi_m, gam, npl


def _laser_row_closed(p: Problem, npl: int, nz: int) -> np.ndarray:
    """The laser (mm) of the closed loop's state at the destination: the belts' share (theta_ee
    on the lever arm, the extra mode's y with it) and the motors' (``Plant.laser_rigid_mm``
    linearised at the target: T tangential, R radial)."""
    r = p.robot
    row = np.zeros(nz)
    lever = r.laser_radius_m * 1000.0
    row[6] = row[7] = lever
    if npl == 10:
        row[9] = lever
    psi = r.laser_beam_rad
    row[0] = 1000.0 * math.cos(psi) * r.laser_radius_m / r.motor_t.gear_ratio
    nr = r.motor_r.gear_ratio
    row[2] = 1000.0 * math.sin(psi) * 2 * r.link_m * math.cos(p.target[1] / nr) / nr
    return row


def servo_maps(p: Problem, phis: np.ndarray, factor: float) -> ServoMaps:
    """``ServoMaps`` of ``p``'s closed loop with the belts' stiffness scaled by ``factor``^2, tick
    k's plant at ``phis[k]`` (R's path: the motors follow it to within counts)."""
    dt = p.period_s
    n = len(phis)
    phi_m, gam, npl = _closed_loop(p, factor, phis, dt)
    nz = phi_m.shape[1]
    resp = np.zeros((nz, 4, n))
    w = np.eye(nz)
    for k in range(n - 1, -1, -1):
        resp[:, :, k] = w @ gam[k]
        w = w @ phi_m[k]
    # after the move: the command held at the target for SERVO_SETTLE_TICKS, by when the motors'
    # loops are at rest (their modes decay by 10 % a tick) and the belts ring freely
    phi_end = p.robot.phi(p.target[1])
    end, _, _ = _closed_loop(p, factor, np.array([phi_end]), dt)
    full = _laser_row_closed(p, npl, nz)
    samples, m = [], np.eye(nz)
    for j in range(SERVO_SETTLE_TICKS):  # the laser at the ticks of the servo's transient
        if j % SERVO_SAMPLE_TICKS == 0:
            samples.append(full @ m)
        m = end[0] @ m
    # then the belts' free modes (the plant's arm block with the motors at rest), their laser
    # share, read from the state SERVO_SETTLE_TICKS on (m = Phi_end^H)
    plant_a, _ = _plant(p, factor, dt).continuous(phi_end)
    arm = plant_a[4:npl, 4:npl]
    lam, vec = np.linalg.eig(arm)
    inv = np.linalg.inv(vec)
    c = full[4:npl]
    pairs = [i for i in range(len(lam)) if lam[i].imag > 0]
    crow = np.zeros((len(pairs), nz), dtype=complex)
    for row, i in enumerate(pairs):
        crow[row, 4:npl] = (c @ vec[:, i]) * inv[i]
    return ServoMaps(resp, w, crow @ m, np.array(samples))


def r_command(distance: float, n: int, dt: float, ticks: int = 0) -> np.ndarray:
    """R's jerk over n ticks (held over each): the quintic rest-to-rest path's jerk at the tick
    midpoints, projected so that the acceleration and velocity end at zero, scaled to ``distance``.
    Its spectrum falls as 1/f^3 past 1/T: at the belt modes over a half-second move it leaves
    micrometres (``simulate_arm`` measures it), and T's command is designed around it.  With
    ``ticks`` (0 < ticks < n) R's quintic lasts that long from the start, then R rests."""
    m = ticks if 0 < ticks < n else n
    s = (np.arange(m) + 0.5) / m
    jerk = 60 - 360 * s + 360 * s * s  # d^3/ds^3 of 10 s^3 - 15 s^4 + 6 s^5
    ma, mv, mp = integrators(m, dt)
    ends = np.vstack([ma[-1], mv[-1]])
    jerk = jerk - ends.T @ np.linalg.solve(ends @ ends.T, ends @ jerk)
    jerk = jerk * distance / float(mp[-1] @ jerk)
    return np.concatenate([jerk, np.zeros(n - m)])


@dataclass(frozen=True)
class Program:
    """``_solve``'s linear programme at n ticks: ``scipy.optimize.linprog``'s arguments over the
    variables u (n, T's jerk / j_max), alpha, nu (n + 1 each, T's acceleration / a_max and
    velocity / v_max), pi (n + 1, T's position within [0, 1]) (``nv`` = 4 n + 3 of them), then the
    residuals' bound variables, the worst residual E last; R's fixed jerk; the integrators."""

    n: int
    cost: np.ndarray
    a_ub: scipy.sparse.csr_matrix
    b_ub: np.ndarray
    a_eq: scipy.sparse.csr_matrix
    b_eq: np.ndarray
    bounds: list[tuple[float | None, float | None]]
    nv: int
    r_jerk: np.ndarray
    integrators: tuple[np.ndarray, np.ndarray, np.ndarray]


def _solve(p: Problem, n: int) -> Command | None:
    """The quietest command of n ticks (``_program``); None when the ratings alone make the move
    impossible."""
    prog = _program(p, n)
    if prog is None:
        return None
    a = dict(A_ub=prog.a_ub, b_ub=prog.b_ub, A_eq=prog.a_eq, b_eq=prog.b_eq, bounds=prog.bounds)
    res = linprog(prog.cost, **a, method="highs")
    if res.status == 4:  # HiGHS's numerical trouble on the dual simplex: its interior point
        res = linprog(prog.cost, **a, method="highs-ipm")
    if res.status == 2:  # infeasible: T's ratings alone
        return None
    if not res.success:
        raise RuntimeError(f"robust bound at {n} ticks: {res.message}")
    return _command(p, prog, res.x[:n], float(res.x[-1]))


def _command(p: Problem, prog: Program, u: np.ndarray, residual_mm: float) -> Command:
    """The command of T's scaled jerk ``u`` (R's is the programme's fixed path)."""
    ma, mv, mp = prog.integrators
    jerk = np.vstack([u * p.limits[0].j_max, prog.r_jerk])
    return Command(
        n=prog.n,
        period_s=p.period_s,
        jerk=jerk,
        accel=np.array([ma @ j for j in jerk]),
        velocity=np.array([mv @ j for j in jerk]),
        position=np.array([p.start[i] + mp @ jerk[i] for i in range(2)]),
        residual_mm=residual_mm,
    )


def _program(p: Problem, n: int) -> Program | None:
    """The programme of the quietest command of n ticks; None when R's path is over its ratings.

    R runs ``r_command`` (a fixed smooth path: it sets phi over the move, so the arm's matrices
    are known at every tick and the programme is exact in the linear model); T's command is the
    programme's.  Variables, scaled by T's ratings: u = j / j_max (n), alpha = a / a_max and
    nu = v / v_max (n + 1 each, the ratings as their bounds, rest at both ends); then each
    condition's residual variables and the worst residual E.  The integrators are sparse
    equality rows; only the residual rows are dense (over T's accelerations)."""
    dt = p.period_s
    g = rigid_jacobian(p.robot)
    ma, mv, mp = integrators(n, dt)
    r_jerk = r_command(p.target[1] - p.start[1], n, dt, p.r_ticks)
    r_acc, r_pos = ma @ r_jerk, p.start[1] + mp @ r_jerk
    if np.max(np.abs(r_acc)) > p.limits[1].a_max or np.max(np.abs(mv @ r_jerk)) > p.limits[1].v_max:
        return None
    at = r_pos[:-1] if p.phi_at == "start" else 0.5 * (r_pos[:-1] + r_pos[1:])
    phis = np.array([p.robot.phi(float(r)) for r in at])
    phi_end = p.robot.phi(p.target[1])
    lim = p.limits[0]
    off_u, off_a, off_v, off_p = 0, n, 2 * n + 1, 3 * n + 2
    nv = 4 * n + 3  # u, alpha, nu and pi = (p - start) / distance, T's position within [0, 1]
    # per condition: (complex rows over the dense columns, their share from R and the start;
    # the same for real rows); a condition's bound variables: one per row group
    groups: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    none = np.zeros((0, n + 1))
    if p.servo is not None:
        if p.measure != "modal":
            raise ValueError("the servo model has the modal measure only")
        dense_cols = np.arange(off_u, off_u + n)
        r_pos_dev = r_pos[:n] - p.target[1]
        # the simulator's plant holds each tick's matrices at the tick's start (its R angle then)
        starts = np.array([p.robot.phi(float(r)) for r in r_pos[:n]])
        z0 = np.zeros(0)
        for s in p.factors:
            sm = servo_maps(p, starts, s)
            if z0.size == 0:
                z0 = np.zeros(sm.initial.shape[0])
                z0[0], z0[2] = p.start[0] - p.target[0], p.start[1] - p.target[1]
            resp = sm.response
            z_u = (resp[:, 0] @ mp[:n] + resp[:, 2] @ ma[:n]) * lim.j_max  # (nz, n) over u
            const = (
                sm.initial @ z0
                + resp[:, 0].sum(axis=1) * (p.start[0] - p.target[0])
                + resp[:, 1] @ r_pos_dev
                + resp[:, 3] @ r_acc[:n]
            )
            groups.append(
                (sm.complex_rows @ z_u, sm.complex_rows @ const, sm.real_rows @ z_u, sm.real_rows @ const)
            )
    else:
        dense_cols = np.arange(off_a, off_a + n + 1)
        for s in p.factors:
            xa = np.einsum("ijk,jl->ilk", final_state_map(p.robot, phis, s, dt), g)  # (4, axis, n + 1)
            x_t, x_r = xa[:, 0] * lim.a_max, xa[:, 1] @ r_acc
            if p.measure == "modal":
                m = modal_rows(p.robot, phi_end, s)
                groups.append((m @ x_t, m @ x_r, none, np.zeros(0)))
            else:
                ticks = int(round(HORIZON_S / dt))
                m = free_response(p.robot, phi_end, s, dt, ticks)[::SAMPLE_TICKS]
                groups.append((none, np.zeros(0), m @ x_t, m @ x_r))
    if p.servo is not None:  # per condition: e per mode, then hi and lo
        sizes = [len(cr) + 2 for cr, _, _, _ in groups]
    else:
        sizes = [len(cr) + len(rr) if p.measure == "modal" else 2 for cr, _, rr, _ in groups]
    bases = np.concatenate([[0], np.cumsum(sizes)]).astype(int) + nv
    nx = int(bases[-1]) + 1
    dense_rows: list[np.ndarray] = []
    rhs: list[float] = []
    extras: list[dict[int, float]] = []
    phases = np.linspace(0.0, 2 * math.pi, PHASES, endpoint=False)
    for gi, (crows, cshare, rrows, rshare) in enumerate(groups):
        base = int(bases[gi])
        if p.measure == "modal":
            for mode in range(len(crows)):
                for th in phases:
                    rot = np.exp(1j * th)
                    dense_rows.append(np.real(crows[mode] * rot))
                    rhs.append(-float(np.real(cshare[mode] * rot)))
                    extras.append({base + mode: -1.0})
        if p.servo is not None:  # the transient's samples within [lo, hi]
            hi, lo = base + len(crows), base + len(crows) + 1
            for y, y0 in zip(rrows, rshare, strict=True):
                dense_rows.append(y)
                rhs.append(-float(y0))
                extras.append({hi: -1.0})
                dense_rows.append(-y)
                rhs.append(float(y0))
                extras.append({lo: 1.0})
        elif p.measure == "modal":
            for j in range(len(rrows)):  # |beta| <= e
                col = base + len(crows) + j
                dense_rows.append(rrows[j])
                rhs.append(-float(rshare[j]))
                extras.append({col: -1.0})
                dense_rows.append(-rrows[j])
                rhs.append(float(rshare[j]))
                extras.append({col: -1.0})
        else:
            for y, y0 in zip(rrows, rshare, strict=True):
                dense_rows.append(y)
                rhs.append(-float(y0))
                extras.append({base: -1.0})  # y <= ymax
                dense_rows.append(-y)
                rhs.append(float(y0))
                extras.append({base + 1: 1.0})  # ymin <= y
    nd = len(dense_rows)
    # each dense row scaled to a largest coefficient of 1 (its bound variables' and right-hand
    # side with it): the samples' rows span orders of magnitude, HiGHS's simplex stalls on them
    for i in range(nd):
        sc = float(np.max(np.abs(dense_rows[i])))
        if sc > 0:
            dense_rows[i] = dense_rows[i] / sc
            rhs[i] /= sc
            extras[i] = {col: v / sc for col, v in extras[i].items()}
    sparse_ub: list[dict[int, float]] = []
    c2 = 2.0 / math.cos(math.pi / PHASES)  # |y| <= 2 sum_m |beta_m|, |beta| <= e / cos(pi/P)
    for gi, (crows, _, rrows, _) in enumerate(groups):
        base = int(bases[gi])
        if p.servo is not None:
            # the tail within +-2 sum |beta|, the transient within [lo, hi]: hi - lo <= E
            hi, lo = base + len(crows), base + len(crows) + 1
            sparse_ub.append({**{base + i: c2 for i in range(len(crows))}, hi: -1.0})
            sparse_ub.append({**{base + i: c2 for i in range(len(crows))}, lo: 1.0})
            sparse_ub.append({hi: 1.0, lo: -1.0, nx - 1: -1.0})
        elif p.measure == "modal":
            # peak to peak <= sum over pairs 4 |beta| (|beta| <= e / cos(pi/P)) + over reals 2 |beta|
            row = {base + i: 2 * c2 for i in range(len(crows))}
            row.update({base + len(crows) + j: 2.0 for j in range(len(rrows))})
            sparse_ub.append({**row, nx - 1: -1.0})
        else:  # ymax - ymin <= E
            sparse_ub.append({base: 1.0, base + 1: -1.0, nx - 1: -1.0})
    er, ec, ev = [], [], []
    for i, ex in enumerate([*extras, *sparse_ub]):
        for col, val in ex.items():
            er.append(i)
            ec.append(col)
            ev.append(val)
    a_ub = scipy.sparse.csr_matrix(
        (
            np.concatenate([np.array(dense_rows).ravel(), ev]),
            (
                np.concatenate([np.repeat(np.arange(nd), len(dense_cols)), er]),
                np.concatenate([np.tile(dense_cols, nd), ec]),
            ),
        ),
        shape=(nd + len(sparse_ub), nx),
    )
    # |v| <= v_max at each tick's midpoint too (the ticks' bounds are the variables'): the
    # velocity is quadratic within a tick, so between ticks it could pass the rating otherwise.
    # An extremum inside a tick is at most dt/4 from the nearest of the three points, where
    # |v''| = |j| <= j_max: it passes them by at most j_max dt^2 / 32 (1.4 rad/s at the ratings'
    # jerk), so the points are held that far inside v_max and the whole command within it
    v_in = lim.v_max - lim.j_max * dt * dt / 32
    k = np.arange(n)
    mid = scipy.sparse.csr_matrix(
        (
            np.concatenate(
                [np.full(n, lim.v_max), np.full(n, lim.a_max * dt / 2), np.full(n, lim.j_max * dt * dt / 8)]
            ),
            (np.tile(k, 3), np.concatenate([off_v + k, off_a + k, off_u + k])),
        ),
        shape=(n, nx),
    )
    a_ub = scipy.sparse.vstack([a_ub, mid, -mid]).tocsr()
    b_ub = np.concatenate([rhs, np.zeros(len(sparse_ub)), np.full(2 * n, v_in)])
    distance = p.target[0] - p.start[0]
    if distance == 0:
        raise ValueError("T does not move: nothing to shape")
    # integrators: alpha[k+1] - alpha[k] - (j_max dt / a_max) u[k] = 0,
    # v_max (nu[k+1] - nu[k]) - a_max dt alpha[k] - j_max dt^2 / 2 u[k] = 0, and the distance
    k = np.arange(n)
    trip = [
        (k, off_a + k + 1, 1.0),
        (k, off_a + k, -1.0),
        (k, off_u + k, -lim.j_max * dt / lim.a_max),
        (n + k, off_v + k + 1, lim.v_max),
        (n + k, off_v + k, -lim.v_max),
        (n + k, off_a + k, -lim.a_max * dt),
        (n + k, off_u + k, -lim.j_max * dt * dt / 2),
        (np.full(n, 2 * n), off_v + k, lim.v_max * dt),
        (np.full(n, 2 * n), off_a + k, lim.a_max * dt * dt / 2),
        (np.full(n, 2 * n), off_u + k, lim.j_max * dt**3 / 6),
        # distance (pi[k+1] - pi[k]) = v dt + a dt^2 / 2 + j dt^3 / 6: no overshoot, no backing
        (2 * n + 1 + k, off_p + k + 1, distance),
        (2 * n + 1 + k, off_p + k, -distance),
        (2 * n + 1 + k, off_v + k, -lim.v_max * dt),
        (2 * n + 1 + k, off_a + k, -lim.a_max * dt * dt / 2),
        (2 * n + 1 + k, off_u + k, -lim.j_max * dt**3 / 6),
    ]
    a_eq = scipy.sparse.csr_matrix(
        (
            np.concatenate([np.full(n, v) for _, _, v in trip]),
            (np.concatenate([r for r, _, _ in trip]), np.concatenate([c for _, c, _ in trip])),
        ),
        shape=(3 * n + 1, nx),
    )
    b_eq = np.zeros(3 * n + 1)
    b_eq[2 * n] = distance
    rest = [(0.0, 0.0)] + [(-1.0, 1.0)] * (n - 1) + [(0.0, 0.0)]
    nu_in = v_in / lim.v_max
    rest_v = [(0.0, 0.0)] + [(-nu_in, nu_in)] * (n - 1) + [(0.0, 0.0)]
    span = [(0.0, 0.0)] + [(0.0, 1.0)] * (n - 1) + [(1.0, 1.0)]
    bounds = [(-1.0, 1.0)] * n + rest + rest_v + span + [(None, None)] * (nx - nv)
    cost = np.zeros(nx)
    cost[-1] = 1.0
    return Program(n, cost, a_ub, b_ub, a_eq, b_eq, bounds, nv, r_jerk, (ma, mv, mp))


#: The servo correction's basis: this many half-sines of T's jerk over the move (up to
#: ``SERVO_BASIS`` / (2 T) Hz, 74 Hz at 609 ticks: past the belt modes over +-20 %).
SERVO_BASIS = 90


def servo_correction(p: Problem, base: Command, basis: int = SERVO_BASIS) -> Command | None:
    """``base`` (a perfect-tracking command of ``p``'s move) corrected for the motors' position
    loops: T's jerk u = u_base + B c over ``basis`` half-sines B (sin(pi m (k + 1/2) / n), m = 1
    .. basis), c chosen by ``p``'s programme (``p.servo`` set: the closed loop's residual and
    transient, ``servo_maps``) within the same ratings, rest at the end and no overshoot.  The
    full servo programme (609 free jerks, dense rows over them) stalls HiGHS for over ten
    minutes; over ``basis`` coefficients it is small.  None if infeasible."""
    if p.servo is None:
        raise ValueError("servo_correction needs the servo model (p.servo)")
    n = base.n
    prog = _program(p, n)
    if prog is None:
        return None
    lim = p.limits[0]
    ma, mv, mp = prog.integrators
    distance = p.target[0] - p.start[0]
    k = np.arange(n)
    b = np.sin(np.pi * np.outer(k + 0.5, np.arange(1, basis + 1)) / n)  # (n, basis), u per c
    blocks = [
        b,
        ma @ b * (lim.j_max / lim.a_max),
        mv @ b * (lim.j_max / lim.v_max),
        mp @ b * (lim.j_max / distance),
    ]
    x0 = np.concatenate(
        [
            base.jerk[0] / lim.j_max,
            base.accel[0] / lim.a_max,
            base.velocity[0] / lim.v_max,
            (base.position[0] - p.start[0]) / distance,
        ]
    )
    nf = len(prog.cost) - prog.nv  # the bound variables, kept as they are
    tm = scipy.sparse.bmat(
        [[scipy.sparse.csr_matrix(np.vstack(blocks)), None], [None, scipy.sparse.identity(nf)]]
    ).tocsr()
    x_full = np.concatenate([x0, np.zeros(nf)])
    a_ub = (prog.a_ub @ tm).tocsr()
    b_ub = prog.b_ub - prog.a_ub @ x_full
    # the command's bounds become rows over c (the integrators hold by construction); the fixed
    # ends (rest and the distance at tick n; tick 0 is zero by construction) equalities
    cmd_t = np.vstack(blocks)
    lo = np.array([np.nan if x[0] is None else x[0] for x in prog.bounds[: prog.nv]], dtype=float)
    hi = np.array([np.nan if x[1] is None else x[1] for x in prog.bounds[: prog.nv]], dtype=float)
    fixed = np.flatnonzero(lo == hi)
    fixed = fixed[np.abs(cmd_t[fixed]).max(axis=1) > 0]
    free = np.setdiff1d(np.arange(prog.nv), np.flatnonzero(lo == hi))
    pad = scipy.sparse.csr_matrix((len(free), nf))
    rows = scipy.sparse.hstack([scipy.sparse.csr_matrix(cmd_t[free]), pad])
    a_ub = scipy.sparse.vstack([a_ub, rows, -rows]).tocsr()
    b_ub = np.concatenate([b_ub, hi[free] - x0[free], x0[free] - lo[free]])
    a_eq = scipy.sparse.hstack(
        [scipy.sparse.csr_matrix(cmd_t[fixed]), scipy.sparse.csr_matrix((len(fixed), nf))]
    ).tocsr()
    b_eq = lo[fixed] - x0[fixed]
    cost = np.concatenate([np.zeros(basis), prog.cost[prog.nv :]])
    bounds = [(None, None)] * basis + list(prog.bounds[prog.nv :])
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status == 4:
        res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs-ipm")
    if res.status == 2:
        return None
    if not res.success:
        raise RuntimeError(f"servo correction at {n} ticks: {res.message}")
    u = base.jerk[0] / lim.j_max + b @ res.x[:basis]
    return _command(p, prog, u, float(res.x[-1]))


def solve(p: Problem, n: int) -> Command | None:
    """The quietest command of n ticks (``_solve``)."""
    return _solve(p, n)


def shortest(
    p: Problem, lo: int, hi: int, target_mm: float = TARGET_MM
) -> tuple[Command, list[tuple[int, float]]]:
    """Bisection on the ticks in [lo, hi] for the shortest command within ``target_mm``
    (the quietest residual falls as the move lengthens: more time, a larger feasible set).
    Returns the command and every (ticks, residual) tried."""
    tried: list[tuple[int, float]] = []
    best: Command | None = None
    while lo <= hi:
        mid = (lo + hi) // 2
        cmd = solve(p, mid)
        tried.append((mid, math.inf if cmd is None else cmd.residual_mm))
        if cmd is not None and cmd.residual_mm <= target_mm:
            best, hi = cmd, mid - 1
        else:
            lo = mid + 1
    if best is None:
        raise ValueError(f"no command within {target_mm} mm up to {hi} ticks")
    return best, sorted(tried)


def standard_problem(
    robot: RobotParams,
    stop_counts: int,
    measure: str = "modal",
    points: int = BAND_POINTS,
    servo: bool = False,
    phi_at: str = "mid",
) -> Problem:
    """The standard move to ``stop_counts`` at the robot's ratings (``servo``: with the rated
    method's position loops, ``rated_servo``)."""
    start, target = standard_targets(robot, stop_counts, STANDARD_MOVE)
    lims = tuple(Limits(x.v_max, x.a_max, x.j_max) for x in rated_limits(robot))
    factors = tuple(float(x) for x in np.linspace(1 - TOLERANCE, 1 + TOLERANCE, points))
    loops = rated_servo(robot) if servo else None
    return Problem(robot, start, target, (lims[0], lims[1]), factors, measure, servo=loops, phi_at=phi_at)


def rated_servo(robot: RobotParams) -> tuple[Servo, Servo]:
    """The (T, R) position loops of the rated method (``compare.rated_config``: the original
    gains, the motors' inertia as the acceleration feed-forward)."""
    from tools.studies.compare import RatedMove, nominal_schedule, rated_config

    cfg, _ = rated_config(robot, RatedMove(1.0, 0.001, "none"), nominal_schedule(robot.name))
    loops = [
        Servo(a.kp, a.ki, a.kd, a.counts_per_rad, a.torque_per_unit, a.ff_inertia_kgm2 or 0.0)
        for a in cfg.axes
    ]
    return loops[0], loops[1]


# --- the independent check: the command through the arm, integrated on its own --------------------


def simulate_arm(robot: RobotParams, cmd: Command, factor: float, substeps: int = 10) -> np.ndarray:
    """The arm's state [q1', q2', q1, q2] at the end of ``cmd`` with the belts' stiffness scaled
    by ``factor``^2: Eq. (5) integrated by RK4 at ``substeps`` per tick, phi from the command's
    own R position at each substep and the rigid accelerations the command's (its jerk integrated
    within the tick), from rest."""
    belts = robot.belts.scaled(stiffness=factor * factor)
    k, c = stiffness_damping(belts)
    g = rigid_jacobian(robot)
    dt = cmd.period_s
    h = dt / substeps

    def deriv(kk: int, tau: float, x: np.ndarray) -> np.ndarray:
        a = cmd.accel[:, kk] + cmd.jerk[:, kk] * tau
        r = (
            cmd.position[1, kk]
            + cmd.velocity[1, kk] * tau
            + cmd.accel[1, kk] * tau**2 / 2
            + cmd.jerk[1, kk] * tau**3 / 6
        )
        minv = np.linalg.inv(mass_matrix(robot.geometry, robot.phi(float(r))))
        qdd = -(g @ a) + minv @ (-c @ x[:2] - k @ x[2:])
        return np.concatenate([qdd, x[:2]])

    x = np.zeros(4)
    for kk in range(cmd.n):
        for i in range(substeps):
            tau = i * h
            k1 = deriv(kk, tau, x)
            k2 = deriv(kk, tau + h / 2, x + h / 2 * k1)
            k3 = deriv(kk, tau + h / 2, x + h / 2 * k2)
            k4 = deriv(kk, tau + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def simulate_residual(robot: RobotParams, cmd: Command, factor: float, record_s: float = 1.0) -> float:
    """The laser's belt share, peak to peak after the move (mm): ``simulate_arm``'s end state, then
    the arm at rest at the destination sampled every 0.1 ms for ``record_s`` (exact free response)."""
    x = simulate_arm(robot, cmd, factor)
    a = arm_matrices(robot, np.array([robot.phi(float(cmd.position[1, -1]))]), factor)[0]
    h = 1e-4
    step = scipy.linalg.expm(a * h)
    row = _laser_row(robot)
    ys = []
    for _ in range(int(round(record_s / h)) + 1):
        ys.append(float(row @ x))
        x = step @ x
    return float(max(ys) - min(ys))


def dense_worst(p: Problem, cmd: Command, points: int = 201) -> float:
    """The command's worst modal residual bound (mm, 2 sum_m 2|beta_m|) over ``points`` frequency
    factors across the band, on the exact per-tick map with phi from the command's own R path:
    the programme's figure between its conditions."""
    phis = np.array([p.robot.phi(float(r)) for r in 0.5 * (cmd.position[1, :-1] + cmd.position[1, 1:])])
    g = rigid_jacobian(p.robot)
    phi_end = p.robot.phi(float(cmd.position[1, -1]))
    worst = 0.0
    for s in np.linspace(1 - TOLERANCE, 1 + TOLERANCE, points):
        xa = np.einsum("ijk,jl->ilk", final_state_map(p.robot, phis, float(s), cmd.period_s), g)
        x = xa[:, 0] @ cmd.accel[0] + xa[:, 1] @ cmd.accel[1]
        worst = max(worst, 4 * float(np.sum(np.abs(modal_rows(p.robot, phi_end, float(s)) @ x))))
    return worst


def limit_ratios(p: Problem, cmd: Command, fine: int = 20) -> dict[str, float]:
    """The command's peaks over its ratings, |v|, |a|, |j| per axis, evaluated ``fine`` times a tick."""
    out = {}
    dt = cmd.period_s
    tau = np.linspace(0.0, dt, fine, endpoint=False)
    for i, (axis, lim) in enumerate(zip("TR", p.limits, strict=True)):
        v = cmd.velocity[i, :-1, None] + cmd.accel[i, :-1, None] * tau + cmd.jerk[i, :, None] * tau**2 / 2
        out[f"{axis}_v"] = float(np.max(np.abs(v)) / lim.v_max)
        out[f"{axis}_a"] = float(np.max(np.abs(cmd.accel[i])) / lim.a_max)
        out[f"{axis}_j"] = float(np.max(np.abs(cmd.jerk[i])) / lim.j_max)
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the bound per stop against 1.2 x ``physical_limit_s``."""
    import argparse

    from tools.studies.compare import TARGET_LIMIT_RATIO, _spread_stops, physical_limit_s

    ap = argparse.ArgumentParser(
        prog="python -m tools.studies.robust_bound", description=__doc__.split("\n")[0]
    )
    ap.add_argument("robots", nargs="+")
    ap.add_argument("--measure", choices=("modal", "samples"), default="modal")
    ap.add_argument("--positions", type=int, default=4, help="stops spread over the sweep (compare's)")
    ap.add_argument("--points", type=int, default=BAND_POINTS, help="frequency factors over 0.8..1.2")
    ap.add_argument("--stops", default="", help="comma-separated R stop counts (instead of --positions)")
    ap.add_argument("--jerk-fraction", type=float, default=1.0, help="T's jerk limit over its rating")
    ap.add_argument(
        "--servo",
        action="store_true",
        help="model the motors' position loops (the rated method's PID, feed-forward), not perfect tracking",
    )
    ap.add_argument(
        "--ticks",
        default="",
        help="comma-separated move times (ticks) to solve at; 'budget' = 1.2 x the limit",
    )
    ap.add_argument(
        "--span-ms", type=int, default=0, help="bisect from the physical limit to this much above it"
    )
    ap.add_argument("--check", action="store_true", help="check each command (RK4, dense band, limits)")
    ap.add_argument(
        "--play", action="store_true", help="play each command on the simulated robot (x0.8/1/1.2)"
    )
    ap.add_argument(
        "--model-check",
        action="store_true",
        help="the closed-loop model run forward on each command against the simulated robot (nominal)",
    )
    ap.add_argument(
        "--match-counts",
        type=float,
        default=1.0,
        help="with --table: a move within this many counts of an entry's start and target plays it",
    )
    ap.add_argument(
        "--phi-at",
        choices=("mid", "start"),
        default="mid",
        help="the perfect-tracking model's arm matrices at each tick's midpoint or start (the plant's)",
    )
    ap.add_argument(
        "--correct-servo",
        type=float,
        default=0.0,
        metavar="F",
        help="with --table: each perfect-tracking command designed at F of T's a and j ratings, then "
        f"corrected for the position loops (servo_correction; {BASE_FRACTION} is the shipped tables')",
    )
    ap.add_argument(
        "--workers", type=int, default=1, help="with --table: design the stops on this many processes"
    )
    ap.add_argument(
        "--table",
        metavar="FILE",
        help="design the controller's command table (the 'table' shaper) for --stops / --positions at "
        "the first --ticks and write it to FILE (one robot)",
    )
    args = ap.parse_args(argv)
    if args.table:
        if len(args.robots) != 1 or not args.ticks:
            raise SystemExit("--table needs one robot and --ticks")
        from tools.files import write_atomic

        name = args.robots[0]
        robot = get_robot(name)
        pl = physical_limit_s(robot)
        if pl is None:
            raise SystemExit("physical_limit_s needs ruckig (the ruckig extra)")
        tok = args.ticks.split(",")[0]
        n = int(math.floor(TARGET_LIMIT_RATIO * pl / PERIOD_S + 1e-9)) if tok == "budget" else int(tok)
        stops = [int(x) for x in args.stops.split(",")] if args.stops else _spread_stops(name, args.positions)
        doc = design_table(
            name,
            stops,
            n,
            args.servo,
            args.points,
            log=lambda m: print(m, flush=True),
            phi_at=args.phi_at,
            match_counts=args.match_counts,
            correct=args.correct_servo,
            workers=args.workers,
        )
        text = json.dumps(doc, indent=1)
        write_atomic(args.table, lambda tmp: Path(tmp).write_text(text), backup=False)
        print(f"wrote {args.table}: {len(stops)} destinations, {n} ticks", flush=True)
        return 0
    for name in args.robots:
        robot = get_robot(name)
        pl = physical_limit_s(robot)
        if pl is None:
            raise SystemExit("physical_limit_s needs ruckig (the ruckig extra)")
        budget = int(math.floor(TARGET_LIMIT_RATIO * pl / PERIOD_S + 1e-9))
        lo = int(math.ceil(pl / PERIOD_S))
        stops = [int(x) for x in args.stops.split(",")] if args.stops else _spread_stops(name, args.positions)
        for stop in stops:
            p = standard_problem(robot, stop, args.measure, args.points, servo=args.servo, phi_at=args.phi_at)
            if args.jerk_fraction != 1.0:
                t = p.limits[0]
                p = replace(p, limits=(replace(t, j_max=t.j_max * args.jerk_fraction), p.limits[1]))
            cmds: list[tuple[str, Command]] = []
            for tok in filter(None, args.ticks.split(",")):
                n = budget if tok == "budget" else int(tok)
                cmd = solve(p, n)
                head = f"{name} stop {stop} ({args.measure}, {len(p.factors)} conditions) at {n} ticks"
                head += f" = {n * PERIOD_S / pl:.3f} x physical_limit_s {pl:.4f} s"
                if cmd is None:
                    print(f"{head}: infeasible within the ratings", flush=True)
                    continue
                print(f"{head}: quietest residual {cmd.residual_mm:.4f} mm (target {TARGET_MM})", flush=True)
                cmds.append((f"{n} ticks", cmd))
            if args.span_ms:
                cmd, tried = shortest(p, lo, lo + args.span_ms)
                print(
                    f"{name} stop {stop} ({args.measure}, {len(p.factors)} conditions): shortest within "
                    f"{TARGET_MM} mm {cmd.duration_s:.3f} s = {cmd.duration_s / pl:.3f} x physical_limit_s "
                    f"{pl:.4f} s (1.2 x = {budget} ticks); ticks:residual tried "
                    + ", ".join(f"{n}:{r:.4f}" for n, r in tried),
                    flush=True,
                )
                cmds.append(("shortest", cmd))
            if args.check:
                for what, cmd in cmds:
                    sims = [simulate_residual(robot, cmd, s) for s in (0.8, 1.0, 1.2)]
                    print(
                        f"  check {what}: RK4 belt residual at x0.8/1.0/1.2 "
                        + " / ".join(f"{x:.4f}" for x in sims)
                        + f" mm; modal bound over 41 conditions {dense_worst(p, cmd, 41):.4f} mm;"
                        + " peaks/ratings "
                        + " ".join(f"{k} {v:.3f}" for k, v in limit_ratios(p, cmd).items()),
                        flush=True,
                    )
            if args.model_check:
                for what, cmd in cmds:
                    for at in ("mid", "start"):
                        mc = model_check(name, stop, cmd, at)
                        print(
                            f"  model check {what} (closed loop, phi at the tick's {at}): belt share rms "
                            f"difference during the move {mc['rms_during_mm']:.4f} mm (peak "
                            f"{mc['peak_during_mm']:.2f}); peak to peak from {SERVO_SETTLE_TICKS} ms after "
                            f"completion: model {mc['model_after_ptp_mm']:.4f}, played "
                            f"{mc['played_after_ptp_mm']:.4f} mm",
                            flush=True,
                        )
            if args.play:
                for what, cmd in cmds:
                    runs = [play(name, stop, cmd, s) for s in (0.8, 1.0, 1.2)]
                    print(
                        f"  played {what} (controller, servo, feed-forwards; x0.8/1.0/1.2): laser residual "
                        + " / ".join(f"{x[0]:.4f}" for x in runs)
                        + " mm, belt share "
                        + " / ".join(f"{x[1]:.4f}" for x in runs)
                        + " mm, time to settled "
                        + " / ".join(f"{x[2]:.3f}" for x in runs)
                        + " s",
                        flush=True,
                    )
    return 0


# --- the command table: the bound's commands for the controller's "table" shaper ----------------

#: The table file's format tag, and where the designed tables live (one per robot).
TABLE_FORMAT = "scara-command-table/1"
TABLES_DIR = Path(__file__).with_name("tables")


def model_digest(robot: RobotParams) -> str:
    """A digest of what a table's design read of the robot: its geometry, belts, motors and
    effects (a table designed for other numbers is refused)."""
    what = repr((robot.geometry, robot.belts, robot.motor_t, robot.motor_r, robot.effects))
    return hashlib.sha256(what.encode()).hexdigest()[:16]


def table_entry(
    stop_counts: int, cmd: Command, start: tuple[float, float], target: tuple[float, float]
) -> dict:
    """One destination of the table: its start and target (motor rad) and each axis's jerk per
    tick, made to end exactly at rest on the target (the programme's equality rows hold to its
    tolerance; the least-squares correction is a few 1e-9 of the rating)."""
    n, dt = cmd.n, cmd.period_s
    ma, mv, mp = integrators(n, dt)
    ends = np.vstack([ma[-1], mv[-1], mp[-1]])
    jerks = []
    for i in range(2):
        j = cmd.jerk[i]
        want = np.array([0.0, 0.0, target[i] - start[i]])
        j = j - ends.T @ np.linalg.solve(ends @ ends.T, ends @ j - want)
        jerks.append([float(x) for x in j])
    return {
        "stop_counts": int(stop_counts),
        "start_rad": [float(start[0]), float(start[1])],
        "target_rad": [float(target[0]), float(target[1])],
        "ticks": n,
        "lp_residual_mm": round(cmd.residual_mm, 6),
        "jerk_T": jerks[0],
        "jerk_R": jerks[1],
    }


def table_doc(
    robot: RobotParams,
    entries: list[dict],
    servo: bool,
    points: int,
    phi_at: str = "mid",
    match_counts: float = 1.0,
) -> dict:
    """The table file: the robot and the ratings it was designed for, how, its entries, and how
    far (counts) from an entry's start and target a move may be and still play it."""
    return {
        "format": TABLE_FORMAT,
        "robot": robot.name,
        "model_digest": model_digest(robot),
        "period_s": PERIOD_S,
        "ratings": {
            name: {"v_max": x.v_max, "a_max": x.a_max, "j_max": x.j_max}
            for name, x in zip("TR", rated_limits(robot), strict=True)
        },
        "design": {
            "servo": servo,
            "phi_at": phi_at,
            "conditions": points,
            "tolerance": TOLERANCE,
            "measure": "modal",
        },
        "match_counts": match_counts,
        "entries": entries,
    }


def check_table(robot: RobotParams, doc: dict, source: str = "the table") -> None:
    """Refuse a table that was not designed for ``robot`` (its name, model or ratings)."""
    if doc.get("format") != TABLE_FORMAT:
        raise ValueError(
            f"{source}: not a command table (format {doc.get('format')!r}, want {TABLE_FORMAT!r})"
        )
    if doc.get("robot") != robot.name:
        raise ValueError(f"{source} was designed for {doc.get('robot')!r}, not {robot.name!r}")
    if doc.get("model_digest") != model_digest(robot):
        raise ValueError(
            f"{source} was designed for another {robot.name} model (digest {doc.get('model_digest')}, this "
            f"one's {model_digest(robot)}): design it again (python -m tools.studies.robust_bound "
            f"{robot.name} --table FILE)"
        )
    for name, x in zip("TR", rated_limits(robot), strict=True):
        got = doc["ratings"][name]
        for key, want in (("v_max", x.v_max), ("a_max", x.a_max), ("j_max", x.j_max)):
            if not math.isclose(got[key], want, rel_tol=1e-9):
                raise ValueError(
                    f"{source}: axis {name} {key} {got[key]:.6g} is not {robot.name}'s rating {want:.6g}"
                )


def table_shaper(doc: dict, kernel: tuple[tuple[float, ...], tuple[float, ...]] | None = None) -> dict:
    """The controller's ``[shaper]`` section that plays ``doc``'s entries ("table"), with
    ``kernel`` (times, amplitudes) as the fallback for a destination it has no entry for."""
    out: dict = {
        "method": "table",
        "table_period_s": doc["period_s"],
        "table_match_counts": doc.get("match_counts", 1.0),
        "table": [{k: e[k] for k in ("start_rad", "target_rad", "jerk_T", "jerk_R")} for e in doc["entries"]],
    }
    if kernel is not None:
        out["kernel_times_s"], out["kernel_amplitudes"] = list(kernel[0]), list(kernel[1])
    return out


@functools.lru_cache(maxsize=4)
def robot_table(robot_name: str) -> dict | None:
    """The shipped table of ``robot_name`` (``TABLES_DIR``), checked against the robot; None if
    there is none."""
    path = TABLES_DIR / f"{robot_name}.json"
    if not path.exists():
        return None
    doc = json.loads(path.read_text())
    check_table(get_robot(robot_name), doc, str(path))
    return doc


#: The servo correction's base: T's acceleration and jerk limits of the perfect-tracking command
#: as a fraction of the ratings (the correction's room: a base at the ratings is bang-bang, and
#: no smooth correction keeps it within them).
BASE_FRACTION = 0.9


def design_entry(job: tuple) -> tuple[dict, str]:
    """One destination of ``design_table``: (its entry, a line for the log).  ``job`` is
    (robot, stop, ticks, servo, points, phi_at, correct): ``correct`` > 0, the perfect-tracking
    command with T's acceleration and jerk at that fraction of the ratings, then
    ``servo_correction`` within the ratings (``points`` conditions of the closed loop)."""
    robot_name, stop, ticks, servo, points, phi_at, correct = job
    robot = get_robot(robot_name)
    p = standard_problem(robot, stop, "modal", points, servo=servo and not correct, phi_at=phi_at)
    if correct:
        t = p.limits[0]
        p = replace(p, limits=(replace(t, a_max=t.a_max * correct, j_max=t.j_max * correct), p.limits[1]))
    cmd = solve(p, ticks)
    if cmd is None:
        raise ValueError(f"{robot_name} stop {stop}: no command of {ticks} ticks within the ratings")
    line = f"{robot_name} stop {stop}: {ticks} ticks, quietest residual {cmd.residual_mm:.4f} mm"
    if correct:
        ps = standard_problem(robot, stop, "modal", points, servo=True)
        fixed = servo_correction(ps, cmd)
        if fixed is None:
            raise ValueError(f"{robot_name} stop {stop}: no servo correction within the ratings")
        line += (
            f" (perfect tracking, T's a and j at {correct:g} of the ratings); servo-corrected "
            f"{fixed.residual_mm:.4f} mm in the closed-loop model"
        )
        cmd, p = fixed, ps
    return table_entry(stop, cmd, p.start, p.target), line


def design_table(
    robot_name: str,
    stops: list[int],
    ticks: int,
    servo: bool,
    points: int = BAND_POINTS,
    log=print,
    phi_at: str = "mid",
    match_counts: float = 1.0,
    correct: float = 0.0,
    workers: int | None = 1,
) -> dict:
    """The table of ``robot_name``'s standard move to each of ``stops``, each the quietest
    command of ``ticks`` ticks (``design_entry``; on ``workers`` processes)."""
    from tools.studies.parallel import map_jobs

    robot = get_robot(robot_name)
    jobs = [(robot_name, stop, ticks, servo, points, phi_at, correct) for stop in stops]
    entries = []
    for entry, line in map_jobs(design_entry, jobs, workers):
        log(line)
        entries.append(entry)
    doc = table_doc(robot, entries, servo, points, phi_at, match_counts)
    if correct:
        doc["design"]["servo_correction"] = {"base_fraction": correct, "basis": SERVO_BASIS}
    return doc


def model_check(robot_name: str, stop_counts: int, cmd: Command, phi_at: str = "start") -> dict[str, float]:
    """The closed-loop model (``servo_maps``' matrices, R's angle at each tick's ``phi_at``) run
    forward on ``cmd`` against the simulated robot playing it (nominal belts, the table shaper):
    the belt share's rms difference during the move (mm, the model one tick behind the record's
    samples, which follow each tick's sync), and the peak to peak of both from
    ``SERVO_SETTLE_TICKS`` after completion for 0.3 s (mm)."""
    from controller import config as ccfg
    from tools.runners.simulated import simulate_move
    from tools.studies.compare import RatedMove, nominal_schedule, rated_config

    robot = get_robot(robot_name)
    p = standard_problem(robot, stop_counts, servo=True)
    rs = cmd.position[1, :-1] if phi_at == "start" else 0.5 * (cmd.position[1, :-1] + cmd.position[1, 1:])
    phi_m, gam, npl = _closed_loop(p, 1.0, np.array([robot.phi(float(r)) for r in rs]), cmd.period_s)
    nz = phi_m.shape[1]
    z = np.zeros(nz)
    z[0], z[2] = p.start[0] - p.target[0], p.start[1] - p.target[1]
    belt = _laser_row_closed(p, npl, nz)
    belt[0] = belt[2] = 0.0  # the belts' share only
    ys = []
    for k in range(cmd.n):
        u = [
            cmd.position[0, k] - p.target[0],
            cmd.position[1, k] - p.target[1],
            cmd.accel[0, k],
            cmd.accel[1, k],
        ]
        z = phi_m[k] @ z + gam[k] @ np.array(u)
        ys.append(float(belt @ z))
    end, _, _ = _closed_loop(p, 1.0, np.array([robot.phi(p.target[1])]), cmd.period_s)
    tail = int(round(0.3 / cmd.period_s))
    for _ in range(SERVO_SETTLE_TICKS + tail):
        z = end[0] @ z
        ys.append(float(belt @ z))
    base, move = rated_config(robot, RatedMove(1.0, 0.001, "none"), nominal_schedule(robot_name))
    d = ccfg.to_dict(base)
    d["shaper"] = table_shaper(
        {"period_s": cmd.period_s, "entries": [table_entry(stop_counts, cmd, p.start, p.target)]}
    )
    rec = simulate_move(robot, "original", stop_counts, move=move, cfg=ccfg.from_dict(d))
    if rec.laser_belt_mm is None or rec.faults or rec.shaper_note:
        raise RuntimeError(
            f"{robot_name} stop {stop_counts}: {rec.faults or rec.shaper_note or 'no belt channel'}"
        )
    sim = np.asarray(rec.laser_belt_mm)
    first = rec.completion_tick - cmd.n - 1  # the record's sample of the model's tick 0
    during = sim[first : first + cmd.n] - np.array(ys[: cmd.n])
    after = rec.completion_tick - 1 + SERVO_SETTLE_TICKS
    return {
        "rms_during_mm": float(np.sqrt(np.mean(during**2))),
        "peak_during_mm": float(np.max(np.abs(sim[first : first + cmd.n]))),
        "model_after_ptp_mm": float(np.ptp(ys[cmd.n + SERVO_SETTLE_TICKS :])),
        "played_after_ptp_mm": float(np.ptp(sim[after : after + tail])),
    }


def play(robot_name: str, stop_counts: int, cmd: Command, factor: float) -> tuple[float, float, float]:
    """``cmd`` played by the controller on the simulated robot (the rated method's servo,
    feed-forward of the acceleration and of the tooth ripple; the belts' stiffness scaled by
    ``factor``^2), through the "table" shaper with ``cmd`` as its one entry: (laser residual mm,
    belt share mm, time to settled s)."""
    from controller import config as ccfg
    from tools.runners.simulated import simulate_move
    from tools.studies.compare import RatedMove, nominal_schedule, rated_config

    robot = get_robot(robot_name)
    base, move = rated_config(robot, RatedMove(1.0, 0.001, "none"), nominal_schedule(robot_name))
    d = ccfg.to_dict(base)
    start, target = standard_targets(robot, stop_counts, STANDARD_MOVE)
    entry = table_entry(stop_counts, cmd, start, target)
    d["shaper"] = table_shaper({"period_s": cmd.period_s, "entries": [entry]})
    cfg = ccfg.from_dict(d)
    plant = replace(robot, belts=robot.belts.scaled(stiffness=factor * factor))
    rec = simulate_move(plant, "original", stop_counts, move=move, cfg=cfg)
    if rec.faults:
        raise RuntimeError(f"{robot_name} stop {stop_counts} x{factor}: {rec.faults}")
    if rec.shaper_note:
        raise RuntimeError(f"{robot_name} stop {stop_counts} x{factor}: {rec.shaper_note}")
    res = rec.residual()
    belt = np.asarray(rec.laser_belt_mm[rec.completion_tick :]) if rec.laser_belt_mm is not None else None
    return (
        res.amplitude_mm,
        float(np.ptp(belt)) if belt is not None else math.nan,
        rec.completion_s + res.settling_s,
    )


if __name__ == "__main__":
    raise SystemExit(main())
