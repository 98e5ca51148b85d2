"""The plant's linear tick compiled by Numba (the ``fast`` extra): interpolation and update in one call.

``Plant.step`` calls it when Numba is installed, else runs its NumPy form: ``[Ad | Bd]``
interpolated between two grid points into a buffer, then ``Ad @ x + Bd @ u``, five ufunc and
BLAS calls on 8 x 12 arrays whose cost is their dispatch, not their arithmetic.  Here each
element of the interpolated matrix is the NumPy form's (``slope * w + row``), and each product is
summed in index order (BLAS sums in its own order: the two forms differ in the last bits, of
order 1e-16 of the state; ``tests/test_hot_path_identical.py`` holds both to the traces stored
before either).  ``cache=True`` keeps the compiled code beside this file (or in Numba's user
cache) so only the first run on a machine compiles it.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, boundscheck=False)
def linear_step(
    row: np.ndarray,
    slope: np.ndarray,
    w: float,
    interpolate: bool,
    x: np.ndarray,
    u: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled (its results are tested against the NumPy form)
    """The next state into ``out`` (not ``x``): ``A x + B u`` with ``[A | B] = slope * w + row``
    (``row`` alone without ``interpolate``); ``row`` and ``slope`` are n x (n + m), x and out
    have n elements, u m.  Written into the caller's buffer: a returned array costs its
    allocation and Numba's boxing of it, about as much as the arithmetic's call."""
    n = x.shape[0]
    m = u.shape[0]
    for i in range(n):
        ax = 0.0
        for j in range(n):
            a = slope[i, j] * w + row[i, j] if interpolate else row[i, j]
            ax += a * x[j]
        bu = 0.0
        for j in range(m):
            b = slope[i, n + j] * w + row[i, n + j] if interpolate else row[i, n + j]
            bu += b * u[j]
        out[i] = ax + bu
