"""One control cycle, shared by every runner: feedback -> inputs -> step -> commands."""

from __future__ import annotations

from controller.loop import AxisFeedback, LoopInputs, Request
from hal.interface import Feedback


def loop_inputs(
    tick: int, fb: Feedback, request: Request | None = None, targets: tuple[float, ...] | None = None
) -> LoopInputs:
    """The controller's inputs for one tick from the link's feedback (HAL -> controller)."""
    return LoopInputs(
        tick=tick,
        axes=tuple(AxisFeedback(a.position_rad, a.sample_tick, a.enabled, a.fault) for a in fb.axes),
        link_fault=fb.link_fault_detail or (fb.link_fault.name if fb.link_fault else ""),
        request=request,
        move_targets_rad=targets,
    )
