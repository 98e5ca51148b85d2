"""One Modbus cycle as the register map defines it, with the pymodbus client replaced by one that
records what the link writes and answers with chosen status and fault words: the cycle counter
and watchdog change by one each cycle (mod 2^16), setpoints are counts clamped to int32, and
every fault-word bit is a fault of both axes. (Against a real pymodbus server in another process:
tests/test_modbus_link.py; this file is the fast subset.)"""

from __future__ import annotations

import pytest

from hal.interface import AxisScale
from hal.modbus.link import (
    CYCLE_READ_COUNT,
    REG_CONTROL,
    REG_ENCODER_SAMPLES,
    REG_FAULT,
    REG_STATUS,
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
        self.writes: list[list[int]] = []
        self.status = 0
        self.fault = 0
        self.samples = [0, 0]

    def _answer(self) -> _Response:
        regs = [0] * CYCLE_READ_COUNT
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
        assert address == REG_CONTROL
        self.writes.append(list(values))
        return _Response([])

    def read_holding_registers(self, *_: object, **__: object) -> _Response:
        return self._answer()


def _link(use_fc23: bool = True) -> tuple[ModbusLink, RecordingClient]:
    link = ModbusLink(
        ModbusLinkConfig("tcp", port="127.0.0.1", use_fc23=use_fc23), (AxisScale(CPR), AxisScale(CPR)), 0.004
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
