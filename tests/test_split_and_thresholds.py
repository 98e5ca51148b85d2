"""Identification's train/held-out split, the diagnosis' decision thresholds, the tooth-period estimate.

* ``identify.split_runs``: training and held-out runs are disjoint, cover every run, and the
  held-out share is the one asked for (property over run counts and fractions, Hypothesis).
* The significance level ``diagnose.ALPHA`` exercised just inside and just outside with synthetic
  statistics: ``check_cubic`` is fed segment data built so its pooled t statistic, hence its
  p-value, is exactly the one wanted; likewise its t and shift thresholds.
* ``check_tooth``'s period estimate on synthetic run coefficients with a known period: over
  several fresh seeds (printed in the message) the median relative error is near zero.

Names these tests depend on: ``sim_backend.analysis.identify.split_runs``;
``sim_backend.analysis.diagnose``: ``ALPHA``, ``T_CUBIC``, ``CUBIC_MIN_SHIFT``, ``check_cubic``,
``check_tooth``, ``RunViews``.
"""

from __future__ import annotations

import math
import secrets
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from sim_backend.analysis import diagnose as dg
from sim_backend.analysis.identify import split_runs

SEED = secrets.randbits(32)
#: docs/diagnosis.md: "all tests use ALPHA = 1e-3" -- the reference the decisions are held to
DOC_ALPHA = 1e-3

# --- split_runs ------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(n=st.integers(0, 400), train_fraction=st.floats(0.5, 0.95))
def test_split_is_disjoint_covering_and_of_the_asked_share(n: int, train_fraction: float) -> None:
    train, test = split_runs(n, train_fraction)
    assert not set(train) & set(test), (n, train_fraction)
    assert sorted(train + test) == list(range(n)), (n, train_fraction)
    assert len(set(train)) == len(train) and len(set(test)) == len(test)
    if n >= 4:
        m = max(2, round(1.0 / (1.0 - train_fraction)))
        assert len(train) >= len(test) and (test or n <= m // 2), (n, train_fraction, test)
        assert abs(len(test) - n / m) <= 1, (n, train_fraction, len(test))
        assert 0 not in test  # the first position is always a training position
        assert all(b - a >= 2 for a, b in zip(test, test[1:], strict=False))  # interleaved
    else:
        assert train == list(range(n)) and test == []


@pytest.mark.parametrize("n", [4, 12, 24, 40])
def test_split_default_holds_out_a_quarter(n: int) -> None:
    train, test = split_runs(n)
    assert sorted(train + test) == list(range(n)) and not set(train) & set(test)
    assert len(test) == n // 4


def test_no_held_out_runs_when_training_on_everything() -> None:
    assert split_runs(10, 1.0) == (list(range(10)), [])


# --- the significance threshold, with synthetic statistics ----------------------------------

N_SEG = 6


def _cubic_segments(
    rng: np.random.Generator, n_runs: int, t_target: float, slope: float = 10.0, amp0: float = 0.02
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_mid, f1, amp) whose pooled frequency-against-amplitude^2 regression has t = t_target.

    Per run the amplitudes decay; the relative frequency is ``slope * (a^2 - mean) + c r`` with r
    zero-mean per run and orthogonal to the regressor, c chosen so slope / se is t_target.
    """
    t_mid = (np.arange(N_SEG) + 0.5) * 0.1
    amp = np.zeros((n_runs, N_SEG, 2))
    for i in range(n_runs):
        decay = rng.uniform(0.15, 0.3)
        a = amp0 * rng.uniform(0.6, 1.0) * np.exp(-decay * np.arange(N_SEG))
        amp[i, :, 0] = a
        amp[i, :, 1] = 0.5 * a
    amp[0, 0, 0] = amp0  # the largest first amplitude sets the shift
    a2 = amp[:, :, 0] ** 2
    x = a2 - a2.mean(axis=1, keepdims=True)
    r = rng.standard_normal(x.shape)
    r -= r.mean(axis=1, keepdims=True)
    r -= x * np.sum(r * x) / np.sum(x * x)
    dof = x.size - 1 - n_runs
    se_unit = math.sqrt(np.sum(r * r) / dof / np.sum(x * x))
    c = slope / t_target / se_unit
    y = slope * x + c * r
    f1 = 17.0 * (1.0 + y)
    return t_mid, f1, amp


@pytest.mark.parametrize("n_runs", [4, 5, 7])
def test_alpha_just_inside_is_a_finding_just_outside_is_not(n_runs: int) -> None:
    rng = np.random.default_rng(SEED + n_runs)
    dof = n_runs * N_SEG - 1 - n_runs
    for rel in (0.98, 0.999, 1.001, 1.02, 1.5, 5.0):
        p_target = DOC_ALPHA * rel
        t_target = float(stats.t.isf(p_target / 2, dof))
        finding, out = dg.check_cubic(_cubic_segments(rng, n_runs, t_target), t_min=0.0)
        why = f"SEED={SEED} runs={n_runs} p={p_target:.6g} (documented ALPHA {DOC_ALPHA})"
        assert out["p_value"] == pytest.approx(p_target, rel=1e-6), why
        assert out["shift"] >= dg.CUBIC_MIN_SHIFT, why
        assert (finding is not None) == (rel < 1.0), why
        if finding:
            assert finding.confidence == pytest.approx(1.0 - p_target, rel=1e-9)


def test_alpha_is_the_documented_one_in_a_thousand() -> None:
    assert dg.ALPHA == pytest.approx(DOC_ALPHA)
    assert "`ALPHA = 1e-3`" in (Path(__file__).parents[1] / "docs" / "diagnosis.md").read_text()


def test_t_threshold_just_inside_and_just_outside() -> None:
    rng = np.random.default_rng(SEED)
    n_runs = 40  # many degrees of freedom: at t = T_CUBIC the p-value is well below ALPHA
    for rel in (0.99, 1.01):
        t_target = dg.T_CUBIC * rel
        finding, out = dg.check_cubic(_cubic_segments(rng, n_runs, t_target))
        why = f"SEED={SEED} t={t_target:.4g} (T_CUBIC={dg.T_CUBIC}): p={out['p_value']:.3g}"
        assert out["t"] == pytest.approx(t_target, rel=1e-6) and out["p_value"] < dg.ALPHA, why
        assert (finding is not None) == (rel > 1.0), why


def test_shift_threshold_just_inside_and_just_outside() -> None:
    rng = np.random.default_rng(SEED)
    amp0 = 0.02
    for rel in (0.98, 1.02):
        slope = rel * dg.CUBIC_MIN_SHIFT / amp0**2
        finding, out = dg.check_cubic(_cubic_segments(rng, 6, 30.0, slope=slope, amp0=amp0))
        why = f"SEED={SEED} shift={out['shift']:.4g} (CUBIC_MIN_SHIFT={dg.CUBIC_MIN_SHIFT})"
        assert out["shift"] == pytest.approx(rel * dg.CUBIC_MIN_SHIFT, rel=1e-6), why
        assert (finding is not None) == (rel > 1.0), why


# --- the tooth-period estimate ---------------------------------------------------------------

POSITIONS = 24
STEP_COUNTS = 71  # 1633 counts over the sweep: >= 2.3 cycles of the longest period drawn


def _tooth_views(rng: np.random.Generator, period: float, noise: float = 0.05) -> dg.RunViews:
    """Run coefficients with a ripple of ``period`` counts in stop position, a trend and noise."""
    stops = 20000 + STEP_COUNTS * np.arange(POSITIONS)
    runs = [SimpleNamespace(run=k + 1, stop_counts=int(s)) for k, s in enumerate(stops)]
    x = (stops - stops.mean()) / np.ptp(stops)
    n_feat = 6
    ripple = np.sin(2 * math.pi * stops[:, None] / period + rng.uniform(0, 2 * math.pi, n_feat))
    trend = rng.normal(0, 1, n_feat) * x[:, None] + rng.normal(0, 1, n_feat) * x[:, None] ** 2
    lin = ripple * rng.uniform(0.5, 1.5, n_feat) + trend + rng.normal(0, noise, (POSITIONS, n_feat))
    t = np.arange(400) * 1e-3
    mod = 1.0 + 0.05 * np.sin(2 * math.pi * stops / period + rng.uniform(0, 2 * math.pi))
    decay = np.exp(-3 * t) * np.sin(2 * math.pi * 17 * t)
    y = np.stack([np.outer(mod, decay), np.outer(mod, decay)], axis=2)
    return dg.RunViews(
        runs=runs,  # type: ignore[arg-type]
        is_train=np.ones(POSITIONS, dtype=bool),
        y=y,
        lin=lin,
        free=y,
        resid=np.zeros_like(y),
        dt=1e-3,
    )


def test_tooth_period_error_has_median_near_zero_over_fresh_seeds() -> None:
    errors, seeds = [], []
    for k in range(7):
        seed = (SEED + 7919 * k) % 2**32
        rng = np.random.default_rng(seed)
        period = float(rng.uniform(450, 700))
        finding, out = dg.check_tooth(_tooth_views(rng, period), np.random.default_rng(seed))
        assert finding is not None, f"seed {seed}: period {period:.1f} not found: {out}"
        errors.append(out["period_counts"] / period - 1.0)
        seeds.append(seed)
    text = f"SEED={SEED}: seeds {seeds}, relative errors {[f'{100 * e:+.2f} %' for e in errors]}"
    # per seed the error scatters by about 0.15 % (sd); a 1 % bias moves the median out of bounds
    assert abs(float(np.median(errors))) < 0.005, text
    assert max(abs(e) for e in errors) < 0.015, text
