"""A robot's controller configuration and the standard wafer move (calibrated: docs/calibration.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller import config as ccfg
from sim_backend.physics.robots import (
    COUNTS_PER_INCH,
    PAPER_POSITION_STEP_IN,
    PAPER_POSITIONS,
    SWEEP_CENTER_M,
    RobotParams,
)

PERIOD_S = 1e-3


DAC_FULL_SCALE = 32767.0  # 16-bit amplifier command


@dataclass(frozen=True)
class StandardMove:
    """The typical wafer-handling move (calibrated; docs/calibration.md).

    T rotates the column by ``t_deg`` while R extends the wrist from ``r_start_m`` to the
    station (and by the same R stroke to the other stops of a sweep); both finish together.
    Limits are at the motor shafts.
    """

    t_deg: float = 180.0
    r_start_m: float = 0.10
    v_max: float = 200.0  # rad/s
    a_max: float = 2500.0  # rad/s^2
    j_max: float = 50000.0  # rad/s^3
    record_s: float = 1.5  # recorded after commanded completion


STANDARD_MOVE = StandardMove()


KI = 1.0  # the paper keeps Ki unchanged and does not give it (calibrated, docs)


def base_config(robot: RobotParams, move: StandardMove = STANDARD_MOVE) -> dict:
    """The controller configuration mapping for ``robot`` (before a preset is applied)."""
    axes = {}
    for name, motor, lo, hi in (
        ("T", robot.motor_t, -math.pi * robot.motor_t.gear_ratio, math.pi * robot.motor_t.gear_ratio),
        ("R", robot.motor_r, robot.r_motor_rad(0.02), robot.r_motor_rad(0.37)),
    ):
        axes[name] = {
            "kp": 0.0,
            "ki": KI,
            "kd": 0.0,
            "counts_per_rad": robot.counts_per_rad,
            "torque_per_unit": motor.torque_limit_nm / DAC_FULL_SCALE,
            "output_limit": DAC_FULL_SCALE,
            "integrator_limit": 20000.0,
            "following_error_limit_counts": 3000.0,
            "v_max": move.v_max,
            "a_max": move.a_max,
            "j_max": move.j_max,
            "min_rad": lo,
            "max_rad": hi,
        }
    return {
        "loop": {"period_s": PERIOD_S, "stale_limit_ticks": 3},
        "smoother": {"enabled": False, "tau_s": ccfg.PAPER_TAU_S, "landing_s": ccfg.PAPER_LANDING_S},
        "axis": axes,
    }


def controller_config(
    robot: RobotParams, preset: str, move: StandardMove = STANDARD_MOVE
) -> ccfg.ControllerConfig:
    return ccfg.from_dict(ccfg.apply_preset(base_config(robot, move), preset))


def stop_positions_counts(
    robot: RobotParams,
    n: int = PAPER_POSITIONS,
    step_in: float = PAPER_POSITION_STEP_IN,
    center_m: float = SWEEP_CENTER_M,
) -> list[int]:
    """``n`` R-motor stop counts ``step_in`` inches apart, centred on the test station."""
    step = round(step_in * COUNTS_PER_INCH)
    center = round(robot.r_motor_rad(center_m) * robot.counts_per_rad)
    first = center - (n // 2) * step
    return [first + i * step for i in range(n)]


def standard_targets(
    robot: RobotParams, stop_counts: int, move: StandardMove = STANDARD_MOVE
) -> tuple[tuple[float, float], tuple[float, float]]:
    """(start, target) motor angles of the standard move ending at R count ``stop_counts``.

    The same commanded move for every destination: the R stroke (in motor angle) is the one
    from ``r_start_m`` to the test station, so a sweep of stops shifts the whole move and the
    stops differ only in where they end (the measurement format's "same commanded move ending
    at different destinations").
    """
    stroke = robot.r_motor_rad(SWEEP_CENTER_M) - robot.r_motor_rad(move.r_start_m)
    r_target = stop_counts / robot.counts_per_rad
    start = (0.0, r_target - stroke)
    target = (math.radians(move.t_deg) * robot.motor_t.gear_ratio, r_target)
    return start, target
