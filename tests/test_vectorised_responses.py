"""The linear models' response basis, projection and prediction give today's results (issue 18:
within 1e-9 where the method is unchanged): ``identify.responses`` (C Ad^k by doubling),
``solve_x0`` and ``predict`` against the forms they replaced (kept in
tools/studies/bench_responses.py). Fresh draws each run, the seed in every message."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from sim_backend.analysis import identify
from tools.studies.bench_responses import eigen_form, einsum_predict, example_model, scaled_copy_solve

SEED = secrets.randbits(32)

CASES = {
    "free decay": {"inputs": False, "extra_mode": False},
    "with torques": {"inputs": True, "extra_mode": False},
    "extra mode, torques": {"inputs": True, "extra_mode": True},
    "extra mode": {"inputs": False, "extra_mode": True},
}


@pytest.mark.parametrize("case", list(CASES))
def test_basis_is_the_eigen_form(case: str) -> None:
    rng = np.random.default_rng([SEED, len(case)])
    samples = int(rng.integers(300, 1500))  # not a power of two: the last doubling is partial
    a, c, b, u, y, dt = example_model(rng, runs=7, samples=samples, **CASES[case])
    got = identify.responses(a, c, dt, samples, b, u)
    ref = eigen_form(a, c, dt, samples, b, u)
    assert got.shape == ref.shape
    assert np.all(np.isfinite(ref)), f"seed {SEED}"
    # column by column: the free responses (radians per unit state) and the forced ones differ in scale
    for k in range(ref.shape[3]):
        np.testing.assert_allclose(
            got[..., k],
            ref[..., k],
            rtol=0,
            atol=1e-9 * np.max(np.abs(ref[..., k])),
            err_msg=f"seed {SEED} {case} column {k}",
        )


@pytest.mark.parametrize("case", list(CASES))
def test_projection_and_prediction_are_the_former_ones(case: str) -> None:
    rng = np.random.default_rng([SEED, 7 + len(case)])
    a, c, b, u, y, dt = example_model(rng, runs=5, samples=800, **CASES[case])
    basis = eigen_form(a, c, dt, 800, b, u)
    lin = identify.solve_x0(basis, y)
    ref = scaled_copy_solve(basis, y)
    g = basis.reshape(basis.shape[0], -1, basis.shape[3])
    cond = np.linalg.cond(g / np.linalg.norm(g, axis=1)[:, None, :])
    # the coefficients themselves where the columns determine them; with an extra mode and torques
    # two offset columns coincide (condition ~1e16, the ridge decides) and only the fit is defined
    well = cond < 1e6
    # each coefficient against its column's size (a near-zero one is judged by its column)
    size = np.max(np.abs(ref[well]), axis=0, initial=0.0)
    assert np.all(np.abs(lin[well] - ref[well]) <= 1e-9 * size), f"seed {SEED} {case}"
    pred = identify.predict(basis, lin)
    np.testing.assert_allclose(
        pred, einsum_predict(basis, lin), rtol=0, atol=1e-12 * np.max(np.abs(pred)), err_msg=f"seed {SEED}"
    )
    # and the residual of the projection is the former one's
    r_new = y - pred
    r_old = y - einsum_predict(basis, ref)
    np.testing.assert_allclose(r_new, r_old, rtol=0, atol=1e-9 * np.max(np.abs(y)), err_msg=f"seed {SEED}")


def test_a_zero_column_is_left_at_zero() -> None:
    """A column the data cannot see (all zero) gets a zero coefficient, as before (the ridge)."""
    rng = np.random.default_rng(SEED)
    a, c, _, _, y, dt = example_model(rng, runs=3, samples=400)
    basis = identify.responses(a, c, dt, 400)
    basis = np.concatenate([basis, np.zeros(basis.shape[:3] + (1,))], axis=3)
    lin = identify.solve_x0(basis, y)
    assert np.all(lin[:, -1] == 0), f"seed {SEED}"
    ref = scaled_copy_solve(basis, y)
    assert np.all(np.abs(lin - ref) <= 1e-9 * np.max(np.abs(ref), axis=0)), f"seed {SEED}"


def test_the_bench_section_names_its_command() -> None:
    """``scara bench responses --doc`` writes a table of the three steps (no timing is asserted)."""
    from tools.studies.bench import section_markdown
    from tools.studies.bench_responses import bench_responses

    doc = bench_responses()
    assert [r["what"] for r in doc["rows"]] == ["basis", "projection", "prediction"]
    text = "\n".join(section_markdown("responses", doc, "scara bench responses --doc X"))
    assert "Printed by `scara bench responses --doc X`" in text
    assert all(f"| {r['what']} | {r['before_ms']} |" in text for r in doc["rows"])


def test_batched_inverse_mass_matrices_are_the_one_by_one_inverses() -> None:
    """``arm.inverse_mass_matrices`` inverts the stack in one call: the same numbers, bitwise, as
    inverting each M(phi) alone (the form it replaced), over mixed geometries."""
    from sim_backend.physics.arm import ArmGeometry, inverse_mass_matrices, mass_matrix

    rng = np.random.default_rng([SEED, 99])
    for _ in range(200):
        kinds = [ArmGeometry(*rng.uniform(0.05, 5.0, 7)) for _ in range(3)]
        n = int(rng.integers(1, 60))
        geoms = [kinds[int(rng.integers(3))] for _ in range(n)]
        phis = [float(p) for p in rng.uniform(-3.2, 3.2, n)]
        one_by_one = np.stack([np.linalg.inv(mass_matrix(g, p)) for g, p in zip(geoms, phis, strict=True)])
        got = inverse_mass_matrices(geoms, phis)
        assert got.shape == one_by_one.shape == (n, 2, 2), f"seed {SEED}"
        assert np.array_equal(got, one_by_one), f"seed {SEED}: {np.max(np.abs(got - one_by_one))}"
