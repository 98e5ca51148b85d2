"""Run independent simulations on the machine's cores, in order, with progress."""

from __future__ import annotations

import os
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


def map_jobs(
    fn: Callable[[T], R],
    jobs: Iterable[T],
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``[fn(j) for j in jobs]``, on up to ``workers`` processes (default: up to 2 cores).

    ``fn`` must be a module-level function (it is pickled to the workers).
    """
    jobs = list(jobs)
    workers = workers or min(2, os.cpu_count() or 1)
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
