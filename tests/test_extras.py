"""The extras split: the core commands run without any extra, a missing extra is one line naming it.

Each probe runs ``scara`` in a fresh interpreter where the extra's modules cannot be imported
(``sys.modules[name] = None``, what Python does for a package that is not installed).
"""

import json
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

from tools import cli
from tools.extras import DIST, EXTRAS, install_hint

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))

PROBE = """
import json, sys
for name in {blocked!r}:
    sys.modules[name] = None
import tools.cli as cli
try:
    code = cli.main({argv!r})
except SystemExit as exc:
    code = exc.code
print(json.dumps({{"code": code, "loaded": sorted(m for m in {blocked!r} if sys.modules.get(m))}}))
"""


def _scara(argv: list[str], blocked: tuple[str, ...], cwd: Path) -> tuple[int, str, list[str]]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(argv=argv, blocked=list(blocked))],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**__import__("os").environ, "PYTHONPATH": str(ROOT)},
        timeout=600,
    )
    last = json.loads(out.stdout.strip().splitlines()[-1])
    return last["code"], out.stderr, last["loaded"]


ALL_EXTRAS = tuple(m for modules in EXTRAS.values() for m in modules)

# (argv, extra): each refused before any work, so SET and the data need not exist
REFUSED = [
    (["console", "--backend", "sim"], "console"),
    (["figures", "out"], "plots"),
    (["identify", "noset", "--plot", "fit.png"], "plots"),
    (["identify", "noset", "--bode", "bode.png"], "plots"),
    (["calibrate", "noset", "--report", "rep"], "plots"),
    (["diagnose", "noset", "--report", "rep"], "plots"),
    (["compare", "--figures", "figs"], "plots"),
    (["frontier", "--plot", "f.png"], "plots"),
    (["diagnose-io", "nodata.csv", "--input", "u", "--output", "y", "--report", "rep"], "plots"),
]


@pytest.mark.parametrize(("argv", "extra"), REFUSED, ids=[" ".join(a[:1] + a[2:3]) for a, _ in REFUSED])
def test_a_missing_extra_is_one_line_naming_it(argv, extra, tmp_path):
    code, err, _ = _scara(argv, EXTRAS[extra], tmp_path)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err  # no traceback
    assert lines[0].startswith(f"scara {argv[0]}: error: ") and install_hint(extra) in lines[0], err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == [], "refused after writing something"


def test_the_hint_names_the_distribution_and_quotes_the_brackets():
    assert DIST == PYPROJECT["project"]["name"]
    assert install_hint("plots") == "pip install 'scara-vibration[plots]'"


def test_every_core_command_parses_without_any_extra(tmp_path):
    """Every command but the console and the figures (which are the extras' own) loads without
    them: a core module that imports matplotlib or textual at the top fails here."""
    core = [cli.command_name(m) for m in cli.SUBCOMMANDS if cli.command_name(m) not in ("console", "figures")]
    for name in core:
        code, err, loaded = _scara([name, "--help"], ALL_EXTRAS, tmp_path)
        assert code == 0, f"scara {name} --help without extras: {err}"
        assert loaded == []


def test_a_core_command_runs_without_any_extra(tmp_path):
    code, err, loaded = _scara(["model", "--json"], ALL_EXTRAS, tmp_path)
    assert code == 0, err
    assert loaded == []


def _top_level(requirement: str) -> set[str]:
    name = requirement.split(";")[0]
    for sep in "<>=~![ ":
        name = name.split(sep)[0]
    wanted = name.lower().replace("_", "-")
    dists = packages_distributions()
    return {
        module
        for module, owners in dists.items()
        if any(o.lower().replace("_", "-") == wanted for o in owners) and not module.startswith("_")
    }


def test_the_extras_in_pyproject_bring_the_modules_tools_extras_names():
    """tools/extras.py's module names against what pip installs for each extra of pyproject.toml
    (read from the installed distributions' own file lists, an independent source)."""
    declared = PYPROJECT["project"]["optional-dependencies"]
    for extra, modules in EXTRAS.items():
        brought = set().union(*(_top_level(r) for r in declared[extra]))
        assert set(modules) <= brought, (extra, modules, brought)


def test_the_test_extra_pulls_every_part_and_the_core_pulls_none():
    declared = PYPROJECT["project"]["optional-dependencies"]
    self_ref = [r for r in declared["test"] if r.startswith(DIST + "[")]
    assert len(self_ref) == 1
    pulled = set(self_ref[0].split("[", 1)[1].rstrip("]").split(","))
    assert set(EXTRAS) <= pulled
    core = set().union(*(_top_level(r) for r in PYPROJECT["project"]["dependencies"]))
    assert not core & set(ALL_EXTRAS), core & set(ALL_EXTRAS)
