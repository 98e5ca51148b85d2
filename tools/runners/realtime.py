"""The fixed-rate loop on a real clock: the thin runner that owns the wall clock.

Per period the runner waits for an absolute deadline (``time.perf_counter_ns``): it sleeps until
``spin_s`` before the deadline and spins the rest, then reads the link, steps the controller,
writes and syncs the link, timing each stage.  The controller step is the same pure
``controller.loop.step`` the lock-step runner uses.

Overrun policy (when a tick ends after the next deadline):
  ``skip``     -- the missed deadlines are dropped: the next tick is the first deadline still in
                  the future (the controller's tick counter still advances by one per executed
                  tick; missed deadlines are counted in ``overruns``);  while the link's drives
                  run a profile move of their own (``DriveLink.profile_running``) the tick
                  counter skips the dropped deadlines too (either policy), so that the
                  controller's reference stays on the drives' clock;
  ``catch_up`` -- the next tick runs at once, and so on until the schedule is met again; with
                  ``catch_up_max_ticks`` = n, a loop more than n periods behind drops the
                  deadlines beyond n (counted in ``overruns``), so that it is never further
                  behind than n periods.
A lateness over ``lateness_bound_s`` on more than ``lateness_faults_after`` of the last
``LATENESS_WINDOW`` ticks is handed to the controller as a runner fault (``LoopInputs.runner_fault``
= TIMING), which latches it, which takes the arm to its
safe state.  Timing statistics keep the last ``MAX_SAMPLES`` ticks (a ring: 10 minutes at 1 kHz,
about 30 MB), so a loop can run for as long as it must.  A RESET request also resets the link
(``DriveLink.reset``: the drives' latched faults).

Real-time requests (SCHED_FIFO, CPU affinity, mlockall, 1 ns timer slack) are made only when
asked; each that the operating system refuses is reported in ``RunReport.refused``; all are
given back when the run ends (``saved_scheduling``).
The garbage collector is frozen and disabled for the duration of the loop.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import threading
import time
from array import array
from dataclasses import dataclass, field

from controller.config import ControllerConfig
from controller.faults import Fault
from controller.loop import Mode, Request, new_state
from hal.interface import DriveLink, Feedback
from tools.runners.cycle import StageTimes, run_cycle

log = logging.getLogger(__name__)

PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30
MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class RtOptions:
    spin_s: float = 200e-6
    overrun_policy: str = "skip"  # or "catch_up"
    lateness_bound_s: float = 500e-6
    lateness_faults_after: int = 5
    fifo_priority: int | None = None  # e.g. 80 for SCHED_FIFO
    cpu: int | None = None
    mlockall: bool = False
    timer_slack_ns: int | None = None  # e.g. 1
    catch_up_max_ticks: int | None = None  # catch_up: at most this many periods behind

    def __post_init__(self) -> None:
        if self.overrun_policy not in ("skip", "catch_up"):
            raise ValueError(f"overrun_policy must be 'skip' or 'catch_up', got {self.overrun_policy!r}")
        if not 0.0 <= self.spin_s <= 0.1:
            raise ValueError(f"spin_s must be between 0 and 0.1 s, got {self.spin_s}")


STAGES = ("read", "step", "write", "sync")
LATENESS_WINDOW = 1000
MAX_SAMPLES = 600_000


@dataclass
class RunReport:
    period_s: float
    ticks: int
    overruns: int
    lateness_ns: array  # per executed tick
    tick_cost_ns: array  # read + step + write + sync
    stage_ns: dict[str, array]
    refused: list[str] = field(default_factory=list)
    granted: list[str] = field(default_factory=list)
    fault: str = ""

    @staticmethod
    def _pct(values: array, q: float) -> float:
        if not values:
            return float("nan")
        s = sorted(values)
        i = min(len(s) - 1, max(0, round(q / 100.0 * (len(s) - 1))))
        return s[i] / 1e3

    def summary(self) -> dict:
        """The ``scara bench loop --json`` document (microseconds)."""
        p = self._pct
        return {
            "period_us": round(self.period_s * 1e6, 3),
            "ticks": self.ticks,
            "lateness_us": {
                "min": p(self.lateness_ns, 0),
                "p50": p(self.lateness_ns, 50),
                "mean": round(sum(self.lateness_ns) / max(1, len(self.lateness_ns)) / 1e3, 3),
                "p99": p(self.lateness_ns, 99),
                "max": p(self.lateness_ns, 100),
            },
            "overruns": self.overruns,
            "tick_cost_us": {
                "p50": p(self.tick_cost_ns, 50),
                "p99": p(self.tick_cost_ns, 99),
                "max": p(self.tick_cost_ns, 100),
            },
            "stages_us": {k: {"p50": p(v, 50), "p99": p(v, 99)} for k, v in self.stage_ns.items()},
            "histogram_us": histogram(self.lateness_ns),
            "refused": self.refused,
            "granted": self.granted,
            "fault": self.fault,
        }


def histogram(
    values_ns: array, edges_us: tuple[float, ...] = (5, 10, 20, 50, 100, 200, 500, 1000, 2000)
) -> dict[str, int]:
    out: dict[str, int] = {}
    lo = 0.0
    for e in edges_us:
        out[f"{lo:g}-{e:g}"] = 0
        lo = e
    out[f">{edges_us[-1]:g}"] = 0
    keys = list(out)
    for v in values_ns:
        us = v / 1e3
        for i, e in enumerate(edges_us):
            if us < e:
                out[keys[i]] += 1
                break
        else:
            out[keys[-1]] += 1
    return out


def apply_rt_requests(opts: RtOptions) -> tuple[list[str], list[str]]:
    """Make the real-time requests that were asked for; returns (granted, refused)."""
    granted: list[str] = []
    refused: list[str] = []
    if opts.cpu is not None:
        try:
            os.sched_setaffinity(0, {opts.cpu})
            granted.append(f"cpu affinity {opts.cpu}")
        except (OSError, AttributeError, ValueError) as exc:
            refused.append(f"cpu affinity {opts.cpu}: {exc}")
    if opts.fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(opts.fifo_priority))
            granted.append(f"SCHED_FIFO priority {opts.fifo_priority}")
        except (OSError, AttributeError) as exc:
            refused.append(f"SCHED_FIFO priority {opts.fifo_priority}: {exc}")
    libc = None
    if opts.mlockall or opts.timer_slack_ns is not None:
        name = ctypes.util.find_library("c")
        libc = ctypes.CDLL(name, use_errno=True) if name else None
    if opts.mlockall:
        if libc is not None and libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            granted.append("mlockall")
        else:
            err = ctypes.get_errno() if libc is not None else 0
            refused.append(f"mlockall: {os.strerror(err) if err else 'libc not found'}")
    if opts.timer_slack_ns is not None:
        if libc is not None and libc.prctl(PR_SET_TIMERSLACK, opts.timer_slack_ns, 0, 0, 0) == 0:
            granted.append(f"timer slack {opts.timer_slack_ns} ns")
        else:
            refused.append("timer slack: prctl(PR_SET_TIMERSLACK) refused")
    return granted, refused


def saved_scheduling():
    """What ``apply_rt_requests`` may change in the calling thread, to give back after a run:
    a callable that restores the scheduling policy, CPU affinity and timer slack (and undoes
    ``mlockall``), so that a test or a console that ran a real-time loop does not stay real-time."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        cpus = os.sched_getaffinity(0)
    except (OSError, AttributeError):
        return lambda: None
    name = ctypes.util.find_library("c")
    libc = ctypes.CDLL(name, use_errno=True) if name else None
    slack = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) if libc is not None else -1

    def restore() -> None:
        try:
            if os.sched_getscheduler(0) != policy or os.sched_getparam(0) != param:
                os.sched_setscheduler(0, policy, param)
            if os.sched_getaffinity(0) != cpus:
                os.sched_setaffinity(0, cpus)
        except (OSError, AttributeError):
            pass
        if libc is not None:
            libc.munlockall()
            if slack > 0:
                libc.prctl(PR_SET_TIMERSLACK, slack, 0, 0, 0)

    return restore


class Mailbox:
    """Latest-value mailbox between the control thread and another thread (no queue, no block)."""

    def __init__(self, value=None) -> None:
        self._value = value
        self._lock = threading.Lock()

    def put(self, value) -> None:
        with self._lock:
            self._value = value

    def take(self):
        with self._lock:
            v, self._value = self._value, None
            return v

    def peek(self):
        return self._value


class RealTimeRunner:
    """Runs ``controller.loop.step`` against a link on the wall clock."""

    def __init__(self, link: DriveLink, cfg: ControllerConfig, opts: RtOptions | None = None) -> None:
        self.link = link
        self.cfg = cfg
        self.opts = opts or RtOptions()
        self.state = new_state(cfg)
        self.requests = Mailbox()  # (Request, targets | None) from any thread
        self.latest = Mailbox()  # the last LoopOutputs, for a console or a logger
        self.stop_flag = threading.Event()
        self.estop_flag = threading.Event()  # never lost to a later request
        self.stall_s = 0.0  # test hook: stall the loop once for this long
        self.on_tick = None  # optional callable(tick, outputs), called outside the timed stages
        self.feedback: Feedback | None = None  # what the link reported this tick (for on_tick)
        self.lateness_ns = 0  # this tick's lateness (for on_tick)

    def run(self, seconds: float | None = None, max_ticks: int | None = None) -> RunReport:
        period_ns = round(self.cfg.period_s * 1e9)
        n_ticks = max_ticks or (round(seconds / self.cfg.period_s) if seconds else 2**62)
        ring = min(n_ticks, MAX_SAMPLES)
        lateness = array("q", bytes(8 * ring))
        cost = array("q", bytes(8 * ring))
        stages = {k: array("q", bytes(8 * ring)) for k in STAGES}
        late_ring = bytearray(LATENESS_WINDOW)
        restore = saved_scheduling()
        granted, refused = apply_rt_requests(self.opts)
        log.info(
            "real-time loop: %g ms cycle on %s; granted %s; refused %s",
            self.cfg.period_s * 1e3,
            type(self.link).__name__,
            ", ".join(granted) or "nothing",
            "; ".join(refused) or "nothing",
        )
        logged = self.state.latch.first  # the first cause last logged (a reset clears it)
        spin_ns = round(self.opts.spin_s * 1e9)
        bound_ns = round(self.opts.lateness_bound_s * 1e9)
        late_count = 0
        overruns = 0
        catch_up = self.opts.overrun_policy == "catch_up"
        max_behind = self.opts.catch_up_max_ticks
        link, state = self.link, self.state
        clock = time.perf_counter_ns
        sleep = time.sleep
        gc.collect()
        gc.freeze()
        was_enabled = gc.isenabled()
        gc.disable()
        times = StageTimes()
        tick = 0
        deferred = 0  # dropped deadlines the tick counter skips after the next tick
        deadline = clock() + period_ns
        try:
            while tick < n_ticks and not self.stop_flag.is_set():
                now = clock()
                if deadline - now > spin_ns:
                    sleep((deadline - now - spin_ns) / 1e9)
                while clock() < deadline:
                    pass
                t0 = clock()
                slot = tick % ring
                lateness[slot] = self.lateness_ns = t0 - deadline
                w = tick % LATENESS_WINDOW
                late = 1 if t0 - deadline > bound_ns else 0
                late_count += late - late_ring[w]
                late_ring[w] = late
                req = self.requests.take()
                if self.estop_flag.is_set():
                    self.estop_flag.clear()
                    req = (Request.ESTOP, None)
                if late_count > self.opts.lateness_faults_after:
                    runner_fault, runner_detail = (
                        Fault.TIMING,
                        f"lateness over {self.opts.lateness_bound_s * 1e6:.0f} us "
                        f"{late_count} times in {LATENESS_WINDOW} ticks",
                    )
                else:
                    runner_fault, runner_detail = Fault.NONE, ""
                self.feedback, out = run_cycle(
                    link,
                    state,
                    tick,
                    req[0] if req else None,
                    req[1] if req else None,
                    runner_fault,
                    runner_detail,
                    clock,
                    times,
                )
                stages["read"][slot] = times.read_ns
                stages["step"][slot] = times.step_ns
                stages["write"][slot] = times.write_ns
                stages["sync"][slot] = times.sync_ns
                cost[slot] = clock() - t0
                self.latest.put(out)
                if state.latch.first is not logged:  # a fault latched, or cleared by a reset
                    logged = state.latch.first
                    if logged is not None:
                        log.warning("fault latched at tick %d: %s", tick, logged.describe())
                if self.on_tick is not None:
                    self.on_tick(tick, out)
                if self.stall_s:
                    stall, self.stall_s = self.stall_s, 0.0
                    sleep(stall)
                tick += 1 + deferred
                deferred = 0
                deadline += period_ns
                now = clock()
                if now > deadline:
                    missed = (now - deadline) // period_ns + 1
                    overruns += missed
                    dropped = 0
                    if not catch_up:
                        dropped = missed
                    elif max_behind is not None and missed > max_behind:
                        dropped = missed - max_behind
                    deadline += dropped * period_ns
                    if dropped and link.profile_running():
                        # The drives run the move on their own clock: the controller's copy of
                        # it (what the following error is checked against) skips the dropped
                        # deadlines too, instead of falling behind the arm by them -- after the
                        # next tick, whose feedback is still the answer fetched before the
                        # stall.  (The skipped ticks' slots in the timing rings are not written.)
                        deferred = dropped
        finally:
            if was_enabled:
                gc.enable()
            gc.unfreeze()
            restore()
        if tick < ring:
            for arr in (lateness, cost, *stages.values()):
                del arr[tick:]
        fault = state.latch.first.describe() if state.latch.first else ""
        return RunReport(self.cfg.period_s, tick, overruns, lateness, cost, stages, refused, granted, fault)

    def request(self, req: Request, targets: tuple[float, ...] | None = None) -> None:
        """Hand a request to the loop (latest wins; use ``estop`` for the emergency stop)."""
        self.requests.put((req, targets))

    def estop(self) -> None:
        """Emergency stop: taken by the next tick whatever else was requested."""
        self.estop_flag.set()

    @property
    def mode(self) -> Mode:
        return self.state.mode
