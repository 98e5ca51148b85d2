"""The analytic Jacobian of the baseline fit (``tools/studies/baseline_jacobian.py``, tried for
issue 18 and left out of the identification) against central differences of the projected
residual, with and without motor inputs. Fresh belts, runs and data on every run (seed in the
message); the measured worst column error over 500 draws is in docs/benchmarks.md."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from sim_backend.analysis import identify
from sim_backend.physics.arm import IDENTIFIED, TABLE1
from tools.studies import baseline_jacobian as bj
from tools.studies.bench_simulate import synthetic_decays

BOUND = 1e-5  # relative error of a column; central differences at h = 1e-6 carry ~1e-8 .. 1e-6


def column_errors(seed: int, inputs: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dt = 1e-3
    runs = synthetic_decays(rng, 6, 400, dt, inputs)
    model = identify.eq5_model([TABLE1] * len(runs), runs)
    der = bj.eq5_derivatives([TABLE1] * len(runs), runs)
    truth = np.log([IDENTIFIED.c1, IDENTIFIED.c2, IDENTIFIED.k1, IDENTIFIED.k2]) + rng.uniform(-0.5, 0.5, 4)
    y0, u = identify.stack_y(runs)
    basis = identify.model_basis(truth, model, y0, u, dt)
    lin = rng.standard_normal((len(runs), basis.shape[3])) * 1e-3
    y = identify.predict(basis, lin)
    y = y + 0.05 * np.std(y) * rng.standard_normal(y.shape)  # a residual left: Golub-Pereyra's second term
    theta = truth + rng.uniform(-0.05, 0.05, 4)
    basis = identify.model_basis(theta, model, y, u, dt)
    lin = identify.solve_x0(basis, y)
    r = (y - identify.predict(basis, lin)).reshape(-1)
    jac = bj.projected_jacobian(basis, bj.model_sensitivities(theta, model, der, y, u, dt), lin, r)
    h = 1e-6
    num = np.column_stack(
        [
            (
                identify.projected_residuals(theta + h * e, y, u, model, dt)
                - identify.projected_residuals(theta - h * e, y, u, model, dt)
            )
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    return np.linalg.norm(jac - num, axis=0) / np.linalg.norm(num, axis=0)


@pytest.mark.parametrize("inputs", [False, True])
def test_analytic_jacobian_matches_central_differences(inputs: bool) -> None:
    seed = secrets.randbits(32)
    err = column_errors(seed, inputs)
    assert np.all(err < BOUND), f"seed {seed}, inputs {inputs}: column errors {err}"
