"""The ``scara diagnose-io --report DIR`` folder for a modal analysis: report.md and figures.

* ``stabilization.png``: for LSCF and ERA, each pole by model order (stable: filled circle;
  frequency-stable: open circle; unstable: small cross), over the magnitude of H1 (sum of the
  outputs), the selected modes as vertical lines;
* ``frf.png``: measured H1 against the FRF synthesized from the selected modes, magnitude and
  phase, every output (for a Welch FRF the modes' response through the same estimator,
  ``engine.synthesize_welch``), and the coherence of each output.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sim_backend.analysis.modal.engine import ModalAnalysis, Sweep

MARKS = {
    "stable": {"marker": "o", "s": 14, "facecolors": "tab:green", "edgecolors": "tab:green"},
    "frequency": {"marker": "o", "s": 12, "facecolors": "none", "edgecolors": "tab:blue"},
    "unstable": {"marker": "x", "s": 6, "c": "0.6", "linewidths": 0.6},
}


def _diagram(ax: Any, sweep: Sweep, analysis: ModalAnalysis, unit: str) -> None:
    for mark, style in MARKS.items():
        f, n = [], []
        for poles, labels in zip(sweep.poles, sweep.labels, strict=True):
            for freq, label in zip(poles.frequency, labels, strict=True):
                if label == mark and analysis.band[0] <= freq <= analysis.band[1]:
                    f.append(freq)
                    n.append(poles.order)
        ax.scatter(f, n, label=mark.replace("frequency", "frequency-stable"), **style)
    for m in analysis.modes:
        ax.axvline(m.frequency, color="tab:red", lw=0.6, alpha=0.6)
    ax.set_ylabel(f"{sweep.method} model order")
    ax.set_xlim(*analysis.band)
    twin = ax.twinx()
    part = analysis.band_frf
    twin.semilogy(part.frequency, np.sum(np.abs(part.h1), axis=0), color="k", lw=0.7)
    twin.set_ylabel("|H1| (sum of outputs)")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_xlabel(f"frequency ({unit})")


def write_modal_report(analysis: ModalAnalysis, out: Path, unit: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 1, figsize=(11, 9))
    for ax, sweep in zip(axes, (analysis.lscf, analysis.era), strict=True):
        _diagram(ax, sweep, analysis, unit)
        ax.set_title(
            f"{sweep.method} stabilization diagram: {len(sweep.modes)} modes selected by {sweep.method}"
        )
    fig.tight_layout()
    fig.savefig(out / "stabilization.png", dpi=110)
    plt.close(fig)

    part = analysis.band_frf
    fig, (mag, phase, coherence) = plt.subplots(
        3, 1, figsize=(11, 10), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]}
    )
    for o in range(part.outputs):
        line = mag.semilogy(part.frequency, np.abs(part.h1[o]), lw=0.8, label=f"measured H1, output {o}")
        colour = line[0].get_color()
        mag.semilogy(part.frequency, np.abs(analysis.synthesized[o]), "--", color=colour, lw=0.8)
        phase.plot(part.frequency, np.degrees(np.angle(part.h1[o])), lw=0.8, color=colour)
        phase.plot(part.frequency, np.degrees(np.angle(analysis.synthesized[o])), "--", lw=0.8, color=colour)
        coherence.plot(part.frequency, part.coherence[o], lw=0.8, color=colour)
    for m in analysis.modes:
        mag.axvline(m.frequency, color="tab:red", lw=0.5, alpha=0.5)
    mag.set_ylabel("|H|")
    mag.set_title(
        f"measured (solid) vs synthesized from {len(analysis.modes)} modes (dashed); relative error "
        f"{100 * analysis.fit_error:.2f} %"
    )
    mag.legend(fontsize=7)
    phase.set_ylabel("phase (deg)")
    coherence.set_ylabel("coherence")
    coherence.set_ylim(0, 1.05)
    coherence.set_xlabel(f"frequency ({unit})")
    fig.tight_layout()
    fig.savefig(out / "frf.png", dpi=110)
    plt.close(fig)

    lines = [
        "# Modal analysis",
        "",
        f"FRF: {analysis.frf.method}; band {analysis.band[0]:.4g}-{analysis.band[1]:.4g} {unit}.",
        "",
        f"Synthesized FRF relative error {100 * analysis.fit_error:.2f} % over the band; mean "
        f"coherence {float(np.mean(part.coherence)):.3f}.",
        "",
        "![stabilization](stabilization.png)",
        "",
        "![frf](frf.png)",
        "",
        f"| frequency ({unit}) | std | damping ratio | std | orders stable |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {m.frequency:.6g} | {m.frequency_std:.2g} | {m.damping_ratio:.4g} | {m.damping_std:.2g} | "
        f"{m.orders_stable} |"
        for m in analysis.modes
    ]
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
