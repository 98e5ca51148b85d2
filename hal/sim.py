"""The simulated link: drives and encoders backed by ``sim_backend.Plant`` in lock-step.

Each ``sync()`` steps the plant one period with the torque written (when the drives are
disabled or quick-stopped, no drive torque: only the amplifiers' dynamic brake).  The drive model enables
at once when asked and reports no faults unless a test injects one with ``inject``.
"""

from __future__ import annotations

from hal.emulated_drive import dynamic_brake_torque
from hal.interface import AxisReading, AxisScale, CommandMode, DriveLink, Feedback, LinkFault, LinkStats
from sim_backend.physics.plant import Plant

#: ``_new(AxisReading, fields)`` builds the named tuple as its own ``__new__`` does
#: (``tuple.__new__`` of every field, in order) without that Python-level call: about 0.25 us
#: against 0.5 in Python 3.11, and a read builds three.
_new = tuple.__new__


class SimLink(DriveLink):
    command_mode = CommandMode.TORQUE

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.scale = AxisScale(plant.robot.counts_per_rad)
        self._enabled = False
        self._torque = [0.0, 0.0]
        self._stats = LinkStats()
        self.drive_fault = [False, False]
        self.freeze_encoder = [False, False]  # test hook: encoder stops refreshing
        self.link_fault = LinkFault.NONE
        self._last: list[AxisReading | None] = [None, None]

    def open(self) -> None:
        pass

    def close(self) -> None:
        self._enabled = False

    def read(self, tick: int) -> Feedback:
        counts = self.plant.encoder_counts()
        cpr = self.scale.counts_per_rad
        enabled = self._enabled
        fault = self.drive_fault
        frozen = self.freeze_encoder
        last = self._last
        axes = []
        for i in (0, 1):
            rd = last[i]
            if not (frozen[i] and rd is not None):
                c = counts[i]
                # position_rad is AxisScale.to_rad: counts / counts_per_rad; every field given
                # in order (``_new``: the named tuple without its Python-level __new__)
                rd = last[i] = _new(
                    AxisReading, (c, c / cpr, tick, enabled and not fault[i], fault[i], 0, "")
                )
            axes.append(rd)
        self._stats.frames_received += 1
        return _new(Feedback, (tick, tuple(axes), self.link_fault, ""))

    def write(self, commands: list[float], enable: bool, quick_stop: bool) -> None:
        self._enabled = enable and not quick_stop and not any(self.drive_fault)
        self._torque = list(commands) if self._enabled else [0.0, 0.0]
        self._stats.frames_sent += 1

    def sync(self) -> None:
        # A disabled amplifier produces no drive torque, only its dynamic brake.
        self.plant.step(self._torque if self._enabled else dynamic_brake_torque(self.plant))

    def stats(self) -> LinkStats:
        return self._stats
