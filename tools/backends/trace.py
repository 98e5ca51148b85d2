"""What an emulator process records of its arm, for whoever checks the motion from outside, and
the start-up and signal handling every ``scara emulate`` process shares.

A drive in another process has no channel for the laser: ``scara emulate ... --trace PATH``
records, every servo period of the emulated plant, the arm (theta2, theta_ee, laser mm), the
encoder counts, the drive's position command (counts; NaN in torque mode) and how many times
so far the drive's setpoint stream slipped off its grid of the host's cycles
(``stream_slips``, Modbus free-running; 0 on CAN), and writes them as one ``.npz`` when the
emulator stops (Ctrl-C or SIGTERM).  Samples are plant periods, so the record does not depend
on the wall clock; ``t_s`` (``time.monotonic``) is there to line the record up with a host's
log.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.config import ControllerConfig
from sim_backend.analysis.metrics import Residual, residual
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import SWEEP_CENTER_M, RobotParams
from tools.errors import UserError
from tools.runners.standard import standard_targets, stop_positions_counts

FIELDS = (
    "t_s",
    "theta2",
    "theta_ee",
    "laser_mm",
    "counts_t",
    "counts_r",
    "cmd_t",
    "cmd_r",
    "enabled",
    "stream_slips",
)


class ArmTrace:
    """A ring of the last ``max_samples`` plant periods (10 minutes at 1 kHz by default)."""

    def __init__(self, plant: Plant, max_samples: int = 600_000) -> None:
        self.plant = plant
        self.size = max_samples
        self.data = np.zeros((max_samples, len(FIELDS)))
        self.n = 0

    def record(
        self, cmd_counts: tuple[float, ...] | None = None, enabled: bool = False, stream_slips: int = 0
    ) -> None:
        th2, thee, mm = self.plant.observe()
        ct, cr = self.plant.encoder_counts()
        c = cmd_counts if cmd_counts is not None else (math.nan, math.nan)
        row = (time.monotonic(), th2, thee, mm, ct, cr, c[0], c[1], float(enabled), float(stream_slips))
        self.data[self.n % self.size] = row
        self.n += 1

    def columns(self) -> dict[str, Any]:
        """The record as ``load`` returns a saved one: a column per field, and ``period_s``."""
        n = min(self.n, self.size)
        rows = np.roll(self.data, -(self.n % self.size), axis=0)[-n:] if self.n > self.size else self.data[:n]
        columns: dict[str, Any] = {k: rows[:, i].copy() for i, k in enumerate(FIELDS)}
        columns["period_s"] = np.asarray(self.plant.dt)
        return columns

    def save(self, path: str) -> None:
        np.savez(path, **self.columns())


def load(path: str) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _at_target(tr: dict[str, np.ndarray], target_counts: tuple[int, ...]) -> np.ndarray:
    cmd = np.stack([tr["cmd_t"], tr["cmd_r"]], axis=1)
    return np.all(np.abs(cmd - np.asarray(target_counts, dtype=float)) < 0.5, axis=1)


def _residual_at(
    tr: dict[str, np.ndarray], first: int, record_s: float
) -> tuple[Residual, int, tuple[int, int]] | None:
    from sim_backend.physics.robots import PAPER_SETTLING_THRESHOLD_MM

    n = round(record_s / float(tr["period_s"]))
    y = tr["laser_mm"][first : first + n]
    if y.size < n:
        return None
    end = (int(tr["counts_t"][first + n - 1]), int(tr["counts_r"][first + n - 1]))
    return residual(y, float(tr["period_s"]), PAPER_SETTLING_THRESHOLD_MM), first, end


def move_residual(
    tr: dict[str, np.ndarray], target_counts: tuple[int, ...], record_s: float = 1.5
) -> tuple[Residual, int, tuple[int, int]]:
    """The residual vibration of the last move in a trace (``sim_backend.analysis`` figures).

    Completion is the first servo period from which the drive's command sits at
    ``target_counts`` (the host's final setpoint, reached by the drive's interpolator) for the
    rest of the trace; the residual is the laser over ``record_s`` from there, as in the
    simulator's ``simulate_move``.  Returns (Residual, completion index, counts at the end).
    """
    at = _at_target(tr, target_counts)
    off = np.flatnonzero(~at)
    if at.size == 0 or not at[-1]:
        raise ValueError("the drive's command never settled at the target")
    # the interpolator reaches the setpoint at the end of the cycle: sample ``first`` is the one
    # after, as ``simulate_move_modbus`` counts it
    first = int(off[-1]) + 1 if off.size else 0
    out = _residual_at(tr, first, record_s)
    if out is None:
        raise ValueError(f"the trace holds {at.size - first} samples after completion, not {record_s:g} s")
    return out


@dataclass(frozen=True)
class Disturbance:
    """What the wall clock did to a move in a trace, between two samples (``disturbance``):
    the longest gap in the emulator's servo clock (s), and the slips of the drive's setpoint
    stream (``hal.modbus.emulator``: a setpoint past the jitter buffer, the command held before
    it; or the drive's grid of the host's cycles moved, a segment shortened or lengthened)."""

    servo_gap_s: float
    stream_slips: int

    def over(self, period_s: float, cycles: float = 3.0) -> bool:
        """A move the lock-step run does not make: the stream slipped, or the emulator itself
        stopped for more than ``cycles`` link cycles (its plant skips what it cannot catch up)."""
        return self.stream_slips > 0 or self.servo_gap_s > cycles * period_s


def disturbance(tr: dict[str, np.ndarray], first: int, last: int) -> Disturbance:
    """``Disturbance`` over the samples ``first`` .. ``last`` - 1 of a trace."""
    t = tr["t_s"][first:last]
    gap = float(np.max(np.diff(t))) if t.size > 1 else 0.0
    slips = tr["stream_slips"][first:last]
    return Disturbance(gap, int(slips[-1] - slips[0]) if slips.size else 0)


def last_enable(tr: dict[str, np.ndarray], before: int | None = None) -> int:
    """The sample at which the drive last came up enabled (before ``before``; 0 if it never
    did, or was enabled from the first sample)."""
    en = tr["enabled"][:before] > 0
    rises = np.flatnonzero(en[1:] & ~en[:-1]) + 1
    return int(rises[-1]) if rises.size else 0


def move_residuals(
    tr: dict[str, np.ndarray], target_counts: tuple[int, ...], record_s: float = 1.5
) -> list[tuple[Residual, int, tuple[int, int]]]:
    """``move_residual`` of every move in a trace that ends at ``target_counts`` and rests there
    for ``record_s`` or more (a soak's moves to one destination)."""
    at = _at_target(tr, target_counts).astype(np.int8)
    starts = np.flatnonzero(np.diff(np.concatenate(([0], at))) == 1)
    found = (_residual_at(tr, int(k), record_s) for k in starts)
    return [
        r
        for r in found
        if r is not None and bool(np.all(at[r[1] : r[1] + round(record_s / float(tr["period_s"]))]))
    ]


# --- the emulator process ----------------------------------------------------------------


Pose = tuple[float, float]


def emulator_move(robot: RobotParams, position: int | None) -> tuple[Pose, Pose]:
    """(start, destination) motor angles of the standard move an emulator is set up for: to stop
    ``position``, or with None to the test station's centre (from ``STANDARD_MOVE.r_start_m``)."""
    if position is None:  # the stop at the station's centre (not a whole count)
        centre = robot.r_motor_rad(SWEEP_CENTER_M) * robot.counts_per_rad
        return standard_targets(robot, centre)  # type: ignore[arg-type]  # int in name only
    stops = stop_positions_counts(robot)
    if not 0 <= position < len(stops):
        raise UserError(f"--position must be between 0 and {len(stops) - 1}, got {position}")
    return standard_targets(robot, stops[position])


def emulator_start(robot: RobotParams, position: int | None) -> tuple[float, float]:
    """Where an emulator's arm rests when it comes up (motor rad): the standard move's start
    (``STANDARD_MOVE.r_start_m``, the start of the move to the test station's centre), or with
    ``position`` the start of the standard move to that stop.  The host does not rely on it: it
    plans from what the drive reports."""
    return emulator_move(robot, position)[0]


def set_up_emulated_arm(plant: Plant, position: int | None) -> tuple[float, float]:
    """An emulator's plant as the lock-step runs have theirs: the arm at rest at the start of
    the standard move to ``position`` and the laser fixture at that move's destination
    (``Plant.set_laser_reference``: the laser sees the belts and the motors' tracking error
    there, as in ``simulate_move`` and ``simulate_move_modbus``).  Without the fixture the
    emulator's laser saw the belts only, and a move's residual came out 0.75-0.78 of the
    lock-step one (docs/modbus.md, "Deployment").  Returns the destination (motor rad)."""
    start, target = emulator_move(plant.robot, position)
    plant.set_motor_positions(*start)
    plant.set_laser_reference(*target)
    return target


def warm_up_travel(plant: Plant, cfg: ControllerConfig) -> int:
    """Every discretization the standard moves use (R from the lowest start to the highest stop
    of the 16, and the arm's rest), before the emulator serves: a cache miss costs a matrix
    exponential (about 1 ms, 10 ms on a loaded machine), which a plant on the wall clock cannot
    pay in its 1 ms period.  A move outside that range computes its own on the way (and may
    slip behind the wall clock while it does).  ``cfg`` is kept for the axis limits' sake."""
    robot = plant.robot
    stops = stop_positions_counts(robot)
    lo = standard_targets(robot, stops[0])[0][1]
    hi = standard_targets(robot, stops[-1])[1][1]
    rest = plant.motor_angles[1]
    lo, hi = max(min(lo, rest), cfg.axes[1].min_rad), min(max(hi, rest), cfg.axes[1].max_rad)
    return plant.warm_up(lo, hi)


def freeze_heap() -> None:
    """Collect once and move every object alive now (the plant's discretization table, the
    imported modules: some 60 000 objects) out of the garbage collector's reach before the
    emulator serves.  Without it the collector's full pass over them, every 30 to 60 s of serving,
    stopped the emulator 100-200 ms on a loaded machine: longer than the host's 3 x 30 ms of
    retries, a LINK TIMEOUT at 29 s of every RTU soak (docs/benchmarks.md)."""
    gc.collect()
    gc.freeze()


def ask_for_fifo(priority: int | None) -> None:
    """``scara emulate --fifo PRIO``: SCHED_FIFO for this process's threads (started after this
    call), said on stdout whether granted or refused."""
    if priority is None:
        return
    from tools.runners.realtime import RtOptions, apply_rt_requests

    granted, refused = apply_rt_requests(RtOptions(fifo_priority=priority))
    for text in granted:
        print(f"  real-time: {text} granted", flush=True)
    for text in refused:
        print(f"  real-time: {text} refused (running without)", flush=True)


def install_signals(on_garble: Callable[[bool], None], on_dump: Callable[[], None]) -> None:
    """SIGTERM stops the emulator as Ctrl-C does (a trace is written); SIGUSR1 garbles every
    answer on the line, SIGUSR2 clears it (fault injection from another process); SIGHUP writes
    the trace now and keeps serving."""
    if threading.current_thread() is not threading.main_thread():
        return  # an emulator run in a thread (tests): its process's signals are not its own
    signal.signal(signal.SIGINT, signal.default_int_handler)  # a shell's '&' job ignores it
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    signal.signal(signal.SIGUSR1, lambda *_: on_garble(True))
    signal.signal(signal.SIGUSR2, lambda *_: on_garble(False))
    signal.signal(signal.SIGHUP, lambda *_: on_dump())


def save_trace_atomic(trace: ArmTrace, path: str, lock: threading.RLock) -> None:
    """The trace into ``path`` via a temporary file: a reader never sees half a file."""
    tmp = path + ".part.npz"
    with lock:
        trace.save(tmp)
    os.replace(tmp, path)


def ignore_stop_signals() -> None:
    """From here on a second Ctrl-C / SIGTERM must not interrupt writing the trace."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
