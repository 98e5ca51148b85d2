"""Fast checks of the identification's building blocks against the physics written elsewhere:
the excitation matrix against the plant's own input matrix, and the belts-from-modes inversion
against the eigenvalues of Eq. (6). Fresh belts on every run (seed in the message)."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from sim_backend.analysis.identify import B_ACCEL, ModeEstimate, belts_from_modes, decay_runs
from sim_backend.physics.arm import IDENTIFIED, TABLE1, BeltParams, modes
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOT1


@pytest.mark.parametrize("phi", [0.3, 0.9, 1.6])
def test_the_excitation_is_the_plants_rigid_acceleration_input(phi: float) -> None:
    """q'' = -q_r'': the plant's input columns for the arm, per unit joint acceleration."""
    plant = Plant(ROBOT1)
    _, b = plant.continuous(phi)
    joint_t = b[1, 0] / ROBOT1.motor_t.gear_ratio  # joint T acceleration per N m
    joint_r = b[3, 1] / ROBOT1.motor_r.gear_ratio
    per_unit = np.column_stack([b[4:6, 0] / joint_t, b[4:6, 1] / joint_r])
    np.testing.assert_allclose(B_ACCEL[0:2, 0:2], per_unit, atol=1e-12)
    # the constant offsets enter as the torques do; nothing drives the positions directly
    np.testing.assert_array_equal(B_ACCEL[:, 2:4], B_ACCEL[:, 0:2])
    np.testing.assert_array_equal(B_ACCEL[2:4], 0.0)


def test_belts_from_modes_inverts_the_eigenvalues_of_eq6() -> None:
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    for _ in range(10):
        truth = BeltParams(
            c1=IDENTIFIED.c1 * rng.uniform(0.3, 3.0),
            c2=IDENTIFIED.c2 * rng.uniform(0.3, 3.0),
            k1=IDENTIFIED.k1 * rng.uniform(0.3, 3.0),
            k2=IDENTIFIED.k2 * rng.uniform(0.3, 3.0),
        )
        phi = float(rng.uniform(0.2, 1.8))
        m1, m2 = (ModeEstimate(m.frequency_hz, m.damping_ratio) for m in modes(TABLE1, truth, phi))
        solutions = belts_from_modes(TABLE1, phi, m1, m2)
        assert solutions, f"seed {seed}: no solution for {truth} at phi {phi:.3f}"
        for s in solutions:  # every solution has the asked modes ...
            got = modes(TABLE1, s, phi)
            for want, have in zip((m1, m2), got, strict=True):
                assert have.frequency_hz == pytest.approx(want.frequency_hz, rel=1e-6), f"seed {seed}"
                assert have.damping_ratio == pytest.approx(want.damping_ratio, rel=1e-5), f"seed {seed}"
        # ... and one of them is the truth
        names = ("c1", "c2", "k1", "k2")
        err = min(max(abs(getattr(s, k) / getattr(truth, k) - 1) for k in names) for s in solutions)
        assert err < 1e-5, f"seed {seed}: {truth} not among {solutions}"


def test_decay_runs_start_at_zero_and_keep_the_window() -> None:
    from types import SimpleNamespace

    t = np.arange(0, 1.2, 1e-3)
    run = SimpleNamespace(
        run=3, stop_counts=10, phi_rad=0.5, t_s=t, theta2_rad=np.sin(t), theta_ee_rad=np.cos(t), extra={}
    )
    (d,) = decay_runs(SimpleNamespace(runs=[run]), fit_start_s=0.1, fit_end_s=0.5, use_inputs=False)
    assert d.t_s[0] == 0.0 and d.t_s[-1] == pytest.approx(0.4)
    np.testing.assert_allclose(d.y[:, 0], np.sin(t[(t >= 0.1 - 1e-9) & (t <= 0.5 + 1e-9)]))
    with pytest.raises(ValueError, match="fewer than 20 samples"):
        decay_runs(SimpleNamespace(runs=[run]), fit_start_s=0.1, fit_end_s=0.11, use_inputs=False)
