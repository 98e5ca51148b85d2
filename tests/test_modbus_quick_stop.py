"""The emulated Modbus drive's own reactions: its QUICK_STOP control bit as REG_QUICK_STOP_OPTION
says (torque off, or its own ramp at REG_QUICK_STOP_DECEL then torque off or hold), and a silent
host as REG_WATCHDOG_REACTION says; the link writes them at open() from its configuration.

Lock-step TCP emulator: the host streams setpoints at a constant speed, then sets the bit and
keeps cycling with the same setpoint; the drive's own command (its position loop's input) is
read from the drive (``EmulatedDrive.position_cmd_counts``), its speed from the plant.
"""

from __future__ import annotations

import time

import pytest

from hal.modbus.link import WATCHDOG_QUICK_STOP, DriveFault
from sim_backend.physics.robots import get_robot
from tools.backends import modbus as bm
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

ROBOT = get_robot("robot1")
CFG = bm.link_config(controller_config(ROBOT, "original"), "tcp")
START, _ = standard_targets(ROBOT, stop_positions_counts(ROBOT)[8])
DECEL_COUNTS = 200_000  # counts/s^2: a slow ramp, told apart from torque off
SPEED_RAD_S = 20.0  # the streamed move's speed, T axis


def _open(**options):
    return bm.open_modbus_emulated("tcp", ROBOT, CFG, start=START, timeout_s=0.2, **options)


def _stream(link, cycles: int, t0: float = 0.0) -> float:
    """Enable and stream T setpoints at SPEED_RAD_S; returns the last T setpoint (rad)."""
    x = START[0] + t0
    for tick in range(cycles):
        link.read(tick)
        x = START[0] + t0 + SPEED_RAD_S * CFG.period_s * tick
        link.write([x, START[1]], enable=True, quick_stop=False)
        link.sync()
    return x


@pytest.mark.parametrize("option", [6, 2])
def test_the_drive_brakes_its_own_command_on_its_ramp(option) -> None:
    link, probe, close = _open(quick_stop_option=option, quick_stop_decel_counts_s2=DECEL_COUNTS)
    try:
        x = _stream(link, 40)
        assert probe.drive.enabled
        cpr = ROBOT.counts_per_rad
        v0 = SPEED_RAD_S * cpr  # counts/s of the drive's command
        ramp_s = v0 / DECEL_COUNTS
        link.drive_quick_stop = True
        cmds, status = [probe.drive.position_cmd_counts[0]], []  # the command at the bit
        for tick in range(40, 40 + round(2 * ramp_s / CFG.period_s) + 4):
            fb = link.read(tick)
            link.write([x, START[1]], enable=True, quick_stop=False)  # the host holds its setpoint
            link.sync()
            cmds.append(probe.drive.position_cmd_counts[0])
            status.append((probe.drive.enabled, link.drive_quick_stop_active))
        del fb
    finally:
        close()
    # The command comes to rest v0^2 / (2 decel) past where it was, in v0 / decel (per cycle);
    # a drive without torque follows the setpoint at once, so only the enabled cycles count.
    n = round(CFG.period_s / 1e-3)
    on = [e for e, _ in status]
    cmds = cmds[: 1 + (len(on) - on[::-1].index(True) if any(on) else 0)]
    travel = cmds[-1] - cmds[0]
    assert travel == pytest.approx(v0 * v0 / (2 * DECEL_COUNTS), rel=0.1), (travel, v0)
    moving = [abs(b - a) > 1e-9 for a, b in zip(cmds, cmds[1:], strict=False)]
    rest = len(moving) - moving[::-1].index(True)  # the cycle the command last moved
    assert rest * n * 1e-3 == pytest.approx(ramp_s, abs=2 * CFG.period_s), (rest, ramp_s)
    enabled, sw = status[-1]
    if option == 6:
        assert enabled and sw, status[-1]
    else:
        assert not enabled, status[-1]


def test_option_0_is_torque_off_at_once() -> None:
    link, probe, close = _open(quick_stop_option=0)
    try:
        x = _stream(link, 20)
        link.drive_quick_stop = True
        link.read(20)
        link.write([x, START[1]], enable=True, quick_stop=False)
        link.sync()
        enabled = probe.drive.enabled
    finally:
        close()
    assert not enabled


def test_a_silent_host_gets_the_configured_reaction() -> None:
    """Reaction 3: the watchdog latches its fault and the drive quick-stops (option 6: it stays
    enabled, holding), where the default reaction turns the torque off (test_modbus_link)."""
    link, probe, close = _open(watchdog_reaction=WATCHDOG_QUICK_STOP, watchdog_timeout_ms=1500)
    try:
        _stream(link, 10)
        stopped = time.monotonic()
        emu = probe.emulator
        while time.monotonic() - stopped < 1.5 + 1.0 + emu.self_stalled_s:
            if emu.latched_faults() & DriveFault.WATCHDOG:
                break
            time.sleep(0.005)
        latched, enabled = emu.latched_faults(), probe.drive.enabled
    finally:
        close()
    assert latched & DriveFault.WATCHDOG and enabled
