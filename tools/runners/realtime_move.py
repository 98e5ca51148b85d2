"""One move on the wall clock: the real-time runner enables the drives, plans from where the arm
actually is, moves, holds, and reports (``scara run`` on real links, the deployment tests, the
link soak of ``scara bench links``).

The host assumes nothing about where the arm is: the controller plans the move from the positions
the drives report when they come up enabled (``controller.loop``: ``hold_rad`` at ENABLING ->
IDLE), and the report gives those start counts.  Nothing here imports a simulator: the same code
runs against a drive in another process or on a real bus.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from controller.config import ControllerConfig
from controller.loop import LoopOutputs, Mode, Request
from hal.interface import DriveLink
from tools.runners.realtime import RealTimeRunner, RtOptions


@dataclass
class TickLog:
    """Per executed tick: wall time (``time.monotonic``), mode, R command and torques."""

    t_s: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    command_counts: list[tuple[int, ...]] = field(default_factory=list)
    drive_enable: list[bool] = field(default_factory=list)
    torque_nm: list[tuple[float, ...]] = field(default_factory=list)


@dataclass
class RealtimeMove:
    period_s: float
    ticks: int
    faults: str
    fault_tick: int | None  # the tick whose step latched the first fault
    fault_time_s: float | None  # time.monotonic() at that tick
    start_counts: tuple[int, ...]  # where the drives reported the arm when they came up enabled
    final_counts: tuple[int, ...]  # the last encoder counts read
    target_counts: tuple[int, ...] | None
    completion_tick: int | None
    move_ticks: int
    link: dict[str, Any]
    timing: dict[str, Any]
    log: TickLog

    def as_dict(self) -> dict[str, Any]:
        timing = {k: v for k, v in self.timing.items() if k != "histogram_us"}
        return {
            "period_s": self.period_s,
            "ticks": self.ticks,
            "faults": self.faults,
            "start_counts": list(self.start_counts),
            "final_counts": list(self.final_counts),
            "target_counts": list(self.target_counts) if self.target_counts else None,
            "completion_s": round(self.move_ticks * self.period_s, 4),
            "link": self.link,
            "timing_us": timing,
        }


def deployment_options(period_s: float) -> RtOptions:
    """Real-time options for a link cycle of ``period_s`` on an ordinary (not PREEMPT_RT) host.

    ``catch_up``: a drive that streams setpoints keeps time by the host's cycle counter (one
    setpoint per cycle of wall time); a skipped deadline would be a cycle with no setpoint, a
    hold and a jerk of the arm, where a late one is absorbed by the drive's jitter buffer (2
    cycles, ``hal.modbus.emulator.JITTER_BUFFER_CYCLES``); a loop further behind than that drops
    the excess deadlines rather than send a burst the buffer cannot hold.  A tick later than half
    the cycle counts as late; more than 50 late ticks in the last 1000 is the runner's TIMING
    fault."""
    return RtOptions(
        overrun_policy="catch_up",
        catch_up_max_ticks=2,
        lateness_bound_s=period_s / 2,
        lateness_faults_after=50,
    )


def run_move_realtime(
    link: DriveLink,
    cfg: ControllerConfig,
    targets_rad: tuple[float, ...] | None,
    record_s: float,
    opts: RtOptions | None = None,
    enable_timeout_s: float = 5.0,
    after_fault_s: float = 0.2,
    hold_s: float | None = None,
    on_tick: Callable[[int, LoopOutputs], None] | None = None,
    started: threading.Event | None = None,
) -> RealtimeMove:
    """Enable, move to ``targets_rad`` (None: hold where the arm is), run ``record_s`` past the
    commanded completion (or ``hold_s`` of holding), all on the wall clock.

    After a fault the loop runs ``after_fault_s`` more (the drives are sent their safe stop every
    cycle) and returns.  ``started`` is set when the drives report enabled (fault tests inject
    from another thread from then on).  ``link`` must be open.
    """
    runner = RealTimeRunner(link, cfg, opts or deployment_options(cfg.period_s))
    period = cfg.period_s
    log = TickLog()
    st: dict[str, Any] = {
        "phase": "enabling",
        "start": None,
        "completion": None,
        "end_tick": None,
        "fault_tick": None,
        "fault_t": None,
    }
    record_ticks = round(record_s / period)
    enable_ticks = round(enable_timeout_s / period)
    runner.request(Request.ENABLE)

    def tick_hook(tick: int, out: LoopOutputs) -> None:
        now = time.monotonic()
        state = runner.state
        log.t_s.append(now)
        log.mode.append(out.mode.value)
        log.command_counts.append(
            tuple(round(c * a.counts_per_rad) for c, a in zip(out.command_rad, cfg.axes, strict=True))
        )
        log.drive_enable.append(out.drive_enable)
        log.torque_nm.append(tuple(out.torque_nm))
        if on_tick is not None:
            on_tick(tick, out)
        if state.mode is Mode.FAULT:
            if st["fault_tick"] is None:
                st["fault_tick"], st["fault_t"] = tick, now
                st["end_tick"] = tick + max(1, round(after_fault_s / period))
        elif st["phase"] == "enabling":
            if state.mode is Mode.IDLE:
                st["start"] = tuple(state.hold_rad)
                if started is not None:
                    started.set()
                if targets_rad is None:
                    st["phase"] = "holding"
                    st["end_tick"] = tick + round((hold_s if hold_s is not None else record_s) / period)
                else:
                    st["phase"] = "moving"
                    runner.request(Request.MOVE, tuple(targets_rad))
            elif tick > enable_ticks:
                runner.stop_flag.set()
        elif st["phase"] == "moving" and out.move_complete:
            st["completion"] = tick
            st["phase"] = "holding"
            st["end_tick"] = tick + record_ticks
        if st["end_tick"] is not None and tick >= st["end_tick"]:
            runner.stop_flag.set()

    runner.on_tick = tick_hook  # type: ignore[assignment]
    report = runner.run()
    fb = link.read(report.ticks)
    start = st["start"]
    start_counts = (
        tuple(round(x * a.counts_per_rad) for x, a in zip(start, cfg.axes, strict=True))
        if start is not None
        else tuple(a.counts for a in fb.axes)
    )
    faults = report.fault
    if not faults and st["start"] is None:
        faults = f"drives did not come up enabled within {enable_timeout_s:g} s"
    return RealtimeMove(
        period_s=period,
        ticks=report.ticks,
        faults=faults,
        fault_tick=st["fault_tick"],
        fault_time_s=st["fault_t"],
        start_counts=start_counts,
        final_counts=tuple(a.counts for a in fb.axes),
        target_counts=(
            tuple(round(x * a.counts_per_rad) for x, a in zip(targets_rad, cfg.axes, strict=True))
            if targets_rad is not None
            else None
        ),
        completion_tick=st["completion"],
        move_ticks=runner.state.last_move_ticks,
        link=link.stats().as_dict(),
        timing=report.summary(),
        log=log,
    )
