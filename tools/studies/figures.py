"""The paper's Figs. 6, 7, 8, 10 and 11 redrawn from the simulator and the controller's own planner.

What each figure is made of:

* Fig. 10 -- the standard move's command (j, a, v, x of T and R at the motor shafts) as
  ``controller.loop.plan_move`` plans it, with and without the acceleration smoother.
* Fig. 11 -- the laser displacement from commanded motion completion at the test station,
  ``original`` against ``smoother``, with the 0.12 mm settling band (Sec. 6.1).
* Fig. 6 -- poles and zeros of theta2(s)/M1(s) of Eq. (5) at the test station's phi, beside
  those of the transfer function the paper prints in Sec. 4.1.
* Fig. 7 -- peak-to-peak residual amplitude over a fine sweep of R stop positions, with the
  tooth-engagement ripple on and off (``amplitude_sweep``).
* Fig. 8 -- the spectrum of that amplitude sequence against period in encoder counts, and its
  dominant period (``dominant_period_counts``), to compare with the 571-count tooth span.

Figures are drawn with matplotlib's object API on ``Figure`` (Agg canvas): no pyplot, no display.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

from controller.loop import plan_move
from sim_backend.physics.arm import transfer_functions
from sim_backend.physics.paper import PAPER_DEN, PAPER_NUM_THETA2
from sim_backend.physics.robots import (
    COUNTS_PER_INCH,
    PAPER_DOMINANT_PERIOD_COUNTS,
    PAPER_SETTLING_THRESHOLD_MM,
    PAPER_TOOTH_SPAN_COUNTS,
    RobotParams,
)
from tools.files import write_atomic
from tools.runners.simulated import simulate_move
from tools.runners.standard import STANDARD_MOVE, controller_config, standard_targets, stop_positions_counts
from tools.studies.parallel import map_jobs

#: Fig. 6's "critical damping ratio region": the sector of damping ratio >= 1/sqrt(2) = 0.707.
CRITICAL_DAMPING_RATIO = 1.0 / math.sqrt(2.0)

#: The fine sweep: 64 stops 24 counts apart span 1512 counts, 2.6 periods of the 571-count tooth
#: span at 23.8 samples per period (a finer grid than Table 2's 0.015 in = 71 counts).
DEFAULT_POSITIONS = 64
DEFAULT_STEP_COUNTS = 24
DEFAULT_WORKERS = 2
#: Zero-padding of the amplitude sequence before its FFT (a smooth spectrum to read a peak off).
FFT_PAD_FACTOR = 64

FILES = {
    "fig10": "fig10_command_profiles.png",
    "fig11": "fig11_vibration_with_without_smoother.png",
    "fig6": "fig6_pole_zero.png",
    "fig7": "fig7_amplitude_vs_position.png",
    "fig8": "fig8_spectrum_over_position.png",
}
DPI = 120
COLORS = {"original": "tab:red", "smoother": "tab:blue", "off": "0.45"}


# --- sweeps and their spectrum ---------------------------------------------------------------
def sweep_stops(
    robot: RobotParams, positions: int = DEFAULT_POSITIONS, step_counts: int = DEFAULT_STEP_COUNTS
) -> list[int]:
    """``positions`` R stop counts ``step_counts`` apart, centred on the test station as Table 2's."""
    return stop_positions_counts(robot, n=positions, step_in=step_counts / COUNTS_PER_INCH)


def _amplitude_mm(job: tuple[RobotParams, str, int]) -> float:
    robot, preset, stop = job
    rec = simulate_move(robot, preset, stop)
    if rec.faults:
        raise RuntimeError(f"{robot.name}/{preset} stop {stop}: {rec.faults}")
    return rec.residual().amplitude_mm


def amplitude_sweep(
    robot: RobotParams, preset: str, stops: Sequence[int], workers: int = DEFAULT_WORKERS
) -> np.ndarray:
    """Peak-to-peak residual amplitude (mm, Sec. 6.1) of the standard move to each R stop count.

    Runs in ``workers`` processes (1: in this one); returns shape (len(stops),), in order.
    """
    jobs = [(robot, preset, int(s)) for s in stops]
    return np.asarray(map_jobs(_amplitude_mm, jobs, workers), dtype=float)


def _uniform_step(stops: Sequence[float]) -> float:
    x = np.asarray(stops, dtype=float)
    if x.ndim != 1 or x.size < 4:
        raise ValueError(f"need at least 4 stop positions, got {x.size}")
    d = np.diff(x)
    if d[0] <= 0 or not np.allclose(d, d[0], rtol=1e-9, atol=1e-9):
        raise ValueError("stop positions must be increasing and equally spaced")
    return float(d[0])


@dataclass(frozen=True)
class PositionSpectrum:
    """Amplitude spectrum of a sequence sampled over position.

    ``freq_per_count`` (cycles per encoder count, > 0) and ``amplitude_mm`` (mm: a sinusoid of
    amplitude A centred on a bin reads A) of the mean-removed, Hann-windowed, zero-padded
    sequence; ``span_counts`` the sweep length, the longest period it resolves.
    """

    freq_per_count: np.ndarray
    amplitude_mm: np.ndarray
    span_counts: float

    @property
    def period_counts(self) -> np.ndarray:
        return 1.0 / self.freq_per_count

    def peak_period_counts(self) -> float:
        """The highest peak with a period no longer than the sweep, by parabolic interpolation
        of the log-amplitude over its three padded bins (exact for a Gaussian lobe); the
        longest resolvable period itself if the spectrum still rises there."""
        f, y = self.freq_per_count, self.amplitude_mm
        ok = np.flatnonzero(f >= 1.0 / self.span_counts)
        i = int(ok[np.argmax(y[ok])])
        if ok[0] < i < ok[-1] and np.all(y[i - 1 : i + 2] > 0):  # an interior maximum
            ym, y0, yp = np.log(y[i - 1 : i + 2])
            den = ym - 2.0 * y0 + yp
            delta = 0.5 * (ym - yp) / den if den < 0 else 0.0
        else:
            delta = 0.0
        df = f[1] - f[0]
        return float(1.0 / (f[i] + delta * df))


def position_spectrum(
    stops: Sequence[float], amps: Sequence[float], pad_factor: int = FFT_PAD_FACTOR
) -> PositionSpectrum:
    """FFT of the mean-removed, Hann-windowed amplitude sequence, zero-padded ``pad_factor`` x."""
    step = _uniform_step(stops)
    y = np.asarray(amps, dtype=float)
    if y.shape != (len(stops),):
        raise ValueError(f"amps has shape {y.shape}, stops {len(stops)} values")
    w = np.hanning(y.size)
    spec = np.fft.rfft((y - y.mean()) * w, n=pad_factor * y.size)
    f = np.fft.rfftfreq(pad_factor * y.size, d=step)
    amp = 2.0 * np.abs(spec) / w.sum()
    return PositionSpectrum(f[1:], amp[1:], span_counts=step * (y.size - 1))


def _sinusoid_cost(x: np.ndarray, y: np.ndarray, freq: float) -> float:
    """Residual sum of squares of the least-squares fit y ~ c0 + c1 x + a cos + b sin (2 pi f x)."""
    ph = 2.0 * np.pi * freq * x
    basis = np.column_stack([np.ones_like(x), x, np.cos(ph), np.sin(ph)])
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    return float(np.sum((y - basis @ coef) ** 2))


def dominant_period_counts(stops: Sequence[float], amps: Sequence[float]) -> float:
    """The dominant period (encoder counts per cycle) of ``amps`` over equally spaced ``stops``.

    The spectrum's highest peak (``position_spectrum``) locates it; a least-squares sinusoid fit
    with free period, offset and linear trend, y = c0 + c1 x + a cos(2 pi x / P) + b sin(...),
    refines P within one unpadded bin of the peak (exact for a sampled sinusoid, and not biased
    by the window's leakage when the sweep holds only a few periods).
    """
    x = np.asarray(stops, dtype=float)
    y = np.asarray(amps, dtype=float)
    spec = position_spectrum(x, y)
    f0 = 1.0 / spec.peak_period_counts()
    xc = (x - x.mean()) / spec.span_counts  # centred and scaled: a well-conditioned basis
    bin_f = 1.0 / spec.span_counts
    lo = max(f0 - bin_f, 0.5 * bin_f)
    hi = min(f0 + bin_f, 0.5 / _uniform_step(x))
    grid = np.linspace(lo, hi, 161)
    costs = [_sinusoid_cost(xc, y, f * spec.span_counts) for f in grid]
    k = int(np.argmin(costs))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    best = scipy.optimize.minimize_scalar(
        lambda f: _sinusoid_cost(xc, y, f * spec.span_counts),
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-9 * bin_f},
    )
    return float(1.0 / best.x)


# --- the command profiles of Fig. 10 ---------------------------------------------------------
@dataclass(frozen=True)
class CommandProfile:
    """One planned move sampled per tick: rows are the axes (T, R), motor rad and its rates."""

    preset: str
    t_s: np.ndarray  # from the move's start, shape (ticks,)
    x: np.ndarray  # rad, shape (axes, ticks)
    v: np.ndarray  # rad/s
    a: np.ndarray  # rad/s^2
    j: np.ndarray  # rad/s^3, the finite difference of a
    completion_s: float  # commanded motion completion


def command_profile(
    robot: RobotParams, preset: str, stop_counts: int, after_s: float = 0.1
) -> CommandProfile:
    """The standard move's command as the firmware plans it, ``after_s`` past completion."""
    cfg = controller_config(robot, preset)
    start, target = standard_targets(robot, stop_counts)
    moves = plan_move(cfg, list(start), target)
    ticks = max(m.ticks for m in moves)
    n = ticks + round(after_s / cfg.period_s) + 1
    s = np.array([[m.sample(k) for k in range(n)] for m in moves])  # (axes, ticks, 3)
    a = s[:, :, 2]
    j = np.diff(a, axis=1, prepend=0.0) / cfg.period_s
    return CommandProfile(
        preset, np.arange(n) * cfg.period_s, s[:, :, 0], s[:, :, 1], a, j, ticks * cfg.period_s
    )


# --- drawing ---------------------------------------------------------------------------------
def _save(fig: Figure, path: Path) -> Path:
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=DPI), backup=False)
    return path


def draw_fig10(robot: RobotParams, stop_counts: int, path: Path) -> Path:
    profiles = [command_profile(robot, p, stop_counts) for p in ("original", "smoother")]
    fig = Figure(figsize=(11, 9.5), layout="constrained")
    axes = fig.subplots(4, 2, sharex=True)
    rows = (
        ("j", 1e-3, "jerk j (10³ rad/s³)"),
        ("a", 1e-3, "accel. a (10³ rad/s²)"),
        ("v", 1.0, "velocity v (rad/s)"),
        ("x", 1.0, "position x (rad)"),
    )
    for col, axis_name in enumerate(("T", "R")):
        for row, (attr, scale, label) in enumerate(rows):
            ax = axes[row, col]
            for prof, what in zip(profiles, ("S-curve", "S-curve + acceleration smoother"), strict=True):
                c = COLORS[prof.preset]
                ax.plot(
                    prof.t_s,
                    getattr(prof, attr)[col] * scale,
                    color=c,
                    lw=1.2,
                    label=f"{prof.preset}: {what}",
                )
                ax.axvline(
                    prof.completion_s,
                    color=c,
                    ls="--",
                    lw=0.9,
                    label=f"{prof.preset}: commanded completion {prof.completion_s:.3f} s",
                )
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(label)
        axes[0, col].set_title(f"{axis_name} axis (motor shaft)")
        axes[-1, col].set_xlabel("time from move start (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    order = [0, 2, 1, 3]  # original line, smoother line, then the two completion marks
    fig.legend(
        [handles[i] for i in order],
        [labels[i] for i in order],
        loc="outside lower center",
        ncols=2,
        frameon=False,
    )
    tau_ms = controller_config(robot, "smoother").smoother.tau_s * 1e3
    fig.suptitle(
        f"Fig. 10: commanded jerk, acceleration, velocity and position of the standard "
        f"move, before/after the acceleration smoother\n({robot.name}, R stop "
        f"{stop_counts} counts, τ = {tau_ms:.0f} ms; jerk = finite difference of the "
        f"per-tick acceleration)",
        fontsize=11,
    )
    return _save(fig, path)


def draw_fig11(robot: RobotParams, stop_counts: int, path: Path) -> Path:
    thr = PAPER_SETTLING_THRESHOLD_MM
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True, sharey=True)
    for ax, preset, tag in zip(
        axes,
        ("original", "smoother"),
        ("(a) without acceleration smoother", "(b) with acceleration smoother"),
        strict=True,
    ):
        rec = simulate_move(robot, preset, stop_counts)
        res = rec.residual()
        k = rec.completion_tick
        t, y = rec.t_s[k:], rec.laser_mm[k:]
        ax.axhspan(
            -thr, thr, color="tab:green", alpha=0.12, lw=0, label=f"±{thr} mm settling threshold (Sec. 6.1)"
        )
        for level in (-thr, thr):
            ax.axhline(level, color="tab:green", lw=0.8)
        ax.plot(t, y, color=COLORS[preset], lw=1.0, label=f"{preset}: laser displacement")
        if not res.settled:
            settle_text = "not settled by the end of the record"
        elif res.settling_s == 0:
            settle_text = "settling time 0 ms (never outside the band)"
        else:
            settle_text = f"settling time {res.settling_s * 1e3:.0f} ms"
            ax.axvline(
                res.settling_s, color="k", ls="--", lw=1.2, label="settling instant (last exit from the band)"
            )
            last = y[round(res.settling_s / rec.period_s) - 1]  # the last sample outside
            side = 1.0 if last > 0 else -1.0
            ax.annotate(
                f"{res.settling_s * 1e3:.0f} ms",
                (res.settling_s, side * thr),
                xytext=(14, 16 * side),
                textcoords="offset points",
                fontsize=9,
                va="center",
                arrowprops={"arrowstyle": "->", "lw": 0.8},
            )
        ax.text(
            0.99,
            0.95,
            f"peak-to-peak {res.amplitude_mm:.3f} mm\n{settle_text}",
            transform=ax.transAxes,
            ha="right",
            va="top",
            bbox={"boxstyle": "round", "fc": "white", "ec": "0.6"},
        )
        ax.set_title(tag, loc="left", fontsize=10)
        ax.set_ylabel("displacement (mm)")
        ax.grid(alpha=0.3)
    lim = 1.35 * max(thr, *(abs(v) for ax in axes for v in ax.get_ylim()))
    axes[0].set_ylim(-lim, lim)
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=9, frameon=False)
    axes[-1].set_xlabel("time from commanded motion completion (s)")
    axes[-1].set_xlim(0.0, STANDARD_MOVE.record_s)
    fig.suptitle(
        f"Fig. 11: residual vibration at the end-effector without/with the acceleration "
        f"smoother ({robot.name}, R stop {stop_counts} counts)",
        fontsize=11,
    )
    return _save(fig, path)


def _pz_marker(
    ax, pts: np.ndarray, marker: str, color: str, label: str, filled: bool, size: float = 60
) -> None:
    ax.scatter(
        pts.real,
        pts.imag,
        marker=marker,
        s=size,
        label=label,
        zorder=3,
        facecolors=color if filled else "none",
        edgecolors=color,
        linewidths=1.3,
    )


def draw_fig6(robot: RobotParams, stop_counts: int, path: Path) -> Path:
    _, target = standard_targets(robot, stop_counts)
    phi = robot.phi(target[1])
    num, _, den = transfer_functions(robot.geometry, robot.belts, phi)
    sets = (
        (np.roots(den), np.roots(num), "Eq. (5) model", "tab:blue", True),
        (
            np.roots(PAPER_DEN),
            np.roots(PAPER_NUM_THETA2),
            "paper, Sec. 4.1 as printed",
            "tab:red",
            False,
        ),
    )
    fig = Figure(figsize=(12, 6.2), layout="constrained")
    ax_all, ax_zoom = fig.subplots(1, 2, width_ratios=(1.0, 1.0))
    for ax in (ax_all, ax_zoom):
        for poles, zeros, label, color, filled in sets:
            _pz_marker(ax, poles, "s", color, f"{label}: poles", filled)
            _pz_marker(ax, zeros, "o", color, f"{label}: zeros", filled)
        ax.axhline(0, color="0.5", lw=0.6)
        ax.axvline(0, color="0.5", lw=0.6)
        ax.grid(alpha=0.3)
        ax.set_xlabel("real part (rad/s)")
        ax.set_ylabel("imaginary part (rad/s)")
    all_pts = np.concatenate([np.concatenate([p, z]) for p, z, *_ in sets])
    r = 1.12 * float(np.max(np.abs(all_pts)))
    # The critical-damping sector: zeta >= 0.707, i.e. within 45 deg of the negative real axis.
    edge = r * math.tan(math.acos(CRITICAL_DAMPING_RATIO))  # the lines reach x = -r here
    for sign in (1, -1):
        ax_all.plot(
            [0, -r],
            [0, sign * edge],
            color="k",
            lw=3.0,
            label=f"ζ = {CRITICAL_DAMPING_RATIO:.3f}: the critical-damping sector (shaded)"
            if sign > 0
            else None,
        )
    ax_all.fill([0, -r, -r], [0, edge, -edge], color="k", alpha=0.07, lw=0)
    ax_all.set_xlim(-r, 0.35 * r)
    ax_all.set_ylim(-r, r)
    ax_all.set_aspect("equal")
    ax_all.set_title("all poles and zeros (equal axes)", fontsize=10)
    # Zoom on the dominant (lowest-frequency) pole pairs, with a few constant-damping lines.
    dom = [p[p.imag > 0][np.argmin(np.abs(p[p.imag > 0]))] for p, *_ in sets]
    w_lo = min(abs(d) for d in dom)
    w_hi = max(abs(d) for d in dom)
    y0, y1 = 0.75 * w_lo, 1.2 * w_hi
    x0 = -0.12 * y1
    x1 = 0.15 * -x0
    ax_zoom.set_xlim(x0, x1)
    ax_zoom.set_ylim(y0, y1)
    ax_all.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.3", lw=1.0, ls=":"))
    ax_all.annotate(
        "zoomed at right",
        (x1, 0.5 * (y0 + y1)),
        xytext=(30, 10),
        textcoords="offset points",
        fontsize=8,
        color="0.3",
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    for z in np.roots(PAPER_NUM_THETA2):
        if abs(z.imag) < 1e-9 and z.real > 0:
            ax_all.annotate(
                f"right-half-plane\nzero at +{z.real:.1f}",
                (z.real, 0.0),
                xytext=(8, -30),
                textcoords="offset points",
                fontsize=8,
                color=COLORS["original"],
            )
    for zeta in (0.02, 0.05, 0.1):
        slope = math.sqrt(1.0 - zeta**2) / zeta  # imag / -real along constant zeta
        ax_zoom.plot([0, -y1 / slope], [0, y1], color="0.5", ls="--", lw=0.8)
        ax_zoom.text(
            -0.985 * y1 / slope, 0.985 * y1, f"ζ = {zeta} ", va="top", ha="right", fontsize=8, color="0.3"
        )
    for d, (*_, color, _filled) in zip(dom, sets, strict=True):
        zeta = -d.real / abs(d)
        ax_zoom.annotate(
            f"{abs(d) / (2 * math.pi):.1f} Hz, ζ = {zeta:.3f}",
            (d.real, d.imag),
            xytext=(-10, 10),
            textcoords="offset points",
            fontsize=9,
            color=color,
            ha="right",
            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85},
        )
    ax_zoom.set_title("zoom on the dominant poles (upper half-plane; dashed: constant ζ)", fontsize=10)
    handles, labels = ax_all.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=9, frameon=False)
    fig.suptitle(
        f"Fig. 6: poles (squares) and zeros (circles) of θ2(s)/M1(s) at the test "
        f"station, φ = {math.degrees(phi):.1f}° ({robot.name}), and of the paper's "
        f"printed θ2(s)/Mm(s)",
        fontsize=11,
    )
    return _save(fig, path)


def _radius_mm_axis(robot: RobotParams):
    """(counts -> wrist radius mm, and back) on arrays, for a secondary axis."""
    cpr = robot.counts_per_rad
    reach_mm = 2e3 * robot.link_m

    def to_mm(counts):
        return np.vectorize(lambda c: robot.wrist_radius(c / cpr) * 1e3)(counts)

    def to_counts(mm):
        return np.vectorize(lambda r: robot.r_motor_rad(min(max(r, 0.0), 0.999 * reach_mm) / 1e3) * cpr)(mm)

    return to_mm, to_counts


def _counts_axis(ax) -> None:
    fmt = ScalarFormatter(useOffset=False)
    fmt.set_scientific(False)
    ax.xaxis.set_major_formatter(fmt)


def draw_fig7(
    robot: RobotParams,
    stops: Sequence[int],
    amps_on: np.ndarray,
    amps_off: np.ndarray,
    path: Path,
    reference: tuple[float, str] | None = None,
) -> Path:
    span, what = reference or (PAPER_TOOTH_SPAN_COUNTS, "the tooth span, an input")
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax = fig.subplots()
    x = np.asarray(stops)
    ax.plot(
        x,
        amps_on,
        "o-",
        color=COLORS["original"],
        ms=3.5,
        lw=1.2,
        label=f"tooth engagement on ({robot.effects.tooth_strength_nm:g} N m ripple)",
    )
    ax.plot(
        x,
        amps_off,
        "s-",
        color=COLORS["off"],
        ms=3,
        lw=1.0,
        label="tooth engagement off (tooth_strength_nm = 0)",
    )
    first = math.ceil(x[0] / span)
    for m in range(first, math.floor(x[-1] / span) + 1):
        ax.axvline(
            m * span,
            color="tab:purple",
            lw=0.7,
            alpha=0.5,
            label=f"multiples of {what} ({span:.0f} counts)" if m == first else None,
        )
    _counts_axis(ax)
    ax.set_xlabel("R stop position (R-motor encoder counts)")
    ax.set_ylabel("peak-to-peak residual amplitude (mm)")
    ax.grid(alpha=0.3)
    lo = float(min(amps_on.min(), amps_off.min()))
    hi = float(max(amps_on.max(), amps_off.max()))
    ax.set_ylim(lo - 0.1 * (hi - lo), hi + 0.45 * (hi - lo))
    ax.legend(loc="upper left", fontsize=9, ncols=2)
    top = ax.secondary_xaxis("top", functions=_radius_mm_axis(robot))
    top.set_xlabel("wrist radius (mm)")
    fig.suptitle(
        f"Fig. 7: residual vibration amplitude against arm extension position "
        f"({robot.name}, preset original, {len(x)} stops "
        f"{x[1] - x[0]} counts apart)",
        fontsize=11,
    )
    return _save(fig, path)


def draw_fig8(
    robot: RobotParams,
    stops: Sequence[int],
    amps_on: np.ndarray,
    amps_off: np.ndarray,
    period: float,
    path: Path,
    reference: tuple[float, str] | None = None,
) -> Path:
    span, what = reference or (PAPER_TOOTH_SPAN_COUNTS, "tooth span of the second pulley pair (an input)")
    on = position_spectrum(stops, amps_on)
    off = position_spectrum(stops, amps_off)
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax = fig.subplots()
    ax.plot(
        on.period_counts, on.amplitude_mm * 1e3, color=COLORS["original"], lw=1.4, label="tooth engagement on"
    )
    ax.plot(
        off.period_counts, off.amplitude_mm * 1e3, color=COLORS["off"], lw=1.0, label="tooth engagement off"
    )
    ax.axvline(
        span,
        color="tab:purple",
        lw=1.2,
        ls="--",
        label=f"{what}, {span:.0f} counts",
    )
    ax.axvspan(
        on.span_counts,
        1e9,
        color="0.85",
        lw=0,
        label=f"periods longer than the sweep ({on.span_counts:.0f} counts)",
    )
    step = _uniform_step(stops)
    ax.set_xscale("log")
    ax.set_xlim(2.0 * step, 4.0 * on.span_counts)
    ticks = [
        t
        for t in (50, 100, 200, 300, 500, 1000, 2000, 3000, 5000, 10000, 20000)
        if 2.0 * step <= t <= 4.0 * on.span_counts
    ]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_minor_formatter(NullFormatter())
    _counts_axis(ax)
    order = np.argsort(on.freq_per_count)
    y_peak = float(np.interp(1.0 / period, on.freq_per_count[order], on.amplitude_mm[order])) * 1e3
    ax.annotate(
        f"dominant period {period:.1f} counts\n"
        + (
            f"({100 * (period / span - 1):+.1f} % from the tooth span;\n"
            if reference is None
            else "(found, not fed in;\n"
        )
        + f"FFT peak {on.peak_period_counts():.1f}, refined by a sinusoid fit;\n"
        f"the paper measured {PAPER_DOMINANT_PERIOD_COUNTS:.0f})"
        + ("\nnot trustworthy: the sweep spans under 1.5 periods" if on.span_counts < 1.5 * period else ""),
        (period, y_peak),
        xytext=(0.05, 0.93),
        textcoords="axes fraction",
        va="top",
        fontsize=9,
        arrowprops={"arrowstyle": "->", "lw": 0.9},
        bbox={"boxstyle": "round", "fc": "white", "ec": "0.6"},
    )
    ax.set_xlabel("period (encoder counts per cycle)")
    ax.set_ylabel("amplitude of the cyclic component (µm)")
    ax.set_ylim(0, 1.15 * max(float(on.amplitude_mm.max()), float(off.amplitude_mm.max())) * 1e3)
    ax.grid(alpha=0.3, which="both")
    fig.legend(
        *ax.get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=9, frameon=False
    )
    fig.suptitle(
        f"Fig. 8: spectrum of the residual amplitude over R stop position "
        f"({robot.name}; mean removed, Hann window, zero-padded x{FFT_PAD_FACTOR})",
        fontsize=11,
    )
    return _save(fig, path)


# --- all of them -----------------------------------------------------------------------------
@dataclass(frozen=True)
class FigureSet:
    paths: list[Path]
    dominant_period_counts: float
    fft_peak_counts: float
    sweep_span_counts: float
    tooth_period_counts: float  # the simulated robot's (an input of the simulation)
    period_known: bool  # False: the figures were drawn without it (found by the analysis)


#: ``--period unknown``: the hidden tooth period is drawn from this range (counts), by the seed.
UNKNOWN_PERIOD_RANGE = (400.0, 800.0)


def hidden_period(seed: int) -> float:
    """A tooth period the analysis is not told (revealed only after the period is found)."""
    lo, hi = UNKNOWN_PERIOD_RANGE
    return float(np.random.default_rng(seed).uniform(lo, hi))


def write_figures(
    outdir: Path,
    robot: RobotParams,
    positions: int = DEFAULT_POSITIONS,
    step_counts: int = DEFAULT_STEP_COUNTS,
    workers: int = DEFAULT_WORKERS,
    on_written=None,
    period_known: bool = True,
) -> FigureSet:
    """Write the five PNGs into ``outdir`` (which must exist); ``on_written(path)`` after each.

    ``period_known`` False: the figures mark the period the analysis found, not the robot's
    tooth period (the caller gives a robot whose period it does not reveal)."""

    def done(p: Path) -> Path:
        if on_written:
            on_written(p)
        return p

    centre = stop_positions_counts(robot, n=1)[0]
    paths = [
        done(draw_fig10(robot, centre, outdir / FILES["fig10"])),
        done(draw_fig11(robot, centre, outdir / FILES["fig11"])),
        done(draw_fig6(robot, centre, outdir / FILES["fig6"])),
    ]
    stops = sweep_stops(robot, positions, step_counts)
    amps_on = amplitude_sweep(robot, "original", stops, workers)
    amps_off = amplitude_sweep(robot.with_effects(tooth_strength_nm=0.0), "original", stops, workers)
    period = dominant_period_counts(stops, amps_on)
    ref = None if period_known else (period, "the period found by the analysis")
    paths.append(done(draw_fig7(robot, stops, amps_on, amps_off, outdir / FILES["fig7"], ref)))
    paths.append(done(draw_fig8(robot, stops, amps_on, amps_off, period, outdir / FILES["fig8"], ref)))
    spec = position_spectrum(stops, amps_on)
    return FigureSet(
        paths,
        period,
        spec.peak_period_counts(),
        spec.span_counts,
        robot.effects.tooth_period_counts,
        period_known,
    )
