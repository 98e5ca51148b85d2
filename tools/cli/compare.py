"""``scara compare``: every command-shaping method on the simulated robots, nominal and +-20 %."""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from tools import jsonout
from tools.errors import UserError
from tools.extras import install_hint, require
from tools.files import check_output_folder, write_atomic
from tools.progress import Progress
from tools.studies.compare import CONDITIONS, METHODS, nominal_schedule, run_compare


def register(sub) -> None:
    p = sub.add_parser("compare", help="command shapers judged on time-to-settled (beyond the paper)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--positions", type=int, default=16)
    p.add_argument(
        "--robot", action="append", choices=["robot1", "robot2"], help="robot(s) to run (default both)"
    )
    p.add_argument(
        "--method",
        action="append",
        choices=sorted(METHODS),
        help="method(s) to run (default all; 'original' always runs)",
    )
    p.add_argument(
        "--choose",
        action="store_true",
        help="also choose a move within the ratings (limits, shaper, feed-forward) for the smallest "
        "worst-case time-to-settled, and run it as method 'rated'",
    )
    p.add_argument(
        "--choose-positions", type=int, default=2, help="stops the choice is searched on (default 2)"
    )
    p.add_argument(
        "--floor",
        action="store_true",
        help="with --choose: the chosen move without feed-forward, with the acceleration's, and with "
        "the ripple's too (4 stops)",
    )
    p.add_argument("--figures", metavar="DIR", help="write the sensitivity and time-to-settled PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress on standard error")
    p.set_defaults(func=run)


def run(args) -> int:
    if not 1 <= args.positions <= 200:
        raise UserError(f"--positions must be between 1 and 200, got {args.positions}")
    if args.figures:
        check_output_folder(args.figures, "--figures")  # before the work: a file, a missing parent
        require("plots", "--figures")
    robots = tuple(args.robot or ("robot1", "robot2"))
    methods = tuple(dict.fromkeys(["original", *(args.method or METHODS)]))

    progress = Progress("scara compare", quiet=args.quiet)

    if args.floor and not args.choose:
        raise UserError("--floor needs --choose (it studies the chosen move)")
    if not 1 <= args.choose_positions <= 16:
        raise UserError(f"--choose-positions must be between 1 and 16, got {args.choose_positions}")
    doc = run_compare(
        robots=robots,
        positions=args.positions,
        methods=methods,
        progress=progress,
        choose=args.choose,
        choose_positions=args.choose_positions,
        floor=args.floor,
    )
    if doc["physical_limit_s"] is None:
        print(
            f"scara compare: note: physical_limit_s is null: it needs ruckig (the ruckig extra): "
            f"{install_hint('ruckig')}",
            file=sys.stderr,
        )
    if args.figures:
        for path in write_figures(doc, args.figures):
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        print(jsonout.dumps(doc, indent=2))
    else:
        print(format_text(doc))
    return 0


def format_text(doc: dict) -> str:
    lines = [
        f"Command shaping on the simulated robots ({doc['positions']} positions; modes scaled "
        "x0.8 / x1.0 / x1.2 with the shaper designed for x1.0)",
        "",
    ]
    for r, data in doc["robots"].items():
        lines.append(f"{r}:")
        lines.append(
            f"  {'method':15s}{'amp nominal':>12s}{'-20%':>8s}{'+20%':>8s}  (mm)"
            f"{'completion':>12s}{'to settled':>12s}{'worst':>8s}  (s)"
            f"{'  red. nom/-20/+20 (%)':>24s}{'TTS red.':>10s}"
        )
        for m, c in data["methods"].items():
            s = data["summary"][m]
            lines.append(
                f"  {m:15s}{c['nominal']['amplitude_mm']:12.3f}{c['minus20']['amplitude_mm']:8.3f}"
                f"{c['plus20']['amplitude_mm']:8.3f}      {c['nominal']['completion_s']:12.3f}"
                f"{c['nominal']['time_to_settled_s']:12.3f}{s['worst_time_to_settled_s']:8.3f}      "
                f"{s['amplitude_reduction_nominal_percent']:8.1f}/{s['amplitude_reduction_minus20_percent']:5.1f}"
                f"/{s['amplitude_reduction_plus20_percent']:5.1f}{s['time_to_settled_reduction_percent']:10.1f}"
            )
        pl = data["physical_limit_s"]
        if pl is not None:
            lim = data["ratings"]
            lines.append(
                f"  physical limit (Ruckig at the ratings, T v {lim['T']['v_max_rad_s']:.0f} rad/s "
                f"a {lim['T']['a_max_rad_s2']:.0f} rad/s^2, R a {lim['R']['a_max_rad_s2']:.0f} rad/s^2): "
                f"{pl:.4f} s; worst case / limit: "
                + ", ".join(
                    f"{m} {data['summary'][m]['worst_time_to_settled_s'] / pl:.2f}" for m in data["methods"]
                )
            )
        if "rated_choice" in data:
            t = data["targets"]
            lines.append(
                f"  rated (chosen on {data['rated_choice']['search_positions']} stops: "
                f"{data['rated_choice']['method']}): worst / limit {t['worst_over_physical_limit']} "
                f"(target <= 1.2: {'met' if t['worst_over_physical_limit_met'] else 'not met'}), "
                f"{t['reduction_vs_original_worst_percent']:.1f} % shorter than the original's worst "
                f"(target >= 35: {'met' if t['reduction_met'] else 'not met'}), residual at most "
                f"{t['max_residual_mm']:.3f} mm (mean over positions; target <= 0.05: "
                f"{'met' if t['residual_met'] else 'not met'}; worst position "
                f"{t['worst_position_residual_mm']:.3f})"
            )
        for f in data.get("feedforward_floor", []):
            lines.append(
                f"  floor, feed-forward {f['feedforward']:15s}: worst time-to-settled "
                f"{f['worst_time_to_settled_s']:.3f} s, worst residual {f['worst_amplitude_mm']:.3f} mm "
                f"({f['positions']} stops x 3 conditions)"
            )
        best = data["summary"]["best"]
        lines.append(
            f"  best by worst-case time-to-settled: {best} "
            f"({data['summary'][best]['wafers_per_hour_at_120']:.1f} wafers/hour where "
            f"the original does 120)"
        )
        lines.append("")
    lines.append(
        f"unshaped S-curve {doc['unshaped_duration_s']:.4f} s, Ruckig "
        f"{doc['ruckig_duration_s']} s; raised limits: {doc['unshaped_fast_duration_s']:.4f} s, "
        f"Ruckig {doc['ruckig_fast_duration_s']} s"
    )
    return "\n".join(lines)


def write_figures(doc: dict, outdir: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from controller.shaping import design_shaper
    from sim_backend.physics.robots import get_robot

    os.makedirs(outdir, exist_ok=True)
    paths = []
    robot = get_robot(next(iter(doc["robots"])))
    sched = nominal_schedule(robot.name)
    mid = len(sched["schedule_r_rad"]) // 2
    f1, z1 = sched["schedule_f1_hz"][mid], sched["schedule_z1"][mid]
    f2, z2 = sched["schedule_f2_hz"][mid], sched["schedule_z2"][mid]
    ratio = np.linspace(0.5, 1.5, 401)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
    tau, taps = 0.05, 31
    p = math.exp(-1e-3 / tau)
    h = np.array([p**i for i in range(taps)])
    h /= h.sum()
    for ax, (f, z, label) in zip(axes, ((f1, z1, "first mode"), (f2, z2, "second mode")), strict=True):
        for m in ("zv", "zvd", "ei", "zvd+zvd", "ei+ei"):
            imp = design_shaper(m, f1, z1, f2, z2)
            ax.plot(ratio, [100 * imp.residual(f * r, z) for r in ratio], label=m)
        hs = [100 * abs(np.sum(h * np.exp(-2j * np.pi * f * r * np.arange(taps) * 1e-3))) for r in ratio]
        ax.plot(ratio, hs, "k--", label="paper's smoother (kernel gain)")
        ax.axvspan(0.8, 1.2, color="0.9", zorder=0)
        ax.axhline(5, color="0.5", lw=0.8, ls=":")
        ax.set_title(f"{label}: designed for {f:.1f} Hz (zeta {z:.3f})")
        ax.set_xlabel("actual / design mode frequency")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("residual vibration (% of unshaped)")
    axes[0].set_ylim(0, 100)
    axes[1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Sensitivity curves at the test station ({robot.name}); grey band: +-20 %")
    fig.tight_layout()
    path = os.path.join(outdir, "sensitivity_curves.png")
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110), backup=False)
    plt.close(fig)
    paths.append(path)

    for r, data in doc["robots"].items():
        methods = list(data["methods"])
        fig, ax = plt.subplots(figsize=(11, 4.8))
        x = np.arange(len(methods))
        for i, (c, color) in enumerate(zip(CONDITIONS, ("C0", "C1", "C2"), strict=True)):
            comp = [data["methods"][m][c]["completion_s"] for m in methods]
            tts = [data["methods"][m][c]["time_to_settled_s"] for m in methods]
            ax.bar(x + (i - 1) * 0.27, comp, 0.25, color=color, alpha=0.45)
            ax.bar(
                x + (i - 1) * 0.27,
                np.array(tts) - np.array(comp),
                0.25,
                bottom=comp,
                color=color,
                label=f"{c}: completion (light) + settling (dark)",
            )
        base = data["methods"]["original"]["nominal"]["time_to_settled_s"]
        ax.axhline(base, color="k", lw=0.8, ls="--", label=f"original nominal {base:.3f} s")
        ax.set_xticks(x, methods, rotation=25, ha="right")
        ax.set_ylabel("time from move start to settled (s)")
        lo = min(data["methods"][m][c]["completion_s"] for m in methods for c in CONDITIONS)
        hi = max(data["methods"][m][c]["time_to_settled_s"] for m in methods for c in CONDITIONS)
        ax.set_ylim(lo * 0.8, hi * 1.12)
        ax.set_title(f"{r}: time-to-settled (within 0.12 mm) per method, {doc['positions']} positions")
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        path = os.path.join(outdir, f"time_to_settled_{r}.png")
        write_atomic(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110), backup=False)
        plt.close(fig)
        paths.append(path)
    return paths
