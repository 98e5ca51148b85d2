"""Held-out comparison of an extended model against a reference model: what decides a finding.

Two metrics, both the RMS error (rad) of each held-out run over both channels:

* ``dynamics`` -- for an effect on the dynamics (dry friction, cubic stiffness, an extra mode,
  payload): the dynamics of both models are frozen as fitted on the training runs, and each
  held-out run's own arrival state and offsets are fitted to its record (torque gains, when the
  data carry torques, fixed to the training median). Arrival scatter is not charged to the
  dynamics.
* ``arrival`` -- for an effect on how the arm arrives (tooth engagement): leave-one-out over all
  runs. Under the dynamics frozen from the training runs, every run's own arrival state and
  offsets are fitted; then each run in turn is left out, a map of stop position is fitted on the
  others (a quadratic trend, plus a sinusoid whose period is searched on the others only; with
  payload groups, on the states run back to completion, each group's level beside one trend and
  sinusoid: ``completion_states``, ``position_map(shared=True)``) and predicts the left-out run's
  arrival state, from which the frozen model simulates it. Every run is held out once, so the
  test has as many pairs as runs.

A prediction that leaves +-DIVERGED_RAD (or is not finite) is a diverged simulation -- an unstable
extended model, such as a negative payload mass or a softening kappa that runs away from a
held-out run's arrival state: its errors are taken at that bound and the comparison is a rejection.

The test (``paired_test``): one-sided paired t test over held-out runs on
d_i = ln(e_ref,i / e_ext,i); a finding needs p <= ALPHA_GAIN and a relative improvement of the
pooled held-out RMS of at least MIN_GAIN (an effect size: a model with more freedom always fits a
little better), and an error removed of at least MIN_SIGNAL_SHARE of the held-out motion's RMS
(nothing is found where the reference model is already exact to a few parts in 1e5).

The rotated test (``Rotation``, used where ``undecided``): on the dynamics metric the single split
holds out every fourth run; where its p is in (ALPHA_GAIN, P_ROTATE] the held-out quarter is
rotated over FOLDS folds, both models refitted on each fold's complement, and the same test runs
over every run of the set, each held out once (docs/diagnosis.md, "The rotated held-out test").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy import linalg, stats

from sim_backend.analysis.diagnosis.checks import best_period
from sim_backend.analysis.diagnosis.extensions import (
    DIVERGED_RAD,
    FittedModel,
    ModelSpec,
    arrival_states,
    baseline_model,
    fit_linear,
    fit_model,
    gain_columns,
    is_stable,
    linear_basis,
    linear_model,
    simulate,
)
from sim_backend.analysis.diagnosis.results import Comparison
from sim_backend.analysis.identify import (
    DecayRun,
    Identification,
    eq5_model,
    fit_projected,
    solve_x0,
    stack_y,
)
from sim_backend.physics.arm import BeltParams

ALPHA_GAIN = 0.01
# An effect size floor for the held-out RMS: 20x what the extra freedom of a wrong extension
# gains on clean sets (<= 0.1 %), twice the largest spurious gain seen (1.0 %, cubic stiffness
# on a dry-friction set); cubic stiffness on the simulator's sets gains 3-4 % at real noise.
MIN_GAIN = 0.02
# ... and an absolute one: the error removed must be at least this share of the held-out motion's
# own RMS. Where the reference model already reproduces the motion to a few parts in 1e5 (a
# noise-free simulator set: the residual is the simulator's own phi-grid interpolation, ~1e-8
# rad), a 4 % "gain" of that residual is no effect of the arm (docs/diagnosis.md).
MIN_SIGNAL_SHARE = 1e-4
TEST = "one-sided paired t test over held-out runs on ln(RMS_reference / RMS_extended)"
# The arrival metric's test: each run's error there is mostly its own arrival scatter, which no
# map of stop position can predict, so the per-run log ratios spread widely (-1.1..+1.3 on an
# independent tooth set) whatever the effect; the differences of squared errors add up to the
# pooled drop that the gain reports (a Diebold-Mariano test of equal predictive accuracy).
TEST_ARRIVAL = "one-sided paired t test over held-out runs on RMS_reference^2 - RMS_extended^2"
# The rotated test (``Rotation``): where the single split leaves a comparison open -- not
# significant, but p <= P_ROTATE with the held-out error lowered -- the held-out quarter is
# rotated: FOLDS folds in stop order (the single split's held-out runs are one of them), both
# models refitted on the other folds, and one paired test over every run, each held out once.
# On 24-32-run sets the single split holds out 6-8 runs: a cubic term on top of dry friction at
# its gain ceiling (0.05-0.17) came out at p 0.010-0.04 there (docs/diagnosis.md).
FOLDS = 4
P_ROTATE = 0.2
TEST_ROTATED = (
    f"one-sided paired t test over all runs, each held out once ({FOLDS}-fold rotation, both models "
    "refitted on the other folds), on ln(RMS_reference / RMS_extended)"
)
METRIC_DYNAMICS = (
    "RMS error (rad) of held-out runs, both channels, dynamics frozen from the training runs and "
    "each held-out run's own arrival state and offsets fitted"
)
METRIC_ARRIVAL = (
    "RMS error (rad) of each run left out in turn, both channels, simulated by the dynamics frozen "
    "from the training runs from an arrival state and offsets predicted from its stop position by a "
    "map fitted on the other runs"
)


def fit_fixed_gains(basis: np.ndarray, y: np.ndarray, cols: list[int], values: np.ndarray) -> np.ndarray:
    """Each run's linear coefficients with the torque-gain columns ``cols`` fixed to ``values``."""
    lin = np.zeros((basis.shape[0], basis.shape[3]))
    if not cols:
        return solve_x0(basis, y)
    lin[:, cols] = values
    rest = [i for i in range(basis.shape[3]) if i not in cols]
    yy = y - np.einsum("rnoi,i->rno", basis[..., cols], values)
    lin[:, rest] = solve_x0(basis[..., rest], yy)
    return lin


def _gains(fm: FittedModel) -> tuple[list[int], np.ndarray]:
    cols = gain_columns(fm.spec.n_states, fm.lin_train.shape[1])
    return cols, np.median(fm.lin_train[:, cols], axis=0) if cols else np.zeros(0)


def fitted_arrival(
    base: Identification, fm: FittedModel, runs: Sequence[DecayRun], starts: Sequence[np.ndarray] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Each run's own arrival state and offsets under frozen ``fm``: (lin, yhat (runs, n, 2)).

    A nonlinear model's arrival state is found by Gauss-Newton (``arrival_states``) from two
    starts, each run keeping the one that ends with the lower error: the linear part's own fit,
    and Eq. (5)'s (the baseline belts). With dry friction the linear part is lightly damped
    (the friction does the damping) and its free-response fit of a decay that friction stops
    can be far off; Gauss-Newton from there stalled on 2 of 6 held-out runs of an independent
    set (seed 472520652: errors 5x the baseline's, held-out gain -2.2 for a friction model whose
    fit was right; from both starts the gain is 0.63). ``starts``: more starting coefficients, each
    used where it has the model's columns -- the nested reference model's fitted arrival, in a
    comparison (a cubic term on top of dry friction, independent set 2060559021: from the two
    starts one held-out run of eight was left at 10.1 urad against the 4.9 it had under friction
    alone, the others at the noise)."""
    y, _ = stack_y(runs)
    basis = linear_basis(base, fm, runs)
    cols, values = _gains(fm)
    lin = fit_fixed_gains(basis, y, cols, values)
    if not fm.spec.nonlinear:
        return lin, simulate(base, fm, runs, lin)
    alt = lin.copy()
    alt[:, :4] = fitted_arrival(base, baseline_model(base), runs)[0][:, :4]
    best_lin, best_y, best_e = lin, np.zeros(0), np.full(len(runs), np.inf)
    extra = [np.asarray(s, dtype=float) for s in starts if np.shape(s) == lin.shape]
    for start in (lin, alt, *extra):
        cand = arrival_states(base, fm, runs, start)
        out = simulate(base, fm, runs, cand)
        e = np.sum((y - bounded(out)[0]) ** 2, axis=(1, 2))
        better = e < best_e
        if not best_y.size:
            best_lin, best_y, best_e = cand, out, e
        else:
            best_lin[better], best_y[better], best_e[better] = cand[better], out[better], e[better]
    return best_lin, best_y


def position_map(
    stops_train: np.ndarray,
    lin_train: np.ndarray,
    stops: np.ndarray,
    period: float | None,
    groups_train: np.ndarray | None = None,
    groups: np.ndarray | None = None,
    shared: bool = False,
) -> np.ndarray:
    """Coefficients predicted from stop position: quadratic trend (+ sinusoid of ``period``),
    fitted per group when groups are given. With ``shared`` (the groups' coefficients in one
    frame, ``completion_states``), one map for all runs: each group's own level, the slope,
    curvature and sinusoid common to every group (one period and phase)."""
    center = stops_train.mean()
    span = max(float(np.ptp(stops_train)), 1.0)

    def design(s: np.ndarray) -> np.ndarray:
        x = (s - center) / span
        cols = [np.ones_like(x), x, x * x]
        if period:
            ph = 2 * math.pi * (s - center) / period
            cols += [np.cos(ph), np.sin(ph)]
        return np.column_stack(cols)

    out = np.zeros((stops.size, lin_train.shape[1]))
    if groups_train is None or groups is None:
        groups_train = np.zeros(stops_train.size, dtype=int)
        groups = np.zeros(stops.size, dtype=int)
    labels = np.unique(groups_train)
    if shared and labels.size > 1:

        def joint(s: np.ndarray, g: np.ndarray) -> np.ndarray:
            levels = [(g == lab).astype(float)[:, None] for lab in labels]
            return np.column_stack(levels + [design(s)[:, 1:]])

        coef, *_ = np.linalg.lstsq(joint(stops_train, groups_train), lin_train, rcond=None)
        return np.asarray(joint(stops, groups) @ coef)
    for g in labels:
        sel = groups_train == g
        coef, *_ = np.linalg.lstsq(design(stops_train[sel]), lin_train[sel], rcond=None)
        tgt = groups == g
        out[tgt] = design(stops[tgt]) @ coef
    return out


def predicted_arrival(
    base: Identification, fm: FittedModel, period: float | None, groups: frozenset[int] | None
) -> np.ndarray:
    """Held-out outputs of ``fm`` from arrival states mapped from stop position."""
    train, test = base.train, base.test
    lin_tr, _ = fitted_arrival(base, fm, train)
    st_tr = np.array([r.stop_counts for r in train], dtype=float)
    st_te = np.array([r.stop_counts for r in test], dtype=float)
    g_tr = g_te = None
    if groups:
        g_tr = np.array([r.run in groups for r in train], dtype=int)
        g_te = np.array([r.run in groups for r in test], dtype=int)
    lin_te = position_map(st_tr, lin_tr, st_te, period, g_tr, g_te)
    cols, values = _gains(fm)
    if cols:
        lin_te[:, cols] = values
    return simulate(base, fm, test, lin_te)


def arrival_loo(
    base: Identification,
    fm: FittedModel,
    runs: Sequence[DecayRun],
    with_sinusoid: bool,
    groups: frozenset[int] | None,
) -> tuple[np.ndarray, list[float]]:
    """Leave-one-out predictions (runs, n, 2) of ``runs`` from stop position, and the periods used."""
    lin, _ = fitted_arrival(base, fm, runs)
    stops = np.array([r.stop_counts for r in runs], dtype=float)
    g = np.array([r.run in groups for r in runs]) if groups else None
    s = fm.spec.n_states
    back = None
    feats = lin
    if g is not None:  # the groups compared in one frame: their states at completion
        back = completion_states(base, fm, runs)
        feats = lin.copy()
        feats[:, :s] = np.einsum("rij,rj->ri", back, lin[:, :s])
    pred = np.zeros_like(lin)
    periods: list[float] = []
    for i in range(len(runs)):
        keep = np.arange(len(runs)) != i
        period = None
        if with_sinusoid:
            period = best_period(
                stops[keep], feats[keep][:, :s], g[keep] if g is not None else None, shared=True
            )
            if period:
                periods.append(period)
        gi = g.astype(int) if g is not None else None
        pred[i] = position_map(
            stops[keep],
            feats[keep],
            stops[i : i + 1],
            period,
            gi[keep] if gi is not None else None,
            gi[i : i + 1] if gi is not None else None,
            shared=True,
        )[0]
    if back is not None:
        pred[:, :s] = np.linalg.solve(back, pred[:, :s, None])[..., 0]
    cols, values = _gains(fm)
    if cols:
        pred[:, cols] = values
    return simulate(base, fm, runs, pred), periods


def completion_states(base: Identification, fm: FittedModel, runs: Sequence[DecayRun]) -> np.ndarray:
    """(runs, s, s): each run's state at completion (t = 0) from its state at the start of the
    fit window (``base.fit_start_s`` later), by ``fm``'s linear part run backwards. The fitted
    states are those of the window's start, where two payload groups that arrived alike differ by
    their own dynamics over the first fit_start_s; at completion they share the tooth's ripple."""
    a, _, _ = linear_model(base.geometry, runs, fm.spec)(fm.theta)
    return np.asarray(linalg.expm(-a * base.fit_start_s))


def bounded(yhat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(predictions held within +-DIVERGED_RAD, per run: did it diverge)."""
    finite = np.isfinite(yhat)
    lost = ~finite | (np.abs(np.where(finite, yhat, 0.0)) >= DIVERGED_RAD)
    out = np.where(lost, DIVERGED_RAD, yhat)
    return out, lost.any(axis=tuple(range(1, yhat.ndim)))


def per_run_rms(y: np.ndarray, yhat: np.ndarray) -> np.ndarray:
    return np.asarray(np.sqrt(np.mean((y - bounded(yhat)[0]) ** 2, axis=(1, 2))))


def paired_test(e_ref: np.ndarray, e_ext: np.ndarray) -> tuple[float, float]:
    """(t, one-sided p) of the paired t test on ln(e_ref / e_ext) > 0."""
    if not (np.all(np.isfinite(e_ref)) and np.all(np.isfinite(e_ext))):
        return 0.0, 1.0
    d = np.log(np.maximum(e_ref, 1e-300) / np.maximum(e_ext, 1e-300))
    if d.size < 2:
        return 0.0, 1.0
    sd = float(np.std(d, ddof=1))
    if sd == 0:
        return (math.inf, 0.0) if d.mean() > 0 else (0.0, 1.0)
    t = float(d.mean() / (sd / math.sqrt(d.size)))
    return t, float(stats.t.sf(t, d.size - 1))


def paired_sq_test(e_ref: np.ndarray, e_ext: np.ndarray) -> tuple[float, float]:
    """(t, one-sided p) of the paired t test on e_ref^2 - e_ext^2 > 0."""
    if not (np.all(np.isfinite(e_ref)) and np.all(np.isfinite(e_ext))) or e_ref.size < 2:
        return 0.0, 1.0
    d = e_ref**2 - e_ext**2
    sd = float(np.std(d, ddof=1))
    if sd == 0:
        return (math.inf, 0.0) if d.mean() > 0 else (0.0, 1.0)
    t = float(d.mean() / (sd / math.sqrt(d.size)))
    return t, float(stats.t.sf(t, d.size - 1))


def compare(
    effect: str,
    base: Identification,
    ref: FittedModel,
    ext: FittedModel,
    y_ref: np.ndarray,
    y_ext: np.ndarray,
    metric: str,
    runs: Sequence[DecayRun] | None = None,
) -> Comparison:
    """The comparison of two sets of predictions (runs, n, 2) of ``runs`` (default the held-out runs)."""
    runs = base.test if runs is None else runs
    y, _ = stack_y(runs)
    y_ref, _ = bounded(y_ref)
    y_ext, lost = bounded(y_ext)
    e_r = per_run_rms(y, y_ref)
    e_e = per_run_rms(y, y_ext)
    arrival = metric == METRIC_ARRIVAL
    t, p = paired_sq_test(e_r, e_e) if arrival else paired_test(e_r, e_e)
    rms_r = float(np.sqrt(np.mean((y - y_ref) ** 2)))
    rms_e = float(np.sqrt(np.mean((y - y_ext) ** 2)))
    rel = (rms_r - rms_e) / rms_r if rms_r > 0 else 0.0
    rms_s = float(np.sqrt(np.mean((y - y.mean(axis=1, keepdims=True)) ** 2)))
    share = (rms_r - rms_e) / rms_s if rms_s > 0 else 0.0
    diverged = tuple(r.run for r, bad in zip(runs, lost, strict=True) if bad)
    br, be = ref.belts, ext.belts
    return Comparison(
        effect=effect,
        reference=ref.spec.effects,
        extended=ext.spec.effects,
        metric=metric,
        runs=tuple(r.run for r in runs),
        err_reference=tuple(float(v) for v in e_r),
        err_extended=tuple(float(v) for v in e_e),
        rms_reference=rms_r,
        rms_extended=rms_e,
        test=TEST_ARRIVAL if arrival else TEST,
        statistic=t,
        p_value=p,
        significant=bool(p <= ALPHA_GAIN and rel >= MIN_GAIN and share >= MIN_SIGNAL_SHARE and not diverged),
        belts_reference={"c1": br.c1, "c2": br.c2, "k1": br.k1, "k2": br.k2},
        belts_extended={"c1": be.c1, "c2": be.c2, "k1": be.k1, "k2": be.k2},
        params=ext.params,
        diverged_runs=diverged,
        rms_signal=rms_s,
    )


def undecided(c: Comparison) -> bool:
    """Whether the single split leaves ``c`` open for want of held-out runs: ALPHA_GAIN < p <=
    P_ROTATE with the held-out error lowered by at least half of MIN_GAIN, and no held-out run
    diverged (the rotation decides it). The rotation is for the test's power, not for the effect
    size: a gain under half the floor, or under the floor at p <= ALPHA_GAIN, is not rotated (a
    cubic term at a gain of 0.01, p 0.005, on a 48-run payload set: -0.012 over all runs; an extra
    mode on top of friction + cubic at 0.001, p 0.004, 24 runs: 0.001 over all runs, for 12 s of
    fold fits)."""
    return (
        not c.significant
        and ALPHA_GAIN < c.p_value <= P_ROTATE
        and c.relative_improvement >= 0.5 * MIN_GAIN
        and not c.diverged_runs
        and c.test == TEST
    )


# The single split's part of a rotated comparison: (reference predictions, extended predictions,
# reference coefficients, extended coefficients) of its held-out runs, in stop order.
SingleSplit = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class Rotation:
    """The held-out quarter rotated over a set: FOLDS folds of the runs in stop order (run i in
    fold i mod FOLDS), so that every run is held out once. A fold's training runs are the other
    folds'; Eq. (5) is refitted there (``fold_base``) and so is every model compared
    (``held_out``: each fitted once per fold and cached by its spec, started from its fit on the
    single split's training runs and, for a nonlinear model, from every run's coefficients under
    it). The fold the single split holds out (``split_runs``: i mod 4 == 2) is that split itself:
    its predictions are reused, not refitted."""

    def __init__(self, base: Identification, folds: int = FOLDS) -> None:
        self.base = base
        self.runs = sorted(base.train + base.test, key=lambda r: (r.stop_counts, r.run))
        self.folds = [[i for i in range(len(self.runs)) if i % folds == j] for j in range(folds)]
        held = [r.run for r in base.test]
        self.single = next(
            (j for j, f in enumerate(self.folds) if [self.runs[i].run for i in f] == held), None
        )
        self._bases: dict[int, Identification] = {}
        self._fits: dict[tuple[int, ModelSpec], tuple[FittedModel, np.ndarray, np.ndarray]] = {}

    def fold_base(self, j: int) -> Identification:
        """The identification of fold ``j``: Eq. (5) fitted (variable projection, as ``identify``,
        from the single split's belts) on the runs of the other folds; fold ``j`` held out."""
        if j not in self._bases:
            test = [self.runs[i] for i in self.folds[j]]
            held = set(self.folds[j])
            train = [r for i, r in enumerate(self.runs) if i not in held]
            b = self.base.belts
            fit = fit_projected(
                train,
                eq5_model([self.base.geometry] * len(train), train),
                np.log([b.c1, b.c2, b.k1, b.k2]),
                self.base.dt,
            )
            belts = BeltParams(*[float(v) for v in np.exp(fit.theta)])
            self._bases[j] = replace(self.base, belts=belts, train=train, test=test, lin_train=fit.lin)
        return self._bases[j]

    def held_out(
        self, j: int, full: FittedModel, lin_test: np.ndarray, starts: Sequence[np.ndarray] = ()
    ) -> tuple[FittedModel, np.ndarray, np.ndarray]:
        """(model fitted on fold ``j``'s training runs, its held-out runs' coefficients, their
        predictions) for ``full``'s spec; ``lin_test``: the single split's held-out coefficients
        under ``full`` (with ``full.lin_train``, every run's start for a nonlinear fold fit)."""
        key = (j, full.spec)
        if key not in self._fits:
            b = self.fold_base(j)
            spec = full.spec
            coef = {r.run: c for r, c in zip(self.base.train, full.lin_train, strict=True)}
            coef |= {r.run: c for r, c in zip(self.base.test, lin_test, strict=True)}
            if spec == ModelSpec():
                fm = baseline_model(b)
            elif not spec.nonlinear:
                fm = fit_linear(b, spec, full)
                if not is_stable(b, fm):
                    raise ValueError(f"the {'+'.join(spec.effects)} model of fold {j} is unstable")
            else:
                start = replace(full, lin_train=np.array([coef[r.run] for r in b.train]))
                fm = fit_model(b, spec, start)
            # The fold's runs start their arrival fits from their coefficients under the single
            # split's fit of the same model too (they were its training runs): from the other
            # starts one run of independent friction + cubic set 2060559021 was left at 25.9 urad
            # under dry friction (4.9 under the cubic model), and its log ratio alone held the
            # rotated p at 0.039 where every other run but one favoured the cubic term.
            own = np.array([coef[r.run] for r in b.test])
            lin, y = fitted_arrival(b, fm, b.test, (*starts, own))
            self._fits[key] = (fm, lin, y)
        return self._fits[key]

    def predictions(
        self, ref: FittedModel, ext: FittedModel, single: SingleSplit
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every run's held-out predictions (runs in stop order) under ``ref`` and ``ext``, each
        from the fold that holds it out; ``single`` is the single split's fold. Raises where a
        fold's fit fails."""
        y_r0, y_e0, lin_r0, lin_e0 = single
        y_r = np.zeros((len(self.runs), *y_r0.shape[1:]))
        y_e = np.zeros_like(y_r)
        for j, fold in enumerate(self.folds):
            if j == self.single:
                y_r[fold], y_e[fold] = y_r0, y_e0
                continue
            _, lin_r, y_r[fold] = self.held_out(j, ref, lin_r0)
            _, _, y_e[fold] = self.held_out(j, ext, lin_e0, (lin_r,))
        return y_r, y_e

    def compare(
        self,
        effect: str,
        ref: FittedModel,
        ext: FittedModel,
        single: SingleSplit,
    ) -> Comparison | None:
        """The rotated comparison of ``ext`` against ``ref`` over every run, each held out once
        (``predictions``), or None where a fold's fit failed."""
        try:
            y_r, y_e = self.predictions(ref, ext, single)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):  # a fold's fit failed: undecided
            return None
        c = compare(effect, self.base, ref, ext, y_r, y_e, METRIC_DYNAMICS, self.runs)
        return replace(c, test=TEST_ROTATED)
