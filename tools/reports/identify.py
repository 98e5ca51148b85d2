"""Reading a measurement set for a command, and the Fig. 5 validation plot of an identification."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_backend.analysis.identify import (
    INPUT_COLUMNS,
    X0_WINDOW_S,
    Identification,
    held_out_fit,
    predict,
    stack_y,
)
from sim_backend.measurement import MeasurementError, read_set
from tools.errors import UserError


def load(path: str):
    """Read a set; a bad set is a UserError naming the file, row and rule."""
    if not Path(path).is_dir():
        raise UserError(
            f"{path}: not a folder (a measurement set is a folder of meta.json, runs.csv, samples.csv)"
        )
    try:
        return read_set(path)
    except MeasurementError as exc:
        raise UserError(str(exc)) from None


def check_inputs(mset, path: str, free_decay: bool = False) -> None:
    """A recorded motor torque column with an empty cell would silently turn the fit into free
    decay (the torques drive the model only when every sample has them): refuse it."""
    if free_decay:
        return
    for name in INPUT_COLUMNS:
        if name in mset.empty_cells:
            raise UserError(
                f"{path}/samples.csv row {mset.empty_cells[name]}: empty cell in {name!r}, a recorded "
                "motor torque that drives the model; fill it, drop the column, or give --free-decay"
            )


@dataclass(frozen=True)
class ValidationRun:
    """The run a validation figure shows: a held-out run (or a training run), data and model."""

    kind: str
    run: Any
    t_s: np.ndarray  # s since motion completion
    data: np.ndarray  # (samples, 2): theta2, theta_ee (rad)
    model: np.ndarray  # (samples, 2): the model's output
    fit_percent: float  # theta_ee


def validation_run(ident: Identification) -> ValidationRun:
    """The middle held-out run (cross validation) or, with none held out, training run (back)."""
    runs = ident.test or ident.train
    kind = "cross validation (held-out run)" if ident.test else "back validation"
    i = len(runs) // 2
    y, _ = stack_y(runs)
    basis = ident.basis(runs)
    if ident.test:
        lin = held_out_fit(
            basis, y, round(X0_WINDOW_S / ident.dt), ident.input_gains if ident.uses_inputs else None
        )
    else:
        lin = ident.lin_train
    run = runs[i]
    fit = (ident.cross if ident.test else ident.back).theta_ee[i]
    return ValidationRun(kind, run, run.t_s + ident.fit_start_s, y[i], predict(basis, lin)[i], fit)


def plot_validation(ident: Identification, path: str) -> None:
    """Fig. 5: theta_ee of a held-out run (or a training run) against the model output."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v = validation_run(ident)
    run, t, fit = v.run, v.t_s, v.fit_percent
    y_i, yhat = v.data, v.model
    kind = v.kind
    fig, ax = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    ax[0].plot(t, y_i[:, 1], color="black", lw=1.2, label="data")
    ax[0].plot(t, yhat[:, 1], color="0.6", lw=1.2, ls="--", label="model output")
    ax[0].set_ylabel("theta2 + thetat (rad)")
    ax[0].set_title(f"{kind}: run {run.run}, stop {run.stop_counts} counts, fit {fit:.1f} %")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, y_i[:, 1] - yhat[:, 1], color="tab:red", lw=0.8)
    ax[1].set_ylabel("data - model (rad)")
    ax[1].set_xlabel("time since motion completion (s)")
    b = ident.belts
    fig.text(0.01, 0.005, f"c1={b.c1:.4g} c2={b.c2:.4g} k1={b.k1:.4g} k2={b.k2:.4g}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def frequency_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
    """H(j 2 pi f) = C (j 2 pi f I - A)^-1 B of a continuous state space: (lines, outputs, inputs)."""
    eye = np.eye(a.shape[0])
    return np.stack([c @ np.linalg.solve(2j * np.pi * f * eye - a, b) for f in f_hz])


def amplitude_spectrum(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Hz, |X|) of a record, mean removed, Hann window, scaled so a sinusoid reads its amplitude."""
    w = np.hanning(len(x))
    spec = np.abs(np.fft.rfft((x - x.mean()) * w)) * 2.0 / w.sum()
    return np.fft.rfftfreq(len(x), dt), spec


def plot_bode(ident: Identification, path: str) -> dict[str, Any]:
    """The identified model's frequency response at the validation run's phi against the data.

    Top: |H| of M1 -> theta_ee and M2 -> theta_ee (Eq. 6 with the identified c1 c2 k1 k2); middle:
    their phase; bottom: the amplitude spectrum of theta_ee of the validation run (Fig. 5's run)
    against that of the model's output over the same window, the like-for-like measured response of
    a free decay (the set records no excitation from which an input -> output FRF could be
    estimated).  The model's modes are marked, and the modes ESPRIT found in the data.  Returns the
    figures it drew (modes and the spectral peaks, for the caller to print).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim_backend.analysis.model_export import ArmModel, matrices_at
    from sim_backend.physics.arm import modes

    v = validation_run(ident)
    phi = float(v.run.phi_rad)
    model = ArmModel(ident.belts, ident.std_errors, ident.geometry, ident.dt)
    a, b, c, _ = matrices_at(model, phi)
    model_modes = modes(ident.geometry, ident.belts, phi)
    data_modes = [m["frequency_hz"] for m in ident.start.get("modes", [])]
    nyquist = 0.5 / ident.dt
    f_hi = min(nyquist, 3.0 * max(m.frequency_hz for m in model_modes))
    f = np.geomspace(max(0.5, 0.05 * model_modes[0].frequency_hz), f_hi, 800)
    h = frequency_response(a, b, c, f)[:, 1, :]  # theta_ee from M1, M2
    fd, data_spec = amplitude_spectrum(v.data[:, 1], ident.dt)
    _, model_spec = amplitude_spectrum(v.model[:, 1], ident.dt)
    band = (fd > 0) & (fd <= f_hi)

    fig, ax = plt.subplots(3, 1, figsize=(8, 8.5))
    for k, (name, colour) in enumerate((("M1 -> theta_ee", "tab:blue"), ("M2 -> theta_ee", "tab:orange"))):
        ax[0].semilogx(f, 20 * np.log10(np.abs(h[:, k])), color=colour, label=name)
        ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(h[:, k]))), color=colour, label=name)
    ax[0].set_ylabel("|H| (dB re 1 rad/(N m))")
    ax[0].set_title(
        f"identified Eq. (5) at phi = {np.degrees(phi):.1f} deg (run {v.run.run}, stop {v.run.stop_counts})"
    )
    ax[1].set_ylabel("phase (deg)")
    ax[2].semilogx(fd[band], 20 * np.log10(data_spec[band] + 1e-30), color="black", lw=1.0, label="data")
    ax[2].semilogx(
        fd[band], 20 * np.log10(model_spec[band] + 1e-30), color="0.55", lw=1.0, ls="--", label="model output"
    )
    ax[2].set_ylabel("|theta_ee| (dB re 1 rad)")
    ax[2].set_xlabel("frequency (Hz)")
    ax[2].set_title(f"{v.kind}: the free response's spectrum, fit {v.fit_percent:.1f} % in time")
    for axis in ax:
        for m in model_modes:
            axis.axvline(m.frequency_hz, color="tab:green", lw=0.8, ls=":")
        for fm in data_modes:
            axis.axvline(fm, color="tab:red", lw=0.8, ls="-.", alpha=0.7)
        axis.set_xlim(f[0], f_hi)
        axis.grid(True, which="both", alpha=0.3)
    ax[0].plot([], [], color="tab:green", ls=":", label="model modes")
    ax[0].plot([], [], color="tab:red", ls="-.", label="data modes (ESPRIT)")
    ax[0].legend(loc="lower left", fontsize=8)
    ax[2].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

    def peak(spec: np.ndarray) -> float:
        return float(fd[band][int(np.argmax(spec[band]))])

    return {
        "phi_deg": float(np.degrees(phi)),
        "run": v.run.run,
        "model_modes_hz": [m.frequency_hz for m in model_modes],
        "data_modes_hz": data_modes,
        "data_peak_hz": peak(data_spec),
        "model_peak_hz": peak(model_spec),
        "spectral_resolution_hz": float(fd[1]),
    }
