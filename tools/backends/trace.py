"""What an emulator process records of its arm, for whoever checks the motion from outside.

A drive in another process has no channel for the laser: ``scara emulate ... --trace PATH``
records, every servo period of the emulated plant, the arm (theta2, theta_ee, laser mm), the
encoder counts and the drive's position command (counts; NaN in torque mode), and writes them
as one ``.npz`` when the emulator stops (Ctrl-C or SIGTERM).  Samples are plant periods, so the
record does not depend on the wall clock; ``t_s`` (``time.monotonic``) is there to line the
record up with a host's log.
"""

from __future__ import annotations

import math
import time

import numpy as np

from sim_backend.physics.plant import Plant

FIELDS = ("t_s", "theta2", "theta_ee", "laser_mm", "counts_t", "counts_r", "cmd_t", "cmd_r", "enabled")


class ArmTrace:
    """A ring of the last ``max_samples`` plant periods (10 minutes at 1 kHz by default)."""

    def __init__(self, plant: Plant, max_samples: int = 600_000) -> None:
        self.plant = plant
        self.size = max_samples
        self.data = np.zeros((max_samples, len(FIELDS)))
        self.n = 0

    def record(self, cmd_counts: tuple[float, float] | None = None, enabled: bool = False) -> None:
        th2, thee, mm = self.plant.observe()
        ct, cr = self.plant.encoder_counts()
        c = cmd_counts if cmd_counts is not None else (math.nan, math.nan)
        self.data[self.n % self.size] = (time.monotonic(), th2, thee, mm, ct, cr, c[0], c[1], float(enabled))
        self.n += 1

    def save(self, path: str) -> None:
        n = min(self.n, self.size)
        rows = np.roll(self.data, -(self.n % self.size), axis=0)[-n:] if self.n > self.size else self.data[:n]
        np.savez(path, period_s=self.plant.dt, **{k: rows[:, i] for i, k in enumerate(FIELDS)})


def load(path: str) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
