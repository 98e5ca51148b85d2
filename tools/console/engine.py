"""``scara console``: a terminal tool to tune, test and record the robot over any backend.

Two halves in one module. ``ConsoleEngine`` owns the control loop and knows nothing of the
screen: the ``RealTimeRunner`` runs in its own thread against the opened backend and writes one
row per tick into a preallocated ``CaptureRing`` (O(1) in the loop thread); the engine's
``poll()`` (called from the UI at screen rate) drives test moves and sweeps, computes their
figures and cuts triggered captures out of the ring.  ``ConsoleApp`` is the Textual screen on top:
plots, readouts, the parameter form, keys.  The UI only reads the ring and posts requests to the
runner's mailboxes; nothing it does blocks the loop (except what the GIL takes, see
docs/console.md).

Applying a configuration: the controller state is rebuilt on the *same link* (the emulated arm
keeps its place, a real bus keeps its connection): drives disabled through the running loop,
runner stopped, a new runner with the new config started, disabled.  Only while the arm is idle.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from controller import config as ccfg
from controller.config import ConfigError, ControllerConfig
from controller.faults import Fault
from controller.loop import Mode, Request
from hal.interface import CommandMode
from sim_backend.analysis.metrics import residual
from sim_backend.measurement import Geometry, MeasurementSet, Run, read_set, write_set
from sim_backend.physics.robots import (
    COUNTS_PER_INCH,
    PAPER_SETTLING_THRESHOLD_MM,
    PAPER_TOOTH_SPAN_COUNTS,
    RobotParams,
    get_robot,
)
from tools.backends.registry import EMULATED, Session, open_backend
from tools.console.link_capture import LinkRun, columns_for, write_link_capture
from tools.errors import UserError
from tools.files import load_config, save_atomic, save_folder_atomic
from tools.runners.realtime import RealTimeRunner, RtOptions
from tools.runners.realtime_move import deployment_options
from tools.runners.standard import STANDARD_MOVE, controller_config, standard_targets, stop_positions_counts


class ConsoleError(Exception):
    """A request the console refuses, with the reason a person can act on."""


# --- the capture ring ------------------------------------------------------------------------
CHANNELS = (
    "cmd_T",
    "cmd_R",
    "pos_T",
    "pos_R",
    "ferr_T",
    "ferr_R",
    "torque_T",
    "torque_R",
    "theta2",
    "theta_ee",
    "laser_mm",
)
CH = {name: i for i, name in enumerate(CHANNELS)}
RING_S = 40.0  # seconds of history kept (the longest capture window must fit)


class CaptureRing:
    """One row of ``CHANNELS`` per executed tick, written by the loop thread, read by the UI.

    ``count`` is the number of rows written so far: row ``n`` (a global sample number that
    survives runner swaps) lives at ``n % size``.  Readers copy a window that ends at ``count``;
    the writer only overwrites the oldest rows, so a window shorter than ``size`` is never torn.
    ``events`` (append-only) holds ("start", n, targets), ("complete", n, None) and
    ("refused", n, reason).
    """

    def __init__(self, period_s: float, probe=None, seconds: float = RING_S) -> None:
        self.period_s = period_s
        self.size = max(1000, round(seconds / period_s))
        self.buf = np.full((self.size, len(CHANNELS)), np.nan)
        self.count = 0
        self.probe = probe
        self.events: list[tuple] = []

    def hook(self, runner: RealTimeRunner, cfg: ControllerConfig):
        """The runner's ``on_tick`` for ``runner`` (closes over what it needs; O(1) per tick)."""
        buf, size, probe, events = self.buf, self.size, self.probe, self.events
        cpr_t, cpr_r = cfg.axes[0].counts_per_rad, cfg.axes[1].counts_per_rad
        state = runner.state
        moving = Mode.MOVING
        last = [state.mode]

        def on_tick(tick: int, out) -> None:
            n = self.count
            c, e, q = out.command_rad, out.following_error_counts, out.torque_nm
            th2 = thee = mm = math.nan
            if probe is not None:
                th2, thee, mm = probe()
            buf[n % size] = (
                c[0],
                c[1],
                c[0] - e[0] / cpr_t,
                c[1] - e[1] / cpr_r,
                e[0],
                e[1],
                q[0],
                q[1],
                th2,
                thee,
                mm,
            )
            mode = out.mode
            if mode is moving and last[0] is not moving:
                events.append(("start", n, tuple(m.target for m in state.moves)))
            if out.move_complete:
                events.append(("complete", n, None))
            if out.refused:
                events.append(("refused", n, out.refused))
            last[0] = mode
            self.count = n + 1

        return on_tick

    def window(self, first: int, stop: int) -> np.ndarray:
        """Rows ``first`` .. ``stop - 1`` (global sample numbers), a copy."""
        first = max(first, stop - self.size + 1, 0)
        idx = np.arange(first, stop) % self.size
        return self.buf[idx]

    def last(self, n: int) -> np.ndarray:
        stop = self.count
        return self.window(stop - n, stop)


# --- settings the console adds to the controller config -------------------------------------
TRIGGERS = ("off", "start", "complete")


@dataclass(frozen=True)
class MoveSettings:
    """The test move: the standard wafer move (tools.runners.lockstep.STANDARD_MOVE) with these changes."""

    t_deg: float = STANDARD_MOVE.t_deg
    position: int = 0  # index of the stop position (0-15)
    record_s: float = STANDARD_MOVE.record_s  # figures computed over this long after completion
    dwell_s: float = 0.5  # wait at the start position before a test move (the approach rings)


@dataclass(frozen=True)
class CaptureSettings:
    trigger: str = "off"  # "start": the move's first tick; "complete": its commanded completion
    pre: int = 200  # samples before the trigger
    post: int = 1500  # samples from the trigger on


# key -> (minimum, maximum, whole number)
_MOVE_KEYS = {
    "move.t_deg": (-180.0, 180.0, False),
    "move.position": (0, 15, True),
    "move.record_s": (0.05, 10.0, False),
    "capture.pre": (0, 10000, True),
    "capture.post": (1, 20000, True),
}
FORM_AXIS_KEYS = ("kp", "ki", "kd", "v_max", "a_max", "j_max")


def form_values(cfg: ControllerConfig, move: MoveSettings, cap: CaptureSettings) -> dict[str, str]:
    """The text of every editable field, keyed like the config (``axis.T.kp``)."""
    out = {}
    for a in cfg.axes:
        for k in FORM_AXIS_KEYS:
            out[f"axis.{a.name}.{k}"] = f"{getattr(a, k):g}"
    out["smoother.enabled"] = "on" if cfg.smoother.enabled else "off"
    out["smoother.tau_s"] = f"{cfg.smoother.tau_s:g}"
    out["move.t_deg"] = f"{move.t_deg:g}"
    out["move.position"] = str(move.position)
    out["move.record_s"] = f"{move.record_s:g}"
    out["capture.pre"] = str(cap.pre)
    out["capture.post"] = str(cap.post)
    return out


def _number(key: str, text: str) -> float:
    try:
        v = float(text.strip())
    except ValueError:
        raise ConfigError(f"{key} must be a number, got {text.strip()!r}") from None
    return v


def _ranged(key: str, text: str) -> float | int:
    lo, hi, whole = _MOVE_KEYS[key]
    v = _number(key, text)
    kind = "whole number" if whole else "number"
    if not (math.isfinite(v) and lo <= v <= hi) or (whole and not v.is_integer()):
        raise ConfigError(f"{key} = {text.strip()} is out of range: allowed a {kind} >= {lo:g} and <= {hi:g}")
    return int(v) if whole else v


def build_settings(
    cfg: ControllerConfig, move: MoveSettings, cap: CaptureSettings, texts: dict[str, str], ring_size: int
) -> tuple[ControllerConfig, MoveSettings, CaptureSettings]:
    """The whole new (config, move, capture) from the form's texts, validated; raises ConfigError.

    The controller part goes through ``controller.config.from_dict`` (names the key and range)."""
    data = ccfg.to_dict(cfg)
    for key, text in texts.items():
        section, *rest = key.split(".")
        if section == "axis":
            data["axis"][rest[0]][rest[1]] = _number(key, text)
        elif key == "smoother.enabled":
            word = text.strip().lower()
            if word not in ("on", "off", "true", "false", "1", "0"):
                raise ConfigError(f"smoother.enabled must be on or off, got {text.strip()!r}")
            data["smoother"]["enabled"] = word in ("on", "true", "1")
        elif section == "smoother":
            data["smoother"][rest[0]] = _number(key, text)
        elif key not in _MOVE_KEYS:
            raise ConfigError(f"unknown field {key}")
    new_cfg = ccfg.from_dict(data)
    move_kw = {k.split(".")[1]: _ranged(k, texts[k]) for k in texts if k.startswith("move.")}
    cap_kw = {k.split(".")[1]: _ranged(k, texts[k]) for k in texts if k.startswith("capture.")}
    new_move = replace(move, **move_kw)
    new_cap = replace(cap, **cap_kw)
    if new_cap.pre + new_cap.post > ring_size // 2:
        raise ConfigError(
            f"capture.pre + capture.post = {new_cap.pre + new_cap.post} samples is "
            f"over half the capture ring ({ring_size // 2} samples)"
        )
    return new_cfg, new_move, new_cap


def check_reach(cfg: ControllerConfig, robot: RobotParams, move: MoveSettings) -> None:
    """Every move the console may command (start and the 16 stops) inside the axis limits."""
    for stop in stop_positions_counts(robot):
        start, target = standard_targets(robot, stop, replace(STANDARD_MOVE, t_deg=move.t_deg))
        for pose, what in ((start, "start"), (target, f"stop {stop}")):
            for a, x in zip(cfg.axes, pose, strict=True):
                if not a.min_rad <= x <= a.max_rad:
                    raise ConfigError(
                        f"move.t_deg = {move.t_deg:g}: the {what} puts axis {a.name} "
                        f"at {x:.6g} rad, outside [{a.min_rad:.6g}, {a.max_rad:.6g}]"
                    )


def config_diff(old: ControllerConfig, new: ControllerConfig) -> list[str]:
    a, b = ccfg.to_dict(old), ccfg.to_dict(new)
    out = []
    for sec in ("loop", "smoother"):
        out += [f"{sec}.{k} {a[sec][k]} -> {b[sec][k]}" for k in a[sec] if a[sec][k] != b[sec][k]]
    for name in a["axis"]:
        out += [
            f"axis.{name}.{k} {a['axis'][name][k]:g} -> {b['axis'][name][k]:g}"
            for k in a["axis"][name]
            if a["axis"][name][k] != b["axis"][name][k]
        ]
    return out


# --- figures -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class MoveResult:
    position: int
    stop_counts: int
    completion_s: float  # commanded duration of the move
    amplitude_mm: float | None  # None where the end effector is not measured
    settling_ms: float | None
    settled: bool | None


@dataclass(frozen=True)
class Figures:
    """Means over the moves of a test (one move, or the 16 stops of a sweep), Table 2 style."""

    kind: str
    n: int
    amplitude_mm: float | None
    settling_ms: float | None
    completion_s: float

    @staticmethod
    def of(kind: str, results: list[MoveResult]) -> Figures:
        amps = [r.amplitude_mm for r in results if r.amplitude_mm is not None]
        sets = [r.settling_ms for r in results if r.settling_ms is not None]
        return Figures(
            kind,
            len(results),
            float(np.mean(amps)) if amps else None,
            float(np.mean(sets)) if sets else None,
            float(np.mean([r.completion_s for r in results])),
        )


def improvement(base: Figures, now: Figures) -> dict[str, float | None]:
    """Relative improvement (base - now) / base per figure (positive = better); completion in ms."""

    def rel(b, n):
        if b is None or n is None or b == 0:
            return None
        return (b - n) / b

    return {
        "amplitude": rel(base.amplitude_mm, now.amplitude_mm),
        "settling": rel(base.settling_ms, now.settling_ms),
        "completion_ms": (now.completion_s - base.completion_s) * 1e3,
    }


# --- test moves and sweeps ---------------------------------------------------------------------
START_TIMEOUT_S = 2.0  # a requested move that has not started by then is abandoned


@dataclass
class Sequence:
    kind: str  # "move" or "sweep"
    positions: list[int]
    i: int = 0
    phase: str = "next"
    target: tuple[float, float] | None = None
    start: tuple[float, float] | None = None
    requested_n: int = 0
    start_n: int | None = None
    complete_n: int | None = None
    wait_until: int = 0
    results: list = None  # MoveResult per finished stop

    def __post_init__(self) -> None:
        self.results = []

    @property
    def progress(self) -> float:
        return len(self.results) / len(self.positions)


class ConsoleEngine:
    """The control loop, its capture ring, the test sequencer and the config swap, without UI."""

    CHUNK_TICKS = 600_000  # one runner.run(): its timing arrays are sized for this many ticks

    def __init__(
        self,
        session: Session,
        robot: RobotParams,
        opts: RtOptions | None = None,
        move: MoveSettings | None = None,
        capture: CaptureSettings | None = None,
        config_path: str | Path = "scara-console.toml",
        captures_dir: str | Path = "captures",
        preset: str = "",
    ) -> None:
        self.session = session
        self.robot = robot
        self.cfg = session.cfg  # the backend may run its own cycle (Modbus)
        self.opts = opts or RtOptions()
        self.move = move or MoveSettings()
        self.capture = capture or CaptureSettings()
        self.config_path = Path(config_path)
        self.captures_dir = Path(captures_dir)
        self.preset = preset
        self.stops = stop_positions_counts(robot)
        self.ring = CaptureRing(self.cfg.period_s, session.probe)
        self.messages: list[tuple[str, str]] = []  # (level, text)
        self.seq: Sequence | None = None
        self.result: Figures | None = None
        self.results: list[MoveResult] = []
        self.baseline: Figures | None = None
        #: captured runs not yet written: measurement-set runs, or link captures where the
        #: backend does not measure the end effector (``link_capture``)
        self.pending: list[Run | LinkRun] = []
        self.last_capture_dir: Path | None = None
        self.loop_error = ""
        self.runner: RealTimeRunner | None = None
        self._thread: threading.Thread | None = None
        self._ev = 0  # events consumed
        self._fault_seen = None
        self._closed = False
        check_reach(self.cfg, robot, self.move)
        if session.plant is not None:  # no tick of the loop should pay for a discretization
            start, _ = standard_targets(robot, self.stops[0])
            session.plant.warm_up(start[1], max(self.stops) / robot.counts_per_rad)

    # messages ---------------------------------------------------------------------------------
    def say(self, text: str, level: str = "info") -> str:
        self.messages.append((level, text))
        del self.messages[:-200]
        return text

    # the loop thread --------------------------------------------------------------------------
    def start(self) -> None:
        runner = RealTimeRunner(self.session.link, self.cfg, self.opts)
        runner.on_tick = self._rollover_hook(runner, self.ring.hook(runner, self.cfg))
        self.runner = runner
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._loop, args=(runner, self._stop), name="scara-loop", daemon=True
        )
        self._thread.start()

    def _rollover_hook(self, runner: RealTimeRunner, record):
        """Ends a run() at a safe moment once its arrays are 80 % used (the loop restarts it)."""
        soft = int(self.CHUNK_TICKS * 0.8)
        safe = (Mode.DISABLED, Mode.IDLE, Mode.FAULT)

        def on_tick(tick: int, out) -> None:
            record(tick, out)
            if tick >= soft and out.mode in safe and self.seq is None:
                runner.stop_flag.set()

        return on_tick

    def _loop(self, runner: RealTimeRunner, stop: threading.Event) -> None:
        try:
            while True:
                runner.stop_flag.clear()
                if stop.is_set():  # checked after the clear: a stop is never lost
                    break
                rep = runner.run(max_ticks=self.CHUNK_TICKS)
                # The next run counts ticks from 0 again: rebase the tick-stamped state.
                st = runner.state
                st.move_start_tick -= rep.ticks
                st.enable_tick -= rep.ticks
        except Exception as exc:  # a link that raises: the UI shows it, the loop is gone
            self.loop_error = f"control loop stopped: {type(exc).__name__}: {exc}"
            self.say(self.loop_error, "error")

    def _stop_runner(self) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self.runner.stop_flag.set()
        # The loop ticks no more within a tick; what can take seconds is its last act: the
        # runner keeps the cyclic GC off while it runs (process-wide) and the collection it put
        # off falls due as run() returns (4.9 and 5.8 s, measured at load average 24, after a
        # console test's sweep; tens of ms on a quiet machine).  The bound catches a hung loop.
        self._thread.join(STOP_JOIN_S)
        if self._thread.is_alive():
            raise ConsoleError(f"the control loop did not stop within {STOP_JOIN_S:g} s")
        self._thread = None

    @property
    def mode(self) -> Mode:
        return self.runner.state.mode

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def fault_text(self) -> tuple[str, str]:
        """(flags, first cause) of the latched faults, or ("", "")."""
        latch = self.runner.state.latch
        if not latch.active:
            return "", ""
        flags = "|".join(f.name for f in Fault if f and f in latch.flags)
        return flags, latch.first.describe() if latch.first else ""

    def _need_loop(self) -> None:
        if not self.alive:
            raise ConsoleError(self.loop_error or "the control loop is not running")

    # operator requests ------------------------------------------------------------------------
    def enable(self) -> str:
        self._need_loop()
        if self.mode is Mode.FAULT:
            raise ConsoleError("enable refused: a fault is latched, reset it first")
        self.runner.request(Request.ENABLE)
        return self.say("enable requested")

    def disable(self) -> str:
        self._need_loop()
        self._abort("disabled by the operator")
        self.runner.request(Request.DISABLE)
        return self.say("disable requested")

    def estop(self) -> str:
        """Works in any state: the runner takes it on its next tick whatever else is queued."""
        if self.runner is not None:
            self.runner.estop()
        text = self.say("EMERGENCY STOP", "error")
        self._abort("emergency stop")
        return text

    def reset(self) -> str:
        self._need_loop()
        if self.mode is not Mode.FAULT:
            raise ConsoleError("reset refused: no fault latched")
        self.runner.request(Request.RESET)
        return self.say("reset requested: the controller goes to disabled; enable again to move")

    def run_move(self) -> str:
        return self._begin("move", [self.move.position])

    def run_sweep(self) -> str:
        return self._begin("sweep", list(range(len(self.stops))))

    def _begin(self, kind: str, positions: list[int]) -> str:
        self._need_loop()
        if self.seq is not None:
            raise ConsoleError(f"{kind} refused: a {self.seq.kind} is running")
        if self.mode is not Mode.IDLE:
            raise ConsoleError(f"{kind} refused: controller is {self.mode.value}, not idle (enable first)")
        self.seq = Sequence(kind, positions)
        self.advance()
        return self.say(f"{kind} started ({len(positions)} stop{'s' if len(positions) > 1 else ''})")

    def _abort(self, why: str) -> None:
        if self.seq is not None:
            self.say(
                f"{self.seq.kind} aborted at stop {self.seq.i + 1}/{len(self.seq.positions)}: {why}", "error"
            )
            self.seq = None

    def save_baseline(self) -> str:
        if self.result is None:
            raise ConsoleError("no result yet: run a test move or a sweep first")
        self.baseline = self.result
        return self.say(f"baseline saved: {self.result.kind} of {self.result.n}")

    def cycle_trigger(self) -> str:
        i = TRIGGERS.index(self.capture.trigger)
        trig = TRIGGERS[(i + 1) % len(TRIGGERS)]
        self.capture = replace(self.capture, trigger=trig)
        if trig != "off" and self.session.probe is None:
            return self.say(
                f"capture trigger: {trig}: a link capture (this backend does not measure the end "
                "effector: the capture holds the command, the motor encoders as read over the link "
                "and the following error, not a measurement set)"
            )
        return self.say(f"capture trigger: {trig}")

    # the sequencer (UI thread, at screen rate) -------------------------------------------------
    def poll(self) -> None:
        """Consume loop events, advance a running test; cheap, never blocks."""
        self.advance()

    def _events(self) -> list[tuple]:
        ev = self.ring.events
        n = len(ev)
        new = ev[self._ev : n]
        self._ev = n
        return new

    def advance(self) -> None:
        events = self._events() if self.runner is not None else []
        for kind, _n, detail in events:
            if kind == "refused":
                self.say(detail, "error")
        first = self.runner.state.latch.first if self.runner is not None else None
        if first is not None and first is not self._fault_seen:
            self.say(f"FAULT {first.describe()}", "error")
        self._fault_seen = first
        seq = self.seq
        if seq is None:
            return
        for kind, n, detail in events:
            if kind == "refused":
                self._abort(detail)
                return
            if kind == "start" and seq.phase in ("approach", "move") and seq.start_n is None:
                want = seq.start if seq.phase == "approach" else seq.target
                if _same(detail, want):
                    seq.start_n = n
            if kind == "complete" and seq.start_n is not None and seq.complete_n is None:
                seq.complete_n = n
        if self.mode is Mode.FAULT:
            self._abort(self.fault_text()[1] or "fault")
            return
        if self.mode is not Mode.IDLE and self.mode is not Mode.MOVING:
            self._abort(f"controller is {self.mode.value}")
            return
        count = self.ring.count
        period = self.cfg.period_s
        if (
            seq.phase in ("approach", "move")
            and seq.start_n is None
            and count - seq.requested_n > START_TIMEOUT_S / period
        ):
            self._abort("the move did not start")
            return
        if seq.phase == "next":
            if seq.i >= len(seq.positions):
                self._finish()
                return
            stop = self.stops[seq.positions[seq.i]]
            seq.start, seq.target = standard_targets(
                self.robot, stop, replace(STANDARD_MOVE, t_deg=self.move.t_deg)
            )
            seq.start_n = seq.complete_n = None
            hold = self.runner.state.hold_rad
            off = max(
                abs(h - s) * a.counts_per_rad for h, s, a in zip(hold, seq.start, self.cfg.axes, strict=True)
            )
            if off > 2:
                self._request_move(seq, "approach", seq.start)
            else:
                seq.phase, seq.wait_until = "dwell", count
        if seq.phase == "approach" and seq.complete_n is not None:
            seq.phase, seq.wait_until = "dwell", seq.complete_n + round(self.move.dwell_s / period)
        if seq.phase == "dwell" and count >= seq.wait_until and self.mode is Mode.IDLE:
            seq.start_n = seq.complete_n = None
            self._request_move(seq, "move", seq.target)
        if seq.phase == "move" and seq.complete_n is not None:
            end = seq.complete_n + round(self.move.record_s / period)
            cap = self.capture
            if cap.trigger != "off":
                trig = seq.start_n if cap.trigger == "start" else seq.complete_n
                end = max(end, trig + cap.post)
            seq.phase, seq.wait_until = "record", end
        if seq.phase == "record" and count >= seq.wait_until:
            self._record(seq)
            seq.i += 1
            seq.phase = "next"

    def _request_move(self, seq: Sequence, phase: str, targets) -> None:
        seq.phase = phase
        seq.requested_n = self.ring.count
        self.runner.request(Request.MOVE, tuple(targets))

    def _record(self, seq: Sequence) -> None:
        period = self.cfg.period_s
        pos = seq.positions[seq.i]
        stop = self.stops[pos]
        rec_n = round(self.move.record_s / period)
        after = self.ring.window(seq.complete_n, seq.complete_n + rec_n)
        mm = after[:, CH["laser_mm"]]
        amp = sett = settled = None
        if self.session.probe is not None and np.all(np.isfinite(mm)) and mm.size:
            r = residual(mm, period, PAPER_SETTLING_THRESHOLD_MM)
            amp, sett, settled = r.amplitude_mm, r.settling_s * 1e3, r.settled
        res = MoveResult(pos, stop, (seq.complete_n - seq.start_n) * period, amp, sett, settled)
        seq.results.append(res)
        if self.capture.trigger != "off":
            self._capture(seq, stop)

    def _capture(self, seq: Sequence, stop: int) -> None:
        cap = self.capture
        trig = seq.start_n if cap.trigger == "start" else seq.complete_n
        first, last = trig - cap.pre, trig + cap.post
        rows = self.ring.window(first, last)
        first = last - len(rows)
        n = np.arange(first, last)
        if self.session.probe is None:
            self._capture_link(seq, stop, rows, n)
            return
        if not np.all(np.isfinite(rows[:, [CH["theta2"], CH["theta_ee"]]])):
            self.say("capture skipped: the end effector was not measured for the whole window", "error")
            return
        cpr = self.cfg.axes[1].counts_per_rad
        r_cmd = rows[:, CH["cmd_R"]] * cpr
        self.pending.append(
            Run(
                run=len(self.pending) + 1,
                stop_counts=stop,
                phi_rad=self.robot.phi(seq.target[1]),
                t_s=(n - seq.complete_n) * self.cfg.period_s,
                theta2_rad=rows[:, CH["theta2"]],
                theta_ee_rad=rows[:, CH["theta_ee"]],
                extra={
                    "cmd_counts": r_cmd,
                    "enc_counts": np.round(r_cmd - rows[:, CH["ferr_R"]]),
                    "tip_mm": rows[:, CH["laser_mm"]],
                    "torque_cmd": rows[:, CH["torque_R"]],
                },
                run_columns={"position": str(seq.positions[seq.i]), "trigger": cap.trigger},
            )
        )
        self.say(f"captured run {len(self.pending)} (stop {stop}, {len(rows)} samples)")

    def _capture_link(self, seq: Sequence, stop: int, rows: np.ndarray, n: np.ndarray) -> None:
        """A capture without an end-effector sensor: the link's own signals (``link_capture``)."""
        torque = self.session.link.command_mode is CommandMode.TORQUE
        cpr = {ax: a.counts_per_rad for ax, a in zip("TR", self.cfg.axes, strict=True)}
        scale = {"cmd": cpr, "enc": cpr, "ferr": {"T": 1.0, "R": 1.0}, "torque": {"T": 1.0, "R": 1.0}}
        ring = {"cmd": "cmd", "enc": "pos", "ferr": "ferr", "torque": "torque"}
        cols = {}
        for name, _, _ in columns_for(torque):
            sig, ax = name.split("_")
            cols[name] = rows[:, CH[f"{ring[sig]}_{ax}"]] * scale[sig][ax]
        run = LinkRun(
            len(self.pending) + 1,
            seq.positions[seq.i],
            stop,
            self.capture.trigger,
            (n - seq.complete_n) * self.cfg.period_s,
            cols,
        )
        self.pending.append(run)
        self.say(
            f"captured run {run.run} (stop {stop}, {len(rows)} samples): link signals only "
            "(command, motor encoders, following error; no end-effector measurement)"
        )

    def _finish(self) -> None:
        seq = self.seq
        self.seq = None
        self.results = seq.results
        self.result = Figures.of(seq.kind, seq.results)
        f = self.result
        amp = "n/a" if f.amplitude_mm is None else f"{f.amplitude_mm:.3f} mm p-p"
        self.say(f"{seq.kind} done: {amp}, completion {f.completion_s:.3f} s")

    # captures ----------------------------------------------------------------------------------
    def write_capture(self) -> Path:
        if not self.pending:
            raise ConsoleError("nothing captured: set a trigger (F8) and run a move or a sweep")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        folder = self.captures_dir / f"console-{stamp}"
        k = 1
        while folder.exists():
            k += 1
            folder = self.captures_dir / f"console-{stamp}-{k}"
        if isinstance(self.pending[0], LinkRun):
            return self._write_link_capture(folder)
        g = self.robot.geometry
        mset = MeasurementSet(
            sample_period_s=self.cfg.period_s,
            geometry=Geometry(**asdict(g)),
            runs=self.pending,
            laser_radius_m=self.robot.laser_radius_m,
            counts_per_inch=COUNTS_PER_INCH,
            tooth_spans_counts={"B2": PAPER_TOOTH_SPAN_COUNTS},
            description=f"scara console capture: {self.robot.name} over {self.session.name}, "
            f"trigger {self.capture.trigger}, t_deg {self.move.t_deg:g}",
            meta_extra={
                "source": "scara console",
                "backend": self.session.name,
                "robot": self.robot.name,
                "controller": ccfg.to_dict(self.cfg),
            },
        )
        self.captures_dir.mkdir(parents=True, exist_ok=True)

        def write(tmp: Path) -> None:
            write_set(tmp, mset)
            read_set(tmp)  # the set must read back before it is renamed into place

        save_folder_atomic(folder, write)
        n = len(self.pending)
        self.pending = []
        self.last_capture_dir = folder
        self.say(f"wrote {n} run{'s' if n > 1 else ''} to {folder}")
        return folder

    def _write_link_capture(self, folder: Path) -> Path:
        runs = self.pending
        meta = {
            "source": "scara console",
            "backend": self.session.name,
            "robot": self.robot.name,
            "period_s": self.cfg.period_s,
            "trigger": self.capture.trigger,
            "controller": ccfg.to_dict(self.cfg),
        }
        self.captures_dir.mkdir(parents=True, exist_ok=True)
        save_folder_atomic(folder, lambda tmp: write_link_capture(tmp, runs, meta), what="capture")
        self.pending = []
        self.last_capture_dir = folder
        n = len(runs)
        runs_text = f"{n} run{'s' if n > 1 else ''}"
        self.say(f"wrote {runs_text} of link signals (no end-effector measurement) to {folder}")
        return folder

    # configuration -----------------------------------------------------------------------------
    def idle_reason(self) -> str:
        """Why a configuration change is refused now ("" when it may be applied)."""
        if not self.alive:
            return self.loop_error or "the control loop is not running"
        if self.seq is not None:
            return f"a {self.seq.kind} is running"
        if self.mode is Mode.FAULT:
            return "a fault is latched: reset it first"
        if self.mode not in (Mode.DISABLED, Mode.IDLE):
            return f"the arm is {self.mode.value}"
        return ""

    def apply(self, texts: dict[str, str]) -> str:
        """Validate the whole form, then (only if idle) swap config and settings in one go."""
        new_cfg, new_move, new_cap = build_settings(self.cfg, self.move, self.capture, texts, self.ring.size)
        check_reach(new_cfg, self.robot, new_move)
        return self._swap(new_cfg, new_move, new_cap, "applied")

    def _swap(
        self, new_cfg: ControllerConfig, new_move: MoveSettings, new_cap: CaptureSettings, verb: str
    ) -> str:
        why = self.idle_reason()
        if why:
            raise ConsoleError(f"not applied: {why}; changes apply only while the arm is idle")
        if new_cap.trigger != "off" and self.session.probe is None:
            new_cap = replace(new_cap, trigger="off")
        changes = config_diff(self.cfg, new_cfg)
        self.move, self.capture = new_move, new_cap
        note = ""
        if changes:
            if self.mode is Mode.IDLE:  # let the running loop disable the drives first
                self.runner.request(Request.DISABLE)
                deadline = time.monotonic() + 1.0
                while self.mode is not Mode.DISABLED and time.monotonic() < deadline:
                    time.sleep(0.002)
                note = "; drives disabled by the swap, enable again (F2)"
            self._stop_runner()
            self.advance()  # consume the old runner's last events
            self.cfg = new_cfg
            self.start()
        text = ", ".join(changes) if changes else "controller config unchanged"
        return self.say(f"{verb}: {text}{note}")

    def save_config(self) -> str:
        bak = save_atomic(self.config_path, ccfg.dumps(self.cfg))
        return self.say(f"saved {self.config_path}" + (f" (previous kept as {bak})" if bak else ""))

    def restore_config(self) -> str:
        cfg = load_config(str(self.config_path))
        note = ""
        if cfg.period_s != self.cfg.period_s:  # the backend fixes the cycle (Modbus) and plant dt
            note = f" (loop.period_s kept at {self.cfg.period_s:g} s, set by the backend)"
            cfg = replace(cfg, period_s=self.cfg.period_s)
        check_reach(cfg, self.robot, self.move)
        return self._swap(cfg, self.move, self.capture, f"restored {self.config_path}") + note

    def close(self) -> None:
        """Disable through the loop, stop it, close the backend (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.seq = None
        if self.alive:
            self.runner.request(Request.DISABLE)
            deadline = time.monotonic() + 0.5
            while self.mode not in (Mode.DISABLED, Mode.FAULT) and time.monotonic() < deadline:
                time.sleep(0.002)
        self._stop_runner()
        self.session.close()


def _same(a, b) -> bool:
    return (
        a is not None
        and b is not None
        and len(a) == len(b)
        and all(abs(x - y) < 1e-9 for x, y in zip(a, b, strict=True))
    )


def default_options(
    backend: str, lateness_ms: float | None, fifo: int | None, period_s: float | None = None
) -> RtOptions:
    """Emulated backends step their plant once per tick whatever the wall clock does, so the
    lateness fault is effectively off for them; real drives keep the runner's bound, or, given
    the link's cycle ``period_s``, the deployment options of that cycle
    (``tools.runners.realtime_move.deployment_options``: catch up, half a cycle)."""
    base = RtOptions()
    emulated = backend.partition("?")[0] in EMULATED  # modbus-rtu-emu?mode=profile is emulated
    if not emulated and period_s is not None:
        base = deployment_options(period_s)
    if lateness_ms is None:
        lateness_ms = 1000.0 if emulated else base.lateness_bound_s * 1e3
    return replace(
        base, lateness_bound_s=lateness_ms / 1e3, fifo_priority=fifo, timer_slack_ns=1 if fifo else None
    )


#: The GIL hand-over interval while the console runs (Python's default is 5 ms): the loop thread
#: waits at most about this long for the UI thread to let go (measured: docs/console.md).
SWITCH_INTERVAL_S = 0.0005
#: How long closing waits for the control loop's thread to end (see ``_stop_runner``).
STOP_JOIN_S = 30.0


def set_switch_interval() -> float:
    old = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    return old


DEFAULT_CONFIG = "scara-console.toml"


def build_engine(
    backend: str,
    robot_name: str,
    preset: str,
    config_path: str | None,
    captures: str = "captures",
    lateness_ms: float | None = None,
    fifo: int | None = None,
    connect_s: float = 0.0,
) -> ConsoleEngine:
    """Open the backend and start the loop; every bad input is a UserError, before the screen.
    ``connect_s``: how long a real link keeps trying (``open_backend``; 0: one try)."""
    robot = get_robot(robot_name)
    path = config_path or DEFAULT_CONFIG
    try:
        cfg = load_config(path) if config_path and os.path.exists(path) else controller_config(robot, preset)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    if lateness_ms is not None and not 0.01 <= lateness_ms <= 10000:
        raise UserError(f"--lateness-ms must be between 0.01 and 10000, got {lateness_ms}")
    start, _ = standard_targets(robot, stop_positions_counts(robot)[0])
    try:
        session = open_backend(backend, robot, cfg, start, connect_s=connect_s, fifo=fifo)
    except UserError:
        raise
    except Exception as exc:  # a bus that does not answer, a port that does not open
        raise UserError(f"cannot open backend {backend!r}: {type(exc).__name__}: {exc}") from None
    try:
        engine = ConsoleEngine(
            session,
            robot,
            default_options(backend, lateness_ms, fifo, session.cfg.period_s),
            config_path=path,
            captures_dir=captures,
            preset="" if config_path and os.path.exists(path) else preset,
        )
    except (ConfigError, ConsoleError) as exc:
        session.close()
        raise UserError(str(exc)) from None
    engine.start()
    return engine
