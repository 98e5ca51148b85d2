"""Recording measurement sets from the simulator: the standard move to a sweep of stop positions.

Each run is ``tools.runners.lockstep.simulate_move`` of the chosen robot and preset to one stop position,
with the effects of ``RecordOptions`` switched on; the samples from motion completion on are
written in the ``scara-measurement/1`` format (``sim_backend.measurement``), into a temporary
folder renamed whole into place (``tools.files.save_folder_atomic``). What was hidden in the data
(the effects, their strengths, which runs carry a wafer, the true belts) is ``record_truth``: never
written into the set (``scara record --truth FILE`` puts it elsewhere); the analysis commands read
only the three files of the format.

Laser noise is added here, not in the plant, from a generator seeded by (seed, run), so a set
with noise is the noise-free set of the same seed plus noise, and the paper's two laser channels
(theta2 and theta2 + thetat, Sec. 3.2) both carry it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from hal.sim import SimLink
from sim_backend.measurement import Geometry, MeasurementSet, Run, write_set
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import (
    COUNTS_PER_INCH,
    PAPER_TOOTH_SPAN_COUNTS,
    Effects,
    RobotParams,
    get_robot,
)
from tools.files import save_folder_atomic
from tools.runners.lockstep import run_move_on_link
from tools.runners.standard import STANDARD_MOVE, controller_config, standard_targets, stop_positions_counts
from tools.studies.parallel import map_jobs

DEFAULT_POSITIONS = 48
DEFAULT_STEP_COUNTS = round(0.015 * COUNTS_PER_INCH)  # Sec. 6.1: 0.015 in apart = 71 counts
DEFAULT_RECORD_S = 1.0
DEFAULT_WORKERS = None  # the free cores (``parallel.free_cores``)


@dataclass(frozen=True)
class RecordOptions:
    """What to record. Every effect is off at zero strength (the robot's own defaults are not used)."""

    robot: str = "robot1"
    preset: str = "original"
    positions: int = DEFAULT_POSITIONS
    step_counts: int = DEFAULT_STEP_COUNTS
    record_s: float = DEFAULT_RECORD_S
    tooth_strength_nm: float = 0.0
    tooth_period_counts: float = PAPER_TOOTH_SPAN_COUNTS
    tooth_phase_rad: float = 0.0
    coulomb_nm: tuple[float, float] = (0.0, 0.0)
    cubic_stiffness: float = 0.0
    extra_mode_hz: float = 0.0
    extra_mode_damping: float = 0.02
    extra_mode_gain: float = 0.0
    payload_kg: float = 0.0
    payload_fraction: float = 0.5
    noise_mm: float = 0.0
    seed: int = 0
    workers: int | None = DEFAULT_WORKERS


def robot_for(opts: RecordOptions) -> RobotParams:
    """The robot with exactly the effects of ``opts`` (laser noise is added by the recorder)."""
    base = get_robot(opts.robot)
    return replace(
        base,
        effects=Effects(
            tooth_strength_nm=opts.tooth_strength_nm,
            tooth_period_counts=opts.tooth_period_counts,
            tooth_phase_rad=opts.tooth_phase_rad,
            arm_coulomb_nm=tuple(opts.coulomb_nm),
            cubic_stiffness=opts.cubic_stiffness,
            extra_mode_hz=opts.extra_mode_hz,
            extra_mode_damping=opts.extra_mode_damping,
            extra_mode_gain=opts.extra_mode_gain if opts.extra_mode_hz > 0 else 0.0,
        ),
    )


def with_payload(robot: RobotParams, payload_kg: float) -> RobotParams:
    """A wafer of ``payload_kg`` as a point mass at lt: added to mt and, as m lt^2, to It."""
    g = robot.geometry
    geom = replace(g, mt=g.mt + payload_kg, It=g.It + payload_kg * g.lt**2)
    return replace(robot, geometry=geom)


def payload_runs(opts: RecordOptions) -> list[bool]:
    """Which runs carry the wafer: a seeded random subset of about ``payload_fraction`` of them."""
    n = opts.positions
    if opts.payload_kg <= 0 or opts.payload_fraction <= 0:
        return [False] * n
    rng = np.random.default_rng([opts.seed, 0x5AFE])
    k = min(n, max(1, round(opts.payload_fraction * n)))
    chosen = set(rng.choice(n, size=k, replace=False).tolist())
    return [i in chosen for i in range(n)]


def _simulate(job: tuple) -> dict:
    """``simulate_move`` with the T-axis torque command recorded as well (the motor currents)."""
    robot, preset, stop, record_s = job
    move = replace(STANDARD_MOVE, record_s=record_s + 0.01)
    cfg = controller_config(robot, preset, move)
    plant = Plant(robot, dt=cfg.period_s)
    start, target = standard_targets(robot, stop, move)
    plant.set_motor_positions(*start)
    torque_t = []

    def probe():
        torque_t.append(plant.torque_applied[0])
        return plant.observe()

    rec = run_move_on_link(SimLink(plant), cfg, target, move.record_s, probe=probe)
    rec.phi_rad = robot.phi(target[1])
    if rec.faults:
        raise RuntimeError(f"stop {stop}: {rec.faults}")
    # rec.t_s[i] = (i + 1 - completion) * period: sample i = completion - 1 is t = 0.
    first = rec.completion_tick - 1
    n = round(record_s / rec.period_s) + 1
    sl = slice(first, first + n)
    return {
        "theta2": rec.theta2[sl],
        "theta_ee": rec.theta_ee[sl],
        "cmd": rec.cmd_counts[sl],
        "enc": rec.enc_counts[sl],
        "torque": rec.torque_cmd[sl],
        "torque_t": np.asarray(torque_t)[sl],
        "phi": rec.phi_rad,
        "period": rec.period_s,
        "stop": rec.stop_counts,
    }


def record_set(
    opts: RecordOptions,
    outdir: str | Path,
    progress: Callable[[int, int], None] | None = None,
    *,
    force: bool = False,
) -> MeasurementSet:
    """Simulate every run of ``opts`` and write the set to ``outdir`` atomically (a non-empty
    ``outdir`` is refused unless ``force``, then kept as ``OUTDIR.bak``)."""
    robot = robot_for(opts)
    stops = stop_positions_counts(robot, n=opts.positions, step_in=opts.step_counts / COUNTS_PER_INCH)
    stops = [stops[0] + i * opts.step_counts for i in range(opts.positions)]  # exact step
    wafer = payload_runs(opts)
    robots = [with_payload(robot, opts.payload_kg) if w else robot for w in wafer]
    jobs = [(r, opts.preset, s, opts.record_s) for r, s in zip(robots, stops, strict=True)]
    workers = None if opts.workers is None else max(1, min(opts.workers, os.cpu_count() or 1))
    results = map_jobs(_simulate, jobs, workers, progress)

    radius = robot.laser_radius_m
    noise_rad = opts.noise_mm / (radius * 1000.0)
    runs = []
    for i, res in enumerate(results):
        n = res["theta2"].size
        t = np.arange(n) * res["period"]
        rng = np.random.default_rng([opts.seed, i])
        th2 = res["theta2"] + (rng.normal(0.0, noise_rad, n) if noise_rad else 0.0)
        thee = res["theta_ee"] + (rng.normal(0.0, noise_rad, n) if noise_rad else 0.0)
        runs.append(
            Run(
                run=i + 1,
                stop_counts=int(res["stop"]),
                phi_rad=float(res["phi"]),
                t_s=t,
                theta2_rad=th2,
                theta_ee_rad=thee,
                extra={
                    "cmd_counts": res["cmd"],
                    "enc_counts": res["enc"],
                    "tip_mm": thee * radius * 1000.0,
                    "torque_cmd": res["torque"],
                    "torque_cmd_t": res["torque_t"],
                },
            )
        )
    g = robot.geometry
    mset = MeasurementSet(
        sample_period_s=results[0]["period"] if results else 1e-3,
        geometry=Geometry(**asdict(g)),
        runs=runs,
        laser_radius_m=radius,
        counts_per_inch=COUNTS_PER_INCH,
        tooth_spans_counts={"B2": PAPER_TOOTH_SPAN_COUNTS},
        description=f"scara record: {robot.name}, preset {opts.preset}, {opts.positions} stop "
        f"positions {opts.step_counts} counts apart, seed {opts.seed}",
    )
    save_folder_atomic(outdir, lambda tmp: write_set(tmp, mset), force=force)
    return mset


def record_truth(opts: RecordOptions) -> dict:
    """What ``record_set(opts, ...)`` hid in the data: options, belts, geometry, effects, the
    runs (numbered from 1) that carry the wafer, as JSON values (tuples as lists): what
    ``scara record --truth FILE`` writes.  Deterministic in ``opts``."""
    robot = robot_for(opts)
    g = robot.geometry
    wafer = payload_runs(opts)
    truth = {
        "options": asdict(opts),
        "belts": asdict(robot.belts),
        "geometry": asdict(g),
        "effects": asdict(robot.effects),
        "payload_runs": [i + 1 for i, w in enumerate(wafer) if w],
        "payload_geometry": asdict(with_payload(robot, opts.payload_kg).geometry)
        if opts.payload_kg > 0
        else None,
    }
    return json.loads(json.dumps(truth))
