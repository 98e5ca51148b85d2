"""The Modbus register map is a contract with drives we did not write: the link's addresses and
bits are the ones docs/modbus.md publishes (the table a drive vendor or an mbpoll user reads).

Parsed from the document, so a constant changed in the code alone (or in the doc alone) fails."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hal.modbus import link

DOC = (Path(__file__).resolve().parents[1] / "docs" / "modbus.md").read_text()


def documented_registers() -> dict[str, int]:
    """``| addr | NAME | ...`` rows: the first address of each named register."""
    rows = re.findall(r"^\| (\d+)(?:-\d+)? \| ([A-Z_]+) \|", DOC, flags=re.MULTILINE)
    assert len(rows) >= 15, "the register table of docs/modbus.md was not found"
    return {name: int(addr) for addr, name in rows}


def documented_bits(word: str) -> dict[str, int]:
    """``**<word>** (...): bit N `NAME` ...``: the paragraph's bit numbers by name."""
    match = re.search(rf"\*\*{word}\*\*.*?(?:\n\n|\Z)", DOC, flags=re.DOTALL)
    assert match, f"the {word} paragraph of docs/modbus.md was not found"
    return {name: int(bit) for bit, name in re.findall(r"bit (\d+) `([A-Z_]+)`", match.group(0))}


def test_every_register_address_is_the_documented_one() -> None:
    doc = documented_registers()
    # SETPOINT_T/R and POSITION_T/R are one base address in the code, axis T first
    aliases = {"SETPOINT": "SETPOINT_T", "POSITION": "POSITION_T", "ENCODER_SAMPLES": "ENCODER_SAMPLES_T"}
    per_axis = ("PROFILE_VELOCITY", "PROFILE_ACCELERATION", "PROFILE_JERK")
    aliases.update({name: f"{name}_T" for name in per_axis})
    code = {
        name.removeprefix("REG_"): value
        for name, value in vars(link).items()
        if name.startswith("REG_") and isinstance(value, int)
    }
    assert code, "no REG_ constants in hal.modbus.link"
    for name, address in code.items():
        assert doc[aliases.get(name, name)] == address, name
    assert doc["SETPOINT_R"] == link.REG_SETPOINT + 2
    assert doc["POSITION_R"] == link.REG_POSITION + 2
    assert doc["ENCODER_SAMPLES_R"] == link.REG_ENCODER_SAMPLES + 1
    for name in per_axis:  # int32/uint32 per axis: R two registers after T
        assert doc[f"{name}_R"] == getattr(link, f"REG_{name}") + 2, name
    assert doc["PROFILE_JERK_R"] + 2 == link.REG_PROFILE_VELOCITY + link.PROFILE_REGS


@pytest.mark.parametrize(
    ("word", "flags"),
    [
        ("Control word", link.ControlBit),
        ("Status word", link.StatusBit),
        ("Fault word", link.DriveFault),
    ],
)
def test_every_bit_is_the_documented_one(word, flags) -> None:
    doc = documented_bits(word)
    code = {f.name: f.value for f in flags if f.value}
    assert doc.keys() == code.keys(), word
    for name, value in code.items():
        assert value == 1 << doc[name], f"{word} {name}: 0x{value:x}, documented bit {doc[name]}"


def test_the_cycle_counts_span_the_documented_blocks() -> None:
    doc = documented_registers()
    assert link.CYCLE_WRITE_COUNT == doc["CYCLE"] - doc["CONTROL"] + 1 == 7
    assert link.CYCLE_READ_COUNT == doc["ENCODER_SAMPLES_R"] - doc["STATUS"] + 1 == 9
    # the drive's read-only block: STATUS .. DRIVE_TICKS, the last register of the table's block
    assert link.DRIVE_REGS == doc["DRIVE_TICKS"] - doc["STATUS"] + 1 == 10
    assert (
        max(a for a in doc.values() if doc["STATUS"] <= a < doc["PROFILE_VELOCITY_T"]) == doc["DRIVE_TICKS"]
    )


@pytest.mark.parametrize(
    ("value", "registers"),
    [
        (0, (0, 0)),
        (1, (0, 1)),
        (-1, (0xFFFF, 0xFFFF)),
        (0x1234_5678, (0x1234, 0x5678)),
        (-0x1234_5678, (0xEDCB, 0xA988)),
        (2**31 - 1, (0x7FFF, 0xFFFF)),
        (-(2**31), (0x8000, 0x0000)),
    ],
)
def test_int32_is_two_registers_high_word_first(value: int, registers: tuple[int, int]) -> None:
    assert link.int32_to_regs(value) == registers
    assert link.regs_to_int32(*registers) == value


def test_a_tcp_link_defaults_to_the_registered_modbus_port() -> None:
    """Modbus/TCP's registered port is 502 (the Modbus Messaging on TCP/IP guide): a drive on
    a cell network answers there unless its configuration says otherwise."""
    assert link.ModbusLinkConfig("tcp").tcp_port == 502
