"""One modal analysis: FRF, LSCF and ERA order sweeps, stabilization, physical modes, synthesis."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np

from .era import era_sweep
from .frf import FRF, estimate_frf, welch_frf
from .lscf import lscf_sweep
from .poles import PoleSet, lsfd
from .refine import refine, refine_time, time_response
from .stabilization import (
    MAX_DAMPING,
    RULE,
    SelectedMode,
    candidates,
    classify,
    coherent,
    contributing,
    significant,
)

BAND_DB = 20.0  # default band: where the input spectrum is within 20 dB of its peak
MAX_ORDER = 160  # highest model order of the sweeps (LSCF denominator degree, ERA states)


@dataclass(frozen=True)
class Sweep:
    """One method's poles by order, their stabilization marks, and the modes chosen."""

    method: str
    poles: list[PoleSet]
    labels: list[list[str]]
    modes: list[SelectedMode]
    synthesized: np.ndarray  # (outputs, lines) FRF of the chosen modes over the band
    fit_error: float  # ||H1 - synthesized|| / ||H1|| over the band


@dataclass(frozen=True)
class ModalAnalysis:
    """Both sweeps, each with the modes it alone selects, and the combined, refined answer."""

    frf: FRF  # the whole estimate
    band: tuple[float, float]
    band_frf: FRF  # the lines fitted
    lscf: Sweep
    era: Sweep
    modes: list[SelectedMode]  # the answer (see ``analyse``)
    synthesized: np.ndarray  # (outputs, lines) FRF of ``modes`` over the band
    fit_error: float


def input_band(frf: FRF, u: np.ndarray, ts: float, db: float = BAND_DB) -> tuple[float, float]:
    """Lines where the input's power is within ``db`` of its peak (from a Welch spectrum)."""
    from scipy import signal

    n = len(u)
    f, puu = signal.welch(u, fs=1 / ts, nperseg=min(n, max(64, n // 8)))
    inside = f[(puu >= puu.max() * 10 ** (-db / 10)) & (f > 0)]
    lo = max(float(inside.min()), float(frf.frequency[frf.frequency > 0].min()))
    return lo, min(float(inside.max()), float(frf.frequency.max()))


def _orders(n_lines: int, outputs: int, max_order: int) -> list[int]:
    """Even orders 2..top: the LSCF unknowns (n + 1 denominator, (n + 1) x outputs numerator
    coefficients) stay below 60 % of the 2 x lines x outputs real equations."""
    top = min(max_order, int(0.6 * 2 * n_lines * outputs / (outputs + 1)) - 1)
    return list(range(2, max(4, top) + 1, 2))


SUBBAND_RATIO = 3.0  # LSCF: the band is cut into cores fmax/fmin = 3 ...
SUBBAND_GUARD = 1.25  # ... each fitted with 25 % more on either side; a mode belongs to its core
MIN_CORE_LINES = 24  # the first core holds at least this many lines


def subbands(frequency: np.ndarray, band: tuple[float, float]) -> list[tuple[float, float]]:
    """Cores [e_k, e_k+1) covering the band, e_k+1 = 3 e_k, the first one >= MIN_CORE_LINES wide."""
    df = float(np.median(np.diff(frequency))) if len(frequency) > 1 else band[1] - band[0]
    edges = [band[0], max(band[0] * SUBBAND_RATIO, band[0] + MIN_CORE_LINES * df)]
    while edges[-1] < band[1]:
        edges.append(edges[-1] * SUBBAND_RATIO)
    edges[-1] = band[1]
    if len(edges) > 2 and (edges[-1] - edges[-2]) < MIN_CORE_LINES * df:
        del edges[-2]
    return list(zip(edges[:-1], edges[1:], strict=True))


def _lscf_by_subband(
    part: FRF, band: tuple[float, float], max_order: int
) -> tuple[Sweep, list[SelectedMode]]:
    """LSCF on each guarded core of the band; each core keeps the modes inside it. Also the
    reserve (``candidates(reserve=True)``) of every core, for ``complete``."""
    all_poles: list[PoleSet] = []
    all_labels: list[list[str]] = []
    modes: list[SelectedMode] = []
    reserve: list[SelectedMode] = []
    cores = subbands(part.frequency, band)
    for k, (lo, hi) in enumerate(cores):
        fit_lo = band[0] if k == 0 else lo / SUBBAND_GUARD
        fit_hi = band[1] if k == len(cores) - 1 else hi * SUBBAND_GUARD
        sub = part.band(fit_lo, fit_hi)
        if len(sub.frequency) < 8:
            continue
        orders = _orders(len(sub.frequency), sub.outputs, max_order)
        sweep = lscf_sweep(sub.frequency, sub.h1, part.ts, orders)
        labels = classify(sweep)
        found = candidates(sweep, labels, (fit_lo, fit_hi))
        last = k == len(cores) - 1
        modes += [m for m in found if lo <= m.frequency and (m.frequency < hi or last)]
        pool = candidates(sweep, labels, (fit_lo, fit_hi), reserve=True)
        reserve += [m for m in pool if lo <= m.frequency and (m.frequency < hi or last)]
        all_poles += sweep
        all_labels += labels
    modes = contributing(sorted(modes, key=lambda m: m.frequency), part.frequency, part.h1, part.ts)
    modes = significant(coherent(modes, part.frequency, part.coherence, part.averages), part)
    return _finish("LSCF", all_poles, all_labels, modes, part), reserve


def synthesize(modes: list[SelectedMode], frf: FRF) -> tuple[np.ndarray, float]:
    """FRF of the modes (LSFD residues) and its relative error ||H1 - H|| / ||H1|| over ``frf``."""
    fit = lsfd(
        np.array([m.s for m in modes], dtype=complex), frf.frequency, frf.h1, frf.ts, contribution=False
    )
    error = float(np.linalg.norm(frf.h1 - fit.synthesized)) / max(float(np.linalg.norm(frf.h1)), 1e-300)
    return fit.synthesized, error


def synthesize_welch(
    modes: list[SelectedMode], u: np.ndarray, y: np.ndarray, frf: FRF, part: FRF
) -> tuple[np.ndarray, float]:
    """For a Welch FRF: the modes' response to the recorded input (``refine.time_response``, the
    model the modes were refined with), put through the same Welch estimator as the measured H1,
    and its relative error against H1 over ``part``. The Hann window widens a mode narrower than
    one line in the measured H1; the FRF of the modes themselves (``synthesize``) has no such
    smear, so against H1 it would show the window, not the modes. Here like meets like."""
    nperseg = round(1.0 / ((frf.frequency[1] - frf.frequency[0]) * frf.ts))
    model = welch_frf(u, time_response(modes, u, y, frf.ts), frf.ts, nperseg=nperseg)
    synthesized = model.band(float(part.frequency[0]), float(part.frequency[-1])).h1
    error = float(np.linalg.norm(part.h1 - synthesized)) / max(float(np.linalg.norm(part.h1)), 1e-300)
    return synthesized, error


def _finish(
    method: str, sweep: list[PoleSet], labels: list[list[str]], modes: list[SelectedMode], frf: FRF
) -> Sweep:
    synthesized, error = synthesize(modes, frf)
    return Sweep(method, sweep, labels, modes, synthesized, error)


def combine(lscf: list[SelectedMode], era: list[SelectedMode]) -> list[SelectedMode]:
    """LSCF's modes, and ERA's where LSCF has none within the ERA mode's half-power band
    (relative distance max(TOL_FREQUENCY, 2 zeta)): an ERA pole that wide may be a close pair
    LSCF separated."""
    from .stabilization import TOL_FREQUENCY

    both = list(lscf)
    for m in era:
        reach = max(TOL_FREQUENCY, 2 * m.damping_ratio)
        if all(abs(m.frequency - o.frequency) / o.frequency > reach for o in lscf):
            both.append(m)
    return sorted(both, key=lambda m: m.frequency)


def analyse(
    u: np.ndarray,
    y: np.ndarray,
    ts: float,
    band: tuple[float, float] | None = None,
    period: int | None = None,
    nperseg: int | None = None,
    max_order: int = MAX_ORDER,
) -> ModalAnalysis:
    """FRF of every output, LSCF and ERA sweeps over order, and the stable physical modes.

    The answer: each method's modes (rules 1-6 of ``stabilization``), LSCF's kept where both
    found a mode, the union tested again for contribution, refined on the FRF (``refine``) and
    tested once more (rules 4-6).
    """
    with _one_blas_thread():
        return _analyse(u, np.atleast_2d(y), ts, band, period, nperseg, max_order)


def _one_blas_thread() -> contextlib.AbstractContextManager[object]:
    """Small matrices, many of them: BLAS threads only contend (10x slower on a loaded host)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    limits: contextlib.AbstractContextManager[object] = threadpool_limits(1)
    return limits


def _analyse(
    u: np.ndarray,
    y: np.ndarray,
    ts: float,
    band: tuple[float, float] | None,
    period: int | None,
    nperseg: int | None,
    max_order: int,
) -> ModalAnalysis:
    frf = estimate_frf(u, y, ts, period=period, nperseg=nperseg)
    if band is None:
        band = input_band(frf, u, ts)
    part = frf.band(*band)
    if len(part.frequency) < 8:
        raise ValueError(f"only {len(part.frequency)} FRF lines in the band {band[0]:.4g}-{band[1]:.4g}")
    lscf, reserve = _lscf_by_subband(part, band, max_order)
    orders = _orders(len(part.frequency), part.outputs, max_order)
    era_poles = era_sweep(frf, orders, band[1] * 1.1)
    era_labels = classify(era_poles)
    era_modes = contributing(candidates(era_poles, era_labels, band), part.frequency, part.h1, ts)
    era_modes = significant(coherent(era_modes, part.frequency, part.coherence, part.averages), part)
    era = _finish("ERA", era_poles, era_labels, era_modes, part)
    joint = contributing(combine(lscf.modes, era.modes), part.frequency, part.h1, ts)
    if frf.method.startswith("Welch"):
        refined = refine_time(joint, u, y, ts)  # the window biases a Welch FRF's damping
    else:
        # a periodic FRF has no leakage: LSCF's poles stand, ERA's additions are refined
        lscf_poles = {m.s for m in lscf.modes}
        refined = refine(joint, part.frequency, part.h1, ts, free=[m.s not in lscf_poles for m in joint])
    modes = contributing(refined, part.frequency, part.h1, ts)
    modes = significant(coherent(modes, part.frequency, part.coherence, part.averages), part)
    if frf.method.startswith("periodic"):
        modes = polish(complete(modes, reserve, part), part)
    if frf.method.startswith("Welch"):
        synthesized, error = synthesize_welch(modes, u, y, frf, part)
    else:
        synthesized, error = synthesize(modes, part)
    return ModalAnalysis(
        frf=frf,
        band=band,
        band_frf=part,
        lscf=lscf,
        era=era,
        modes=modes,
        synthesized=synthesized,
        fit_error=error,
    )


MAX_ADDED = 4  # complete: at most this many modes added from the reserve


def complete(modes: list[SelectedMode], reserve: list[SelectedMode], part: FRF) -> list[SelectedMode]:
    """Modes the stabilization missed, from the reserve, while the FRF asks for them.

    A heavily damped mode beside a close pair is in the LSCF model at most orders, but its damping
    wanders from order to order by more than TOL_DAMPING, so it is seldom marked stable. Of the
    reserve clusters (stable or frequency-stable poles within TOL_FREQUENCY, persistent, physical,
    farther than TOL_FREQUENCY from every mode) the one whose pole lowers the chi-square of the
    weighted LSFD fit most (rule 6's yardstick, over the fit's misfit) is added, and all the
    added poles are refined together with the selected ones held; repeated while the best drop
    reaches rule 6's threshold, up to MAX_ADDED times. The result passes rules 4-6 again (an
    addition that only stood in for one found later is dropped there). Only for a periodic FRF:
    without leakage the modal model is exact up to the noise the variance states, so a
    significant drop is a mode, not a model error.
    """
    from .stabilization import TOL_FREQUENCY, chi_square, misfit, significance_threshold, weights

    if part.averages < 2 or not reserve:
        return modes
    need = significance_threshold(part)
    weight = weights(part)

    def far(c: SelectedMode, among: list[SelectedMode]) -> bool:
        return all(abs(c.frequency - m.frequency) > TOL_FREQUENCY * m.frequency for m in among)

    pool = [c for c in reserve if far(c, modes)]
    added: list[SelectedMode] = []
    for _ in range(MAX_ADDED):
        pool = [c for c in pool if far(c, added)]
        if not pool:
            break
        base = chi_square(modes + added, part, weight)
        gains = [base - chi_square([*modes, *added, c], part, weight) for c in pool]
        best = int(np.argmax(gains))
        if gains[best] < need * misfit(base, len(modes) + len(added), part):
            break
        trial = [*added, pool.pop(best)]
        refined = refine(
            modes + trial, part.frequency, part.h1, part.ts, free=[False] * len(modes) + [True] * len(trial)
        )
        moved = [m for m in refined if m not in modes]
        physical = all(far(m, modes) and 0 < m.damping_ratio < MAX_DAMPING for m in moved)
        if len(moved) == len(trial) and physical:
            added = moved
    if not added:
        return modes
    joint = sorted(modes + added, key=lambda m: m.frequency)
    joint = contributing(joint, part.frequency, part.h1, part.ts)
    return significant(coherent(joint, part.frequency, part.coherence, part.averages), part)


POLISH_DAMPING = 10.0  # polish: each damping ratio within this factor of its start
POLISH_ROUNDS = 3  # polish: refitted from where it stopped while a pole ends on its bound


def _at_bound(before: SelectedMode, after: SelectedMode) -> bool:
    """A refined pole stopped at (within 1 % of) the frequency or damping bound of ``polish``."""
    from .refine import REFINE_FREQUENCY

    df = abs(math.log(after.frequency / before.frequency)) / math.log(1 + REFINE_FREQUENCY)
    dz = abs(math.log(after.damping_ratio / before.damping_ratio)) / math.log(POLISH_DAMPING)
    return max(df, dz) > 0.99


def polish(modes: list[SelectedMode], part: FRF) -> list[SelectedMode]:
    """Every mode refined together on H1 weighted by 1 / its standard deviation (periodic FRF).

    Until here LSCF's poles stand as its order sweep left them, and the poles ``complete`` adds
    are refined with those held. Where two heavily damped modes overlap (a close pair whose
    half-power bands cover each other) neither estimate is right alone: LSCF may mark one of
    them stable at a damping several times off, with its neighbour absorbing the rest. Fitting
    all poles at once, each line weighted by the FRF's own variance (rule 6's weights: the
    least-squares fit is then the maximum-likelihood one), moves such a pair to the poles the
    data ask for. Each pole stays within REFINE_FREQUENCY of its start and POLISH_DAMPING in
    damping; the result is kept only if the weighted misfit drops; while a pole ends on its bound
    the fit is repeated from there, up to POLISH_ROUNDS fits. The result passes rules 3-6 again.
    Only for a periodic FRF, where the modal model is exact up to that variance.
    """
    from .stabilization import weights

    if part.averages < 2 or not modes:
        return modes
    weight = weights(part)
    moved = modes
    for _ in range(POLISH_ROUNDS):
        start = moved
        moved = refine(start, part.frequency, part.h1, part.ts, weight=weight, damping_factor=POLISH_DAMPING)
        if len(moved) != len(start) or not any(map(_at_bound, start, moved)):
            break
    moved = [m for m in moved if 0 < m.damping_ratio < MAX_DAMPING]
    moved = contributing(moved, part.frequency, part.h1, part.ts)
    return significant(coherent(moved, part.frequency, part.coherence, part.averages), part)


def describe() -> str:
    return RULE
