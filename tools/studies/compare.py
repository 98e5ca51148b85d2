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
from dataclasses import replace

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
from tools.studies.outcome import MoveOutcome, StopRun
from tools.studies.parallel import map_jobs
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


def method_config(
    robot: RobotParams, method: str, schedule: dict
) -> tuple[ccfg.ControllerConfig, StandardMove]:
    preset, shaper, fast = METHODS[method]
    move = FAST_MOVE if fast else STANDARD_MOVE
    d = ccfg.apply_preset(base_config(robot, move), preset)
    if shaper != "none":
        d["shaper"] = {"method": shaper, **schedule}
    return ccfg.from_dict(d), move


def shaper_reach(robot: RobotParams) -> tuple[float, float]:
    """The schedule spans wrist radii 0.25 .. 0.35 m around the test station."""
    return robot.r_motor_rad(0.25), robot.r_motor_rad(0.35)


def evaluate(robot: RobotParams, schedule: dict, method: str, condition: str, stop: int) -> MoveOutcome:
    """One simulated move with ``method``, the plant's belts in ``condition``.

    ``robot`` is the model the shaper is designed from; the plant is that robot with its belt
    stiffness scaled by ``CONDITIONS[condition]``.
    """
    cfg, move = method_config(robot, method, schedule)
    plant_robot = replace(robot, belts=robot.belts.scaled(stiffness=CONDITIONS[condition]))
    rec = simulate_move(plant_robot, "original", stop, move=move, cfg=cfg)
    return MoveOutcome.of(rec, f"{robot.name} {method} {condition} stop {stop}")


@functools.lru_cache(maxsize=8)
def nominal_schedule(robot_name: str) -> dict:
    """The [shaper] schedule of a named robot's own Eq. (5) model (computed once per process)."""
    robot = get_robot(robot_name)
    return mode_schedule(robot.geometry, robot.belts, robot, *shaper_reach(robot))


def _one(job: tuple[str, str, str, int]) -> StopRun:
    robot_name, method, condition, stop = job
    nominal = get_robot(robot_name)
    outcome = evaluate(nominal, nominal_schedule(robot_name), method, condition, stop)
    return StopRun(robot_name, method, condition, stop, outcome)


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


def run_compare(
    robots: tuple[str, ...] = ("robot1", "robot2"),
    positions: int = 16,
    methods: tuple[str, ...] = tuple(METHODS),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    jobs = [
        (r, m, c, s)
        for r in robots
        for m in methods
        for c in CONDITIONS
        for s in stop_positions_counts(get_robot(r), n=positions)
    ]
    rows = map_jobs(_one, jobs, workers, progress)
    doc: dict = {
        "robots": {},
        "positions": positions,
        "conditions": {k: round(math.sqrt(v), 3) for k, v in CONDITIONS.items()},
    }
    for r in robots:
        out: dict = {}
        for m in methods:
            out[m] = {}
            for c in CONDITIONS:
                sel = [x.outcome for x in rows if x.robot == r and x.method == m and x.condition == c]
                out[m][c] = {
                    "amplitude_mm": round(float(np.mean([o.amplitude_mm for o in sel])), 4),
                    "settling_ms": round(float(np.mean([o.settling_s for o in sel])) * 1e3, 1),
                    "completion_s": round(float(np.mean([o.completion_s for o in sel])), 4),
                    "time_to_settled_s": round(float(np.mean([o.time_to_settled_s for o in sel])), 4),
                    "unsettled_runs": sum(1 for o in sel if not o.settled),
                }
        doc["robots"][r] = {"methods": out}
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
