"""The control step's position limit (both axes, both ends, just inside and outside); shaper dispatch.

An enabled axis whose measured position leaves ``[min_rad - margin, max_rad + margin]`` (margin:
the following-error limit in rad) latches ``Fault.POSITION_LIMIT`` naming the axis; just inside it
does not. The axis is enabled holding the limit itself, so the following error stays under its
own limit just inside.
"""

from __future__ import annotations

import pytest
from controller_fixture import base_dict, example_config, shaped_config

from controller import config as ccfg
from controller.faults import Fault
from controller.loop import (
    AxisFeedback,
    LoopInputs,
    Mode,
    Request,
    enable_timeout_ticks,
    move_limits,
    new_state,
    plan_move,
    step,
)
from controller.shaping import AccelerationSmoother, InputShaped, Unshaped
from controller.table import TableMove
from controller.trajectory import AxisLimits

CFG = example_config("original")
EPS_RAD = 1e-6


def _feedback(pos: tuple[float, float], tick: int) -> tuple[AxisFeedback, ...]:
    return tuple(AxisFeedback(p, tick, True, False) for p in pos)


@pytest.mark.parametrize("outside", [False, True], ids=["just-inside", "just-outside"])
@pytest.mark.parametrize("end", ["min_rad", "max_rad"])
@pytest.mark.parametrize("axis", [0, 1], ids=["T", "R"])
def test_position_limit_bound(axis: int, end: str, outside: bool) -> None:
    hold = [0.5 * (a.min_rad + a.max_rad) for a in CFG.axes]
    a = CFG.axes[axis]
    hold[axis] = getattr(a, end)
    s = new_state(CFG)
    step(s, LoopInputs(0, _feedback((hold[0], hold[1]), 0), request=Request.ENABLE))
    step(s, LoopInputs(1, _feedback((hold[0], hold[1]), 1)))
    assert s.mode is Mode.IDLE and not s.latch.active
    margin = a.following_error_limit_counts / a.counts_per_rad
    sign = -1.0 if end == "min_rad" else 1.0
    pos = list(hold)
    pos[axis] = hold[axis] + sign * (margin + (EPS_RAD if outside else -EPS_RAD))
    step(s, LoopInputs(2, _feedback((pos[0], pos[1]), 2)))
    why = f"axis {a.name} {end} {'outside' if outside else 'inside'}: {s.latch.first}"
    assert bool(s.latch.flags & Fault.POSITION_LIMIT) == outside, why
    if outside:
        assert s.mode is Mode.FAULT, why
        record = s.latch.first
        assert record is not None and record.axis == a.name
        assert s.latch.first.fault in (Fault.POSITION_LIMIT, Fault.FOLLOWING_ERROR), why
    else:
        assert not s.latch.active and s.mode is Mode.IDLE, why


@pytest.mark.parametrize("method", [m for m in ccfg.SHAPER_CHOICES if m != "none"])
def test_every_shaper_method_plans_its_own_kind_of_move(method: str) -> None:
    moves = plan_move(shaped_config(method), [0.0, 20.0], (1.0, 30.0))
    want = Unshaped if method == "jerk" else TableMove if method == "table" else InputShaped
    assert len(moves) == 2 and all(type(m) is want for m in moves), (method, moves)


@pytest.mark.parametrize("fresh", [False, True], ids=["literal", "parsed"])
@pytest.mark.parametrize("preset", ["original", "smoother", "pid_tuning", "smoother_pid"])
def test_without_a_shaper_the_smoother_alone_decides_the_kind_of_move(preset: str, fresh: bool) -> None:
    """Shaper "none": a smoothed move exactly when [smoother] is enabled. The method's text is
    the literal or a fresh string, as a parsed file gives it (equal, not the same object), so
    the dispatch must compare it by value."""
    d = ccfg.apply_preset(base_dict(), preset)
    d.setdefault("shaper", {})["method"] = "".join(["no", "ne"]) if fresh else "none"
    cfg = ccfg.from_dict(d)
    assert (cfg.shaper.method is "none") is not fresh  # noqa: F632 (the identity is the point)
    moves = plan_move(cfg, [0.0, 20.0], (1.0, 30.0))
    want = AccelerationSmoother if cfg.smoother.enabled else Unshaped
    assert len(moves) == 2 and all(type(m) is want for m in moves), (preset, cfg.smoother, moves)


@pytest.mark.parametrize("method", ccfg.SHAPER_CHOICES)
def test_every_planned_move_ends_exactly_on_target_and_stays(method: str) -> None:
    targets = (25.2345678901, 71.987654321)
    for move in plan_move(shaped_config(method), [0.1, 20.3], targets):
        assert move.ticks > 300  # past CPython's small-int cache: the tick count is compared, not identity
        for k in (move.ticks, move.ticks + 1, move.ticks + 7, move.ticks + 1000):
            assert move.sample(k) == (move.target, 0.0, 0.0), (method, k)
        assert move.sample(move.ticks - 1) != (move.target, 0.0, 0.0)
    assert {m.target for m in plan_move(shaped_config(method), [0.1, 20.3], targets)} == set(targets)


#: docs/controller.md: the drives have 0.5 s to report Operation Enabled after ENABLE
DOC_ENABLE_TIMEOUT_S = 0.5


@pytest.mark.parametrize("period_s", [1e-3, 2e-3, 4e-3, 5e-3, 1e-2, 0.1, 3e-3, 7e-4, 1.3e-3, 1e-5])
def test_the_enable_timeout_is_the_fewest_ticks_that_cover_it(period_s: float) -> None:
    """Exact divisors of 0.5 s (1, 2, 4, 5, 10, 100 ms) give exactly 0.5 s, not a tick less;
    others round up."""
    n = enable_timeout_ticks(period_s)
    why = f"period {period_s}: {n} ticks"
    assert n * period_s >= DOC_ENABLE_TIMEOUT_S * (1 - 1e-12), why
    assert (n - 1) * period_s < DOC_ENABLE_TIMEOUT_S * (1 - 1e-12), why
    if abs(DOC_ENABLE_TIMEOUT_S / period_s - round(DOC_ENABLE_TIMEOUT_S / period_s)) < 1e-9:
        assert n == round(DOC_ENABLE_TIMEOUT_S / period_s), why


@pytest.mark.parametrize("method", ccfg.SHAPER_CHOICES)
def test_only_the_jerk_shaper_changes_the_limits_a_move_is_planned_with(method: str) -> None:
    cfg = shaped_config(method)
    got = move_limits(cfg, (1.0, 30.0))
    axis = [AxisLimits(a.v_max, a.a_max, a.j_max) for a in cfg.axes]
    if method == "jerk":
        f1 = cfg.shaper.modes_at(30.0)[0]
        assert all(g.j_max < a.j_max for g, a in zip(got, axis, strict=True)), (got, axis)
        for g in got:  # the jerk phase a whole number of the destination mode's periods
            periods = g.a_max / g.j_max * f1
            assert periods == pytest.approx(round(periods), abs=1e-9) and round(periods) >= 1, (g, f1)
    else:
        assert got == axis, (method, got, axis)


@pytest.mark.parametrize("method", ["none", "zvd", "jerk"])
def test_a_move_completes_on_its_last_tick_and_not_one_later(method: str) -> None:
    """With perfect tracking, MOVING until tick start + move_ticks - 1; on tick start + move_ticks
    the move is complete, the arm IDLE holding the target."""
    cfg = shaped_config(method)
    s = new_state(cfg)
    pos = (0.0, 20.0)
    step(s, LoopInputs(0, _feedback(pos, 0), request=Request.ENABLE))
    step(s, LoopInputs(1, _feedback(pos, 1)))
    out = step(s, LoopInputs(2, _feedback(pos, 2), request=Request.MOVE, move_targets_rad=(1.0, 30.0)))
    start, ticks = s.move_start_tick, s.move_ticks
    tick = 3
    while tick < start + ticks:
        out = step(s, LoopInputs(tick, _feedback((out.command_rad[0], out.command_rad[1]), tick)))
        assert s.mode is Mode.MOVING and not out.move_complete, (method, tick, start, ticks)
        tick += 1
    out = step(s, LoopInputs(tick, _feedback((out.command_rad[0], out.command_rad[1]), tick)))
    assert out.move_complete and s.mode is Mode.IDLE, (method, tick, start, ticks, s.mode)
    assert list(out.command_rad) == [1.0, 30.0], out.command_rad
