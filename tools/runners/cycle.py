"""One control cycle, shared by every runner: feedback -> inputs -> step -> commands.

The lock-step runner, the real-time runner and the benchmarks all run this one function, so a
runner differs from another only in who owns the clock.  Faults of the link (its flags) and of
the runner (``Fault.TIMING``) enter the controller through ``LoopInputs``; nothing here writes
into the controller's state except through ``controller.loop.step``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controller.faults import Fault
from controller.loop import AxisFeedback, ControllerState, LoopInputs, LoopOutputs, Request, step
from hal.interface import CommandMode, DriveLink, Feedback


def loop_inputs(
    tick: int,
    fb: Feedback,
    request: Request | None = None,
    targets: tuple[float, ...] | None = None,
    runner_fault: Fault = Fault.NONE,
    runner_fault_detail: str = "",
) -> LoopInputs:
    """The controller's inputs for one tick from the link's feedback (HAL -> controller)."""
    return LoopInputs(
        tick=tick,
        axes=tuple(
            AxisFeedback(a.position_rad, a.sample_tick, a.enabled, a.fault, a.fault_detail) for a in fb.axes
        ),
        link_fault=fb.link_fault,
        link_fault_detail=fb.link_fault_detail,
        request=request,
        move_targets_rad=targets,
        runner_fault=runner_fault,
        runner_fault_detail=runner_fault_detail,
    )


def commands(link: DriveLink, out: LoopOutputs) -> list[float]:
    """What the link is sent: torques (N m) or position setpoints (motor rad), by its mode."""
    return out.torque_nm if link.command_mode is CommandMode.TORQUE else out.command_rad


@dataclass
class StageTimes:
    """Nanosecond stamps of one cycle's stages (the real-time runner's statistics)."""

    read_ns: int = 0
    step_ns: int = 0
    write_ns: int = 0
    sync_ns: int = 0


def run_cycle(
    link: DriveLink,
    state: ControllerState,
    tick: int,
    request: Request | None = None,
    targets: tuple[float, ...] | None = None,
    runner_fault: Fault = Fault.NONE,
    runner_fault_detail: str = "",
    clock: Callable[[], int] | None = None,
    times: StageTimes | None = None,
) -> tuple[Feedback, LoopOutputs]:
    """Read the link, step the controller, write the commands and close the cycle.

    A RESET request also resets the link (the drives' latched faults) before the step sees it.
    With ``clock`` and ``times`` the duration of each stage is stored in ``times``.
    """
    t0 = clock() if clock is not None else 0
    fb = link.read(tick)
    t1 = clock() if clock is not None else 0
    if request is Request.RESET:
        link.reset()
    out = step(state, loop_inputs(tick, fb, request, targets, runner_fault, runner_fault_detail))
    t2 = clock() if clock is not None else 0
    link.write(commands(link, out), out.drive_enable, out.quick_stop)
    t3 = clock() if clock is not None else 0
    link.sync()
    if clock is not None and times is not None:
        t4 = clock()
        times.read_ns, times.step_ns, times.write_ns, times.sync_ns = t1 - t0, t2 - t1, t3 - t2, t4 - t3
    return fb, out
