"""One Modbus cycle as the register map defines it, with the pymodbus client replaced by one that
records what the link writes and answers with chosen status and fault words: the cycle counter
and watchdog change by one each cycle (mod 2^16), setpoints are counts clamped to int32, and
every fault-word bit is a fault of both axes. (Against a real pymodbus server in another process:
tests/test_modbus_link.py; this file is the fast subset.)"""

from __future__ import annotations

import re

import pytest

from hal.interface import AxisScale
from hal.modbus.link import (
    CYCLE_READ_COUNT,
    REG_CONTROL,
    REG_CYCLE,
    REG_CYCLE_ECHO,
    REG_ENCODER_SAMPLES,
    REG_FAULT,
    REG_PROFILE_VELOCITY,
    REG_STATUS,
    UINT32_MAX,
    ControlBit,
    DriveFault,
    ModbusLink,
    ModbusLinkConfig,
    StatusBit,
    int32_to_regs,
    regs_to_int32,
)
from tests.test_retry_bounds import _Response

CPR = 1000.0


class RecordingClient:
    def __init__(self) -> None:
        self.writes: list[list[int]] = []  # the cycles' writes, CONTROL .. CYCLE
        self.other_writes: list[tuple[int, list[int]]] = []  # (address, values) elsewhere
        self.status = 0
        self.fault = 0
        self.samples = [0, 0]

    def _answer(self) -> _Response:
        regs = [0] * CYCLE_READ_COUNT
        if self.writes:  # a drive echoes the cycle it acted on
            regs[REG_CYCLE_ECHO - REG_STATUS] = self.writes[-1][REG_CYCLE - REG_CONTROL]
        regs[REG_STATUS - REG_STATUS] = self.status
        regs[REG_FAULT - REG_STATUS] = self.fault
        e = REG_ENCODER_SAMPLES - REG_STATUS
        regs[e], regs[e + 1] = self.samples
        return _Response(regs)

    def readwrite_registers(self, *, write_address: int, values: list[int], **_: object) -> _Response:
        assert write_address == REG_CONTROL
        self.writes.append(list(values))
        return self._answer()

    def write_registers(self, address: int, values: list[int], **_: object) -> _Response:
        if address != REG_CONTROL:
            self.other_writes.append((address, list(values)))
            return _Response([])
        self.writes.append(list(values))
        return _Response([])

    def read_holding_registers(self, *_: object, **__: object) -> _Response:
        return self._answer()


def _link(use_fc23: bool = True, profile: bool = False) -> tuple[ModbusLink, RecordingClient]:
    link = ModbusLink(
        ModbusLinkConfig("tcp", port="127.0.0.1", use_fc23=use_fc23, profile=profile),
        (AxisScale(CPR), AxisScale(CPR)),
        0.004,
    )
    client = RecordingClient()
    link._client = client  # type: ignore[assignment]
    return link, client


@pytest.mark.parametrize("use_fc23", [True, False], ids=["fc23", "fc16+fc03"])
def test_cycle_and_watchdog_count_up_by_one_and_wrap(use_fc23: bool) -> None:
    link, client = _link(use_fc23)
    link._cycle = link._watchdog = 0xFFFD
    for _ in range(5):
        link.write([0.0, 0.0], True, False)
        link.sync()
        link.read(0)
    cycles = [w[6] for w in client.writes]
    watchdogs = [w[5] for w in client.writes]
    assert cycles == [0xFFFE, 0xFFFF, 0, 1, 2]
    assert watchdogs == [0xFFFE, 0xFFFF, 0, 1, 2]
    assert all(len(w) == 7 for w in client.writes)  # CONTROL .. CYCLE


def test_setpoints_are_rounded_counts_clamped_to_int32() -> None:
    link, client = _link()
    link.write([1.2345, -2.0004], True, False)
    link.sync()
    w = client.writes[-1]
    assert regs_to_int32(w[1], w[2]) == round(1.2345 * CPR)
    assert regs_to_int32(w[3], w[4]) == round(-2.0004 * CPR)
    link.write([1e12, -1e12], True, False)
    link.sync()
    w = client.writes[-1]
    assert (w[1], w[2]) == int32_to_regs(2**31 - 1)
    assert (w[3], w[4]) == int32_to_regs(-(2**31))


@pytest.mark.parametrize(
    ("enable", "quick_stop", "control"),
    [(True, False, ControlBit.ENABLE), (False, False, ControlBit.DISABLE), (True, True, ControlBit.DISABLE)],
)
def test_the_control_word_enables_only_without_quick_stop(enable, quick_stop, control) -> None:
    link, client = _link()
    link.write([0.0, 0.0], enable, quick_stop)
    link.sync()
    assert client.writes[-1][0] == int(control)
    link.reset_faults()
    link.sync()
    assert client.writes[-1][0] == int(control | ControlBit.FAULT_RESET)  # pulsed once ...
    link.sync()
    assert client.writes[-1][0] == int(control)  # ... not held


@pytest.mark.parametrize("bit", list(DriveFault)[1:], ids=lambda f: f.name)
def test_every_fault_word_bit_is_a_fault_of_both_axes(bit: DriveFault) -> None:
    link, client = _link()
    client.status = int(StatusBit.ENABLED)
    link.sync()
    fb = link.read(1)
    assert all(a.enabled and not a.fault and a.fault_code == 0 for a in fb.axes)
    client.fault = int(bit)
    client.status = int(StatusBit.FAULT)
    link.sync()
    fb = link.read(2)
    assert all(a.fault and not a.enabled and a.fault_code == int(bit) for a in fb.axes)


def test_a_sample_counter_that_did_not_move_keeps_the_samples_tick() -> None:
    link, client = _link()
    client.samples = [5, 9]
    link.sync()
    link.read(1)
    client.samples = [6, 9]  # a fresh sample on T only
    link.sync()
    fb = link.read(2)
    assert [a.sample_tick for a in fb.axes] == [2, 1]


def _uint32_regs(x: float) -> list[int]:
    """A profile limit as the drive reads it: counts, at least 1, at most 2^32 - 1, high word first."""
    c = min(max(round(x * CPR), 1), UINT32_MAX)
    return [c >> 16, c & 0xFFFF]


def test_a_profile_move_sends_its_limits_once_and_its_targets_as_clamped_counts() -> None:
    """Profile position: the limits (v, a, j of T then R, docs/modbus.md) in one fc16 when they
    change, the targets as the cycle's setpoints (rounded counts, clamped to int32) with a
    one-cycle NEW_SETPOINT edge."""
    link, client = _link(profile=True)
    limits = [(12.5, 800.0, 4.0e4), (7.25, 1e-9, 9e9)]  # R: a limit under one count, one over uint32
    link.write([0.0, 0.0], True, False)
    link.profile_move([1.2345, -2.0004], limits)
    link.sync()
    expected = [r for base in range(3) for i in range(2) for r in _uint32_regs(limits[i][base])]
    assert client.other_writes == [(REG_PROFILE_VELOCITY, expected)], client.other_writes
    w = client.writes[-1]
    assert w[0] == int(ControlBit.ENABLE | ControlBit.NEW_SETPOINT), w
    assert regs_to_int32(w[1], w[2]) == round(1.2345 * CPR) and regs_to_int32(w[3], w[4]) == round(
        -2.0004 * CPR
    )
    link.write([1.2345, -2.0004], True, False)
    link.sync()
    assert client.writes[-1][0] == int(ControlBit.ENABLE)  # an edge: low again
    link.write([0.0, 0.0], True, False)
    link.profile_move([1e12, -1e12], limits)  # the same limits: not sent again
    link.sync()
    assert len(client.other_writes) == 1, client.other_writes
    w = client.writes[-1]
    assert (w[1], w[2]) == int32_to_regs(2**31 - 1) and (w[3], w[4]) == int32_to_regs(-(2**31)), w
    assert w[0] == int(ControlBit.ENABLE | ControlBit.NEW_SETPOINT), w
    link.profile_move([0.0, 0.0], [(12.5, 800.0, 4.0e4), (7.25, 1.0, 9e9)])  # a limit changed: sent
    assert len(client.other_writes) == 2 and client.other_writes[1][1][6:8] == _uint32_regs(1.0)


@pytest.mark.parametrize("kind", ["tcp", "rtu"])
def test_pymodbus_leaves_a_silent_drives_connection_to_the_link(kind: str, monkeypatch) -> None:
    """The link decides when a silent drive is lost (its retries, then a LINK fault the host
    resets); pymodbus, left alone, closes the connection after ``retries + 3`` unanswered
    requests. open() must raise pymodbus's count beyond a day of a silent drive at 1 kHz with
    every try the configuration allows (the count pymodbus is told, through its public call)."""
    from hal.modbus import link as modbus_link

    told: list[int] = []
    base = {"tcp": modbus_link.ModbusTcpClient, "rtu": modbus_link.ModbusSerialClient}[kind]

    class Spy(base):  # type: ignore[misc, valid-type]
        def set_max_no_responses(self, max_count: int) -> None:
            told.append(max_count)
            super().set_max_no_responses(max_count)

        def connect(self) -> bool:  # no drive: open() stops at the connection
            return False

    monkeypatch.setattr(modbus_link, {"tcp": "ModbusTcpClient", "rtu": "ModbusSerialClient"}[kind], Spy)
    cfg = ModbusLinkConfig(
        kind, port="/dev/null-scara", tcp_port=1, retries=10, timeout_s=0.01, watchdog_timeout_ms=1000
    )
    link = ModbusLink(cfg, (AxisScale(CPR), AxisScale(CPR)), 0.02)
    with pytest.raises(ConnectionError):
        link.open()
    day_of_tries = 86_400 * 1000 * (cfg.retries + 1)
    assert len(told) == 1 and isinstance(told[0], int) and told[0] >= day_of_tries, (told, day_of_tries)


@pytest.mark.parametrize(
    "baud, use_fc23, chars, n, t35_ms",
    [
        (115200, True, 50, 1, 1.75),  # fc23: 27 B request + 23 B response; t3.5 fixed above 19200
        (115200, False, 62, 2, 1.75),  # fc16 + fc03: two transactions
        (9600, True, 50, 1, 3.5 * 11 / 9600 * 1e3),  # t3.5 is 3.5 characters at or below 19200
    ],
)
def test_the_rtu_budget_explains_its_cycle_time_term_by_term(baud, use_fc23, chars, n, t35_ms) -> None:
    """The refusal message's arithmetic (docs/modbus.md's RTU budget): characters on the wire,
    2 t3.5 gaps a transaction, a turnaround each; the terms add up to the cycle time."""
    b = ModbusLinkConfig("rtu", port="x", baudrate=baud, parity="E", stopbits=1, use_fc23=use_fc23).budget()
    m = re.search(
        r"(\d+) baud, (\d+) bits/char: .* = (\d+) chars = ([\d.]+) ms, "
        r"(\d+) x t3.5 ([\d.]+) ms = ([\d.]+) ms, (\d+) x turnaround ([\d.]+) ms",
        b.detail,
    )
    assert m, b.detail
    wire_ms = chars * 11 / baud * 1e3
    assert (int(m[1]), int(m[2]), int(m[3])) == (baud, 11, chars), b.detail
    assert float(m[4]) == pytest.approx(wire_ms, abs=0.005), b.detail
    assert int(m[5]) == 2 * n and float(m[6]) == pytest.approx(t35_ms, abs=0.0005), b.detail
    assert float(m[7]) == pytest.approx(2 * n * t35_ms, abs=0.005), b.detail
    assert int(m[8]) == n and float(m[9]) == pytest.approx(1.0, abs=0.005), b.detail
    total_ms = float(m[4]) + float(m[7]) + n * float(m[9])
    assert b.cycle_s * 1e3 == pytest.approx(total_ms, abs=0.02), (b.cycle_s, b.detail)


def test_the_first_cycle_is_a_change_from_the_drives_power_on_count() -> None:
    """The drive acts on a CYCLE that differs from the last one it saw, and powers on at 0
    (docs/modbus.md: "a change makes the setpoints effective"): the link's first cycle is 1,
    its watchdog likewise."""
    link, client = _link()
    link.write([0.0, 0.0], True, False)
    link.sync()
    assert (client.writes[0][6], client.writes[0][5]) == (1, 1), client.writes[0]


def test_a_lost_cycle_names_the_timeout_and_logs_each_attempt(caplog) -> None:
    from tests.test_retry_bounds import _cycle
    from tests.test_retry_bounds import _link as scripted_link

    link, _ = scripted_link("tcp", 2, True, ["timeout"] * 3)
    with caplog.at_level("DEBUG", logger="hal.modbus.link"):
        fault, detail, _ = _cycle(link, 1)
    assert fault.name == "TIMEOUT" and "no answer in 30 ms" in detail, detail
    attempts = [r.getMessage() for r in caplog.records if "Modbus attempt" in r.getMessage()]
    assert attempts == [f"Modbus attempt {k} of 3 failed: no answer in 30 ms" for k in (1, 2, 3)], attempts


@pytest.mark.parametrize(
    "kind, budget_ms, rate_hz",
    [
        ("tcp", 1.0, 1000.0),
        ("rtu", 50 * 11 / 115.2 + 2 * 1.75 + 1.0, 1e3 / (50 * 11 / 115.2 + 2 * 1.75 + 1.0)),
    ],
)
def test_the_link_report_gives_its_budget_in_ms_and_hz(kind: str, budget_ms: float, rate_hz: float) -> None:
    """TCP: one fc23 transaction at the assumed 1 ms round trip; RTU at 115200 baud, 11 bits a
    character: 50 characters, two 1.75 ms gaps, a 1 ms turnaround (docs/modbus.md)."""
    link = ModbusLink(ModbusLinkConfig(kind, port="x"), (AxisScale(CPR), AxisScale(CPR)), 0.01)
    extra = link.stats().extra
    assert extra["budget_ms"] == round(budget_ms, 3) and extra["max_rate_hz"] == round(rate_hz, 1), extra


def test_a_cycle_off_the_drive_period_is_refused_in_ms() -> None:
    """A host cycle that is not a whole number of the drive's 1 ms periods is refused at open(),
    the message giving both in ms (a survivor of ``scara bench mutation`` seed 1980388997,
    modbus/link.py:318: the cycle divided instead of multiplied)."""
    link = ModbusLink(ModbusLinkConfig("tcp", port="x"), (AxisScale(CPR), AxisScale(CPR)), 0.0105)
    with pytest.raises(ValueError, match=r"Modbus cycle 10\.5 ms is not a whole number of the drive's 1 ms"):
        link.open()


def test_a_cycle_the_rtu_line_cannot_carry_is_refused_in_ms() -> None:
    """At 115200 baud one RTU cycle takes about 9 ms (docs/modbus.md): a 1 ms cycle is refused at
    open(), the message giving the cycle in ms (a survivor of ``scara bench mutation`` seed
    545655586, modbus/link.py:323: the cycle minus 1e3 instead of times)."""
    link = ModbusLink(ModbusLinkConfig("rtu", port="x"), (AxisScale(CPR), AxisScale(CPR)), 0.001)
    with pytest.raises(ValueError, match=r"Modbus RTU cannot carry a 1 ms cycle"):
        link.open()
