"""The CiA 402 object dictionary the host assumes of a drive (and the emulator serves), checked
against the numbers CiA 301 / CiA 402 publish, written here from the standards, not from the code."""

from __future__ import annotations

import pytest

from hal.can import link

NODE = 5


@pytest.fixture(scope="module")
def od():
    return link.cia402_dictionary(NODE)


def test_identity_and_mode_are_the_standard_values(od) -> None:
    assert od[0x1000].default == 0x0002_0192  # device profile 402, additional info: servo drive
    assert link.MODE_CST == 10  # CiA 402 modes of operation: 10 = cyclic synchronous torque
    assert link.MODE_CSP == 8  # 8 = cyclic synchronous position
    supported = od[0x6502].default
    assert od[0x6502].subindex == 0
    assert supported & (1 << 9)  # CiA 402 0x6502 bit 9: CST supported
    assert supported & (1 << 7)  # bit 7: CSP supported
    assert supported & (1 << 8) == 0  # CSV is not claimed
    assert od[0x605A].default == 6  # quick stop: slow down on the quick-stop ramp, stay there


@pytest.mark.parametrize(
    ("com", "mapping", "cob_base", "objects"),
    [
        (0x1400, 0x1600, 0x200, [(0x6040, 16), (0x6071, 16)]),  # RPDO1: controlword, target torque
        (0x1800, 0x1A00, 0x180, [(0x6041, 16), (0x6064, 32)]),  # TPDO1: statusword, position
    ],
    ids=["RPDO1", "TPDO1"],
)
def test_pdos_are_synchronous_without_timers_and_map_what_the_cycle_carries(
    od, com, mapping, cob_base, objects
) -> None:
    c = od[com]
    assert c[0].default == 5
    assert c[1].default == cob_base + NODE  # CiA 301 predefined connection set
    assert c[2].default == 1  # transmission type 1: every SYNC
    assert c[3].default == 0  # no inhibit time
    assert c[5].default == 0  # no event timer: the SYNC alone triggers
    m = od[mapping]
    assert m[0].default == len(objects)
    for sub, (index, bits) in enumerate(objects, start=1):
        assert m[sub].default == (index << 16) | bits  # index, subindex 0, length in bits
    for sub in range(len(objects) + 1, 9):
        assert m[sub].default == 0
    payload_bits = sum(bits for _, bits in objects)
    expected = link.RPDO_BYTES if cob_base == 0x200 else link.TPDO_BYTES
    assert payload_bits == 8 * expected
    for index, _ in objects:
        assert od[index].pdo_mappable


def test_the_consumer_heartbeat_entry_is_an_array_with_one_producer(od) -> None:
    hb = od[0x1016]
    assert hb[0].default == 1
    assert hb[1].default == 0  # off until open() writes host node << 16 | timeout ms


def test_the_bus_load_of_a_cycle_counts_sync_and_both_drives_pdos() -> None:
    one = link.frame_bits(link.RPDO_BYTES) + link.frame_bits(link.TPDO_BYTES)
    assert link.cycle_bits(1) == link.frame_bits(0) + one
    assert link.cycle_bits(2) == link.frame_bits(0) + 2 * one
    # the worst-case lengths of a classical 11-bit-id data frame (Davis, Burns, Bril, Lukkien
    # 2007, "Controller Area Network schedulability analysis refuted, revisited and revised")
    assert [link.frame_bits(n) for n in (0, 1, 4, 6, 8)] == [55, 65, 95, 115, 135]
    with pytest.raises(ValueError):
        link.frame_bits(9)


#: CiA 402 Table "Statusword bits for the device states" as the standard prints it: bits 6..0
#: (switch on disabled, quick stop, voltage enabled ignored where 'x', fault, operation enabled,
#: switched on, ready to switch on); 'x' is "any".
CIA402_STATES = {
    "NOT_READY": "0xx0000",
    "SWITCH_ON_DISABLED": "1xx0000",
    "READY_TO_SWITCH_ON": "01x0001",
    "SWITCHED_ON": "01x0011",
    "OPERATION_ENABLED": "01x0111",
    "QUICK_STOP_ACTIVE": "00x0111",
    "FAULT_REACTION_ACTIVE": "0xx1111",
    "FAULT": "0xx1000",
}


def _matches(sw: int, pattern: str) -> bool:
    return all(c == "x" or int(c) == (sw >> (6 - i)) & 1 for i, c in enumerate(pattern))


def test_every_statusword_decodes_to_the_state_of_the_cia402_table() -> None:
    for sw in range(1 << 16):
        states = [name for name, pattern in CIA402_STATES.items() if _matches(sw, pattern)]
        assert len(states) <= 1, (hex(sw), states)
        want = states[0] if states else "NOT_READY"  # patterns the table leaves undefined
        assert link.decode_statusword(sw).name == want, hex(sw)


def test_each_state_reports_a_statusword_of_its_own_pattern() -> None:
    for state in link.DriveState:
        assert link.decode_statusword(state.statusword) is state
        assert state.statusword & link.SW_REMOTE


@pytest.mark.parametrize("bit", [14, 15, 11])
def test_the_sample_toggle_is_read_from_its_configured_bit(bit: int) -> None:
    lnk = link.CanOpenLink.__new__(link.CanOpenLink)
    lnk.cfg = link.CanLinkConfig("vcan0", (1000.0, 1000.0), sample_toggle_bit=bit)
    base = link.DriveState.OPERATION_ENABLED.statusword
    assert lnk._toggle_of(base & ~(1 << bit)) == 0
    assert lnk._toggle_of(base | (1 << bit)) == 1
    lnk.cfg = link.CanLinkConfig("vcan0", (1000.0, 1000.0), sample_toggle_bit=None)
    assert lnk._toggle_of(base | (1 << 14)) is None


def test_a_pdo_mapping_entry_is_index_subindex_length() -> None:
    # CiA 301: bits 31-16 index, 15-8 subindex, 7-0 length in bits
    assert link._map_entry(0x6064, 0, 32) == 0x6064_0020
    assert link._map_entry(0x1A00, 3, 8) == 0x1A00_0308
    assert link._map_entry(0x2001, 0xFF, 16) == 0x2001_FF10


def _error_handler() -> link.CanOpenLink:
    import threading

    import can

    from hal.interface import LinkStats

    lnk = link.CanOpenLink.__new__(link.CanOpenLink)
    lnk._cond = threading.Condition()
    lnk._stats = LinkStats()
    lnk._bus_state_frames = can.BusState.ACTIVE
    lnk._crc_this_cycle = 0
    return lnk


#: Linux include/uapi/linux/can/error.h, as the kernel defines them
CAN_ERR_FLAG, ERR_CRTL, ERR_PROT, ERR_BUSOFF = 0x2000_0000, 0x04, 0x08, 0x40
CRTL_RX_WARNING, CRTL_TX_WARNING, CRTL_RX_PASSIVE, CRTL_TX_PASSIVE = 0x04, 0x08, 0x10, 0x20


@pytest.mark.parametrize(
    ("class_bits", "data1", "state", "protocol_errors"),
    [
        (ERR_CRTL, CRTL_RX_WARNING, "ACTIVE", 0),  # a warning level is not passive
        (ERR_CRTL, CRTL_TX_WARNING | CRTL_RX_WARNING, "ACTIVE", 0),
        (ERR_CRTL, CRTL_RX_PASSIVE, "PASSIVE", 0),
        (ERR_CRTL, CRTL_TX_PASSIVE, "PASSIVE", 0),
        (ERR_PROT, 0, "ACTIVE", 1),  # bit/form/stuff/CRC: a corrupt frame
        (ERR_BUSOFF, 0, "ERROR", 0),
        (ERR_BUSOFF | ERR_PROT, 0, "ERROR", 1),
    ],
)
def test_error_frames_set_the_bus_state_and_count_protocol_errors(
    class_bits, data1, state, protocol_errors
) -> None:
    import can

    lnk = _error_handler()
    msg = can.Message(
        arbitration_id=CAN_ERR_FLAG | class_bits, is_error_frame=True, data=[0, data1, 0, 0, 0, 0, 0, 0]
    )
    lnk._on_error_frame(msg)
    assert lnk._bus_state_frames is getattr(can.BusState, state)
    assert lnk._crc_this_cycle == protocol_errors
    assert lnk._stats.errors == 1
