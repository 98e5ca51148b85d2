"""Controlled stops over the whole standard move (``scara stops``): how long, how close to the
minimum, how costly to plan, and the belt vibration they leave on the simulator.

For each command-shaping method, a stop is requested every ``step_ms`` of the standard move and
planned by the controller itself, a tick at a time as the step runs it (``controller.loop.stop_run_of``:
``advance`` then the commands of that tick and the next); the CPU time of the worst loop tick of
each stop is kept (``process_time``, so other jobs on the machine do not count).  The
duration runs from the last on-schedule tick to rest; its lower bound is the slower axis's own
time-optimal jerk-limited stop from its state there (``controller.stop.stop_time_lower_bound``,
which ignores the path, so a ratio above 1 is partly the price of staying on the path).  A few
instants are also run on the simulator (``scara run --stop-at``) for the residual vibration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from controller.loop import move_limits, plan_move, stop_limits, stop_run_of
from controller.stop import stop_time_lower_bound
from sim_backend.physics.robots import get_robot
from tools.runners.simulated import simulate_move
from tools.runners.standard import standard_targets, stop_positions_counts
from tools.runners.stops import stop_summary
from tools.studies.compare import METHODS, method_config, nominal_schedule

STUDY_METHODS = ("original", "smoother", "zvd+zvd", "jerk", "zvd+zvd_fast")
POSITION = 8  # the test station's stop (the middle of the sweep)
SIM_FRACTIONS = (0.1, 0.3, 0.5, 0.8)  # of the move, for the simulator runs


@dataclass
class MethodStops:
    method: str
    move_s: float
    stops: int
    ratio_median: float  # duration / lower bound
    ratio_p95: float
    ratio_max: float
    reduced_share: float  # repaired: re-planned with the limits scaled below 1
    remainder_share: float  # the move's own remainder was the stop
    peak_accel_ratio: float
    peak_jerk_ratio: float
    plan_ms_median: float  # CPU time of a stop's worst loop tick of planning, ms (median over stops)
    plan_ms_max: float  # ... the worst over every stop
    sim: list[dict]
    failed: int = 0  # stops that failed (Fault.STOP_PLAN in the step: torque off)
    clipped_share: float = 0.0  # stops with a command clipped to the limits (no room to repair)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def sweep(robot_name: str, method: str, step_ms: float, with_sim: bool = True) -> MethodStops:
    robot = get_robot(robot_name)
    schedule = nominal_schedule(robot_name) if METHODS[method][1] != "none" else {}
    cfg, move = method_config(robot, method, schedule)
    start, target = standard_targets(robot, stop_positions_counts(robot)[POSITION], move)
    moves = plan_move(cfg, list(start), target)
    limits = stop_limits(cfg, move_limits(cfg, target))
    n = max(m.ticks for m in moves)
    step = max(1, round(step_ms * 1e-3 / cfg.period_s))
    ratios, plan_ms, acc, jerk, reduced, remainder = [], [], [], [], 0, 0
    failed = clipped = 0
    for k in range(1, n, step):
        run = stop_run_of(cfg, moves, k, n, move_limits(cfg, target))
        worst, m = 0.0, 0
        while not run.failed and (run.ticks is None or m <= run.ticks):
            t0 = time.process_time()  # CPU time: the wall clock here is shared with other jobs
            run.advance()
            run.command(m)
            run.command(m + 1)
            worst = max(worst, time.process_time() - t0)
            m += 1
        plan_ms.append(worst * 1e3)
        if run.failed or run.ticks is None:
            failed += 1
            continue
        lower = max(
            stop_time_lower_bound(*mv.sample(k - 1)[1:], lim.a_max, lim.j_max)
            for mv, lim in zip(moves, limits, strict=True)
        )
        duration = (run.ticks + 1) * cfg.period_s
        if lower > 2 * cfg.period_s:  # a stop of a tick or two is rounding, not a ratio
            ratios.append(duration / lower)
        _, a_peak, j_peak = run.peaks()
        acc.append(a_peak)
        jerk.append(j_peak)
        reduced += run.repairs > 0
        remainder += run.remainder
        clipped += run.clipped_ticks > 0
    sim = []
    if with_sim:
        stop = stop_positions_counts(robot)[POSITION]
        for f in SIM_FRACTIONS:
            at = round(f * n * cfg.period_s, 3)
            rec = simulate_move(robot, "original", stop, move=move, cfg=cfg, stop_at_s=at)
            got = stop_summary(rec, cfg, has_probe=True)
            sim.append(
                {
                    "stop_at_s": at,
                    "duration_s": got["duration_s"],
                    "residual_mm": got["residual_amplitude_mm"],
                }
            )
        own = simulate_move(robot, "original", stop, move=move, cfg=cfg).residual().amplitude_mm
        sim.append({"stop_at_s": None, "duration_s": None, "residual_mm": round(float(own), 4)})
    r = np.asarray(ratios)
    count = len(plan_ms)
    return MethodStops(
        method,
        n * cfg.period_s,
        count,
        float(np.median(r)),
        float(np.percentile(r, 95)),
        float(r.max()),
        reduced / count,
        remainder / count,
        max(acc),
        max(jerk),
        float(np.median(plan_ms)),
        max(plan_ms),
        sim,
        failed,
        clipped / count,
    )
