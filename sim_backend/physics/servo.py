"""The motor position loop as a linear discrete system: closed-loop poles and damping ratio.

Motor J theta'' = tau - b theta' discretised exactly (ZOH, period T); the servo-card PID of
``controller.pid`` (without clamps or quantisation) closes the loop on e = -counts_per_rad * theta:

    I[k] = I[k-1] + e[k];  u[k] = Kp e[k] + Ki I[k] + Kd (e[k] - e[k-1]);  tau = g u[k]

State z = [theta, omega, I, e_prev]; the closed-loop poles are the eigenvalues of the 4x4
transition matrix, mapped to s = ln(z) / T for frequency and damping ratio.
"""

from __future__ import annotations

import math

import numpy as np

from sim_backend.physics.arm import NaturalMode, discretize, modes_of_eigenvalues
from sim_backend.physics.robots import MotorParams


def closed_loop_matrix(
    motor: MotorParams,
    kp: float,
    ki: float,
    kd: float,
    counts_per_rad: float,
    torque_per_unit: float,
    dt: float,
) -> np.ndarray:
    a = np.array([[0.0, 1.0], [0.0, -motor.viscous / motor.inertia]])
    b = np.array([[0.0], [1.0 / motor.inertia]])
    ad, bd = discretize(a, b, dt)
    g = torque_per_unit
    c = counts_per_rad
    # e = -c theta ; u = Kp e + Ki (I + e) + Kd (e - e_prev) = -(Kp + Ki + Kd) c theta + Ki I - Kd e_prev
    u_row = np.array([-(kp + ki + kd) * c, 0.0, ki, -kd])
    m = np.zeros((4, 4))
    m[0:2, 0:2] = ad
    m[0:2, :] += g * bd @ u_row[None, :]
    m[2] = [-c, 0.0, 1.0, 0.0]  # I' = I + e
    m[3] = [-c, 0.0, 0.0, 0.0]  # e_prev' = e
    return m


def loop_modes(
    motor: MotorParams,
    kp: float,
    ki: float,
    kd: float,
    counts_per_rad: float,
    torque_per_unit: float,
    dt: float,
) -> list[NaturalMode]:
    """Oscillatory closed-loop modes (frequency Hz, damping ratio), lowest damping first."""
    z = np.linalg.eigvals(closed_loop_matrix(motor, kp, ki, kd, counts_per_rad, torque_per_unit, dt))
    s = np.log(z.astype(complex)) / dt
    out = modes_of_eigenvalues(s)
    return sorted(out, key=lambda m: m.damping_ratio)


def step_overshoot_damping(overshoot: float) -> float:
    """Damping ratio of a second-order system with the given fractional step overshoot."""
    if overshoot <= 0:
        return 1.0
    lo = math.log(overshoot)
    return -lo / math.sqrt(math.pi**2 + lo * lo)
