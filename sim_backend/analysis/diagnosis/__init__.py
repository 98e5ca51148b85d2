"""Diagnosis: what the identified Eq. (5) model gets wrong across the runs of a set, and why (Sec. 4).

The paper finds, after identifying Eq. (5), that the vibration amplitude varies with the arm's
extension in a cycle close to the tooth span of a pulley pair (Figs. 7, 8), and that at small
amplitudes friction and other nonlinear factors dominate. This package does the same for any
measurement set, by model comparison:

1. ``identify`` fits the baseline Eq. (5) on the training runs (every fourth run is held out).
2. Screening statistics (``checks``) nominate candidate effects.
3. Effects on the dynamics (payload, extra mode, dry friction, cubic stiffness) are added by
   forward selection: each nominated candidate is fitted on the training runs on top of the
   current model (``extensions``) and compared with it on the held-out runs, dynamics frozen and
   each held-out run's arrival state fitted (``gain``). The candidate with the largest
   significant gain is accepted and the round repeats on top of it.
4. Tooth engagement (an effect on how the arm arrives) is compared by predicting the held-out
   runs' arrival from their stop positions, with and without the sinusoid found on the training
   runs.
5. The combined extension of all findings is compared with the baseline: its gain is reported.

A finding stands only when its comparison is significant (``gain.ALPHA_GAIN``, ``gain.MIN_GAIN``).
Where the single split leaves a comparison of steps 3 and 5's backward elimination open
(``gain.undecided``: p <= ``gain.P_ROTATE`` with a gain of at least half the floor), the
held-out quarter is rotated (``gain.Rotation``): both models refitted on each other quarter's
complement, every run held out once, one paired test over all runs; a finding so decided has
its combined gain over all runs too.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from sim_backend.analysis.diagnosis.checks import (
    check_coulomb,
    check_cubic,
    check_extra_mode,
    check_payload,
    check_tooth,
    model_modes,
    run_views,
    segment_modes,
)
from sim_backend.analysis.diagnosis.extensions import FittedModel, baseline_model, fit_model
from sim_backend.analysis.diagnosis.gain import (
    ALPHA_GAIN,
    METRIC_ARRIVAL,
    METRIC_DYNAMICS,
    MIN_GAIN,
    TEST_ROTATED,
    Rotation,
    SingleSplit,
    arrival_loo,
    compare,
    fitted_arrival,
    undecided,
)
from sim_backend.analysis.diagnosis.results import (
    EFFECTS,
    Comparison,
    Diagnosis,
    Finding,
    HeldOutPredictions,
    Statistic,
)
from sim_backend.analysis.identify import Identification, fit_percent, identify, stack_y
from sim_backend.measurement import MeasurementSet

DYNAMICS_EFFECTS = ("payload_change", "extra_mode", "coulomb_friction", "cubic_stiffness")
NONLINEAR_EFFECTS = {"coulomb_friction", "cubic_stiffness"}
MODE_TOLERANCE = 0.04  # an "extra" mode within 4 % of one of Eq. (5)'s is one of Eq. (5)'s
# A resonance is a mode when it rings: damping at most 0.2 (an extra mode at zeta 0.38 decays
# within 0.03 s -- a transient that soaks up whatever the model misses at the start of the
# record), and resolved from Eq. (5)'s modes: farther from each than its own half-power
# bandwidth 2 zeta f.
EXTRA_MAX_DAMPING = 0.2


def diagnose(mset: MeasurementSet, train_fraction: float = 0.75, seed: int = 0) -> Diagnosis:
    """Baseline identification, screening, forward selection by held-out comparison, combined gain."""
    rng = np.random.default_rng(seed)
    base = identify(mset, train_fraction)
    if len(base.test) < 3:
        raise ValueError("fewer than 3 held-out runs: the comparison needs more runs")
    views = run_views(base)
    phi = float(np.mean([r.phi_rad for r in views.runs]))
    modes = model_modes(base.geometry, base.belts, phi)[:2]
    free = views.free[views.is_train] if views.is_train.sum() >= 6 else views.free
    seg = segment_modes(free, views.dt)
    stats: dict[str, Statistic] = {
        "payload_change": check_payload(base, views, rng),
        "extra_mode": check_extra_mode(views, modes),
        "coulomb_friction": check_coulomb(views, modes[0], _noise_rad(views.resid)),
        "cubic_stiffness": check_cubic(seg),
    }

    # --- effects on the dynamics: forward selection by held-out comparison
    ref = baseline_model(base)
    base_fm = ref
    lin_ref, y_ref = fitted_arrival(base, ref, base.test)
    y_base_dyn, lin_base_dyn = y_ref, lin_ref
    rot = Rotation(base)
    comparisons: list[Comparison] = []
    accepted: dict[str, Comparison] = {}
    candidates = {e: stats[e] for e in DYNAMICS_EFFECTS if stats[e].nominated}
    while candidates:
        tried: dict[str, tuple[Comparison, FittedModel, np.ndarray, np.ndarray]] = {}
        plausible_effects: set[str] = set()
        for effect, st in candidates.items():
            try:
                fm = fit_model(base, ref.spec.with_effect(effect, st.params), ref)
                lin_ext, y_ext = fitted_arrival(base, fm, base.test, (lin_ref,))
            except (ValueError, ArithmeticError, np.linalg.LinAlgError):  # a fit that failed: not tried
                continue
            c = compare(effect, base, ref, fm, y_ref, y_ext, METRIC_DYNAMICS)
            plausible = _plausible(effect, fm, modes)
            if plausible:
                c = _decided(rot, c, ref, fm, (y_ref, y_ext, lin_ref, lin_ext))
                plausible_effects.add(effect)
            comparisons.append(c)
            tried[effect] = (c, fm, y_ext, lin_ext)
        good = [e for e, (c, _, _, _) in tried.items() if c.significant and e in plausible_effects]
        if not good:
            break
        best = max(good, key=lambda e: tried[e][0].relative_improvement)
        accepted[best], ref, y_ref, lin_ref = tried[best]
        # A candidate that gained little is dropped, unless both it and the effect just accepted
        # are nonlinear: a cubic term fitted without the dry friction that dominates a decay says
        # nothing about it (independent friction + cubic set 2060559018: cubic alone -0.024 against
        # Eq. (5), so never tried on top of the friction).
        candidates = {
            e: st
            for e, st in candidates.items()
            if e != best
            and e in tried
            and (tried[e][0].relative_improvement > 0.5 * MIN_GAIN or {e, best} <= NONLINEAR_EFFECTS)
        }
    ref, y_ref, lin_ref = _prune(base, rot, accepted, comparisons, ref, y_ref, lin_ref)
    heavier = ref.spec.heavier_runs

    # --- tooth engagement: arrival predicted from stop position, with and without the sinusoid
    stats["tooth_engagement"] = check_tooth(views, rng, heavier)
    all_runs = sorted(base.train + base.test, key=lambda r: (r.stop_counts, r.run))
    if stats["tooth_engagement"].nominated:
        y_no, _ = arrival_loo(base, ref, all_runs, False, heavier)
        y_yes, periods = arrival_loo(base, ref, all_runs, True, heavier)
        period = (
            float(np.median(periods)) if periods else float(stats["tooth_engagement"].params["period_counts"])
        )
        c = compare("tooth_engagement", base, ref, ref, y_no, y_yes, METRIC_ARRIVAL, all_runs)
        c = _with_params(
            c,
            {
                "period_counts": period,
                "period_spread_counts": float(np.ptp(periods)) if periods else 0.0,
                "period_se_counts": jackknife_se(periods),
            },
        )
        comparisons.append(c)
        if c.significant:
            accepted["tooth_engagement"] = c

    # --- the combined extension against the baseline
    if "tooth_engagement" in accepted:
        period = float(accepted["tooth_engagement"].params["period_counts"])
        y_b, _ = arrival_loo(base, base_fm, all_runs, False, None)
        y_e, _ = arrival_loo(base, ref, all_runs, True, heavier)
        metric, eval_runs = METRIC_ARRIVAL, all_runs
    else:
        period = 0.0
        y_b, y_e, metric, eval_runs = y_base_dyn, y_ref, METRIC_DYNAMICS, base.test
    combined = compare("combined", base, base_fm, ref, y_b, y_e, metric, eval_runs)
    if metric == METRIC_DYNAMICS and any(c.test == TEST_ROTATED for c in accepted.values()):
        # a finding the rotation decided: the combined gain over every run too
        rotated = rot.compare("combined", base_fm, ref, (y_b, y_e, lin_base_dyn, lin_ref))
        if rotated is not None:
            combined = rotated
            eval_runs = rot.runs
            y_b, y_e = rot.predictions(base_fm, ref, (y_b, y_e, lin_base_dyn, lin_ref))  # cached
    ext_params = dict(ref.params)
    if period:
        ext_params["tooth_period_counts"] = period
    combined = _with_params(combined, ext_params)
    y_test, _ = stack_y(eval_runs)

    findings = [_finding(e, accepted[e], stats[e], ref) for e in accepted]
    findings.sort(key=lambda f: -f.confidence)
    fit_b = float(np.mean([fit_percent(y_test[i, :, 1], y_b[i, :, 1]) for i in range(len(eval_runs))]))
    fit_e = float(np.mean([fit_percent(y_test[i, :, 1], y_e[i, :, 1]) for i in range(len(eval_runs))]))
    held = HeldOutPredictions(
        tuple(r.run for r in eval_runs), eval_runs[0].t_s + base.fit_start_s, y_test, y_b, y_e, base.dt
    )
    ordered = tuple(stats[e] for e in EFFECTS)
    return Diagnosis(
        base, tuple(findings), ordered, tuple(comparisons), combined, ext_params, fit_b, fit_e, held
    )


def _decided(
    rot: Rotation,
    c: Comparison,
    ref: FittedModel,
    ext: FittedModel,
    single: SingleSplit,
) -> Comparison:
    """``c``, or where the single split leaves it open (``gain.undecided``) the rotated
    comparison over every run (``gain.Rotation``) with the single split's p kept beside it."""
    if not undecided(c):
        return c
    rotated = rot.compare(c.effect, ref, ext, single)
    return c if rotated is None else replace(rotated, single_split_p=c.p_value)


def _prune(
    base: Identification,
    rot: Rotation,
    accepted: dict[str, Comparison],
    comparisons: list[Comparison],
    ref: FittedModel,
    y_ref: np.ndarray,
    lin_ref: np.ndarray,
) -> tuple[FittedModel, np.ndarray, np.ndarray]:
    """Backward elimination: with two or more effects accepted, each must still lower the held-out
    error of the model that has all the others (an extra mode taken first can explain what a
    named effect accepted after it explains better). The effect whose removal costs least is
    dropped while its comparison is not significant; each one kept carries the comparison of the
    full model against the full model without it."""
    while len(accepted) >= 2:
        tried: dict[str, tuple[Comparison, FittedModel, np.ndarray, np.ndarray]] = {}
        for effect in accepted:
            try:
                fm = fit_model(base, ref.spec.without(effect), ref)
                lin_wo, y_wo = fitted_arrival(base, fm, base.test)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError):  # a fit that failed: not tried
                continue
            c = compare(effect, base, fm, ref, y_wo, y_ref, METRIC_DYNAMICS)
            c = _decided(rot, c, fm, ref, (y_wo, y_ref, lin_wo, lin_ref))
            comparisons.append(c)
            tried[effect] = (c, fm, y_wo, lin_wo)
        weak = [e for e, (c, _, _, _) in tried.items() if not c.significant]
        if not weak:
            for e, (c, _, _, _) in tried.items():
                accepted[e] = c
            break
        drop = min(weak, key=lambda e: tried[e][0].relative_improvement)
        del accepted[drop]
        _, ref, y_ref, lin_ref = tried[drop]
    return ref, y_ref, lin_ref


def jackknife_se(estimates: list[float]) -> float:
    """Jackknife standard error from the leave-one-out estimates: sqrt((n - 1) / n sum (x_i - mean)^2)
    (the tooth period's, from the period each left-out run's map was searched with; 0 for fewer
    than two)."""
    x = np.asarray(estimates, dtype=float)
    if x.size < 2:
        return 0.0
    return float(math.sqrt((x.size - 1) / x.size * np.sum((x - x.mean()) ** 2)))


def _noise_rad(resid: np.ndarray) -> float:
    """Laser noise from the residuals' sample-to-sample differences (a white noise of sd s has
    first differences of sd s sqrt(2)); median absolute deviation, robust to the misfit."""
    d = np.diff(resid, axis=1)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2))


def _plausible(effect: str, fm: FittedModel, modes: list[float]) -> bool:
    """Physical sanity of a fitted extension (a ringing mode resolved from Eq. (5)'s; a positive mass)."""
    if effect == "extra_mode":
        em = fm.extra_mode
        return (
            em is not None
            and 1e-3 <= em[1] <= EXTRA_MAX_DAMPING
            and all(abs(em[0] / m - 1) > max(MODE_TOLERANCE, 2 * em[1]) for m in modes)
        )
    if effect == "payload_change":
        return fm.mass_difference_kg > 0
    if effect == "coulomb_friction":
        return max(fm.friction) > 0
    return True


def _with_params(c: Comparison, params: dict[str, Any]) -> Comparison:
    return replace(c, params=params)


def _finding(effect: str, c: Comparison, st: Statistic, final: FittedModel) -> Finding:
    p = final.params
    if effect == "tooth_engagement":
        params: dict[str, Any] = {
            "period_counts": round(float(c.params["period_counts"]), 2),
            "period_se_counts": round(float(c.params.get("period_se_counts", 0.0)), 2),
        }
    elif effect == "coulomb_friction":
        params = {"friction_nm": p["friction_nm"], "friction_smoothing_rad_s": p["friction_smoothing_rad_s"]}
    elif effect == "cubic_stiffness":
        params = {"kappa_per_rad2": p["kappa_per_rad2"]}
    elif effect == "extra_mode":
        params = {"frequency_hz": p["extra_mode_hz"], "damping_ratio": p["extra_mode_damping"]}
    else:
        params = {
            "heavier_runs": sorted(final.spec.heavier_runs or ()),
            "lighter_runs": list(st.params.get("lighter_runs", ())),
            "mass_difference_kg": p["mass_difference_kg"],
        }
    return Finding(effect, 1.0 - c.p_value, params, _evidence(effect, c, st), st, c)


def _evidence(effect: str, c: Comparison, st: Statistic) -> str:
    n = len(c.runs)
    screen = (
        f"screening: {st.name} = {st.value:.3g} {st.unit} (p = {st.p_value:.2g}; {st.effect_size_name} "
        f"{st.effect_size:.3g})"
    )
    shift = c.baseline_shift
    moved = ", ".join(f"{k} {100 * v:+.1f} %" for k, v in shift.items() if abs(v) >= 0.005)
    ref = " + ".join(("Eq. (5)",) + c.reference)
    text = (
        f"on {n} held-out runs the model with {effect} lowers the RMS error from "
        f"{c.rms_reference * 1e6:.3g} to {c.rms_extended * 1e6:.3g} urad against {ref} "
        f"({100 * c.relative_improvement:.1f} % better; {c.test}: t = {c.statistic:.2f}, "
        f"p = {c.p_value:.2g} <= {ALPHA_GAIN:g})"
    )
    if c.single_split_p is not None:
        text += f" (the single split's held-out runs had left it open at p = {c.single_split_p:.2g})"
    if moved:
        text += f"; adding it moves {moved}"
    return f"{text}; {screen}"


__all__ = ["EFFECTS", "Comparison", "Diagnosis", "Finding", "Statistic", "diagnose"]
