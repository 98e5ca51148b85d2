"""The controller's recent commands (``CommandRing``) against the list they replaced (issue 18).

Before, every tick appended ``(tick, list(command))`` to a list, trimmed it to the last
``stale_limit_ticks + 1`` and scanned it for the command of a late sample's tick; the ring keeps
the same entries in fixed slots.  Fresh draws every run, the seed in every message.
"""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from controller_fixture import example_config

from controller.loop import AxisFeedback, CommandRing, LoopInputs, Request, new_state, step

SEED = secrets.randbits(32)


def _old_command_at(recent: list[tuple[int, list[float]]], tick: int) -> list[float]:
    """The former ``loop._command_at``, over the former list."""
    found = recent[0][1]
    for t, command in recent:
        if t > tick:
            break
        found = command
    return found


@pytest.mark.parametrize("size", [1, 2, 4, 7])
def test_the_ring_answers_as_the_trimmed_list_did(size: int) -> None:
    rng = np.random.default_rng([SEED, size])
    ring = CommandRing(size, 2)
    old: list[tuple[int, list[float]]] = []
    tick = int(rng.integers(0, 1000))
    for n in range(3 * size + 20):
        tick += int(rng.integers(0, 4))  # a runner may skip ticks (or repeat one)
        command = [float(v) for v in rng.normal(size=2)]
        ring.record(tick, command)
        old.append((tick, list(command)))
        del old[:-size]
        command[0] = float("nan")  # the ring copied it
        assert len(ring) == len(old), f"seed {SEED}"
        for back in range(len(old)):
            assert ring.latest(back) == old[-1 - back][1], f"seed {SEED}, record {n}, back {back}"
        for query in range(old[0][0] - 2, tick + 3):
            assert ring.at(query) == _old_command_at(old, query), f"seed {SEED}, record {n}, tick {query}"
    with pytest.raises(IndexError):
        ring.latest(size)


def test_the_ring_reuses_its_slots() -> None:
    ring = CommandRing(3, 2)
    seen = set()
    for tick in range(100):
        ring.record(tick, [float(tick), -float(tick)])
        seen.add(id(ring.latest()))
    assert len(seen) == 3


def test_each_step_records_its_command_with_its_tick() -> None:
    cfg = example_config("original")
    state = new_state(cfg)
    rng = np.random.default_rng(SEED)
    pos = [float(v) for v in rng.uniform(-0.1, 0.1, size=2)]
    commands = []
    for tick in range(3 * cfg.stale_limit_ticks + 5):
        fb = tuple(AxisFeedback(p, tick, True, False) for p in pos)
        out = step(state, LoopInputs(tick, fb, request=Request.ENABLE if tick == 0 else None))
        commands.append(list(out.command_rad))
        assert state.recent_commands.latest() == out.command_rad, f"seed {SEED}, tick {tick}"
    kept = min(len(commands), cfg.stale_limit_ticks + 1)
    assert len(state.recent_commands) == kept
    for back in range(kept):
        assert state.recent_commands.latest(back) == commands[-1 - back], f"seed {SEED}"


@pytest.mark.parametrize("new_size", [1, 3, 5, 9])
def test_a_new_size_keeps_the_latest_records_in_order(new_size: int) -> None:
    rng = np.random.default_rng([SEED, new_size, 1])
    ring = CommandRing(5, 2)
    records = [(tick, [float(v) for v in rng.normal(size=2)]) for tick in range(int(rng.integers(1, 12)))]
    for tick, command in records:
        ring.record(tick, command)
    kept = records[-min(len(records), 5, new_size) :]
    other = ring.resized(new_size)
    assert (other is ring) == (new_size == 5)
    assert len(other) == len(kept), f"seed {SEED}"
    for back in range(len(kept)):
        assert other.latest(back) == kept[-1 - back][1], f"seed {SEED}, back {back}"
