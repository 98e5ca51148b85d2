"""The control step: one function that advances the controller one period, encoders in, torques out.

``step(state, inputs)`` is pure in the sense that matters for firmware: it reads nothing but its
arguments (no clock, no I/O) and the same sequence of inputs gives the same sequence of outputs.
A runner owns the clock: ``tools`` runs it in lock-step with the simulator, or on the wall clock.

Modes: DISABLED -> (ENABLE) -> ENABLING -> (drives report enabled) -> IDLE <-> MOVING, and
MOVING -> (QUICK_STOP, STOP_CATEGORY1, or a fault whose reaction is a controlled stop) ->
STOPPING -> IDLE (quick stop: hold), DISABLED (category 1: torque off) or FAULT.  A controlled
stop decelerates along the move's planned path to rest (``controller.stop``).
Any fault latches (first cause kept).  The faults named in ``[faults] controlled_stop`` (of
``config.CONTROLLED_STOP_FAULTS``) raised while MOVING end the move in a controlled stop, then
FAULT; any other fault sends the controller to FAULT at once: torque zero, quick stop and
disable requested of the drives.  Only RESET leaves FAULT, to DISABLED; moving again needs a new
ENABLE.  Nothing moves without an explicit enable.

Fault detection bounds (ticks after the input that shows the cause):
  link fault, drive fault, drive dropped out of enabled, following error, position limit: 0
  (the same step); encoder not refreshed: ``stale_limit_ticks``; drive not enabling:
  ``ENABLE_TIMEOUT_S`` (in seconds, so the same on a 1 ms and a 10 ms loop).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum, IntFlag
from typing import NamedTuple

from controller.config import AxisConfig, ControllerConfig
from controller.faults import Fault, FaultLatch
from controller.pid import PidState, pid_step
from controller.pid import reset as pid_reset
from controller.retarget import Chained, plan_synchronized_from
from controller.shaping import (
    AccelerationSmoother,
    Impulses,
    InputShaped,
    ShapedMove,
    SmootherParams,
    Unshaped,
    design_shaper,
    jerk_time_limits,
    plan_smoothed,
)
from controller.stop import StopLimits, StopRun
from controller.table import plan_table
from controller.trajectory import AxisLimits, RawProfile, plan_synchronized

Derivatives = tuple[float, float, float, float]

#: How long the drives may take to report Operation Enabled after ENABLE (CiA 402 walk), s.
ENABLE_TIMEOUT_S = 0.5


def enable_timeout_ticks(period_s: float) -> int:
    """``ENABLE_TIMEOUT_S`` in loop ticks of ``period_s`` (rounded up)."""
    return math.ceil(ENABLE_TIMEOUT_S / period_s - 1e-9)


class Mode(Enum):
    DISABLED = "disabled"
    ENABLING = "enabling"
    IDLE = "idle"
    MOVING = "moving"
    STOPPING = "stopping"  # a controlled stop along the path (then hold, torque off or FAULT)
    FAULT = "fault"


#: The modes the step compares against every tick, looked up once: in Python 3.11 a member
#: lookup on an Enum class (``Mode.IDLE``) runs a descriptor in Python, about 0.15 us, and the
#: step and its fault checks made about ten a tick.
_DISABLED, _ENABLING, _IDLE, _MOVING, _STOPPING, _FAULT = (
    Mode.DISABLED,
    Mode.ENABLING,
    Mode.IDLE,
    Mode.MOVING,
    Mode.STOPPING,
    Mode.FAULT,
)
_ENABLED_MODES = (_IDLE, _MOVING, _STOPPING)
_SAFE_MODES = (_DISABLED, _FAULT)


class StopEnd(Enum):
    """What a controlled stop does at standstill."""

    HOLD = "hold"  # quick stop: hold position, IDLE
    TORQUE_OFF = "torque_off"  # stop category 1: torque off, DISABLED
    FAULT = "fault"  # a fault's controlled stop: torque off, FAULT


class Request(Enum):
    ENABLE = "enable"
    DISABLE = "disable"
    MOVE = "move"
    ESTOP = "estop"  # stop category 0: torque off at once (a fault)
    RESET = "reset"
    QUICK_STOP = "quick_stop"  # controlled stop along the path, then hold
    STOP_CATEGORY1 = "stop_category1"  # controlled stop along the path, then torque off


class AxisFeedback(NamedTuple):
    """One axis's encoder and drive status for one tick (immutable: a named tuple, the
    cheapest value Python builds, since a runner builds two every tick)."""

    position_rad: float  # motor shaft, from the encoder
    sample_tick: int  # the loop tick at which the encoder value was read
    drive_enabled: bool
    drive_fault: bool
    drive_fault_detail: str = ""  # what the drive says its fault is, if it says


class LoopInputs(NamedTuple):
    """Everything the step reads: encoders, the link's and the runner's own faults, a request.
    Immutable (a named tuple, built every tick).

    Faults from outside the controller enter here and only here: ``link_fault`` carries the
    link's flags as flags (any ``IntFlag``; the HAL's ``LinkFault``), ``runner_fault`` a fault of
    the runner that owns the clock (``Fault.TIMING``), each with a human description.  The
    step latches them like its own faults; no runner writes into the controller's state.
    """

    tick: int
    axes: tuple[AxisFeedback, ...]
    link_fault: IntFlag | int = 0  # non-zero: the link reports a fault (its flags)
    link_fault_detail: str = ""
    request: Request | None = None
    move_targets_rad: tuple[float, ...] | None = None
    runner_fault: Fault = Fault.NONE  # a fault of the runner (TIMING), latched like any other
    runner_fault_detail: str = ""


@dataclass
class LoopOutputs:
    torque_nm: list[float]
    drive_enable: bool
    quick_stop: bool
    command_rad: list[float]
    following_error_counts: list[float]
    pid_units: list[float]
    mode: Mode
    move_complete: bool = False  # True on the tick of commanded motion completion
    stop_complete: bool = False  # True on the tick a controlled stop's command reaches rest
    refused: str = ""  # why the request of this tick was refused


class CommandRing:
    """The commands of the last ``size`` ticks, each with its tick, in fixed slots written in
    turn (nothing allocated or trimmed per tick): a stale encoder sample's following error is
    checked against the command of the tick the sample was fresh at (``at``).  The lists it
    hands out are its slots, overwritten as the ring turns: read them before the next record."""

    __slots__ = ("_ticks", "_commands", "_next", "_count")

    def __init__(self, size: int, axes: int) -> None:
        self._ticks = [0] * size
        self._commands = [[0.0] * axes for _ in range(size)]
        self._next = 0  # the slot the next record goes into
        self._count = 0  # slots written so far, at most size

    def __len__(self) -> int:
        return self._count

    def record(self, tick: int, command: list[float]) -> None:
        """Keep ``command`` (copied into its slot) as the command of ``tick``."""
        i = self._next
        self._ticks[i] = tick
        self._commands[i][:] = command
        i += 1
        size = len(self._ticks)
        self._next = 0 if i == size else i
        if self._count < size:
            self._count += 1

    def resized(self, size: int) -> CommandRing:
        """This ring if it has ``size`` slots, else a new one with the latest records it holds
        (a configuration with another ``stale_limit_ticks``, as the trimmed list kept them)."""
        if size == len(self._ticks):
            return self
        out = CommandRing(size, len(self._commands[0]))
        for back in reversed(range(min(self._count, size))):
            slot = (self._next - 1 - back) % len(self._ticks)
            out.record(self._ticks[slot], self._commands[slot])
        return out

    def latest(self, back: int = 0) -> list[float]:
        """The command recorded ``back`` records before the last one."""
        if not 0 <= back < self._count:
            raise IndexError(f"{back} records back of {self._count}")
        return self._commands[(self._next - 1 - back) % len(self._ticks)]

    def at(self, tick: int) -> list[float]:
        """The command of ``tick`` (the latest recorded at or before it; the oldest kept if it is
        older than all of them: the staleness check faults such a sample)."""
        size = len(self._ticks)
        slot = (self._next - self._count) % size
        found = self._commands[slot]
        for _ in range(self._count):
            if self._ticks[slot] > tick:
                break
            found = self._commands[slot]
            slot = slot + 1 if slot + 1 < size else 0
        return found


class _Derived:
    """What ``step`` needs of a configuration that does not change per tick, computed once per
    configuration (the same arithmetic the step did per tick)."""

    __slots__ = ("cfg", "bounds", "feedforward", "no_feedforward", "enable_timeout", "servo")

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        # the position limits widened by the following-error margin
        self.bounds: list[tuple[float, float]] = []
        for a in cfg.axes:
            margin = a.following_error_limit_counts / a.counts_per_rad
            self.bounds.append((a.min_rad - margin, a.max_rad + margin))
        # an axis with neither feed-forward: _feedforward_nm is 0.0, in PID units 0.0 / torque_per_unit
        self.feedforward = [
            a.ff_inertia_kgm2 is not None or bool(a.ripple_ff_nm and a.ripple_period_counts) for a in cfg.axes
        ]
        self.no_feedforward = [0.0 / a.torque_per_unit for a in cfg.axes]
        self.enable_timeout = enable_timeout_ticks(cfg.period_s)
        # each axis's servo numbers as one tuple, unpacked once a tick (the step read each of
        # them from the axis's configuration, an attribute lookup apiece, every tick)
        self.servo: list[_Servo] = [
            (
                a,
                a.counts_per_rad,
                a.following_error_limit_counts,
                a.kp,
                a.ki,
                a.kd,
                a.output_limit,
                a.integrator_limit,
                a.torque_per_unit,
                ff,
                no_ff,
            )
            for a, ff, no_ff in zip(cfg.axes, self.feedforward, self.no_feedforward, strict=True)
        ]


#: ``_Derived.servo``'s row: the axis, counts per rad, following-error limit, Kp, Ki, Kd, output
#: and integrator limits, torque per unit, whether it has a feed-forward, the feed-forward without.
_Servo = tuple[AxisConfig, float, float, float, float, float, float, float, float, bool, float]


@dataclass
class ControllerState:
    cfg: ControllerConfig
    mode: Mode = Mode.DISABLED
    latch: FaultLatch = field(default_factory=FaultLatch)
    pid: list[PidState] = field(default_factory=list)
    hold_rad: list[float] = field(default_factory=list)
    moves: list[ShapedMove] = field(default_factory=list)
    move_start_tick: int = 0
    move_ticks: int = 0
    enable_tick: int = 0
    last_move_ticks: int = 0  # commanded duration of the last move, ticks
    move_limits: list[AxisLimits] = field(default_factory=list)  # the move's, for a retarget
    stop: StopRun | None = None  # the controlled stop under way (STOPPING), planned as it runs
    stop_start_tick: int = 0
    stop_end: StopEnd = StopEnd.HOLD
    # (tick, command) of the last stale_limit_ticks + 1 ticks: a stale encoder sample's following
    # error is checked against the command of the tick the sample was fresh at
    recent_commands: CommandRing = field(init=False, compare=False)
    _derived: _Derived | None = field(default=None, init=False, repr=False, compare=False)
    #: Why the last accepted move did not play the configured shaper ("table": the destination
    #: has no entry, the fallback played instead); "" when it did.
    shaper_note: str = ""

    def __post_init__(self) -> None:
        n = len(self.cfg.axes)
        if not self.pid:
            self.pid = [PidState() for _ in range(n)]
        if not self.hold_rad:
            self.hold_rad = [0.0] * n
        self.recent_commands = CommandRing(self.cfg.stale_limit_ticks + 1, n)


def new_state(cfg: ControllerConfig) -> ControllerState:
    return ControllerState(cfg=cfg)


def move_limits(cfg: ControllerConfig, targets: tuple[float, ...] | list[float]) -> list[AxisLimits]:
    """The limits a move to ``targets`` is planned with (the axis limits; for the "jerk" shaper
    the jerk that makes the jerk phase last ``jerk_periods`` periods of the destination's mode)."""
    limits = [AxisLimits(a.v_max, a.a_max, a.j_max) for a in cfg.axes]
    sh = cfg.shaper
    if sh.method == "jerk":
        f1 = sh.modes_at(targets[1])[0]  # scheduled on extension: the destination's R angle
        limits = [jerk_time_limits(x, f1, sh.jerk_periods) for x in limits]
    return limits


def plan_move(
    cfg: ControllerConfig,
    starts: list[float],
    targets: tuple[float, ...],
    limits: list[AxisLimits] | None = None,
) -> list[ShapedMove]:
    """The shaped, synchronised move of every axis (one ``ShapedMove`` each), with ``limits``
    (default ``move_limits``: a drive's profile generator passes the limits it was sent)."""
    return plan_move_noted(cfg, starts, targets, limits)[0]


def plan_move_noted(
    cfg: ControllerConfig,
    starts: list[float],
    targets: tuple[float, ...],
    limits: list[AxisLimits] | None = None,
) -> tuple[list[ShapedMove], str]:
    """``plan_move`` and why the configured shaper did not play ("" when it did): the "table"
    shaper falls back to the kernel (if the configuration gives one) or the S-curve for a move
    it has no entry for (``controller.table``)."""
    if limits is None:
        limits = move_limits(cfg, targets)
    sh = cfg.shaper
    if sh.method == "table":
        played, why = plan_table(cfg, starts, targets, limits)
        if played is not None:
            return list(played), ""
        fallback = "kernel" if sh.kernel_times_s else "none"
        return _planned(cfg, fallback, starts, targets, limits), (
            f"table: {why}; the {'kernel' if sh.kernel_times_s else 'S-curve'} instead"
        )
    return _planned(cfg, sh.method, starts, targets, limits), ""


def _planned(
    cfg: ControllerConfig,
    method: str,
    starts: list[float],
    targets: tuple[float, ...],
    limits: list[AxisLimits],
) -> list[ShapedMove]:
    """The move shaped by ``method`` (the configured one, or the table's fallback)."""
    sh = cfg.shaper
    if method == "kernel":  # one designed kernel for every destination (also the table's fallback)
        total = sum(sh.kernel_amplitudes)  # 1 within KERNEL_SUM_TOLERANCE: made exact
        imp = Impulses(sh.kernel_times_s, tuple(a / total for a in sh.kernel_amplitudes))
        return [InputShaped(p, cfg.period_s, imp) for p in plan_synchronized(starts, targets, limits)]
    if method not in ("none", "jerk"):
        # Scheduled on extension: the modes at the destination's R angle (axis index 1).
        imp = design_shaper(method, *sh.modes_at(targets[1]), sh.ei_tolerance)
        return [InputShaped(p, cfg.period_s, imp) for p in plan_synchronized(starts, targets, limits)]
    if method == "none" and cfg.smoother.enabled:
        return list(plan_smoothed(starts, targets, limits, cfg.period_s, _smoother_params(cfg)))
    return [Unshaped(p, cfg.period_s) for p in plan_synchronized(starts, targets, limits)]


def _smoother_params(cfg: ControllerConfig) -> list[SmootherParams]:
    sm = cfg.smoother
    return [
        SmootherParams(
            sm.tau_s,
            sm.landing_s,
            sm.form,
            sm.landing_counts / a.counts_per_rad,
            sm.landing_speed_counts_s / a.counts_per_rad,
        )
        for a in cfg.axes
    ]


def retarget_moves(
    cfg: ControllerConfig,
    moves: list[ShapedMove],
    k: int,
    targets: tuple[float, ...],
    limits: list[AxisLimits],
) -> list[ShapedMove]:
    """The moves under way, retargeted at their tick ``k``: each axis's raw profile continues
    from its state at k to the new target (``controller.retarget``), and the same shaper (as
    designed when the move was accepted) runs on the chained profile, so the command up to
    tick k is unchanged and continuous after it."""
    t = k * cfg.period_s
    raws: list[RawProfile] = [m.profile for m in moves]
    new = plan_synchronized_from([r.sample(t) for r in raws], targets, limits)
    chained = [Chained(r, t, p) for r, p in zip(raws, new, strict=True)]
    out: list[ShapedMove] = []
    for m, raw in zip(moves, chained, strict=True):
        if isinstance(m, InputShaped):
            out.append(InputShaped(raw, cfg.period_s, m.impulses))
        elif isinstance(m, AccelerationSmoother):
            out.append(AccelerationSmoother(raw, cfg.period_s, m.params, resume=(m, k)))
        else:
            out.append(Unshaped(raw, cfg.period_s))
    return out


def _safe(state: ControllerState, n: int, positions: list[float]) -> LoopOutputs:
    return LoopOutputs(
        torque_nm=[0.0] * n,
        drive_enable=False,
        quick_stop=state.mode == Mode.FAULT,
        command_rad=positions,
        following_error_counts=[0.0] * n,
        pid_units=[0.0] * n,
        mode=state.mode,
    )


def _handle_request(state: ControllerState, inp: LoopInputs, positions: list[float]) -> str:
    req = inp.request
    cfg = state.cfg
    if req is None:
        return ""
    if req is Request.ESTOP:
        state.latch.raise_(Fault.ESTOP, inp.tick, None, "emergency stop requested")
        return ""
    if req is Request.RESET:
        if state.mode is Mode.FAULT:
            state.latch.clear()
            state.mode = Mode.DISABLED
            return ""
        if state.latch.active:
            return "reset refused: the fault's controlled stop is under way"
        return "reset refused: no fault latched"
    if req in (Request.QUICK_STOP, Request.STOP_CATEGORY1):
        end = StopEnd.HOLD if req is Request.QUICK_STOP else StopEnd.TORQUE_OFF
        if state.mode is Mode.MOVING:
            _start_stop(state, inp.tick, end)
        elif state.mode is Mode.STOPPING and end is StopEnd.TORQUE_OFF and state.stop_end is StopEnd.HOLD:
            state.stop_end = end
        elif end is StopEnd.TORQUE_OFF and state.mode in (Mode.IDLE, Mode.ENABLING):
            state.mode = Mode.DISABLED
        return ""
    if req is Request.DISABLE:
        if state.mode is not Mode.FAULT:
            state.mode = Mode.DISABLED
            state.moves = []
            state.stop = None
        return ""
    if req is Request.ENABLE:
        if state.mode is Mode.FAULT:
            return "enable refused: a fault is latched, reset it first"
        if state.mode is Mode.DISABLED:
            state.mode = Mode.ENABLING
            state.enable_tick = inp.tick
        return ""
    if req is Request.MOVE:
        if state.mode not in (Mode.IDLE, Mode.MOVING):
            return f"move refused: controller is {state.mode.value}, not idle or moving"
        targets = inp.move_targets_rad
        if targets is None or len(targets) != len(cfg.axes):
            return f"move refused: need {len(cfg.axes)} targets"
        for a, x in zip(cfg.axes, targets, strict=True):
            if not (a.min_rad <= x <= a.max_rad):
                return (
                    f"move refused: axis {a.name} target {x:.6g} rad outside "
                    f"[{a.min_rad:.6g}, {a.max_rad:.6g}]"
                )
        if state.mode is Mode.MOVING:  # retarget: continue from the current state
            k = inp.tick - state.move_start_tick
            try:
                state.moves = retarget_moves(cfg, state.moves, k, targets, state.move_limits)
            except (ArithmeticError, ValueError) as exc:  # a planner that would break a limit
                return f"move refused: no retarget within the limits ({exc})"
            state.move_ticks = max(m.ticks for m in state.moves)
            state.last_move_ticks = state.move_ticks
            return ""
        state.moves, state.shaper_note = plan_move_noted(cfg, list(state.hold_rad), targets)
        state.move_limits = move_limits(cfg, targets)
        state.move_start_tick = inp.tick
        state.move_ticks = max(m.ticks for m in state.moves)
        state.last_move_ticks = state.move_ticks
        state.mode = Mode.MOVING
        return ""
    return f"unknown request {req!r}"


def _exact_path(moves: list[ShapedMove], period_s: float) -> Callable[[float], list[Derivatives]] | None:
    """The moves' continuous command as a function of the path parameter (ticks), for the stop
    planner, where every axis's shaper has one (the smoother is discrete: ``None``)."""
    continuous = [m for m in moves if isinstance(m, (Unshaped, InputShaped))]
    if len(continuous) != len(moves):
        return None
    t1, t2, t3 = period_s, period_s * period_s, period_s**3

    def at(sigma: float) -> list[Derivatives]:
        out = []
        for m in continuous:
            x, v, a, j = m.state(sigma * period_s)
            out.append((x, v * t1, a * t2, j * t3))
        return out

    return at


def stop_limits(cfg: ControllerConfig, planned: list[AxisLimits] | None = None) -> list[StopLimits]:
    """Each axis's controlled-stop limits: the quick-stop ones (default the axis limits), never
    below the limits the move was planned with (``planned``), so that a stop can start from any
    state of the move (a guard: ``move_limits`` keeps every move within the axis limits,
    the "jerk" shaper included)."""
    out = []
    for i, a in enumerate(cfg.axes):
        lim = StopLimits(a.v_max, a.stop_a_max, a.stop_j_max)
        if planned is not None and i < len(planned):
            p = planned[i]
            lim = StopLimits(max(lim.v_max, p.v_max), max(lim.a_max, p.a_max), max(lim.j_max, p.j_max))
        out.append(lim)
    return out


def stop_run_of(
    cfg: ControllerConfig,
    moves: list[ShapedMove],
    k: int,
    move_ticks: int,
    planned: list[AxisLimits] | None = None,
) -> StopRun:
    """The controlled stop of ``moves`` requested at their tick ``k``, to be planned as it runs
    (``StopRun``: bounded work per tick), with ``stop_limits``."""
    return StopRun(
        lambda i: [m.sample(i)[0] for m in moves],
        k,
        move_ticks,
        stop_limits(cfg, planned),
        cfg.period_s,
        _exact_path(moves, cfg.period_s),
        [a.counts_per_rad for a in cfg.axes],
    )


def _start_stop(state: ControllerState, tick: int, end: StopEnd) -> None:
    """Start the controlled stop of the move under way; its first sample is this tick's command."""
    k = tick - state.move_start_tick
    state.stop = stop_run_of(state.cfg, state.moves, k, state.move_ticks, state.move_limits)
    state.stop_start_tick = tick
    state.stop_end = end
    state.mode = Mode.STOPPING


def _controlled_stop_mask(cfg: ControllerConfig) -> Fault:
    mask = Fault.NONE
    for name in cfg.faults.controlled_stop:
        mask |= Fault[name]
    return mask


def _react_to_faults(state: ControllerState, tick: int) -> None:
    """A latched fault: a controlled stop (then FAULT) if every latched cause allows one and the
    arm is moving, else FAULT (torque off) now."""
    if state.mode is Mode.FAULT:
        return
    stoppable = not (state.latch.flags & ~_controlled_stop_mask(state.cfg))
    if stoppable and state.mode is Mode.MOVING:
        _start_stop(state, tick, StopEnd.FAULT)
    elif stoppable and state.mode is Mode.STOPPING:
        state.stop_end = StopEnd.FAULT
    else:
        state.mode = Mode.FAULT
        state.moves = []
        state.stop = None


def _check_faults(state: ControllerState, inp: LoopInputs, derived: _Derived) -> None:
    cfg = state.cfg
    latch = state.latch
    tick = inp.tick
    if inp.link_fault:
        flags = inp.link_fault
        name = flags.name if isinstance(flags, IntFlag) and flags.name else f"0x{int(flags):x}"
        detail = f"{name}: {inp.link_fault_detail}" if inp.link_fault_detail else name
        latch.raise_(Fault.LINK, tick, None, detail, link_flags=int(flags))
    if inp.runner_fault:
        latch.raise_(inp.runner_fault, tick, None, inp.runner_fault_detail)
    enabled_mode = state.mode in _ENABLED_MODES
    stale_limit = cfg.stale_limit_ticks
    # each axis's feedback unpacked once (a named tuple: AxisFeedback's fields in order)
    for a, (position, sampled, drive_enabled, drive_fault, fault_detail), (lo, hi) in zip(
        cfg.axes, inp.axes, derived.bounds, strict=True
    ):
        if drive_fault:
            said = f": {fault_detail}" if fault_detail else ""
            latch.raise_(Fault.DRIVE_FAULT, tick, a.name, f"drive reports a fault{said}")
        if tick - sampled > stale_limit:
            latch.raise_(
                Fault.STALE_ENCODER,
                tick,
                a.name,
                f"encoder last read at tick {sampled}, more than {stale_limit} ticks ago",
            )
        if enabled_mode and not drive_enabled:
            latch.raise_(
                Fault.DRIVE_DISABLED, tick, a.name, "drive left its enabled state while the axis was enabled"
            )
        if enabled_mode and not (lo <= position <= hi):
            latch.raise_(
                Fault.POSITION_LIMIT,
                tick,
                a.name,
                f"position {position:.6g} rad outside [{a.min_rad:.6g}, {a.max_rad:.6g}]",
            )
    if state.mode is _ENABLING and tick - state.enable_tick > derived.enable_timeout:
        latch.raise_(
            Fault.DRIVE_DISABLED,
            tick,
            None,
            f"drives did not report enabled within {ENABLE_TIMEOUT_S:g} s",
        )


def _feedforward_nm(a: AxisConfig, accel: float, position_rad: float, velocity: float, dt: float) -> float:
    """The axis's feed-forward torque (N m): inertia x commanded acceleration, minus the identified
    ripple at the mid-tick position (encoder position + half a tick at the commanded velocity)."""
    out = 0.0 if a.ff_inertia_kgm2 is None else a.ff_inertia_kgm2 * accel
    if a.ripple_ff_nm and a.ripple_period_counts:
        counts = (position_rad + 0.5 * dt * velocity) * a.counts_per_rad
        phase = 0.0 if a.ripple_phase_rad is None else a.ripple_phase_rad
        out -= a.ripple_ff_nm * math.sin(2 * math.pi * counts / a.ripple_period_counts + phase)
    return out


def _stop_accel(stop: StopRun, m: int, period_s: float) -> list[float]:
    """The stop path's acceleration at tick ``m`` by second differences of its positions
    (forward at the first tick, where the path starts from the move's state; 0 at rest)."""
    c = m + 1 if m == 0 else m
    prev, now, nxt = stop.command(c - 1), stop.command(c), stop.command(c + 1)
    return [(x2 - 2.0 * x1 + x0) / (period_s * period_s) for x0, x1, x2 in zip(prev, now, nxt, strict=True)]


def step(state: ControllerState, inp: LoopInputs) -> LoopOutputs:
    """Advance the controller one period. Mutates ``state``; returns this tick's outputs."""
    cfg = state.cfg
    derived = state._derived
    if derived is None or derived.cfg is not cfg:
        derived = state._derived = _Derived(cfg)
        state.recent_commands = state.recent_commands.resized(cfg.stale_limit_ticks + 1)
    n = len(cfg.axes)
    positions = [fb.position_rad for fb in inp.axes]
    refused = "" if inp.request is None else _handle_request(state, inp, positions)
    _check_faults(state, inp, derived)
    if state.latch.flags:  # latch.active, without the property's call
        _react_to_faults(state, inp.tick)
    if state.mode is _ENABLING and all(fb.drive_enabled for fb in inp.axes):
        state.mode = Mode.IDLE
        state.hold_rad = list(positions)
        for p in state.pid:
            pid_reset(p)
    if state.mode in _SAFE_MODES:
        out = _safe(state, n, positions)
        out.refused = refused
        return out
    if state.mode is _ENABLING:
        out = _safe(state, n, positions)
        out.drive_enable = True
        out.refused = refused
        return out

    complete = stopped = False
    torque_off = False
    accel = [0.0] * n  # the commanded acceleration, rad/s^2, for the feed-forward
    velocity = [0.0] * n  # the commanded velocity, rad/s (the ripple's phase over a tick)
    if state.mode is _STOPPING and state.stop is not None:
        m = inp.tick - state.stop_start_tick
        state.stop.advance()  # this tick's share of the planning (bounded)
        command = list(state.stop.command(m))
        accel = _stop_accel(state.stop, m, cfg.period_s)
        if state.stop.failed:
            state.latch.raise_(
                Fault.STOP_PLAN,
                inp.tick,
                None,
                f"controlled stop left its path by {state.stop.max_clip_counts:.3g} counts at stop tick {m}",
            )
        if state.stop.ticks is not None and m >= state.stop.ticks:
            stopped = True
            state.hold_rad = command
            state.moves = []
            state.stop = None
            if state.stop_end is StopEnd.HOLD:
                state.mode = Mode.IDLE
            else:
                torque_off = True
    elif state.mode is _MOVING:
        k = inp.tick - state.move_start_tick
        command, velocity, accel = [], [], []
        for move in state.moves:
            x, v, acc = move.sample(k)
            command.append(x)
            velocity.append(v)
            accel.append(acc)
        if k >= state.move_ticks:
            state.hold_rad = [m.target for m in state.moves]
            state.moves = []
            state.mode = Mode.IDLE
            complete = True
    else:
        command = list(state.hold_rad)

    tick = inp.tick
    torques: list[float] = []
    errors: list[float] = []
    units: list[float] = []
    recent = state.recent_commands
    recent.record(tick, command)
    pids = state.pid
    for i, (a, cpr, fe_limit, kp, ki, kd, out_limit, int_limit, tpu, has_ff, no_ff) in enumerate(
        derived.servo
    ):
        position = positions[i]
        e = (command[i] - position) * cpr
        errors.append(e)
        # checked against the command of the tick the sample is from: a sample a link hands
        # over late (a drive's answer held up on its line) is as far behind the present command
        # as the line was slow, not as the arm is off its path
        sampled = inp.axes[i].sample_tick
        fresh = sampled >= tick
        checked = e if fresh else (recent.at(sampled)[i] - position) * cpr
        if abs(checked) > fe_limit:
            late = "" if fresh else f" (against the command of tick {sampled}, the sample's)"
            state.latch.raise_(
                Fault.FOLLOWING_ERROR,
                tick,
                a.name,
                f"following error {checked:.0f} counts over the limit {fe_limit:.0f}{late}",
            )
        ff = _feedforward_nm(a, accel[i], position, velocity[i], cfg.period_s) / tpu if has_ff else no_ff
        u = pid_step(pids[i], e, kp, ki, kd, out_limit, int_limit, ff)
        units.append(u)
        torques.append(u * tpu)
    if state.latch.flags:  # latch.active, without the property's call
        _react_to_faults(state, inp.tick)
    if state.mode is _FAULT or torque_off:
        if torque_off:  # standstill of a category 1 (or a fault's) stop: torque off now
            state.mode = Mode.FAULT if state.stop_end is StopEnd.FAULT else Mode.DISABLED
        out = _safe(state, n, command if torque_off else positions)
        out.refused = refused
        out.stop_complete = stopped
        return out
    # positional: about half the cost of the same call with keywords (Python 3.11), every tick
    return LoopOutputs(torques, True, False, command, errors, units, state.mode, complete, stopped, refused)
