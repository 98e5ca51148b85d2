"""A two-axis controller configuration as a user's TOML carries it, for the controller's own tests.

The controller's tests build their configuration from this text and ``controller.config`` alone,
without ``tools`` (which derives the same numbers from a robot description): 1000 counts per
motor revolution at quadrature (636.6 counts/rad), a 16-bit amplifier command of 3.2 N m full
scale, the standard move's limits, and the R axis between 0.02 m and 0.37 m of wrist radius.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from controller import config as ccfg

BASE_TOML = """
[loop]
period_s = 0.001
stale_limit_ticks = 3

[smoother]
enabled = false
tau_s = 0.05
landing_s = 0.03

[axis.T]
kp = 0.0
ki = 1.0
kd = 0.0
counts_per_rad = 636.6197723675814
torque_per_unit = 9.765923032319102e-05
output_limit = 32767.0
integrator_limit = 20000.0
following_error_limit_counts = 3000.0
v_max = 200.0
a_max = 2500.0
j_max = 50000.0
min_rad = -157.07963267948966
max_rad = 157.07963267948966

[axis.R]
kp = 0.0
ki = 1.0
kd = 0.0
counts_per_rad = 636.6197723675814
torque_per_unit = 9.765923032319102e-05
output_limit = 32767.0
integrator_limit = 20000.0
following_error_limit_counts = 3000.0
v_max = 200.0
a_max = 2500.0
j_max = 50000.0
min_rad = 3.597032918278656
max_rad = 91.5978818695879
"""

_BASE = tomllib.loads(BASE_TOML)


def base_dict() -> dict[str, Any]:
    """A fresh copy of the base mapping (before a preset is applied)."""
    return copy.deepcopy(_BASE)


def example_config(preset: str = "original") -> ccfg.ControllerConfig:
    return ccfg.from_dict(ccfg.apply_preset(base_dict(), preset))


def shaped_config(method: str) -> ccfg.ControllerConfig:
    """The example configuration with the original preset and a two-mode shaper ``method`` on a
    schedule over the R stroke."""
    d = ccfg.apply_preset(base_dict(), "original")
    d["shaper"] = {
        "method": method,
        "schedule_r_rad": [10.0, 80.0],
        "schedule_f1_hz": [17.0, 14.0],
        "schedule_z1": [0.01, 0.01],
        "schedule_f2_hz": [40.0, 35.0],
        "schedule_z2": [0.02, 0.02],
    }
    if method in ("kernel", "table"):  # a designed kernel is data: here a ZVD of the first mode's 17 Hz
        d["shaper"] |= {
            "kernel_times_s": [0.0, 0.5 / 17.0, 1.0 / 17.0],
            "kernel_amplitudes": [0.25, 0.5, 0.25],
        }
    if method == "table":  # one destination, (0, 20) -> (1, 30) rad; any other falls back to the kernel
        d["shaper"] |= table_section()
    return ccfg.from_dict(d)


#: The fixture table's one entry: from TABLE_START to TABLE_TARGET (rad), 370 ticks of 1 ms.
TABLE_START = (0.0, 20.0)
TABLE_TARGET = (1.0, 30.0)


def table_jerk(distance: float, m: int = 30, cruise: int = 250, period_s: float = 0.001) -> list[float]:
    """A rest-to-rest jerk per tick covering ``distance``: +j for m ticks, -j m, zero for
    ``cruise``, -j m, +j m, j chosen so that its exact integral (the jerk held) is ``distance``."""
    pattern = [1.0] * m + [-1.0] * m + [0.0] * cruise + [-1.0] * m + [1.0] * m
    x = v = a = 0.0
    for j in pattern:
        x += v * period_s + a * period_s**2 / 2 + j * period_s**3 / 6
        v += a * period_s + j * period_s**2 / 2
        a += j * period_s
    return [j * distance / x for j in pattern]


def table_section() -> dict[str, Any]:
    """The ``[shaper]`` keys of a one-entry table (``TABLE_START`` -> ``TABLE_TARGET``)."""
    return {
        "table_period_s": 0.001,
        "table": [
            {
                "start_rad": list(TABLE_START),
                "target_rad": list(TABLE_TARGET),
                "jerk_T": table_jerk(TABLE_TARGET[0] - TABLE_START[0]),
                "jerk_R": table_jerk(TABLE_TARGET[1] - TABLE_START[1]),
            }
        ],
    }
