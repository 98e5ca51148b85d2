"""scara diagnose finds the effect a fixture hid in a recorded set, and nothing in a clean one.

Each fixture draws a set seed from a fresh random source, from which the set's effect
parameters are drawn (strength, tooth period and phase, which joint has friction, which runs
carry a wafer) by the generator ``scara bench diagnosis`` measures its rates on
(``bench_diagnosis.simulator_options``: 32 stop positions, 40 for a pair, 0.8 s records), here
without laser noise: a per-draw assertion must fail far less often than once in a thousand runs,
so every effect must stand far above the detection floor. At the bench's 0.002 mm the simulator's
cubic stiffness and extra mode are near that floor and are missed in a share of sets that the
bench measures (docs/diagnosis.md). It records the set with ``scara record``'s machinery into a
temporary folder (the truth is never written into it: ``record_truth``) and only then runs the
diagnosis on the folder: the code under test cannot read what was chosen.
"""

from __future__ import annotations

import json
import secrets

import numpy as np
import pytest

from sim_backend.analysis.diagnosis import diagnose
from sim_backend.measurement import read_set
from sim_backend.physics.plant import FRICTION_SMOOTHING_RAD_S
from tools import cli
from tools.studies.bench_diagnosis import SIMULATOR_POSITIONS, SIMULATOR_RECORD_S, simulator_options
from tools.studies.record import RecordOptions, record_set, record_truth

SEED = secrets.randbits(32)  # fresh per run; every assert message names it
NOISE_MM = 0.0  # replay a draw: bench_diagnosis.run_job(Job("simulator", effects, set_seed, 0.0))
RNG = np.random.default_rng(SEED)
EFFECTS = ("tooth_engagement", "coulomb_friction", "cubic_stiffness", "extra_mode", "payload_change")


def record_hidden(folder, options: RecordOptions):
    """Record a set (its truth is not in the folder), return (folder, truth)."""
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


def check_gain(doc, msg) -> None:
    g = doc["gain"]
    assert g["metric"] and g["extended"] < g["baseline"] and g["relative_improvement"] > 0, (msg, g)
    assert doc["extended"]["effects"] == [f["effect"] for f in doc["findings"]], msg


def diagnose_hidden(folder, case: tuple[str, ...]):
    set_seed = int(RNG.integers(2**32))
    options = simulator_options(case, set_seed, NOISE_MM)
    _, truth = record_hidden(folder, options)
    msg = f"SEED {SEED}, set seed {set_seed} ({'+'.join(case)})"
    return options, truth, run_diagnosis(folder), msg


@pytest.fixture(scope="module")
def hidden_sets(tmp_path_factory):
    """One set per effect, each diagnosed: {effect: (options, truth, doc, message)}."""
    return {e: diagnose_hidden(tmp_path_factory.mktemp(e), (e,)) for e in EFFECTS}


@pytest.fixture(params=EFFECTS)
def hidden(request, hidden_sets):
    return (request.param, *hidden_sets[request.param])


#: Known misses, not yet fixed (docs/diagnosis.md, "Not met", with the measured rates): cubic
#: stiffness at the simulator's strengths (0.1-1 % stiffening at the arrival amplitude) gains
#: 2-4 % of the held-out error at 0.002 mm noise, next to MIN_GAIN; without noise it gains far
#: more (0.67 on set seed 3399524696), but too few noise-free sets were measured to enforce it.
KNOWN_MISSES = {"cubic_stiffness"}


def _skip_known_miss(effect, doc, msg):
    if effect in KNOWN_MISSES and effect not in effects(doc):
        pytest.xfail(f"known miss of {effect} ({msg}): {doc['findings']}")


@pytest.mark.slow
def test_the_hidden_effect_is_named(hidden):
    effect, _, _, doc, msg = hidden
    _skip_known_miss(effect, doc, msg)
    assert effect in effects(doc), (msg, doc["findings"])
    check_gain(doc, msg)


@pytest.mark.slow
@pytest.mark.xfail(
    reason="known: on this simulator's noise-free sets the held-out comparison accepted a false "
    "finding beside cubic stiffness and payload (docs/diagnosis.md, 'Rates before and after issue "
    "11'); since the nonlinear models fit their own torque gains, none in the 17 noise-free sets "
    "measured (docs/diagnosis.md, 'Not met'): too few to enforce a per-draw rate under 0.1 %",
    strict=False,
)
def test_nothing_but_the_hidden_effect_is_named(hidden):
    effect, _, _, doc, msg = hidden
    assert effects(doc) == {effect}, (msg, doc["findings"])


@pytest.mark.slow
def test_the_hidden_effect_parameter_is_estimated(hidden):
    effect, o, truth, doc, msg = hidden
    _skip_known_miss(effect, doc, msg)
    p = finding(doc, effect)["params"]
    if effect == "tooth_engagement":
        assert p["period_counts"] == pytest.approx(o.tooth_period_counts, rel=0.03), (msg, p)
    elif effect == "coulomb_friction":
        joint = 0 if o.coulomb_nm[0] else 1
        est = [p["friction_nm"]["theta2"], p["friction_nm"]["thetat"]]
        assert est[joint] > 5 * est[1 - joint], (msg, o.coulomb_nm, p)  # the joint with friction
        assert 0.4 < est[joint] / o.coulomb_nm[joint] < 1.5, (msg, o.coulomb_nm, p)
        # the smoothing is fitted (the plant's own is FRICTION_SMOOTHING_RAD_S; at 0.002 mm noise
        # the bench fitted 0.86-1.09 of it on 6 sets, docs/diagnosis.md)
        eps = p["friction_smoothing_rad_s"] / FRICTION_SMOOTHING_RAD_S
        assert 0.5 < eps < 2.0, (msg, p)
    elif effect == "cubic_stiffness":
        assert p["kappa_per_rad2"] == pytest.approx(o.cubic_stiffness, rel=0.4), (msg, p)
    elif effect == "extra_mode":
        assert p["frequency_hz"] == pytest.approx(o.extra_mode_hz, rel=0.02), (msg, p)
        assert p["damping_ratio"] == pytest.approx(o.extra_mode_damping, rel=0.5), (msg, p)
    elif effect == "payload_change":
        assert sorted(p["heavier_runs"]) == sorted(truth["payload_runs"]), (msg, p)
        assert p["mass_difference_kg"] == pytest.approx(o.payload_kg, rel=0.1), (msg, p)


@pytest.mark.slow
def test_every_finding_carries_checkable_evidence(hidden):
    _, _, _, doc, msg = hidden
    for f in doc["findings"]:
        assert 0.99 <= f["confidence"] <= 1.0, msg
        assert "p = " in f["evidence"], msg


PAIRS = [
    ("tooth_engagement", "coulomb_friction"),
    ("tooth_engagement", "payload_change"),
    ("payload_change", "extra_mode"),
    ("tooth_engagement", "extra_mode"),
]


@pytest.mark.slow
@pytest.mark.xfail(
    reason="known, not yet fixed: on this simulator's sets the held-out comparison can miss the "
    "weaker effect of a pair (docs/diagnosis.md, 'Not met', with the measured rate)",
    strict=False,
)
def test_a_pair_of_effects_is_both_found(tmp_path):
    pair = PAIRS[int(RNG.integers(len(PAIRS)))]
    o, _, doc, msg = diagnose_hidden(tmp_path / "pair", pair)
    assert effects(doc) == set(pair), (msg, doc["findings"])
    check_gain(doc, msg)
    if "tooth_engagement" in pair:
        period = finding(doc, "tooth_engagement")["params"]["period_counts"]
        assert period == pytest.approx(o.tooth_period_counts, rel=0.03), (msg, period)


@pytest.mark.slow
def test_clean_noisy_set_gives_no_finding(tmp_path, capsys):
    options = RecordOptions(
        positions=SIMULATOR_POSITIONS, record_s=SIMULATOR_RECORD_S, seed=11, noise_mm=0.003
    )
    folder, _ = record_hidden(tmp_path / "clean", options)
    report = tmp_path / "report"
    assert cli.main(["diagnose", str(folder), "--json", "--report", str(report)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"baseline", "findings", "extended", "gain"}
    assert set(doc["baseline"]["params"]) == {"c1", "c2", "k1", "k2"}
    assert doc["findings"] == [] and doc["extended"]["effects"] == []
    assert doc["gain"]["relative_improvement"] == 0.0
    text = (report / "report.md").read_text()
    assert "Nothing: no extension lowers the held-out error significantly" in text
