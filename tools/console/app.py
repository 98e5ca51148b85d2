"""The console's Textual screen: plots, readouts, the parameter form and keys, over a ``ConsoleEngine``."""

from __future__ import annotations

import numpy as np
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Button, Footer, Header, Input, Label, ProgressBar, Static

from controller.config import ConfigError
from controller.loop import Mode
from sim_backend.measurement import MeasurementError
from tools.console.engine import (
    CH,
    CHANNELS,
    FORM_AXIS_KEYS,
    ConsoleEngine,
    ConsoleError,
    form_values,
    improvement,
)

# ==============================================================================================
# The screen
# ==============================================================================================
WINDOW_S = 4.0  # seconds of history in the plots
FRAME_S = 1 / 12  # screen refresh: the UI reads the ring this often
_DOTS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]])


def braille(traces: list[np.ndarray], width: int, height: int) -> tuple[np.ndarray, np.ndarray, float, float]:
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

    def __init__(self, title: str, unit: str, names: tuple[str, ...], colors: tuple[str, ...], **kw) -> None:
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
            yield Static(
                f"Reset the latched fault?\n\nFirst cause: {self.cause}\n\n"
                "The controller goes to DISABLED; enable again to move."
            )
            with Horizontal():
                yield Button("Reset (y)", variant="error", id="yes")
                yield Button("Cancel (n)", variant="primary", id="no")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "yes")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


MODE_STYLE = {
    Mode.DISABLED: "bold white on grey30",
    Mode.ENABLING: "bold black on yellow",
    Mode.IDLE: "bold black on green",
    Mode.MOVING: "bold black on dark_orange",
    Mode.STOPPING: "bold black on magenta",
    Mode.FAULT: "bold white on red",
}
FORM_RIGHT = (
    ("tau_s", "smoother.tau_s"),
    ("smoother", "smoother.enabled"),
    ("T deg", "move.t_deg"),
    ("stop #", "move.position"),
    ("record s", "move.record_s"),
    ("pre", "capture.pre"),
    ("post", "capture.post"),
)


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
        self.sub_title = f"{engine.robot.name} over {engine.session.name}" + (
            f", preset {engine.preset}" if engine.preset else ""
        )

    # layout -----------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with Vertical(id="plots"):
            for ax in ("T", "R"):
                yield Scope(
                    f"{ax} command & position",
                    "rad",
                    ("cmd", "pos"),
                    ("bright_blue", "bright_green"),
                    id=f"s-pos-{ax}",
                    classes="pos",
                )
                yield Scope(
                    f"{ax} following error",
                    "counts",
                    ("ferr",),
                    ("yellow",),
                    id=f"s-ferr-{ax}",
                    classes="small",
                )
                yield Scope(
                    f"{ax} motor command",
                    "N m",
                    ("torque",),
                    ("magenta",),
                    id=f"s-torque-{ax}",
                    classes="small",
                )
            yield Scope(
                "end effector (laser)", "mm", ("tip",), ("bright_red",), id="s-laser", classes="laser"
            )
        with Vertical(id="side"):
            yield Static(id="status", classes="panel")
            yield Static(id="readouts", classes="panel")
            with Vertical(id="form", classes="panel"):
                with Horizontal(classes="row"):
                    yield Label("", classes="lab")
                    yield Label(" T", classes="cell")
                    yield Label(" R", classes="cell")
                for k, (right_label, right_key) in zip(FORM_AXIS_KEYS + ("",), FORM_RIGHT, strict=False):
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
        titles = {
            "status": "state",
            "readouts": "readouts",
            "form": "parameters (F7 apply)",
            "test": "test move / sweep",
            "capture": "capture",
            "log": "messages",
        }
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
        return {
            key: self.query_one(f"#{_fid(key)}", Input).value for key in form_values(e.cfg, e.move, e.capture)
        }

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
                [cmd, pos], f"cmd {cur[CH[f'cmd_{ax}']]:.4f}  pos {cur[CH[f'pos_{ax}']]:.4f}"
            )
            self.query_one(f"#s-ferr-{ax}", Scope).show(
                [rows[:, CH[f"ferr_{ax}"]]], f"{cur[CH[f'ferr_{ax}']]:+.1f}"
            )
            self.query_one(f"#s-torque-{ax}", Scope).show(
                [rows[:, CH[f"torque_{ax}"]]], f"{cur[CH[f'torque_{ax}']]:+.4f}"
            )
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
        t.append(
            " LOOP STOPPED " if not e.alive else f" {mode.name} ",
            style="bold white on red" if not e.alive else MODE_STYLE[mode],
        )
        if e.seq is not None:
            t.append(
                f"  {e.seq.kind} {min(e.seq.i + 1, len(e.seq.positions))}/"
                f"{len(e.seq.positions)}: {e.seq.phase}",
                style="bold",
            )
        flags, cause = e.fault_text()
        t.append("\nfaults: ")
        t.append(flags or "none", style="bold red" if flags else "green")
        if cause:
            t.append(f"\nfirst: {cause}", style="red")
        st = e.runner.state
        t.append(
            f"\n{e.session.name}, {e.cfg.period_s * 1e3:g} ms cycle, "
            f"smoother {'on' if st.cfg.smoother.enabled else 'off'}, "
            f"{e.ring.count} samples",
            style="dim",
        )
        self.query_one("#status", Static).update(t)

    def draw_readouts(self, cur: np.ndarray) -> None:
        t = Text(f"{'':3}{'cmd rad':>12}{'pos rad':>12}{'ferr cnt':>10}{'torque Nm':>11}\n", style="dim")
        for ax in ("T", "R"):
            t.append(
                f"{ax:3}{cur[CH[f'cmd_{ax}']]:12.4f}{cur[CH[f'pos_{ax}']]:12.4f}"
                f"{cur[CH[f'ferr_{ax}']]:10.1f}{cur[CH[f'torque_{ax}']]:11.4f}\n"
            )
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
            t.append(
                f"move: T {e.move.t_deg:g} deg to stop #{e.move.position} "
                f"({e.stops[e.move.position]} counts)\n",
                style="dim",
            )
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
        t = Text(
            f"trigger {c.trigger}, pre {c.pre} / post {c.post} samples, {len(e.pending)} run(s) to write\n"
        )
        t.append(f"to {e.last_capture_dir or e.captures_dir}", style="dim")
        self.query_one("#capture", Static).update(t)

    def draw_log(self) -> None:
        t = Text()
        for level, msg in self.engine.messages[-12:]:
            t.append(msg + "\n", style="red" if level == "error" else "")
        self.query_one("#log", Static).update(t)
