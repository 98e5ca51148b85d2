"""Diagnosis: what the identified Eq. (5) model gets wrong across the runs of a set, and why (Sec. 4).

The paper finds, after identifying Eq. (5), that the vibration amplitude varies with the arm's
extension in a cycle of 565 counts, close to the 571-count tooth span of the second pulley pair
(Figs. 7, 8), and that at small amplitudes static friction and other nonlinear factors dominate.
This module does the same for any measurement set, one test per effect of the spec's vocabulary:

* ``payload_change`` -- each run's own modal frequencies (ESPRIT on the run alone) against the
  baseline model's at that run's phi; two clusters (best split of the sorted shifts) with a
  between-group share of the variance far above what one Gaussian cluster gives (Monte-Carlo
  null), and a shift above ``PAYLOAD_MIN_SHIFT``.
* ``tooth_engagement`` -- each run's fitted initial state and input coefficients against the
  stop position: a sinusoid of common period beyond a quadratic trend, scanned over periods
  (the spectrum over position of Fig. 8), significance by permuting the runs (a null that keeps
  the values and destroys their order), effect size as the sinusoid's share of the detrended
  variance.
* ``coulomb_friction`` -- per run and mode, the amplitude of the free part in consecutive
  segments; an exponential decay is a straight line in log amplitude, dry friction's linear
  decay bends it down (negative curvature). Pooled t statistic of the curvature over runs.
* ``cubic_stiffness`` -- per segment, the instantaneous frequency of the first mode (ESPRIT)
  against the squared amplitude: a belt stiffness k (1 + kappa q^2) shifts the frequency by
  (3/8) kappa A^2. Pooled regression slope, t statistic.
* ``extra_mode`` -- the averaged spectrum of the baseline residuals; a peak outside the bands of
  Eq. (5)'s two modes (and of their third-order combination tones, where friction and cubic
  stiffness put their harmonics) against the local median, with a chi-square null for the
  averaged periodogram, Bonferroni over the frequencies searched.

Each finding is then put into the model (``extend``) and the extended model is refitted on the
training runs; the gain is measured on the held-out runs as the RMS error of the model's
simulation of each held-out run from its stop position and recorded motor torques only (the
initial state and offsets predicted from the stop position by a map fitted on the training runs:
a quadratic trend, plus the found sinusoid for tooth engagement, per group for payload change).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize, signal, stats

from sim_backend.analysis.identify import (
    B_ACCEL,
    C_OUT,
    FIT_FORMULA,
    DecayRun,
    Identification,
    esprit_poles,
    fit_percent,
    identify,
    model_basis,
    modes_of_poles,
    predict,
    responses,
    solve_x0,
    stack_y,
)
from sim_backend.measurement import MeasurementSet
from sim_backend.physics.arm import ArmGeometry, BeltParams, inverse_mass_matrices, state_matrix, state_space
from sim_backend.physics.plant import FRICTION_SMOOTHING_RAD_S

# --- thresholds (docs/diagnosis.md gives the figures behind each) ---
ALPHA = 1e-3  # significance every finding must reach
PERMUTATIONS = 999
TOOTH_MIN_SHARE = 0.35  # the sinusoid explains >= 35 % of the detrended run-to-run variation
TOOTH_MIN_CYCLES = 2.0  # periods searched: at least two cycles in the sweep ...
TOOTH_MIN_STEPS = 3.0  # ... and at least three stop positions per cycle
PAYLOAD_MIN_SHIFT = 0.004  # groups' mode-1 frequencies differ by >= 0.4 %
PAYLOAD_MIN_SHARE = 0.9  # between-group share of the variance of the frequency shifts
COULOMB_MIN_SHARE = 0.01  # the dry part of the decay envelope is >= 1 % of the initial amplitude
CUBIC_MIN_SHIFT = 0.001  # frequency changes >= 0.1 % over the amplitude range (segment estimate)
CUBIC_MIN_REFIT_SHIFT = 0.002  # and the refitted kappa gives >= 0.2 % at the largest amplitude
T_SIGNIFICANT = 6.0  # pooled t statistics (runs are independent records)
T_CUBIC = 3.5  # frequency-amplitude slope; T_SIGNIFICANT when dry friction is found, which also
#                bends the frequency at small amplitude (a joint that sticks stiffens the arm)
EXTRA_MIN_RATIO = 8.0  # spectral peak / local median of the averaged residual periodogram
EXTRA_MIN_SHARE = 0.05  # the extra mode carries >= 5 % of the residual energy ...
EXTRA_MIN_ENERGY = 2e-5  # ... and the residual is >= 0.002 % of the signal energy
TONE_TOLERANCE = 0.03  # a peak within 3 % of a combination tone waits for the nonlinear tests
EXTRA_MIN_DAMPING = 1e-3  # a resonance decays; a sustained (driven) oscillation is not a mode
BAND_EXCLUDE = 0.25  # +-25 % around Eq. (5)'s modes: a decay envelope the model gets wrong puts
#                      sidebands there (measured: f1 -+ 3.3 Hz under dry friction)
SEGMENTS = 10
SEGMENT_FLOOR = 0.08  # segments below 8 % of the run's first amplitude are left out: there the
#                       free decay is lost in what drives the arm at rest (motor dither, noise)
MIN_SEGMENTS = 4
TOOTH_MIN_MODULATION = 0.02  # and the peak-to-peak amplitude varies by >= +-2 % (Fig. 7)
EXTRA_BAND_HZ = 3.0  # ... and at least +-3 Hz (the Hann main lobe of a 1 s record is +-2 Hz)
DECIMATE = 3  # the nonlinear fit compares every third sample (the simulation runs at every one)
NONLINEAR_SUBSTEPS = 4  # exponential Euler at dt/4 in the extended nonlinear model
NONLINEAR_MAX_RUNS = 12  # training runs used to fit the nonlinear extensions (speed)
EFFECTS = ("tooth_engagement", "coulomb_friction", "cubic_stiffness", "extra_mode", "payload_change")


@dataclass
class Finding:
    effect: str
    confidence: float
    params: dict
    evidence: str
    statistic: dict = field(default_factory=dict)
    plot: dict = field(default_factory=dict)  # data for the report's figure

    def as_json(self) -> dict:
        return {
            "effect": self.effect,
            "confidence": round(self.confidence, 6),
            "params": self.params,
            "evidence": self.evidence,
        }


@dataclass
class Diagnosis:
    baseline: Identification
    findings: list[Finding]
    tests: dict[str, dict]  # every test's statistic, found or not
    extended_params: dict
    fit_baseline: float
    fit_extended: float
    err_baseline: float
    err_extended: float
    metric: str
    plots: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        b = self.baseline.belts
        rel = (self.err_baseline - self.err_extended) / self.err_baseline if self.err_baseline else 0.0
        return {
            "baseline": {
                "params": {"c1": b.c1, "c2": b.c2, "k1": b.k1, "k2": b.k2},
                "fit_percent": round(self.fit_baseline, 3),
            },
            "findings": [f.as_json() for f in self.findings],
            "extended": {
                "effects": [f.effect for f in self.findings],
                "params": self.extended_params,
                "fit_percent": round(self.fit_extended, 3),
            },
            "gain": {
                "metric": self.metric,
                "baseline": self.err_baseline,
                "extended": self.err_extended,
                "relative_improvement": round(rel, 6),
            },
        }


# =============================================================================================
# per-run views of the data


@dataclass
class RunViews:
    """All runs (position order) under the baseline: coefficients, free part, residuals."""

    runs: list[DecayRun]
    is_train: np.ndarray
    y: np.ndarray  # (runs, n, 2)
    lin: np.ndarray  # per-run least-squares coefficients under the baseline belts
    free: np.ndarray  # y minus the input-driven part: the free decay (plus residual)
    resid: np.ndarray
    dt: float


def run_views(base: Identification) -> RunViews:
    runs = sorted(base.train + base.test, key=lambda r: (r.stop_counts, r.run))
    train_ids = {r.run for r in base.train}
    y, _ = stack_y(runs)
    basis = base.basis(runs)
    lin = solve_x0(basis, y)
    fitted = predict(basis, lin)
    free = y - predict(basis[..., 4:], lin[:, 4:]) if lin.shape[1] > 4 else y.copy()
    return RunViews(runs, np.array([r.run in train_ids for r in runs]), y, lin, free, y - fitted, base.dt)


def segment_modes(free: np.ndarray, dt: float, segments: int = SEGMENTS):
    """Per run and segment: mode-1 frequency (Hz) and the two modes' amplitudes (rad).

    Poles per run from ESPRIT on the whole record; per segment, frequency of mode 1 by ESPRIT on
    the segment and amplitudes by least squares on the run's damped sinusoids (both channels).
    Returns (t_mid (seg,), f1 (runs, seg), amp (runs, seg, 2)).
    """
    r, n, _ = free.shape
    length = n // segments
    t_mid = (np.arange(segments) + 0.5) * length * dt
    f1 = np.full((r, segments), np.nan)
    amp = np.full((r, segments, 2), np.nan)
    t = np.arange(length) * dt
    for i in range(r):
        modes = modes_of_poles(esprit_poles([free[i, :, 0], free[i, :, 1]], 4, dt))
        if len(modes) < 2:
            continue
        cols = []
        for m in modes[:2]:
            w = 2 * math.pi * m.frequency_hz
            sig = -m.damping_ratio * w
            wd = w * math.sqrt(max(1 - m.damping_ratio**2, 1e-9))
            cols += [np.exp(sig * t) * np.cos(wd * t), np.exp(sig * t) * np.sin(wd * t)]
        g = np.column_stack(cols)
        for s in range(segments):
            seg = free[i, s * length : (s + 1) * length]
            coef, *_ = np.linalg.lstsq(g, seg, rcond=None)  # (4, 2): per channel
            amp[i, s, 0] = math.sqrt(np.sum(coef[0:2] ** 2))
            amp[i, s, 1] = math.sqrt(np.sum(coef[2:4] ** 2))
            # order 6: room for a third (unmodelled) mode, which would otherwise pull mode 1
            ms = modes_of_poles(esprit_poles([seg[:, 0], seg[:, 1]], 6, dt, window=min(60, length // 2)))
            if ms:
                near = min(ms, key=lambda x: abs(x.frequency_hz - modes[0].frequency_hz))
                if abs(near.frequency_hz / modes[0].frequency_hz - 1) < 0.1:
                    f1[i, s] = near.frequency_hz
    return t_mid, f1, amp


# =============================================================================================
# the tests


def check_tooth(
    views: RunViews, rng: np.random.Generator, heavier: frozenset[int] | None = None
) -> tuple[Finding | None, dict]:
    """Periodicity of each run's coefficients in stop position (Figs. 7, 8); with payload groups
    the trend is fitted per group."""
    stops = np.array([r.stop_counts for r in views.runs], dtype=float)
    n = stops.size
    span = stops.max() - stops.min()
    step = np.median(np.diff(np.unique(stops))) if n > 1 else 1.0
    if heavier:  # standardize within each group: the groups' arrival states differ
        g = np.array([r.run in heavier for r in views.runs])
        feats = np.zeros_like(views.lin)
        for sel in (g, ~g):
            if sel.sum() > 1:
                feats[sel] = _standardize(views.lin[sel])
    else:
        feats = _standardize(views.lin)
    amp_pp = np.ptp(views.y[:, :, 1], axis=1)
    out = {"statistic": "mean share of detrended variance explained by a sinusoid in stop position"}
    if n < 12 or span <= 0:
        out["skipped"] = "fewer than 12 runs"
        return None, out
    f_lo, f_hi = TOOTH_MIN_CYCLES / span, 1.0 / (TOOTH_MIN_STEPS * step)
    freqs = np.arange(f_lo, f_hi, 1.0 / (8 * span))
    x = (stops - stops.mean()) / max(span, 1.0)
    cols = [np.ones(n), x, x * x]
    if heavier:
        g = np.array([r.run in heavier for r in views.runs], dtype=float)
        cols += [g, g * x]  # per-group level and slope, shared curvature
    trend = np.column_stack(cols)
    qt, _ = np.linalg.qr(trend)
    resid = feats - qt @ (qt.T @ feats)
    group = np.array([r.run in heavier for r in views.runs]) if heavier else None
    q = _sinusoid_bases(stops, freqs, qt, group)  # (freqs, n, 2 or 4)
    share = _share(q, resid[None])[0]  # (freqs,)
    best = int(np.argmax(share))
    perms = np.stack([resid[_permutation(rng, group, n)] for _ in range(PERMUTATIONS)])
    null_max = _share(q, perms).max(axis=1)
    p = (1 + np.sum(null_max >= share[best])) / (PERMUTATIONS + 1)
    f_best = _refine_frequency(stops, resid, qt, freqs, best, group)
    period = 1.0 / f_best
    fitted_amp = _sinusoid_fit(stops, amp_pp, trend, period)
    out.update(
        {
            "share": float(share[best]),
            "p_value": float(p),
            "period_counts": period,
            "null_share_99": float(np.quantile(null_max, 0.99)),
            "amplitude_modulation": fitted_amp,
        }
    )
    plot = {
        "stops": stops,
        "amp_pp": amp_pp,
        "periods": 1.0 / freqs,
        "share": share,
        "null_99": float(np.quantile(null_max, 0.99)),
        "period": period,
    }
    out["plot"] = plot
    if p <= ALPHA and share[best] >= TOOTH_MIN_SHARE and fitted_amp >= TOOTH_MIN_MODULATION:
        ev = (
            f"run coefficients vary with stop position with period {period:.1f} counts: a sinusoid "
            f"explains {100 * share[best]:.0f} % of their detrended variation (largest share in "
            f"{PERMUTATIONS} permutations of the runs: {100 * null_max.max():.0f} %, p = {p:.4f}); "
            f"peak-to-peak amplitude modulated by +-{100 * fitted_amp:.1f} %"
        )
        return Finding("tooth_engagement", 1.0 - p, {"period_counts": round(period, 2)}, ev, out, plot), out
    return None, out


def _standardize(a: np.ndarray) -> np.ndarray:
    sd = a.std(axis=0)
    sd[sd == 0] = 1.0
    return (a - a.mean(axis=0)) / sd


def _sinusoid_bases(
    stops: np.ndarray, freqs: np.ndarray, qt: np.ndarray, group: np.ndarray | None = None
) -> np.ndarray:
    """Orthonormal bases of cos/sin(2 pi f s) orthogonal to the trend, one per frequency; with
    groups, one cos/sin pair per group (the groups respond to the same ripple differently)."""
    ph = 2 * math.pi * freqs[:, None] * (stops - stops.mean())[None, :]
    b = np.stack([np.cos(ph), np.sin(ph)], axis=2)  # (freqs, n, 2)
    if group is not None:
        gm = group.astype(float)[None, :, None]
        b = np.concatenate([b * gm, b * (1 - gm)], axis=2)
    b = b - qt[None] @ (qt.T[None] @ b)
    q, _ = np.linalg.qr(b)
    return q


def _share(q: np.ndarray, resid: np.ndarray) -> np.ndarray:
    """Mean over features of the variance share projected on q: resid (m, n, j) -> (m, freqs)."""
    proj = np.einsum("fnk,mnj->mfkj", q, resid)
    num = np.sum(proj**2, axis=2)  # (m, f, j)
    den = np.sum(resid**2, axis=1)[:, None, :]
    den[den == 0] = 1.0
    return np.mean(num / den, axis=2)


def _permutation(rng: np.random.Generator, group: np.ndarray | None, n: int) -> np.ndarray:
    """A random order of the runs (within each group when there are groups)."""
    if group is None:
        return rng.permutation(n)
    idx = np.arange(n)
    for sel in (group, ~group):
        where = np.flatnonzero(sel)
        idx[where] = rng.permutation(where)
    return idx


def _refine_frequency(stops, resid, qt, freqs, best, group=None) -> float:
    lo = freqs[max(best - 1, 0)]
    hi = freqs[min(best + 1, freqs.size - 1)]
    if hi <= lo:
        return float(freqs[best])
    sol = optimize.minimize_scalar(
        lambda f: -_share(_sinusoid_bases(stops, np.array([f]), qt, group), resid[None])[0, 0],
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-9},
    )
    return float(sol.x)


def _sinusoid_fit(stops, values, trend, period) -> float:
    """Relative amplitude of the sinusoid of ``period`` in ``values`` beyond the trend."""
    ph = 2 * math.pi * (stops - stops.mean()) / period
    g = np.column_stack([trend, np.cos(ph), np.sin(ph)])
    coef, *_ = np.linalg.lstsq(g, values, rcond=None)
    return float(math.hypot(coef[-2], coef[-1]) / max(abs(values.mean()), 1e-30))


def check_payload(
    base: Identification, views: RunViews, rng: np.random.Generator
) -> tuple[Finding | None, dict]:
    """Two groups of runs in their own mode-1 frequency (relative to the model at their phi)."""
    shifts = []
    for i, run in enumerate(views.runs):
        # the raw record, not the free part: the baseline's input-driven part is fitted with the
        # wrong (mixed) inertia when there are groups, and would pull the estimate
        ms = modes_of_poles(esprit_poles([views.y[i, :, 0], views.y[i, :, 1]], 4, views.dt))
        model = _model_modes(base.geometry, base.belts, run.phi_rad)
        shifts.append(ms[0].frequency_hz / model[0] - 1 if ms else np.nan)
    d = np.asarray(shifts)
    ok = np.isfinite(d)
    out = {"statistic": "between-group share of the variance of the mode-1 frequency shifts"}
    if ok.sum() < 6:
        out["skipped"] = "too few runs with two modes"
        return None, out
    share, split, groups = _best_split(d[ok])
    n = int(ok.sum())
    null = np.array([_best_split(rng.standard_normal(n))[0] for _ in range(PERMUTATIONS)])
    p = (1 + np.sum(null >= share)) / (PERMUTATIONS + 1)
    lo_group = [views.runs[i].run for i in np.flatnonzero(ok)[groups == 0]]
    hi_group = [views.runs[i].run for i in np.flatnonzero(ok)[groups == 1]]
    diff = float(np.mean(d[ok][groups == 1]) - np.mean(d[ok][groups == 0]))
    out.update(
        {
            "share": float(share),
            "p_value": float(p),
            "shift": diff,
            "null_share_99": float(np.quantile(null, 0.99)),
            "plot": {
                "stops": np.array([r.stop_counts for r in views.runs]),
                "shift": d,
                "groups": groups,
                "ok": ok,
            },
        }
    )
    if (
        p <= ALPHA
        and share >= PAYLOAD_MIN_SHARE
        and diff >= PAYLOAD_MIN_SHIFT
        and min(len(lo_group), len(hi_group)) >= 2
    ):
        ev = (
            f"runs fall into two groups whose mode-1 frequency differs by {100 * diff:.2f} %: the "
            f"split explains {100 * share:.1f} % of the run-to-run variance (one Gaussian group: "
            f"99th percentile {100 * np.quantile(null, 0.99):.1f} %, p = {p:.4f})"
        )
        f = Finding(
            "payload_change",
            1.0 - p,
            {"heavier_runs": lo_group, "lighter_runs": hi_group},
            ev,
            out,
            out["plot"],
        )
        return f, out
    return None, out


def _best_split(d: np.ndarray) -> tuple[float, float, np.ndarray]:
    """1-D two-means by the best cut of the sorted values: (between share, cut, labels)."""
    order = np.sort(d)
    total = np.sum((d - d.mean()) ** 2)
    if total == 0:
        return 0.0, float(d[0]), np.zeros(d.size, dtype=int)
    best, cut = 0.0, order[0]
    for k in range(1, d.size):
        a, b = order[:k], order[k:]
        between = k * (a.mean() - d.mean()) ** 2 + (d.size - k) * (b.mean() - d.mean()) ** 2
        if between / total > best:
            best, cut = between / total, 0.5 * (order[k - 1] + order[k])
    return float(best), float(cut), (d > cut).astype(int)


def _model_modes(geom: ArmGeometry, belts: BeltParams, phi: float) -> list[float]:
    a, _ = state_space(geom, belts, phi)
    return [m.frequency_hz for m in modes_of_poles(np.linalg.eigvals(a))]


def envelope_fit(t: np.ndarray, a: np.ndarray) -> tuple[float, float, float]:
    """Fit A(t) = (A0 + d) exp(-sigma t) - d: viscous decay (d = 0) plus a dry-friction part.

    Under dry friction alone a lightly damped mode decays linearly (d -> infinity, sigma -> 0);
    under viscous damping alone exponentially (d = 0). Returns (A0, sigma, d).
    """
    slope, icpt = np.polyfit(t, np.log(a), 1)
    sigma0 = max(-slope, 1e-3)

    def model(tt, p, sig, d):
        return p * np.exp(-sig * tt) - d

    try:
        (p, sig, d), _ = optimize.curve_fit(model, t, a, p0=[math.exp(icpt), sigma0, 0.0], maxfev=2000)
    except (RuntimeError, ValueError):
        return float(math.exp(icpt)), float(sigma0), 0.0
    return float(p - d), float(sig), float(d)


def check_coulomb(seg) -> tuple[Finding | None, dict]:
    """Dry-friction share of each modal decay envelope (linear against exponential decay)."""
    t_mid, _, amp = seg
    shares, fits = [], []
    for i in range(amp.shape[0]):
        for m in range(2):
            a = amp[i, :, m]
            ok = np.isfinite(a) & (a > SEGMENT_FLOOR * a[0])
            ok &= np.cumprod(ok).astype(bool)  # the decay until it first reaches the floor
            if ok.sum() < MIN_SEGMENTS:
                continue
            tt = t_mid[ok] - t_mid[0]
            a0, sig, d = envelope_fit(tt, a[ok])
            shares.append(d / a[0])
            fits.append((i, m, a0, sig, d))
    out = {"statistic": "dry-friction part d / A0 of the decay envelopes (A0 + d) exp(-s t) - d"}
    if len(shares) < 6:
        out["skipped"] = "too few decays"
        return None, out
    sh = np.asarray(shares)
    mean = float(np.mean(sh))
    se = float(np.std(sh, ddof=1) / math.sqrt(sh.size))
    tstat = mean / se if se > 0 else 0.0
    p = float(stats.t.sf(tstat, sh.size - 1))  # one-sided: friction makes d > 0
    out.update(
        {
            "mean_share": mean,
            "t": tstat,
            "p_value": p,
            "n": int(sh.size),
            "plot": {"t_mid": t_mid, "amp": amp, "fits": fits},
        }
    )
    if p <= ALPHA and tstat >= T_SIGNIFICANT and mean >= COULOMB_MIN_SHARE:
        ev = (
            f"modal decay envelopes are closer to linear than exponential: fitting "
            f"(A0 + d) exp(-s t) - d, the dry part d is {100 * mean:.1f} % of A0 on average "
            f"(t = {tstat:.1f} over {sh.size} decays, p = {p:.1e}; 0 for viscous damping)"
        )
        return Finding("coulomb_friction", 1.0 - p, {}, ev, out, out["plot"]), out
    return None, out


def check_cubic(seg, t_min: float = T_CUBIC) -> tuple[Finding | None, dict]:
    """Mode-1 frequency against squared amplitude, pooled over runs with each run centred."""
    _, f1, amp = seg
    xs, ys = [], []
    for i in range(f1.shape[0]):
        ok = np.isfinite(f1[i]) & np.isfinite(amp[i, :, 0]) & (amp[i, :, 0] > SEGMENT_FLOOR * amp[i, 0, 0])
        if ok.sum() < MIN_SEGMENTS:
            continue
        f = f1[i, ok] / np.mean(f1[i, ok]) - 1
        a2 = amp[i, ok, 0] ** 2
        xs.append(a2 - a2.mean())
        ys.append(f - f.mean())
    out = {"statistic": "slope of relative mode-1 frequency against squared amplitude"}
    if len(xs) < 4:
        out["skipped"] = "too few runs"
        return None, out
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    slope = float(np.sum(x * y) / np.sum(x * x))
    res = y - slope * x
    dof = max(1, x.size - 1 - len(xs))
    se = math.sqrt(np.sum(res**2) / dof / np.sum(x * x))
    tstat = slope / se if se > 0 else 0.0
    p = float(2 * stats.t.sf(abs(tstat), dof))
    a2_range = float(np.max(np.concatenate([amp[:, :, 0].ravel() ** 2])) if amp.size else 0.0)
    shift = abs(slope) * np.nanmax(amp[:, 0, 0]) ** 2
    kappa = slope * 8.0 / 3.0  # df/f = (3/8) kappa A^2 for a k q (1 + kappa q^2) spring
    out.update(
        {
            "slope_per_rad2": slope,
            "t": tstat,
            "p_value": p,
            "shift": float(shift),
            "plot": {"x": x, "y": y, "slope": slope},
            "a2_max": a2_range,
        }
    )
    if p <= ALPHA and abs(tstat) >= t_min and shift >= CUBIC_MIN_SHIFT:
        ev = (
            f"mode-1 frequency changes with amplitude: d(f/f0)/dA^2 = {slope:.3g} rad^-2 "
            f"(t = {tstat:.1f}, p = {p:.1e}), {100 * shift:.2f} % over the amplitude range"
        )
        return Finding(
            "cubic_stiffness", 1.0 - p, {"kappa_per_rad2": float(kappa)}, ev, out, out["plot"]
        ), out
    return None, out


def check_extra_mode(
    base: Identification, views: RunViews, exclude_hz: Sequence[float]
) -> tuple[Finding | None, dict]:
    """A peak in the averaged residual spectrum away from Eq. (5)'s modes and their combinations."""
    r = views.resid
    n = r.shape[1]
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    win = signal.windows.hann(n)
    spec = np.abs(np.fft.rfft(r * win[None, :, None], nfft, axis=1)) ** 2
    p_avg = spec.mean(axis=(0, 2))
    f = np.fft.rfftfreq(nfft, views.dt)
    k_avg = r.shape[0] * r.shape[2]
    allowed = (f >= 2.0) & (f <= 0.4 / views.dt)
    for fx in exclude_hz:
        allowed &= np.abs(f - fx) > max(BAND_EXCLUDE * fx, EXTRA_BAND_HZ)
    out = {"statistic": "peak / local median of the averaged residual periodogram"}
    if not allowed.any():
        return None, out
    med = np.array([np.median(p_avg[max(0, i - 40) : i + 41]) for i in range(f.size)])
    ratio = np.where(allowed, p_avg / np.maximum(med, 1e-300), 0.0)
    i = int(np.argmax(ratio))
    # Averaged periodogram of noise: ratio ~ chi2(2K)/2K; Bonferroni over the bins searched
    # (Hann-windowed, zero-padded bins are correlated, so this over-counts: conservative).
    bins = int(allowed.sum())
    p = float(min(1.0, bins * stats.chi2.sf(2 * k_avg * ratio[i], 2 * k_avg)))
    resid_energy = float(np.sum(r**2) / np.sum(views.y**2))
    band = np.abs(f - f[i]) <= 3 * (1.0 / (n * views.dt))
    share = float(np.sum(p_avg[band]) / np.sum(p_avg[f >= 1.0]))
    zeta = _peak_damping(r, views.dt, f[i])
    out.update(
        {
            "frequency_hz": float(f[i]),
            "ratio": float(ratio[i]),
            "p_value": p,
            "share": share,
            "resid_energy": resid_energy,
            "damping_ratio": zeta,
            "plot": {"f": f, "p": p_avg, "med": med, "peak": float(f[i]), "exclude": list(exclude_hz)},
        }
    )
    if (
        p <= ALPHA
        and ratio[i] >= EXTRA_MIN_RATIO
        and share >= EXTRA_MIN_SHARE
        and resid_energy >= EXTRA_MIN_ENERGY
        and zeta >= EXTRA_MIN_DAMPING
    ):
        ev = (
            f"baseline residuals have a spectral peak at {f[i]:.2f} Hz, {ratio[i]:.0f} x the local "
            f"median over {k_avg} averaged spectra (p = {p:.1e}), outside Eq. (5)'s modes; it "
            f"carries {100 * share:.0f} % of the residual energy"
        )
        return Finding(
            "extra_mode",
            1.0 - p,
            {"frequency_hz": round(float(f[i]), 3), "damping_ratio": round(zeta, 4)},
            ev,
            out,
            out["plot"],
        ), out
    return None, out


def _peak_damping(r: np.ndarray, dt: float, f0: float) -> float:
    """Damping ratio of the residual's mode nearest ``f0`` (ESPRIT on band-passed residuals)."""
    lo, hi = 0.7 * f0, min(1.3 * f0, 0.45 / dt)
    sos = signal.butter(4, [lo, hi], btype="bandpass", fs=1.0 / dt, output="sos")
    sig = [signal.sosfiltfilt(sos, r[i, :, j]) for i in range(r.shape[0]) for j in range(2)]
    ms = modes_of_poles(esprit_poles(sig, 2, dt, window=max(20, int(2.0 / (f0 * dt)))))
    if not ms:
        return 0.02
    return float(min(ms, key=lambda m: abs(m.frequency_hz - f0)).damping_ratio)


# =============================================================================================
# the extended model and the held-out gain


@dataclass
class ModelSpec:
    """What the extended model contains beyond Eq. (5)."""

    tooth_period: float | None = None
    extra_mode: tuple[float, float] | None = None  # (Hz, zeta) start
    heavier_runs: frozenset[int] | None = None
    coulomb: bool = False
    cubic: bool = False


@dataclass
class FittedModel:
    spec: ModelSpec
    belts: BeltParams
    extra: dict  # fitted extras: mass_kg, extra mode, friction, kappa
    theta: np.ndarray
    lin_train: np.ndarray
    y_fit: np.ndarray | None = None  # the runs the (nonlinear) fit used, and its residuals
    resid_fit: np.ndarray | None = None


def _geoms(
    geom: ArmGeometry, runs: Sequence[DecayRun], heavier: frozenset[int] | None, dm: float
) -> list[ArmGeometry]:
    if not heavier:
        return [geom] * len(runs)
    heavy = replace(geom, mt=geom.mt + dm, It=geom.It + dm * geom.lt**2)
    return [heavy if r.run in heavier else geom for r in runs]


def _linear_model(geom: ArmGeometry, runs: Sequence[DecayRun], spec: ModelSpec):
    """ModelFn for the linear extensions: theta = log(c1, c2, k1, k2) [, dm] [, log f, log zeta]."""
    n_runs = len(runs)

    def model(theta: np.ndarray):
        c1, c2, k1, k2 = np.exp(theta[:4])
        i = 4
        dm = 0.0
        if spec.heavier_runs:
            dm = float(theta[i])
            i += 1
        geoms = _geoms(geom, runs, spec.heavier_runs, dm)
        minv = inverse_mass_matrices(geoms, [r.phi_rad for r in runs])
        a4 = state_matrix(minv, np.diag([c1, c2]), np.diag([k1, k2]))
        if spec.extra_mode is None:
            return a4, C_OUT, B_ACCEL
        w = 2 * math.pi * math.exp(theta[i])
        z = math.exp(theta[i + 1])
        # The extra resonance turns the whole arm (the column / inner-arm belts the paper
        # suspects): y adds to theta2 and theta_ee; it is driven by the same joint accelerations.
        a = np.zeros((n_runs, 6, 6))
        a[:, :4, :4] = a4
        a[:, 4, 4] = -2 * z * w
        a[:, 4, 5] = -w * w
        a[:, 5, 4] = 1.0
        c = np.zeros((2, 6))
        c[:, :4] = C_OUT
        c[:, 5] = 1.0
        b = np.zeros((6, 8))
        b[:4, :4] = B_ACCEL
        b[4, 4:] = [-1.0, -1.0, -1.0, -1.0]
        return a, c, b

    return model


def _stack_inputs(u: np.ndarray | None, spec: ModelSpec) -> np.ndarray | None:
    if u is None or spec.extra_mode is None:
        return u
    return np.concatenate([u, u], axis=2)  # the extra mode gets its own input coefficients


def fit_linear_extension(base: Identification, spec: ModelSpec) -> FittedModel:
    train = base.train
    b = base.belts
    theta0 = list(np.log([b.c1, b.c2, b.k1, b.k2]))
    if spec.heavier_runs:
        theta0.append(0.05)
    if spec.extra_mode is not None:
        theta0 += [math.log(spec.extra_mode[0]), math.log(max(spec.extra_mode[1], 1e-3))]
    model = _linear_model(base.geometry, train, spec)
    y, u = stack_y(train)
    u = _stack_inputs(u, spec)
    sol = optimize.least_squares(
        _lin_resid,
        np.asarray(theta0),
        args=(y, u, model, base.dt),
        method="lm",
        x_scale="jac",
        xtol=1e-9,
        ftol=1e-11,
    )
    basis = model_basis(sol.x, model, y, u, base.dt)
    lin = solve_x0(basis, y)
    th = sol.x
    belts = BeltParams(*[float(v) for v in np.exp(th[:4])])
    extra = {}
    i = 4
    if spec.heavier_runs:
        extra["mass_difference_kg"] = float(th[i])
        i += 1
    if spec.extra_mode is not None:
        extra["extra_mode_hz"] = float(math.exp(th[i]))
        extra["extra_mode_damping"] = float(math.exp(th[i + 1]))
    return FittedModel(spec, belts, extra, th, lin)


def _lin_resid(theta, y, u, model, dt):
    basis = model_basis(theta, model, y, u, dt)
    lin = solve_x0(basis, y)
    return (y - predict(basis, lin)).reshape(-1)


def _lin_predict(
    base: Identification, fm: FittedModel, runs: Sequence[DecayRun], lin: np.ndarray
) -> np.ndarray:
    model = _linear_model(base.geometry, runs, fm.spec)
    y, u = stack_y(runs)
    basis = model_basis(fm.theta, model, y, _stack_inputs(u, fm.spec), base.dt)
    return predict(basis, lin)


# --- nonlinear extensions: exponential Euler on the arm with the motors' accelerations as input


def simulate_nonlinear(
    geom_list: Sequence[ArmGeometry],
    runs: Sequence[DecayRun],
    belts: BeltParams,
    friction: tuple[float, float],
    kappa: float,
    x0: np.ndarray,
    lin_inputs: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Eq. (5) with dry friction F_j tanh(q_j' / eps) and belt torque k q (1 + kappa q^2), driven like the
    linear model; exponential Euler with the nonlinear torques held over dt / NONLINEAR_SUBSTEPS.

    x0 (runs, 4); lin_inputs (runs, 4): the input coefficients of the linear model. Returns
    (runs, n, 2).
    """
    n_runs = len(runs)
    n = runs[0].y.shape[0]
    h = dt / NONLINEAR_SUBSTEPS
    minv = inverse_mass_matrices(geom_list, [r.phi_rad for r in runs])
    a = state_matrix(minv, np.diag([belts.c1, belts.c2]), np.diag([belts.k1, belts.k2]))
    b_in = np.broadcast_to(B_ACCEL, (n_runs, 4, 4))
    b_q = np.zeros((n_runs, 4, 2))
    b_q[:, 0:2, :] = minv
    b = np.concatenate([b_in, b_q], axis=2)
    lam, v = np.linalg.eig(a)
    vinv = np.linalg.inv(v)
    mu = np.exp(lam * h)
    ad = (v @ (mu[..., None] * vinv)).real
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(np.abs(lam) > 1e-12, (mu - 1) / lam, h)
    bd = (v @ (gain[..., None] * (vinv @ b))).real
    bd_in, bd_q = bd[:, :, :4], bd[:, :, 4:]
    if runs[0].u is not None:
        u = np.stack([r.u for r in runs])
        acc = np.concatenate([u, np.ones_like(u)], axis=2) * lin_inputs[:, None, :]
        acc[:, 0] = 0.0
    else:
        acc = np.zeros((n_runs, n, 4))
    drive = np.einsum("rsi,rni->rns", bd_in, acc)  # per substep, held over the tick
    f = np.asarray(friction, dtype=float)
    kdiag = np.array([belts.k1, belts.k2])
    x = x0.copy()
    out = np.empty((n_runs, n, 2))
    adt = ad.transpose(0, 2, 1)
    bqt = bd_q.transpose(0, 2, 1)
    for k in range(n):
        out[:, k, 0] = x[:, 2]
        out[:, k, 1] = x[:, 2] + x[:, 3]
        if k == n - 1:
            break
        dk = drive[:, k + 1]
        for _ in range(NONLINEAR_SUBSTEPS):
            q = x[:, 2:4]
            tq = -f * np.tanh(x[:, 0:2] / FRICTION_SMOOTHING_RAD_S) - kappa * kdiag * q**3
            x = np.einsum("rs,rst->rt", x, adt) + dk + np.einsum("rq,rqs->rs", tq, bqt)
    return out


def fit_nonlinear_extension(base: Identification, spec: ModelSpec, start: FittedModel | None) -> FittedModel:
    """Fit friction per joint and/or kappa (with c, k and each run's initial state) on training runs."""
    train = base.train
    if len(train) > NONLINEAR_MAX_RUNS:
        idx = np.linspace(0, len(train) - 1, NONLINEAR_MAX_RUNS).round().astype(int)
        train = [train[i] for i in idx]
    else:
        idx = np.arange(len(train))
    lin0 = base.lin_train[idx]
    y, _ = stack_y(train)
    b = base.belts
    heavier = spec.heavier_runs
    dm = start.extra.get("mass_difference_kg", 0.0) if start else 0.0
    geoms = _geoms(base.geometry, train, heavier, dm)
    glob0 = list(np.log([b.c1, b.c2, b.k1, b.k2]))
    names = []
    if spec.coulomb:
        glob0 += [1e-4, 1e-4]
        names += ["f1", "f2"]
    if spec.cubic:
        glob0 += [0.0]
        names += ["kappa"]
    ng = len(glob0)
    nr = len(train)
    scale_x0 = np.abs(lin0[:, :4]).mean(axis=0) + 1e-12
    p0 = np.concatenate([glob0, (lin0[:, :4] / scale_x0).ravel()])
    lin_in = lin0[:, 4:] if lin0.shape[1] > 4 else np.zeros((nr, 4))

    def unpack(p):
        belts = BeltParams(*[float(v) for v in np.exp(p[:4])])
        i = 4
        fr = (0.0, 0.0)
        kap = 0.0
        if spec.coulomb:
            fr = (abs(p[i]), abs(p[i + 1]))
            i += 2
        if spec.cubic:
            kap = p[i] * 1e5
        return belts, fr, kap, p[ng:].reshape(nr, 4) * scale_x0

    def resid(p):
        belts, fr, kap, x0 = unpack(p)
        yh = simulate_nonlinear(geoms, train, belts, fr, kap, x0, lin_in, base.dt)
        return (y - yh)[:, ::DECIMATE].reshape(-1)

    m = y[:, ::DECIMATE].size
    sparsity = np.zeros((m, p0.size), dtype=bool)
    sparsity[:, :ng] = True
    per = m // nr
    for r in range(nr):
        sparsity[r * per : (r + 1) * per, ng + 4 * r : ng + 4 * r + 4] = True
    sol = optimize.least_squares(
        resid, p0, jac_sparsity=sparsity, method="trf", x_scale="jac", max_nfev=30, xtol=1e-8, ftol=1e-8
    )
    belts, fr, kap, x0_fit = unpack(sol.x)
    y_hat = simulate_nonlinear(geoms, train, belts, fr, kap, x0_fit, lin_in, base.dt)
    extra = dict(start.extra) if start else {}
    if spec.coulomb:
        extra["friction_nm"] = {"theta2": fr[0], "thetat": fr[1]}
    if spec.cubic:
        extra["kappa_per_rad2"] = kap
    # initial states of every training run under the fitted model (for the position map)
    all_train = base.train
    lin_all = base.lin_train.copy()
    x0_all = _nonlinear_x0(base, all_train, geoms_for(base, all_train, heavier, dm), belts, fr, kap, lin_all)
    lin_all[:, :4] = x0_all
    return FittedModel(spec, belts, extra, sol.x[:ng], lin_all, y, y - y_hat)


def geoms_for(base, runs, heavier, dm):
    return _geoms(base.geometry, runs, heavier, dm)


def _nonlinear_x0(base, runs, geoms, belts, fr, kap, lin) -> np.ndarray:
    """Each run's initial state under the nonlinear model (a few Gauss-Newton steps from the linear one)."""
    y, _ = stack_y(runs)
    x0 = lin[:, :4].copy()
    lin_in = lin[:, 4:] if lin.shape[1] > 4 else np.zeros((len(runs), 4))
    scale = np.abs(x0).mean(axis=0) + 1e-12
    for _ in range(3):
        base_out = simulate_nonlinear(geoms, runs, belts, fr, kap, x0, lin_in, base.dt)
        cols = []
        for j in range(4):
            xp = x0.copy()
            xp[:, j] += 1e-3 * scale[j]
            cols.append(
                (simulate_nonlinear(geoms, runs, belts, fr, kap, xp, lin_in, base.dt) - base_out)
                / (1e-3 * scale[j])
            )
        jac = np.stack(cols, axis=3)  # (runs, n, 2, 4)
        step = solve_x0(jac, y - base_out)
        x0 = x0 + step
    return x0


# --- maps from stop position to each run's coefficients


def position_map(
    stops_train: np.ndarray,
    lin_train: np.ndarray,
    stops: np.ndarray,
    period: float | None,
    groups_train: np.ndarray | None = None,
    groups: np.ndarray | None = None,
) -> np.ndarray:
    """Coefficients predicted from stop position: quadratic trend (+ sinusoid of ``period``),
    fitted per group when groups are given."""
    center = stops_train.mean()
    span = max(np.ptp(stops_train), 1.0)

    def design(s):
        x = (s - center) / span
        cols = [np.ones_like(x), x, x * x]
        if period:
            ph = 2 * math.pi * (s - center) / period
            cols += [np.cos(ph), np.sin(ph)]
        return np.column_stack(cols)

    out = np.zeros((stops.size, lin_train.shape[1]))
    if groups_train is None:
        groups_train = np.zeros(stops_train.size, dtype=int)
        groups = np.zeros(stops.size, dtype=int)
    for g in np.unique(groups_train):
        sel = groups_train == g
        d = design(stops_train[sel])
        coef, *_ = np.linalg.lstsq(d, lin_train[sel], rcond=None)
        tgt = groups == g
        out[tgt] = design(stops[tgt]) @ coef
    return out


# =============================================================================================
# the diagnosis


def diagnose(mset: MeasurementSet, train_fraction: float = 0.75, seed: int = 0) -> Diagnosis:
    """Baseline identification, the five tests, the extended model and its held-out gain."""
    rng = np.random.default_rng(seed)
    base = identify(mset, train_fraction)
    views = run_views(base)
    tests: dict[str, dict] = {}
    findings: list[Finding] = []

    f_pay, tests["payload_change"] = check_payload(base, views, rng)
    heavier = None
    if f_pay:
        findings.append(f_pay)
        heavier = frozenset(f_pay.params["heavier_runs"])
        # the other tests look at the residuals of the model with the groups' inertia
        fm_pay = fit_linear_extension(base, ModelSpec(heavier_runs=heavier))
        dm = fm_pay.extra["mass_difference_kg"]
        f_pay.params["mass_difference_kg"] = round(dm, 5)
        f_pay.evidence += f"; refitted with a point mass at lt on the heavier group: {dm * 1000:.1f} g"
        views = _views_with(base, fm_pay, views)

    # extra mode first, on the baseline (or group) residuals, unless its peak sits on a
    # third-order combination tone of Eq. (5)'s modes, where dry friction and cubic stiffness put
    # their harmonics: then it is tested again on what the nonlinear model leaves.
    phi = float(np.mean([r.phi_rad for r in views.runs]))
    if heavier:  # the modes of both groups, under the model with the groups' inertia
        dm = fm_pay.extra["mass_difference_kg"]
        g0 = base.geometry
        heavy = replace(g0, mt=g0.mt + dm, It=g0.It + dm * g0.lt**2)
        modes = _model_modes(g0, fm_pay.belts, phi)[:2] + _model_modes(heavy, fm_pay.belts, phi)[:2]
    else:
        modes = _model_modes(base.geometry, base.belts, phi)[:2]
    f1, f2 = modes[0], modes[1]
    tones = [3 * f1, 3 * f2, 2 * f1 + f2, 2 * f2 + f1, abs(2 * f1 - f2), abs(2 * f2 - f1)]
    f_extra, tests["extra_mode"] = check_extra_mode(base, views, modes)
    fm_lin = None
    deferred = bool(f_extra) and any(
        abs(f_extra.params["frequency_hz"] / t - 1) < TONE_TOLERANCE for t in tones
    )
    if f_extra and not deferred:
        f_extra, fm_lin = _confirm_extra(base, f_extra, heavier, tests)
        if f_extra:  # the other tests look at the data without the extra mode
            views = _views_with(base, fm_lin, views)
    elif deferred:
        f_extra = None

    f_tooth, tests["tooth_engagement"] = check_tooth(views, rng, heavier)
    seg = segment_modes(views.free[views.is_train] if views.is_train.sum() >= 6 else views.free, views.dt)
    f_coul, tests["coulomb_friction"] = check_coulomb(seg)
    f_cub, tests["cubic_stiffness"] = check_cubic(seg, T_SIGNIFICANT if f_coul else T_CUBIC)
    fm_nl = None
    if f_coul or f_cub:
        fm_nl = fit_nonlinear_extension(
            base,
            ModelSpec(heavier_runs=heavier, coulomb=f_coul is not None, cubic=f_cub is not None),
            fm_pay if heavier else None,
        )
        if f_coul:
            fr = fm_nl.extra["friction_nm"]
            f_coul.params = {"friction_nm": {k: float(f"{v:.4g}") for k, v in fr.items()}}
            f_coul.evidence += (
                f"; refitted with dry friction: {fr['theta2']:.2e} N m on theta2, "
                f"{fr['thetat']:.2e} N m on thetat"
            )
        if f_cub:
            kappa = fm_nl.extra["kappa_per_rad2"]
            slope = tests["cubic_stiffness"]["slope_per_rad2"]
            a_max = float(np.nanmax(seg[2][:, 0, 0]))
            refit_shift = 0.375 * abs(kappa) * a_max**2
            tests["cubic_stiffness"]["refit_shift"] = refit_shift
            if np.sign(kappa) != np.sign(slope) or refit_shift < CUBIC_MIN_REFIT_SHIFT:
                # the refit does not confirm a stiffness change of the size the slope shows
                tests["cubic_stiffness"]["rejected"] = (
                    f"refitted kappa {kappa:.3g} rad^-2 (frequency change {100 * refit_shift:.2f} %) "
                    "does not confirm the slope"
                )
                f_cub = None
        if f_cub:
            f_cub.params = {"kappa_per_rad2": float(f"{kappa:.4g}")}
            f_cub.evidence += f"; refitted belt torque k q (1 + kappa q^2): kappa = {kappa:.3g} rad^-2"
        if deferred:  # the extra-mode test again, on what the nonlinear model leaves
            resid_view = RunViews(
                views.runs, views.is_train, fm_nl.y_fit, views.lin, fm_nl.y_fit, fm_nl.resid_fit, views.dt
            )
            f_extra, tests["extra_mode"] = check_extra_mode(base, resid_view, modes)
            if f_extra:
                f_extra, fm_lin = _confirm_extra(base, f_extra, heavier, tests)
    elif deferred:  # no nonlinearity found: the peak stands as an extra mode
        f_extra, tests["extra_mode"] = check_extra_mode(base, views, modes)
        f_extra, fm_lin = _confirm_extra(base, f_extra, heavier, tests)
    for f in (f_tooth, f_coul, f_cub, f_extra):
        if f:
            findings.append(f)
    findings.sort(key=lambda f: -f.confidence)

    spec = ModelSpec(
        tooth_period=f_tooth.params["period_counts"] if f_tooth else None,
        extra_mode=(f_extra.params["frequency_hz"], f_extra.params["damping_ratio"]) if f_extra else None,
        heavier_runs=heavier,
        coulomb=f_coul is not None,
        cubic=f_cub is not None,
    )
    err_b, fit_b, err_e, fit_e, ext_params = held_out_gain(base, spec, fm_nl, fm_lin)
    if f_extra and "extra_mode_hz" in ext_params:
        f_extra.params = {
            "frequency_hz": ext_params["extra_mode_hz"],
            "damping_ratio": ext_params["extra_mode_damping"],
        }
    metric = (
        "RMS error (rad) over held-out runs and both channels of the model's simulation of "
        "each held-out run from its stop position and recorded motor torques (initial state "
        "and offsets from a map of stop position fitted on the training runs); "
        + FIT_FORMULA.replace("fit %", "fit_percent")
    )
    return Diagnosis(base, findings, tests, ext_params, fit_b, fit_e, err_b, err_e, metric)


def _confirm_extra(base: Identification, f_extra: Finding, heavier, tests: dict):
    """A resonance must survive its own refit: a decaying mode, not a sustained oscillation."""
    fm_lin = fit_linear_extension(
        base,
        ModelSpec(
            extra_mode=(f_extra.params["frequency_hz"], f_extra.params["damping_ratio"]), heavier_runs=heavier
        ),
    )
    zeta = fm_lin.extra["extra_mode_damping"]
    tests["extra_mode"]["refit_damping_ratio"] = zeta
    if not EXTRA_MIN_DAMPING <= zeta <= 0.5:
        tests["extra_mode"]["rejected"] = f"refitted damping ratio {zeta:.2g} is not a decaying mode"
        return None, None
    return f_extra, fm_lin


def _views_with(base: Identification, fm: FittedModel, views: RunViews) -> RunViews:
    """Residuals and free parts of all runs under a linear extension (payload groups)."""
    runs = views.runs
    model = _linear_model(base.geometry, runs, fm.spec)
    y, u = stack_y(runs)
    basis = model_basis(fm.theta, model, y, _stack_inputs(u, fm.spec), base.dt)
    lin = solve_x0(basis, y)
    fitted = predict(basis, lin)
    free = y - predict(basis[..., 4:], lin[:, 4:]) if lin.shape[1] > 4 else y.copy()
    return RunViews(runs, views.is_train, y, lin, free, y - fitted, views.dt)


def fit_fixed_gains(basis: np.ndarray, y: np.ndarray, cols: list[int], values: np.ndarray) -> np.ndarray:
    """Each run's linear coefficients with the torque gains ``cols`` fixed to ``values``.

    The per-run torque gains and constant offsets are nearly collinear (the torque at rest is
    nearly constant), so their per-run values scatter; the gains are machine constants (1/(J N)),
    fixed here to the training median, which leaves the initial state and offsets well determined.
    """
    lin = np.zeros((basis.shape[0], basis.shape[3]))
    lin[:, cols] = values
    rest = [i for i in range(basis.shape[3]) if i not in cols]
    yy = y - np.einsum("rnoi,i->rno", basis[..., cols], values)
    lin[:, rest] = solve_x0(basis[..., rest], yy)
    return lin


def _gain_cols(n_states: int, n_cols: int) -> list[int]:
    """Columns of the torque gains: inputs come in blocks [tau_T, tau_R, const_T, const_R]."""
    return [c for c in range(n_states, n_cols) if (c - n_states) % 4 in (0, 1)]


def _map_predict(basis_tr, y_tr, basis_te, st_tr, st_te, n_states, period, g_tr, g_te):
    """Held-out coefficients: gains at the training median, the rest mapped from stop position."""
    cols = _gain_cols(n_states, basis_tr.shape[3])
    if cols:
        med = np.median(solve_x0(basis_tr, y_tr)[:, cols], axis=0)
        lin_tr = fit_fixed_gains(basis_tr, y_tr, cols, med)
    else:
        lin_tr = solve_x0(basis_tr, y_tr)
    lin_te = position_map(st_tr, lin_tr, st_te, period, g_tr, g_te)
    if cols:
        lin_te[:, cols] = med
    return predict(basis_te, lin_te), lin_tr


def held_out_gain(
    base: Identification, spec: ModelSpec, fm_nl: FittedModel | None = None, fm_lin: FittedModel | None = None
):
    """Held-out RMS error and fit % of the baseline and of the extended model (see module doc)."""
    train, test = base.train, base.test
    if not test:
        return float("nan"), float("nan"), float("nan"), float("nan"), {}
    y_tr, u_tr = stack_y(train)
    y_te, u_te = stack_y(test)
    st_tr = np.array([r.stop_counts for r in train], dtype=float)
    st_te = np.array([r.stop_counts for r in test], dtype=float)

    # baseline: Eq. (5), quadratic map, one group
    yb, lin_base_tr = _map_predict(
        base.basis(train), y_tr, base.basis(test), st_tr, st_te, 4, None, None, None
    )
    groups_tr = groups_te = None
    if spec.heavier_runs:
        groups_tr = np.array([r.run in spec.heavier_runs for r in train], dtype=int)
        groups_te = np.array([r.run in spec.heavier_runs for r in test], dtype=int)
    params: dict = {}
    fm = None
    if spec.extra_mode is not None or spec.heavier_runs:
        fm = fm_lin or fit_linear_extension(
            base, ModelSpec(extra_mode=spec.extra_mode, heavier_runs=spec.heavier_runs)
        )
        params.update(fm.extra)
    if spec.coulomb or spec.cubic:
        # the nonlinear model has no extra mode: with both found, the extra mode is reported
        # but the gain is that of the nonlinear extension (docs/diagnosis.md)
        fmn = fm_nl or fit_nonlinear_extension(base, spec, fm)
        params.update(fmn.extra)
        belts = fmn.belts
        dm = params.get("mass_difference_kg", 0.0)
        fr = tuple(params.get("friction_nm", {"theta2": 0.0, "thetat": 0.0}).values())
        kap = params.get("kappa_per_rad2", 0.0)
        geo_tr = _geoms(base.geometry, train, spec.heavier_runs, dm)
        lin_tr = lin_base_tr.copy()
        lin_tr[:, :4] = _nonlinear_x0(base, train, geo_tr, belts, fr, kap, lin_base_tr)
        lin_e = position_map(st_tr, lin_tr, st_te, spec.tooth_period, groups_tr, groups_te)
        lin_e[:, 4:6] = lin_base_tr[0, 4:6]  # the fixed gains
        ye = simulate_nonlinear(
            _geoms(base.geometry, test, spec.heavier_runs, dm),
            test,
            belts,
            fr,
            kap,
            lin_e[:, :4],
            lin_e[:, 4:] if lin_e.shape[1] > 4 else np.zeros((len(test), 4)),
            base.dt,
        )
    elif fm is not None:
        belts = fm.belts
        n_states = 6 if spec.extra_mode is not None else 4
        b_tr = model_basis(
            fm.theta,
            _linear_model(base.geometry, train, fm.spec),
            y_tr,
            _stack_inputs(u_tr, fm.spec),
            base.dt,
        )
        b_te = model_basis(
            fm.theta, _linear_model(base.geometry, test, fm.spec), y_te, _stack_inputs(u_te, fm.spec), base.dt
        )
        ye, _ = _map_predict(
            b_tr, y_tr, b_te, st_tr, st_te, n_states, spec.tooth_period, groups_tr, groups_te
        )
    else:
        belts = base.belts
        ye, _ = _map_predict(
            base.basis(train), y_tr, base.basis(test), st_tr, st_te, 4, spec.tooth_period, None, None
        )
    if spec.tooth_period:
        params["tooth_period_counts"] = spec.tooth_period
    params.update({"c1": belts.c1, "c2": belts.c2, "k1": belts.k1, "k2": belts.k2})
    err_b = float(np.sqrt(np.mean((y_te - yb) ** 2)))
    err_e = float(np.sqrt(np.mean((y_te - ye) ** 2)))
    fit_b = float(np.mean([fit_percent(y_te[i, :, 1], yb[i, :, 1]) for i in range(len(test))]))
    fit_e = float(np.mean([fit_percent(y_te[i, :, 1], ye[i, :, 1]) for i in range(len(test))]))
    return err_b, fit_b, err_e, fit_e, _rounded(params)


def _rounded(d):
    if isinstance(d, dict):
        return {k: _rounded(v) for k, v in d.items()}
    if isinstance(d, float):
        return float(f"{d:.6g}")
    return d


__all__ = ["EFFECTS", "Diagnosis", "Finding", "diagnose", "responses"]
