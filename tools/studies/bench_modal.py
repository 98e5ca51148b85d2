"""Modal analysis against its peers on structures with known modes and on the real records.

``scara bench modal`` runs, on the same FRF or record:

* **this project** (``sim_backend.analysis.modal``): LSCF by sub-band, ERA, and the combined,
  refined answer, each with the automatic pole selection of ``modal.stabilization``;
* **sdypy-EMA** (pip ``sdypy-EMA``): its LSCF (``Model.get_poles('lscf')``) on the same H1 over
  the same band, up to the same order;
* **nfoursid** (pip ``nfoursid``): N4SID on the time records, swept over order;

the two peers with the plain stabilization check of the issue that asked for this comparison
(frequency within 1 %, damping within 5 % of a pole of the previous order) and the same
clustering and persistence rule as ours (rules 1-3 of ``modal.stabilization``), so the peers'
pole estimators are compared, with a fair automatic pick, not a hand pick.

Scoring against the known modes: a found mode matches the nearest unmatched true mode within
TOL_F (relative frequency); it is *accurate* when its damping ratio is also within TOL_Z
(relative); true modes left unmatched are *missed*, found modes left unmatched *spurious*.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_backend.analysis.modal import engine, synth
from sim_backend.analysis.modal.frf import FRF
from sim_backend.analysis.modal.poles import PoleSet
from sim_backend.analysis.modal.stabilization import SelectedMode, candidates, classify, pole
from tools.extras import install_hint

TOL_F = 0.01
TOL_Z = 0.20
SYNTH_SETS = 3
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
# DaISy README: two lightly damped modes "near" these (cycles/sample), damping "well under 0.01".
DAISY_MODES = (0.059, 0.127)
DAISY_TOL_F = 0.03
# EMPS: the estimation record, and the validation record with force pulses the input omits
EMPS_RECORDS = (
    ("DATA_EMPS.mat", "DATA_EMPS.mat"),
    ("DATA_EMPS_PULSES.mat", "DATA_EMPS_PULSES.mat (force pulses)"),
)


@dataclass(frozen=True)
class Score:
    truth: int
    found: int  # matched within TOL_F in frequency
    accurate: int  # matched and within TOL_Z in damping
    missed: int
    spurious: int


def score(
    found: list[tuple[float, float]],
    truth: list[tuple[float, float | None]],
    tol_f: float = TOL_F,
    tol_z: float = TOL_Z,
) -> Score:
    """Greedy one-to-one matching by relative frequency distance (see the module docstring).

    A true damping of None means only an upper bound is known (DaISy): the match is accurate
    when the found damping ratio is below 0.01.
    """
    pairs = sorted(
        (abs(f - tf) / tf, i, j)
        for i, (f, _) in enumerate(found)
        for j, (tf, _) in enumerate(truth)
        if abs(f - tf) / tf <= tol_f
    )
    used_f: set[int] = set()
    used_t: set[int] = set()
    accurate = 0
    for _, i, j in pairs:
        if i in used_f or j in used_t:
            continue
        used_f.add(i)
        used_t.add(j)
        z, tz = found[i][1], truth[j][1]
        accurate += int(z < 0.01 if tz is None else abs(z - tz) / tz <= tol_z)
    return Score(
        truth=len(truth),
        found=len(used_t),
        accurate=accurate,
        missed=len(truth) - len(used_t),
        spurious=len(found) - len(used_f),
    )


# --- peers ------------------------------------------------------------------------------------


class PeerMissing(RuntimeError):
    """A peer package is not installed."""


def _plain_pick(sweep: list[PoleSet], band: tuple[float, float]) -> list[tuple[float, float]]:
    """The plain check (1 % / 5 %, no mode shapes) and our clustering and persistence rule."""
    plain = [PoleSet(p.order, p.s, np.zeros((1, len(p.s)), dtype=complex)) for p in sweep]
    return [(m.frequency, m.damping_ratio) for m in candidates(plain, classify(plain), band)]


def sdypy_modes(frf: FRF, band: tuple[float, float], max_order: int) -> list[tuple[float, float]]:
    """sdypy-EMA's LSCF poles of H1 (all outputs) in the band, orders 2..max_order."""
    try:
        from sdypy import EMA
    except ImportError as exc:
        raise PeerMissing(f"sdypy-EMA is not installed (the sysid extra: {install_hint('sysid')})") from exc
    model = EMA.Model(
        frf=frf.h1,
        freq=frf.frequency,
        lower=band[0],
        upper=band[1],
        pol_order_high=max_order // 2,
        frf_form="accelerance",
    )
    with contextlib.redirect_stderr(io.StringIO()):
        model.get_poles(method="lscf", show_progress=False)
    sweep = []
    for k, (f, z) in enumerate(zip(model.pole_freq, model.pole_xi, strict=True)):
        f, z = np.asarray(f, dtype=float), np.asarray(z, dtype=float)
        keep = np.isfinite(f) & np.isfinite(z) & (z > 0) & (z < 1) & (f > 0)
        s = np.array([pole(a, b) for a, b in zip(f[keep], z[keep], strict=True)], dtype=complex)
        # one of each conjugate pair: sdypy lists both with the same frequency and damping
        s = np.unique(np.round(s, 9))
        sweep.append(PoleSet(order=2 * (k + 1), s=s, shape=np.zeros((1, len(s)), dtype=complex)))
    return _plain_pick(sweep, band)


def nfoursid_modes(
    u: np.ndarray, y: np.ndarray, ts: float, band: tuple[float, float], orders: list[int], rows: int
) -> list[tuple[float, float]]:
    """N4SID (nfoursid, PO-MOESP) on the time records, one subspace step, each order's poles."""
    try:
        import pandas as pd
        from nfoursid.nfoursid import NFourSID
    except ImportError as exc:
        raise PeerMissing(f"nfoursid is not installed (the sysid extra: {install_hint('sysid')})") from exc
    y = np.atleast_2d(y)
    frame = pd.DataFrame({"u": u, **{f"y{i}": yo for i, yo in enumerate(y)}})
    n4 = NFourSID(
        frame, output_columns=[f"y{i}" for i in range(len(y))], input_columns=["u"], num_block_rows=rows
    )
    n4.subspace_identification()
    sweep = []
    for n in orders:
        if n > rows * len(y):
            break
        try:
            ss, _ = n4.system_identification(rank=n)
        except (np.linalg.LinAlgError, ValueError):
            continue
        z = np.linalg.eigvals(ss.a)
        s = np.log(z.astype(complex)) / ts
        s = s[(s.imag > 0) & (s.real < 0)]
        sweep.append(PoleSet(order=n, s=s, shape=np.zeros((1, len(s)), dtype=complex)))
    return _plain_pick(sweep, band)


# --- datasets ---------------------------------------------------------------------------------


def _ours(result: engine.ModalAnalysis) -> dict[str, list[tuple[float, float]]]:
    def as_pairs(modes: list[SelectedMode]) -> list[tuple[float, float]]:
        return [(m.frequency, m.damping_ratio) for m in modes]

    return {
        "ours (combined)": as_pairs(result.modes),
        "ours: LSCF": as_pairs(result.lscf.modes),
        "ours: ERA": as_pairs(result.era.modes),
    }


def _peers(
    u: np.ndarray,
    y: np.ndarray,
    ts: float,
    result: engine.ModalAnalysis,
    n4_rows: int,
    n4_max: int,
    n4_step: int = 4,
) -> dict[str, list[tuple[float, float]] | str]:
    out: dict[str, list[tuple[float, float]] | str] = {}
    full = result.frf
    try:
        out["sdypy-EMA LSCF"] = sdypy_modes(full, result.band, engine.MAX_ORDER)
    except PeerMissing as exc:
        out["sdypy-EMA LSCF"] = str(exc)
    try:
        out["nfoursid N4SID"] = nfoursid_modes(
            u, y, ts, result.band, list(range(2, n4_max + 1, n4_step)), n4_rows
        )
    except PeerMissing as exc:
        out["nfoursid N4SID"] = str(exc)
    return out


def synthetic_set(seed: int) -> dict[str, Any]:
    """One random many-mode structure: every method's score."""
    rng = np.random.default_rng(seed)
    structure = synth.random_structure(rng)
    record = synth.multisine_record(rng, structure)
    truth = list(zip(structure.frequency.tolist(), structure.damping_ratio.tolist(), strict=True))
    band = (1.0, 80.0)
    t0 = time.perf_counter()
    result = engine.analyse(record.u, record.y, record.ts, band=band)
    seconds = time.perf_counter() - t0
    methods: dict[str, list[tuple[float, float]] | str] = {**_ours(result)}
    # nfoursid's SVD is full-size in the sample count (N x N): it gets the period average, and
    # of that the first 2048 samples (periodic steady state, so any window is valid data)
    mean_u = record.u.reshape(-1, record.period).mean(axis=0)[:2048]
    mean_y = record.y.reshape(record.y.shape[0], -1, record.period).mean(axis=1)[:, :2048]
    methods.update(_peers(mean_u, mean_y, record.ts, result, n4_rows=30, n4_max=60))
    return {
        "seed": seed,
        "modes": len(truth),
        "seconds_ours": seconds,
        "scores": {k: (score(v, truth) if isinstance(v, list) else v) for k, v in methods.items()},
    }


def real_sets(shared: Path = SHARED) -> list[dict[str, Any]]:
    """DaISy (two known modes) and both EMPS records (a rigid axis: no mode in band) with every
    method."""
    from sim_backend.analysis import iodata

    sets = []
    daisy = shared / "daisy_robot_arm" / "robot_arm.dat"
    if daisy.exists():
        data = iodata.load_signals(daisy)
        u, y = data.get("0"), data.get("1")
        result = engine.analyse(u, y, 1.0)
        methods = {**_ours(result), **_peers(u, y, 1.0, result, n4_rows=40, n4_max=40, n4_step=2)}
        truth: list[tuple[float, float | None]] = [(f, None) for f in DAISY_MODES]
        sets.append(
            {
                "dataset": "DaISy flexible arm (cycles/sample)",
                "scores": {
                    k: (score(v, truth, tol_f=DAISY_TOL_F) if isinstance(v, list) else v)
                    for k, v in methods.items()
                },
                "modes": {k: v for k, v in methods.items()},
            }
        )
    for name, label in EMPS_RECORDS:
        emps = shared / "emps" / name
        if not emps.exists():
            continue
        data = iodata.load_signals(emps)
        u, y = data.scalar("gtau") * data.get("vir"), data.get("qm")
        ts = data.sample_period() or 1e-3
        result = engine.analyse(u, y, ts)
        # nfoursid on the record decimated by 10 (its SVD is N x N in the sample count)
        from scipy import signal

        u10, y10 = signal.decimate(u, 10), signal.decimate(y, 10)
        methods = {**_ours(result), **_peers(u10, y10, 10 * ts, result, n4_rows=20, n4_max=20)}
        sets.append(
            {
                "dataset": f"EMPS {label} (Hz; a rigid axis, no mode in band)",
                "scores": {k: (score(v, []) if isinstance(v, list) else v) for k, v in methods.items()},
                "modes": {k: v for k, v in methods.items()},
            }
        )
    return sets


def bench_modal(
    sets: int = SYNTH_SETS, first_seed: int | None = None, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Synthetic sets (seeds printed) and the real records; totals per method."""
    entropy = np.random.SeedSequence().entropy
    first = int(entropy) % 10**6 if first_seed is None else first_seed  # type: ignore[arg-type]
    synthetic = []
    with engine._one_blas_thread():
        for k in range(sets):
            synthetic.append(synthetic_set(first + k))
            if progress:
                progress(f"modal: synthetic set {k + 1}/{sets} (seed {first + k})")
        real = real_sets()
    return {"first_seed": first, "synthetic": synthetic, "real": real}


def totals(synthetic: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method: modes, found, accurate, missed, spurious, worst spurious in a set, sets on target."""
    out: dict[str, dict[str, Any]] = {}
    for entry in synthetic:
        for method, s in entry["scores"].items():
            if isinstance(s, str):
                out.setdefault(method, {"unavailable": s})
                continue
            t = out.setdefault(
                method,
                {
                    "modes": 0,
                    "found": 0,
                    "accurate": 0,
                    "missed": 0,
                    "spurious": 0,
                    "worst": 0,
                    "on_target": 0,
                },
            )
            t["modes"] += s.truth
            t["found"] += s.found
            t["accurate"] += s.accurate
            t["missed"] += s.missed
            t["spurious"] += s.spurious
            t["worst"] = max(t["worst"], s.spurious)
            t["on_target"] += int(s.accurate == s.truth and s.spurious <= 1)
    return out


def markdown(doc: dict[str, Any]) -> str:
    """The tables for docs/real-data.md."""
    n = len(doc["synthetic"])
    lines = [
        f"Synthesized structures: {n} sets, seeds {doc['first_seed']}-{doc['first_seed'] + n - 1} "
        f"(8-15 modes 2-60 Hz, 1-3 close pairs 2-4 % apart, damping 0.5-5 %, 3 accelerometers, "
        "force multisine, 4 periods of 8192 samples at 256 Hz, 2 % output and 0.5 % input noise). "
        f"found: within {100 * TOL_F:g} % in frequency; accurate: also within {100 * TOL_Z:g} % in "
        "damping; on target: every mode accurate and at most one spurious.",
        "",
        "| method | modes | found | accurate | missed | spurious | worst set | sets on target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method, t in totals(doc["synthetic"]).items():
        if "unavailable" in t:
            lines.append(f"| {method} | {t['unavailable']} | | | | | | |")
            continue
        lines.append(
            f"| {method} | {t['modes']} | {t['found']} | {t['accurate']} | {t['missed']} | "
            f"{t['spurious']} | {t['worst']} | {t['on_target']}/{n} |"
        )
    for entry in doc["real"]:
        lines += [
            "",
            f"{entry['dataset']}:",
            "",
            "| method | known modes | found | accurate | missed | spurious | modes reported (f, damping) |",
            "|---|---|---|---|---|---|---|",
        ]
        for method, s in entry["scores"].items():
            modes = entry["modes"][method]
            if isinstance(s, str):
                lines.append(f"| {method} | {s} | | | | | |")
                continue
            listed = ", ".join(f"{f:.4g} ({z:.2g})" for f, z in modes) or "none"
            lines.append(
                f"| {method} | {s.truth} | {s.found} | {s.accurate} | {s.missed} | {s.spurious} | {listed} |"
            )
    lines.append("")
    command = "scara bench modal" + (f" --sets {n}" if n != SYNTH_SETS else "")
    lines.append(f"(`{command}`, {datetime.date.today().isoformat()})")
    return "\n".join(lines)


def jsonable(doc: dict[str, Any]) -> dict[str, Any]:
    def conv(x: Any) -> Any:
        if isinstance(x, Score):
            return x.__dict__
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [conv(v) for v in x]
        if isinstance(x, float):
            return x if math.isfinite(x) else None
        return x

    out: dict[str, Any] = conv(doc)
    return out
