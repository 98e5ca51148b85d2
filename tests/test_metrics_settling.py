"""Settling time and amplitude over every position of the last excursion (Hypothesis), and the
figures as an immutable value. Written against mutants of sim_backend/analysis/metrics.py that
survived its fast subset (docs/benchmarks.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim_backend.analysis.metrics import Residual, residual


@given(data=st.data(), n=st.integers(2, 3000), period=st.floats(1e-4, 1e-2))
def test_settled_exactly_when_the_last_excursion_is_before_the_last_sample(
    data, n: int, period: float
) -> None:
    last = data.draw(st.integers(0, n - 1), label="last")
    earlier = data.draw(st.lists(st.integers(0, last), max_size=5), label="earlier")
    y = np.zeros(n)
    y[earlier] = -0.8
    y[last] = 1.0
    r = residual(y, period, 0.5)
    assert r.settled is (last < n - 1), (n, last)
    assert r.settling_s == pytest.approx((last + 1) * period), (n, last)
    assert r.amplitude_mm == pytest.approx(1.8 if any(e != last for e in earlier) else 1.0), (
        n,
        last,
        earlier,
    )


def test_figures_are_an_immutable_hashable_value() -> None:
    r = residual(np.array([0.0, 1.0, 0.0]), 0.001, 0.5)
    assert r == Residual(1.0, 0.002, True) and hash(r) == hash(Residual(1.0, 0.002, True))
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.settled = False  # type: ignore[misc]
