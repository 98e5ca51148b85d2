"""Many-mode structures with known modes: force in, accelerations out, multisine excitation.

The structure is a set of uncoupled modal coordinates q_r'' + 2 zeta_r w_r q_r' + w_r^2 q_r =
phi_in,r f (mass-normalized), the outputs accelerations a_o = sum_r phi_o,r q_r''. It is sampled
with a zero-order hold (the force comes from a DAC), so the sampled poles are exactly
exp(lambda_r ts) and the known frequencies and damping ratios are those of the continuous modes.
The excitation is a random-phase multisine over all lines of the period; the record starts in
periodic steady state (as after the transient periods a test would discard), computed exactly
in the frequency domain. White Gaussian noise is added to the force and to every output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class Structure:
    """Known modes (Hz, damping ratio) and the mode shapes at the drive point and the outputs."""

    frequency: np.ndarray
    damping_ratio: np.ndarray
    shape_in: np.ndarray  # (modes,)
    shape_out: np.ndarray  # (outputs, modes)


@dataclass(frozen=True)
class Record:
    structure: Structure
    u: np.ndarray  # force, N
    y: np.ndarray  # (outputs, samples) accelerations, m/s^2
    ts: float
    period: int


def random_structure(
    rng: np.random.Generator,
    modes: tuple[int, int] = (8, 15),
    band: tuple[float, float] = (2.0, 60.0),
    damping: tuple[float, float] = (0.005, 0.05),
    pairs: tuple[int, int] = (1, 3),
    pair_spacing: tuple[float, float] = (0.02, 0.04),
    min_spacing: float = 0.06,
    outputs: int = 3,
) -> Structure:
    """8-15 modes log-uniform in the band, some in close pairs (2-4 % apart), damping log-uniform.

    Modes not in a pair are at least ``min_spacing`` (relative) from every other mode.
    """
    n = int(rng.integers(modes[0], modes[1] + 1))
    n_pairs = min(int(rng.integers(pairs[0], pairs[1] + 1)), n // 2)
    lo, hi = math.log(band[0]), math.log(band[1] / (1 + pair_spacing[1]))
    freqs: list[float] = []
    singles = n - 2 * n_pairs
    groups = [2] * n_pairs + [1] * singles
    for size in groups:
        for _ in range(10000):
            f = math.exp(rng.uniform(lo, hi))
            group = [f] if size == 1 else [f, f * (1 + rng.uniform(*pair_spacing))]
            if all(abs(g - o) / o > min_spacing for g in group for o in freqs):
                freqs += group
                break
        else:
            raise RuntimeError("could not place the modes: the band is too crowded")
    frequency = np.sort(np.array(freqs))
    damping_ratio = np.exp(rng.uniform(math.log(damping[0]), math.log(damping[1]), size=n))
    shape_in = rng.choice([-1.0, 1.0], size=n) * rng.uniform(0.5, 1.0, size=n)
    shape_out = rng.normal(size=(outputs, n))
    shape_out[0] = shape_in  # the first output is the drive point
    return Structure(frequency, damping_ratio, shape_in, shape_out)


def state_space(s: Structure) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous (A, B, C, D), states [q_1, q_1', q_2, q_2', ...], outputs accelerations."""
    n = len(s.frequency)
    w = 2 * np.pi * s.frequency
    a = np.zeros((2 * n, 2 * n))
    b = np.zeros((2 * n, 1))
    c = np.zeros((s.shape_out.shape[0], 2 * n))
    for r in range(n):
        a[2 * r, 2 * r + 1] = 1.0
        a[2 * r + 1, 2 * r] = -(w[r] ** 2)
        a[2 * r + 1, 2 * r + 1] = -2 * s.damping_ratio[r] * w[r]
        b[2 * r + 1, 0] = s.shape_in[r]
        c[:, 2 * r] = -s.shape_out[:, r] * w[r] ** 2
        c[:, 2 * r + 1] = -s.shape_out[:, r] * 2 * s.damping_ratio[r] * w[r]
    d = (s.shape_out @ s.shape_in)[:, None]
    return a, b, c, d


def sampled_frf(s: Structure, ts: float, frequency: np.ndarray) -> np.ndarray:
    """FRF (outputs, lines) of the zero-order-hold sampled structure at the given frequencies."""
    ad, bd, cd, dd, _ = signal.cont2discrete(state_space(s), ts, method="zoh")
    lam, vec = np.linalg.eig(ad)
    left = np.linalg.solve(vec, bd)[:, 0]
    right = cd @ vec
    z = np.exp(2j * np.pi * frequency * ts)
    return np.asarray(right @ (left[:, None] / (z[None, :] - lam[:, None])) + dd, dtype=complex)


def multisine_record(
    rng: np.random.Generator,
    structure: Structure,
    ts: float = 1 / 256,
    period: int = 8192,
    periods: int = 4,
    noise: float = 0.02,
    input_noise: float = 0.005,
) -> Record:
    """Random-phase, flat-amplitude multisine on every line; periodic steady state; noise.

    ``noise`` and ``input_noise`` are the noise standard deviations relative to each clean
    signal's RMS.
    """
    lines = np.arange(1, period // 2)
    spectrum = np.zeros(period // 2 + 1, dtype=complex)
    spectrum[lines] = np.exp(2j * np.pi * rng.uniform(size=len(lines)))
    u1 = np.fft.irfft(spectrum, period)
    u1 /= u1.std()
    h = sampled_frf(structure, ts, lines / (period * ts))
    y_spec = np.zeros((h.shape[0], period // 2 + 1), dtype=complex)
    y_spec[:, lines] = h * np.fft.rfft(u1)[lines]
    y1 = np.fft.irfft(y_spec, period, axis=1)
    u = np.tile(u1, periods)
    y = np.tile(y1, (1, periods))
    u = u + input_noise * u.std() * rng.normal(size=u.shape)
    y = y + noise * y.std(axis=1, keepdims=True) * rng.normal(size=y.shape)
    return Record(structure=structure, u=u, y=y, ts=ts, period=period)
