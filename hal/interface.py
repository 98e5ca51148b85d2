"""The one interface every link to servo drives satisfies (simulator, CAN, Modbus).

A ``DriveLink`` serves the robot's axes (T, R) on one bus.  Per control period the runner calls
``read()`` (latest encoder values and drive status), the controller computes, the runner calls
``write()`` with the commands and then ``sync()`` to close the cycle (the simulator steps its
plant; CANopen sends SYNC).  Units: feedback in motor-shaft radians (converted from counts once,
here), commands in N m (torque links) or motor radians (position links: ``command_mode``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import Enum, IntFlag
from typing import NamedTuple


class LinkFault(IntFlag):
    NONE = 0
    TIMEOUT = 1 << 0  # no answer within the link's timeout
    CRC = 1 << 1  # CRC / framing errors beyond the retry budget
    LOST_FRAMES = 1 << 2  # frames missing beyond the retry budget
    BUS_OFF = 1 << 3
    ERROR_PASSIVE = 1 << 4
    HEARTBEAT = 1 << 5  # the drive's heartbeat stopped
    PROTOCOL = 1 << 6  # an unexpected answer


class CommandMode(Enum):
    """What a link's ``write`` carries: motor torques (N m) or position setpoints (motor rad)."""

    TORQUE = "torque"
    POSITION = "position"


class AxisReading(NamedTuple):
    """One axis as read from its drive (immutable: a named tuple, the cheapest value Python
    builds, since a link builds two every cycle)."""

    counts: int
    position_rad: float
    sample_tick: int  # loop tick at which this value was read from the drive
    enabled: bool
    fault: bool
    fault_code: int = 0
    fault_detail: str = ""  # the drive's own name for its fault (the latch's first cause)


class Feedback(NamedTuple):
    """What ``DriveLink.read`` returns for one cycle (immutable)."""

    tick: int
    axes: tuple[AxisReading, ...]
    link_fault: LinkFault = LinkFault.NONE
    link_fault_detail: str = ""


@dataclass
class LinkStats:
    frames_sent: int = 0
    frames_received: int = 0
    retries: int = 0
    errors: int = 0
    worst_round_trip_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {
            "frames_sent": self.frames_sent,
            "frames_received": self.frames_received,
            "retries": self.retries,
            "errors": self.errors,
            "worst_round_trip_ms": round(self.worst_round_trip_s * 1e3, 3),
        }
        d.update(self.extra)
        return d


@dataclass(frozen=True)
class AxisScale:
    """Counts <-> SI at the edge: encoder counts per motor radian, torque units per N m."""

    counts_per_rad: float
    torque_units_per_nm: float = 1.0

    def to_rad(self, counts: int) -> float:
        return counts / self.counts_per_rad


class DriveLink(ABC):
    """A bus to the robot's drives. Subclasses: one module per link kind under ``hal/``."""

    axis_names: tuple[str, ...] = ("T", "R")
    command_mode: CommandMode = CommandMode.TORQUE

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def read(self, tick: int) -> Feedback:
        """Latest encoder counts and drive status, as of loop tick ``tick``."""

    @abstractmethod
    def write(self, commands: list[float], enable: bool, quick_stop: bool) -> None:
        """Commands for every axis, and whether the drives should be (or stay) enabled.

        ``quick_stop`` asks the drives for their safe stop (CiA 402 quick stop, or torque off).
        A disabled or quick-stopped drive produces no torque whatever the command.
        """

    @abstractmethod
    def sync(self) -> None:
        """Close the cycle: the drives act on what was written."""

    def reset(self) -> None:  # noqa: B027 -- optional: links without latched faults keep it
        """Clear the link's and the drives' latched faults (an explicit operator reset).

        Links whose drives latch faults override this (CAN: 402 fault reset; Modbus: the fault
        reset bit). The runners call it when the controller is asked to RESET.
        """

    #: The drives generate a move themselves from its target and limits (a position link in
    #: a profile mode): the runner hands them each move (``profile_move``) and takes the motion
    #: back (``profile_abort``) when the controller's command leaves the plain move.
    profile_moves: bool = False

    def profile_move(self, targets_rad: list[float], limits: list[tuple[float, float, float]]) -> None:
        """Send a move to the drives: motor-rad targets, per-axis (v, a, j) in rad/s, rad/s^2,
        rad/s^3.  Only links with ``profile_moves``; called after ``write``, before ``sync``."""
        raise NotImplementedError(f"{type(self).__name__} has no profile moves")

    def profile_abort(self) -> None:  # noqa: B027 -- optional: only profile links override it
        """End the drives' profile move: they follow the cyclic commands again."""

    def profile_running(self) -> bool:
        """A move handed to the drives with ``profile_move`` and not yet taken back: they keep
        their own clock, so a runner that drops deadlines must keep its tick on the wall clock."""
        return False

    def stats(self) -> LinkStats:
        return LinkStats()

    def max_rate_hz(self) -> float:
        """The fastest cycle this link carries (its link budget)."""
        return float("inf")

    def __enter__(self) -> DriveLink:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
