"""The optional keys, like the required ones in test_properties_config.py: [axis.*] (quick-stop
limits, feed-forward), [smoother] (the form and the landing rule) and [faults]
(``controlled_stop``). Each numeric key alone: just inside each end of its reviewed range
accepted, just outside, NaN and +-Inf refused naming the key and the range; each choice key: every
allowed value accepted, anything else refused naming the key and the allowed values. A key added
to an optional schema without a reviewed range fails here. (A survivor of ``scara bench
mutation``: the ripple phase's range widened, docs/benchmarks.md.)"""

from __future__ import annotations

import math
from typing import Any

import pytest
from controller_fixture import base_dict
from test_properties_config import _inside, _outside

from controller import config as ccfg
from controller.faults import Fault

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


#: reviewed ranges of the optional [smoother] keys (docs/controller.md: the landing rule)
SMOOTHER_REFERENCE: dict[str, ccfg.KeySpec] = {
    "form": (str, ("iir", "truncated"), None, False),
    "landing_counts": (float, 0.01, 1e6, False),
    "landing_speed_counts_s": (float, 0.01, 1e9, False),
}
#: the faults a controlled stop may end (docs/controller.md's fault table: TIMING and
#: POSITION_LIMIT, "link, encoders and drives still work"); every other fault is torque off
FAULTS_REFERENCE: dict[str, ccfg.KeySpec] = {
    "controlled_stop": (tuple, ("TIMING", "POSITION_LIMIT"), None, False),
}
SMOOTHER_NUMERIC = [k for k, spec in SMOOTHER_REFERENCE.items() if spec[0] is float]


def _smoother_with(key: str, value: Any) -> dict[str, Any]:
    d = ccfg.apply_preset(base_dict(), "smoother")
    d["smoother"][key] = value
    return d


def _faults_with(value: Any) -> dict[str, Any]:
    d = ccfg.apply_preset(base_dict(), "original")
    d["faults"] = {"controlled_stop": value}
    return d


def test_every_optional_smoother_and_faults_key_has_a_reviewed_range() -> None:
    assert set(ccfg._SMOOTHER_OPTIONAL_KEYS) == set(SMOOTHER_REFERENCE)
    assert set(ccfg._FAULT_KEYS) == set(FAULTS_REFERENCE)


@pytest.mark.parametrize("key", SMOOTHER_NUMERIC)
def test_an_optional_smoother_key_just_inside_is_accepted(key: str) -> None:
    for value in _inside(SMOOTHER_REFERENCE[key], key):
        got = getattr(ccfg.from_dict(_smoother_with(key, value)).smoother, key)
        assert got == value and type(got) is float, (key, value, got)


@pytest.mark.parametrize("key", SMOOTHER_NUMERIC)
def test_an_optional_smoother_key_outside_or_not_finite_names_the_key_and_range(key: str) -> None:
    _, lo, hi, above = SMOOTHER_REFERENCE[key]
    for value in [*_outside(SMOOTHER_REFERENCE[key]), math.nan, math.inf, -math.inf, "1.0", True, None]:
        with pytest.raises(ccfg.ConfigError) as info:
            ccfg.from_dict(_smoother_with(key, value))
        msg = str(info.value)
        assert f"smoother.{key}" in msg, (value, msg)
        assert f"{'>' if above else '>='} {lo:g}" in msg and f"<= {hi:g}" in msg, (value, msg)


def test_every_smoother_form_and_only_those_are_accepted() -> None:
    allowed = SMOOTHER_REFERENCE["form"][1]
    for form in allowed:
        assert ccfg.from_dict(_smoother_with("form", form)).smoother.form == form
    for bad in ("IIR", "fir", "", 1, None, ["iir"]):
        with pytest.raises(ccfg.ConfigError) as info:
            ccfg.from_dict(_smoother_with("form", bad))
        msg = str(info.value)
        assert "smoother.form" in msg and all(repr(f) in msg for f in allowed), (bad, msg)


def _subsets(names: tuple[str, ...]) -> list[list[str]]:
    out: list[list[str]] = [[]]
    for name in names:
        out += [s + [name] for s in out]
    return out + [list(reversed(names))]


def test_every_set_of_the_allowed_faults_is_a_controlled_stop_reaction() -> None:
    allowed = FAULTS_REFERENCE["controlled_stop"][1]
    for names in _subsets(allowed):
        got = ccfg.from_dict(_faults_with(names)).faults.controlled_stop
        assert got == tuple(names), (names, got)
    d = ccfg.apply_preset(base_dict(), "original")
    d.pop("faults", None)
    assert ccfg.from_dict(d).faults.controlled_stop == allowed  # absent: both, the default


@pytest.mark.parametrize(
    "fault", [f.name for f in Fault if f.name not in ("NONE", "TIMING", "POSITION_LIMIT")]
)
@pytest.mark.parametrize("at", [0, 1])
def test_a_torque_off_fault_as_a_controlled_stop_is_refused_naming_the_key(fault: str, at: int) -> None:
    """Every other fault of ``controller.faults.Fault`` (the enum, not the schema's table), alone
    or after an allowed one: refused, naming the entry and the allowed names."""
    names = [fault] if at == 0 else ["TIMING", fault]
    with pytest.raises(ccfg.ConfigError) as info:
        ccfg.from_dict(_faults_with(names))
    msg = str(info.value)
    assert f"faults.controlled_stop[{at}]" in msg, msg
    assert all(repr(n) in msg for n in FAULTS_REFERENCE["controlled_stop"][1]), msg


@pytest.mark.parametrize("bad", ["TIMING", 7, None, {"TIMING": 1}, [7], ["timing"], [None]])
def test_a_controlled_stop_value_that_is_not_a_list_of_names_names_the_key(bad: Any) -> None:
    with pytest.raises(ccfg.ConfigError) as info:
        ccfg.from_dict(_faults_with(bad))
    assert "faults.controlled_stop" in str(info.value), (bad, str(info.value))


def test_an_unknown_faults_key_is_named() -> None:
    d = _faults_with(["TIMING"])
    d["faults"]["controlled_stops"] = ["TIMING"]
    with pytest.raises(ccfg.ConfigError, match=r"unknown key faults\.controlled_stops"):
        ccfg.from_dict(d)


def test_a_smoother_without_landing_s_gets_the_papers_landing_and_tau() -> None:
    """docs/controller.md: "`landing_s` (0.030 s, the paper's "30 ms per motion" ...)" and the
    paper's tau of 50 ms, read from the doc: a preset applied to a file that leaves both out
    uses them."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "controller.md").read_text(encoding="utf-8")
    landing = re.search(r"`landing_s` \(([\d.]+) s, the paper's", text.replace("\n", " "))
    tau = re.search(r"tau = (\d+) ms", text)
    assert landing and tau, "docs/controller.md no longer states the paper's landing and tau"
    assert ccfg.PAPER_LANDING_S == float(landing[1]) and ccfg.PAPER_TAU_S == float(tau[1]) / 1e3
    for preset in ("smoother", "smoother_pid"):
        d = base_dict()
        d["smoother"].pop("landing_s")
        d["smoother"].pop("tau_s")
        sm = ccfg.from_dict(ccfg.apply_preset(d, preset)).smoother
        assert sm.enabled and sm.landing_s == float(landing[1]) and sm.tau_s == float(tau[1]) / 1e3, sm
