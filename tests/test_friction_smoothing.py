"""The dry friction's smoothing eps is fitted with its level (issue 11, third session).

Free decays made by the extension's own simulation (``extensions.simulate``: F_j tanh(q_j'/eps)
on one joint, at a smoothing drawn over 1e-4..1e-3 rad/s (the fit's range begins at 1e-4), the
level 2.5-5 % of that joint's initial spring torque as the independent plant draws it, a laser
noise of NOISE_RAD added) are fitted from a start that knows neither: the belts off by up to
10 %, eps at its start (4.5e-4), the friction near 0. Fresh draws on every run; the seed is
in every message.

The range ends at the simulator's 1e-3: above it the smoothed friction trades with the viscous
damping (a draw at 2.6e-3 was fitted at 1.2e-3 with the level 51 % low, the data explained to the
noise just as well). Where eps is small the friction is nearly a sign and eps is weakly seen
(7.2e-5 fitted as 2.7e-5 while the range began at 2e-5). Over 411 draws (docs/diagnosis.md, at
that range) the fitted/true eps spread 0.38-2.5 (log sd 0.19), the level's error at most 12.5 %,
the training RMS at most 1.023 noise: the bounds below hold that with margin."""

from __future__ import annotations

import math
import secrets
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import extensions
from sim_backend.analysis.identify import DecayRun
from sim_backend.physics.arm import IDENTIFIED, TABLE1

SEED = secrets.randbits(32)
SAMPLES = 700
RUNS = 8
NOISE_RAD = 3e-6


def _case(rng: np.random.Generator) -> tuple[Any, extensions.FittedModel, extensions.FittedModel]:
    """(base with the training runs, the truth, the start: Eq. (5)'s part only, off the truth)."""
    base: Any = SimpleNamespace(geometry=TABLE1, dt=1e-3)
    t = np.arange(SAMPLES) * base.dt
    b = IDENTIFIED
    theta = np.log([b.c1, b.c2, b.k1, b.k2]) + rng.uniform(-0.1, 0.1, 4)
    joint = int(rng.integers(2))
    q0 = np.array([1e-4, 1.5e-4])  # the nominal arrival deflection, rad
    level = rng.uniform(0.025, 0.05) * float(np.exp(theta[2 + joint])) * q0[joint]
    friction = (level, 0.0) if joint == 0 else (0.0, level)
    eps = math.exp(rng.uniform(math.log(1e-4), math.log(1e-3)))
    truth = extensions.FittedModel(extensions.ModelSpec(coulomb=True), theta, friction, friction_eps=eps)
    runs = [
        DecayRun(
            i + 1, 30000 + 71 * i, float(np.radians(rng.uniform(70, 120))), t, np.zeros((SAMPLES, 2)), None
        )
        for i in range(RUNS)
    ]
    lin = np.column_stack([np.zeros((RUNS, 2)), q0 * rng.uniform(0.7, 1.3, (RUNS, 2))])
    y = extensions.simulate(base, truth, runs, lin)
    y = y + rng.normal(0.0, NOISE_RAD, y.shape)
    base.train = [DecayRun(r.run, r.stop_counts, r.phi_rad, r.t_s, y[i], None) for i, r in enumerate(runs)]
    start = extensions.FittedModel(
        extensions.ModelSpec(),
        theta + rng.uniform(-0.1, 0.1, 4),
        lin_train=lin * rng.uniform(0.9, 1.1, lin.shape),
    )
    return base, truth, start


@pytest.mark.slow
def test_the_smoothing_and_the_level_are_fitted() -> None:
    rng = np.random.default_rng(SEED)
    base, truth, start = _case(rng)
    fm = extensions._fit_nonlinear(base, truth.spec, start, None)
    j = int(np.argmax(truth.friction))
    y = np.stack([r.y for r in base.train])
    rms = float(np.sqrt(np.mean((y - extensions.simulate(base, fm, base.train, fm.lin_train)) ** 2)))
    msg = (
        f"SEED {SEED}: eps {fm.friction_eps:.3g} for {truth.friction_eps:.3g} rad/s, friction "
        f"{fm.friction} for {truth.friction} N m, training RMS {rms:.3g} rad (noise {NOISE_RAD:g})"
    )
    assert rms < 1.1 * NOISE_RAD, msg  # the data explained to the noise
    # eps held at its start would miss a factor 4 on 27 % of the draws (measured with the former
    # range 2e-5..1e-2, start 4.5e-4, draws from 5e-5)
    assert 0.25 < fm.friction_eps / truth.friction_eps < 4.0, msg
    assert fm.friction[j] == pytest.approx(truth.friction[j], rel=0.35), msg
    assert fm.friction[1 - j] < 0.1 * truth.friction[j], msg
    assert fm.params["friction_smoothing_rad_s"] == fm.friction_eps, msg


def test_the_smoothing_stays_within_its_range() -> None:
    rng = np.random.default_rng(SEED)
    lo, hi = extensions.FRICTION_EPS_RANGE_RAD_S
    for p in [*rng.normal(0, 5, 50), -1e3, 1e3, 0.0]:
        eps = extensions._eps_of(float(p))
        assert lo * (1 - 1e-12) <= eps <= hi * (1 + 1e-12), f"SEED {SEED}: parameter {p} gave eps {eps}"
    assert extensions._eps_of(0.0) == pytest.approx(math.sqrt(lo * hi), rel=1e-12)
    for eps in np.exp(rng.uniform(math.log(lo), math.log(hi), 20)):
        assert extensions._eps_of(extensions._eps_param(float(eps))) == pytest.approx(eps, rel=1e-9), SEED
    assert lo * (1 - 1e-6) < extensions._eps_of(extensions._eps_param(lo / 10)) < lo * (1 + 1e-6), SEED
