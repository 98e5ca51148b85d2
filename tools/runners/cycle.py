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
from controller.loop import AxisFeedback, ControllerState, LoopInputs, LoopOutputs, Mode, Request, step
from hal.interface import CommandMode, DriveLink, Feedback

#: Enum members looked up once (a member lookup on an Enum class costs about 0.15 us in Python
#: 3.11, and every cycle made two).
_RESET = Request.RESET
_TORQUE = CommandMode.TORQUE
#: ``_new(AxisFeedback, fields)`` builds the named tuple as its own ``__new__`` does
#: (``tuple.__new__`` of every field, in order) without that Python-level call: about 0.25 us
#: against 0.5 in Python 3.11, and a cycle builds three.
_new = tuple.__new__


def loop_inputs(
    tick: int,
    fb: Feedback,
    request: Request | None = None,
    targets: tuple[float, ...] | None = None,
    runner_fault: Fault = Fault.NONE,
    runner_fault_detail: str = "",
) -> LoopInputs:
    """The controller's inputs for one tick from the link's feedback (HAL -> controller)."""
    axes = tuple(
        [
            _new(AxisFeedback, (a.position_rad, a.sample_tick, a.enabled, a.fault, a.fault_detail))
            for a in fb.axes
        ]
    )
    return _new(
        LoopInputs,
        (
            tick,
            axes,
            fb.link_fault,
            fb.link_fault_detail,
            request,
            targets,
            runner_fault,
            runner_fault_detail,
        ),
    )


def commands(link: DriveLink, out: LoopOutputs) -> list[float]:
    """What the link is sent: torques (N m) or position setpoints (motor rad), by its mode."""
    return out.torque_nm if link.command_mode is _TORQUE else out.command_rad


def hand_over_profile(
    link: DriveLink, state: ControllerState, tick: int, request: Request | None, out: LoopOutputs
) -> None:
    """A link whose drives generate the move (``profile_moves``): a move the controller has just
    accepted from rest goes to the drives as its target and limits, once; when the controller's
    command leaves that plain move (completed, a stop, a retarget, a fault) the drives are told
    to follow the cyclic commands again.  The controller still plans the move at the link's
    cycle: its command is what the following error and the stops are checked against."""
    started = request is Request.MOVE and not out.refused and state.move_start_tick == tick
    if state.mode is Mode.MOVING and started:
        limits = [(x.v_max, x.a_max, x.j_max) for x in state.move_limits]
        link.profile_move([m.target for m in state.moves], limits)
    elif state.mode is not Mode.MOVING or request is Request.MOVE:
        link.profile_abort()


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
    if request is _RESET:
        link.reset()
    out = step(state, loop_inputs(tick, fb, request, targets, runner_fault, runner_fault_detail))
    t2 = clock() if clock is not None else 0
    link.write(commands(link, out), out.drive_enable, out.quick_stop)
    if link.profile_moves:
        hand_over_profile(link, state, tick, request, out)
    t3 = clock() if clock is not None else 0
    link.sync()
    if clock is not None and times is not None:
        t4 = clock()
        times.read_ns, times.step_ns, times.write_ns, times.sync_ns = t1 - t0, t2 - t1, t3 - t2, t4 - t3
    return fb, out
