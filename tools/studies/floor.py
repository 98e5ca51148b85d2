"""The residual floor of the "table" shaper, each effect switched off in turn (issue 17, section 2).

The command table's LP bound on Robot2 is 0.0054 mm, yet the simulated robot plays up to
0.09 mm.  This study plays the robot's shipped table (``compare``'s rated "table" move: the
original gains, feed-forward of the acceleration and of the tooth ripple) on the given stops in
the nominal, -20 % and +20 % belt conditions, once as shipped and once with each effect beyond
the linear closed-loop model off:

- ``encoder``: the simulated encoders unquantised (the angle in counts as a float, not its floor);
  ``encoder-T``, ``encoder-R``: one axis's only; ``encoder-move``, ``encoder-hold``: both, until
  the move's completion or from it on (the completion tick of the same move as shipped);
  ``encoder-x4``, ``encoder-x16``: both floored to a quarter, a sixteenth of a count (finer
  encoders);
- ``ripple``: the plant's tooth ripple at zero strength (and its feed-forward off with it);
- ``ripple-ff``: the ripple feed-forward off (the plant's ripple on);
- ``ki``: the servo's integral term off on both axes (Ki = 0);
- ``viscous``: the motors' viscous friction off (their Coulomb friction is already 0; the
  viscous term is linear and in the design's model: a perturbation, not a cause removed);
- ``ideal``: encoder, ripple and Ki off together.

Usage: ``python -m tools.studies.floor [ROBOT ...] [--stops 39005,...] [--switches ...] [--tables
DIR]`` (``--tables``: another table, e.g. one ``robust_bound --table`` designed for the stop;
docs/shaping.md).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

from controller import config as ccfg
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import RobotParams, get_robot
from tools.runners.simulated import simulate_move
from tools.studies.compare import CONDITIONS, TABLE_SHAPER, RatedMove, nominal_schedule, rated_config

SWITCHES = (
    "as shipped",
    "encoder",
    "encoder-T",
    "encoder-R",
    "encoder-move",
    "encoder-hold",
    "encoder-x4",
    "encoder-x16",
    "ripple",
    "ripple-ff",
    "ki",
    "viscous",
    "ideal",
)


@contextmanager
def unquantised_encoders(
    axes: str = "TR", ticks: Callable[[int], bool] | None = None, finer: int = 0
) -> Iterator[None]:
    """``Plant.encoder_counts`` returning the exact angle in counts (no floor) of ``axes`` while
    inside (at the plant's ticks where ``ticks`` holds, if given); with ``finer``, the floor to
    1/``finer`` of a count instead (an encoder ``finer`` times finer, the gains per count kept
    per angle)."""
    original = Plant.encoder_counts

    def exact(self: Plant) -> tuple[float, float]:
        cpr = self.robot.counts_per_rad
        ct, cr = original(self)
        if ticks is not None and not ticks(self.ticks):
            return float(ct), float(cr)
        t, r = float(self.x[0] * cpr), float(self.x[2] * cpr)
        if finer:
            t, r = math.floor(t * finer) / finer, math.floor(r * finer) / finer
        return (t if "T" in axes else float(ct), r if "R" in axes else float(cr))

    Plant.encoder_counts = exact  # type: ignore[method-assign,assignment]
    try:
        yield
    finally:
        Plant.encoder_counts = original  # type: ignore[method-assign]


def _config(robot: RobotParams, switch: str) -> tuple[ccfg.ControllerConfig, object]:
    ff = "inertia" if switch in ("ripple", "ripple-ff", "ideal") else "inertia+ripple"
    cfg, move = rated_config(robot, RatedMove(1.0, 0.001, TABLE_SHAPER, ff), nominal_schedule(robot.name))
    if switch in ("ki", "ideal"):
        d = ccfg.to_dict(cfg)
        for name in ("T", "R"):
            d["axis"][name]["ki"] = 0.0
        cfg = ccfg.from_dict(d)
    return cfg, move


def _plant(robot: RobotParams, switch: str, condition: str) -> RobotParams:
    plant = replace(robot, belts=robot.belts.scaled(stiffness=CONDITIONS[condition]))
    if switch in ("ripple", "ideal"):
        plant = plant.with_effects(tooth_strength_nm=0.0)
    if switch == "viscous":
        plant = replace(
            plant, motor_t=replace(plant.motor_t, viscous=0.0), motor_r=replace(plant.motor_r, viscous=0.0)
        )
    return plant


def residual(robot_name: str, stop: int, switch: str, condition: str) -> tuple[float, float]:
    """(laser residual mm, peak to peak of the belt share after completion mm) of one move."""
    robot = get_robot(robot_name)
    cfg, move = _config(robot, switch)
    plant = _plant(robot, switch, condition)
    if switch in ("encoder-move", "encoder-hold"):
        done = simulate_move(plant, "original", stop, move=move, cfg=cfg).completion_tick  # type: ignore[arg-type]
        during = switch == "encoder-move"
        with unquantised_encoders("TR", lambda t: (t < done) == during):
            rec = simulate_move(plant, "original", stop, move=move, cfg=cfg)  # type: ignore[arg-type]
    elif switch in ("encoder-x4", "encoder-x16"):
        with unquantised_encoders("TR", finer=int(switch.partition("-x")[2])):
            rec = simulate_move(plant, "original", stop, move=move, cfg=cfg)  # type: ignore[arg-type]
    elif switch.startswith("encoder") or switch == "ideal":
        with unquantised_encoders(switch.partition("-")[2] or "TR"):
            rec = simulate_move(plant, "original", stop, move=move, cfg=cfg)  # type: ignore[arg-type]
    else:
        rec = simulate_move(plant, "original", stop, move=move, cfg=cfg)  # type: ignore[arg-type]
    if rec.faults or rec.shaper_note:
        raise RuntimeError(f"{robot_name} stop {stop} {switch} {condition}: {rec.faults or rec.shaper_note}")
    belt = rec.laser_belt_mm
    tail = math.nan if belt is None else float(np.ptp(np.asarray(belt[rec.completion_tick :])))
    return rec.residual().amplitude_mm, tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.studies.floor", description=__doc__.split("\n")[0])
    ap.add_argument("robots", nargs="*", default=["robot2"])
    ap.add_argument("--stops", default="39005", help="comma-separated R stops (counts)")
    ap.add_argument(
        "--switches", default=",".join(SWITCHES), help="comma-separated, of " + ", ".join(SWITCHES)
    )
    ap.add_argument(
        "--tables",
        metavar="DIR",
        help="play the tables in DIR (ROBOT.json, robust_bound --table), not the shipped",
    )
    args = ap.parse_args(argv)
    if args.tables:
        from pathlib import Path

        from tools.studies import robust_bound

        robust_bound.TABLES_DIR = Path(args.tables)  # read at the first play (robot_table)
    conds = list(CONDITIONS)
    stops = [int(x) for x in args.stops.split(",")]
    for name in args.robots:
        print(
            f"{name}, table shaper, stops {', '.join(map(str, stops))}: laser residual mm "
            f"({' / '.join(conds)}; per stop), worst, mean",
            flush=True,
        )
        for switch in args.switches.split(","):
            runs = [[residual(name, s, switch, c)[0] for c in conds] for s in stops]
            flat = [x for row in runs for x in row]
            print(
                f"  {switch:<11} "
                + "; ".join(" / ".join(f"{x:.4f}" for x in row) for row in runs)
                + f"  worst {max(flat):.4f} mean {sum(flat) / len(flat):.4f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
