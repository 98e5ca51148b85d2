"""Reading a measurement set for a command, and the Fig. 5 validation plot of an identification."""

from __future__ import annotations

from pathlib import Path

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


def plot_validation(ident: Identification, path: str) -> None:
    """Fig. 5: theta_ee of a held-out run (or a training run) against the model output."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    yhat = predict(basis, lin)[i]
    run = runs[i]
    fit = (ident.cross if ident.test else ident.back).theta_ee[i]
    t = run.t_s + ident.fit_start_s
    fig, ax = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    ax[0].plot(t, y[i][:, 1], color="black", lw=1.2, label="data")
    ax[0].plot(t, yhat[:, 1], color="0.6", lw=1.2, ls="--", label="model output")
    ax[0].set_ylabel("theta2 + thetat (rad)")
    ax[0].set_title(f"{kind}: run {run.run}, stop {run.stop_counts} counts, fit {fit:.1f} %")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, y[i][:, 1] - yhat[:, 1], color="tab:red", lw=0.8)
    ax[1].set_ylabel("data - model (rad)")
    ax[1].set_xlabel("time since motion completion (s)")
    b = ident.belts
    fig.text(0.01, 0.005, f"c1={b.c1:.4g} c2={b.c2:.4g} k1={b.k1:.4g} k2={b.k2:.4g}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
