"""``scara bench`` writes a doc only where ``--doc PATH`` says (an installed package's own docs
folder is site-packages): without it the results are printed and no file anywhere changes.

The bench runs from a private copy of the packages and docs/ (``_private_tree``), so the check
that its docs/ did not change sees only what the bench did: another process editing the working
tree's docs/ while the test runs (a session at work, a concurrent ``scara bench --doc``) cannot
fail it, and a bench writing next to its own package still does."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: what ``python -m tools bench`` imports, and the docs it could write next to itself
PACKAGES = ("controller", "hal", "sim_backend", "tools", "docs")


def _tree_state(root: Path) -> dict[str, str]:
    """Every file of ``root``/docs by its content (a rewrite with the same text is no change)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted((root / "docs").rglob("*"))
        if p.is_file()
    }


def _private_tree(dest: Path) -> Path:
    for name in PACKAGES:
        shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dest


def _scara(args: list[str], cwd: Path, root: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tools", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(root), "PYTHONDONTWRITEBYTECODE": "1"},
        timeout=600,
    )


def test_bench_soak_prints_without_doc_and_writes_only_the_given_path(tmp_path, tmp_path_factory):
    root = _private_tree(tmp_path_factory.mktemp("tree"))
    before = _tree_state(root)
    assert "docs/benchmarks.md" in before, "the private tree has no docs"
    run = _scara(["bench", "soak", "--seconds", "0.3"], tmp_path, root)
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout)  # the results, printed
    assert doc["period_us"] == 1000.0 and doc["ticks"] > 0, doc
    assert list(tmp_path.iterdir()) == [] and _tree_state(root) == before

    target = tmp_path / "out" / "soak.md"
    target.parent.mkdir()
    run = _scara(["bench", "soak", "--seconds", "0.3", "--doc", str(target)], tmp_path, root)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == f"wrote {target}"
    assert f"`scara bench soak --seconds 0.3 --doc {target}`" in target.read_text()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["out", "soak.md"]
    assert _tree_state(root) == before


def test_the_docs_check_sees_a_doc_written_next_to_the_package(tmp_path) -> None:
    """The check itself can fail: a bench that wrote docs/soak.md of its own tree is seen."""
    root = _private_tree(tmp_path / "tree")
    before = _tree_state(root)
    (root / "docs" / "soak.md").write_text("# a soak the bench should not have written\n")
    assert _tree_state(root) != before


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


def test_the_tick_section_names_every_figure_and_the_load(tmp_path):
    """``scara bench tick --doc``: the smoother rows (``move_iir_us`` ...) are in the section, with
    the load before and after; text outside the markers is kept."""
    from tools.studies import bench

    page = tmp_path / "benchmarks.md"
    page.write_text(
        "# Benchmarks\n\n<!-- scara bench tick: begin -->\nold\n<!-- scara bench tick: end -->\nkept\n"
    )
    keys = ("controller_step_us", "sim_step_us", "move_iir_us", "retarget_truncated_us")
    doc = {k: {"p50": 1.5 + i, "p99": 2.0, "max": 3.0} for i, k in enumerate(keys)} | {"load": [4.1, 4.2]}
    bench.write_section(str(page), "tick", doc, "scara bench tick --doc X")
    text = page.read_text()
    assert "old" not in text and text.endswith("kept\n") and "load average 4.1 before, 4.2 after" in text
    assert (
        "| the IIR smoother (form iir): a random move's accepting tick (100 draws) | 3.5 | 2.0 | 3.0 |"
        in text
    )
    assert "| the truncated smoother: a retarget at a random tick (100 draws) | 4.5 |" in text
