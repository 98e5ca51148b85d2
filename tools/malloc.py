"""Freed memory kept in the process: the analysis allocates and frees arrays of 1-30 MB by the thousand.

With glibc's defaults a freed block that large goes back to the system (``munmap``, or the heap
trimmed once its free top passes twice the last such block), and the next array of that size is
faulted in page by page again: a 48-run diagnosis of a set with torques took 820 000 page faults
and 1.5 s of system time for 290 MB of peak memory; two copies side by side fought over the
kernel's page-fault path and the memory bus (``scara bench load``, docs/benchmarks.md).
``keep_freed_memory`` fixes the two thresholds (``mallopt``): blocks up to 32 MB (glibc's largest
setting) come from the heap, and the heap is trimmed only past 256 MB of free top.  The peak
memory is the same; what is freed is reused instead of faulted in again.  Variables the user has
set (``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``) are left as they are; children
started afterwards get the same settings through them.
"""

from __future__ import annotations

import ctypes
import os
import sys
from typing import Any

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 1024 * 1024  # DEFAULT_MMAP_THRESHOLD_MAX on 64-bit: glibc refuses more
TRIM_THRESHOLD = 256 * 1024 * 1024
_SETTINGS = (
    ("MALLOC_MMAP_THRESHOLD_", M_MMAP_THRESHOLD, MMAP_THRESHOLD),
    ("MALLOC_TRIM_THRESHOLD_", M_TRIM_THRESHOLD, TRIM_THRESHOLD),
)


def _mallopt() -> Any:
    """glibc's ``mallopt``, or None (another C library or system)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return None


def keep_freed_memory() -> bool:
    """Set the thresholds in this process (glibc on Linux) and, through the environment, in the
    children it starts afterwards.

    Returns True when this process' allocator took both (False with another C library or system,
    or where the user set one: glibc read that at start)."""
    mallopt = _mallopt()
    took = mallopt is not None
    for name, param, value in _SETTINGS:
        if name in os.environ:
            took = False
            continue
        os.environ[name] = str(value)
        if mallopt is None or mallopt(param, value) != 1:
            took = False
    return took
