"""The standard move on the simulated robot: plant, simulated link and the lock-step runner."""

from __future__ import annotations

from controller import config as ccfg
from controller.loop import Request
from sim_backend.physics.robots import (
    RobotParams,
)
from tools.backends.registry import open_backend
from tools.runners.lockstep import MoveRecord, run_move_on_link
from tools.runners.standard import STANDARD_MOVE, StandardMove, controller_config, standard_targets


def simulate_move(
    robot: RobotParams,
    preset: str,
    stop_counts: int,
    move: StandardMove = STANDARD_MOVE,
    seed: int = 0,
    cfg: ccfg.ControllerConfig | None = None,
    stop_at_s: float | None = None,
    stop_request: Request = Request.QUICK_STOP,
) -> MoveRecord:
    """The standard move on the simulated robot, through the HAL's simulated link (with
    ``stop_at_s``, stopped by ``stop_request`` that long after its start)."""
    cfg = cfg or controller_config(robot, preset, move)
    start, target = standard_targets(robot, stop_counts, move)
    session = open_backend("sim", robot, cfg, start, seed)
    session.aim_laser(target)
    assert session.plant is not None  # the simulated arm
    rec = run_move_on_link(
        session.link,
        cfg,
        target,
        move.record_s,
        probe=session.plant.observe_channels,
        stop_at_s=stop_at_s,
        stop_request=stop_request,
    )
    rec.phi_rad = robot.phi(target[1])
    return rec
