"""Writes are atomic and never destroy: files, sets, refusals before any work."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tools.cli import main
from tools.errors import UserError
from tools.files import check_output_file, check_output_folder, save_folder_atomic, write_atomic


def _write_three(tmp: Path, text: str = "x") -> None:
    for name in ("meta.json", "runs.csv", "samples.csv"):
        (tmp / name).write_text(text)


def test_a_set_is_renamed_whole_into_place_and_an_old_one_kept(tmp_path):
    target = tmp_path / "set"
    assert save_folder_atomic(target, _write_three) is None
    assert sorted(p.name for p in target.iterdir()) == ["meta.json", "runs.csv", "samples.csv"]
    with pytest.raises(UserError, match="exists; give --force"):
        save_folder_atomic(target, _write_three)
    bak = save_folder_atomic(target, lambda tmp: _write_three(tmp, "new"), force=True)
    assert bak == tmp_path / "set.bak" and (bak / "meta.json").read_text() == "x"
    assert (target / "meta.json").read_text() == "new"
    bak2 = save_folder_atomic(target, lambda tmp: _write_three(tmp, "newer"), force=True)
    assert bak2 == tmp_path / "set.bak2" and (bak / "meta.json").read_text() == "x"  # none destroyed


def test_an_interrupted_set_leaves_nothing_that_reads_as_a_set(tmp_path):
    target = tmp_path / "set"

    def interrupted(tmp: Path) -> None:
        (tmp / "meta.json").write_text("{}")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        save_folder_atomic(target, interrupted)
    assert list(tmp_path.iterdir()) == []


def test_a_crash_in_the_rename_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "a.toml"
    path.write_text("old")
    real = os.replace

    def crash(src, dst):
        if Path(dst) == path:
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        write_atomic(path, lambda tmp: tmp.write_text("new"))
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.toml", "a.toml.bak"]


def test_paths_of_the_wrong_kind_are_refused(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(UserError, match="is a folder"):
        check_output_file(tmp_path, "--config")
    with pytest.raises(UserError, match="does not exist"):
        check_output_file(tmp_path / "missing" / "a.toml", "--config")
    with pytest.raises(UserError, match="exists; give --force"):
        check_output_file(tmp_path / "f", "--config", force=False)
    with pytest.raises(UserError, match="is a file, not a folder"):
        check_output_folder(tmp_path / "f", "set")
    with pytest.raises(UserError, match="does not exist"):
        check_output_folder(tmp_path / "missing" / "set", "set")
    check_output_folder(tmp_path / "empty", "set", force=False)  # not there: fine
    (tmp_path / "empty").mkdir()
    check_output_folder(tmp_path / "empty", "set", force=False)  # empty: nothing to lose


def test_record_refuses_an_existing_set_and_writes_the_truth_apart(tmp_path, capsys):
    out = tmp_path / "set"
    truth = tmp_path / "truth.json"
    argv = ["record", str(out), "--positions", "2", "--record-s", "0.1", "--workers", "1", "--quiet"]
    assert main([*argv, "--truth", str(truth)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["meta.json", "runs.csv", "samples.csv"]
    assert json.loads(truth.read_text())["belts"]["k1"] == 439.0
    before = (out / "samples.csv").read_bytes()
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "exists; give --force" in err and err.count("\n") == 1
    assert (out / "samples.csv").read_bytes() == before
    assert main([*argv, "--force", "--seed", "1"]) == 0
    assert (tmp_path / "set.bak" / "samples.csv").read_bytes() == before
    assert main([*argv, "--force", "--truth", str(out / "truth.json")]) == 2
    assert "inside the set" in capsys.readouterr().err


def test_progress_is_shown_without_a_terminal_and_silenced_by_quiet(tmp_path, capsys, monkeypatch):
    import io

    from tools import progress as progress_module
    from tools.progress import Progress

    stream = io.StringIO()
    p = Progress("work", stream=stream, interval_s=3600.0)
    for i in range(1, 11):
        p(i, 10)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("  work: 1/10 runs") and lines[-1].startswith("  work: 10/10 runs")
    assert len(lines) == 2 and "\r" not in stream.getvalue()  # first and last within the interval
    clock = iter(range(0, 1000, 4))
    monkeypatch.setattr(progress_module.time, "monotonic", lambda: float(next(clock)))
    stream = io.StringIO()
    p = Progress("work", stream=stream, interval_s=5.0)
    for i in range(1, 11):
        p(i, 10)
    assert 4 <= len(stream.getvalue().splitlines()) <= 7  # a line every few seconds, not every step
    quiet = io.StringIO()
    q = Progress("work", stream=quiet, quiet=True)
    for i in range(1, 11):
        q(i, 10)
    assert quiet.getvalue() == ""
    monkeypatch.undo()
    argv = ["record", str(tmp_path / "a"), "--positions", "2", "--record-s", "0.1", "--workers", "1"]
    assert main(argv) == 0
    assert "scara record: 2/2 runs" in capsys.readouterr().err
    assert main([*argv[:1], str(tmp_path / "b"), *argv[2:], "--quiet"]) == 0
    assert capsys.readouterr().err == ""
