"""Identification's train/held-out split, the diagnosis' decision thresholds, the tooth-period estimate.

* ``identify.split_runs``: training and held-out runs are disjoint, cover every run, and the
  held-out share is the one asked for (property over run counts and fractions, Hypothesis).
* The decision of a finding, ``gain.compare``: it stands when the one-sided paired t test over
  the held-out runs has p <= ``ALPHA_GAIN`` and the pooled held-out RMS drops by >= ``MIN_GAIN``.
  Synthetic per-run held-out errors are built so the paired test's p-value (resp. the gain) is
  exactly the one wanted, just inside and just outside the documented levels
  (docs/diagnosis.md: 0.01 and 2 %); the p-value is also checked against scipy's paired t test.
* The screening level ``checks.NOMINATE_P``, on ``check_extra_mode``:
  synthetic residuals (an impulse, whose Hann periodogram is flat, plus a sinusoid) whose peak
  ratio gives exactly the p-value wanted under the documented chi-square/Bonferroni null.
* The tooth-period estimate (``check_tooth`` and ``best_period``) on synthetic run coefficients
  with a known period: over several fresh seeds (printed in the message) the median relative
  error is near zero.

Names these tests depend on: ``sim_backend.analysis.identify``: ``split_runs``, ``DecayRun``;
``sim_backend.analysis.diagnosis.gain``: ``ALPHA_GAIN``, ``MIN_GAIN``, ``paired_test``,
``compare`` (reads ``base.test``, ``ref/ext.spec.effects``, ``ref/ext.belts``, ``ext.params``;
returns a ``results.Comparison`` with ``p_value``, ``significant``, ``relative_improvement``);
``sim_backend.analysis.diagnosis.checks``: ``NOMINATE_P``, ``BAND_EXCLUDE``,
``EXTRA_BAND_HZ``, ``check_extra_mode``, ``check_tooth``, ``best_period``, ``RunViews``
(``Statistic.p_value``, ``.value``, ``.nominated``, ``.params["period_counts"]``).
"""

from __future__ import annotations

import math
import secrets
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import optimize, signal, stats

from sim_backend.analysis.diagnosis import checks, extensions, gain
from sim_backend.analysis.diagnosis.results import Comparison, Statistic
from sim_backend.analysis.identify import DecayRun, split_runs

SEED = secrets.randbits(32)
DOCS = Path(__file__).parents[1] / "docs" / "diagnosis.md"
#: docs/diagnosis.md: "p <= `ALPHA_GAIN` = 0.01 **and** ... at least `MIN_GAIN` = 2 %" -- the
#: references the decisions are held to (not read from the code, so loosening it is caught)
DOC_ALPHA_GAIN = 0.01
DOC_MIN_GAIN = 0.02
#: docs/diagnosis.md: screening nominates at "p <= 0.05" (an extra mode on its p value alone)
DOC_NOMINATE_P = 0.05

# --- split_runs ------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(n=st.integers(0, 400), train_fraction=st.floats(0.5, 0.95))
@example(n=3, train_fraction=0.75)  # the boundary of "fewer than 4 runs: all train", always tried
@example(n=4, train_fraction=0.75)
@example(n=3, train_fraction=0.5)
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


@pytest.mark.parametrize("train_fraction", [0.0, 0.1, 0.3, 0.49])
def test_at_most_every_second_run_is_held_out(train_fraction: float) -> None:
    """A training share under one half asks for more held-out runs than training ones: the split
    holds out every second run at most (m >= 2), so the training runs stay interleaved."""
    train, test = split_runs(12, train_fraction)
    assert test == [1, 3, 5, 7, 9, 11] and train == [0, 2, 4, 6, 8, 10], (train_fraction, train, test)


def test_no_held_out_runs_when_training_on_everything() -> None:
    assert split_runs(10, 1.0) == (list(range(10)), [])


# --- the decision: held-out comparison, with synthetic per-run errors -----------------------

N_SAMPLES = 10
BELTS = SimpleNamespace(c1=0.293, c2=0.1, k1=439.0, k2=167.5)


def _compare(rng: np.random.Generator, e_ref: np.ndarray, e_ext: np.ndarray) -> Comparison:
    """``gain.compare`` on held-out runs whose per-run RMS errors are exactly ``e_ref``, ``e_ext``."""
    n, t_s = e_ref.size, np.arange(N_SAMPLES) * 1e-3
    runs = [DecayRun(20 + k, 20000 + 71 * k, 0.1, t_s, rng.normal(0, 1e-4, (N_SAMPLES, 2))) for k in range(n)]
    y = np.stack([r.y for r in runs])
    sign = rng.choice([-1.0, 1.0], size=(2, n, N_SAMPLES, 2))  # |error| is constant per run
    ref = SimpleNamespace(spec=SimpleNamespace(effects=()), belts=BELTS, params={})
    ext = SimpleNamespace(spec=SimpleNamespace(effects=("cubic_stiffness",)), belts=BELTS, params={})
    return gain.compare(
        "cubic_stiffness",
        SimpleNamespace(test=runs),  # type: ignore[arg-type]
        ref,  # type: ignore[arg-type]
        ext,  # type: ignore[arg-type]
        y + sign[0] * e_ref[:, None, None],
        y + sign[1] * e_ext[:, None, None],
        gain.METRIC_DYNAMICS,
    )


def _standard(rng: np.random.Generator, n: int) -> np.ndarray:
    z = rng.standard_normal(n)
    z -= z.mean()
    return z / z.std(ddof=1)


def _pooled_gain(e_ref: np.ndarray, e_ext: np.ndarray) -> float:
    """Relative drop of the pooled RMS (every run has as many samples)."""
    return float(1.0 - math.sqrt(np.sum(e_ext**2) / np.sum(e_ref**2)))


@pytest.mark.parametrize("n_runs", [5, 12, 48])
def test_alpha_gain_just_inside_is_a_finding_just_outside_is_not(n_runs: int) -> None:
    """ln(e_ref / e_ext) = mu + s z (z standardized): the paired t is mu sqrt(n) / s exactly."""
    rng = np.random.default_rng(SEED + n_runs)
    for rel in (0.98, 0.999, 1.001, 1.02, 1.5, 5.0):
        p_target = DOC_ALPHA_GAIN * rel
        t_target = float(stats.t.isf(p_target, n_runs - 1))
        mu = 0.3
        d = mu + mu * math.sqrt(n_runs) / t_target * _standard(rng, n_runs)
        e_ext = rng.uniform(0.5, 2.0, n_runs) * 1e-5
        e_ref = e_ext * np.exp(d)
        c = _compare(rng, e_ref, e_ext)
        why = (
            f"SEED={SEED} runs={n_runs} p={p_target:.6g} (documented ALPHA_GAIN {DOC_ALPHA_GAIN}): "
            f"p={c.p_value:.6g} t={c.statistic:.6g} gain={c.relative_improvement:.4g} "
            f"significant={c.significant}"
        )
        scipy_p = stats.ttest_rel(np.log(e_ref), np.log(e_ext), alternative="greater").pvalue
        assert float(scipy_p) == pytest.approx(p_target, rel=1e-6), why
        assert c.statistic == pytest.approx(t_target, rel=1e-6), why
        assert c.p_value == pytest.approx(p_target, rel=1e-6), why
        assert c.relative_improvement == pytest.approx(_pooled_gain(e_ref, e_ext), rel=1e-9), why
        assert c.relative_improvement >= 2 * DOC_MIN_GAIN, why  # the gain is not what decides here
        assert c.significant == (rel < 1.0), why


@pytest.mark.parametrize("n_runs", [5, 12])
def test_min_gain_just_inside_and_just_outside(n_runs: int) -> None:
    """ln(e_ref / e_ext) = mu (1 + 0.1 z): p is tiny, mu is solved for the pooled gain wanted."""
    rng = np.random.default_rng(SEED + 100 + n_runs)
    z = _standard(rng, n_runs)
    e_ext = rng.uniform(0.5, 2.0, n_runs) * 1e-5

    def pooled(mu: float) -> float:
        return _pooled_gain(e_ext * np.exp(mu * (1 + 0.1 * z)), e_ext)

    for rel in (0.98, 0.999, 1.001, 1.02):
        target = DOC_MIN_GAIN * rel
        mu = optimize.brentq(lambda m, g=target: pooled(m) - g, 1e-4, 1.0, xtol=1e-15)
        c = _compare(rng, e_ext * np.exp(mu * (1 + 0.1 * z)), e_ext)
        why = (
            f"SEED={SEED} runs={n_runs} gain={c.relative_improvement:.6g} (documented MIN_GAIN "
            f"{DOC_MIN_GAIN}): p={c.p_value:.3g} significant={c.significant}"
        )
        assert c.relative_improvement == pytest.approx(target, rel=1e-7), why
        assert c.p_value < 1e-4, why  # the p-value is not what decides here
        assert c.significant == (rel > 1.0), why


def test_paired_test_is_one_sided_and_guards_degenerate_input() -> None:
    e = np.array([1.0, 1.1, 0.9, 1.05]) * 1e-5
    worse = e * np.array([1.2, 1.1, 1.3, 1.15])
    t, p = gain.paired_test(e, worse)  # the extension is worse: no evidence for it
    assert t < 0 and p > 0.5
    assert gain.paired_test(e * 1.1, e) == (math.inf, 0.0)  # every run better by the same factor
    assert gain.paired_test(e[:1] * 2, e[:1]) == (0.0, 1.0)  # one pair: no test
    assert gain.paired_test(np.array([np.nan, 1.0]), np.array([1.0, 1.0])) == (0.0, 1.0)


def test_the_arrival_test_is_one_sided_on_squared_errors_and_guards_degenerate_input() -> None:
    e = np.array([1.0, 1.1, 0.9, 1.05]) * 1e-5
    worse = e * np.array([1.2, 1.1, 1.3, 1.15])
    t, p = gain.paired_sq_test(e, worse)
    assert t < 0 and p > 0.5
    d = e**2 - (0.5 * e) ** 2  # the differences the test is on, against scipy's paired t test
    t, p = gain.paired_sq_test(e, 0.5 * e)
    ref = stats.ttest_1samp(d, 0.0, alternative="greater")
    assert t == pytest.approx(ref.statistic, rel=1e-9) and p == pytest.approx(ref.pvalue, rel=1e-9)
    assert gain.paired_sq_test(e[:1] * 2, e[:1]) == (0.0, 1.0)
    assert gain.paired_sq_test(np.array([np.nan, 1.0]), np.array([1.0, 1.0])) == (0.0, 1.0)
    same = np.full(4, 1e-5)
    assert gain.paired_sq_test(2 * same, same) == (math.inf, 0.0)


def test_a_diverged_prediction_is_a_rejection_not_an_overflow() -> None:
    """An unstable extension's simulation of a held-out run runs away (1e200, then inf and nan):
    its errors are taken at the bound, the comparison names the runs and rejects, no warning."""
    rng = np.random.default_rng(SEED + 7)
    e_ref = rng.uniform(1.0, 2.0, 8) * 1e-5
    e_ext = 0.2 * e_ref  # far better on the runs that did not diverge
    good = _compare(rng, e_ref, e_ext)
    assert good.significant and good.diverged_runs == (), SEED
    c = _compare(rng, e_ref, e_ext)
    runs = [SimpleNamespace(run=r) for r in c.runs]
    y = np.zeros((8, N_SAMPLES, 2))
    y_ext = np.full_like(y, 1e-6)
    y_ext[2, 5:] = 1e200
    y_ext[5, 3:] = np.inf
    y_ext[6, 7:] = np.nan
    base = SimpleNamespace(test=[DecayRun(r.run, 0, 0.1, np.arange(N_SAMPLES) * 1e-3, y[0]) for r in runs])
    ref = SimpleNamespace(spec=SimpleNamespace(effects=()), belts=BELTS, params={})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lost = gain.compare(
            "payload_change",
            base,  # type: ignore[arg-type]
            ref,  # type: ignore[arg-type]
            ref,  # type: ignore[arg-type]
            np.full_like(y, 1e-5),
            y_ext,
            gain.METRIC_DYNAMICS,
        )
    assert lost.diverged_runs == (c.runs[2], c.runs[5], c.runs[6]), SEED
    assert not lost.significant and np.all(np.isfinite(lost.err_extended)), SEED
    assert max(lost.err_extended) <= 2 * extensions.DIVERGED_RAD, SEED


def test_decision_levels_are_the_documented_ones() -> None:
    assert gain.ALPHA_GAIN == pytest.approx(DOC_ALPHA_GAIN)
    assert gain.MIN_GAIN == pytest.approx(DOC_MIN_GAIN)
    assert checks.NOMINATE_P == pytest.approx(DOC_NOMINATE_P)
    text = DOCS.read_text()
    assert "p <= `ALPHA_GAIN` = 0.01" in text and "`MIN_GAIN` = 2 %" in text


# --- the screening level, on the extra-mode periodogram -------------------------------------

N_EXTRA = 2000
DT = 1e-3
EXCLUDE_HZ = (17.5, 32.0)
NFFT = 1 << math.ceil(math.log2(2 * N_EXTRA))
K_PEAK = 504  # the bin of the planted peak (123 Hz)


def _extra_residuals(amp: float, n_runs: int) -> np.ndarray:
    """An impulse at mid-record (its Hann periodogram is flat) plus a cosine on a bin, in phase."""
    t = (np.arange(N_EXTRA) - N_EXTRA // 2) * DT
    r = np.zeros((n_runs, N_EXTRA, 2))
    r[:, N_EXTRA // 2, :] = 1.0
    return r + amp * np.cos(2 * math.pi * K_PEAK / (NFFT * DT) * t)[None, :, None]


def _peak_ratio(r: np.ndarray) -> float:
    """Periodogram at the planted bin over its local median (the documented statistic)."""
    win = signal.windows.hann(N_EXTRA)
    p_avg = (np.abs(np.fft.rfft(r * win[None, :, None], NFFT, axis=1)) ** 2).mean(axis=(0, 2))
    return float(p_avg[K_PEAK] / np.median(p_avg[K_PEAK - 40 : K_PEAK + 41]))


def _bins_searched() -> int:
    f = np.fft.rfftfreq(NFFT, DT)
    allowed = (f >= 2.0) & (f <= 0.4 / DT)
    for fx in EXCLUDE_HZ:
        allowed &= np.abs(f - fx) > max(checks.BAND_EXCLUDE * fx, checks.EXTRA_BAND_HZ)
    return int(allowed.sum())


def _extra_statistic(ratio: float, n_runs: int) -> Statistic:
    amp = optimize.brentq(
        lambda a: _peak_ratio(_extra_residuals(a, n_runs)) - ratio, 0.0, 0.05, xtol=1e-16, rtol=1e-14
    )
    r = _extra_residuals(amp, n_runs)
    views = checks.RunViews(
        runs=[],
        is_train=np.ones(n_runs, dtype=bool),
        y=r,
        lin=np.zeros((n_runs, 4)),
        free=r,
        resid=r,
        dt=DT,
    )
    st = checks.check_extra_mode(views, EXCLUDE_HZ)
    assert st.params["frequency_hz"] == pytest.approx(K_PEAK / (NFFT * DT)), st
    assert st.value == pytest.approx(ratio, rel=1e-9), st
    return st


def test_nominate_p_just_inside_and_just_outside() -> None:
    """One run, two channels: K = 2 averaged spectra, p = bins * P(chi2(2K) / 2K > ratio)."""
    k, bins = 2, _bins_searched()
    for rel in (0.98, 0.999, 1.001, 1.02, 1.5):
        p_target = DOC_NOMINATE_P * rel
        ratio = float(stats.chi2.isf(p_target / bins, 2 * k)) / (2 * k)
        st = _extra_statistic(ratio, 1)
        why = f"p={p_target:.6g} (doc {DOC_NOMINATE_P}) ratio={ratio:.6g}: {st.p_value} {st.nominated}"
        assert st.p_value == pytest.approx(p_target, rel=1e-6), why
        assert st.nominated == (rel < 1.0), why


def test_a_weak_peak_of_many_spectra_is_nominated_on_its_p_value() -> None:
    """Eight runs: K = 16 averaged spectra, a peak 3-5 times its local median is far beyond the
    noise (p < 5e-4) and is nominated however small its ratio: the held-out comparison decides."""
    for ratio in (3.0, 4.0, 5.0):
        st = _extra_statistic(ratio, 8)
        why = f"ratio={st.value:.6g}: {st.p_value=} {st.nominated=}"
        assert st.p_value < 1e-2 * DOC_NOMINATE_P and st.nominated, why


# --- the tooth-period estimate ---------------------------------------------------------------

POSITIONS = 24
STEP_COUNTS = 71  # 1633 counts over the sweep: >= 2.3 cycles of the longest period drawn


def _tooth_views(rng: np.random.Generator, period: float, noise: float = 0.05) -> checks.RunViews:
    """Run coefficients with a ripple of ``period`` counts in stop position, a trend and noise."""
    stops = 20000 + STEP_COUNTS * np.arange(POSITIONS)
    runs = [SimpleNamespace(run=k + 1, stop_counts=int(s)) for k, s in enumerate(stops)]
    x = (stops - stops.mean()) / np.ptp(stops)
    n_feat = 4  # check_tooth looks at the arrival state (the first four coefficients)
    ripple = np.sin(2 * math.pi * stops[:, None] / period + rng.uniform(0, 2 * math.pi, n_feat))
    trend = rng.normal(0, 1, n_feat) * x[:, None] + rng.normal(0, 1, n_feat) * x[:, None] ** 2
    lin = ripple * rng.uniform(0.5, 1.5, n_feat) + trend + rng.normal(0, noise, (POSITIONS, n_feat))
    t = np.arange(400) * 1e-3
    mod = 1.0 + 0.05 * np.sin(2 * math.pi * stops / period + rng.uniform(0, 2 * math.pi))
    decay = np.exp(-3 * t) * np.sin(2 * math.pi * 17 * t)
    y = np.stack([np.outer(mod, decay), np.outer(mod, decay)], axis=2)
    return checks.RunViews(
        runs=runs,  # type: ignore[arg-type]
        is_train=np.ones(POSITIONS, dtype=bool),
        y=y,
        lin=lin,
        free=y,
        resid=np.zeros_like(y),
        dt=1e-3,
    )


def test_tooth_period_error_has_median_near_zero_over_fresh_seeds() -> None:
    errors, scan_errors, seeds = [], [], []
    for _ in range(7):
        seed = secrets.randbits(32)
        seeds.append(seed)
        rng = np.random.default_rng(seed)
        period = float(rng.uniform(450, 700))
        views = _tooth_views(rng, period)
        st = checks.check_tooth(views, np.random.default_rng(seed))
        assert st.nominated, f"seed {seed}: period {period:.1f} not nominated: {st}"
        errors.append(st.params["period_counts"] / period - 1.0)
        stops = np.array([r.stop_counts for r in views.runs], dtype=float)
        scan = checks.best_period(stops, views.lin[:, :4])
        assert scan is not None, f"seed {seed}: best_period found no period"
        scan_errors.append(scan / period - 1.0)
    for name, err in (("check_tooth", errors), ("best_period", scan_errors)):
        text = f"{name}: seeds {seeds}, relative errors {[f'{100 * e:+.2f} %' for e in err]}"
        # per seed the error scatters by about 0.15 % (sd); a 1 % bias moves the median out of bounds
        assert abs(float(np.median(err))) < 0.005, text
        assert max(abs(e) for e in err) < 0.015, text
