"""The CAN stack end to end: CanOpenLink <-> virtual bus <-> emulated CiA 402 drives <-> plant.

Every test runs on its own virtual channel.  Fault tests inject on the emulator at a known tick
and assert the controller latches the expected first cause within the stated bound of ticks,
and that the drives are left without torque (quick stop / disabled / fault), never the last
torque.  Bounds are the ones in docs/can.md.
"""

from __future__ import annotations

import math
import re
import time

import can
import numpy as np
import pytest

from controller.faults import Fault
from controller.loop import Mode, Request, new_state
from hal.can.link import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    CanLinkConfig,
    CanOpenLink,
    DriveState,
    cycle_bits,
    decode_statusword,
    error_frame,
    frame_bits,
)
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import get_robot
from tools.backends.can import decode_cycles, read_can_log, start_can_emulated
from tools.backends.registry import open_backend
from tools.runners.cycle import run_cycle
from tools.runners.lockstep import run_move_on_link
from tools.runners.simulated import simulate_move
from tools.runners.standard import STANDARD_MOVE, controller_config, standard_targets, stop_positions_counts

ROBOT = get_robot("robot1")
PRESET = "original"
CFG = controller_config(ROBOT, PRESET)
STOP = stop_positions_counts(ROBOT)[8]
START, TARGET = standard_targets(ROBOT, STOP)
SAFE_STATES = {
    DriveState.QUICK_STOP_ACTIVE,
    DriveState.SWITCH_ON_DISABLED,
    DriveState.FAULT,
    DriveState.READY_TO_SWITCH_ON,
}
WALK_CYCLES = 3  # shutdown -> switch on -> enable operation, one SYNC each


class Harness:
    """The lock-step runner of tools.runners.lockstep, opened up so a test can act between ticks."""

    def __init__(self, **link_overrides) -> None:
        self.s = start_can_emulated(ROBOT, CFG, START, **link_overrides)
        self.link, self.emu = self.s.link, self.s.emulator
        self.state = new_state(CFG)
        self.tick = 0
        self.out = None

    def cycle(self, request: Request | None = None, targets=None) -> None:
        self.fb, self.out = run_cycle(self.link, self.state, self.tick, request, targets)
        self.tick += 1

    def enable(self) -> None:
        self.cycle(Request.ENABLE)
        for _ in range(20):
            if self.state.mode is Mode.IDLE:
                return
            self.cycle()
        raise AssertionError(f"not enabled: {self.state.mode}, drives {self.emu.states()}")

    def start_move(self, ticks: int = 150) -> None:
        """Enable, start the standard move and run ``ticks`` into it (torque is large)."""
        self.enable()
        self.cycle(Request.MOVE, TARGET)
        for _ in range(ticks):
            self.cycle()
        assert self.state.mode is Mode.MOVING
        assert max(abs(t) for t in self.out.torque_nm) > 0.01

    def run_until_fault(self, max_ticks: int) -> int:
        for _ in range(max_ticks):
            self.cycle()
            if self.state.mode is Mode.FAULT:
                return self.state.latch.first.tick
        raise AssertionError(f"no fault within {max_ticks} ticks; stats {self.link.stats()}")

    def assert_safe(self, cycles: int = 3) -> None:
        """After the fault: a few more cycles, then no drive applies torque."""
        for _ in range(cycles):
            self.cycle()
        assert self.out.torque_nm == [0.0, 0.0] and self.out.quick_stop
        for ax in self.link._axes:
            assert ax.node.rpdo[1][0x6071].raw == 0  # the last torque sent is zero
        assert self.emu.applied_torque_nm() == (0.0, 0.0)
        assert set(self.emu.states()) <= SAFE_STATES, self.emu.states()

    def close(self) -> None:
        self.s.close()


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


@pytest.fixture
def h_no_toggle():
    """A link that does not read the statusword's sample toggle (a drive without it)."""
    harness = Harness(sample_toggle_bit=None)
    yield harness
    harness.close()


# --- the standard move -------------------------------------------------------------------


class QuantizedWalkSimLink(SimLink):
    """The simulated link with the CAN stack's two transport effects modelled independently:
    torque rounded to 0x6071 units (per mille of the drive's rated torque) and Operation
    Enabled reached ``WALK_CYCLES`` cycles after the enable request (the 402 walk)."""

    def __init__(self, plant: Plant, rated_nm: tuple[float, float]) -> None:
        super().__init__(plant)
        self.rated_nm = rated_nm
        self.enable_writes = 0

    def write(self, commands, enable, quick_stop):
        self.enable_writes = self.enable_writes + 1 if enable and not quick_stop else 0
        q = [round(c * 1000 / r) * r / 1000 for c, r in zip(commands, self.rated_nm, strict=True)]
        super().write(q, enable and self.enable_writes >= WALK_CYCLES, quick_stop)


def test_standard_move_through_can_matches_sim():
    # 2 s a wait for the TPDOs and 2 s of heartbeat (lock-step defaults 0.25 s, 0.5 s): a loaded
    # machine deschedules this process for hundreds of ms, and a retry or a heartbeat fault is
    # not what this test is about (it wants none)
    s = start_can_emulated(ROBOT, CFG, START, rx_timeout_s=2.0, heartbeat_timeout_ms=2000)
    s.plant.set_laser_reference(*TARGET)  # the laser fixture at the destination, as in simulate_move
    try:
        rec = run_move_on_link(s.link, CFG, TARGET, STANDARD_MOVE.record_s, probe=s.probe)
        rated = s.link.rated_torque_nm
    finally:
        s.close()
    assert rec.faults == ""
    stats = rec.stats
    assert stats["retries"] == 0 and stats["errors"] == 0
    assert stats["frames_received"] == 2 * stats["cycles"]

    # 1. Exactly the simulated link with the two transport effects modelled another way.
    sim = open_backend("sim", ROBOT, CFG, START)
    sim.aim_laser(TARGET)
    model = run_move_on_link(
        QuantizedWalkSimLink(sim.plant, rated),
        CFG,
        TARGET,
        STANDARD_MOVE.record_s,
        probe=sim.probe,
    )
    assert rec.laser_mm.shape == model.laser_mm.shape
    np.testing.assert_allclose(rec.laser_mm, model.laser_mm, rtol=0, atol=1e-12)

    # 2. Against the plain simulated link.  The CAN run is not delayed (the drive applies the
    # RPDO at the SYNC that follows it and answers with the position after the step), but
    # 0x6071 resolves 1/1000 of the rated torque (1.067 mN m, ~11 DAC units) and the 402 walk
    # takes 2 cycles more, during which the unactuated R motor drifts under tooth ripple.  Over
    # all 16 stops of robot1/original this raises the amplitude by +3.7 .. +5.7 %
    # (docs/can.md): 10 % is the bound.
    ref = simulate_move(ROBOT, PRESET, STOP)
    a_can, a_sim = rec.residual().amplitude_mm, ref.residual().amplitude_mm
    assert abs(a_can / a_sim - 1) < 0.10, (a_can, a_sim)
    assert rec.move_ticks == ref.move_ticks


# --- the 402 state machine, and the bus recording ------------------------------------------


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_402_walk_quick_stop_and_recording(tmp_path, suffix):
    log = str(tmp_path / f"walk{suffix}")
    s = start_can_emulated(ROBOT, CFG, START, log_path=log)
    link = s.link
    seen = []
    try:
        for tick in range(6):
            link.read(tick)
            link.write([0.1, -0.1], enable=True, quick_stop=False)
            link.sync()
            seen.append(link.drive_states())
        link.write([0.1, -0.1], enable=True, quick_stop=True)
        link.sync()
        seen.append(link.drive_states())
        link.write([0.1, -0.1], enable=True, quick_stop=True)
        link.sync()
        seen.append(link.drive_states())
        link.write([0.0, 0.0], enable=False, quick_stop=False)
        link.sync()
        seen.append(link.drive_states())
    finally:
        s.close()
    t_states = [st[0] for st in seen]
    assert t_states[:4] == [
        DriveState.READY_TO_SWITCH_ON,
        DriveState.SWITCHED_ON,
        DriveState.OPERATION_ENABLED,
        DriveState.OPERATION_ENABLED,
    ]
    assert t_states[6:] == [
        DriveState.QUICK_STOP_ACTIVE,
        DriveState.SWITCH_ON_DISABLED,
        DriveState.READY_TO_SWITCH_ON,
    ]

    cycles = decode_cycles(read_can_log(log))
    assert len(cycles.t_s) == 10  # 9 cycles + the SYNC close() sends
    cw = cycles.controlword[:9, 0].astype(int).tolist()
    assert cw == [
        CW_SHUTDOWN,
        CW_SWITCH_ON,
        CW_ENABLE_OPERATION,
        CW_ENABLE_OPERATION,
        CW_ENABLE_OPERATION,
        CW_ENABLE_OPERATION,
        CW_QUICK_STOP,
        CW_DISABLE_VOLTAGE,
        CW_SHUTDOWN,
    ]
    # Torque only once the drive reported Operation Enabled, never with a stop.
    tq = cycles.torque_permille[:9]
    assert np.all(tq[:3] == 0) and np.all(tq[6:] == 0)
    assert tq[3, 0] == round(0.1 / 1.067 * 1000) and tq[3, 1] == -tq[3, 0]
    states = [decode_statusword(int(sw)) for sw in cycles.statusword[:9, 1]]
    assert states[2] is DriveState.OPERATION_ENABLED
    assert np.all(np.isfinite(cycles.position_counts[:9]))


# --- faults --------------------------------------------------------------------------------


def _first(h: Harness):
    return h.state.latch.first


def test_timeout_when_a_drive_stops_answering(h):
    h.start_move()
    k = h.tick
    h.emu.stop_answering("R")
    fault_tick = h.run_until_fault(10)
    first = _first(h)
    assert first.fault is Fault.LINK and first.detail.startswith("TIMEOUT")
    assert "drive R" in first.detail
    assert fault_tick - k == h.link.cfg.timeout_cycles  # bound: timeout_cycles
    h.assert_safe()


def test_lost_frames_beyond_budget(h):
    h.start_move(50)
    budget = h.link.cfg.lost_budget
    drops = []
    for _ in range(budget + 1):
        drops.append(h.tick)
        h.emu.drop_tpdos("T", 1)
        for _ in range(5):
            h.cycle()
            if h.state.mode is Mode.FAULT:
                break
    first = _first(h)
    assert first.fault is Fault.LINK and first.detail.startswith("LOST_FRAMES"), first
    assert first.tick - drops[-1] == 1  # bound: the read after the (budget+1)-th loss
    h.assert_safe()


def test_single_lost_tpdo_recovers_and_is_counted(h):
    h.start_move(50)
    h.emu.drop_tpdos("R", 1)
    for _ in range(200):
        h.cycle()
    assert h.state.mode is Mode.MOVING and not h.state.latch.active
    st = h.link.stats()
    assert (st.errors, st.retries) == (1, 1)
    # the toggle (not flipped over the lost TPDO) put the count of answered SYNCs right: the
    # samples are of the present tick again, not one older
    assert [a.sample_tick for a in h.fb.axes] == [h.fb.tick, h.fb.tick], h.fb


def test_an_even_run_of_lost_tpdos_is_detected_and_latched(h):
    """An even run of lost TPDOs does not flip the toggle (hal/can/link.py), so the count of
    answered SYNCs stays that many behind: the samples read that many ticks older than they are
    (never newer), and every later TPDO comes in its cycle's wait with earlier SYNCs still
    unanswered.  After ``unanswered_cycles`` such cycles in a row the link latches LOST_FRAMES
    with that cause; the controller reads it on the next tick and takes the torque off.  (Two:
    the longest even run within the defaults, 3 silent cycles being a TIMEOUT; an offset over
    ``stale_limit_ticks`` is STALE_ENCODER already.)"""
    run = 2
    h.start_move(50)
    k = h.tick
    h.emu.drop_tpdos("R", run)
    for _ in range(run + 2):
        h.cycle()
    assert not h.state.latch.active, h.state.latch.first  # within lost_budget: no fault yet
    assert [h.fb.tick - a.sample_tick for a in h.fb.axes] == [0, run], h.fb
    fault_tick = h.run_until_fault(h.link.cfg.unanswered_cycles + 5)
    first = _first(h)
    assert first.fault is Fault.LINK and first.detail.startswith("LOST_FRAMES"), first
    assert "unanswered" in first.detail and "drive R" in first.detail, first
    # bound: the run's cycles, then unanswered_cycles + 1 answered ones, read on the next tick
    assert fault_tick - k == run + h.link.cfg.unanswered_cycles + 1, (fault_tick - k, first)
    h.assert_safe()


def test_a_drive_without_the_toggle_bit_has_one_lost_tpdo_detected(h_no_toggle):
    """Without the toggle bit no lost TPDO can be put right (docs/can.md): the samples read a
    tick older from the loss on, and the unanswered SYNC latches LOST_FRAMES like an even run."""
    h = h_no_toggle
    h.start_move(50)
    k = h.tick
    h.emu.drop_tpdos("T", 1)
    fault_tick = h.run_until_fault(h.link.cfg.unanswered_cycles + 5)
    first = _first(h)
    assert first.fault is Fault.LINK and "unanswered" in first.detail and "drive T" in first.detail, first
    assert fault_tick - k == 1 + h.link.cfg.unanswered_cycles + 1, (fault_tick - k, first)
    h.assert_safe()


def test_single_crc_error_is_retried_not_fatal(h):
    h.start_move(50)
    h.emu.corrupt_tpdos("R", 1)
    for _ in range(100):
        h.cycle()
    assert not h.state.latch.active
    st = h.link.stats()
    assert st.errors == 1 and st.retries == 1 and st.frames_received == 2 * st.extra["cycles"]


def test_crc_errors_beyond_budget(h):
    h.start_move(50)
    k = h.tick
    budget = h.link.cfg.crc_budget
    h.emu.corrupt_tpdos("R", budget + 1)
    fault_tick = h.run_until_fault(10)
    first = _first(h)
    assert first.fault is Fault.LINK and first.detail.startswith("CRC"), first
    assert fault_tick - k == budget + 1  # bound: the read after the (budget+1)-th error
    h.assert_safe()


def test_drive_fault_latched_then_explicit_reset(h):
    h.start_move()
    k = h.tick
    h.emu.inject_drive_fault("R", 0x2310)
    fault_tick = h.run_until_fault(5)
    first = _first(h)
    assert (first.fault, first.axis) == (Fault.DRIVE_FAULT, "R")
    assert fault_tick - k == 1  # bound: 1 (the TPDO answering the SYNC of the injection)
    assert h.fb.axes[1].fault_code == 0x2310  # from the drive's EMCY
    h.assert_safe()
    assert h.emu.states()[1] is DriveState.FAULT

    # The cause goes away: the drive stays in FAULT until the host's explicit reset.
    h.emu.clear_drive_fault("R")
    for _ in range(5):
        h.cycle()
    assert h.emu.states()[1] is DriveState.FAULT
    h.link.reset()
    for _ in range(3):
        h.cycle()
    assert h.emu.states()[1] is DriveState.SWITCH_ON_DISABLED
    h.cycle(Request.RESET)
    assert h.state.mode is Mode.DISABLED
    h.enable()


def test_frozen_encoder_is_stale(h):
    h.start_move()
    k = h.tick
    h.emu.freeze_encoder()
    fault_tick = h.run_until_fault(10)
    first = _first(h)
    assert first.fault is Fault.STALE_ENCODER
    assert fault_tick - k == CFG.stale_limit_ticks + 1  # bound: stale_limit_ticks + 1
    h.assert_safe()


def test_drive_leaving_operation_enabled(h):
    h.start_move()
    k = h.tick
    h.emu.drop_out_of_operation("T")
    fault_tick = h.run_until_fault(5)
    first = _first(h)
    assert (first.fault, first.axis) == (Fault.DRIVE_DISABLED, "T")
    assert fault_tick - k == 1  # bound: 1
    h.assert_safe()


@pytest.mark.parametrize(
    "bus_state, name", [(can.BusState.ERROR, "BUS_OFF"), (can.BusState.PASSIVE, "ERROR_PASSIVE")]
)
def test_bus_off_and_error_passive(h, bus_state, name):
    h.start_move()
    k = h.tick
    h.emu.signal_bus_state(bus_state)
    fault_tick = h.run_until_fault(5)
    first = _first(h)
    assert first.fault is Fault.LINK and first.detail.startswith(name), first
    assert fault_tick - k == 1  # bound: 1
    h.assert_safe()


def test_error_frames_alone_report_bus_off():
    """Without the hook (as on socketcan) the error frame on the bus is the evidence."""
    h = Harness()
    try:
        h.link.bus_state_hook = None
        h.start_move(20)
        k = h.tick
        h.emu.network.bus.send(error_frame("bus_off"))
        time.sleep(0.01)  # the frame reaches the host's notifier thread
        fault_tick = h.run_until_fault(5)
        assert _first(h).detail.startswith("BUS_OFF")
        assert fault_tick - k == 1
        h.assert_safe()
    finally:
        h.close()


def test_host_detects_lost_drive_heartbeat(h):
    h.enable()
    timeout_s = h.link.cfg.heartbeat_timeout_ms / 1e3
    period_s = h.link.cfg.heartbeat_period_ms / 1e3
    h.emu.stop_heartbeat("T")
    t0 = time.monotonic()
    h.run_until_fault(20000)
    elapsed = time.monotonic() - t0
    first = _first(h)
    assert first.fault is Fault.LINK and first.detail.startswith("HEARTBEAT"), first
    # bound: heartbeat_timeout_ms after the last heartbeat (which came <= one period before
    # the stop), plus one cycle; wall-clock, so with a margin for a loaded machine.
    assert timeout_s - period_s - 0.005 <= elapsed <= timeout_s + 0.1, elapsed
    # the message gives the age of the last heartbeat seen, in whole ms: the timeout or past it, no more
    # than the time since it now (the link's clock is time.time(), as canopen's timestamps)
    now = time.time()
    last = next(ax.node.nmt.timestamp for ax in h.link._axes if ax.name == "T")
    age_ms = float(re.search(r"for (\d+) ms \(timeout", first.detail).group(1))
    assert h.link.cfg.heartbeat_timeout_ms <= age_ms <= (now - last) * 1e3 + 1, (age_ms, first.detail)
    h.assert_safe()


def test_drive_quick_stops_when_host_stops_cycling(h):
    h.start_move()
    assert h.emu.applied_torque_nm() != (0.0, 0.0)
    last_sync = time.monotonic()
    consumer_s = h.link.cfg.heartbeat_timeout_ms / 1e3
    deadline = last_sync + consumer_s + 0.5
    while time.monotonic() < deadline and not h.emu.trips:
        time.sleep(0.002)
    removed = time.monotonic()
    assert len(h.emu.trips) >= 1, "the drive did not notice the silent host"
    assert h.emu.applied_torque_nm() == (0.0, 0.0)
    assert set(h.emu.states()) == {DriveState.QUICK_STOP_ACTIVE}
    trip = h.emu.trips[0]
    assert trip.cause in ("host heartbeat", "SYNC")
    # The drive's own bound: its consumer time, counted from the host's last heartbeat (sent
    # at most one heartbeat period before the last SYNC), plus its 2 ms poll.
    # (Wall clock: the upper margin is for a loaded machine.)
    assert consumer_s <= trip.silent_s <= consumer_s + 0.1, trip
    assert removed - last_sync <= consumer_s + 0.1
    # The host, when it cycles again, sees the drives gone from Operation Enabled.
    h.cycle()  # its read still holds the TPDO from before the silence
    h.cycle()
    assert h.state.mode is Mode.FAULT and _first(h).fault in (Fault.DRIVE_DISABLED, Fault.LINK)


# --- the link budget ------------------------------------------------------------------------


def test_frame_bits_and_budget():
    assert [frame_bits(n) for n in (0, 4, 6, 8)] == [55, 95, 115, 135]
    assert cycle_bits() == 55 + 2 * 95 + 2 * 115 == 475
    link = CanOpenLink(CanLinkConfig(channel="unused", counts_per_rad=(1.0, 1.0)))
    assert math.isclose(link.max_rate_hz(), 1e6 / 475)


def test_budget_refusal_message():
    cfg = CanLinkConfig(
        channel="budget-test-unopened", counts_per_rad=(1.0, 1.0), period_s=1e-3, bitrate=250_000
    )
    link = CanOpenLink(cfg)
    with pytest.raises(ValueError) as err:
        link.open()
    msg = str(err.value)
    for figure in (
        "1 ms",
        "1000 Hz",
        "475 bits",
        "SYNC 55",
        "RPDO 95",
        "TPDO 115",
        "475 kbit/s",
        "250 kbit/s",
        "526 cycles/s",
        "1.900 ms",
    ):
        assert figure in msg, (figure, msg)
    assert link.network is None  # refused before touching the bus


# --- scara emulate can ----------------------------------------------------------------------


def test_scara_emulate_can_serves_a_link(capsys):
    import argparse
    import threading
    import uuid

    from tools.backends.can import open_can_real
    from tools.cli import emulate as cmd_emulate

    parser = argparse.ArgumentParser()
    cmd_emulate.register(parser.add_subparsers())
    channel = f"emulate-{uuid.uuid4().hex[:8]}"
    args = parser.parse_args(
        ["emulate", "can", "--channel", channel, "--duration", "1.0", "--status-interval", "0.25"]
    )
    done = []
    t = threading.Thread(target=lambda: done.append(args.func(args)))
    t.start()
    time.sleep(0.2)
    link = open_can_real(channel, "virtual", CFG, rx_timeout_s=0.1)
    with link:
        for tick in range(10):
            fb = link.read(tick)
            link.write([0.0, 0.0], enable=True, quick_stop=False)
            link.sync()
        assert link.drive_states() == (DriveState.OPERATION_ENABLED,) * 2
        assert not fb.link_fault
        r_counts = fb.axes[1].counts
    t.join(3.0)
    assert done == [0]
    out = capsys.readouterr().out
    assert "node ids T=1 R=2" in out and "SYNC" in out
    start_counts = ROBOT.r_motor_rad(STANDARD_MOVE.r_start_m) * ROBOT.counts_per_rad
    assert abs(r_counts - start_counts) < 50  # zero torque: only tooth ripple moves it
