"""The fault flags and the latch, as properties over every flag.

``controller.faults.Fault`` and ``hal.interface.LinkFault``: each cause is its own single bit (a
cause that is 0, or shares a bit with another, would vanish in the latch's OR or be mistaken for
the other), and the latch keeps the first cause of any sequence and every flag raised after it.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.faults import Fault, FaultLatch, FaultRecord
from hal.interface import LinkFault

CAUSES = [f for f in Fault if f is not Fault.NONE]


@pytest.mark.parametrize("flags", [Fault, LinkFault], ids=["Fault", "LinkFault"])
def test_every_cause_is_its_own_single_bit(flags: type) -> None:
    members = list(flags.__members__.values())
    assert flags.NONE == 0 and type(flags.NONE.value) is int
    causes = [m for m in members if m.name != "NONE"]
    values = [int(m.value) for m in causes]
    assert all(
        type(m.value) is int and v > 0 and v & (v - 1) == 0 for m, v in zip(causes, values, strict=True)
    )
    assert len(set(values)) == len(values) == len(members) - 1  # no alias
    assert sorted(values) == [1 << k for k in range(len(values))]  # the documented bit layout


@given(st.lists(st.sampled_from(CAUSES), min_size=1, max_size=12), st.integers(0, 10**6))
def test_the_latch_keeps_the_first_cause_and_every_flag(seq: list[Fault], tick0: int) -> None:
    latch = FaultLatch()
    assert not latch.active and latch.first is None
    for k, f in enumerate(seq):
        latch.raise_(f, tick0 + k, axis="T" if k % 2 else None, detail=f"cause {k}", link_flags=k)
        assert latch.active
    want = Fault.NONE
    for f in seq:
        want |= f
    assert latch.flags == want
    assert latch.first == FaultRecord(seq[0], None, tick0, "cause 0", 0)
    latch.clear()
    assert not latch.active and latch.first is None and latch.flags == Fault.NONE


def test_a_cause_without_link_flags_records_none() -> None:
    latch = FaultLatch()
    latch.raise_(Fault.ESTOP, 3)
    assert latch.first == FaultRecord(Fault.ESTOP, None, 3, "", 0) and latch.first.link_flags == 0
    assert FaultRecord(Fault.TIMING, None, 1, "late").link_flags == 0


def test_describe_names_cause_axis_and_tick() -> None:
    r = FaultRecord(Fault.STALE_ENCODER, "R", 42, "no fresh sample for 4 ticks")
    assert r.describe() == "STALE_ENCODER on axis R at tick 42: no fresh sample for 4 ticks"
    assert FaultRecord(Fault.ESTOP, None, 7, "button").describe() == "ESTOP at tick 7: button"
