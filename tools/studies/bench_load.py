"""Speed that holds on a busy machine: each job alone, then with a second copy of it beside it.

Each job is a ``scara`` command run as its own process (``python -m tools``, start-up included,
output discarded), first alone, then two copies started together; the ratio is the mean wall
time of the pair over the time alone.  On a 2-core machine a job that keeps to one core (one
BLAS thread, one process) has a ratio near 1; one whose library threads fight over the cores
shows it here.  The diagnosis is also timed against the number of runs (growth, memory).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

#: Targets of the issue that asked for this benchmark, on this 2-core machine.
RATIO_TARGET = 1.3


def run_command(argv: list[str], env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "tools", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, **(env or {})},
    )


def timed(argv: list[str]) -> float:
    """Wall time (s) of one run of ``scara argv``; a failure raises."""
    return timed_cpu([argv])[0]


def timed_cpu(argvs: list[list[str]]) -> tuple[float, float]:
    """(mean wall s, mean CPU s) of the commands ``argvs`` started together, each from its own
    rusage (user + system, its children included).  The CPU time tells contention from sharing:
    two jobs that only share the cores take twice the wall time at the same CPU time; jobs that
    fight over memory, caches or spinning threads take more CPU beside each other."""
    t0 = time.perf_counter()
    procs = [run_command(argv) for argv in argvs]
    walls, cpus = [], []
    for p, argv in zip(procs, argvs, strict=True):
        assert p.stderr is not None
        err = p.stderr.read()
        _, status, usage = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
        walls.append(time.perf_counter() - t0)
        cpus.append(usage.ru_utime + usage.ru_stime)
        if p.returncode != 0:
            last = err.decode(errors="replace").strip().splitlines()[-1:] or [""]
            raise RuntimeError(f"scara {' '.join(argv)} exited {p.returncode}: {last[0]}")
    return sum(walls) / len(walls), sum(cpus) / len(cpus)


def peak_rss_mib_of(argv: list[str]) -> tuple[float, float, float]:
    """(wall s, peak resident MiB, CPU s) of one run of ``scara argv``, from that child's own
    rusage (the CPU time, user + system, is what a loaded machine's wall time hides)."""
    t0 = time.perf_counter()
    p = run_command(argv)
    assert p.stderr is not None
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(
            f"scara {' '.join(argv)} exited {p.returncode}: {err.decode(errors='replace')[-200:]}"
        )
    return wall, usage.ru_maxrss / 1024.0, usage.ru_utime + usage.ru_stime


def load_average() -> float:
    """The 1-minute load average (what else the shared machine was doing)."""
    return round(os.getloadavg()[0], 2)


def independent_set(folder: Path, effects: tuple[str, ...], seed: int, runs: int) -> bool:
    """A set of the test suite's independent plant (``tests/independent_plant.py``) in
    ``folder``; False where the checkout has no tests folder (an installed package)."""
    from tools.studies.bench_diagnosis import load_independent

    mod = load_independent()
    if mod is None:
        return False
    mod.make_set(folder, seed, effects, runs=runs)
    return True


#: The independent plant's set of the ``diagnose`` jobs: the slowest case (cubic stiffness, the
#: nonlinear fits), seed 3000 (docs/diagnosis.md's examples), 48 runs.
INDEPENDENT_EFFECTS = ("cubic_stiffness",)
INDEPENDENT_SEED = 3000
DIAGNOSE_TARGET_S = 5.0  # a 48-run diagnose of another simulator's data, idle
COMPARE_TARGET_S = 30.0  # scara compare, idle


def shared_s(alone_s: float, cpu_alone_s: float, cores: int, copies: int = 2) -> float:
    """The wall time of ``copies`` copies started together if the cores were shared perfectly:
    their CPU over the cores, and no less than one copy alone (a pool on every core has a ratio
    near 2 beside a copy of itself, a one-core job near 1)."""
    return max(alone_s, copies * cpu_alone_s / cores)


def bench_load(progress: Callable[[str], None] | None = None, only: tuple[str, ...] = ()) -> dict:
    """Each job idle and beside a copy of itself; ``ratio`` = beside / idle (target <= 1.3).

    The load average is taken before and after each measurement: on a shared machine a figure
    means little without it.  ``only`` runs just the named jobs."""
    say = progress or (lambda _m: None)
    with tempfile.TemporaryDirectory() as tmp:
        set_path = str(Path(tmp) / "set48")
        ind_path = Path(tmp) / "independent48"
        say("independent plant: a 48-run set (cubic stiffness, seed 3000)")
        has_independent = independent_set(ind_path, INDEPENDENT_EFFECTS, INDEPENDENT_SEED, 48)
        say("record a 48-run set")
        subprocess.run(
            [
                sys.executable,
                "-m",
                "tools",
                "record",
                set_path,
                "--positions",
                "48",
                "--tooth-strength",
                "0.02",
            ],
            check=True,
            capture_output=True,
        )
        jobs = {
            "record": ["record", str(Path(tmp) / "r{n}"), "--positions", "48"],
            "diagnose": ["diagnose", set_path, "--json"],
            "diagnose (independent)": ["diagnose", str(ind_path), "--json"],
            "table2": ["table2", "--json"],
            "compare": ["compare", "--json"],
        }
        if not has_independent:
            del jobs["diagnose (independent)"]
        if only:
            jobs = {k: v for k, v in jobs.items() if k in only or k.split(" ")[0] in only}
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        out: dict = {
            "cores": cores,
            "ratio_target": RATIO_TARGET,
            "diagnose_target_s": DIAGNOSE_TARGET_S,
            "compare_target_s": COMPARE_TARGET_S,
            "jobs": {},
        }
        for name, argv in jobs.items():
            say(f"{name}: alone")
            load0 = load_average()
            idle, cpu_idle = timed_cpu([[a.format(n="a") for a in argv]])
            load1 = load_average()
            say(f"{name}: two copies")
            # two copies of record must not write the same folder
            pair, cpu_pair = timed_cpu([[a.format(n=f"b{i}") for a in argv] for i in range(2)])
            sharing = shared_s(idle, cpu_idle, cores)
            out["jobs"][name] = {
                "command": "scara " + " ".join(argv).replace(tmp, "TMP"),
                "idle_s": round(idle, 2),
                "beside_a_copy_s": round(pair, 2),
                "ratio": round(pair / idle, 2),
                "cores_used_alone": round(cpu_idle / idle, 2),
                "shared_s": round(sharing, 2),
                "ratio_to_sharing": round(pair / sharing, 2),
                "cpu_alone_s": round(cpu_idle, 2),
                "cpu_beside_s": round(cpu_pair, 2),
                "cpu_ratio": round(cpu_pair / cpu_idle, 2),
                "met": pair / idle <= RATIO_TARGET,
                "load_alone": [load0, load1],
                "load_beside": [load1, load_average()],
            }
    return out


def bench_growth(
    runs: tuple[int, ...] = (12, 48, 192, 1000), progress: Callable[[str], None] | None = None
) -> dict:
    """``scara diagnose`` wall time and peak memory against the number of runs in the set.

    The sets are the independent plant's (cubic stiffness, seed 3000, the number of runs
    overridden), or recorded by ``scara record`` where the checkout has no tests folder."""
    say = progress or (lambda _m: None)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in runs:
            path = Path(tmp) / f"set{n}"
            say(f"a set of {n} runs")
            source = "independent"
            if not independent_set(path, INDEPENDENT_EFFECTS, INDEPENDENT_SEED, n):
                source = "record"
                argv = ["record", str(path), "--positions", str(n), "--tooth-strength", "0.02"]
                subprocess.run([sys.executable, "-m", "tools", *argv], check=True, capture_output=True)
            say(f"diagnose {n} runs")
            load0 = load_average()
            wall, rss, cpu = peak_rss_mib_of(["diagnose", str(path), "--json"])
            rows.append(
                {
                    "runs": n,
                    "set": source,
                    "diagnose_s": round(wall, 2),
                    "cpu_s": round(cpu, 2),
                    "peak_rss_mib": round(rss, 1),
                    "load": [load0, load_average()],
                }
            )
    per_run = [r["cpu_s"] / r["runs"] for r in rows]  # CPU: the wall time follows the load
    mem_per_run = [r["peak_rss_mib"] / r["runs"] for r in rows]
    return {
        "rows": rows,
        "seconds_per_run": [round(x, 4) for x in per_run],
        "at_most_linear": per_run[-1] <= 1.2 * per_run[0],
        "memory_at_most_linear": mem_per_run[-1] <= 1.2 * mem_per_run[0],
    }


def load_markdown(ld: dict, command: str) -> list[str]:
    """The section of ``bench_load``'s results (docs/benchmarks.md)."""
    lines = [
        f"Printed by `{command}`. Each job as its own process (start-up included), alone, then two "
        "copies started together; ratio = pair / alone (target <= "
        f"{ld['ratio_target']}: one BLAS thread per process, `tools/blas.py`). The load average "
        "(1 minute) before and after each measurement says what else the shared 2-core machine "
        "was running: a figure taken at load 10 is not an idle one. CPU: user + system seconds of "
        "one copy (its pool's workers included) alone and beside the other: the same CPU at twice "
        "the wall time is two jobs sharing the cores; more CPU beside a copy is contention (memory, "
        "caches, the page-fault path, spinning threads). Cores used alone: CPU / wall of the copy "
        "alone (a pool uses them all, `tools/studies/parallel.py` `free_cores`); shared: the "
        "pair's wall time if the cores were shared perfectly, max(alone, 2 x CPU alone / cores): "
        "a job on every core alone cannot beat a ratio near 2 beside a copy (the pair needs twice "
        "its CPU on the same cores), so its ratio to sharing says what the ratio cannot.",
        "",
        "| job | alone (s) | load (alone) | beside a copy (s) | load (pair) | ratio "
        "| CPU alone / beside (s) | CPU ratio | cores used alone | shared (s) | ratio to sharing "
        "| target met |",
        "|---|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for v in ld["jobs"].values():
        la, lb = v.get("load_alone", ["", ""]), v.get("load_beside", ["", ""])
        cpu = f"{v['cpu_alone_s']} / {v['cpu_beside_s']}" if "cpu_alone_s" in v else ""
        lines.append(
            f"| `{v['command']}` | {v['idle_s']} | {la[0]}-{la[1]} | {v['beside_a_copy_s']} | "
            f"{lb[0]}-{lb[1]} | {v['ratio']} | {cpu} | {v.get('cpu_ratio', '')} | "
            f"{v.get('cores_used_alone', '')} | {v.get('shared_s', '')} | {v.get('ratio_to_sharing', '')} | "
            f"{'met' if v['met'] else 'not met'} |"
        )
    lines.append("")
    return lines


def growth_markdown(gr: dict, command: str) -> list[str]:
    lines = [
        f"Printed by `{command}`.",
        "",
        "| runs | set | `scara diagnose` wall (s) | CPU (s) | peak resident (MiB) | load |",
        "|---:|---|---:|---:|---:|---|",
    ]
    for r in gr["rows"]:
        ld = r.get("load", ["", ""])
        lines.append(
            f"| {r['runs']} | {r.get('set', 'record')} | {r['diagnose_s']} | {r.get('cpu_s', '')} | "
            f"{r['peak_rss_mib']} | {ld[0]}-{ld[1]} |"
        )
    lines += [
        "",
        f"CPU seconds per run: {gr['seconds_per_run']}; time at most linear (the largest set's "
        f"per run within 1.2x of the smallest's): {'yes' if gr['at_most_linear'] else 'no'}; "
        f"memory: {'yes' if gr.get('memory_at_most_linear') else 'no'}.",
        "",
    ]
    return lines
