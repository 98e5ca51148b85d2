"""``scara run --stop-at``: stops at random instants of the standard move through the lock-step
backends (the simulator, the CAN emulator, the Modbus emulators in interpolated position),
measured from what the drives were sent.

The figures come from ``tools.runners.stops`` (finite differences of the recorded commands, the
distance to the planned path); profile position (the drive runs the move itself) and the real
links are refused with a clear message (not covered yet: docs/controller.md).
"""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tools.cli import main
from tools.runners.backend_move import run_backend

SLACK = 1e-6
EXAMPLES = {"sim": 6, "can-emu": 3, "modbus-tcp-emu": 2}


def _check(doc: dict, kind: str, stop_at: float) -> None:
    stop = doc["stop"]
    why = f"{doc['backend']} {doc['preset']} position {doc['stop_counts']} {kind} at {stop_at:.4f} s: {stop}"
    assert doc["faults"] == "", why
    if stop.get("note"):  # requested after the move's own end: nothing to stop
        return
    on_tick = max(1e-3, doc["period_s"] / 2 + 1e-9)  # the request lands on a tick of the link's cycle
    assert stop["kind"] == kind and stop["requested_s"] == pytest.approx(stop_at, abs=on_tick), why
    assert stop["standstill_s"] >= stop["requested_s"] and stop["duration_s"] >= 0, why
    assert stop["peak_accel_ratio"] <= 1 + SLACK and stop["peak_jerk_ratio"] <= 1 + SLACK, why
    assert stop["path_deviation_counts"] <= 1.0, why
    assert stop["residual_amplitude_mm"] is not None and stop["residual_amplitude_mm"] >= 0, why


@pytest.mark.slow
@pytest.mark.parametrize("backend", sorted(EXAMPLES))
def test_stops_at_random_instants_stay_within_limits_and_on_the_path(backend) -> None:
    @settings(max_examples=EXAMPLES[backend], deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(
        stop_at=st.floats(0.005, 0.95),
        kind=st.sampled_from(["quick", "category1"]),
        preset=st.sampled_from(["original", "smoother", "pid_tuning"]),
        position=st.integers(0, 15),
    )
    def run(stop_at, kind, preset, position) -> None:
        doc = run_backend(backend, "robot1", preset, position, stop_at_s=stop_at, stop_kind=kind)
        _check(doc, kind, stop_at)

    run()


def test_scara_run_stop_json_and_refusals(capsys) -> None:
    assert main(["run", "--backend", "sim", "--stop-at", "0.4", "--stop-kind", "estop", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    stop = doc["stop"]
    assert stop["kind"] == "estop" and stop["fault"].startswith("ESTOP")
    assert stop["peak_accel_ratio"] is None and stop["deviation_measured_on"] == "encoders"
    # torque off leaves the path: the e-stop's measured deviation is far above a count
    assert stop["path_deviation_counts"] > 1.0 and stop["duration_s"] > 0
    assert main(["run", "--backend", "sim", "--stop-at", "-1"]) == 2
    assert "--stop-at must be a positive" in capsys.readouterr().err
    assert main(["run", "--backend", "modbus-tcp-emu?mode=profile", "--stop-at", "0.2"]) == 2
    err = capsys.readouterr().err
    assert "--stop-at runs on the lock-step backends" in err and "Traceback" not in err


def test_a_quick_stop_through_the_modbus_emulator(capsys) -> None:
    """A stop mid-cruise through the emulated Modbus drive (5 ms cycle): on the path, within the
    limits (checked on the host's commands at the link cycle), the residual on the 1 ms laser."""
    assert main(["run", "--backend", "modbus-tcp-emu", "--stop-at", "0.4", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    _check(doc, "quick", 0.4)
    assert doc["stop"]["duration_s"] > 0.05, doc["stop"]  # a stop, not the move's end


def test_scara_stops_sweep_json(capsys) -> None:
    assert main(["stops", "--method", "original", "--no-sim", "--step-ms", "50", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["method"] == "original" and row["stops"] == 19  # every 50 ms of the 0.916 s move
    assert row["peak_accel_ratio"] <= 1 + SLACK and row["peak_jerk_ratio"] <= 1 + SLACK
    # within the limits no stop beats the one-axis minimum (to the tick the rest is counted on)
    assert 0.98 <= row["ratio_median"] <= row["ratio_p95"] <= row["ratio_max"]
    assert main(["stops", "--step-ms", "0"]) == 2
