"""Residual figures as properties: a record still outside the threshold at its end is not settled,
whatever its length (past CPython's small-int cache too)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_backend.analysis.metrics import residual


@pytest.mark.parametrize("n", [2, 10, 256, 257, 300, 5000])
def test_settling_at_the_last_sample_is_not_settled(n: int) -> None:
    y = np.zeros(n)
    y[-1] = 1.0
    r = residual(y, 0.001, 0.5)
    assert not r.settled and r.settling_s == pytest.approx(n * 0.001) and r.amplitude_mm == 1.0
    k = max(0, n // 2 - 1)
    y[-1], y[k] = 0.0, -1.0
    r = residual(y, 0.001, 0.5)
    assert r.settled and r.settling_s == pytest.approx((k + 1) * 0.001)


def test_empty_record_is_refused_and_quiet_record_settles_at_once() -> None:
    with pytest.raises(ValueError, match="empty"):
        residual(np.array([]), 0.001, 0.5)
    assert residual(np.full(400, 0.1), 0.001, 0.5).settling_s == 0.0
