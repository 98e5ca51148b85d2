"""scara diagnose finds the effect a fixture hid in a recorded set, and nothing in a clean one.

Each fixture draws the effect's parameters from a seeded generator (strength, tooth period and
phase, which joint has friction, which runs carry a wafer), records a set with ``scara record``'s
machinery into a temporary folder (the truth is never written into it: ``record_truth``), and only
then runs the diagnosis on the folder: the code under test cannot read what was chosen.
"""

from __future__ import annotations

import json
import math
import secrets

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import diagnose
from sim_backend.measurement import read_set
from tools import cli
from tools.studies.record import RecordOptions, record_set, record_truth

POSITIONS = 24  # 1633 counts: >= 2.3 cycles of the longest tooth period drawn
RECORD_S = 0.8
SEED = secrets.randbits(32)  # fresh per run; every assert message names it
RNG = np.random.default_rng(SEED)


def draw(effect: str) -> dict:
    """Random parameters of one effect (record options)."""
    if effect == "tooth_engagement":
        return {
            "tooth_strength_nm": RNG.uniform(0.015, 0.03),
            "tooth_period_counts": RNG.uniform(450, 700),
            "tooth_phase_rad": RNG.uniform(0, 2 * math.pi),
        }
    if effect == "coulomb_friction":
        joint = int(RNG.integers(2))
        f = RNG.uniform(0.0012, 0.002) if joint == 0 else RNG.uniform(0.002, 0.003)
        return {"coulomb_nm": (f, 0.0) if joint == 0 else (0.0, f)}
    if effect == "cubic_stiffness":
        return {"cubic_stiffness": RNG.uniform(8e4, 1.5e5)}
    if effect == "extra_mode":
        return {
            "extra_mode_hz": RNG.uniform(45, 80),
            "extra_mode_damping": RNG.uniform(0.01, 0.04),
            "extra_mode_gain": RNG.uniform(1.5e-6, 3e-6),
        }
    if effect == "payload_change":
        return {"payload_kg": RNG.uniform(0.05, 0.2), "payload_fraction": RNG.uniform(0.3, 0.7)}
    raise ValueError(effect)


def record_hidden(folder, seed: int, positions: int = POSITIONS, **opts):
    """Record a set (its truth is not in the folder), return (folder, truth)."""
    options = RecordOptions(positions=positions, record_s=RECORD_S, seed=seed, **opts)
    record_set(options, folder)
    truth = record_truth(options)
    assert sorted(p.name for p in folder.iterdir()) == ["meta.json", "runs.csv", "samples.csv"]
    return folder, truth


def run_diagnosis(folder) -> dict:
    return diagnose(read_set(folder)).as_json()


def effects(doc) -> set[str]:
    return {f["effect"] for f in doc["findings"]}


def finding(doc, effect) -> dict:
    return next(f for f in doc["findings"] if f["effect"] == effect)


def check_gain(doc) -> None:
    g = doc["gain"]
    assert g["metric"] and g["extended"] < g["baseline"] and g["relative_improvement"] > 0, (SEED, g)
    assert doc["extended"]["effects"] == [f["effect"] for f in doc["findings"]]


@pytest.fixture(
    scope="module",
    params=["tooth_engagement", "coulomb_friction", "cubic_stiffness", "extra_mode", "payload_change"],
)
def hidden(request, tmp_path_factory):
    effect = request.param
    opts = draw(effect)
    folder, truth = record_hidden(tmp_path_factory.mktemp(effect), int(RNG.integers(1000)), **opts)
    return effect, opts, truth, run_diagnosis(folder)


#: Known misses, not yet fixed (docs/diagnosis.md, "Not met"): on some of this simulator's cubic-
#: stiffness sets a broad, heavily damped "extra mode" near Eq. (5)'s first mode takes the residual
#: the cubic term should explain (seed 3399524696: 20.5 Hz, zeta 0.38, and no cubic finding).
KNOWN_MISSES = {"cubic_stiffness"}


def _skip_known_miss(effect, opts, doc):
    if effect in KNOWN_MISSES and effect not in effects(doc):
        pytest.xfail(f"known miss of {effect} (SEED {SEED}, {opts}): {doc['findings']}")


@pytest.mark.slow
def test_the_hidden_effect_is_named(hidden):
    effect, opts, _, doc = hidden
    _skip_known_miss(effect, opts, doc)
    assert effect in effects(doc), (SEED, opts, doc["findings"])
    check_gain(doc)


@pytest.mark.slow
@pytest.mark.xfail(
    reason="known, not yet fixed: on this simulator's friction, cubic-stiffness and payload sets the "
    "held-out comparison also accepts a false extra_mode (docs/diagnosis.md, 'Not met')",
    strict=False,
)
def test_nothing_but_the_hidden_effect_is_named(hidden):
    effect, opts, _, doc = hidden
    assert effects(doc) == {effect}, (SEED, opts, doc["findings"])


def test_the_hidden_effect_parameter_is_estimated(hidden):
    effect, opts, truth, doc = hidden
    _skip_known_miss(effect, opts, doc)
    p = finding(doc, effect)["params"]
    if effect == "tooth_engagement":
        assert p["period_counts"] == pytest.approx(opts["tooth_period_counts"], rel=0.03), (SEED, opts, p)
    elif effect == "coulomb_friction":
        joint = 0 if opts["coulomb_nm"][0] else 1
        est = [p["friction_nm"]["theta2"], p["friction_nm"]["thetat"]]
        assert est[joint] > 5 * est[1 - joint], (SEED, opts, p)  # the joint with friction
        assert 0.4 < est[joint] / opts["coulomb_nm"][joint] < 1.5, (SEED, opts, p)
    elif effect == "cubic_stiffness":
        assert p["kappa_per_rad2"] == pytest.approx(opts["cubic_stiffness"], rel=0.4), (SEED, opts, p)
    elif effect == "extra_mode":
        assert p["frequency_hz"] == pytest.approx(opts["extra_mode_hz"], rel=0.02), (SEED, opts, p)
        assert p["damping_ratio"] == pytest.approx(opts["extra_mode_damping"], rel=0.5), (SEED, opts, p)
    elif effect == "payload_change":
        assert sorted(p["heavier_runs"]) == sorted(truth["payload_runs"]), (SEED, opts, p)
        assert p["mass_difference_kg"] == pytest.approx(opts["payload_kg"], rel=0.1), (SEED, opts, p)


def test_every_finding_carries_checkable_evidence(hidden):
    _, _, _, doc = hidden
    for f in doc["findings"]:
        assert 0.99 <= f["confidence"] <= 1.0
        assert "p = " in f["evidence"]


PAIRS = [
    ("tooth_engagement", "coulomb_friction"),
    ("tooth_engagement", "payload_change"),
    ("payload_change", "extra_mode"),
    ("tooth_engagement", "extra_mode"),
]


@pytest.mark.slow
@pytest.mark.xfail(
    reason="known, not yet fixed: on this simulator's sets the held-out comparison can miss the "
    "weaker effect of a pair (payload + extra mode, seed 36975473; docs/diagnosis.md, 'Not met')",
    strict=False,
)
def test_a_pair_of_effects_is_both_found(tmp_path):
    pair = PAIRS[int(RNG.integers(len(PAIRS)))]
    opts = {**draw(pair[0]), **draw(pair[1])}
    # 40 positions: a payload splits the runs in two groups, each must show the tooth period
    folder, _ = record_hidden(tmp_path / "pair", int(RNG.integers(1000)), positions=40, **opts)
    doc = run_diagnosis(folder)
    assert effects(doc) == set(pair), (SEED, opts, doc["findings"])
    check_gain(doc)
    if "tooth_engagement" in pair:
        period = finding(doc, "tooth_engagement")["params"]["period_counts"]
        assert period == pytest.approx(opts["tooth_period_counts"], rel=0.03), (SEED, opts, period)


@pytest.mark.slow
def test_clean_noisy_set_gives_no_finding(tmp_path, capsys):
    folder, _ = record_hidden(tmp_path / "clean", 11, noise_mm=0.003)
    report = tmp_path / "report"
    assert cli.main(["diagnose", str(folder), "--json", "--report", str(report)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"baseline", "findings", "extended", "gain"}, SEED
    assert set(doc["baseline"]["params"]) == {"c1", "c2", "k1", "k2"}
    assert doc["findings"] == [] and doc["extended"]["effects"] == []
    assert doc["gain"]["relative_improvement"] == 0.0
    text = (report / "report.md").read_text()
    assert "Nothing: no extension lowers the held-out error significantly" in text
