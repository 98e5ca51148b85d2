"""Measurement sets in the ``scara-measurement/1`` format: read, validate and write.

A set is a folder of ``meta.json``, ``runs.csv`` and ``samples.csv``; the format is specified in
``docs/measurement-format.md``. ``read_set`` rejects a set that breaks a rule of the format with a
``MeasurementError`` naming the file, the row (1-based line number, header = line 1) and the rule,
so a bad recording stops a fit before it starts instead of skewing it. ``write_set`` writes floats
at repr precision, so ``read_set(write_set(mset))`` gives back the same numbers bit for bit.
"""

from __future__ import annotations

import array
import csv
import io
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from sim_backend.physics.arm import ArmGeometry, mass_matrix

FORMAT = "scara-measurement/1"
META_FILE = "meta.json"
RUNS_FILE = "runs.csv"
SAMPLES_FILE = "samples.csv"

RUN_COLUMNS = ("run", "stop_counts", "phi_rad")
SAMPLE_COLUMNS = ("run", "t_s", "theta2_rad", "theta_ee_rad")
SPACING_TOLERANCE = 0.01  # spec: samples spaced by sample_period_s within 1 %

RULE_FILES = f"a set holds {META_FILE}, {RUNS_FILE} and {SAMPLES_FILE}"
RULE_JSON = "meta.json is one JSON object"
RULE_FORMAT = f"format is {FORMAT!r}"
RULE_PERIOD = "sample_period_s > 0"
RULE_NUMBER = "values are finite numbers"
RULE_COLUMNS = "one cell per header column, each column named once"
RULE_FINITE = "no empty cell, NaN or Inf in a required column"
RULE_UNIQUE = "run unique in runs.csv"
RULE_INCREASING = "t_s strictly increasing"
RULE_SPACING = "t_s spaced by sample_period_s within 1 %"
RULE_MATCH = "runs.csv and samples.csv list the same runs"
RULE_OPTIONAL = "values are finite numbers (an optional column may leave a cell empty, not NaN or Inf)"
RULE_SIZE = "a set file is at most its stated size (docs/errors.md)"
RULE_MASS_MATRIX = "M(phi) of Eq. (5) positive definite at every run's phi"

MAX_MASS_KG = 100.0  # a wafer-handling arm link: a heavier one is a unit error (g for kg ...)
MAX_LENGTH_M = 2.0
MAX_INERTIA_KGM2 = MAX_MASS_KG * MAX_LENGTH_M**2  # the most a body within those limits can have
#: Largest file read (bytes): meta.json, runs.csv and samples.csv.  samples.csv is parsed straight
#: from the file (never held as text); its table takes 8 bytes a cell, about 0.4 x the file's size,
#: and reading a set peaks below 2 x the size of samples.csv (tests/test_hardening.py).  256 MiB is
#: 1.3 million rows of the recorder's 9 columns: 22 minutes of 1 kHz samples.
MAX_FILE_BYTES = {"meta.json": 1 << 20, "runs.csv": 64 << 20, "samples.csv": 256 << 20}


class MeasurementError(ValueError):
    """A set that breaks a rule of the format: says which file, which row (or None) and the rule."""

    def __init__(self, file: str | Path, row: int | None, message: str, rule: str) -> None:
        self.file = str(file)
        self.row = row
        self.message = message
        self.rule = rule
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.file if self.row is None else f"{self.file} row {self.row}"
        return f"{where}: {self.message} (rule: {self.rule})"


#: The meta.json ``geometry``: Table 1 of the paper in SI, the simulator's own ``ArmGeometry``.
Geometry = ArmGeometry


GEOMETRY_KEYS = tuple(f.name for f in fields(Geometry))  # the meta.json geometry keys
RULE_GEOMETRY = "geometry holds " + ", ".join(GEOMETRY_KEYS) + " and nothing else"


@dataclass
class Run:
    """One recorded move: its destination and the vibration sampled after (and maybe during) it."""

    run: int
    stop_counts: int
    phi_rad: float
    t_s: np.ndarray
    theta2_rad: np.ndarray
    theta_ee_rad: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    run_columns: dict[str, str] = field(default_factory=dict)


@dataclass
class MeasurementSet:
    """A folder of recorded runs with the machine's geometry (see docs/measurement-format.md)."""

    sample_period_s: float
    geometry: Geometry
    runs: list[Run]
    laser_radius_m: float | None = None
    counts_per_inch: float | None = None
    tooth_spans_counts: dict[str, float] = field(default_factory=dict)
    description: str = ""
    meta_extra: dict = field(default_factory=dict)
    #: optional sample columns with an empty cell, and the first samples.csv line holding one
    empty_cells: dict[str, int] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# reading


def read_set(path: str | Path) -> MeasurementSet:
    """Read and validate the measurement set in folder ``path``; raise MeasurementError if bad."""
    folder = Path(path)
    meta = _read_meta(folder / META_FILE)
    runs_path = folder / RUNS_FILE
    runs, run_lines = _read_runs(runs_path)
    _check_mass_matrix(folder / META_FILE, runs_path, meta["geometry"], runs, run_lines)
    samples_path = folder / SAMPLES_FILE
    header, data, lines, gaps = _read_samples_table(samples_path)
    _attach_samples(samples_path, runs_path, header, data, lines, runs, run_lines, meta["sample_period_s"])
    return MeasurementSet(runs=runs, empty_cells=gaps, **meta)


def _check_size(path: Path) -> None:
    limit = MAX_FILE_BYTES.get(path.name)
    try:
        size = path.stat().st_size
    except OSError:
        return  # reported by the read that follows
    if limit is not None and size > limit:
        raise MeasurementError(
            path,
            None,
            f"{size} bytes is more than the {limit >> 20} MiB a set's {path.name} may hold",
            RULE_SIZE,
        )


def _read_text(path: Path) -> str:
    _check_size(path)
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MeasurementError(path, None, "file not found", RULE_FILES) from None
    except IsADirectoryError:
        raise MeasurementError(path, None, "is a folder, not a file", RULE_FILES) from None
    except UnicodeDecodeError as exc:
        raise MeasurementError(path, None, f"not UTF-8 text ({exc.reason})", RULE_FILES) from None


def _meta_number(
    path: Path,
    where: dict,
    key: str,
    *,
    required: bool,
    positive: bool,
    rule: str = RULE_NUMBER,
    prefix: str = "",
) -> float | None:
    name = prefix + key
    if where.get(key) is None:
        if required:
            raise MeasurementError(path, None, f"missing key {name!r}", f"{name} is required")
        return None
    value = where[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise MeasurementError(path, None, f"{name} = {value!r} is not a finite number", RULE_NUMBER)
    if positive and value <= 0:
        raise MeasurementError(path, None, f"{name} = {value!r} is not > 0", rule)
    return float(value)


def _read_meta(path: Path) -> dict:
    text = _read_text(path)
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MeasurementError(
            path, exc.lineno, f"bad JSON: {exc.msg} (column {exc.colno})", RULE_JSON
        ) from None
    if not isinstance(meta, dict):
        raise MeasurementError(path, None, f"top level is a {type(meta).__name__}", RULE_JSON)
    for key in ("format", "sample_period_s", "geometry"):
        if key not in meta:
            raise MeasurementError(path, None, f"missing key {key!r}", f"{key} is required")
    if meta["format"] != FORMAT:
        raise MeasurementError(path, None, f"unknown format {meta['format']!r}", RULE_FORMAT)
    period = _meta_number(path, meta, "sample_period_s", required=True, positive=True, rule=RULE_PERIOD)

    geometry = meta["geometry"]
    if not isinstance(geometry, dict):
        raise MeasurementError(path, None, "geometry is not an object", RULE_GEOMETRY)
    unknown = sorted(set(geometry) - set(GEOMETRY_KEYS))
    if unknown:
        raise MeasurementError(path, None, f"unknown geometry key {unknown[0]!r}", RULE_GEOMETRY)
    values = {
        key: _meta_number(path, geometry, key, required=True, positive=False, prefix="geometry.")
        for key in GEOMETRY_KEYS
    }
    _check_geometry(path, values)

    spans = meta.get("tooth_spans_counts") or {}
    if not isinstance(spans, dict):
        raise MeasurementError(path, None, "tooth_spans_counts is not an object", RULE_NUMBER)
    description = meta.get("description", "")
    if not isinstance(description, str):
        raise MeasurementError(path, None, "description is not text", "description is text")
    known = {
        "format",
        "sample_period_s",
        "geometry",
        "laser_radius_m",
        "counts_per_inch",
        "tooth_spans_counts",
        "description",
    }
    return {
        "sample_period_s": period,
        "geometry": Geometry(**values),  # type: ignore[arg-type]  # every value checked above
        "laser_radius_m": _meta_number(
            path, meta, "laser_radius_m", required=False, positive=True, rule="laser_radius_m > 0"
        ),
        "counts_per_inch": _meta_number(
            path, meta, "counts_per_inch", required=False, positive=True, rule="counts_per_inch > 0"
        ),
        "tooth_spans_counts": {
            str(name): _meta_number(
                path,
                spans,
                name,
                required=True,
                positive=True,
                rule="tooth spans > 0",
                prefix="tooth_spans_counts.",
            )
            for name in spans
        },
        "description": description,
        "meta_extra": {key: value for key, value in meta.items() if key not in known},
    }


def _geometry_limit(key: str) -> tuple[str, float]:
    if key.startswith("m"):
        return "mass", MAX_MASS_KG
    if key.startswith("l"):
        return "length", MAX_LENGTH_M
    return "inertia", MAX_INERTIA_KGM2


def _article(word: str) -> str:
    return "an" if word[0] in "aeiou" else "a"


def _check_geometry(path: Path, values: dict) -> None:
    """Masses, lengths and inertias positive; masses at most 100 kg, lengths at most 2 m."""
    for key in GEOMETRY_KEYS:
        kind, limit = _geometry_limit(key)
        value = values[key]
        unit = {"mass": "kg", "length": "m", "inertia": "kg m^2"}[kind]
        if value <= 0:
            raise MeasurementError(
                path, None, f"geometry.{key} = {value!r} {unit} is not > 0", f"{_article(kind)} {kind} is > 0"
            )
        if value > limit:
            raise MeasurementError(
                path,
                None,
                f"geometry.{key} = {value!r} {unit} is not plausible",
                f"{_article(kind)} {kind} is at most {limit:g} {unit}",
            )


def _check_mass_matrix(meta_path: Path, runs_path: Path, geometry: Geometry, runs, lines) -> None:
    """M(phi) positive definite at every run's phi (and at the extremes of cos phi in between)."""
    if not runs:
        return
    phis = [r.phi_rad for r in runs]
    lo, hi = min(phis), max(phis)
    first = math.ceil(lo / math.pi)  # cos phi is +-1 at the first two multiples of pi in the range
    between = [k * math.pi for k in (first, first + 1) if k * math.pi <= hi]
    for run, phi in [(r, r.phi_rad) for r in runs] + [(None, p) for p in between]:
        m = mass_matrix(geometry, phi)
        if not (m[0, 0] > 0 and m[0, 0] * m[1, 1] - m[0, 1] ** 2 > 0):
            where = f" (run {run.run})" if run is not None else " (between the runs' phi)"
            raise MeasurementError(
                meta_path if run is None else runs_path,
                None if run is None else lines[run.run],
                f"M(phi) of the geometry in {META_FILE} is not positive definite at phi = {phi!r} rad{where}",
                RULE_MASS_MATRIX,
            )


def _header(path: Path, cells: list[str] | None, required: tuple[str, ...]) -> list[str]:
    names = [cell.strip() for cell in cells or []]
    seen = set()
    for name in names:
        if name in seen:
            raise MeasurementError(path, 1, f"column {name!r} named twice", RULE_COLUMNS)
        seen.add(name)
    for name in required:
        if name not in seen:
            raise MeasurementError(
                path, 1, f"missing column {name!r}", "required columns " + ", ".join(required)
            )
    return names


def _number(text: str) -> float:
    """``float(text)`` for a CSV cell, without Python's literal extensions: ``1_000`` is not the
    number 1000 in a recording (a damaged cell would otherwise read as a different number)."""
    if "_" in text:
        raise ValueError(text)
    return float(text)


def _parse_int(text: str) -> int | None:
    if "_" in text:
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return None
    return int(value) if value.is_integer() else None  # "3.0" from a spreadsheet is still 3


def _read_runs(path: Path) -> tuple[list[Run], dict[int, int]]:
    """Parse runs.csv into Runs (samples still empty) and each run's line number."""
    reader = csv.reader(io.StringIO(_read_text(path), newline=""))
    header = _header(path, next(reader, None), RUN_COLUMNS)
    other = [name for name in header if name not in RUN_COLUMNS]
    runs: list[Run] = []
    lines: dict[int, int] = {}
    empty = np.empty(0)
    for cells in reader:
        line = reader.line_num
        if not cells:
            continue
        if len(cells) != len(header):
            raise MeasurementError(path, line, f"{len(cells)} cells, header has {len(header)}", RULE_COLUMNS)
        row = dict(zip(header, (cell.strip() for cell in cells), strict=True))
        for name in RUN_COLUMNS:
            if row[name] == "":
                raise MeasurementError(path, line, f"empty cell in column {name!r}", RULE_FINITE)
        ints: dict[str, int] = {}
        for name in ("run", "stop_counts"):
            value = _parse_int(row[name])
            if value is None:
                raise MeasurementError(
                    path, line, f"{name} {row[name]!r} is not an integer", f"{name} is an integer"
                )
            ints[name] = value
        try:
            phi = _number(row["phi_rad"])
        except ValueError:
            raise MeasurementError(
                path, line, f"phi_rad {row['phi_rad']!r} is not a number", RULE_NUMBER
            ) from None
        if not math.isfinite(phi):
            raise MeasurementError(path, line, f"phi_rad is {row['phi_rad']}", RULE_FINITE)
        if ints["run"] in lines:
            raise MeasurementError(
                path, line, f"run {ints['run']} already on row {lines[ints['run']]}", RULE_UNIQUE
            )
        lines[ints["run"]] = line
        runs.append(
            Run(
                run=ints["run"],
                stop_counts=ints["stop_counts"],
                phi_rad=phi,
                t_s=empty,
                theta2_rad=empty,
                theta_ee_rad=empty,
                run_columns={name: row[name] for name in other},
            )
        )
    return runs, lines


def _count_lines(path: Path) -> int:
    """Lines of a file (a last line without its newline counts), read in 1 MiB chunks."""
    try:
        with open(path, "rb") as fb:
            count, last = 0, b""
            for chunk in iter(lambda: fb.read(1 << 20), b""):
                count += chunk.count(b"\n")
                last = chunk[-1:]
    except FileNotFoundError:
        raise MeasurementError(path, None, "file not found", RULE_FILES) from None
    except IsADirectoryError:
        raise MeasurementError(path, None, "is a folder, not a file", RULE_FILES) from None
    return count + (1 if last not in (b"", b"\n") else 0)


def _read_samples_table(path: Path) -> tuple[list[str], np.ndarray, np.ndarray, dict[str, int]]:
    """samples.csv as (header, values[rows, columns], line number of each row, first line of an
    empty cell in each optional column that has one).

    The file is parsed from disk, never held as text (memory: the table, 8 bytes a cell). The fast
    path hands the body to numpy's C parser; only when it fails, finds a value that is not finite,
    or when blank lines would make its row count disagree with the file's line count, are the rows
    scanned one by one to find the offending line.
    """
    _check_size(path)
    n_lines = _count_lines(path) - 1
    try:
        with open(path, encoding="utf-8-sig") as f:
            first = f.readline()
            header = _header(path, next(csv.reader([first.rstrip("\r\n")]), None), SAMPLE_COLUMNS)
            if n_lines <= 0:
                return header, np.empty((0, len(header))), np.empty(0, dtype=int), {}
            try:
                data = np.loadtxt(f, delimiter=",", comments=None, quotechar='"', ndmin=2, dtype=float)
            except ValueError:
                data = None
            if data is not None and data.shape == (n_lines, len(header)) and np.isfinite(data).all():
                return header, data, np.arange(2, n_lines + 2), {}
            del data  # before the scan builds its own table
    except UnicodeDecodeError as exc:
        raise MeasurementError(path, None, f"not UTF-8 text ({exc.reason})", RULE_FILES) from None
    return _scan_samples(path, header)


def _scan_samples(path: Path, header: list[str]) -> tuple[list[str], np.ndarray, np.ndarray, dict[str, int]]:
    required = {header.index(name) for name in SAMPLE_COLUMNS}
    values: array.array = array.array("d")
    lines: array.array = array.array("q")
    gaps: dict[str, int] = {}
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f)
            next(reader)
            for cells in reader:
                if not cells:
                    continue
                line = reader.line_num
                if len(cells) != len(header):
                    raise MeasurementError(
                        path, line, f"{len(cells)} cells, header has {len(header)}", RULE_COLUMNS
                    )
                for column, cell in enumerate(cells):
                    cell = cell.strip()
                    if cell == "":
                        if column in required:
                            raise MeasurementError(
                                path, line, f"empty cell in column {header[column]!r}", RULE_FINITE
                            )
                        gaps.setdefault(header[column], line)
                        values.append(math.nan)  # an optional column may leave a sample out
                        continue
                    try:
                        value = _number(cell)
                    except ValueError:
                        raise MeasurementError(
                            path, line, f"{header[column]} {cell!r} is not a number", RULE_NUMBER
                        ) from None
                    if not math.isfinite(value) and column not in required:
                        raise MeasurementError(
                            path, line, f"{header[column]} is {cell}", RULE_OPTIONAL
                        )  # required columns: reported with their own rule by _attach_samples
                    values.append(value)
                lines.append(line)
    except UnicodeDecodeError as exc:
        raise MeasurementError(path, None, f"not UTF-8 text ({exc.reason})", RULE_FILES) from None
    except csv.Error as exc:
        raise MeasurementError(path, None, f"not a CSV table ({exc})", RULE_COLUMNS) from None
    table = (
        np.frombuffer(values, dtype=float).reshape(-1, len(header)) if values else np.empty((0, len(header)))
    )
    return header, table, np.frombuffer(lines, dtype=np.int64) if lines else np.empty(0, dtype=int), gaps


def _attach_samples(
    path: Path,
    runs_path: Path,
    header: list[str],
    data: np.ndarray,
    lines: np.ndarray,
    runs: list[Run],
    run_lines: dict[int, int],
    period_s: float,
) -> None:
    """Validate the sample table against the rules and runs.csv, and fill each Run's arrays."""
    col = {name: header.index(name) for name in header}
    for name in SAMPLE_COLUMNS:
        bad = np.flatnonzero(~np.isfinite(data[:, col[name]]))
        if bad.size:
            raise MeasurementError(
                path, int(lines[bad[0]]), f"{name} is {data[bad[0], col[name]]}", RULE_FINITE
            )
    run_ids = data[:, col["run"]]
    bad = np.flatnonzero(run_ids != np.round(run_ids))
    if bad.size:
        raise MeasurementError(
            path,
            int(lines[bad[0]]),
            f"run {run_ids[bad[0]]!r} is not an integer",
            "run is an integer",
        )
    run_ids = run_ids.astype(np.int64)
    known = np.fromiter(run_lines, dtype=np.int64, count=len(run_lines))
    bad = np.flatnonzero(~np.isin(run_ids, known))
    if bad.size:
        raise MeasurementError(
            path, int(lines[bad[0]]), f"run {run_ids[bad[0]]} is not in {RUNS_FILE}", RULE_MATCH
        )

    # Group rows by run keeping file order inside a run (stable sort), then check time steps.
    order = np.argsort(run_ids, kind="stable")
    t = data[order, col["t_s"]]
    same_run = run_ids[order][1:] == run_ids[order][:-1]
    step = np.diff(t)
    not_increasing = same_run & (step <= 0)
    off_spacing = same_run & (np.abs(step - period_s) > SPACING_TOLERANCE * period_s)
    bad = np.flatnonzero(not_increasing | off_spacing)
    if bad.size:
        first = bad[np.argmin(lines[order[bad + 1]])]  # the earliest offending line in the file
        row = int(lines[order[first + 1]])
        dup = int(run_ids[order[first + 1]])
        if not_increasing[first]:
            raise MeasurementError(
                path, row, f"t_s not strictly increasing within run {dup}", RULE_INCREASING
            )
        raise MeasurementError(
            path,
            row,
            f"t_s step {step[first]!r} s within run {dup} is off "
            f"sample_period_s = {period_s!r} s by more than 1 %",
            RULE_SPACING,
        )

    present, starts, counts = np.unique(run_ids[order], return_index=True, return_counts=True)
    where = {int(r): (int(s), int(c)) for r, s, c in zip(present, starts, counts, strict=True)}
    extra_names = [name for name in header if name not in SAMPLE_COLUMNS]
    for run in runs:
        if run.run not in where:
            raise MeasurementError(
                runs_path,
                run_lines[run.run],
                f"run {run.run} has no samples in {SAMPLES_FILE}",
                RULE_MATCH,
            )
        start, count = where[run.run]
        rows = data[order[start : start + count]]
        run.t_s = rows[:, col["t_s"]]
        run.theta2_rad = rows[:, col["theta2_rad"]]
        run.theta_ee_rad = rows[:, col["theta_ee_rad"]]
        run.extra = {name: rows[:, col[name]] for name in extra_names}


# ---------------------------------------------------------------------------------------------
# writing


def write_set(path: str | Path, mset: MeasurementSet) -> None:
    """Write ``mset`` as a measurement set in folder ``path`` (created if needed).

    Floats are written at repr precision, so reading the set back gives the same values exactly.
    A NaN in an optional sample column is written as an empty cell.
    """
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    meta: dict = {
        "format": FORMAT,
        "sample_period_s": float(mset.sample_period_s),
        "geometry": {k: float(v) for k, v in asdict(mset.geometry).items()},
    }
    if mset.laser_radius_m is not None:
        meta["laser_radius_m"] = float(mset.laser_radius_m)
    if mset.counts_per_inch is not None:
        meta["counts_per_inch"] = float(mset.counts_per_inch)
    if mset.tooth_spans_counts:
        meta["tooth_spans_counts"] = {k: float(v) for k, v in mset.tooth_spans_counts.items()}
    meta["description"] = mset.description
    meta.update({k: v for k, v in mset.meta_extra.items() if k not in meta})
    (folder / META_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")

    other = _union(run.run_columns for run in mset.runs)
    with open(folder / RUNS_FILE, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow([*RUN_COLUMNS, *other])
        for run in mset.runs:
            writer.writerow(
                [
                    str(int(run.run)),
                    str(int(run.stop_counts)),
                    repr(float(run.phi_rad)),
                    *(run.run_columns.get(name, "") for name in other),
                ]
            )

    extra = _union(run.extra for run in mset.runs)
    with open(folder / SAMPLES_FILE, "w", newline="", encoding="utf-8") as f:
        f.write(",".join([*SAMPLE_COLUMNS, *extra]) + "\n")
        for run in mset.runs:
            n = len(run.t_s)
            columns = [[str(int(run.run))] * n] + [
                _float_cells(values, n, name)
                for name, values in [
                    ("t_s", run.t_s),
                    ("theta2_rad", run.theta2_rad),
                    ("theta_ee_rad", run.theta_ee_rad),
                    *((name, run.extra.get(name)) for name in extra),
                ]
            ]
            f.writelines(",".join(cells) + "\n" for cells in zip(*columns, strict=True))


def _union(dicts) -> list[str]:
    names: dict[str, None] = {}
    for d in dicts:
        names.update(dict.fromkeys(d))
    return list(names)


def _float_cells(values: np.ndarray | None, n: int, name: str) -> list[str]:
    if values is None:
        return [""] * n
    values = np.asarray(values, dtype=float)
    if values.shape != (n,):
        raise ValueError(f"column {name} has shape {values.shape}, expected ({n},) like t_s")
    return ["" if v != v else repr(v) for v in values.tolist()]  # v != v: NaN


__all__ = [
    "FORMAT",
    "Geometry",
    "MeasurementError",
    "MeasurementSet",
    "Run",
    "read_set",
    "write_set",
]
