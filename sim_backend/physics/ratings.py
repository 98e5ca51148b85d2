"""The arm's physical limits at the motors: rated speed, peak torque over the inertia it must move.

The motors see their own inertia (``MotorParams.inertia``: rotor plus the rigid parts outside
Eq. (5)) and the Eq. (5) arm through the gears.  With the rigid-motion rates of the arm's
generalised coordinates (plant.py's excitation model: a T rotation turns the whole arm, an R
move turns L2 by -beta and Lt relative to L2 by +beta)::

    q_r' = G [omega_T, omega_R],   G = [[1/N_T, 1/N_R], [0, -1/N_R]]

the kinetic energy 1/2 q_r'^T M(phi) q_r' gives the inertia matrix at the motor shafts

    J(phi) = diag(J_T, J_R) + G^T M(phi) G          (kg m^2, 2x2, Eq. (5)'s M)

Its R-R entry carries Lt's mass at the elbow distance |l3 + lt e^(i phi)|, so it grows as the arm
extends (phi -> 0); its T-T entry is M11 / N_T^2, constant in phi in Eq. (5)'s coordinates (the
elbow's translation about the column is neglected there, docs/paper-model.md).

Limits per axis (docs/calibration.md, "Ratings"):

- v = the motor's rated speed;
- a: both axes accelerating at once, |J(phi)| a = tau_available, solved at every extension and
  the smallest kept (the worst extension); tau_available = peak torque minus what friction needs at
  rated speed (viscous + dry) and, on R, the tooth ripple's amplitude.  Gravity needs none: T and
  R turn about vertical axes.
- j = a / ``torque_rise_s``: the shortest zero-to-peak torque ramp the servo card can command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_backend.physics.arm import mass_matrix
from sim_backend.physics.robots import RobotParams

#: Extensions over which the worst case is taken: phi from fully extended to folded.
PHI_GRID = np.linspace(0.0, math.pi / 2, 91)


def rigid_jacobian(robot: RobotParams) -> np.ndarray:
    """G (2x2): the arm's rigid-motion rates [theta2', thetat'] per motor rate [omega_T, omega_R]."""
    nt, nr = robot.motor_t.gear_ratio, robot.motor_r.gear_ratio
    return np.array([[1.0 / nt, 1.0 / nr], [0.0, -1.0 / nr]])


def reflected_inertia(robot: RobotParams, phi: float) -> np.ndarray:
    """J(phi) = diag(J_T, J_R) + G^T M(phi) G: the inertia at the motor shafts (2x2, kg m^2)."""
    g = rigid_jacobian(robot)
    rotors = np.diag([robot.motor_t.inertia, robot.motor_r.inertia])
    return rotors + g.T @ mass_matrix(robot.geometry, phi) @ g


@dataclass(frozen=True, slots=True)
class AxisRating:
    """One axis's rated limits at the motor shaft, with what sets its acceleration."""

    v_max: float  # rad/s, the rated speed
    a_max: float  # rad/s^2, at the worst extension
    j_max: float  # rad/s^3
    torque_available_nm: float  # peak torque less friction (and ripple) at rated speed
    inertia_worst: float  # kg m^2, J(phi)'s diagonal entry at the worst extension
    phi_worst_rad: float  # the extension that sets a_max


def torque_available(robot: RobotParams) -> tuple[float, float]:
    """Peak torque less viscous friction at rated speed, dry friction and (R) the tooth ripple."""
    out = []
    for motor, ripple in ((robot.motor_t, 0.0), (robot.motor_r, robot.effects.tooth_strength_nm)):
        need = motor.viscous * motor.rated_speed_rad_s + motor.coulomb_nm + ripple
        out.append(motor.torque_limit_nm - need)
    return out[0], out[1]


def simultaneous_accel(inertia: np.ndarray, torque: tuple[float, float]) -> np.ndarray:
    """Accelerations both axes reach at once: |J| a = tau (each axis's torque also pays the
    coupling term of the other's acceleration, with the worse sign)."""
    return np.linalg.solve(np.abs(inertia), np.asarray(torque, dtype=float))


def rated_limits(robot: RobotParams, phis: np.ndarray = PHI_GRID) -> tuple[AxisRating, AxisRating]:
    """(T, R) rated limits; a_max is the smallest over ``phis`` (the worst extension)."""
    torque = torque_available(robot)
    if min(torque) <= 0:
        raise ValueError(f"{robot.name}: friction and ripple use the whole peak torque ({torque} N m left)")
    per_phi = [(simultaneous_accel(reflected_inertia(robot, float(p)), torque), float(p)) for p in phis]
    out = []
    for axis, motor in enumerate((robot.motor_t, robot.motor_r)):
        accel, phi = min(per_phi, key=lambda ap: ap[0][axis])
        a = float(accel[axis])
        if a <= 0:
            raise ValueError(f"{robot.name}: the axes' coupling leaves axis {axis} no acceleration")
        out.append(
            AxisRating(
                v_max=motor.rated_speed_rad_s,
                a_max=a,
                j_max=a / motor.torque_rise_s,
                torque_available_nm=torque[axis],
                inertia_worst=float(reflected_inertia(robot, phi)[axis, axis]),
                phi_worst_rad=phi,
            )
        )
    return out[0], out[1]
