"""The diagnosis' nonlinear simulation gives today's results (issue 18: within 1e-9 where the
method is unchanged): its NumPy form and its compiled form (Numba, the ``fast`` extra) against the
loop form they replaced (kept in tools/studies/bench_simulate.py). Fresh draws each run."""

from __future__ import annotations

import dataclasses
import secrets

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import extensions
from tools.studies.bench_simulate import example_steps, propagate_loop_form

SEED = secrets.randbits(32)

CASES = {
    "friction": {"friction": (2e-3, 1e-3), "kappa": 0.0},
    "cubic": {"friction": (0.0, 0.0), "kappa": 1.2e5},
    "both": {"friction": (1e-3, 5e-4), "kappa": 8e4},
    "extra mode": {"friction": (1e-3, 1e-3), "kappa": 5e4, "extra_mode": True},
    "linear part only": {"friction": (0.0, 0.0), "kappa": 0.0},
    "no torques": {"friction": (1e-3, 2e-3), "kappa": 1e5, "inputs": False},
}


def _forms() -> list[str]:
    forms = ["numpy"]
    try:
        import numba  # noqa: F401
    except ImportError:
        return forms
    return [*forms, "compiled"]


def _propagate(form: str, steps, x0s) -> list[np.ndarray]:
    if form == "numpy":
        with extensions.numpy_form():
            return extensions._propagate(steps, x0s)
    assert extensions._compiled() is not None
    return extensions._propagate(steps, x0s)


@pytest.mark.parametrize("form", _forms())
@pytest.mark.parametrize("case", list(CASES))
def test_propagate_is_the_loop_form(form: str, case: str) -> None:
    rng = np.random.default_rng([SEED, len(case)])
    st, x0 = example_steps(rng, runs=5, samples=600, **CASES[case])
    # another friction smoothing in the same batch (as the fit's probe of eps makes it)
    # Over the fit's range (from 1e-4): near 2e-5, where the range once began, the tanh is nearly a
    # sign and a free decay's stick-slip amplifies the forms' different rounding order (2 of 360
    # draws at eps ~2.5e-5 beyond 1e-9; 0 of 1500 from 1e-4 up: docs/testing.md).
    eps = float(np.exp(rng.uniform(*np.log(extensions.FRICTION_EPS_RANGE_RAD_S))))
    other, x1 = example_steps(rng, runs=3, samples=600, eps=eps, **CASES[case])
    steps, x0s = [st, st, other], [x0, x0 * 1.001, x1]  # a batch as a Jacobian makes it
    got = _propagate(form, steps, x0s)
    ref = propagate_loop_form(steps, x0s)
    assert len(got) == len(ref) == 3
    for g, r in zip(got, ref, strict=True):
        assert g.shape == r.shape
        assert np.all(np.isfinite(r)) and np.max(np.abs(r)) > 0, f"seed {SEED}"
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-9 * np.max(np.abs(r)), err_msg=f"seed {SEED} {case}")


@pytest.mark.parametrize("form", _forms())
def test_a_run_that_runs_away_is_held_where_the_loop_form_holds_it(form: str) -> None:
    rng = np.random.default_rng(SEED)
    st, x0 = example_steps(rng, runs=4, samples=400, friction=(0.0, 0.0), kappa=-3e9)  # softening
    calm, x1 = example_steps(rng, runs=2, samples=400, friction=(0.0, 0.0), kappa=0.0)
    steps = [st, calm]
    x0s = [x0 * np.array([[1.0], [1.0], [30.0], [30.0]]), x1]
    got = _propagate(form, steps, x0s)
    ref = propagate_loop_form(steps, x0s)
    held = ref[0] == extensions.DIVERGED_RAD
    assert held.any(), f"seed {SEED}: the softening runs did not run away"
    assert not (ref[1] == extensions.DIVERGED_RAD).any()
    for g, r in zip(got, ref, strict=True):
        assert np.all(np.isfinite(g)), f"seed {SEED}"
        np.testing.assert_array_equal(
            g == extensions.DIVERGED_RAD, r == extensions.DIVERGED_RAD, f"seed {SEED}"
        )
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-9 * extensions.DIVERGED_RAD, err_msg=f"seed {SEED}")


@pytest.mark.parametrize("form", _forms())
def test_a_batch_of_free_decays_and_driven_runs_is_the_loop_form(form: str) -> None:
    """A free decay (no torques: its drive is not copied) batched with driven runs."""
    rng = np.random.default_rng([SEED, 99])
    free, x0 = example_steps(rng, runs=3, samples=500, friction=(1e-3, 1e-3), kappa=6e4, inputs=False)
    driven, x1 = example_steps(rng, runs=2, samples=500, friction=(1e-3, 1e-3), kappa=6e4)
    assert not free.driven and driven.driven
    for steps, x0s in (([free, driven, free], [x0, x1, x0 * 1.001]), ([free, free], [x0, x0 * 0.999])):
        got = _propagate(form, steps, x0s)
        ref = propagate_loop_form(steps, x0s)
        for g, r in zip(got, ref, strict=True):
            assert np.max(np.abs(r)) > 0, f"seed {SEED}"
            np.testing.assert_allclose(g, r, rtol=0, atol=1e-9 * np.max(np.abs(r)), err_msg=f"seed {SEED}")


def _arrival_case(rng: np.random.Generator, inputs: bool):
    """Runs made by a friction + cubic model with noise, and a start off their true coefficients:
    the Gauss-Newton steps of ``arrival_states`` have work to do, and some runs refuse a step."""
    from types import SimpleNamespace

    from sim_backend.analysis.identify import DecayRun
    from sim_backend.physics.arm import IDENTIFIED, TABLE1
    from tools.studies.bench_simulate import synthetic_decays

    base = SimpleNamespace(geometry=TABLE1, dt=1e-3)
    runs = synthetic_decays(rng, 6, 500, base.dt, inputs)
    b = IDENTIFIED
    fm = extensions.FittedModel(
        extensions.ModelSpec(coulomb=True, cubic=True),
        np.log([b.c1, b.c2, b.k1, b.k2]) + rng.uniform(-0.1, 0.1, 4),
        friction=(rng.uniform(1e-3, 3e-3), rng.uniform(0.0, 2e-3)),
        kappa=rng.uniform(5e4, 1.5e5),
    )
    states = np.column_stack([rng.normal(0, 0.02, (6, 2)), rng.normal(0, 3e-4, (6, 2))])
    lin = states if not inputs else np.column_stack([states, 1e-2 * rng.standard_normal((6, 4))])
    y = extensions.simulate(base, fm, runs, lin) + rng.normal(0, 3e-6, (6, 500, 2))
    runs = [DecayRun(r.run, r.stop_counts, r.phi_rad, r.t_s, y[i], r.u) for i, r in enumerate(runs)]
    start = lin * (1 + rng.normal(0, 0.1, lin.shape))
    return base, fm, runs, start


@pytest.mark.parametrize("inputs", [False, True])
def test_arrival_states_is_the_former_form(inputs: bool) -> None:
    """Issue 18: the trial simulated alone, then the probes of the runs that took the step only
    (none after the last step), the mass matrices inverted once: the same coefficients."""
    from tools.studies.bench_simulate import arrival_states_former

    rng = np.random.default_rng([SEED, 7, int(inputs)])
    base, fm, runs, start = _arrival_case(rng, inputs)
    got = extensions.arrival_states(base, fm, runs, start)
    ref = arrival_states_former(base, fm, runs, start)
    assert not np.array_equal(ref, start), f"seed {SEED}: no step taken"
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-15, err_msg=f"seed {SEED}")


def test_a_friction_or_kappa_column_reuses_the_discretization() -> None:
    """The nonlinear fit's Jacobian perturbs a friction, its smoothing or kappa on the base step's
    matrices (only the torques change): equal to discretizing again, bit for bit."""
    rng = np.random.default_rng([SEED, 11])
    base, fm, runs, start = _arrival_case(rng, True)
    eps0 = fm.friction_eps
    st0 = extensions._step_matrices(base, fm.spec, runs, start, fm.theta, fm.friction, fm.kappa, eps0)
    fr, kap, eps = (fm.friction[0] * 1.001, fm.friction[1] + 1e-9), fm.kappa * 1.001, eps0 * 1.001
    again = extensions._step_matrices(base, fm.spec, runs, start, fm.theta, fr, kap, eps)
    shared = extensions._InverseMass(base.geometry, runs, None)
    reused = extensions._step_matrices(
        base, fm.spec, runs, start, fm.theta, fm.friction, fm.kappa, eps0, shared
    )
    reused = dataclasses.replace(
        reused,
        fk=extensions._friction_rows(fr, len(runs)),
        kk=extensions._kappa_rows(kap, fm.theta, len(runs)),
        fe=np.full(len(runs), eps),
    )
    for name in ("adt", "bqt", "drive", "fk", "kk", "fe", "drive_cols"):
        np.testing.assert_array_equal(getattr(reused, name), getattr(again, name), f"seed {SEED} {name}")
    np.testing.assert_array_equal(st0.adt, again.adt, f"seed {SEED}")
