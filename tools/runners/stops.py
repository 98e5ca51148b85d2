"""The figures of a stop requested mid-move (``scara run --stop-at``), from the runner's trace.

Measured on what the drives were sent and what the encoders read, independently of the
controller's own plan check (``controller.stop``): the finite differences of the recorded
commands against the stop's limits, and the distance of every commanded (or, for an e-stop,
measured) point to the planned path, in encoder counts.
"""

from __future__ import annotations

import numpy as np

from controller import config as ccfg
from controller.loop import Request, move_limits, stop_limits
from controller.shaping import InputShaped, Unshaped
from tools.runners.lockstep import MoveRecord, StopTrace

#: The planned path is sampled this many times per tick where the shaper is continuous.
PATH_SAMPLES_PER_TICK = 8
#: E-stop standstill: every encoder within this many counts of where it comes to rest.
ESTOP_REST_COUNTS = 1.0

STOP_KINDS = {"quick": Request.QUICK_STOP, "category1": Request.STOP_CATEGORY1, "estop": Request.ESTOP}


def planned_path(planned: list, period_s: float) -> np.ndarray:
    """(points, axes) motor angles along the planned command, finely where it is continuous."""
    ticks = max(m.ticks for m in planned) + 1
    if all(isinstance(m, (Unshaped, InputShaped)) for m in planned):
        times = np.arange(ticks * PATH_SAMPLES_PER_TICK + 1) * (period_s / PATH_SAMPLES_PER_TICK)
        return np.array([[m.state(t)[0] for m in planned] for t in times])
    return np.array([[m.sample(k)[0] for m in planned] for k in range(ticks + 1)])


def path_deviation_counts(points: np.ndarray, path: np.ndarray, counts_per_rad: np.ndarray) -> float:
    """Largest distance (encoder counts, both axes) from ``points`` to the polyline ``path``."""
    p = points * counts_per_rad
    a = path[:-1] * counts_per_rad
    seg = path[1:] * counts_per_rad - a
    worst = 0.0
    for q in p:
        rel = q - a
        length2 = np.maximum((seg * seg).sum(axis=1), 1e-30)
        u = np.clip((rel * seg).sum(axis=1) / length2, 0.0, 1.0)
        d = np.sqrt(((rel - u[:, None] * seg) ** 2).sum(axis=1)).min()
        worst = max(worst, float(d))
    return worst


def peak_ratios(cmd: np.ndarray, cfg: ccfg.ControllerConfig, planned: list) -> tuple[float, float]:
    """(peak |a| / stop a_max, peak |j| / stop j_max) of the commands' finite differences, worst
    axis; the stop's limits are ``controller.loop.stop_limits`` for the move ``planned``."""
    t = cfg.period_s
    acc = np.abs(np.diff(cmd, 2, axis=0)).max(axis=0) / t**2
    jerk = np.abs(np.diff(cmd, 3, axis=0)).max(axis=0) / t**3
    limits = stop_limits(cfg, move_limits(cfg, tuple(m.target for m in planned)))
    a_lim = np.array([x.a_max for x in limits])
    j_lim = np.array([x.j_max for x in limits])
    return float((acc / a_lim).max()), float((jerk / j_lim).max())


def stop_summary(rec: MoveRecord, cfg: ccfg.ControllerConfig, has_probe: bool) -> dict:
    """The ``stop`` object of ``scara run --stop-at``: times from the move's start, in s."""
    tr: StopTrace | None = rec.stop
    if tr is None:
        return {"requested_s": None, "standstill_s": None, "note": "the move had ended before the stop"}
    t = cfg.period_s
    cpr = np.array([a.counts_per_rad for a in cfg.axes])
    path = planned_path(tr.planned, t)
    lo = max(0, tr.request_tick - 3)
    if tr.request is Request.ESTOP:
        # Torque off: the arm's own motion, from the encoders, to where it comes to rest.
        enc = tr.enc_rad[tr.request_tick :]
        moving = np.abs(enc - enc[-1]).max(axis=1) * cpr.max() > ESTOP_REST_COUNTS
        rest = tr.request_tick + (int(np.nonzero(moving)[0][-1]) + 1 if moving.any() else 0)
        deviation = path_deviation_counts(tr.enc_rad[tr.request_tick : rest + 1], path, cpr)
        acc_ratio = jerk_ratio = None
        measured_on = "encoders"
    else:
        rest = tr.standstill_tick if tr.standstill_tick is not None else len(tr.cmd_rad) - 1
        # Up to standstill, then held (after a category 1 stop the drives are off: no command).
        window = np.vstack([tr.cmd_rad[lo : rest + 1], np.repeat(tr.cmd_rad[rest : rest + 1], 3, axis=0)])
        deviation = path_deviation_counts(tr.cmd_rad[tr.request_tick : rest + 1], path, cpr)
        acc_ratio, jerk_ratio = peak_ratios(window, cfg, tr.planned)
        measured_on = "commands"
    # The record may sample the arm finer than the controller's tick (the Modbus emulators: 1 ms
    # servo samples, a longer link cycle): tick k ends at sample (k + 1) n - 1.
    n = max(1, round(cfg.period_s / rec.period_s))
    after = min((rest + 1) * n, len(rec.laser_mm) - 1)
    residual = rec.residual_from(after).amplitude_mm if has_probe else None
    return {
        "kind": {v: k for k, v in STOP_KINDS.items()}[tr.request],
        "requested_s": round((tr.request_tick - tr.move_start_tick) * t, 6),
        "standstill_s": round((rest - tr.move_start_tick) * t, 6),
        "duration_s": round((rest - tr.request_tick) * t, 6),
        "path_deviation_counts": round(deviation, 4),
        "deviation_measured_on": measured_on,
        "peak_accel_ratio": None if acc_ratio is None else round(acc_ratio, 4),
        "peak_jerk_ratio": None if jerk_ratio is None else round(jerk_ratio, 4),
        "residual_amplitude_mm": None if residual is None else round(float(residual), 4),
    }
