"""Screening statistics of a diagnosis: one per effect of the spec's vocabulary (Sec. 4 of the paper).

A screening statistic nominates an effect for the model comparison (``gain``); it never decides
it. Each returns a ``Statistic`` with its value, unit, p-value and null distribution, an effect
size, and the data of the effect's own report figure.

* ``payload_change`` -- each run's own modal frequencies (ESPRIT on the run alone) against the
  baseline model's at that run's phi; two clusters (best split of the sorted shifts) with a
  between-group share of the variance above what one Gaussian cluster gives (Monte-Carlo null).
  The groups found here are the extension's groups (the held-out runs are labelled from their
  own frequencies, not from the dynamics fit).
* ``tooth_engagement`` -- each run's fitted initial state against the stop position: a sinusoid
  of common period beyond a quadratic trend, scanned over periods (the spectrum over position of
  Fig. 8), significance by permuting the runs, effect size the sinusoid's share of the detrended
  variance; its period (from the training runs only) is what the extension uses.
* ``coulomb_friction`` -- per run and mode, the amplitude of the free part in consecutive
  segments; an exponential decay is a straight line in log amplitude, dry friction's linear
  decay bends it down. Statistic: the sag of log amplitude below its straight line at mid-decay
  (neper), t statistic over decays.
* ``cubic_stiffness`` -- per segment, the frequency of the first mode against the squared
  amplitude: k (1 + kappa q^2) shifts the frequency by (3/8) kappa A^2. Pooled slope, t statistic.
* ``extra_mode`` -- the averaged spectrum of the baseline residuals; a peak away from Eq. (5)'s
  two modes against the local median, with a chi-square null for the averaged periodogram,
  Bonferroni over the frequencies searched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal, stats

from sim_backend.analysis.diagnosis.results import Statistic
from sim_backend.analysis.identify import (
    DecayRun,
    Identification,
    esprit_poles,
    modes_of_poles,
    predict,
    solve_x0,
    stack_y,
)
from sim_backend.physics.arm import ArmGeometry, BeltParams, state_space

# --- nomination thresholds (a nominated effect still has to win the held-out comparison) ---
NOMINATE_P = 0.05
PERMUTATIONS = 499
TOOTH_MIN_SHARE = 0.2  # the sinusoid explains >= 20 % of the detrended run-to-run variation
TOOTH_MIN_CYCLES = 2.0  # periods searched: at least two cycles in the sweep ...
TOOTH_MIN_STEPS = 3.0  # ... and at least three stop positions per cycle
PAYLOAD_MIN_SHIFT = 0.003  # groups' mode-1 frequencies differ by >= 0.3 %
PAYLOAD_MIN_SHARE = 0.8  # between-group share of the variance of the frequency shifts
EXTRA_MIN_DAMPING = 1e-3  # a resonance decays; a sustained (driven) oscillation is not a mode
BAND_EXCLUDE = 0.06  # +-6 % around Eq. (5)'s modes (the extension comparison judges the rest)
EXTRA_BAND_HZ = 2.5  # ... and at least +-2.5 Hz (the Hann main lobe of a 1 s record is +-2 Hz)
SEGMENTS = 16
SEGMENT_FLOOR = 0.08  # segments below 8 % of the run's first amplitude are left out: there the
#                       free decay is lost in what drives the arm at rest (motor dither, noise)
MIN_SEGMENTS = 5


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


def segment_modes(
    free: np.ndarray, dt: float, segments: int = SEGMENTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


@dataclass
class ToothScan:
    """The period scan of the arrival coefficients: what ``check_tooth`` and ``best_period`` share.

    ``trend`` (runs, t) is the quadratic in stop position (with payload groups, plus each group's
    level and slope), ``qt`` its orthonormal basis, ``resid`` the standardized coefficients less
    the trend, ``bases`` (freqs, runs, 2 or 4) the sinusoids orthogonal to the trend and ``share``
    the share of ``resid`` each explains."""

    stops: np.ndarray
    basis_group: np.ndarray | None  # the groups of the sinusoid bases (None: one for all runs)
    trend: np.ndarray
    qt: np.ndarray
    resid: np.ndarray
    freqs: np.ndarray
    bases: np.ndarray
    share: np.ndarray

    def best_period(self) -> float:
        """The period of the largest share, refined between the grid's neighbours (least squares)."""
        best = int(np.argmax(self.share))
        return 1.0 / _refine_frequency(self.stops, self.resid, self.qt, self.freqs, best, self.basis_group)


def tooth_scan(
    stops: np.ndarray, lin: np.ndarray, group: np.ndarray | None = None, shared: bool = False
) -> ToothScan | None:
    """The share of the detrended, standardized ``lin`` (runs, k) that a sinusoid in stop position
    explains, over the periods searched (None if the sweep is too short to search any).

    With payload groups the trend has each group's level and slope and the sinusoid is each
    group's own; with ``shared`` (the groups' states in one frame: ``gain.completion_states``) the
    trend has each group's level only and one sinusoid serves both groups (the map of
    ``gain.position_map(shared=True)``)."""
    n = stops.size
    span = float(np.ptp(stops)) if n else 0.0
    if span <= 0:
        return None
    step = float(np.median(np.diff(np.unique(stops))))
    if group is not None and shared:  # one scale per coefficient for both groups, as one sinusoid
        dev = lin - _group_means(lin, group)
        sd = np.sqrt(np.mean(dev**2, axis=0))
        feats = dev / np.where(sd > 0, sd, 1.0)
    elif group is not None:  # standardize within each group: the groups' arrival states differ
        feats = np.zeros_like(lin)
        for g in (group, ~group):
            if g.sum() > 1:
                feats[g] = _standardize(lin[g])
    else:
        feats = _standardize(lin)
    freqs = np.arange(TOOTH_MIN_CYCLES / span, 1.0 / (TOOTH_MIN_STEPS * step), 1.0 / (8 * span))
    if freqs.size < 2:
        return None
    x = (stops - stops.mean()) / span
    cols = [np.ones(n), x, x * x]
    if group is not None:
        gf = group.astype(float)
        cols += [gf] if shared else [gf, gf * x]  # per-group level (and slope), shared curvature
    trend = np.column_stack(cols)
    qt, _ = np.linalg.qr(trend)
    resid = feats - qt @ (qt.T @ feats)
    basis_group = None if shared else group
    bases = _sinusoid_bases(stops, freqs, qt, basis_group)
    share = _share(bases, resid[None])[0]
    return ToothScan(stops, basis_group, trend, qt, resid, freqs, bases, share)


def check_tooth(
    views: RunViews,
    rng: np.random.Generator,
    heavier: frozenset[int] | None = None,
    use: np.ndarray | None = None,
) -> Statistic:
    """Periodicity of each run's arrival coefficients in stop position (Figs. 7, 8); with payload
    groups the trend is fitted per group. ``use`` selects the runs looked at (the training runs
    when the period feeds the extension)."""
    sel_runs = np.ones(len(views.runs), dtype=bool) if use is None else use
    runs = [r for r, s in zip(views.runs, sel_runs, strict=True) if s]
    lin = views.lin[sel_runs][:, :4]
    stops = np.array([r.stop_counts for r in runs], dtype=float)
    n = stops.size
    name = "share of the detrended variation of the arrival state explained by a sinusoid in stop position"
    null = f"largest share over the periods searched in {PERMUTATIONS} random orders of the runs"
    span = float(np.ptp(stops)) if n else 0.0
    if n < 12 or span <= 0:
        return Statistic(
            "tooth_engagement", name, float("nan"), "1", 1.0, null, 0.0, "", False, note="fewer than 12 runs"
        )
    group = np.array([r.run in heavier for r in runs]) if heavier else None
    scan = tooth_scan(stops, lin, group)
    if scan is None:
        return Statistic(
            "tooth_engagement", name, float("nan"), "1", 1.0, null, 0.0, "", False, note="sweep too short"
        )
    share, resid, best = scan.share, scan.resid, int(np.argmax(scan.share))
    perms = np.stack([resid[_permutation(rng, group, n)] for _ in range(PERMUTATIONS)])
    null_max = _share(scan.bases, perms).max(axis=1)
    p = float((1 + np.sum(null_max >= share[best])) / (PERMUTATIONS + 1))
    period = scan.best_period()
    amp_pp = np.ptp(views.y[sel_runs][:, :, 1], axis=1)
    modulation = _sinusoid_fit(stops, amp_pp, scan.trend, period)
    plot = {
        "stops": stops,
        "amp_pp": amp_pp,
        "trend": scan.trend,
        "periods": 1.0 / scan.freqs,
        "share": share,
        "null_99": float(np.quantile(null_max, 0.99)),
        "period": period,
    }
    nominated = p <= NOMINATE_P and share[best] >= TOOTH_MIN_SHARE
    return Statistic(
        "tooth_engagement",
        name,
        float(share[best]),
        "1 (share of variance)",
        p,
        null,
        float(modulation),
        "peak-to-peak amplitude modulation (relative)",
        bool(nominated),
        {"period_counts": float(period), "null_share_99": float(np.quantile(null_max, 0.99))},
        plot=plot,
    )


def run_frequency_shifts(base: Identification, views: RunViews) -> np.ndarray:
    """Each run's own mode-1 frequency relative to the baseline model's at its phi (nan if unseen)."""
    shifts = []
    for i, run in enumerate(views.runs):
        # the raw record, not the free part: the baseline's input-driven part is fitted with the
        # wrong (mixed) inertia when there are groups, and would pull the estimate
        ms = modes_of_poles(esprit_poles([views.y[i, :, 0], views.y[i, :, 1]], 4, views.dt))
        model = _model_modes(base.geometry, base.belts, run.phi_rad)
        shifts.append(ms[0].frequency_hz / model[0] - 1 if ms else np.nan)
    return np.asarray(shifts)


def check_payload(base: Identification, views: RunViews, rng: np.random.Generator) -> Statistic:
    """Two groups of runs in their own mode-1 frequency (relative to the model at their phi)."""
    d = run_frequency_shifts(base, views)
    ok = np.isfinite(d)
    name = "between-group share of the variance of the runs' mode-1 frequency shifts (best two-group split)"
    null = f"the same share for {PERMUTATIONS} draws of one Gaussian group of as many runs"
    if ok.sum() < 6:
        return Statistic(
            "payload_change",
            name,
            float("nan"),
            "1",
            1.0,
            null,
            0.0,
            "",
            False,
            note="too few runs with two modes",
        )
    share, _, groups = _best_split(d[ok])
    n = int(ok.sum())
    nulls = _best_split_shares(rng.standard_normal((PERMUTATIONS, n)))
    p = float((1 + np.sum(nulls >= share)) / (PERMUTATIONS + 1))
    idx = np.flatnonzero(ok)
    lo_group = [views.runs[i].run for i in idx[groups == 0]]
    hi_group = [views.runs[i].run for i in idx[groups == 1]]
    diff = float(np.mean(d[ok][groups == 1]) - np.mean(d[ok][groups == 0])) if lo_group and hi_group else 0.0
    nominated = (
        p <= NOMINATE_P
        and share >= PAYLOAD_MIN_SHARE
        and diff >= PAYLOAD_MIN_SHIFT
        and min(len(lo_group), len(hi_group)) >= 2
    )
    return Statistic(
        "payload_change",
        name,
        float(share),
        "1 (share of variance)",
        p,
        null,
        diff,
        "mode-1 frequency difference between the groups (relative)",
        bool(nominated),
        {
            "heavier_runs": tuple(lo_group),
            "lighter_runs": tuple(hi_group),
            "null_share_99": float(np.quantile(nulls, 0.99)),
        },
        plot={"stops": np.array([r.stop_counts for r in views.runs]), "shift": d, "groups": groups, "ok": ok},
    )


def peak_envelopes(
    free: np.ndarray, dt: float, f1_hz: float, floor: float
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(run index, t, amplitude) of each run's half-cycle peaks of |theta2| until they first fall
    below ``floor`` (rad): the decay envelope with a point every half period."""
    out = []
    dist = max(1, int(0.35 / (f1_hz * dt)))
    hi = min(1.25 * f1_hz, 0.45 / dt)
    sos = signal.butter(2, [0.6 * f1_hz, hi], btype="bandpass", fs=1.0 / dt, output="sos")
    for i in range(free.shape[0]):
        # mode 1 alone: the two modes beat, and their sum has irregular peaks
        y = np.abs(signal.sosfiltfilt(sos, free[i, :, 0]))
        pk, _ = signal.find_peaks(y, distance=dist)
        if pk.size == 0:
            continue
        a = y[pk]
        below = np.flatnonzero(a < max(floor, SEGMENT_FLOOR * a[0]))
        stop = int(below[0]) if below.size else a.size
        if stop >= MIN_SEGMENTS:
            out.append((i, pk[:stop] * dt, a[:stop]))
    return out


def check_coulomb(views: RunViews, f1_hz: float, noise_rad: float) -> Statistic:
    """Sag of the log decay envelopes below a straight line (linear against exponential decay)."""
    name = "sag of log peak amplitude below its straight-line (exponential) fit at mid-decay, mean over runs"
    null = "Student t over the runs (one-sided: dry friction makes the sag positive)"
    free = views.free[views.is_train] if views.is_train.sum() >= 6 else views.free
    sags: list[float] = []
    fits: list[tuple[int, np.ndarray, np.ndarray, float, float, float]] = []
    for i, tt, a in peak_envelopes(free, views.dt, f1_hz, 5 * noise_rad):
        x = (tt - tt[0]) / max(tt[-1] - tt[0], 1e-9) - 0.5
        c2, _, _ = np.polyfit(x, np.log(a), 2)
        sags.append(float(-c2 / 4.0))  # log-amplitude at mid-decay below the chord, neper
        a0, sig, dry = envelope_fit(tt - tt[0], a)
        fits.append((i, tt, a, a0, sig, dry))
    if len(sags) < 4:
        return Statistic(
            "coulomb_friction",
            name,
            float("nan"),
            "Np",
            1.0,
            null,
            0.0,
            "",
            True,
            note="too few decays; nominated by default",
        )
    sh = np.asarray(sags)
    mean = float(np.mean(sh))
    se = float(np.std(sh, ddof=1) / math.sqrt(sh.size))
    tstat = mean / se if se > 0 else 0.0
    p = float(stats.t.sf(tstat, sh.size - 1))
    # the dry part's share of the initial decay rate: s d / (s (A0 + d)), in [0, 1] for d >= 0
    dry_share = np.array([f[5] / max(f[3] + f[5], 1e-30) for f in fits])
    return Statistic(
        "coulomb_friction",
        name,
        mean,
        "Np",
        p,
        null,
        float(np.clip(np.median(dry_share), -1, 1)),
        "median dry share d / (A0 + d) of the initial decay rate, envelopes (A0 + d) exp(-s t) - d",
        True,  # the model comparison decides; the envelope statistic is weak at real strengths
        {"t": tstat, "decays": int(sh.size)},
        note="nominated whatever its value: at a few % of the spring torque the envelope sag is small",
        plot={"fits": fits},
    )


def check_cubic(seg: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Statistic:
    """Mode-1 frequency against squared amplitude, pooled over runs with each run centred."""
    _, f1, amp = seg
    name = "slope of the relative mode-1 frequency against the squared mode-1 amplitude, pooled over runs"
    null = "Student t of the pooled regression slope (two-sided)"
    xs, ys = [], []
    for i in range(f1.shape[0]):
        ok = np.isfinite(f1[i]) & np.isfinite(amp[i, :, 0]) & (amp[i, :, 0] > SEGMENT_FLOOR * amp[i, 0, 0])
        if ok.sum() < MIN_SEGMENTS:
            continue
        f = f1[i, ok] / np.mean(f1[i, ok]) - 1
        a2 = amp[i, ok, 0] ** 2
        xs.append(a2 - a2.mean())
        ys.append(f - f.mean())
    if len(xs) < 4:
        return Statistic(
            "cubic_stiffness",
            name,
            float("nan"),
            "1/rad^2",
            1.0,
            null,
            0.0,
            "",
            True,
            note="too few runs; nominated by default",
        )
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    slope = float(np.sum(x * y) / np.sum(x * x))
    res = y - slope * x
    dof = max(1, x.size - 1 - len(xs))
    se = math.sqrt(np.sum(res**2) / dof / np.sum(x * x))
    tstat = slope / se if se > 0 else 0.0
    p = float(2 * stats.t.sf(abs(tstat), dof))
    shift = float(slope * np.nanmax(amp[:, 0, 0]) ** 2)
    return Statistic(
        "cubic_stiffness",
        name,
        slope,
        "1/rad^2",
        p,
        null,
        shift,
        "relative frequency change over the amplitude range",
        True,  # the model comparison decides
        {"kappa_per_rad2": slope * 8.0 / 3.0, "t": tstat},
        note="nominated whatever its value; the held-out comparison decides",
        plot={"x": x, "y": y, "slope": slope},
    )


def check_extra_mode(views: RunViews, exclude_hz: Sequence[float]) -> Statistic:
    """A peak in the averaged residual spectrum away from Eq. (5)'s modes."""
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
    name = "peak / local median of the averaged periodogram of the baseline residuals"
    null = f"chi2(2K)/2K for K = {k_avg} averaged spectra of noise, Bonferroni over the bins searched"
    if not allowed.any():
        return Statistic(
            "extra_mode", name, float("nan"), "1", 1.0, null, 0.0, "", False, note="no band to search"
        )
    med = np.array([np.median(p_avg[max(0, i - 40) : i + 41]) for i in range(f.size)])
    ratio = np.where(allowed, p_avg / np.maximum(med, 1e-300), 0.0)
    i = int(np.argmax(ratio))
    bins = int(allowed.sum())
    p = float(min(1.0, bins * stats.chi2.sf(2 * k_avg * ratio[i], 2 * k_avg)))
    band = np.abs(f - f[i]) <= 3 * (1.0 / (n * views.dt))
    share = float(np.sum(p_avg[band]) / np.sum(p_avg[f >= 1.0]))
    zeta = _peak_damping(r, views.dt, float(f[i]))
    # Nominated on the p value alone: the held-out comparison decides. (A floor of 6 on the
    # ratio kept a 66.5 Hz mode of this simulator's set seed 3885670062 at 0.002 mm from being
    # compared at all -- ratio 5.63, p = 1.9e-80; compared, it is found at 66.519 Hz against a
    # true 66.516, p = 2.3e-8. On clean sets the p value alone does not nominate: 0.33-1.0 on
    # three independent and one simulator set.)
    nominated = p <= NOMINATE_P
    return Statistic(
        "extra_mode",
        name,
        float(ratio[i]),
        "1 (power ratio)",
        p,
        null,
        share,
        "share of the residual energy within +-3 bins of the peak",
        bool(nominated),
        {"frequency_hz": float(f[i]), "damping_ratio": float(max(zeta, 0.005))},
        plot={"f": f, "p": p_avg, "med": med, "peak": float(f[i]), "exclude": list(exclude_hz)},
    )


def model_modes(geom: ArmGeometry, belts: BeltParams, phi: float) -> list[float]:
    return _model_modes(geom, belts, phi)


def _group_means(a: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Each row replaced by the mean of its group's rows."""
    out = np.empty_like(a)
    for g in (group, ~group):
        if g.any():
            out[g] = a[g].mean(axis=0)
    return out


def _standardize(a: np.ndarray) -> np.ndarray:
    sd = a.std(axis=0)
    sd[sd == 0] = 1.0
    return np.asarray((a - a.mean(axis=0)) / sd)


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
    """Mean over features of the variance share projected on q: resid (m, n, j) -> (m, freqs).

    q is (freqs, n, k): the projection of every permutation on every basis is one BLAS product."""
    proj = np.tensordot(resid, q, axes=([1], [1]))  # (m, j, f, k)
    num = np.sum(proj**2, axis=3).transpose(0, 2, 1)  # (m, f, j)
    den = np.sum(resid**2, axis=1)[:, None, :]
    den[den == 0] = 1.0
    return np.asarray(np.mean(num / den, axis=2))


def _permutation(rng: np.random.Generator, group: np.ndarray | None, n: int) -> np.ndarray:
    """A random order of the runs (within each group when there are groups)."""
    if group is None:
        return rng.permutation(n)
    idx = np.arange(n)
    for sel in (group, ~group):
        where = np.flatnonzero(sel)
        idx[where] = rng.permutation(where)
    return idx


def _refine_frequency(
    stops: np.ndarray,
    resid: np.ndarray,
    qt: np.ndarray,
    freqs: np.ndarray,
    best: int,
    group: np.ndarray | None = None,
) -> float:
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


def _sinusoid_fit(stops: np.ndarray, values: np.ndarray, trend: np.ndarray, period: float) -> float:
    """Relative amplitude of the sinusoid of ``period`` in ``values`` beyond the trend."""
    ph = 2 * math.pi * (stops - stops.mean()) / period
    g = np.column_stack([trend, np.cos(ph), np.sin(ph)])
    coef, *_ = np.linalg.lstsq(g, values, rcond=None)
    return float(math.hypot(coef[-2], coef[-1]) / max(abs(values.mean()), 1e-30))


def _split_ratios(x: np.ndarray) -> np.ndarray:
    """Between-group share of the variance for every cut of each row's sorted values: x (m, n) ->
    (m, n - 1), cut k putting the k smallest values in the first group (cumulative sums: every
    cut of every row at once). A row without variance has share 0 at every cut."""
    n = x.shape[1]
    order = np.sort(x, axis=1)
    mean = order.mean(axis=1, keepdims=True)
    total = np.sum((x - mean) ** 2, axis=1, keepdims=True)
    k = np.arange(1, n, dtype=float)
    head = np.cumsum(order, axis=1)[:, :-1]
    tail = order.sum(axis=1, keepdims=True) - head
    between = k * (head / k - mean) ** 2 + (n - k) * (tail / (n - k) - mean) ** 2
    return np.divide(between, total, out=np.zeros_like(between), where=total > 0)


def _best_split(d: np.ndarray) -> tuple[float, float, np.ndarray]:
    """1-D two-means by the best cut of the sorted values: (between share, cut, labels)."""
    order = np.sort(d)
    if d.size < 2 or np.sum((d - d.mean()) ** 2) == 0:
        return 0.0, float(d[0]), np.zeros(d.size, dtype=int)
    ratios = _split_ratios(d[None, :])[0]
    k = int(np.argmax(ratios)) + 1
    cut = 0.5 * (order[k - 1] + order[k])
    return float(ratios[k - 1]), float(cut), (d > cut).astype(int)


def _best_split_shares(x: np.ndarray) -> np.ndarray:
    """The between share of the best cut of each row of x (m, n): the null distribution at once."""
    return np.asarray(_split_ratios(x).max(axis=1)) if x.shape[1] > 1 else np.zeros(x.shape[0])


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

    def model(tt: np.ndarray, p: float, sig: float, d: float) -> np.ndarray:
        return p * np.exp(-sig * tt) - d

    try:
        (p, sig, d), _ = optimize.curve_fit(model, t, a, p0=[math.exp(icpt), sigma0, 0.0], maxfev=2000)
    except (RuntimeError, ValueError):
        return float(math.exp(icpt)), float(sigma0), 0.0
    return float(p - d), float(sig), float(d)


def _peak_damping(r: np.ndarray, dt: float, f0: float) -> float:
    """Damping ratio of the residual's mode nearest ``f0`` (ESPRIT on band-passed residuals)."""
    lo, hi = 0.7 * f0, min(1.3 * f0, 0.45 / dt)
    sos = signal.butter(4, [lo, hi], btype="bandpass", fs=1.0 / dt, output="sos")
    sig = [signal.sosfiltfilt(sos, r[i, :, j]) for i in range(r.shape[0]) for j in range(2)]
    ms = modes_of_poles(esprit_poles(sig, 2, dt, window=max(20, int(2.0 / (f0 * dt)))))
    if not ms:
        return 0.02
    return float(min(ms, key=lambda m: abs(m.frequency_hz - f0)).damping_ratio)


def best_period(
    stops: np.ndarray, lin: np.ndarray, group: np.ndarray | None = None, shared: bool = False
) -> float | None:
    """The period (counts) of the sinusoid in stop position that best explains the detrended,
    standardized arrival coefficients ``lin`` (runs, k): the scan of ``check_tooth`` without its
    permutation null (used inside the leave-one-out comparison; ``shared``: ``tooth_scan``)."""
    if stops.size < 8:
        return None
    scan = tooth_scan(stops, lin, group, shared)
    return None if scan is None else scan.best_period()
