"""What ``scara console`` captures over a link with no end-effector sensor (a drive in another
process, a real drive): the link's own signals, as the host saw them, labelled as such.

A measurement set (``sim_backend.measurement``) needs the end effector (theta_ee); a drive does
not measure it, so over a real backend a capture is a *link capture* instead: per run, the
host's command, the motor encoder positions the drive reported over the link, the following
error between them (counts, the host's view: the position is a cycle or more old), and on a
torque link the torque the host commanded.  It is written as one folder, ``signals.csv`` (one
row per host cycle) and ``meta.json`` (what the columns are, and are not), so that a person sees
the move's response; ``scara diagnose`` does not read it.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

KIND = "scara console link capture"

#: (column, unit, what it is); the torque columns only on a torque link
COLUMNS = (
    ("cmd_T", "counts", "the host's command, axis T (motor encoder counts)"),
    ("cmd_R", "counts", "the host's command, axis R"),
    ("enc_T", "counts", "motor encoder position the drive reported over the link, axis T"),
    ("enc_R", "counts", "motor encoder position the drive reported over the link, axis R"),
    ("ferr_T", "counts", "following error: command - encoder as read, axis T"),
    ("ferr_R", "counts", "following error: command - encoder as read, axis R"),
)
TORQUE_COLUMNS = (
    ("torque_T", "N m", "torque the host commanded, axis T"),
    ("torque_R", "N m", "torque the host commanded, axis R"),
)
NOT_MEASURED = (
    "no end-effector measurement (theta_ee, the laser): the drive does not sense the end "
    "effector; this is not a measurement set, and `scara diagnose` does not read it"
)


@dataclass
class LinkRun:
    """One captured move: ``t_s`` from its completion, and the columns of ``COLUMNS``."""

    run: int
    position: int
    stop_counts: int
    trigger: str
    t_s: np.ndarray
    columns: dict[str, np.ndarray]


def columns_for(torque_link: bool) -> tuple[tuple[str, str, str], ...]:
    return COLUMNS + (TORQUE_COLUMNS if torque_link else ())


def write_link_capture(folder: Path, runs: list[LinkRun], meta: dict[str, Any]) -> None:
    """``signals.csv`` and ``meta.json`` into ``folder`` (which exists and is empty)."""
    names = list(runs[0].columns)
    spec = {name: (unit, what) for name, unit, what in COLUMNS + TORQUE_COLUMNS}
    with open(folder / "signals.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "position", "stop_counts", "t_s", *names])
        for r in runs:
            for k in range(r.t_s.size):
                row = [f"{r.columns[c][k]:.6g}" for c in names]
                w.writerow([r.run, r.position, r.stop_counts, f"{r.t_s[k]:.6f}", *row])
    doc = {
        "kind": KIND,
        "not_measured": NOT_MEASURED,
        "columns": {c: {"unit": spec[c][0], "what": spec[c][1]} for c in names},
        "t_s": "seconds from the move's completion (the host's last setpoint of the move)",
        "runs": [
            {"run": r.run, "position": r.position, "stop_counts": r.stop_counts, "trigger": r.trigger}
            for r in runs
        ],
        **meta,
    }
    (folder / "meta.json").write_text(json.dumps(doc, indent=1) + "\n")


def read_link_capture(folder: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(meta, columns) of a link capture: every column of ``signals.csv`` as an array."""
    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    if meta.get("kind") != KIND:
        raise ValueError(f"{folder} is not a {KIND}")
    with open(folder / "signals.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.asarray(rows[1:], dtype=float)
    return meta, {name: body[:, i] for i, name in enumerate(head)}
