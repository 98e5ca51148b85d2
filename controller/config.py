"""Controller configuration: TOML in, frozen dataclasses out, every key checked before anything moves.

Modelled on Klipper's config reading: each key has a type and an allowed range; a key that is
unknown, missing, of the wrong type or out of range is a ``ConfigError`` naming the key (with its
section) and the allowed range.

Presets (the paper's Sec. 6 test configurations) are overlays on a base configuration:

* ``original``      -- original PID gains, no smoother;
* ``smoother``      -- original gains + acceleration smoother (tau = 50 ms);
* ``pid_tuning``    -- tuned gains (Sec. 5: T/R Kp 45/60 -> 35/30, Kd 180/240 -> 300/400);
* ``smoother_pid``  -- both.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from typing import Any

from controller.retarget import JerkProfile

AXES = ("T", "R")

#: Sec. 5 of the paper: "reduce Kp from 45/60 to 35/30 and increase Kd from 180/240 to 300/400.
#: The integral gains remain unchanged."  Units: servo-card PID units, see docs/controller.md.
PAPER_GAINS = {
    "original": {"T": {"kp": 45.0, "kd": 180.0}, "R": {"kp": 60.0, "kd": 240.0}},
    "tuned": {"T": {"kp": 35.0, "kd": 300.0}, "R": {"kp": 30.0, "kd": 400.0}},
}
#: Sec. 5.1: "Currently it is set to 0.05 seconds".
PAPER_TAU_S = 0.05
#: Sec. 6.2: the smoothed move's "30ms per motion" increase in commanded completion time.  The
#: truncated form's kernel length is *set* to it (so its +30 ms is an input, not a result).
PAPER_LANDING_S = 0.030
#: The IIR form's landing rule (set, not from the paper): command within 1 count of target and
#: commanded speed under 100 counts/s (the tail's speed is 20 counts/s per count of error).
DEFAULT_LANDING_COUNTS = 1.0
DEFAULT_LANDING_SPEED_COUNTS_S = 100.0
SMOOTHER_FORMS = ("iir", "truncated")

PRESETS = ("original", "smoother", "pid_tuning", "smoother_pid")


class ConfigError(ValueError):
    """A configuration value that must be fixed before anything moves."""


@dataclass(frozen=True)
class AxisConfig:
    """One servo axis. Positions in motor-shaft rad, gains in servo-card units (per count)."""

    name: str
    kp: float
    ki: float
    kd: float
    counts_per_rad: float
    torque_per_unit: float  # N m of motor torque per PID output unit
    output_limit: float  # PID output clamp, units (a 16-bit DAC: 32767)
    integrator_limit: float  # |sum of error|, count-ticks
    following_error_limit_counts: float
    v_max: float  # rad/s
    a_max: float  # rad/s^2
    j_max: float  # rad/s^3
    min_rad: float
    max_rad: float
    #: Controlled-stop (quick-stop) limits, rad/s^2 and rad/s^3; None: the axis's a_max, j_max.
    #: At least the move limits (a stop must be able to start from any state of a move).
    quick_stop_a_max: float | None = None
    quick_stop_j_max: float | None = None
    #: Torque feed-forward of the commanded acceleration, kg m^2 (torque = this x a, N m, added
    #: to the PID's output before its clamp); None: off, the paper's servo card (PID only).
    ff_inertia_kgm2: float | None = None
    #: Feed-forward of a position-periodic torque ripple (the belt's tooth engagement, Sec. 4.2):
    #: the motor's ripple identified as ripple_ff_nm sin(2 pi counts / ripple_period_counts +
    #: ripple_phase_rad) is cancelled by its negative; None: off.
    ripple_ff_nm: float | None = None
    ripple_period_counts: float | None = None
    ripple_phase_rad: float | None = None

    @property
    def stop_a_max(self) -> float:
        return self.a_max if self.quick_stop_a_max is None else self.quick_stop_a_max

    @property
    def stop_j_max(self) -> float:
        return self.j_max if self.quick_stop_j_max is None else self.quick_stop_j_max


#: The faults whose reaction may be a controlled stop (the servo still has a working link,
#: encoders and drives, so it can decelerate along the path, then torque off).  Every other
#: fault is torque off at once: LINK, STALE_ENCODER, DRIVE_FAULT, DRIVE_DISABLED (no command
#: or no feedback to stop with), FOLLOWING_ERROR (the arm is not following the command, so a
#: commanded stop would not stop it), ESTOP (stop category 0 by definition).
CONTROLLED_STOP_FAULTS = ("TIMING", "POSITION_LIMIT")


@dataclass(frozen=True)
class FaultConfig:
    """``controlled_stop``: the faults (names of ``controller.faults.Fault``) that end a move
    in a controlled stop, then torque off; the others are torque off at once."""

    controlled_stop: tuple[str, ...] = CONTROLLED_STOP_FAULTS


@dataclass(frozen=True)
class SmootherConfig:
    """``form`` "iir": the paper's filter as printed, landing by the rule (``landing_counts``,
    ``landing_speed_counts_s``); "truncated": the truncated-exponential FIR of ``landing_s``."""

    enabled: bool
    tau_s: float
    landing_s: float
    form: str = "truncated"
    landing_counts: float = DEFAULT_LANDING_COUNTS
    landing_speed_counts_s: float = DEFAULT_LANDING_SPEED_COUNTS_S


SHAPER_CHOICES = (
    "none",
    "zv",
    "zvd",
    "mzv",
    "ei",
    "ei2",
    "zv+zv",
    "zvd+zv",
    "zvd+zvd",
    "mzv+zv",
    "mzv+mzv",
    "ei+zv",
    "ei+zvd",
    "ei+ei",
    "ei2+zvd",
    "ei2+ei2",
    "jerk",
    "kernel",
    "table",
)


@dataclass(frozen=True)
class TableEntry:
    """One destination of the "table" shaper: the move from ``start_rad`` to ``target_rad`` (one
    value per axis) as each axis's jerk at every tick (rad/s^3, held over a tick of
    ``period_s``), designed off-line (``tools.studies.robust_bound``).  ``profiles`` are its
    exact integrals from rest (``JerkProfile``, built once when the configuration is read) and
    ``peaks`` their (max |v|, max |a|, max |j|) per axis."""

    start_rad: tuple[float, ...]
    target_rad: tuple[float, ...]
    jerk: tuple[tuple[float, ...], ...]
    period_s: float
    profiles: tuple[JerkProfile, ...] = field(init=False, repr=False, compare=False)
    peaks: tuple[tuple[float, float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        profs = tuple(
            JerkProfile((x0, 0.0, 0.0), x1, tuple((j, self.period_s) for j in js))
            for x0, x1, js in zip(self.start_rad, self.target_rad, self.jerk, strict=True)
        )
        object.__setattr__(self, "profiles", profs)  # frozen: derived fields set once
        object.__setattr__(self, "peaks", tuple(p.peaks() for p in profs))

    @property
    def ticks(self) -> int:
        return len(self.jerk[0]) if self.jerk else 0


@dataclass(frozen=True)
class ShaperConfig:
    """Mode-aware command shaping (beyond the paper), scheduled on the destination's R angle.

    The belt modes at a destination are interpolated linearly in the R-motor angle from the
    schedule (an identified model's modes over the reach, written by ``scara calibrate``).
    """

    method: str = "none"
    ei_tolerance: float = 0.05
    jerk_periods: int = 1  # "jerk": the jerk phase lasts jerk_periods / f1
    schedule_r_rad: tuple[float, ...] = ()
    schedule_f1_hz: tuple[float, ...] = ()
    schedule_z1: tuple[float, ...] = ()
    schedule_f2_hz: tuple[float, ...] = ()
    schedule_z2: tuple[float, ...] = ()
    #: "kernel": a designed non-negative impulse sequence (times from 0 s, amplitudes summing to
    #: 1), the same for every destination; ``tools.studies.kernel`` designs it for a band of modes.
    kernel_times_s: tuple[float, ...] = ()
    kernel_amplitudes: tuple[float, ...] = ()
    #: "table": one designed command per destination (``[[shaper.table]]``), for the loop period
    #: ``table_period_s``; a move whose start and target are each within ``table_match_counts``
    #: of an entry's plays the nearest such entry (scaled to the exact start and target; at most
    #: ``TABLE_MAX_ENTRIES``, no two for the same destination), any other move falls back
    #: to the kernel above if one is given, else the S-curve (``controller.table``).
    table: tuple[TableEntry, ...] = ()
    table_period_s: float = 0.0
    table_match_counts: float = 1.0

    def modes_at(self, r_rad: float) -> tuple[float, float, float, float]:
        """(f1, zeta1, f2, zeta2) at R-motor angle ``r_rad`` (linear interpolation, clamped)."""
        xs = self.schedule_r_rad
        cols = (self.schedule_f1_hz, self.schedule_z1, self.schedule_f2_hz, self.schedule_z2)
        if len(xs) == 1 or r_rad <= xs[0]:
            f1, z1, f2, z2 = (c[0] for c in cols)
        elif r_rad >= xs[-1]:
            f1, z1, f2, z2 = (c[-1] for c in cols)
        else:
            i = 1
            while xs[i] < r_rad:
                i += 1
            w = (r_rad - xs[i - 1]) / (xs[i] - xs[i - 1])
            f1, z1, f2, z2 = (c[i - 1] + w * (c[i] - c[i - 1]) for c in cols)
        return f1, z1, f2, z2


@dataclass(frozen=True)
class ControllerConfig:
    period_s: float
    stale_limit_ticks: int
    smoother: SmootherConfig
    axes: tuple[AxisConfig, ...] = field(default_factory=tuple)
    shaper: ShaperConfig = field(default_factory=ShaperConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)

    def axis(self, name: str) -> AxisConfig:
        for a in self.axes:
            if a.name == name:
                return a
        raise KeyError(name)

    def with_gains(self, gains: dict[str, dict[str, float]]) -> ControllerConfig:
        axes = tuple(replace(a, **gains.get(a.name, {})) for a in self.axes)  # type: ignore[arg-type]
        return replace(self, axes=axes)


# --- schema -------------------------------------------------------------------------------
# key -> (type, minimum, maximum, strictly-above-minimum)
_LOOP_KEYS = {
    "period_s": (float, 1e-5, 0.1, True),
    "stale_limit_ticks": (int, 1, 1000, False),
}
_SMOOTHER_KEYS = {
    "enabled": (bool, None, None, False),
    "tau_s": (float, 0.0, 1.0, True),
    "landing_s": (float, 0.0, 10.0, False),
}
#: Optional [smoother] keys (absent: the SmootherConfig defaults).
_SMOOTHER_OPTIONAL_KEYS = {
    "form": (str, SMOOTHER_FORMS, None, False),
    "landing_counts": (float, 0.01, 1e6, False),
    "landing_speed_counts_s": (float, 0.01, 1e9, False),
}
_SHAPER_KEYS = {
    "method": (str, SHAPER_CHOICES, None, False),
    "ei_tolerance": (float, 0.0, 0.5, True),
    "jerk_periods": (int, 1, 10, False),
    "schedule_r_rad": (list, -1e9, 1e9, False),
    "schedule_f1_hz": (list, 0.0, 1e4, True),
    "schedule_z1": (list, 0.0, 0.99, False),
    "schedule_f2_hz": (list, 0.0, 1e4, True),
    "schedule_z2": (list, 0.0, 0.99, False),
    "kernel_times_s": (list, 0.0, 10.0, False),
    "kernel_amplitudes": (list, 0.0, 1.0, False),
    "table_period_s": (float, 0.0, 0.1, False),
    "table_match_counts": (float, 0.0, 1e6, True),
}
#: The keys of one ``[[shaper.table]]`` entry besides ``jerk_<axis>`` (one per axis).
_TABLE_ENTRY_KEYS = ("start_rad", "target_rad")
#: A table's command may exceed the axis limits by this fraction (the design's rounding), end
#: within ``TABLE_END_COUNTS`` of its target and stop within one tick's jerk.
TABLE_LIMIT_SLACK = 1e-6
TABLE_END_COUNTS = 0.5
#: At most this many entries: the accepting tick's search for the nearest is one pass over them.
TABLE_MAX_ENTRIES = 64
_AXIS_KEYS = {
    "kp": (float, 0.0, 10000.0, False),
    "ki": (float, 0.0, 10000.0, False),
    "kd": (float, 0.0, 100000.0, False),
    "counts_per_rad": (float, 0.0, 1e9, True),
    "torque_per_unit": (float, 0.0, 1e3, True),
    "output_limit": (float, 0.0, 1e9, True),
    "integrator_limit": (float, 0.0, 1e12, False),
    "following_error_limit_counts": (float, 0.0, 1e12, True),
    "v_max": (float, 0.0, 1e6, True),
    "a_max": (float, 0.0, 1e8, True),
    "j_max": (float, 0.0, 1e11, True),
    "min_rad": (float, -1e9, 1e9, False),
    "max_rad": (float, -1e9, 1e9, False),
}
#: Optional [axis.*] keys (absent: the axis's own a_max, j_max; no feed-forward).
_AXIS_OPTIONAL_KEYS = {
    "quick_stop_a_max": (float, 0.0, 1e8, True),
    "quick_stop_j_max": (float, 0.0, 1e11, True),
    "ff_inertia_kgm2": (float, 0.0, 1.0, False),
    "ripple_ff_nm": (float, 0.0, 1e3, False),
    "ripple_period_counts": (float, 0.0, 1e9, True),
    "ripple_phase_rad": (float, -1e3, 1e3, False),
}
#: Optional [faults] keys (absent: the FaultConfig defaults).
_FAULT_KEYS = {
    "controlled_stop": (tuple, CONTROLLED_STOP_FAULTS, None, False),
}


def _range_text(lo: Any, hi: Any, above: bool) -> str:
    if isinstance(lo, tuple):
        return "one of " + ", ".join(repr(x) for x in lo)
    if lo is None:
        return "true or false"
    return f"{'>' if above else '>='} {lo:g} and <= {hi:g}"


#: (type, low or the allowed values, high, low is exclusive) of one configuration key.
KeySpec = tuple[Any, Any, Any, bool]


def _check(section: str, key: str, value: Any, spec: KeySpec) -> Any:
    typ, lo, hi, above = spec
    where = f"{section}.{key}"
    if typ is str:
        if value not in lo:
            raise ConfigError(f"{where} = {value!r} is not allowed: {_range_text(lo, hi, above)}")
        return value
    if typ is tuple:  # a list of names, each one of ``lo``
        if not isinstance(value, (list, tuple)):
            raise ConfigError(
                f"{where} must be a list of names ({_range_text(lo, hi, above)}), got {value!r}"
            )
        for i, v in enumerate(value):
            _check(section, f"{key}[{i}]", v, (str, lo, hi, above))
        return tuple(value)
    if typ is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list of numbers, got {value!r}")
        return tuple(_check(section, f"{key}[{i}]", v, (float, lo, hi, above)) for i, v in enumerate(value))
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} must be a number {_range_text(lo, hi, above)}, got {value!r}")
    if typ is int and not float(value).is_integer():
        raise ConfigError(f"{where} must be a whole number {_range_text(lo, hi, above)}, got {value!r}")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if above else v >= lo) and v <= hi
    if not ok:
        raise ConfigError(f"{where} = {value!r} is out of range: allowed {_range_text(lo, hi, above)}")
    return int(v) if typ is int else v


def _read_section(
    section: str,
    data: Any,
    schema: dict[str, KeySpec],
    required: bool = True,
    optional: dict[str, KeySpec] | None = None,
) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] must be a table")
    optional = optional or {}
    unknown = sorted(set(data) - set(schema) - set(optional))
    if unknown:
        raise ConfigError(
            f"unknown key {section}.{unknown[0]} (known keys: {', '.join(sorted({**schema, **optional}))})"
        )
    out = {}
    for key, spec in schema.items():
        if key not in data:
            if required:
                raise ConfigError(
                    f"missing key {section}.{key} (allowed {_range_text(spec[1], spec[2], spec[3])})"
                )
            continue
        out[key] = _check(section, key, data[key], spec)
    for key, spec in optional.items():
        if key in data:
            out[key] = _check(section, key, data[key], spec)
    return out


def from_dict(data: dict[str, Any]) -> ControllerConfig:
    """Validate a configuration mapping (as parsed from TOML) into a ``ControllerConfig``."""
    if not isinstance(data, dict):
        raise ConfigError("configuration must be a table")
    unknown = sorted(set(data) - {"loop", "smoother", "axis", "shaper", "faults"})
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}] (known: loop, smoother, shaper, faults, axis)")
    loop = _read_section("loop", data.get("loop", {}), _LOOP_KEYS)
    smoother = SmootherConfig(
        **_read_section(
            "smoother", data.get("smoother", {}), _SMOOTHER_KEYS, optional=_SMOOTHER_OPTIONAL_KEYS
        )
    )
    axes_data = data.get("axis", {})
    if not isinstance(axes_data, dict):
        raise ConfigError("[axis] must hold one table per axis, [axis.T] and [axis.R]")
    unknown = sorted(set(axes_data) - set(AXES))
    if unknown:
        raise ConfigError(f"unknown axis axis.{unknown[0]} (known axes: {', '.join(AXES)})")
    axes = []
    for name in AXES:
        if name not in axes_data:
            raise ConfigError(f"missing section [axis.{name}]")
        values = _read_section(f"axis.{name}", axes_data[name], _AXIS_KEYS, optional=_AXIS_OPTIONAL_KEYS)
        if values["min_rad"] >= values["max_rad"]:
            raise ConfigError(f"axis.{name}.min_rad must be < axis.{name}.max_rad")
        if "ripple_ff_nm" in values and "ripple_period_counts" not in values:
            raise ConfigError(f"axis.{name}.ripple_ff_nm needs axis.{name}.ripple_period_counts")
        for key, move_key in (("quick_stop_a_max", "a_max"), ("quick_stop_j_max", "j_max")):
            if key in values and values[key] < values[move_key]:
                raise ConfigError(
                    f"axis.{name}.{key} = {values[key]!r} is out of range: allowed >= "
                    f"axis.{name}.{move_key} ({values[move_key]:g}), so a stop can start from any "
                    "state of a move"
                )
        axes.append(AxisConfig(name=name, **values))
    shaper_data = data.get("shaper", {})
    table_data = shaper_data.get("table", []) if isinstance(shaper_data, dict) else []
    if isinstance(shaper_data, dict):
        shaper_data = {k: v for k, v in shaper_data.items() if k != "table"}
    shaper = ShaperConfig(**_read_section("shaper", shaper_data, _SHAPER_KEYS, required=False))
    shaper = replace(shaper, table=_read_table(table_data, shaper.table_period_s))
    _check_shaper(shaper, smoother)
    if shaper.method == "table":
        _check_table(shaper, tuple(axes), loop["period_s"])
    faults = FaultConfig(**_read_section("faults", data.get("faults", {}), _FAULT_KEYS, required=False))
    return ControllerConfig(axes=tuple(axes), smoother=smoother, shaper=shaper, faults=faults, **loop)


def _check_shaper(sh: ShaperConfig, sm: SmootherConfig) -> None:
    cols = {
        "schedule_f1_hz": sh.schedule_f1_hz,
        "schedule_z1": sh.schedule_z1,
        "schedule_f2_hz": sh.schedule_f2_hz,
        "schedule_z2": sh.schedule_z2,
    }
    n = len(sh.schedule_r_rad)
    for name, col in cols.items():  # a schedule is consistent even where no method reads it
        if len(col) != n:
            raise ConfigError(f"shaper.{name} has {len(col)} entries, shaper.schedule_r_rad {n}")
    if any(b <= a for a, b in zip(sh.schedule_r_rad, sh.schedule_r_rad[1:], strict=False)):
        raise ConfigError("shaper.schedule_r_rad must be strictly increasing")
    if sh.method == "none":
        return
    if sm.enabled:
        raise ConfigError(
            f"shaper.method = {sh.method!r} and smoother.enabled = true: choose one command shaper"
        )
    if sh.method == "kernel":
        _check_kernel(sh)
        return
    if sh.method == "table":  # checked against the axes by _check_table
        return
    if n == 0:
        raise ConfigError(
            f"shaper.method = {sh.method!r} needs a schedule: shaper.schedule_r_rad "
            "and the modes at each angle (scara calibrate writes them)"
        )


def _read_table(data: Any, period_s: float) -> tuple[TableEntry, ...]:
    """``[[shaper.table]]``: a list of entries, each ``start_rad``, ``target_rad`` (one number per
    axis) and ``jerk_T``, ``jerk_R`` (the jerk at every tick, the same number of ticks)."""
    if not isinstance(data, list):
        raise ConfigError("shaper.table must be a list of tables ([[shaper.table]])")
    out = []
    keys = (*_TABLE_ENTRY_KEYS, *(f"jerk_{a}" for a in AXES))
    for i, entry in enumerate(data):
        where = f"shaper.table[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where} must be a table")
        unknown = sorted(set(entry) - set(keys))
        if unknown:
            raise ConfigError(f"unknown key {where}.{unknown[0]} (known keys: {', '.join(keys)})")
        missing = [k for k in keys if k not in entry]
        if missing:
            raise ConfigError(f"missing key {where}.{missing[0]}")
        ends = [_check(where, k, entry[k], (list, -1e9, 1e9, False)) for k in _TABLE_ENTRY_KEYS]
        for k, v in zip(_TABLE_ENTRY_KEYS, ends, strict=True):
            if len(v) != len(AXES):
                raise ConfigError(f"{where}.{k} has {len(v)} values, one per axis ({len(AXES)}) needed")
        jerk = [_check(where, f"jerk_{a}", entry[f"jerk_{a}"], (list, -1e12, 1e12, False)) for a in AXES]
        if not jerk[0] or any(len(j) != len(jerk[0]) for j in jerk):
            raise ConfigError(
                f"{where}: jerk_{' and jerk_'.join(AXES)} must have the same number of ticks, at least 1 "
                f"(got {', '.join(str(len(j)) for j in jerk)})"
            )
        if period_s <= 0:
            raise ConfigError("shaper.table needs shaper.table_period_s, the loop period it was designed for")
        out.append(TableEntry(ends[0], ends[1], tuple(jerk), period_s))
    return tuple(out)


def _check_table(sh: ShaperConfig, axes: tuple[AxisConfig, ...], period_s: float) -> None:
    """A table matches this controller: designed for its loop period, every entry within the
    axis travel, ending at rest on its target, and within every axis's v_max, a_max, j_max
    (else it was designed for another robot, or other ratings)."""
    if not sh.table:
        raise ConfigError('shaper.method = "table" needs at least one [[shaper.table]] entry')
    if abs(sh.table_period_s - period_s) > 1e-12:
        raise ConfigError(
            f"shaper.table_period_s = {sh.table_period_s:g} does not match loop.period_s = {period_s:g}: "
            "the table was designed for another loop period"
        )
    if sh.kernel_times_s or sh.kernel_amplitudes:
        _check_kernel(sh)  # the fallback's
    if len(sh.table) > TABLE_MAX_ENTRIES:
        raise ConfigError(
            f"shaper.table has {len(sh.table)} entries, at most {TABLE_MAX_ENTRIES}: the tick that "
            "accepts a move searches them all"
        )
    for i, entry in enumerate(sh.table):
        where = f"shaper.table[{i}]"
        for k, other in enumerate(sh.table[:i]):
            if all(
                abs(x0 - y0) * a.counts_per_rad <= TABLE_END_COUNTS
                and abs(x1 - y1) * a.counts_per_rad <= TABLE_END_COUNTS
                for a, x0, y0, x1, y1 in zip(
                    axes, entry.start_rad, other.start_rad, entry.target_rad, other.target_rad, strict=True
                )
            ):
                raise ConfigError(
                    f"{where} has the start and target of shaper.table[{k}] (within {TABLE_END_COUNTS:g} "
                    "counts on every axis): one command per destination"
                )
        for a, x0, x1, prof, (v, acc, j) in zip(
            axes, entry.start_rad, entry.target_rad, entry.profiles, entry.peaks, strict=True
        ):
            for what, x in (("start_rad", x0), ("target_rad", x1)):
                if not a.min_rad <= x <= a.max_rad:
                    raise ConfigError(
                        f"{where}.{what} of axis {a.name} = {x:.6g} rad is outside "
                        f"[{a.min_rad:.6g}, {a.max_rad:.6g}]: the table does not match this robot"
                    )
            lo = min(s[0] for s in prof.states)
            hi = max(s[0] for s in prof.states)
            margin = TABLE_END_COUNTS / a.counts_per_rad
            if lo < a.min_rad - margin or hi > a.max_rad + margin:
                raise ConfigError(
                    f"{where}: axis {a.name}'s command leaves [{a.min_rad:.6g}, {a.max_rad:.6g}] rad "
                    f"(it spans [{lo:.6g}, {hi:.6g}])"
                )
            xe, ve, ae = prof.states[-1]
            if (
                abs(xe - x1) * a.counts_per_rad > TABLE_END_COUNTS
                or abs(ve) * period_s * a.counts_per_rad > TABLE_END_COUNTS
                or abs(ae) > a.j_max * period_s
            ):
                raise ConfigError(
                    f"{where}: axis {a.name}'s jerk does not end at rest on its target (it ends "
                    f"{(xe - x1) * a.counts_per_rad:.3g} counts off at {ve:.3g} rad/s, {ae:.3g} rad/s^2)"
                )
            for what, peak, limit in (
                ("velocity", v, a.v_max),
                ("acceleration", acc, a.a_max),
                ("jerk", j, a.j_max),
            ):
                if peak > limit * (1 + TABLE_LIMIT_SLACK):
                    key = {"velocity": "v_max", "acceleration": "a_max", "jerk": "j_max"}[what]
                    raise ConfigError(
                        f"{where}: axis {a.name}'s peak {what} {peak:.6g} is over axis.{a.name}.{key} = "
                        f"{limit:.6g}: the table does not match this robot's limits (designed for "
                        "another robot or other ratings)"
                    )


#: How far the kernel's amplitudes may sum from 1 (a TOML round trip of a designed kernel).
KERNEL_SUM_TOLERANCE = 1e-6


def _check_kernel(sh: ShaperConfig) -> None:
    """A kernel is impulses at strictly increasing times from 0 with non-negative amplitudes
    summing to 1: the shaped command is then a convex combination of S-curve states and keeps
    the axis limits."""
    t, a = sh.kernel_times_s, sh.kernel_amplitudes
    if not t or len(t) != len(a):
        raise ConfigError(
            f'shaper.method = "kernel" needs shaper.kernel_times_s and shaper.kernel_amplitudes '
            f"of the same length, at least 1 (got {len(t)} and {len(a)})"
        )
    if t[0] != 0.0 or any(y <= x for x, y in zip(t, t[1:], strict=False)):
        raise ConfigError("shaper.kernel_times_s must start at 0 and be strictly increasing")
    if abs(sum(a) - 1.0) > KERNEL_SUM_TOLERANCE:
        raise ConfigError(f"shaper.kernel_amplitudes must sum to 1 (they sum to {sum(a):.9g})")


def loads(text: str) -> ControllerConfig:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}") from None
    return from_dict(data)


def to_dict(cfg: ControllerConfig) -> dict[str, Any]:
    """The inverse of ``from_dict`` (for saving)."""
    return {
        "loop": {"period_s": cfg.period_s, "stale_limit_ticks": cfg.stale_limit_ticks},
        "smoother": {
            "enabled": cfg.smoother.enabled,
            "tau_s": cfg.smoother.tau_s,
            "landing_s": cfg.smoother.landing_s,
            "form": cfg.smoother.form,
            "landing_counts": cfg.smoother.landing_counts,
            "landing_speed_counts_s": cfg.smoother.landing_speed_counts_s,
        },
        "axis": {
            a.name: {
                k: getattr(a, k) for k in (*_AXIS_KEYS, *_AXIS_OPTIONAL_KEYS) if getattr(a, k) is not None
            }
            for a in cfg.axes
        },
        "faults": {"controlled_stop": list(cfg.faults.controlled_stop)},
        "shaper": {
            k: (
                list(getattr(cfg.shaper, k))
                if isinstance(getattr(cfg.shaper, k), tuple)
                else getattr(cfg.shaper, k)
            )
            for k in _SHAPER_KEYS
        }
        | (
            {
                "table": [
                    {
                        "start_rad": list(e.start_rad),
                        "target_rad": list(e.target_rad),
                        **{f"jerk_{a}": list(j) for a, j in zip(AXES, e.jerk, strict=True)},
                    }
                    for e in cfg.shaper.table
                ]
            }
            if cfg.shaper.table
            else {}
        ),
    }


def dumps(cfg: ControllerConfig) -> str:
    """TOML text for ``cfg`` (a small writer: the schema holds only numbers and booleans)."""

    def val(v: Any) -> str:
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        return repr(float(v))

    d = to_dict(cfg)
    lines = ["[loop]"] + [f"{k} = {val(v)}" for k, v in d["loop"].items()]
    lines += ["", "[smoother]"] + [f"{k} = {val(v)}" for k, v in d["smoother"].items()]
    table = d["shaper"].pop("table", [])
    lines += ["", "[shaper]"] + [f"{k} = {val(v)}" for k, v in d["shaper"].items()]
    for entry in table:
        lines += ["", "[[shaper.table]]"] + [f"{k} = {val(v)}" for k, v in entry.items()]
    lines += ["", "[faults]"] + [f"{k} = {val(v)}" for k, v in d["faults"].items()]
    for name, values in d["axis"].items():
        lines += ["", f"[axis.{name}]"] + [f"{k} = {val(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def apply_preset(base: dict[str, Any], preset: str, form: str | None = None) -> dict[str, Any]:
    """Overlay one of ``PRESETS`` on a base configuration mapping (gains and smoother only);
    ``form``, if given, sets the smoother's form."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r} (presets: {', '.join(PRESETS)})")
    smoothed = preset in ("smoother", "smoother_pid")
    gains = PAPER_GAINS["tuned" if preset in ("pid_tuning", "smoother_pid") else "original"]
    out = {k: dict(v) for k, v in base.items() if k != "axis"}
    out["axis"] = {k: dict(v) for k, v in base.get("axis", {}).items()}
    out.setdefault("loop", {})
    out.setdefault("smoother", {})
    out["smoother"]["enabled"] = smoothed
    out["smoother"].setdefault("tau_s", PAPER_TAU_S)
    out["smoother"].setdefault("landing_s", PAPER_LANDING_S)
    if form is not None:
        out["smoother"]["form"] = form
    for name, g in gains.items():
        out["axis"].setdefault(name, {}).update(g)
    return out
