"""The Modbus backends: the standard move over TCP and RTU (a real pty pair), the register map
read by a client no one here wrote (Debian's mbpoll), faults detected within stated bounds and
the drive left without torque, retries that recover, the watchdog, and the link budget.

Runs in lock-step (the plant advances with the host's cycle counter), so every figure here is
deterministic; only the watchdog test depends on the wall clock, with wide margins.
"""

from __future__ import annotations

import contextlib
import math
import re
import shutil
import subprocess
import time

import numpy as np
import pytest

from controller.config import ControllerConfig
from hal.emulated_drive import dynamic_brake_torque
from hal.interface import AxisScale, CommandMode, DriveLink
from hal.modbus.link import REG_POSITION, REG_STATUS, DriveFault, ModbusLink, ModbusLinkConfig, StatusBit
from sim_backend.physics.robots import get_robot
from tools.backends import modbus as bm
from tools.runners.lockstep import run_move_on_link
from tools.runners.simulated import simulate_move
from tools.runners.standard import STANDARD_MOVE, controller_config, standard_targets, stop_positions_counts

ROBOT = get_robot("robot1")
PRESET = "original"  # unshaped: the residual is the arm mode's, large against tooth ripple
STOP = stop_positions_counts(ROBOT)[8]  # the test station centre
INJECT_TICK = 40  # cycles after enable: the arm is mid-move on both links
#: Fault tests wait out timeouts and watchdogs: shorter ones than the emulated default, still
#: long against a loaded machine's stalls (the watchdog must exceed 3 attempts + a cycle).
FAST = {"timeout_s": 0.2, "watchdog_timeout_ms": 1500}

# --- the standard move -------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference():
    rec = simulate_move(ROBOT, PRESET, STOP)
    y = rec.laser_mm[rec.completion_tick :]
    spectrum = np.abs(np.fft.rfft(y - y.mean()))
    mode_hz = float(np.fft.rfftfreq(y.size, rec.period_s)[np.argmax(spectrum)])
    return rec.residual().amplitude_mm, mode_hz


@pytest.mark.parametrize("kind", ["tcp", "rtu"])
def test_standard_move_matches_the_simulator(kind, reference):
    """Residual amplitude through the link vs ``simulate_move`` (host loop at 1 kHz).

    The drive follows setpoints T apart (5 ms TCP, 10 ms RTU) linearly interpolated: for a
    smooth command that is a triangle filter of half-width T, gain sinc^2(f T) at the arm mode f
    (about 18 Hz: 0.97 at 5 ms, 0.90 at 10 ms).  The move also ends on a whole cycle (920 ms, not
    916 ms), which moves the residual's phase; that is allowed 10 % of the amplitude more.
    Measured: TCP 0.977, RTU 0.847 of the simulator's 0.243 mm.
    """
    ref_mm, mode_hz = reference
    assert 10.0 < mode_hz < 30.0
    rec = bm.simulate_move_modbus(kind, ROBOT, PRESET, STOP)
    assert rec.faults == ""
    assert rec.stats["crc_errors"] == 0 and rec.stats["retries"] == rec.stats["errors"]
    period_s = bm.LINK_PERIOD_S[kind]
    expected = np.sinc(mode_hz * period_s) ** 2
    ratio = rec.residual().amplitude_mm / ref_mm
    assert expected - 0.10 <= ratio <= 1.05, (ratio, expected)
    # the arm ends at the stop: the encoder as read is within a count of the setpoint
    assert abs(rec.enc_counts[-1] - STOP) <= 2


def test_transport_does_not_change_the_motion():
    """TCP and RTU at the same 10 ms cycle carry the same setpoints: identical physics, sample
    for sample (the link is only a transport; lock-step makes it exact)."""
    a = bm.simulate_move_modbus("tcp", ROBOT, PRESET, STOP, period_s=0.010)
    b = bm.simulate_move_modbus("rtu", ROBOT, PRESET, STOP, period_s=0.010)
    assert a.laser_mm.size == b.laser_mm.size
    np.testing.assert_array_equal(a.laser_mm, b.laser_mm)
    np.testing.assert_array_equal(a.enc_counts, b.enc_counts)


# --- a client no one here wrote ----------------------------------------------------------


def _mbpoll(port: str, *args: str) -> dict[int, int]:
    out = subprocess.run(
        ["mbpoll", "-m", "tcp", "-p", port, "-a", "1", "-0", "-1", "-o", "2", *args, "127.0.0.1"],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    values = {}
    for m in re.finditer(r"^\[(\d+)\]:\s+(-?\d+)", out.stdout, re.MULTILINE):
        values[int(m.group(1))] = int(m.group(2))
    return values


@pytest.mark.skipif(
    shutil.which("mbpoll") is None, reason="Debian's mbpoll is not installed (apt-get install mbpoll)"
)
def test_mbpoll_reads_the_register_map():
    cfg = bm.link_config(controller_config(ROBOT, PRESET), "tcp")
    start, _ = standard_targets(ROBOT, STOP)
    link, probe, close = bm.open_modbus_emulated("tcp", ROBOT, cfg, start=start)
    try:
        link.read(0)
        fb = None
        for tick in range(1, 6):  # enable and hold position for a few cycles
            link.write([start[0], start[1]], enable=True, quick_stop=False)
            link.sync()
            fb = link.read(tick)
        assert fb.axes[0].enabled
        port = probe.emulator.address.rsplit(":", 1)[1]
        regs = _mbpoll(port, "-r", str(REG_STATUS), "-c", "10")
        pos = _mbpoll(port, "-t", "4:int", "-B", "-r", str(REG_POSITION), "-c", "2")
    finally:
        close()
    counts = probe.drive.plant.encoder_counts()
    assert regs[REG_STATUS] & StatusBit.ENABLED and not regs[REG_STATUS] & StatusBit.FAULT
    assert regs[REG_STATUS + 1] == 0  # fault word
    # 32-bit positions, high word first: mbpoll's -B (big-endian word order) agrees
    assert (pos[REG_POSITION], pos[REG_POSITION + 2]) == tuple(fb.axes[i].counts for i in range(2))
    assert (pos[REG_POSITION], pos[REG_POSITION + 2]) == counts
    assert abs(pos[REG_POSITION + 2] - start[1] * ROBOT.counts_per_rad) < 3  # holding still


# --- faults ------------------------------------------------------------------------------


class InjectAt(DriveLink):
    """Delegates to a link; at ``read(tick)`` calls ``action()`` once (a fault starts)."""

    command_mode = CommandMode.POSITION

    def __init__(self, link: ModbusLink, tick: int, action) -> None:
        self.link, self.tick, self.action = link, tick, action

    def open(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()

    def read(self, tick: int):
        if tick == self.tick:
            self.action()
        return self.link.read(tick)

    def write(self, commands, enable, quick_stop) -> None:
        self.link.write(commands, enable, quick_stop)

    def sync(self) -> None:
        self.link.sync()

    def stats(self):
        return self.link.stats()


FIRST_CAUSE = re.compile(r"^(\w+)(?: on axis (\w))? at tick (\d+): (.*)$")


@contextlib.contextmanager
def run_with_fault(kind: str, make_action):
    """The standard move with ``make_action(probe)()`` called at ``INJECT_TICK``; yields
    (record, probe, link) with the emulator still running."""
    cfg = bm.link_config(controller_config(ROBOT, PRESET), kind)
    start, target = standard_targets(ROBOT, STOP)
    link, probe, close = bm.open_modbus_emulated(kind, ROBOT, cfg, start=start, **FAST)
    try:
        wrapped = InjectAt(link, INJECT_TICK, make_action(probe))
        rec = run_move_on_link(wrapped, cfg, target, STANDARD_MOVE.record_s, probe=probe)
        yield rec, probe, link
    finally:
        close()


def _no_torque(probe) -> bool:
    """The drive is disabled and a servo period applies no drive torque (not the last one):
    only the disabled amplifier's dynamic brake, which opposes the motion."""
    drive = probe.drive
    with drive.lock:
        if drive.is_enabled():
            return False
        expected = dynamic_brake_torque(drive.plant)
        drive.step(1)
        return drive.plant.torque_applied == list(expected)


#: (name, kind, action, first cause, axis, bound in cycles after the injection tick)
#: Bounds: a line fault fails the sync of the injection tick and is on the next read (1); a
#: drive's status is read in the same sync (1) -- an amplifier fault on R takes the whole unit
#: (one enable) down, reported as a fault of both axes; a frozen encoder keeps its sample counter, and
#: the controller faults when tick - sample_tick > stale_limit_ticks (3): 3 + 1.
FAULTS = [
    ("no answer", "tcp", lambda p: lambda: p.emulator.inject(silent=-1), "LINK", None, 1),
    ("no answer", "rtu", lambda p: lambda: p.emulator.inject(silent=-1), "LINK", None, 1),
    ("lost responses", "tcp", lambda p: lambda: p.emulator.inject(lose=-1), "LINK", None, 1),
    ("CRC errors", "rtu", lambda p: lambda: p.emulator.inject(corrupt=-1), "LINK", None, 1),
    ("garbled frames", "tcp", lambda p: lambda: p.emulator.inject(corrupt=-1), "LINK", None, 1),
    # answers that do not echo the cycle just sent (a replay of the answer before)
    ("stale answers", "tcp", lambda p: lambda: p.emulator.inject(stale=-1), "LINK", None, 1),
    ("stale answers", "rtu", lambda p: lambda: p.emulator.inject(stale=-1), "LINK", None, 1),
    (
        "drive fault",
        "rtu",
        lambda p: lambda: setattr(p.drive.faults, "drive_fault", (False, True)),
        "DRIVE_FAULT",
        "T",
        1,
    ),
    (
        "frozen encoder",
        "tcp",
        lambda p: lambda: setattr(p.drive.faults, "freeze_encoder", True),
        "STALE_ENCODER",
        "T",
        4,
    ),
    (
        "enable dropped",
        "tcp",
        lambda p: lambda: setattr(p.drive.faults, "drop_enable", True),
        "DRIVE_DISABLED",
        "T",
        1,
    ),
]


@pytest.mark.parametrize("name,kind,action,cause,axis,bound", FAULTS, ids=[f"{f[0]}-{f[1]}" for f in FAULTS])
def test_fault_detected_latched_and_torque_removed(name, kind, action, cause, axis, bound):
    with run_with_fault(kind, action) as (rec, probe, link):
        m = FIRST_CAUSE.match(rec.faults)
        assert m, f"{name}: no fault latched ({rec.faults!r})"
        assert m.group(1) == cause, rec.faults
        assert m.group(2) == axis, rec.faults
        tick = int(m.group(3))
        assert INJECT_TICK < tick <= INJECT_TICK + bound, rec.faults
        if cause == "LINK":
            names = {"CRC errors": "CRC", "garbled frames": "CRC", "stale answers": "PROTOCOL"}
            want = names.get(name, "TIMEOUT")
            assert want in m.group(4), rec.faults
        # The controller's last cycle asked for torque off.  Where the line still carries
        # requests the drive got it at once; a deaf drive removes torque by its watchdog.
        if name == "no answer":
            deadline = time.monotonic() + link.cfg.watchdog_timeout_ms * 1e-3 + 1.0
            while probe.drive.enabled and time.monotonic() < deadline:
                time.sleep(0.005)
            assert probe.emulator._latched & DriveFault.WATCHDOG
        assert _no_torque(probe), f"{name}: the drive kept its torque"
        if name == "drive fault":  # one unit: the controller names the first axis it checks
            # (T); the fault word names the amplifier
            assert link.read(0).axes[0].fault_code & DriveFault.AMPLIFIER_R


@pytest.mark.parametrize(
    "kind,inject,counter",
    [
        ("rtu", {"corrupt": 1}, "crc_errors"),
        ("rtu", {"garbage": 1}, None),
        ("tcp", {"lose": 1}, "timeouts"),
        ("rtu", {"silent": 1}, "timeouts"),
        ("tcp", {"stale": 1}, "stale_answers"),
        ("rtu", {"stale": 2}, "stale_answers"),
    ],
)
def test_one_bad_answer_is_retried_counted_and_not_a_fault(kind, inject, counter):
    with run_with_fault(kind, lambda p: lambda: p.emulator.inject(**inject)) as (rec, _, _):
        pass
    assert rec.faults == ""
    assert rec.move_ticks > 0 and rec.residual().settled
    s = rec.stats  # (a stall of the loaded test machine may add a timeout: never a CRC error)
    assert s["retries"] == s["errors"] == s["crc_errors"] + s["timeouts"] + s["stale_answers"]
    if counter == "crc_errors":
        assert s["crc_errors"] == 1
    elif counter == "stale_answers":  # a replay of the answer before is not this cycle's: retried
        assert s["stale_answers"] == sum(inject.values()) and s["crc_errors"] == 0
    elif counter == "timeouts":
        assert s["timeouts"] >= 1 and s["crc_errors"] == 0
    else:  # line noise: the RTU framer either skips it or the retry recovers
        assert s["crc_errors"] <= 1


# --- the watchdog ------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["tcp", "rtu"])
def test_watchdog_removes_torque_when_the_host_stops(kind):
    cfg = bm.link_config(controller_config(ROBOT, PRESET), kind)
    start, _ = standard_targets(ROBOT, STOP)
    link, probe, close = bm.open_modbus_emulated(kind, ROBOT, cfg, start=start, **FAST)
    timeout_s = link.cfg.watchdog_timeout_ms * 1e-3
    try:
        link.read(0)
        for tick in range(1, 6):
            link.write([start[0], start[1]], enable=True, quick_stop=False)
            link.sync()
            fb = link.read(tick)
        assert fb.axes[0].enabled and probe.drive.enabled
        stopped = time.monotonic()  # the host stops cycling here
        # (the emulator's own pauses, which its watchdog does not count, extend the wait)
        while (
            probe.drive.enabled
            and time.monotonic() - stopped < timeout_s + 1.0 + probe.emulator.self_stalled_s
        ):
            time.sleep(0.002)
        elapsed = time.monotonic() - stopped
        assert _no_torque(probe)
        # the emulator's own pauses (a loaded machine not running its threads) are not counted
        deaf = probe.emulator.self_stalled_s
        assert timeout_s * 0.9 <= elapsed <= timeout_s + deaf + 0.5, (elapsed, deaf)
        # The host comes back: the drive reports the latched watchdog fault, torque stays off
        link.write([start[0], start[1]], enable=True, quick_stop=False)
        link.sync()
        fb = link.read(6)
        assert not fb.axes[0].enabled and fb.axes[0].fault and fb.axes[1].fault
        assert fb.axes[0].fault_code & DriveFault.WATCHDOG
        # ... until an explicit reset and a new enable edge
        link.write([start[0], start[1]], enable=False, quick_stop=True)
        link.reset_faults()
        link.sync()
        fb = link.read(7)
        assert not fb.axes[0].fault
        link.write([start[0], start[1]], enable=True, quick_stop=False)
        link.sync()
        assert link.read(8).axes[0].enabled
    finally:
        close()


def test_an_answer_of_the_wrong_shape_is_retried_not_decoded():
    """RTU has no transaction id: the late answer to an earlier write (no registers) can arrive
    as the answer to a read.  It is counted as a bad answer and the request retried; after
    ``retries + 1`` of them the cycle is a link fault, never an IndexError."""
    from hal.modbus.link import CYCLE_READ_COUNT, REG_CYCLE_ECHO

    class Answer:
        def __init__(self, registers):
            self.registers = registers

        def isError(self):  # noqa: N802  (pymodbus's name)
            return False

    good = [0] * CYCLE_READ_COUNT
    good[REG_CYCLE_ECHO - REG_STATUS] = 1  # the first cycle's
    answers = [Answer([]), Answer(good)]

    class Client:
        def readwrite_registers(self, **_):
            return answers.pop(0) if answers else Answer([])

    cfg = bm.link_config(controller_config(ROBOT, PRESET), "rtu")
    link = ModbusLink(ModbusLinkConfig("rtu", port="/dev/null"), _scales(cfg), cfg.period_s)
    link._client = Client()  # type: ignore[assignment]
    link.sync()
    fb = link.read(1)
    st = link.stats()
    assert not fb.link_fault and st.retries == 1 and st.extra["wrong_answers"] == 1, (fb, st)
    link.sync()  # three wrong answers in a row: a fault with its cause
    fb = link.read(2)
    assert fb.link_fault.name == "CRC" and "registers, not" in fb.link_fault_detail, fb


def test_watchdog_counts_the_hosts_silence_not_the_emulators_own_pauses():
    """The emulated watchdog on a synthetic clock (no wall time): a silent host trips it after
    its timeout; a pause of the emulator itself (its process not running, deaf to the host) is
    not counted, and the host's silence after it still trips it."""
    from hal.emulated_drive import EmulatedDrive
    from hal.modbus.emulator import SELF_STALL_S, ModbusDriveEmulator
    from sim_backend.physics.plant import Plant

    plant = Plant(ROBOT, dt=1e-3)
    emu = ModbusDriveEmulator(EmulatedDrive(plant), "tcp", lockstep=False)
    timeout = emu._wd_timeout_s

    def enabled_at(t: float) -> None:
        emu.drive.set_enabled(True)
        emu._latched = DriveFault.NONE
        emu._last_feed = emu._alive_at = t

    def run(t: float, until: float, step: float) -> float:
        """The servo thread's wakes from t to until; returns when the watchdog tripped."""
        while t < until:
            t += step
            emu._check_watchdog(t)
            if emu._latched & DriveFault.WATCHDOG:
                return t
        return math.inf

    enabled_at(100.0)  # the host goes silent at 100 s; the emulator wakes every 0.5 ms
    tripped = run(100.0, 101.0, 5e-4)
    assert timeout < tripped - 100.0 <= timeout + 1e-3 and not emu.drive.enabled
    enabled_at(200.0)
    run(200.0, 200.0 + timeout / 2, 5e-4)  # half the timeout of silence while running ...
    emu._check_watchdog(200.0 + timeout / 2 + 3 * timeout)  # ... then the emulator paused
    assert not emu._latched and emu.drive.enabled and emu.self_stalls == 1
    assert emu.worst_self_stall_s == pytest.approx(3 * timeout, abs=1e-3)
    t = 200.0 + 3.5 * timeout
    tripped = run(t, t + 1.0, 5e-4)  # the rest of the timeout trips it
    assert timeout / 2 - 1e-3 <= tripped - t <= timeout / 2 + 1e-3
    enabled_at(300.0)  # pauses shorter than SELF_STALL_S are the host's time as usual
    tripped = run(300.0, 301.0, SELF_STALL_S * 0.9)
    assert tripped - 300.0 <= timeout + SELF_STALL_S


# --- the link budget ---------------------------------------------------------------------


def _scales(cfg: ControllerConfig):
    return tuple(AxisScale(a.counts_per_rad) for a in cfg.axes)


def test_rtu_budget_refuses_a_cycle_the_line_cannot_carry():
    cfg = controller_config(ROBOT, PRESET)
    lcfg = ModbusLinkConfig("rtu", port="/nonexistent/tty", baudrate=115200, parity="N", stopbits=2)
    # fc23: request 1 id + 10 + 7 x 2 data + 2 CRC = 27 B, response 1 + 2 + 9 x 2 + 2 = 23 B;
    # 11 bits a character; above 19200 baud t3.5 is 1.75 ms (twice a cycle); 1 ms turnaround.
    expected_s = 50 * 11 / 115200 + 2 * 1.75e-3 + 1e-3
    link = ModbusLink(lcfg, _scales(cfg), 0.005)
    assert link.max_rate_hz() == pytest.approx(1 / expected_s)
    with pytest.raises(ValueError) as err:
        link.open()
    msg = str(err.value)
    assert "5 ms cycle" in msg and f"{expected_s * 1e3:.2f} ms" in msg
    assert f"{1 / expected_s:.1f} Hz" in msg and "115200 baud" in msg
    # slower line: t3.5 is 3.5 characters below 19200 baud
    slow = ModbusLinkConfig("rtu", port="x", baudrate=9600, parity="E", stopbits=1)
    assert slow.budget().cycle_s == pytest.approx(50 * 11 / 9600 + 7 * 11 / 9600 + 1e-3)
    two = ModbusLinkConfig("rtu", port="x", use_fc23=False)  # fc16 + fc03: 62 chars, 4 gaps
    assert two.budget().cycle_s == pytest.approx(62 * 11 / 115200 + 4 * 1.75e-3 + 2e-3)
    assert math.isclose(ModbusLink(lcfg, _scales(cfg), 0.010).max_rate_hz(), 1 / expected_s)


def test_tcp_budget_refusal_and_watchdog_consistency():
    cfg = controller_config(ROBOT, PRESET)
    slow = ModbusLinkConfig("tcp", tcp_round_trip_s=0.006)
    with pytest.raises(ValueError, match=r"5 ms cycle: one cycle takes 6.00 ms"):
        ModbusLink(slow, _scales(cfg), 0.005).open()
    hasty = ModbusLinkConfig("tcp", watchdog_timeout_ms=50, timeout_s=0.03, retries=2)
    with pytest.raises(ValueError, match=r"watchdog timeout 50 ms .* 95 ms"):
        ModbusLink(hasty, _scales(cfg), 0.005).open()


def test_a_host_paced_link_measures_no_round_trip_budget():
    """A lock-step emulator steps with the host's transactions: its round trip is this machine's
    load, not a drive's, so ``open()`` keeps the assumed budget (a loaded machine once refused the
    5 ms lock-step TCP link: "one cycle takes 10.51 ms").  The assumed budget still refuses."""
    cfg = bm.link_config(controller_config(ROBOT, PRESET), "tcp")
    start, _ = standard_targets(ROBOT, STOP)
    link, _, close = bm.open_modbus_emulated("tcp", ROBOT, cfg, start=start)
    try:
        assert link.cfg.host_paced and link.measured_round_trip_s is None
    finally:
        close()
    assert not ModbusLinkConfig("tcp").host_paced  # a drive on its own clock: measured
    slow = ModbusLinkConfig("tcp", tcp_round_trip_s=0.006, host_paced=True)
    with pytest.raises(ValueError, match=r"5 ms cycle: one cycle takes 6.00 ms"):
        ModbusLink(slow, _scales(cfg), 0.005).open()
