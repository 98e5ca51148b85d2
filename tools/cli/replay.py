"""``scara replay LOG``: a recorded CAN bus (python-can .asc/.blf) back into the analysis tools.

Decodes the log per SYNC cycle (torque sent, position and statusword answered, per axis), counts
what is missing, and with ``--simulate ROBOT`` drives the simulated arm with the recorded motor
torques to predict the end-effector vibration that bus traffic produced: from a real robot's
log, what Eq. (5) says its wafer did.  Open-loop torque alone would drift away from the record
with any model error, so the simulated motors also track the recorded positions through a stiff,
critically damped correction (200 rad/s): the torques carry the motion's detail, the positions
keep it on the record.  Cycles are replayed at the loop period (``--period-ms``), not at the
log's timestamps (a lock-step recording runs faster than real time).
"""

from __future__ import annotations

import os

import numpy as np

from sim_backend.analysis.metrics import residual
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import PAPER_SETTLING_THRESHOLD_MM, ROBOTS, get_robot
from tools import jsonout
from tools.errors import UserError
from tools.files import check_output_file, write_atomic


def register(sub) -> None:
    p = sub.add_parser("replay", help="decode a recorded CAN bus and replay it into the simulator")
    p.add_argument("log", metavar="LOG", help="python-can log (.asc, .blf) of a CiA 402 run")
    p.add_argument(
        "--rated-torque",
        type=float,
        default=1.0,
        metavar="NM",
        help="drives' rated torque 0x6076 in N m (default 1.0, the emulated drives')",
    )
    p.add_argument(
        "--simulate",
        choices=sorted(ROBOTS),
        metavar="ROBOT",
        help="drive this simulated robot with the recorded torques",
    )
    p.add_argument(
        "--node-ids",
        default="1,2",
        metavar="T,R",
        help="the drives' node ids on the recorded bus (default 1,2); the PDOs are decoded by the "
        "mapping the link writes into each drive's dictionary",
    )
    p.add_argument("--csv", metavar="OUT", help="write the per-cycle table")
    p.add_argument("--period-ms", type=float, default=1.0, help="the loop period (default 1 ms)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    import struct
    import zlib

    from can.io.blf import BLFParseError

    from tools.backends.can import decode_cycles, parse_node_ids, read_can_log

    node_ids = parse_node_ids(args.node_ids, "--node-ids")
    if args.csv:
        check_output_file(args.csv, "--csv")
    if os.path.isdir(args.log):
        raise UserError(f"{args.log} is a folder, not a CAN log")
    try:
        records = read_can_log(args.log)
    except (OSError, ValueError, EOFError, struct.error, zlib.error, BLFParseError) as exc:
        raise UserError(f"cannot read CAN log {args.log} (damaged or not a python-can log): {exc}") from None
    cyc = decode_cycles(records, node_ids)
    n = cyc.t_s.size
    if n < 2:
        raise UserError(f"{args.log}: fewer than two SYNC cycles recorded")
    for i, name in enumerate("TR"):
        if np.isnan(cyc.position_counts[:, i]).all():
            raise UserError(f"{args.log}: no position (TPDO) of drive {name} (node {node_ids[i]}) recorded")
    if not 0.05 <= args.period_ms <= 100:
        raise UserError(f"--period-ms must be between 0.05 and 100, got {args.period_ms}")
    tq = cyc.torque_nm((args.rated_torque, args.rated_torque))
    doc: dict = {
        "log": args.log,
        "cycles": int(n),
        "period_s": args.period_ms / 1e3,
        "log_cycle_s_median": round(float(np.median(np.diff(cyc.t_s))), 6),
        "missing_rpdo": [int(np.isnan(cyc.torque_permille[:, i]).sum()) for i in range(2)],
        "missing_tpdo": [int(np.isnan(cyc.position_counts[:, i]).sum()) for i in range(2)],
        "torque_nm_range": [[float(np.nanmin(tq[:, i])), float(np.nanmax(tq[:, i]))] for i in range(2)],
        "position_counts_first_last": [
            [
                float(cyc.position_counts[~np.isnan(cyc.position_counts[:, i]), i][0]),
                float(cyc.position_counts[~np.isnan(cyc.position_counts[:, i]), i][-1]),
            ]
            for i in range(2)
        ],
    }
    if args.csv:
        table = np.column_stack([cyc.t_s, tq, cyc.position_counts, cyc.statusword])
        header = "t_s,torque_t_nm,torque_r_nm,pos_t_counts,pos_r_counts,sw_t,sw_r"
        write_atomic(
            args.csv,
            lambda tmp: np.savetxt(tmp, table, delimiter=",", comments="", header=header),
            backup=False,
        )
        doc["csv"] = args.csv
    if args.simulate:
        doc["simulated"] = simulate_torques(get_robot(args.simulate), cyc, tq, doc["period_s"])
    if args.json:
        print(jsonout.dumps(doc, indent=2))
        return 0
    print(
        f"{args.log}: {n} cycles (logged {doc['log_cycle_s_median'] * 1e3:.3f} ms apart, "
        f"replayed at {doc['period_s'] * 1e3:g} ms); missing RPDOs "
        f"{doc['missing_rpdo']}, TPDOs {doc['missing_tpdo']}"
    )
    for i, name in enumerate("TR"):
        lo, hi = doc["torque_nm_range"][i]
        a, b = doc["position_counts_first_last"][i]
        print(f"  {name}: torque {lo:+.3f} .. {hi:+.3f} N m, position {a:.0f} -> {b:.0f} counts")
    if "simulated" in doc:
        s = doc["simulated"]
        print(
            f"  replayed into {args.simulate}: settled motion from cycle {s['motion_end_cycle']}; "
            f"residual {s['amplitude_mm']:.3f} mm p-p, settling {s['settling_ms']:.0f} ms; "
            f"final position error vs the log {s['position_error_counts']} counts"
        )
    return 0


TRACK_RAD_S = 200.0


def simulate_torques(robot, cyc, tq: np.ndarray, period_s: float) -> dict:
    """The recorded torques held per cycle, plus a correction tracking the recorded positions."""
    plant = Plant(robot, dt=period_s)
    pos = cyc.position_counts.copy()
    for i in range(2):  # hold the last position over a missing TPDO
        col = pos[:, i]
        for k in range(1, col.size):
            if np.isnan(col[k]):
                col[k] = col[k - 1]
    pos0 = [pos[~np.isnan(pos[:, i]), i][0] for i in range(2)]
    plant.set_motor_positions(*(p / robot.counts_per_rad for p in pos0))
    inertia = (robot.motor_t.inertia, robot.motor_r.inertia)
    kp = [j * TRACK_RAD_S**2 for j in inertia]
    kd = [2 * j * TRACK_RAD_S for j in inertia]
    cpr = robot.counts_per_rad
    # The laser fixture sits at the destination: the last recorded positions.
    plant.set_laser_reference(*(float(pos[~np.isnan(pos[:, i]), i][-1]) / cpr for i in range(2)))
    laser = []
    prev = [p / cpr for p in pos0]
    for k in range(cyc.t_s.size):
        target = [pos0[i] / cpr if np.isnan(pos[k, i]) else pos[k, i] / cpr for i in range(2)]
        vel = [(target[i] - prev[i]) / period_s for i in range(2)]
        prev = target
        torque = []
        for i, (x, w) in enumerate(zip(plant.motor_angles, plant.motor_speeds, strict=True)):
            rec = 0.0 if np.isnan(tq[k, i]) else float(tq[k, i])
            torque.append(rec + kp[i] * (target[i] - x) + kd[i] * (vel[i] - w))
        plant.step(torque)
        laser.append(plant.laser_mm())
    moving = np.flatnonzero(np.nanmax(np.abs(np.diff(pos, axis=0)), axis=1) > 2)
    end = int(moving[-1]) + 1 if moving.size else 0
    res = residual(np.array(laser[end:]), period_s, PAPER_SETTLING_THRESHOLD_MM)
    final = plant.encoder_counts()
    last = [float(pos[~np.isnan(pos[:, i]), i][-1]) for i in range(2)]
    return {
        "motion_end_cycle": end,
        "amplitude_mm": round(res.amplitude_mm, 4),
        "settling_ms": round(res.settling_s * 1e3, 1),
        "position_error_counts": [int(final[i] - last[i]) for i in range(2)],
    }
