"""Wiring: a robot's controller configuration, the standard wafer move, and lock-step runs.

The lock-step runner is the thinnest possible owner of the clock: per tick it reads the link,
steps the controller, writes the link and syncs it.  The same ``controller.loop.step`` runs on
the wall clock in the real-time runner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controller import config as ccfg
from controller.loop import AxisFeedback, LoopInputs, Mode, Request, new_state, step
from hal.interface import DriveLink, Feedback
from hal.sim import SimLink
from sim_backend.metrics import Residual, residual
from sim_backend.plant import Plant
from sim_backend.robots import (
    COUNTS_PER_INCH,
    PAPER_POSITION_STEP_IN,
    PAPER_POSITIONS,
    PAPER_SETTLING_THRESHOLD_MM,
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
        ("T", robot.motor_t, -math.pi * robot.motor_t.gear_ratio,
         math.pi * robot.motor_t.gear_ratio),
        ("R", robot.motor_r, robot.r_motor_rad(0.02), robot.r_motor_rad(0.37)),
    ):
        axes[name] = {
            "kp": 0.0, "ki": KI, "kd": 0.0,
            "counts_per_rad": robot.counts_per_rad,
            "torque_per_unit": motor.torque_limit_nm / DAC_FULL_SCALE,
            "output_limit": DAC_FULL_SCALE,
            "integrator_limit": 20000.0,
            "following_error_limit_counts": 3000.0,
            "v_max": move.v_max, "a_max": move.a_max, "j_max": move.j_max,
            "min_rad": lo, "max_rad": hi,
        }
    return {"loop": {"period_s": PERIOD_S, "stale_limit_ticks": 3},
            "smoother": {"enabled": False, "tau_s": ccfg.PAPER_TAU_S,
                         "landing_s": ccfg.PAPER_LANDING_S},
            "axis": axes}


def controller_config(robot: RobotParams, preset: str,
                      move: StandardMove = STANDARD_MOVE) -> ccfg.ControllerConfig:
    return ccfg.from_dict(ccfg.apply_preset(base_config(robot, move), preset))


def stop_positions_counts(robot: RobotParams, n: int = PAPER_POSITIONS,
                          step_in: float = PAPER_POSITION_STEP_IN,
                          center_m: float = SWEEP_CENTER_M) -> list[int]:
    """``n`` R-motor stop counts ``step_in`` inches apart, centred on the test station."""
    step = round(step_in * COUNTS_PER_INCH)
    center = round(robot.r_motor_rad(center_m) * robot.counts_per_rad)
    first = center - (n // 2) * step
    return [first + i * step for i in range(n)]


@dataclass
class MoveRecord:
    """One recorded move: commanded completion tick and the sampled signals."""

    period_s: float
    completion_tick: int  # index into the arrays where the command completed
    move_ticks: int  # commanded duration of the move, ticks
    t_s: np.ndarray
    theta2: np.ndarray
    theta_ee: np.ndarray
    laser_mm: np.ndarray
    cmd_counts: np.ndarray  # R axis
    enc_counts: np.ndarray  # R axis
    torque_cmd: np.ndarray  # R axis, N m
    stop_counts: int
    phi_rad: float
    faults: str = ""
    stats: dict = field(default_factory=dict)

    @property
    def completion_s(self) -> float:
        return self.move_ticks * self.period_s

    def residual(self, threshold_mm: float = PAPER_SETTLING_THRESHOLD_MM) -> Residual:
        return residual(self.laser_mm[self.completion_tick:], self.period_s, threshold_mm)


def loop_inputs(tick: int, fb: Feedback, request: Request | None = None,
                targets: tuple[float, ...] | None = None) -> LoopInputs:
    """The controller's inputs for one tick from the link's feedback (HAL -> controller)."""
    return LoopInputs(
        tick=tick,
        axes=tuple(AxisFeedback(a.position_rad, a.sample_tick, a.enabled, a.fault)
                   for a in fb.axes),
        link_fault=fb.link_fault_detail or (fb.link_fault.name if fb.link_fault else ""),
        request=request, move_targets_rad=targets)


def run_move_on_link(link: DriveLink, cfg: ccfg.ControllerConfig, targets_rad: tuple,
                     record_s: float, probe=None, max_ticks: int = 100000) -> MoveRecord:
    """Enable, command one move, run until ``record_s`` after commanded completion.

    ``probe()`` (optional) returns (theta2, theta_ee, laser_mm) after each sync, for links
    whose plant the runner can see (the simulator and the emulators).
    """
    state = new_state(cfg)
    t = [], [], [], [], [], []
    tick = 0
    request = Request.ENABLE
    targets = None
    completion = None
    move_ticks = 0
    record_ticks = round(record_s / cfg.period_s)
    r_cpr = cfg.axes[1].counts_per_rad
    faults = ""
    while tick < max_ticks:
        fb = link.read(tick)
        inp = loop_inputs(tick, fb, request, targets)
        if request is Request.RESET:
            link.reset()
        out = step(state, inp)
        request, targets = None, None
        if state.mode is Mode.IDLE and completion is None and move_ticks == 0:
            request, targets = Request.MOVE, tuple(targets_rad)
            move_ticks = -1
        if out.move_complete:
            completion = len(t[0]) + 1  # the sample after this tick's sync
            move_ticks = state.last_move_ticks
        link.write(out.torque_nm if link.command_mode == "torque" else out.command_rad,
                   out.drive_enable, out.quick_stop)
        link.sync()
        if probe is not None:
            th2, thee, mm = probe()
        else:
            th2 = thee = mm = float("nan")
        t[0].append(th2)
        t[1].append(thee)
        t[2].append(mm)
        t[3].append(out.command_rad[1] * r_cpr)
        t[4].append(fb.axes[1].counts)
        t[5].append(out.torque_nm[1])
        tick += 1
        if state.mode is Mode.FAULT:
            faults = state.latch.first.describe() if state.latch.first else "fault"
            break
        if completion is not None and len(t[0]) >= completion + record_ticks:
            break
    if completion is None:
        completion = len(t[0])
    arr = [np.asarray(x, dtype=float) for x in t]
    n = arr[0].size
    t_s = (np.arange(n) + 1 - completion) * cfg.period_s
    return MoveRecord(period_s=cfg.period_s, completion_tick=min(completion, n - 1),
                      move_ticks=move_ticks, t_s=t_s, theta2=arr[0], theta_ee=arr[1],
                      laser_mm=arr[2], cmd_counts=arr[3], enc_counts=arr[4], torque_cmd=arr[5],
                      stop_counts=round(targets_rad[1] * r_cpr), phi_rad=float("nan"),
                      faults=faults, stats=link.stats().as_dict())


def standard_targets(robot: RobotParams, stop_counts: int, move: StandardMove = STANDARD_MOVE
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


def simulate_move(robot: RobotParams, preset: str, stop_counts: int,
                  move: StandardMove = STANDARD_MOVE, seed: int = 0,
                  cfg: ccfg.ControllerConfig | None = None) -> MoveRecord:
    """The standard move on the simulated robot, through the HAL's simulated link."""
    cfg = cfg or controller_config(robot, preset, move)
    plant = Plant(robot, dt=cfg.period_s, seed=seed)
    start, target = standard_targets(robot, stop_counts, move)
    plant.set_motor_positions(*start)
    link = SimLink(plant)

    def probe():
        return plant.theta2, plant.theta_ee, plant.laser_mm()

    rec = run_move_on_link(link, cfg, target, move.record_s, probe=probe)
    rec.phi_rad = robot.phi(target[1])
    return rec
