"""The four backends of `scara run` give the same motion on the same move, through real stacks."""

import json

import pytest

from tools.cli import main
from tools.runners.backend_move import run_backend


@pytest.fixture(scope="module")
def runs():
    return {
        b: run_backend(b, "robot1", "original", 8)
        for b in ("sim", "can-emu", "modbus-tcp-emu", "modbus-rtu-emu")
    }


def test_same_motion_on_every_backend(runs):
    ref = runs["sim"]
    assert ref["faults"] == "" and ref["amplitude_mm"] > 0.1
    for name, doc in runs.items():
        assert doc["faults"] == "", (name, doc["faults"])
        # Completion: the same move, within one link cycle.
        assert abs(doc["completion_s"] - ref["completion_s"]) <= doc["period_s"] + 1e-9, name
        # Amplitude: CAN rounds torque to per-mille of rated (+4..6 %); Modbus streams
        # setpoints every 5 / 10 ms and the drive interpolates them, which damps the 18 Hz
        # mode by about 3 % / 10 % (docs/can.md, docs/modbus.md). 20 % covers all of them.
        assert doc["amplitude_mm"] == pytest.approx(ref["amplitude_mm"], rel=0.20), name


def test_link_statistics_are_reported(runs):
    for name in ("can-emu", "modbus-tcp-emu", "modbus-rtu-emu"):
        link = runs[name]["link"]
        assert link["frames_sent"] > 100 and link["errors"] == 0, name


def test_scara_run_json_and_bad_backend(capsys):
    assert main(["run", "--backend", "sim", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["backend"] == "sim" and doc["amplitude_mm"] > 0
    assert main(["run", "--backend", "carrier-pigeon"]) == 2
    assert "unknown backend" in capsys.readouterr().err
    assert main(["run", "--backend", "modbus-tcp:127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "127.0.0.1:1" in err and "Traceback" not in err


def test_can_log_recorded_and_replayed_into_the_simulator(tmp_path, capsys):
    log = tmp_path / "run.blf"
    doc = run_backend("can-emu", "robot1", "original", 0, can_log=str(log))
    assert log.exists() and doc["faults"] == ""
    assert (
        main(["replay", str(log), "--simulate", "robot1", "--json", "--csv", str(tmp_path / "run.csv")]) == 0
    )
    rep = json.loads(capsys.readouterr().out)
    assert abs(rep["cycles"] - doc["link"]["cycles"]) <= 2
    assert max(rep["missing_tpdo"]) <= 2 and max(rep["missing_rpdo"]) <= 2
    # The recorded positions end on the commanded stop, and the replay follows them.
    assert rep["position_counts_first_last"][1][1] == pytest.approx(doc["stop_counts"], abs=2)
    assert max(abs(e) for e in rep["simulated"]["position_error_counts"]) <= 3
    # The vibration the log implies is the run's, to the replay's tracking error.
    assert rep["simulated"]["amplitude_mm"] == pytest.approx(doc["amplitude_mm"], rel=0.5)
    assert (tmp_path / "run.csv").read_text().startswith("t_s,")
    assert main(["replay", str(tmp_path / "missing.blf")]) == 2
    assert main(["run", "--backend", "sim", "--can-log", str(tmp_path / "x.blf")]) == 2
