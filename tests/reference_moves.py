"""Compare-style simulated moves whose traces are stored, to hold the hot path's behaviour fixed.

``tests/test_hot_path_identical.py`` runs each of ``MOVES`` again and compares its traces with
``tests/data/reference_moves.npz``, which was written by the code before the per-tick work of
the controller step, the simulated link and the plant was cut (issue 18): the faster code must
compute the same numbers.  Every shaper path the compare study runs is here (unshaped, the
truncated smoother, two-mode input shapers, the "jerk" limits, the rated kernel with both
feed-forwards), the IIR smoother, and a quick stop mid-move (the stop's path and its
acceleration).

A change that is meant to change what the controller or the plant computes regenerates the file
(and says so in its commit): ``PYTHONPATH=. python tests/reference_moves.py --write``.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from controller import config as ccfg
from controller.loop import Request

DATA = Path(__file__).parent / "data" / "reference_moves.npz"

#: name -> (robot, method, belt condition, index of the stop among the 16, stop request at s)
MOVES: dict[str, tuple[str, str, str, int, float | None]] = {
    "robot1_original_nominal_s0": ("robot1", "original", "nominal", 0, None),
    "robot1_smoother_minus20_s15": ("robot1", "smoother", "minus20", 15, None),
    "robot1_jerk_plus20_s5": ("robot1", "jerk", "plus20", 5, None),
    "robot2_zvd+zvd_fast_plus20_s7": ("robot2", "zvd+zvd_fast", "plus20", 7, None),
    "robot2_ei+ei_nominal_s3": ("robot2", "ei+ei", "nominal", 3, None),
    "robot2_rated_kernel120_minus20_s10": ("robot2", "rated kernel120 a1 j1ms", "minus20", 10, None),
    "robot1_iir_smoother_nominal_s8": ("robot1", "iir", "nominal", 8, None),
    "robot1_mzv+mzv_quick_stop_nominal_s2": ("robot1", "mzv+mzv", "nominal", 2, 0.25),
}

#: The traces kept of each move (``MoveRecord`` fields, the stop's commands and encoders).
CHANNELS = ("laser_mm", "laser_belt_mm", "torque_cmd", "cmd_counts", "enc_counts")


def run(name: str, kernel: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The traces of move ``name`` as the code computes them now.  A rated move's kernel is
    designed by a linear programme whose last bits depend on the BLAS threads; ``kernel``
    (times, amplitudes), the stored one, takes its place (its design is not the hot path)."""
    from sim_backend.physics.robots import get_robot
    from tools.runners.simulated import simulate_move
    from tools.runners.standard import base_config, stop_positions_counts
    from tools.studies import compare

    robot_name, method, condition, index, stop_at = MOVES[name]
    robot = get_robot(robot_name)
    schedule = compare.nominal_schedule(robot_name)
    if method == "iir":
        d = ccfg.apply_preset(base_config(robot), "smoother", form="iir")
        cfg, move = ccfg.from_dict(d), compare.STANDARD_MOVE
    else:
        cfg, move = compare.method_config(robot, method, schedule)
    if kernel is not None:
        times, amplitudes = (tuple(float(v) for v in a) for a in kernel)
        cfg = replace(cfg, shaper=replace(cfg.shaper, kernel_times_s=times, kernel_amplitudes=amplitudes))
    plant_robot = replace(robot, belts=robot.belts.scaled(stiffness=compare.CONDITIONS[condition]))
    stop = stop_positions_counts(robot)[index]
    rec = simulate_move(
        plant_robot, "original", stop, move=move, cfg=cfg, stop_at_s=stop_at, stop_request=Request.QUICK_STOP
    )
    out = {c: np.asarray(getattr(rec, c), dtype=float) for c in CHANNELS}
    out["ticks"] = np.array([rec.completion_tick, rec.move_ticks, rec.raw_end_tick or -1], dtype=float)
    if cfg.shaper.method == "kernel":
        out["kernel_times_s"] = np.asarray(cfg.shaper.kernel_times_s, dtype=float)
        out["kernel_amplitudes"] = np.asarray(cfg.shaper.kernel_amplitudes, dtype=float)
    if rec.stop is not None:
        out["stop_cmd_rad"] = rec.stop.cmd_rad
        out["stop_enc_rad"] = rec.stop.enc_rad
    return out


def write(path: Path = DATA) -> None:
    arrays = {f"{name}/{key}": value for name in MOVES for key, value in run(name).items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: PYTHONPATH=. python tests/reference_moves.py --write")
    write()
    print(f"wrote {DATA}")
