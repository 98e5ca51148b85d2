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
    if method == "kernel":  # a designed kernel is data: here a ZVD of the first mode's 17 Hz
        d["shaper"] |= {
            "kernel_times_s": [0.0, 0.5 / 17.0, 1.0 / 17.0],
            "kernel_amplitudes": [0.25, 0.5, 0.25],
        }
    return ccfg.from_dict(d)
