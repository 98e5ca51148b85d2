"""The optional [axis.*] keys (quick-stop limits, feed-forward), like the required ones in
test_properties_config.py: each key alone, just inside each end of its reviewed range accepted,
just outside, NaN and +-Inf refused naming the key and the range. A key added to the optional
schema without a reviewed range fails here. (A survivor of ``scara bench mutation``: the
ripple phase's range widened, docs/benchmarks.md.)"""

from __future__ import annotations

import math
from typing import Any

import pytest
from controller_fixture import base_dict
from test_properties_config import _inside, _outside

from controller import config as ccfg

#: reviewed ranges of the optional axis keys: (type, minimum, maximum, minimum exclusive)
REFERENCE: dict[str, ccfg.KeySpec] = {
    "quick_stop_a_max": (float, 0.0, 1e8, True),
    "quick_stop_j_max": (float, 0.0, 1e11, True),
    "ff_inertia_kgm2": (float, 0.0, 1.0, False),
    "ripple_ff_nm": (float, 0.0, 1e3, False),
    "ripple_period_counts": (float, 0.0, 1e9, True),
    "ripple_phase_rad": (float, -1e3, 1e3, False),
}
CASES = [(axis, key) for axis in ("T", "R") for key in REFERENCE]


def _with(axis: str, key: str, value: Any) -> dict[str, Any]:
    d = ccfg.apply_preset(base_dict(), "original")
    d["axis"][axis][key] = value
    if key.startswith("ripple_") and key != "ripple_period_counts":
        d["axis"][axis].setdefault("ripple_period_counts", 571.0)
    return d


def test_every_optional_axis_key_has_a_reviewed_range() -> None:
    assert set(ccfg._AXIS_OPTIONAL_KEYS) == set(REFERENCE)


@pytest.mark.parametrize("axis, key", CASES)
def test_just_inside_is_accepted(axis: str, key: str) -> None:
    values = _inside(REFERENCE[key], key)
    if key.startswith("quick_stop_"):  # also at least the move's own limit (docs/controller.md)
        own = key.removeprefix("quick_stop_")
        values[0] = ccfg.apply_preset(base_dict(), "original")["axis"][axis][own]
    for value in values:
        got = getattr(ccfg.from_dict(_with(axis, key, value)).axis(axis), key)
        assert got == value, (axis, key, value, got)


@pytest.mark.parametrize("axis, key", CASES)
def test_just_outside_and_not_finite_name_the_key_and_range(axis: str, key: str) -> None:
    _, lo, hi, above = REFERENCE[key]
    for value in [*_outside(REFERENCE[key]), math.nan, math.inf, -math.inf]:
        with pytest.raises(ccfg.ConfigError) as info:
            ccfg.from_dict(_with(axis, key, value))
        msg = str(info.value)
        assert f"axis.{axis}.{key}" in msg, (value, msg)
        assert f"{'>' if above else '>='} {lo:g}" in msg and f"<= {hi:g}" in msg, (value, msg)


def test_the_landing_rule_defaults_are_the_documented_ones() -> None:
    """docs/controller.md: "(defaults 1 count, 100 counts/s; ...)" -- read from the doc."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "controller.md").read_text(encoding="utf-8")
    m = re.search(r"defaults ([\d.]+) count, ([\d.]+) counts/s", text.replace("\n", " "))
    assert m, "docs/controller.md no longer states the landing defaults"
    d = ccfg.apply_preset(base_dict(), "original")
    for key in ("landing_counts", "landing_speed_counts_s"):
        d.get("smoother", {}).pop(key, None)
    smoother = ccfg.from_dict(d).smoother
    assert (smoother.landing_counts, smoother.landing_speed_counts_s) == (float(m[1]), float(m[2]))
