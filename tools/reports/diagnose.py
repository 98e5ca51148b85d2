"""The ``scara diagnose --report`` folder: report.md with one figure per finding."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim_backend.analysis.diagnose import ALPHA, Diagnosis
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
        f"c1 = {b['params']['c1']:.5g}, c2 = {b['params']['c2']:.5g}, k1 = {b['params']['k1']:.6g}, "
        f"k2 = {b['params']['k2']:.6g} (standard errors "
        + ", ".join(f"{k} {v:.2g}" for k, v in diag.baseline.std_errors.items())
        + f"), fitted on {len(diag.baseline.train)} runs from "
        f"{diag.baseline.fit_start_s:g} s after motion completion. Held-out fit "
        f"{b['fit_percent']:.2f} % (simulation from stop position; see the gain below).",
        "",
        "![validation](validation.png)",
        "",
    ]
    plot_validation(diag.baseline, str(out / "validation.png"))
    lines += ["## What the simulation got wrong, and the cause", ""]
    if not diag.findings:
        lines += [
            "Nothing: every test stays below its threshold (significance "
            f"p <= {ALPHA:g} and an effect size; docs/diagnosis.md), so the baseline model "
            "explains the data.",
            "",
        ]
    for f in diag.findings:
        png = f"{f.effect}.png"
        _PLOTS[f.effect](f, out / png)
        lines += [
            f"### {f.effect} (confidence {f.confidence:.4f})",
            "",
            f.evidence + ".",
            "",
            f"Parameters: `{json.dumps(f.as_json()['params'])}`",
            "",
            f"![{f.effect}]({png})",
            "",
        ]
    lines += ["### Every test", "", "| test | statistic | value | p | found |", "|---|---|---|---|---|"]
    found = {f.effect for f in diag.findings}
    for name, t in diag.tests.items():
        value = t.get(_VALUE_KEY[name], float("nan"))
        lines.append(
            f"| {name} | {t.get('statistic', '')} | {value:.4g} | "
            f"{t.get('p_value', float('nan')):.3g} | {'yes' if name in found else 'no'} |"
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
        "| model | held-out error (rad) | held-out fit % |",
        "|---|---|---|",
        f"| baseline | {g['baseline']:.4g} | {b['fit_percent']:.2f} |",
        f"| extended | {g['extended']:.4g} | {e['fit_percent']:.2f} |",
        "",
        f"Relative improvement: {100 * g['relative_improvement']:.1f} %.",
        "",
    ]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")


_VALUE_KEY = {
    "payload_change": "share",
    "tooth_engagement": "share",
    "coulomb_friction": "mean_share",
    "cubic_stiffness": "slope_per_rad2",
    "extra_mode": "ratio",
}


_EXTENSIONS_TEXT = (
    "How each effect enters: tooth engagement -- each run's initial state and input offsets are "
    "predicted from the stop position by a quadratic trend plus a sinusoid of the found period "
    "(the ripple changes where the arm arrives, not its dynamics); payload change -- the heavier "
    "group carries a point mass at lt (mt + dm, It + dm lt^2), dm fitted; extra mode -- a damped "
    "oscillator that turns the whole arm, driven like the arm by the motor accelerations, "
    "frequency and damping fitted; dry friction and cubic stiffness -- Eq. (5) with F_j sign(q_j') "
    "and k q (1 + kappa q^2), integrated by exponential Euler, refitted with every run's initial "
    "state."
)


def _fig(rows: int = 2):
    import matplotlib.pyplot as plt

    return plt.subplots(rows, 1, figsize=(8, 3 * rows))


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plot_tooth(f, path: Path) -> None:
    d = f.plot
    fig, ax = _fig()
    ax[0].plot(d["stops"], np.asarray(d["amp_pp"]) * 1e3, "o-", color="black", ms=3)
    ax[0].set_xlabel("stop position (R encoder counts)")
    ax[0].set_ylabel("peak-to-peak theta_ee (mrad)")
    ax[0].set_title("Fig. 7: vibration amplitude against arm extension")
    ax[1].plot(d["periods"], d["share"], color="black")
    ax[1].axhline(d["null_99"], color="tab:red", ls="--", label="99th percentile, permuted runs")
    ax[1].axvline(d["period"], color="tab:blue", ls=":", label=f"found {d['period']:.1f} counts")
    ax[1].set_xlabel("period (counts per cycle)")
    ax[1].set_ylabel("share explained")
    ax[1].set_title("Fig. 8: spectrum over stop position of the run coefficients")
    ax[1].legend()
    _save(fig, path)


def _plot_payload(f, path: Path) -> None:
    d = f.plot
    fig, ax = _fig(1)
    ax = [ax]
    ok = d["ok"]
    stops = np.asarray(d["stops"])[ok]
    shift = np.asarray(d["shift"])[ok] * 100
    for g, col, name in ((0, "tab:red", "heavier"), (1, "tab:blue", "lighter")):
        sel = d["groups"] == g
        ax[0].plot(stops[sel], shift[sel], "o", color=col, label=name)
    ax[0].set_xlabel("stop position (counts)")
    ax[0].set_ylabel("mode-1 frequency vs model (%)")
    ax[0].set_title("per-run mode frequency: two clusters")
    ax[0].legend()
    _save(fig, path)


def _plot_coulomb(f, path: Path) -> None:
    from sim_backend.analysis.diagnose import SEGMENT_FLOOR

    d = f.plot
    amp, t = d["amp"], d["t_mid"]
    fits = d["fits"]
    big = max(fits, key=lambda x: amp[x[0], 0, x[1]])
    fig, ax = _fig()
    for k, (i, m, a0, sig, dry) in enumerate(fits):
        a = amp[i, :, m]
        ok = np.isfinite(a) & (a > SEGMENT_FLOOR * a[0])
        ok &= np.cumprod(ok).astype(bool)
        tt = t[ok] - t[0]
        slope, icpt = np.polyfit(tt, np.log(a[ok]), 1)
        ax[1].plot(
            t[ok],
            np.log(a[ok]) - (icpt + slope * tt),
            color="0.5",
            lw=0.7,
            label="each decay" if k == 0 else None,
        )
        if (i, m) == big[:2]:
            ax[0].plot(t[ok], a[ok] * 1e6, "o", color="black", label=f"data (run {i + 1}, mode {m + 1})")
            fine = np.linspace(0, tt[-1], 100)
            ax[0].plot(
                fine + t[0],
                np.exp(icpt + slope * fine) * 1e6,
                "--",
                color="0.5",
                label="best exponential (viscous only)",
            )
            ax[0].plot(
                fine + t[0],
                ((a0 + dry) * np.exp(-sig * fine) - dry) * 1e6,
                color="tab:red",
                label=f"(A0 + d) exp(-s t) - d, d = {100 * dry / a0:.1f} % of A0",
            )
    ax[0].set_ylabel("modal amplitude (urad)")
    ax[0].set_title("decay envelope: viscous (exponential) against viscous + dry")
    ax[0].legend()
    ax[1].axhline(0, color="black", lw=0.8)
    ax[1].set_xlabel("time since fit start (s)")
    ax[1].set_ylabel("log(data / best exponential)")
    ax[1].set_title("every decay: an arch = faster than exponential at low amplitude (dry friction)")
    ax[1].legend()
    _save(fig, path)


def _plot_cubic(f, path: Path) -> None:
    d = f.plot
    fig, ax = _fig(1)
    ax.plot(d["x"] * 1e7, d["y"] * 100, ".", color="black", ms=3)
    xs = np.linspace(d["x"].min(), d["x"].max(), 10)
    ax.plot(xs * 1e7, d["slope"] * xs * 100, color="tab:red", label="pooled slope")
    ax.set_xlabel("squared mode-1 amplitude, centred per run (1e-7 rad^2)")
    ax.set_ylabel("mode-1 frequency, centred per run (%)")
    ax.set_title("instantaneous frequency against amplitude")
    ax.legend()
    _save(fig, path)


def _plot_extra(f, path: Path) -> None:
    d = f.plot
    fig, ax = _fig(1)
    sel = (d["f"] > 1) & (d["f"] < min(200, d["f"].max()))
    ax.semilogy(d["f"][sel], d["p"][sel], color="black", label="averaged residual periodogram")
    ax.semilogy(d["f"][sel], d["med"][sel], color="0.6", ls="--", label="local median")
    for fx in d["exclude"]:
        ax.axvspan(fx - 3, fx + 3, color="0.9")
    ax.axvline(d["peak"], color="tab:red", ls=":", label=f"peak {d['peak']:.1f} Hz")
    ax.set_xlabel("frequency (Hz)  (grey: Eq. (5)'s modes, excluded)")
    ax.set_title("residual spectrum of the baseline model")
    ax.legend()
    _save(fig, path)


_PLOTS = {
    "tooth_engagement": _plot_tooth,
    "payload_change": _plot_payload,
    "coulomb_friction": _plot_coulomb,
    "cubic_stiffness": _plot_cubic,
    "extra_mode": _plot_extra,
}
