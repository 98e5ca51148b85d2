"""The identified model, out: SciPy systems at a phi, and .json / .mat files others can read."""

import json
import math

import numpy as np
import pytest
import scipy.io
import scipy.signal

from sim_backend.analysis.model_export import ArmModel, dlti_at, export, phi_grid, state_space_at
from sim_backend.physics.arm import IDENTIFIED, TABLE1, modes

MODEL = ArmModel(IDENTIFIED, {"c1": 0.01, "c2": 0.002, "k1": 1.0, "k2": 0.5}, TABLE1, 1e-3)
PHI = math.radians(95.0)


def test_continuous_system_has_the_modes_of_eq5():
    sys = state_space_at(MODEL, PHI)
    eig = np.linalg.eigvals(sys.A)
    f = sorted(abs(s) / (2 * math.pi) for s in eig if s.imag > 0)
    assert f == pytest.approx([m.frequency_hz for m in modes(TABLE1, IDENTIFIED, PHI)], rel=1e-9)
    # the laser output: theta_ee = q1 + q2
    assert sys.C.tolist() == [[0, 0, 1, 0], [0, 0, 1, 1]]


def test_discrete_system_is_the_exact_hold_of_the_continuous_one():
    dsys = dlti_at(MODEL, PHI)
    csys = state_space_at(MODEL, PHI)
    ref = scipy.signal.cont2discrete((csys.A, csys.B, csys.C, csys.D), 1e-3, method="zoh")
    np.testing.assert_allclose(dsys.A, ref[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(dsys.B, ref[1], rtol=1e-9, atol=1e-15)
    assert dsys.dt == 1e-3


def test_export_json_and_mat_read_back(tmp_path):
    phis = phi_grid(math.radians(80), math.radians(110), 7)
    doc = json.loads(export(MODEL, tmp_path / "m.json", phis).read_text())
    assert doc["parameters"]["k1"] == IDENTIFIED.k1 and doc["std_errors"]["k1"] == 1.0
    assert np.asarray(doc["A"]).shape == (7, 4, 4) and np.asarray(doc["Bd"]).shape == (7, 4, 2)
    assert doc["states"][2] == "q1_rad" and doc["outputs"] == ["theta2_rad", "theta_ee_rad"]
    mat = scipy.io.loadmat(export(MODEL, tmp_path / "m.mat", phis))
    assert mat["A"].shape == (7, 4, 4) and float(mat["k2"][0, 0]) == IDENTIFIED.k2
    np.testing.assert_allclose(mat["A"], np.asarray(doc["A"]))
    with pytest.raises(ValueError, match=".json or .mat"):
        export(MODEL, tmp_path / "m.txt", phis)
