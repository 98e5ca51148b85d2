"""The robust kernel: its design (a linear programme over bands of modes) and the controller's
``kernel`` shaper that runs it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import config as ccfg
from controller.loop import plan_move
from controller.shaping import Impulses, InputShaped, design_shaper
from controller.trajectory import AxisLimits, plan_scurve
from sim_backend.physics.robots import ROBOT1
from tools.runners.standard import base_config
from tools.studies.kernel import Band, fit_mode_amplitudes, residual_ratio, robust_kernel

#: Robot1's two modes at the test station (docs/shaping.md), +-20 %.
BANDS = [Band(0.8 * 17.5, 1.2 * 17.5, 0.036, 2.3), Band(0.8 * 31.4, 1.2 * 31.4, 0.06, 7.5)]


def _worst(times, amps, band: Band, points: int = 201) -> float:
    """The band's worst weighted residual on a grid finer than the design's (its 1/f weight too)."""
    t, a = np.asarray(times), np.asarray(amps)
    centre = 0.5 * (band.lo_hz + band.hi_hz)
    return max(
        band.weight * centre / f * residual_ratio(t, a, f, band.zeta)
        for f in np.linspace(band.lo_hz, band.hi_hz, points)
    )


@pytest.mark.parametrize("duration_s", [0.09, 0.11])
def test_kernel_is_a_convex_combination_within_its_bound(duration_s):
    k = robust_kernel(BANDS, duration_s)
    assert k.times_s[0] == 0.0 and all(b > a for a, b in zip(k.times_s, k.times_s[1:], strict=False))
    assert k.duration_s <= duration_s + 1e-12
    assert min(k.amplitudes) >= 0 and sum(k.amplitudes) == pytest.approx(1.0, abs=1e-12)
    # the bound the programme reports holds between its grid points too (within 2 %)
    for band, bound in zip(BANDS, k.band_residual_mm, strict=True):
        assert _worst(k.times_s, k.amplitudes, band) <= 1.02 * bound + 1e-6


def test_kernel_beats_the_two_mode_shapers_of_its_length():
    """The programme's optimum is no worse than any feasible point: ZVD+ZVD and EI+EI at the band
    centres are kernels of the same length (computed by the closed forms of controller.shaping)."""
    for method in ("zvd+zvd", "ei+ei"):
        imp = design_shaper(method, 17.5, 0.036, 31.4, 0.06)
        k = robust_kernel(BANDS, imp.duration_s)
        theirs = sum(_worst(imp.times_s, imp.amplitudes, b) for b in BANDS)
        ours = sum(_worst(k.times_s, k.amplitudes, b) for b in BANDS)
        assert ours < 0.9 * theirs, (method, ours, theirs)


def test_longer_kernels_are_quieter():
    bounds = [sum(robust_kernel(BANDS, d).band_residual_mm) for d in (0.08, 0.10, 0.12)]
    assert bounds[0] > bounds[1] > bounds[2]


def test_mode_amplitudes_are_recovered_from_a_record():
    rng = np.random.default_rng()
    seed = int(rng.integers(2**31))
    rng = np.random.default_rng(seed)
    t = np.arange(1500) * 1e-3
    a1, a2, p1, p2 = rng.uniform(0.5, 5), rng.uniform(0.5, 5), rng.uniform(0, 6.3), rng.uniform(0, 6.3)
    modes = [(17.5, 0.036), (31.4, 0.06)]
    y = 0.01
    for (f, z), a, p in zip(modes, (a1, a2), (p1, p2), strict=True):
        w = 2 * math.pi * f
        y = y + a * np.exp(-z * w * t) * np.cos(w * math.sqrt(1 - z * z) * t + p)
    got = fit_mode_amplitudes(y, 1e-3, modes)
    assert got == pytest.approx((a1, a2), rel=1e-9), seed


def _kernel_config(times, amps):
    d = ccfg.apply_preset(base_config(ROBOT1), "original")
    d["shaper"] = {"method": "kernel", "kernel_times_s": list(times), "kernel_amplitudes": list(amps)}
    return ccfg.from_dict(d)


def test_kernel_config_round_trips_and_plans_the_kernel():
    k = robust_kernel(BANDS, 0.1)
    cfg = _kernel_config(k.times_s, k.amplitudes)
    assert ccfg.loads(ccfg.dumps(cfg)) == cfg
    moves = plan_move(cfg, [0.0, 18.0], (157.0, 61.0))
    assert all(isinstance(m, InputShaped) for m in moves)
    assert moves[0].impulses.times_s == k.times_s
    assert sum(moves[0].impulses.amplitudes) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize(
    ("times", "amps", "match"),
    [
        ((), (), "of the same length"),
        ((0.0, 0.01), (1.0,), "of the same length"),
        ((0.001, 0.01), (0.5, 0.5), "start at 0"),
        ((0.0, 0.01, 0.01), (0.4, 0.3, 0.3), "strictly increasing"),
        ((0.0, 0.01), (0.5, 0.49), "sum to 1"),
        ((0.0, 0.01), (1.2, -0.2), "kernel_amplitudes"),  # negative: out of the key's range
    ],
)
def test_config_refuses_a_kernel_that_is_not_a_convex_combination(times, amps, match):
    with pytest.raises(ccfg.ConfigError, match=match):
        _kernel_config(times, amps)


_KERNELS: dict = {}


@settings(max_examples=30, deadline=None)
@given(
    d=st.floats(0.1, 300.0),
    v=st.floats(10.0, 400.0),
    a=st.floats(100.0, 4e4),
    j=st.floats(1e3, 4e7),
    duration=st.sampled_from([0.08, 0.12]),
)
def test_kernel_shaped_moves_land_exactly_and_keep_limits(d, v, a, j, duration):
    if duration not in _KERNELS:
        _KERNELS[duration] = robust_kernel(BANDS, duration)
    k = _KERNELS[duration]
    prof = plan_scurve(0.0, d, AxisLimits(v, a, j))
    m = InputShaped(prof, 1e-3, Impulses(k.times_s, k.amplitudes))
    assert m.sample(m.ticks) == (d, 0.0, 0.0)
    for i in range(0, m.ticks + 1, max(1, m.ticks // 200)):
        _, vel, acc = m.sample(i)
        assert abs(vel) <= v * (1 + 1e-9) and abs(acc) <= a * (1 + 1e-9)


def test_signed_kernel_keeps_its_running_sum_and_is_no_worse():
    """Negative lobes allowed (the running sum within [0, 1]): the non-negative kernel is one of
    its feasible points, so the signed optimum's bound is no larger."""
    signed = robust_kernel(BANDS, 0.09, signed=True)
    plain = robust_kernel(BANDS, 0.09)
    run = np.cumsum(signed.amplitudes)
    assert run.min() >= -1e-9 and run.max() <= 1 + 1e-9 and run[-1] == pytest.approx(1.0, abs=1e-12)
    assert min(signed.amplitudes) < 0  # it does use them
    assert sum(signed.band_residual_mm) <= sum(plain.band_residual_mm) + 1e-9
