"""Least-squares complex-frequency (LSCF) estimator, swept over model order.

Common-denominator model of all outputs in the z-domain, H_o(w) = N_o(z) / A(z) with real
polynomial coefficients, z = e^{i w ts'}; the band [0, fmax] is mapped onto the upper unit half
circle (ts' = 1 / (2 fmax)) for conditioning. The linearized least-squares problem
min sum_o sum_k |N_o(z_k) - H_o(w_k) A(z_k)|^2 is reduced to the denominator by eliminating the
numerators: M = sum_o (T_o - S_o' R^-1 S_o), and solved with the highest coefficient fixed to 1
(Guillaume, Verboven et al., "A poly-reference implementation of the LSCF estimator", IMAC 2003;
single reference here, so the poly-reference form reduces to this one). M is built once at the
highest order; every lower order uses its leading block, so the sweep costs one small solve and
one polynomial root-finding per order.
"""

from __future__ import annotations

import numpy as np

from .poles import PoleSet, physical, s_from_z


def lscf_sweep(
    frequency: np.ndarray,
    h: np.ndarray,
    ts: float,
    orders: list[int],
    fmax_model: float | None = None,
    weight: np.ndarray | None = None,
) -> list[PoleSet]:
    """Poles (and LSFD residues) for each denominator order in ``orders`` (even numbers).

    ``frequency`` (Hz) and ``h`` (outputs, lines) are the band to fit; ``ts`` is the record's
    sample period (for the residues' sampled modal model).
    """
    h = np.atleast_2d(h)
    fmax = float(fmax_model or frequency.max())
    ts_model = 1.0 / (2 * fmax * 1.02)
    n_max = max(orders)
    z = np.exp(1j * 2 * np.pi * frequency * ts_model)
    x = z[:, None] ** np.arange(n_max + 1)[None, :]
    rms = np.sqrt(np.mean(np.abs(h) ** 2, axis=1, keepdims=True))
    hs = h / np.where(rms > 0, rms, 1.0)
    w = np.ones_like(hs.real) if weight is None else np.atleast_2d(weight)
    # S' R^-1 S of every leading block from one Cholesky factor R = L L' (the leading block of L
    # is the factor of the leading block of R, and L^-1 is lower triangular): with G = L^-1 S,
    # S_k' R_k^-1 S_k = G_k' G_k for the leading k x k blocks.
    blocks = []
    for ho, wo in zip(hs, w, strict=True):
        xw = x * wo[:, None]
        xh = xw * ho[:, None]
        r_o = (xw.conj().T @ xw).real
        r_o += 1e-12 * np.trace(r_o) / len(r_o) * np.eye(len(r_o))
        s_o = -(xw.conj().T @ xh).real
        t_o = (xh.conj().T @ xh).real
        chol = np.linalg.cholesky(r_o)
        g_o = np.linalg.solve(chol, s_o)
        blocks.append((g_o, t_o, chol))
    result = []
    for n in orders:
        k = n + 1
        m = np.zeros((k, k))
        for g_o, t_o, _ in blocks:
            gk = g_o[:k, :k]
            m += t_o[:k, :k] - gk.T @ gk
        try:
            a = np.linalg.lstsq(m[:n, :n], -m[:n, n], rcond=None)[0]
        except np.linalg.LinAlgError:
            continue
        coeffs = np.append(a, 1.0)
        roots = np.roots(coeffs[::-1])
        s_all = s_from_z(roots, ts_model)
        keep = np.isin(s_all, physical(s_all, fmax))
        s, zr = s_all[keep], roots[keep]
        order = np.argsort(np.abs(s))
        s, zr = s[order], zr[order]
        # mode shapes: the numerators N_o = -R^-1 S_o a at each pole (the residue N_o / A' up to
        # a factor common to all outputs, which the MAC ignores)
        shape = np.empty((len(hs), len(s)), dtype=complex)
        for o, (g_o, _, chol) in enumerate(blocks):
            numerator = -np.linalg.solve(chol[:k, :k].T, g_o[:k, :k] @ coeffs)
            shape[o] = np.polyval(numerator[::-1], zr)
        result.append(PoleSet(order=n, s=s, shape=shape))
    return result
