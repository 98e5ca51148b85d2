"""The simulated robot: two motors with their amplifiers and gears, and the flexible arm set of Eq. (5).

State (SI, motor shafts and the paper's generalised coordinates)::

    x = [theta_T, omega_T, theta_R, omega_R, q1', q2', q1, q2 (, y', y)]

Motors: J theta'' = tau - b theta' (+ ripple, dry friction).  The amplifier clamps the torque.

Excitation model (how the move drives the belts).  q1, q2 are deflections from the rigid pose
the motors command.  Writing Eq. (5)'s kinetic energy with the absolute coordinates q + q_r,
where q_r are the rigid-motion angles of L2 (absolute) and of Lt (relative to L2), gives

    M(phi) (q'' + q_r'') + C q' + K q = Q     =>    q'' = -q_r'' + M^-1 (Q - C q' - K q)

with q_r'' = [T'' - beta'', beta''] = [omega_T'/N_T + omega_R'/N_R, -omega_R'/N_R]: a T rotation
turns the whole arm, an R move turns L2 by -beta and Lt relative to L2 by +beta.  Neglected and
stated in docs/paper-model.md: the elbow's translation, velocity-product (Coriolis, centripetal)
terms and the arm's reaction on the motors (one-way coupling through the high gear ratio).

Integration.  Motors and arm are linear in the state with the torques held over a tick, so each
tick is the exact zero-order-hold discretization expm([[A, B], [0, 0]] dt) of the whole system.
A depends on phi; discretizations are cached on a 0.05 deg grid of phi.  Nonlinear effects
(tooth ripple, dry friction, cubic stiffness) are evaluated at the start of each step and held:
with arm friction or cubic stiffness on, the arm uses ``NONLINEAR_SUBSTEPS`` substeps per tick
(an exponential-Euler integrator, step dt/10 = 0.1 ms at 1 kHz).
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from typing import Any

import numpy as np
import scipy.linalg

from sim_backend.physics.arm import state_space, stiffness_damping
from sim_backend.physics.robots import RobotParams

#: The linear tick compiled (``plant_kernel.linear_step``: the same formula, products summed in
#: index order) once ``compiled_linear_step`` has loaded it (Numba installed: the ``fast``
#: extra), else None: the NumPy form runs.  A process that simulates many moves loads it first
#: (``tools.studies.parallel.map_jobs``, in its workers and in-process alike); a single move
#: (``scara run --backend sim``, an emulated drive) keeps the NumPy form: Numba takes half a
#: second to load, more than one move's ticks save, and never in a step: an emulated drive steps
#: its plant in real time, and half a second without a step there is a lost link.
linear_step: Any = None
_looked_up = False


def compiled_linear_step() -> Any:
    """``linear_step``, looked up and loaded once; ``SCARA_NUMBA=0`` asks for the NumPy form."""
    global linear_step, _looked_up
    if not _looked_up:
        _looked_up = True
        if os.environ.get("SCARA_NUMBA", "1") != "0":
            try:
                from sim_backend.physics import plant_kernel
            except ImportError:  # pragma: no cover - without Numba the NumPy form runs
                return None
            step = plant_kernel.linear_step
            for n in (8, 10):  # the plant's two state sizes: each signature compiled or loaded now
                z = np.zeros((n, n + 4))
                step(z, z, 0.5, True, np.zeros(n), np.zeros(4), np.zeros(n))
            linear_step = step
    return linear_step


PHI_GRID_RAD = math.radians(0.05)
_HALF_PI = math.pi / 2
NONLINEAR_SUBSTEPS = 10
FRICTION_SMOOTHING_RAD_S = 1e-3  # tanh(v / eps) in place of sign(v)

# Discretizations shared by every plant of the same robot and step (expm costs ~1 ms): one table
# per (robot, dt, substeps), one array of [Ad | Bd] over the grid points of phi, indexed by grid
# point.  The robot is hashed once per plant, not per tick; the number of tables is bounded (least
# recently opened dropped first), and so is a table (MAX_GRID_POINTS, 0.05 deg: 7200 over 360 deg;
# past it the table starts again).  ``cache_snapshot`` / ``install_cache`` hand a process's tables
# to pool workers, which then start warm.
MAX_CACHED_ROBOTS = 32
MAX_GRID_POINTS = 7200
GRID_BLOCK = 256  # a table grows by this many grid points at a time


class GridTable:
    """[Ad | Bd] (n x (n + 4)) at phi = i PHI_GRID_RAD for the grid points i seen so far, in one
    array, with each point's difference to the next (the interpolation's slope) kept beside it."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._reset()

    def _reset(self) -> None:
        n = self.n
        #: bumped whenever the arrays are replaced: a plant's cached rows of the last grid
        #: point (``Plant._discrete``) are looked up again after it changes
        self.version = getattr(self, "version", 0) + 1
        self.lo = 0  # grid index of row 0
        self.ab = np.zeros((0, n, n + 4))
        self.slope = np.zeros((0, n, n + 4))
        self.have = np.zeros(0, dtype=bool)
        self.have_slope = np.zeros(0, dtype=bool)
        self.nears: dict[int, _Near] = {}  # Plant._near_rows's answers, views of these arrays

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (``cache_snapshot``) without ``nears``: views, which would travel as copies."""
        return {**self.__dict__, "nears": {}}

    def __len__(self) -> int:
        return int(self.have.sum())

    def row(self, i: int) -> int | None:
        """The row of grid point i, or None if it is not filled."""
        k = i - self.lo
        return k if 0 <= k < self.have.size and self.have[k] else None

    def cover(self, first: int, last: int) -> None:
        """Grow the arrays (in blocks) so that grid points first..last have rows."""
        size = self.have.size
        if size == 0:
            self.lo = first - first % GRID_BLOCK
        lo = min(self.lo, first - first % GRID_BLOCK)
        hi = max(self.lo + size, last + GRID_BLOCK - last % GRID_BLOCK)
        if size and hi - lo > MAX_GRID_POINTS:  # beyond the bound: start again around first..last
            self._reset()
            self.cover(first, last)
            return
        if lo == self.lo and hi == self.lo + size:
            return
        before, after = self.lo - lo, hi - self.lo - size
        pad = ((before, after), (0, 0), (0, 0))
        self.ab = np.pad(self.ab, pad)
        self.slope = np.pad(self.slope, pad)
        self.have = np.pad(self.have, (before, after))
        self.have_slope = np.pad(self.have_slope, (before, after))
        self.lo = lo
        self.version += 1
        self.nears = {}

    def fill(self, first: int, ab: np.ndarray) -> None:
        """Rows for grid points first, first + 1, ... (``ab`` (points, n, n + 4))."""
        self.cover(first, first + len(ab) - 1)
        k = first - self.lo
        self.ab[k : k + len(ab)] = ab
        self.have[k : k + len(ab)] = True

    def slope_row(self, k: int) -> np.ndarray:
        """ab[k + 1] - ab[k] (both rows filled)."""
        if not self.have_slope[k]:
            np.subtract(self.ab[k + 1], self.ab[k], out=self.slope[k])
            self.have_slope[k] = True
        return self.slope[k]


_DISCRETE_CACHE: OrderedDict[tuple[object, float, int], GridTable] = OrderedDict()


def _table(key: tuple[object, float, int], n: int) -> GridTable:
    table = _DISCRETE_CACHE.get(key)
    if table is None:
        table = _DISCRETE_CACHE[key] = GridTable(n)
        while len(_DISCRETE_CACHE) > MAX_CACHED_ROBOTS:
            _DISCRETE_CACHE.popitem(last=False)
    else:
        _DISCRETE_CACHE.move_to_end(key)
    return table


def cache_snapshot() -> list[tuple[tuple[object, float, int], GridTable]]:
    """This process's discretization tables (picklable), for ``install_cache`` in a pool worker."""
    return list(_DISCRETE_CACHE.items())


def install_cache(snapshot: list[tuple[tuple[object, float, int], GridTable]]) -> None:
    """Start with the tables of ``cache_snapshot`` (a pool worker's initializer)."""
    for key, table in snapshot:
        _DISCRETE_CACHE[key] = table
        while len(_DISCRETE_CACHE) > MAX_CACHED_ROBOTS:
            _DISCRETE_CACHE.popitem(last=False)


#: A plant's last grid interval: (grid index, table version, (Ad, Bd) at the point, slope to
#: the next point, [Ad | Bd] at the point).
_Near = tuple[int, int, tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]


class Plant:
    """Integrates the robot; ``step`` advances one period with torques held."""

    def __init__(self, robot: RobotParams, dt: float = 1e-3, seed: int = 0) -> None:
        self.robot = robot
        self.dt = dt
        self.rng = np.random.default_rng(seed)
        eff = robot.effects
        self.has_extra = eff.extra_mode_hz > 0 and eff.extra_mode_gain != 0
        self.n = 10 if self.has_extra else 8
        self.x = np.zeros(self.n)
        self._x_next = np.zeros(self.n)  # the compiled tick's output; then the two swap
        self.t = 0.0
        self.ticks = 0
        self._u = np.zeros(4)
        self.substeps = NONLINEAR_SUBSTEPS if eff.arm_nonlinear else 1
        self.torque_applied = [0.0, 0.0]
        self._k, _ = stiffness_damping(robot.belts)
        self._grid_table = _table((robot, dt, self.substeps), self.n)
        # Reused per tick: the interpolated discretization [Ad | Bd] (no new arrays per step),
        # with its two halves as views made once.
        self._ab = np.zeros((self.n, self.n + 4))
        self._ab_split = (self._ab[:, : self.n], self._ab[:, self.n :])
        # The grid point of the last step and its rows (``_discrete``): at rest and at low speed
        # the arm stays within one grid interval for many ticks.
        self._near: _Near | None = None
        self._laser_ref: tuple[float, float] | None = None
        self._laser_ref_radius = 0.0  # wrist_radius of the reference's R angle
        # Per-tick constants of the robot (the same numbers ``step`` read from it each tick).
        mt, mr = robot.motor_t, robot.motor_r
        self._lim = (mt.torque_limit_nm, mr.torque_limit_nm)
        self._coulomb = (mt.coulomb_nm, mr.coulomb_nm)
        self._gear_r = mr.gear_ratio
        self._half_dt = 0.5 * dt
        self._two_pi = 2 * math.pi
        self._cpr = robot.counts_per_rad
        self._encoder_noise = eff.encoder_noise_counts
        self._laser_noise = eff.laser_noise_mm
        self._laser_radius = robot.laser_radius_m
        self._gear_t = mt.gear_ratio
        self._two_link = 2 * robot.link_m  # robot.wrist_radius's 2 L
        self._cos_beam = math.cos(robot.laser_beam_rad)
        self._sin_beam = math.sin(robot.laser_beam_rad)

    # --- set-up ---------------------------------------------------------------------------
    def set_motor_positions(self, theta_t: float, theta_r: float) -> None:
        """Put the arm at rest at the given motor angles (rad), belts relaxed."""
        self.x[:] = 0.0
        self.x[0] = theta_t
        self.x[2] = theta_r

    def set_laser_reference(self, theta_t: float, theta_r: float) -> None:
        """Zero the laser at the end effector's rigid pose for these motor angles (the fixture
        sits at the destination): from then on the laser sees the motors' tracking error."""
        self._laser_ref = (float(theta_t), float(theta_r))
        self._laser_ref_radius = self.robot.wrist_radius(self._laser_ref[1])

    # --- the linear core -------------------------------------------------------------------
    def continuous(self, phi: float) -> tuple[np.ndarray, np.ndarray]:
        """A (n x n) and B (n x 4), inputs [tau_T, tau_R, Q1, Q2], at arm angle ``phi``."""
        r = self.robot
        mt, mr = r.motor_t, r.motor_r
        n = self.n
        a = np.zeros((n, n))
        b = np.zeros((n, 4))
        # motors
        a[0, 1] = 1.0
        a[1, 1] = -mt.viscous / mt.inertia
        b[1, 0] = 1.0 / mt.inertia
        a[2, 3] = 1.0
        a[3, 3] = -mr.viscous / mr.inertia
        b[3, 1] = 1.0 / mr.inertia
        # q_r'' as a linear function of state and input: rows of (a, b) for omega_T', omega_R'
        nt, nr = mt.gear_ratio, mr.gear_ratio
        qr1_a = a[1] / nt + a[3] / nr
        qr1_b = b[1] / nt + b[3] / nr
        qr2_a = -a[3] / nr
        qr2_b = -b[3] / nr
        arm_a, arm_b = state_space(r.geometry, r.belts, phi)  # Eq. (6)
        minv = arm_b[0:2, :]
        # arm: q'' = -q_r'' + M^-1 (Q - C q' - K q)
        a[4:6, 4:8] = arm_a[0:2, :]
        a[4] -= qr1_a
        a[5] -= qr2_a
        b[4] -= qr1_b
        b[5] -= qr2_b
        b[4:6, 2:4] += minv
        a[6, 4] = 1.0
        a[7, 5] = 1.0
        if self.has_extra:
            eff = r.effects
            w = 2 * math.pi * eff.extra_mode_hz
            # y'' + 2 zeta w y' + w^2 y = -gain w^2 T''   (T'' = omega_T' / N_T)
            a[8, 8] = -2 * eff.extra_mode_damping * w
            a[8, 9] = -w * w
            a[8] += -eff.extra_mode_gain * w * w * a[1] / nt
            b[8] += -eff.extra_mode_gain * w * w * b[1] / nt
            a[9, 8] = 1.0
        return a, b

    def _augmented(self, i: int) -> np.ndarray:
        """expm([[A, B], [0, 0]] dt) at grid point i (scipy's expm: one, or a stack of them)."""
        a, b = self.continuous(i * PHI_GRID_RAD)
        aug = np.zeros((self.n + 4, self.n + 4))
        aug[: self.n, : self.n] = a
        aug[: self.n, self.n :] = b
        return aug * (self.dt / self.substeps)

    def _fill(self, first: int, last: int) -> None:
        """Discretize the missing grid points of first..last, all in one (stacked) expm."""
        table = self._grid_table
        missing = [i for i in range(first, last + 1) if table.row(i) is None]
        if not missing:
            return
        e = scipy.linalg.expm(np.stack([self._augmented(i) for i in missing]))[:, : self.n]
        for i, ab in zip(missing, e, strict=True):  # rows one by one: the gaps between them stay
            table.fill(i, ab[None])

    def _row(self, i: int) -> int:
        k = self._grid_table.row(i)
        if k is None:
            self._fill(i, i)
            k = self._grid_table.row(i)
            assert k is not None
        return k

    def _discrete(self, phi: float) -> tuple[np.ndarray, np.ndarray]:
        """The discretization at ``phi``: linear interpolation between the two neighbouring grid
        points (the matrices are smooth in phi; the error is of order (0.05 deg)^2, and no
        staircase in phi shows up as a spurious periodicity over stop positions)."""
        near, w = self._interval(phi)
        if w < 1e-9:
            return near[2]
        ab = self._ab  # ab[k] + w (ab[k + 1] - ab[k]), computed in place
        np.multiply(near[3], w, out=ab)
        ab += near[4]
        return self._ab_split

    def _interval(self, phi: float) -> tuple[_Near, float]:
        """The grid interval holding ``phi`` (its first point's rows) and the weight of the next."""
        u = phi / PHI_GRID_RAD
        i = math.floor(u)
        near = self._near
        if near is None or near[0] != i or near[1] != self._grid_table.version:
            near = self._near_rows(i)
        return near, u - i

    def _near_rows(self, i: int) -> _Near:
        """Grid point i's row, split into (Ad, Bd), and its slope to point i + 1, both points
        filled if missing; kept for the next ticks in the same grid interval, and in the table
        for every plant that shares it (``GridTable.nears``: a sweep's moves cross the same
        intervals again and again)."""
        table = self._grid_table
        near = table.nears.get(i)
        if near is None or near[1] != table.version:
            self._row(i)
            self._row(i + 1)  # may grow the table: rows are looked up again below
            k = self._row(i)
            row = table.ab[k]
            near = (i, table.version, (row[:, : self.n], row[:, self.n :]), table.slope_row(k), row)
            table.nears[i] = near
        self._near = near
        return near

    def warm_up(self, r_motor_from: float, r_motor_to: float) -> int:
        """Compute every cached discretization an R move between two angles will use.

        A cache miss costs a matrix exponential (about 1 ms): a real-time runner calls this
        before its loop so that no tick pays for one; a pool's parent calls it so that its workers
        start warm (``cache_snapshot``). Returns the number of grid points.
        """
        lo, hi = sorted((self.robot.phi(r_motor_from), self.robot.phi(r_motor_to)))
        first, last = round(lo / PHI_GRID_RAD) - 1, round(hi / PHI_GRID_RAD) + 1
        self._fill(first, last + 1)
        return last - first + 1

    # --- stepping --------------------------------------------------------------------------
    def step(self, torque_cmd_nm: tuple[float, float] | list[float]) -> None:
        """Advance one period with the commanded motor torques (N m) held."""
        eff = self.robot.effects
        x = self.x
        lim_t, lim_r = self._lim
        tau_t = min(max(float(torque_cmd_nm[0]), -lim_t), lim_t)
        tau_r = min(max(float(torque_cmd_nm[1]), -lim_r), lim_r)
        self.torque_applied = [tau_t, tau_r]
        x1, x2, x3 = x[1:4].tolist()  # plain floats: the same numbers, cheaper arithmetic
        coulomb_t, coulomb_r = self._coulomb
        if coulomb_t:
            tau_t -= coulomb_t * math.tanh(x1 / FRICTION_SMOOTHING_RAD_S)
        if coulomb_r:
            tau_r -= coulomb_r * math.tanh(x3 / FRICTION_SMOOTHING_RAD_S)
        if eff.tooth_strength_nm:
            # Evaluated at the mid-step position: a position-dependent torque held at the
            # step's start would pump energy into a free-running motor.
            counts = (x2 + self._half_dt * x3) * self.robot.counts_per_rad
            tau_r += eff.tooth_strength_nm * math.sin(
                self._two_pi * counts / eff.tooth_period_counts + eff.tooth_phase_rad
            )
        u = self._u
        u[0] = tau_t
        u[1] = tau_r
        phi = _HALF_PI - x2 / self._gear_r  # robot.phi(x[2])
        if self.substeps == 1 and linear_step is not None:
            u[2] = u[3] = 0.0
            # _interval(phi), inline: one call fewer a tick
            g = phi / PHI_GRID_RAD
            i = math.floor(g)
            near = self._near
            if near is None or near[0] != i or near[1] != self._grid_table.version:
                near = self._near_rows(i)
            w = g - i
            out = self._x_next
            linear_step(near[4], near[3], w, w >= 1e-9, x, u, out)
            self.x, self._x_next = out, x
        elif self.substeps == 1:
            u[2] = u[3] = 0.0
            ad, bd = self._discrete(phi)
            self.x = ad @ x + bd @ u
        else:
            ad, bd = self._discrete(phi)
            f1, f2 = eff.arm_coulomb_nm
            kappa = eff.cubic_stiffness
            k1, k2 = self._k[0, 0], self._k[1, 1]
            for _ in range(self.substeps):
                q1d, q2d, q1, q2 = x[4], x[5], x[6], x[7]
                u[2] = -f1 * math.tanh(q1d / FRICTION_SMOOTHING_RAD_S) - kappa * k1 * q1**3
                u[3] = -f2 * math.tanh(q2d / FRICTION_SMOOTHING_RAD_S) - kappa * k2 * q2**3
                x = ad @ x + bd @ u
            self.x = x
        self.ticks += 1
        self.t = self.ticks * self.dt

    # --- sensors ---------------------------------------------------------------------------
    def encoder_counts(self) -> tuple[int, int]:
        """Quantised motor encoders (floor of the angle in counts, plus optional noise)."""
        cpr = self._cpr
        x = self.x
        ct = math.floor(x[0] * cpr)
        cr = math.floor(x[2] * cpr)
        sd = self._encoder_noise
        if sd:
            ct += int(round(self.rng.normal(0.0, sd)))
            cr += int(round(self.rng.normal(0.0, sd)))
        return ct, cr

    @property
    def motor_angles(self) -> tuple[float, float]:
        return float(self.x[0]), float(self.x[2])

    @property
    def motor_speeds(self) -> tuple[float, float]:
        """T and R motor shaft speeds, rad/s."""
        return float(self.x[1]), float(self.x[3])

    def observe(self) -> tuple[float, float, float]:
        """What an end-effector sensor sees now: (theta2 rad, theta_ee rad, laser mm).

        The one probe of the simulated arm, for every runner that records it."""
        return self.observe_channels()[:3]

    def observe_channels(self) -> tuple[float, float, float, float]:
        """``observe()`` and the belt-only laser channel (mm, no noise), for diagnosis.

        The state is read once as plain floats; each figure is the formula of its own method
        (``theta2``, ``theta_ee``, ``laser_belt_mm``, ``laser_rigid_mm``, ``laser_mm``)."""
        x = self.x.tolist()
        y = x[9] if self.has_extra else 0.0
        thee = x[6] + x[7] + y
        belt = thee * self._laser_radius * 1000.0  # _belt_mm(thee)
        mm = belt + self._rigid_mm(x[0], x[2])
        return x[6] + y, thee, self._noisy(mm) if self._laser_noise else mm, belt

    @property
    def phi(self) -> float:
        return self.robot.phi(self.x[2])

    @property
    def theta2(self) -> float:
        y = self.x[9] if self.has_extra else 0.0
        return float(self.x[6] + y)

    @property
    def theta_ee(self) -> float:
        """theta2 + theta_t, the end-effector angle about its static pose (what the laser sees)."""
        y = self.x[9] if self.has_extra else 0.0
        return float(self.x[6] + self.x[7] + y)

    def laser_belt_mm(self) -> float:
        """The belts' share of the laser signal: theta_ee on the laser lever arm, mm."""
        return self._belt_mm(self.theta_ee)

    def _belt_mm(self, theta_ee: float) -> float:
        return theta_ee * self._laser_radius * 1000.0

    def laser_rigid_mm(self) -> float:
        """The motors' share: the rigid end effector's displacement from the laser's reference
        pose along the beam, mm (0 with no reference set).  T: the column turns the tip
        tangentially, r dT / N_T; R: the wrist radius r = 2 L sin(theta_R / N_R) changes radially
        (the belts keep the end effector on the radial line, so R moves it only radially)."""
        return self._rigid_mm(float(self.x[0]), float(self.x[2]))

    def _rigid_mm(self, theta_t: float, theta_r: float) -> float:
        if self._laser_ref is None:
            return 0.0
        tangential = self._laser_radius * (theta_t - self._laser_ref[0]) / self._gear_t
        # robot.wrist_radius(theta_r), its formula with its constant product made once
        radial = self._two_link * math.sin(theta_r / self._gear_r) - self._laser_ref_radius
        return 1000.0 * float(self._cos_beam * tangential + self._sin_beam * radial)

    def laser_mm(self) -> float:
        """End-effector displacement measured by the laser, mm: belts and the motors' tracking
        error (with its noise, if any)."""
        return self._noisy(self.laser_belt_mm() + self.laser_rigid_mm())

    def _noisy(self, mm: float) -> float:
        sd = self.robot.effects.laser_noise_mm
        if sd:
            mm += float(self.rng.normal(0.0, sd))
        return mm
