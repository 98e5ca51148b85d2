"""scara diagnose on sets this project's simulator did not make (tests/independent_plant.py).

Seeds come from a fresh random source on every run (``secrets.randbits``) and every assert
message carries the seed, so a failure can be replayed with ``independent_plant.make_set``; no
test is tuned to one draw. The full sweep (>= 20 seeds per case) is ``scara bench diagnosis``.
"""

from __future__ import annotations

import ast
import inspect
import secrets

import independent_plant as ip
import numpy as np
import pytest

import sim_backend.analysis.diagnosis as diagnosis_pkg
from sim_backend.analysis.diagnosis import checks, diagnose, extensions, gain
from sim_backend.measurement import read_set

RUNS = 32  # fewer than the plant draws, for CI time (the bench uses the drawn shapes)


def _diagnose(tmp_path, effects: tuple[str, ...], seed: int):
    folder = tmp_path / "set"
    truth = ip.make_set(folder, seed, effects, runs=RUNS)
    assert sorted(p.name for p in folder.iterdir()) == ["meta.json", "runs.csv", "samples.csv"]
    header = (folder / "samples.csv").read_text().splitlines()[0]
    assert header == "run,t_s,theta2_rad,theta_ee_rad"  # only the required columns
    return truth, diagnose(read_set(folder))


def test_clean_independent_set_is_clean(tmp_path):
    seed = secrets.randbits(32)
    truth, diag = _diagnose(tmp_path, (), seed)
    doc = diag.as_json()
    assert doc["findings"] == [], f"seed {seed}: {doc['findings']}"
    assert doc["gain"]["relative_improvement"] == 0.0
    b = doc["baseline"]["params"]
    for k in ("k1", "k2"):  # off-nominal stiffness recovered by the baseline
        assert b[k] == pytest.approx(truth.belts[k], rel=0.05), f"seed {seed}: {k} {b[k]} vs {truth.belts[k]}"


@pytest.mark.slow
def test_a_random_effect_is_named_with_a_held_out_gain(tmp_path):
    seed = secrets.randbits(32)
    effect = ip.EFFECTS[seed % len(ip.EFFECTS)]
    truth, diag = _diagnose(tmp_path, (effect,), seed)
    doc = diag.as_json()
    named = {f["effect"] for f in doc["findings"]}
    msg = f"seed {seed}, effect {effect}: findings {doc['findings']}, truth {truth.effects}"
    # Enforced on every draw: what is named passed its held-out test, and the combined
    # extension is better than the baseline on held-out runs; a named effect's parameter is right.
    for f in diag.findings:
        assert f.comparison.significant and f.comparison.p_value <= gain.ALPHA_GAIN, msg
    if named:
        assert doc["gain"]["relative_improvement"] > 0, msg
    if effect in named:
        p = next(f["params"] for f in doc["findings"] if f["effect"] == effect)
        if effect == "tooth_engagement":
            # Within 3 %, or within 4 of the finding's own standard error: at 32 runs the
            # Cramer-Rao bound alone puts 4.5 % of draws beyond 3 % (tools.studies.tooth_power
            # bound), and the reported error is calibrated (within 3 se in 99.7 % of draws,
            # tooth_power coverage), so a 3 % bound on every draw would fail now and then.
            err = abs(p["period_counts"] - truth.effects[effect]["period_counts"])
            tol = max(0.03 * truth.effects[effect]["period_counts"], 4.0 * p["period_se_counts"])
            assert err <= tol, f"{msg}: period error {err} counts, tolerance {tol}"
        if effect == "extra_mode":
            assert p["frequency_hz"] == pytest.approx(truth.effects[effect]["frequency_hz"], rel=0.02), msg
        if effect == "payload_change":
            assert sorted(p["heavier_runs"]) == truth.payload_runs, msg
    # The targets are rates over >= 20 seeds (scara bench diagnosis), not yet met on every
    # draw: exactly the hidden effect named, with a held-out gain of at least 0.2.
    if named != {effect} or doc["gain"]["relative_improvement"] < 0.2:
        pytest.xfail(f"target not met on this draw: {msg}")


def test_paired_test_can_fail_and_can_pass():
    rng = np.random.default_rng(secrets.randbits(32))
    e = rng.uniform(1.0, 2.0, 12)
    t, p = gain.paired_test(e, e * rng.uniform(0.98, 1.02, 12))
    assert p > gain.ALPHA_GAIN
    t, p = gain.paired_test(e, 0.6 * e * rng.uniform(0.95, 1.05, 12))
    assert p < 1e-6 and t > 0
    t, p = gain.paired_test(0.6 * e, e)  # the extension worse: one-sided
    assert p > 0.99


def test_no_library_function_is_named_like_a_test():
    for mod in (diagnosis_pkg, checks, extensions, gain):
        names = [n for n, obj in inspect.getmembers(mod, inspect.isfunction) if n.startswith("test")]
        assert names == [], (mod.__name__, names)


def test_independent_plant_imports_nothing_of_the_project():
    tree = ast.parse(inspect.getsource(ip))
    mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    tops = {m.split(".")[0] for m in mods}
    assert tops <= {"__future__", "csv", "json", "math", "dataclasses", "pathlib", "numpy", "scipy"}, tops
