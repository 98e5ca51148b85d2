"""Beyond the paper: every command-shaping method on the simulated robots, judged on time-to-settled.

Each method runs the standard move to the 16 positions, on the nominal robot and on robots whose
belt modes are 20 % lower or higher (stiffness x0.64 and x1.44: a wafer, a worn or a new belt)
while the shaper is still designed from the nominal model.  Time-to-settled = commanded
completion + settling (the time from the start of the move until the end-effector stays within
the paper's 0.12 mm).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from controller import config as ccfg
from controller.trajectory import AxisLimits, plan_synchronized
from sim_backend.physics.arm import ArmGeometry, BeltParams, modes
from sim_backend.physics.ratings import rated_limits
from sim_backend.physics.robots import PAPER_WAFERS_PER_HOUR, RobotParams, get_robot
from tools.runners.simulated import simulate_move
from tools.runners.standard import (
    STANDARD_MOVE,
    StandardMove,
    base_config,
    standard_targets,
    stop_positions_counts,
)
from tools.studies.kernel import Kernel, kernel_bands, mode_weights, robust_kernel
from tools.studies.outcome import MoveOutcome, StopRun
from tools.studies.parallel import map_jobs, warm_plants
from tools.studies.table2 import MOVES_PER_WAFER

#: Conditions: belt stiffness factor (mode frequencies scale as its square root).
CONDITIONS = {"nominal": 1.0, "minus20": 0.8**2, "plus20": 1.2**2}

#: The move with the limits raised where vibration no longer limits them (docs/shaping.md):
#: 1.5x the velocity (2865 rpm at the motor), 2x the acceleration; the peak torque this needs
#: is J a = 6.7e-5 x 5000 = 0.34 N m against the amplifier's 3.2 N m.
FAST_MOVE = replace(STANDARD_MOVE, v_max=300.0, a_max=5000.0, j_max=100000.0)

#: method name -> (preset base, shaper method, use the fast move)
METHODS: dict[str, tuple[str, str, bool]] = {
    "original": ("original", "none", False),
    "smoother": ("smoother", "none", False),
    "zv": ("original", "zv", False),
    "zvd": ("original", "zvd", False),
    "ei": ("original", "ei", False),
    "zvd+zvd": ("original", "zvd+zvd", False),
    "mzv+mzv": ("original", "mzv+mzv", False),
    "ei+ei": ("original", "ei+ei", False),
    "ei2+ei2": ("original", "ei2+ei2", False),
    "jerk": ("original", "jerk", False),
    "original_fast": ("original", "none", True),
    "zvd+zvd_fast": ("original", "zvd+zvd", True),
    "ei+ei_fast": ("original", "ei+ei", True),
}


def mode_schedule(
    geometry: ArmGeometry,
    belts: BeltParams,
    robot: RobotParams,
    r_from_rad: float,
    r_to_rad: float,
    points: int = 9,
) -> dict:
    """The [shaper] schedule: Eq. (5)'s modes at ``points`` R angles across [r_from, r_to]."""
    rs = np.linspace(r_from_rad, r_to_rad, points)
    cols: dict[str, list[float]] = {
        "schedule_r_rad": [],
        "schedule_f1_hz": [],
        "schedule_z1": [],
        "schedule_f2_hz": [],
        "schedule_z2": [],
    }
    for r in rs:
        m = modes(geometry, belts, robot.phi(float(r)))
        cols["schedule_r_rad"].append(float(r))
        cols["schedule_f1_hz"].append(m[0].frequency_hz)
        cols["schedule_z1"].append(m[0].damping_ratio)
        cols["schedule_f2_hz"].append(m[1].frequency_hz)
        cols["schedule_z2"].append(m[1].damping_ratio)
    return cols


#: The rated method's search: v the rated speed and a the rated acceleration of each axis, the
#: jerk phase the rated 1 ms (the standard move is velocity-bound at the ratings: every ms the
#: command spends below them costs a ms), shaped by the robust kernel (tools/studies/kernel.py)
#: of each of these durations (ms).  The kernel's residual falls as it lengthens: the search
#: bisects for the shortest within the residual target.
RATED_KERNEL_MS = (95, 100, 105, 110, 115, 120, 125, 130, 140)
RATED_PREFIX = "rated"

#: Issue 17's targets for the rated method, on each robot.
TARGET_LIMIT_RATIO = 1.2  # worst-case time-to-settled at most this x physical_limit_s
TARGET_REDUCTION_PERCENT = 35.0  # and at least this much shorter than the original's worst case
TARGET_RESIDUAL_MM = 0.05  # residual (peak to peak) in every condition


@dataclass(frozen=True)
class RatedMove:
    """A move within the ratings: v rated, a = ``a_fraction`` x the rated acceleration of each
    axis, j = a / ``jerk_s``, shaped by ``shaper``, with acceleration and ripple feed-forward."""

    a_fraction: float
    jerk_s: float
    shaper: str
    #: which feed-forwards run (``FEEDFORWARDS``; the others only for the floor study)
    feedforward: str = "inertia+ripple"

    @property
    def name(self) -> str:
        ff = "" if self.feedforward == FEEDFORWARDS[-1] else f" ff:{self.feedforward}"
        return f"{RATED_PREFIX} {self.shaper} a{self.a_fraction:g} j{self.jerk_s * 1e3:g}ms{ff}"

    @classmethod
    def parse(cls, name: str) -> RatedMove:
        _, shaper, a, j, *ff = name.split()
        return cls(float(a[1:]), float(j[1:-2]) * 1e-3, shaper, ff[0][3:] if ff else FEEDFORWARDS[-1])


#: The feed-forward variants: none (the paper's card), the commanded acceleration's torque, and
#: that plus the R motor's tooth ripple.
FEEDFORWARDS = ("none", "inertia", "inertia+ripple")


def rated_config(
    robot: RobotParams, spec: RatedMove, schedule: dict
) -> tuple[ccfg.ControllerConfig, StandardMove]:
    """``_rated_config``; a table's configuration is built once per process (reading a table
    integrates every entry), always with the robot's nominal schedule (the fallback kernel's)."""
    if spec.shaper == TABLE_SHAPER:
        return _table_config(robot, spec)
    return _rated_config(robot, spec, schedule)


@functools.lru_cache(maxsize=8)
def _table_config(robot: RobotParams, spec: RatedMove) -> tuple[ccfg.ControllerConfig, StandardMove]:
    return _rated_config(robot, spec, nominal_schedule(robot.name))


def _rated_config(
    robot: RobotParams, spec: RatedMove, schedule: dict
) -> tuple[ccfg.ControllerConfig, StandardMove]:
    """The controller for ``spec``: the original gains, per-axis rated limits scaled by the spec,
    feed-forward of the commanded acceleration (the motor inertia the plant has: on a cell, the
    identified one) and of the R motor's tooth ripple (the robot description's: perfect
    identification is assumed, its error is not modelled)."""
    lims = rated_axis_limits(robot)
    slowest = min(lims, key=lambda x: x.a_max)
    move = replace(
        STANDARD_MOVE,
        v_max=slowest.v_max,
        a_max=slowest.a_max * spec.a_fraction,
        j_max=slowest.a_max * spec.a_fraction / spec.jerk_s,
    )
    d = ccfg.apply_preset(base_config(robot, move), "original")
    for name, lim, motor in zip(("T", "R"), lims, (robot.motor_t, robot.motor_r), strict=True):
        a = lim.a_max * spec.a_fraction
        d["axis"][name].update(v_max=lim.v_max, a_max=a, j_max=a / spec.jerk_s)
        if spec.feedforward != "none":
            d["axis"][name]["ff_inertia_kgm2"] = motor.inertia
    eff = robot.effects
    if eff.tooth_strength_nm and spec.feedforward == "inertia+ripple":
        d["axis"]["R"].update(
            ripple_ff_nm=eff.tooth_strength_nm,
            ripple_period_counts=eff.tooth_period_counts,
            ripple_phase_rad=eff.tooth_phase_rad,
        )
    if spec.shaper == TABLE_SHAPER:
        from tools.studies.robust_bound import robot_table, table_shaper

        doc = robot_table(robot.name)
        if doc is None:
            raise ValueError(f"{robot.name} has no command table ({TABLE_SHAPER!r} shaper)")
        k = rated_kernel(robot.name, TABLE_FALLBACK_KERNEL_MS * 1e-3)
        d["shaper"] = {**schedule, **table_shaper(doc, (k.times_s, k.amplitudes))}
    elif spec.shaper.startswith(KERNEL_PREFIX):
        k = rated_kernel_of(robot.name, spec)
        d["shaper"] = {
            "method": "kernel",
            **schedule,
            "kernel_times_s": list(k.times_s),
            "kernel_amplitudes": list(k.amplitudes),
        }
    else:
        d["shaper"] = {"method": spec.shaper, **schedule}
    return ccfg.from_dict(d), move


#: A rated move's shaper ``kernelD``: the robust kernel (tools/studies/kernel.py) of D ms.
KERNEL_PREFIX = "kernel"
#: A rated move's shaper "table": the robot's command table (``robust_bound.robot_table``, one
#: designed command per destination, the controller's "table" shaper), the kernel of
#: ``TABLE_FALLBACK_KERNEL_MS`` for a destination it has no entry for.
TABLE_SHAPER = "table"
TABLE_FALLBACK_KERNEL_MS = 125


@functools.lru_cache(maxsize=32)
def rated_kernel(robot_name: str, duration_s: float, signed: bool = False) -> Kernel:
    """The robust kernel of ``duration_s`` for the standard move on ``robot_name``'s nominal model:
    its destinations' modes over the schedule and its start's modes decayed over the move at the
    ratings, +-20 %, weighted by each mode's share of the unshaped residual (``signed``: with
    negative lobes, ``robust_kernel``'s study)."""
    robot = get_robot(robot_name)
    start, _ = standard_targets(robot, stop_positions_counts(robot)[0], STANDARD_MOVE)
    cruise = physical_limit_s(robot) or 0.0  # without Ruckig: no decay credited to the start
    bands = kernel_bands(robot, nominal_schedule(robot_name), start[1], cruise, mode_weights(robot_name))
    return robust_kernel(bands, duration_s, signed=signed)


def rated_kernel_of(robot_name: str, spec: RatedMove) -> Kernel:
    """The kernel of a rated move whose shaper is ``kernelD`` (D in ms)."""
    return rated_kernel(robot_name, float(spec.shaper[len(KERNEL_PREFIX) :]) * 1e-3)


def method_config(
    robot: RobotParams, method: str, schedule: dict
) -> tuple[ccfg.ControllerConfig, StandardMove]:
    if method.startswith(RATED_PREFIX + " "):
        return rated_config(robot, RatedMove.parse(method), schedule)
    preset, shaper, fast = METHODS[method]
    move = FAST_MOVE if fast else STANDARD_MOVE
    d = ccfg.apply_preset(base_config(robot, move), preset)
    if shaper != "none":
        d["shaper"] = {"method": shaper, **schedule}
    return ccfg.from_dict(d), move


def shaper_reach(robot: RobotParams) -> tuple[float, float]:
    """The schedule spans wrist radii 0.25 .. 0.35 m around the test station."""
    return robot.r_motor_rad(0.25), robot.r_motor_rad(0.35)


def evaluate(
    robot: RobotParams,
    schedule: dict,
    method: str,
    condition: str,
    stop: int,
    config: tuple[ccfg.ControllerConfig, StandardMove] | None = None,
) -> MoveOutcome:
    """One simulated move with ``method``, the plant's belts in ``condition``.

    ``robot`` is the model the shaper is designed from; the plant is that robot with its belt
    stiffness scaled by ``CONDITIONS[condition]``.  ``config``: ``method_config``'s answer, if
    the caller has it.
    """
    cfg, move = config or method_config(robot, method, schedule)
    plant_robot = replace(robot, belts=robot.belts.scaled(stiffness=CONDITIONS[condition]))
    rec = simulate_move(plant_robot, "original", stop, move=move, cfg=cfg)
    return MoveOutcome.of(rec, f"{robot.name} {method} {condition} stop {stop}")


@functools.lru_cache(maxsize=8)
def nominal_schedule(robot_name: str) -> dict:
    """The [shaper] schedule of a named robot's own Eq. (5) model (computed once per process)."""
    robot = get_robot(robot_name)
    return mode_schedule(robot.geometry, robot.belts, robot, *shaper_reach(robot))


@functools.lru_cache(maxsize=64)
def _job_config(robot_name: str, method: str) -> tuple[ccfg.ControllerConfig, StandardMove]:
    """``method_config`` on a named robot's nominal model and schedule, once per process: every
    job of a sweep with the same robot and method runs the same (immutable) configuration."""
    return method_config(get_robot(robot_name), method, nominal_schedule(robot_name))


def _warm(jobs: list[tuple[str, str, str, int]]) -> None:
    """Fill this process's discretization tables for every plant (robot and belt condition) and R
    stroke of ``jobs`` before the pool starts: the workers then start with them (``map_jobs``)
    instead of each computing the same matrix exponentials for each condition."""
    moves = {}
    for robot_name, method, condition, stop in jobs:
        robot = get_robot(robot_name)
        _, move = _job_config(robot_name, method)
        plant_robot = replace(robot, belts=robot.belts.scaled(stiffness=CONDITIONS[condition]))
        start, target = standard_targets(robot, stop, move)
        moves[(plant_robot, start[1], target[1])] = None
    warm_plants(moves)


def _one(job: tuple[str, str, str, int]) -> StopRun:
    robot_name, method, condition, stop = job
    nominal = get_robot(robot_name)
    config = _job_config(robot_name, method)
    outcome = evaluate(nominal, nominal_schedule(robot_name), method, condition, stop, config)
    return StopRun(robot_name, method, condition, stop, outcome)


Job = tuple[str, str, str, int]


def map_runs(
    jobs: list[Job],
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    runs: dict[Job, StopRun] | None = None,
) -> list[StopRun]:
    """``_one`` of every job (``map_jobs``), the jobs already in ``runs`` taken from it, not
    run again; every run is kept in ``runs``.  A job (robot, method, condition, stop) names the
    whole move: ``_job_config`` builds the same configuration from its robot and method in every
    process, and a simulated move is deterministic, so a kept run is the run it would repeat
    (``--choose`` runs its stops again in the sweep, ``--floor`` the chosen move's)."""
    if runs is None:
        runs = {}
    todo = list(dict.fromkeys(j for j in jobs if j not in runs))
    if todo:
        _warm(todo)
        runs.update(zip(todo, map_jobs(_one, todo, workers, progress), strict=True))
    return [runs[j] for j in jobs]


def ruckig_time(
    start: tuple[float, float], target: tuple[float, float], limits: list[AxisLimits]
) -> float | None:
    """Time-optimal, time-synchronised rest-to-rest duration under per-axis limits (PyPI ruckig);
    None when the ruckig extra is not installed."""
    try:
        from ruckig import InputParameter, Ruckig, Trajectory
    except ImportError:
        return None
    n = len(limits)
    inp = InputParameter(n)
    inp.current_position = list(start)
    inp.current_velocity = [0.0] * n
    inp.current_acceleration = [0.0] * n
    inp.target_position = list(target)
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = [lim.v_max for lim in limits]
    inp.max_acceleration = [lim.a_max for lim in limits]
    inp.max_jerk = [lim.j_max for lim in limits]
    traj = Trajectory(n)
    Ruckig(n).calculate(inp, traj)
    return float(traj.duration)


def ruckig_duration(robot: RobotParams, move: StandardMove = STANDARD_MOVE) -> float | None:
    """Time-optimal duration of the same two-axis move under the same limits (PyPI ruckig)."""
    start, target = standard_targets(robot, stop_positions_counts(robot)[0], move)
    return ruckig_time(start, target, [AxisLimits(move.v_max, move.a_max, move.j_max)] * 2)


def rated_axis_limits(robot: RobotParams) -> list[AxisLimits]:
    """The (T, R) limits at the robot's ratings (sim_backend/physics/ratings.py)."""
    return [AxisLimits(x.v_max, x.a_max, x.j_max) for x in rated_limits(robot)]


def physical_limit_s(robot: RobotParams, move: StandardMove = STANDARD_MOVE) -> float | None:
    """The standard move's time-optimal jerk-limited duration at the ratings (Ruckig)."""
    start, target = standard_targets(robot, stop_positions_counts(robot)[0], move)
    return ruckig_time(start, target, rated_axis_limits(robot))


def ratings_doc(robot: RobotParams) -> dict:
    """The ratings and the limits they map to, per axis, for the JSON."""
    out = {}
    for name, x in zip(("T", "R"), rated_limits(robot), strict=True):
        out[name] = {
            "v_max_rad_s": round(x.v_max, 3),
            "a_max_rad_s2": round(x.a_max, 1),
            "j_max_rad_s3": round(x.j_max, 0),
            "torque_available_nm": round(x.torque_available_nm, 4),
            "inertia_worst_kgm2": float(f"{x.inertia_worst:.5g}"),
            "phi_worst_deg": round(math.degrees(x.phi_worst_rad), 2),
        }
    return out


def unshaped_duration(robot: RobotParams, move: StandardMove = STANDARD_MOVE) -> float:
    stop = stop_positions_counts(robot)[0]
    start, target = standard_targets(robot, stop, move)
    lim = [AxisLimits(move.v_max, move.a_max, move.j_max)] * 2
    return max(p.duration for p in plan_synchronized(list(start), target, lim))


def rated_candidates(robot_name: str) -> list[RatedMove]:
    """The rated moves the search may choose, the shortest kernel first (the same on every robot:
    the kernels themselves are designed from each robot's modes)."""
    return [RatedMove(1.0, 0.001, f"{KERNEL_PREFIX}{d:g}") for d in RATED_KERNEL_MS]


def _spread_stops(robot_name: str, positions: int) -> list[int]:
    """``positions`` stops spread over the robot's sweep, its ends first."""
    all_stops = stop_positions_counts(get_robot(robot_name))
    idx = sorted({round(i * (len(all_stops) - 1) / max(positions - 1, 1)) for i in range(positions)})
    return [all_stops[i] for i in idx]


def _worst(rows: list, method: str) -> dict:
    """Worst time-to-settled and residual of ``method``'s runs among ``rows``."""
    sel = [x.outcome for x in rows if x.method == method]
    return {
        "worst_time_to_settled_s": round(max(o.time_to_settled_s for o in sel), 4),
        "worst_amplitude_mm": round(max(o.amplitude_mm for o in sel), 4),
        "unsettled_runs": sum(1 for o in sel if not o.settled),
        "shaper_fallback_runs": sum(1 for o in sel if o.shaper_note),
    }


def has_table(robot_name: str) -> bool:
    """Whether ``robot_name`` has a command table (``robust_bound.robot_table``)."""
    from tools.studies.robust_bound import robot_table

    return robot_table(robot_name) is not None


def choose_rated(
    robot_name: str,
    positions: int = 2,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    runs: dict[Job, StopRun] | None = None,
) -> tuple[RatedMove, list[dict]]:
    """The robot's command table (``TABLE_SHAPER``) if it has one and its worst residual over the
    three belt conditions and ``positions`` stops is within ``TARGET_RESIDUAL_MM``; else
    the rated move with the shortest kernel whose worst residual over the three belt conditions
    and ``positions`` stops spread over the sweep (its ends first) is within ``TARGET_RESIDUAL_MM``,
    found by bisection over ``rated_candidates`` (the residual falls as the kernel lengthens, so a
    candidate is run only where the bisection asks: ceil(log2(n + 1)) of n); if none is within,
    the quietest run.  Returns the choice and the figures of every candidate run (each move
    kept in ``runs``, ``map_runs``)."""
    stops = _spread_stops(robot_name, positions)
    cands = rated_candidates(robot_name)
    table: list[dict] = []

    def run(c: RatedMove) -> dict:
        # the table read or the kernel designed before the pool forks: map_runs' _warm builds
        # every job's configuration (_job_config) in this process, and its workers share it
        jobs = [(robot_name, c.name, cond, s) for cond in CONDITIONS for s in stops]
        row = {"method": c.name, **_worst(map_runs(jobs, workers, progress, runs), c.name)}
        table.append(row)
        return row

    def within(r: dict) -> bool:
        return r["worst_amplitude_mm"] <= TARGET_RESIDUAL_MM and not r["unsettled_runs"]

    lo, hi, found = 0, len(cands) - 1, None
    if has_table(robot_name):  # the table first: its moves are the shortest
        row = run(RatedMove(1.0, 0.001, TABLE_SHAPER))
        if within(row):
            found, hi = row, -1
    while lo <= hi:
        mid = (lo + hi) // 2
        row = run(cands[mid])
        if within(row):
            found, hi = row, mid - 1
        else:
            lo = mid + 1
    best = found or min(table, key=lambda r: (r["worst_amplitude_mm"], r["worst_time_to_settled_s"]))
    order = [RatedMove(1.0, 0.001, TABLE_SHAPER).name] + [c.name for c in cands]
    table.sort(key=lambda r: order.index(r["method"]))
    return RatedMove.parse(best["method"]), table


def feedforward_floor(
    robot_name: str,
    spec: RatedMove,
    positions: int = 4,
    workers: int | None = None,
    runs: dict[Job, StopRun] | None = None,
) -> list[dict]:
    """The floor the feed-forwards lower: ``spec`` without feed-forward, with the acceleration's,
    and with the ripple's too, on ``positions`` stops and the three belt conditions (worst case
    of each: time-to-settled and residual; moves already in ``runs`` not run again)."""
    stops = _spread_stops(robot_name, positions)
    variants = [replace(spec, feedforward=ff) for ff in FEEDFORWARDS]
    jobs = [(robot_name, v.name, c, s) for v in variants for c in CONDITIONS for s in stops]
    rows = map_runs(jobs, workers, None, runs)
    out = []
    for v in variants:
        w = _worst(rows, v.name)
        out.append(
            {
                "feedforward": v.feedforward,
                "worst_time_to_settled_s": w["worst_time_to_settled_s"],
                "worst_amplitude_mm": w["worst_amplitude_mm"],
                "positions": len(stops),
            }
        )
    return out


def run_compare(
    robots: tuple[str, ...] = ("robot1", "robot2"),
    positions: int = 16,
    methods: tuple[str, ...] = tuple(METHODS),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    choose: bool = False,
    choose_positions: int = 2,
    floor: bool = False,
) -> dict:
    """Every method of ``methods`` on ``robots``; with ``choose``, also the rated move chosen by
    ``choose_rated`` on ``choose_positions`` stops, then run like the others (method ``rated``),
    and with ``floor`` too, the chosen move's floor without and with its feed-forwards."""
    chosen: dict[str, RatedMove] = {}
    searches: dict[str, list[dict]] = {}
    runs: dict[Job, StopRun] = {}  # every move run, by job: none is run twice (``map_runs``)
    if choose:
        for r in robots:
            chosen[r], searches[r] = choose_rated(r, choose_positions, workers, runs=runs)
    jobs = [
        (r, m, c, s)
        for r in robots
        for m in (*methods, *([chosen[r].name] if r in chosen else []))
        for c in CONDITIONS
        for s in stop_positions_counts(get_robot(r), n=positions)
    ]
    rows = map_runs(jobs, workers, progress, runs)
    rows = [replace(x, method="rated") if x.method.startswith(RATED_PREFIX + " ") else x for x in rows]
    doc: dict = {
        "robots": {},
        "positions": positions,
        "conditions": {k: round(math.sqrt(v), 3) for k, v in CONDITIONS.items()},
    }
    for r in robots:
        out: dict = {}
        for m in (*methods, *(["rated"] if r in chosen else [])):
            out[m] = {}
            for c in CONDITIONS:
                sel = [x.outcome for x in rows if x.robot == r and x.method == m and x.condition == c]
                out[m][c] = {
                    "amplitude_mm": round(float(np.mean([o.amplitude_mm for o in sel])), 4),
                    "max_amplitude_mm": round(float(np.max([o.amplitude_mm for o in sel])), 4),
                    "settling_ms": round(float(np.mean([o.settling_s for o in sel])) * 1e3, 1),
                    "completion_s": round(float(np.mean([o.completion_s for o in sel])), 4),
                    "time_to_settled_s": round(float(np.mean([o.time_to_settled_s for o in sel])), 4),
                    "unsettled_runs": sum(1 for o in sel if not o.settled),
                    # moves the configured shaper did not play (a table's destination with no entry)
                    "shaper_fallback_runs": sum(1 for o in sel if o.shaper_note),
                }
        doc["robots"][r] = {"methods": out}
        if r in chosen:
            doc["robots"][r]["rated_choice"] = {
                "method": chosen[r].name,
                "a_fraction": chosen[r].a_fraction,
                "jerk_s": chosen[r].jerk_s,
                "shaper": chosen[r].shaper,
                "search_positions": choose_positions,
                "candidates": searches[r],
            }
            if floor:
                doc["robots"][r]["feedforward_floor"] = feedforward_floor(
                    r, chosen[r], workers=workers, runs=runs
                )
    first = robots[0]
    doc["methods"] = doc["robots"][first]["methods"]
    robot = get_robot(first)
    doc["unshaped_duration_s"] = round(unshaped_duration(robot), 5)
    rk = ruckig_duration(robot)
    doc["ruckig_duration_s"] = None if rk is None else round(rk, 5)
    doc["unshaped_fast_duration_s"] = round(unshaped_duration(robot, FAST_MOVE), 5)
    rkf = ruckig_duration(robot, FAST_MOVE)
    doc["ruckig_fast_duration_s"] = None if rkf is None else round(rkf, 5)
    for r in robots:
        pl = physical_limit_s(get_robot(r))
        doc["robots"][r]["physical_limit_s"] = None if pl is None else round(pl, 5)
        doc["robots"][r]["ratings"] = ratings_doc(get_robot(r))
    doc["physical_limit_s"] = doc["robots"][first]["physical_limit_s"]
    for r in robots:
        doc["robots"][r]["summary"] = summarize(doc["robots"][r]["methods"])
        if r in chosen:
            doc["robots"][r]["targets"] = targets(doc["robots"][r])
    return doc


def summarize(methods: dict) -> dict:
    """Reductions against ``original`` and the best method by nominal time-to-settled."""
    base = methods["original"]
    out = {}
    for m, cond in methods.items():
        out[m] = {
            f"amplitude_reduction_{c}_percent": round(
                100 * (1 - cond[c]["amplitude_mm"] / base[c]["amplitude_mm"]), 1
            )
            for c in CONDITIONS
        }
        out[m]["time_to_settled_reduction_percent"] = round(
            100 * (1 - cond["nominal"]["time_to_settled_s"] / base["nominal"]["time_to_settled_s"]), 1
        )
        worst = max(cond[c]["time_to_settled_s"] for c in CONDITIONS)
        out[m]["worst_time_to_settled_s"] = round(worst, 4)
        cycle_s = 3600.0 / PAPER_WAFERS_PER_HOUR
        delta = cond["nominal"]["time_to_settled_s"] - base["nominal"]["time_to_settled_s"]
        out[m]["wafers_per_hour_at_120"] = round(3600.0 / (cycle_s + MOVES_PER_WAFER * delta), 2)
    best = min(methods, key=lambda m: max(methods[m][c]["time_to_settled_s"] for c in CONDITIONS))
    out["best"] = best
    return out


def targets(robot_doc: dict) -> dict:
    """The rated method's figures against the targets, each with ``met``.  The residual is read
    as the table reads it (the mean over positions, worst condition) and at the worst position."""
    methods, summ = robot_doc["methods"], robot_doc["summary"]
    worst = summ["rated"]["worst_time_to_settled_s"]
    base = summ["original"]["worst_time_to_settled_s"]
    pl = robot_doc["physical_limit_s"]
    ratio = None if pl is None else round(worst / pl, 4)
    reduction = round(100 * (1 - worst / base), 1)
    # the table's residual (the mean over positions, per condition) and the worst position's
    residual = max(methods["rated"][c]["amplitude_mm"] for c in CONDITIONS)
    residual_worst = max(methods["rated"][c]["max_amplitude_mm"] for c in CONDITIONS)
    return {
        "worst_over_physical_limit": ratio,
        "worst_over_physical_limit_met": ratio is not None and ratio <= TARGET_LIMIT_RATIO,
        "reduction_vs_original_worst_percent": reduction,
        "reduction_met": reduction >= TARGET_REDUCTION_PERCENT,
        "max_residual_mm": residual,
        "residual_met": residual <= TARGET_RESIDUAL_MM,
        "worst_position_residual_mm": residual_worst,
        "worst_position_residual_met": residual_worst <= TARGET_RESIDUAL_MM,
    }
