"""Per-draw failure rate of fresh-seed tests: run a test function over many fresh seeds.

    python tests/draw_rates.py --draws 1000 tests/test_iodata.py::test_two_mode_system_is_recovered

Not a test (pytest does not collect it). It calls the test function directly with the arguments
it takes: ``seed`` (a fresh seed per draw), ``draw`` (0), ``tmp_path`` (a fresh folder); a test
that needs another fixture is refused. Prints, per test, the draws, the failures with their seeds
and the rate, with the 95 % upper bound of the rate (Clopper-Pearson) — the figure quoted in
docs/testing.md. Run it under ``nice -n 15`` on a shared machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import secrets
import sys
import tempfile
import traceback
import warnings
from pathlib import Path

from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
SUPPORTED = {"seed", "draw", "tmp_path"}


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
    unknown = set(inspect.signature(fn).parameters) - SUPPORTED
    if unknown:
        raise SystemExit(f"{spec}: needs fixtures {sorted(unknown)} (supported: {sorted(SUPPORTED)})")
    return fn


def measure(spec: str, draws: int) -> tuple[int, list[tuple[int, str]]]:
    fn = load(spec)
    params = inspect.signature(fn).parameters
    failures: list[tuple[int, str]] = []
    for _ in range(draws):
        seed = secrets.randbits(32)
        kwargs: dict = {"seed": seed, "draw": 0}
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            kwargs["tmp_path"] = Path(tmp)
            try:
                fn(**{k: v for k, v in kwargs.items() if k in params})
            except Exception as exc:  # an assertion or an error: both fail the test
                failures.append((seed, "".join(traceback.format_exception_only(exc)).strip()[:300]))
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
            f"({100 * len(failures) / n:.2f} %, 95 % upper bound {100 * upper_bound(len(failures), n):.2f} %)",
            flush=True,
        )
        for seed, text in failures:
            print(f"  seed {seed}: {text}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
