"""Identification and diagnosis from input/output recordings of other machines.

Two analyses, for two kinds of machine:

* ``modes`` — a flexible structure: an output-error model y = B(q)/F(q) u whose denominator F is a
  product of second-order sections, one per lightly damped mode. Modes are added one at a time
  (the strongest resonance first, then the peak of the residual's transfer function), each
  accepted only if it explains a clear share of what the smaller model left unexplained; each
  added mode is an ``extra_mode`` finding.
* ``rigid`` — a rigid axis: the inverse dynamic model of IDIM-LS (Gautier's practice, as in the
  EMPS benchmark scripts) force = M q'' + Fv q' + offset, with q' and q'' from a zero-phase
  Butterworth filter of the measured position and central differences, the regression done on
  decimated columns. Its residual is tested for ``coulomb_friction`` (correlation with sign(q'))
  and then ``asymmetric_friction`` (correlation with |q'|, i.e. Fv+ != Fv-), and the model is
  extended with what is found.

The file readers accept ``.csv`` with a header (columns by name), whitespace ``.dat``/``.txt``
(columns by 0-based index) and MATLAB ``.mat`` (variables by name). Bad input raises
``IODataError`` (a ``ValueError``) with a message a person can act on.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import io as sio
from scipy import optimize, signal, stats

from sim_backend.analysis.modal import engine as modal_engine
from sim_backend.analysis.modal.frf import FRFError
from sim_backend.analysis.modal.stabilization import RULE as MODAL_RULE

# --- modes analysis constants ---
R_MAX = 0.99999  # pole radius bound in the fit: keeps the model stable (damping ratio >= ~1e-5)
INITIAL_DAMPING = 0.01  # damping ratio a new mode starts from (lightly damped by assumption)
MIN_EXPLAINED = 0.3  # an added mode must explain >= 30 % of the residual energy it was fitted to
LIGHT_DAMPING = 0.1  # damping ratio below which a mode counts as lightly damped
SMOOTH_OUTPUT = 0.05  # ||diff(y)|| / ||y - mean(y)|| below which the output is a position
BAND_DB = 20.0  # the excited band: where the input spectrum is within 20 dB of its peak
MAX_MODES = 8  # the forward selection stops here at the latest
CANDIDATE_PEAKS = 3  # transfer-function peaks each step of the forward selection tries
MIN_CYCLES = 2.0  # a mode completes at least this many cycles in the record (slower: a drift)
N4SID_MAX_SAMPLES = 4096  # the N4SID comparison's cost and memory grow as N^2 (nfoursid: full SVD)

# --- rigid analysis constants (EMPS benchmark scripts, Janot, Gautier, Brunot 2019) ---
BUTTER_ORDER = 4  # Butterworth order of the position filter (Script_IDIM_LS.m: nfilt = 4)
CUTOFF_FRACTION = 0.2  # cutoff / Nyquist (100 Hz at 1 kHz: freq_fil = 5*20 Hz)
DECIMATION = 10  # decimation of the columns (ndecim = round(0.8*500/40) = 10)
BORDER = 50  # samples dropped at each end against filter and difference edge effects
SIGNIFICANT_T = 5.0  # |t| of a residual correlation, with autocorrelation-corrected N, to assert

FITS = "fit_percent = 100*(1 - ||y - yhat|| / ||y - mean(y)||)"
RELERR = "relative_error_percent = 100*||y - yhat|| / ||y||"


class IODataError(ValueError):
    """Input the analysis cannot use: an unreadable file, a missing signal, too little data."""


# =============================================================================================
# reading


@dataclass(frozen=True)
class Signals:
    """The numeric columns (csv, dat) or variables (mat) of one data file, by name."""

    path: str
    kind: str  # "column" or "variable"
    values: dict[str, np.ndarray]

    def get(self, name: str) -> np.ndarray:
        """The signal ``name`` as a 1-D float array; IODataError if absent or not a vector."""
        value = self.values.get(name)
        if value is None and self.kind == "column" and name.lstrip("-").isdigit():
            names = list(self.values)
            index = int(name)
            if 0 <= index < len(names):
                value = self.values[names[index]]
        if value is None:
            names = sorted(self.values) if self.kind == "variable" else list(self.values)
            have = ", ".join(names[:20]) + (", ..." if len(names) > 20 else "") or "none"
            raise IODataError(f"{self.path}: no {self.kind} {name!r} (it has: {have})")
        value = np.atleast_1d(value)
        if self.kind == "column" and np.isnan(value).any():
            row = int(np.flatnonzero(np.isnan(value))[0])
            raise IODataError(f"{self.path}: column {name!r} is blank at data row {row + 1}")
        if value.ndim > 1:
            raise IODataError(
                f"{self.path}: {self.kind} {name!r} is a "
                f"{'x'.join(map(str, value.shape))} array, not one signal"
            )
        return value

    def scalar(self, text: str) -> float:
        """A number written out, or the name of a scalar variable (like ``gtau``)."""
        try:
            value = float(text)
        except ValueError:
            raw = self.values.get(text)
            if self.kind == "column" and raw is not None and raw.size > 1 and np.isnan(raw[1:]).all():
                raw = raw[:1]  # a value written on the first row only (a sample rate, a gain)
            data = self.get(text) if raw is None or raw.size > 1 else raw
            if data.size != 1:
                raise IODataError(
                    f"{self.path}: {self.kind} {text!r} has {data.size} values, expected one number"
                ) from None
            value = float(data.reshape(-1)[0])
        if not math.isfinite(value):
            raise IODataError(f"{self.path}: {text!r} is not a finite number")
        return value

    def sample_period(self) -> float | None:
        """The median step of a time signal ``t``, ``time`` or ``t_s``, if the file has one."""
        for name in ("t", "time", "t_s"):
            t = self.values.get(name)
            if t is not None and t.ndim == 1 and t.size > 2:
                step = float(np.median(np.diff(t)))
                if step > 0:
                    return step
        return None


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """A header row and numeric rows, as data-acquisition systems export them.

    Blank cells read as NaN (an error only when that column is used, see ``Signals.get``); rows
    may end with a delimiter, and columns blank in the header and in every row are dropped; short
    rows are padded with blanks. A cell that is not a number is a ValueError naming it.
    """
    with open(path, newline="") as f:
        rows = [row for row in csv.reader(f) if any(cell.strip() for cell in row)]
    if not rows:
        raise ValueError("the file is empty")
    header = [name.strip() for name in rows[0]]
    width = max(len(header), *(len(row) for row in rows[1:])) if len(rows) > 1 else len(header)
    table = np.full((len(rows) - 1, width), np.nan)
    for r, row in enumerate(rows[1:]):
        for c, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    table[r, c] = float(cell)
                except ValueError:
                    raise ValueError(f"row {r + 2}, column {c + 1}: {cell!r} is not a number") from None
    header += [""] * (width - len(header))
    keep = [c for c in range(width) if header[c] or not np.isnan(table[:, c]).all()]
    if not table.size or not keep:
        raise ValueError("no data rows")
    names = [header[c] or str(c) for c in keep]
    if len(set(names)) != len(names):
        raise ValueError("the header names a column twice")
    return names, table[:, keep]


def load_signals(path: str | Path) -> Signals:
    """Read a ``.csv`` (header row), ``.mat`` (MATLAB v4-v7.2) or whitespace table file."""
    path = Path(path)
    if not path.is_file():
        raise IODataError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        try:
            raw = sio.loadmat(path, squeeze_me=True)
        except NotImplementedError:
            raise IODataError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
        except Exception as exc:  # scipy raises several kinds for a damaged file
            raise IODataError(f"{path}: not a readable MATLAB file ({exc})") from None
        values = {
            name: np.asarray(v, dtype=float)
            for name, v in raw.items()
            if not name.startswith("__")
            and isinstance(v, np.ndarray | int | float)
            and np.issubdtype(np.asarray(v).dtype, np.number)
        }
        return Signals(str(path), "variable", values)
    try:
        if suffix == ".csv":
            header, table = _read_csv(path)
        else:
            table = np.loadtxt(path, comments=("#", "%"), ndmin=2)
            header = [str(i) for i in range(table.shape[1])]
    except (ValueError, UnicodeDecodeError) as exc:
        raise IODataError(f"{path}: not a numeric table ({exc})") from None
    return Signals(str(path), "column", {name: table[:, i] for i, name in enumerate(header)})


def choose_model(y: np.ndarray) -> tuple[str, str]:
    """``rigid`` for a slowly varying output (a position), else ``modes``; with the reason.

    A position sampled fast changes little from one sample to the next compared with its
    spread; an acceleration or a strain of a vibrating structure does not.
    """
    spread = np.linalg.norm(y - y.mean())
    change = np.linalg.norm(np.diff(y)) / spread if spread > 0 else 0.0
    if change < SMOOTH_OUTPUT:
        return "rigid", (
            f"the output changes by {100 * change:.2g} % of its spread per sample: "
            "a position, so a rigid-body inverse dynamic model"
        )
    return "modes", (
        f"the output changes by {100 * change:.2g} % of its spread per sample: "
        "a vibration, so a model of lightly damped modes"
    )


# =============================================================================================
# shared metrics and statistics


def fit_metrics(y: np.ndarray, yhat: np.ndarray) -> dict[str, float]:
    """Fit % against the mean and relative error % against zero (see FITS, RELERR)."""
    err = np.linalg.norm(y - yhat)
    return {
        "fit_percent": float(100 * (1 - err / np.linalg.norm(y - y.mean()))),
        "relative_error_percent": float(100 * err / np.linalg.norm(y)),
        "samples": int(len(y)),
    }


def _lag1(x: np.ndarray) -> float:
    x = x - x.mean()
    denominator = float(x @ x)
    return float(x[1:] @ x[:-1] / denominator) if denominator > 0 else 0.0


def residual_correlation(
    residual: np.ndarray, candidate: np.ndarray, regressors: np.ndarray
) -> dict[str, float]:
    """Does ``candidate`` explain part of ``residual`` that ``regressors`` could not?

    The partial correlation r of the residual with the candidate (after projecting the candidate
    off the regressors), tested with Student's t, t = r sqrt((n - 2) / (1 - r^2)), on an
    effective sample count n = N (1 - a b) / (1 + a b) for two series with lag-1
    autocorrelations a and b (Bartlett's correction): residuals of filtered data are far from
    white, and a naive N would call noise significant.
    """
    coef, *_ = np.linalg.lstsq(regressors, candidate, rcond=None)
    part = candidate - regressors @ coef
    r = float(np.corrcoef(residual, part)[0, 1]) if np.std(part) > 0 else 0.0
    ab = _lag1(residual) * _lag1(part)
    n_eff = max(3.0, len(residual) * (1 - ab) / (1 + ab))
    t = r * math.sqrt((n_eff - 2) / max(1e-300, 1 - r * r))
    p = float(2 * stats.t.sf(abs(t), n_eff - 2))
    return {"r": r, "effective_samples": n_eff, "t": t, "p_value": p}


# =============================================================================================
# modes


@dataclass(frozen=True)
class ModalEstimate:
    """A resonance: frequency in Hz (cycles/sample when the sample period is 1) and damping."""

    frequency: float
    damping_ratio: float


def mode_of_pole(radius: float, angle: float, ts: float) -> ModalEstimate:
    """Pole z = r e^{i angle} of a sampled system, s = ln(z)/ts: f = |s|/2pi, zeta = -Re s/|s|."""
    s = complex(math.log(radius), angle) / ts
    return ModalEstimate(frequency=abs(s) / (2 * math.pi), damping_ratio=-s.real / abs(s))


def _denominator(poles: np.ndarray) -> np.ndarray:
    """F(q) = prod_k (1 - 2 r_k cos(w_k) q^-1 + r_k^2 q^-2), poles = [r_1, w_1, r_2, w_2, ...]."""
    a = np.array([1.0])
    for r, w in poles.reshape(-1, 2):
        a = np.convolve(a, [1.0, -2 * r * math.cos(w), r * r])
    return a


def _oe_columns(a: np.ndarray, u: np.ndarray, nb: int) -> np.ndarray:
    """Columns whose combination is the OE output: u/F delayed 0..nb-1, and F's free responses.

    The free responses (1/F driven by a unit impulse at sample 0..na-1) span every initial state,
    so the unknown state at the start of the record is estimated with the numerator.
    """
    n = len(u)
    v = signal.lfilter([1.0], a, u)
    columns = [np.concatenate([np.zeros(i), v[: n - i]]) for i in range(nb)]
    impulse = signal.lfilter([1.0], a, np.eye(1, n)[0])
    columns += [np.concatenate([np.zeros(i), impulse[: n - i]]) for i in range(len(a) - 1)]
    return np.column_stack(columns)


@dataclass(frozen=True)
class ModalModel:
    """y(k) = B(q)/F(q) u(k) + free response, F with one second-order section per mode."""

    poles: np.ndarray  # [r_1, w_1, ...]: radius and angle (rad/sample) of each upper pole
    b: np.ndarray  # numerator B(q) = b0 + b1 q^-1 + ... (degree 2m: proper, with feed-through)
    initial: np.ndarray  # free-response weights for the record the model was fitted on

    @property
    def order(self) -> int:
        return len(self.poles)

    def modes(self, ts: float) -> list[ModalEstimate]:
        return sorted(
            (mode_of_pole(r, w, ts) for r, w in self.poles.reshape(-1, 2)),
            key=lambda m: m.frequency,
        )

    def simulate(self, u: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Simulated output (not a prediction: no measured output is used) for input u."""
        a = _denominator(self.poles)
        w = self.initial if initial is None else initial
        kick = np.zeros(len(u))
        kick[: len(w)] = w
        return signal.lfilter(self.b, a, u) + signal.lfilter([1.0], a, kick)

    def initial_for(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Least-squares free-response weights for another record (as MATLAB's compare does)."""
        a = _denominator(self.poles)
        forced = signal.lfilter(self.b, a, u)
        free = _oe_columns(a, u, 0)
        coef, *_ = np.linalg.lstsq(free, y - forced, rcond=None)
        return coef


def fit_modal_model(u: np.ndarray, y: np.ndarray, poles0: np.ndarray) -> ModalModel:
    """Output-error fit: minimize ||y - B/F u - free||^2 over F's poles (radius, angle).

    Variable projection: for given poles the output is linear in B and the initial state, which
    are solved by linear least squares inside the residual, so the nonlinear search
    (scipy.optimize.least_squares, trust-region reflective) is over the poles only, bounded to
    0 < r <= R_MAX (stable) and 0 < w < pi.
    """
    nb = len(poles0) + 1

    def residual(p: np.ndarray) -> np.ndarray:
        x = _oe_columns(_denominator(p), u, nb)
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        return x @ coef - y

    m = len(poles0) // 2
    lower = np.tile([1e-3, 1e-6], m)
    upper = np.tile([R_MAX, math.pi - 1e-6], m)
    p0 = np.clip(poles0, lower, upper)
    sol = optimize.least_squares(residual, p0, bounds=(lower, upper), x_scale="jac")
    order = np.argsort(sol.x[1::2])
    poles = sol.x.reshape(-1, 2)[order].reshape(-1)
    x = _oe_columns(_denominator(poles), u, nb)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return ModalModel(poles=poles, b=coef[:nb], initial=coef[nb:])


def _segment(n: int) -> int:
    return min(256, n // 4)  # Welch segments: 1/256 cycles/sample resolution, >= 4 averages


def transfer_gain(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Empirical transfer function gain |S_uy / S_uu| (Welch), frequency in cycles/sample."""
    f, puu = signal.welch(u, nperseg=_segment(len(u)))
    _, puy = signal.csd(u, y, nperseg=_segment(len(u)))
    return f, np.abs(puy) / np.maximum(puu, 1e-300)


def excited_band(u: np.ndarray) -> tuple[float, float]:
    """Frequencies (cycles/sample) where the input spectrum is within BAND_DB of its peak."""
    f, puu = signal.welch(u, nperseg=_segment(len(u)))
    inside = f[puu >= puu.max() * 10 ** (-BAND_DB / 10)]
    return float(inside.min()), float(inside.max())


@dataclass(frozen=True)
class ModeStep:
    """One step of the forward selection: the model with m modes, and what it explains."""

    model: ModalModel
    rss: float
    explained: float  # share of the previous step's residual energy this step removed


def select_modes(
    u: np.ndarray, y: np.ndarray, band: tuple[float, float], max_modes: int = MAX_MODES
) -> list[ModeStep]:
    """Add modes one at a time while each explains >= MIN_EXPLAINED of the remaining residual.

    Each new mode starts at one of the CANDIDATE_PEAKS highest local peaks (inside the excited
    band, away from the modes already in) of the empirical transfer function from u to the
    current residual, with damping INITIAL_DAMPING; all modes are refitted together, and the
    candidate that leaves the least residual is kept. (The highest Welch peak alone is not enough:
    a segment of 256 samples smears a mode with damping 0.004 below a weaker but broader one, and
    the weaker mode then explains too little: 16 of 800 draws of tests/test_iodata.py's two-mode
    system found no mode.) A kept candidate whose modes leave the band, complete fewer than
    MIN_CYCLES cycles in the record (a drift, not a mode: with three candidates a near-DC one was
    kept in 3 of 300 draws before this bound) or stop being lightly damped ends the search.
    """
    steps: list[ModeStep] = []
    residual = y - y.mean()
    rss_prev = float(residual @ residual)
    poles = np.empty(0)
    for _ in range(max_modes):
        f, gain = transfer_gain(u, residual)
        allowed = (f >= band[0]) & (f <= band[1]) & (f > 0)
        for w in poles[1::2]:
            allowed &= np.abs(f - w / (2 * math.pi)) > 3 * (f[1] - f[0])
        if not allowed.any():
            break
        best: tuple[float, ModalModel, np.ndarray] | None = None
        for w0 in 2 * math.pi * _peak_frequencies(f, gain, allowed, CANDIDATE_PEAKS):
            model = fit_modal_model(u, y, np.concatenate([poles, [math.exp(-INITIAL_DAMPING * w0), w0]]))
            fitted = model.simulate(u)
            rss = float((y - fitted) @ (y - fitted))
            if best is None or rss < best[0]:
                best = (rss, model, fitted)
        assert best is not None
        rss, model, fitted = best
        explained = 1 - rss / rss_prev
        modes = model.modes(1.0)
        if explained < MIN_EXPLAINED or not all(
            max(band[0], MIN_CYCLES / len(u)) <= m.frequency <= band[1] and m.damping_ratio < LIGHT_DAMPING
            for m in modes
        ):
            break
        steps.append(ModeStep(model=model, rss=rss, explained=explained))
        poles, residual, rss_prev = model.poles, y - fitted, rss
    return steps


def _peak_frequencies(f: np.ndarray, gain: np.ndarray, allowed: np.ndarray, count: int) -> np.ndarray:
    """The frequencies of the ``count`` highest local maxima of ``gain`` where ``allowed`` (the
    highest allowed line when no local maximum is allowed), highest first."""
    g = np.where(allowed, gain, -np.inf)
    inner = np.zeros(len(g), dtype=bool)
    inner[1:-1] = (g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:])
    inner[0] = len(g) > 1 and g[0] >= g[1]
    inner[-1] = len(g) > 1 and g[-1] >= g[-2]
    peaks = np.flatnonzero(inner & allowed)
    if peaks.size == 0:
        peaks = np.array([int(np.argmax(g))])
    return f[peaks[np.argsort(-g[peaks], kind="stable")][:count]]


def _modes_json(modes: list[ModalEstimate]) -> list[dict[str, float]]:
    return [{"frequency": m.frequency, "damping_ratio": m.damping_ratio} for m in modes]


def _state_space_simulation(a, b, c, d, u_est, y_est, u_val, y_val, continuous: bool):
    """Simulate (A, B, C, D) with the initial state fitted by least squares (see modes_report)."""

    def responses(u):
        n, nx = len(u), a.shape[0]
        forced, free = np.zeros(n), np.zeros((n, nx))
        x, power = np.zeros(nx), np.eye(nx)
        for k in range(n):
            forced[k] = c[0] @ x + d[0, 0] * u[k]
            free[k] = c[0] @ power
            x = a @ x + b[:, 0] * u[k]
            power = a @ power
        return forced, free

    if continuous:
        u_all = np.concatenate([u_est, u_val])
        forced, free = responses(u_all)
        x0, *_ = np.linalg.lstsq(free[: len(u_est)], y_est - forced[: len(u_est)], rcond=None)
        yhat = forced + free @ x0
        return yhat[: len(u_est)], yhat[len(u_est) :]
    forced, free = responses(u_est)
    x0, *_ = np.linalg.lstsq(free, y_est - forced, rcond=None)
    forced_v, free_v = responses(u_val)
    xv, *_ = np.linalg.lstsq(free_v, y_val - forced_v, rcond=None)
    return forced + free @ x0, forced_v + free_v @ xv


def n4sid_comparison(
    u_est,
    y_est,
    u_val,
    y_val,
    orders: list[int],
    ts: float,
    band: tuple[float, float],
    continuous: bool,
) -> list[dict] | dict:
    """Validation fit of N4SID models (package nfoursid) of the given orders, same protocol.

    The block-row count is twice the order. Unstable models are reported as such, not scored.
    """
    try:
        import pandas as pd
        from nfoursid.nfoursid import NFourSID
    except ImportError as exc:
        return {"unavailable": f"nfoursid is not installed ({exc.name}; the sysid extra)"}
    frame = pd.DataFrame({"u": u_est, "y": y_est})
    results = []
    for order in orders:
        rows = 2 * order
        try:
            n4 = NFourSID(frame, output_columns=["y"], input_columns=["u"], num_block_rows=rows)
            n4.subspace_identification()
            ss, _ = n4.system_identification(rank=order)
            eig = np.linalg.eigvals(ss.a)
        except (np.linalg.LinAlgError, ValueError) as exc:
            results.append({"order": order, "num_block_rows": rows, "stable": False, "error": str(exc)})
            continue
        entry: dict = {
            "order": order,
            "num_block_rows": rows,
            "max_pole_radius": float(np.abs(eig).max()),
        }
        if np.abs(eig).max() >= 1:
            entry["stable"] = False
            results.append(entry)
            continue
        yhat_e, yhat_v = _state_space_simulation(
            ss.a, ss.b, ss.c, ss.d, u_est, y_est, u_val, y_val, continuous
        )
        upper = [e for e in eig if e.imag > 0]
        modes = sorted(
            (mode_of_pole(abs(e), float(np.angle(e)), ts) for e in upper), key=lambda m: m.frequency
        )
        entry.update(
            stable=True,
            fit={
                "estimation": fit_metrics(y_est, yhat_e),
                "validation": fit_metrics(y_val, yhat_v),
            },
            modes=_modes_json(
                [
                    m
                    for m in modes
                    if m.damping_ratio < LIGHT_DAMPING and band[0] <= m.frequency * ts <= band[1]
                ]
            ),
        )
        results.append(entry)
    return results


def modal_analysis(
    u: np.ndarray,
    y: np.ndarray,
    ts: float,
    band: tuple[float, float] | None = None,
    period: int | None = None,
    nperseg: int | None = None,
    max_order: int = modal_engine.MAX_ORDER,
) -> modal_engine.ModalAnalysis:
    """FRFs of every output, LSCF and ERA order sweeps and the physical modes (``modal``).

    ``band`` in Hz (cycles/sample when ts = 1); ``period`` in samples (None: detected when the
    input repeats at least twice, else Welch with ``nperseg``).
    """
    y = np.atleast_2d(y)
    if band is not None and not 0 <= band[0] < band[1] <= 0.5 / ts:
        raise IODataError(f"band {band[0]:g}-{band[1]:g} must lie within 0-{0.5 / ts:g} (Nyquist)")
    if period is not None and not 8 <= period <= len(u):
        raise IODataError(f"period {period} must be between 8 and the {len(u)} samples")
    if max_order < 4:
        raise IODataError(f"the highest model order {max_order} must be >= 4")
    try:
        return modal_engine.analyse(u, y, ts, band=band, period=period, nperseg=nperseg, max_order=max_order)
    except (FRFError, ValueError, np.linalg.LinAlgError) as exc:
        raise IODataError(f"modal analysis: {exc}") from None


def modal_json(analysis: modal_engine.ModalAnalysis, ts: float) -> dict:
    """The modal analysis for the JSON report: modes sorted by frequency, with how they were got."""
    part = analysis.band_frf

    def sweep(s: modal_engine.Sweep) -> dict:
        return {
            "modes": [m.as_json() for m in s.modes],
            "orders": sorted({p.order for p in s.poles}),
            "frf_relative_error": s.fit_error,
        }

    return {
        "frf": {
            "method": analysis.frf.method,
            "estimator": "H1 = S_uy/S_uu (H2 = S_yy/S_yu and coherence also estimated)",
            "outputs": analysis.frf.outputs,
            "averages": analysis.frf.averages,
            "lines_in_band": int(len(part.frequency)),
            "mean_coherence_in_band": float(np.mean(part.coherence)),
        },
        "band": list(analysis.band),
        "modes": [m.as_json() for m in analysis.modes],
        "frf_relative_error": analysis.fit_error,
        "lscf": sweep(analysis.lscf),
        "era": sweep(analysis.era),
        "method": (
            "LSCF (common denominator, by sub-bands 3:1) and ERA (impulse response of H1) swept "
            f"over model order; {MODAL_RULE}; LSCF's modes kept, ERA's added outside their reach; "
            "ERA's additions refined by nonlinear least squares on a periodic H1 (all modes "
            "refined on the time records for a Welch H1), then tested again; on a periodic H1 "
            "missed modes added from the frequency-stable reserve while significant, then every "
            "mode refined together on H1 weighted by its variance and tested again; frequency_std: "
            "scatter over the stable orders and, where refined, the refinement's standard "
            "error, root-sum-squared"
        ),
    }


def modes_report(
    u_est: np.ndarray,
    y_est: np.ndarray,
    u_val: np.ndarray,
    y_val: np.ndarray,
    ts: float,
    continuous: bool,
    modal: modal_engine.ModalAnalysis | None = None,
) -> dict:
    """Fit lightly damped modes on the estimation record and score them on the validation one.

    ``continuous`` says the validation record directly follows the estimation record (the two
    halves of one file): then the model is simulated across both from the initial state fitted on
    the estimation record, and scored on the validation part only. Otherwise the validation
    record's initial state is fitted on it (as MATLAB's compare does). Either way the output is a
    simulation from the input, not a one-step prediction. Input and output of both records are
    taken relative to the estimation record's means (the OE model has no constant term).
    """
    u_mean, y_mean = float(np.mean(u_est)), float(np.mean(y_est))
    u_est, u_val = u_est - u_mean, u_val - u_mean
    y_est, y_val = y_est - y_mean, y_val - y_mean
    band = excited_band(u_est)
    many = modal is not None and len(modal.modes) > MAX_MODES
    steps = [] if many else select_modes(u_est, y_est, band)
    unit = "cycles/sample" if ts == 1 else "Hz"
    if not steps:
        if modal is None or not modal.modes:
            raise IODataError(
                f"no lightly damped mode found in the excited band {band[0] / ts:.4g}-{band[1] / ts:.4g}"
            )
        # many modes: the one-at-a-time output-error search stops at once, the sweep does not
        return {
            "model": "modes",
            "frequency_unit": unit,
            "excited_band": [band[0] / ts, band[1] / ts],
            "findings": [],
            "modes": [m.as_json() for m in modal.modes],
            "modal": modal_json(modal, ts),
            "output_error": (
                f"not run: the modal analysis found more than the {MAX_MODES} modes it handles"
                if many
                else "the one-mode-at-a-time output-error search found no mode that explains 30 % "
                "of the output alone (typical of many modes of similar strength)"
            ),
            "method": "modal analysis (see modal.method)",
        }

    def scored(model: ModalModel) -> dict:
        if continuous:
            yhat = model.simulate(np.concatenate([u_est, u_val]))
            yhat_e, yhat_v = yhat[: len(u_est)], yhat[len(u_est) :]
        else:
            yhat_e = model.simulate(u_est)
            yhat_v = model.simulate(u_val, model.initial_for(u_val, y_val))
        return {"estimation": fit_metrics(y_est, yhat_e), "validation": fit_metrics(y_val, yhat_v)}

    fits = [scored(step.model) for step in steps]
    findings = []
    for before, step in zip(steps, steps[1:], strict=False):
        old = before.model.modes(ts)
        new = max(step.model.modes(ts), key=lambda m: min(abs(m.frequency - o.frequency) for o in old))
        findings.append(
            {
                "effect": "extra_mode",
                "confidence": round(step.explained, 4),
                "params": {"frequency": new.frequency, "damping_ratio": new.damping_ratio},
                "evidence": (
                    f"a mode at {new.frequency:.4g} {unit} (damping ratio "
                    f"{new.damping_ratio:.3g}) explains {100 * step.explained:.1f} % of the "
                    f"residual energy the {before.model.order // 2}-mode model left on the "
                    "estimation data"
                ),
            }
        )
    findings.sort(key=lambda item: -float(item["confidence"]))  # type: ignore[arg-type]
    final = steps[-1].model
    modes = [m for m in final.modes(ts) if m.damping_ratio < LIGHT_DAMPING]
    orders = [final.order, 2 * final.order, 3 * final.order]
    return {
        "model": "modes",
        "frequency_unit": unit,
        "excited_band": [band[0] / ts, band[1] / ts],
        "baseline": {
            "modes": _modes_json(steps[0].model.modes(ts)),
            "order": steps[0].model.order,
            "fit": fits[0],
        },
        "findings": findings,
        "extended": {
            "effects": [f["effect"] for f in findings],
            "modes": _modes_json(modes),
            "order": final.order,
            "fit": fits[-1],
        },
        "fit": fits[-1],
        "modes": _modes_json(modes),
        "gain": {
            "metric": "validation fit_percent (higher is better)",
            "baseline": fits[0]["validation"]["fit_percent"],
            "extended": fits[-1]["validation"]["fit_percent"],
        },
        "n4sid": (
            n4sid_comparison(u_est, y_est, u_val, y_val, orders, ts, band, continuous)
            if len(u_est) <= N4SID_MAX_SAMPLES
            else {
                "unavailable": f"skipped: {len(u_est)} samples (nfoursid's SVD is N x N; at most "
                f"{N4SID_MAX_SAMPLES})"
            }
        ),
        **(
            {"modes": [m.as_json() for m in modal.modes], "modal": modal_json(modal, ts)}
            if modal is not None
            else {}
        ),
        "method": (
            f"output-error fit (variable projection, scipy least_squares) of modes added "
            f"one by one while each explains >= {100 * MIN_EXPLAINED:.0f} % of the "
            f"remaining residual; {FITS}"
        ),
    }


# =============================================================================================
# rigid axis


@dataclass(frozen=True)
class DifferentiationFilter:
    """Zero-phase band-limited differentiation and decimation of the IDIM-LS practice."""

    cutoff_hz: float
    order: int = BUTTER_ORDER
    decimation: int = DECIMATION
    border: int = BORDER

    def describe(self, ts: float) -> str:
        return (
            f"q filtered by an order-{self.order} Butterworth low-pass at "
            f"{self.cutoff_hz:.4g} Hz, forward-backward (filtfilt); q' and q'' by central "
            f"differences; {self.border} samples dropped at each end; columns and force "
            f"decimated by {self.decimation} (Chebyshev I anti-alias filter, zero phase) to "
            f"{1 / (ts * self.decimation):.4g} Hz"
        )


def observations(
    force: np.ndarray, q: np.ndarray, ts: float, filt: DifferentiationFilter
) -> dict[str, np.ndarray]:
    """Decimated force and the candidate regressors q'', q', sign(q'), 1, |q'| of one record."""
    nyquist = 0.5 / ts
    if not 0 < filt.cutoff_hz < nyquist:
        raise IODataError(f"filter cutoff {filt.cutoff_hz} Hz must lie in (0, {nyquist:g}) Hz")
    if len(q) < 2 * filt.border + 40 * filt.decimation:
        raise IODataError(f"{len(q)} samples are too few for a rigid-body fit")
    b, a = signal.butter(filt.order, filt.cutoff_hz / nyquist)
    q_f = signal.filtfilt(b, a, q)
    dq = np.gradient(q_f, ts)
    ddq = np.gradient(dq, ts)
    keep = slice(filt.border, len(q) - filt.border)
    raw = {
        "force": force,
        "ddq": ddq,
        "dq": dq,
        "sign": np.sign(dq),
        "one": np.ones_like(q),
        "abs_dq": np.abs(dq),
    }
    return {name: signal.decimate(value[keep], filt.decimation) for name, value in raw.items()}


RIGID_TERMS = {"ddq": "M", "dq": "Fv", "sign": "Fc", "one": "offset", "abs_dq": "dFv"}
BASELINE = ("ddq", "dq", "one")
COULOMB = ("ddq", "dq", "sign", "one")
ASYMMETRIC = ("ddq", "dq", "sign", "one", "abs_dq")


@dataclass(frozen=True)
class LinearFit:
    """force = X theta by least squares, with the IDIM-LS standard errors."""

    terms: tuple[str, ...]
    theta: np.ndarray
    std_error: np.ndarray

    def predict(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return _matrix(obs, self.terms) @ self.theta

    def params(self) -> dict[str, float]:
        """Named parameters; the asymmetric form as Fv+/Fv-, Fc+/Fc- (see asymmetric_params)."""
        named = {RIGID_TERMS[t]: float(v) for t, v in zip(self.terms, self.theta, strict=True)}
        return asymmetric_params(named) if "dFv" in named else named


def asymmetric_params(p: dict[str, float]) -> dict[str, float]:
    """M q'' + Fv q' + Fc sign + offset + dFv |q'| as the two friction laws per direction.

    For q' > 0: (Fv + dFv) q' + (Fc + offset); for q' < 0: (Fv - dFv) q' - (Fc - offset). The
    offset cannot be told from a Coulomb asymmetry while the axis moves: it is the half
    difference (Fc+ - Fc-)/2.
    """
    return {
        "M": p["M"],
        "Fv+": p["Fv"] + p["dFv"],
        "Fv-": p["Fv"] - p["dFv"],
        "Fc+": p["Fc"] + p["offset"],
        "Fc-": p["Fc"] - p["offset"],
    }


def fit_linear(obs: dict[str, np.ndarray], terms: tuple[str, ...]) -> LinearFit:
    """Ordinary least squares; sigma(theta) = std(e) sqrt(diag((X'X)^-1)) as in IDIM-LS."""
    x = _matrix(obs, terms)
    theta, *_ = np.linalg.lstsq(x, obs["force"], rcond=None)
    e = obs["force"] - x @ theta
    se = np.std(e) * np.sqrt(np.diag(np.linalg.inv(x.T @ x)))
    return LinearFit(terms=terms, theta=theta, std_error=se)


def _named_errors(fit: LinearFit) -> dict[str, float]:
    return {RIGID_TERMS[t]: float(s) for t, s in zip(fit.terms, fit.std_error, strict=True)}


def external_force_check(obs: dict[str, np.ndarray], prediction: np.ndarray, known: np.ndarray) -> dict:
    """Is a recorded extra force already part of the measured drive force, or on top of it?

    If ``known`` acts on the axis besides the drive, the drive force is the model minus it and
    the residual (drive - model) regresses on it with coefficient -1; if the drive signal
    already contains it, the coefficient is 0. The closer hypothesis is taken.
    """
    e = obs["force"] - prediction
    energy = float(known @ known)
    k = float(known @ e / energy) if energy > 0 else 0.0
    on_axis = abs(k + 1) < abs(k)
    return {
        "coefficient": k,
        "on_axis": on_axis,
        "applied": (
            "subtracted from the model (acts on the axis)"
            if on_axis
            else "not subtracted (already in the drive force)"
        ),
        "relative_error_percent_on_axis": fit_metrics(obs["force"], prediction - known)[
            "relative_error_percent"
        ],
        "relative_error_percent_in_drive": fit_metrics(obs["force"], prediction)["relative_error_percent"],
        "evidence": (
            f"the validation residual drive force - model regresses on it with coefficient "
            f"{k:.3f} (-1 if it acted on the axis besides the drive, 0 if the drive signal "
            "already holds it)"
        ),
    }


def rigid_report(
    force_est: np.ndarray,
    q_est: np.ndarray,
    force_val: np.ndarray,
    q_val: np.ndarray,
    ts: float,
    filt: DifferentiationFilter,
    external_val: np.ndarray | None = None,
) -> dict:
    """IDIM-LS baseline, residual diagnosis, extended models, and their fits on both records.

    The baseline force = M q'' + Fv q' + offset is fitted on the estimation record; Coulomb
    friction is asserted when its residual correlates with sign(q') (``residual_correlation``,
    |t| >= SIGNIFICANT_T, and Fc > 0: friction opposes motion), then asymmetric friction when the
    Coulomb model's residual correlates with |q'|. ``external_val``: a known force (N) recorded
    with the validation record (EMPS: pulses_N); how it enters the validation is decided once, by
    ``external_force_check`` on the final model, and reported.
    """
    est = observations(force_est, q_est, ts, filt)
    val = observations(force_val, q_val, ts, filt)

    models = {"baseline": fit_linear(est, BASELINE)}
    coulomb = fit_linear(est, COULOMB)
    coulomb_test = residual_correlation(
        _residual(est, models["baseline"]), est["sign"], _matrix(est, BASELINE)
    )
    if abs(coulomb_test["t"]) >= SIGNIFICANT_T and coulomb.params()["Fc"] > 0:
        models["coulomb"] = coulomb
    current = list(models.values())[-1]
    asym_test = residual_correlation(_residual(est, current), est["abs_dq"], _matrix(est, current.terms))
    if "coulomb" in models and abs(asym_test["t"]) >= SIGNIFICANT_T:
        models["asymmetric"] = fit_linear(est, ASYMMETRIC)
    final = list(models)[-1]

    check = None
    known: np.ndarray | float = 0.0
    if external_val is not None:
        known_val = observations(external_val, q_val, ts, filt)["force"]
        check = external_force_check(val, models[final].predict(val), known_val)
        known = known_val if check["on_axis"] else 0.0
    fits = {
        name: {
            "estimation": fit_metrics(est["force"], model.predict(est)),
            "validation": fit_metrics(val["force"], model.predict(val) - known),
        }
        for name, model in models.items()
    }

    def error(name: str) -> float:
        return fits[name]["estimation"]["relative_error_percent"]

    findings = []
    if "coulomb" in models:
        fc = coulomb.params()["Fc"]
        findings.append(
            {
                "effect": "coulomb_friction",
                "confidence": 1 - coulomb_test["p_value"],
                "params": {"Fc": fc, "Fc_std_error": _named_errors(coulomb)["Fc"]},
                "statistic": coulomb_test,
                "evidence": (
                    f"the linear model's force residual correlates with sign(q') "
                    f"({_stat_text(coulomb_test)}); Fc sign(q') with Fc = {fc:.2f} N cuts "
                    f"the estimation relative error from {error('baseline'):.2f} % to "
                    f"{error('coulomb'):.2f} %"
                ),
            }
        )
    if "asymmetric" in models:
        p = models["asymmetric"].params()
        findings.append(
            {
                "effect": "asymmetric_friction",
                "confidence": 1 - asym_test["p_value"],
                "params": p,
                "statistic": asym_test,
                "evidence": (
                    f"the Coulomb model's residual correlates with |q'| "
                    f"({_stat_text(asym_test)}): viscous friction Fv+ = {p['Fv+']:.1f} vs "
                    f"Fv- = {p['Fv-']:.1f} N s/m, Coulomb Fc+ = {p['Fc+']:.2f} vs "
                    f"Fc- = {p['Fc-']:.2f} N; estimation relative error "
                    f"{error('coulomb'):.2f} % -> {error('asymmetric'):.2f} %"
                ),
            }
        )
    findings.sort(key=lambda item: -float(item["confidence"]))  # type: ignore[arg-type]

    extended_name = "coulomb" if "coulomb" in models else "baseline"
    extended: dict = {
        "effects": [f["effect"] for f in findings],
        "params": models[extended_name].params(),
        "std_error": _named_errors(models[extended_name]),
        "fit": fits[extended_name],
    }
    if "asymmetric" in models:
        extended["asymmetric"] = {
            "params": models["asymmetric"].params(),
            "fit": fits["asymmetric"],
        }
    report = {
        "model": "rigid",
        "baseline": {
            "params": models["baseline"].params(),
            "std_error": _named_errors(models["baseline"]),
            "fit": fits["baseline"],
        },
        "findings": findings,
        "extended": extended,
        "fit": {"model": final, **fits[final]},
        "gain": {
            "metric": "validation relative_error_percent of the force (lower is better)",
            **{name: fit["validation"]["relative_error_percent"] for name, fit in fits.items()},
        },
        "tests": {"coulomb_friction": coulomb_test, "asymmetric_friction": asym_test},
        "method": (
            f"IDIM-LS: force = M q'' + Fv q' [+ Fc sign(q')] + offset by least squares; "
            f"{filt.describe(ts)}; {RELERR}; {FITS}; a residual effect is asserted when "
            f"|t| >= {SIGNIFICANT_T:g}"
        ),
    }
    if check is not None:
        report["external_force"] = check
    return report


def _matrix(obs: dict[str, np.ndarray], terms: tuple[str, ...]) -> np.ndarray:
    return np.column_stack([obs[t] for t in terms])


def _residual(obs: dict[str, np.ndarray], fit: LinearFit) -> np.ndarray:
    return obs["force"] - fit.predict(obs)


def _stat_text(test: dict[str, float]) -> str:
    return (
        f"r = {test['r']:.3f}, t = {test['t']:.1f} on {test['effective_samples']:.0f} "
        f"effective samples, p = {test['p_value']:.1e}"
    )
