"""The smoother's frontier: amplitude reduction against completion cost.

The paper reports one point, -45 % amplitude at +3.45 % commanded completion time, for its
printed IIR (tau = 50 ms).  Here the same smoother is run in its two forms over their one knob:

* ``iir``: the untruncated filter, landing by the rule, for landing tolerances N counts (speed
  threshold 100 N counts/s, so the position tolerance binds: the tail's speed is 20 counts/s per
  count of error at tau = 50 ms);
* ``truncated``: the truncated-exponential FIR, for kernel lengths L.

Each point: the mean over the robots of the amplitude reduction against the unsmoothed
original (from each configuration's own completion, and from the common instant, the S-curve's
end) and the measured increase of commanded completion time.  Every knob value is set; the
reductions and costs are measured.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_backend.physics.robots import get_robot
from tools.runners.standard import stop_positions_counts
from tools.studies.parallel import map_jobs
from tools.studies.table2 import PAPER_COMPLETION_INCREASE_PERCENT, PAPER_TABLE2, Job, Run, run_one

IIR_TOLERANCES_COUNTS = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
TRUNCATION_LENGTHS_S = (0.010, 0.020, 0.030, 0.050, 0.080, 0.120, 0.200, 0.300)
ROBOTS = ("robot1", "robot2")


def paper_point() -> dict:
    """The paper's point: Table 2's mean smoother amplitude reduction, Sec. 6.2's cost."""
    red = [100 * (1 - PAPER_TABLE2[r]["smoother"][0] / PAPER_TABLE2[r]["original"][0]) for r in ROBOTS]
    return {
        "completion_cost_percent": PAPER_COMPLETION_INCREASE_PERCENT,
        "amplitude_reduction_percent": round(float(np.mean(red)), 1),
    }


@dataclass(frozen=True)
class Point:
    form: str
    setting: dict  # the knob (set)
    completion_cost_percent: float
    amplitude_reduction_percent: float  # from each configuration's own completion
    amplitude_reduction_common_percent: float  # from the S-curve's end


def _overrides(form: str, knob: float) -> tuple[tuple[str, float], ...]:
    if form == "iir":
        return (("landing_counts", knob), ("landing_speed_counts_s", 100.0 * knob))
    return (("landing_s", knob),)


def run_frontier(
    positions: int = 4,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    tolerances: tuple[float, ...] = IIR_TOLERANCES_COUNTS,
    lengths: tuple[float, ...] = TRUNCATION_LENGTHS_S,
) -> dict:
    """The ``--json`` document: one point per knob value of each form, and the paper's."""
    knobs = [("iir", n) for n in tolerances] + [("truncated", x) for x in lengths]
    stops = {r: stop_positions_counts(get_robot(r), n=positions) for r in ROBOTS}
    jobs = [Job(r, "original", s) for r in ROBOTS for s in stops[r]]
    jobs += [Job(r, "smoother", s, f, _overrides(f, k)) for f, k in knobs for r in ROBOTS for s in stops[r]]
    runs: list[Run] = map_jobs(run_one, jobs, workers, progress)
    per = len(ROBOTS) * positions
    base, rest = runs[:per], runs[per:]

    def mean(rows: list[Run], key: str, robot: str) -> float:
        return float(np.mean([getattr(x, key) for x in rows if x.robot == robot]))

    points = []
    for i, (form, knob) in enumerate(knobs):
        rows = rest[i * per : (i + 1) * per]
        own = [100 * (1 - mean(rows, "amplitude_mm", r) / mean(base, "amplitude_mm", r)) for r in ROBOTS]
        com = [
            100 * (1 - mean(rows, "amplitude_common_mm", r) / mean(base, "amplitude_common_mm", r))
            for r in ROBOTS
        ]
        t0 = float(np.mean([x.completion_s for x in base]))
        t1 = float(np.mean([x.completion_s for x in rows]))
        setting = dict(_overrides(form, knob))
        points.append(
            Point(
                form,
                {"set": setting},
                round(100 * (t1 - t0) / t0, 2),
                round(float(np.mean(own)), 1),
                round(float(np.mean(com)), 1),
            )
        )
    return {
        "positions": positions,
        "robots": list(ROBOTS),
        "tau_s": {"set": 0.05},
        "points": [p.__dict__ for p in points],
        "paper": paper_point(),
    }


def format_frontier(doc: dict) -> str:
    lines = [
        f"Smoother frontier (tau 50 ms, set; {doc['positions']} positions, mean of "
        f"{', '.join(doc['robots'])}); amplitude reduction against the unsmoothed original",
        "",
        f"{'form':10s}{'knob (set)':>28s}{'completion cost':>17s}{'reduction own':>15s}{'common':>10s}",
    ]
    for p in doc["points"]:
        s = p["setting"]["set"]
        knob = (
            f"N = {s['landing_counts']:g} counts"
            if p["form"] == "iir"
            else f"L = {s['landing_s'] * 1e3:g} ms"
        )
        lines.append(
            f"{p['form']:10s}{knob:>28s}{p['completion_cost_percent']:>16.2f}%"
            f"{p['amplitude_reduction_percent']:>14.1f}%{p['amplitude_reduction_common_percent']:>9.1f}%"
        )
    pp = doc["paper"]
    lines.append(
        f"{'paper':10s}{'tau 50 ms, printed IIR':>28s}{pp['completion_cost_percent']:>16.2f}%"
        f"{pp['amplitude_reduction_percent']:>14.1f}%{'':>10s}"
    )
    lines.append("")
    lines.append(
        "own: from each configuration's own commanded completion (the paper's protocol); common: "
        "from the unsmoothed S-curve's end (for the IIR this window sees the command still creeping "
        "to target)"
    )
    return "\n".join(lines)


def plot_frontier(doc: dict, path: str) -> None:
    """Amplitude reduction against completion cost, both forms and the paper's point (PNG)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    for form, colour in (("iir", "tab:blue"), ("truncated", "tab:orange")):
        pts = [p for p in doc["points"] if p["form"] == form]
        x = [p["completion_cost_percent"] for p in pts]
        ax.plot(x, [p["amplitude_reduction_percent"] for p in pts], "o-", color=colour, label=f"{form}, own")
        ax.plot(
            x,
            [p["amplitude_reduction_common_percent"] for p in pts],
            "s--",
            color=colour,
            alpha=0.6,
            label=f"{form}, common instant",
        )
        for p, xi in zip(pts, x, strict=True):
            s = p["setting"]["set"]
            text = f"{s['landing_counts']:g} ct" if form == "iir" else f"{s['landing_s'] * 1e3:g} ms"
            ax.annotate(
                text,
                (xi, p["amplitude_reduction_percent"]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
    pp = doc["paper"]
    ax.plot([pp["completion_cost_percent"]], [pp["amplitude_reduction_percent"]], "k*", ms=14, label="paper")
    ax.set_xscale("log")
    ax.set_ylim(-100, 100)
    ax.set_xlabel("commanded completion time increase (%)")
    ax.set_ylabel("amplitude reduction vs original (%)")
    ax.set_title("Smoother frontier (scara frontier --plot)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.savefig(path, dpi=110)
