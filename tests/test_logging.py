"""Logging: the links and runners log through the standard library; ``scara -v/-q`` choose what
shows; the protocol libraries are held back by the command's handler, never by their level."""

from __future__ import annotations

import io
import logging
import sys

import pytest

from controller.loop import Mode, Request, new_state
from hal.interface import LinkFault
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import get_robot
from tests.test_retry_bounds import _link
from tools import cli, logs
from tools.backends.can import start_can_emulated
from tools.backends.modbus import link_config as modbus_link_config
from tools.backends.modbus import open_modbus_emulated
from tools.runners.cycle import run_cycle
from tools.runners.realtime import RealTimeRunner, RtOptions
from tools.runners.standard import controller_config

ROBOT = get_robot("robot1")
CFG = controller_config(ROBOT, "original")


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["model"], 0),
        (["-v", "model"], 1),
        (["model", "-v"], 1),
        (["-vv", "model"], 2),
        (["model", "-vvv"], 3),
        (["-q", "model"], -1),
        (["-q", "table2"], -1),
    ],
)
def test_verbosity_before_or_after_the_command(argv, expected):
    args = cli.build_parser().parse_args(argv)
    assert cli.verbosity(args) == expected


def test_quiet_also_silences_the_commands_progress(monkeypatch):
    import tools.cli.table2 as table2

    seen = {}
    monkeypatch.setattr(table2, "run", lambda args: seen.update(quiet=args.quiet) or 0)
    assert cli.main(["-q", "table2"]) == 0
    assert seen == {"quiet": True}


def _emit_all(stream: io.StringIO, verbosity: int) -> list[str]:
    """Log one record per (origin, level) under ``configured(verbosity)``; the lines shown."""
    old = sys.stderr
    sys.stderr = stream
    try:
        with logs.configured(verbosity):
            for name in (
                "hal.can.link",
                "tools.runners.realtime",
                "pymodbus.logging",
                "can.bus",
                "canopen.sdo",
            ):
                for level in (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL):
                    logging.getLogger(name).log(level, "%s %s", name, logging.getLevelName(level))
    finally:
        sys.stderr = old
    return stream.getvalue().splitlines()


def _shown(lines: list[str], name: str) -> list[str]:
    return [ln.split()[0] for ln in lines if f"{name}:" in ln]


@pytest.mark.parametrize(
    ("verbosity", "ours", "theirs"),
    [
        (-1, ["ERROR", "CRITICAL"], ["CRITICAL"]),
        (0, ["WARNING", "ERROR", "CRITICAL"], ["CRITICAL"]),
        (1, ["INFO", "WARNING", "ERROR", "CRITICAL"], ["WARNING", "ERROR", "CRITICAL"]),
        (2, ["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"], ["INFO", "WARNING", "ERROR", "CRITICAL"]),
        (
            3,
            ["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"],
            ["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"],
        ),
    ],
)
def test_what_each_verbosity_shows(verbosity, ours, theirs):
    lines = _emit_all(io.StringIO(), verbosity)
    for name in ("hal.can.link", "tools.runners.realtime"):
        assert _shown(lines, name) == ours, (name, lines)
    for name in ("pymodbus.logging", "can.bus", "canopen.sdo"):
        assert _shown(lines, name) == theirs, (name, lines)


def test_no_library_logger_level_is_changed_and_the_handler_goes_away():
    names = ("pymodbus", "pymodbus.logging", "can", "canopen", "hal", "tools")
    before = {n: logging.getLogger(n).level for n in names}
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    _emit_all(io.StringIO(), 0)
    assert {n: logging.getLogger(n).level for n in names} == before
    assert root.handlers == handlers and root.level == level


def test_modbus_logs_retries_and_one_warning_per_outage(caplog):
    caplog.set_level(logging.DEBUG, logger="hal.modbus.link")
    link, _ = _link("tcp", 1, True, ["timeout", "ok", "timeout", "timeout", "timeout", "timeout", "ok"])
    for tick in range(4):
        link.read(tick)
        link.write([0.0, 0.0], False, False)
        link.sync()
    records = [(r.levelname, r.getMessage()) for r in caplog.records if r.name == "hal.modbus.link"]
    debug = [m for lv, m in records if lv == "DEBUG"]
    info = [m for lv, m in records if lv == "INFO"]
    warnings = [m for lv, m in records if lv == "WARNING"]
    # cycle 1: timeout then ok (a retry: INFO); cycle 2: two timeouts (the outage: one WARNING);
    # cycle 3: two more (DEBUG, not a second warning); cycle 4: ok
    assert len([m for m in debug if m.startswith("Modbus attempt")]) == 5, records
    assert len(info) == 1 and "recovered on retry 1" in info[0], records
    assert len(warnings) == 1 and "TIMEOUT" in warnings[0], records
    assert any(m.startswith("link fault") for m in debug), records


def test_modbus_logs_the_opened_link(caplog):
    caplog.set_level(logging.INFO, logger="hal.modbus.link")
    _, _, close = open_modbus_emulated("tcp", ROBOT, modbus_link_config(CFG, "tcp"), start=(0.0, 0.0))
    close()
    opened = [r.getMessage() for r in caplog.records if r.name == "hal.modbus.link" and r.levelname == "INFO"]
    assert len(opened) == 1 and opened[0].startswith("Modbus TCP link open: 127.0.0.1:"), opened


def test_can_logs_open_mapping_and_the_latched_fault(caplog):
    caplog.set_level(logging.DEBUG, logger="hal.can.link")
    s = start_can_emulated(ROBOT, CFG, (0.0, 0.0))
    try:
        msgs = [(r.levelname, r.getMessage()) for r in caplog.records if r.name == "hal.can.link"]
        assert any(lv == "INFO" and m.startswith("CAN link open:") and "1000000 bit/s" in m for lv, m in msgs)
        mapped = [m for lv, m in msgs if lv == "DEBUG" and "mapping" in m]
        assert len(mapped) == 4, msgs  # RPDO1 and TPDO1 of each drive
        assert any("0x6071" in m and "COB-ID 0x201" in m for m in mapped), mapped
        s.emulator.stop_answering("R")
        state = new_state(CFG)
        for tick in range(2 * s.link.cfg.timeout_cycles + 2):
            run_cycle(s.link, state, tick)
        assert s.link.read(99).link_fault & LinkFault.TIMEOUT
        latched = [m for lv, m in ((r.levelname, r.getMessage()) for r in caplog.records) if lv == "WARNING"]
        assert len(latched) == 1 and "CAN link fault latched: TIMEOUT" in latched[0], latched
    finally:
        s.close()


def test_the_realtime_runner_logs_each_latched_fault_once(caplog):
    caplog.set_level(logging.INFO, logger="tools.runners.realtime")
    plant = Plant(ROBOT, dt=CFG.period_s, seed=0)
    runner = RealTimeRunner(SimLink(plant), CFG, RtOptions(lateness_faults_after=10**9))
    runner.request(Request.ENABLE)

    def on_tick(tick, out):
        if tick == 20:
            runner.estop()

    runner.on_tick = on_tick
    runner.run(max_ticks=60)
    assert runner.state.mode is Mode.FAULT
    msgs = [(r.levelname, r.getMessage()) for r in caplog.records if r.name == "tools.runners.realtime"]
    assert any(lv == "INFO" and m.startswith("real-time loop:") for lv, m in msgs), msgs
    warned = [m for lv, m in msgs if lv == "WARNING"]
    assert len(warned) == 1 and warned[0].startswith("fault latched at tick 21: "), warned
