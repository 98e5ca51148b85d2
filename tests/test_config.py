"""Configuration: presets, TOML round trip, and bad values rejected with the key named."""

import pytest
from controller_fixture import base_dict, example_config

from controller import config as ccfg


def test_presets_carry_the_paper_gains():
    o = example_config("original")
    t = example_config("smoother_pid")
    assert (o.axis("T").kp, o.axis("T").kd, o.axis("R").kp, o.axis("R").kd) == (45, 180, 60, 240)
    assert (t.axis("T").kp, t.axis("T").kd, t.axis("R").kp, t.axis("R").kd) == (35, 300, 30, 400)
    assert o.axis("T").ki == t.axis("T").ki
    assert not o.smoother.enabled and t.smoother.enabled and t.smoother.tau_s == 0.05
    assert example_config("pid_tuning").smoother.enabled is False
    assert example_config("smoother").axis("R").kp == 60


def test_toml_round_trip():
    cfg = example_config("smoother")
    assert ccfg.loads(ccfg.dumps(cfg)) == cfg


def _bad(mutator):
    d = ccfg.apply_preset(base_dict(), "original")
    mutator(d)
    with pytest.raises(ccfg.ConfigError) as e:
        ccfg.from_dict(d)
    return str(e.value)


def test_unknown_key_is_named():
    msg = _bad(lambda d: d["axis"]["R"].__setitem__("kpp", 3.0))
    assert "axis.R.kpp" in msg and "known keys" in msg


def test_out_of_range_names_key_and_range():
    msg = _bad(lambda d: d["axis"]["T"].__setitem__("kp", -1.0))
    assert "axis.T.kp" in msg and ">= 0" in msg and "<= 10000" in msg
    msg = _bad(lambda d: d["smoother"].__setitem__("tau_s", 0.0))
    assert "smoother.tau_s" in msg and "> 0" in msg


def test_wrong_type_and_missing_key():
    assert "axis.T.kd" in _bad(lambda d: d["axis"]["T"].__setitem__("kd", "fast"))
    assert "smoother.enabled" in _bad(lambda d: d["smoother"].__setitem__("enabled", 1))
    assert "missing key loop.period_s" in _bad(lambda d: d["loop"].pop("period_s"))
    assert "unknown section [sim]" in _bad(lambda d: d.__setitem__("sim", {}))


def test_nan_rejected():
    msg = _bad(lambda d: d["axis"]["T"].__setitem__("kp", float("nan")))
    assert "axis.T.kp" in msg and "out of range" in msg


def test_bad_toml_and_unknown_preset():
    with pytest.raises(ccfg.ConfigError, match="not valid TOML"):
        ccfg.loads("[loop\nperiod_s = 1")
    with pytest.raises(ccfg.ConfigError, match="unknown preset"):
        ccfg.apply_preset({}, "fastest")


def test_smoother_form_and_landing_rule_keys():
    d = ccfg.apply_preset(base_dict(), "smoother", "iir")
    d["smoother"].update(landing_counts=2.5, landing_speed_counts_s=40.0)
    cfg = ccfg.from_dict(d)
    assert (cfg.smoother.form, cfg.smoother.landing_counts, cfg.smoother.landing_speed_counts_s) == (
        "iir",
        2.5,
        40.0,
    )
    assert ccfg.loads(ccfg.dumps(cfg)) == cfg
    # Absent, the form is the truncated FIR (configuration files written before the form existed).
    old = ccfg.apply_preset(base_dict(), "smoother")
    assert ccfg.from_dict(old).smoother.form == "truncated"
    msg = _bad(lambda d: d["smoother"].__setitem__("form", "fir"))
    assert "smoother.form" in msg and "'iir'" in msg and "'truncated'" in msg
    msg = _bad(lambda d: d["smoother"].__setitem__("landing_counts", 0.0))
    assert "smoother.landing_counts" in msg and ">= 0.01" in msg
    msg = _bad(lambda d: d["smoother"].__setitem__("landing_speed_count_s", 1.0))
    assert "smoother.landing_speed_count_s" in msg and "landing_speed_counts_s" in msg


def test_iir_landing_rule_reaches_the_plan_in_counts():
    from controller.loop import plan_move

    d = ccfg.apply_preset(base_dict(), "smoother", "iir")
    cfg = ccfg.from_dict(d)
    loose = ccfg.from_dict({**d, "smoother": {**d["smoother"], "landing_counts": 300.0}})
    start, target = [0.0, 50.0], (100.0, 60.0)
    tight_ticks = max(m.ticks for m in plan_move(cfg, start, target))
    loose_ticks = max(m.ticks for m in plan_move(loose, start, target))
    assert loose_ticks < tight_ticks
    for m, a in zip(plan_move(cfg, start, target), cfg.axes, strict=True):
        m.sample(m.ticks)
        assert abs(m.landing_residual[0]) * a.counts_per_rad <= 1.0
