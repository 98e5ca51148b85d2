"""One BLAS thread per process: the work here is many small matrices, on a machine shared by jobs.

OpenBLAS starts a thread per core even for 8x8 products; with two processes on two cores (the
pool's workers, or any other job) the threads spin against each other and a 17 us ``expm``
takes milliseconds.  ``limit_blas_threads`` sets the thread count before numpy loads (through
the libraries' environment variables) or, once it has loaded, through ``threadpoolctl``.
``SCARA_BLAS_THREADS`` (an integer) allows more for a single large job.
"""

from __future__ import annotations

import os
import sys

ENV = "SCARA_BLAS_THREADS"
_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def wanted_threads() -> int:
    """The thread count asked for: ``SCARA_BLAS_THREADS`` if set to a positive integer, else 1."""
    text = os.environ.get(ENV, "").strip()
    if text.isdigit() and int(text) > 0:
        return int(text)
    return 1


def limit_blas_threads(n: int | None = None) -> int:
    """Limit BLAS to ``n`` threads (default ``wanted_threads()``) in this process and its children.

    Variables the user has set are left as they are.  Returns the count asked for."""
    n = n or wanted_threads()
    for name in _VARIABLES:
        os.environ.setdefault(name, str(n))
    if "numpy" in sys.modules:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:  # an installation without it keeps the library's own count
            return n
        threadpool_limits(n)
    return n
