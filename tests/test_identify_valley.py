"""The baseline fit's valley crossing (``identify.fit_projected``: BFGS after ``LM_MAX_NFEV``
Levenberg-Marquardt evaluations, then Levenberg-Marquardt again) reaches the minimum of
Levenberg-Marquardt alone, on fresh two-inertia sets of the independent plant
(``tests/independent_plant.py``, a payload on some runs: one model fitted to both groups, the
case whose search crawled). The crossing is forced after 5 evaluations here (20 in the fit), so
it starts further from the minimum on every draw. Seed in the message; the measured rate is in
docs/benchmarks.md."""

from __future__ import annotations

import secrets

from sim_backend.analysis import identify
from sim_backend.measurement import read_set
from tests import independent_plant as ip

RUNS = 24


Fits = tuple[identify.Identification, identify.Identification]


def fit_both(tmp_path, seed: int, evaluations: int = 5) -> Fits:
    """(with the crossing after ``evaluations``, by Levenberg-Marquardt alone) of one fresh set."""
    ip.make_set(tmp_path / "set", seed, ("payload_change",), runs=RUNS)
    mset = read_set(tmp_path / "set")
    keep = identify.LM_MAX_NFEV
    try:
        identify.LM_MAX_NFEV = evaluations
        crossed = identify.identify(mset)
        identify.LM_MAX_NFEV = 100_000
        alone = identify.identify(mset)
    finally:
        identify.LM_MAX_NFEV = keep
    return crossed, alone


def test_valley_crossing_reaches_levenberg_marquardts_minimum(tmp_path) -> None:
    seed = secrets.randbits(32)
    crossed, alone = fit_both(tmp_path, seed)
    msg = (
        f"seed {seed}: crossed {crossed.belts} (LM {crossed.nfev_lm}, BFGS {crossed.nfev_bfgs}), "
        f"alone {alone.belts} (LM {alone.nfev_lm})"
    )
    assert abs(crossed.residual_rms_rad / alone.residual_rms_rad - 1) < 1e-6, msg
    for k in identify.PARAM_NAMES:
        a, b = getattr(crossed.belts, k), getattr(alone.belts, k)
        assert abs(a - b) <= 0.02 * alone.std_errors[k], f"{msg}: {k} {a} vs {b} (se {alone.std_errors[k]})"
