"""A move that starts late in the controller's life, retargeted and stopped through the loop: the
tick counts are offsets from the move's (and the stop's) own first tick, and a stop longer than
CPython's small-int cache (256 ticks) ends. Fast versions of test_retarget's and test_stop's
properties for the mutation runner (survivors of controller/loop.py, docs/benchmarks.md); fresh
draws every run, the seed in every message (``SEED=<n>`` replays one)."""

from __future__ import annotations

import os
import secrets

import numpy as np
from controller_fixture import base_dict
from test_stop import CONFIGS, _enabled, _ratios, _until_move_complete

from controller import config as ccfg
from controller.loop import Mode, Request

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
SLACK = 1e-6


def _idle(arm, ticks: int) -> None:
    for _ in range(ticks):
        arm.step()
    assert arm.state.mode is Mode.IDLE


def test_a_late_retarget_continues_from_where_the_move_is() -> None:
    rng = np.random.default_rng(SEED)
    cfg = CONFIGS["unshaped"]
    arm = _enabled(cfg, (0.0, 10.0))
    idle = int(rng.integers(300, 3000))
    _idle(arm, idle)
    arm.step(Request.MOVE, (120.0, 70.0))
    k = int(rng.integers(50, arm.state.move_ticks - 50))
    for _ in range(k):
        arm.step()
    first = arm.tick
    target = (float(rng.uniform(-100, 100)), float(rng.uniform(15, 80)))
    out = arm.step(Request.MOVE, target)
    why = f"seed {SEED}: retarget at tick {k} of the move, started at {arm.state.move_start_tick}"
    assert out.refused == "", (why, out.refused)
    out = _until_move_complete(arm, out)
    assert out.move_complete and arm.state.mode is Mode.IDLE, why
    cmd = np.array(arm.commands)
    assert np.allclose(cmd[-1], target, atol=1e-9, rtol=0), (why, cmd[-1])
    v, a, j = _ratios(cmd[first - 5 :], cfg)
    assert v <= 1 + SLACK and a <= 1 + SLACK and j <= 1 + SLACK, f"{why}: ratios v {v} a {a} j {j}"
    # ... and it leaves the old path at once: a twin arm that was not retargeted
    twin = _enabled(cfg, (0.0, 10.0))
    _idle(twin, idle)
    twin.step(Request.MOVE, (120.0, 70.0))
    for _ in range(k + 5):
        twin.step()
    old = np.array(twin.commands)
    apart = np.flatnonzero(np.abs(cmd[: len(old)] - old).max(axis=1) > 0)
    assert apart.size and apart[0] <= first + 2, f"{why}: the paths part at {apart[:1]}, asked at {first}"


def test_a_long_late_stop_ends_at_rest() -> None:
    rng = np.random.default_rng(SEED)
    raw = ccfg.apply_preset(base_dict(), "original")
    for axis in raw["axis"].values():
        axis["a_max"] = 400.0  # a stop from 200 rad/s takes 0.5 s: 500 ticks
    cfg = ccfg.from_dict(raw)
    arm = _enabled(cfg, (-150.0, 10.0))
    _idle(arm, int(rng.integers(300, 3000)))
    arm.step(Request.MOVE, (150.0, 80.0))
    for _ in range(int(0.5 * arm.state.move_ticks)):
        arm.step()
    out = arm.step(Request.QUICK_STOP)
    ticks = 0  # the stop is planned while it runs (StopRun): its length is known at its end
    while not out.stop_complete and ticks < 20000:
        out = arm.step()
        ticks += 1
    why = f"seed {SEED}: a stop of {ticks} ticks"
    assert ticks > 300, why  # past the small-int cache
    assert out.stop_complete and arm.state.mode is Mode.IDLE, why
    held = len(arm.commands)
    _idle(arm, 20)
    cmd = np.array(arm.commands[held - 1 :])
    assert np.all(np.diff(cmd, axis=0) == 0), why  # held at rest
