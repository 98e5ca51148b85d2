"""The per-tick work of the compare study cut, the numbers kept: each compare-style move of
``tests/reference_moves.py`` gives the traces the code before the cut stored (issue 18).

The loop closes through the encoders' floor, so a rounding difference anywhere in the controller,
the simulated link or the plant would sooner or later flip a count and show in these traces; the
comparison is to 1e-12 (relative to each trace's scale).  The NumPy form of the plant gives
them bit for bit; the compiled one sums its products in another order, within 2e-16 of the
laser's scale (measured: at most 1.1e-13 mm on traces reaching 800 mm), every command, torque and
count the same.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_backend.physics import plant as plant_module
from tests.reference_moves import DATA, MOVES, run


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


def test_the_reference_holds_every_move(reference: dict[str, np.ndarray]) -> None:
    names = {k.split("/")[0] for k in reference}
    assert names == set(MOVES)


#: The plant's linear tick: compiled (``plant_kernel``, products summed in index order) where
#: Numba is installed, and the NumPy form (BLAS), which is the stored code's arithmetic.
FORMS = ["numpy"] + (["compiled"] if plant_module.compiled_linear_step() is not None else [])


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("name", sorted(MOVES))
def test_a_compare_move_computes_what_it_did_before(
    name: str, form: str, reference: dict[str, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    if form == "numpy":
        monkeypatch.setattr(plant_module, "linear_step", None)
    stored = {k.split("/", 1)[1]: v for k, v in reference.items() if k.startswith(name + "/")}
    kernel = (stored["kernel_times_s"], stored["kernel_amplitudes"]) if "kernel_times_s" in stored else None
    now = run(name, kernel)
    assert set(now) == set(stored), name
    for key, ref in stored.items():
        got = now[key]
        assert got.shape == ref.shape, f"{name} {key}: {got.shape} samples, stored {ref.shape}"
        scale = max(1.0, float(np.max(np.abs(ref))))
        tolerance = 0.0 if form == "numpy" else 1e-12 * scale  # the NumPy form: bit for bit
        off = np.flatnonzero(np.abs(got - ref).ravel() > tolerance)
        assert off.size == 0, (
            f"{name} ({form}) {key}: {off.size} samples differ, the first at {off[0]}: "
            f"{got.ravel()[off[0]]!r} against {ref.ravel()[off[0]]!r}"
        )
