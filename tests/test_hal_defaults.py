"""The HAL's defaults and edge values a drive or a report relies on (issue 19: the hal survivors
of `scara bench mutation`'s seed-24 sample, docs/benchmarks.md).

Each of these was a mutant no test noticed: a reading's default fault code, the report's
round-trip resolution, a frozen scale, the CiA 402 statusword patterns, the drive dictionary's
power-on values, the CAN link's default receive window, and the round trip a Modbus TCP link
measures at open().
"""

from __future__ import annotations

import dataclasses

import pytest

from hal.can.link import CanLinkConfig, CanOpenLink, DriveState, cia402_dictionary, decode_statusword
from hal.interface import AxisReading, AxisScale, LinkStats
from sim_backend.physics.robots import ROBOT1
from tools.backends import modbus as bm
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
