"""The identified Eq. (5) model, out: SciPy systems at a given phi, and files MATLAB and SciPy read.

The model is Eq. (6) with the identified c1 c2 k1 k2 and the set's geometry:

    x = [q1', q2', q1, q2]   (rad/s, rad/s, rad, rad)
    u = [M1, M2]             (N m on L2 and on Lt, Eq. 4)
    y = [theta2, theta_ee] = [q1, q1 + q2]   (rad; the laser sees theta_ee)

``state_space_at(model, phi)`` gives a ``scipy.signal.StateSpace``, ``dlti_at`` its exact
zero-order-hold discretization, ``control_at`` a python-control system where that optional
package is installed.  ``export`` writes a JSON or a MATLAB ``.mat`` file with the parameters and
their standard errors, the modes over phi and the continuous and discrete matrices on a phi grid.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
import scipy.signal

from sim_backend.physics.arm import ArmGeometry, BeltParams, discretize, modes, state_space

STATE_NAMES = ("q1_dot_rad_s", "q2_dot_rad_s", "q1_rad", "q2_rad")
INPUT_NAMES = ("M1_Nm", "M2_Nm")
OUTPUT_NAMES = ("theta2_rad", "theta_ee_rad")
C_OUT = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
D_OUT = np.zeros((2, 2))


@dataclass(frozen=True)
class ArmModel:
    """What identification gives: Eq. (5)'s parameters, their standard errors, the geometry."""

    belts: BeltParams
    std_errors: dict[str, float]
    geometry: ArmGeometry
    sample_period_s: float


def matrices_at(model: ArmModel, phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    a, b = state_space(model.geometry, model.belts, phi)
    return a, b, C_OUT.copy(), D_OUT.copy()


def state_space_at(model: ArmModel, phi: float) -> scipy.signal.StateSpace:
    """The continuous model at ``phi`` (rad)."""
    return scipy.signal.StateSpace(*matrices_at(model, phi))


def dlti_at(model: ArmModel, phi: float, dt: float | None = None) -> scipy.signal.StateSpace:
    """The exact zero-order-hold model at ``phi``, period ``dt`` (default the set's sample period)."""
    dt = dt or model.sample_period_s
    a, b, c, d = matrices_at(model, phi)
    ad, bd = discretize(a, b, dt)
    return scipy.signal.StateSpace(ad, bd, c, d, dt=dt)


def control_at(model: ArmModel, phi: float) -> Any:
    """A python-control ``StateSpace`` at ``phi``; ImportError names the package when it is absent."""
    try:
        import control
    except ImportError as exc:
        raise ImportError("python-control is not installed: pip install control") from exc
    a, b, c, d = matrices_at(model, phi)
    return control.ss(
        a, b, c, d, inputs=list(INPUT_NAMES), outputs=list(OUTPUT_NAMES), states=list(STATE_NAMES)
    )


def phi_grid(lo_rad: float, hi_rad: float, points: int = 19) -> np.ndarray:
    return np.linspace(lo_rad, hi_rad, points)


def document(model: ArmModel, phis: np.ndarray) -> dict[str, Any]:
    """Everything ``export`` writes, as plain numbers and lists."""
    conts, discs, mode_rows = [], [], []
    for phi in phis:
        a_c, b_c, _, _ = matrices_at(model, float(phi))
        ad, bd = discretize(a_c, b_c, model.sample_period_s)
        conts.append((a_c, b_c))
        discs.append((ad, bd))
        mode_rows.append(
            [[m.frequency_hz, m.damping_ratio] for m in modes(model.geometry, model.belts, float(phi))]
        )
    belts = model.belts
    return {
        "format": "scara-vibration arm model 1",
        "equation": "Eq. (5)/(6) of Tao et al.: x' = A x + B u, y = C x + D u",
        "parameters": {"c1": belts.c1, "c2": belts.c2, "k1": belts.k1, "k2": belts.k2},
        "parameter_units": {"c1": "N m s/rad", "c2": "N m s/rad", "k1": "N m/rad", "k2": "N m/rad"},
        "std_errors": dict(model.std_errors),
        "geometry": {k: getattr(model.geometry, k) for k in ("m2", "mt", "l2", "lt", "I2", "It", "l3")},
        "states": list(STATE_NAMES),
        "inputs": list(INPUT_NAMES),
        "outputs": list(OUTPUT_NAMES),
        "phi_rad": [float(p) for p in phis],
        "modes": {"columns": ["frequency_hz", "damping_ratio"], "per_phi": mode_rows},
        "sample_period_s": model.sample_period_s,
        "A": np.stack([x[0] for x in conts]).tolist(),
        "B": np.stack([x[1] for x in conts]).tolist(),
        "C": C_OUT.tolist(),
        "D": D_OUT.tolist(),
        "Ad": np.stack([x[0] for x in discs]).tolist(),
        "Bd": np.stack([x[1] for x in discs]).tolist(),
    }


def export(model: ArmModel, path: str | Path, phis: np.ndarray) -> Path:
    """Write ``path`` (.json or .mat); the caller has checked that its folder exists."""
    path = Path(path)
    doc = document(model, phis)
    if path.suffix == ".json":
        path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    elif path.suffix == ".mat":
        mat: dict[str, Any] = {
            k: np.asarray(doc[k]) for k in ("phi_rad", "A", "B", "C", "D", "Ad", "Bd", "sample_period_s")
        }
        mat.update({k: float(v) for k, v in doc["parameters"].items()})
        mat.update({f"{k}_std": float(v) for k, v in doc["std_errors"].items() if math.isfinite(v)})
        mat["modes"] = np.asarray(doc["modes"]["per_phi"])
        for key in ("states", "inputs", "outputs"):
            mat[key] = np.array(doc[key], dtype=object)
        scipy.io.savemat(path, mat, oned_as="column")
    else:
        raise ValueError(f"{path}: the model is written as .json or .mat, not {path.suffix or 'no suffix'}")
    return path
