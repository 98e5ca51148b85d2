"""The nonlinear simulation's time loop compiled by Numba (the ``fast`` extra), one run at a time.

``extensions._loop`` calls it when Numba is installed, else runs its NumPy form (the same
arithmetic, a handful of ufuncs per time step).  A diagnosis runs about a hundred batched
simulations of 1-2 thousand substeps each (the finite-difference Jacobians of the friction and
cubic-stiffness fits, the Gauss-Newton arrival states); in NumPy their cost is Python's per step,
here it is the arithmetic's.  ``cache=True`` keeps the compiled code beside this file (or in
Numba's user cache) so only the first run on a machine compiles it.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def euler(
    x: np.ndarray,
    out: np.ndarray,
    c: np.ndarray,
    drive: np.ndarray,
    adt: np.ndarray,
    bqt: np.ndarray,
    fk: np.ndarray,
    kk: np.ndarray,
    use_f: bool,
    use_k: bool,
    eps: float,
    substeps: int,
    diverged_state: float,
    diverged_value: float,
) -> None:  # pragma: no cover - compiled (its results are tested against the loop form)
    """out[r, k] = c[r] @ (state of run r at sample k): x_next = x adt + drive + torques(x) bqt.

    x (runs, s) initial states; out (runs, n, o); c (runs, o, s); drive (runs, n, s);
    adt (runs, s, s); bqt (runs, 2, s); fk, kk (runs, 2).  A state component that is not finite
    or beyond ``diverged_state`` is recorded as ``diverged_value`` from that sample on
    (``extensions._propagate`` does the same in NumPy)."""
    nb, n, o = out.shape
    s = x.shape[1]
    xs = np.empty(s)
    xn = np.empty(s)
    held = np.empty(s)
    lost = np.zeros(s, dtype=np.bool_)
    for r in range(nb):  # run by run: drive[r] and out[r] are walked in memory order
        for j in range(s):
            xs[j] = x[r, j]
            lost[j] = False
        for k in range(n):
            for j in range(s):
                v = xs[j]
                if not lost[j] and not (abs(v) <= diverged_state):  # nan compares False
                    lost[j] = True
                held[j] = diverged_value if lost[j] else v
            for m in range(o):
                acc = 0.0
                for j in range(s):
                    acc += c[r, m, j] * held[j]
                out[r, k, m] = acc
            if k == n - 1:
                break
            for _ in range(substeps):
                for j in range(s):
                    acc = 0.0
                    for i in range(s):
                        acc += xs[i] * adt[r, i, j]
                    xn[j] = acc + drive[r, k + 1, j]
                if use_f or use_k:
                    t0 = 0.0
                    t1 = 0.0
                    if use_f:
                        t0 -= fk[r, 0] * math.tanh(xs[0] / eps)
                        t1 -= fk[r, 1] * math.tanh(xs[1] / eps)
                    if use_k:
                        t0 -= kk[r, 0] * xs[2] * xs[2] * xs[2]
                        t1 -= kk[r, 1] * xs[3] * xs[3] * xs[3]
                    for j in range(s):
                        xn[j] += t0 * bqt[r, 0, j] + t1 * bqt[r, 1, j]
                for j in range(s):
                    xs[j] = xn[j]
