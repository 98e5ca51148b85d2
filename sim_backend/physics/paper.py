"""Reconciliation of the paper's printed transfer functions (Sec. 4.1) with its own Eq. (5).

The paper prints theta2(s)/Mm(s) and thetai(s)/Mm(s) with a common denominator.  With Table 1
and the identified c1, c2, k1, k2, Eq. (5) gives (monic) denominator coefficients

    a3 = (M11 c2 + M22 c1) / det M,   a2 = (M11 k2 + M22 k1 + c1 c2) / det M,
    a1 = (c1 k2 + c2 k1) / det M,     a0 = k1 k2 / det M,

with det M = M11 M22 - M12(phi)^2 the only phi dependence.  Each printed coefficient therefore
asks for one det M; the functions here say which, and whether any phi reaches it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_backend.physics.arm import ArmGeometry, BeltParams, NaturalMode, mass_matrix, modes_of_eigenvalues

#: Sec. 4.1, theta2(s)/Mm(s) and thetai(s)/Mm(s) as printed.
PAPER_NUM_THETA2 = np.array([0.00289, -0.008892, 423.2, -10580.0])
PAPER_NUM_THETAI = np.array([0.00105, -0.05101, 163.4, -3268.0])
PAPER_DEN = np.array([1.0, 16.16, 157100.0, 1695000.0, 1275000000.0])


@dataclass(frozen=True)
class CoefficientCheck:
    power: int  # s^power
    paper: float
    model_at_phi: dict[float, float]  # phi_deg -> model coefficient
    det_needed: float  # det M the paper's value asks for
    det_range: tuple[float, float]  # det M over all phi
    reachable: bool


def denominator(geom: ArmGeometry, belts: BeltParams, phi: float) -> np.ndarray:
    m = mass_matrix(geom, phi)
    det = float(np.linalg.det(m))
    c1, c2, k1, k2 = belts.c1, belts.c2, belts.k1, belts.k2
    return np.array(
        [
            1.0,
            (m[0, 0] * c2 + m[1, 1] * c1) / det,
            (m[0, 0] * k2 + m[1, 1] * k1 + c1 * c2) / det,
            (c1 * k2 + c2 * k1) / det,
            k1 * k2 / det,
        ]
    )


def paper_modes() -> list[NaturalMode]:
    return modes_of_eigenvalues(np.roots(PAPER_DEN))


def paper_zeros() -> np.ndarray:
    return np.roots(PAPER_NUM_THETA2)


def det_range(geom: ArmGeometry) -> tuple[float, float]:
    """det M(phi) over all phi: largest at M12 = 0, smallest at |M12| largest."""
    m11 = float(mass_matrix(geom, 0.0)[0, 0])
    m22 = float(mass_matrix(geom, 0.0)[1, 1])
    m12_max = geom.It + geom.mt * geom.l3 * geom.lt  # cos(phi) = -1
    m12_min = 0.0 if geom.It <= geom.mt * geom.l3 * geom.lt else geom.It - geom.mt * geom.l3 * geom.lt
    return m11 * m22 - m12_max**2, m11 * m22 - m12_min**2


def check_coefficients(
    geom: ArmGeometry, belts: BeltParams, phis_deg: tuple[float, ...] = (0.0, 45.0, 90.0)
) -> list[CoefficientCheck]:
    """For each denominator coefficient: the paper's value, the model's, the det M it needs."""
    m = mass_matrix(geom, 0.0)
    c1, c2, k1, k2 = belts.c1, belts.c2, belts.k1, belts.k2
    numerators = {
        3: m[0, 0] * c2 + m[1, 1] * c1,
        2: m[0, 0] * k2 + m[1, 1] * k1 + c1 * c2,
        1: c1 * k2 + c2 * k1,
        0: k1 * k2,
    }
    lo, hi = det_range(geom)
    out = []
    for power, num in numerators.items():
        paper = float(PAPER_DEN[4 - power])
        model = {p: float(denominator(geom, belts, math.radians(p))[4 - power]) for p in phis_deg}
        need = float(num / paper)
        out.append(CoefficientCheck(power, paper, model, need, (lo, hi), lo <= need <= hi))
    return out
