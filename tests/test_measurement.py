"""Measurement sets: each rule of docs/measurement-format.md rejects naming file, row and rule."""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sim_backend.measurement import (
    FORMAT,
    Geometry,
    MeasurementError,
    MeasurementSet,
    Run,
    read_set,
    write_set,
)

TS = 0.001
N_SAMPLES = 5  # per run: samples.csv lines 2-6 are run 1, 7-11 run 2, 12-16 run 3
GEOMETRY = Geometry(m2=0.533, mt=0.533, l2=0.115, lt=0.095, I2=0.0035, It=0.00137, l3=0.19)
SEED = int(os.environ.get("SEED", secrets.randbits(32)))  # fresh per run; SEED=<n> replays one


@pytest.fixture(autouse=True)
def _show_seed() -> None:
    print(f"SEED={SEED}")  # in the captured output of any failure


def make_set(n_runs: int = 3, seed: int = 0) -> MeasurementSet:
    """The same set for the same ``seed`` within a run; fresh values every run (SEED)."""
    rng = np.random.default_rng([SEED, seed])
    runs = []
    for i in range(n_runs):
        t = (np.arange(N_SAMPLES) - 1) * TS
        runs.append(
            Run(
                run=i + 1,
                stop_counts=1000 + 71 * i,
                phi_rad=float(rng.uniform(0.5, 2.5)),
                t_s=t,
                theta2_rad=rng.normal(0, 1e-3, N_SAMPLES),
                theta_ee_rad=rng.normal(0, 1e-3, N_SAMPLES),
                extra={"tip_mm": rng.normal(0, 0.1, N_SAMPLES)},
                run_columns={"wafer": "yes" if i % 2 else "no"},
            )
        )
    return MeasurementSet(
        sample_period_s=TS,
        geometry=GEOMETRY,
        runs=runs,
        laser_radius_m=0.30,
        counts_per_inch=4736.0,
        tooth_spans_counts={"B1": 571.0},
        description="three runs",
        meta_extra={"operator": "bench 2", "firmware": {"version": "1.4"}},
    )


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    write_set(tmp_path / "set", make_set())
    return tmp_path / "set"


def set_cell(folder: Path, name: str, line: int, column: str, value: str) -> None:
    """Replace one cell of a csv file of the set (line is the 1-based file line)."""
    path = folder / name
    lines = path.read_text().split("\n")
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines))


def drop_column(folder: Path, name: str, column: str) -> None:
    path = folder / name
    rows = [line.split(",") for line in path.read_text().splitlines()]
    k = rows[0].index(column)
    path.write_text("\n".join(",".join(r[:k] + r[k + 1 :]) for r in rows) + "\n")


def edit_meta(folder: Path, **changes) -> None:
    meta = json.loads((folder / "meta.json").read_text())
    for key, value in changes.items():
        if value is ...:
            del meta[key]
        else:
            meta[key] = value
    (folder / "meta.json").write_text(json.dumps(meta))


def rejects(folder: Path, file: str, row: int | None, rule: str) -> MeasurementError:
    """read_set fails, and the message names the file, the row and the rule."""
    with pytest.raises(MeasurementError) as info:
        read_set(folder)
    err = info.value
    text = str(err)
    assert Path(err.file).name == file and file in text
    assert err.row == row
    if row is not None:
        assert f"{file} row {row}:" in text
    else:
        assert " row " not in text.split(":")[0]
    assert err.rule == rule and text.endswith(f"(rule: {rule})")
    return err


# --- one test per rule -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["meta.json", "runs.csv", "samples.csv"])
def test_missing_file(folder: Path, name: str) -> None:
    (folder / name).unlink()
    err = rejects(folder, name, None, "a set holds meta.json, runs.csv and samples.csv")
    assert "file not found" in str(err)


@pytest.mark.parametrize("key", ["format", "sample_period_s", "geometry"])
def test_missing_required_key(folder: Path, key: str) -> None:
    edit_meta(folder, **{key: ...})
    err = rejects(folder, "meta.json", None, f"{key} is required")
    assert repr(key) in str(err)


def test_missing_geometry_key(folder: Path) -> None:
    edit_meta(folder, geometry={"m2": 0.5, "mt": 0.5, "l2": 0.1, "lt": 0.1, "I2": 1e-3, "It": 1e-3})
    rejects(folder, "meta.json", None, "geometry.l3 is required")


def test_unknown_geometry_key_is_a_typo(folder: Path) -> None:
    geometry = {"m2": 0.5, "mt": 0.5, "l2": 0.1, "lt": 0.1, "I_2": 1e-3, "It": 1e-3, "l3": 0.2}
    edit_meta(folder, geometry=geometry)
    err = rejects(folder, "meta.json", None, "geometry holds m2, mt, l2, lt, I2, It, l3 and nothing else")
    assert "'I_2'" in str(err)


@pytest.mark.parametrize(
    "name, column",
    [("runs.csv", c) for c in ("run", "stop_counts", "phi_rad")]
    + [("samples.csv", c) for c in ("run", "t_s", "theta2_rad", "theta_ee_rad")],
)
def test_missing_column(folder: Path, name: str, column: str) -> None:
    drop_column(folder, name, column)
    required = "run, stop_counts, phi_rad" if name == "runs.csv" else ("run, t_s, theta2_rad, theta_ee_rad")
    err = rejects(folder, name, 1, f"required columns {required}")
    assert f"missing column {column!r}" in str(err)


@pytest.mark.parametrize(
    "name, line, column",
    [
        ("samples.csv", 9, "t_s"),
        ("samples.csv", 14, "theta2_rad"),
        ("runs.csv", 3, "phi_rad"),
        ("runs.csv", 4, "stop_counts"),
    ],
)
def test_empty_cell_in_required_column(folder: Path, name: str, line: int, column: str) -> None:
    set_cell(folder, name, line, column, "")
    err = rejects(folder, name, line, "no empty cell, NaN or Inf in a required column")
    assert column in str(err)


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-inf"])
@pytest.mark.parametrize(
    "name, line, column", [("samples.csv", 13, "theta_ee_rad"), ("runs.csv", 2, "phi_rad")]
)
def test_nan_or_inf_in_required_column(folder: Path, value: str, name: str, line: int, column: str) -> None:
    set_cell(folder, name, line, column, value)
    err = rejects(folder, name, line, "no empty cell, NaN or Inf in a required column")
    assert column in str(err)


@pytest.mark.parametrize(
    "column, value",
    [("run", "1.5"), ("run", "one"), ("stop_counts", "1000.25"), ("stop_counts", "x")],
)
def test_non_integer_in_runs(folder: Path, column: str, value: str) -> None:
    set_cell(folder, "runs.csv", 3, column, value)
    err = rejects(folder, "runs.csv", 3, f"{column} is an integer")
    assert repr(value) in str(err)


def test_non_integer_run_in_samples(folder: Path) -> None:
    set_cell(folder, "samples.csv", 8, "run", "2.5")
    rejects(folder, "samples.csv", 8, "run is an integer")


def test_integral_float_counts_are_accepted(folder: Path) -> None:
    set_cell(folder, "runs.csv", 3, "stop_counts", "1071.0")  # as a spreadsheet exports it
    assert read_set(folder).runs[1].stop_counts == 1071


def test_duplicate_run(folder: Path) -> None:
    set_cell(folder, "runs.csv", 4, "run", "1")
    err = rejects(folder, "runs.csv", 4, "run unique in runs.csv")
    assert "already on row 2" in str(err)


def test_time_not_strictly_increasing(folder: Path) -> None:
    set_cell(folder, "samples.csv", 14, "t_s", "0.0")  # run 3, third sample repeats the second
    err = rejects(folder, "samples.csv", 14, "t_s strictly increasing")
    assert str(err) == (
        f"{folder / 'samples.csv'} row 14: t_s not strictly increasing within "
        "run 3 (rule: t_s strictly increasing)"
    )


@pytest.mark.parametrize("factor, ok", [(1.015, False), (0.98, False), (1.005, True)])
def test_spacing_off_sample_period(folder: Path, factor: float, ok: bool) -> None:
    # Stretch the last step of run 2 (line 11) so that it alone is off the period.
    set_cell(folder, "samples.csv", 11, "t_s", repr(0.002 + TS * factor))
    if ok:
        read_set(folder)
    else:
        err = rejects(folder, "samples.csv", 11, "t_s spaced by sample_period_s within 1 %")
        assert "run 2" in str(err)


def test_unknown_format(folder: Path) -> None:
    edit_meta(folder, format="scara-measurement/2")
    err = rejects(folder, "meta.json", None, f"format is {FORMAT!r}")
    assert "scara-measurement/2" in str(err)


@pytest.mark.parametrize("period", [0.0, -0.001, "1ms"])
def test_sample_period_not_positive(folder: Path, period) -> None:
    edit_meta(folder, sample_period_s=period)
    rule = "values are finite numbers" if isinstance(period, str) else "sample_period_s > 0"
    rejects(folder, "meta.json", None, rule)


def test_run_in_samples_missing_from_runs(folder: Path) -> None:
    for line in range(12, 17):
        set_cell(folder, "samples.csv", line, "run", "7")
    err = rejects(folder, "samples.csv", 12, "runs.csv and samples.csv list the same runs")
    assert "run 7 is not in runs.csv" in str(err)


def test_run_without_samples(folder: Path) -> None:
    with open(folder / "runs.csv", "a") as f:
        f.write("9,2000,1.25,no\n")
    err = rejects(folder, "runs.csv", 5, "runs.csv and samples.csv list the same runs")
    assert "run 9 has no samples" in str(err)


def test_bad_json(folder: Path) -> None:
    (folder / "meta.json").write_text('{\n  "format": "scara-measurement/1",\n  "x": [1, 2\n}\n')
    err = rejects(folder, "meta.json", 4, "meta.json is one JSON object")
    assert "bad JSON" in str(err)


def test_json_that_is_not_an_object(folder: Path) -> None:
    (folder / "meta.json").write_text("[1, 2]\n")
    rejects(folder, "meta.json", None, "meta.json is one JSON object")


def test_wrong_number_of_cells(folder: Path) -> None:
    path = folder / "samples.csv"
    lines = path.read_text().split("\n")
    lines[6] += ",0.5"  # line 7
    path.write_text("\n".join(lines))
    rejects(folder, "samples.csv", 7, "one cell per header column, each column named once")


def test_row_numbers_count_blank_lines(folder: Path) -> None:
    path = folder / "samples.csv"
    lines = path.read_text().split("\n")
    lines.insert(3, "")  # a blank line 4 moves the old line 14 to line 15
    path.write_text("\n".join(lines))
    set_cell(folder, "samples.csv", 15, "t_s", "0.0")
    rejects(folder, "samples.csv", 15, "t_s strictly increasing")


# --- what must be accepted and kept ------------------------------------------------------------


def assert_same(a: MeasurementSet, b: MeasurementSet) -> None:
    assert (a.sample_period_s, a.geometry, a.laser_radius_m, a.counts_per_inch) == (
        b.sample_period_s,
        b.geometry,
        b.laser_radius_m,
        b.counts_per_inch,
    )
    assert (a.tooth_spans_counts, a.description, a.meta_extra) == (
        b.tooth_spans_counts,
        b.description,
        b.meta_extra,
    )
    assert len(a.runs) == len(b.runs)
    for ra, rb in zip(a.runs, b.runs, strict=True):
        assert (ra.run, ra.stop_counts, ra.phi_rad, ra.run_columns) == (
            rb.run,
            rb.stop_counts,
            rb.phi_rad,
            rb.run_columns,
        )
        for name in ("t_s", "theta2_rad", "theta_ee_rad"):
            np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name))
        assert ra.extra.keys() == rb.extra.keys()
        for name in ra.extra:
            np.testing.assert_array_equal(ra.extra[name], rb.extra[name])


def test_round_trip_is_exact(tmp_path: Path) -> None:
    mset = make_set(n_runs=4, seed=3)
    write_set(tmp_path / "a" / "b", mset)  # creates the folders
    back = read_set(tmp_path / "a" / "b")
    assert_same(mset, back)
    write_set(tmp_path / "c", back)
    for name in ("meta.json", "runs.csv", "samples.csv"):
        assert (tmp_path / "c" / name).read_bytes() == (tmp_path / "a" / "b" / name).read_bytes()


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=30, deadline=None)
@given(
    theta=arrays(np.float64, 7, elements=finite),
    phi=finite,
    start=st.integers(-5, 5),
    period=st.floats(1e-6, 1.0),
)
def test_round_trip_any_finite_values(tmp_path_factory, theta, phi, start, period) -> None:
    mset = make_set(n_runs=1)
    run = mset.runs[0]
    run.t_s = (start + np.arange(7)) * period
    run.theta2_rad = theta
    run.theta_ee_rad = theta[::-1].copy()
    run.extra = {"torque_cmd": theta * 0.5}
    run.phi_rad = phi
    mset.sample_period_s = period
    folder = tmp_path_factory.mktemp("set")
    write_set(folder, mset)
    assert_same(mset, read_set(folder))


def test_unknown_keys_and_columns_are_kept(folder: Path) -> None:
    edit_meta(folder, calibrated_on="2024-05-01", bench={"laser": "LK-G5000"})
    mset = read_set(folder)
    assert mset.meta_extra == {
        "operator": "bench 2",
        "firmware": {"version": "1.4"},
        "calibrated_on": "2024-05-01",
        "bench": {"laser": "LK-G5000"},
    }
    assert [r.run_columns for r in mset.runs] == [
        {"wafer": "no"},
        {"wafer": "yes"},
        {"wafer": "no"},
    ]
    assert list(mset.runs[0].extra) == ["tip_mm"]


def test_optional_keys_may_be_absent(folder: Path) -> None:
    edit_meta(folder, laser_radius_m=..., counts_per_inch=..., tooth_spans_counts=..., description=...)
    mset = read_set(folder)
    assert (
        mset.laser_radius_m,
        mset.counts_per_inch,
        mset.tooth_spans_counts,
        mset.description,
    ) == (None, None, {}, "")


def test_optional_column_may_leave_a_cell_empty(folder: Path) -> None:
    set_cell(folder, "samples.csv", 8, "tip_mm", "")
    tip = read_set(folder).runs[1].extra["tip_mm"]
    assert np.isnan(tip[1]) and np.isfinite(np.delete(tip, 1)).all()


def test_runs_may_interleave_and_keep_file_order(folder: Path) -> None:
    path = folder / "samples.csv"
    header, *rows = path.read_text().splitlines()
    mixed = [rows[i] for i in (0, 5, 1, 6, 2, 7, 3, 8, 4, 9)] + rows[10:]
    path.write_text("\n".join([header, *mixed]) + "\n")
    mset = read_set(folder)
    assert_same(make_set(), mset)


def test_runs_keep_runs_csv_order(tmp_path: Path) -> None:
    mset = make_set()
    mset.runs.reverse()
    write_set(tmp_path, mset)
    assert [r.run for r in read_set(tmp_path).runs] == [3, 2, 1]


def test_docs_copy_of_the_spec_is_verbatim() -> None:
    repo = Path(__file__).resolve().parents[1]
    spec = repo.parent / "shared" / "spec" / "measurement-format.md"
    if not spec.exists():
        pytest.skip(f"shared spec {spec} is absent")
    assert (repo / "docs" / "measurement-format.md").read_bytes() == spec.read_bytes()
