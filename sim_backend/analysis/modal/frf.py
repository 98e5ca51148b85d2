"""Frequency response functions from input/output records: H1, H2 and coherence.

Two estimators, one result type:

* **Welch** (random or swept excitation): segments of ``nperseg`` samples, a Hann window, 50 %
  overlap, the cross and auto spectra averaged over segments (``scipy.signal.csd`` / ``welch``).
* **Periodic** (multisine): one segment per period, rectangular window, no overlap; the spectra
  of the periods are averaged, so the FRF at the excited lines carries no leakage. Only lines where
  the input has power are kept.

H1 = S_uy / S_uu (unbiased by output noise), H2 = S_yy / S_yu (unbiased by input noise), and the
coherence gamma^2 = |S_uy|^2 / (S_uu S_yy), all per output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

PERIOD_CORRELATION = 0.995  # corr(u[k], u[k+P]) above which the input repeats with period P
LINE_POWER = 1e-8  # a periodic line is excited when its input power exceeds this share of the peak


class FRFError(ValueError):
    """Records an FRF cannot be estimated from (too short, mismatched, constant input)."""


@dataclass(frozen=True)
class FRF:
    """H1, H2 and coherence of each output (rows) at each frequency line (columns)."""

    frequency: np.ndarray  # Hz (cycles/sample when ts = 1)
    h1: np.ndarray  # (outputs, lines), complex
    h2: np.ndarray  # (outputs, lines), complex
    coherence: np.ndarray  # (outputs, lines), 0..1 (1 where only one average was taken)
    ts: float
    averages: int
    method: str  # how it was estimated, for the report

    @property
    def outputs(self) -> int:
        return int(self.h1.shape[0])

    def variance(self) -> np.ndarray:
        """Variance (outputs, lines) of H1 at each line, from the averaging itself: the residual
        power of the regression of Y on U over the ``averages`` segments, S_yy (1 - gamma^2) with
        S_yy / S_uu = |H1| |H2|, over S_uu and (averages - 1) degrees of freedom (Bendat and
        Piersol's random error of H1). Infinite where there was one average only."""
        if self.averages < 2:
            return np.full(self.h1.shape, np.inf)
        return np.abs(self.h1) * np.abs(self.h2) * (1.0 - self.coherence) / (self.averages - 1)

    def band(self, fmin: float, fmax: float) -> FRF:
        """The lines with fmin <= f <= fmax."""
        keep = (self.frequency >= fmin) & (self.frequency <= fmax)
        return FRF(
            frequency=self.frequency[keep],
            h1=self.h1[:, keep],
            h2=self.h2[:, keep],
            coherence=self.coherence[:, keep],
            ts=self.ts,
            averages=self.averages,
            method=self.method,
        )


def _outputs(y: np.ndarray, n: int) -> np.ndarray:
    y = np.atleast_2d(np.asarray(y, dtype=float))
    if y.shape[1] != n:
        raise FRFError(f"the outputs have {y.shape[1]} samples, the input {n}")
    return y


def detect_period(u: np.ndarray, min_periods: int = 2) -> int | None:
    """The shortest P with corr(u[k], u[k+P]) >= PERIOD_CORRELATION, if u holds >= min_periods."""
    u = np.asarray(u, dtype=float) - np.mean(u)
    n = len(u)
    if n < 8 or not np.any(u):
        return None
    spectrum = np.fft.rfft(u, 2 * n)
    acf = np.fft.irfft(np.abs(spectrum) ** 2)[:n]
    lags = np.arange(8, n // min_periods + 1)
    if len(lags) == 0:
        return None
    # normalized by the overlap, then confirmed on the candidates in increasing order
    candidates = lags[acf[lags] / acf[0] * n / (n - lags) > 0.9 * PERIOD_CORRELATION]
    for p in candidates:
        a, b = u[:-p], u[p:]
        if np.corrcoef(a, b)[0, 1] >= PERIOD_CORRELATION:
            return int(p)
    return None


def welch_frf(u: np.ndarray, y: np.ndarray, ts: float, nperseg: int | None = None) -> FRF:
    """H1, H2, coherence by Welch averaging: Hann window, 50 % overlap, ``nperseg`` samples.

    Default segment: the longest power of two that leaves at least 3 averages (>= 64 samples):
    lightly damped modes need the resolution more than the variance reduction.
    """
    u = np.asarray(u, dtype=float)
    y = _outputs(y, len(u))
    n = len(u)
    if nperseg is None:
        nperseg = max(64, 2 ** int(np.floor(np.log2(max(2, n / 2)))))
    nperseg = min(nperseg, n)
    if nperseg < 16:
        raise FRFError(f"{n} samples are too few for an FRF")
    overlap = nperseg // 2
    kw = {"fs": 1.0 / ts, "window": "hann", "nperseg": nperseg, "noverlap": overlap, "detrend": "constant"}
    f, suu = signal.welch(u, **kw)
    if not np.any(suu > 0):
        raise FRFError("the input is constant: no FRF")
    suu = np.maximum(suu, 1e-300)
    suy = np.array([signal.csd(u, yo, **kw)[1] for yo in y])
    syy = np.array([signal.welch(yo, **kw)[1] for yo in y])
    syu = np.conj(suy)
    h1, h2, coherence = _estimators(suu, suy, syy, syu)
    averages = 1 + (n - nperseg) // (nperseg - overlap)
    return FRF(
        frequency=f,
        h1=h1,
        h2=h2,
        coherence=coherence,
        ts=ts,
        averages=int(averages),
        method=(
            f"Welch: {averages} segments of {nperseg} samples, Hann window, 50 % overlap "
            f"(line spacing {1 / (nperseg * ts):.4g})"
        ),
    )


def periodic_frf(u: np.ndarray, y: np.ndarray, ts: float, period: int, skip: int = 0) -> FRF:
    """H1, H2, coherence averaged over the periods of a multisine (rectangular window).

    ``skip`` leading periods are dropped (the transient). Lines without input power are left out.
    """
    u = np.asarray(u, dtype=float)
    y = _outputs(y, len(u))
    count = len(u) // period - skip
    if period < 8 or count < 1:
        raise FRFError(f"{len(u)} samples hold no full period of {period} after skipping {skip}")
    start = skip * period
    stop = start + count * period
    up = np.fft.rfft(u[start:stop].reshape(count, period), axis=1)
    yp = np.fft.rfft(y[:, start:stop].reshape(y.shape[0], count, period), axis=2)
    f = np.fft.rfftfreq(period, ts)
    suu = np.mean(np.abs(up) ** 2, axis=0)
    excited = suu > LINE_POWER * suu.max()
    excited[0] = False  # the mean
    suy = np.mean(np.conj(up)[None] * yp, axis=1)
    syy = np.mean(np.abs(yp) ** 2, axis=1)
    suu, suy, syy, f = suu[excited], suy[:, excited], syy[:, excited], f[excited]
    syu = np.conj(suy)
    h1, h2, coherence = _estimators(suu, suy, syy, syu)
    return FRF(
        frequency=f,
        h1=h1,
        h2=h2,
        coherence=coherence,
        ts=ts,
        averages=int(count),
        method=(
            f"periodic: {count} periods of {period} samples averaged (rectangular window, no "
            f"overlap; {skip} leading period(s) dropped), {int(excited.sum())} excited lines "
            f"(line spacing {1 / (period * ts):.4g})"
        ),
    )


def estimate_frf(
    u: np.ndarray,
    y: np.ndarray,
    ts: float,
    period: int | None = None,
    nperseg: int | None = None,
    skip_periods: int = 0,
) -> FRF:
    """Periodic estimate when ``period`` is given or detected (>= 2 periods), else Welch."""
    if period is None and nperseg is None:
        period = detect_period(u)
    if period is not None:
        return periodic_frf(u, y, ts, period, skip_periods)
    return welch_frf(u, y, ts, nperseg)


def _estimators(
    suu: np.ndarray, suy: np.ndarray, syy: np.ndarray, syu: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H1 = Suy / Suu, H2 = Syy / Syu and the ordinary coherence |Suy|^2 / (Suu Syy), from the
    averaged auto- and cross-spectra (both estimators and their coherence, one definition)."""
    h1 = suy / suu
    h2 = syy / np.where(np.abs(syu) > 0, syu, 1e-300)
    coherence = np.clip(np.abs(suy) ** 2 / (suu * np.maximum(syy, 1e-300)), 0.0, 1.0)
    return h1, h2, coherence
