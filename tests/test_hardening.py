"""No traceback reaches a user, and bad input never passes.

Every case of the issue runs through the CLI (``tools.cli.main``): a non-zero exit and one line on
standard error.  The fuzz tests damage a valid set and a valid configuration at random (bytes,
cells, rows, keys): the outcome is a clean error, or, where the damage is harmless, the undamaged
result -- never a traceback, never a different result with exit 0.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
import shutil
import uuid
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller import config as ccfg
from sim_backend.physics.robots import get_robot
from tools.cli import main
from tools.files import load_config
from tools.runners.standard import controller_config
from tools.studies.record import RecordOptions, record_set

SEED = int(os.environ.get("SEED", secrets.randbits(32)))  # fresh per run; SEED=<n> replays one


@pytest.fixture(autouse=True)
def _show_seed() -> None:
    print(f"SEED={SEED}")  # in the captured output of any failure


SET_FILES = ("meta.json", "runs.csv", "samples.csv")


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def refused(argv: list[str], *needles: str) -> str:
    """The command exits 2 with exactly one line on stderr holding every needle."""
    rc, _, err = run_cli(argv)
    assert rc == 2, (argv, rc, err)
    assert err.count("\n") == 1 and err.startswith("scara "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


@pytest.fixture(scope="module")
def small_set(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("hardening") / "set"
    record_set(RecordOptions(positions=5, record_s=0.3, seed=SEED, workers=1), path)
    return path


def copy_set(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def edit_geometry(folder: Path, **values) -> None:
    meta = json.loads((folder / "meta.json").read_text())
    meta["geometry"].update(values)
    (folder / "meta.json").write_text(json.dumps(meta))


def set_cell(folder: Path, name: str, line: int, column: str, value: str) -> None:
    path = folder / name
    rows = path.read_text().splitlines()
    header = rows[0].split(",")
    cells = rows[line - 1].split(",")
    cells[header.index(column)] = value
    rows[line - 1] = ",".join(cells)
    path.write_text("\n".join(rows) + "\n")


# --- silently wrong results, exit 0 -----------------------------------------------------------


@pytest.mark.parametrize(
    "values, needle",
    [
        ({"m2": -1.0}, "geometry.m2 = -1.0 kg is not > 0"),
        ({"It": 0.0}, "geometry.It = 0.0"),
        ({"m2": 1e6}, "at most 100 kg"),
        ({"l3": 5.0}, "at most 2 m"),
    ],
)
def test_non_physical_geometry_is_refused(small_set, tmp_path, values, needle):
    folder = copy_set(small_set, tmp_path / "s")
    edit_geometry(folder, **values)
    refused(["identify", folder], "meta.json", needle)
    refused(["calibrate", folder, "--config", tmp_path / "c.toml"], needle)
    assert not (tmp_path / "c.toml").exists()


def test_nan_in_an_optional_column_names_the_row(small_set, tmp_path):
    folder = copy_set(small_set, tmp_path / "s")
    set_cell(folder, "samples.csv", 40, "torque_cmd", "nan")
    refused(["identify", folder], "samples.csv row 40", "torque_cmd is nan")
    set_cell(folder, "samples.csv", 40, "torque_cmd", "")
    refused(["identify", folder, "--json"], "row 40", "torque_cmd", "--free-decay")
    rc, out, _ = run_cli(["identify", folder, "--json", "--free-decay"])
    assert rc == 0 and "free decay" in json.loads(out)["model"]


def test_ts_that_contradicts_the_time_vector_names_both(tmp_path):
    t = np.arange(2000) * 1e-3
    u = np.sin(2 * np.pi * 7 * t) + np.sin(2 * np.pi * 31 * t)
    y = np.convolve(u, np.exp(-np.arange(50) / 10.0), mode="same")
    data = tmp_path / "d.csv"
    np.savetxt(data, np.column_stack([t, u, y]), delimiter=",", header="t,u,y", comments="")
    err = refused(["diagnose-io", data, "--input", "u", "--output", "y", "--ts", "0.01"], "--ts 0.01")
    assert "0.001" in err and "d.csv" in err
    np.savetxt(
        data, np.column_stack([t, u, np.full_like(t, 3.0)]), delimiter=",", header="t,u,y", comments=""
    )
    refused(["diagnose-io", data, "--input", "u", "--output", "y"], "constant")


def test_too_few_runs_for_cross_validation_say_so_in_strict_json(small_set, tmp_path):
    folder = copy_set(small_set, tmp_path / "s")
    rows = (folder / "runs.csv").read_text().splitlines()
    (folder / "runs.csv").write_text("\n".join(rows[:4]) + "\n")  # 3 runs
    samples = (folder / "samples.csv").read_text().splitlines()
    (folder / "samples.csv").write_text(
        "\n".join([samples[0], *(r for r in samples[1:] if int(r.split(",")[0]) <= 3)]) + "\n"
    )
    rc, out, _ = run_cli(["identify", folder, "--json"])
    assert rc == 0 and "NaN" not in out
    cv = json.loads(out, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))["cross_validation"]
    assert cv["fit_percent_theta_ee"] is None and "no run held out" in cv["reason"]
    rc, out, _ = run_cli(["identify", folder])
    assert rc == 0 and "no cross validation" in out
    refused(["identify", folder, "--fit-end", "50"], "--fit-end 50", "0.3 s")


# --- tracebacks -------------------------------------------------------------------------------


def test_constant_output_in_diagnose_io_is_one_line(tmp_path):
    data = tmp_path / "c.dat"
    np.savetxt(data, np.column_stack([np.random.default_rng(SEED).normal(size=500), np.ones(500)]))
    refused(["diagnose-io", data, "--input", "0", "--output", "1"], "constant")


def _never(*args, **kwargs):
    raise AssertionError("the work started although the output path was refusable")


def test_output_paths_are_checked_before_the_work(small_set, tmp_path, monkeypatch):
    import sim_backend.analysis.diagnosis as diagnosis  # imported by scara diagnose's run()
    import tools.cli.calibrate as cal
    import tools.cli.identify as ident

    monkeypatch.setattr(cal, "calibrate", _never)
    monkeypatch.setattr(ident, "identify", _never)
    monkeypatch.setattr(diagnosis, "diagnose", _never)
    refused(["calibrate", small_set / "meta.json"], "not a folder")
    refused(["calibrate", small_set, "--config", tmp_path / "missing" / "c.toml"], "does not exist")
    refused(["calibrate", small_set, "--config", tmp_path], "is a folder")
    (tmp_path / "old.toml").write_text("keep me\n")
    refused(["calibrate", small_set, "--config", tmp_path / "old.toml"], "--force")
    assert (tmp_path / "old.toml").read_text() == "keep me\n"
    refused(["identify", small_set, "--plot", tmp_path / "missing" / "p.png"], "does not exist")
    refused(["diagnose", small_set, "--report", tmp_path / "old.toml"], "is a file")


def test_a_binary_config_is_one_line(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(bytes(range(256)) * 4)
    refused(["run", "--config", path], "bin.toml", "not a text file")
    refused(["run", "--config", tmp_path], "is a folder")


def _blf(path: Path, n: int = 40) -> None:
    import can

    writer = can.Logger(str(path))
    for i in range(n):
        writer.on_message_received(can.Message(timestamp=1.7e9 + i * 1e-3, arbitration_id=0x80, data=b""))
    writer.stop()


@pytest.mark.parametrize("damage", ["magic", "truncate", "garbage"])
def test_replay_of_a_damaged_blf_is_one_line(tmp_path, damage):
    path = tmp_path / "run.blf"
    _blf(path)
    raw = bytearray(path.read_bytes())
    if damage == "magic":
        raw[:4] = b"XXXX"
    elif damage == "truncate":
        raw = raw[: len(raw) - 37]
    else:
        raw[150:200] = bytes(range(50))
    path.write_bytes(bytes(raw))
    rc, _, err = run_cli(["replay", path])
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err


def test_a_huge_samples_csv_is_refused_before_it_is_read(small_set, tmp_path):
    folder = copy_set(small_set, tmp_path / "s")
    with open(folder / "samples.csv", "r+b") as fh:
        fh.truncate(2 << 30)  # 2 GiB, sparse: nothing is read to refuse it
    refused(["identify", folder], "samples.csv", "256 MiB")


def test_blf_recording_with_a_channel_number_beyond_a_ushort(tmp_path, monkeypatch):
    """The once-in-25 ``struct.error``: the emulated channel's name ended in digits that python-can's
    BLF writer packed as the channel number.  Force such a uuid: the recording must still work."""
    from tools.backends import can as can_backend
    from tools.runners.standard import standard_targets, stop_positions_counts

    robot = get_robot("robot1")
    cfg = controller_config(robot, "original")
    start, _ = standard_targets(robot, stop_positions_counts(robot)[0])
    monkeypatch.setattr(can_backend.uuid, "uuid4", lambda: uuid.UUID("12345678-9012-4345-8789-012345678901"))
    log = tmp_path / "run.blf"
    s = can_backend.start_can_emulated(robot, cfg, start, log_path=str(log))
    try:
        for tick in range(5):
            s.link.read(tick)
            s.link.write([0.0, 0.0], enable=False, quick_stop=False)
            s.link.sync()
    finally:
        s.close()
    cycles = can_backend.decode_cycles(can_backend.read_can_log(str(log)))
    assert len(cycles.t_s) >= 5


# --- fuzz -------------------------------------------------------------------------------------

NOT_A_NUMBER_BYTE = st.sampled_from(
    [b for b in range(256) if chr(b) not in "0123456789.+-eE \t\r"]
)  # a byte that turns a number into another number is damage no reader can see
# TOML reads 0o03, 0x03, 0b11, 3_000 and 4#.0 (a comment) as numbers: such a byte is TOML, not damage
NOT_A_TOML_NUMBER_BYTE = st.sampled_from([b for b in range(256) if chr(b) not in "0123456789.+-eE \t\r_oxb#"])
CELL_VALUES = st.sampled_from(["", "nan", "NaN", "inf", "-inf", "abc", "1e999", "0x10", "--1", '"', "1_0"])
BAD_GEOMETRY = st.one_of(
    st.floats(max_value=0.0, allow_nan=False),
    st.floats(min_value=1e3, allow_infinity=False),
    st.sampled_from([None, True, "0.5", [], {}]),
)


@st.composite
def damage(draw):
    kind = draw(st.sampled_from(["byte", "cell", "row", "key"]))
    if kind == "byte":
        return kind, draw(st.sampled_from(SET_FILES)), draw(st.floats(0, 1)), draw(NOT_A_NUMBER_BYTE)
    if kind == "cell":
        return kind, draw(st.sampled_from(SET_FILES[1:])), draw(st.floats(0, 1)), draw(CELL_VALUES)
    if kind == "row":
        return (
            kind,
            draw(st.sampled_from(SET_FILES[1:])),
            draw(st.floats(0, 1)),
            draw(st.sampled_from(["duplicate", "swap", "delete-inner"])),
        )
    key = draw(
        st.sampled_from(
            ["format", "sample_period_s", "geometry", "laser_radius_m", "counts_per_inch", "description"]
            + [f"geometry.{k}" for k in ("m2", "mt", "l2", "lt", "I2", "It", "l3")]
        )
    )
    return kind, "meta.json", key, draw(st.one_of(st.just("delete"), BAD_GEOMETRY))


def apply_damage(folder: Path, d) -> None:
    kind, name, where, what = d
    path = folder / name
    if kind == "byte":
        raw = bytearray(path.read_bytes())
        raw[min(int(where * len(raw)), len(raw) - 1)] = what
        path.write_bytes(bytes(raw))
        return
    if kind == "key":
        meta = json.loads(path.read_text())
        holder, key = (
            (meta["geometry"], where.split(".")[1]) if where.startswith("geometry.") else (meta, where)
        )
        if what == "delete":
            holder.pop(key, None)
        else:
            holder[key] = what
        path.write_text(json.dumps(meta))
        return
    rows = path.read_text().splitlines()
    i = 1 + min(int(where * (len(rows) - 1)), len(rows) - 2)
    if kind == "cell":
        cells = rows[i].split(",")
        cells[int(where * 1e6) % len(cells)] = what
        rows[i] = ",".join(cells)
    elif what == "duplicate":
        rows.insert(i, rows[i])
    elif what == "swap":
        j = i + 1 if i + 1 < len(rows) else i - 1
        if j < 1 or rows[i].split(",")[0] != rows[j].split(",")[0]:
            rows.insert(i, rows[i])  # swapping across runs is harmless: duplicate instead
        else:
            rows[i], rows[j] = rows[j], rows[i]
    else:  # an inner row: samples.csv keeps first and last sample of every run
        run = rows[i].split(",")[0]
        if name == "samples.csv" and not (
            1 < i < len(rows) - 1 and rows[i - 1].split(",")[0] == run == rows[i + 1].split(",")[0]
        ):
            rows.insert(i, rows[i])
        else:
            del rows[i]
    path.write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def baseline(small_set) -> str:
    rc, out, err = run_cli(["identify", small_set, "--json", "--free-decay"])
    assert rc == 0, err
    return out


@settings(
    max_examples=40,
    deadline=None,
    derandomize=False,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(d=damage())
def test_fuzz_a_damaged_set_is_a_clean_error_or_the_same_result(small_set, baseline, tmp_path_factory, d):
    folder = copy_set(small_set, tmp_path_factory.mktemp("fuzz") / "s")
    apply_damage(folder, d)
    rc, out, err = run_cli(["identify", folder, "--json", "--free-decay"])
    if rc == 0:
        assert out == baseline, f"damage {d} changed the result with exit 0"
    else:
        assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err


CONFIG_TEXT = ccfg.dumps(controller_config(get_robot("robot1"), "original"))


@st.composite
def config_damage(draw):
    lines = CONFIG_TEXT.splitlines()
    kind = draw(st.sampled_from(["byte", "line", "value", "key"]))
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "byte":
        raw = bytearray(CONFIG_TEXT.encode())
        raw[draw(st.integers(0, len(raw) - 1))] = draw(NOT_A_TOML_NUMBER_BYTE)
        return bytes(raw)
    if kind == "line":
        del lines[i]
    elif kind == "value" and "=" in lines[i]:
        key = lines[i].split("=")[0]
        junk = draw(st.sampled_from(['"x"', "-1e99", "1e999", "nan", "[1, 2]", "{}", "", '"on"']))
        lines[i] = f"{key}= {junk}"
    else:
        lines.insert(i, draw(st.sampled_from(["unknown = 1", "[nope]", "loop.period_s = 2", "=", "[["])))
    return ("\n".join(lines) + "\n").encode("utf-8")


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],  # tests/conftest.py
)
@given(raw=config_damage())
def test_fuzz_a_damaged_config_is_a_clean_error_or_the_same_config(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    path.write_bytes(raw)
    original = ccfg.loads(CONFIG_TEXT)
    try:
        cfg = load_config(path)
    except ccfg.ConfigError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return
    assert cfg == original, f"a damaged config loaded as a different one:\n{raw.decode(errors='replace')}"


# --- bounded memory ---------------------------------------------------------------------------


@pytest.mark.parametrize("empty_cell", [False, True])
def test_reading_a_set_needs_memory_proportional_to_its_table(tmp_path, empty_cell):
    """samples.csv is parsed from the file (never held as text): peak Python/numpy memory stays
    below 2 x the file's size, fast path and row-by-row scan alike (docs/errors.md)."""
    import tracemalloc

    from sim_backend.measurement import MeasurementSet, Run, read_set, write_set
    from sim_backend.physics.arm import TABLE1

    n = 20000
    rng = np.random.default_rng(SEED)
    runs = [
        Run(
            i + 1,
            1000 * i,
            0.5,
            np.arange(n) * 1e-3,
            rng.normal(size=n),
            rng.normal(size=n),
            extra={k: rng.normal(size=n) for k in ("tip_mm", "torque_cmd")},
        )
        for i in range(2)
    ]
    if empty_cell:
        runs[0].extra["tip_mm"][7] = np.nan  # written as an empty cell: the scan path
    write_set(tmp_path, MeasurementSet(sample_period_s=1e-3, geometry=TABLE1, runs=runs))
    size = (tmp_path / "samples.csv").stat().st_size
    tracemalloc.start()
    try:
        back = read_set(tmp_path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert back.runs[1].theta2_rad.size == n and (("tip_mm" in back.empty_cells) == empty_cell)
    assert peak < 2 * size, f"SEED={SEED}: peak {peak} bytes for a {size}-byte samples.csv"
