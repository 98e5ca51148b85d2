"""The arm set of Tao et al.: outer arm L2 and end-effector Lt on belts B1/B2 (Eq. 5, Table 1).

Generalised coordinates (Sec. 2.1): ``theta2`` = q1, the outer arm's angle about its static
position (rotational stiffness of B1); ``thetat`` = q2, the end-effector's angle about its static
position relative to L2 (B2).  The laser measures ``theta2 + thetat`` (Fig. 5).

Eq. (5), with M1, M2 the generalised torques::

    M(phi) q'' + C q' + K q = [M1, M2]
    M11 = m2 l2^2 + I2 + It + mt l3^2
    M12 = M21 = It - mt l3 lt cos(phi)
    M22 = mt lt^2 + It
    C = diag(c1, c2),  K = diag(k1, k2)

State order as Eq. (6): x = [theta2', thetat', theta2, thetat].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg


@dataclass(frozen=True)
class ArmGeometry:
    """Masses (kg), lengths (m) and inertias (kg m^2) of L2 and Lt, Table 1 names."""

    m2: float
    mt: float
    l2: float
    lt: float
    I2: float
    It: float
    l3: float


@dataclass(frozen=True)
class BeltParams:
    """Damping (N m s/rad) and rotational stiffness (N m/rad) of B1 and B2, Eq. (2)-(3)."""

    c1: float
    c2: float
    k1: float
    k2: float

    def scaled(self, damping: float = 1.0, stiffness: float = 1.0) -> BeltParams:
        return BeltParams(self.c1 * damping, self.c2 * damping, self.k1 * stiffness, self.k2 * stiffness)


#: Table 1 of the paper, "Physical Parameters of A SCARA Robot".
TABLE1 = ArmGeometry(m2=0.533, mt=0.533, l2=0.115, lt=0.095, I2=0.0035, It=0.00137, l3=0.19)

#: Sec. 3.2, the identified parameters "for one of the robots".
IDENTIFIED = BeltParams(c1=0.293, c2=0.1, k1=439.0, k2=167.5)


@dataclass(frozen=True)
class NaturalMode:
    """One lightly damped mode of Eq. (5): natural frequency (Hz) and damping ratio."""

    frequency_hz: float
    damping_ratio: float


def _mass_entries(geom: ArmGeometry, phi: float) -> tuple[float, float, float]:
    """M11, M12 (= M21) and M22 of Eq. (5), kg m^2."""
    m11 = geom.m2 * geom.l2**2 + geom.I2 + geom.It + geom.mt * geom.l3**2
    m12 = geom.It - geom.mt * geom.l3 * geom.lt * math.cos(phi)
    m22 = geom.mt * geom.lt**2 + geom.It
    return m11, m12, m22


def mass_matrix(geom: ArmGeometry, phi: float) -> np.ndarray:
    """M(phi) of Eq. (5), 2x2, kg m^2."""
    m11, m12, m22 = _mass_entries(geom, phi)
    return np.array([[m11, m12], [m12, m22]])


def stiffness_damping(belts: BeltParams) -> tuple[np.ndarray, np.ndarray]:
    """K and C of Eq. (5), 2x2 each."""
    return np.diag([belts.k1, belts.k2]), np.diag([belts.c1, belts.c2])


def inverse_mass_matrices(geoms: Sequence[ArmGeometry], phis: Sequence[float]) -> np.ndarray:
    """M(phi)^-1 of Eq. (5) for each (geometry, phi) pair: (n, 2, 2), 1/(kg m^2)."""
    # One batched inverse (the same LAPACK solve per matrix as inverting them one by one: the
    # same numbers, bitwise; tests/test_vectorised_responses.py); the diagnosis' fits call this
    # about a thousand times a set.
    e = np.array([_mass_entries(g, phi) for g, phi in zip(geoms, phis, strict=True)]).reshape(-1, 3)
    m = np.stack([e[:, 0], e[:, 1], e[:, 1], e[:, 2]], axis=-1).reshape(-1, 2, 2)
    return np.linalg.inv(m)


def state_matrix(minv: np.ndarray, c: np.ndarray, k: np.ndarray) -> np.ndarray:
    """A of Eq. (6) for a stack of M^-1 (n, 2, 2): [[-M^-1 C, -M^-1 K], [I, 0]], x = [q1', q2', q1, q2].

    The one construction of Eq. (6) in the project: the plant, the identification and the
    diagnosis all build their A from here.  ``c`` and ``k`` are 2x2 (Eq. 3 and Eq. 2).
    """
    a = np.zeros((minv.shape[0], 4, 4))
    a[:, 0:2, 0:2] = -minv @ c
    a[:, 0:2, 2:4] = -minv @ k
    a[:, 2, 0] = a[:, 3, 1] = 1.0
    return a


def state_space(geom: ArmGeometry, belts: BeltParams, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """A (4x4) and B (4x2) of Eq. (6): x' = A x + B [M1, M2], x = [q1', q2', q1, q2]."""
    minv = inverse_mass_matrices([geom], [phi])
    k, c = stiffness_damping(belts)
    b = np.zeros((4, 2))
    b[0:2, :] = minv[0]
    return state_matrix(minv, c, k)[0], b


def modes(geom: ArmGeometry, belts: BeltParams, phi: float) -> list[NaturalMode]:
    """The two modes of Eq. (5) at ``phi``, lowest first (eigenvalues of A)."""
    a, _ = state_space(geom, belts, phi)
    return modes_of_eigenvalues(np.linalg.eigvals(a))


def modes_of_eigenvalues(eigs: np.ndarray) -> list[NaturalMode]:
    """Frequency |s|/2pi and damping ratio -Re(s)/|s| of each complex pair, lowest first."""
    out = [NaturalMode(abs(s) / (2 * math.pi), -s.real / abs(s)) for s in eigs if s.imag > 0]
    return sorted(out, key=lambda m: m.frequency_hz)


def transfer_functions(
    geom: ArmGeometry, belts: BeltParams, phi: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta2(s)/M1(s) and thetat(s)/M1(s) of Eq. (5) (Sec. 4.1): (num_theta2, num_thetat, den).

    Coefficients in descending powers of s, the denominator monic (as the paper prints it).
    """
    m = mass_matrix(geom, phi)
    k, c = stiffness_damping(belts)
    # det(M s^2 + C s + K) and the adjugate's first column, by polynomial arithmetic.
    p = [[np.array([m[i, j], c[i, j], k[i, j]]) for j in range(2)] for i in range(2)]
    den: np.ndarray = np.polysub(np.polymul(p[0][0], p[1][1]), np.polymul(p[0][1], p[1][0]))
    num2 = p[1][1]
    numt = -p[1][0]
    lead = den[0]
    return num2 / lead, numt / lead, den / lead


def discretize(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    e = scipy.linalg.expm(aug * dt)
    return e[:n, :n], e[:n, n:]
