"""The paper's test protocol (Sec. 6.1, Table 2) on the simulated robots.

Two robots, the same standard move to 16 arm extension positions 0.015 in apart, four
configurations; per robot and configuration the mean peak-to-peak residual amplitude, the mean
settling time to the 0.12 mm threshold, and the commanded completion time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller import config as ccfg
from controller.config import PRESETS
from sim_backend.physics.robots import (
    PAPER_SETTLING_THRESHOLD_MM,
    PAPER_WAFERS_PER_HOUR,
    ROBOT2,
    ROBOTS,
    RobotParams,
    get_robot,
)
from tools.runners.simulated import simulate_move
from tools.runners.standard import KI, base_config, standard_targets, stop_positions_counts
from tools.studies.parallel import map_jobs, warm_plants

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
#: per wafer (7.1 s / 120 / 0.030 s = 1.97): a pick and a place.  Back-solved from the paper's
#: own 7.1 s, so the throughput line restates the completion cost; it checks nothing.
MOVES_PER_WAFER = 2


@dataclass(frozen=True)
class Run:
    """One move's figures: from its own commanded completion and from the unsmoothed S-curve's
    end (the common instant of every configuration)."""

    robot: str
    preset: str
    stop: int
    amplitude_mm: float
    settling_ms: float
    left_band: bool  # the laser left the +-0.12 mm band after completion at all
    settled: bool
    amplitude_common_mm: float
    settling_common_ms: float
    completion_s: float
    amplitude_belt_mm: float  # the belt-only channel, from the own completion
    #: The motors' rigid share of the laser (laser - belt channel: tracking error through the
    #: kinematics), peak to peak from the own completion.
    amplitude_rigid_mm: float = math.nan


@dataclass(frozen=True)
class Job:
    robot: str
    preset: str
    stop: int
    form: str = "truncated"
    overrides: tuple[tuple[str, float], ...] = ()  # [smoother] keys, e.g. landing_s
    params: RobotParams | None = None  # a robot other than the named one (the fit)
    ki: float | None = None  # the servo card's integral gain on both axes (None: the standard KI)
    #: Half-width of the settling band about the target, mm (the paper's 0.12 mm read as a
    #: half-width; ``scara paperfit --band peak-to-peak`` reads it as a peak-to-peak width, 0.06).
    band_mm: float = PAPER_SETTLING_THRESHOLD_MM


def job_config(job: Job, robot: RobotParams) -> ccfg.ControllerConfig:
    """The preset's configuration with the smoother's form and any [smoother] overrides."""
    data = ccfg.apply_preset(base_config(robot), job.preset, job.form)
    data["smoother"].update(dict(job.overrides))
    if job.ki is not None:
        for axis in data["axis"].values():
            axis["ki"] = job.ki
    return ccfg.from_dict(data)


def run_one(job: Job) -> Run:
    robot = job.params or get_robot(job.robot)
    rec = simulate_move(robot, job.preset, job.stop, cfg=job_config(job, robot))
    if rec.faults:
        raise RuntimeError(f"{job.robot}/{job.preset} stop {job.stop}: {rec.faults}")
    res = rec.residual(job.band_mm)
    common = rec.residual_from(
        rec.raw_end_tick if rec.raw_end_tick is not None else rec.completion_tick, job.band_mm
    )
    left = bool(np.any(np.abs(rec.laser_mm[rec.completion_tick :]) > job.band_mm))
    belt = rec.laser_belt_mm[rec.completion_tick :] if rec.laser_belt_mm is not None else None
    return Run(
        job.robot,
        job.preset,
        job.stop,
        res.amplitude_mm,
        res.settling_s * 1e3,
        left,
        res.settled,
        common.amplitude_mm,
        common.settling_s * 1e3,
        rec.completion_s,
        float(np.ptp(belt)) if belt is not None else math.nan,
        float(np.ptp(rec.laser_mm[rec.completion_tick :] - belt)) if belt is not None else math.nan,
    )


def summarise(runs: list[Run]) -> dict:
    """One configuration's cell: means over the positions (settling: never-left runs count 0 ms,
    and a cell where no run left the band has ``settling_ms`` null, ``never_left_band`` true)."""
    never = not any(x.left_band for x in runs)
    return {
        "amplitude_mm": round(float(np.mean([x.amplitude_mm for x in runs])), 4),
        "amplitude_common_mm": round(float(np.mean([x.amplitude_common_mm for x in runs])), 4),
        "settling_ms": None if never else round(float(np.mean([x.settling_ms for x in runs])), 1),
        "never_left_band": never,
        "never_left_band_runs": int(sum(1 for x in runs if not x.left_band)),
        "settling_common_ms": round(float(np.mean([x.settling_common_ms for x in runs])), 1),
        "completion_s": round(float(np.mean([x.completion_s for x in runs])), 4),
        "amplitude_belt_mm": round(float(np.mean([x.amplitude_belt_mm for x in runs])), 4),
        "amplitude_rigid_mm": round(float(np.mean([x.amplitude_rigid_mm for x in runs])), 4),
        "unsettled_runs": int(sum(1 for x in runs if not x.settled)),
    }


def smoother_settings(form: str, overrides: dict | None = None) -> dict:
    """The smoother's set values as the output shows them (all "set", none measured)."""
    sm = ccfg.from_dict(ccfg.apply_preset(base_config(get_robot("robot1")), "smoother", form)).smoother
    values = {
        "form": form,
        "tau_s": sm.tau_s,
        "landing_s": sm.landing_s,
        "landing_counts": sm.landing_counts,
        "landing_speed_counts_s": sm.landing_speed_counts_s,
    }
    values.update(overrides or {})
    if form == "iir":
        values.pop("landing_s")
        values["landing_rule"] = (
            f"complete at the first tick after the S-curve's end with every axis within "
            f"{values['landing_counts']:g} counts of target and under "
            f"{values['landing_speed_counts_s']:g} counts/s"
        )
    else:
        values.pop("landing_counts")
        values.pop("landing_speed_counts_s")
        values["landing_rule"] = (
            f"truncated-exponential FIR of {values['landing_s'] * 1e3:g} ms: lands exactly "
            f"{values['landing_s'] * 1e3:g} ms after the S-curve (the completion cost is set)"
        )
    return {"set": values}


def _r_moves(jobs: list[Job]) -> list[tuple[RobotParams, float, float]]:
    out = []
    for job in jobs:
        robot = job.params or get_robot(job.robot)
        start, target = standard_targets(robot, job.stop)
        out.append((robot, start[1], target[1]))
    return out


def run_table2(
    positions: int = 16,
    robots: tuple[str, ...] = tuple(ROBOTS),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    form: str = "truncated",
    ki: float | None = None,
) -> dict:
    """Every (robot, preset, position) run; returns the ``--json`` document.  ``ki`` replaces the
    servo card's integral gain on both axes (default: the standard ``KI``, set)."""
    jobs = [
        Job(r, p, s, form, ki=ki)
        for r in robots
        for p in PRESETS
        for s in stop_positions_counts(get_robot(r), n=positions)
    ]
    warm_plants(_r_moves(jobs))  # the workers start with every discretization the moves use
    rows = map_jobs(run_one, jobs, workers, progress)
    out: dict = {
        "robots": {},
        "positions": positions,
        "smoother": smoother_settings(form),
        "servo": {"set": {"ki": KI if ki is None else ki}},
    }
    for r in robots:
        out["robots"][r] = {}
        for p in PRESETS:
            out["robots"][r][p] = summarise([row for row in rows if row.robot == r and row.preset == p])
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
    """Improvement of ``preset`` against ``original`` in percent (positive = better); a null
    settling time (never left the band) counts as 0 ms."""
    base = doc["robots"][robot]["original"][key] or 0.0
    val = doc["robots"][robot][preset][key] or 0.0
    return 100.0 * (base - val) / base if base else 0.0


def _settle_text(c: dict) -> str:
    return "never left" if c["settling_ms"] is None else f"{c['settling_ms']:.1f}"


def _ratio(sim: float | None, paper: float) -> float:
    return (sim or 0.0) / paper


def gap_lines(doc: dict) -> list[str]:
    """One line per cell class: what the simulator gets wrong (sim/paper, computed from ``doc``)
    and the model's reason for it (the causes are measured by ``scara paperfit``)."""
    robots = [r for r in doc["robots"] if r in PAPER_TABLE2]
    form = doc["smoother"]["set"]["form"]

    def ratios(preset: str, key: str, idx: int) -> str:
        return ", ".join(
            f"{r} x{_ratio(doc['robots'][r][preset][key], PAPER_TABLE2[r][preset][idx]):.2f}" for r in robots
        )

    out = ["what the simulator gets wrong (sim/paper; causes measured by `scara paperfit`):"]
    out.append(
        f"  original amplitude ({ratios('original', 'amplitude_mm', 0)}): Robot1 is the paper's "
        f"identified arm (not fitted to this row); Robot2: {ROBOT2.description}"
    )
    out.append(
        f"  original settling ({ratios('original', 'settling_ms', 1)}): the belts' damping decays "
        "far faster than the paper's arms (Robot1's 164 ms needs a decay rate several times lower "
        "than the identified c1, c2 give)"
    )
    out.append(
        f"  smoother amplitude ({ratios('smoother', 'amplitude_mm', 0)}): "
        + (
            "the IIR's window starts at its landing, hundreds of ms later, when the arm has decayed"
            if form == "iir"
            else "the truncated FIR lands exactly 30 ms (set) after the S-curve; from the common "
            "instant (S-curve end) the reduction is smaller"
        )
    )
    never = [r for r in robots if doc["robots"][r]["smoother"]["never_left_band"]]
    out.append(
        "  smoother settling: "
        + (f"{', '.join(never)} never left the 0.12 mm band (paper 80 / 386 ms): " if never else "")
        + "the residual the model leaves after smoothing is too small or decays too fast"
    )
    belt = ", ".join(f"{r} {improvement(doc, r, 'pid_tuning', 'amplitude_belt_mm'):+.0f} %" for r in robots)
    rigid = ", ".join(
        f"{r} {doc['robots'][r]['original']['amplitude_rigid_mm']:.3f} -> "
        f"{doc['robots'][r]['pid_tuning']['amplitude_rigid_mm']:.3f} mm"
        for r in robots
    )
    if doc.get("servo", {}).get("set", {}).get("ki", KI):
        why = (
            "the laser also sees the motors' return to target: the servo integrator's charge from "
            "the deceleration holds the T motor Ki I / Kp short of it at completion, more with the "
            "tuned lower Kp"
        )
        then = "; `--ki 0` shows it without the integrator"
    else:
        why = "no integrator (Ki 0): the laser sees only the tuned loops' small tracking lag"
        then = ""
    out.append(
        f"  PID tuning amplitude ({ratios('pid_tuning', 'amplitude_mm', 0)}): {why} "
        f"(rigid share {rigid}; belt-only channel improvement: {belt}{then})"
    )
    out.append(
        "  completion cost: "
        + (
            "measured by the landing rule (set tolerance): the untruncated IIR is still far from "
            "target when the S-curve ends"
            if form == "iir"
            else "set by landing_s = the paper's 30 ms, so +30 ms is an input, not a result"
        )
    )
    return out


def format_table(doc: dict) -> str:
    robots = list(doc["robots"])
    sm = doc["smoother"]["set"]
    lines = [
        f"Table 2 on the simulated robots ({doc['positions']} arm positions); paper values in brackets",
        f"smoother (set): form {sm['form']}, tau {sm['tau_s'] * 1e3:g} ms; {sm['landing_rule']}",
        "amplitude: laser peak-to-peak from each configuration's own commanded completion; "
        "common: from the unsmoothed S-curve's end",
    ]
    ki = doc.get("servo", {}).get("set", {}).get("ki", KI)
    if ki != KI:
        lines.append(f"servo card (set): Ki {ki:g} on both axes (standard {KI:g}; the paper gives none)")
    lines.append("")
    head = (
        f"{'':14s}"
        + "".join(f"{'amp ' + r + ' (mm)':>22s}{'common':>9s}" for r in robots)
        + "".join(f"{'settle ' + r + ' (ms)':>24s}" for r in robots)
    )
    lines.append(head)
    for p in PRESETS:
        cells = []
        for r in robots:
            c = doc["robots"][r][p]
            cells.append(
                f"{c['amplitude_mm']:>11.3f} [{PAPER_TABLE2[r][p][0]:.3f}]{c['amplitude_common_mm']:>9.3f}"
            )
        for r in robots:
            c = doc["robots"][r][p]
            unsettled = "*" if c["unsettled_runs"] else " "
            cells.append(f"{_settle_text(c):>12s}{unsettled}[{PAPER_TABLE2[r][p][1]:>5d}]")
        lines.append(
            f"{p:14s}"
            + "".join(f"{x:>31s}" for x in cells[: len(robots)])
            + "".join(f"{x:>24s}" for x in cells[len(robots) :])
        )
        if p != "original":
            imp = []
            for r in robots:
                pb, pv = PAPER_TABLE2[r]["original"][0], PAPER_TABLE2[r][p][0]
                common = 100.0 * (
                    1
                    - doc["robots"][r][p]["amplitude_common_mm"]
                    / doc["robots"][r]["original"]["amplitude_common_mm"]
                )
                own = improvement(doc, r, p, "amplitude_mm")
                imp.append(f"{own:>10.1f}% [{100 * (pb - pv) / pb:4.1f}%]{common:>8.1f}%")
            for r in robots:
                pb, pv = PAPER_TABLE2[r]["original"][1], PAPER_TABLE2[r][p][1]
                paper = f"[{100 * (pb - pv) / pb:4.1f}%]"
                if doc["robots"][r][p]["settling_ms"] is None:
                    imp.append(f"{'(never left)':>13s}{paper}")
                else:
                    imp.append(f"{improvement(doc, r, p, 'settling_ms'):>10.1f}% {paper}")
            lines.append(
                f"{'  improvement':14s}"
                + "".join(f"{x:>31s}" for x in imp[: len(robots)])
                + "".join(f"{x:>24s}" for x in imp[len(robots) :])
            )
    lines.append("")
    first = doc["robots"][robots[0]]
    how = "measured by the landing rule" if sm["form"] == "iir" else "set by landing_s"
    lines.append(
        f"commanded completion ({how}): original {first['original']['completion_s']:.3f} s, "
        f"smoothed {first['smoother']['completion_s']:.3f} s: "
        f"+{doc['completion_time_increase_ms']:.0f} ms, "
        f"+{doc['completion_time_increase_percent']:.2f} % "
        f"[paper +30 ms, +{PAPER_COMPLETION_INCREASE_PERCENT} %]"
    )
    lines.append(
        f"throughput loss at 120 wafers/hour ({MOVES_PER_WAFER} moves per wafer, set: back-solved "
        f"from the paper's 7.1 s): {doc['throughput_loss_percent_at_120wph']:.3f} %, "
        f"{doc['throughput_loss_s_per_hour']:.1f} s per hour [paper 0.19 %, 7.1 s]"
    )
    if any(doc["robots"][r][p]["unsettled_runs"] for r in robots for p in PRESETS):
        lines.append("* some runs had not settled by the end of the record")
    if set(robots) <= set(PAPER_TABLE2):
        lines.append("")
        lines.extend(gap_lines(doc))
    return "\n".join(lines)
