"""The robust shaping kernel: the shortest non-negative impulse sequence that keeps the belt modes
quiet over a band of frequencies (the `kernel` shaper of ``controller.shaping``, issue 17).

A shaped move is the S-curve convolved with impulses (``InputShaped``).  With non-negative
amplitudes summing to 1 the command is a convex combination of S-curve states, so it keeps the
axis limits -- at the rated speed this is what lets the move cruise at the rating.  The residual a
lightly damped mode (f, zeta) keeps after the kernel is, relative to the unshaped move's,

    V(f) = | sum_i h_i exp(-zeta w (t_N - t_i)) exp(i w_d t_i) |        (Singer & Seering)

Instead of a closed-form shaper on each mode (ZVD, EI, ...: zeros at chosen points), the kernel
minimises the worst weighted V over *bands* of frequency, on a grid of impulse times ``step_s``
apart over ``duration_s``: a linear programme (|z| <= e written as Re(z e^{i theta}) <= e cos(pi/n)
for n phases; SciPy's HiGHS).  Its variables are the amplitudes h_i >= 0 and one bound e_b per
band; it minimises sum_b e_b, the sum of each band's worst weighted residual (the modes add on the
laser).  The optimum is sparse (a dozen impulses for 100 ms).

The bands, for a move from a start to a destination (``kernel_bands``):

- each of the first two modes over the schedule's span of destinations, widened by the design
  tolerance (+-20 %: a wafer, a worn or a new belt);
- the same two modes at the move's start, weighted by their decay over the cruise,
  exp(-zeta w T_cruise): on a lightly damped arm the ringing the acceleration leaves is still
  there when the move ends (Robot2's belts keep it at 0.3 % damping);
- each band weighted by its mode's share of the unshaped move's residual (``mode_weights``: a fit
  of the two modes to the laser after an unshaped move on the model), times f_centre / f (a
  mode's displacement per unit of excitation falls with its frequency).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linprog

from sim_backend.physics.arm import modes
from sim_backend.physics.robots import RobotParams, get_robot
from tools.runners.simulated import simulate_move
from tools.runners.standard import stop_positions_counts

#: The impulse grid of the design (s): fine against the modes' periods (25 ms and up).
KERNEL_STEP_S = 0.0005
#: The frequency error the kernel is designed for (the study's +-20 % conditions).
KERNEL_TOLERANCE = 0.2
#: Frequencies per band and phases per frequency in the programme.
_BAND_POINTS = 21
_PHASES = 8
#: Amplitudes below this are dropped (then the rest renormalised).
_NEGLIGIBLE = 1e-6


@dataclass(frozen=True, slots=True)
class Band:
    """Frequencies ``lo_hz`` .. ``hi_hz`` of a mode with damping ``zeta``; ``weight`` (mm per unit
    residual ratio) is what the mode leaves on the laser unshaped."""

    lo_hz: float
    hi_hz: float
    zeta: float
    weight: float


@dataclass(frozen=True, slots=True)
class Kernel:
    """Impulse times (s, from 0) and amplitudes (>= 0, sum 1); ``band_residual_mm`` is each band's
    worst weighted residual as the programme bounds it."""

    times_s: tuple[float, ...]
    amplitudes: tuple[float, ...]
    band_residual_mm: tuple[float, ...]

    @property
    def duration_s(self) -> float:
        return self.times_s[-1]


def residual_ratio(times_s: np.ndarray, amplitudes: np.ndarray, frequency_hz: float, zeta: float) -> float:
    """V(f): the mode's residual after the impulses over its residual after one unit impulse."""
    w = 2 * math.pi * frequency_hz
    wd = w * math.sqrt(1 - zeta * zeta)
    e = amplitudes * np.exp(-zeta * w * (times_s[-1] - times_s))
    return float(abs(np.sum(e * np.exp(1j * wd * times_s))))


def robust_kernel(
    bands: list[Band], duration_s: float, step_s: float = KERNEL_STEP_S, signed: bool = False
) -> Kernel:
    """The kernel of ``duration_s`` minimising the sum over ``bands`` of the worst weighted residual.

    ``signed``: amplitudes of either sign whose running sum stays within [0, 1] (the shaped
    velocity of a move cruising at v_max then stays within [0, v_max] wherever the S-curve's
    ramps do not overlap the impulses' spread; a study of how much negative lobes could gain,
    not a shaper the controller accepts)."""
    n = int(round(duration_s / step_s))
    t = np.arange(n + 1) * step_s
    rows, which = [], []
    phases = np.linspace(0.0, 2 * math.pi, _PHASES, endpoint=False)
    for b, band in enumerate(bands):
        centre = 0.5 * (band.lo_hz + band.hi_hz)
        for f in np.linspace(band.lo_hz, band.hi_hz, _BAND_POINTS):
            w = 2 * math.pi * f
            wd = w * math.sqrt(1 - band.zeta**2)
            gain = band.weight * (centre / f) * np.exp(band.zeta * w * (t - t[-1]))
            rows.extend(gain * np.cos(wd * t + th) for th in phases)
            which.extend([b] * len(phases))
    a = np.array(rows)
    nb = len(bands)
    bound = np.zeros((len(rows), nb))
    bound[np.arange(len(rows)), which] = -1.0
    cost = np.concatenate([np.zeros(n + 1), np.ones(nb)])
    eq = np.concatenate([np.ones(n + 1), np.zeros(nb)])[None, :]
    a_ub, b_ub = np.hstack([a, bound]), np.zeros(len(rows))
    if signed:  # 0 <= running sum <= 1
        run = np.hstack([np.tril(np.ones((n + 1, n + 1))), np.zeros((n + 1, nb))])
        a_ub = np.vstack([a_ub, run, -run])
        b_ub = np.concatenate([b_ub, np.ones(n + 1), np.zeros(n + 1)])
    res = linprog(
        cost,
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=eq,
        b_eq=[1.0],
        bounds=[(None, None) if signed else (0.0, None)] * (n + 1) + [(0.0, None)] * nb,
        method="highs",
    )
    if not res.success:
        raise RuntimeError(f"kernel design of {duration_s:g} s failed: {res.message}")
    h = res.x[: n + 1]
    keep = np.abs(h) > _NEGLIGIBLE
    times = t[keep] - t[keep][0]
    amps = h[keep] / h[keep].sum()
    worst = res.x[n + 1 :] / math.cos(math.pi / _PHASES)
    return Kernel(
        tuple(float(x) for x in times), tuple(float(x) for x in amps), tuple(float(x) for x in worst)
    )


def kernel_bands(
    robot: RobotParams,
    schedule: dict,
    start_r_rad: float,
    cruise_s: float,
    weights_mm: tuple[float, float],
    tolerance: float = KERNEL_TOLERANCE,
) -> list[Band]:
    """The destinations' two modes over the schedule's span and the start's two modes decayed over
    ``cruise_s``, each widened by +-``tolerance`` and weighted by ``weights_mm``."""
    out = []
    for col, zcol, wt in (
        ("schedule_f1_hz", "schedule_z1", weights_mm[0]),
        ("schedule_f2_hz", "schedule_z2", weights_mm[1]),
    ):
        f = [float(x) for x in schedule[col]]
        out.append(Band((1 - tolerance) * min(f), (1 + tolerance) * max(f), float(min(schedule[zcol])), wt))
    start = modes(robot.geometry, robot.belts, robot.phi(start_r_rad))
    for m, wt in zip(start[:2], weights_mm, strict=True):
        decay = math.exp(-m.damping_ratio * 2 * math.pi * m.frequency_hz * cruise_s)
        f0 = m.frequency_hz
        out.append(Band((1 - tolerance) * f0, (1 + tolerance) * f0, m.damping_ratio, wt * decay))
    return out


def fit_mode_amplitudes(
    laser_mm: np.ndarray, period_s: float, mode_list: list[tuple[float, float]]
) -> tuple[float, ...]:
    """Least-squares amplitudes (mm) of damped sinusoids at ``mode_list`` (f Hz, zeta) plus an
    offset in a record that starts at the move's completion."""
    t = np.arange(len(laser_mm)) * period_s
    cols = [np.ones_like(t)]
    for f, z in mode_list:
        w = 2 * math.pi * f
        decay = np.exp(-z * w * t)
        wd = w * math.sqrt(1 - z * z)
        cols += [decay * np.cos(wd * t), decay * np.sin(wd * t)]
    coef, *_ = np.linalg.lstsq(np.array(cols).T, np.asarray(laser_mm, dtype=float), rcond=None)
    return tuple(float(math.hypot(coef[1 + 2 * i], coef[2 + 2 * i])) for i in range(len(mode_list)))


@functools.lru_cache(maxsize=8)
def mode_weights(robot_name: str) -> tuple[float, float]:
    """Each mode's amplitude (mm) on the belt laser after the unshaped move at the ratings, on the
    nominal model of ``robot_name`` (its first stop): how hard each mode must be suppressed."""
    from tools.studies.compare import RatedMove, rated_config  # compare builds its kernels here

    robot = get_robot(robot_name)
    stop = stop_positions_counts(robot)[0]
    cfg, move = rated_config(robot, RatedMove(1.0, 0.001, "none"), {})
    rec = simulate_move(robot, "original", stop, move=move, cfg=cfg)
    belt = rec.laser_belt_mm if rec.laser_belt_mm is not None else rec.laser_mm
    m = modes(robot.geometry, robot.belts, rec.phi_rad)
    pairs = [(x.frequency_hz, x.damping_ratio) for x in m[:2]]
    a1, a2 = fit_mode_amplitudes(np.asarray(belt[rec.completion_tick :]), rec.period_s, pairs)
    return a1, a2


def residual_split(robot_name: str, method: str, positions: int = 4) -> dict[str, dict[str, float]]:
    """Where a rated move's residual comes from, per belt condition (worst over ``positions``
    stops, mm peak to peak after completion): the laser, its belt share (the end effector's
    deflection on the lever arm), and the rest (the motors' tracking error through the
    kinematics: ``laser - belt``)."""
    from tools.studies.compare import CONDITIONS, _spread_stops, method_config, nominal_schedule

    robot = get_robot(robot_name)
    cfg, move = method_config(robot, method, nominal_schedule(robot_name))
    out: dict[str, dict[str, float]] = {}
    for cond, stiffness in CONDITIONS.items():
        plant = replace(robot, belts=robot.belts.scaled(stiffness=stiffness))
        worst = {"laser_mm": 0.0, "belt_mm": 0.0, "motors_mm": 0.0}
        for stop in _spread_stops(robot_name, positions):
            rec = simulate_move(plant, "original", stop, move=move, cfg=cfg)
            y = np.asarray(rec.laser_mm[rec.completion_tick :])
            b = np.asarray(
                (rec.laser_belt_mm if rec.laser_belt_mm is not None else rec.laser_mm)[rec.completion_tick :]
            )
            for key, sig in (("laser_mm", y), ("belt_mm", b), ("motors_mm", y - b)):
                worst[key] = max(worst[key], round(float(np.ptp(sig)), 4))
        out[cond] = worst
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.studies.kernel ROBOT METHOD...``: each method's residual split."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m tools.studies.kernel", description=residual_split.__doc__)
    p.add_argument("robot")
    p.add_argument("methods", nargs="*", help='rated moves by name, e.g. "rated kernel120 a1 j1ms"')
    p.add_argument("--positions", type=int, default=4)
    p.add_argument("--signed", action="store_true", help="--bounds of kernels with negative lobes too")
    p.add_argument(
        "--bounds",
        default="",
        help="comma-separated kernel durations (ms): the programme's bound for each (no simulation)",
    )
    args = p.parse_args(argv)
    if args.bounds:
        from tools.studies.compare import rated_kernel

        for ms in (float(x) for x in args.bounds.split(",")):
            k = rated_kernel(args.robot, ms * 1e-3, args.signed)
            parts = " ".join(f"{x:.4f}" for x in k.band_residual_mm)
            kind = "signed " if args.signed else ""
            print(
                f"{args.robot} {kind}kernel {ms:g} ms: {len(k.times_s)} impulses, bound per band (mm; "
                f"destinations f1 f2, start f1 f2) {parts}, sum {sum(k.band_residual_mm):.4f}; "
                f"sum |h| {sum(abs(x) for x in k.amplitudes):.2f}"
            )
    for m in args.methods:
        for cond, w in residual_split(args.robot, m, args.positions).items():
            print(
                f"{args.robot} {m:28s} {cond:8s} laser {w['laser_mm']:.4f}  belt {w['belt_mm']:.4f}  "
                f"motors {w['motors_mm']:.4f} mm (worst of {args.positions} stops)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
