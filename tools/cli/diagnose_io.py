"""``scara diagnose-io``: identify and diagnose a recorded input/output data file of any machine.

The analysis lives in ``sim_backend.analysis.iodata``; this module reads the arguments and files, splits
estimation from validation data, and prints the report as JSON or as a table.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from sim_backend.analysis import iodata
from tools import jsonout
from tools.errors import UserError
from tools.extras import require

#: Largest data file read: its table takes about as much memory as the file (8 bytes a number).
MAX_DATA_BYTES = 256 << 20
TIME_TOLERANCE = 0.01  # a time signal's steps agree with their median (and --ts) within 1 %


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "diagnose-io",
        help="fit lightly damped modes or a rigid-body inverse dynamic model to recorded data",
        description=(
            "Read DATA (.csv with a header: columns by name; whitespace .dat/.txt: columns by "
            "0-based index; MATLAB .mat: variables by name), fit a model from --input to "
            "--output, diagnose its residuals, extend it with what is found, and report the fit "
            "on --validate DATA2 or, without it, on the second half of DATA (first half fitted)."
        ),
    )
    p.add_argument("data", metavar="DATA", help="data file (.csv, .dat, .txt or .mat)")
    p.add_argument(
        "--input",
        required=True,
        metavar="NAME",
        help="input column or variable (rigid model: drive signal, e.g. vir)",
    )
    p.add_argument(
        "--output",
        required=True,
        metavar="NAME[,NAME...]",
        help="output column or variable (rigid model: position in m, e.g. qm); modes model: "
        "several, comma separated, for FRFs of all of them (the time-domain fit uses the first)",
    )
    p.add_argument(
        "--input-gain",
        default="1",
        metavar="G",
        help="input multiplier: a number or a scalar variable (EMPS: gtau, N/V)",
    )
    p.add_argument(
        "--ts",
        type=float,
        metavar="S",
        help="sample period in s (default: from a t/time/t_s signal in DATA; for the "
        "modes model without one, 1: frequencies in cycles/sample)",
    )
    p.add_argument(
        "--validate",
        metavar="DATA2",
        help="validation file with the same columns (default: second half of DATA)",
    )
    p.add_argument(
        "--model",
        choices=["auto", "modes", "rigid"],
        default="auto",
        help="auto: rigid when the output is a slowly varying position, else modes",
    )
    p.add_argument(
        "--cutoff-hz",
        type=float,
        metavar="HZ",
        help="rigid: position filter cutoff (default 0.2 x Nyquist: 100 Hz at 1 kHz)",
    )
    p.add_argument(
        "--decimate",
        type=int,
        default=iodata.DECIMATION,
        metavar="N",
        help=f"rigid: decimation of the regression (default {iodata.DECIMATION})",
    )
    p.add_argument(
        "--external-force",
        default="auto",
        metavar="NAME",
        help="rigid: known force (N) recorded in DATA2 besides the drive, e.g. force "
        "pulses; auto: pulses_N if DATA2 has it; none: ignore",
    )
    p.add_argument(
        "--period",
        type=int,
        metavar="N",
        help="modes: multisine period in samples, FRFs averaged over periods (default: detected "
        "when the input repeats at least twice, else Welch)",
    )
    p.add_argument(
        "--nperseg",
        type=int,
        metavar="N",
        help="modes: Welch segment length (default: the longest power of two giving 3 averages)",
    )
    p.add_argument(
        "--band",
        type=float,
        nargs=2,
        metavar=("FMIN", "FMAX"),
        help="modes: frequency band of the modal fit, Hz or cycles/sample (default: where the "
        "input spectrum is within 20 dB of its peak)",
    )
    p.add_argument(
        "--max-order",
        type=int,
        default=160,
        metavar="N",
        help="modes: highest model order of the LSCF and ERA sweeps (default 160)",
    )
    p.add_argument(
        "--report",
        metavar="DIR",
        help="modes: write report.md, the stabilization diagrams and measured vs synthesized FRFs",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def _load(path: str) -> iodata.Signals:
    try:
        size = os.stat(path).st_size
    except OSError:
        size = 0  # the reader names what is wrong
    if size > MAX_DATA_BYTES:
        raise UserError(f"{path}: {size} bytes, more than the {MAX_DATA_BYTES >> 20} MiB a data file may be")
    try:
        return iodata.load_signals(path)
    except iodata.IODataError as exc:
        raise UserError(str(exc)) from None


def _gain(args: argparse.Namespace, signals: iodata.Signals, fallback: iodata.Signals) -> float:
    """--input-gain as a number, or a scalar variable of this file or else of DATA."""
    try:
        return signals.scalar(args.input_gain)
    except iodata.IODataError:
        if fallback is signals:
            raise
        return fallback.scalar(args.input_gain)


def _output_names(args: argparse.Namespace) -> list[str]:
    names = [name.strip() for name in args.output.split(",")]
    if not all(names):
        raise UserError(f"--output {args.output!r}: an empty name")
    return names


def _input_output(
    signals: iodata.Signals, args: argparse.Namespace, gain_from: iodata.Signals
) -> tuple[np.ndarray, np.ndarray]:
    """Scaled input and outputs (one row each) of one file, checked: same length, finite."""
    names = _output_names(args)
    try:
        u = _gain(args, signals, gain_from) * signals.get(args.input)
        ys = [signals.get(name) for name in names]
    except iodata.IODataError as exc:
        raise UserError(str(exc)) from None
    for name, y in zip(names, ys, strict=True):
        if len(u) != len(y):
            raise UserError(f"{signals.path}: --input has {len(u)} samples, --output {name!r} {len(y)}")
    y = np.vstack(ys)
    for name, values in ((args.input, u), *zip(names, y, strict=True)):
        if not np.isfinite(values).all():
            raise UserError(
                f"{signals.path}: {name!r} holds NaN or Inf at sample "
                f"{int(np.flatnonzero(~np.isfinite(values))[0])}"
            )
    return u, y


def build_report(args: argparse.Namespace) -> dict[str, Any]:
    """The analysis of the arguments' files, as the JSON-ready dict that ``run`` prints."""
    data = _load(args.data)
    u, y_all = _input_output(data, args, data)
    y = y_all[0]
    if args.ts is not None and not (math.isfinite(args.ts) and args.ts > 0):
        raise UserError(f"--ts {args.ts} must be a positive number of seconds")
    _check_time(data, args.ts)
    _check_varies(data, args.output, y)
    model, reason = iodata.choose_model(y)
    if args.model != "auto":
        model, reason = args.model, "chosen with --model"
    if model == "rigid" and len(y_all) > 1:
        raise UserError("the rigid model takes one --output (the position)")
    ts = args.ts or data.sample_period()
    if ts is None:
        if model == "rigid":
            raise UserError(f"{args.data}: no time signal t to take the sample period from; give --ts")
        ts = 1.0

    validation = _load(args.validate) if args.validate else None
    if validation is not None:
        u_val, y_val = _input_output(validation, args, data)
        y_val = y_val[0]
        _check_time(validation, args.ts)
        _check_varies(validation, args.output, y_val)
        ts_val = args.ts or validation.sample_period() or ts
        if abs(ts_val - ts) > 0.01 * ts:
            raise UserError(
                f"{args.validate}: sample period {ts_val:g} s differs from {args.data}'s {ts:g} s"
            )
        u_est, y_est = u, y
        split = f"estimation: all of {args.data}; validation: {args.validate}"
    else:
        half = len(u) // 2
        u_est, y_est, u_val, y_val = u[:half], y[:half], u[half:], y[half:]
        split = f"estimation: samples 0-{half - 1} of {args.data}; validation: samples {half}-{len(u) - 1}"
    if min(len(u_est), len(u_val)) < 64:
        raise UserError(f"{len(u_est)} + {len(u_val)} samples are too few to identify a model")

    try:
        if model == "modes":
            for flag, value in (("--period", args.period), ("--nperseg", args.nperseg)):
                if value is not None and value < 8:
                    raise UserError(f"{flag} {value} must be >= 8 samples")
            # the modal fit is of the FRFs of all of DATA (its own check: the synthesized FRF)
            modal, modal_error = None, None
            try:
                modal = iodata.modal_analysis(
                    u,
                    y_all,
                    ts,
                    band=None if args.band is None else (args.band[0], args.band[1]),
                    period=args.period,
                    nperseg=args.nperseg,
                    max_order=args.max_order,
                )
            except iodata.IODataError as exc:
                if args.band is not None or args.period is not None or args.max_order < 4:
                    raise  # what the person asked for cannot be done
                modal_error = str(exc)
            report = iodata.modes_report(
                u_est, y_est, u_val, y_val, ts, continuous=validation is None, modal=modal
            )
            if modal_error is not None:
                report["modal"] = {"unavailable": modal_error}
            if args.report and modal is None:
                raise UserError(f"--report: no modal analysis to report ({modal_error})")
            if args.report and modal is not None:
                from tools.reports.modal import write_modal_report

                write_modal_report(modal, Path(args.report), "cycles/sample" if ts == 1 else "Hz")
                report["report"] = str(Path(args.report) / "report.md")
        else:
            cutoff = args.cutoff_hz or iodata.CUTOFF_FRACTION * 0.5 / ts
            if args.decimate < 1:
                raise UserError(f"--decimate {args.decimate} must be >= 1")
            filt = iodata.DifferentiationFilter(cutoff_hz=cutoff, decimation=args.decimate)
            external = _external_force(args, validation, len(u_val))
            report = iodata.rigid_report(u_est, y_est, u_val, y_val, ts, filt, external)
            if external is not None:
                report["external_force"]["variable"] = _external_name(args, validation)
    except iodata.IODataError as exc:
        raise UserError(str(exc)) from None
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise UserError(f"{args.data}: cannot fit a {model} model to this data ({exc})") from None
    return {
        "model": report.pop("model"),
        "model_choice": reason,
        "data": {
            "input": args.input,
            "input_gain": args.input_gain,
            "output": args.output,
            "sample_period_s": ts,
            "split": split,
        },
        **report,
    }


def _check_time(signals: iodata.Signals, ts: float | None) -> None:
    """The file's own time signal: strictly increasing, evenly spaced (1 %), and agreeing with
    ``--ts`` when both are given (an error that names both)."""
    for name in ("t", "time", "t_s"):
        t = signals.values.get(name)
        if t is None or t.ndim != 1 or t.size < 3:
            continue
        step = np.diff(t)
        if not np.isfinite(t).all():
            raise UserError(f"{signals.path}: time signal {name!r} holds NaN or Inf")
        if (step <= 0).any():
            i = int(np.flatnonzero(step <= 0)[0]) + 1
            raise UserError(f"{signals.path}: time signal {name!r} is not increasing at sample {i}")
        median = float(np.median(step))
        off = np.flatnonzero(np.abs(step - median) > TIME_TOLERANCE * median)
        if off.size:
            raise UserError(
                f"{signals.path}: time signal {name!r} is not evenly spaced: step {step[off[0]]:g} s at "
                f"sample {int(off[0]) + 1}, median {median:g} s"
            )
        if ts is not None and abs(ts - median) > TIME_TOLERANCE * median:
            raise UserError(
                f"--ts {ts:g} s contradicts {signals.path}'s time signal {name!r} (sample period "
                f"{median:g} s); leave --ts out or correct it"
            )
        return


def _check_varies(signals: iodata.Signals, name: str, y: np.ndarray) -> None:
    if y.size and float(np.ptp(y)) == 0.0:
        raise UserError(f"{signals.path}: output {name!r} is constant ({y[0]:g}); nothing to identify")


def _external_name(args: argparse.Namespace, validation: iodata.Signals | None) -> str | None:
    if validation is None or args.external_force == "none":
        return None
    if args.external_force == "auto":
        return "pulses_N" if "pulses_N" in validation.values else None
    return args.external_force


def _external_force(args: argparse.Namespace, validation: iodata.Signals | None, n: int) -> np.ndarray | None:
    name = _external_name(args, validation)
    if name is None:
        if args.external_force not in ("auto", "none"):
            raise UserError("--external-force needs --validate DATA2 (the file that holds it)")
        return None
    try:
        force = validation.get(name)
    except iodata.IODataError as exc:
        raise UserError(str(exc)) from None
    if len(force) != n:
        raise UserError(f"{validation.path}: {name!r} has {len(force)} samples, expected {n}")
    return force


def run(args: argparse.Namespace) -> int:
    if args.report:  # the stabilization diagrams and FRFs are drawn with matplotlib
        require("plots", "--report")
    report = build_report(args)
    if args.json:
        print(jsonout.dumps(report, indent=2))
    else:
        print_table(report)
    return 0


def _fit_line(label: str, fit: dict) -> str:
    e, v = fit["estimation"], fit["validation"]
    return (
        f"  {label:<24} estimation fit {e['fit_percent']:6.2f} %  rel. error "
        f"{e['relative_error_percent']:6.2f} %   validation fit {v['fit_percent']:6.2f} %  "
        f"rel. error {v['relative_error_percent']:6.2f} %"
    )


def _params(params: dict) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in params.items())


def _modes(modes: list[dict], unit: str) -> str:
    return "; ".join(f"{m['frequency']:.5g} {unit} (damping {m['damping_ratio']:.3g})" for m in modes)


def print_table(report: dict) -> None:
    """The report for a person: what was fitted, what was found, how well each model does."""
    print(f"model: {report['model']} ({report['model_choice']})")
    unit = report.get("frequency_unit", "Hz")
    period = report["data"]["sample_period_s"]
    print(
        f"data: {report['data']['split']}; sample period "
        + ("1 (frequencies in cycles/sample)" if unit == "cycles/sample" else f"{period:.6g} s")
    )
    if report["model"] == "modes":
        if "baseline" in report:
            print(f"baseline: {_modes(report['baseline']['modes'], unit)}")
        else:
            print(f"output-error search: {report['output_error']}")
    else:
        print(f"baseline: {_params(report['baseline']['params'])}")
    print("findings:" if report["findings"] else "findings: none")
    for f in report["findings"]:
        print(f"  {f['effect']} (confidence {f['confidence']:.3f}): {f['evidence']}")
    if report["model"] == "modes":
        if "unavailable" in report.get("modal", {}):
            print(f"modal analysis: {report['modal']['unavailable']}")
        elif "modal" in report:
            _print_modal(report["modal"], unit)
        print(f"modes: {_modes(report['modes'], unit)}")
        if "baseline" not in report:
            print(f"method: {report['modal']['method']}")
            return
    else:
        print(f"extended: {_params(report['extended']['params'])}")
        if "asymmetric" in report["extended"]:
            print(f"asymmetric: {_params(report['extended']['asymmetric']['params'])}")
    print("fit:")
    print(_fit_line("baseline", report["baseline"]["fit"]))
    print(_fit_line("extended", report["extended"]["fit"]))
    if "asymmetric" in report["extended"]:
        print(_fit_line("asymmetric", report["extended"]["asymmetric"]["fit"]))
    n4sid = report.get("n4sid")
    if isinstance(n4sid, list):
        for entry in n4sid:
            label = f"N4SID order {entry['order']}"
            if entry["stable"]:
                print(_fit_line(label, entry["fit"]))
            else:
                print(f"  {label:<24} unstable (pole radius {entry['max_pole_radius']:.4f})")
    elif n4sid:
        print(f"  N4SID: {n4sid['unavailable']}")
    if "external_force" in report:
        ext = report["external_force"]
        on_axis, in_drive = (
            ext["relative_error_percent_on_axis"],
            ext["relative_error_percent_in_drive"],
        )
        print(
            f"external force {ext.get('variable')}: {ext['applied']} (residual coefficient "
            f"{ext['coefficient']:.3f}; validation rel. error {on_axis:.2f} % if it acted on "
            f"the axis, {in_drive:.2f} % if in the drive)"
        )
    print(f"method: {report['method']}")


def _print_modal(modal: dict, unit: str) -> None:
    frf = modal["frf"]
    print(
        f"FRF: {frf['method']}; {frf['outputs']} output(s), {frf['lines_in_band']} lines in the band "
        f"{modal['band'][0]:.4g}-{modal['band'][1]:.4g} {unit}, mean coherence "
        f"{frf['mean_coherence_in_band']:.3f}"
    )
    for name in ("lscf", "era"):
        sweep = modal[name]
        orders = sweep["orders"]
        span = f"orders {orders[0]}-{orders[-1]}" if orders else "no order"
        print(f"  {name.upper()} ({span}): {len(sweep['modes'])} modes")
    print(f"modal modes (synthesized FRF relative error {100 * modal['frf_relative_error']:.2f} %):")
    for m in modal["modes"]:
        print(
            f"  {m['frequency']:.6g} +/- {m['frequency_std']:.2g} {unit}  damping ratio "
            f"{m['damping_ratio']:.4g} +/- {m['damping_std']:.2g}  stable over {m['orders_stable']} orders"
        )
