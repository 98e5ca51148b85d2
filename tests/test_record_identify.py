"""scara record and scara identify: the recorded set, recovery of c1 c2 k1 k2, validation, the CLI.

The sets are recorded once per module (12 stop positions, 0.6 s after completion: the recovery
targets hold with far fewer runs than the default 48, and the suite stays fast).
"""

from __future__ import annotations

import csv
import json
import math
import os
import secrets
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from sim_backend.analysis.identify import B_ACCEL, C_OUT, identify, responses
from sim_backend.measurement import read_set, write_set
from sim_backend.physics.arm import IDENTIFIED, TABLE1, discretize, modes, state_space
from tools import cli
from tools.studies.record import RecordOptions, record_set, record_truth

POSITIONS = 12
RECORD_S = 0.6
PARAMS = ("c1", "c2", "k1", "k2")
#: the laser noise of the noisy set (the clean set and the payload subset's size do not depend on
#: it); per-draw failure rates in docs/testing.md
SEED = int(os.environ.get("SEED", secrets.randbits(32)))  # fresh per run; SEED=<n> replays one


@pytest.fixture(autouse=True)
def _show_seed() -> None:
    print(f"SEED={SEED}")  # in the captured output of any failure


def _errors(ident, truth) -> dict[str, float]:
    return {k: getattr(ident.belts, k) / truth["belts"][k] - 1 for k in PARAMS}


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    path = tmp_path_factory.mktemp("clean")
    opts = RecordOptions(positions=POSITIONS, record_s=RECORD_S, seed=SEED)
    record_set(opts, path)
    return path, record_truth(opts)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory, clean):
    """Laser noise of 1 % of the vibration amplitude (the largest |tip| in the fit window)."""
    mset = read_set(clean[0])
    amp_mm = max(np.max(np.abs(r.extra["tip_mm"][r.t_s >= 0.06])) for r in mset.runs)
    path = tmp_path_factory.mktemp("noisy")
    opts = RecordOptions(positions=POSITIONS, record_s=RECORD_S, seed=SEED, noise_mm=0.01 * amp_mm)
    record_set(opts, path)
    return path, record_truth(opts), amp_mm


def test_record_writes_the_format_and_keeps_the_truth_apart(clean):
    path, truth = clean
    mset = read_set(path)
    assert len(mset.runs) == POSITIONS
    stops = [r.stop_counts for r in mset.runs]
    assert np.all(np.diff(stops) == 71)  # 0.015 in at 4736 counts/in
    assert mset.tooth_spans_counts == {"B2": 571.0}
    assert mset.laser_radius_m == pytest.approx(0.30)
    for r in mset.runs:
        assert r.t_s[0] == 0.0 and r.t_s[-1] == pytest.approx(RECORD_S)
        assert {"cmd_counts", "enc_counts", "tip_mm", "torque_cmd", "torque_cmd_t"} <= set(r.extra)
    with open(path / "runs.csv") as f:
        assert next(csv.reader(f)) == ["run", "stop_counts", "phi_rad"]  # nothing hidden leaks here
    assert truth["belts"] == {"c1": 0.293, "c2": 0.1, "k1": 439.0, "k2": 167.5}
    assert all(
        v == 0 or k in ("tooth_period_counts", "extra_mode_damping")
        for k, v in truth["effects"].items()
        if not isinstance(v, list)
    )


def test_payload_runs_are_a_seeded_subset(tmp_path):
    opts = RecordOptions(positions=10, payload_kg=0.1, payload_fraction=0.4, seed=SEED)
    from tools.studies.record import payload_runs, robot_for, with_payload

    chosen = payload_runs(opts)
    assert sum(chosen) == 4 and chosen == payload_runs(opts), f"SEED={SEED}: {chosen}"
    g = with_payload(robot_for(opts), 0.1).geometry
    assert g.mt == pytest.approx(TABLE1.mt + 0.1)
    assert g.It == pytest.approx(TABLE1.It + 0.1 * TABLE1.lt**2)


def test_responses_equal_powers_of_the_exact_discretization():
    """The eigenvector form of the free and forced responses against arm.discretize's Ad, Bd."""
    a, _ = state_space(TABLE1, IDENTIFIED, 0.66)
    ad, bd = discretize(a, B_ACCEL, 1e-3)
    rng = np.random.default_rng(SEED)
    n = 300
    u = rng.normal(size=(n, 4))
    u[0] = 0.0
    x0 = rng.normal(size=4)
    lin = np.concatenate([x0, [0.7, -1.3, 0.2, 0.5]])
    x = x0.copy()
    y_ref = np.empty((n, 2))
    for k in range(n):
        if k:
            x = ad @ x + bd @ (u[k] * lin[4:])
        y_ref[k] = C_OUT @ x
    basis = responses(a[None], C_OUT, 1e-3, n, B_ACCEL, u[None])[0]
    y = np.einsum("noi,i->no", basis, lin)
    np.testing.assert_allclose(y, y_ref, rtol=1e-9, atol=1e-12 * np.abs(y_ref).max())


def test_identify_recovers_the_belts_within_1_percent_noise_free(clean):
    path, truth = clean
    ident = identify(read_set(path))
    err = _errors(ident, truth)
    assert max(abs(e) for e in err.values()) < 0.01, err
    assert ident.uses_inputs
    assert ident.back.mean_theta_ee > 99.0 and ident.cross.mean_theta_ee > 99.0
    assert len(ident.test) == POSITIONS // 4


def test_identify_starts_from_the_data_modes(clean):
    """The start comes from the data (ESPRIT): its modes are those of the true belts."""
    path, truth = clean
    mset = read_set(path)
    ident = identify(mset)
    phi = float(np.mean([r.phi_rad for r in mset.runs]))
    true_modes = modes(TABLE1, IDENTIFIED, phi)
    for est, ref in zip(ident.start["modes"], true_modes, strict=True):
        assert est["frequency_hz"] == pytest.approx(ref.frequency_hz, rel=0.05)


def test_identify_within_5_percent_at_1_percent_laser_noise(noisy):
    path, truth, _ = noisy
    ident = identify(read_set(path))
    err = _errors(ident, truth)
    assert max(abs(e) for e in err.values()) < 0.05, f"SEED={SEED}: {err}"
    # the standard errors are of the right size: every error within 5 of them
    for k in PARAMS:
        assert abs(err[k]) * truth["belts"][k] < 5 * ident.std_errors[k] + 1e-3 * truth["belts"][k], (
            f"SEED={SEED}: {k} error {err[k]:+.4f}, standard error {ident.std_errors[k]:.4g}"
        )


def test_free_decay_is_the_papers_model_and_is_biased_by_motor_dither(clean):
    """Without the motor torques the fit is the paper's U = 0 model; the simulated motors keep
    dithering by a count at rest, so that model misses part of the record (docs/diagnosis.md)."""
    path, truth = clean
    ident = identify(read_set(path), use_inputs=False)
    assert not ident.uses_inputs
    err = _errors(ident, truth)
    assert max(abs(err["k1"]), abs(err["k2"])) < 0.02
    assert ident.back.mean_theta_ee < 95.0


def test_cli_identify_json_and_plot(clean, tmp_path, capsys):
    png = tmp_path / "fig5.png"
    assert cli.main(["identify", str(clean[0]), "--json", "--plot", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["params"]) == set(PARAMS)
    assert doc["cross_validation"]["fit_percent_theta_ee"] > 99
    # a clean set converges in Levenberg-Marquardt's first stage: no BFGS crossing
    assert doc["evaluations"]["levenberg_marquardt"] > 0 and doc["evaluations"]["bfgs"] == 0, doc[
        "evaluations"
    ]
    assert png.stat().st_size > 10000


def test_cli_identify_bode(clean, tmp_path, capsys):
    """--bode: the model's modes at the run's phi are the true belts' (within 1 %), and the free
    response's spectrum of data and model peak at the same line, next to the lower mode."""
    from sim_backend.physics.arm import BeltParams
    from tools.reports.identify import frequency_response

    png = tmp_path / "bode.png"
    assert cli.main(["identify", str(clean[0]), "--json", "--bode", str(png)]) == 0
    bode = json.loads(capsys.readouterr().out)["bode"]
    assert png.stat().st_size > 10000 and bode["path"] == str(png)
    mset = read_set(clean[0])
    run = next(r for r in mset.runs if r.run == bode["run"])
    truth = modes(mset.geometry, BeltParams(**clean[1]["belts"]), run.phi_rad)
    for got, want in zip(bode["model_modes_hz"], (m.frequency_hz for m in truth), strict=True):
        assert abs(got / want - 1) < 0.01, (bode, truth)
    assert bode["data_peak_hz"] == bode["model_peak_hz"], bode
    assert abs(bode["data_peak_hz"] - truth[0].frequency_hz) <= 1.5 * bode["spectral_resolution_hz"], bode

    # the response itself against SciPy's, one input at a time (an independent computation)
    import scipy.signal

    a = np.array([[0.0, 1.0], [-400.0, -2.0]])
    b = np.array([[0.0, 0.3], [1.0, 0.5]])
    c = np.array([[1.0, 0.0]])
    f = np.array([0.5, 3.0, 3.2, 10.0])
    h = frequency_response(a, b, c, f)
    s = 2j * np.pi * f
    for k in range(2):
        num, den = scipy.signal.ss2tf(a, b, c, [[0.0, 0.0]], input=k)
        np.testing.assert_allclose(h[:, 0, k], np.polyval(num[0], s) / np.polyval(den, s), rtol=1e-10)


def _corrupt(src, dst, line_no: int, column: str, value: str):
    shutil.copytree(src, dst)
    p = dst / "samples.csv"
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    cells = lines[line_no - 1].split(",")
    cells[head.index(column)] = value
    lines[line_no - 1] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("command", ["identify", "diagnose"])
def test_cli_bad_set_exits_2_naming_file_row_rule(clean, tmp_path, capsys, command):
    bad = tmp_path / "bad"
    _corrupt(clean[0], bad, 5, "theta_ee_rad", "nan")
    assert cli.main([command, str(bad)]) == 2
    err = capsys.readouterr().err
    assert "samples.csv row 5" in err and "rule:" in err and "Traceback" not in err
    assert cli.main([command, str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_cli_record_rejects_bad_options(tmp_path, capsys):
    assert cli.main(["record", str(tmp_path / "x"), "--coulomb", "0.1"]) == 2
    assert "--coulomb" in capsys.readouterr().err
    assert cli.main(["record", str(tmp_path / "x"), "--positions", "1"]) == 2
    assert cli.main(["record", str(tmp_path / "x"), "--extra-mode", "a,b"]) == 2
    assert not (tmp_path / "x").exists()


def test_noise_free_clean_set_gives_no_finding(clean, tmp_path):
    from sim_backend.analysis.diagnosis import diagnose

    folder = tmp_path / "set"
    shutil.copytree(clean[0], folder)
    assert sorted(p.name for p in folder.iterdir()) == ["meta.json", "runs.csv", "samples.csv"]
    diag = diagnose(read_set(folder))
    assert diag.as_json()["findings"] == []
    assert math.isclose(diag.as_json()["gain"]["relative_improvement"], 0.0)


def _noisy_errors(clean_path, truth: dict, amp_mm: float, seed: int) -> tuple[float, float]:
    """(largest relative error, largest error in standard errors) of the noisy test for ``seed``.

    The noisy set is the clean one plus the recorder's laser noise (tools/studies/record.py: a
    generator seeded by (seed, run), theta2 then theta_ee): the same numbers as recording it."""
    mset = read_set(clean_path)
    noise_rad = 0.01 * amp_mm / (mset.laser_radius_m * 1000.0)
    for i, r in enumerate(mset.runs):
        rng = np.random.default_rng([seed, i])
        r.theta2_rad = r.theta2_rad + rng.normal(0.0, noise_rad, r.t_s.size)
        r.theta_ee_rad = r.theta_ee_rad + rng.normal(0.0, noise_rad, r.t_s.size)
    with tempfile.TemporaryDirectory() as tmp:
        write_set(Path(tmp) / "set", mset)
        ident = identify(read_set(Path(tmp) / "set"))
    err = _errors(ident, truth)
    excess = max(
        (abs(err[k]) * truth["belts"][k] - 1e-3 * truth["belts"][k]) / ident.std_errors[k] for k in PARAMS
    )
    return max(abs(e) for e in err.values()), excess


if __name__ == "__main__":  # the per-draw rate of test_identify_within_5_percent_at_1_percent_laser_noise
    import sys

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    with tempfile.TemporaryDirectory() as tmp:
        clean_path = Path(tmp) / "clean"
        opts = RecordOptions(positions=POSITIONS, record_s=RECORD_S, seed=SEED)
        record_set(opts, clean_path)
        mset = read_set(clean_path)
        amp_mm = max(np.max(np.abs(r.extra["tip_mm"][r.t_s >= 0.06])) for r in mset.runs)
        noisy_opts = RecordOptions(positions=POSITIONS, record_s=RECORD_S, seed=SEED, noise_mm=0.01 * amp_mm)
        recorded = record_set(noisy_opts, Path(tmp) / "noisy")  # once: the re-noised set is this one
        again = read_set(clean_path)
        noise_rad = 0.01 * amp_mm / (again.laser_radius_m * 1000.0)
        for i, (r, want) in enumerate(zip(again.runs, recorded.runs, strict=True)):
            rng = np.random.default_rng([SEED, i])
            np.testing.assert_array_equal(
                r.theta2_rad + rng.normal(0.0, noise_rad, r.t_s.size), want.theta2_rad
            )
        truth = record_truth(noisy_opts)
        results = [_noisy_errors(clean_path, truth, amp_mm, secrets.randbits(32)) for _ in range(n)]
    rel = np.array([r[0] for r in results])
    sig = np.array([r[1] for r in results])
    print(
        f"{n} fresh draws: largest relative error median {100 * np.median(rel):.2f} %, max "
        f"{100 * rel.max():.2f} % (bound 5 %); largest error in standard errors median "
        f"{np.median(sig):.2f}, max {sig.max():.2f} (bound 5); {int(np.sum((rel >= 0.05) | (sig >= 5)))} fail"
    )
