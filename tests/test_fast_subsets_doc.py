"""docs/testing.md's table of fast subsets is the mutation runner's (``FAST_TESTS``), module by
module, so the documented subset is the one that runs per mutant."""

from __future__ import annotations

import re
from pathlib import Path

from tools.studies.bench_mutation import FAST_TESTS

DOC = Path(__file__).resolve().parents[1] / "docs" / "testing.md"
ROW = re.compile(r"^\| `([^`]+\.py)` \| ((?:`[^`]+` ?)+)\|$")


def test_the_documented_fast_subsets_are_the_runners() -> None:
    documented = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        if m := ROW.match(line.strip()):
            documented[m.group(1)] = tuple("tests/" + t for t in re.findall(r"`([^`]+)`", m.group(2)))
    runner = {module: tests for modules in FAST_TESTS.values() for module, tests in modules.items()}
    assert documented == runner
