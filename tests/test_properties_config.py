"""Every configuration key's range and type, parametrized over the schema tables themselves.

The keys come from ``controller.config``'s schema (``_LOOP_KEYS``, ``_SMOOTHER_KEYS``,
``_SHAPER_KEYS``, ``_AXIS_KEYS``); the ranges they must enforce come from ``REFERENCE`` below, a
reviewed copy of the allowed ranges (docs/controller.md's limits), so a range dropped or widened in
the schema table is caught as surely as a check skipped in ``_check``. For each key the base
configuration is changed in that key alone: just inside each end of its range is accepted; just
outside, a wrong type, NaN and +-Inf are a ``ConfigError`` whose message names the key (with its
section) and the allowed range. A key added to the schema without a reviewed range fails here.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from controller_fixture import base_dict, table_section
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import config as ccfg

# The reviewed ranges: key -> (type, minimum or the allowed values, maximum, minimum exclusive).
# Change a range here and in the schema together, deliberately.
REFERENCE: dict[str, dict[str, ccfg.KeySpec]] = {
    "loop": {
        "period_s": (float, 1e-5, 0.1, True),
        "stale_limit_ticks": (int, 1, 1000, False),
    },
    "smoother": {
        "enabled": (bool, None, None, False),
        "tau_s": (float, 0.0, 1.0, True),
        "landing_s": (float, 0.0, 10.0, False),
    },
    "shaper": {
        "method": (str, ccfg.SHAPER_CHOICES, None, False),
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
    },
    "axis": {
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
    },
}
# section name in the TOML -> the schema table the reader uses (the axis table on both axes)
SCHEMA: dict[str, dict[str, ccfg.KeySpec]] = {
    "loop": ccfg._LOOP_KEYS,
    "smoother": ccfg._SMOOTHER_KEYS,
    "shaper": ccfg._SHAPER_KEYS,
    "axis.T": ccfg._AXIS_KEYS,
    "axis.R": ccfg._AXIS_KEYS,
}
# the keys come from the schema, their ranges from the reference
SECTIONS: dict[str, dict[str, ccfg.KeySpec]] = {
    section: {key: REFERENCE[section.split(".")[0]].get(key, (None, None, None, False)) for key in table}
    for section, table in SCHEMA.items()
}
CASES = [(section, key) for section, table in SECTIONS.items() for key in table]
NUMERIC = [(s, k) for s, k in CASES if SECTIONS[s][k][0] in (int, float, list)]


def _table(d: dict[str, Any], section: str) -> dict[str, Any]:
    for part in section.split("."):
        d = d.setdefault(part, {})
    return d


def _with(section: str, key: str, value: Any) -> dict[str, Any]:
    """The base configuration (original preset) with ``section.key = value`` and nothing else changed.

    A list key gets the value as its only element, and its sibling schedule columns one element
    each, so the shaper's length checks pass; the shaper stays off so no schedule is required.
    """
    d = ccfg.apply_preset(base_dict(), "original")
    table = _table(d, section)
    if SECTIONS[section][key][0] is list:
        for name, spec in SECTIONS[section].items():
            if spec[0] is list:
                table[name] = [_inside(spec)[0]]
        table[key] = [value]
    else:
        table[key] = value
    if section.startswith("axis.") and key in ("min_rad", "max_rad"):
        # keep min_rad < max_rad: the partner key at the far end of its range
        table["max_rad" if key == "min_rad" else "min_rad"] = 1e9 if key == "min_rad" else -1e9
    return d


def _step(x: float) -> float:
    """A relative step small against x but far above its rounding."""
    return max(abs(x) * 1e-6, 1e-9)


def _inside(spec: ccfg.KeySpec, key: str = "") -> list[Any]:
    typ, lo, hi, above = spec
    if typ is int:
        return [lo + 1 if above else lo, hi]
    values = [lo + _step(lo) if above else lo, hi]
    if key == "min_rad":  # min_rad = its maximum leaves no room for max_rad above it
        values[1] = hi - _step(hi)
    if key == "max_rad":
        values[0] = lo + _step(lo)
    return values


def _outside(spec: ccfg.KeySpec) -> list[Any]:
    typ, lo, hi, above = spec
    if typ is int:
        return [lo if above else lo - 1, hi + 1]
    return [lo if above else lo - _step(lo), hi + _step(hi)]


def _error(d: dict[str, Any]) -> str:
    with pytest.raises(ccfg.ConfigError) as info:
        ccfg.from_dict(d)
    return str(info.value)


def _where(section: str, key: str) -> str:
    return f"{section}.{key}[0]" if SECTIONS[section][key][0] is list else f"{section}.{key}"


def _assert_names_key_and_range(msg: str, section: str, key: str) -> None:
    _, lo, hi, above = SECTIONS[section][key]
    assert _where(section, key) in msg, msg
    if isinstance(lo, tuple):
        assert all(repr(x) in msg for x in lo), msg
    elif lo is not None:
        assert f"{'>' if above else '>='} {lo:g}" in msg and f"<= {hi:g}" in msg, msg


@pytest.mark.parametrize("section", SCHEMA)
def test_every_schema_key_has_a_reviewed_range(section: str) -> None:
    assert set(SCHEMA[section]) == set(REFERENCE[section.split(".")[0]]), section
    assert len(NUMERIC) >= 25


@pytest.mark.parametrize("section, key", NUMERIC)
def test_just_inside_the_range_is_accepted(section: str, key: str) -> None:
    spec = SECTIONS[section][key]
    for value in _inside(spec, key):
        cfg = ccfg.from_dict(_with(section, key, value))
        if section == "loop":
            table: Any = cfg
        elif section.startswith("axis."):
            table = cfg.axis(section.split(".")[1])
        else:
            table = getattr(cfg, section)
        got = getattr(table, key)
        got = got[0] if isinstance(got, tuple) else got
        assert got == value and type(got) is (int if spec[0] is int else float), (section, key, value, got)


@pytest.mark.parametrize("section, key", NUMERIC)
def test_just_outside_the_range_names_key_and_range(section: str, key: str) -> None:
    for value in _outside(SECTIONS[section][key]):
        msg = _error(_with(section, key, value))
        assert "out of range" in msg, (value, msg)
        _assert_names_key_and_range(msg, section, key)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("section, key", NUMERIC)
def test_nan_and_inf_are_rejected(section: str, key: str, bad: float) -> None:
    msg = _error(_with(section, key, bad))
    _assert_names_key_and_range(msg, section, key)


WRONG_TYPES: dict[Any, list[Any]] = {
    float: ["1.0", True, None, [1.0]],
    int: ["3", 2.5, False, None, [3]],
    list: ["1.0", 1.0, {"a": 1}],
    bool: [1, 0, "true", None],
    str: [1, None, "ZV", True],
}


@pytest.mark.parametrize("section, key", CASES)
def test_wrong_type_names_the_key(section: str, key: str) -> None:
    typ = SECTIONS[section][key][0]
    for value in WRONG_TYPES[typ]:
        d = ccfg.apply_preset(base_dict(), "original")
        _table(d, section)[key] = value
        msg = _error(d)
        assert f"{section}.{key}" in msg, (value, msg)


@pytest.mark.parametrize("section, key", [(s, k) for s, k in CASES if s != "shaper"])
def test_missing_required_key_names_key_and_range(section: str, key: str) -> None:
    d = ccfg.apply_preset(base_dict(), "original")
    del _table(d, section)[key]
    msg = _error(d)
    assert f"missing key {section}.{key}" in msg, msg
    _, lo, hi, above = SECTIONS[section][key]
    if lo is not None and not isinstance(lo, tuple):
        assert f"(allowed {'>' if above else '>='} {lo:g} and <= {hi:g})" in msg, msg


@pytest.mark.parametrize("method", ccfg.SHAPER_CHOICES)
def test_every_shaper_choice_is_accepted(method: str) -> None:
    d = ccfg.apply_preset(base_dict(), "original")
    d["shaper"] = {
        "method": method,
        "schedule_r_rad": [10.0],
        "schedule_f1_hz": [17.0],
        "schedule_z1": [0.01],
        "schedule_f2_hz": [40.0],
        "schedule_z2": [0.02],
    }
    if method == "kernel":
        d["shaper"] |= {"kernel_times_s": [0.0, 0.03], "kernel_amplitudes": [0.5, 0.5]}
    if method == "table":
        d["shaper"] |= table_section()
    assert ccfg.from_dict(d).shaper.method == method


@settings(max_examples=60, deadline=None)
@given(
    knots=st.lists(st.floats(-100, 100), min_size=1, max_size=6, unique=True),
    seed=st.integers(0, 2**32 - 1),
    at=st.floats(-150, 150),
)
def test_shaper_schedule_interpolates_and_clamps(knots: list[float], seed: int, at: float) -> None:
    import random

    rng = random.Random(seed)
    xs = sorted(knots)
    cols = [[rng.uniform(1.0, 50.0) for _ in xs] for _ in range(4)]
    sh = ccfg.ShaperConfig(
        method="zv",
        schedule_r_rad=tuple(xs),
        schedule_f1_hz=tuple(cols[0]),
        schedule_z1=tuple(cols[1]),
        schedule_f2_hz=tuple(cols[2]),
        schedule_z2=tuple(cols[3]),
    )
    got = sh.modes_at(at)
    for value, col in zip(got, cols, strict=True):
        if at <= xs[0]:
            want = col[0]
        elif at >= xs[-1]:
            want = col[-1]
        else:
            i = next(k for k in range(1, len(xs)) if xs[k] >= at)
            w = (at - xs[i - 1]) / (xs[i] - xs[i - 1])
            want = col[i - 1] * (1 - w) + col[i] * w
        assert value == pytest.approx(want, rel=1e-9, abs=1e-9), (xs, at)
    for x, *vals in zip(xs, *cols, strict=True):  # at the knots: the knots' values
        assert sh.modes_at(x) == pytest.approx(tuple(vals), rel=1e-12)


def test_the_first_unknown_section_and_key_are_named() -> None:
    d = ccfg.apply_preset(base_dict(), "original")
    d["zeta"], d["alpha"] = {}, {}
    assert "unknown section [alpha]" in _error(d)
    d = ccfg.apply_preset(base_dict(), "original")
    d["loop"]["zz"], d["loop"]["aa"] = 1, 2
    assert "unknown key loop.aa" in _error(d)
