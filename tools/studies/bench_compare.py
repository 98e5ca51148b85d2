"""``scara bench compare``: what one of ``scara compare``'s moves costs, warm, in one process (issue 18).

Two figures, measured in one run (a shared, noisy machine: never a timed test):

- the CPU time of a warm compare move (``compare._one``: the standard move and its 1.5 s record,
  about 2400 lock-step ticks), best of 3 passes over the same jobs, with the plant's compiled
  linear tick (``sim_backend/physics/plant_kernel.py``) and with its NumPy form, and their ratio;
- the median of each stage of one lock-step cycle over such a move (``time.perf_counter_ns``
  per stage, every tick after the enable): the link's read, the controller's inputs built from
  it, the controller step, the write, the plant's step (the link's sync) and the laser probe.
"""

from __future__ import annotations

import os
import statistics
import time

from sim_backend.physics import plant as plant_module

#: The jobs: both ends of the method list's costs (unshaped, the two-mode shapers of the fast
#: move, the smoother), every belt condition, one stop.
METHODS = ("original", "smoother", "ei+ei", "zvd+zvd_fast")
STAGES = ("read", "inputs", "step", "write", "sync", "probe")


def _move_cpu_ms(jobs: list[tuple[str, str, str, int]], repeats: int = 3) -> float:
    from tools.studies import compare

    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for job in jobs:
            compare._one(job)
        best = min(best, (time.process_time() - t0) / len(jobs))
    return round(best * 1e3, 2)


def _stages(robot_name: str, method: str, stop: int) -> dict[str, float]:
    """Median microseconds of each stage of a lock-step cycle over one compare move (nominal belts)."""
    from controller.loop import Mode, Request, new_state, step
    from hal.sim import SimLink
    from sim_backend.physics.plant import Plant
    from sim_backend.physics.robots import get_robot
    from tools.runners.cycle import loop_inputs
    from tools.runners.standard import standard_targets
    from tools.studies import compare

    robot = get_robot(robot_name)
    cfg, move = compare.method_config(robot, method, compare.nominal_schedule(robot_name))
    start, target = standard_targets(robot, stop, move)
    plant = Plant(robot, dt=cfg.period_s)
    plant.set_motor_positions(*start)
    plant.set_laser_reference(*target)
    plant.warm_up(start[1], target[1])
    link = SimLink(plant)
    state = new_state(cfg)
    clock = time.perf_counter_ns
    spent: dict[str, list[int]] = {s: [] for s in STAGES}
    request, targets = Request.ENABLE, None
    for tick in range(round(move.record_s / cfg.period_s) + 1000):
        t0 = clock()
        fb = link.read(tick)
        t1 = clock()
        inp = loop_inputs(tick, fb, request, targets)
        t2 = clock()
        out = step(state, inp)
        t3 = clock()
        link.write(out.torque_nm, out.drive_enable, out.quick_stop)
        t4 = clock()
        link.sync()
        t5 = clock()
        plant.observe_channels()
        t6 = clock()
        request, targets = None, None
        if state.mode is Mode.IDLE and tick < 10:
            request, targets = Request.MOVE, target
        if tick > 10:
            for s, ns in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5), strict=True):
                spent[s].append(ns)
    return {s: round(statistics.median(v) / 1e3, 2) for s, v in spent.items()}


def bench_compare(robot_name: str = "robot1", stop_index: int = 3) -> dict:
    from sim_backend.physics.robots import get_robot
    from tools.runners.standard import stop_positions_counts
    from tools.studies import compare

    stop = stop_positions_counts(get_robot(robot_name))[stop_index]
    jobs = [(robot_name, m, c, stop) for m in METHODS for c in compare.CONDITIONS]
    compare._warm(jobs)
    # a tree without the compiled tick (before issue 18's session 6) measures its one form
    lookup = getattr(plant_module, "compiled_linear_step", None)
    compiled = lookup() if lookup is not None else None
    rows = []
    forms = [("NumPy form", None)] + ([("compiled (Numba)", compiled)] if compiled is not None else [])
    try:
        for form, kernel in forms:
            plant_module.linear_step = kernel
            for job in jobs:  # warm: the compiled code loaded, the caches filled
                compare._one(job)
            rows.append(
                {
                    "form": form,
                    "move_cpu_ms": _move_cpu_ms(jobs),
                    "stages_us": _stages(robot_name, "zvd+zvd_fast", stop),
                }
            )
    finally:
        plant_module.linear_step = compiled
    base = rows[0]["move_cpu_ms"]
    for r in rows:
        r["ratio"] = round(r["move_cpu_ms"] / base, 3)
    return {
        "load": round(os.getloadavg()[0], 1),
        "robot": robot_name,
        "methods": list(METHODS),
        "moves": len(jobs),
        "rows": rows,
    }


def compare_markdown(doc: dict, command: str) -> list[str]:
    lines = [
        f"Printed by `{command}` (load average {doc['load']}): CPU time of one warm `scara compare` "
        f"move ({doc['robot']}, methods {', '.join(doc['methods'])}, the three belt conditions: "
        f"{doc['moves']} moves, best of 3 passes), with the plant's NumPy form and its compiled tick; "
        "and the median of each stage of a lock-step cycle over one `zvd+zvd_fast` move "
        "(`tools/studies/bench_compare.py`).",
        "",
        "| plant form | CPU per move (ms) | ratio | " + " | ".join(f"{s} (us)" for s in STAGES) + " |",
        "|---|---:|---:|" + "---:|" * len(STAGES),
    ]
    for r in doc["rows"]:
        stages = " | ".join(str(r["stages_us"][s]) for s in STAGES)
        lines.append(f"| {r['form']} | {r['move_cpu_ms']} | {r['ratio']} | {stages} |")
    return [*lines, ""]
