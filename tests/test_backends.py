"""The four backends of `scara run` give the same motion on the same move, through real stacks."""

import json

import pytest

from tools.cli import main
from tools.cmd_run import run_backend


@pytest.fixture(scope="module")
def runs():
    return {b: run_backend(b, "robot1", "original", 8)
            for b in ("sim", "can-emu", "modbus-tcp-emu", "modbus-rtu-emu")}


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
