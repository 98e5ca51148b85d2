"""The arrival metric's map from stop position, its leave-one-out, and the signal-share floor of
``gain.compare`` (sim_backend/analysis/diagnosis/gain.py), on synthetic coefficients.

Written against mutants of gain.py that survived its fast subset (docs/benchmarks.md):

* ``position_map``: a quadratic trend in stop position (plus a sinusoid of the given period) is
  predicted exactly at new stops, per payload group;
* ``arrival_loo``: every run is predicted from the others only, within its own group, and the
  period search sees the kept runs with their groups (the fitted arrival states and the
  simulation are replaced by the identity: only the leave-one-out logic is under test);
* ``compare``: the error removed must be ``MIN_SIGNAL_SHARE`` (docs/diagnosis.md: 1e-4) of the
  held-out motion's RMS, taken about each run's and channel's own mean over time.

Fresh draws every run; the seed is in every assertion message (``SEED=<n>`` replays one).
"""

from __future__ import annotations

import os
import secrets
from types import SimpleNamespace

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import gain
from sim_backend.analysis.identify import DecayRun

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
DOC_MIN_SIGNAL_SHARE = 1e-4  # docs/diagnosis.md, "The test"
MOTION_RMS = 1e-3  # rad
STEP = 71  # counts between stop positions (0.015 in)


def _stops(rng: np.random.Generator, n: int) -> np.ndarray:
    return 20000.0 + STEP * np.arange(n) + rng.uniform(-5, 5, n)


def _truth(rng: np.random.Generator, stops: np.ndarray, k: int, period: float | None) -> np.ndarray:
    """k coefficients per stop: a random quadratic in stop position (+ a sinusoid of ``period``)."""
    x = (stops[:, None] - 21000.0) / 1000.0
    out = rng.normal(0, 1, k) + rng.normal(0, 1, k) * x + rng.normal(0, 1, k) * x * x
    if period:
        ph = 2 * np.pi * stops[:, None] / period + rng.uniform(0, 2 * np.pi, k)
        out = out + rng.uniform(0.2, 1.0, k) * np.cos(ph)
    return out


@pytest.mark.parametrize("period", [None, 571.0, 463.0])
def test_position_map_predicts_a_quadratic_and_a_sinusoid_exactly(period: float | None) -> None:
    rng = np.random.default_rng([SEED, int(period or 0)])
    stops_tr = _stops(rng, 24)
    stops_new = stops_tr[:-1] + rng.uniform(5, 60, 23)  # between the training stops
    coef = _truth(rng, np.concatenate([stops_tr, stops_new]), 6, period)
    pred = gain.position_map(stops_tr, coef[:24], stops_new, period)
    np.testing.assert_allclose(pred, coef[24:], atol=1e-7, err_msg=f"seed {SEED} period {period}")


def test_position_map_fits_each_payload_group_on_its_own() -> None:
    rng = np.random.default_rng(SEED)
    stops_tr = _stops(rng, 30)
    groups_tr = rng.permutation(np.arange(30) % 2)
    stops_new = stops_tr + rng.uniform(5, 60, 30)
    groups_new = rng.integers(0, 2, 30)
    both = np.concatenate([stops_tr, stops_new])
    per_group = [_truth(rng, both, 4, 571.0), _truth(rng, both, 4, 571.0) + 3.0]
    coef = np.where(np.concatenate([groups_tr, groups_new])[:, None] == 1, per_group[1], per_group[0])
    pred = gain.position_map(stops_tr, coef[:30], stops_new, 571.0, groups_tr, groups_new)
    np.testing.assert_allclose(pred, coef[30:], atol=1e-7, err_msg=f"seed {SEED}")


def _loo(monkeypatch, lin: np.ndarray, stops: np.ndarray, groups, with_sinusoid: bool, period):
    """``arrival_loo`` with the fitted arrival states ``lin`` and an identity simulation."""
    calls: list[tuple[np.ndarray, np.ndarray | None]] = []

    def fake_period(s, coeffs, g):
        calls.append((np.asarray(s).copy(), None if g is None else np.asarray(g).copy()))
        return period

    monkeypatch.setattr(gain, "fitted_arrival", lambda base, fm, runs: (lin.copy(), None))
    monkeypatch.setattr(gain, "simulate", lambda base, fm, runs, coeffs: coeffs)
    monkeypatch.setattr(gain, "_gains", lambda fm: ([], np.zeros(0)))
    monkeypatch.setattr(gain, "best_period", fake_period)
    runs = [SimpleNamespace(run=k + 1, stop_counts=s) for k, s in enumerate(stops)]
    fm = SimpleNamespace(spec=SimpleNamespace(n_states=4))
    pred, periods = gain.arrival_loo(None, fm, runs, with_sinusoid, groups)  # type: ignore[arg-type]
    return pred, periods, calls


@pytest.mark.parametrize("with_sinusoid", [False, True])
@pytest.mark.parametrize("grouped", [False, True])
def test_leave_one_out_predicts_each_run_from_the_others_in_its_group(
    monkeypatch, with_sinusoid: bool, grouped: bool
) -> None:
    rng = np.random.default_rng([SEED, with_sinusoid, grouped])
    n = 16
    stops = _stops(rng, n)
    period = 571.0 if with_sinusoid else None
    member = rng.permutation(np.arange(n) % 2).astype(bool) if grouped else np.zeros(n, dtype=bool)
    per_group = [_truth(rng, stops, 6, period), _truth(rng, stops, 6, period) - 2.0]
    lin = np.where(member[:, None], per_group[1], per_group[0])
    groups = frozenset(int(k + 1) for k in np.flatnonzero(member)) if grouped else None
    pred, periods, calls = _loo(monkeypatch, lin, stops, groups, with_sinusoid, period)
    why = f"seed {SEED} sinusoid {with_sinusoid} grouped {grouped}"
    np.testing.assert_allclose(pred, lin, atol=1e-6, err_msg=why)  # the map is exact for the truth
    assert periods == ([period] * n if with_sinusoid else []), why
    assert len(calls) == (n if with_sinusoid else 0), why
    for i, (s, g) in enumerate(calls):  # the search sees the kept runs, with their groups
        keep = np.arange(n) != i
        np.testing.assert_array_equal(s, stops[keep], err_msg=why)
        if grouped:
            assert g is not None, why
            np.testing.assert_array_equal(g.astype(bool), member[keep], err_msg=why)
        else:
            assert g is None, why


def test_leave_one_out_does_not_see_the_left_out_run(monkeypatch) -> None:
    """Changing one run's own coefficients changes no prediction of it."""
    rng = np.random.default_rng(SEED)
    n = 12
    stops = _stops(rng, n)
    lin = _truth(rng, stops, 4, None)
    pred, _, _ = _loo(monkeypatch, lin, stops, None, False, None)
    for i in range(n):
        moved = lin.copy()
        moved[i] += rng.normal(0, 10, 4)
        again, _, _ = _loo(monkeypatch, moved, stops, None, False, None)
        np.testing.assert_allclose(again[i], pred[i], atol=1e-9, err_msg=f"seed {SEED} run {i}")


def _share_case(rng: np.random.Generator, share: float):
    """Held-out runs whose motion has RMS 1 mrad about each run's and channel's time mean (on top of
    large per-run, per-channel offsets; both channels the same motion); the reference model errs
    by a constant magnitude per sample, the extension by half of it, so that the error removed is
    exactly ``share`` of the motion's RMS."""
    n_runs, n = 8, 200
    t = np.arange(n) * 1e-3
    runs, ys = [], []
    for k in range(n_runs):
        motion = np.sin(2 * np.pi * rng.uniform(10, 30) * t + rng.uniform(0, 2 * np.pi))
        motion = (motion - motion.mean()) / np.sqrt(np.mean((motion - motion.mean()) ** 2))
        y = MOTION_RMS * np.column_stack([motion, motion]) + rng.uniform(-0.05, 0.05, 2)
        ys.append(y)
        runs.append(DecayRun(k + 1, 20000 + STEP * k, 0.5, t, y))
    y = np.stack(ys)
    e_ref = np.full(n_runs, MOTION_RMS * share / 0.5)  # the extension removes half of it: exactly ``share``
    sign = rng.choice([-1.0, 1.0], size=(n_runs, n, 2))
    belts = SimpleNamespace(c1=0.3, c2=0.1, k1=439.0, k2=167.5)
    ref = SimpleNamespace(spec=SimpleNamespace(effects=()), belts=belts, params={})
    ext = SimpleNamespace(spec=SimpleNamespace(effects=("extra_mode",)), belts=belts, params={})
    y_ref = y + sign * e_ref[:, None, None]
    y_ext = y + sign * 0.5 * e_ref[:, None, None]
    return gain.compare(
        "extra_mode",
        SimpleNamespace(test=runs),  # type: ignore[arg-type]
        ref,  # type: ignore[arg-type]
        ext,  # type: ignore[arg-type]
        y_ref,
        y_ext,
        gain.METRIC_DYNAMICS,
    )


@pytest.mark.parametrize("factor", [0.9, 0.99, 1.01, 1.1, 10.0])
def test_signal_share_floor_is_one_part_in_ten_thousand_of_the_motion(factor: float) -> None:
    rng = np.random.default_rng([SEED, int(factor * 100)])
    c = _share_case(rng, DOC_MIN_SIGNAL_SHARE * factor)
    why = (
        f"seed {SEED} factor {factor}: share {c.signal_share:.6g}, p {c.p_value:.3g}, "
        f"gain {c.relative_improvement:.3g}"
    )
    assert c.rms_signal == pytest.approx(MOTION_RMS, rel=1e-9), why
    assert c.signal_share == pytest.approx(DOC_MIN_SIGNAL_SHARE * factor, rel=1e-6), why
    assert c.p_value < 1e-6 and c.relative_improvement == pytest.approx(0.5, rel=1e-6), why
    assert c.significant is (factor > 1), why


@pytest.mark.parametrize("cols", [[], [4], [4, 6]], ids=["no gains", "one gain", "two gains"])
def test_fixed_gains_keep_their_values_and_the_rest_is_the_least_squares_fit(cols: list[int]) -> None:
    """``fit_fixed_gains`` on noise-free responses of known coefficients: the torque-gain
    columns come back as the values they were fixed to, every other coefficient exactly (the
    fixed columns' response is taken out of the data first); with no gain column, plain least
    squares."""
    rng = np.random.default_rng(SEED)
    runs, n, outputs, k = 5, 60, 2, 7
    basis = rng.normal(0.0, 1.0, (runs, n, outputs, k))
    values = rng.normal(0.0, 2.0, len(cols))
    lin = rng.normal(0.0, 1.0, (runs, k))
    lin[:, cols] = values  # every run shares the fixed gains
    y = np.einsum("rnok,rk->rno", basis, lin)
    got = gain.fit_fixed_gains(basis, y, cols, values)
    assert got.shape == (runs, k), f"seed {SEED}: {got.shape}"
    np.testing.assert_allclose(got, lin, rtol=1e-7, atol=1e-9, err_msg=f"seed {SEED}, cols {cols}")
