"""The tuning console, driven headless through Textual's pilot on the simulator backend.

The loop really runs on the wall clock in its own thread, so every wait is on a condition (with a
generous timeout), never a fixed sleep: the assertions are on states and files, not on timing.
The test move is shortened (T 10 deg, 0.3 s record) to keep the file well under a minute.
"""

import asyncio
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

import pytest
from textual.widgets import Input

from controller import config as ccfg
from controller.faults import Fault
from controller.loop import Mode
from sim_backend.measurement import read_set
from sim_backend.physics.arm import IDENTIFIED
from sim_backend.physics.robots import ROBOT1
from tools.backends.registry import open_backend
from tools.cli import build_parser
from tools.cli import main as cli_main
from tools.console.app import ConfirmReset, ConsoleApp, Scope, braille
from tools.console.engine import (
    ConsoleEngine,
    Figures,
    MoveSettings,
    build_engine,
    default_options,
    improvement,
    set_switch_interval,
)
from tools.files import load_config, save_atomic
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

SIZE = (160, 48)


# Robot1 without its tooth ripple: the simulator holds the ripple torque over each step, which
# pumps energy into a disabled (free) R motor until it spins out of its limits within seconds of
# sitting disabled, so a test's wall-clock pauses would decide whether "enable" faults.
ROBOT = ROBOT1.with_effects(tooth_strength_nm=0.0)


def _engine(tmp_path):
    cfg = controller_config(ROBOT, "original")
    start, _ = standard_targets(ROBOT, stop_positions_counts(ROBOT)[0])
    session = open_backend("sim", ROBOT, cfg, start)
    e = ConsoleEngine(
        session,
        ROBOT,
        default_options("sim", None, None),
        move=MoveSettings(t_deg=10.0, position=3, record_s=0.3, dwell_s=0.1),
        config_path=tmp_path / "console.toml",
        captures_dir=tmp_path / "captures",
        preset="original",
    )
    e.start()
    return e


async def _until(pilot, cond, timeout=15.0, what="", progress=None):
    """Wait for ``cond``; with ``progress`` (a callable), ``timeout`` is the longest wait without
    its value changing (a loaded machine makes a long sequence slow, not stuck)."""
    t0 = time.monotonic()
    seen = progress() if progress is not None else None
    while not cond():
        if progress is not None and progress() != seen:
            seen, t0 = progress(), time.monotonic()
        if time.monotonic() - t0 > timeout:
            e = pilot.app.engine
            raise AssertionError(f"timed out waiting for {what}: {e.messages[-6:]}, {e.mode}")
        await pilot.pause(0.03)


def _log(app) -> str:
    return "\n".join(text for _, text in app.engine.messages)


async def _settle(min_sleep: float = 0.0, max_sleep: float = 1.0) -> None:
    await asyncio.sleep(0.02)


@pytest.fixture(autouse=True)
def _pilot_does_not_wait_for_an_idle_process(monkeypatch):
    """The pilot waits (up to 1 s, twice per key) for the process's CPU time to stop advancing; the
    control loop thread never lets it, by design. The pilot still waits for the screen to have
    processed every message (``_wait_for_screen``); only the CPU-idle heuristic is replaced."""
    import textual.app
    import textual.pilot

    monkeypatch.setattr(textual.pilot, "wait_for_idle", _settle)
    monkeypatch.setattr(textual.app, "wait_for_idle", _settle)


def _drive(tmp_path, scenario):
    engine = _engine(tmp_path)
    app = ConsoleApp(engine)

    async def main():
        async with app.run_test(size=SIZE) as pilot:
            await pilot.pause()
            await scenario(app, pilot)

    old = set_switch_interval()
    try:
        asyncio.run(main())
    finally:
        engine.close()
        sys.setswitchinterval(old)
    return app


async def _slow_moves(app, pilot):
    """Limits that make the test move last seconds, so that "mid-move" is not a race."""
    for ax in ("T", "R"):
        app.query_one(f"#f-axis-{ax}-v_max").value = "20"
    await pilot.press("f7")
    await pilot.pause()
    assert app.engine.cfg.axis("R").v_max == 20.0


async def _enable(app, pilot):
    await pilot.press("f2")
    await _until(pilot, lambda: app.engine.mode is Mode.IDLE, what="IDLE after F2")


def test_enable_edit_apply_and_move(tmp_path):
    async def scenario(app, pilot):
        e = app.engine
        assert e.mode is Mode.DISABLED
        await _enable(app, pilot)
        # An edited gain: applied to the controller config (drives disabled by the swap).
        app.query_one("#f-axis-T-kp").value = "40"
        app.query_one("#f-axis-R-kd").value = "300"
        await pilot.press("f7")
        await pilot.pause()
        assert e.cfg.axis("T").kp == 40.0 and e.cfg.axis("R").kd == 300.0
        assert e.runner.cfg is e.cfg and e.runner.state.cfg is e.cfg
        assert "axis.T.kp 45 -> 40" in _log(app) and e.mode is Mode.DISABLED
        await _enable(app, pilot)
        await pilot.press("f5")
        await _until(pilot, lambda: e.seq is None and e.result is not None, what="move result")
        r = e.results[0]
        assert r.stop_counts == e.stops[3] and r.amplitude_mm > 0 and 0.2 < r.completion_s < 1.0
        # the arm ended at the stop position
        assert abs(e.runner.state.hold_rad[1] * e.cfg.axes[1].counts_per_rad - e.stops[3]) < 1e-6
        # baseline and improvement
        await pilot.press("f10")
        await pilot.pause()
        assert e.baseline == e.result
        assert "vs base" in str(app.query_one("#results").render())
        # plots drew something
        assert app.query_one("#s-pos-R", Scope).traces[0].size > 0

    _drive(tmp_path, scenario)


def test_refused_value_changes_nothing(tmp_path):
    async def scenario(app, pilot):
        e = app.engine
        before = e.cfg
        app.query_one("#f-axis-T-kp").value = "-5"
        app.query_one("#f-axis-R-kp").value = "50"  # valid, but must not be applied half-way
        await pilot.press("f7")
        await pilot.pause()
        assert e.cfg is before and e.cfg.axis("R").kp == 60.0
        assert "axis.T.kp = -5.0 is out of range: allowed >= 0 and <= 10000" in _log(app)
        # the panel is repainted on the app's own loop: on a loaded machine after a while
        await _until(pilot, lambda: "out of range" in str(app.query_one("#log").render()), what="log panel")
        app.query_one("#f-axis-T-kp").value = "abc"
        await pilot.press("f7")
        await pilot.pause()
        assert "axis.T.kp must be a number, got 'abc'" in _log(app) and e.cfg is before
        app.query_one("#f-axis-T-kp").value = "45"
        app.query_one("#f-move-position").value = "16"
        await pilot.press("f7")
        await pilot.pause()
        assert "move.position = 16 is out of range" in _log(app) and e.cfg is before
        # a valid change is refused while the arm moves, with the reason
        app.fill_form()
        await _slow_moves(app, pilot)
        before = e.cfg
        await _enable(app, pilot)
        await pilot.press("f5")
        await _until(pilot, lambda: e.mode is Mode.MOVING, what="MOVING")
        app.query_one("#f-axis-T-kd").value = "200"
        await pilot.press("f7")
        await pilot.pause()
        assert "not applied: a move is running" in _log(app) and e.cfg is before

    _drive(tmp_path, scenario)


def test_estop_mid_move_then_reset_with_confirmation(tmp_path):
    async def scenario(app, pilot):
        e = app.engine
        await _slow_moves(app, pilot)
        await _enable(app, pilot)
        await pilot.press("f5")
        await _until(pilot, lambda: e.mode is Mode.MOVING, what="MOVING")
        assert isinstance(app.focused, Input)  # escape works while a field has focus
        await pilot.press("escape")
        await _until(pilot, lambda: e.mode is Mode.FAULT, timeout=2.0, what="FAULT")
        await pilot.pause(0.05)
        out = e.runner.latest.peek()
        assert out.torque_nm == [0.0, 0.0] and not out.drive_enable and out.quick_stop
        assert e.runner.state.latch.first.fault is Fault.ESTOP and e.seq is None
        assert "ESTOP" in str(app.query_one("#status").render())
        # reset asks first: "n" keeps the fault
        await pilot.press("f4")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmReset)
        await pilot.press("n")
        await pilot.pause(0.1)
        assert not isinstance(app.screen, ConfirmReset) and e.mode is Mode.FAULT
        # e-stop works while the dialog is open; then "y" resets
        await pilot.press("f4")
        await pilot.pause()
        await pilot.press("escape")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmReset) and _log(app).count("EMERGENCY STOP") == 2
        await pilot.press("y")
        await _until(pilot, lambda: e.mode is Mode.DISABLED, what="DISABLED after reset")
        assert e.runner.state.latch.first is None

    _drive(tmp_path, scenario)


def test_estop_mid_sweep_stops_the_sweep(tmp_path):
    async def scenario(app, pilot):
        e = app.engine
        await _slow_moves(app, pilot)
        await _enable(app, pilot)
        await pilot.press("f6")
        await _until(pilot, lambda: e.mode is Mode.MOVING, what="sweep moving")
        assert e.seq is not None and e.seq.kind == "sweep" and len(e.seq.positions) == 16
        app.set_focus(None)
        await pilot.press("space")
        await _until(pilot, lambda: e.mode is Mode.FAULT, timeout=2.0, what="FAULT")
        assert e.seq is None and "sweep aborted at stop 1/16: emergency stop" in _log(app)
        n = len(e.ring.events)
        await pilot.pause(0.3)
        assert e.mode is Mode.FAULT and not any(ev[0] == "start" for ev in e.ring.events[n:])
        await pilot.press("f5")  # and nothing starts again until reset and enable
        await pilot.pause()
        assert "move refused: controller is fault, not idle" in _log(app)

    _drive(tmp_path, scenario)


@pytest.mark.slow
def test_sweep_capture_is_a_measurement_set_for_diagnose(tmp_path):
    async def scenario(app, pilot):
        e = app.engine
        await pilot.press("f8", "f8")  # off -> start -> complete
        assert e.capture.trigger == "complete"
        fields = {"capture-pre": "100", "capture-post": "400"}
        for ax in ("T", "R"):  # brisk moves keep the 16-stop sweep short
            fields.update(
                {f"axis-{ax}-v_max": "400", f"axis-{ax}-a_max": "10000", f"axis-{ax}-j_max": "400000"}
            )
        for fid, text in fields.items():
            app.query_one(f"#f-{fid}").value = text
        await pilot.press("f7")
        await _enable(app, pilot)
        await pilot.press("f6")
        await _until(
            pilot, lambda: e.seq is None, timeout=40.0, what="sweep done", progress=lambda: e.messages[-1:]
        )
        assert e.result.kind == "sweep" and e.result.n == 16 and len(e.pending) == 16
        await pilot.press("f9")
        await pilot.pause()
        folder = e.last_capture_dir
        assert folder is not None and folder.parent == tmp_path / "captures" and not e.pending
        mset = read_set(folder)
        assert mset.sample_period_s == e.cfg.period_s
        assert [r.stop_counts for r in mset.runs] == e.stops
        run = mset.runs[2]
        assert run.phi_rad == pytest.approx(e.robot.phi(e.stops[2] / e.robot.counts_per_rad))
        assert run.t_s.size == 500 and run.t_s[100] == pytest.approx(0.0, abs=1e-12)
        assert set(run.extra) == {"cmd_counts", "enc_counts", "tip_mm", "torque_cmd"}
        assert run.extra["cmd_counts"][-1] == pytest.approx(e.stops[2])  # at rest on the stop
        assert run.extra["tip_mm"][-1] == pytest.approx(
            run.theta_ee_rad[-1] * mset.laser_radius_m * 1e3, rel=1e-6
        )
        assert json.loads((folder / "meta.json").read_text())["source"] == "scara console"
        app.captured = folder

    app = _drive(tmp_path, scenario)
    choices = build_parser()._subparsers._group_actions[0].choices
    if "diagnose" not in choices:
        pytest.skip(
            "`scara diagnose` is not registered yet (tools/cmd_diagnose.py is being "
            "finished): the set is checked with read_set only"
        )
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli_main(["diagnose", str(app.captured), "--json"]) == 0
    doc = json.loads(out.getvalue())
    # Eq. (5) identified from the console's capture gives back the simulated robot's belts.
    for k in ("k1", "k2"):
        assert doc["baseline"]["params"][k] == pytest.approx(getattr(IDENTIFIED, k), rel=0.05)


def test_save_is_atomic_and_keeps_a_backup(tmp_path, monkeypatch):
    async def scenario(app, pilot):
        e = app.engine
        path = e.config_path
        path.write_text("old contents\n")
        real_replace = os.replace

        def crash(src, dst):
            if Path(dst) == path:
                raise OSError(28, "No space left on device (simulated crash)")
            return real_replace(src, dst)

        monkeypatch.setattr(os, "replace", crash)
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert path.read_text() == "old contents\n"
        assert "simulated crash" in _log(app)
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")) == []
        monkeypatch.setattr(os, "replace", real_replace)
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert load_config(str(path)) == e.cfg
        assert (tmp_path / "console.toml.bak").read_text() == "old contents\n"
        # restore: an edited file comes back through the same validation and idle rule
        path.write_text(ccfg.dumps(e.cfg.with_gains({"T": {"kp": 33.0}})))
        await pilot.press("ctrl+o")
        await pilot.pause()
        assert e.cfg.axis("T").kp == 33.0 and app.query_one("#f-axis-T-kp").value == "33"
        path.write_text(ccfg.dumps(e.cfg).replace("kp = 33.0", "kp = -1.0"))
        await pilot.press("ctrl+o")
        await pilot.pause()
        assert e.cfg.axis("T").kp == 33.0 and "axis.T.kp = -1.0 is out of range" in _log(app)

    _drive(tmp_path, scenario)


def test_save_atomic_without_ui(tmp_path):
    p = tmp_path / "sub" / "c.toml"
    assert save_atomic(p, "a") is None and p.read_text() == "a"
    assert save_atomic(p, "b") == p.with_name("c.toml.bak")
    assert p.read_text() == "b" and p.with_name("c.toml.bak").read_text() == "a"


def test_braille_plot_and_improvement():
    import numpy as np

    codes, owner, lo, hi = braille([np.array([0.0, 1.0] * 50), np.linspace(0, 1, 100)], 10, 2)
    assert (lo, hi) == (0.0, 1.0) and codes.shape == (2, 10)
    assert codes[0, 0] & 0x01 and codes[1, 0] & 0x40  # the square wave spans the whole height
    assert owner.max() == 1 and owner.min() >= 0
    a = Figures("move", 1, 0.2, 10.0, 0.9)
    b = Figures("move", 1, 0.1, 15.0, 0.93)
    imp = improvement(a, b)
    assert imp["amplitude"] == pytest.approx(0.5) and imp["settling"] == pytest.approx(-0.5)
    assert imp["completion_ms"] == pytest.approx(30.0)


def test_bad_config_file_is_a_clear_error(tmp_path):
    from tools.errors import UserError

    bad = tmp_path / "bad.toml"
    bad.write_text("[loop]\nperiod_s = 0.001\n")
    with pytest.raises(UserError, match="missing key loop.stale_limit_ticks"):
        build_engine("sim", "robot1", "original", str(bad))
    with pytest.raises(UserError, match="unknown backend"):
        build_engine("nope", "robot1", "original", None)
