"""The HAL's defaults and edge values a drive or a report relies on (issue 19: the hal survivors
of `scara bench mutation`'s seed-24 sample, docs/benchmarks.md).

Each of these was a mutant no test noticed: a reading's default fault code, the report's
round-trip resolution, a frozen scale, the CiA 402 statusword patterns, the drive dictionary's
power-on values, the CAN link's default receive window, and the round trip a Modbus TCP link
measures at open(). Later (session 5): the quick-stop deceleration's default against both
documents, and the PDOs a drive ships beyond the two the link uses, disabled at open() on their
CiA 301 COB-IDs.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

import hal.can.emulator
from hal.can import eds
from hal.can.link import (
    ABORT_FAULT,
    QUICK_STOP_DECEL_DEFAULT,
    CanLinkConfig,
    CanOpenLink,
    DriveState,
    _pdo_records,
    cia402_dictionary,
    decode_statusword,
)
from hal.interface import AxisReading, AxisScale, LinkStats
from hal.modbus import link as modbus_link
from sim_backend.physics.robots import ROBOT1
from tools.backends import modbus as bm
from tools.backends.can import start_can_emulated
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts


def test_a_reading_without_a_fault_carries_fault_code_zero() -> None:
    # CiA 402 error code 0x0000 is "no error": a drive that reports no fault reports code 0
    r = AxisReading(counts=5, position_rad=0.1, sample_tick=3, enabled=True, fault=False)
    assert r.fault_code == 0 and r.fault_detail == ""


@pytest.mark.parametrize(
    "worst_s, shown_ms", [(0.0012345678, 1.235), (0.0, 0.0), (0.25, 250.0), (1.9999e-6, 0.002)]
)
def test_link_report_gives_the_worst_round_trip_in_ms_to_the_microsecond(worst_s, shown_ms) -> None:
    d = LinkStats(frames_sent=2, worst_round_trip_s=worst_s, extra={"x": 1}).as_dict()
    assert d["worst_round_trip_ms"] == shown_ms and d["frames_sent"] == 2 and d["x"] == 1


def test_an_axis_scale_cannot_be_changed_under_a_running_link() -> None:
    s = AxisScale(counts_per_rad=651.9)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.counts_per_rad = 1.0  # type: ignore[misc]
    assert hash(s) == hash(AxisScale(651.9))


@pytest.mark.parametrize("state", list(DriveState))
def test_every_drive_state_reports_a_statusword_that_decodes_to_it(state: DriveState) -> None:
    sw = state.statusword
    assert 0 <= sw <= 0xFFFF, (state, sw)  # a UNSIGNED16 on the wire
    assert decode_statusword(sw) is state, (state, hex(sw))
    mask, value = state.value
    assert 0 <= value <= mask <= 0xFF and value & ~mask == 0, state


def test_the_drive_dictionary_powers_on_silent_and_without_a_command() -> None:
    od = cia402_dictionary(1)
    # no heartbeat until the host configures one at open(); no command bit set at power-on
    # (nothing moves without an explicit enable)
    assert od[0x1017].default == 0
    assert od[0x6040].default == 0 and od[0x6040].pdo_mappable


@pytest.mark.parametrize("period_s", [1e-3, 2e-3, 4e-3])
def test_the_can_link_waits_nine_tenths_of_a_cycle_for_the_tpdos(period_s: float) -> None:
    link = CanOpenLink(CanLinkConfig("unused", (651.9, 651.9), period_s=period_s))
    assert link.rx_timeout_s == pytest.approx(0.9 * period_s, rel=1e-12)
    given = CanOpenLink(CanLinkConfig("unused", (651.9, 651.9), period_s=period_s, rx_timeout_s=3e-4))
    assert given.rx_timeout_s == 3e-4


def test_a_tcp_link_on_a_drive_clock_measures_its_round_trip_at_open() -> None:
    # a drive on its own clock (not host-paced): open() measures the median of 7 round trips.
    # A 50 ms cycle, so that a loaded machine's round trip cannot make open() refuse the link.
    cfg = dataclasses.replace(controller_config(ROBOT1, "original"), period_s=0.05)
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    link, _, close = bm.open_modbus_emulated("tcp", ROBOT1, cfg, start=start, host_paced=False)
    try:
        rtt = link.measured_round_trip_s
        assert not link.cfg.host_paced and rtt is not None
        assert 0.0 < rtt < link.cfg.timeout_s * (link.cfg.retries + 1), rtt
    finally:
        close()


DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize(
    "doc, pattern",
    [
        ("can.md", r"\| 0x6085 \|[^\n]*default (\d+) \((\d+) rad/s\^2\)"),
        ("modbus.md", r"\| QUICK_STOP_DECEL \|[^\n]*default (\d+): (\d+) rad/s\^2\)"),
    ],
)
def test_the_quick_stop_deceleration_default_is_the_documented_one(doc: str, pattern: str) -> None:
    """Both drives' own ramp: the documented counts/s^2, which are the documented rad/s^2 at the
    motor at 4000 counts per revolution (1000 lines, quadrature), rounded to a whole count."""
    m = re.search(pattern, (DOCS / doc).read_text(encoding="utf-8"))
    assert m, f"docs/{doc} no longer states the quick-stop deceleration's default"
    counts, rad_s2 = int(m[1]), int(m[2])
    assert counts == round(rad_s2 * 4000 / (2 * math.pi)), (doc, counts, rad_s2)
    assert QUICK_STOP_DECEL_DEFAULT == modbus_link.QUICK_STOP_DECEL_DEFAULT == counts
    assert cia402_dictionary(3)[0x6085].default == counts
    assert modbus_link.ModbusLinkConfig("tcp").quick_stop_decel_counts_s2 == counts


#: CiA 301: bit 31 of a PDO's COB-ID set means the PDO does not exist (is not valid)
CIA301_NOT_VALID = 0x8000_0000
#: CiA 301's predefined connection set: the COB-ID of PDO n is base + (n - 1) * 0x100 + node id
PREDEFINED_COB_BASE = {
    ("RPDO", 2): 0x300,
    ("RPDO", 3): 0x400,
    ("RPDO", 4): 0x500,
    ("TPDO", 2): 0x280,
    ("TPDO", 3): 0x380,
    ("TPDO", 4): 0x480,
}
PDO_COM_INDEX = {"RPDO": 0x1400, "TPDO": 0x1800}
PDO_MAP_INDEX = {"RPDO": 0x1600, "TPDO": 0x1A00}


def _drive_with_four_pdos(node_id: int, rated_torque_mnm: int = 1000):
    """A drive's dictionary that ships PDOs 2-4 both ways, enabled on their predefined COB-IDs."""
    od = cia402_dictionary(node_id, rated_torque_mnm)
    for (kind, n), base in PREDEFINED_COB_BASE.items():
        _pdo_records(
            od, PDO_COM_INDEX[kind] + n - 1, PDO_MAP_INDEX[kind] + n - 1, f"{kind} {n}", base + node_id, []
        )
    return od


def test_open_disables_the_other_pdos_a_drive_ships_on_their_own_cob_ids(tmp_path, monkeypatch) -> None:
    """A drive with PDOs 2-4 enabled (its EDS lists them): open() leaves only PDO 1 of each
    direction valid and writes each other one's predefined COB-ID with the not-valid bit 31."""
    monkeypatch.setattr(hal.can.emulator, "cia402_dictionary", _drive_with_four_pdos)
    paths = []
    for node_id in (1, 2):
        path = tmp_path / f"drive{node_id}.eds"
        eds.export(_drive_with_four_pdos(node_id), path)
        paths.append(str(path))
    cfg = controller_config(ROBOT1, "original")
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    s = start_can_emulated(ROBOT1, cfg, start, eds=tuple(paths), rx_timeout_s=0.5)
    try:
        for ax in s.emulator.axes:
            node_id = ax.node.id
            for (kind, n), base in PREDEFINED_COB_BASE.items():
                got = ax.node.sdo[PDO_COM_INDEX[kind] + n - 1][1].raw
                assert got == CIA301_NOT_VALID | (base + node_id), (node_id, kind, n, hex(got))
            for kind, base in (("RPDO", 0x200), ("TPDO", 0x180)):
                assert ax.node.sdo[PDO_COM_INDEX[kind]][1].raw == base + node_id, (node_id, kind)
    finally:
        s.close()


def test_open_writes_the_configured_reactions_into_each_drive() -> None:
    """0x605A, 0x6007 and 0x6085 as configured (none of them the drive's power-on value) reach
    both drives at open(), and 0x1006 the cycle period."""
    cfg = controller_config(ROBOT1, "original")
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    od = cia402_dictionary(1)
    options = {
        "quick_stop_option": 2,
        "abort_connection_option": ABORT_FAULT,
        "quick_stop_decel_counts_s2": 123_457,
    }
    assert (od[0x605A].default, od[0x6007].default, od[0x6085].default) != tuple(options.values())
    assert od[0x6007].default != ABORT_FAULT and od[0x605A].default != 2
    s = start_can_emulated(ROBOT1, cfg, start, rx_timeout_s=0.5, **options)
    try:
        for ax in s.emulator.axes:
            got = (ax.quick_stop_option, ax.abort_option, ax.decel_counts_s2)
            assert got == (2, ABORT_FAULT, 123_457), (ax.name, got)
            # CiA 301 0x1006, the communication cycle period in microseconds
            assert ax.node.sdo[0x1006].raw == round(cfg.period_s * 1e6) > 0, (
                ax.name,
                ax.node.sdo[0x1006].raw,
            )
    finally:
        s.close()


def test_the_heartbeat_emergency_code_is_the_documented_one() -> None:
    """docs/can.md: a drive that loses its master "quick-stops itself, EMCY 0x8130" (CiA 301's
    life guard / heartbeat error); the drive and the host share the constant."""
    from hal.can.link import EMCY_HEARTBEAT

    codes = set(re.findall(r"EMCY (0x[0-9A-F]{4})", (DOCS / "can.md").read_text(encoding="utf-8")))
    assert codes == {"0x8130"} and EMCY_HEARTBEAT == 0x8130, codes


@pytest.mark.parametrize("shown", [-1, 0, 9, 11])
def test_a_drive_that_shows_another_mode_than_cst_is_refused(shown: int, monkeypatch) -> None:
    """0x6061 (modes of operation display) other than 10 after the link asked for 10: refused at
    open(), whichever side of 10 the drive's mode is."""
    from hal.can.emulator import CanDriveEmulator
    from hal.can.link import CanLinkError

    real = CanDriveEmulator._on_read

    def shows(self, i, index, subindex, od):
        return shown if index == 0x6061 else real(self, i, index, subindex, od)

    monkeypatch.setattr(CanDriveEmulator, "_on_read", shows)
    cfg = controller_config(ROBOT1, "original")
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    with pytest.raises(CanLinkError, match=r"refused mode 10"):
        start_can_emulated(ROBOT1, cfg, start, rx_timeout_s=0.5)


def test_the_can_link_reports_the_round_trip_of_a_cycle_it_received() -> None:
    """A cycle whose TPDOs all arrived sets the report's worst round trip (SYNC sent to the
    last TPDO received): after a few clean cycles it is above zero."""
    cfg = controller_config(ROBOT1, "original")
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    s = start_can_emulated(ROBOT1, cfg, start, rx_timeout_s=0.5)
    try:
        for tick in range(5):
            s.link.read(tick)
            s.link.write([0.0, 0.0], False, False)
            s.link.sync()
        stats = s.link.stats()
        assert stats.frames_received >= 10 and stats.worst_round_trip_s > 0.0, stats
    finally:
        s.close()


def test_every_documented_quick_stop_option_is_accepted_and_reaches_the_drive() -> None:
    """docs/can.md's 0x605A table (0; 1, 2; 5, 6): each code is a configuration the link takes
    and writes, and the emulated drive holds; 3 (not in the table) is refused at once."""
    from hal.can.link import CanLinkError

    text = (DOCS / "can.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| (?:0x605A quick stop)? ?\| ([\d, ]+?)(?: \(default \d\))? \|", text, flags=re.M)
    codes = sorted({int(c) for row in rows for c in row.split(",")})
    assert codes == [0, 1, 2, 5, 6], rows
    cfg = controller_config(ROBOT1, "original")
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    for code in codes:
        s = start_can_emulated(ROBOT1, cfg, start, rx_timeout_s=0.5, quick_stop_option=code)
        try:
            assert [ax.quick_stop_option for ax in s.emulator.axes] == [code, code], code
        finally:
            s.close()
    with pytest.raises((CanLinkError, ValueError), match="quick_stop_option"):
        CanLinkConfig("unused", (651.9, 651.9), quick_stop_option=3)


def test_the_host_heartbeat_is_an_nmt_operational_frame_of_the_host_node() -> None:
    """CiA 301: a heartbeat is COB-ID 0x700 + the producer's node id, one byte of NMT state
    (0x05 operational); the drives consume the host's (node 0x7F) through 0x1016."""
    import can

    cfg = controller_config(ROBOT1, "original")
    start, _ = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    s = start_can_emulated(ROBOT1, cfg, start, rx_timeout_s=0.5, heartbeat_period_ms=10)
    bus = can.Bus(interface="virtual", channel=s.channel, receive_own_messages=False)
    try:
        seen: list[tuple[int, bytes]] = []
        beats: list[bytes] = []
        for tick in range(5000):  # until three heartbeats (10 ms apart) are seen, however fast
            s.link.read(tick)
            s.link.write([0.0, 0.0], False, False)
            s.link.sync()
            while (msg := bus.recv(0.0)) is not None:
                seen.append((msg.arbitration_id, bytes(msg.data)))
            beats = [data for cob, data in seen if cob == 0x700 + 0x7F]
            if len(beats) >= 3:
                break
        assert len(beats) >= 3 and all(d == b"\x05" for d in beats), sorted({c for c, _ in seen})
    finally:
        bus.shutdown()
        s.close()


def test_a_fresh_can_link_reports_no_late_tpdo() -> None:
    """The report's ``tpdo_late`` starts at zero (a survivor of ``scara bench mutation`` seed
    1980388997, can/link.py ``self._late = 0``)."""
    link = CanOpenLink(CanLinkConfig("unused", (651.9, 651.9), period_s=1e-3))
    assert link.stats().extra["tpdo_late"] == 0


def test_a_protocol_error_frame_counts_a_crc_and_leaves_the_bus_active() -> None:
    """A protocol-violation error frame (CAN_ERR_PROT) is a CRC for the budget; its data[1] is
    not a controller-state byte, so passive bits there do not make the bus passive: only a frame
    with CAN_ERR_CRTL set does (a survivor of seed 1980388997: ``&`` -> ``|`` on CAN_ERR_CRTL)."""
    import can

    from hal.can.link import CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE, CAN_ERR_PROT

    link = CanOpenLink(CanLinkConfig("unused", (651.9, 651.9), period_s=1e-3))
    data = bytes([0, CAN_ERR_CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0])
    link._on_error_frame(can.Message(arbitration_id=CAN_ERR_PROT, is_error_frame=True, data=data))
    assert link._bus_state_frames is can.BusState.ACTIVE and link._crc_this_cycle == 1
    link._on_error_frame(can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True, data=data))
    assert link._bus_state_frames is can.BusState.PASSIVE


@pytest.mark.parametrize("position_rad, counts", [(1e12, 2**31 - 1), (-1e12, -(2**31))])
def test_a_csp_target_past_integer32_is_clamped_to_it(position_rad: float, counts: int) -> None:
    """0x607A is INTEGER32: a target beyond it is clamped to its ends, not wrapped or beyond (a
    survivor of seed 1980388997: ``2**31 - 1`` -> ``2**31 + 1``)."""
    from types import SimpleNamespace

    ax = SimpleNamespace(scale=AxisScale(651.9), counts=7)
    assert CanOpenLink._position_counts(ax, position_rad) == counts  # type: ignore[arg-type]


def test_the_receive_thread_priority_is_given_back_to_the_calling_thread() -> None:
    """``_scheduling_for_new_threads`` raises the calling thread to SCHED_FIFO while the block
    runs, then gives the thread its own policy and priority back, not another process's (a
    survivor of ``scara bench mutation`` seed 1980388997: ``sched_getparam(0)`` -> ``(1)``, PID 1's
    parameters). Run in a thread of its own at SCHED_FIFO 3, so that the two differ."""
    import os
    import threading

    from hal.can.link import _scheduling_for_new_threads

    seen: dict[str, object] = {}

    def body() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(3))
        except (OSError, AttributeError) as exc:
            seen["skip"] = exc
            return
        try:
            with _scheduling_for_new_threads(20) as what:
                seen["inside"] = (what, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            seen["after"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        except Exception as exc:  # noqa: BLE001 (reported to the test's thread)
            seen["error"] = exc

    t = threading.Thread(target=body)
    t.start()
    t.join()
    if "skip" in seen:
        pytest.skip(f"SCHED_FIFO refused here: {seen['skip']}")
    assert "error" not in seen, seen
    assert seen["inside"] == ("granted", os.SCHED_FIFO, 20), seen
    assert seen["after"] == (os.SCHED_FIFO, 3), seen


def test_a_tpdo_with_no_sync_outstanding_serves_the_next_read() -> None:
    """A TPDO that answers no SYNC on record (the first after open(), or after ``reset()`` cleared
    the outstanding ones) is stamped with the tick the next read serves, not an older one (a
    survivor of ``scara bench mutation`` seed 545655586, can/link.py: ``+ 1`` -> ``- 1``)."""
    from types import SimpleNamespace

    from hal.can.link import TPDO_BYTES, _Axis

    link = CanOpenLink(CanLinkConfig("unused", (651.9, 651.9), period_s=1e-3))
    ax = _Axis(node=None, name="T", scale=AxisScale(651.9))  # type: ignore[arg-type]
    link._axes = [ax]
    link._read_tick = 41

    class Pdo(dict):
        data = bytes(TPDO_BYTES)

    link._on_tpdo(0, Pdo({0x6041: SimpleNamespace(raw=0x4027), 0x6064: SimpleNamespace(raw=1234)}))
    assert ax.sample == (1234, 42) and not ax.pending, ax


def test_a_closed_sim_link_is_disabled() -> None:
    """``close()`` takes the simulated amplifier out of enable: a reading after it says so and the
    next period brakes instead of applying the last torque (a survivor of ``scara bench
    mutation`` seed 1643352976, sim.py ``close``)."""
    from hal.sim import SimLink
    from sim_backend.physics.plant import Plant

    link = SimLink(Plant(ROBOT1, 1e-3))
    link.write([1.0, 1.0], True, False)
    assert all(a.enabled for a in link.read(0).axes)
    link.close()
    assert not any(a.enabled for a in link.read(1).axes)


def test_a_modbus_link_is_on_a_drive_clock_unless_told() -> None:
    """``host_paced`` is for the lock-step emulator only: a real drive runs on its own clock, so
    by default ``open()`` measures the TCP round trip against the cycle (a survivor of seed
    1643352976, modbus/link.py ``host_paced: bool = False``)."""
    assert modbus_link.ModbusLinkConfig("tcp", port="x").host_paced is False
    assert modbus_link.ModbusLinkConfig("rtu", port="x").host_paced is False


def test_the_next_host_heartbeat_is_one_period_after_this_one() -> None:
    """The host heartbeat is sent every ``heartbeat_period_ms`` (CiA 301 0x1017 of the host), so
    the next is due one period after the one just sent (a survivor of seed 1643352976,
    can/link.py: ``now + period`` -> ``now / period``)."""
    from types import SimpleNamespace

    sent: list[int] = []
    link = CanOpenLink(
        CanLinkConfig(
            "unused", (651.9, 651.9), period_s=1e-3, heartbeat_period_ms=250, heartbeat_timeout_ms=1000
        )
    )
    net = SimpleNamespace(send_message=lambda cob, data: sent.append(cob))
    link._net = lambda: net  # type: ignore[method-assign]
    link._send_host_heartbeat(100.0)
    assert link._next_heartbeat == pytest.approx(100.25, abs=1e-12) and sent == [0x77F], sent
