"""``scara identify``: c1, c2, k1, k2 of Eq. (5) from a measurement set, with back and cross validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim_backend.analysis.identify import (
    FIT_END_S,
    FIT_FORMULA,
    FIT_START_S,
    PARAM_NAMES,
    TRAIN_FRACTION,
    X0_WINDOW_S,
    Identification,
    identify,
)
from sim_backend.analysis.model_export import ArmModel, export, phi_grid
from tools import jsonout
from tools.errors import UserError
from tools.extras import require
from tools.files import check_output_file, write_atomic
from tools.reports.identify import check_inputs, load, plot_bode, plot_validation


def register(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="identify c1, c2, k1, k2 of Eq. (5) from a measurement set (output error)",
        description="Output-error fit of Eq. (5) to theta2 and theta_ee of the training runs from "
        f"the fit start ({FIT_START_S:g} s after completion) on; with the motor torque "
        "commands recorded (torque_cmd_t, torque_cmd) the model is driven by them, "
        "else it is the paper's free decay. Back validation on the training runs, "
        "cross validation on the held-out runs.",
    )
    p.add_argument("set", metavar="SET", help="measurement set folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="data against model output for a held-out run (Fig. 5)")
    p.add_argument(
        "--bode",
        metavar="PNG",
        help="the identified model's frequency response (M1, M2 -> theta_ee) at that run's phi, and "
        "the spectrum of its free response against the data's",
    )
    p.add_argument(
        "--train-fraction",
        type=float,
        default=TRAIN_FRACTION,
        metavar="F",
        help=f"share of runs in the fit, the rest held out (default {TRAIN_FRACTION})",
    )
    p.add_argument(
        "--fit-start",
        type=float,
        default=FIT_START_S,
        metavar="S",
        help=f"seconds after completion where the fit starts (default {FIT_START_S})",
    )
    p.add_argument(
        "--fit-end",
        type=float,
        default=None,
        metavar="S",
        help=f"seconds after completion where the fit ends (default {FIT_END_S:g} or the records' end)",
    )
    p.add_argument(
        "--free-decay", action="store_true", help="ignore recorded motor torques (the paper's U = 0)"
    )
    p.add_argument(
        "--export",
        metavar="FILE",
        help="write the identified model (.json or .mat: parameters with standard errors, modes, "
        "continuous and discrete A, B, C, D over the set's phi range)",
    )
    p.set_defaults(func=run)


def records_end_s(mset) -> float:
    """The last sample time of the longest run (s after completion)."""
    return max((float(r.t_s[-1]) for r in mset.runs if r.t_s.size), default=0.0)


def run_identify(mset, args) -> Identification:
    if not 0.1 <= args.train_fraction <= 1.0:
        raise UserError(f"--train-fraction must be between 0.1 and 1, got {args.train_fraction:g}")
    end = records_end_s(mset)
    fit_end = args.fit_end
    if fit_end is not None and fit_end > end + mset.sample_period_s:
        raise UserError(f"--fit-end {fit_end:g} s is beyond the records of {args.set} (end: {end:g} s)")
    fit_end = min(FIT_END_S, end) if fit_end is None else fit_end
    if not (0.0 <= args.fit_start < fit_end):
        raise UserError(f"--fit-start {args.fit_start:g} s must be >= 0 and below the fit end {fit_end:g} s")
    check_inputs(mset, args.set, free_decay=args.free_decay)
    try:
        return identify(mset, args.train_fraction, args.fit_start, fit_end, use_inputs=not args.free_decay)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise UserError(f"{args.set}: cannot identify: {exc}") from None


def document(ident: Identification) -> dict:
    b = ident.belts
    return {
        "params": {k: getattr(b, k) for k in PARAM_NAMES},
        "std_errors": ident.std_errors,
        "fit_start_s": ident.fit_start_s,
        "fit_end_s": ident.fit_end_s,
        "model": "Eq. (5) driven by the recorded motor torques"
        if ident.uses_inputs
        else "Eq. (5) free decay (U = 0)",
        "start": ident.start,
        "train_runs": [r.run for r in ident.train],
        "test_runs": [r.run for r in ident.test],
        "fit_formula": FIT_FORMULA,
        "back_validation": {
            "fit_percent_theta_ee": ident.back.mean_theta_ee,
            "fit_percent_theta2": ident.back.mean_theta2,
        },
        "cross_validation": {
            "fit_percent_theta_ee": ident.cross.mean_theta_ee,
            "fit_percent_theta2": ident.cross.mean_theta2,
            "initial_state_from_s": X0_WINDOW_S,
        }
        if ident.test
        else {
            "fit_percent_theta_ee": None,
            "fit_percent_theta2": None,
            "reason": no_cross_validation(ident),
        },
        "residual_rms_rad": ident.residual_rms_rad,
        "evaluations": {"levenberg_marquardt": ident.nfev_lm, "bfgs": ident.nfev_bfgs},
    }


def _check_export(path: str | None) -> None:
    """Refuse a model path that cannot be written, before the fit."""
    if not path:
        return
    if Path(path).suffix not in (".json", ".mat"):
        raise UserError(f"--export {path}: the model is written as .json or .mat")
    check_output_file(path, "--export")


MIN_RUNS_CV = 4  # sim_backend.analysis.identify.split_runs holds none out of fewer runs
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def run(args) -> int:
    _check_export(args.export)
    for option, path in (("--plot", args.plot), ("--bode", args.bode)):
        if path:  # before the fit: a plot that cannot be written is refused at once
            check_output_file(path, option)
            if Path(path).suffix.lower() not in PLOT_SUFFIXES:
                raise UserError(f"{option} {path}: give a {', '.join(PLOT_SUFFIXES)} file name")
            require("plots", option)
    mset = load(args.set)
    ident = run_identify(mset, args)
    doc = document(ident)
    if args.export:
        phis = [r.phi_rad for r in ident.train + ident.test]
        model = ArmModel(ident.belts, ident.std_errors, ident.geometry, ident.dt)
        grid = phi_grid(min(phis), max(phis))
        write_atomic(args.export, lambda tmp: export(model, tmp, grid), backup=False)
        doc["exported"] = args.export
    if args.plot:
        write_atomic(args.plot, lambda tmp: plot_validation(ident, str(tmp)), backup=False)
    if args.bode:
        bode: dict = {}
        write_atomic(args.bode, lambda tmp: bode.update(plot_bode(ident, str(tmp))), backup=False)
        doc["bode"] = {"path": args.bode, **bode}
    if args.json:
        print(jsonout.dumps(doc, indent=2))
        return 0
    print(
        f"{args.set}: {len(ident.train)} training runs, {len(ident.test)} held out; "
        f"{doc['model']}, fit from {ident.fit_start_s:g} s to {ident.fit_end_s:g} s"
    )
    for k in PARAM_NAMES:
        print(f"  {k} = {getattr(ident.belts, k):.6g} +/- {ident.std_errors[k]:.2g}")
    m = ident.start["modes"]
    print(
        f"  started from the data's modes {m[0]['frequency_hz']:.2f} Hz (zeta {m[0]['damping_ratio']:.4f})"
        f" and {m[1]['frequency_hz']:.2f} Hz (zeta {m[1]['damping_ratio']:.4f}) by ESPRIT"
    )
    print(
        f"  back validation fit: theta_ee {ident.back.mean_theta_ee:.2f} %, "
        f"theta2 {ident.back.mean_theta2:.2f} %"
    )
    if ident.test:
        print(
            f"  cross validation fit: theta_ee {ident.cross.mean_theta_ee:.2f} %, "
            f"theta2 {ident.cross.mean_theta2:.2f} %  (held-out initial state from the first "
            f"{X0_WINDOW_S:g} s)"
        )
    else:
        print(f"  no cross validation: {no_cross_validation(ident)}")
    if "bode" in doc:
        b = doc["bode"]
        print(
            f"  wrote {b['path']}: run {b['run']} at phi {b['phi_deg']:.1f} deg, model modes "
            + ", ".join(f"{f:.2f}" for f in b["model_modes_hz"])
            + f" Hz; the free response's spectrum peaks at {b['data_peak_hz']:.2f} Hz in the data, "
            f"{b['model_peak_hz']:.2f} Hz in the model output "
            f"(lines {b['spectral_resolution_hz']:.2f} Hz apart)"
        )
    return 0


def no_cross_validation(ident: Identification) -> str:
    n = len(ident.train) + len(ident.test)
    return (
        f"no run held out of the fit ({n} run{'s' if n != 1 else ''}; cross validation needs at least "
        f"{MIN_RUNS_CV} runs and --train-fraction below 1)"
    )
