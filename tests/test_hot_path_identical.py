"""The per-tick work of the compare study cut, the numbers kept: each compare-style move of
``tests/reference_moves.py`` gives the traces the code before the cut stored (issue 18).

The loop closes through the encoders' floor, so a rounding difference anywhere in the controller,
the simulated link or the plant would sooner or later flip a count and show in these traces; the
comparison is to 1e-12 (relative to each trace's scale), and in practice bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.reference_moves import DATA, MOVES, run


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


def test_the_reference_holds_every_move(reference: dict[str, np.ndarray]) -> None:
    names = {k.split("/")[0] for k in reference}
    assert names == set(MOVES)


@pytest.mark.parametrize("name", sorted(MOVES))
def test_a_compare_move_computes_what_it_did_before(name: str, reference: dict[str, np.ndarray]) -> None:
    now = run(name)
    stored = {k.split("/", 1)[1]: v for k, v in reference.items() if k.startswith(name + "/")}
    assert set(now) == set(stored), name
    for key, ref in stored.items():
        got = now[key]
        assert got.shape == ref.shape, f"{name} {key}: {got.shape} samples, stored {ref.shape}"
        scale = max(1.0, float(np.max(np.abs(ref))))
        off = np.flatnonzero(np.abs(got - ref).ravel() > 1e-12 * scale)
        assert off.size == 0, (
            f"{name} {key}: {off.size} samples differ, the first at {off[0]}: "
            f"{got.ravel()[off[0]]!r} against {ref.ravel()[off[0]]!r}"
        )
