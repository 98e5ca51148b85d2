"""Run independent simulations on the machine's cores, in order, with progress."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

from tools.blas import limit_blas_threads

T = TypeVar("T")
R = TypeVar("R")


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
        with ProcessPoolExecutor(max_workers=workers, initializer=limit_blas_threads) as pool:
            for row in pool.map(fn, jobs, chunksize=4):
                rows.append(row)
                if progress:
                    progress(len(rows), len(jobs))
    else:
        for job in jobs:
            rows.append(fn(job))
            if progress:
                progress(len(rows), len(jobs))
    return rows
