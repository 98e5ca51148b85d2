"""The compiled simulation's own tanh (``euler_kernel.tanh``, issue 18): within a few ulps of the
C library's ``math.tanh``, and the simulation with it within 1e-12 of the simulation with the
library's (``tools.studies.bench_simulate.library_tanh_euler``, the loop as it was). Fresh draws
each run; the seed is in every message. (What it changes in a diagnosis: docs/benchmarks.md,
"The friction's tanh".)"""

from __future__ import annotations

import math
import secrets

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import extensions
from tools.studies.bench_simulate import example_steps, library_tanh

numba = pytest.importorskip("numba")
euler_kernel = pytest.importorskip("sim_backend.analysis.diagnosis.euler_kernel")

SEED = secrets.randbits(32)
# Measured: at most 4 ulps over 4e6 draws of these kinds (uniform over +-25, normal at scales
# 1e-3 and 1, log-uniform magnitudes 1e-300..20); the bound is a property of each value, not a rate.
MAX_ULPS = 8


@numba.njit
def _tanh_of(z: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    for i in range(z.size):
        out[i] = euler_kernel.tanh(z[i])


def _compiled_tanh(z: np.ndarray) -> np.ndarray:
    out = np.empty_like(z)
    _tanh_of(z, out)
    return out


def test_tanh_is_the_library_tanh_within_a_few_ulps() -> None:
    rng = np.random.default_rng(SEED)
    z = np.concatenate(
        [
            rng.uniform(-25.0, 25.0, 100_000),
            rng.normal(0.0, 1e-3, 20_000),
            rng.normal(0.0, 1.0, 50_000),
            10 ** rng.uniform(-300, 1.3, 20_000) * rng.choice([-1.0, 1.0], 20_000),
        ]
    )
    got = _compiled_tanh(z)
    ref = np.array([math.tanh(v) for v in z])
    ulps = np.abs(got - ref) / np.spacing(np.abs(ref))
    i = int(np.argmax(ulps))
    assert ulps[i] <= MAX_ULPS, f"seed {SEED}: {ulps[i]:g} ulps at z = {z[i]!r}"
    assert np.array_equal(np.signbit(got), np.signbit(ref)), f"seed {SEED}"


def test_tanh_at_its_edges() -> None:
    z = np.array([0.0, -0.0, 19.06, 19.1, -19.1, 40.0, -1e300, np.inf, -np.inf, np.nan, 5e-324])
    got = _compiled_tanh(z)
    ref = np.array([math.tanh(v) for v in z])
    np.testing.assert_array_equal(got[:-2], ref[:-2])  # +-1 beyond TANH_ONE exactly, +-0 kept
    assert np.isnan(got[-2])
    assert got[-1] == 5e-324
    assert math.tanh(euler_kernel.TANH_ONE) == 1.0  # where it saturates, the library does too
    assert np.array_equal(np.signbit(got[:2]), [False, True])


@pytest.mark.parametrize("case", ["friction", "friction and cubic", "no torques"])
def test_the_simulation_is_the_one_with_the_library_tanh(case: str) -> None:
    rng = np.random.default_rng([SEED, len(case)])
    kw = {
        "friction": {"kappa": 0.0},
        "friction and cubic": {"kappa": 8e4},
        "no torques": {"kappa": 0.0, "inputs": False},
    }[case]
    steps, x0s = [], []
    for _ in range(3):  # smoothings over the fit's range in one batch, as its probe of eps makes it
        eps = float(np.exp(rng.uniform(*np.log(extensions.FRICTION_EPS_RANGE_RAD_S))))
        friction = tuple(float(f) for f in rng.uniform(2e-4, 3e-3, 2))
        st, x0 = example_steps(rng, runs=4, samples=600, friction=friction, eps=eps, **kw)
        steps.append(st)
        x0s.append(x0)
    got = extensions._propagate(steps, x0s)
    with library_tanh():
        ref = extensions._propagate(steps, x0s)
    for g, r in zip(got, ref, strict=True):
        assert np.all(np.isfinite(r)) and np.max(np.abs(r)) > 0, f"seed {SEED}"
        atol = 1e-12 * np.max(np.abs(r))  # measured: at most 5.4e-16 of it over 400 draws
        np.testing.assert_allclose(g, r, rtol=0, atol=atol, err_msg=f"seed {SEED} {case}")
