"""The paper's test protocol (Sec. 6.1, Table 2) on the simulated robots.

Two robots, the same standard move to 16 arm extension positions 0.015 in apart, four
configurations; per robot and configuration the mean peak-to-peak residual amplitude, the mean
settling time to the 0.12 mm threshold, and the commanded completion time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.config import PRESETS
from sim_backend.physics.robots import PAPER_WAFERS_PER_HOUR, ROBOTS, get_robot
from tools.runners.simulated import simulate_move
from tools.runners.standard import stop_positions_counts
from tools.studies.parallel import map_jobs

#: Table 2 of the paper: mean amplitude (mm) and settling time (ms) over 16 arm positions.
PAPER_TABLE2 = {
    "robot1": {
        "original": (0.280, 164),
        "smoother": (0.153, 80),
        "pid_tuning": (0.252, 157),
        "smoother_pid": (0.133, 74),
    },
    "robot2": {
        "original": (0.570, 611),
        "smoother": (0.319, 386),
        "pid_tuning": (0.450, 469),
        "smoother_pid": (0.230, 279),
    },
}
#: Sec. 6.2: "a 3.45 % increment in the commanded motion completion time (30ms per motion)".
PAPER_COMPLETION_INCREASE_PERCENT = 3.45
#: Sec. 6.2's "7.1 seconds per hour" at 120 wafers/hour and 30 ms per motion implies two motions
#: per wafer (7.1 s / 120 / 0.030 s = 1.97): a pick and a place.
MOVES_PER_WAFER = 2


@dataclass(frozen=True)
class Cell:
    amplitude_mm: float
    settling_ms: float
    completion_s: float
    unsettled_runs: int


def _one(job: tuple[str, str, int]) -> tuple[str, str, int, float, float, float, bool]:
    robot_name, preset, stop = job
    rec = simulate_move(get_robot(robot_name), preset, stop)
    if rec.faults:
        raise RuntimeError(f"{robot_name}/{preset} stop {stop}: {rec.faults}")
    res = rec.residual()
    return robot_name, preset, stop, res.amplitude_mm, res.settling_s * 1e3, rec.completion_s, res.settled


def run_table2(
    positions: int = 16,
    robots: tuple[str, ...] = tuple(ROBOTS),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Every (robot, preset, position) run; returns the ``--json`` document."""
    jobs = [
        (r, p, s) for r in robots for p in PRESETS for s in stop_positions_counts(get_robot(r), n=positions)
    ]
    rows = map_jobs(_one, jobs, workers, progress)
    out: dict = {"robots": {}, "positions": positions}
    for r in robots:
        out["robots"][r] = {}
        for p in PRESETS:
            sel = [row for row in rows if row[0] == r and row[1] == p]
            out["robots"][r][p] = {
                "amplitude_mm": round(float(np.mean([x[3] for x in sel])), 4),
                "settling_ms": round(float(np.mean([x[4] for x in sel])), 1),
                "completion_s": round(float(np.mean([x[5] for x in sel])), 4),
                "unsettled_runs": int(sum(1 for x in sel if not x[6])),
            }
    base = out["robots"][robots[0]]["original"]["completion_s"]
    smooth = out["robots"][robots[0]]["smoother"]["completion_s"]
    inc = 100.0 * (smooth - base) / base
    out["completion_time_increase_percent"] = round(inc, 2)
    out["completion_time_increase_ms"] = round((smooth - base) * 1e3, 1)
    # Throughput at the paper's 120 wafers/hour, MOVES_PER_WAFER moves per wafer.
    lost_s_per_hour = (smooth - base) * MOVES_PER_WAFER * PAPER_WAFERS_PER_HOUR
    out["throughput_loss_s_per_hour"] = round(lost_s_per_hour, 2)
    out["throughput_loss_percent_at_120wph"] = round(100.0 * lost_s_per_hour / 3600.0, 3)
    return out


def improvement(doc: dict, robot: str, preset: str, key: str) -> float:
    """Improvement of ``preset`` against ``original`` in percent (positive = better)."""
    base = doc["robots"][robot]["original"][key]
    val = doc["robots"][robot][preset][key]
    return 100.0 * (base - val) / base if base else 0.0


def format_table(doc: dict) -> str:
    robots = list(doc["robots"])
    lines = [
        f"Table 2 on the simulated robots ({doc['positions']} arm positions); paper values in brackets",
        "",
    ]
    head = (
        f"{'':14s}"
        + "".join(f"{'amp ' + r + ' (mm)':>22s}" for r in robots)
        + "".join(f"{'settle ' + r + ' (ms)':>24s}" for r in robots)
    )
    lines.append(head)
    for p in PRESETS:
        cells = []
        for r in robots:
            c = doc["robots"][r][p]
            cells.append(f"{c['amplitude_mm']:>11.3f} [{PAPER_TABLE2[r][p][0]:.3f}]")
        for r in robots:
            c = doc["robots"][r][p]
            unsettled = "*" if c["unsettled_runs"] else " "
            cells.append(f"{c['settling_ms']:>12.1f}{unsettled}[{PAPER_TABLE2[r][p][1]:>5d}]")
        lines.append(
            f"{p:14s}"
            + "".join(f"{x:>22s}" for x in cells[: len(robots)])
            + "".join(f"{x:>24s}" for x in cells[len(robots) :])
        )
        if p != "original":
            imp = []
            for key, idx in (("amplitude_mm", 0), ("settling_ms", 1)):
                for r in robots:
                    pb, pv = PAPER_TABLE2[r]["original"][idx], PAPER_TABLE2[r][p][idx]
                    imp.append(f"{improvement(doc, r, p, key):>10.1f}% [{100 * (pb - pv) / pb:4.1f}%]")
            lines.append(
                f"{'  improvement':14s}"
                + "".join(f"{x:>22s}" for x in imp[: len(robots)])
                + "".join(f"{x:>24s}" for x in imp[len(robots) :])
            )
    lines.append("")
    first = doc["robots"][robots[0]]
    lines.append(
        f"commanded completion: original {first['original']['completion_s']:.3f} s, "
        f"smoothed {first['smoother']['completion_s']:.3f} s: "
        f"+{doc['completion_time_increase_ms']:.0f} ms, "
        f"+{doc['completion_time_increase_percent']:.2f} % "
        f"[paper +30 ms, +{PAPER_COMPLETION_INCREASE_PERCENT} %]"
    )
    lines.append(
        f"throughput loss at 120 wafers/hour ({MOVES_PER_WAFER} moves per wafer): "
        f"{doc['throughput_loss_percent_at_120wph']:.3f} %, "
        f"{doc['throughput_loss_s_per_hour']:.1f} s per hour [paper 0.19 %, 7.1 s]"
    )
    if any(doc["robots"][r][p]["unsettled_runs"] for r in robots for p in PRESETS):
        lines.append("* some runs had not settled by the end of the record")
    return "\n".join(lines)
