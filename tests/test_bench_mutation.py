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


def test_a_package_run_drops_the_runs_it_replaces(tmp_path: Path, monkeypatch) -> None:
    doc = tmp_path / "benchmarks.md"
    old_hal = bm.ModuleScore("hal/sim.py", total=44, run=8, killed=3, survived=5, seconds=9.0)
    runs = [
        "`scara bench mutation --packages controller --mutants 8 --seed 3` on 2026-12-14",
        "`scara bench mutation --packages hal --mutants 8 --seed 4` on 2026-12-14",
    ]
    bm.write_section(doc, bm.section({**_results(), "hal": [old_hal]}, runs))
    fresh = bm.ModuleScore("hal/sim.py", total=44, run=12, killed=12, survived=0, seconds=9.0)
    monkeypatch.setattr(bm, "run", lambda *a, **k: {"hal": [fresh]})
    monkeypatch.setitem(__import__("sys").modules, "cosmic_ray", object())
    args = type("A", (), {"packages": "hal", "only": "", "mutants": 12, "seed": 1, "jobs": 1, "doc": doc})()
    assert bm.main(args) == 0
    text = doc.read_text()
    assert "--seed 3` on 2026-12-14" in text  # controller's run: its rows are still in the doc
    assert "--seed 4`" not in text and "--packages hal --mutants 12 --seed 1`" in text


ANNOTATED = """from __future__ import annotations

LIMIT: int | None = 1 | 2


def f(x: int | None = 4 | 8, *rest: list[int] | None, **kw: dict[str, int] | None) -> tuple[int, int] | None:
    y: int | None = x | 16
    return (y, 32 | 64) if y else None
"""


def test_annotation_spans_cover_the_annotations_and_nothing_else() -> None:
    spans = bm.annotation_spans(ANNOTATED)
    lines = ANNOTATED.splitlines()

    def pos(line: int, text: str, nth: int = 0) -> tuple[int, int]:
        col = -1
        for _ in range(nth + 1):
            col = lines[line - 1].index(text, col + 1)
        return line, col

    inside = [
        pos(3, "|"),
        pos(6, "|"),
        pos(6, "| None", 1),
        pos(6, "| None", 2),
        pos(6, "| None", 3),
        pos(7, "|"),
    ]
    outside = [pos(3, "| 2"), pos(6, "| 8"), pos(7, "| 16"), pos(8, "| 64"), pos(3, "1"), pos(6, "4")]
    assert all(bm.in_spans(p, spans) for p in inside), [p for p in inside if not bm.in_spans(p, spans)]
    assert not any(bm.in_spans(p, spans) for p in outside), [p for p in outside if bm.in_spans(p, spans)]
    # without the __future__ import the annotations are evaluated at definition time: kept
    assert bm.annotation_spans(ANNOTATED.replace("from __future__ import annotations", "")) == []


def test_the_mutants_left_out_are_cosmic_rays_own_annotation_mutants(tmp_path: Path) -> None:
    """cosmic-ray's positions (parso's) against ``annotation_spans`` (ast's): of the module
    above, every ``|`` mutant of an annotation is left out, every other mutant is kept."""
    pytest.importorskip("cosmic_ray")
    import subprocess
    import sys

    from cosmic_ray.work_db import WorkDB, use_db

    (tmp_path / "annotated.py").write_text(ANNOTATED)
    (tmp_path / "cr.toml").write_text(bm._config("annotated.py", ["tests"], 10.0))
    subprocess.run(
        [sys.executable, "-m", "cosmic_ray.cli", "init", "cr.toml", "cr.sqlite"],
        cwd=tmp_path,
        check=True,
        capture_output=True,
    )
    spans = bm.annotation_spans(ANNOTATED)
    with use_db(str(tmp_path / "cr.sqlite"), WorkDB.Mode.open) as db:
        mutations = [w.mutations[0] for w in db.work_items]
    out = [m for m in mutations if bm.in_spans(m.start_pos, spans)]
    kept = [m for m in mutations if not bm.in_spans(m.start_pos, spans)]
    lines = ANNOTATED.splitlines()
    assert out and kept
    for m in out:  # an operator inside an annotation: the text there is a type's
        line, col = m.start_pos
        assert lines[line - 1][col] == "|" and "BitOr" in m.operator_name, m
    # each annotation's "|" gets the operators a value's "|" gets, and all of them are left out
    value_bar = len([m for m in kept if m.start_pos == (6, lines[5].index("| 8"))])
    sites = {m.start_pos for m in out}
    assert value_bar >= 5 and len(out) == value_bar * len(sites) and len(sites) >= 4, (value_bar, sites)
    assert {m.start_pos[0] for m in kept} >= {3, 6, 7, 8}  # the values' mutants are all kept
    assert len(kept) == len(mutations) - len(out)
