"""The drive behind every emulated link, in-process and without a clock: the dynamic brake, enable
and the injected faults, the position loop's arguments and the tick count.

The quick-stop ramp's speed loop (``ramp_torque``) is checked here against docs/can.md's
description (the pole of the motor's own inertia at 0.5 a period, within the amplifier's limit);
test_can_quick_stop.py and test_modbus_quick_stop.py run the whole ramp through the emulators.

These are the emulated drive's fast tests (the CAN and Modbus emulator tests run it on the wall
clock, too slow to run once per planted mutant)."""

from __future__ import annotations

import pytest

from hal.emulated_drive import (
    DYNAMIC_BRAKE_S,
    RAMP_STILL_RAD_S,
    EmulatedDrive,
    InjectedFaults,
    dynamic_brake_torque,
    ramp_torque,
)
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOT1

ROBOT = ROBOT1.with_effects(tooth_strength_nm=0.0, encoder_noise_counts=0.0)


def spun_up(torque: tuple[float, float], ticks: int = 20) -> Plant:
    plant = Plant(ROBOT)
    for _ in range(ticks):
        plant.step(torque)
    return plant


@pytest.mark.parametrize("torque", [(0.02, 0.0), (0.0, -0.02), (0.01, 0.015)])
def test_the_brake_opposes_the_speed_with_inertia_over_the_brake_time(torque) -> None:
    plant = spun_up(torque)
    brake = dynamic_brake_torque(plant)
    for motor, omega, tq in zip((ROBOT.motor_t, ROBOT.motor_r), plant.motor_speeds, brake, strict=True):
        expected = -motor.inertia * omega / DYNAMIC_BRAKE_S
        assert abs(expected) < motor.torque_limit_nm  # the unsaturated case
        assert tq == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_the_brake_is_clipped_at_the_amplifier_limit() -> None:
    plant = spun_up((3.2, -3.2), ticks=200)
    brake = dynamic_brake_torque(plant)
    assert brake[0] == -ROBOT.motor_t.torque_limit_nm
    assert brake[1] == ROBOT.motor_r.torque_limit_nm


def test_a_disabled_drive_brakes_a_coasting_axis_within_ten_brake_times() -> None:
    plant = spun_up((0.05, 0.05), ticks=50)
    drive = EmulatedDrive(plant)
    start = plant.motor_speeds
    assert min(abs(w) for w in start) > 1.0
    drive.step(round(10 * DYNAMIC_BRAKE_S / plant.dt))
    for w0, w in zip(start, plant.motor_speeds, strict=True):
        assert abs(w) < 0.05 * abs(w0)


def test_a_new_drive_is_disabled_with_no_torque_and_commands_at_the_encoders() -> None:
    plant = Plant(ROBOT)
    plant.set_motor_positions(0.3, -0.2)
    drive = EmulatedDrive(plant)
    assert drive.enabled is False and drive.is_enabled() is False
    assert drive.torque_nm == [0.0, 0.0]
    assert drive.ticks == 0
    assert drive.position_cmd_counts == [float(c) for c in plant.encoder_counts()]
    assert drive.period_s == plant.dt
    drive.step(3)
    assert drive.ticks == 3 and plant.ticks == 3
    assert plant.motor_speeds == (0.0, 0.0)  # at rest and braked: nothing moves


def test_torque_mode_applies_the_torque_only_while_enabled() -> None:
    drive = EmulatedDrive(Plant(ROBOT))
    drive.torque_nm = [0.01, -0.02]
    drive.step()
    assert drive.plant.torque_applied == [0.0, 0.0]  # disabled: the brake, at rest zero
    drive.set_enabled(True)
    drive.torque_nm = [0.01, -0.02]
    drive.step()
    assert drive.plant.torque_applied == [0.01, -0.02]
    drive.set_enabled(False)
    assert drive.torque_nm == [0.0, 0.0]


@pytest.mark.parametrize(
    "faults",
    [
        InjectedFaults(drop_enable=True),
        InjectedFaults(drive_fault=(True, False)),
        InjectedFaults(drive_fault=(False, True)),
    ],
    ids=["drop_enable", "fault_T", "fault_R"],
)
def test_each_injected_fault_alone_takes_the_drive_out_of_operation(faults) -> None:
    drive = EmulatedDrive(Plant(ROBOT))
    drive.faults = faults
    drive.set_enabled(True)
    assert not drive.is_enabled()  # refused at enable
    drive.faults = InjectedFaults()
    drive.set_enabled(True)
    assert drive.is_enabled()
    drive.faults = faults
    assert not drive.is_enabled()  # and dropped while enabled
    assert drive.enabled is False


def test_position_mode_calls_the_loop_per_axis_with_command_and_encoder() -> None:
    calls: list[tuple[int, float, int]] = []

    def loop(axis: int, command: float, encoder: int) -> float:
        calls.append((axis, command, encoder))
        return 0.01 * (axis + 1)

    plant = Plant(ROBOT)
    plant.set_motor_positions(0.1, 0.2)
    drive = EmulatedDrive(plant, position_loop=loop)
    drive.set_enabled(True)
    drive.position_cmd_counts = [100.0, -50.0]
    enc = plant.encoder_counts()
    drive.step()
    assert calls == [(0, 100.0, enc[0]), (1, -50.0, enc[1])]
    assert plant.torque_applied == [0.01, 0.02]


def test_a_frozen_encoder_holds_its_value_then_refreshes() -> None:
    plant = spun_up((0.02, 0.02))
    drive = EmulatedDrive(plant)
    drive.set_enabled(True)
    drive.torque_nm = [0.02, 0.02]
    drive.faults.freeze_encoder = True
    frozen = drive.counts()
    assert frozen == plant.encoder_counts()  # frozen at the value of the instant it froze
    drive.step(20)
    assert drive.counts() == frozen
    drive.faults.freeze_encoder = False
    assert drive.counts() == plant.encoder_counts() != frozen


#: docs/can.md: the ramp's speed loop "puts the pole of the motor's own inertia at 0.5 a period"
DOC_RAMP_POLE = 0.5


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("ref", [0.5, -3.0, 10.0])
@pytest.mark.parametrize("spin", [(0.0, 0.0), (0.02, -0.02)])
def test_the_ramp_loop_leaves_the_documented_share_of_a_speed_error_after_one_period(axis, ref, spin) -> None:
    """One plant period of the ramp's torque alone on a motor: the speed error left is the
    pole (the belt's load adds inertia over a period, which slows it by under 0.1 %)."""
    plant = spun_up(spin) if any(spin) else Plant(ROBOT)
    w0 = plant.motor_speeds[axis]
    tq = ramp_torque(plant, axis, ref)
    torque = [0.0, 0.0]
    torque[axis] = tq
    plant.step((torque[0], torque[1]))
    left = (ref - plant.motor_speeds[axis]) / (ref - w0)
    why = f"axis {axis}, ref {ref}, from {w0}: torque {tq}, error left {left}"
    assert abs(tq) < (ROBOT.motor_t, ROBOT.motor_r)[axis].torque_limit_nm, why  # unsaturated
    assert left == pytest.approx(DOC_RAMP_POLE, abs=2e-3), why


def test_the_ramp_loop_holds_a_motor_at_its_reference_without_torque() -> None:
    plant = spun_up((0.02, -0.01))
    for axis in (0, 1):
        assert ramp_torque(plant, axis, plant.motor_speeds[axis]) == 0.0


@pytest.mark.parametrize("axis", [0, 1])
def test_the_ramp_loop_is_clipped_at_the_amplifier_limit(axis) -> None:
    limit = (ROBOT.motor_t, ROBOT.motor_r)[axis].torque_limit_nm
    plant = Plant(ROBOT)
    assert ramp_torque(plant, axis, 1e4) == limit
    assert ramp_torque(plant, axis, -1e4) == -limit


@pytest.mark.parametrize("decel", [500.0, 5000.0])
def test_a_ramp_followed_by_the_loop_stops_the_motor_in_the_ramp_time(decel) -> None:
    """The emulators' ramp: a reference from the motor's speed down to zero at ``decel``
    (rad/s^2); the motor follows it within a few periods and is at rest (under
    ``RAMP_STILL_RAD_S``) about speed / decel later, having turned speed^2 / (2 decel) plus the
    loop's lag, p / (1 - p) = 1 period at the speed."""
    plant = spun_up((0.05, 0.0), ticks=60)
    w0 = plant.motor_speeds[0]
    assert w0 > 5.0
    x0, ref, ticks = plant.motor_angles[0], w0, 0
    lag = []
    while ref > 0.0 or abs(plant.motor_speeds[0]) >= RAMP_STILL_RAD_S:
        ref = max(0.0, ref - decel * plant.dt)
        plant.step((ramp_torque(plant, 0, ref), 0.0))
        lag.append(abs(plant.motor_speeds[0] - ref))
        ticks += 1
        assert ticks < 10 * w0 / decel / plant.dt, (ticks, plant.motor_speeds)
    ramp_ticks = w0 / decel / plant.dt
    why = f"w0 {w0}, decel {decel}: {ticks} ticks against {ramp_ticks:.1f}, lag max {max(lag)}"
    assert ramp_ticks <= ticks <= ramp_ticks + 10, why
    # the loop lags the ramp by the pole's steady state, decel dt p / (1 - p), plus the belt
    assert max(lag[5:]) < 4 * decel * plant.dt, why
    travel = plant.motor_angles[0] - x0
    lag_s = DOC_RAMP_POLE / (1 - DOC_RAMP_POLE) * plant.dt
    assert travel == pytest.approx(w0 * w0 / (2 * decel) + w0 * lag_s, rel=0.03), why
