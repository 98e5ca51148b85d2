"""The measurement reader's edges: file size limits, a folder in a file's place, the line count,
and the mass-matrix check between the runs' phi.

Each test was written against a mutant of ``sim_backend/measurement.py`` that survived the fast
subset (``scara bench mutation``, docs/benchmarks.md). The size limits are read from the table
in docs/errors.md (the stated limits), not from the module.
"""

from __future__ import annotations

import io
import math
import os
import re
import secrets
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim_backend import measurement
from sim_backend.measurement import (
    META_FILE,
    RULE_FILES,
    RULE_MASS_MATRIX,
    RULE_SIZE,
    RUNS_FILE,
    SAMPLES_FILE,
    Geometry,
    MeasurementError,
    MeasurementSet,
    Run,
    read_set,
    write_set,
)

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
DOC = Path(__file__).resolve().parents[1] / "docs" / "errors.md"
TS = 0.001
GEOMETRY = Geometry(m2=0.533, mt=0.533, l2=0.115, lt=0.095, I2=0.0035, It=0.00137, l3=0.19)
#: a positive geometry whose M(phi) is singular in floating point at odd multiples of pi (a
#: vanishing link 2 and l3 = lt: det M = (m2 l2^2 + I2)(mt lt^2 + It), 1e-18 of m11 m22) and
#: clearly positive definite elsewhere
NEAR_SINGULAR = Geometry(m2=1e-9, mt=1.0, l2=1e-9, lt=0.1, I2=1e-20, It=0.001, l3=0.1)


def _stated_limits() -> dict[str, int]:
    """File -> bytes, from docs/errors.md's table of limits (``| `meta.json` | 1 MiB | ...``)."""
    text = DOC.read_text(encoding="utf-8")
    out = {}
    for name, mib in re.findall(r"^\| `([a-z]+\.(?:json|csv))` \| (\d+) MiB \|", text, flags=re.M):
        out[name] = int(mib) << 20
    return out


LIMITS = _stated_limits()


def _set(phis, geometry: Geometry = GEOMETRY) -> MeasurementSet:
    rng = np.random.default_rng(SEED)
    runs = [
        Run(
            run=i + 1,
            stop_counts=1000 + 71 * i,
            phi_rad=float(phi),
            t_s=np.arange(5) * TS,
            theta2_rad=rng.normal(0, 1e-3, 5),
            theta_ee_rad=rng.normal(0, 1e-3, 5),
        )
        for i, phi in enumerate(phis)
    ]
    return MeasurementSet(sample_period_s=TS, geometry=geometry, runs=runs)


def test_the_doc_states_a_limit_for_every_set_file() -> None:
    assert set(LIMITS) == {META_FILE, RUNS_FILE, SAMPLES_FILE}, LIMITS


@pytest.mark.parametrize("name", [META_FILE, RUNS_FILE, SAMPLES_FILE])
def test_a_set_file_one_byte_over_its_stated_limit_is_refused(tmp_path: Path, name: str) -> None:
    folder = tmp_path / "set"
    write_set(folder, _set([0.5, 1.5]))
    with open(folder / name, "r+b") as f:  # sparse: nothing is written
        f.truncate(LIMITS[name] + 1)
    with pytest.raises(MeasurementError) as err:
        read_set(folder)
    assert err.value.rule == RULE_SIZE and Path(err.value.file).name == name, err.value
    assert f"{LIMITS[name] + 1} bytes" in str(err.value) and f"{LIMITS[name] >> 20} MiB" in str(err.value)


@pytest.mark.parametrize("name", [META_FILE, RUNS_FILE, SAMPLES_FILE])
@pytest.mark.parametrize("delta", [-1, 0])
def test_a_set_file_at_its_stated_limit_passes_the_size_check(tmp_path: Path, name: str, delta: int) -> None:
    path = tmp_path / name
    with open(path, "wb") as f:
        f.truncate(LIMITS[name] + delta)
    measurement._check_size(path)  # raises if refused


def test_meta_json_of_exactly_its_limit_is_read(tmp_path: Path) -> None:
    """A real meta.json padded to the byte limit (a long description) is read whole."""
    folder = tmp_path / "set"
    write_set(folder, _set([0.5, 1.5]))
    meta = folder / META_FILE
    text = meta.read_text(encoding="utf-8")
    pad = LIMITS[META_FILE] - len(text.encode()) - len(', "padding": ""')
    assert text.rstrip().endswith("}")
    meta.write_text(text.rstrip()[:-1] + ', "padding": "' + "x" * pad + '"}', encoding="utf-8")
    meta.write_bytes(meta.read_bytes()[: LIMITS[META_FILE]].ljust(LIMITS[META_FILE]))
    assert meta.stat().st_size == LIMITS[META_FILE]
    assert len(read_set(folder).meta_extra["padding"]) > 0


@pytest.mark.parametrize("name", [META_FILE, RUNS_FILE, SAMPLES_FILE])
def test_a_folder_in_place_of_a_set_file_names_that_file(tmp_path: Path, name: str) -> None:
    folder = tmp_path / "set"
    write_set(folder, _set([0.5, 1.5]))
    (folder / name).unlink()
    (folder / name).mkdir()
    with pytest.raises(MeasurementError) as err:
        read_set(folder)
    assert err.value.rule == RULE_FILES and Path(err.value.file).name == name, err.value
    assert "folder" in str(err.value)


@given(st.lists(st.binary(max_size=40).map(lambda b: b.replace(b"\n", b"")), max_size=30), st.booleans())
def test_line_count_is_what_readlines_sees(
    tmp_path_factory, lines: list[bytes], newline_at_end: bool
) -> None:
    data = b"\n".join(lines) + (b"\n" if newline_at_end and lines else b"")
    path = tmp_path_factory.mktemp("lines") / "f.csv"
    path.write_bytes(data)
    assert measurement._count_lines(path) == len(io.BytesIO(data).readlines()), data


@pytest.mark.parametrize("tail", [b"", b"\n", b"x", b"x\n", b"\n\n"])
def test_line_count_across_the_read_chunk(tmp_path: Path, tail: bytes) -> None:
    """A file that ends exactly on, or just past, a 1 MiB read chunk."""
    data = (b"a" * 1023 + b"\n") * 1024 + tail
    path = tmp_path / "f.csv"
    path.write_bytes(data)
    assert measurement._count_lines(path) == len(io.BytesIO(data).readlines())


def test_the_near_singular_geometry_is_what_it_claims() -> None:
    from sim_backend.physics.arm import mass_matrix

    def det(phi: float) -> float:
        m = mass_matrix(NEAR_SINGULAR, phi)
        return float(m[0, 0] * m[1, 1] - m[0, 1] ** 2)

    assert det(math.pi) <= 0 and det(3 * math.pi) <= 0
    assert all(det(p) > 1e-7 for p in np.linspace(0.1, 2.9, 30))
    assert all(det(p) > 1e-7 for p in np.linspace(3.4, 9.1, 60))


@pytest.mark.parametrize("k", [1, 3])
def test_mass_matrix_is_checked_between_the_runs_phi(tmp_path: Path, k: int) -> None:
    """Runs on both sides of k pi (never at it): the singular M(k pi) in between is found; runs
    on one side only are accepted. Fresh phi each run (seed in the message)."""
    rng = np.random.default_rng([SEED, k])
    lo = k * math.pi - rng.uniform(0.2, 0.6)
    hi = k * math.pi + rng.uniform(0.2, 0.6)
    straddle = tmp_path / "straddle"
    write_set(straddle, _set([lo, hi], NEAR_SINGULAR))
    with pytest.raises(MeasurementError) as err:
        read_set(straddle)
    assert err.value.rule == RULE_MASS_MATRIX, f"seed {SEED}: {err.value}"
    assert Path(err.value.file).name == META_FILE and "between the runs" in str(err.value), f"seed {SEED}"
    one_side = tmp_path / "one-side"
    write_set(one_side, _set([lo, lo + 0.5 * (k * math.pi - lo)], NEAR_SINGULAR))
    assert len(read_set(one_side).runs) == 2, f"seed {SEED}"


def _two_runs(extra_first: dict[str, np.ndarray]) -> MeasurementSet:
    n = 50
    t = np.arange(n) * TS
    runs = [
        Run(k, 1000 * k, 0.1 * k, t, 1e-3 * np.sin(50 * t + k), 1e-3 * np.cos(50 * t), extra=dict(extra))
        for k, extra in ((1, extra_first), (2, {}))
    ]
    return MeasurementSet(TS, GEOMETRY, runs)


def test_a_column_one_run_lacks_is_written_empty_and_read_back_as_nan(tmp_path: Path) -> None:
    """Run 1 carries an optional sample column, run 2 does not: the file has the column, run
    2's cells are empty (its first one at line 2 + 50 samples of run 1), read back as NaN."""
    laser = np.linspace(0.0, 1.0, 50)
    write_set(tmp_path, _two_runs({"laser_mm": laser}))
    rows = (tmp_path / SAMPLES_FILE).read_text(encoding="utf-8").splitlines()
    assert rows[0].endswith(",laser_mm") and all(r.endswith(",") for r in rows[51:]), rows[49:53]
    back = read_set(tmp_path)
    assert back.empty_cells == {"laser_mm": 52}, back.empty_cells
    np.testing.assert_array_equal(back.runs[0].extra["laser_mm"], laser)
    assert np.isnan(back.runs[1].extra["laser_mm"]).all()


def test_an_unknown_run_is_named_by_its_first_line(tmp_path: Path) -> None:
    """Two runs of samples.csv missing from runs.csv: the error names the first one's line and
    its run, not another's."""
    write_set(tmp_path, _two_runs({}))
    rows = (tmp_path / SAMPLES_FILE).read_text(encoding="utf-8").splitlines()
    rows = [rows[0]] + [r.replace("2,", "8,", 1) if r.startswith("2,") else r for r in rows[1:]]
    rows = rows[:11] + [rows[60].replace("8,", "7,", 1)] + rows[11:]  # run 7 first, at line 12
    (tmp_path / SAMPLES_FILE).write_text("\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(MeasurementError) as info:
        read_set(tmp_path)
    msg = str(info.value)
    assert "row 12: run 7 is not in runs.csv" in msg, msg


def test_a_clean_samples_file_is_read_by_the_fast_path_alone(tmp_path: Path, monkeypatch) -> None:
    """The reader's docstring: the rows are scanned one by one only when numpy's parser fails,
    finds a value that is not finite, or its row count disagrees with the file's line count. A
    clean file never reaches the scan (its memory and time are the fast path's); one with an
    empty cell does."""
    write_set(tmp_path, _two_runs({"laser_mm": np.linspace(0.0, 1.0, 50)}))
    scans: list[Path] = []
    real = measurement._scan_samples

    def counted(path, header):
        scans.append(path)
        return real(path, header)

    monkeypatch.setattr(measurement, "_scan_samples", counted)
    clean = tmp_path / "clean"
    write_set(clean, _two_runs({}))
    assert len(read_set(clean).runs) == 2 and scans == []
    assert np.isnan(read_set(tmp_path).runs[1].extra["laser_mm"]).all() and len(scans) == 1
