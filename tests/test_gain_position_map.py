"""The arrival metric's map from stop position, its leave-one-out, and the signal-share floor of
``gain.compare`` (sim_backend/analysis/diagnosis/gain.py), on synthetic coefficients.

Written against mutants of gain.py that survived its fast subset (docs/benchmarks.md):

* ``position_map``: a quadratic trend in stop position (plus a sinusoid of the given period) is
  predicted exactly at new stops, per payload group;
* ``arrival_loo``: every run is predicted from the others only, within its own group, and the
  period search sees the kept runs with their groups (the fitted arrival states and the
  simulation are replaced by the identity: only the leave-one-out logic is under test); with
  payload groups the map is fitted in the frame of the states at completion
  (``completion_states``) and its predictions are mapped back;
* ``position_map(shared=True)``: each group's own level, one slope, curvature and sinusoid;
  ``completion_states``: the fitted states (at the fit window's start) run back to completion;
* ``fitted_arrival``: a linear model keeps its linear fit; a nonlinear one is refined from two
  starts (its linear fit, and Eq. (5)'s first four states) and each run keeps the start of lower
  squared error; ``predicted_arrival`` fixes the torque gains to the training median (the fits
  and the simulation replaced by stand-ins);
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


def _loo(monkeypatch, lin: np.ndarray, stops: np.ndarray, groups, with_sinusoid: bool, period, back=None):
    """``arrival_loo`` with the fitted arrival states ``lin`` and an identity simulation; ``back``
    (runs, 4, 4) stands for ``completion_states`` (default the identity)."""
    calls: list[tuple[np.ndarray, np.ndarray | None]] = []

    def fake_period(s, coeffs, g, shared=False):
        assert shared, f"seed {SEED}: the leave-one-out searches the shared scan"
        calls.append((np.asarray(s).copy(), None if g is None else np.asarray(g).copy()))
        return period

    frames = np.broadcast_to(np.eye(4), (len(stops), 4, 4)) if back is None else back
    monkeypatch.setattr(gain, "completion_states", lambda base, fm, runs: frames.copy())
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
    # the grouped map: each group's own level, one trend and sinusoid for both
    lin = _truth(rng, stops, 6, period) + np.where(member[:, None], rng.normal(0, 3, 6), 0.0)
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


def test_grouped_leave_one_out_maps_in_the_completion_frame_and_back(monkeypatch) -> None:
    """Two groups whose fitted states are each run's own linear image F_i x_i of states x_i at
    completion that follow one map (a level per group, one trend and sinusoid): the map is fitted
    on F_i^-1 of the fitted states and its prediction goes back through F_i, so every run is
    predicted exactly; fitted on the states as they are, it is not."""
    rng = np.random.default_rng(SEED)
    n, period = 24, 571.0
    stops = _stops(rng, n)
    member = rng.permutation(np.arange(n) % 2).astype(bool)
    x = _truth(rng, stops, 6, period) + np.where(member[:, None], rng.normal(0, 3, 6), 0.0)
    frame = [np.eye(4) + rng.normal(0, 0.5, (4, 4)) for _ in range(2)]  # one per group's dynamics
    f_run = np.stack([frame[int(m)] for m in member])
    lin = x.copy()
    lin[:, :4] = np.einsum("rij,rj->ri", f_run, x[:, :4])
    groups = frozenset(int(k + 1) for k in np.flatnonzero(member))
    back = np.linalg.inv(f_run)
    pred, _, _ = _loo(monkeypatch, lin, stops, groups, True, period, back=back)
    np.testing.assert_allclose(pred, lin, atol=1e-6, err_msg=f"seed {SEED}")
    raw, _, _ = _loo(monkeypatch, lin, stops, groups, True, period)
    assert np.max(np.abs(raw - lin)) > 1e-3, f"seed {SEED}: the frame made no difference"


def test_shared_position_map_has_one_sinusoid_and_a_level_per_group() -> None:
    """``shared``: exact for each group's level plus one quadratic trend and one sinusoid; two
    runs of the two groups at the same stop differ by the levels alone."""
    rng = np.random.default_rng(SEED)
    stops_tr = _stops(rng, 24)
    g_tr = rng.permutation(np.arange(24) % 2)
    stops_new = np.repeat(stops_tr[:-1] + rng.uniform(5, 60, 23), 2)
    g_new = np.tile([0, 1], 23)
    levels = rng.normal(0, 3, 5)
    both = np.concatenate([stops_tr, stops_new])
    coef = _truth(rng, both, 5, 463.0) + np.concatenate([g_tr, g_new])[:, None] * levels
    pred = gain.position_map(stops_tr, coef[:24], stops_new, 463.0, g_tr, g_new, shared=True)
    why = f"seed {SEED}"
    np.testing.assert_allclose(pred, coef[24:], atol=1e-7, err_msg=why)
    step = pred[1::2] - pred[0::2]
    np.testing.assert_allclose(step, np.broadcast_to(levels, (23, 5)), atol=1e-7, err_msg=why)
    # one group alone: the shared map is the plain one
    one = gain.position_map(stops_tr, coef[:24], stops_new, 463.0, np.zeros(24), np.zeros(46), shared=True)
    plain = gain.position_map(stops_tr, coef[:24], stops_new, 463.0)
    np.testing.assert_allclose(one, plain, atol=1e-9, err_msg=why)


def test_completion_states_run_the_fitted_states_back_over_the_fit_start(monkeypatch) -> None:
    """``completion_states``: for each run's own (stable) dynamics A_i, the matrix that takes the
    state fit_start_s after completion, expm(A_i t0) x0, back to x0."""
    from scipy.linalg import expm

    rng = np.random.default_rng(SEED)
    runs, t0 = 5, 0.06
    a = []
    for _ in range(runs):
        w, z = rng.uniform(60, 400, 2), rng.uniform(0.005, 0.05, 2)
        # each mode in coordinates (w q, q'): a matrix of norm ~ w, as well conditioned as the arm's
        blocks = [np.array([[0.0, wi], [-wi, -2 * zi * wi]]) for wi, zi in zip(w, z, strict=True)]
        t = np.linalg.qr(rng.normal(0, 1, (4, 4)))[0]
        m = np.zeros((4, 4))
        m[:2, :2], m[2:, 2:] = blocks
        a.append(t @ m @ t.T)
    a_runs = np.stack(a)
    seen = {}

    def fake_model(geom, rs, spec):
        seen["runs"], seen["spec"] = rs, spec
        return lambda theta: (a_runs, None, None)

    monkeypatch.setattr(gain, "linear_model", fake_model)
    base = SimpleNamespace(geometry=None, fit_start_s=t0)
    fm = SimpleNamespace(spec="spec", theta=np.zeros(4))
    run_list = [SimpleNamespace(run=k) for k in range(runs)]
    back = gain.completion_states(base, fm, run_list)  # type: ignore[arg-type]
    x0 = rng.normal(0, 1, (runs, 4))
    at_start = np.stack([expm(a_runs[i] * t0) @ x0[i] for i in range(runs)])
    got = np.einsum("rij,rj->ri", back, at_start)
    np.testing.assert_allclose(got, x0, rtol=0, atol=1e-9, err_msg=f"seed {SEED}")
    assert seen == {"runs": run_list, "spec": "spec"}, f"seed {SEED}"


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


def _arrival_case(monkeypatch, rng: np.random.Generator, nonlinear: bool, third: bool = False):
    """``fitted_arrival`` with the linear fits, the Gauss-Newton refinement and the simulation
    replaced: a start's candidate is the start plus one, and its simulated error per run is drawn
    so that, run by run, one start is the better (a small positive residual) and the other the
    worse (a larger negative one: only the squared error ranks them right). ``third``: a start
    passed in ``starts`` too (col 0 = 30), better than both on the runs ``third_better``, and one
    of the wrong width (ignored)."""
    n_runs, n, k = 9, 40, 6
    y = rng.normal(0, 1e-3, (n_runs, n, 2))
    lin_ext = rng.normal(0, 1, (n_runs, k))
    lin_ext[:, 0] = 10.0  # marks the linear part's own start
    lin_base = rng.normal(0, 1, (n_runs, k))
    lin_base[:, 0] = 20.0  # marks Eq. (5)'s start
    alt_better = rng.random(n_runs) < 0.5
    good, bad = rng.uniform(1e-5, 1e-4, n_runs), rng.uniform(2e-4, 1e-3, n_runs)
    fm = SimpleNamespace(spec=SimpleNamespace(nonlinear=nonlinear, n_states=4), lin0=lin_ext)
    base_fm = SimpleNamespace(spec=SimpleNamespace(nonlinear=False, n_states=4), lin0=lin_base)
    starts: list[np.ndarray] = []
    lin_third = rng.normal(0, 1, (n_runs, k))
    lin_third[:, 0] = 30.0
    third_better = rng.random(n_runs) < 0.5

    def simulate(base, model, runs, coeffs):
        if model is base_fm:
            return y + 0.5  # Eq. (5)'s own output: never the arrival state
        from_alt = coeffs[:, 0] == 21.0
        err = np.where(from_alt == alt_better, good, -bad)
        err = np.where(coeffs[:, 0] == 31.0, np.where(third_better, 0.5 * good, -2 * bad), err)
        return y - err[:, None, None] * np.ones((1, n, 2))

    def arrival_states(base, model, runs, start):
        assert model is fm
        starts.append(start.copy())
        return start + 1.0

    monkeypatch.setattr(gain, "stack_y", lambda runs: (y, None))
    monkeypatch.setattr(gain, "linear_basis", lambda base, model, runs: model)
    monkeypatch.setattr(gain, "_gains", lambda model: ([], np.zeros(0)))
    monkeypatch.setattr(gain, "fit_fixed_gains", lambda basis, yy, cols, values: basis.lin0.copy())
    monkeypatch.setattr(gain, "baseline_model", lambda base: base_fm)
    monkeypatch.setattr(gain, "simulate", simulate)
    monkeypatch.setattr(gain, "arrival_states", arrival_states)
    runs = [SimpleNamespace(run=r + 1) for r in range(n_runs)]
    extra = (lin_third, np.zeros((n_runs, k + 2))) if third else ()
    lin, yhat = gain.fitted_arrival(None, fm, runs, extra)  # type: ignore[arg-type]
    if third:
        return lin, starts, lin_ext, lin_base, alt_better, lin_third, third_better
    return lin, yhat, starts, lin_ext, lin_base, alt_better, y, good


def test_fitted_arrival_also_starts_from_the_starts_given(monkeypatch) -> None:
    """A nonlinear model's arrival is also refined from each start passed (the nested reference
    model's fitted arrival, in a comparison) that has its columns; a run keeps it where it is best."""
    rng = np.random.default_rng([SEED, 3])
    lin, starts, lin_ext, lin_base, alt_better, lin_third, third_better = _arrival_case(
        monkeypatch, rng, True, third=True
    )
    why = f"seed {SEED} alt better {alt_better.astype(int)} third better {third_better.astype(int)}"
    assert len(starts) == 3, why  # the one of the wrong width is not tried
    np.testing.assert_array_equal(starts[2], lin_third, err_msg=why)
    alt = lin_ext.copy()
    alt[:, :4] = lin_base[:, :4]
    best_two = np.where(alt_better[:, None], alt, lin_ext)
    want = np.where(third_better[:, None], lin_third, best_two) + 1.0
    np.testing.assert_array_equal(lin, want, err_msg=why)


@pytest.mark.parametrize("nonlinear", [False, True])
def test_fitted_arrival_keeps_each_runs_better_start(monkeypatch, nonlinear: bool) -> None:
    """A linear model's arrival state is its linear fit, simulated; a nonlinear model's is
    Gauss-Newton from the linear fit and from Eq. (5)'s (its first four states), each run
    keeping the start whose simulation has the lower squared error."""
    rng = np.random.default_rng([SEED, nonlinear])
    lin, yhat, starts, lin_ext, lin_base, alt_better, y, good = _arrival_case(monkeypatch, rng, nonlinear)
    why = f"seed {SEED} nonlinear {nonlinear} alt better {alt_better.astype(int)}"
    if not nonlinear:
        assert starts == [], why  # no refinement of a linear model
        np.testing.assert_array_equal(lin, lin_ext, err_msg=why)
        return
    assert len(starts) == 2, why
    alt = lin_ext.copy()
    alt[:, :4] = lin_base[:, :4]
    np.testing.assert_array_equal(starts[0], lin_ext, err_msg=why)
    np.testing.assert_array_equal(starts[1], alt, err_msg=why)
    want = np.where(alt_better[:, None], alt, lin_ext) + 1.0
    np.testing.assert_array_equal(lin, want, err_msg=why)
    np.testing.assert_allclose(yhat, y - good[:, None, None], rtol=0, atol=1e-15, err_msg=why)


def test_predicted_arrival_fixes_the_torque_gains_to_the_training_median(monkeypatch) -> None:
    """The held-out arrival states come from the stop-position map, except the torque-gain
    columns, which take the training median."""
    rng = np.random.default_rng(SEED)
    n_tr, n_te, k = 10, 5, 6
    st_tr, st_te = _stops(rng, n_tr), _stops(rng, n_te)
    lin_tr = _truth(rng, st_tr, k, None)
    cols, values = [4, 5], rng.normal(0, 1, 2)
    monkeypatch.setattr(gain, "fitted_arrival", lambda base, fm, runs: (lin_tr.copy(), None))
    monkeypatch.setattr(gain, "simulate", lambda base, fm, runs, coeffs: coeffs)
    monkeypatch.setattr(gain, "_gains", lambda fm: (cols, values))
    base = SimpleNamespace(
        train=[SimpleNamespace(run=i + 1, stop_counts=s) for i, s in enumerate(st_tr)],
        test=[SimpleNamespace(run=n_tr + i + 1, stop_counts=s) for i, s in enumerate(st_te)],
    )
    out = gain.predicted_arrival(base, None, None, None)  # type: ignore[arg-type]
    why = f"seed {SEED}"
    want = gain.position_map(st_tr, lin_tr, st_te, None)
    want[:, cols] = values
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-9, err_msg=why)
    np.testing.assert_array_equal(out[:, cols], np.broadcast_to(values, (n_te, 2)), err_msg=why)
