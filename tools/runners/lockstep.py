"""Wiring: a robot's controller configuration, the standard wafer move, and lock-step runs.

The lock-step runner is the thinnest possible owner of the clock: per tick it reads the link,
steps the controller, writes the link and syncs it.  The same ``controller.loop.step`` runs on
the wall clock in the real-time runner.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass, field

import numpy as np

from controller import config as ccfg
from controller.loop import Mode, Request, new_state
from hal.interface import DriveLink
from sim_backend.analysis.metrics import Residual, residual
from sim_backend.physics.robots import (
    PAPER_SETTLING_THRESHOLD_MM,
)
from tools.runners.cycle import run_cycle


@dataclass
class StopTrace:
    """A stop requested during a move, as the runner saw it (indices into the record's arrays,
    which hold one sample per tick from tick 0)."""

    request: Request
    move_start_tick: int
    request_tick: int
    standstill_tick: int | None  # the tick the controller reported the stop's command at rest
    planned: list  # the move's ShapedMoves (controller.shaping), as planned
    cmd_rad: np.ndarray  # (ticks, axes) commanded motor angles
    enc_rad: np.ndarray  # (ticks, axes) encoder motor angles


@dataclass
class MoveRecord:
    """One recorded move: commanded completion tick and the sampled signals."""

    period_s: float
    completion_tick: int  # index into the arrays where the command completed
    move_ticks: int  # commanded duration of the move, ticks
    t_s: np.ndarray
    theta2: np.ndarray
    theta_ee: np.ndarray
    laser_mm: np.ndarray
    cmd_counts: np.ndarray  # R axis
    enc_counts: np.ndarray  # R axis
    torque_cmd: np.ndarray  # R axis, N m
    stop_counts: int
    phi_rad: float
    faults: str = ""
    stats: dict = field(default_factory=dict)
    #: The belt-only laser channel (theta_ee on the lever arm), when the probe gives it; the
    #: laser (``laser_mm``) also sees the motors' tracking error.
    laser_belt_mm: np.ndarray | None = None
    #: Tick (index into the arrays) at which the unsmoothed S-curve of the move ends.
    raw_end_tick: int | None = None
    #: A stop requested mid-move (``stop_at_s``): what was planned and what was commanded.
    stop: StopTrace | None = None
    #: Why the configured shaper did not play the move (``ControllerState.shaper_note``), or "".
    shaper_note: str = ""

    @property
    def completion_s(self) -> float:
        return self.move_ticks * self.period_s

    def residual(self, threshold_mm: float = PAPER_SETTLING_THRESHOLD_MM) -> Residual:
        """The paper's figures on the laser, from this move's own commanded completion."""
        return residual(self.laser_mm[self.completion_tick :], self.period_s, threshold_mm)

    def residual_from(self, tick: int, threshold_mm: float = PAPER_SETTLING_THRESHOLD_MM) -> Residual:
        """The same figures from sample ``tick`` (e.g. the unsmoothed S-curve's end)."""
        return residual(self.laser_mm[tick:], self.period_s, threshold_mm)


def run_move_on_link(
    link: DriveLink,
    cfg: ccfg.ControllerConfig,
    targets_rad: tuple,
    record_s: float,
    probe=None,
    max_ticks: int = 100000,
    stop_at_s: float | None = None,
    stop_request: Request = Request.QUICK_STOP,
) -> MoveRecord:
    """Enable, command one move, run until ``record_s`` after commanded completion.

    ``probe()`` (optional) returns (theta2, theta_ee, laser_mm[, laser_belt_mm]) after each sync,
    for links whose plant the runner can see (the simulator and the emulators).  With
    ``stop_at_s``, ``stop_request`` (QUICK_STOP, STOP_CATEGORY1 or ESTOP) is sent that long after
    the move starts; the record then runs ``record_s`` past the stop's standstill (an ESTOP's
    fault), and ``MoveRecord.stop`` keeps the trace (``tools.runners.stops`` reads it).

    As in the real-time runner, the garbage collector is frozen and disabled for the run: a full
    pass over a big process (a test session's) stops every thread for hundreds of ms on a loaded
    machine, which an emulated drive in this process takes for a silent host.
    """
    gc.freeze()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _run_move_on_link(link, cfg, targets_rad, record_s, probe, max_ticks, stop_at_s, stop_request)
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()


def _run_move_on_link(
    link: DriveLink,
    cfg: ccfg.ControllerConfig,
    targets_rad: tuple,
    record_s: float,
    probe,
    max_ticks: int,
    stop_at_s: float | None,
    stop_request: Request,
) -> MoveRecord:
    state = new_state(cfg)
    # Enum members looked up once (about 0.15 us a lookup in Python 3.11; four a tick)
    idle, moving, fault, estop = Mode.IDLE, Mode.MOVING, Mode.FAULT, Request.ESTOP
    t = [], [], [], [], [], []
    belt: list[float] = []
    raw_ticks = 0
    tick = 0
    request = Request.ENABLE
    targets = None
    completion = None
    move_ticks = 0
    record_ticks = round(record_s / cfg.period_s)
    r_cpr = cfg.axes[1].counts_per_rad
    faults = ""
    cmds: list[list[float]] = []
    encs: list[list[float]] = []
    move_tick0 = stop_tick = -1
    planned: list = []
    standstill = None
    # the per-tick appends as bound methods, looked up once
    keep_th2, keep_thee, keep_mm, keep_cmd, keep_enc, keep_torque = (x.append for x in t)
    keep_belt = belt.append
    end = max_ticks  # the tick after the record's last: known once the move completes
    while tick < max_ticks:
        fb, out = run_cycle(link, state, tick, request, targets)
        request, targets = None, None
        if stop_at_s is not None:
            cmds.append(list(out.command_rad))
            encs.append([a.position_rad for a in fb.axes])
        if state.mode is idle and completion is None and move_ticks == 0:
            request, targets = Request.MOVE, tuple(targets_rad)
            move_ticks = -1
            move_tick0 = tick + 1
            if stop_at_s is not None:
                stop_tick = move_tick0 + max(1, round(stop_at_s / cfg.period_s))
        elif move_ticks == -1 and state.moves and not raw_ticks:
            raw_ticks = max(getattr(m, "raw_ticks", m.ticks) for m in state.moves)
        if state.mode is moving and tick + 1 == stop_tick:
            request, planned = stop_request, list(state.moves)
        # one sample per tick from tick 0: before this tick's appends the arrays hold ``tick``
        if out.move_complete:
            completion = tick + 1  # the sample after this tick's sync
            move_ticks = state.last_move_ticks
            end = completion + record_ticks
        if out.stop_complete or (stop_request is estop and planned and state.mode is fault):
            if completion is None:
                standstill = tick
                completion = tick + 1
                move_ticks = tick + 1 - move_tick0
                end = completion + record_ticks
        if probe is not None:
            seen = probe()
            if len(seen) > 3:
                th2, thee, mm, belt_mm = seen
                keep_belt(belt_mm)
            else:
                th2, thee, mm = seen
        else:
            th2 = thee = mm = float("nan")
        keep_th2(th2)
        keep_thee(thee)
        keep_mm(mm)
        keep_cmd(out.command_rad[1] * r_cpr)
        keep_enc(fb.axes[1].counts)
        keep_torque(out.torque_nm[1])
        tick += 1
        if state.mode is fault:
            faults = state.latch.first.describe() if state.latch.first else "fault"
            if not (planned and stop_request is estop):
                break
        if tick >= end:
            break
    if completion is None:
        completion = len(t[0])
    arr = [np.asarray(x, dtype=float) for x in t]
    n = arr[0].size
    raw_end = None
    if move_ticks > 0 and raw_ticks:
        raw_end = max(0, min(completion - (move_ticks - raw_ticks), n - 1))
    t_s = (np.arange(n) + 1 - completion) * cfg.period_s
    return MoveRecord(
        period_s=cfg.period_s,
        completion_tick=min(completion, n - 1),
        move_ticks=move_ticks,
        t_s=t_s,
        theta2=arr[0],
        theta_ee=arr[1],
        laser_mm=arr[2],
        cmd_counts=arr[3],
        enc_counts=arr[4],
        torque_cmd=arr[5],
        stop_counts=round(targets_rad[1] * r_cpr),
        phi_rad=float("nan"),
        faults=faults,
        stats=link.stats().as_dict(),
        laser_belt_mm=np.asarray(belt, dtype=float) if len(belt) == n else None,
        raw_end_tick=raw_end,
        shaper_note=state.shaper_note,
        stop=None
        if not planned
        else StopTrace(
            stop_request,
            move_tick0,
            stop_tick,
            standstill,
            planned,
            np.asarray(cmds, dtype=float),
            np.asarray(encs, dtype=float),
        ),
    )
