"""The every-mode target of the modal analysis over consecutive seeds, this project's answer only.

``python -m tools.studies.modal_rate FIRST COUNT`` draws the structures of
``tests/test_modal.py::test_every_mode_of_many_mode_structures`` (``draw``: 8-15 modes 2-60 Hz,
1-3 close pairs, damping 0.5-5 %, 3 accelerometers, a force multisine, 3 periods of 8192 samples
at 256 Hz, 2 % output and 0.5 % input noise) for seeds FIRST .. FIRST + COUNT - 1, runs
``engine.analyse`` over 1-80 Hz and scores the modes against the truth (``bench_modal.score``).
It prints one JSON line per seed (the truth and the modes found) and then the totals: sets on
target (every mode within 1 % in frequency and 20 % in damping, at most one spurious), modes
accurate, spurious modes, the worst set. The peers are in ``scara bench modal``; this is the
long measurement of the rate the test asserts, and slow (5-60 s a set), so run it under nice.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from sim_backend.analysis.modal import engine, synth
from tools.studies.bench_modal import Score, score


def draw(seed: int) -> synth.Record:
    """The test's structure and record for one seed."""
    rng = np.random.default_rng(seed)
    structure = synth.random_structure(rng)
    return synth.multisine_record(rng, structure, period=8192, periods=3)


def one(seed: int) -> tuple[Score, dict[str, object]]:
    rec = draw(seed)
    result = engine.analyse(rec.u, rec.y, rec.ts, band=(1.0, 80.0))
    truth = [
        (float(f), float(z))
        for f, z in zip(rec.structure.frequency, rec.structure.damping_ratio, strict=True)
    ]
    found = [(m.frequency, m.damping_ratio) for m in result.modes]
    sc = score(found, truth)
    return sc, {"seed": seed, "score": sc.__dict__, "truth": truth, "found": found}


def on_target(s: Score) -> bool:
    return s.accurate == s.truth and s.spurious <= 1


def main(argv: list[str]) -> int:
    first, count = int(argv[0]), int(argv[1])
    scores = []
    with engine._one_blas_thread():
        for seed in range(first, first + count):
            s, row = one(seed)
            scores.append(s)
            print(json.dumps(row), flush=True)
    print(
        f"seeds {first}-{first + count - 1}: {sum(map(on_target, scores))}/{count} sets on target; "
        f"{sum(s.accurate for s in scores)}/{sum(s.truth for s in scores)} modes accurate; "
        f"{sum(s.spurious for s in scores)} spurious (worst set {max(s.spurious for s in scores)}, "
        f"{sum(s.spurious > 0 for s in scores)} sets with any)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
