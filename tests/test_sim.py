"""The simulator against Eq. (5): modes, exact discretization, encoders, effects."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_backend.physics.arm import IDENTIFIED, TABLE1, modes, transfer_functions
from sim_backend.physics.plant import PHI_GRID_RAD, Plant
from sim_backend.physics.robots import PAPER_TOOTH_SPAN_COUNTS, ROBOT1


def prony_modes(y: np.ndarray, dt: float, order: int = 4):
    """Frequencies and damping ratios from a noise-free free decay (linear prediction)."""
    rows = np.array([y[k : k + order][::-1] for k in range(len(y) - order)])
    coef, *_ = np.linalg.lstsq(rows, y[order:], rcond=None)
    z = np.roots(np.concatenate([[1.0], -coef]))
    s = np.log(z.astype(complex)) / dt
    s = s[s.imag > 0]
    return sorted((abs(x) / (2 * math.pi), -x.real / abs(x)) for x in s)


@pytest.mark.parametrize("phi_deg, f1, z1, f2", [(90.0, 18.8, 0.039, 26.5), (0.0, 16.9, None, 36.5)])
def test_eq5_modes_match_the_issue_figures(phi_deg, f1, z1, f2):
    m = modes(TABLE1, IDENTIFIED, math.radians(phi_deg))
    assert abs(m[0].frequency_hz - f1) < 0.1 and abs(m[1].frequency_hz - f2) < 0.1
    if z1 is not None:
        assert abs(m[0].damping_ratio - z1) < 0.0005


@pytest.mark.parametrize("r_m", [0.12, 0.30, 0.36])
def test_simulated_free_decay_has_the_eigen_modes(r_m):
    plant = Plant(ROBOT1.with_effects(tooth_strength_nm=0.0))
    plant.set_motor_positions(0.0, ROBOT1.r_motor_rad(r_m))
    plant.x[6], plant.x[7] = 1e-3, -5e-4
    y = []
    for _ in range(1500):
        plant.step((0.0, 0.0))
        y.append(plant.x[6])
    est = prony_modes(np.array(y), plant.dt)
    ref = modes(TABLE1, IDENTIFIED, plant.phi)
    for (f, z), m in zip(est, ref, strict=True):
        assert abs(f / m.frequency_hz - 1) < 1e-3
        assert abs(z / m.damping_ratio - 1) < 1e-2


def test_exact_discretization_matches_ode_solver():
    robot = ROBOT1.with_effects(tooth_strength_nm=0.0)
    plant = Plant(robot)
    r0 = robot.r_motor_rad(0.3)
    plant.set_motor_positions(0.0, r0)
    # Put R on a grid point of phi, so that the plant's matrices are exactly expm of this A.
    r0 = robot.motor_r.gear_ratio * (math.pi / 2 - round(robot.phi(r0) / PHI_GRID_RAD) * PHI_GRID_RAD)
    plant.set_motor_positions(0.0, r0)
    a, b = plant.continuous(robot.phi(r0))
    u = np.array([0.01, 0.0, 0.0, 0.0])
    x0 = plant.x.copy()
    for _ in range(200):
        plant.step((0.01, 0.0))
    # Only T is driven, so phi stays on one grid point and A is constant.
    sol = solve_ivp(lambda t, x: a @ x + b @ u, (0, 0.2), x0, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(plant.x, sol.y[:, -1], rtol=1e-6, atol=1e-12)


def test_encoder_quantisation_and_torque_limit():
    plant = Plant(ROBOT1)
    plant.set_motor_positions(1.0, 2.0)
    ct, cr = plant.encoder_counts()
    assert ct == math.floor(1.0 * ROBOT1.counts_per_rad) and isinstance(cr, int)
    plant.step((100.0, -100.0))
    assert plant.torque_applied == [ROBOT1.motor_t.torque_limit_nm, -ROBOT1.motor_r.torque_limit_nm]


def test_tooth_ripple_has_its_period():
    robot = ROBOT1.with_effects(tooth_strength_nm=0.05)
    plant = Plant(robot)
    cpr = robot.counts_per_rad
    vals = []
    for c in (1000.0, 1000.0 + PAPER_TOOTH_SPAN_COUNTS, 1000.0 + PAPER_TOOTH_SPAN_COUNTS / 2):
        plant.set_motor_positions(0.0, c / cpr)
        plant.step((0.0, 0.0))
        vals.append(plant.x[3])  # R speed after one tick: ripple torque / J * dt
    assert vals[0] == pytest.approx(vals[1], rel=1e-6)
    assert vals[2] == pytest.approx(-vals[0], rel=1e-6)


def test_arm_coulomb_friction_decays_linearly():
    robot = ROBOT1.with_effects(tooth_strength_nm=0.0, arm_coulomb_nm=(0.02, 0.0))
    plant = Plant(robot)
    plant.set_motor_positions(0.0, robot.r_motor_rad(0.3))
    plant.x[6] = 3e-3
    y = []
    for _ in range(1500):
        plant.step((0.0, 0.0))
        y.append(plant.x[6])
    y = np.abs(np.array(y))
    # Dry friction stops the arm in finite time: the tail is (nearly) still.
    assert y[-200:].max() < 0.05 * y[:100].max()


def test_transfer_function_denominator_is_the_characteristic_polynomial():
    phi = math.radians(40)
    _, _, den = transfer_functions(TABLE1, IDENTIFIED, phi)
    roots = np.roots(den)
    ref = modes(TABLE1, IDENTIFIED, phi)
    got = sorted(abs(r) / (2 * math.pi) for r in roots if r.imag > 0)
    assert got == pytest.approx([m.frequency_hz for m in ref], rel=1e-9)


def test_discretization_cache_is_bounded_and_per_robot():
    from dataclasses import replace

    from sim_backend.physics import plant as plant_module

    plants = [Plant(replace(ROBOT1, name=f"r{i}")) for i in range(plant_module.MAX_CACHED_ROBOTS + 5)]
    assert len(plant_module._DISCRETE_CACHE) <= plant_module.MAX_CACHED_ROBOTS
    p = plants[-1]
    p.set_motor_positions(0.0, ROBOT1.r_motor_rad(0.3))
    p.step((0.0, 0.0))
    assert len(p._grid_table) >= 1  # filled through the plant's own table


def test_laser_sees_the_end_effector_tracking_error_and_keeps_the_belt_channel():
    plant = Plant(ROBOT1)
    plant.set_motor_positions(1.0, 100.0)
    assert plant.laser_rigid_mm() == 0.0  # no reference: belt only
    plant.set_laser_reference(1.0, 100.0)
    assert plant.laser_mm() == plant.laser_belt_mm() == 0.0
    # A T error turns the tip tangentially by r dT / N_T; an R error moves it radially.
    n_t = ROBOT1.motor_t.gear_ratio
    plant.x[0] = 1.0 + 0.01
    tang = ROBOT1.laser_radius_m * 0.01 / n_t * 1000
    assert plant.laser_rigid_mm() == pytest.approx(math.cos(ROBOT1.laser_beam_rad) * tang, rel=1e-9)
    plant.x[0] = 1.0
    plant.x[2] = 100.0 + 0.01
    rad = (ROBOT1.wrist_radius(100.01) - ROBOT1.wrist_radius(100.0)) * 1000
    assert rad != 0.0
    assert plant.laser_rigid_mm() == pytest.approx(math.sin(ROBOT1.laser_beam_rad) * rad, rel=1e-9)
    # The belts add on top; the belt channel is theta_ee on the lever arm, unchanged.
    plant.x[6], plant.x[7] = 1e-4, 2e-4
    assert plant.laser_belt_mm() == pytest.approx(3e-4 * ROBOT1.laser_radius_m * 1000)
    assert plant.laser_mm() == pytest.approx(plant.laser_belt_mm() + plant.laser_rigid_mm())
    th2, thee, mm, belt = plant.observe_channels()
    assert (th2, thee, mm) == plant.observe() and belt == plant.laser_belt_mm()
