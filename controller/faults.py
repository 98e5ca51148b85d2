"""Sticky fault flags, ODrive style: one IntFlag per cause, the first cause kept with where and when.

A latched fault puts the controller in its safe state (torque zero, drive quick-stopped and
disabled) and is cleared only by an explicit reset request, and only once the cause is gone.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag


class Fault(IntFlag):
    NONE = 0
    FOLLOWING_ERROR = 1 << 0  # |command - position| over the axis limit (counts)
    LINK = 1 << 1  # the HAL reports a link fault (timeout, CRC, lost frames, bus-off ...)
    DRIVE_FAULT = 1 << 2  # a drive reports a fault
    DRIVE_DISABLED = 1 << 3  # a drive dropped out of its enabled state while we were enabled
    STALE_ENCODER = 1 << 4  # an encoder value not refreshed for more than stale_limit_ticks
    POSITION_LIMIT = 1 << 5  # measured position outside the axis limits
    ESTOP = 1 << 6  # emergency stop requested
    TIMING = 1 << 7  # the runner reports lateness over its bound
    STOP_PLAN = 1 << 8  # a controlled stop could not stay within its limits and on its path


@dataclass(frozen=True)
class FaultRecord:
    """The first cause of a latched fault: what, on which axis (or ``None``), at which tick."""

    fault: Fault
    axis: str | None
    tick: int
    detail: str
    link_flags: int = 0  # the link's own fault flags, kept as flags (``hal.interface.LinkFault``)

    def describe(self) -> str:
        where = f" on axis {self.axis}" if self.axis else ""
        return f"{self.fault.name}{where} at tick {self.tick}: {self.detail}"


class FaultLatch:
    """Accumulates fault flags; the first one raised is kept until ``clear``."""

    def __init__(self) -> None:
        self.flags = Fault.NONE
        self.first: FaultRecord | None = None

    def raise_(
        self, fault: Fault, tick: int, axis: str | None = None, detail: str = "", link_flags: int = 0
    ) -> None:
        if self.first is None:
            self.first = FaultRecord(fault, axis, tick, detail, link_flags)
        self.flags |= fault

    @property
    def active(self) -> bool:
        return bool(self.flags)  # flags != Fault.NONE (0), without looking the member up

    def clear(self) -> None:
        self.flags = Fault.NONE
        self.first = None
