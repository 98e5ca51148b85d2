"""The emulated CAN drives' own reactions: CiA 402 quick stop as 0x605A says, with the drive's
own ramp at 0x6085, and the reaction to a lost master as 0x6007 says; the link writes all three
at open() from its configuration.

A move is made with a constant torque through the link; then the controlword's quick stop bit
is sent once (``link.write(..., quick_stop=True)``) and the cycle runs on SYNC alone, so the
drive is left to its own reaction.  Speeds are the plant's motor speeds; the ramp is set slow
(500 rad/s^2) so that it is told apart from torque off (the dynamic brake stops in tens of ms).
"""

from __future__ import annotations

import math
import time

import pytest

from hal.can.link import ABORT_DISABLE_VOLTAGE, ABORT_FAULT, ABORT_NONE, CanLinkConfig, DriveState
from hal.emulated_drive import RAMP_STILL_RAD_S
from sim_backend.physics.robots import get_robot
from tools.backends.can import start_can_emulated
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

ROBOT = get_robot("robot1")
CFG = controller_config(ROBOT, "original")
START, _ = standard_targets(ROBOT, stop_positions_counts(ROBOT)[8])
DECEL_RAD_S2 = 500.0
DECEL_COUNTS = round(DECEL_RAD_S2 * ROBOT.counts_per_rad)


def _spin_up(s, cycles: int = 60, torque_nm: float = 0.05) -> float:
    """Enable through the 402 walk and drive the T axis at a constant torque; its speed, rad/s."""
    link = s.link
    for tick in range(cycles):
        link.read(tick)
        link.write([torque_nm, 0.0], enable=True, quick_stop=False)
        link.sync()
    assert s.emulator.states()[0] is DriveState.OPERATION_ENABLED
    return s.emulator.drive.plant.motor_speeds[0]


def _after_quick_stop(s, start_tick: int, cycles: int) -> tuple[list[float], list[DriveState]]:
    """Quick stop once, then SYNC alone: the T motor's speed and state each cycle."""
    link, emu = s.link, s.emulator
    link.read(start_tick)
    link.write([0.0, 0.0], enable=True, quick_stop=True)
    link.sync()
    speeds, states = [], []
    for tick in range(start_tick + 1, start_tick + 1 + cycles):
        link.read(tick)
        link.sync()
        speeds.append(emu.drive.plant.motor_speeds[0])
        states.append(emu.states()[0])
    return speeds, states


@pytest.mark.parametrize("option", [6, 2])
def test_quick_stop_brakes_on_the_drives_own_ramp(option) -> None:
    s = start_can_emulated(
        ROBOT, CFG, START, quick_stop_option=option, quick_stop_decel_counts_s2=DECEL_COUNTS
    )
    try:
        assert [ax.quick_stop_option for ax in s.emulator.axes] == [option, option]  # written at open()
        w0 = _spin_up(s)
        assert w0 > 20.0, w0
        ramp_s = w0 / DECEL_RAD_S2
        speeds, states = _after_quick_stop(s, 60, round(2 * ramp_s / CFG.period_s) + 40)
    finally:
        s.close()
    dt = CFG.period_s
    still = next(i for i, w in enumerate(speeds) if abs(w) < RAMP_STILL_RAD_S)
    # The drive's own ramp: at rest after w0 / decel (its speed loop lags by a few periods).
    assert 0.9 * ramp_s <= (still + 1) * dt <= ramp_s + 0.03, (still, ramp_s, w0)
    # On the way it follows the ramp, never faster (a brake would be far below it).
    for i, w in enumerate(speeds[:still]):
        assert w >= w0 - DECEL_RAD_S2 * (i + 1) * dt - 2.0, (i, w)
    assert states[0] is DriveState.QUICK_STOP_ACTIVE
    end = DriveState.QUICK_STOP_ACTIVE if option == 6 else DriveState.SWITCH_ON_DISABLED
    assert states[-1] is end, states[-1]
    assert max(abs(w) for w in speeds[still + 5 :]) < RAMP_STILL_RAD_S  # and it stays at rest


def test_quick_stop_option_0_is_torque_off_at_once() -> None:
    s = start_can_emulated(ROBOT, CFG, START, quick_stop_option=0, quick_stop_decel_counts_s2=DECEL_COUNTS)
    try:
        assert _spin_up(s) > 20.0
        _, states = _after_quick_stop(s, 60, 5)
        torque = s.emulator.applied_torque_nm()
        amplifier = s.emulator.drive.enabled
    finally:
        s.close()
    # From the first cycle: Switch On Disabled, no torque, the amplifier off (dynamic brake).
    assert set(states) == {DriveState.SWITCH_ON_DISABLED} and torque == (0.0, 0.0) and not amplifier


@pytest.mark.parametrize(
    ("abort", "state"),
    [
        (ABORT_FAULT, DriveState.FAULT),
        (ABORT_DISABLE_VOLTAGE, DriveState.SWITCH_ON_DISABLED),
        (ABORT_NONE, DriveState.OPERATION_ENABLED),
    ],
)
def test_a_lost_master_gets_the_configured_reaction(abort, state) -> None:
    """The host stops cycling (no SYNC, no heartbeat): each drive reacts as 0x6007 says.  Wall
    clock: the drive's consumer time, with a loaded machine's margin."""
    s = start_can_emulated(ROBOT, CFG, START, abort_connection_option=abort)
    try:
        _spin_up(s, cycles=20)
        consumer_s = s.link.cfg.heartbeat_timeout_ms / 1e3
        deadline = time.monotonic() + consumer_s + 1.0
        while time.monotonic() < deadline and not (s.emulator.trips and abort != ABORT_NONE):
            time.sleep(0.005)
        if abort == ABORT_NONE:
            assert not s.emulator.trips
        else:
            assert s.emulator.trips, "the drive did not notice the silent host"
        got = s.emulator.states()
    finally:
        s.close()
    assert set(got) == {state}, got


def test_the_link_refuses_option_codes_the_drive_does_not_have() -> None:
    with pytest.raises(ValueError, match="quick_stop_option"):
        CanLinkConfig(channel="x", counts_per_rad=(1.0, 1.0), quick_stop_option=3)
    with pytest.raises(ValueError, match="abort_connection_option"):
        CanLinkConfig(channel="x", counts_per_rad=(1.0, 1.0), abort_connection_option=4)
    assert math.isclose(DECEL_COUNTS / ROBOT.counts_per_rad, DECEL_RAD_S2, rel_tol=1e-3)
