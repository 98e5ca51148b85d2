"""Mode-aware input shapers: residual vibration against closed forms, exact landing, limits."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import config as ccfg
from controller.loop import plan_move
from controller.shaping import (
    InputShaped,
    design_shaper,
    ei2_shaper,
    ei_shaper,
    jerk_time_limits,
    mzv_shaper,
    zv_shaper,
    zvd_shaper,
)
from controller.trajectory import AxisLimits, plan_scurve
from sim_backend.physics.robots import ROBOT1
from tools.studies.compare import METHODS, method_config, mode_schedule, ruckig_duration, unshaped_duration

F, Z = 17.5, 0.036


def test_zv_and_zvd_cancel_the_design_mode():
    for imp in (zv_shaper(F, Z), zvd_shaper(F, Z)):
        assert abs(sum(imp.amplitudes) - 1) < 1e-12
        assert imp.residual(F, Z) < 1e-12


def test_zv_duration_is_half_a_damped_period():
    imp = zv_shaper(F, Z)
    assert imp.duration_s == pytest.approx(0.5 / (F * math.sqrt(1 - Z * Z)), rel=1e-12)


def test_robustness_order_zv_zvd_ei():
    """At +-20 % frequency error: ZV leaves most, ZVD less, EI stays near its 5 % tolerance."""
    zv, zvd, ei = zv_shaper(F, Z), zvd_shaper(F, Z), ei_shaper(F, Z, 0.05)
    for scale in (0.8, 1.2):
        r = [s.residual(F * scale, Z) for s in (zv, zvd, ei)]
        assert r[0] > r[1] > r[2] and r[2] < 0.06
    assert ei.residual(F, Z) == pytest.approx(0.05, abs=0.01)


def test_mzv_cancels_the_design_mode_in_three_quarters_of_a_period():
    for z in (0.0, Z, 0.1):
        imp = mzv_shaper(F, z)
        assert abs(sum(imp.amplitudes) - 1) < 1e-12 and min(imp.amplitudes) > 0
        assert imp.residual(F, z) < 1e-9, z
        assert imp.duration_s == pytest.approx(0.75 / (F * math.sqrt(1 - z * z)), rel=1e-12)
    # between ZV and ZVD in robustness
    for scale in (0.85, 1.15):
        r = [s.residual(F * scale, Z) for s in (zv_shaper(F, Z), mzv_shaper(F, Z), zvd_shaper(F, Z))]
        assert r[0] > r[1] > r[2], (scale, r)


def _band(imp, f, z, tol, lo=0.3, hi=1.7, n=2801):
    """The frequency band (as ratios of f) around f where the residual stays within ``tol``."""
    inside = [s for s in (lo + (hi - lo) * i / (n - 1) for i in range(n)) if imp.residual(f * s, z) <= tol]
    return min(inside), max(inside)


@pytest.mark.parametrize("tol", [0.02, 0.05, 0.1])
def test_two_hump_ei_touches_its_tolerance_twice_and_is_wider_than_ei(tol):
    imp = ei2_shaper(F, 0.0, tol)
    assert abs(sum(imp.amplitudes) - 1) < 1e-12 and min(imp.amplitudes) > 0
    assert imp.residual(F, 0.0) < 1e-9
    ratios = [0.3 + 1.4 * i / 4000 for i in range(4001)]
    r = [imp.residual(F * s, 0.0) for s in ratios]
    humps = [
        r[i] for i in range(1, len(r) - 1) if r[i] > r[i - 1] and r[i] > r[i + 1] and 0.6 < ratios[i] < 1.4
    ]
    assert len(humps) == 2 and all(h == pytest.approx(tol, rel=1e-4) for h in humps), humps
    lo2, hi2 = _band(imp, F, 0.0, tol + 1e-9)
    lo1, hi1 = _band(ei_shaper(F, 0.0, tol), F, 0.0, tol + 1e-9)
    assert hi2 - lo2 > 1.5 * (hi1 - lo1)
    # damped: still within the tolerance at the design frequency
    assert ei2_shaper(F, Z, tol).residual(F, Z) < tol


def test_two_mode_shaper_cancels_both():
    imp = design_shaper("zvd+zvd", F, Z, 31.6, 0.061)
    assert imp.residual(F, Z) < 1e-9 and imp.residual(31.6, 0.061) < 1e-9
    assert abs(sum(imp.amplitudes) - 1) < 1e-12


@settings(max_examples=40, deadline=None)
@given(
    d=st.floats(0.1, 300.0),
    v=st.floats(10.0, 400.0),
    a=st.floats(100.0, 1e4),
    j=st.floats(1e3, 1e6),
    f=st.floats(5.0, 60.0),
    method=st.sampled_from(["zv", "zvd", "mzv", "ei", "ei2"]),
)
def test_shaped_moves_land_exactly_and_keep_limits(d, v, a, j, f, method):
    lim = AxisLimits(v, a, j)
    prof = plan_scurve(0.0, d, lim)
    m = InputShaped(prof, 1e-3, design_shaper(method, f, 0.03))
    assert m.sample(m.ticks) == (d, 0.0, 0.0)
    assert m.ticks * 1e-3 >= prof.duration + design_shaper(method, f, 0.03).duration_s - 1e-9
    for k in range(0, m.ticks + 1, max(1, m.ticks // 200)):
        x, vel, acc = m.sample(k)
        assert abs(vel) <= v * (1 + 1e-9) and abs(acc) <= a * (1 + 1e-9)


@settings(max_examples=60, deadline=None)
@given(
    d=st.floats(-300.0, 300.0),
    v=st.floats(10.0, 400.0),
    a=st.floats(100.0, 1e4),
    j=st.floats(1e3, 1e6),
    f1=st.floats(2.0, 60.0),
    f2=st.floats(2.0, 60.0),
    method=st.sampled_from(["zv", "zvd", "mzv+zvd", "ei+ei", "ei2+ei2"]),
)
def test_the_one_call_convolution_is_the_per_impulse_sum_bit_for_bit(d, v, a, j, f1, f2, method):
    """``InputShaped.sample`` sums an S-curve's impulses in one ``SCurve.weighted_sum`` call
    (issue 18): the same floats as one ``sample`` per impulse summed in order, every tick of the
    move and either side of it (the study's traces and figures depend on every bit)."""
    prof = plan_scurve(1.0, 1.0 + d, AxisLimits(v, a, j))
    m = InputShaped(prof, 1e-3, design_shaper(method, f1, 0.03, f2, 0.02))
    for k in range(-2, m.ticks + 3):
        t, x, vel, acc = k * 1e-3, 0.0, 0.0, 0.0
        for ti, ai in zip(m.impulses.times_s, m.impulses.amplitudes, strict=True):
            xi, vi, ci = prof.sample(t - ti)
            x, vel, acc = x + ai * xi, vel + ai * vi, acc + ai * ci
        expected = (x, vel, acc) if k < m.ticks else (prof.target, 0.0, 0.0)
        got = m.sample(k)
        assert [math.copysign(1.0, g) for g in got] == [math.copysign(1.0, e) for e in expected], (k, got)
        assert got == expected, (method, d, k, got, expected)


def test_jerk_time_is_placed_at_the_mode_period():
    lim = jerk_time_limits(AxisLimits(200.0, 2500.0, 50000.0), F, 1)
    assert lim.a_max / lim.j_max == pytest.approx(1 / F)


@pytest.mark.parametrize("f", [5.0, 19.9, 20.0, 22.16, 47.3, 120.0])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_jerk_time_never_exceeds_the_axis_jerk(f: float, k: int) -> None:
    # The jerk phase lasts a whole number of periods (>= k) of f, the fewest within j_max.
    axis = AxisLimits(200.0, 2500.0, 50000.0)
    lim = jerk_time_limits(axis, f, k)
    periods = lim.a_max / lim.j_max * f
    assert lim.j_max <= axis.j_max * (1 + 1e-12), (f, k, lim.j_max)
    assert periods == pytest.approx(round(periods), abs=1e-9) and round(periods) >= k
    if round(periods) > k:  # one period fewer would break j_max
        assert axis.a_max * f / (round(periods) - 1) > axis.j_max


def test_shaper_is_scheduled_on_extension():
    lo, hi = ROBOT1.r_motor_rad(0.25), ROBOT1.r_motor_rad(0.35)
    sched = mode_schedule(ROBOT1.geometry, ROBOT1.belts, ROBOT1, lo, hi)
    cfg, move = method_config(ROBOT1, "zvd", sched)
    near = plan_move(cfg, [0.0, ROBOT1.r_motor_rad(0.1)], (157.0, ROBOT1.r_motor_rad(0.26)))
    far = plan_move(cfg, [0.0, ROBOT1.r_motor_rad(0.1)], (157.0, ROBOT1.r_motor_rad(0.34)))
    # The modes differ between the two destinations, and so do the shapers.
    assert near[0].impulses.duration_s != far[0].impulses.duration_s
    f_far = cfg.shaper.modes_at(ROBOT1.r_motor_rad(0.34))[0]
    assert far[0].impulses.residual(f_far, cfg.shaper.modes_at(ROBOT1.r_motor_rad(0.34))[1]) < 1e-9


def test_config_rejects_shaper_with_smoother_and_bad_schedule():
    lo, hi = ROBOT1.r_motor_rad(0.25), ROBOT1.r_motor_rad(0.35)
    sched = mode_schedule(ROBOT1.geometry, ROBOT1.belts, ROBOT1, lo, hi)
    from tools.runners.standard import base_config

    d = ccfg.apply_preset(base_config(ROBOT1), "smoother")
    d["shaper"] = {"method": "zvd", **sched}
    with pytest.raises(ccfg.ConfigError, match="choose one command shaper"):
        ccfg.from_dict(d)
    d = ccfg.apply_preset(base_config(ROBOT1), "original")
    d["shaper"] = {"method": "zvd", **sched, "schedule_z1": [0.03]}
    with pytest.raises(ccfg.ConfigError, match="schedule_z1 has 1 entries"):
        ccfg.from_dict(d)
    d["shaper"] = {"method": "zvq"}
    with pytest.raises(ccfg.ConfigError, match="shaper.method"):
        ccfg.from_dict(d)
    d = ccfg.apply_preset(base_config(ROBOT1), "original")
    d["shaper"] = {"method": "ei+ei", **sched}
    cfg = ccfg.from_dict(d)
    assert ccfg.loads(ccfg.dumps(cfg)) == cfg


def test_every_compare_method_builds_a_config():
    lo, hi = ROBOT1.r_motor_rad(0.25), ROBOT1.r_motor_rad(0.35)
    sched = mode_schedule(ROBOT1.geometry, ROBOT1.belts, ROBOT1, lo, hi)
    for m in METHODS:
        method_config(ROBOT1, m, sched)


def test_unshaped_generator_matches_ruckig():
    rk = ruckig_duration(ROBOT1)
    if rk is None:
        pytest.skip("ruckig is not installed (optional extra: pip install -e '.[ruckig]')")
    assert abs(unshaped_duration(ROBOT1) / rk - 1) < 0.01


#: impulse times of each base shaper, in damped periods Td = 1 / (f sqrt(1 - z^2)) (the papers'
#: closed forms: ZV, ZVD, EI at half periods, MZV at 3/8 periods, two-hump EI at half periods)
GRID_PERIODS = {
    "zv": (0.0, 0.5),
    "zvd": (0.0, 0.5, 1.0),
    "ei": (0.0, 0.5, 1.0),
    "mzv": (0.0, 0.375, 0.75),
    "ei2": (0.0, 0.5, 1.0, 1.5),
}


@settings(max_examples=200, deadline=None)
@given(
    method=st.sampled_from(sorted(GRID_PERIODS)),
    f=st.floats(0.5, 500.0),
    z=st.floats(0.0, 0.6),
    tol=st.floats(0.01, 0.3),
)
def test_every_shaper_sits_on_the_damped_period_at_any_damping(method, f, z, tol):
    """At heavy damping the damped period differs from the undamped one by 1 / sqrt(1 - z^2)
    (25 % at z = 0.6): each shaper's impulses are where the closed form puts them in damped
    periods, and its amplitudes are positive and sum to 1. (A survivor of ``scara bench
    mutation``: EI's half period computed as f / sqrt(1 - z^2) changes the belts' z = 0.02 case
    by 0.04 %, which no residual check sees.)"""
    imp = design_shaper(method, f, z, ei_tolerance=tol)
    td = 1.0 / (f * math.sqrt(1.0 - z * z))
    expected = [c * td for c in GRID_PERIODS[method]]
    assert imp.times_s == pytest.approx(expected, rel=1e-12, abs=1e-15), (method, f, z, imp.times_s, expected)
    assert abs(sum(imp.amplitudes) - 1.0) < 1e-12 and min(imp.amplitudes) > 0, (method, f, z, imp)
    if method in ("zv", "zvd", "mzv", "ei2"):  # exact cancellation of the design mode, damped
        assert imp.residual(f, z) < 1e-9, (method, f, z, imp.residual(f, z))
