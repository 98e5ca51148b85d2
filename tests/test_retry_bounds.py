"""The links' retry and error budgets at their exact bound, for several budget values.

Modbus RTU and TCP (``ModbusLinkConfig.retries``): a cycle whose transaction fails exactly
``retries`` times in a row recovers (counted in ``stats().retries``, no fault); ``retries + 1``
failures are ``LinkFault.TIMEOUT`` (silence) or ``LinkFault.CRC`` (bytes without a valid frame)
on the next ``read()``; an answer that does not echo the cycle just sent (CYCLE_ECHO: stale) is
retried the same way, and ``retries + 1`` of them are ``LinkFault.PROTOCOL``. The pymodbus
client is replaced by a scripted one, so a test takes milliseconds and the bound is counted,
not timed.

CAN (``CanLinkConfig``): ``crc_budget`` corrupt frames and ``lost_budget`` lost TPDOs in the
window are tolerated, one more is a fault; ``timeout_cycles - 1`` consecutive silent cycles
recover, ``timeout_cycles`` are ``LinkFault.TIMEOUT``; ``unanswered_cycles`` cycles answered with
an earlier SYNC unanswered (after an even run of lost TPDOs) are tolerated, one more is
``LinkFault.LOST_FRAMES`` (over the emulated drives).
"""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from pymodbus.exceptions import ModbusIOException

from hal.interface import AxisScale, LinkFault
from hal.modbus.link import (
    CYCLE_READ_COUNT,
    REG_CONTROL,
    REG_CYCLE,
    REG_CYCLE_ECHO,
    REG_POSITION,
    REG_STATUS,
    ModbusLink,
    ModbusLinkConfig,
)

SEED = secrets.randbits(32)
RETRIES = (0, 1, 2, 3, 5)
#: each scripted failure's counter in ``stats().extra`` and the fault of ``retries + 1`` of them
COUNTERS = {"timeout": "timeouts", "crc": "crc_errors", "stale": "stale_answers"}
FAULTS = {"timeout": LinkFault.TIMEOUT, "crc": LinkFault.CRC, "stale": LinkFault.PROTOCOL}


class _Response:
    def __init__(self, registers: list[int]) -> None:
        self.registers = registers

    def isError(self) -> bool:  # noqa: N802 (pymodbus's name)
        return False


class ScriptedClient:
    """Stands in for pymodbus's client: each transaction pops the next outcome of the script.

    ``"ok"`` answers (the T position register counts the answers; CYCLE_ECHO is the last cycle
    written), ``"timeout"`` raises with no bytes received, ``"crc"`` raises after bytes came back
    (the link's trace hook sees them), ``"stale"`` answers with the cycle before in CYCLE_ECHO.
    """

    def __init__(self, link: ModbusLink, script: list[str]) -> None:
        self.link = link
        self.script = list(script)
        self.answers = 0
        self.transactions = 0  # every request the link sent, answered or not
        self.cycle = 0  # the CYCLE register as last written

    def _transaction(self, reads: bool = True) -> _Response:
        self.transactions += 1
        outcome = "ok"
        if self.script and (reads or self.script[0] != "stale"):  # a write's answer has no echo
            outcome = self.script.pop(0)
        if outcome == "crc":
            self.link._trace(False, b"\x01\x17\x00\xff")
            raise ModbusIOException("garbled frame")
        if outcome == "timeout":
            raise ModbusIOException("no response")
        self.answers += 1
        regs = [0] * CYCLE_READ_COUNT
        regs[REG_POSITION - REG_STATUS + 1] = self.answers  # low word of axis T's position
        stale = 1 if outcome == "stale" else 0
        regs[REG_CYCLE_ECHO - REG_STATUS] = (self.cycle - stale) & 0xFFFF
        return _Response(regs)

    def _written(self, address: int, values: list[int]) -> None:
        if address == REG_CONTROL:
            self.cycle = values[REG_CYCLE - REG_CONTROL]

    def readwrite_registers(self, *, write_address: int, values: list[int], **_: object) -> _Response:
        self._written(write_address, values)
        return self._transaction()

    def write_registers(self, address: int, values: list[int], **_: object) -> _Response:
        self._written(address, values)
        return self._transaction(reads=False)

    def read_holding_registers(self, *_: object, **__: object) -> _Response:
        return self._transaction()


def _link(kind: str, retries: int, use_fc23: bool, script: list[str]) -> tuple[ModbusLink, ScriptedClient]:
    cfg = ModbusLinkConfig(kind, port="/dev/null", retries=retries, use_fc23=use_fc23)
    link = ModbusLink(cfg, (AxisScale(1000.0), AxisScale(1000.0)), 0.004)
    client = ScriptedClient(link, script)
    link._client = client  # type: ignore[assignment]
    return link, client


def _cycle(link: ModbusLink, tick: int) -> tuple[LinkFault, str, int]:
    link.write([0.0, 0.0], False, False)
    link.sync()
    fb = link.read(tick)
    return fb.link_fault, fb.link_fault_detail, fb.axes[0].counts if fb.axes else -1


@pytest.mark.parametrize("use_fc23", [True, False], ids=["fc23", "fc16+fc03"])
@pytest.mark.parametrize("cause", ["timeout", "crc", "stale"])
@pytest.mark.parametrize("retries", RETRIES)
@pytest.mark.parametrize("kind", ["rtu", "tcp"])
def test_modbus_exactly_retries_failures_recover(kind: str, retries: int, cause: str, use_fc23: bool) -> None:
    link, client = _link(kind, retries, use_fc23, [cause] * retries)
    fault, detail, counts = _cycle(link, 1)
    why = f"{kind} retries={retries} {cause} x{retries}: {detail}"
    assert fault is LinkFault.NONE, why
    assert counts == client.answers and counts >= 1, why  # this cycle's answer, not a stale one
    s = link.stats()
    assert s.retries == retries and s.errors == retries, why
    assert s.extra[COUNTERS[cause]] == retries, why
    assert s.frames_sent == client.transactions, why  # one frame a request, retries included
    assert _cycle(link, 2)[0] is LinkFault.NONE, why  # and the next cycle is clean


@pytest.mark.parametrize("use_fc23", [True, False], ids=["fc23", "fc16+fc03"])
@pytest.mark.parametrize("cause", ["timeout", "crc", "stale"])
@pytest.mark.parametrize("retries", RETRIES)
@pytest.mark.parametrize("kind", ["rtu", "tcp"])
def test_modbus_retries_plus_one_failures_fault(kind: str, retries: int, cause: str, use_fc23: bool) -> None:
    link, client = _link(kind, retries, use_fc23, ["ok"] * (1 if use_fc23 else 2))
    assert _cycle(link, 1)[0] is LinkFault.NONE
    good = client.answers
    client.script = [cause] * (retries + 1)
    fault, detail, counts = _cycle(link, 2)
    why = f"{kind} retries={retries} {cause} x{retries + 1}: {detail}"
    assert fault is FAULTS[cause], why
    assert f"{retries + 1} attempts failed" in detail and kind.upper() in detail, why
    assert counts == good, why  # the readings of the last good transaction
    assert link.stats().retries == retries, why
    assert _cycle(link, 3)[0] is LinkFault.NONE, why  # a good cycle after it reads clean again


def test_modbus_random_failure_scripts_fault_only_beyond_the_bound() -> None:
    """Any script of failures: a cycle faults iff its transaction failed more than retries times."""
    import random

    rng = random.Random(SEED)
    for _ in range(200):
        retries = rng.randint(0, 4)
        kind = rng.choice(["rtu", "tcp"])
        fails = rng.randint(0, 6)
        cause = rng.choice(["timeout", "crc", "stale"])
        link, _ = _link(kind, retries, True, [cause] * fails)
        fault = _cycle(link, 1)[0]
        why = f"SEED={SEED}: {kind} retries={retries} {fails} x {cause} -> {fault!r}"
        assert (fault is not LinkFault.NONE) == (fails > retries), why


# --- CAN -------------------------------------------------------------------------------------


@contextmanager
def _can(**overrides: int) -> Iterator[object]:
    from sim_backend.physics.robots import get_robot
    from tools.backends.can import start_can_emulated
    from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

    robot = get_robot("robot1")
    cfg = controller_config(robot, "original")
    start, _ = standard_targets(robot, stop_positions_counts(robot)[8])
    session = start_can_emulated(robot, cfg, start, **overrides)
    try:
        yield session
    finally:
        session.close()


def _can_cycles(session: object, n: int, tick: list[int]) -> LinkFault:
    link = session.link  # type: ignore[attr-defined]
    fault = LinkFault.NONE
    for _ in range(n):
        fb = link.read(tick[0])
        fault |= fb.link_fault
        link.write([0.0, 0.0], False, False)
        link.sync()
        tick[0] += 1
    return fault


#: (link settings, steps): each step injects ``n`` frames on ``axis`` (``corrupt``: bad CRC,
#: ``drop``: lost TPDOs), runs ``cycles`` cycles and expects ``flag`` (NONE: no fault at all).
#: Inside the budget no fault; the one frame (or silent cycle) beyond it is the fault.
CAN_BOUNDS_CASES = {
    **{
        f"crc_budget={b}": (
            {"crc_budget": b},
            [("corrupt", "R", b, b + 5, LinkFault.NONE), ("corrupt", "T", 1, 5, LinkFault.CRC)],
        )
        for b in (1, 4)
    },
    **{
        f"lost_budget={b}": (
            {"lost_budget": b, "timeout_cycles": 10},
            [("drop", "R", 1, 3, LinkFault.NONE)] * b + [("drop", "T", 1, 3, LinkFault.LOST_FRAMES)],
        )
        for b in (1, 3)
    },
    **{  # an even run of 2 lost TPDOs, then ``b`` answered cycles behind it; one more faults
        f"unanswered_cycles={b}": (
            {"unanswered_cycles": b},
            [("drop", "R", 2, 2 + b + 1, LinkFault.NONE), ("drop", "R", 0, 1, LinkFault.LOST_FRAMES)],
        )
        for b in (1, 6)
    },
    **{
        f"timeout_cycles={c}": (
            {"timeout_cycles": c, "lost_budget": 100},
            [("drop", "R", c - 1, c + 3, LinkFault.NONE), ("drop", "R", c, c + 3, LinkFault.TIMEOUT)],
        )
        for c in (2, 4)
    },
}


@pytest.mark.parametrize("case", CAN_BOUNDS_CASES)
def test_can_budget_bound(case: str) -> None:
    overrides, steps = CAN_BOUNDS_CASES[case]
    with _can(**overrides) as s:
        tick = [0]
        _can_cycles(s, 3, tick)
        inject = {"corrupt": s.emulator.corrupt_tpdos, "drop": s.emulator.drop_tpdos}  # type: ignore[attr-defined]
        for action, axis, n, cycles, flag in steps:
            inject[action](axis, n)
            fault = _can_cycles(s, cycles, tick)
            why = f"{case}: {n} x {action} on {axis}, then {cycles} cycles gave {fault!r}"
            assert (fault is LinkFault.NONE) if flag is LinkFault.NONE else bool(fault & flag), why
