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
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Button, Footer, Header, Input, Label, ProgressBar, Static

from controller import config as ccfg
from controller.config import ConfigError, ControllerConfig
from controller.faults import Fault
from controller.loop import Mode, Request
from sim_backend.measurement import Geometry, MeasurementError, MeasurementSet, Run, read_set, write_set
from sim_backend.metrics import residual
from sim_backend.robots import (
    COUNTS_PER_INCH,
    PAPER_SETTLING_THRESHOLD_MM,
    PAPER_TOOTH_SPAN_COUNTS,
    RobotParams,
)
from tools.backends import EMULATED, Session
from tools.rtloop import RealTimeRunner, RtOptions
from tools.simrun import STANDARD_MOVE, standard_targets, stop_positions_counts


class ConsoleError(Exception):
    """A request the console refuses, with the reason a person can act on."""


# --- the capture ring ------------------------------------------------------------------------
CHANNELS = ("cmd_T", "cmd_R", "pos_T", "pos_R", "ferr_T", "ferr_R", "torque_T", "torque_R",
            "theta2", "theta_ee", "laser_mm")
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
            buf[n % size] = (c[0], c[1], c[0] - e[0] / cpr_t, c[1] - e[1] / cpr_r, e[0], e[1],
                             q[0], q[1], th2, thee, mm)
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
    """The test move: the standard wafer move (tools.simrun.STANDARD_MOVE) with these changes."""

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
        raise ConfigError(f"{key} = {text.strip()} is out of range: allowed a {kind} >= {lo:g} "
                          f"and <= {hi:g}")
    return int(v) if whole else v


def build_settings(cfg: ControllerConfig, move: MoveSettings, cap: CaptureSettings,
                   texts: dict[str, str], ring_size: int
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
        raise ConfigError(f"capture.pre + capture.post = {new_cap.pre + new_cap.post} samples is "
                          f"over half the capture ring ({ring_size // 2} samples)")
    return new_cfg, new_move, new_cap


def check_reach(cfg: ControllerConfig, robot: RobotParams, move: MoveSettings) -> None:
    """Every move the console may command (start and the 16 stops) inside the axis limits."""
    for stop in stop_positions_counts(robot):
        start, target = standard_targets(robot, stop, replace(STANDARD_MOVE, t_deg=move.t_deg))
        for pose, what in ((start, "start"), (target, f"stop {stop}")):
            for a, x in zip(cfg.axes, pose, strict=True):
                if not a.min_rad <= x <= a.max_rad:
                    raise ConfigError(f"move.t_deg = {move.t_deg:g}: the {what} puts axis {a.name} "
                                      f"at {x:.6g} rad, outside [{a.min_rad:.6g}, {a.max_rad:.6g}]")


def config_diff(old: ControllerConfig, new: ControllerConfig) -> list[str]:
    a, b = ccfg.to_dict(old), ccfg.to_dict(new)
    out = []
    for sec in ("loop", "smoother"):
        out += [f"{sec}.{k} {a[sec][k]} -> {b[sec][k]}" for k in a[sec] if a[sec][k] != b[sec][k]]
    for name in a["axis"]:
        out += [f"axis.{name}.{k} {a['axis'][name][k]:g} -> {b['axis'][name][k]:g}"
                for k in a["axis"][name] if a["axis"][name][k] != b["axis"][name][k]]
    return out


# --- saving the configuration ----------------------------------------------------------------
def save_atomic(path: str | Path, text: str) -> Path | None:
    """Write ``text`` to ``path`` so that a crash at any point leaves the old file or the new one.

    A temporary file in the same folder is written and fsynced, the previous file is copied to
    ``PATH.bak`` (itself through a temporary and ``os.replace``), then ``os.replace`` puts the new
    file in place and the folder is fsynced.  Returns the backup's path (None if there was no
    previous file)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    bak = None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
            bak = path.with_name(path.name + ".bak")
            fd2, tmp_bak = tempfile.mkstemp(prefix=f".{bak.name}.", suffix=".tmp", dir=folder)
            os.close(fd2)
            try:
                shutil.copyfile(path, tmp_bak)
                with open(tmp_bak, "rb") as fh:
                    os.fsync(fh.fileno())
                os.replace(tmp_bak, bak)
            except BaseException:
                Path(tmp_bak).unlink(missing_ok=True)
                raise
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return bak
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    return bak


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
        return Figures(kind, len(results), float(np.mean(amps)) if amps else None,
                       float(np.mean(sets)) if sets else None,
                       float(np.mean([r.completion_s for r in results])))


def improvement(base: Figures, now: Figures) -> dict[str, float | None]:
    """Relative improvement (base - now) / base per figure (positive = better); completion in ms."""
    def rel(b, n):
        if b is None or n is None or b == 0:
            return None
        return (b - n) / b

    return {"amplitude": rel(base.amplitude_mm, now.amplitude_mm),
            "settling": rel(base.settling_ms, now.settling_ms),
            "completion_ms": (now.completion_s - base.completion_s) * 1e3}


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

    def __init__(self, session: Session, robot: RobotParams, opts: RtOptions | None = None,
                 move: MoveSettings | None = None, capture: CaptureSettings | None = None,
                 config_path: str | Path = "scara-console.toml",
                 captures_dir: str | Path = "captures", preset: str = "") -> None:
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
        self.pending: list[Run] = []  # captured runs not yet written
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
        self._thread = threading.Thread(target=self._loop, args=(runner, self._stop),
                                        name="scara-loop", daemon=True)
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
        self._thread.join(5.0)
        if self._thread.is_alive():
            raise ConsoleError("the control loop did not stop within 5 s")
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
            raise ConsoleError(f"{kind} refused: controller is {self.mode.value}, not idle "
                               f"(enable first)")
        self.seq = Sequence(kind, positions)
        self.advance()
        return self.say(f"{kind} started ({len(positions)} stop{'s' if len(positions) > 1 else ''})")

    def _abort(self, why: str) -> None:
        if self.seq is not None:
            self.say(f"{self.seq.kind} aborted at stop {self.seq.i + 1}/{len(self.seq.positions)}: "
                     f"{why}", "error")
            self.seq = None

    def save_baseline(self) -> str:
        if self.result is None:
            raise ConsoleError("no result yet: run a test move or a sweep first")
        self.baseline = self.result
        return self.say(f"baseline saved: {self.result.kind} of {self.result.n}")

    def cycle_trigger(self) -> str:
        i = TRIGGERS.index(self.capture.trigger)
        trig = TRIGGERS[(i + 1) % len(TRIGGERS)]
        if trig != "off" and self.session.probe is None:
            raise ConsoleError("capture refused: this backend does not measure the end effector "
                               "(a measurement set needs theta_ee)")
        self.capture = replace(self.capture, trigger=trig)
        return self.say(f"capture trigger: {trig}")

    # the sequencer (UI thread, at screen rate) -------------------------------------------------
    def poll(self) -> None:
        """Consume loop events, advance a running test; cheap, never blocks."""
        self.advance()

    def _events(self) -> list[tuple]:
        ev = self.ring.events
        n = len(ev)
        new = ev[self._ev:n]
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
        if seq.phase in ("approach", "move") and seq.start_n is None \
                and count - seq.requested_n > START_TIMEOUT_S / period:
            self._abort("the move did not start")
            return
        if seq.phase == "next":
            if seq.i >= len(seq.positions):
                self._finish()
                return
            stop = self.stops[seq.positions[seq.i]]
            seq.start, seq.target = standard_targets(self.robot, stop,
                                                     replace(STANDARD_MOVE, t_deg=self.move.t_deg))
            seq.start_n = seq.complete_n = None
            hold = self.runner.state.hold_rad
            off = max(abs(h - s) * a.counts_per_rad
                      for h, s, a in zip(hold, seq.start, self.cfg.axes, strict=True))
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
        if not np.all(np.isfinite(rows[:, [CH["theta2"], CH["theta_ee"]]])):
            self.say("capture skipped: the end effector was not measured for the whole window",
                     "error")
            return
        cpr = self.cfg.axes[1].counts_per_rad
        r_cmd = rows[:, CH["cmd_R"]] * cpr
        self.pending.append(Run(
            run=len(self.pending) + 1, stop_counts=stop, phi_rad=self.robot.phi(seq.target[1]),
            t_s=(n - seq.complete_n) * self.cfg.period_s,
            theta2_rad=rows[:, CH["theta2"]], theta_ee_rad=rows[:, CH["theta_ee"]],
            extra={"cmd_counts": r_cmd, "enc_counts": np.round(r_cmd - rows[:, CH["ferr_R"]]),
                   "tip_mm": rows[:, CH["laser_mm"]], "torque_cmd": rows[:, CH["torque_R"]]},
            run_columns={"position": str(seq.positions[seq.i]), "trigger": cap.trigger}))
        self.say(f"captured run {len(self.pending)} (stop {stop}, {len(rows)} samples)")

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
        g = self.robot.geometry
        mset = MeasurementSet(
            sample_period_s=self.cfg.period_s, geometry=Geometry(**asdict(g)), runs=self.pending,
            laser_radius_m=self.robot.laser_radius_m, counts_per_inch=COUNTS_PER_INCH,
            tooth_spans_counts={"B2": PAPER_TOOTH_SPAN_COUNTS},
            description=f"scara console capture: {self.robot.name} over {self.session.name}, "
                        f"trigger {self.capture.trigger}, t_deg {self.move.t_deg:g}",
            meta_extra={"source": "scara console", "backend": self.session.name,
                        "robot": self.robot.name, "controller": ccfg.to_dict(self.cfg)})
        write_set(folder, mset)
        read_set(folder)  # the set must read back before it is reported written
        n = len(self.pending)
        self.pending = []
        self.last_capture_dir = folder
        self.say(f"wrote {n} run{'s' if n > 1 else ''} to {folder}")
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
        new_cfg, new_move, new_cap = build_settings(self.cfg, self.move, self.capture, texts,
                                                    self.ring.size)
        check_reach(new_cfg, self.robot, new_move)
        return self._swap(new_cfg, new_move, new_cap, "applied")

    def _swap(self, new_cfg: ControllerConfig, new_move: MoveSettings, new_cap: CaptureSettings,
              verb: str) -> str:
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
        cfg = ccfg.load(str(self.config_path))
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
    return a is not None and b is not None and len(a) == len(b) and \
        all(abs(x - y) < 1e-9 for x, y in zip(a, b, strict=True))


def default_options(backend: str, lateness_ms: float | None, fifo: int | None) -> RtOptions:
    """Emulated backends step their plant once per tick whatever the wall clock does, so the
    lateness fault is effectively off for them; real drives keep the runner's bound."""
    if lateness_ms is None:
        lateness_ms = 1000.0 if backend in EMULATED else RtOptions().lateness_bound_s * 1e3
    return RtOptions(lateness_bound_s=lateness_ms / 1e3, fifo_priority=fifo,
                     timer_slack_ns=1 if fifo else None)


#: The GIL hand-over interval while the console runs (Python's default is 5 ms): the loop thread
#: waits at most about this long for the UI thread to let go (measured: docs/console.md).
SWITCH_INTERVAL_S = 0.0005


def set_switch_interval() -> float:
    old = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    return old


# ==============================================================================================
# The screen
# ==============================================================================================
WINDOW_S = 4.0  # seconds of history in the plots
FRAME_S = 1 / 12  # screen refresh: the UI reads the ring this often
_DOTS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]])


def braille(traces: list[np.ndarray], width: int, height: int
            ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Braille-dot plot of ``traces`` in a ``width`` x ``height`` cell box.

    Each cell holds 2 x 4 dots; each dot column shows the min..max of the samples that fall in
    it (so a vibration faster than the column pitch shows as its envelope).  Returns the
    character codes (offset from U+2800), the index of the trace drawn last in each cell (-1 if
    none), and the common y range (lo, hi)."""
    xs, ys = 2 * width, 4 * height
    vals = [np.asarray(t, dtype=float) for t in traces]
    finite = np.concatenate([v[np.isfinite(v)] for v in vals] or [np.empty(0)])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if hi - lo < 1e-12:
        pad = max(abs(lo) * 1e-6, 1e-9)
        lo, hi = lo - pad, hi + pad
    codes = np.zeros((height, width), dtype=int)
    owner = np.full((height, width), -1)
    rows = np.arange(ys)[:, None]
    for k, v in enumerate(vals):
        if v.size < xs:
            v = np.concatenate([np.full(xs - v.size, np.nan), v])
        starts = np.linspace(0, v.size, xs + 1).astype(int)[:-1]
        with np.errstate(all="ignore"):
            vmax = np.fmax.reduceat(v, starts)
            vmin = np.fmin.reduceat(v, starts)
        ok = np.isfinite(vmax)
        top = np.clip(np.round((hi - np.nan_to_num(vmax)) / (hi - lo) * (ys - 1)), 0, ys - 1)
        bot = np.clip(np.round((hi - np.nan_to_num(vmin)) / (hi - lo) * (ys - 1)), 0, ys - 1)
        grid = (rows >= top[None, :]) & (rows <= bot[None, :]) & ok[None, :]
        bits = (grid.reshape(height, 4, width, 2) * _DOTS[None, :, None, :]).sum(axis=(1, 3))
        codes |= bits
        owner[bits > 0] = k
    return codes, owner, lo, hi


class Scope(Widget):
    """A strip chart: a title line with readouts, then the traces in braille dots."""

    DEFAULT_CSS = "Scope { height: 1fr; min-height: 3; }"

    def __init__(self, title: str, unit: str, names: tuple[str, ...], colors: tuple[str, ...],
                 **kw) -> None:
        super().__init__(**kw)
        self.heading, self.unit, self.trace_names, self.trace_colors = title, unit, names, colors
        self.traces: list[np.ndarray] = []
        self.readout = ""
        self.note = ""

    def show(self, traces: list[np.ndarray], readout: str, note: str = "") -> None:
        self.traces, self.readout, self.note = traces, readout, note
        self.refresh()

    def render(self) -> Text:
        w, h = self.size.width, self.size.height
        text = Text(no_wrap=True, overflow="crop")
        text.append(self.heading, style="bold")
        for name, color in zip(self.trace_names, self.trace_colors, strict=True):
            text.append(" ■", style=color)
            text.append(name, style="dim")
        if self.note or not self.traces or h < 2 or w < 4:
            text.append(f"  {self.note or 'no data'}", style="dim italic")
            return text
        codes, owner, lo, hi = braille(self.traces, w, h - 1)
        text.append(f"  {self.readout}  [{lo:.5g} .. {hi:.5g}] {self.unit}")
        for r in range(h - 1):
            text.append("\n")
            c = 0
            while c < w:
                k = owner[r, c]
                e = c
                while e < w and owner[r, e] == k:
                    e += 1
                chunk = "".join(chr(0x2800 + x) if x else " " for x in codes[r, c:e])
                text.append(chunk, style=self.trace_colors[k] if k >= 0 else "")
                c = e
        return text


class ConfirmReset(ModalScreen[bool]):
    """Reset clears the latched faults: asked for on purpose, never by one stray key."""

    DEFAULT_CSS = """
    ConfirmReset { align: center middle; }
    #dialog { width: 70; height: auto; border: thick $error; background: $surface; padding: 1 2; }
    #dialog Horizontal { height: auto; margin-top: 1; }
    #dialog Button { margin-right: 2; }
    """
    BINDINGS = [Binding("y", "answer(True)", "Reset"), Binding("n", "answer(False)", "Cancel")]

    def __init__(self, cause: str) -> None:
        super().__init__()
        self.cause = cause

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Static(f"Reset the latched fault?\n\nFirst cause: {self.cause}\n\n"
                         "The controller goes to DISABLED; enable again to move.")
            with Horizontal():
                yield Button("Reset (y)", variant="error", id="yes")
                yield Button("Cancel (n)", variant="primary", id="no")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "yes")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


MODE_STYLE = {Mode.DISABLED: "bold white on grey30", Mode.ENABLING: "bold black on yellow",
              Mode.IDLE: "bold black on green", Mode.MOVING: "bold black on dark_orange",
              Mode.FAULT: "bold white on red"}
FORM_RIGHT = (("tau_s", "smoother.tau_s"), ("smoother", "smoother.enabled"),
              ("T deg", "move.t_deg"), ("stop #", "move.position"), ("record s", "move.record_s"),
              ("pre", "capture.pre"), ("post", "capture.post"))


def _fid(key: str) -> str:
    return "f-" + key.replace(".", "-")


class ConsoleApp(App):
    """The tuning console on a running ``ConsoleEngine``."""

    TITLE = "scara console"
    ENABLE_COMMAND_PALETTE = False
    CSS = """
    Screen { layout: horizontal; }
    #plots { width: 1fr; padding: 0 1; }
    #side { width: 64; }
    .panel { border: round $primary; height: auto; padding: 0 1; }
    #log { height: 1fr; }
    .row { height: 1; }
    .lab { width: 8; }
    .lab2 { width: 9; margin-left: 2; }
    .cell { width: 11; }
    #progress { height: 1; }
    Scope.pos { height: 3fr; }
    Scope.laser { height: 3fr; }
    Scope.small { height: 2fr; }
    """
    BINDINGS = [
        # escape works even while a field has focus (Textual keeps printable keys such as space
        # for the focused Input); space works everywhere else.
        Binding("escape,space", "estop", "E-STOP", priority=True),
        Binding("f2", "enable", "Enable"),
        Binding("f3", "disable", "Disable", priority=True),
        Binding("f4", "reset", "Reset"),
        Binding("f5", "move", "Move"),
        Binding("f6", "sweep", "Sweep"),
        Binding("f7", "apply", "Apply"),
        Binding("f8", "trigger", "Trigger"),
        Binding("f9", "write_capture", "Write"),
        Binding("f10", "baseline", "Baseline"),
        Binding("ctrl+s", "save_config", "Save"),
        Binding("ctrl+o", "restore_config", "Restore"),
        Binding("ctrl+q", "quit", "Quit", priority=True),
    ]

    def __init__(self, engine: ConsoleEngine) -> None:
        super().__init__()
        self.engine = engine
        self.sub_title = f"{engine.robot.name} over {engine.session.name}" + \
            (f", preset {engine.preset}" if engine.preset else "")

    # layout -----------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with Vertical(id="plots"):
            for ax in ("T", "R"):
                yield Scope(f"{ax} command & position", "rad", ("cmd", "pos"),
                            ("bright_blue", "bright_green"), id=f"s-pos-{ax}", classes="pos")
                yield Scope(f"{ax} following error", "counts", ("ferr",), ("yellow",),
                            id=f"s-ferr-{ax}", classes="small")
                yield Scope(f"{ax} motor command", "N m", ("torque",), ("magenta",),
                            id=f"s-torque-{ax}", classes="small")
            yield Scope("end effector (laser)", "mm", ("tip",), ("bright_red",), id="s-laser",
                        classes="laser")
        with Vertical(id="side"):
            yield Static(id="status", classes="panel")
            yield Static(id="readouts", classes="panel")
            with Vertical(id="form", classes="panel"):
                with Horizontal(classes="row"):
                    yield Label("", classes="lab")
                    yield Label(" T", classes="cell")
                    yield Label(" R", classes="cell")
                for k, (right_label, right_key) in zip(FORM_AXIS_KEYS + ("",), FORM_RIGHT,
                                                       strict=False):
                    with Horizontal(classes="row"):
                        yield Label(k, classes="lab")
                        for ax in ("T", "R"):
                            if k:
                                yield Input(id=_fid(f"axis.{ax}.{k}"), classes="cell", compact=True)
                            else:
                                yield Label("", classes="cell")
                        yield Label(right_label, classes="lab2")
                        yield Input(id=_fid(right_key), classes="cell", compact=True)
            with Vertical(id="test", classes="panel"):
                yield ProgressBar(total=100, show_eta=False, id="progress")
                yield Static(id="results")
            yield Static(id="capture", classes="panel")
            yield Static(id="log", classes="panel")
        yield Footer()

    def on_mount(self) -> None:
        titles = {"status": "state", "readouts": "readouts", "form": "parameters (F7 apply)",
                  "test": "test move / sweep", "capture": "capture", "log": "messages"}
        for wid, title in titles.items():
            self.query_one(f"#{wid}").border_title = title
        self.fill_form()
        self.frame()
        self.set_interval(FRAME_S, self.frame)

    def fill_form(self) -> None:
        e = self.engine
        for key, text in form_values(e.cfg, e.move, e.capture).items():
            self.query_one(f"#{_fid(key)}", Input).value = text

    def form_texts(self) -> dict[str, str]:
        e = self.engine
        return {key: self.query_one(f"#{_fid(key)}", Input).value
                for key in form_values(e.cfg, e.move, e.capture)}

    # every action goes through here: errors are shown, never raised ---------------------------
    def error(self, text: str) -> None:
        self.engine.say(text, "error")
        self.notify(text, severity="error", timeout=8, markup=False)

    def guarded(self, fn, *args):
        try:
            return fn(*args)
        except (ConsoleError, ConfigError, MeasurementError, OSError, ValueError) as exc:
            self.error(str(exc))
        except Exception as exc:  # a bug still must not leave a traceback on the screen
            self.error(f"internal error: {type(exc).__name__}: {exc}")
        return None

    def action_estop(self) -> None:
        self.guarded(self.engine.estop)

    def action_enable(self) -> None:
        self.guarded(self.engine.enable)

    def action_disable(self) -> None:
        self.guarded(self.engine.disable)

    def action_move(self) -> None:
        self.guarded(self.engine.run_move)

    def action_sweep(self) -> None:
        self.guarded(self.engine.run_sweep)

    def action_trigger(self) -> None:
        self.guarded(self.engine.cycle_trigger)

    def action_write_capture(self) -> None:
        self.guarded(self.engine.write_capture)

    def action_baseline(self) -> None:
        self.guarded(self.engine.save_baseline)

    def action_save_config(self) -> None:
        self.guarded(self.engine.save_config)

    def action_apply(self) -> None:
        if self.guarded(self.engine.apply, self.form_texts()) is not None:
            self.fill_form()

    def action_restore_config(self) -> None:
        if self.guarded(self.engine.restore_config) is not None:
            self.fill_form()

    def action_reset(self) -> None:
        e = self.engine
        if not e.alive or e.mode is not Mode.FAULT:
            self.error(e.loop_error or "reset refused: no fault latched")
            return
        cause = e.fault_text()[1]

        def answered(yes: bool | None) -> None:
            if yes:
                self.guarded(e.reset)
            else:
                e.say("reset cancelled")

        self.push_screen(ConfirmReset(cause), answered)

    # the frame --------------------------------------------------------------------------------
    def frame(self) -> None:
        try:
            self.engine.poll()
            self.draw()
        except Exception as exc:
            self.error(f"internal error while drawing: {type(exc).__name__}: {exc}")

    def draw(self) -> None:
        e = self.engine
        period = e.cfg.period_s
        rows = e.ring.last(round(WINDOW_S / period))
        have = rows.shape[0] > 0 and e.ring.count > 0
        cur = rows[-1] if have else np.full(len(CHANNELS), np.nan)
        for ax in ("T", "R"):
            cmd, pos = rows[:, CH[f"cmd_{ax}"]], rows[:, CH[f"pos_{ax}"]]
            self.query_one(f"#s-pos-{ax}", Scope).show(
                [cmd, pos], f"cmd {cur[CH[f'cmd_{ax}']]:.4f}  pos {cur[CH[f'pos_{ax}']]:.4f}")
            self.query_one(f"#s-ferr-{ax}", Scope).show(
                [rows[:, CH[f"ferr_{ax}"]]], f"{cur[CH[f'ferr_{ax}']]:+.1f}")
            self.query_one(f"#s-torque-{ax}", Scope).show(
                [rows[:, CH[f"torque_{ax}"]]], f"{cur[CH[f'torque_{ax}']]:+.4f}")
        laser = self.query_one("#s-laser", Scope)
        if e.session.probe is None:
            laser.show([], "", "not measured on this backend")
        else:
            laser.show([rows[:, CH["laser_mm"]]], f"{cur[CH['laser_mm']]:+.4f}")
        self.draw_status()
        self.draw_readouts(cur)
        self.draw_test()
        self.draw_capture()
        self.draw_log()

    def draw_status(self) -> None:
        e = self.engine
        t = Text()
        mode = e.mode
        t.append(" LOOP STOPPED " if not e.alive else f" {mode.name} ",
                 style="bold white on red" if not e.alive else MODE_STYLE[mode])
        if e.seq is not None:
            t.append(f"  {e.seq.kind} {min(e.seq.i + 1, len(e.seq.positions))}/"
                     f"{len(e.seq.positions)}: {e.seq.phase}", style="bold")
        flags, cause = e.fault_text()
        t.append("\nfaults: ")
        t.append(flags or "none", style="bold red" if flags else "green")
        if cause:
            t.append(f"\nfirst: {cause}", style="red")
        st = e.runner.state
        t.append(f"\n{e.session.name}, {e.cfg.period_s * 1e3:g} ms cycle, "
                 f"smoother {'on' if st.cfg.smoother.enabled else 'off'}, "
                 f"{e.ring.count} samples", style="dim")
        self.query_one("#status", Static).update(t)

    def draw_readouts(self, cur: np.ndarray) -> None:
        t = Text(f"{'':3}{'cmd rad':>12}{'pos rad':>12}{'ferr cnt':>10}{'torque Nm':>11}\n",
                 style="dim")
        for ax in ("T", "R"):
            t.append(f"{ax:3}{cur[CH[f'cmd_{ax}']]:12.4f}{cur[CH[f'pos_{ax}']]:12.4f}"
                     f"{cur[CH[f'ferr_{ax}']]:10.1f}{cur[CH[f'torque_{ax}']]:11.4f}\n")
        if self.engine.session.probe is None:
            t.append("laser: not measured on this backend", style="dim")
        else:
            t.append(f"laser {cur[CH['laser_mm']]:+.4f} mm   theta2 {cur[CH['theta2']]:+.3e} rad")
        self.query_one("#readouts", Static).update(t)

    def draw_test(self) -> None:
        e = self.engine
        bar = self.query_one("#progress", ProgressBar)
        t = Text()
        if e.seq is not None:
            bar.update(total=len(e.seq.positions), progress=len(e.seq.results))
            stop = e.stops[e.seq.positions[min(e.seq.i, len(e.seq.positions) - 1)]]
            t.append(f"{e.seq.kind}: stop {stop} counts, {e.seq.phase}\n")
        else:
            bar.update(total=1, progress=1 if e.result else 0)
            t.append(f"move: T {e.move.t_deg:g} deg to stop #{e.move.position} "
                     f"({e.stops[e.move.position]} counts)\n", style="dim")
        t.append(f"{'':12}{'p-p mm':>9}{'settling ms':>13}{'completion s':>14}\n", style="dim")
        for label, f in (("last", e.result), ("base", e.baseline)):
            if f is None:
                t.append(f"{label:12}-\n", style="dim")
                continue
            amp = "n/a" if f.amplitude_mm is None else f"{f.amplitude_mm:.3f}"
            sett = "n/a" if f.settling_ms is None else f"{f.settling_ms:.0f}"
            t.append(f"{label + ' ' + f.kind:12}{amp:>9}{sett:>13}{f.completion_s:>14.3f}\n")
        if e.result and e.baseline:
            imp = improvement(e.baseline, e.result)
            t.append(f"{'vs base':12}")
            for name, width in (("amplitude", 9), ("settling", 13)):
                v = imp[name]
                if v is None:
                    t.append(f"{'n/a':>{width}}")
                else:
                    t.append(f"{v * 100:>+{width - 2}.1f} %", style="green" if v > 0 else "red")
            t.append(f"{imp['completion_ms']:>+11.0f} ms")
        else:
            t.append("F10 keeps the last result as the baseline", style="dim")
        self.query_one("#results", Static).update(t)

    def draw_capture(self) -> None:
        e = self.engine
        c = e.capture
        t = Text(f"trigger {c.trigger}, pre {c.pre} / post {c.post} samples, "
                 f"{len(e.pending)} run(s) to write\n")
        t.append(f"to {e.last_capture_dir or e.captures_dir}", style="dim")
        self.query_one("#capture", Static).update(t)

    def draw_log(self) -> None:
        t = Text()
        for level, msg in self.engine.messages[-12:]:
            t.append(msg + "\n", style="red" if level == "error" else "")
        self.query_one("#log", Static).update(t)
