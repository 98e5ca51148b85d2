"""diagnose-io: modes and rigid-body identification on synthetic systems, real data, and the CLI."""

from __future__ import annotations

import json
import math
import os
import secrets
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import io as sio
from scipy import signal

import tools.cli
from sim_backend.analysis import iodata

TS = 1e-3  # s, the synthetic rigid axis is sampled like EMPS

# Published IDIM-LS model of EMPS (Janot, Gautier, Brunot 2019; /work/shared/data/README.md).
EMPS_PUBLISHED = {"M": 95.1089, "Fv": 203.5034, "Fc": 20.3935}
EMPS_PUBLISHED_VALIDATION_ERROR = 5.98  # % relative error of the force on DATA_EMPS_PULSES.mat
# DaISy flexible robot arm: two lightly damped modes (README), cycles/sample.
DAISY_MODES = (0.059, 0.127)


def shared_data() -> Path:
    return Path(
        os.environ.get("SCARA_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")
    )


def need(relative: str) -> Path:
    path = shared_data() / relative
    if not path.exists():
        pytest.skip(f"real recording {path} is absent (set SCARA_SHARED_DATA to its folder)")
    return path


# --- synthetic systems ------------------------------------------------------------------------


def section(frequency: float, damping: float) -> np.ndarray:
    """1 - 2 r cos(w) q^-1 + r^2 q^-2 for the pole of a mode (cycles/sample, damping ratio)."""
    r = math.exp(-damping * 2 * math.pi * frequency)
    w = 2 * math.pi * frequency * math.sqrt(1 - damping**2)
    return np.array([1.0, -2 * r * math.cos(w), r * r])


def modal_record(seed: int, modes, n: int = 1024, noise: float = 0.01):
    """Band-limited noise through a sum of second-order resonances, plus output noise."""
    rng = np.random.default_rng(seed)
    sections = [section(f, z) for f, z in modes]
    a = np.array([1.0])
    for s in sections:
        a = np.convolve(a, s)
    b = np.zeros(len(a))
    for k in range(len(sections)):
        others = np.array([1.0])
        for j, o in enumerate(sections):
            if j != k:
                others = np.convolve(others, o)
        b += (1 + 0.5 * k) * np.convolve([0.0, 1.0, 0.3 - 0.5 * k], others)[: len(a)]
    lowpass = signal.butter(6, 0.5)
    u = signal.lfilter(*lowpass, rng.normal(size=n))
    y = signal.lfilter(b, a, u)
    return u, y + noise * y.std() * rng.normal(size=n)


def rigid_axis(
    seed: int,
    M=80.0,
    Fv=150.0,
    Fc=15.0,
    offset=-2.0,
    dFv=0.0,
    n=20000,
    force_noise=1.0,
    q_noise=1e-7,
):
    """force = M q'' + Fv q' + dFv |q'| + Fc sign(q') + offset + noise for a smooth q(t)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    parts = [(0.08, 0.4, 0.0), (0.02, 1.3, 0.5), (0.005, 3.1, 1.0)]  # m, Hz, rad
    q = sum(A * np.sin(2 * np.pi * f * t + p) for A, f, p in parts)
    dq = sum(A * 2 * np.pi * f * np.cos(2 * np.pi * f * t + p) for A, f, p in parts)
    ddq = sum(-A * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t + p) for A, f, p in parts)
    force = M * ddq + Fv * dq + dFv * np.abs(dq) + Fc * np.sign(dq) + offset
    return force + force_noise * rng.normal(size=n), q + q_noise * rng.normal(size=n)


def halves(*signals):
    h = len(signals[0]) // 2
    return [part for s in signals for part in (s[:h], s[h:])]


FILTER = iodata.DifferentiationFilter(cutoff_hz=100.0)


def rigid(seed: int, **truth) -> dict:
    f_est, f_val, q_est, q_val = halves(*rigid_axis(seed, **truth))
    return iodata.rigid_report(f_est, q_est, f_val, q_val, TS, FILTER)


def effects(report: dict) -> list[str]:
    return [f["effect"] for f in report["findings"]]


@pytest.fixture
def seed() -> int:
    """A fresh seed per test (``SEED=<n>`` replays one); it is in every assertion message. The
    per-draw failure rates are measured in docs/testing.md (tests/draw_rates.py)."""
    drawn = int(os.environ.get("SEED", secrets.randbits(32)))
    # to the process's stderr (in the report of a failure), never into a test's capsys
    print(f"seed {drawn} (replay: SEED={drawn})", file=sys.__stderr__)
    return drawn


# --- modes --------------------------------------------------------------------------------------


@pytest.mark.parametrize("draw", [0, 1])
def test_two_mode_system_is_recovered(seed: int, draw: int) -> None:
    truth = [(0.07, 0.004), (0.15, 0.01)]
    u_est, u_val, y_est, y_val = halves(*modal_record(seed, truth))
    report = iodata.modes_report(u_est, y_est, u_val, y_val, 1.0, continuous=True)
    modes = report["modes"]
    assert len(modes) == 2, f"seed {seed}: {modes}"
    for m, (f, z) in zip(modes, truth, strict=True):
        assert m["frequency"] == pytest.approx(f, rel=1e-3), f"seed {seed}: {modes}"
        assert m["damping_ratio"] == pytest.approx(z, rel=0.05), f"seed {seed}: {modes}"
    assert effects(report) == ["extra_mode"], f"seed {seed}"
    assert report["fit"]["validation"]["fit_percent"] > 97, f"seed {seed}"  # 1 % output noise


def test_one_mode_system_has_no_extra_mode(seed: int) -> None:
    u_est, u_val, y_est, y_val = halves(*modal_record(seed, [(0.11, 0.006)]))
    report = iodata.modes_report(u_est, y_est, u_val, y_val, 1.0, continuous=True)
    assert report["findings"] == [], f"seed {seed}: {report['findings']}"
    assert [round(m["frequency"], 4) for m in report["modes"]] == [0.11], f"seed {seed}"


def test_modes_in_hz_with_a_sample_period(seed: int) -> None:
    u_est, u_val, y_est, y_val = halves(*modal_record(seed, [(0.07, 0.004), (0.15, 0.01)]))
    report = iodata.modes_report(u_est, y_est, u_val, y_val, 1e-3, continuous=False)
    assert report["frequency_unit"] == "Hz"
    freqs = [m["frequency"] for m in report["modes"]]
    assert freqs == pytest.approx([70.0, 150.0], rel=1e-3), f"seed {seed}: {freqs}"


def test_mode_of_pole_matches_the_continuous_pole() -> None:
    s = complex(-0.02 * 2 * math.pi * 5.0, 2 * math.pi * 5.0 * math.sqrt(1 - 0.02**2))
    z = np.exp(s * 1e-3)
    mode = iodata.mode_of_pole(abs(z), float(np.angle(z)), 1e-3)
    assert (mode.frequency, mode.damping_ratio) == pytest.approx((5.0, 0.02), rel=1e-12)


# --- rigid axis -------------------------------------------------------------------------------


def test_rigid_axis_parameters_are_recovered(seed: int) -> None:
    report = rigid(seed)
    p = report["extended"]["params"]
    assert p["M"] == pytest.approx(80.0, rel=0.02), f"seed {seed}: {p}"
    assert p["Fv"] == pytest.approx(150.0, rel=0.02), f"seed {seed}: {p}"
    assert p["Fc"] == pytest.approx(15.0, rel=0.02), f"seed {seed}: {p}"
    assert p["offset"] == pytest.approx(-2.0, abs=0.1), f"seed {seed}: {p}"
    assert effects(report) == ["coulomb_friction"], f"seed {seed}"
    assert report["findings"][0]["params"]["Fc"] == pytest.approx(15.0, rel=0.02), f"seed {seed}"
    assert report["gain"]["coulomb"] < 0.5 * report["gain"]["baseline"], f"seed {seed}"


@pytest.mark.parametrize("draw", range(4))
def test_clean_linear_axis_gives_no_finding(seed: int, draw: int) -> None:
    report = rigid(seed, Fc=0.0)
    assert report["findings"] == [], f"seed {seed}: {report['findings']}"
    p = report["extended"]["params"]
    assert "Fc" not in p, f"seed {seed}"
    assert (p["M"], p["Fv"]) == pytest.approx((80.0, 150.0), rel=0.02), f"seed {seed}: {p}"


@pytest.mark.parametrize("draw", range(3))
def test_symmetric_friction_is_not_called_asymmetric(seed: int, draw: int) -> None:
    assert "asymmetric_friction" not in effects(rigid(seed)), f"seed {seed}"


def test_asymmetric_viscous_friction_is_found(seed: int) -> None:
    report = rigid(seed, dFv=30.0)
    assert set(effects(report)) == {"coulomb_friction", "asymmetric_friction"}, f"seed {seed}"
    p = report["extended"]["asymmetric"]["params"]
    assert (p["Fv+"], p["Fv-"]) == pytest.approx((180.0, 120.0), rel=0.02), f"seed {seed}: {p}"
    assert (p["Fc+"], p["Fc-"]) == pytest.approx((13.0, 17.0), abs=0.3), f"seed {seed}: {p}"  # Fc +/- offset
    assert report["fit"]["model"] == "asymmetric", f"seed {seed}"
    assert report["gain"]["asymmetric"] < report["gain"]["coulomb"], f"seed {seed}"


def test_force_on_the_axis_is_subtracted_when_the_data_say_so(seed: int) -> None:
    force, q = rigid_axis(seed)
    pulses = np.where((np.arange(len(q)) // 500) % 2 == 1, 8.0, 0.0)
    f_est, f_val, q_est, q_val, _, p_val = halves(force, q, pulses)
    on_axis = iodata.rigid_report(f_est, q_est, f_val - p_val, q_val, TS, FILTER, p_val)
    assert on_axis["external_force"]["on_axis"], f"seed {seed}"
    inside = iodata.rigid_report(f_est, q_est, f_val, q_val, TS, FILTER, p_val)
    assert not inside["external_force"]["on_axis"], f"seed {seed}"
    for report in (on_axis, inside):
        assert report["fit"]["validation"]["relative_error_percent"] == pytest.approx(
            inside["fit"]["validation"]["relative_error_percent"], rel=0.05
        ), f"seed {seed}"


# --- real data ---------------------------------------------------------------------------------


def test_daisy_robot_arm_modes() -> None:
    data = iodata.load_signals(need("daisy_robot_arm/robot_arm.dat"))
    u_est, u_val, y_est, y_val = halves(data.get("0"), data.get("1"))
    report = iodata.modes_report(u_est, y_est, u_val, y_val, 1.0, continuous=True)
    modes = report["modes"]
    assert [m["frequency"] for m in modes] == pytest.approx(DAISY_MODES, rel=0.03)
    assert all(m["damping_ratio"] < 0.02 for m in modes)
    assert report["fit"]["validation"]["fit_percent"] > 90
    assert {entry["order"] for entry in report["n4sid"]} >= {4, 8}


def test_emps_rigid_model_matches_published_idim_ls() -> None:
    est = iodata.load_signals(need("emps/DATA_EMPS.mat"))
    val = iodata.load_signals(need("emps/DATA_EMPS_PULSES.mat"))
    ts = est.sample_period()
    report = iodata.rigid_report(
        est.scalar("gtau") * est.get("vir"),
        est.get("qm"),
        val.scalar("gtau") * val.get("vir"),
        val.get("qm"),
        ts,
        iodata.DifferentiationFilter(cutoff_hz=100.0),
        val.get("pulses_N"),
    )
    assert "coulomb_friction" in effects(report)
    params = report["extended"]["params"]
    for name, published in EMPS_PUBLISHED.items():
        assert params[name] == pytest.approx(published, rel=0.10)
    fit = report["extended"]["fit"]
    assert fit["estimation"]["relative_error_percent"] < 4.5  # published 4.08 %
    assert fit["validation"]["relative_error_percent"] < 6.5  # published 5.98 %
    assert "asymmetric_friction" in effects(report)
    assert report["gain"]["asymmetric"] < EMPS_PUBLISHED_VALIDATION_ERROR


# --- CLI ----------------------------------------------------------------------------------------


@pytest.fixture
def scara(monkeypatch, capsys):
    """Run ``scara diagnose-io ...`` through the real entry point; return (code, out, err)."""
    monkeypatch.setattr(tools.cli, "SUBCOMMANDS", ["tools.cli.diagnose_io"])

    def call(*argv: str) -> tuple[int, str, str]:
        code = tools.cli.main(["diagnose-io", *map(str, argv)])
        out, err = capsys.readouterr()
        return code, out, err

    return call


@pytest.fixture
def rigid_mat(tmp_path: Path, seed: int) -> Path:
    force, q = rigid_axis(seed)
    path = tmp_path / "axis.mat"
    sio.savemat(path, {"vir": force / 20.0, "gtau": 20.0, "qm": q, "t": np.arange(len(q)) * TS})
    return path


def one_line_error(code: int, out: str, err: str, *words: str) -> None:
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("scara diagnose-io: error: ")
    assert "Traceback" not in err
    for word in words:
        assert word in err


def test_cli_missing_file(scara, tmp_path: Path) -> None:
    one_line_error(
        *scara(tmp_path / "none.mat", "--input", "vir", "--output", "qm"),
        "none.mat",
        "no such file",
    )


@pytest.mark.parametrize(
    "flag, name", [("--input", "voltage"), ("--output", "position"), ("--input-gain", "gain")]
)
def test_cli_unknown_variable(scara, rigid_mat: Path, flag: str, name: str) -> None:
    argv = {"--input": "vir", "--output": "qm", "--input-gain": "gtau"} | {flag: name}
    one_line_error(*scara(rigid_mat, *[x for kv in argv.items() for x in kv]), repr(name), "gtau, qm, t, vir")


def test_cli_unknown_column_of_a_dat_file(scara, tmp_path: Path) -> None:
    path = tmp_path / "arm.dat"
    np.savetxt(path, np.ones((100, 2)))
    one_line_error(*scara(path, "--input", "0", "--output", "2"), "no column '2'")


def test_cli_not_a_table(scara, tmp_path: Path) -> None:
    path = tmp_path / "notes.csv"
    path.write_text("u,y\n1,2\nthree,4\n")
    one_line_error(*scara(path, "--input", "u", "--output", "y"), "not a numeric table")


def test_cli_rigid_json_on_a_mat_file(scara, rigid_mat: Path, seed: int) -> None:
    code, out, _ = scara(rigid_mat, "--input", "vir", "--input-gain", "gtau", "--output", "qm", "--json")
    assert code == 0, f"seed {seed}"
    report = json.loads(out)
    assert report["model"] == "rigid", f"seed {seed}"
    assert [f["effect"] for f in report["findings"]] == ["coulomb_friction"], f"seed {seed}"
    assert report["extended"]["params"]["M"] == pytest.approx(80.0, rel=0.02), f"seed {seed}"
    assert set(report["fit"]) >= {"estimation", "validation"}
    assert report["data"]["sample_period_s"] == pytest.approx(TS)


def test_cli_modes_table_on_a_csv_file(scara, tmp_path: Path, seed: int) -> None:
    u, y = modal_record(seed, [(0.07, 0.004), (0.15, 0.01)])
    path = tmp_path / "arm.csv"
    np.savetxt(path, np.column_stack([u, y]), delimiter=",", header="u,y", comments="")
    code, out, _ = scara(path, "--input", "u", "--output", "y", "--ts", "1")
    assert code == 0, f"seed {seed}"
    assert out.startswith("model: modes"), f"seed {seed}"
    assert "extra_mode" in out and "N4SID order 4" in out, f"seed {seed}: {out}"
