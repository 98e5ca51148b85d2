"""The rotated held-out test (``gain.Rotation``) on the independent plant (tests/independent_plant.py).

Every run is held out exactly once and the single split is one of the folds; a wrong extension on
clean sets stays rejected; a payload on a few runs, which the single split's six held-out runs
often leave open, is found by the rotation. Seeds come from a fresh random source on every run
(``secrets.randbits``) and every assert message carries the seed; the rates the draws rely on
were measured by ``python -m tools.studies.rotation_power`` (docs/diagnosis.md, "The rotated
held-out test").
"""

from __future__ import annotations

import secrets

import numpy as np

from sim_backend.analysis.diagnosis import extensions, gain
from sim_backend.analysis.identify import identify
from sim_backend.measurement import read_set
from tools.studies import rotation_power

RUNS = 24  # six held-out runs on the single split: where it lacks power


def _base(tmp_path, case: str, seed: int):
    folder = tmp_path / f"set-{seed}"
    truth = rotation_power.make(folder, case, seed, RUNS)
    return truth, identify(read_set(folder))


def test_every_run_is_held_out_once_and_the_single_split_is_a_fold(tmp_path):
    seed = secrets.randbits(32)
    truth, base = _base(tmp_path, "payload_few", seed)
    rot = gain.Rotation(base)
    ids = sorted(r.run for r in base.train + base.test)
    held = [rot.runs[i].run for fold in rot.folds for i in fold]
    assert sorted(held) == ids and len(held) == len(set(held)), f"seed {seed}: {rot.folds}"
    assert rot.single is not None, f"seed {seed}"
    assert [rot.runs[i].run for i in rot.folds[rot.single]] == [r.run for r in base.test], f"seed {seed}"
    for j in range(len(rot.folds)):
        fb = rot.fold_base(j)
        train, test = {r.run for r in fb.train}, {r.run for r in fb.test}
        assert not train & test and sorted(train | test) == ids, f"seed {seed}, fold {j}"
        assert fb.lin_train.shape[0] == len(fb.train), f"seed {seed}, fold {j}"
    # a rotated comparison covers every run once, in stop order, and its single-split fold is
    # that split's own comparison, not refitted
    ref = extensions.baseline_model(base)
    fm = extensions.fit_model(base, extensions.ModelSpec(heavier_runs=frozenset(truth.payload_runs)), ref)
    lin_r, y_r = gain.fitted_arrival(base, ref, base.test)
    lin_e, y_e = gain.fitted_arrival(base, fm, base.test, (lin_r,))
    single = gain.compare("payload_change", base, ref, fm, y_r, y_e, gain.METRIC_DYNAMICS)
    c = rot.compare("payload_change", ref, fm, (y_r, y_e, lin_r, lin_e))
    assert c is not None, f"seed {seed}"
    assert list(c.runs) == [r.run for r in rot.runs] and c.test == gain.TEST_ROTATED, f"seed {seed}"
    err_r = dict(zip(c.runs, c.err_reference, strict=True))
    err_e = dict(zip(c.runs, c.err_extended, strict=True))
    for run, er, ee in zip(single.runs, single.err_reference, single.err_extended, strict=True):
        assert err_r[run] == er and err_e[run] == ee, f"seed {seed}, run {run}"
    # the other folds are refitted: Eq. (5) and the payload model once each per fold (cached)
    others = [j for j in range(len(rot.folds)) if j != rot.single]
    assert set(rot._fits) == {(j, s) for j in others for s in (ref.spec, fm.spec)}, f"seed {seed}"
    for j in others:
        assert rot.fold_base(j).belts != base.belts, f"seed {seed}, fold {j}"
        assert not np.array_equal(rot._fits[(j, fm.spec)][0].theta, fm.theta), f"seed {seed}, fold {j}"


def test_a_wrong_extension_stays_rejected_on_clean_sets(tmp_path):
    # A payload on a random half of the runs of a clean set, compared rotated whatever the single
    # split says: measured significant in 0 of the study's clean draws (docs/diagnosis.md); three
    # draws, at most one: a failure needs two in three.
    seeds = [secrets.randbits(32) for _ in range(3)]
    hits = []
    for seed in seeds:
        truth, base = _base(tmp_path, "none", seed)
        row = rotation_power.compare_both(base, "payload_random", truth, np.random.default_rng(seed))
        if row["rotated"] is not None and row["rotated"]["sig"]:
            hits.append((seed, row))
    assert len(hits) <= 1, f"seeds {seeds}: {hits}"


def test_a_payload_on_few_runs_is_found_by_the_rotation(tmp_path):
    # The plant's payload (50-200 g) on 15 % of 24 runs: the single split's six held-out runs
    # carry 0-2 heavier ones and leave it open (p 0.01-0.03) on about half of the draws; the
    # rotation, with every heavier run held out once, names it (study rates in docs/diagnosis.md).
    # Three draws, at least two found by diagnose's rule; each found one with a rotated p below
    # the threshold where the rotation decided.
    seeds = [secrets.randbits(32) for _ in range(3)]
    rows = []
    for seed in seeds:
        truth, base = _base(tmp_path, "payload_few", seed)
        rows.append(rotation_power.compare_both(base, "payload_true", truth, np.random.default_rng(seed)))
    found = [r["rule"] for r in rows]
    assert sum(found) >= 2, f"seeds {seeds}: {rows}"
    for seed, r in zip(seeds, rows, strict=True):
        if r["undecided"] and r["rule"]:
            assert r["rotated"]["p"] <= gain.ALPHA_GAIN < r["single"]["p"], f"seed {seed}: {r}"
