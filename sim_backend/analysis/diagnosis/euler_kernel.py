"""The nonlinear simulation's time loop compiled by Numba (the ``fast`` extra), the runs side by side.

``extensions._loop`` calls it when Numba is installed, else runs its NumPy form (the same
arithmetic, a handful of ufuncs per time step).  A diagnosis runs about a hundred batched
simulations of 1-2 thousand substeps each (the finite-difference Jacobians of the friction and
cubic-stiffness fits, the Gauss-Newton arrival states); in NumPy their cost is Python's per step,
here it is the arithmetic's.  ``cache=True`` keeps the compiled code beside this file (or in
Numba's user cache) so only the first run on a machine compiles it (each process still pays
about 0.2 s of CPU to load it: LLVM's start).

The friction's tanh is ``tanh``, below, not the C library's: a library call per run and substep
kept the loop from being vectorised and was 80 % of a friction fit's simulations (issue 18).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# tanh(z) rounds to exactly 1 from z = 19.06 (1 - tanh z ~ 2 exp(-2 z) is under half an ulp of 1)
TANH_ONE = 19.1
LN2_HI = 6.93147180369123816490e-01  # ln 2 in two parts (fdlibm's): n LN2_HI is exact for n < 2^11
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e00


@numba.njit(cache=True, nogil=True, inline="always")
def tanh(z: float) -> float:  # pragma: no cover - compiled (tested against math.tanh)
    """tanh(z) within a few ulps of math.tanh (tests/test_euler_tanh.py), in arithmetic only, so
    that a loop of it is vectorised: tanh |z| = e / (e + 2), e = expm1(2 |z|) = 2^n (expm1(r) + 1)
    - 1 with 2 |z| = n ln 2 + r, |r| <= ln 2 / 2, expm1(r) by its Taylor series to r^14 (the first
    term left out is under 1e-19) and 2^n (0 <= n <= 56) by selects; +-1 from TANH_ONE on, nan
    stays nan, the sign of z kept (-0.0 too)."""
    a = abs(z)
    x = 2.0 * min(a, TANH_ONE)
    n = float(math.floor(x * INV_LN2 + 0.5))
    r = (x - n * LN2_HI) - n * LN2_LO
    p = 1.0 / 87178291200.0  # 1 / 14!
    p = p * r + 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    em = r + r * r * p  # expm1(r)
    two_n = 1.0  # 2^n, n = 32 b5 + ... + b0, each bit a select (exact: powers of two)
    m = n
    for bit in (32.0, 16.0, 8.0, 4.0, 2.0, 1.0):
        on = m >= bit
        two_n *= 2.0**bit if on else 1.0
        m -= bit if on else 0.0
    e = two_n * em + (two_n - 1.0)  # expm1(2 |z|), no cancellation: both terms >= 0
    t = 1.0 if a >= TANH_ONE else e / (e + 2.0)
    return math.copysign(t, z)


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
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
    use_drive: bool,
    eps: np.ndarray,
    substeps: int,
    diverged_state: float,
    diverged_value: float,
) -> None:  # pragma: no cover - compiled (its results are tested against the loop form)
    """out[k, :, r] = c[:, :, r] @ (state of run r at sample k): x_next = x adt + drive + torques(x) bqt.

    Every array runs-last (the batch's simulations along the last, contiguous axis): x (s, runs)
    initial states; out (n, o, runs); c (o, s, runs); drive (n, s, runs); adt (s, s, runs);
    bqt (2, s, runs); fk, kk (2, runs); eps (runs,) the friction's smoothing.
    Without ``use_drive`` (no inputs: a zero drive) ``drive``
    is not read.  Each innermost loop walks the runs of one row, which the
    compiler turns into vector instructions (the runs are independent); per run the arithmetic is
    the run-by-run loop's, in its order, except the friction's tanh (``tanh`` here, within a few
    ulps of the library's that the NumPy loop calls: module doc).  A state component that is not
    finite or beyond ``diverged_state`` is recorded as ``diverged_value`` from that sample on
    (``extensions._propagate`` does the same in NumPy)."""
    s, nb = x.shape
    n, o = out.shape[0], out.shape[1]
    xs = x.copy()
    xn = np.empty((s, nb))
    held = np.empty((s, nb))
    lost = np.zeros((s, nb))
    t0 = np.zeros(nb)
    t1 = np.zeros(nb)
    for k in range(n):
        for j in range(s):
            xj, lj, hj = xs[j], lost[j], held[j]
            for r in range(nb):
                v = xj[r]
                if not (abs(v) <= diverged_state):  # nan compares False
                    lj[r] = 1.0
                hj[r] = diverged_value if lj[r] != 0.0 else v
        for m in range(o):
            om = out[k, m]
            for r in range(nb):
                om[r] = 0.0
            for j in range(s):
                cmj, hj = c[m, j], held[j]
                for r in range(nb):
                    om[r] += cmj[r] * hj[r]
        if k == n - 1:
            break
        dk = drive[k + 1] if use_drive else drive[0]
        for _ in range(substeps):
            for j in range(s):
                xj = xn[j]
                for r in range(nb):
                    xj[r] = 0.0
                for i in range(s):
                    xi, aij = xs[i], adt[i, j]
                    for r in range(nb):
                        xj[r] += xi[r] * aij[r]
                if use_drive:
                    dj = dk[j]
                    for r in range(nb):
                        xj[r] += dj[r]
            if use_f or use_k:
                for r in range(nb):
                    t0[r] = 0.0
                    t1[r] = 0.0
                if use_f:
                    f0, f1, v0, v1 = fk[0], fk[1], xs[0], xs[1]
                    for r in range(nb):
                        t0[r] -= f0[r] * tanh(v0[r] / eps[r])
                        t1[r] -= f1[r] * tanh(v1[r] / eps[r])
                if use_k:
                    k0, k1, q0, q1 = kk[0], kk[1], xs[2], xs[3]
                    for r in range(nb):
                        t0[r] -= k0[r] * q0[r] * q0[r] * q0[r]
                        t1[r] -= k1[r] * q1[r] * q1[r] * q1[r]
                for j in range(s):
                    xj, b0, b1 = xn[j], bqt[0, j], bqt[1, j]
                    for r in range(nb):
                        xj[r] += t0[r] * b0[r] + t1[r] * b1[r]
            xs, xn = xn, xs
