"""``scara stops``: controlled stops requested all along the standard move, per shaping method.

Durations against the one-axis minimum, the limits reached, planning time, and the residual
vibration on the simulator at a few instants (against the move's own); ``tools.studies.stops``.
"""

from __future__ import annotations

from sim_backend.physics.robots import ROBOTS
from tools import jsonout
from tools.errors import UserError


def register(sub) -> None:
    from tools.studies.stops import STUDY_METHODS

    p = sub.add_parser("stops", help="controlled stops along the standard move, per shaping method")
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--method", action="append", choices=STUDY_METHODS, help="(repeatable; default all)")
    p.add_argument("--step-ms", type=float, default=5.0, help="spacing of the stop instants")
    p.add_argument("--no-sim", action="store_true", help="skip the simulator runs (residuals)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from tools.studies.stops import STUDY_METHODS, sweep

    if not 1.0 <= args.step_ms <= 500.0:
        raise UserError(f"--step-ms must be between 1 and 500, got {args.step_ms}")
    rows = [sweep(args.robot, m, args.step_ms, not args.no_sim) for m in (args.method or STUDY_METHODS)]
    if args.json:
        print(jsonout.dumps([r.as_dict() for r in rows], indent=2))
        return 0
    print(f"Controlled stops every {args.step_ms:g} ms of the standard move ({args.robot}, stop 8)")
    print(
        f"{'method':<14}{'move s':>8}{'stops':>7}{'t/t_min med':>13}{'p95':>7}{'max':>7}"
        f"{'repair':>8}{'clip':>7}{'fail':>5}{'remain':>8}{'a/A':>7}{'j/J':>7}"
        f"{'tick cpu ms med':>17}{'max':>7}"
    )
    for r in rows:
        print(
            f"{r.method:<14}{r.move_s:>8.3f}{r.stops:>7}{r.ratio_median:>13.3f}{r.ratio_p95:>7.3f}"
            f"{r.ratio_max:>7.3f}{r.reduced_share:>8.1%}{r.clipped_share:>7.1%}{r.failed:>5d}"
            f"{r.remainder_share:>8.1%}{r.peak_accel_ratio:>7.3f}"
            f"{r.peak_jerk_ratio:>7.3f}{r.plan_ms_median:>17.1f}{r.plan_ms_max:>7.1f}"
        )
    if any(r.sim for r in rows):
        print("\nResidual vibration on the simulator (laser p-p from standstill, mm; 'move': the move's own)")
        for r in rows:
            cells = [
                f"{s['stop_at_s']:g} s: {s['residual_mm']:.3f}"
                if s["stop_at_s"] is not None
                else f"move: {s['residual_mm']:.3f}"
                for s in r.sim
            ]
            print(f"{r.method:<14}" + "; ".join(cells))
    print(
        "\nt/t_min: stop duration over the slower axis's own time-optimal stop from its state (ignores the "
        "path); repair: share re-planned with limits scaled below 1; clip: share with a command clipped "
        "to the limits; fail: stops that failed (torque off); remain: share where the move's own "
        "remainder was the stop; tick cpu: the worst loop tick of planning in each stop (median, max)"
    )
    return 0
