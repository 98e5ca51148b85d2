"""Poles of one model order, and residues (mode shapes) of given poles by least squares (LSFD)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PoleSet:
    """The poles (upper half plane, s in rad/s) a method found at one model order, and shapes."""

    order: int
    s: np.ndarray  # complex, Im s > 0
    shape: np.ndarray  # (outputs, len(s)) complex residues, one column per pole

    @property
    def frequency(self) -> np.ndarray:
        """Undamped natural frequency |s| / 2 pi (Hz when s is in rad/s)."""
        return np.asarray(np.abs(self.s) / (2 * np.pi), dtype=float)

    @property
    def damping(self) -> np.ndarray:
        return np.asarray(-self.s.real / np.abs(self.s), dtype=float)


def s_from_z(z: np.ndarray, ts: float) -> np.ndarray:
    """s = ln(z) / ts for sampled poles z."""
    return np.asarray(np.log(z.astype(complex)) / ts, dtype=complex)


def physical(s: np.ndarray, fmax: float) -> np.ndarray:
    """Poles that can be modes: Im s > 0 (one of each conjugate pair), decaying, below fmax."""
    return np.asarray(s[(s.imag > 0) & (s.real < 0) & (np.abs(s) / (2 * np.pi) <= fmax)])


def lsfd_basis(s: np.ndarray, frequency: np.ndarray, ts: float) -> np.ndarray:
    """Columns of the sampled modal model: for each pole z_r = e^{s_r ts} the real and imaginary
    residue parts of c/(z - z_r) + conj(c)/(z - conj z_r), then a constant and z^-1 (residual
    terms for what lies outside the band)."""
    z = np.exp(2j * np.pi * frequency * ts)[:, None]
    zr = np.exp(s * ts)[None, :]
    p = 1 / (z - zr) + 1 / (z - np.conj(zr))
    q = 1j / (z - zr) - 1j / (z - np.conj(zr))
    return np.hstack([p, q, np.ones_like(z), 1 / z])


@dataclass(frozen=True)
class LSFDFit:
    """Residues (outputs, poles) of c/(z - z_r) + conj, the synthesized FRF, and each pole's
    share of the synthesized FRF magnitude at its own frequency (largest over the outputs)."""

    residues: np.ndarray
    synthesized: np.ndarray  # (outputs, lines)
    contribution: np.ndarray  # (poles,)


def lsfd(
    s: np.ndarray, frequency: np.ndarray, h: np.ndarray, ts: float, contribution: bool = True
) -> LSFDFit:
    """Least-squares residues of all outputs for the given poles (real-valued unknowns)."""
    basis = lsfd_basis(s, frequency, ts)
    scale = np.linalg.norm(basis, axis=0)
    scale[scale == 0] = 1.0
    a = basis / scale
    # normal equations of the real-valued problem [Re; Im] a coef = [Re; Im] h (a is small)
    normal = (a.conj().T @ a).real
    right = (a.conj().T @ h.T).real
    coef, *_ = np.linalg.lstsq(normal, right, rcond=1e-12)
    coef = coef / scale[:, None]
    k = len(s)
    residues = (coef[:k] + 1j * coef[k : 2 * k]).T
    synthesized = (basis @ coef).T
    # each pole's own term at its damped frequency against the whole model there
    fr = np.abs(s.imag) / (2 * np.pi)
    own = lsfd_basis(s, fr, ts)
    share = np.zeros(k)
    if k and contribution:
        whole = own @ coef  # (k lines, outputs)
        for r in range(k):
            term = own[r, r] * coef[r] + own[r, k + r] * coef[k + r]
            share[r] = float(np.max(np.abs(term) / np.maximum(np.abs(whole[r]), 1e-300)))
    return LSFDFit(residues=residues, synthesized=synthesized, contribution=share)
