"""`scara calibrate`: identify a recorded set, choose the shaper, write the config atomically."""

import os

import pytest

from sim_backend.measurement import read_set
from sim_backend.physics.robots import ROBOT1
from tools.cli import main
from tools.files import load_config, save_atomic
from tools.studies.calibrate import calibrate, config_text


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("set") / "clean"
    assert main(["record", str(out), "--positions", "6", "--seed", "3"]) == 0
    return out


@pytest.mark.slow
def test_calibrate_picks_the_shaped_fast_move_and_writes_a_loadable_config(recorded, tmp_path):
    result = calibrate(
        read_set(recorded), ROBOT1, positions=1, candidates=("original", "zvd+zvd_fast", "zv"), workers=1
    )
    # The identification recovers the simulator's belts (no hidden use of the truth).
    assert result["identified"]["k1"] == pytest.approx(439.0, rel=0.01)
    assert result["chosen"] == "zvd+zvd_fast"
    assert (
        result["worst_time_to_settled_s"]["zvd+zvd_fast"]
        < 0.85 * result["worst_time_to_settled_s"]["original"]
    )
    path = tmp_path / "scara.toml"
    save_atomic(str(path), config_text(result))
    cfg = load_config(str(path))
    assert cfg.shaper.method == "zvd+zvd" and cfg.axis("T").v_max == 300.0
    assert len(cfg.shaper.schedule_r_rad) == 9
    # A second write keeps the first as .bak.
    save_atomic(str(path), "[loop]\n")
    assert load_config(str(path) + ".bak") == cfg


def test_a_crash_during_the_save_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "scara.toml"
    path.write_text("old\n")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError):
        save_atomic(str(path), "new\n")
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["scara.toml"]


def test_cli_bad_set_is_one_line(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "meta.json" in err and "Traceback" not in err
