"""The drive behind every emulated link: a simulated plant, amplifier enable, and optional position loop.

Each link's emulator (CAN, Modbus) speaks its protocol on one side and drives an
``EmulatedDrive`` on the other.  In torque mode the emulator applies the torque it was sent for
one plant period per cycle; in position mode the drive closes its own position loop at the
plant rate (``position_loop``, injected by the wiring layer so that ``hal`` never imports the
controller: the emulated Modbus drive runs the project's own PID); in profile position it also
generates the move itself (``profile_generator``, injected the same way).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from sim_backend.physics.plant import Plant

#: position_loop(axis_index, command_counts, encoder_counts) -> torque N m (called every plant tick)
PositionLoop = Callable[[int, float, int], float]


class AxisServo(Protocol):
    """A drive's own position loop that one axis can be reset in (the CAN drive in cyclic
    synchronous position resets an axis' loop when it enters Operation Enabled)."""

    def __call__(self, axis: int, command_counts: float, encoder_counts: int) -> float: ...

    def reset_axis(self, axis: int) -> None: ...


class ProfilePlan(Protocol):
    """A move the drive generates itself (profile position), sampled at its servo period."""

    @property
    def ticks(self) -> int:
        """Servo periods from the start to the target (``sample(ticks)`` is the target)."""
        ...

    def sample(self, k: int) -> list[float]:
        """Both axes' position commands (counts) ``k`` servo periods after the start."""
        ...


#: profile_generator(start_counts, target_counts, limits) -> the move; ``limits`` per axis
#: (v counts/s, a counts/s^2, j counts/s^3).  Injected by the wiring layer like the position
#: loop, so that ``hal`` never imports the controller: the emulated Modbus drive runs the
#: project's own trajectory generator.
ProfileGenerator = Callable[[list[float], list[float], list[tuple[float, float, float]]], ProfilePlan]

#: A disabled or quick-stopped amplifier shorts the motor windings (dynamic braking): a torque
#: -J w / DYNAMIC_BRAKE_S, within the amplifier's limit, stops a coasting axis in a few tens of
#: milliseconds instead of letting it run into its end stops.
DYNAMIC_BRAKE_S = 0.02

#: A pause longer than this in an emulator's own activity (its servo or watchdog thread wakes
#: every millisecond or two) is the emulator not running -- its process stopped, not scheduled,
#: or held by a garbage collection -- not a silent host: its watchdog does not count it.  A
#: drive's watchdog is a hardware timer that hears every message; an emulator hears none while
#: it is not running.
SELF_STALL_S = 0.050


def dynamic_brake_torque(plant: Plant) -> tuple[float, float]:
    """The braking torque of both disabled amplifiers at the plant's present speeds (N m)."""
    r = plant.robot
    out = []
    for motor, omega in zip((r.motor_t, r.motor_r), plant.motor_speeds, strict=True):
        tq = -motor.inertia * float(omega) / DYNAMIC_BRAKE_S
        out.append(max(-motor.torque_limit_nm, min(motor.torque_limit_nm, tq)))
    return out[0], out[1]


#: A drive's own quick-stop ramp (CiA 402 0x605A codes 1, 2, 5, 6): its speed loop follows a
#: speed reference ramped to zero at the quick-stop deceleration.  The proportional gain puts
#: the pole of the motor's own inertia at this value per plant period (the load through the belt
#: only adds inertia, which slows the loop and keeps it stable).
RAMP_POLE = 0.5
#: The ramp is over when its reference is zero and the motor turns slower than this, rad/s.
RAMP_STILL_RAD_S = 0.5


def ramp_torque(plant: Plant, axis: int, speed_ref_rad_s: float) -> float:
    """The torque (N m) of a drive's own speed loop holding ``axis`` to ``speed_ref_rad_s``,
    within the amplifier's limit (the drive's quick-stop ramp, as a real servo drive runs it)."""
    motor = (plant.robot.motor_t, plant.robot.motor_r)[axis]
    gain = (1.0 - RAMP_POLE) * motor.inertia / plant.dt
    tq = gain * (speed_ref_rad_s - plant.motor_speeds[axis])
    return max(-motor.torque_limit_nm, min(motor.torque_limit_nm, tq))


@dataclass
class InjectedFaults:
    """Switches a test flips to make the emulated drive misbehave."""

    drive_fault: tuple[bool, bool] = (False, False)
    freeze_encoder: bool = False  # encoder value stops refreshing
    drop_enable: bool = False  # the drive leaves Operation Enabled on its own


class EmulatedDrive:
    """Two axes (T, R) on one simulated plant. Thread-safe: emulators run in their own threads."""

    def __init__(
        self,
        plant: Plant,
        position_loop: PositionLoop | None = None,
        profile_generator: ProfileGenerator | None = None,
    ) -> None:
        self.plant = plant
        self.position_loop = position_loop
        self.profile_generator = profile_generator
        self.lock = threading.RLock()
        self.enabled = False
        self.torque_nm = [0.0, 0.0]
        self.position_cmd_counts = [float(c) for c in plant.encoder_counts()]
        self.faults = InjectedFaults()
        self._frozen_counts: tuple[int, int] | None = None
        self.ticks = 0

    @property
    def period_s(self) -> float:
        return self.plant.dt

    def counts(self) -> tuple[int, int]:
        with self.lock:
            if self.faults.freeze_encoder:
                if self._frozen_counts is None:
                    self._frozen_counts = self.plant.encoder_counts()
                return self._frozen_counts
            self._frozen_counts = None
            return self.plant.encoder_counts()

    def set_enabled(self, on: bool) -> None:
        with self.lock:
            self.enabled = on and not any(self.faults.drive_fault) and not self.faults.drop_enable
            if not self.enabled:
                self.torque_nm = [0.0, 0.0]

    def is_enabled(self) -> bool:
        with self.lock:
            if self.faults.drop_enable or any(self.faults.drive_fault):
                self.enabled = False
            return self.enabled

    def step(self, n: int = 1) -> None:
        """Advance the plant ``n`` periods: torque mode holds ``torque_nm``; position mode runs
        ``position_loop`` every period. A disabled drive produces no torque."""
        with self.lock:
            for _ in range(n):
                if not self.is_enabled():
                    self.plant.step(dynamic_brake_torque(self.plant))
                elif self.position_loop is not None:
                    enc = self.plant.encoder_counts()
                    tq = [self.position_loop(i, self.position_cmd_counts[i], enc[i]) for i in range(2)]
                    self.plant.step(tq)
                else:
                    self.plant.step(self.torque_nm)
                self.ticks += 1
