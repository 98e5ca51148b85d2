"""The ``scara calibrate --report`` folder: report.png and report.csv of the shaper choice.

report.png: (1) the identified model's two modes against the extension (the shaper's schedule, keyed by the
R motor position);
(2) each candidate's predicted residual amplitude against the modes' frequency error (-20 %, 0,
+20 %: the stiffness scaled by 0.8^2, 1, 1.2^2), the chosen one drawn thick; (3) each candidate's
worst time-to-settled over those three, the chosen one marked: the quantity the choice minimises.
report.csv: one row per candidate and frequency error, the figures the plot draws.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

CSV_COLUMNS = (
    "method",
    "condition",
    "frequency_error_percent",
    "amplitude_mm",
    "time_to_settled_s",
    "completion_s",
    "worst_time_to_settled_s",
    "chosen",
)


def frequency_error_percent(stiffness_factor: float) -> float:
    """A stiffness factor as the error of the mode frequencies (its square root), percent."""
    return round(100.0 * (math.sqrt(stiffness_factor) - 1.0), 6)


def rows(result: dict) -> list[dict]:
    """The CSV rows: per candidate (in the order predicted) and condition (by frequency error)."""
    out = []
    error = {c: frequency_error_percent(k) for c, k in result["stiffness_factors"].items()}
    for method, by_condition in result["predicted"].items():
        for c in sorted(error, key=error.__getitem__):
            p = by_condition[c]
            out.append(
                {
                    "method": method,
                    "condition": c,
                    "frequency_error_percent": error[c],
                    "amplitude_mm": p["amplitude_mm"],
                    "time_to_settled_s": p["time_to_settled_s"],
                    "completion_s": p["completion_s"],
                    "worst_time_to_settled_s": result["worst_time_to_settled_s"][method],
                    "chosen": int(method == result["chosen"]),
                }
            )
    return out


def write_report(result: dict, out: Path, set_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    table = rows(result)
    with open(out / "report.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(table)

    chosen = result["chosen"]
    sched = result["schedule"]
    fig, ax = plt.subplots(3, 1, figsize=(8.5, 11))
    r = sched["schedule_r_rad"]
    ax[0].plot(r, sched["schedule_f1_hz"], "o-", label="mode 1")
    ax[0].plot(r, sched["schedule_f2_hz"], "s-", label="mode 2")
    ax[0].set_xlabel("R motor position (rad), the schedule's span: wrist radius 0.25 to 0.35 m")
    ax[0].set_ylabel("frequency (Hz)")
    ident = result["identified"]
    ax[0].set_title(
        f"{set_name}: identified c1={ident['c1']:.4g} c2={ident['c2']:.4g} k1={ident['k1']:.4g} "
        f"k2={ident['k2']:.4g}: modes over the extension",
        fontsize=9,
    )
    ax[0].legend(fontsize=8)
    for method in result["predicted"]:
        mine = [r for r in table if r["method"] == method]
        x = [r["frequency_error_percent"] for r in mine]
        y = [r["amplitude_mm"] for r in mine]
        if method == chosen:
            ax[1].plot(x, y, "o-", color="black", lw=2.5, label=f"{method} (chosen)", zorder=3)
        else:
            ax[1].plot(x, y, ".-", lw=1.0, alpha=0.8, label=method)
    ax[1].set_xlabel("error of the model's mode frequencies (%)")
    ax[1].set_ylabel("predicted residual p-p (mm)")
    ax[1].set_yscale("log")
    ax[1].legend(fontsize=7, ncol=3)
    methods = list(result["predicted"])
    worst = [result["worst_time_to_settled_s"][m] for m in methods]
    colours = ["black" if m == chosen else "0.7" for m in methods]
    ax[2].barh(methods, worst, color=colours)
    ax[2].invert_yaxis()
    ax[2].set_xlabel("worst time-to-settled over -20 / 0 / +20 % (s)")
    ax[2].set_title(f"chosen: {chosen}, {result['worst_time_to_settled_s'][chosen]:.3f} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "report.png", dpi=100)
    plt.close(fig)
