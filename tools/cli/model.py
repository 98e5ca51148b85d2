"""``scara model``: the arm model of Eq. (5) -- modes against phi, and the paper's printed TF."""

from __future__ import annotations

import math

from sim_backend.physics.arm import modes, transfer_functions
from sim_backend.physics.paper import check_coefficients, paper_modes, paper_zeros
from sim_backend.physics.robots import SWEEP_CENTER_M, get_robot
from sim_backend.physics.servo import loop_modes
from tools import jsonout
from tools.errors import UserError
from tools.runners.standard import controller_config


def register(sub) -> None:
    p = sub.add_parser("model", help="modes of Eq. (5) and the reconciliation with the paper's TF")
    p.add_argument("--robot", default="robot1")
    p.add_argument(
        "--phi",
        type=float,
        action="append",
        metavar="DEG",
        help="arm angle phi in degrees (repeatable; default 0, 45, 90 and the station)",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        robot = get_robot(args.robot)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    station = math.degrees(robot.phi(robot.r_motor_rad(SWEEP_CENTER_M)))
    phis = args.phi or [0.0, 45.0, 90.0, round(station, 2)]
    for p in phis:
        if not 0.0 <= p <= 180.0:
            raise UserError(f"--phi must be between 0 and 180 degrees, got {p}")
    doc = {"robot": robot.name, "station_phi_deg": round(station, 3), "modes": {}, "paper": {}}
    for p in phis:
        m = modes(robot.geometry, robot.belts, math.radians(p))
        num2, _, den = transfer_functions(robot.geometry, robot.belts, math.radians(p))
        doc["modes"][f"{p:g}"] = {
            "modes": [
                {"frequency_hz": round(x.frequency_hz, 4), "damping_ratio": round(x.damping_ratio, 5)}
                for x in m
            ],
            "den": [float(f"{c:.6g}") for c in den],
            "num_theta2": [float(f"{c:.6g}") for c in num2],
        }
    doc["paper"]["modes"] = [
        {"frequency_hz": round(x.frequency_hz, 4), "damping_ratio": round(x.damping_ratio, 5)}
        for x in paper_modes()
    ]
    doc["paper"]["zeros_theta2"] = [str(complex(round(z.real, 3), round(z.imag, 3))) for z in paper_zeros()]
    doc["paper"]["coefficients"] = [
        {
            "power": c.power,
            "paper": c.paper,
            "model": {f"{k:g}": float(f"{v:.6g}") for k, v in c.model_at_phi.items()},
            "det_m_needed": float(f"{c.det_needed:.6g}"),
            "det_m_range": [float(f"{c.det_range[0]:.6g}"), float(f"{c.det_range[1]:.6g}")],
            "reachable": c.reachable,
        }
        for c in check_coefficients(robot.geometry, robot.belts)
    ]
    doc["motor_loops"] = motor_loops(robot)
    if args.json:
        print(jsonout.dumps(doc, indent=2))
        return 0
    print(
        f"Eq. (5) with Table 1 and {robot.name}'s belts "
        f"(c1={robot.belts.c1:g}, c2={robot.belts.c2:g}, k1={robot.belts.k1:g}, "
        f"k2={robot.belts.k2:g}); test station phi = {station:.2f} deg"
    )
    print(f"{'phi (deg)':>10s} {'f1 (Hz)':>9s} {'zeta1':>8s} {'f2 (Hz)':>9s} {'zeta2':>8s}")
    for p in phis:
        m = doc["modes"][f"{p:g}"]["modes"]
        print(
            f"{p:10g} {m[0]['frequency_hz']:9.3f} {m[0]['damping_ratio']:8.4f} "
            f"{m[1]['frequency_hz']:9.3f} {m[1]['damping_ratio']:8.4f}"
        )
    pm = doc["paper"]["modes"]
    print(
        f"paper's printed theta2/Mm: poles {pm[0]['frequency_hz']:.2f} Hz (zeta "
        f"{pm[0]['damping_ratio']:.4f}) and {pm[1]['frequency_hz']:.2f} Hz (zeta "
        f"{pm[1]['damping_ratio']:.4f}); zeros {', '.join(doc['paper']['zeros_theta2'])}"
    )
    print("denominator coefficients, paper against Eq. (5):")
    for c in doc["paper"]["coefficients"]:
        model = ", ".join(f"phi={k}: {v:g}" for k, v in c["model"].items())
        print(
            f"  s^{c['power']}: paper {c['paper']:g}; model {model}; needs det M = "
            f"{c['det_m_needed']:.4g}, det M(phi) spans [{c['det_m_range'][0]:.4g}, "
            f"{c['det_m_range'][1]:.4g}] -> {'reachable' if c['reachable'] else 'NOT reachable'}"
        )
    print("motor position loops (motor + servo-card PID, exact discrete closed loop):")
    for key, modes_ in doc["motor_loops"].items():
        text = ", ".join(f"{m['frequency_hz']:.1f} Hz zeta {m['damping_ratio']:.3f}" for m in modes_)
        print(f"  {key:18s} {text or 'no oscillatory mode (zeta >= 1)'}")
    return 0


def motor_loops(robot) -> dict:
    """Closed-loop modes of each axis's position loop with the original and tuned gains."""
    out = {}
    for preset in ("original", "pid_tuning"):
        cfg = controller_config(robot, preset)
        for axis, motor in (("T", robot.motor_t), ("R", robot.motor_r)):
            a = cfg.axis(axis)
            m = loop_modes(motor, a.kp, a.ki, a.kd, a.counts_per_rad, a.torque_per_unit, cfg.period_s)
            out[f"{axis} {preset} (Kp {a.kp:g}, Kd {a.kd:g})"] = [
                {"frequency_hz": round(x.frequency_hz, 2), "damping_ratio": round(x.damping_ratio, 4)}
                for x in m
            ]
    return out
