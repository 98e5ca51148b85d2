"""Per-draw failure rate of fresh-seed tests: run a test function over many fresh seeds.

    python tests/draw_rates.py --draws 1000 tests/test_iodata.py::test_two_mode_system_is_recovered

Not a test (pytest does not collect it). It calls the test function directly with the arguments
it takes: ``seed`` (a fresh seed per draw), ``draw`` (0), ``tmp_path`` (a fresh folder); a test
that needs another fixture is refused. Prints, per test, the draws, the failures with their seeds
and the rate, with the 95 % upper bound of the rate (Clopper-Pearson) -- the figure quoted in
docs/testing.md. Run it under ``nice -n 15`` on a shared machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import itertools
import secrets
import sys
import tempfile
import traceback
import warnings
from pathlib import Path

import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
SUPPORTED = {"seed", "draw", "tmp_path", "monkeypatch"}


def upper_bound(failures: int, draws: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of a binomial rate."""
    if failures >= draws:
        return 1.0
    return float(stats.beta.ppf(confidence, failures + 1, draws - failures))


def load(spec: str):
    file, name = spec.split("::")
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    mod_spec = importlib.util.spec_from_file_location(Path(file).stem, ROOT / file)
    assert mod_spec is not None and mod_spec.loader is not None
    module = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(module)
    fn = getattr(module, name)
    unknown = set(inspect.signature(fn).parameters) - SUPPORTED - set(_grid(fn)[0])
    if unknown:
        raise SystemExit(f"{spec}: needs fixtures {sorted(unknown)} (supported: {sorted(SUPPORTED)})")
    return module, fn


def _grid(fn) -> tuple[list[str], list[tuple]]:
    """The names and every combination of values of the function's parametrize marks."""
    names: list[str] = []
    axes: list[list[tuple]] = []
    for mark in getattr(fn, "pytestmark", []):
        if mark.name != "parametrize":
            continue
        argnames, values = mark.args[0], mark.args[1]
        these = [a.strip() for a in argnames.split(",")] if isinstance(argnames, str) else list(argnames)
        names += these
        axes.append([tuple(v) if len(these) > 1 else (v,) for v in values])
    return names, [tuple(x for part in combo for x in part) for combo in itertools.product(*axes)]


def measure(spec: str, draws: int) -> tuple[int, list[tuple[int, str]]]:
    module, fn = load(spec)
    params = inspect.signature(fn).parameters
    names, grid = _grid(fn)
    failures: list[tuple[int, str]] = []
    for _ in range(draws):
        seed = secrets.randbits(32)
        if "seed" not in params and hasattr(module, "SEED"):
            module.SEED = seed
        try:
            for values in grid:
                kwargs: dict = {"seed": seed, "draw": 0, **dict(zip(names, values, strict=True))}
                with (
                    tempfile.TemporaryDirectory() as tmp,
                    warnings.catch_warnings(),
                    pytest.MonkeyPatch.context() as mp,
                ):
                    warnings.simplefilter("ignore")
                    kwargs["tmp_path"], kwargs["monkeypatch"] = Path(tmp), mp
                    fn(**{k: v for k, v in kwargs.items() if k in params})
        except Exception as exc:  # an assertion or an error: both fail the test
            where = dict(zip(names, values, strict=True))
            failures.append((seed, f"{where} " + "".join(traceback.format_exception_only(exc)).strip()[:300]))
    return draws, failures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tests", nargs="+", help="FILE::FUNCTION")
    p.add_argument("--draws", type=int, default=200)
    args = p.parse_args(argv)
    for spec in args.tests:
        n, failures = measure(spec, args.draws)
        print(
            f"{spec}: {len(failures)} failures in {n} fresh draws "
            f"({100 * len(failures) / n:.2f} %, "
            f"95 % upper bound {100 * upper_bound(len(failures), n):.2f} %)",
            flush=True,
        )
        for seed, text in failures:
            print(f"  seed {seed}: {text}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
