"""Run independent simulations on the machine's cores, in order, with progress."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import TYPE_CHECKING, TypeVar

from tools.blas import limit_blas_threads
from tools.malloc import keep_freed_memory

if TYPE_CHECKING:
    from sim_backend.physics.robots import RobotParams

T = TypeVar("T")
R = TypeVar("R")


def _worker_start(snapshot: list) -> None:
    """A pool worker: one BLAS thread, freed memory kept, the parent's discretization tables,
    the plant's compiled tick (``plant.compiled_linear_step``)."""
    from sim_backend.physics.plant import compiled_linear_step, install_cache

    limit_blas_threads()
    keep_freed_memory()
    install_cache(snapshot)
    compiled_linear_step()


def warm_plants(moves: Iterable[tuple[RobotParams, float, float]], dt: float = 1e-3) -> None:
    """Fill this process's discretization tables for R moves (robot, from rad, to rad) before a
    pool starts, so that its workers do not each compute the same matrix exponentials."""
    from sim_backend.physics.plant import Plant

    spans: dict[RobotParams, list[float]] = {}
    for robot, a, b in moves:
        lo_hi = spans.setdefault(robot, [min(a, b), max(a, b)])
        lo_hi[0], lo_hi[1] = min(lo_hi[0], a, b), max(lo_hi[1], a, b)
    for robot, (lo, hi) in spans.items():
        Plant(robot, dt).warm_up(lo, hi)


#: How often (and how far apart, s) ``free_cores`` reads the kernel's count of running tasks
RUNNING_SAMPLES, RUNNING_GAP_S = 5, 0.002


def running_tasks() -> int:
    """The kernel's count of tasks running or ready to run, now (``/proc/loadavg``'s fourth field:
    the instantaneous count the load average is an average of), this process's reading thread
    included; 0 where the file is not there."""
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            return int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return 0


def free_cores() -> int:
    """The cores this process may use (its affinity mask: ``taskset``, a container's cpuset) that
    no other task is running on: the mask's size less the other runnable tasks, the median of
    ``RUNNING_SAMPLES`` reads ``RUNNING_GAP_S`` apart (one read sees a moment), at least 1.  As
    ``make -l``: a second copy of a sweep, or any other job, leaves this one fewer workers, so
    the cores are not asked for twice (4 processes on 2 cores, each pool's start-up and memory
    for nothing); on an idle machine every core of the mask."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    reads = []
    for k in range(RUNNING_SAMPLES):
        if k:
            time.sleep(RUNNING_GAP_S)
        reads.append(running_tasks())
    others = max(0, sorted(reads)[len(reads) // 2] - 1)
    return max(1, cores - others)


def map_jobs(
    fn: Callable[[T], R],
    jobs: Iterable[T],
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``[fn(j) for j in jobs]``, on up to ``workers`` processes (default: ``free_cores()``, the
    cores no other task is running on; a sweep's rows do not depend on the workers).

    ``fn`` must be a module-level function (it is pickled to the workers).
    """
    jobs = list(jobs)
    if len(jobs) > 1:
        workers = workers or free_cores()
    workers = min(workers or 1, max(1, len(jobs)))
    rows: list[R] = []
    if workers > 1 and len(jobs) > 1:
        from sim_backend.physics.plant import cache_snapshot

        # the workers start with this process's discretization tables (warm_plants fills them)
        with ProcessPoolExecutor(
            max_workers=workers, initializer=_worker_start, initargs=(cache_snapshot(),)
        ) as pool:
            for row in pool.map(fn, jobs, chunksize=4):
                rows.append(row)
                if progress:
                    progress(len(rows), len(jobs))
    else:
        from sim_backend.physics.plant import compiled_linear_step

        compiled_linear_step()  # as in a worker: a sweep's numbers do not depend on the workers
        for job in jobs:
            rows.append(fn(job))
            if progress:
                progress(len(rows), len(jobs))
    return rows
