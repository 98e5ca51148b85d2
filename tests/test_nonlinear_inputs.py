"""A nonlinear extension's torque gains and offsets are its own (issue 11, second session).

Data made by the extension's own simulation (cubic stiffness, recorded torques) with gains and
offsets that a linear fit would get wrong: ``arrival_states`` with every column free recovers
them and the output; by default the gains stay as given (a held-out run takes the training
median) and the offsets are fitted. Fresh draws on every run; the seed is in every message."""

from __future__ import annotations

import secrets
from types import SimpleNamespace
from typing import Any

import numpy as np

from sim_backend.analysis.diagnosis import extensions
from sim_backend.analysis.identify import DecayRun
from sim_backend.physics.arm import IDENTIFIED, TABLE1

SEED = secrets.randbits(32)
SAMPLES = 500


def _case(rng: np.random.Generator) -> tuple[Any, extensions.FittedModel, list[DecayRun], np.ndarray]:
    base: Any = SimpleNamespace(geometry=TABLE1, dt=1e-3)
    t = np.arange(SAMPLES) * base.dt
    # torque kicks of the kind the position loops give at rest: one-tick pulses of a few 0.01 N m
    runs = []
    for i in range(4):
        u = np.zeros((SAMPLES, 2))
        for j, k in enumerate(rng.integers(0, SAMPLES, 12)):
            u[k, j % 2] += rng.normal(0.0, 0.02)  # both axes kicked: both gains observable
        runs.append(
            DecayRun(
                i + 1, 30000 + 71 * i, float(np.radians(rng.uniform(70, 120))), t, np.zeros((SAMPLES, 2)), u
            )
        )
    b = IDENTIFIED
    fm = extensions.FittedModel(
        extensions.ModelSpec(cubic=True), np.log([b.c1, b.c2, b.k1, b.k2]), kappa=rng.uniform(8e4, 1.5e5)
    )
    states = np.column_stack([rng.normal(0, 0.01, (4, 2)), rng.normal(0, 1e-4, (4, 2))])  # ~ a real arrival
    inputs = np.column_stack(
        [np.full(4, 400.0), np.full(4, 218.5), rng.normal(0, 5e-3, 4), rng.normal(0, 5e-3, 4)]
    )
    lin = np.column_stack([states, inputs])
    y = extensions.simulate(base, fm, runs, lin)
    runs = [DecayRun(r.run, r.stop_counts, r.phi_rad, r.t_s, y[i], r.u) for i, r in enumerate(runs)]
    return base, fm, runs, lin


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def test_every_coefficient_free_recovers_gains_offsets_and_output() -> None:
    rng = np.random.default_rng(SEED)
    base, fm, runs, truth = _case(rng)
    y = np.stack([r.y for r in runs])
    start = truth.copy()
    start[:, 4:6] *= 1.08  # what the linear fit gave on simulator set 5000 (433 for 400)
    start[:, 6:] = 0.0
    start[:, :4] *= rng.uniform(0.9, 1.1, start[:, :4].shape)
    e0 = _rms(y - extensions.simulate(base, fm, runs, start))
    got = extensions.arrival_states(base, fm, runs, start, steps=8, free=range(8))
    e1 = _rms(y - extensions.simulate(base, fm, runs, got))
    msg = f"SEED {SEED}: error {e0:.3g} -> {e1:.3g} rad, gains {got[:, 4:6].tolist()}"
    assert e1 < 1e-3 * e0, msg
    np.testing.assert_allclose(got[:, 4:6], truth[:, 4:6], rtol=1e-3, err_msg=msg)


def test_by_default_the_gains_stay_and_the_offsets_are_fitted() -> None:
    rng = np.random.default_rng(SEED + 1)
    base, fm, runs, truth = _case(rng)
    y = np.stack([r.y for r in runs])
    start = truth.copy()
    start[:, 6:] = 0.0
    got = extensions.arrival_states(base, fm, runs, start, steps=8)
    msg = f"SEED {SEED}: offsets {got[:, 6:].tolist()} for {truth[:, 6:].tolist()}"
    assert np.array_equal(got[:, 4:6], truth[:, 4:6]), msg
    assert _rms(y - extensions.simulate(base, fm, runs, got)) < 1e-3 * _rms(y), msg
    np.testing.assert_allclose(got[:, 6:], truth[:, 6:], rtol=1e-2, atol=1e-6, err_msg=msg)
