"""Every required column of the measurement format rejects NaN, +-Inf and an empty cell, on any row.

The columns come from ``sim_backend.measurement.RUN_COLUMNS`` and ``SAMPLE_COLUMNS`` (the
format's required columns); the row is drawn afresh each run (the seed is in every assertion
message, so a failure can be replayed with ``SEED=<n>``). The error must name the file, the
1-based line of the bad cell and the rule it breaks. Both of the sample reader's paths are
exercised: numpy's fast parser, and the row-by-row scan it falls back to when an optional
column leaves a cell empty.
"""

from __future__ import annotations

import os
import secrets
import zlib
from pathlib import Path

import numpy as np
import pytest

from sim_backend.measurement import (
    RULE_FINITE,
    RULE_OPTIONAL,
    RUN_COLUMNS,
    SAMPLE_COLUMNS,
    Geometry,
    MeasurementError,
    MeasurementSet,
    Run,
    read_set,
    write_set,
)

SEED = int(os.environ.get("SEED", secrets.randbits(32)))
N_RUNS = 4
N_SAMPLES = 6
TS = 0.001
GEOMETRY = Geometry(m2=0.533, mt=0.533, l2=0.115, lt=0.095, I2=0.0035, It=0.00137, l3=0.19)
BAD_VALUES = ("nan", "NaN", "inf", "-inf", "Infinity", "")
INT_COLUMNS = ("run", "stop_counts")  # runs.csv: parsed as integers, not floats


def _set(rng: np.random.Generator) -> MeasurementSet:
    runs = []
    for i in range(N_RUNS):
        runs.append(
            Run(
                run=i + 1,
                stop_counts=1000 + 57 * i,
                phi_rad=float(rng.uniform(0.5, 2.5)),
                t_s=np.arange(N_SAMPLES) * TS,
                theta2_rad=rng.normal(0, 1e-3, N_SAMPLES),
                theta_ee_rad=rng.normal(0, 1e-3, N_SAMPLES),
                extra={"tip_mm": rng.normal(0, 0.1, N_SAMPLES)},
            )
        )
    return MeasurementSet(sample_period_s=TS, geometry=GEOMETRY, runs=runs)


def _set_cell(path: Path, line: int, column: str, value: str) -> None:
    lines = path.read_text().split("\n")
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines))


def _expected_rules(file: str, column: str, value: str) -> set[str]:
    if file == "runs.csv" and column in INT_COLUMNS and value != "":
        return {f"{column} is an integer"}
    return {RULE_FINITE}


@pytest.mark.parametrize("scan", [False, True], ids=["fast-parser", "row-scan"])
@pytest.mark.parametrize(
    "file, column", [("runs.csv", c) for c in RUN_COLUMNS] + [("samples.csv", c) for c in SAMPLE_COLUMNS]
)
def test_required_column_rejects_nan_inf_and_empty_on_any_row(
    tmp_path: Path, file: str, column: str, scan: bool
) -> None:
    seed = SEED + zlib.crc32(f"{file}:{column}:{scan}".encode()) % 1000
    rng = np.random.default_rng(seed)
    n_lines = N_RUNS if file == "runs.csv" else N_RUNS * N_SAMPLES
    for k, value in enumerate(BAD_VALUES):
        folder = tmp_path / f"set{k}"
        write_set(folder, _set(rng))
        line = int(rng.integers(2, n_lines + 2))  # 1-based; the header is line 1
        _set_cell(folder / file, line, column, value)
        if scan:  # an empty optional cell elsewhere sends samples.csv down the row-by-row scan
            other = int(rng.integers(2, N_RUNS * N_SAMPLES + 2))
            _set_cell(folder / "samples.csv", other, "tip_mm", "")
        why = f"SEED={SEED} (case seed {seed}): {file} line {line} column {column} = {value!r}"
        with pytest.raises(MeasurementError) as info:
            read_set(folder)
        err = info.value
        assert Path(err.file).name == file, f"{why}: {err}"
        assert err.row == line and f"{file} row {line}:" in str(err), f"{why}: {err}"
        assert err.rule in _expected_rules(file, column, value), f"{why}: {err}"
        assert str(err).endswith(f"(rule: {err.rule})") and column in err.message, f"{why}: {err}"


def test_the_first_bad_row_is_named_when_several_are_bad(tmp_path: Path) -> None:
    rng = np.random.default_rng(SEED)
    for column in SAMPLE_COLUMNS:
        folder = tmp_path / column
        write_set(folder, _set(rng))
        lines = sorted(int(x) for x in rng.choice(np.arange(2, N_RUNS * N_SAMPLES + 2), 3, replace=False))
        for line, value in zip(lines, ("inf", "nan", "-inf"), strict=True):
            _set_cell(folder / "samples.csv", line, column, value)
        with pytest.raises(MeasurementError) as info:
            read_set(folder)
        assert info.value.row == lines[0] and info.value.rule == RULE_FINITE, (
            f"SEED={SEED} {column}: {info.value}"
        )


def test_nan_in_an_optional_column_is_refused_with_its_row(tmp_path: Path) -> None:
    """An optional column is checked like a required one: NaN there names the row and the rule
    (a silent NaN would change what the fit uses without saying so)."""
    rng = np.random.default_rng(SEED)
    write_set(tmp_path, _set(rng))
    line = int(rng.integers(2, N_RUNS * N_SAMPLES + 2))
    _set_cell(tmp_path / "samples.csv", line, "tip_mm", "nan")
    with pytest.raises(MeasurementError) as info:
        read_set(tmp_path)
    assert info.value.row == line and info.value.rule == RULE_OPTIONAL, f"SEED={SEED}: {info.value}"


@pytest.mark.parametrize("key", ["sample_period_s", "laser_radius_m", "counts_per_inch"])
@pytest.mark.parametrize("value", [0, -1.5, 0.0])
def test_positive_meta_numbers_reject_zero_and_negative(tmp_path: Path, key: str, value: float) -> None:
    import json

    mset = _set(np.random.default_rng(SEED))
    mset.laser_radius_m, mset.counts_per_inch = 0.3, 4736.0
    write_set(tmp_path, mset)
    meta = json.loads((tmp_path / "meta.json").read_text())
    meta[key] = value
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(MeasurementError) as info:
        read_set(tmp_path)
    assert info.value.rule == f"{key} > 0" and key in info.value.message, str(info.value)
