"""Eigensystem realization algorithm (ERA, Juang and Pappa 1985) on the impulse response.

The impulse response is the inverse FFT of the FRF on its uniform grid 0..Nyquist (lines the
FRF lacks are interpolated). For a periodic (multisine) FRF this is the periodic impulse response,
a sum of the same damped exponentials as the structure's, so the sampled poles are unbiased.
One SVD of the block Hankel matrix H0 = [h(1+i+j)] serves every order n of the sweep:
A_n = S_n^-1/2 U_n' H1 V_n S_n^-1/2, C_n = (U_n S_n^1/2)[:outputs], mode shapes C_n psi.
"""

from __future__ import annotations

import numpy as np

from .frf import FRF
from .poles import PoleSet, physical, s_from_z


def impulse_response(frf: FRF) -> np.ndarray:
    """(outputs, L) impulse response from H1 on the uniform grid of its resolution."""
    f = frf.frequency
    df = float(np.min(np.diff(f))) if len(f) > 1 else float(f[0])
    nyquist = 0.5 / frf.ts
    lines = int(round(nyquist / df))
    grid = np.arange(lines + 1) * df
    h = np.empty((frf.outputs, lines + 1), dtype=complex)
    for o in range(frf.outputs):
        h[o] = np.interp(grid, f, frf.h1[o].real) + 1j * np.interp(grid, f, frf.h1[o].imag)
    h[:, 0] = h[:, 0].real
    h[:, -1] = h[:, -1].real
    return np.fft.irfft(h, 2 * lines, axis=1) / frf.ts * frf.ts  # unit-free: samples of h


def era_sweep(frf: FRF, orders: list[int], fmax: float) -> list[PoleSet]:
    """Poles and mode shapes for each state dimension in ``orders``."""
    irf = impulse_response(frf)
    outputs, length = irf.shape
    n_max = max(orders)
    rows = max(2, int(np.ceil(1.5 * n_max / outputs)))
    cols = min(length - rows - 2, max(4 * n_max, length // 2 - rows))
    if cols < n_max:
        return []
    h0 = np.vstack([irf[:, 1 + i : 1 + i + cols] for i in range(rows)])
    h1 = np.vstack([irf[:, 2 + i : 2 + i + cols] for i in range(rows)])
    u, sv, vt = np.linalg.svd(h0, full_matrices=False)
    result = []
    for n in orders:
        if n > len(sv) or sv[n - 1] <= 0:
            continue
        root = np.sqrt(sv[:n])
        a = (u[:, :n].T @ h1 @ vt[:n].T) / root[:, None] / root[None, :]
        c = (u[:outputs, :n]) * root[None, :]
        lam, psi = np.linalg.eig(a)
        s_all = s_from_z(lam, frf.ts)
        keep = np.isin(s_all, physical(s_all, fmax))
        s = s_all[keep]
        shape = (c @ psi)[:, keep]
        order = np.argsort(np.abs(s))
        result.append(PoleSet(order=n, s=s[order], shape=shape[:, order]))
    return result
