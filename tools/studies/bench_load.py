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


def timed(argv: list[str], copies: int = 1) -> float:
    """Mean wall time (s) of ``copies`` simultaneous runs of ``scara argv``; a failure raises."""
    t0 = time.perf_counter()
    procs = [run_command(argv) for _ in range(copies)]
    walls = []
    for p in procs:
        _, err = p.communicate()
        walls.append(time.perf_counter() - t0)
        if p.returncode != 0:
            last = err.decode(errors="replace").strip().splitlines()[-1:] or [""]
            raise RuntimeError(f"scara {' '.join(argv)} exited {p.returncode}: {last[0]}")
    return sum(walls) / len(walls)


def peak_rss_mib_of(argv: list[str]) -> tuple[float, float]:
    """(wall s, peak resident MiB) of one run of ``scara argv``, from that child's own rusage."""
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
    return wall, usage.ru_maxrss / 1024.0


def bench_load(progress: Callable[[str], None] | None = None) -> dict:
    """Each job idle and beside a copy of itself; ``ratio`` = beside / idle (target <= 1.3)."""
    say = progress or (lambda _m: None)
    with tempfile.TemporaryDirectory() as tmp:
        set_path = str(Path(tmp) / "set48")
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
            "table2": ["table2", "--json"],
            "compare": ["compare", "--json"],
        }
        out: dict = {"ratio_target": RATIO_TARGET, "jobs": {}}
        for name, argv in jobs.items():
            say(f"{name}: alone")
            idle = timed([a.format(n="a") for a in argv])
            say(f"{name}: two copies")
            # two copies of record must not write the same folder
            if name == "record":
                t0 = time.perf_counter()
                procs = [run_command([a.format(n=f"b{i}") for a in argv]) for i in range(2)]
                for p in procs:
                    p.communicate()
                pair = time.perf_counter() - t0
            else:
                pair = timed(argv, copies=2)
            out["jobs"][name] = {
                "command": "scara " + " ".join(argv).replace(tmp, "TMP"),
                "idle_s": round(idle, 2),
                "beside_a_copy_s": round(pair, 2),
                "ratio": round(pair / idle, 2),
                "met": pair / idle <= RATIO_TARGET,
            }
    return out


def bench_growth(
    runs: tuple[int, ...] = (12, 48, 192), progress: Callable[[str], None] | None = None
) -> dict:
    """``scara diagnose`` wall time and peak memory against the number of runs in the set."""
    say = progress or (lambda _m: None)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in runs:
            path = str(Path(tmp) / f"set{n}")
            say(f"record {n} runs")
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "tools",
                    "record",
                    path,
                    "--positions",
                    str(n),
                    "--tooth-strength",
                    "0.02",
                ],
                check=True,
                capture_output=True,
            )
            say(f"diagnose {n} runs")
            wall, rss = peak_rss_mib_of(["diagnose", path, "--json"])
            rows.append({"runs": n, "diagnose_s": round(wall, 2), "peak_rss_mib": round(rss, 1)})
    per_run = [r["diagnose_s"] / r["runs"] for r in rows]
    return {
        "rows": rows,
        "seconds_per_run": [round(x, 4) for x in per_run],
        "at_most_linear": per_run[-1] <= 1.2 * per_run[0],
    }
