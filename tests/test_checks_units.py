"""The diagnosis' screening statistics piece by piece, on noise-free synthetic data with a known
answer (sim_backend/analysis/diagnosis/checks.py): the per-run views, the segment modes and
amplitudes of a free decay, the pooled cubic-stiffness slope, the decay envelope and its fit,
and the between-group share of every cut; ``check_payload``'s guards (six runs with mode 1,
the share and shift levels, two runs a group) and its effect size, on drawn frequency shifts.

Written against mutants of checks.py that survived its fast subset (docs/benchmarks.md). Fresh
draws every run; the seed is in every assertion message (``SEED=<n>`` replays one).
"""

from __future__ import annotations

import math
import os
import secrets
from types import SimpleNamespace

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import checks
from sim_backend.analysis.identify import DecayRun

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
DT = 1e-3


def _modes(rng: np.random.Generator, ratio=(2.0, 3.0)) -> list[tuple[float, float]]:
    """Two lightly damped modes (Hz, damping ratio) a factor ``ratio`` apart (Eq. (5)'s: 2-3)."""
    f1 = rng.uniform(12.0, 20.0)
    return [(f1, rng.uniform(0.01, 0.03)), (f1 * rng.uniform(*ratio), rng.uniform(0.005, 0.02))]


def _decay(rng: np.random.Generator, modes, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(free (n, 2): both channels a different mix of the modes, amplitude (mode, channel, 2))."""
    t = np.arange(n) * DT
    out = np.zeros((n, 2))
    coef = rng.uniform(0.5, 2.0, (2, 2, 2)) * rng.choice([-1.0, 1.0], (2, 2, 2))
    for k, (f, z) in enumerate(modes):
        w = 2 * math.pi * f
        sig, wd = -z * w, w * math.sqrt(1 - z * z)
        for ch in range(2):
            c, s = coef[k, ch]
            out[:, ch] += np.exp(sig * t) * (c * np.cos(wd * t) + s * np.sin(wd * t))
    return 1e-4 * out, 1e-4 * coef


def test_run_views_sort_every_run_by_stop_and_mark_the_training_ones() -> None:
    rng = np.random.default_rng(SEED)
    n, k = 50, 6
    runs = [
        DecayRun(r + 1, int(s), 0.5, np.arange(n) * DT, rng.normal(0, 1, (n, 2)))
        for r, s in enumerate(rng.permutation(np.arange(10)) * 71 + 20000)
    ]
    train, test = runs[:7], runs[7:]
    bases = {r.run: rng.normal(0, 1, (n, 2, k)) for r in runs}
    base = SimpleNamespace(
        train=train, test=test, dt=DT, basis=lambda rs: np.stack([bases[r.run] for r in rs])
    )
    v = checks.run_views(base)  # type: ignore[arg-type]
    why = f"seed {SEED}"
    assert [r.stop_counts for r in v.runs] == sorted(r.stop_counts for r in runs), why
    assert sorted(r.run for r in v.runs) == list(range(1, 11)), why
    assert list(v.is_train) == [r in train for r in v.runs], why
    for i, r in enumerate(v.runs):
        g = bases[r.run].reshape(-1, k)
        coef, *_ = np.linalg.lstsq(g, r.y.reshape(-1), rcond=None)
        np.testing.assert_allclose(v.lin[i], coef, rtol=1e-8, atol=1e-10, err_msg=why)
        np.testing.assert_allclose(v.resid[i], r.y - (g @ coef).reshape(n, 2), atol=1e-9, err_msg=why)
        forced = (bases[r.run][..., 4:] @ coef[4:]).reshape(n, 2)
        np.testing.assert_allclose(v.free[i], r.y - forced, atol=1e-9, err_msg=why)
    assert v.dt == DT


def test_segment_modes_of_a_noise_free_decay() -> None:
    """Segment mid times, mode 1's frequency in every segment, and both modes' amplitudes
    decaying exactly as exp(-zeta w t) from segment to segment."""
    rng = np.random.default_rng(SEED)
    modes = _modes(rng)
    n, segments = 800, 8
    free = np.stack([_decay(rng, modes, n)[0] for _ in range(3)])
    t_mid, f1, amp = checks.segment_modes(free, DT, segments)
    length = n // segments
    why = f"seed {SEED}: modes {modes}"
    np.testing.assert_allclose(t_mid, (np.arange(segments) + 0.5) * length * DT, rtol=1e-12, err_msg=why)
    np.testing.assert_allclose(f1, modes[0][0], rtol=1e-4, err_msg=why)
    for k, (f, z) in enumerate(modes):
        decay = np.exp(-z * 2 * math.pi * f * np.arange(segments) * length * DT)
        np.testing.assert_allclose(
            amp[:, :, k] / amp[:, :1, k], np.tile(decay, (3, 1)), rtol=1e-4, err_msg=why
        )


def test_a_third_unmodelled_mode_does_not_pull_mode_one_in_a_segment() -> None:
    """The segments' ESPRIT has room for three modes: a third one above mode 2 (a belt mode the
    model lacks, a fifth of their size) leaves mode 1's frequency exact in every segment (with
    room for two, it is off by about 3 % or lost). A third mode half their size also pulls the
    whole record's order-4 estimate off by over 10 % in 0.6 % of draws (6 of 1000), and the
    segments are then not measured at all: a limit of ``segment_modes``, not tested here."""
    rng = np.random.default_rng(SEED)
    modes = _modes(rng)
    third = [(modes[0][0] * rng.uniform(3.5, 5.0), rng.uniform(0.005, 0.02))]
    n, segments = 800, 8
    free = np.stack([_decay(rng, modes, n)[0] + 0.2 * _decay(rng, third, n)[0] for _ in range(3)])
    _, f1, _ = checks.segment_modes(free, DT, segments)
    why = f"seed {SEED}: modes {modes}, third {third}"
    np.testing.assert_allclose(f1, modes[0][0], rtol=1e-6, err_msg=why)


def test_cubic_slope_and_shift_are_recovered_exactly() -> None:
    """Relative frequency 1 + slope a^2 per run (each run its own base frequency): the pooled
    slope is ``slope`` and the shift slope * max(a0)^2."""
    rng = np.random.default_rng(SEED)
    runs, segments = 6, 10
    slope = rng.uniform(-80, 80)
    amp = np.zeros((runs, segments, 2))
    amp[:, :, 0] = rng.uniform(2e-4, 2e-3, (runs, 1)) * np.exp(-0.3 * np.arange(segments))
    amp[:, :, 1] = 0.3 * amp[:, :, 0]
    f1 = rng.uniform(14, 18, (runs, 1)) * (1 + slope * amp[:, :, 0] ** 2)
    st = checks.check_cubic((np.arange(segments) * 0.05, f1, amp))
    why = f"seed {SEED}: slope {slope}, {st}"
    # a small second-order term: the run's mean frequency, not its base, divides (1 + slope a^2)
    assert st.value == pytest.approx(slope, rel=2e-3), why
    assert st.effect_size == pytest.approx(st.value * np.max(amp[:, 0, 0]) ** 2, rel=1e-12), why
    assert st.params["kappa_per_rad2"] == pytest.approx(st.value * 8 / 3, rel=1e-12), why
    # noise-free: the slope's standard error is tiny and its t statistic huge (p two-sided ~ 0)
    assert st.p_value < 1e-6 or abs(slope) < 1.0, why


@pytest.mark.parametrize("d_share", [0.0, 0.3, 0.8])
def test_envelope_fit_recovers_viscous_and_dry_parts(d_share: float) -> None:
    rng = np.random.default_rng([SEED, int(10 * d_share)])
    a0, sigma = rng.uniform(1e-4, 1e-3), rng.uniform(1.0, 5.0)
    d = a0 * d_share
    # to where the envelope has fallen to 1.5 d (dry friction stops the arm at d)
    t_end = math.log((a0 + d) / (2.5 * d)) / sigma if d else 0.6
    t = np.linspace(0, t_end, 20)
    a = (a0 + d) * np.exp(-sigma * t) - d
    got = checks.envelope_fit(t, a)
    why = f"seed {SEED}: a0 {a0} sigma {sigma} d {d}: {got}"
    assert got[0] == pytest.approx(a0, rel=1e-5), why
    assert got[1] == pytest.approx(sigma, rel=1e-5), why
    assert got[2] == pytest.approx(d, rel=1e-4, abs=1e-6 * a0), why


def test_peak_envelopes_follow_mode_one_alone() -> None:
    """Half-cycle peaks of theta2, mode 2 filtered out: they decay at mode 1's rate zeta1 w1."""
    rng = np.random.default_rng(SEED)
    modes = _modes(rng, ratio=(2.5, 3.5))  # mode 2 where the band-pass has cut it to a few %
    free = np.stack([_decay(rng, modes, 1500)[0] for _ in range(2)])
    env = checks.peak_envelopes(free, DT, modes[0][0], floor=0.0)
    why = f"seed {SEED}: modes {modes}"
    assert [i for i, _, _ in env] == [0, 1], why
    f, z = modes[0]
    for _, t, a in env:
        inner = slice(2, -2)  # the filter's edges aside
        gaps = np.diff(t[inner])  # a peak every half period (to a few samples: peaks are sampled)
        assert abs(np.mean(gaps) - 0.5 / f) <= DT and np.all(np.abs(gaps - 0.5 / f) <= 4.01 * DT), why
        rate = -np.polyfit(t[inner], np.log(a[inner]), 1)[0]  # the peaks wobble by a few % (mode 2's leak)
        assert rate == pytest.approx(z * 2 * math.pi * f, rel=0.1), f"{why}: rate {rate}"


def test_split_ratios_are_the_between_share_of_every_cut() -> None:
    rng = np.random.default_rng(SEED)
    x = rng.normal(0, 1, (20, 9)) * rng.uniform(0.1, 10, (20, 1))
    got = checks._split_ratios(x)
    for row, shares in zip(x, got, strict=True):
        s = np.sort(row)
        for k in range(1, s.size):
            lo, hi = s[:k], s[k:]
            between = lo.size * (lo.mean() - s.mean()) ** 2 + hi.size * (hi.mean() - s.mean()) ** 2
            assert shares[k - 1] == pytest.approx(between / np.sum((s - s.mean()) ** 2), rel=1e-9), (
                f"seed {SEED}: row {row}, cut {k}"
            )
    assert np.all(checks._split_ratios(np.ones((2, 5))) == 0)


# --- check_tooth: the trend it removes, and its screening level ------------------------------


def _tooth(rng: np.random.Generator) -> checks.RunViews:
    """24 runs whose arrival state has a ripple of a random tooth period (450-700 counts)."""
    from test_split_and_thresholds import _tooth_views

    return _tooth_views(rng, float(rng.uniform(450, 700)))


@pytest.mark.parametrize("grouped", [False, True], ids=["one group", "payload groups"])
def test_the_tooth_trend_is_a_shared_quadratic_plus_each_groups_level_and_slope(grouped: bool) -> None:
    """The trend removed before the sinusoid search (docstring: "with payload groups the trend
    is fitted per group"): a quadratic in stop position shared by every run, and with groups a
    level and a slope of the heavier group's own, nothing else (its column space, exactly)."""
    rng = np.random.default_rng(SEED)
    views = _tooth(rng)
    heavier = frozenset(int(r) for r in rng.choice(np.arange(1, 25), 12, replace=False)) if grouped else None
    st = checks.check_tooth(views, np.random.default_rng(SEED), heavier=heavier)
    stops = np.array([r.stop_counts for r in views.runs], dtype=float)
    x = (stops - stops.mean()) / np.ptp(stops)
    cols = [np.ones_like(x), x, x * x]
    if grouped:
        g = np.array([r.run in heavier for r in views.runs], dtype=float)
        cols += [g, g * x]
    want = np.column_stack(cols)
    trend = np.asarray(st.plot["trend"])
    why = f"seed {SEED}, groups {sorted(heavier) if heavier else None}"
    assert np.linalg.matrix_rank(trend) == trend.shape[1] == want.shape[1], why
    for m, name in ((want, "expected in the trend"), (trend, "trend in the expected")):
        other = trend if m is want else want
        coef, *_ = np.linalg.lstsq(other, m, rcond=None)
        assert np.max(np.abs(other @ coef - m)) < 1e-9, f"{why}: a column {name} is missing"


@pytest.mark.parametrize("grouped", [False, True], ids=["one group", "payload groups"])
def test_a_tooth_p_value_at_the_screening_level_nominates_and_just_above_it_does_not(
    grouped, monkeypatch
) -> None:
    """Nominated at p <= NOMINATE_P (docs/diagnosis.md: "p <= 0.05"): the level set to the very
    p-value a clear ripple gets, the same draw is nominated; set one ulp below it, it is not."""
    rng = np.random.default_rng(SEED)
    views = _tooth(rng)
    heavier = frozenset(range(1, 25, 2)) if grouped else None
    st = checks.check_tooth(views, np.random.default_rng(SEED), heavier=heavier)
    why = f"seed {SEED}: {st.p_value=}, {st.value=}, {st.nominated=}"
    assert st.nominated and st.value >= checks.TOOTH_MIN_SHARE, why
    for level, nominated in ((st.p_value, True), (math.nextafter(st.p_value, 0.0), False)):
        monkeypatch.setattr(checks, "NOMINATE_P", level)
        again = checks.check_tooth(views, np.random.default_rng(SEED), heavier=heavier)
        assert again.p_value == st.p_value and again.nominated is nominated, f"{why}; level {level!r}"


@pytest.mark.parametrize("grouped", [False, True], ids=["one group", "payload groups"])
def test_best_period_is_check_tooths_scan_without_the_null(grouped: bool) -> None:
    """``best_period`` (the leave-one-out's period search) is documented as ``check_tooth``'s scan
    without its permutation null: on the same runs and groups both give the same period."""
    rng = np.random.default_rng(SEED)
    views = _tooth(rng)
    heavier = frozenset(int(r) for r in rng.choice(np.arange(1, 25), 12, replace=False)) if grouped else None
    st = checks.check_tooth(views, np.random.default_rng(SEED), heavier=heavier)
    stops = np.array([r.stop_counts for r in views.runs], dtype=float)
    group = np.array([r.run in heavier for r in views.runs]) if heavier else None
    scan = checks.best_period(stops, views.lin[:, :4], group)
    why = f"seed {SEED}, groups {sorted(heavier) if heavier else None}: {scan} against {st.params}"
    assert scan is not None and scan == pytest.approx(st.params["period_counts"], rel=1e-9), why


def test_the_shared_tooth_scan_has_a_level_per_group_and_one_sinusoid() -> None:
    """``tooth_scan(shared=True)`` (the leave-one-out's search with payload groups, the groups'
    states in one frame): the trend is one quadratic plus the heavier group's level, the
    sinusoid bases have two columns for all runs, and coefficients made of each group's own
    level, one quadratic and one sinusoid (no noise) give back the sinusoid's period."""
    rng = np.random.default_rng(SEED)
    n, period = 24, float(rng.uniform(450, 700))
    stops = 20000.0 + 71.0 * np.arange(n)
    group = rng.permutation(np.arange(n) % 2).astype(bool)
    x = (stops - stops.mean()) / np.ptp(stops)
    ripple = np.sin(2 * math.pi * stops[:, None] / period + rng.uniform(0, 2 * math.pi, 4))
    lin = (
        rng.uniform(0.5, 1.5, 4) * ripple
        + rng.normal(0, 1, 4) * x[:, None]
        + rng.normal(0, 1, 4) * x[:, None] ** 2
        + group[:, None] * rng.normal(0, 5, 4)
    )
    scan = checks.tooth_scan(stops, lin, group, shared=True)
    why = f"seed {SEED}, period {period:.2f}"
    assert scan is not None and scan.bases.shape[2] == 2 and scan.basis_group is None, why
    want = np.column_stack([np.ones(n), x, x * x, group.astype(float)])
    coef, *_ = np.linalg.lstsq(scan.trend, want, rcond=None)
    assert scan.trend.shape[1] == 4 and np.max(np.abs(scan.trend @ coef - want)) < 1e-9, why
    assert scan.best_period() == pytest.approx(period, rel=1e-4), why
    again = checks.best_period(stops, lin, group, shared=True)
    assert again == pytest.approx(scan.best_period(), rel=1e-12), why


def test_the_jackknife_of_leave_one_out_means_is_the_standard_error_of_the_mean() -> None:
    """``jackknife_se`` (the tooth period's standard error from its leave-one-out searches): for
    the leave-one-out means of a sample it is exactly s / sqrt(n); under two estimates, 0."""
    from sim_backend.analysis.diagnosis import jackknife_se

    rng = np.random.default_rng(SEED)
    x = rng.normal(rng.uniform(-5, 5), rng.uniform(0.1, 3), int(rng.integers(3, 60)))
    loo = [float(np.delete(x, i).mean()) for i in range(x.size)]
    why = f"seed {SEED}, n {x.size}"
    assert jackknife_se(loo) == pytest.approx(float(np.std(x, ddof=1)) / math.sqrt(x.size), rel=1e-9), why
    assert jackknife_se([]) == 0.0 and jackknife_se([571.0]) == 0.0, why


# --- more of the diagnosis' screening (survivors of session 5's sample) ----------------------


def test_the_best_split_finds_two_clear_groups_and_cuts_between_them() -> None:
    """Two groups of run frequency shifts far apart (shuffled): the best cut is midway between
    the groups' nearest values, the labels are the groups, the share is their between share."""
    rng = np.random.default_rng(SEED)
    lo, hi = rng.normal(0.0, 0.01, 7), rng.normal(1.0, 0.01, 5)
    d = np.concatenate([lo, hi])
    perm = rng.permutation(d.size)
    share, cut, labels = checks._best_split(d[perm])
    why = f"seed {SEED}"
    assert cut == pytest.approx(0.5 * (lo.max() + hi.min()), rel=1e-12), why
    np.testing.assert_array_equal(labels, (perm >= 7).astype(int), err_msg=why)
    between = (7 * (lo.mean() - d.mean()) ** 2 + 5 * (hi.mean() - d.mean()) ** 2) / np.sum(
        (d - d.mean()) ** 2
    )
    assert share == pytest.approx(between, rel=1e-9), why


def test_the_tooth_modulation_is_the_relative_amplitude_of_the_ripple_in_the_decay_size() -> None:
    """The effect size of ``check_tooth``: the decays' peak-to-peak size modulated by 5 % at the
    tooth period (``_tooth_views``) is found as 0.05 of its mean, at the estimated period."""
    rng = np.random.default_rng(SEED)
    views = _tooth(rng)
    st = checks.check_tooth(views, np.random.default_rng(SEED))
    assert st.effect_size == pytest.approx(0.05, rel=0.02), f"seed {SEED}: {st.effect_size}, {st.params}"


def test_a_tooth_search_over_runs_at_one_stop_is_refused() -> None:
    """Twelve runs or more at a single stop position: no span to search a period over; the
    statistic says so and nominates nothing."""
    from test_split_and_thresholds import _tooth_views

    views = _tooth_views(np.random.default_rng(SEED), 500.0)
    for r in views.runs:
        r.stop_counts = 20000
    st = checks.check_tooth(views, np.random.default_rng(SEED))
    assert not st.nominated and math.isnan(st.value) and st.note == "fewer than 12 runs", st


def test_the_coulomb_sag_looks_at_the_training_runs_when_there_are_six() -> None:
    """With six training runs or more (seven here) the envelope statistic is computed from them
    alone: held-out runs of another decay change nothing; with fewer every run is used."""
    rng = np.random.default_rng(SEED)
    modes = _modes(rng, ratio=(2.5, 3.5))
    train = np.stack([_decay(rng, modes, 1500)[0] for _ in range(7)])
    other = np.stack([3.0 * _decay(rng, [(modes[0][0], 0.06), modes[1]], 1500)[0] for _ in range(4)])

    def views(free: np.ndarray, is_train: np.ndarray) -> checks.RunViews:
        return checks.RunViews(
            runs=[], is_train=is_train, y=free, lin=np.zeros((len(free), 4)), free=free, resid=free, dt=DT
        )

    alone = checks.check_coulomb(views(train, np.ones(7, dtype=bool)), modes[0][0], 1e-9)
    mixed = np.concatenate([train, other])
    with_held_out = checks.check_coulomb(views(mixed, np.arange(11) < 7), modes[0][0], 1e-9)
    why = f"seed {SEED}: {alone.value} {with_held_out.value}"
    assert with_held_out.value == alone.value and with_held_out.params == alone.params, why
    few = checks.check_coulomb(views(mixed, np.arange(11) < 5), modes[0][0], 1e-9)
    assert few.params["decays"] > 7 and few.value != alone.value, f"{why} {few.value} {few.params}"


def test_standardizing_gives_each_feature_zero_mean_and_unit_spread_and_leaves_a_constant_zero() -> None:
    """``check_tooth`` compares features of different units: each column is centred and divided
    by its own standard deviation; a constant column stays zero (not divided by 0)."""
    rng = np.random.default_rng(SEED)
    a = rng.normal(0.0, 1.0, (24, 4)) * np.array([1e-4, 3.0, 50.0, 1.0]) + np.array([1.0, -2.0, 0.0, 5.0])
    a[:, 3] = 5.0
    z = checks._standardize(a)
    why = f"seed {SEED}"
    np.testing.assert_allclose(z[:, :3].mean(axis=0), 0.0, atol=1e-9, err_msg=why)
    np.testing.assert_allclose(z[:, :3].std(axis=0), 1.0, rtol=1e-9, err_msg=why)
    assert np.all(z[:, 3] == 0.0), why


# --- check_payload: its guards and its effect size -------------------------------------------


def _payload(monkeypatch, rng: np.random.Generator, n_lo: int, n_hi: int, n_nan: int = 0):
    """``check_payload`` on drawn run frequency shifts: a lighter group ``n_hi`` runs about 1 %
    above a heavier one of ``n_lo``, and ``n_nan`` runs with no mode 1 (nan), shuffled; the null
    set to zeros (so p = 1 / (PERMUTATIONS + 1), under the screening level)."""
    d = np.concatenate([rng.normal(0.0, 1e-4, n_lo), rng.normal(0.01, 1e-4, n_hi), np.full(n_nan, np.nan)])
    perm = rng.permutation(d.size)
    d = d[perm]
    monkeypatch.setattr(checks, "run_frequency_shifts", lambda base, views: d.copy())
    monkeypatch.setattr(checks, "_best_split_shares", lambda x: np.zeros(x.shape[0]))
    runs = [SimpleNamespace(run=100 + k, stop_counts=20000 + 71 * k) for k in range(d.size)]
    views = SimpleNamespace(runs=runs)
    ok = np.isfinite(d)
    lighter = [100 + k for k in np.flatnonzero(ok & (d > 0.005))]
    heavier = [100 + k for k in np.flatnonzero(ok & (d < 0.005))]
    diff = float(np.mean(d[ok & (d > 0.005)]) - np.mean(d[ok & (d < 0.005)])) if lighter and heavier else 0.0
    return views, d, heavier, lighter, diff


@pytest.mark.parametrize(("n_lo", "n_hi", "n_nan"), [(4, 2, 0), (3, 5, 3), (7, 6, 2)])
def test_a_payload_split_reports_its_groups_and_their_frequency_difference(
    monkeypatch, n_lo, n_hi, n_nan
) -> None:
    """The effect size is the lighter group's mean shift minus the heavier one's; the groups are
    named by run; runs without mode 1 are in neither."""
    rng = np.random.default_rng([SEED, n_lo, n_hi, n_nan])
    views, d, heavier, lighter, diff = _payload(monkeypatch, rng, n_lo, n_hi, n_nan)
    st = checks.check_payload(None, views, rng)  # type: ignore[arg-type]
    why = f"seed {SEED}: d {d}, {st}"
    assert st.p_value == 1 / (checks.PERMUTATIONS + 1) and st.nominated, why
    assert sorted(st.params["heavier_runs"]) == heavier and sorted(st.params["lighter_runs"]) == lighter, why
    assert st.effect_size == pytest.approx(diff, rel=1e-12) and diff > 0.009, why


def test_a_payload_split_needs_six_runs_with_mode_one(monkeypatch) -> None:
    """Six runs with a mode 1 are screened; five (the rest without) are refused."""
    rng = np.random.default_rng(SEED)
    for n_hi, screened in ((3, True), (2, False)):
        views, d, *_ = _payload(monkeypatch, rng, 3, n_hi, n_nan=4)
        st = checks.check_payload(None, views, rng)  # type: ignore[arg-type]
        why = f"seed {SEED}: {6 if screened else 5} runs, {st}"
        if screened:
            assert st.nominated and math.isfinite(st.value) and st.note == "", why
        else:
            assert not st.nominated and math.isnan(st.value) and st.note == "too few runs with two modes", why


@pytest.mark.parametrize("level", ["PAYLOAD_MIN_SHARE", "PAYLOAD_MIN_SHIFT"])
def test_a_payload_split_is_nominated_at_its_share_and_shift_levels_and_not_just_above(
    monkeypatch, level
) -> None:
    """Nominated at share >= PAYLOAD_MIN_SHARE and shift >= PAYLOAD_MIN_SHIFT: the level set just
    below, at, and one ulp above the draw's own value."""
    rng = np.random.default_rng(SEED)
    views, _, _, _, diff = _payload(monkeypatch, rng, 4, 4)
    st = checks.check_payload(None, views, np.random.default_rng(SEED))  # type: ignore[arg-type]
    own = st.value if level == "PAYLOAD_MIN_SHARE" else st.effect_size
    assert st.nominated and own > 0, f"seed {SEED}: {st}"
    for at, nominated in (
        (math.nextafter(own, 0.0), True),
        (own, True),
        (math.nextafter(own, math.inf), False),
    ):
        monkeypatch.setattr(checks, level, at)
        again = checks.check_payload(None, views, np.random.default_rng(SEED))  # type: ignore[arg-type]
        assert again.nominated is nominated, f"seed {SEED}: {level} {at!r}, own {own!r}, {again}"


def test_a_payload_split_needs_two_runs_in_each_group(monkeypatch) -> None:
    """A group of one run is no payload group: nominated with two or three in the smaller group."""
    rng = np.random.default_rng(SEED)
    for n_hi, nominated in ((1, False), (2, True), (3, True)):
        views, *_ = _payload(monkeypatch, rng, 6, n_hi)
        st = checks.check_payload(None, views, rng)  # type: ignore[arg-type]
        assert st.nominated is nominated, f"seed {SEED}: smaller group {n_hi}, {st}"


def test_the_coulomb_effect_size_is_the_dry_share_at_each_envelopes_first_peak(monkeypatch) -> None:
    """The effect size of ``check_coulomb``: the median dry share d / (A0 + d), each envelope's
    time counted from its own first peak (A0 the amplitude there): envelopes of a known dry share
    that start late in their records give it back."""
    rng = np.random.default_rng(SEED)
    d_share = float(rng.uniform(0.2, 0.6))
    envs = []
    for i in range(6):
        a0, sigma, t0 = rng.uniform(1e-4, 1e-3), rng.uniform(1.0, 5.0), rng.uniform(0.2, 0.8)
        d = a0 * d_share
        t_end = math.log((a0 + d) / (2.5 * d)) / sigma
        t = np.linspace(0, t_end, 20)
        envs.append((i, t0 + t, (a0 + d) * np.exp(-sigma * t) - d))
    monkeypatch.setattr(checks, "peak_envelopes", lambda free, dt, f1, floor: envs)
    free = np.zeros((6, 10, 2))
    views = checks.RunViews(
        runs=[], is_train=np.ones(6, dtype=bool), y=free, lin=np.zeros((6, 4)), free=free, resid=free, dt=DT
    )
    st = checks.check_coulomb(views, 2.0, 1e-9)
    why = f"seed {SEED}: dry share {d_share}, {st.effect_size}"
    assert st.effect_size == pytest.approx(d_share / (1 + d_share), rel=1e-4), why  # d = d_share A0
    for (_, _, _, a0, _, _), (_, _, a_in) in zip(st.plot["fits"], envs, strict=True):
        assert a0 == pytest.approx(a_in[0], rel=1e-5), why  # the amplitude at the first peak


def test_the_sinusoid_fit_gives_the_ripples_amplitude_exactly_beyond_the_trend() -> None:
    """``_sinusoid_fit`` (the tooth modulation): a quadratic trend plus a ripple of the given
    period, noise-free, at stops in no relation to the period: the ripple's amplitude relative to
    the values' mean, exactly (to rounding)."""
    rng = np.random.default_rng(SEED)
    period = float(rng.uniform(450, 700))
    stops = 20000 + 71 * np.arange(24) + rng.uniform(-5, 5, 24)
    x = (stops - stops.mean()) / np.ptp(stops)
    trend = np.column_stack([np.ones_like(x), x, x * x])
    amp = float(rng.uniform(0.01, 0.1))
    values = (
        1.0
        + trend[:, 1:] @ rng.normal(0, 0.2, 2)
        + amp * np.sin(2 * math.pi * stops / period + rng.uniform(0, 7))
    )
    got = checks._sinusoid_fit(stops, values, trend, period)
    assert got == pytest.approx(amp / abs(values.mean()), rel=1e-9), (
        f"seed {SEED}: period {period}, {got} {amp}"
    )


def test_the_tooth_p_value_counts_the_null_draws_at_or_above_the_observed_share(monkeypatch) -> None:
    """p = (1 + #{null maxima >= observed}) / (PERMUTATIONS + 1): the permutation null's maxima
    set above, equal to (ties count) and below the observed best share."""
    rng = np.random.default_rng(SEED)
    views = _tooth(rng)
    n_above, n_tie = int(rng.integers(0, 40)), int(rng.integers(1, 6))
    factor = np.ones(checks.PERMUTATIONS)
    factor[:n_above] = rng.uniform(1.01, 2.0, n_above)
    factor[n_above + n_tie :] = rng.uniform(0.1, 0.99, checks.PERMUTATIONS - n_above - n_tie)
    factor = rng.permutation(factor)
    real, observed = checks._share, []

    def share(q, x):
        s = real(q, x)
        if x.shape[0] == 1:
            observed.append(float(s[0].max()))
            return s
        return factor[:, None] * observed[0] * np.ones_like(s)  # the null draws, set

    monkeypatch.setattr(checks, "_share", share)
    st = checks.check_tooth(views, np.random.default_rng(SEED))
    why = f"seed {SEED}: {n_above} above, {n_tie} tied: p {st.p_value}"
    assert st.value == observed[0], why
    assert st.p_value == (1 + n_above + n_tie) / (checks.PERMUTATIONS + 1), why
