"""``scara bench`` writes a doc only where ``--doc PATH`` says (an installed package's own docs
folder is site-packages): without it the results are printed and no file anywhere changes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tree_state(root: Path) -> dict[str, float]:
    return {str(p): p.stat().st_mtime_ns for p in (root / "docs").rglob("*") if p.is_file()}


def _scara(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tools", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=600,
    )


def test_bench_soak_prints_without_doc_and_writes_only_the_given_path(tmp_path):
    before = _tree_state(ROOT)
    run = _scara(["bench", "soak", "--seconds", "0.3"], tmp_path)
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout)  # the results, printed
    assert doc["period_us"] == 1000.0 and doc["ticks"] > 0, doc
    assert list(tmp_path.iterdir()) == [] and _tree_state(ROOT) == before

    target = tmp_path / "out" / "soak.md"
    target.parent.mkdir()
    run = _scara(["bench", "soak", "--seconds", "0.3", "--doc", str(target)], tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == f"wrote {target}"
    assert f"`scara bench soak --seconds 0.3 --doc {target}`" in target.read_text()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["out", "soak.md"]
    assert _tree_state(ROOT) == before


def test_bench_doc_has_no_default():
    from tools import cli

    args = cli.build_parser(only="bench").parse_args(["bench"])
    assert args.doc is None


def test_a_bench_section_is_written_between_its_markers_and_replaced_in_place(tmp_path):
    from tools.studies import bench

    page = tmp_path / "benchmarks.md"
    page.write_text("# Benchmarks\n\nhand-written\n\n<!-- scara bench mutation: begin -->\nM\n")
    doc = {
        "load": 3.5,
        "simulations": 132,
        "samples": 1000,
        "rows": [{"form": "loop form (before)", "seconds": 0.2, "ratio": 1.0}],
    }
    bench.write_section(str(page), "simulate", doc, "scara bench simulate --doc X")
    first = page.read_text()
    assert first.index("hand-written") < first.index("scara bench simulate: begin")
    assert first.index("scara bench simulate: end") < first.index("scara bench mutation: begin")
    assert "| loop form (before) | 0.2 | 1.0 |" in first and "load average 3.5" in first
    doc["rows"][0]["seconds"] = 0.3
    bench.write_section(str(page), "simulate", doc, "scara bench simulate --doc X")
    second = page.read_text()
    assert second.count("scara bench simulate: begin") == 1 and "| 0.3 |" in second
    assert "| 0.2 |" not in second and second.endswith("M\n") and "hand-written" in second
