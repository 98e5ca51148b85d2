"""``scara calibrate``: from a measurement set to a shaper configuration that minimises time-to-settled.

1. Identify c1, c2, k1, k2 from the set (``sim_backend.analysis.identify``, the paper's free-decay fit).
2. Schedule the identified model's modes over the reach (``[shaper] schedule_*``).
3. Simulate every candidate method (and the raised-limits move where vibration no longer limits
   it) on the identified model, nominal and with the mode frequencies 20 % lower and higher.
4. Pick the method with the smallest worst-case time-to-settled; write it into the config.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from controller import config as ccfg
from sim_backend.analysis.identify import identify
from sim_backend.measurement import MeasurementSet
from sim_backend.physics.robots import RobotParams
from tools.runners.standard import stop_positions_counts
from tools.studies.compare import CONDITIONS, evaluate, method_config, mode_schedule, shaper_reach
from tools.studies.outcome import StopRun
from tools.studies.parallel import map_jobs

CANDIDATES = (
    "original",
    "smoother",
    "zv",
    "zvd",
    "ei",
    "zvd+zvd",
    "mzv+mzv",
    "ei+ei",
    "ei2+ei2",
    "jerk",
    "zvd+zvd_fast",
    "ei+ei_fast",
)


def _job(args: tuple[RobotParams, dict, str, str, int]) -> StopRun:
    robot, schedule, method, condition, stop = args
    return StopRun(robot.name, method, condition, stop, evaluate(robot, schedule, method, condition, stop))


def calibrate(
    mset: MeasurementSet,
    robot: RobotParams,
    positions: int = 4,
    candidates: tuple[str, ...] = CANDIDATES,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    ident = identify(mset)
    geom = mset.geometry
    model = replace(robot, geometry=geom, belts=ident.belts)
    schedule = mode_schedule(geom, ident.belts, model, *shaper_reach(model))
    stops = stop_positions_counts(model, n=positions)
    jobs = [(model, schedule, m, c, s) for m in candidates for c in CONDITIONS for s in stops]
    rows = map_jobs(_job, jobs, workers, progress)
    predicted: dict = {}
    for m in candidates:
        predicted[m] = {}
        for c in CONDITIONS:
            sel = [r.outcome for r in rows if r.method == m and r.condition == c]
            predicted[m][c] = {
                "amplitude_mm": round(float(np.mean([o.amplitude_mm for o in sel])), 4),
                "time_to_settled_s": round(float(np.mean([o.time_to_settled_s for o in sel])), 4),
                "completion_s": round(float(np.mean([o.completion_s for o in sel])), 4),
            }
    worst = {m: max(predicted[m][c]["time_to_settled_s"] for c in CONDITIONS) for m in candidates}
    worst_amp = {m: max(predicted[m][c]["amplitude_mm"] for c in CONDITIONS) for m in candidates}
    # Smallest worst-case time-to-settled; among equals (to the ms), the smallest residual.
    best = min(candidates, key=lambda m: (round(worst[m], 3), worst_amp[m]))
    cfg, move = method_config(model, best, schedule)
    return {
        "identified": {
            "c1": ident.belts.c1,
            "c2": ident.belts.c2,
            "k1": ident.belts.k1,
            "k2": ident.belts.k2,
            "cross_validation_fit_percent": round(ident.cross.mean_theta_ee, 2),
        },
        "schedule": schedule,
        "stiffness_factors": dict(CONDITIONS),  # per condition: the belts' stiffness scaled by
        "predicted": predicted,
        "worst_time_to_settled_s": worst,
        "chosen": best,
        "chosen_move": {"v_max": move.v_max, "a_max": move.a_max, "j_max": move.j_max},
        "config": cfg,
    }


def config_text(result: dict) -> str:
    best = result["chosen"]
    lines = [
        f"# written by scara calibrate: method {best}, chosen for the smallest worst-case",
        "# time-to-settled over the mode frequencies x0.8 / x1.0 / x1.2 (predicted on the",
        "# identified model, mean over the sweep):",
    ]
    for c, v in result["predicted"][best].items():
        lines.append(
            f"#   {c}: amplitude {v['amplitude_mm']:.3f} mm, time-to-settled "
            f"{v['time_to_settled_s']:.3f} s, completion {v['completion_s']:.3f} s"
        )
    ident = result["identified"]
    lines.append(
        f"# identified c1={ident['c1']:.4g} c2={ident['c2']:.4g} k1={ident['k1']:.4g} "
        f"k2={ident['k2']:.4g} (cross-validation fit {ident['cross_validation_fit_percent']} %)"
    )
    return "\n".join(lines) + "\n" + ccfg.dumps(result["config"])
