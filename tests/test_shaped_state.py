"""The shaped command's two views agree: the continuous state (the stop planner's path) at
t = k period is the tick sample, for input-shaped moves; and every shaper's move is at rest at
its start before its first tick. Survivors of controller/shaping.py (docs/benchmarks.md); fresh
targets every run (``SEED=<n>`` replays one)."""

from __future__ import annotations

import os
import secrets

import numpy as np
import pytest
from controller_fixture import example_config, shaped_config

from controller.loop import plan_move
from controller.shaping import InputShaped

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
CONFIGS = {
    "zvd+zv": shaped_config("zvd+zv"),
    "zv": shaped_config("zv"),
    "smoother": example_config("smoother"),
    "original": example_config("original"),
}


def _moves(name: str):
    rng = np.random.default_rng([SEED, len(name)])
    start = [float(rng.uniform(-100, 100)), float(rng.uniform(15, 80))]
    target = [float(rng.uniform(-100, 100)), float(rng.uniform(15, 80))]
    return start, plan_move(CONFIGS[name], start, target)


@pytest.mark.parametrize("name", ["zvd+zv", "zv"])
def test_the_continuous_state_is_the_tick_sample(name: str) -> None:
    _, moves = _moves(name)
    period = CONFIGS[name].period_s
    for m in moves:
        assert isinstance(m, InputShaped)
        for k in range(0, m.ticks, 7):
            x, v, a, _ = m.state(k * period)
            assert (x, v, a) == pytest.approx(m.sample(k), rel=1e-12, abs=1e-12), f"seed {SEED} {name} k {k}"


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_a_move_is_at_rest_at_its_start_before_its_first_tick(name: str) -> None:
    start, moves = _moves(name)
    for axis, m in enumerate(moves):
        for k in (-3, -1, 0):
            x, v, a = m.sample(k)
            why = f"seed {SEED} {name} axis {axis} k {k}"
            assert x == pytest.approx(start[axis], rel=1e-12) and v == 0.0 and a == 0.0, why
