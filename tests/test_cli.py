"""The ``scara`` command imports only what the command it runs needs."""

import json
import subprocess
import sys

PROBE = """
import json
import sys
import tools.cli as cli
try:
    cli.main({argv!r})
except SystemExit:
    pass
heavy = {heavy!r}
print(json.dumps(sorted(m for m in heavy if m in sys.modules)))
"""


HEAVY = ("numpy", "scipy", "matplotlib", "textual", "canopen", "pymodbus")


def _loaded(argv: list[str], heavy: tuple[str, ...] = HEAVY) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(argv=argv, heavy=heavy)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_help_imports_no_heavy_library():
    assert _loaded(["--help"]) == []


def test_a_command_imports_only_its_own_libraries():
    loaded = _loaded(["run", "--help"])
    assert "textual" not in loaded and "matplotlib" not in loaded


def test_bench_imports_the_mutation_runner_only_to_run_it():
    assert _loaded(["bench", "--help"], ("tools.studies.bench_mutation",)) == []


def test_every_command_is_listed_and_parses(capsys):
    from tools import cli

    parser = cli.build_parser()
    names = set(parser._subparsers._group_actions[0].choices)  # noqa: SLF001
    assert names == {cli.command_name(m) for m in cli.SUBCOMMANDS}
    assert all(cli.summary(m) for m in cli.SUBCOMMANDS)


def test_version_comes_from_the_package_metadata(capsys):
    from importlib.metadata import version

    import pytest

    from tools import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"scara-vibration {version('scara-vibration')}"


def test_diagnose_help_imports_no_analysis():
    """The diagnosis' libraries (NumPy, SciPy's signal and stats, Numba) load in its run(), not
    for its help (issue 18: about 1 s of CPU at start-up)."""
    loaded = _loaded(["diagnose", "--help"], (*HEAVY, "numba", "sim_backend.analysis"))
    assert loaded == []
