"""Diagnoses of fresh independent 48-run sets with the simulation's own tanh and with the C
library's (``bench_simulate.library_tanh``, the kernel as it was): the findings and every number
of ``diagnose --json`` compared (issue 18; docs/benchmarks.md, "The friction's tanh").

A number's change is relative to its own size, a joint's friction level's to the larger of the
two joints' levels (the joint without friction fits ~1e-12 N m, whose own relative change means
nothing). ``python -m tools.studies.tanh_diagnoses --sets 18`` prints one JSON line per set and
a summary; seeds are ``base_seed + k``, the cases cycle through CASES."""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

CASES: tuple[tuple[str, ...], ...] = (
    (),
    ("coulomb_friction",),
    ("cubic_stiffness",),
    ("payload_change",),
    ("coulomb_friction", "cubic_stiffness"),
    ("tooth_engagement", "coulomb_friction"),
)


def _leaves(x: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _leaves(v, f"{path}/{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, x


def compare_docs(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The findings of two ``diagnose --json`` documents and their numbers' largest relative change."""
    la, lb = dict(_leaves(a)), dict(_leaves(b))
    worst, where, other = 0.0, "", []
    for path, v in la.items():
        w = lb.get(path)
        if isinstance(v, float) and isinstance(w, float):
            size = max(abs(v), abs(w))
            if "/friction_nm/" in path:  # against the larger joint's level
                parent = path.rsplit("/", 1)[0]
                size = max(abs(la.get(f"{parent}/{j}", 0.0)) for j in ("theta2", "thetat"))
            rel = abs(v - w) / size if size > 0 else 0.0
            if rel > worst:
                worst, where = rel, path
        elif v != w:
            other.append(path)
    names = [sorted(f["effect"] for f in d["findings"]) for d in (a, b)]
    return {
        "findings": names[0],
        "same_findings": names[0] == names[1] and la.keys() == lb.keys() and not other,
        "max_rel": worst,
        "where": where,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", type=int, default=18)
    ap.add_argument("--base-seed", type=int, default=None)
    args = ap.parse_args(argv)
    from tools.blas import limit_blas_threads

    limit_blas_threads()
    import numpy as np

    from sim_backend.analysis.diagnosis import diagnose, extensions
    from sim_backend.analysis.identify import TRAIN_FRACTION
    from tools.reports.identify import load
    from tools.studies.bench_diagnosis import load_independent
    from tools.studies.bench_simulate import example_steps, library_tanh

    st, x0 = example_steps(np.random.default_rng(0), runs=2, samples=10)
    with library_tanh():  # both kernels compiled (or loaded) before the first set is timed
        extensions._propagate([st], [x0])
    extensions._propagate([st], [x0])
    plant = load_independent()
    if plant is None:
        print("the independent plant (tests/independent_plant.py) is absent", file=sys.stderr)
        return 1
    base_seed = secrets.randbits(31) if args.base_seed is None else args.base_seed
    rows = []
    for k in range(args.sets):
        seed, effects = base_seed + k, CASES[k % len(CASES)]
        with tempfile.TemporaryDirectory() as d:
            plant.make_set(Path(d), seed, effects, runs=48)
            mset = load(Path(d))
            t0 = time.process_time()
            with library_tanh():
                before = diagnose(mset, TRAIN_FRACTION, 0).as_json()
            t1 = time.process_time()
            after = diagnose(mset, TRAIN_FRACTION, 0).as_json()
            t2 = time.process_time()
        row = {"seed": seed, "effects": list(effects), **compare_docs(before, after)}
        row["cpu_s"] = {"library tanh": round(t1 - t0, 2), "own tanh": round(t2 - t1, 2)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {
        "base_seed": base_seed,
        "sets": len(rows),
        "same_findings": sum(r["same_findings"] for r in rows),
        "max_rel": max(r["max_rel"] for r in rows),
        "where": max(rows, key=lambda r: r["max_rel"])["where"],
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
