"""`scara calibrate`: identify a recorded set, choose the shaper, write the config atomically."""

import os
import secrets

import pytest

from sim_backend.measurement import read_set
from sim_backend.physics.robots import ROBOT1
from tools.cli import main
from tools.files import load_config, save_atomic
from tools.studies.calibrate import calibrate, config_text

#: names the recorded set only: it has no laser noise and no payload, so the set is the same for
#: every seed (docs/testing.md)
SEED = int(os.environ.get("SEED", secrets.randbits(32)))  # fresh per run; SEED=<n> replays one


@pytest.fixture(autouse=True)
def _show_seed() -> None:
    print(f"SEED={SEED}")  # in the captured output of any failure


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("set") / "clean"
    assert main(["record", str(out), "--positions", "6", "--seed", str(SEED)]) == 0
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


def test_report_rows_are_the_predictions_by_frequency_error():
    from tools.reports.calibrate import rows

    result = {
        "stiffness_factors": {"nominal": 1.0, "minus20": 0.64, "plus20": 1.44},
        "predicted": {
            m: {
                c: {"amplitude_mm": a + k, "time_to_settled_s": 0.1 * a + k, "completion_s": 1.0}
                for k, c in enumerate(("nominal", "minus20", "plus20"))
            }
            for a, m in ((1.0, "zv"), (2.0, "ei"))
        },
        "worst_time_to_settled_s": {"zv": 2.1, "ei": 2.2},
        "chosen": "zv",
    }
    table = rows(result)
    assert [(r["method"], r["condition"]) for r in table] == [
        ("zv", "minus20"),
        ("zv", "nominal"),
        ("zv", "plus20"),
        ("ei", "minus20"),
        ("ei", "nominal"),
        ("ei", "plus20"),
    ]
    assert [r["frequency_error_percent"] for r in table[:3]] == pytest.approx([-20.0, 0.0, 20.0])
    assert [r["amplitude_mm"] for r in table[:3]] == [2.0, 1.0, 3.0]
    assert [r["chosen"] for r in table] == [1, 1, 1, 0, 0, 0]
    assert {r["worst_time_to_settled_s"] for r in table[3:]} == {2.2}


@pytest.mark.slow
def test_cli_calibrate_report_writes_the_png_and_the_csv(recorded, tmp_path, monkeypatch, capsys):
    import csv
    import json

    import tools.cli.calibrate as cli_calibrate

    few = ("original", "zv", "zvd+zvd_fast")
    real = cli_calibrate.calibrate
    monkeypatch.setattr(cli_calibrate, "CANDIDATES", few)
    monkeypatch.setattr(
        cli_calibrate,
        "calibrate",
        lambda mset, robot, **kw: real(mset, robot, candidates=few, workers=1, **kw),
    )
    report = tmp_path / "report"
    argv = ["calibrate", str(recorded), "--config", str(tmp_path / "s.toml"), "--positions", "1"]
    assert main([*argv, "--report", str(report), "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["report"] == str(report) and doc["chosen"] in few
    assert sorted(p.name for p in report.iterdir()) == ["report.csv", "report.png"]
    assert (report / "report.png").stat().st_size > 20000
    with open(report / "report.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 3 * len(few)
    for r in table:
        p = doc["predicted"][r["method"]][r["condition"]]
        assert float(r["amplitude_mm"]) == p["amplitude_mm"]
        assert float(r["time_to_settled_s"]) == p["time_to_settled_s"]
        assert r["chosen"] == str(int(r["method"] == doc["chosen"]))
    # an existing report is replaced only with --force
    again = ["calibrate", str(recorded), "--config", str(tmp_path / "other.toml"), "--report", str(report)]
    assert main(again) == 2
    assert f"--report {report} exists" in capsys.readouterr().err
