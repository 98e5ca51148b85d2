"""Stabilization of poles across model orders, and the automatic choice of the physical ones.

Classification of each pole of order n against the poles of the previous order of the sweep
(the marks of the stabilization diagram):

* ``stable``: some previous pole lies within TOL_FREQUENCY in frequency, TOL_DAMPING in damping
  ratio (both relative) and, with two or more outputs, has a mode shape with MAC >= MAC_MIN;
* ``frequency``: only the frequency agrees;
* ``unstable``: neither.

Selection of the physical poles (the stated rule):

1. **Clustering.** The stable poles of all orders are grouped, order by order, into clusters: a pole
   joins the nearest cluster (by its median frequency) within TOL_CLUSTER that has no pole of that
   order yet, else it starts a new cluster. Two modes of a close pair stay apart because both are
   present at the same orders. Two clusters closer than TOL_CLUSTER whose frequencies differ by
   less than MERGE_SIGMA times their combined stated uncertainty are one mode split in two (the
   estimate wandered between orders): the one stable at more orders is kept.
2. **Persistence.** A cluster is a mode candidate when it holds stable poles at
   >= max(MIN_ORDERS, MIN_SHARE x the number of orders in the sweep) orders: noise poles and
   computational poles move when the order changes.
3. **Physical range.** Its median damping ratio lies in (0, MAX_DAMPING) and its median frequency
   inside the band, away from the band edges by EDGE (computational poles gather at the edges).
4. **Contribution.** With all candidates' median poles, residues are fitted to the FRF (LSFD); a
   candidate whose own term is less than MIN_CONTRIBUTION of the synthesized FRF magnitude at its
   frequency (largest over outputs) explains nothing measurable and is rejected as spurious.
5. **Coherence.** When the FRF was averaged (two or more segments or periods), the median
   coherence (best output) over the lines within the mode's half-power band (at least the five
   nearest lines) must reach MIN_COHERENCE: a resonance fitted to noise is not coherent with the
   input.

6. **Significance.** When the FRF was averaged, each line's variance of H1 is known from the
   averaging (``FRF.variance``, smoothed over VARIANCE_LINES neighbouring lines). The modal model
   of all modes (LSFD, each output weighted by 1 / standard deviation) is fitted with and without
   the mode: the drop of chi-square, over the fit's reduced chi-square where that exceeds 1 (the
   misfit, when larger than the stated variance, is the noise to beat), must exceed k times the
   F(k, dof) quantile (an F-test: k = 2 x outputs + 2, the mode's residue parts and pole; dof
   the variance's, ``variance_dof``) at SIGNIFICANCE divided by the number of lines (Bonferroni:
   a pole may be picked anywhere in the band); the least significant mode is dropped first and
   the others tested again. A "mode" that only fits the estimate's own noise
   explains no more than noise does.

Each mode is reported with the median frequency and damping ratio of its cluster, their standard
deviations over the orders it is stable at (the scatter of the estimate with model order: the
uncertainty stated), and the number of those orders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frf import FRF
from .poles import PoleSet, lsfd, lsfd_basis

TOL_FREQUENCY = 0.01
TOL_DAMPING = 0.05
MAC_MIN = 0.95
TOL_CLUSTER = 0.005
MIN_ORDERS = 4
MERGE_SIGMA = 3.0
MIN_SHARE = 0.25
MAX_DAMPING = 0.1
EDGE = 0.02
MIN_CONTRIBUTION = 0.1
MIN_COHERENCE = 0.6
COHERENCE_LINES = 5  # at least the 5 nearest lines: a median of fewer is noise itself
SIGNIFICANCE = 0.01  # rule 6: chance that noise alone passes one mode somewhere in the band
VARIANCE_LINES = 7  # rule 6: the variance of H1 is averaged over this many neighbouring lines

RULE = (
    f"stable pole: frequency within {100 * TOL_FREQUENCY:g} %, damping within "
    f"{100 * TOL_DAMPING:g} % and MAC >= {MAC_MIN:g} (2+ outputs) of a pole of the previous order; "
    f"mode: a cluster (frequency within {100 * TOL_CLUSTER:g} %, one pole per order) of stable "
    f"poles at >= max({MIN_ORDERS}, {100 * MIN_SHARE:g} % of the orders) orders, median damping "
    f"in (0, {MAX_DAMPING:g}), inside the band by {100 * EDGE:g} %, and contributing >= "
    f"{100 * MIN_CONTRIBUTION:g} % of the synthesized FRF at its frequency (LSFD), with median "
    f"coherence >= {MIN_COHERENCE:g} over its half-power band when the FRF was averaged, and "
    f"significant against the FRF's variance (F-test of the chi-square drop, {SIGNIFICANCE:g} over the band)"
)


def mac(a: np.ndarray, b: np.ndarray) -> float:
    """Modal assurance criterion |a^H b|^2 / (|a|^2 |b|^2) of two complex shape vectors."""
    den = float(np.vdot(a, a).real * np.vdot(b, b).real)
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def classify(sweep: list[PoleSet]) -> list[list[str]]:
    """The stabilization mark of each pole of each order (see the module docstring)."""
    labels: list[list[str]] = []
    previous: PoleSet | None = None
    for poles in sweep:
        marks = []
        for i, (f, z) in enumerate(zip(poles.frequency, poles.damping, strict=True)):
            mark = "unstable"
            if previous is not None and len(previous.s):
                df = np.abs(previous.frequency - f) / f
                close = df < TOL_FREQUENCY
                if close.any():
                    mark = "frequency"
                    dz = np.abs(previous.damping - z) / max(z, 1e-12)
                    for j in np.flatnonzero(close & (dz < TOL_DAMPING)):
                        if (
                            poles.shape.shape[0] < 2
                            or mac(poles.shape[:, i], previous.shape[:, j]) >= MAC_MIN
                        ):
                            mark = "stable"
                            break
            marks.append(mark)
        labels.append(marks)
        previous = poles
    return labels


@dataclass(frozen=True)
class SelectedMode:
    """A physical mode chosen from the stabilization diagram."""

    frequency: float  # Hz (cycles/sample when ts = 1)
    damping_ratio: float
    frequency_std: float
    damping_std: float
    orders_stable: int
    orders: tuple[int, ...]
    s: complex  # the pole, rad/s

    def as_json(self) -> dict[str, float | int]:
        return {
            "frequency": self.frequency,
            "damping_ratio": self.damping_ratio,
            "frequency_std": self.frequency_std,
            "damping_std": self.damping_std,
            "orders_stable": self.orders_stable,
        }


@dataclass
class _Cluster:
    frequency: list[float]
    damping: list[float]
    orders: list[int]
    middle: float = 0.0

    def centre(self) -> float:
        return self.middle

    def add(self, f: float, z: float, order: int) -> None:
        self.frequency.append(f)
        self.damping.append(z)
        self.orders.append(order)
        self.middle = float(np.median(self.frequency))


def _clusters(
    sweep: list[PoleSet], labels: list[list[str]], kinds: tuple[str, ...], tol: float
) -> list[_Cluster]:
    clusters: list[_Cluster] = []
    for poles, marks in zip(sweep, labels, strict=True):
        stable = [i for i, m in enumerate(marks) if m in kinds]
        pairs = []
        for i in stable:
            f = float(poles.frequency[i])
            for c_index, c in enumerate(clusters):
                d = abs(c.centre() - f) / f
                if d < tol:
                    pairs.append((d, i, c_index))
        pairs.sort()
        used_pole: set[int] = set()
        used_cluster: set[int] = set()
        for _, i, c_index in pairs:
            if i in used_pole or c_index in used_cluster:
                continue
            clusters[c_index].add(float(poles.frequency[i]), float(poles.damping[i]), poles.order)
            used_pole.add(i)
            used_cluster.add(c_index)
        for i in stable:
            if i not in used_pole:
                c = _Cluster([], [], [])
                c.add(float(poles.frequency[i]), float(poles.damping[i]), poles.order)
                clusters.append(c)
    return clusters


def _std(values: list[float]) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def candidates(
    sweep: list[PoleSet], labels: list[list[str]], band: tuple[float, float], reserve: bool = False
) -> list[SelectedMode]:
    """Rules 1-3: persistent clusters of stable poles with a physical damping, inside the band.

    ``reserve``: the same rules on the stable and frequency-stable poles, clustered within
    TOL_FREQUENCY (the pool ``engine.complete`` draws missed modes from; heavily damped poles
    wander in damping from order to order more than TOL_DAMPING)."""
    need = max(MIN_ORDERS, math.ceil(MIN_SHARE * len(sweep)))
    lo, hi = band[0] * (1 + EDGE), band[1] * (1 - EDGE)
    found = []
    kinds, tol = (("stable", "frequency"), TOL_FREQUENCY) if reserve else (("stable",), TOL_CLUSTER)
    for c in _clusters(sweep, labels, kinds, tol):
        f, z = float(np.median(c.frequency)), float(np.median(c.damping))
        if len(c.orders) >= need and 0 < z < MAX_DAMPING and lo <= f <= hi:
            found.append(
                SelectedMode(
                    frequency=f,
                    damping_ratio=z,
                    frequency_std=_std(c.frequency),
                    damping_std=_std(c.damping),
                    orders_stable=len(c.orders),
                    orders=tuple(c.orders),
                    s=pole(f, z),
                )
            )
    return sorted(found if reserve else distinct(found), key=lambda m: m.frequency)


def distinct(modes: list[SelectedMode]) -> list[SelectedMode]:
    """Rule 1, the split: of candidates closer than TOL_CLUSTER and within MERGE_SIGMA combined
    standard deviations of each other, only the one stable at the most orders."""
    kept: list[SelectedMode] = []
    for m in sorted(modes, key=lambda m: (-m.orders_stable, m.frequency)):
        if not any(
            abs(m.frequency - k.frequency) < TOL_CLUSTER * k.frequency
            and abs(m.frequency - k.frequency) < MERGE_SIGMA * math.hypot(m.frequency_std, k.frequency_std)
            for k in kept
        ):
            kept.append(m)
    return kept


def pole(frequency: float, damping: float) -> complex:
    """s = -zeta w + i w sqrt(1 - zeta^2), w = 2 pi f."""
    w = 2 * np.pi * frequency
    return complex(-damping * w, w * math.sqrt(max(0.0, 1 - damping * damping)))


def contributing(
    modes: list[SelectedMode], frequency: np.ndarray, h: np.ndarray, ts: float
) -> list[SelectedMode]:
    """Rule 4: the modes whose own LSFD term reaches MIN_CONTRIBUTION of the FRF at their frequency."""
    if not modes:
        return []
    fit = lsfd(np.array([m.s for m in modes]), frequency, np.atleast_2d(h), ts)
    return [m for m, share in zip(modes, fit.contribution, strict=True) if share >= MIN_CONTRIBUTION]


def select_modes(
    sweep: list[PoleSet],
    labels: list[list[str]],
    band: tuple[float, float],
    frequency: np.ndarray,
    h: np.ndarray,
    ts: float,
) -> list[SelectedMode]:
    """The physical modes of one sweep by rules 1-4; sorted by frequency."""
    return contributing(candidates(sweep, labels, band), frequency, h, ts)


def coherent(
    modes: list[SelectedMode], frequency: np.ndarray, coherence: np.ndarray, averages: int
) -> list[SelectedMode]:
    """Rule 5 (see the module docstring); every mode passes when the FRF was not averaged."""
    if averages < 2 or not modes:
        return list(modes)
    coherence = np.atleast_2d(coherence)
    kept = []
    for m in modes:
        near = np.abs(frequency - m.frequency) <= m.damping_ratio * m.frequency
        if near.sum() < COHERENCE_LINES:
            near = np.zeros(len(frequency), dtype=bool)
            near[np.argsort(np.abs(frequency - m.frequency))[:COHERENCE_LINES]] = True
        if float(np.max(np.median(coherence[:, near], axis=1))) >= MIN_COHERENCE:
            kept.append(m)
    return kept


def _weighted_chi2(
    s: np.ndarray, frequency: np.ndarray, h: np.ndarray, weight: np.ndarray, ts: float
) -> float:
    """Chi-square of the LSFD fit of poles ``s`` to every output, each line weighted (1 / std)."""
    basis = lsfd_basis(s, frequency, ts)
    total = 0.0
    for ho, wo in zip(h, weight, strict=True):
        a = basis * wo[:, None]
        a = np.vstack([a.real, a.imag])
        b = np.concatenate([(ho * wo).real, (ho * wo).imag])
        coef, *_ = np.linalg.lstsq(a, b, rcond=None)
        total += float(np.sum((a @ coef - b) ** 2))
    return total


def weights(frf: FRF) -> np.ndarray:
    """1 / standard deviation of the real and imaginary parts of H1 (each var / 2), the variance
    averaged over VARIANCE_LINES neighbouring lines."""
    var = np.atleast_2d(frf.variance())
    kernel = np.ones(VARIANCE_LINES) / VARIANCE_LINES
    half = VARIANCE_LINES // 2
    smooth = np.array([np.convolve(np.pad(v, half, mode="edge"), kernel, "valid") for v in var])
    floor = 1e-12 * np.mean(np.abs(np.atleast_2d(frf.h1)) ** 2, axis=1, keepdims=True)
    return np.asarray(np.sqrt(2.0 / np.maximum(smooth, np.maximum(floor, 1e-300))))


def chi_square(modes: list[SelectedMode], frf: FRF, weight: np.ndarray | None = None) -> float:
    """Chi-square of the weighted LSFD fit of the modes to H1 (rule 6's yardstick)."""
    weight = weights(frf) if weight is None else weight
    s = np.array([m.s for m in modes], dtype=complex)
    return _weighted_chi2(s, frf.frequency, np.atleast_2d(frf.h1), weight, frf.ts)


HANN_LINES = 1.8  # Welch (Hann): the variance of a mean of 7 adjacent lines' powers is 1.8 x
# that of 7 independent ones (adjacent-line power correlation 4/9, next 1/36)


def variance_dof(frf: FRF) -> float:
    """Degrees of freedom of the smoothed variance: 2 (averages - 1) per line, VARIANCE_LINES
    lines (independent for a periodic FRF; Hann-correlated, so HANN_LINES fewer, for Welch)."""
    lines = VARIANCE_LINES / (HANN_LINES if frf.method.startswith("Welch") else 1.0)
    return 2.0 * max(frf.averages - 1, 1) * lines


def significance_threshold(frf: FRF) -> float:
    """Rule 6: the chi-square drop one mode must bring. Its k = 2 x outputs + 2 parameters
    against a variance estimated on ``variance_dof`` degrees of freedom: k F(k, dof), at
    SIGNIFICANCE over the lines (with 3 averages the F tail is far heavier than chi-square's)."""
    from scipy import stats

    k = 2 * frf.outputs + 2
    return float(k * stats.f.isf(SIGNIFICANCE / len(frf.frequency), k, variance_dof(frf)))


def misfit(chi2: float, modes: int, frf: FRF) -> float:
    """The reduced chi-square of a fit with ``modes`` modes, at least 1: where the model misses
    more than the stated variance (leakage, a missed mode), the misfit is the noise to beat."""
    dof = 2 * frf.outputs * (len(frf.frequency) - 2 * modes - 2)
    return max(1.0, chi2 / max(dof, 1))


def chi2_drops(modes: list[SelectedMode], frf: FRF) -> np.ndarray:
    """Rule 6's statistic: the chi-square drop each mode brings to the weighted LSFD fit, over
    the fit's ``misfit`` (an F-test's scaling)."""
    weight = weights(frf)
    full = chi_square(modes, frf, weight)
    scale = misfit(full, len(modes), frf)
    return np.array(
        [(chi_square(modes[:r] + modes[r + 1 :], frf, weight) - full) / scale for r in range(len(modes))]
    )


def significant(modes: list[SelectedMode], frf: FRF) -> list[SelectedMode]:
    """Rule 6 (see the module docstring); every mode passes when the FRF was not averaged."""
    if frf.averages < 2 or not modes:
        return list(modes)
    need = significance_threshold(frf)
    kept = list(modes)
    while kept:  # backward elimination: the least significant first, then the rest again
        drops = chi2_drops(kept, frf)
        worst = int(np.argmin(drops))
        if drops[worst] >= need:
            break
        del kept[worst]
    return kept
