"""The paper's own numbers as measured data: what the simulator gets wrong, cell by
cell, and the gain of re-identifying its free parameters on cells held out of the fit.

Data (``paper_cells``): Table 2's 16 cells (two robots, four configurations, mean amplitude and
settling), each with the half-unit of its last printed digit as its uncertainty; Sec. 6.2's
completion cost (3.45 %) and Sec. 4.2's dominant period (565 counts).  The last two are *inputs*
of the simulator, not tests of it: the truncated smoother's kernel length is set to the paper's
30 ms, and the tooth ripple's period is the paper's 571-count tooth span.  They are listed with
``scored: false``.

Metric: the mean over scored cells of max(0, |log(sim / paper)| - log(1 + u / paper)), u the
printed uncertainty; a settling time under one loop period (the laser never left the band)
counts as one period (1 ms), so a cell that never leaves the band is far from the paper's 80 ms.

Free parameters (``FREE``): per robot, the belts' damping and stiffness as factors on the
paper's identified c1, c2, k1, k2 (identified "for one of the robots"; belt tension and wear
change both) and the strength of the R motor's tooth-engagement ripple (Sec. 4.2's uneven
torque); shared by both robots, the servo card's integral gain Ki (the paper keeps it unchanged
and does not give it).  With ``extra``, per robot an unmodelled mode (``EXTRA``: frequency and
gain; the column / inner-arm belts the paper names in Sec. 3.2), off in the baseline.  Set, not
fitted: the motors, Kp and Kd (the paper's), the move, the laser's beam angle, tau and the
truncated kernel's 30 ms.  The settling band is read as +-0.12 mm (``half-width``, table2's) or
as 0.12 mm peak to peak (``peak-to-peak``, +-0.06 mm), ``BANDS_MM``.

Fit: the original and smoother rows of both robots (8 cells); held out: the PID-tuning and
smoother + PID rows (8 cells), which the fit never sees.  Search, on ``fit_positions`` arm
positions: a coarse grid per robot (``GRID``) at each shared value (``SHARED_GRID``), keeping the
shared value whose robots' best points sum lowest, then a coordinate search in the log of each
parameter within its range from the best point (``SEARCH_STEPS``: up to 3 rounds of factor-1.41
steps, each trying every parameter up and down and keeping each robot's best; a shared parameter
moves for both robots and is judged on their sum); every stage is
one batch of independent runs on ``map_jobs``.  Coarse by design (minutes, not hours): the fitted
values are good to about 20 %.
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from controller.config import PRESETS
from sim_backend.physics.arm import IDENTIFIED
from sim_backend.physics.robots import (
    PAPER_SETTLING_THRESHOLD_MM,
    PAPER_TOOTH_SPAN_COUNTS,
    ROBOT1,
    ROBOT2_GUESS,
    RobotParams,
)
from tools.runners.standard import KI, stop_positions_counts
from tools.studies.parallel import map_jobs
from tools.studies.table2 import (
    PAPER_COMPLETION_INCREASE_PERCENT,
    PAPER_TABLE2,
    Job,
    Run,
    run_one,
    summarise,
)

PAPER_PERIOD_COUNTS = 565.0  # Sec. 4.2, Fig. 8
ROBOT_NAMES = ("robot1", "robot2")
FIT_PRESETS = ("original", "smoother")
HELD_OUT_PRESETS = ("pid_tuning", "smoother_pid")
SETTLING_FLOOR_MS = 1.0  # one loop period
#: Stage 1, a coarse grid per robot (every combination; one batch), against local minima of the
#: coordinate search (the smoother rows' "never left the band" cells are flat almost everywhere).
#: The shared parameters' grid values are tried for both robots at once (``SHARED_GRID``).
GRID = {
    "damping_scale": (0.1, 0.25, 0.6),
    "stiffness_scale": (0.8, 1.6),
    "tooth_strength_nm": (0.02, 0.06),
}
SHARED_GRID = {"ki": (0.25, 1.0)}
#: Stage 2, the coordinate search from the best of baseline and grid: (step factor, at most this
#: many rounds); each round is one batch.
SEARCH_STEPS = ((math.sqrt(2.0), 3),)
METRIC = "mean over scored cells of max(0, |ln(sim/paper)| - ln(1 + u/paper)); settling floored at 1 ms"


@dataclass(frozen=True)
class Free:
    name: str
    lo: float
    hi: float
    reason: str
    shared: bool = False  # one value for both robots (the same servo card)


FREE = (
    Free(
        "damping_scale",
        0.05,
        2.0,
        "factor on the identified c1, c2: the paper identified them on one robot; belt damping "
        "varies with tension and wear, and damping ratios of 0.2-8 % are usual for timing belts",
    ),
    Free(
        "stiffness_scale",
        0.5,
        2.0,
        "factor on the identified k1, k2: belt tension and tooth stiffness differ between robots "
        "(the paper: tooth stiffness is hard to determine); +-2x keeps the modes within 12-37 Hz",
    ),
    Free(
        "tooth_strength_nm",
        0.002,
        0.2,
        "R-motor tooth-engagement torque ripple (Sec. 4.2): at most 6 % of the 3.2 N m amplifier "
        "peak; it excites the arm whatever the command, which the smoother cannot reach",
    ),
    Free(
        "ki",
        0.05,
        2.0,
        "the servo card's integral gain (PID units per count-sample), one value for both robots and "
        "axes and unchanged by the tuning (Sec. 5: 'the integral gains remain unchanged'; the paper "
        "does not give it): 0.05-2 puts the original loops' integrator zero at 1-44 rad/s, at least "
        "5x below their 237 rad/s",
        shared=True,
    ),
)
SHARED = tuple(f.name for f in FREE if f.shared)
#: ``--extra-mode``: an unmodelled mode (``Effects.extra_mode_*``, damping ratio 0.02 set), per
#: robot; off in the baseline (no values), tried in the grid at ``EXTRA_GRID``.
EXTRA = (
    Free(
        "extra_mode_hz",
        3.0,
        40.0,
        "a resonance of the belts between the motors and the column / inner arm, outside Eq. (5): "
        "the paper's own candidate for its model's misfit at small amplitudes (Sec. 3.2, cross "
        "validation); 3-40 Hz, below the original motor loops' 42 Hz",
    ),
    Free(
        "extra_mode_gain",
        1e-7,
        1e-5,
        "that mode's deflection per T-joint acceleration (rad per rad/s^2): at the move's 50 rad/s^2 "
        "peak 1.5 um to 0.15 mm of quasi-static deflection on the 0.3 m lever arm",
    ),
)
EXTRA_GRID = {"extra_mode_hz": (8.0,), "extra_mode_gain": (1e-7, 1.5e-6)}
#: The settling band's half-width about the target for each reading of Sec. 6.1's "within a fixed
#: threshold (set to 0.12mm)": the 0.12 mm as the band's half-width (``scara table2``'s reading),
#: or as its peak-to-peak width like the amplitude's (+-0.06 mm).  The paper's own Robot1
#: smoother + PID cell (0.133 mm peak to peak, settling 74 ms) cannot leave a +-0.12 mm band
#: unless offset by more than 0.053 mm; under the peak-to-peak reading it can.
BANDS_MM = {"half-width": PAPER_SETTLING_THRESHOLD_MM, "peak-to-peak": PAPER_SETTLING_THRESHOLD_MM / 2}


def baseline_params(robot: str) -> dict[str, float]:
    """The unfitted model's values: Robot1 the paper's identified arm, Robot2 the old guess."""
    if robot == "robot1":
        return {
            "damping_scale": 1.0,
            "stiffness_scale": 1.0,
            "tooth_strength_nm": ROBOT1.effects.tooth_strength_nm,
            "ki": KI,
        }
    return {
        "damping_scale": ROBOT2_GUESS.belts.c1 / IDENTIFIED.c1,
        "stiffness_scale": ROBOT2_GUESS.belts.k1 / IDENTIFIED.k1,
        "tooth_strength_nm": ROBOT2_GUESS.effects.tooth_strength_nm,
        "ki": KI,
    }


def make_robot(robot: str, values: dict[str, float]) -> RobotParams:
    base = ROBOT1 if robot == "robot1" else ROBOT2_GUESS
    effects = replace(base.effects, tooth_strength_nm=values["tooth_strength_nm"])
    if "extra_mode_gain" in values:
        effects = replace(
            effects, extra_mode_hz=values["extra_mode_hz"], extra_mode_gain=values["extra_mode_gain"]
        )
    return replace(
        base,
        belts=IDENTIFIED.scaled(damping=values["damping_scale"], stiffness=values["stiffness_scale"]),
        effects=effects,
    )


def paper_cells() -> list[dict]:
    """The paper's numbers as data, with the uncertainty their printed precision allows."""
    cells = []
    for r in ROBOT_NAMES:
        for p in PRESETS:
            amp, settle = PAPER_TABLE2[r][p]
            cells.append({"name": f"{r}/{p}/amplitude_mm", "paper": {"value": amp, "uncertainty": 0.0005}})
            cells.append(
                {"name": f"{r}/{p}/settling_ms", "paper": {"value": float(settle), "uncertainty": 0.5}}
            )
    cells.append(
        {
            "name": "completion_time_increase_percent",
            "paper": {"value": PAPER_COMPLETION_INCREASE_PERCENT, "uncertainty": 0.005},
            "scored": False,
            "why_not_scored": "an input: the truncated smoother's length is set to the paper's 30 ms",
        }
    )
    cells.append(
        {
            "name": "dominant_period_counts",
            "paper": {"value": PAPER_PERIOD_COUNTS, "uncertainty": 0.5},
            "scored": False,
            "why_not_scored": "an input: the tooth ripple's period is the paper's "
            f"{PAPER_TOOTH_SPAN_COUNTS:g}-count tooth span (scara figures --period unknown finds "
            "a period it is not told)",
        }
    )
    return cells


def cell_distance(sim: float | None, paper: float, unc: float, settling: bool) -> float:
    value = sim or 0.0
    if settling:
        value = max(value, SETTLING_FLOOR_MS)
    if value <= 0:
        return math.inf
    return max(0.0, abs(math.log(value / paper)) - math.log1p(unc / paper))


Values = dict[str, float]  # one robot's free-parameter values (FREE's names)


def _jobs(models: dict[str, Values], presets: tuple[str, ...], positions: int, band_mm: float) -> list[Job]:
    jobs = []
    for r, values in models.items():
        robot = make_robot(r, values)
        jobs += [
            Job(r, p, s, params=robot, ki=values["ki"], band_mm=band_mm)
            for p in presets
            for s in stop_positions_counts(robot, n=positions)
        ]
    return jobs


def evaluate_many(
    models: list[dict[str, Values]],
    presets: tuple[str, ...],
    positions: int,
    workers: int | None,
    band_mm: float = PAPER_SETTLING_THRESHOLD_MM,
) -> list[dict[str, dict[str, dict]]]:
    """For each model {robot: values}: {robot: {preset: table2 cell}}; one batch of runs."""
    jobs: list[Job] = []
    spans = []
    for m in models:
        js = _jobs(m, presets, positions, band_mm)
        spans.append((len(jobs), len(js)))
        jobs += js
    runs: list[Run] = map_jobs(run_one, jobs, workers)
    out = []
    for (start, n), m in zip(spans, models, strict=True):
        rows = runs[start : start + n]
        out.append(
            {
                r: {p: summarise([x for x in rows if x.robot == r and x.preset == p]) for p in presets}
                for r in m
            }
        )
    return out


def distance(sim: dict[str, dict[str, dict]], presets: tuple[str, ...]) -> float:
    ds = []
    for r, cells in sim.items():
        for p in presets:
            amp, settle = PAPER_TABLE2[r][p]
            ds.append(cell_distance(cells[p]["amplitude_mm"], amp, 0.0005, False))
            ds.append(cell_distance(cells[p]["settling_ms"], float(settle), 0.5, True))
    return float(np.mean(ds))


def _describe(current: dict[str, Values], best: dict[str, float]) -> str:
    return "; ".join(
        f"{r} {best[r]:.3f} (" + ", ".join(f"{k} {current[r][k]:.3g}" for k in current[r]) + ")"
        for r in ROBOT_NAMES
    )


def fit(
    positions: int = 2,
    workers: int | None = None,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
    band_mm: float = PAPER_SETTLING_THRESHOLD_MM,
    extra: bool = False,
) -> tuple[dict[str, Values], list[dict]]:
    """Grid, then coordinate search on the fit rows: per-robot parameters robot by robot (the
    robots are independent), shared ones (``SHARED``) for both robots at once, judged on the sum
    of both robots' distances.  Returns the fitted values and the search history."""
    current = {r: baseline_params(r) for r in ROBOT_NAMES}

    def score_batch(cands: list[dict[str, Values]]) -> list[dict[str, float]]:
        sims = evaluate_many(cands, FIT_PRESETS, positions, workers, band_mm)
        return [{r: distance({r: s[r]}, FIT_PRESETS) for r in s} for s in sims]

    free_set = FREE + (EXTRA if extra else ())
    grid_axes = {**GRID, **(EXTRA_GRID if extra else {})}
    grid = [dict(zip(grid_axes, combo, strict=True)) for combo in itertools.product(*grid_axes.values())]
    shared = [dict(zip(SHARED_GRID, c, strict=True)) for c in itertools.product(*SHARED_GRID.values())]
    starts = [{r: current[r]} for r in ROBOT_NAMES] + [
        {r: {**current[r], **g, **sh}} for sh in shared for r in ROBOT_NAMES for g in grid
    ]
    log(
        f"paperfit: baseline and a {len(grid)}-point grid per robot at {len(shared)} shared "
        f"values ({len(starts)} models)"
    )
    scores = score_batch(starts)
    best = {r: scores[i][r] for i, r in enumerate(ROBOT_NAMES)}
    for r in ROBOT_NAMES:
        log(f"paperfit: baseline {r} {best[r]:.3f}")
    # The shared values: each robot's best grid point at that value; keep the value whose sum is
    # lowest (the baseline counts as a candidate at its own shared value).
    by_shared: dict[tuple, dict[str, tuple[float, Values]]] = {}
    for m, sc in zip(starts, scores, strict=True):
        ((r, v),) = m.items()
        key = tuple(v[k] for k in SHARED)
        if r not in by_shared.setdefault(key, {}) or sc[r] < by_shared[key][r][0]:
            by_shared[key][r] = (sc[r], v)
    key = min(
        (k for k in by_shared if set(by_shared[k]) == set(ROBOT_NAMES)),
        key=lambda k: sum(by_shared[k][r][0] for r in ROBOT_NAMES),
    )
    for r in ROBOT_NAMES:
        best[r], current[r] = by_shared[key][r][0], dict(by_shared[key][r][1])
    log("paperfit: grid best " + _describe(current, best))
    history = [{"step": "grid", "distance": dict(best)}]
    for factor, rounds in SEARCH_STEPS:
        for _ in range(rounds):
            cands: list[dict[str, Values]] = []
            for f in free_set:
                for direction in (factor, 1 / factor):
                    moved = {}
                    for r in ROBOT_NAMES:
                        if f.name not in current[r]:
                            continue  # the extra mode, off at this robot's point (the baseline)
                        v = dict(current[r])
                        v[f.name] = min(f.hi, max(f.lo, v[f.name] * direction))
                        if v[f.name] != current[r][f.name]:
                            moved[r] = v
                    if f.shared and len(moved) == len(ROBOT_NAMES):
                        cands.append(moved)
                    elif not f.shared:
                        cands += [{r: v} for r, v in moved.items()]
            scores = score_batch(cands)
            # Each robot's best own move; the best shared move (both robots); a shared move is
            # taken alone, when its total gain beats the per-robot moves' together.
            own: dict[str, tuple[float, Values]] = {}
            joint: tuple[float, dict[str, Values]] | None = None
            for m, sc in zip(cands, scores, strict=True):
                if len(m) == 1:
                    ((r, v),) = m.items()
                    if sc[r] < best[r] - 1e-3 and (r not in own or sc[r] < own[r][0]):
                        own[r] = (sc[r], v)
                else:
                    gain = sum(best[r] - sc[r] for r in m)
                    if gain > 1e-3 and (joint is None or gain > joint[0]):
                        joint = (gain, m)
            own_gain = sum(best[r] - own[r][0] for r in own)
            if joint is not None and joint[0] > own_gain:
                i = cands.index(joint[1])
                for r, v in joint[1].items():
                    best[r], current[r] = scores[i][r], dict(v)
            else:
                for r, (sc_r, v) in own.items():
                    best[r], current[r] = sc_r, dict(v)
            log(f"paperfit: step x{factor:.3f}: " + _describe(current, best))
            history.append({"step": f"x{factor:.3f}", "distance": dict(best)})
            if not own and joint is None:
                break
    return current, history


def _cause(name: str, base: float | None, paper: float, moves: dict[str, float], band_mm: float) -> str:
    """The gap's cause: the free parameter whose move alone (baseline -> fitted) closes most of
    this cell's gap, measured; where none does, the structural reason."""
    robot, preset, key = name.split("/")
    low = (base or 0.0) < paper
    if moves:
        which, gain = max(moves.items(), key=lambda kv: kv[1])
        if gain > 0.05:
            text = {
                "damping_scale": "belt damping " + ("too high" if low and key == "settling_ms" else "off"),
                "stiffness_scale": "belt stiffness off (mode frequency and deflection per torque)",
                "tooth_strength_nm": "tooth ripple too "
                + ("weak" if low else "strong")
                + (": excitation the smoother cannot reach" if "smoother" in preset else ""),
                "extra_mode_gain": "an unmodelled mode (motor-to-column / inner-arm belts) the model lacks",
                "ki": "the servo card's integrator: its charge from the deceleration, released after "
                "completion, returns the T motor by Ki I / Kp (the laser sees it; more with the tuned "
                "lower Kp)",
            }[which]
            return f"{text} (moving {which} alone closes {gain:.2f} of ln-distance)"
    if key == "settling_ms" and base is None:
        return (
            f"never left the +-{band_mm:g} mm band: the model's residual after smoothing is smaller "
            "than the paper's"
            + (" (the paper's 0.133 mm peak to peak cannot leave +-0.12 mm)" if band_mm > 0.1 else "")
        )
    if preset in HELD_OUT_PRESETS and key == "amplitude_mm" and not low:
        return "the laser sees the tuned gains' larger tracking lag (no feed-forward in the servo model)"
    return "not explained by the free parameters"


def run_paperfit(
    fit_positions: int = 2,
    positions: int = 4,
    workers: int | None = None,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
    band: str = "half-width",
    extra: bool = False,
) -> dict:
    band_mm = BANDS_MM[band]
    free_set = FREE + (EXTRA if extra else ())
    fitted, history = fit(fit_positions, workers, log, band_mm, extra)
    base_models = {r: baseline_params(r) for r in ROBOT_NAMES}
    ext_models = fitted
    # One-at-a-time moves (each parameter alone, baseline -> fitted), to name each gap's cause.
    single = []
    labels = []
    for r in ROBOT_NAMES:
        for f in free_set:
            if f.name not in fitted[r] or f.name == "extra_mode_hz":
                continue  # the extra mode moves as one (frequency with its gain)
            v = dict(baseline_params(r))
            v[f.name] = fitted[r][f.name]
            if f.name == "extra_mode_gain":
                v["extra_mode_hz"] = fitted[r]["extra_mode_hz"]
            single.append({r: v})
            labels.append((r, f.name))
    log(f"paperfit: evaluating baseline, extended and {len(single)} single moves on {positions} positions")
    base, ext = evaluate_many([base_models, ext_models], PRESETS, positions, workers, band_mm)
    base_few, *singles = evaluate_many([base_models, *single], PRESETS, fit_positions, workers, band_mm)
    cells = paper_cells()
    for c in cells:
        if c.get("scored") is False:
            if c["name"] == "completion_time_increase_percent":
                t0 = base["robot1"]["original"]["completion_s"]
                t1 = base["robot1"]["smoother"]["completion_s"]
                c["baseline"] = c["extended"] = round(100 * (t1 - t0) / t0, 2)
            else:
                c["baseline"] = c["extended"] = PAPER_TOOTH_SPAN_COUNTS
            c["held_out"] = False
            continue
        r, p, key = c["name"].split("/")
        paper = c["paper"]["value"]
        settling = key == "settling_ms"
        c["baseline"] = base[r][p][key]
        c["extended"] = ext[r][p][key]
        c["held_out"] = p in HELD_OUT_PRESETS
        c["scored"] = True
        d0 = cell_distance(c["baseline"], paper, c["paper"]["uncertainty"], settling)
        d1 = cell_distance(c["extended"], paper, c["paper"]["uncertainty"], settling)
        c["baseline_distance"], c["extended_distance"] = round(d0, 3), round(d1, 3)
        moves = {}  # each parameter's move alone, against the baseline on the same positions
        d_few = cell_distance(base_few[r][p][key], paper, c["paper"]["uncertainty"], settling)
        for (rr, name), s in zip(labels, singles, strict=True):
            if rr == r:
                moves[name] = d_few - cell_distance(s[r][p][key], paper, c["paper"]["uncertainty"], settling)
        c["cause"] = _cause(c["name"], c["baseline"], paper, moves, band_mm)

    def mean_of(key: str, held: bool) -> float:
        return round(float(np.mean([c[key] for c in cells if c.get("scored") and c["held_out"] == held])), 3)

    free = {}
    for r in ROBOT_NAMES:
        for f in free_set:
            if f.name not in fitted[r]:
                v = None  # the extra mode, left off by the fit
            else:
                v = fitted[r][f.name]
            if f.shared and f.name in free:
                continue
            b = baseline_params(r).get(f.name)
            free[f.name if f.shared else f"{r}.{f.name}"] = {
                "value": None if v is None else float(f"{v:.4g}"),
                "baseline": None if b is None else round(b, 4),
                "range": [f.lo, f.hi],
                "in_range": v is None or f.lo <= v <= f.hi,
                "reason": f.reason,
            }
    return {
        "metric": METRIC,
        "fit_cells": f"{', '.join(FIT_PRESETS)} rows of both robots ({fit_positions} positions per cell)",
        "held_out_cells": f"{', '.join(HELD_OUT_PRESETS)} rows of both robots",
        "positions": positions,
        "extra_mode": extra,
        "settling_band": {
            "reading": band,
            "half_width_mm": band_mm,
            "set": "Sec. 6.1's 0.12 mm threshold read as the band's "
            + ("half-width (scara table2's reading)" if band == "half-width" else "peak-to-peak width"),
        },
        "smoother": {"set": {"form": "truncated", "landing_s": 0.030, "tau_s": 0.05}},
        "cells": cells,
        "free_parameters": free,
        "fit": {
            "baseline_distance": mean_of("baseline_distance", False),
            "extended_distance": mean_of("extended_distance", False),
        },
        "held_out": {
            "baseline_distance": mean_of("baseline_distance", True),
            "extended_distance": mean_of("extended_distance", True),
        },
        "history": history,
    }


def format_paperfit(doc: dict) -> str:
    lines = [
        "The paper's Table 2 as measured data: baseline model, re-identified (extended) model",
        f"metric: {doc['metric']}",
        f"settling band (set): +-{doc['settling_band']['half_width_mm']:g} mm, {doc['settling_band']['set']}",
        "",
        f"{'cell':36s}{'paper':>9s}{'baseline':>10s}{'extended':>10s}  held out  cause (baseline gap)",
    ]

    def num(x: float | None) -> str:
        return "never" if x is None else f"{x:.3f}" if x < 10 else f"{x:.1f}"

    for c in doc["cells"]:
        held = "yes" if c["held_out"] else ("input" if c.get("scored") is False else "no")
        lines.append(
            f"{c['name']:36s}{num(c['paper']['value']):>9s}{num(c['baseline']):>10s}{num(c['extended']):>10s}"
            f"  {held:8s}  {c.get('cause', c.get('why_not_scored', ''))}"
        )
    lines.append("")
    lines.append("free parameters (fitted on the fit cells; range = physically plausible):")
    for name, f in doc["free_parameters"].items():
        value = "off" if f["value"] is None else f"{f['value']:.4g}"
        base = "off" if f["baseline"] is None else f"{f['baseline']:.4g}"
        lines.append(f"  {name:30s} {value:>8s}  (baseline {base}, range {f['range']})")
    lines.append("")
    lines.append(
        f"fit cells: distance {doc['fit']['baseline_distance']:.3f} -> {doc['fit']['extended_distance']:.3f}"
    )
    ho = doc["held_out"]
    ratio = ho["extended_distance"] / ho["baseline_distance"] if ho["baseline_distance"] else float("nan")
    lines.append(
        f"held-out cells: distance {ho['baseline_distance']:.3f} -> {ho['extended_distance']:.3f} "
        f"({ratio:.2f} of the baseline; target <= 0.5)"
    )
    return "\n".join(lines)
