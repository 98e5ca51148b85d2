"""``scara bench mutation``'s bookkeeping (the mutation run itself is not in CI: it is slow)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.studies import bench_mutation as bm

ROOT = Path(__file__).resolve().parents[1]


def test_every_fast_subset_names_existing_tests_and_modules() -> None:
    for pkg, modules in bm.FAST_TESTS.items():
        assert pkg in bm.TARGETS
        for module, tests in modules.items():
            assert (ROOT / module).is_file(), module
            assert tests, module
            for t in tests:
                path, _, name = t.partition("::")
                assert (ROOT / path).is_file(), t
                if name:
                    assert f"def {name}(" in (ROOT / path).read_text(), t


def test_wilson_interval() -> None:
    lo, hi = bm.wilson(18, 20)
    assert lo < 0.9 < hi and 0.65 < lo < 0.72 and 0.97 < hi <= 1.0
    assert bm.wilson(0, 0) == (0.0, 1.0)
    assert bm.wilson(20, 20)[1] == 1.0


def _results() -> dict[str, list[bm.ModuleScore]]:
    s = bm.ModuleScore("controller/config.py", total=659, run=20, killed=19, survived=1, seconds=30.0)
    s.survivors.append(bm.Survivor("controller/config.py", 269, "core/X", "- a != b / + a is not b"))
    return {"controller": [s]}


def test_section_has_the_command_scores_survivors_and_modules_not_run(tmp_path: Path) -> None:
    text = bm.section(_results(), ["`scara bench mutation --mutants 20 --seed 7` on 2026-12-15"])
    assert text.startswith(bm.BEGIN) and text.endswith(bm.END)
    assert "`scara bench mutation --mutants 20 --seed 7` on 2026-12-15" in text
    assert "| `controller/` | 20 / 659 | 19 | 1 | **95.0 %** |" in text
    assert "`controller/config.py:269` core/X" in text
    assert "Not measured yet" in text and "`controller/loop.py`" in text


def test_write_section_replaces_only_its_own_section(tmp_path: Path) -> None:
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\n## Tick\n\nfigures\n")
    bm.write_section(doc, bm.section(_results(), ["cmd one"]))
    bm.write_section(doc, bm.section(_results(), ["cmd two"]))
    text = doc.read_text()
    assert text.count(bm.BEGIN) == 1 and "cmd two" in text and "cmd one" not in text
    assert text.startswith("# Benchmarks\n\n## Tick\n\nfigures\n")
    kept = bm.saved_section(doc)
    assert kept is not None and "cmd two" in kept
    doc.write_text("# Benchmarks\n\nrewritten by scara bench\n")
    bm.write_section(doc, kept)
    assert "rewritten" in doc.read_text() and "cmd two" in doc.read_text()


def test_a_section_parses_back_for_a_partial_rerun() -> None:
    text = bm.section(_results(), ["`scara bench mutation --mutants 20 --seed 7` on 2026-12-15"])
    runs, scores = bm.parse_section(text)
    assert runs == ["`scara bench mutation --mutants 20 --seed 7` on 2026-12-15"]
    s = scores["controller/config.py"]
    assert (s.total, s.run, s.killed, s.survived, s.seconds) == (659, 20, 19, 1, 30.0)
    assert s.survivors == _results()["controller"][0].survivors


def test_diff_lines() -> None:
    diff = "--- a/x.py\n+++ b/x.py\n@@ -1 +1 @@\n-    a = 1 << 5\n+    a = 0 << 5\n"
    assert bm._diff_lines(diff) == "- a = 1 << 5 / + a = 0 << 5"


@pytest.mark.parametrize("pkg", list(bm.FAST_TESTS))
def test_pytest_command_runs_the_fast_subset(pkg: str) -> None:
    tests = next(iter(bm.FAST_TESTS[pkg].values()))
    cmd = bm.pytest_command(tests)
    assert "-m 'not slow'" in cmd and " -x " in cmd and cmd.endswith(" ".join(tests))


def _rerun_hal_sim(monkeypatch, doc: Path, results: dict[str, list[bm.ModuleScore]], only: str) -> str:
    """A doc holding ``results``, then `scara bench mutation --packages hal [--only ONLY]` that
    measures hal/sim.py afresh (12/12 killed): the doc's text after it."""
    bm.write_section(doc, bm.section(results, ["`scara bench mutation --mutants 20 --seed 7` on 2026-12-15"]))
    fresh = bm.ModuleScore("hal/sim.py", total=44, run=12, killed=12, survived=0, seconds=9.0)
    monkeypatch.setattr(bm, "run", lambda *a, **k: {"hal": [fresh]})
    monkeypatch.setitem(__import__("sys").modules, "cosmic_ray", object())
    args = type("A", (), {"packages": "hal", "only": only, "mutants": 12, "seed": 1, "jobs": 1})()
    args.doc = doc
    assert bm.main(args) == 0
    return doc.read_text()


def test_a_partial_run_keeps_the_other_packages_results(tmp_path: Path, monkeypatch) -> None:
    """`--packages hal --only ...` re-measures hal modules; controller's rows stay in the doc."""
    text = _rerun_hal_sim(monkeypatch, tmp_path / "benchmarks.md", _results(), "hal/sim.py")
    assert "| `controller/config.py` | 20 / 659 | 19 | 1 |" in text
    assert "| `hal/sim.py` | 12 / 44 | 12 | 0 |" in text
    assert "--only hal/sim.py" in text and "--seed 7" in text


def test_a_package_run_keeps_the_other_packages_and_replaces_its_own(tmp_path: Path, monkeypatch) -> None:
    old_hal = bm.ModuleScore("hal/can/link.py", total=1700, run=12, killed=3, survived=9, seconds=9.0)
    text = _rerun_hal_sim(monkeypatch, tmp_path / "benchmarks.md", {**_results(), "hal": [old_hal]}, "")
    assert "| `controller/config.py` | 20 / 659 | 19 | 1 |" in text  # another package: kept
    assert "| `hal/sim.py` | 12 / 44 | 12 | 0 |" in text
    assert "hal/can/link.py` | 12 / 1700" not in text  # its own package: measured afresh
