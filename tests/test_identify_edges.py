"""Identification's building blocks at their edges: ESPRIT's Hankel rows down to the last complete
window, and the standard errors of the variable-projection fit against their Monte Carlo scatter.

Written against mutants of ``sim_backend/analysis/identify.py`` that survived its fast subset
(docs/benchmarks.md). Fresh draws every run; the seed is in every assertion message
(``SEED=<n>`` replays one).
"""

from __future__ import annotations

import math
import os
import secrets

import numpy as np
import pytest

from sim_backend.analysis.identify import (
    ESPRIT_ROW_STEP,
    ESPRIT_WINDOW,
    DecayRun,
    eq5_model,
    esprit_poles,
    fit_projected,
    model_basis,
)
from sim_backend.physics.arm import IDENTIFIED, TABLE1

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
DT = 1e-3


def _decay(rng: np.random.Generator, poles: np.ndarray, n: int) -> np.ndarray:
    """A real free decay: the conjugate pairs of ``poles`` with random amplitudes and phases."""
    k = np.arange(n) * DT
    out = np.zeros(n)
    for p in poles:
        out += rng.uniform(0.5, 2.0) * np.real(np.exp(p * k + 1j * rng.uniform(0, 2 * math.pi)))
    return out


def _poles(rng: np.random.Generator) -> np.ndarray:
    freqs = np.sort(rng.uniform(8.0, 60.0, 2))
    freqs[1] = max(freqs[1], 1.5 * freqs[0])
    zeta = rng.uniform(0.005, 0.05, 2)
    w = 2 * math.pi * freqs
    return -zeta * w + 1j * w * np.sqrt(1 - zeta**2)


@pytest.mark.parametrize("extra", [ESPRIT_ROW_STEP, ESPRIT_ROW_STEP + 1, 5 * ESPRIT_ROW_STEP, 120])
def test_esprit_uses_every_row_down_to_the_last_complete_window(extra: int) -> None:
    """Two noise-free decays of ESPRIT_WINDOW + ``extra`` samples: with the shortest, each gives
    two Hankel rows, four in all, exactly what four poles need -- one row less and the poles are
    lost. The poles come out exact (to rounding) at every length."""
    rng = np.random.default_rng([SEED, extra])
    truth = _poles(rng)
    signals = [_decay(rng, truth, ESPRIT_WINDOW + extra) for _ in range(2)]
    got = esprit_poles(signals, 4, DT)
    upper = np.sort_complex(got[got.imag > 0])
    why = f"seed {SEED} extra {extra}: poles {got} vs {truth}"
    assert upper.size == 2, why
    np.testing.assert_allclose(upper, np.sort_complex(truth), rtol=1e-6, err_msg=why)


def test_standard_errors_match_the_scatter_of_the_estimates() -> None:
    """40 noise draws on three free decays of Eq. (5): the scatter (sd) of each log-parameter over
    the draws against the mean standard error the fit reports. The sample sd of 40 draws scatters
    by about 11 % (log sd 0.11); the bounds 0.5-2 are 6 of those away."""
    rng = np.random.default_rng(SEED)
    n, phis = 300, (0.4, 0.9, 1.5)
    t = np.arange(n) * DT
    runs = [DecayRun(k + 1, 20000 + 71 * k, phi, t, np.zeros((n, 2))) for k, phi in enumerate(phis)]
    model = eq5_model([TABLE1] * len(runs), runs)
    theta = np.log([IDENTIFIED.c1, IDENTIFIED.c2, IDENTIFIED.k1, IDENTIFIED.k2])
    basis = model_basis(theta, model, np.zeros((len(runs), n, 2)), None, DT)
    clean = np.einsum("rnos,rs->rno", basis, rng.normal(0, 1e-3, (len(runs), basis.shape[3])))
    estimates, errors = [], []
    for _ in range(40):
        y = clean + rng.normal(0, 1e-5, clean.shape)
        noisy = [DecayRun(r.run, r.stop_counts, r.phi_rad, t, y[k]) for k, r in enumerate(runs)]
        fit = fit_projected(noisy, model, theta + rng.normal(0, 0.02, 4), DT)
        estimates.append(fit.theta)
        errors.append(np.sqrt(np.diag(fit.cov_theta)))
    ratio = np.std(estimates, axis=0, ddof=1) / np.mean(errors, axis=0)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), f"seed {SEED}: scatter / standard error {ratio}"


def test_esprit_with_every_signal_shorter_than_the_window_finds_no_pole():
    """A band search below a record's lowest frequency asks for a window longer than the record:
    no data, no poles (it used to eigensolve a zero matrix of the window's size, then log 0)."""
    from sim_backend.analysis.identify import modes_of_poles

    sig = np.sin(np.arange(300) * 0.3)
    poles = esprit_poles([sig, sig], 2, 1e-3, window=400)
    assert poles.size == 0 and modes_of_poles(poles) == []
    assert modes_of_poles(esprit_poles([sig, sig], 2, 1e-3, window=40))  # long enough: the mode
