"""The rotated held-out test (``gain.Rotation``) against the single split: size on clean sets, power
on weak effects, on the independent plant (``tests/independent_plant.py``).

``python -m tools.studies.rotation_power run CASE BASE_SEED N OUT.jsonl [RUNS [EXTS]]``: for seeds
BASE_SEED .. BASE_SEED + N - 1 an independent set of CASE is made (``none``; ``payload_weak``, a
payload of 0.5-1.5 g (``WEAK_PAYLOAD_KG``) on 30-70 % of the runs, about a hundredth of the
plant's own 50-200 g; or any case of
``scara bench diagnosis``), RUNS runs (default 24), and identified as ``diagnose`` does. Each
extension of EXTS (comma-separated, default ``payload_random,coulomb_friction,cubic_stiffness``;
``payload_random``: a payload on a random half of the runs, a wrong grouping on a set without one;
``payload_true``: on the set's true heavier runs) is fitted on the single split's training runs
and compared with Eq. (5) twice: on the single split's held-out runs (``gain.compare``) and rotated
over every run (``Rotation.compare``), the rotation computed whatever the single split says, so the
rows give the rotated test's own size and power. One JSON row per set and extension: each test's
p, gain and significance, whether the single split left it open (``gain.undecided``) and what
``diagnose``'s rule decides (the single split, or the rotation where it is open).

``python -m tools.studies.rotation_power table OUT.jsonl [...]``: per case and extension, how many
sets each test calls significant (single, rotated always, the rule) with a one-sided 95 % binomial
upper bound. Not part of CI.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as sps

WEAK_PAYLOAD_KG = (0.0005, 0.0015)
FEW_FRACTION = 0.15  # payload_few: the plant's payload on 15 % of the runs
DEFAULT_EXTS = ("payload_random", "coulomb_friction", "cubic_stiffness")


def _plant() -> Any:
    from tools.studies.bench_diagnosis import load_independent

    mod = load_independent()
    if mod is None:
        raise SystemExit("the independent plant (tests/independent_plant.py) is absent")
    return mod


def make(folder: Path, case: str, seed: int, runs: int) -> Any:
    """One independent set of ``case`` in ``folder``; its truth."""
    ip = _plant()
    if case in ("payload_weak", "payload_few"):
        draw = ip.draw_effect

        def weak(effect: str, rng: np.random.Generator) -> dict:
            out = dict(draw(effect, rng))
            if effect == "payload_change" and case == "payload_weak":
                out["mass_kg"] = float(rng.uniform(*WEAK_PAYLOAD_KG))
            if effect == "payload_change" and case == "payload_few":
                out["fraction"] = FEW_FRACTION
            return out

        ip.draw_effect = weak
        try:
            return ip.make_set(folder, seed, ("payload_change",), runs=runs)
        finally:
            ip.draw_effect = draw
    effects = () if case == "none" else tuple(case.split("+"))
    return ip.make_set(folder, seed, effects, runs=runs)


def compare_both(base: Any, ext_name: str, truth: Any, rng: np.random.Generator) -> dict[str, Any]:
    """Single-split and rotated comparison of one extension against Eq. (5)."""
    from sim_backend.analysis.diagnosis import extensions, gain

    ref = extensions.baseline_model(base)
    if ext_name == "payload_random":
        all_runs = [r.run for r in base.train + base.test]
        heavier = frozenset(int(v) for v in rng.choice(all_runs, size=len(all_runs) // 2, replace=False))
        spec = extensions.ModelSpec(heavier_runs=heavier)
    elif ext_name == "payload_true":
        spec = extensions.ModelSpec(heavier_runs=frozenset(truth.payload_runs))
    else:
        spec = extensions.ModelSpec().with_effect(ext_name, {})
    t0 = time.process_time()
    fm = extensions.fit_model(base, spec, ref)
    lin_r, y_r = gain.fitted_arrival(base, ref, base.test)
    lin_e, y_e = gain.fitted_arrival(base, fm, base.test, (lin_r,))
    single = gain.compare(ext_name, base, ref, fm, y_r, y_e, gain.METRIC_DYNAMICS)
    t1 = time.process_time()
    rot = gain.Rotation(base).compare(ext_name, ref, fm, (y_r, y_e, lin_r, lin_e))
    t2 = time.process_time()
    open_ = gain.undecided(single)
    rule = single.significant or bool(open_ and rot is not None and rot.significant)
    rotated = None
    if rot is not None:
        rotated = {"p": rot.p_value, "gain": rot.relative_improvement, "sig": rot.significant}
    return {
        "ext": ext_name,
        "single": {"p": single.p_value, "gain": single.relative_improvement, "sig": single.significant},
        "rotated": rotated,
        "undecided": open_,
        "rule": rule,
        "cpu_single_s": round(t1 - t0, 2),
        "cpu_rotation_s": round(t2 - t1, 2),
    }


def run(case: str, base_seed: int, n: int, out: Path, runs: int, exts: tuple[str, ...]) -> None:
    from sim_backend.analysis.identify import identify
    from sim_backend.measurement import read_set

    with open(out, "a", encoding="utf-8") as fh:
        for seed in range(base_seed, base_seed + n):
            with tempfile.TemporaryDirectory() as tmp:
                folder = Path(tmp) / "set"
                truth = make(folder, case, seed, runs)
                base = identify(read_set(folder))
            rng = np.random.default_rng(seed)
            for ext in exts:
                try:
                    row = compare_both(base, ext, truth, rng)
                except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                    row = {"ext": ext, "error": str(exc)}
                row |= {"case": case, "seed": seed, "runs": runs}
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                print(json.dumps(row), flush=True)


def upper_bound(k: int, n: int, level: float = 0.95) -> float:
    """One-sided binomial (Clopper-Pearson) upper bound on a rate of k in n."""
    return 1.0 if k >= n else float(sps.beta.ppf(level, k + 1, n - k))


def table(paths: list[Path]) -> None:
    rows = [json.loads(line) for p in paths for line in p.read_text().splitlines() if line.strip()]
    keys = sorted({(r["case"], r["runs"], r["ext"]) for r in rows})
    print("| case | runs | extension | sets | single | rotated (always) | rule | rotated gain median |")
    print("|---|---|---|---|---|---|---|---|")
    for case, runs, ext in keys:
        sel = [r for r in rows if (r["case"], r["runs"], r["ext"]) == (case, runs, ext) and "error" not in r]
        n = len(sel)
        if not n:
            continue

        def rate(k: int, n: int = n) -> str:
            return f"{k}/{n} (<= {100 * upper_bound(k, n):.0f} %)"

        ks = sum(r["single"]["sig"] for r in sel)
        kr = sum(bool(r["rotated"] and r["rotated"]["sig"]) for r in sel)
        ku = sum(r["rule"] for r in sel)
        g = [r["rotated"]["gain"] for r in sel if r["rotated"]]
        gm = f"{np.median(g):.3f}" if g else "—"
        print(f"| {case} | {runs} | {ext} | {n} | {rate(ks)} | {rate(kr)} | {rate(ku)} | {gm} |")


def main(argv: list[str]) -> int:
    if len(argv) >= 5 and argv[0] == "run":
        runs = int(argv[5]) if len(argv) > 5 else 24
        exts = tuple(argv[6].split(",")) if len(argv) > 6 else DEFAULT_EXTS
        run(argv[1], int(argv[2]), int(argv[3]), Path(argv[4]), runs, exts)
        return 0
    if len(argv) >= 2 and argv[0] == "table":
        table([Path(p) for p in argv[1:]])
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))


__all__ = ["main", "make", "compare_both", "upper_bound"]
