"""The HAL's contract: the abstract link, its stats and scales, and the simulated link's bookkeeping."""

from __future__ import annotations

import pytest

from hal.interface import AxisScale, DriveLink, Feedback, LinkStats
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOT1

ABSTRACT = ("open", "close", "read", "write", "sync")


class _Complete(DriveLink):
    def open(self) -> None: ...

    def close(self) -> None: ...

    def read(self, tick: int) -> Feedback:
        return Feedback(tick=tick, axes=())

    def write(self, commands: list[float], enable: bool, quick_stop: bool) -> None: ...

    def sync(self) -> None: ...


@pytest.mark.parametrize("missing", ABSTRACT)
def test_a_link_must_implement_every_abstract_method(missing: str) -> None:
    body = {name: getattr(_Complete, name) for name in ABSTRACT if name != missing}
    partial = type(f"Without_{missing}", (DriveLink,), body)
    with pytest.raises(TypeError, match=missing):
        partial()
    link = _Complete()
    assert link.stats() == LinkStats() and link.max_rate_hz() == float("inf")
    with link as opened:
        assert opened is link


def test_stats_and_scale_defaults() -> None:
    s = LinkStats()
    assert (s.frames_sent, s.frames_received, s.retries, s.errors, s.worst_round_trip_s) == (0, 0, 0, 0, 0.0)
    assert s.as_dict() == {
        "frames_sent": 0,
        "frames_received": 0,
        "retries": 0,
        "errors": 0,
        "worst_round_trip_ms": 0.0,
    }
    assert AxisScale(636.6).torque_units_per_nm == 1.0
    assert AxisScale(500.0).to_rad(1000) == 2.0


@pytest.mark.parametrize("cycles", [1, 3, 7])
def test_sim_link_starts_disabled_and_counts_every_frame(cycles: int) -> None:
    link = SimLink(Plant(ROBOT1))
    first = link.read(0)
    assert all(not a.enabled and not a.fault for a in first.axes)
    assert link.stats().frames_received == 1 and link.stats().frames_sent == 0
    for tick in range(1, cycles + 1):
        link.write([0.0, 0.0], True, False)
        link.sync()
        fb = link.read(tick)
        assert all(a.enabled and a.sample_tick == tick for a in fb.axes)
    s = link.stats()
    assert (s.frames_sent, s.frames_received) == (cycles, cycles + 1)
    link.write([0.0, 0.0], True, True)  # quick stop: the drives leave their enabled state
    assert all(not a.enabled for a in link.read(cycles + 1).axes)


@pytest.mark.parametrize("period_s", [0.0, -0.001])
def test_can_link_config_refuses_a_period_that_is_not_positive(period_s: float) -> None:
    from hal.can.link import CanLinkConfig

    with pytest.raises(ValueError, match="period_s must be > 0"):
        CanLinkConfig(channel="x", counts_per_rad=(636.6, 636.6), period_s=period_s)


@pytest.mark.parametrize("torque", [float("nan"), float("inf"), float("-inf")])
def test_can_non_finite_torque_is_no_torque(torque: float) -> None:
    from types import SimpleNamespace

    from hal.can.link import CanOpenLink

    axis = SimpleNamespace(scale=AxisScale(636.6, 1000.0 / 3.2))
    assert CanOpenLink._torque_units(axis, torque) == 0  # type: ignore[arg-type]
    assert CanOpenLink._torque_units(axis, 1e9) == 32767  # type: ignore[arg-type]
    assert CanOpenLink._torque_units(axis, -1e9) == -32768  # type: ignore[arg-type]


@pytest.mark.parametrize("frozen", [0, 1])
def test_sim_link_freezes_one_encoder_and_keeps_reading_the_other(frozen: int) -> None:
    link = SimLink(Plant(ROBOT1))
    link.write([0.0, 0.0], True, False)
    first = link.read(0)
    link.freeze_encoder[frozen] = True
    for tick in range(1, 30):
        link.write([0.05, 0.05], True, False)
        link.sync()
        fb = link.read(tick)
        assert len(fb.axes) == 2
        assert fb.axes[frozen] == first.axes[frozen]  # the last sample, repeated
        assert fb.axes[1 - frozen].sample_tick == tick  # the other axis stays fresh
    assert fb.axes[1 - frozen].counts != first.axes[1 - frozen].counts
