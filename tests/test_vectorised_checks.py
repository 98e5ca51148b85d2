"""The vectorised screening statistics give today's results (issue 18: within 1e-9 where the method
is unchanged), against the loop forms they replaced (kept in tools/studies/bench_checks.py).
Fresh data each run."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import checks
from tools.studies.bench_checks import einsum_share, loop_best_split

SEED = secrets.randbits(32)


@pytest.mark.parametrize("n", [2, 3, 12, 48, 192])
def test_best_split_is_the_loop_form(n: int) -> None:
    rng = np.random.default_rng([SEED, n])
    for kind in range(6):
        d = (
            rng.standard_normal(n)
            if kind % 2
            else np.concatenate([rng.normal(0, 1, n // 2), rng.normal(4, 1, n - n // 2)])
        )
        share, cut, labels = checks._best_split(d)
        ref = loop_best_split(d)
        assert share == pytest.approx(ref[0], rel=1e-9, abs=1e-12), f"seed {SEED}"
        assert cut == ref[1] and np.array_equal(labels, ref[2]), f"seed {SEED}"
    assert checks._best_split(np.full(n, 3.0))[0] == 0.0


def test_the_null_shares_are_the_loop_over_draws_of_the_same_stream() -> None:
    n, draws = 17, 50
    batch = checks._best_split_shares(np.random.default_rng(SEED).standard_normal((draws, n)))
    rng = np.random.default_rng(SEED)
    one_by_one = [loop_best_split(rng.standard_normal(n))[0] for _ in range(draws)]
    np.testing.assert_allclose(batch, one_by_one, rtol=1e-9, err_msg=f"seed {SEED}")


def test_share_is_the_einsum_form() -> None:
    rng = np.random.default_rng(SEED)
    q = rng.standard_normal((7, 20, 2))
    resid = rng.standard_normal((5, 20, 3))
    resid[1, :, 0] = 0.0  # a feature without variance
    np.testing.assert_allclose(
        checks._share(q, resid), einsum_share(q, resid), rtol=1e-9, err_msg=f"seed {SEED}"
    )
