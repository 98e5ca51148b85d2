"""Benchmarks: every speed figure of the project, measured in one run, written to docs/benchmarks.md.

Speed targets live here, never in timed unit tests: the machines are shared and noisy, so each
figure is measured with repeats in one run and compared as a ratio where a baseline exists.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from controller.loop import Mode, Request, new_state, step
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOT1
from tools.files import write_atomic
from tools.runners.cycle import loop_inputs
from tools.runners.realtime import RealTimeRunner, RtOptions
from tools.runners.standard import base_config, controller_config, standard_targets, stop_positions_counts


def _percentiles(ns: list[int]) -> dict[str, float]:
    s = sorted(ns)

    def q(p: float) -> float:
        return round(s[min(len(s) - 1, round(p / 100 * (len(s) - 1)))] / 1e3, 2)

    return {"p50": q(50), "p99": q(99), "max": q(100)}


def bench_tick(repeats: int = 3) -> dict:
    """Lock-step standard move: controller step alone and simulator step alone, per tick."""
    robot = ROBOT1
    step_ns: list[int] = []
    plant_ns: list[int] = []
    for preset in ("original", "smoother_pid")[:repeats]:
        cfg = controller_config(robot, preset)
        plant = Plant(robot)
        start, target = standard_targets(robot, stop_positions_counts(robot)[0])
        plant.set_motor_positions(*start)
        plant.warm_up(start[1], target[1])
        link = SimLink(plant)
        state = new_state(cfg)
        req, tg = Request.ENABLE, None
        clock = time.perf_counter_ns
        for tick in range(2500):
            fb = link.read(tick)
            inp = loop_inputs(tick, fb, req, tg)
            t0 = clock()
            out = step(state, inp)
            t1 = clock()
            req, tg = None, None
            if state.mode is Mode.IDLE and tick < 10:
                req, tg = Request.MOVE, target
            link.write(out.torque_nm, out.drive_enable, out.quick_stop)
            t2 = clock()
            link.sync()
            t3 = clock()
            if tick > 5 and state.mode is not Mode.ENABLING:
                if inp.request is not Request.MOVE:  # the planning tick is reported apart
                    step_ns.append(t1 - t0)
                plant_ns.append(t3 - t2)
    # The tick that accepts a move plans it (S-curve + smoother kernel): timed on its own.
    cfg = controller_config(robot, "smoother_pid")
    from controller.loop import plan_move

    start, target = standard_targets(robot, stop_positions_counts(robot)[0])
    plan = []
    for _ in range(20):
        t0 = time.perf_counter_ns()
        plan_move(cfg, list(start), target)
        plan.append(time.perf_counter_ns() - t0)
    # A retarget at mid-move (the standard move's first stop to its last): the tick that asks.
    from controller.loop import move_limits, retarget_moves

    cfg = controller_config(robot, "original")
    stops = stop_positions_counts(robot)
    _, other = standard_targets(robot, stops[-1])
    moves = plan_move(cfg, list(start), target)
    lims = move_limits(cfg, target)
    mid = max(m.ticks for m in moves) // 2
    again = []
    for _ in range(20):
        t0 = time.perf_counter_ns()
        retarget_moves(cfg, moves, mid, other, lims)
        again.append(time.perf_counter_ns() - t0)
    return {
        "controller_step_us": _percentiles(step_ns),
        "sim_step_us": _percentiles(plant_ns),
        "move_planning_us": _percentiles(plan),
        "retarget_us": _percentiles(again),
        "retarget_random_us": _random_retargets(),
        **_smoothed_accepts(),
    }


def _smoothed_accepts(draws: int = 100, repeats: int = 3, seed: int = 17) -> dict[str, dict[str, float]]:
    """The accepting tick of a smoothed move, the paper's IIR form (``[smoother] form = "iir"``)
    and the presets' truncated one: ``plan_move`` and the tick's first sample from rest, and a
    retarget at a random tick of the move (``retarget_moves`` and the sample at that tick, the
    move sampled up to the tick before, as the loop does), each the best of ``repeats``, over
    ``draws`` random destinations within the axes' ranges: p50, p99 and max over the draws."""
    import random

    from controller import config as ccfg
    from controller.loop import move_limits, plan_move, retarget_moves

    rng = random.Random(seed)
    base = ccfg.apply_preset(base_config(ROBOT1), "smoother_pid")
    out = {}
    for form in ("iir", "truncated"):
        d = base | {"smoother": base["smoother"] | {"form": form}}
        cfg = ccfg.from_dict(d)

        def point(cfg: ccfg.ControllerConfig = cfg) -> tuple[float, ...]:
            return tuple(rng.uniform(a.min_rad + 0.1 * (a.max_rad - a.min_rad), a.max_rad) for a in cfg.axes)

        moves_ns: list[int] = []
        again_ns: list[int] = []
        for _ in range(draws):
            start, target, other = point(), point(), point()
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter_ns()
                moves = plan_move(cfg, list(start), target)
                [m.sample(0) for m in moves]
                times.append(time.perf_counter_ns() - t0)
            moves_ns.append(min(times))
            k = rng.randrange(1, max(2, max(m.raw_ticks for m in moves)))
            for i in range(k):
                [m.sample(i) for m in moves]
            lims = move_limits(cfg, target)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter_ns()
                new = retarget_moves(cfg, moves, k, other, lims)
                [m.sample(k) for m in new]
                times.append(time.perf_counter_ns() - t0)
            again_ns.append(min(times))
        out[f"move_{form}_us"] = _percentiles(moves_ns)
        out[f"retarget_{form}_us"] = _percentiles(again_ns)
    return out


def _random_retargets(draws: int = 300, repeats: int = 3, seed: int = 17) -> dict[str, float]:
    """Two-axis retargets from states of random moves (tests/test_retarget.py's draws), each the
    best of ``repeats`` (a load's pause is not the planner's): p50, p99 and max over the draws."""
    import random

    from controller.retarget import plan_synchronized_from
    from controller.trajectory import AxisLimits, plan_scurve, time_scaled

    rng = random.Random(seed)

    def limits() -> AxisLimits:
        return AxisLimits(rng.uniform(50, 300), rng.uniform(500, 5000), rng.uniform(1e4, 1e5))

    def state(lim: AxisLimits) -> tuple[float, float, float]:
        slower = AxisLimits(0.99 * lim.v_max, lim.a_max, lim.j_max)
        p = plan_scurve(rng.uniform(-100, 100), rng.uniform(-100, 100), slower)
        if rng.random() < 0.5 and p.duration > 0:
            p = time_scaled(p, p.duration * rng.uniform(1, 3))
        return p.sample(rng.uniform(0, p.duration))

    best = []
    for _ in range(draws):
        lims = [limits(), limits()]
        states = [state(x) for x in lims]
        targets = [rng.uniform(-150, 150), rng.uniform(-150, 150)]
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter_ns()
            plan_synchronized_from(states, targets, lims)
            times.append(time.perf_counter_ns() - t0)
        best.append(min(times))
    return _percentiles(best)


def bench_table2() -> dict:
    from tools.studies.table2 import run_table2

    t0 = time.perf_counter()
    run_table2()
    return {"wall_s": round(time.perf_counter() - t0, 2)}


def _timed_cli(argv: list[str]) -> float:
    """Wall time of one ``scara`` command as its own process (start-up included), output discarded."""
    from tools.studies.bench_load import timed

    return round(timed(argv), 2)


def bench_measured() -> dict:
    """`scara record`, `identify` and `diagnose` on a 48-run set with tooth engagement."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "set")
        rec = _timed_cli(["record", path, "--positions", "48", "--tooth-strength", "0.02"])
        ident = _timed_cli(["identify", path, "--json"])
        diag = _timed_cli(["diagnose", path, "--json"])
    return {"record_48_s": rec, "identify_48_s": ident, "diagnose_48_s": diag}


def bench_links() -> dict:
    """Lock-step transaction rate of each emulated link on the standard move, beside its budget."""
    from tools.runners.backend_move import run_backend

    out = {}
    for spec in ("can-emu", "modbus-tcp-emu", "modbus-rtu-emu"):
        t0 = time.perf_counter()
        doc = run_backend(spec, "robot1", "original", 0)
        wall = time.perf_counter() - t0
        link = doc["link"]
        cycles = link.get("cycles") or link.get("frames_sent", 0)
        budget = link.get("bus_budget_hz") or link.get("max_rate_hz")
        out[spec] = {
            "cycles": cycles,
            "wall_s": round(wall, 2),
            "cycles_per_s": round(cycles / wall, 1),
            "budget_hz": budget,
            "cycle_ms": round(doc["period_s"] * 1e3, 3),
            "worst_round_trip_ms": link.get("worst_round_trip_ms"),
        }
    return out


def bench_loop(seconds: float = 10.0, period_s: float = 1e-3, opts: RtOptions | None = None) -> dict:
    """The real-time loop against the simulated backend, moving back and forth."""
    robot = ROBOT1
    cfg = replace(controller_config(robot, "smoother_pid"), period_s=period_s)
    plant = Plant(robot, dt=period_s)
    stops = stop_positions_counts(robot)
    start, target = standard_targets(robot, stops[0])
    plant.set_motor_positions(*start)
    plant.warm_up(start[1], target[1])
    link = SimLink(plant)
    # The benchmark measures lateness; it does not fault on it (a TIMING fault would stop the
    # moves): the bound is reported, not enforced.
    runner = RealTimeRunner(link, cfg, opts or RtOptions(lateness_faults_after=10**9))
    goals = [target, start]
    state = {"next": 0, "pending": False}

    def on_tick(tick: int, out) -> None:
        if tick == 1:
            runner.request(Request.ENABLE)
        elif runner.mode is Mode.IDLE and not state["pending"] and tick > 10:
            runner.request(Request.MOVE, tuple(goals[state["next"] % 2]))
            state["next"] += 1
            state["pending"] = True
        elif runner.mode is Mode.MOVING:
            state["pending"] = False

    runner.on_tick = on_tick
    report = runner.run(seconds=seconds)
    doc = report.summary()
    doc["moves"] = state["next"]
    return doc


def _rss_kib() -> int:
    try:
        with open("/proc/self/status", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return -1


def bench_soak(seconds: float = 600.0, progress: Callable[[str], None] | None = None) -> dict:
    """Back-and-forth standard moves through the emulated CAN drives on the wall clock (1 kHz).

    Reports lost frames, position drift (the encoder at rest after each move against the
    commanded target, first and last move) and memory at start and end.  Not run in CI.
    """
    from tools.backends.can import start_can_emulated

    robot = ROBOT1
    cfg = controller_config(robot, "smoother_pid")
    stops = stop_positions_counts(robot)
    start, target = standard_targets(robot, stops[0])
    s = start_can_emulated(robot, cfg, start)
    s.plant.warm_up(start[1], target[1])
    runner = RealTimeRunner(s.link, cfg, RtOptions(lateness_bound_s=5e-3, lateness_faults_after=10**9))
    goals = [target, start]
    st = {"next": 0, "pending": False, "drift": [], "rss": [_rss_kib()], "rest_ticks": 0}
    cpr = robot.counts_per_rad

    def on_tick(tick: int, out) -> None:
        if tick == 1:
            # Memory once the runner has allocated its statistics rings: the baseline.
            st["rss"].append(_rss_kib())
            runner.request(Request.ENABLE)
            return
        if runner.mode is Mode.IDLE and not st["pending"] and tick > 10:
            st["rest_ticks"] += 1
            if st["rest_ticks"] == 200:  # 200 ms at rest: record the drift, then go on
                goal = goals[(st["next"] - 1) % 2] if st["next"] else start
                enc = s.plant.encoder_counts()
                st["drift"].append([round(enc[i] - goal[i] * cpr, 2) for i in range(2)])
                runner.request(Request.MOVE, tuple(goals[st["next"] % 2]))
                st["next"] += 1
                st["pending"] = True
                st["rest_ticks"] = 0
                if st["next"] % 50 == 0:
                    st["rss"].append(_rss_kib())
                    if progress:
                        progress(f"soak: {st['next']} moves, tick {tick}")
        elif runner.mode is Mode.MOVING:
            st["pending"] = False

    runner.on_tick = on_tick
    try:
        report = runner.run(seconds=seconds)
    finally:
        stats = s.link.stats().as_dict()
        s.close()
    st["rss"].append(_rss_kib())
    doc = report.summary()
    drift = st["drift"][1:]  # the first record is the starting rest
    doc.update(
        moves=st["next"],
        link=stats,
        drift_counts_first=drift[0] if drift else None,
        drift_counts_last=drift[-1] if drift else None,
        drift_counts_max=max((max(abs(x) for x in d) for d in drift), default=None),
        rss_kib_before_run=st["rss"][0],
        rss_kib_start=st["rss"][1] if len(st["rss"]) > 2 else st["rss"][0],
        rss_kib_end=st["rss"][-1],
        rss_kib_series=st["rss"][1:],
    )
    return doc


def cyclictest(seconds: float = 10.0, interval_us: int = 1000) -> dict | None:
    """Debian rt-tests' cyclictest on one thread at the same period; None if not installed."""
    exe = shutil.which("cyclictest")
    if not exe:
        return None
    cmd = [exe, "-q", "-t1", f"-i{interval_us}", f"-D{int(seconds)}", "-h2000", "-m"]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"error": str(exc)}
    text = res.stdout + res.stderr
    hist: list[tuple[int, int]] = []
    for line in text.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            hist.append((int(m.group(1)), int(m.group(2))))
    total = sum(c for _, c in hist)
    out: dict = {"command": " ".join(cmd[1:]), "samples": total}
    if total:
        acc = 0
        for q in (50, 99):
            target = q / 100 * total
            acc = 0
            for us, c in hist:
                acc += c
                if acc >= target:
                    out[f"p{q}_us"] = us
                    break
    m = re.search(r"# Max Latencies:\s+(\d+)", text)
    if m:
        out["max_us"] = int(m.group(1))
    return out


def machine() -> dict:
    cpu = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu or platform.processor(),
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "date": datetime.date.today().isoformat(),
    }


#: name -> (command that prints it, function)
def _load(only: tuple[str, ...] = ()) -> dict:
    from tools.studies.bench_load import bench_load

    return bench_load(progress=lambda m: print(f"bench load: {m}", file=sys.stderr), only=only)


def _with_load(fn: Callable[[], dict]) -> dict:
    """``fn()``'s results with the 1-minute load average before and after (``load``)."""
    before = round(os.getloadavg()[0], 2)
    doc = fn()
    return {**doc, "load": [before, round(os.getloadavg()[0], 2)]}


def _growth(runs: tuple[int, ...] = (12, 48, 192, 1000)) -> dict:
    from tools.studies.bench_load import bench_growth

    return bench_growth(runs, progress=lambda m: print(f"bench growth: {m}", file=sys.stderr))


def _checks() -> dict:
    from tools.studies.bench_checks import bench_checks

    return bench_checks()


def _simulate() -> dict:
    from tools.studies.bench_simulate import bench_simulate

    return bench_simulate()


def _responses() -> dict:
    from tools.studies.bench_responses import bench_responses

    return bench_responses()


def _compare() -> dict:
    from tools.studies.bench_compare import bench_compare

    return bench_compare()


BENCHES: dict[str, tuple[str, Callable[[], dict]]] = {
    "tick": ("scara bench tick --json", lambda: _with_load(bench_tick)),
    "table2": ("scara bench table2 --json", bench_table2),
    "measured": ("scara bench measured --json", bench_measured),
    "links": ("scara bench links --json", bench_links),
    "load": ("scara bench load --json", _load),
    "growth": ("scara bench growth --json", _growth),
    "checks": ("scara bench checks --json", _checks),
    "simulate": ("scara bench simulate --json", _simulate),
    "responses": ("scara bench responses --json", _responses),
    "compare": ("scara bench compare --json", _compare),
}


def section_markdown(name: str, doc: dict, command: str) -> list[str]:
    """The markdown of one benchmark's own section (``scara bench NAME --doc PATH``)."""
    if name == "load":
        from tools.studies.bench_load import load_markdown

        return ["## Alone and beside a copy of itself (`scara bench load`)", "", *load_markdown(doc, command)]
    if name == "growth":
        from tools.studies.bench_load import growth_markdown

        return [
            "## Diagnosis against the number of runs (`scara bench growth`)",
            "",
            *growth_markdown(doc, command),
        ]
    if name == "simulate":
        lines = [
            "## The diagnosis' nonlinear simulation (`scara bench simulate`)",
            "",
            f"Printed by `{command}` (load average {doc.get('load', '?')}): one Jacobian-sized batch "
            f"({doc['simulations']} simulations, {doc['samples']} samples, "
            f"{doc.get('substeps', 2)} substeps each) of "
            "`extensions._propagate`, best of 3, against the loop form it replaced "
            "(`tools/studies/bench_simulate.py`; `tests/test_vectorised_simulate.py` checks they agree "
            "within 1e-9; the compiled form with the C library's tanh, the kernel before issue 18's "
            "session 7, within 1e-12: `tests/test_euler_tanh.py`).",
            "",
            "| form | seconds | ratio to the loop form |",
            "|---|---:|---:|",
        ]
        lines += [f"| {r['form']} | {r['seconds']} | {r['ratio']} |" for r in doc["rows"]]
        return [*lines, ""]
    if name == "responses":
        lines = [
            "## The linear models' response basis (`scara bench responses`)",
            "",
            f"Printed by `{command}` (load average {doc.get('load', '?')}): one variable-projection "
            f"residual of a {doc['runs']}-run, {doc['samples']}-sample training set (the size of the "
            "independent plant's 48-run set), the least CPU time of 5 calls: `identify.responses` "
            "(C Ad^k by doubling), "
            "`solve_x0` (BLAS normal equations) and `predict` against the forms they replaced "
            "(`tools/studies/bench_responses.py`; `tests/test_vectorised_responses.py` checks they "
            "agree within 1e-9).",
            "",
            "| step | before (ms) | after (ms) | ratio |",
            "|---|---:|---:|---:|",
        ]
        lines += [f"| {r['what']} | {r['before_ms']} | {r['after_ms']} | {r['ratio']} |" for r in doc["rows"]]
        return [*lines, ""]
    if name == "tick":
        load = doc.get("load", ["?", "?"])
        return tick_markdown(
            doc,
            f"Printed by `{command}` (load average {load[0]} before, {load[1]} after; the p99 and max "
            "figures of a loaded machine measure the other jobs, the medians the code): lock-step "
            "standard move, 2500 ticks each of `original` and `smoother_pid` (the controller step "
            "alone, its inputs built outside the timed call; the planning tick apart); the smoother "
            "rows are the best of 3 per draw.",
        )
    if name == "compare":
        from tools.studies.bench_compare import compare_markdown

        return ["## A warm `scara compare` move (`scara bench compare`)", "", *compare_markdown(doc, command)]
    raise ValueError(f"no doc section for bench {name}")


SECTIONS = ("tick", "load", "growth", "simulate", "responses", "compare")


def write_section(path: str, name: str, doc: dict, command: str) -> None:
    """Write (or replace) one benchmark's section of ``path`` between its markers, the rest of the
    page as it was; a new section goes before the mutation section (or at the end)."""
    begin, end = f"<!-- scara bench {name}: begin -->", f"<!-- scara bench {name}: end -->"
    m = machine()
    body = [
        begin,
        *section_markdown(name, doc, command),
        f"({m['date']}: {m['cpu']}, {m['cores']} cores, Python {m['python']}.)",
        "",
        end,
    ]
    block = "\n".join(body)
    text = Path(path).read_text(encoding="utf-8") if Path(path).exists() else "# Benchmarks\n\n"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        tail = rest.split(end, 1)[1]
        text = head + block + tail
    elif "<!-- scara bench mutation: begin -->" in text:
        head, tail = text.split("<!-- scara bench mutation: begin -->", 1)
        text = head + block + "\n\n<!-- scara bench mutation: begin -->" + tail
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), backup=False)


def write_soak_doc(path: str, doc: dict, seconds: float) -> None:
    m = machine()
    lat = doc["lateness_us"]
    link = doc["link"]
    lines = [
        "# Soak: back-and-forth moves through the emulated CAN drives at 1 kHz",
        "",
        f"`scara bench soak --seconds {seconds:g} --doc {path}` on {m['date']}: {m['cpu']}, {m['cores']} "
        f"cores, Python {m['python']}. Not part of CI.",
        "",
        "| figure | value |",
        "|---|---:|",
        f"| duration / ticks / moves | {seconds:g} s / {doc['ticks']} / {doc['moves']} |",
        f"| CAN cycles / frames sent / received | {link.get('cycles')} / "
        f"{link.get('frames_sent')} / {link.get('frames_received')} |",
        f"| lost TPDOs, CRC errors, retries, errors | {link.get('tpdo_lost_in_window')}, "
        f"{link.get('crc_in_window')}, {link.get('retries')}, {link.get('errors')} |",
        f"| worst SYNC-to-TPDO round trip (ms) | {link.get('worst_round_trip_ms')} |",
        f"| position at rest vs target, first / last / worst move (counts) | "
        f"{doc['drift_counts_first']} / {doc['drift_counts_last']} / {doc['drift_counts_max']} |",
        f"| resident memory before the run / at its first tick / at the end (KiB) | "
        f"{doc['rss_kib_before_run']} / {doc['rss_kib_start']} / {doc['rss_kib_end']} |",
        f"| resident memory every 50 moves (KiB) | {', '.join(str(x) for x in doc['rss_kib_series'])} |",
        f"| lateness p50 / p99 / max (us) | {lat['p50']} / {lat['p99']} / {lat['max']} |",
        f"| overruns | {doc['overruns']} |",
        f"| fault | {doc['fault'] or 'none'} |",
        "",
    ]
    write_atomic(path, lambda tmp: tmp.write_text("\n".join(lines), encoding="utf-8"), backup=False)


def tick_markdown(tick: dict, intro: str) -> list[str]:
    """The per-tick table of ``bench_tick``'s results (the page's section and ``--doc``'s)."""
    lines = [
        "## Per-tick cost (`scara bench tick --json`)",
        "",
        intro,
        "",
        "| what | p50 (us) | p99 (us) | max (us) |",
        "|---|---:|---:|---:|",
    ]
    for key, label in (
        ("controller_step_us", "controller step (generator + smoother + 2x PID)"),
        ("sim_step_us", "simulator step (8-state exact ZOH + effects)"),
        ("move_planning_us", "planning one smoothed move (the accepting tick)"),
        ("retarget_us", "retargeting the standard move at mid-move (the asking tick)"),
        ("retarget_random_us", "a retarget from a random move's state (best of 3 each, 300 draws)"),
        ("move_iir_us", "the IIR smoother (form iir): a random move's accepting tick (100 draws)"),
        ("retarget_iir_us", "the IIR smoother: a retarget at a random tick, with its sample (100 draws)"),
        ("move_truncated_us", "the truncated smoother: a random move's accepting tick (100 draws)"),
        ("retarget_truncated_us", "the truncated smoother: a retarget at a random tick (100 draws)"),
    ):
        if key not in tick:  # a page written before the figure existed
            continue
        v = tick[key]
        lines.append(f"| {label} | {v['p50']} | {v['p99']} | {v['max']} |")
    lines.append("")
    return lines


def write_doc(path: str, results: dict) -> None:
    m = results["machine"]
    lines = [
        "# Benchmarks",
        "",
        f"Written by `scara bench --doc {path}` on {m['date']}: {m['cpu']}, {m['cores']} cores, "
        f"Python {m['python']}, {m['platform']}. Shared, noisy machines: compare figures "
        "of one run with each other, not across runs.",
        "",
    ]
    tick = results.get("tick")
    if tick:
        lines += tick_markdown(
            tick, "Lock-step standard move, 2500 ticks each of `original` and `smoother_pid`."
        )
    t2 = results.get("table2")
    if t2:
        lines += [
            "## `scara table2` (`scara bench table2 --json`)",
            "",
            f"128 simulated moves (2 robots x 4 configurations x 16 positions), 2 worker "
            f"processes: **{t2['wall_s']} s** wall time (target: under 30 s).",
            "",
        ]
    md = results.get("measured")
    if md:
        lines += [
            "## Measured data (`scara bench measured --json`)",
            "",
            "A 48-run set with tooth engagement (0.02 N m), recorded and analysed in-process.",
            "",
            "| command | wall time (s) | target |",
            "|---|---:|---|",
            f"| `scara record SET --positions 48 --tooth-strength 0.02` | {md['record_48_s']} | |",
            f"| `scara identify SET` | {md['identify_48_s']} | < 10 s |",
            f"| `scara diagnose SET` | {md['diagnose_48_s']} | < 60 s |",
            "",
        ]
    ld = results.get("load")
    if ld:
        from tools.studies.bench_load import load_markdown

        lines += ["## Alone and beside a copy of itself (`scara bench load --json`)", ""]
        lines += load_markdown(ld, "scara bench load --json")
    gr = results.get("growth")
    if gr:
        from tools.studies.bench_load import growth_markdown

        lines += ["## Diagnosis against the number of runs (`scara bench growth --json`)", ""]
        lines += growth_markdown(gr, "scara bench growth --json")
    lk = results.get("links")
    if lk:
        lines += [
            "## Emulated links (`scara bench links --json`)",
            "",
            "The standard move in lock-step through each protocol stack (including process "
            "start-up of the emulator); the budget is the link's own arithmetic "
            "(docs/can.md, docs/modbus.md). A pty and the virtual CAN bus have no bit "
            "rate, so the measured rate is Python's, not the wire's.",
            "",
            "| link | cycle (ms) | cycles | measured cycles/s | budget (cycles/s) | worst round trip (ms) |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for k, v in lk.items():
            lines.append(
                f"| {k} | {v['cycle_ms']} | {v['cycles']} | {v['cycles_per_s']} | "
                f"{v['budget_hz']} | {v['worst_round_trip_ms']} |"
            )
        lines.append("")
    loop, spin = results.get("loop"), results.get("loop_spin")
    if loop:
        ct = results.get("cyclictest")
        lines += [
            "## Real-time loop",
            "",
            "1 kHz against the simulated backend, back-and-forth standard moves. Two runs: "
            f"the default spin window (sleep, then spin the last 200 us: "
            f"`{results.get('loop_command')}`) and spinning the whole period "
            f"(`{results.get('loop_spin_command')}`), then Debian rt-tests' cyclictest at "
            "the same period on the same machine.",
            "",
            "| figure | default (sleep + 200 us spin) | spin the whole period |",
            "|---|---:|---:|",
        ]
        runs = [loop, spin or {}]

        def cell(get) -> str:
            vals = []
            for r in runs:
                try:
                    vals.append(str(get(r)))
                except (KeyError, TypeError):
                    vals.append("")
            return " | ".join(vals)

        rows = [
            ("ticks / moves", lambda r: f"{r['ticks']} / {r['moves']}"),
            (
                "lateness p50 / p99 / max (us)",
                lambda r: (
                    f"{r['lateness_us']['p50']} / {r['lateness_us']['p99']} / {r['lateness_us']['max']}"
                ),
            ),
            ("overruns", lambda r: r["overruns"]),
            (
                "tick compute p50 / p99 (us), read + step + write + sync",
                lambda r: f"{r['tick_cost_us']['p50']} / {r['tick_cost_us']['p99']}",
            ),
        ]
        for k in ("read", "step", "write", "sync"):
            rows.append(
                (
                    f"stage {k} p50 / p99 (us)",
                    lambda r, k=k: f"{r['stages_us'][k]['p50']} / {r['stages_us'][k]['p99']}",
                )
            )
        if ct and "p99_us" in ct:
            rows.append(
                (
                    "loop p99 lateness / cyclictest p99 (target <= 2)",
                    lambda r: f"{r['lateness_us']['p99'] / max(ct['p99_us'], 1):.2f}",
                )
            )
        for label, get in rows:
            lines.append(f"| {label} | {cell(get)} |")
        lines.append("")
        if ct and "p99_us" in ct:
            lines += [
                f"cyclictest (`cyclictest {ct['command']}`): p50 {ct.get('p50_us')} us, "
                f"p99 {ct['p99_us']} us, max {ct.get('max_us')} us over {ct['samples']} "
                "samples.",
                "",
            ]
        elif ct is None:
            lines += ["cyclictest: not installed (Debian rt-tests).", ""]
        best = spin or loop
        tgt = ["Against the targets (1 kHz, this machine, this run):"]
        if ct and "p99_us" in ct:
            r = best["lateness_us"]["p99"] / max(ct["p99_us"], 1)
            tgt.append(
                f"- p99 lateness within 2x of cyclictest's p99: {r:.2f}x ({'met' if r <= 2 else 'not met'})."
            )
        over = [loop["overruns"]] + ([spin["overruns"]] if spin else [])
        idle = ct.get("max_us", 0) < 1000 if ct else None
        tgt.append(
            f"- no overrun in {loop['ticks'] / 1000:g} s: {' / '.join(map(str, over))} "
            f"overruns ({'met' if max(over) == 0 else 'not met'}"
            + (
                ""
                if idle or idle is None
                else f"; cyclictest's own maximum latency here is {ct.get('max_us')} us: "
                "the machine is shared, not idle"
            )
            + ")."
        )
        step99 = best["stages_us"]["step"]["p99"]
        tgt.append(
            f"- tick compute p99 <= 50 us for two axes: the controller step (generator + "
            f"smoother + 2 PID) {step99} us ({'met' if step99 <= 50 else 'not met'}); "
            f"the whole tick with the simulated plant's read and sync "
            f"{best['tick_cost_us']['p99']} us."
        )
        lines += tgt + [""]
        lines += [
            "Lateness histogram, default run (us): "
            + ", ".join(f"{k}: {v}" for k, v in loop["histogram_us"].items() if v),
            "",
        ]
        if loop.get("refused"):
            lines += ["Real-time requests refused: " + "; ".join(loop["refused"]), ""]
    lines += [
        "## Soak",
        "",
        "Ten minutes of back-and-forth moves through the CAN emulator: "
        "[soak.md](soak.md), written by `scara bench soak`.",
        "",
    ]
    for name, extra in results.get("extra", {}).items():
        lines += [f"## {name}", "", extra, ""]
    write_atomic(path, lambda tmp: tmp.write_text("\n".join(lines), encoding="utf-8"), backup=False)


def run_all(loop_seconds: float = 10.0, progress: Callable[[str], None] | None = None) -> dict:
    results: dict = {"machine": machine()}
    for name, (_, fn) in BENCHES.items():
        if progress:
            progress(name)
        results[name] = fn()
    if progress:
        progress(f"loop + cyclictest ({loop_seconds:g} s each)")
    results["loop"] = bench_loop(seconds=loop_seconds)
    results["loop_command"] = f"scara bench loop --seconds {loop_seconds:g} --json"
    if progress:
        progress(f"loop, spinning the whole period ({loop_seconds:g} s)")
    results["loop_spin"] = bench_loop(
        seconds=loop_seconds, opts=RtOptions(spin_s=1e-3, lateness_faults_after=10**9)
    )
    results["loop_spin_command"] = f"scara bench loop --seconds {loop_seconds:g} --spin-us 1000 --json"
    results["cyclictest"] = cyclictest(seconds=loop_seconds)
    return results


def dumps(doc: dict) -> str:
    return json.dumps(doc, indent=2)
