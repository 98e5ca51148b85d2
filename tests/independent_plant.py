"""An independent plant for testing ``scara diagnose``: free decays of Eq. (5) written apart from sim_backend.

Nothing here imports ``sim_backend``: the equations are re-derived from the paper's energies
(Sec. 2.2, Eqs. 1-3) in *absolute* coordinates (theta2 of the outer arm, psi = theta2 + thetat of
the end-effector, the laser's angle), integrated by ``scipy.integrate.solve_ivp`` (an adaptive
Runge-Kutta of order 5(4), or LSODA when dry friction makes the equations stiff), and the set is
written with the standard library's ``csv`` and ``json`` in the ``scara-measurement/1`` format
with only its required columns (no torques, no encoder counts).

With a = m2 l2^2 + I2, the kinetic energy (1) in (theta2, psi) is

    K = 1/2 (a + mt l3^2 + mt lt^2 + 2 mt l3 lt cos phi) theta2'^2
        - (mt lt^2 + mt l3 lt cos phi) theta2' psi' + 1/2 (It + mt lt^2) psi'^2

(the same physics as Eq. 5, another coordinate choice), the belts act on theta2 and on
psi - theta2, so do the dampers (3) and the dry friction of the effects.

What varies from set to set: c1 c2 k1 k2 within +-15 % of the paper's, phi over 70-120 deg (and
slightly with stop position), the sample period (0.5 or 1 ms), the record length (0.5-1.2 s), the
number of runs (24-64), the laser noise (2-8 micro-radians on each channel) and the arrival
state: one nominal state for the set (the same commanded move) times a random scatter per run,
drawn independently of the stop position.

Effects and their strength ranges (``draw_effect``):
  tooth_engagement  arrival state scaled by 1 + m sin(2 pi stop / P + ph), m 0.15-0.35, P 450-700 counts
  coulomb_friction  dry friction on one or both joints, 2.5-5 % of the joint's initial spring torque
  cubic_stiffness   belt torque k q (1 + kappa q^2), hardening: +10-18 % secant stiffness at the
                    set's median initial theta2 deflection
  extra_mode        a base resonance 32-48 Hz (damping 1-4 %) that turns the whole arm, its
                    initial amplitude 15-30 % of the arm's theta2 amplitude
  payload_change    a wafer of 50-200 g at lt on 30-70 % of the runs

The truth goes back to the caller (``make_set`` returns it); it never enters the set folder.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

PAPER = {"c1": 0.293, "c2": 0.1, "k1": 439.0, "k2": 167.5}
GEOMETRY = {"m2": 0.533, "mt": 0.533, "l2": 0.115, "lt": 0.095, "I2": 0.0035, "It": 0.00137, "l3": 0.19}
EFFECTS = ("tooth_engagement", "coulomb_friction", "cubic_stiffness", "extra_mode", "payload_change")
STEP_COUNTS = 71  # Sec. 6.1: 0.015 in apart
FRICTION_EPS = 2e-4  # rad/s: v / sqrt(v^2 + eps^2) in place of sign(v) (this plant's own choice)


@dataclass(frozen=True)
class SetShape:
    runs: int = 48
    dt: float = 1e-3
    record_s: float = 1.0
    noise_rad: float = 4e-6
    phi0: float = math.radians(95.0)


@dataclass
class Truth:
    shape: SetShape
    belts: dict[str, float]
    effects: dict[str, dict] = field(default_factory=dict)
    payload_runs: list[int] = field(default_factory=list)


def mass_matrix_abs(g: dict, phi: float, dm: float = 0.0) -> np.ndarray:
    mt = g["mt"] + dm
    it = g["It"] + dm * g["lt"] ** 2
    a = g["m2"] * g["l2"] ** 2 + g["I2"]
    c = mt * g["l3"] * g["lt"] * math.cos(phi)
    return np.array(
        [
            [a + mt * g["l3"] ** 2 + mt * g["lt"] ** 2 + 2 * c, -(mt * g["lt"] ** 2 + c)],
            [-(mt * g["lt"] ** 2 + c), it + mt * g["lt"] ** 2],
        ]
    )


def draw_shape(rng: np.random.Generator, vary: bool = True) -> SetShape:
    if not vary:
        return SetShape(phi0=math.radians(rng.uniform(70, 120)))
    return SetShape(
        runs=int(rng.choice([24, 32, 48, 64])),
        dt=float(rng.choice([5e-4, 1e-3])),
        record_s=float(rng.uniform(0.5, 1.2)),
        noise_rad=float(rng.uniform(2e-6, 8e-6)),
        phi0=math.radians(rng.uniform(70, 120)),
    )


def draw_effect(effect: str, rng: np.random.Generator) -> dict:
    """Random strength of one effect, in the ranges of the module doc."""
    if effect == "tooth_engagement":
        return {
            "modulation": rng.uniform(0.15, 0.35),
            "period_counts": rng.uniform(450, 700),
            "phase_rad": rng.uniform(0, 2 * math.pi),
        }
    if effect == "coulomb_friction":
        which = int(rng.integers(3))  # 0: theta2, 1: thetat, 2: both
        return {
            "share": (
                rng.uniform(0.025, 0.05) if which != 1 else 0.0,
                rng.uniform(0.025, 0.05) if which != 0 else 0.0,
            )
        }
    if effect == "cubic_stiffness":
        return {"stiffening": rng.uniform(0.10, 0.18)}
    if effect == "extra_mode":
        return {
            "frequency_hz": rng.uniform(32, 48),
            "damping_ratio": rng.uniform(0.01, 0.04),
            "relative_amplitude": rng.uniform(0.15, 0.30),
        }
    if effect == "payload_change":
        return {"mass_kg": rng.uniform(0.05, 0.2), "fraction": rng.uniform(0.3, 0.7)}
    raise ValueError(f"unknown effect {effect}")


def _rhs(belts: dict, minv: np.ndarray, friction: tuple[float, float], kappa: float):
    k1, k2, c1, c2 = belts["k1"], belts["k2"], belts["c1"], belts["c2"]
    f1, f2 = friction

    def f(_t, x):
        th2, psi, v2, vpsi = x
        qt, vt = psi - th2, vpsi - v2
        tb1 = k1 * th2 * (1 + kappa * th2 * th2) + c1 * v2
        tb2 = k2 * qt * (1 + kappa * qt * qt) + c2 * vt
        d1 = f1 * v2 / math.sqrt(v2 * v2 + FRICTION_EPS**2) if f1 else 0.0
        d2 = f2 * vt / math.sqrt(vt * vt + FRICTION_EPS**2) if f2 else 0.0
        # generalised forces on (theta2, psi): belt 2 and its friction act on psi - theta2
        q1 = -tb1 - d1 + tb2 + d2
        q2 = -tb2 - d2
        acc = minv @ np.array([q1, q2])
        return [v2, vpsi, acc[0], acc[1]]

    return f


def make_set(
    folder: Path, seed: int, effects: tuple[str, ...] = (), vary_shape: bool = True, runs: int | None = None
) -> Truth:
    """Write one set to ``folder`` (meta.json, runs.csv, samples.csv); return its truth.

    ``runs`` overrides the drawn number of runs (the tests use fewer, for time)."""
    rng = np.random.default_rng(seed)
    shape = draw_shape(rng, vary_shape)
    if runs is not None:
        shape = replace(shape, runs=runs)
    belts = {k: v * rng.uniform(0.85, 1.15) for k, v in PAPER.items()}
    truth = Truth(shape, belts)
    for e in effects:
        truth.effects[e] = draw_effect(e, rng)
    n = shape.runs
    stop0 = int(rng.integers(30000, 45000))
    stops = stop0 + STEP_COUNTS * np.arange(n)
    dphi = -2.3e-5 * rng.uniform(0.5, 1.5)  # rad per count: phi changes a little over the sweep
    phis = shape.phi0 + dphi * (stops - stops.mean())
    # the nominal arrival state of the move (absolute coordinates, rad and rad/s) and its scatter
    amp = rng.uniform(0.4e-3, 1.2e-3)
    nominal = np.array(
        [amp, amp * rng.uniform(-0.6, 0.6), amp * rng.uniform(-40, 40), amp * rng.uniform(-60, 60)]
    )
    scale = np.array([amp, amp, amp * 100, amp * 100])
    tooth = truth.effects.get("tooth_engagement")
    pay = truth.effects.get("payload_change")
    heavier = set()
    if pay:
        k = max(2, min(n - 2, round(pay["fraction"] * n)))
        heavier = set(rng.choice(n, size=k, replace=False).tolist())
        truth.payload_runs = sorted(int(i) + 1 for i in heavier)
    x0s = []
    for i in range(n):
        x0 = nominal * rng.uniform(0.9, 1.1) + 0.08 * scale * rng.standard_normal(4)
        if tooth:
            x0 = x0 * (
                1
                + tooth["modulation"]
                * math.sin(2 * math.pi * stops[i] / tooth["period_counts"] + tooth["phase_rad"])
            )
        x0s.append(x0)
    x0s = np.array(x0s)
    a_th2 = float(np.median(np.abs(x0s[:, 0])))
    a_t = float(np.median(np.abs(x0s[:, 1] - x0s[:, 0])))
    kappa = 0.0
    if "cubic_stiffness" in truth.effects:
        kappa = truth.effects["cubic_stiffness"]["stiffening"] / a_th2**2
        truth.effects["cubic_stiffness"]["kappa_per_rad2"] = kappa
    friction = (0.0, 0.0)
    if "coulomb_friction" in truth.effects:
        s1, s2 = truth.effects["coulomb_friction"]["share"]
        friction = (s1 * belts["k1"] * a_th2, s2 * belts["k2"] * a_t)
        truth.effects["coulomb_friction"]["friction_nm"] = list(friction)
    extra = truth.effects.get("extra_mode")
    t = np.arange(round(shape.record_s / shape.dt) + 1) * shape.dt
    rows = []
    for i in range(n):
        dm = pay["mass_kg"] if i in heavier else 0.0
        minv = np.linalg.inv(mass_matrix_abs(GEOMETRY, float(phis[i]), dm))
        stiff = bool(friction[0] or friction[1])
        sol = solve_ivp(
            _rhs(belts, minv, friction, kappa),
            (0.0, t[-1]),
            x0s[i],
            method="LSODA" if stiff else "DOP853",
            t_eval=t,
            rtol=1e-8,
            atol=1e-12,
            max_step=shape.dt if stiff else np.inf,
        )
        th2, psi = sol.y[0], sol.y[1]
        if extra:
            w = 2 * math.pi * extra["frequency_hz"]
            z = extra["damping_ratio"]
            wd = w * math.sqrt(1 - z * z)
            a_y = extra["relative_amplitude"] * max(abs(x0s[i, 0]), 0.3 * a_th2)
            ph = rng.uniform(0, 2 * math.pi)
            y = a_y * np.exp(-z * w * t) * np.cos(wd * t + ph)
            th2, psi = th2 + y, psi + y  # the base turns the whole arm: both absolute angles
        th2 = th2 + shape.noise_rad * rng.standard_normal(t.size)
        psi = psi + shape.noise_rad * rng.standard_normal(t.size)
        rows.append((i + 1, th2, psi))
    _write(folder, shape, stops, phis, t, rows, seed)
    return truth


def _write(folder: Path, shape: SetShape, stops, phis, t, rows, seed: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    meta = {
        "format": "scara-measurement/1",
        "sample_period_s": shape.dt,
        "geometry": GEOMETRY,
        "laser_radius_m": 0.30,
        "description": f"independent plant (tests/independent_plant.py), seed {seed}",
    }
    (folder / "meta.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    with open(folder / "runs.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["run", "stop_counts", "phi_rad"])
        for (run, _, _), s, p in zip(rows, stops, phis, strict=True):
            w.writerow([run, int(s), repr(float(p))])
    with open(folder / "samples.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["run", "t_s", "theta2_rad", "theta_ee_rad"])
        for run, th2, psi in rows:
            for tk, a, b in zip(t, th2, psi, strict=True):
                w.writerow([run, repr(float(tk)), repr(float(a)), repr(float(b))])


def truth_json(truth: Truth) -> dict:
    return asdict(truth)
