"""The ``scara diagnose --report`` folder: report.md with one figure per finding."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim_backend.analysis.diagnosis import Diagnosis
from sim_backend.analysis.diagnosis.extensions import FRICTION_EPS_RANGE_RAD_S
from sim_backend.analysis.diagnosis.gain import ALPHA_GAIN, MIN_GAIN, TEST, TEST_ARRIVAL
from sim_backend.analysis.diagnosis.results import HeldOutPredictions
from tools.reports.identify import plot_validation


def write_report(diag: Diagnosis, out: Path, set_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")

    out.mkdir(parents=True, exist_ok=True)
    doc = diag.as_json()
    b = doc["baseline"]
    lines = [f"# Diagnosis of `{set_name}`", ""]
    lines += [
        "## The baseline: Eq. (5) identified",
        "",
        f"c1 = {b['params']['c1']:.5g} N m s/rad, c2 = {b['params']['c2']:.5g} N m s/rad, "
        f"k1 = {b['params']['k1']:.6g} N m/rad, k2 = {b['params']['k2']:.6g} N m/rad (standard errors "
        + ", ".join(f"{k} {v:.2g}" for k, v in diag.baseline.std_errors.items())
        + f"), fitted on {len(diag.baseline.train)} runs from "
        f"{diag.baseline.fit_start_s:g} s after motion completion; {len(diag.baseline.test)} runs held out.",
        "",
        "![validation](validation.png)",
        "",
    ]
    plot_validation(diag.baseline, str(out / "validation.png"))
    lines += ["## What the simulation got wrong, and the cause", ""]
    if not diag.findings:
        lines += [
            "Nothing: no extension lowers the held-out error significantly (one-sided paired t "
            f"test, p <= {ALPHA_GAIN:g}, and at least {100 * MIN_GAIN:.0f} % lower RMS error; "
            "docs/diagnosis.md), so the baseline model explains the data.",
            "",
        ]
    for f in diag.findings:
        png = f"{f.effect}.png"
        _PLOTS[f.effect](f, out / png)
        c = f.comparison
        lines += [
            f"### {f.effect} (confidence {f.confidence:.4f})",
            "",
            f.evidence + ".",
            "",
            f"Parameters: `{json.dumps(f.as_json()['params'])}`",
            "",
        ]
        shift = c.baseline_shift
        if shift and c.belts_reference != c.belts_extended:
            lines += [
                "Adding it moves the Eq. (5) parameters (the baseline is biased by what it lacks): "
                + ", ".join(f"{k} {100 * v:+.1f} %" for k, v in shift.items())
                + ".",
                "",
            ]
        lines += [f"![{f.effect}]({png})", ""]
    lines += [
        "### Every screening statistic (nominates; does not decide)",
        "",
        "| effect | statistic | value | unit | null distribution | p | effect size | nominated |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for st in diag.statistics:
        lines.append(
            f"| {st.effect} | {st.name} | {st.value:.4g} | {st.unit} | {st.null} | {st.p_value:.3g} | "
            f"{st.effect_size_name}: {st.effect_size:.3g} | {'yes' if st.nominated else 'no'} |"
        )
    lines += [
        "",
        "### Every held-out comparison (decides)",
        "",
        f"Test: {TEST} (tooth engagement, judged by arrival: {TEST_ARRIVAL}); a finding needs "
        f"p <= {ALPHA_GAIN:g} and a relative improvement >= {MIN_GAIN:g}.",
        "",
        "| effect added | to | runs | RMS reference (urad) | RMS extended (urad) | improvement | t | p | "
        "stands |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in diag.comparisons:
        lines.append(
            f"| {c.effect} | {' + '.join(('Eq. (5)',) + c.reference)} | {len(c.runs)} | "
            f"{c.rms_reference * 1e6:.4g} | {c.rms_extended * 1e6:.4g} | "
            f"{100 * c.relative_improvement:.1f} % | "
            f"{c.statistic:.2f} | {c.p_value:.2g} | {'yes' if c.significant else 'no'} |"
        )
    e, g = doc["extended"], doc["gain"]
    lines += ["", "## The extended model", ""]
    if e["effects"]:
        lines += [
            f"Eq. (5) with {', '.join(e['effects'])}: `{json.dumps(e['params'])}`.",
            "",
            _EXTENSIONS_TEXT,
            "",
        ]
    else:
        lines += ["No extension: the baseline stands.", ""]
    lines += [
        "## The gain",
        "",
        f"Metric: {g['metric']}.",
        "",
        "| model | error (rad) | fit % (theta_ee) |",
        "|---|---|---|",
        f"| baseline | {g['baseline']:.4g} | {b['fit_percent']:.2f} |",
        f"| extended | {g['extended']:.4g} | {e['fit_percent']:.2f} |",
        "",
        f"Relative improvement: {100 * g['relative_improvement']:.1f} % "
        f"({g['test']}, p = {g['p_value']:.2g}).",
        "",
    ]
    if diag.held_out is not None:
        _plot_held_out(diag.held_out, out / "held_out.png")
        _plot_residual_spectrum(diag.held_out, out / "residual_spectrum.png")
        lines += [
            "A held-out run (the one with the median improvement) as measured, under the baseline and "
            "under the extended model, and the residual spectrum averaged over the held-out runs:",
            "",
            "![held-out run](held_out.png)",
            "",
            "![residual spectrum](residual_spectrum.png)",
            "",
        ]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")


_EXTENSIONS_TEXT = (
    "How each effect enters: tooth engagement -- each run's arrival state and offsets are "
    "predicted from the stop position by a quadratic trend plus a sinusoid of the found period "
    "(the ripple changes where the arm arrives, not its dynamics); payload change -- the heavier "
    "group carries a point mass at lt (mt + dm, It + dm lt^2), dm fitted; extra mode -- a damped "
    "oscillator that turns the whole arm, driven like the arm by the motor accelerations, "
    "frequency and damping fitted; dry friction and cubic stiffness -- Eq. (5) with F_j tanh(q_j'/eps) "
    "and k q (1 + kappa q^2), integrated by exponential Euler, refitted with every training run's "
    "initial state; F_j, the smoothing eps (`friction_smoothing_rad_s`, a fitted parameter, within "
    f"{FRICTION_EPS_RANGE_RAD_S[0]:g}..{FRICTION_EPS_RANGE_RAD_S[1]:g} rad/s) and kappa are fitted."
)


def _plot_held_out(h: HeldOutPredictions, path: Path) -> None:
    e_b = np.sqrt(np.mean((h.measured - h.baseline) ** 2, axis=(1, 2)))
    e_e = np.sqrt(np.mean((h.measured - h.extended) ** 2, axis=(1, 2)))
    gain = (e_b - e_e) / np.maximum(e_b, 1e-300)
    i = int(np.argsort(gain)[len(gain) // 2])
    fig, ax = _fig()
    for k, name in enumerate(("theta2", "theta_ee")):
        ax[k].plot(h.t_s, h.measured[i, :, k] * 1e6, color="black", lw=1.2, label="measured")
        ax[k].plot(h.t_s, h.baseline[i, :, k] * 1e6, color="tab:red", lw=0.8, ls="--", label="baseline")
        ax[k].plot(h.t_s, h.extended[i, :, k] * 1e6, color="tab:blue", lw=0.8, label="extended")
        ax[k].set_ylabel(f"{name} (urad)")
        ax[k].legend(loc="upper right")
    ax[0].set_title(f"held-out run {h.runs[i]}: RMS error {e_b[i] * 1e6:.3g} -> {e_e[i] * 1e6:.3g} urad")
    ax[1].set_xlabel("time since motion completion (s)")
    _save(fig, path)


def _plot_residual_spectrum(h: HeldOutPredictions, path: Path) -> None:
    fig, ax = _fig(1)
    n = h.measured.shape[1]
    win = np.hanning(n)
    f = np.fft.rfftfreq(n, h.dt)
    for pred, col, name in ((h.baseline, "tab:red", "baseline"), (h.extended, "tab:blue", "extended")):
        r = (h.measured - pred) * win[None, :, None]
        p = np.mean(np.abs(np.fft.rfft(r, axis=1)) ** 2, axis=(0, 2))
        sel = (f > 1) & (f < min(200.0, f.max()))
        ax.semilogy(f[sel], p[sel], color=col, label=f"residual, {name}")
    _finish(fig, ax, path, "residual_spectrum")


def _fig(rows: int = 2):
    import matplotlib.pyplot as plt

    return plt.subplots(rows, 1, figsize=(8, 3 * rows))


#: Each figure's panels, top to bottom: (title, x label, y label); "" is no label.
_PANELS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "residual_spectrum": (
        (
            "residual spectrum of the held-out runs, before and after the extension",
            "frequency (Hz)",
            "averaged periodogram (rad^2)",
        ),
    ),
    "tooth_engagement": (
        (
            "Fig. 7: vibration amplitude against arm extension",
            "stop position (R encoder counts)",
            "peak-to-peak theta_ee (mrad)",
        ),
        (
            "Fig. 8: spectrum over stop position of the run coefficients",
            "period (counts per cycle)",
            "share explained",
        ),
    ),
    "payload_change": (
        ("per-run mode frequency: two clusters", "stop position (counts)", "mode-1 frequency vs model (%)"),
    ),
    "coulomb_friction": (
        (
            "decay envelope: viscous (exponential) against viscous + dry (linear part)",
            "",
            "peak amplitude (urad)",
        ),
        (
            "every run: an arch = faster than exponential at low amplitude (dry friction)",
            "time since fit start (s)",
            "log(peaks / best exponential)",
        ),
    ),
    "cubic_stiffness": (
        (
            "instantaneous frequency against amplitude",
            "squared mode-1 amplitude, centred per run (1e-7 rad^2)",
            "mode-1 frequency, centred per run (%)",
        ),
    ),
    "extra_mode": (
        ("residual spectrum of the baseline model", "frequency (Hz)  (grey: Eq. (5)'s modes, excluded)", ""),
    ),
}


def _finish(fig, axes, path: Path, figure: str) -> None:
    """Title, axis labels and legend on every panel of ``figure`` (``_PANELS``), then save."""
    for ax, (title, xlabel, ylabel) in zip(np.atleast_1d(axes), _PANELS[figure], strict=True):
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        ax.legend()
    _save(fig, path)


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plot_tooth(f, path: Path) -> None:
    d = f.screening.plot
    fig, ax = _fig()
    stops, amp = np.asarray(d["stops"]), np.asarray(d["amp_pp"])
    period = float(f.params["period_counts"])
    ph = 2 * np.pi * (stops - stops.mean()) / period
    g = np.column_stack([d["trend"], np.cos(ph), np.sin(ph)])
    coef, *_ = np.linalg.lstsq(g, amp, rcond=None)
    fine = np.linspace(stops.min(), stops.max(), 400)
    xf = (fine - stops.mean()) / max(float(np.ptp(stops)), 1.0)
    phf = 2 * np.pi * (fine - stops.mean()) / period
    trend_cols = d["trend"].shape[1]
    gf = np.column_stack([np.ones_like(xf), xf, xf * xf][: min(3, trend_cols)] + [np.cos(phf), np.sin(phf)])
    coef_f = np.concatenate([coef[: min(3, trend_cols)], coef[-2:]])
    ax[0].plot(stops, amp * 1e3, "o", color="black", ms=3, label="each run")
    ax[0].plot(
        fine, gf @ coef_f * 1e3, color="tab:red", label=f"quadratic + sinusoid, period {period:.1f} counts"
    )
    ax[1].plot(d["periods"], d["share"], color="black")
    ax[1].axhline(d["null_99"], color="tab:red", ls="--", label="99th percentile, permuted runs")
    ax[1].axvline(d["period"], color="tab:blue", ls=":", label=f"found {d['period']:.1f} counts")
    _finish(fig, ax, path, "tooth_engagement")


def _plot_payload(f, path: Path) -> None:
    d = f.screening.plot
    fig, ax = _fig(1)
    ax = [ax]
    ok = d["ok"]
    stops = np.asarray(d["stops"])[ok]
    shift = np.asarray(d["shift"])[ok] * 100
    for g, col, name in ((0, "tab:red", "heavier"), (1, "tab:blue", "lighter")):
        sel = d["groups"] == g
        ax[0].plot(stops[sel], shift[sel], "o", color=col, label=name)
    _finish(fig, ax, path, "payload_change")


def _plot_coulomb(f, path: Path) -> None:
    fits = f.screening.plot.get("fits", [])
    fig, ax = _fig()
    if fits:
        big = max(fits, key=lambda x: x[2].size)
        for k, (_, tt, a, *_rest) in enumerate(fits):
            t0 = tt - tt[0]
            slope, icpt = np.polyfit(t0, np.log(a), 1)
            ax[1].plot(
                tt, np.log(a) - (icpt + slope * t0), color="0.5", lw=0.7, label="each run" if k == 0 else None
            )
        i, tt, a, a0, sig, dry = big
        t0 = tt - tt[0]
        slope, icpt = np.polyfit(t0, np.log(a), 1)
        fine = np.linspace(0, t0[-1], 200)
        ax[0].plot(
            tt, a * 1e6, "o", color="black", ms=3, label=f"half-cycle peaks of |theta2| (run index {i})"
        )
        ax[0].plot(
            fine + tt[0], np.exp(icpt + slope * fine) * 1e6, "--", color="0.5", label="best exponential"
        )
        ax[0].plot(
            fine + tt[0],
            ((a0 + dry) * np.exp(-sig * fine) - dry) * 1e6,
            color="tab:red",
            label=f"(A0 + d) exp(-s t) - d: dry share of the decay rate {dry / max(a0 + dry, 1e-30):.2f}",
        )
    ax[1].axhline(0, color="black", lw=0.8)
    _finish(fig, ax, path, "coulomb_friction")


def _plot_cubic(f, path: Path) -> None:
    d = f.screening.plot
    fig, ax = _fig(1)
    ax.plot(d["x"] * 1e7, d["y"] * 100, ".", color="black", ms=3)
    xs = np.linspace(d["x"].min(), d["x"].max(), 10)
    ax.plot(xs * 1e7, d["slope"] * xs * 100, color="tab:red", label="pooled slope")
    _finish(fig, ax, path, "cubic_stiffness")


def _plot_extra(f, path: Path) -> None:
    d = f.screening.plot
    fig, ax = _fig(1)
    sel = (d["f"] > 1) & (d["f"] < min(200, d["f"].max()))
    ax.semilogy(d["f"][sel], d["p"][sel], color="black", label="averaged residual periodogram")
    ax.semilogy(d["f"][sel], d["med"][sel], color="0.6", ls="--", label="local median")
    for fx in d["exclude"]:
        ax.axvspan(fx - 3, fx + 3, color="0.9")
    ax.axvline(d["peak"], color="tab:red", ls=":", label=f"peak {d['peak']:.1f} Hz")
    _finish(fig, ax, path, "extra_mode")


_PLOTS = {
    "tooth_engagement": _plot_tooth,
    "payload_change": _plot_payload,
    "coulomb_friction": _plot_coulomb,
    "cubic_stiffness": _plot_cubic,
    "extra_mode": _plot_extra,
}
