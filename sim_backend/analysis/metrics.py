"""Residual-vibration figures of merit, as the paper's Sec. 6.1 defines them.

* amplitude: "the maximum peak-to-peak amplitude of end-effector vibration, starting from motion
  completion time" -- max - min of the displacement from the completion sample on (mm).
* settling time: "the time taken from motion completion time to the time when all the
  end-effector vibrations fall within a fixed threshold" -- the time just after the last sample
  with |displacement| > threshold, measured from completion (0 if none is).  A record that is
  still outside the threshold at its end is reported as not settled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Residual:
    amplitude_mm: float
    settling_s: float
    settled: bool


def residual(displacement_mm: np.ndarray, period_s: float, threshold_mm: float) -> Residual:
    """Figures of a record that starts at motion completion (sample 0 = completion)."""
    y = np.asarray(displacement_mm, dtype=float)
    if y.size == 0:
        raise ValueError("empty record")
    amp = float(y.max() - y.min())
    above = np.flatnonzero(np.abs(y) > threshold_mm)
    if above.size == 0:
        return Residual(amp, 0.0, True)
    last = int(above[-1])
    settled = last < y.size - 1
    return Residual(amp, (last + 1) * period_s, settled)
