"""The emulated drives' own position loop (Modbus position modes, CAN cyclic synchronous
position): the project's servo-card PID at the drive's 1 ms servo period.  Here, in ``tools``,
because the drive runs the controller's own ``pid_step``: ``hal`` never imports the controller,
the wiring injects it."""

from __future__ import annotations

import dataclasses
import math

from controller.config import ControllerConfig
from controller.pid import PidState, pid_step
from controller.pid import reset as pid_reset


class DrivePositionPid:
    """The drive's position loop: ``pid_step`` per axis with the configuration's gains, 1 kHz.

    Gains are per servo sample; the drive's sample is ``DRIVE_PERIOD_S`` (1 ms), the period the
    gains were set for on the host (``tools.runners.lockstep.PERIOD_S``).
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        self.axes = cfg.axes
        self.states = [PidState() for _ in cfg.axes]

    def __call__(self, axis: int, command_counts: float, encoder_counts: int) -> float:
        a = self.axes[axis]
        u = pid_step(
            self.states[axis],
            command_counts - encoder_counts,
            a.kp,
            a.ki,
            a.kd,
            a.output_limit,
            a.integrator_limit,
        )
        return u * a.torque_per_unit

    def reset(self) -> None:
        for s in self.states:
            pid_reset(s)

    def reset_axis(self, axis: int) -> None:
        pid_reset(self.states[axis])


#: The host's encoder-staleness bound on a link whose drive closes its own loop, in time: the
#: host supervises; a 1 kHz loop's 3 ticks would be 3 cycles there, less than a catch-up burst of
#: the host (ticks back to back, before the drive's next sample) or a scheduler stall.
STALE_LIMIT_S = 0.050


def supervision_config(cfg: ControllerConfig, lag_cycles: float) -> ControllerConfig:
    """``cfg`` (at the link's cycle ``cfg.period_s``) for a host that supervises a drive closing
    its own position loop on the wall clock (Modbus position modes, CAN cyclic synchronous
    position).  The following-error limit of each axis grows by the distance the axis covers at
    full speed in ``lag_cycles`` cycles: the host compares its command with a position that is
    that old (a 1 ms loop has no such lag; at 10 ms and 200 rad/s 4 cycles are 5093 counts).
    The encoder-staleness bound becomes ``STALE_LIMIT_S`` of cycles."""
    period = cfg.period_s
    axes = tuple(
        dataclasses.replace(
            a,
            following_error_limit_counts=a.following_error_limit_counts
            + lag_cycles * period * a.v_max * a.counts_per_rad,
        )
        for a in cfg.axes
    )
    stale = max(cfg.stale_limit_ticks, math.ceil(STALE_LIMIT_S / period - 1e-9))
    return dataclasses.replace(cfg, axes=axes, stale_limit_ticks=stale)
