"""Settling and amplitude on signals whose answer is known in closed form."""

import math

import numpy as np

from sim_backend.analysis.metrics import residual


def test_decaying_sine_settling_time():
    dt = 1e-3
    zeta_w, f, a0, thr = 5.0, 20.0, 0.5, 0.12
    t = np.arange(0, 2.0, dt)
    y = a0 * np.exp(-zeta_w * t) * np.cos(2 * math.pi * f * t)
    r = residual(y, dt, thr)
    # envelope crosses thr at ln(a0/thr)/zeta_w; the last excursion above it is within a period
    t_env = math.log(a0 / thr) / zeta_w
    assert t_env - 1 / f <= r.settling_s <= t_env + dt
    assert r.settled
    assert abs(r.amplitude_mm - (y.max() - y.min())) < 1e-12


def test_never_above_threshold_and_not_settled():
    assert residual(np.full(10, 0.05), 1e-3, 0.12).settling_s == 0.0
    r = residual(np.full(10, 0.5), 1e-3, 0.12)
    assert not r.settled and r.settling_s == 10e-3
