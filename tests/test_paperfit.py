"""``scara paperfit``: the paper's numbers as data, the metric, the free parameters, the JSON."""

import math

import pytest

from sim_backend.physics.robots import ROBOT2_GUESS
from tools.studies import paperfit
from tools.studies.table2 import PAPER_TABLE2


def test_paper_cells_are_table2_with_their_printed_precision():
    cells = paperfit.paper_cells()
    scored = [c for c in cells if c.get("scored") is not False]
    assert len(scored) == 16
    by_name = {c["name"]: c for c in cells}
    assert by_name["robot2/original/settling_ms"]["paper"] == {"value": 611.0, "uncertainty": 0.5}
    assert by_name["robot1/smoother/amplitude_mm"]["paper"] == {"value": 0.153, "uncertainty": 0.0005}
    # The completion cost and the period are inputs of the simulator: listed, not scored.
    assert by_name["completion_time_increase_percent"]["scored"] is False
    assert by_name["dominant_period_counts"]["paper"]["value"] == 565.0
    for r in PAPER_TABLE2:
        for p in PAPER_TABLE2[r]:
            assert f"{r}/{p}/amplitude_mm" in by_name


def test_cell_distance_uses_the_printed_uncertainty_and_floors_settling():
    assert paperfit.cell_distance(0.1535, 0.153, 0.0005, False) == 0.0  # within the last digit
    assert paperfit.cell_distance(0.306, 0.153, 0.0005, False) == pytest.approx(
        math.log(2) - math.log1p(0.0005 / 0.153)
    )
    # Never left the band: one loop period, far from the paper's 80 ms.
    assert paperfit.cell_distance(None, 80.0, 0.5, True) == pytest.approx(
        math.log(80.0) - math.log1p(0.5 / 80.0)
    )


def test_baseline_is_the_unfitted_model_and_inside_the_ranges():
    robot2 = paperfit.make_robot("robot2", paperfit.baseline_params("robot2"))
    for key in ("c1", "c2", "k1", "k2"):
        assert getattr(robot2.belts, key) == pytest.approx(getattr(ROBOT2_GUESS.belts, key), rel=1e-12)
    assert robot2.effects.tooth_strength_nm == ROBOT2_GUESS.effects.tooth_strength_nm
    for r in paperfit.ROBOT_NAMES:
        values = paperfit.baseline_params(r)
        for f in paperfit.FREE:
            assert f.lo <= values[f.name] <= f.hi, (r, f.name)


@pytest.mark.slow
def test_paperfit_document(monkeypatch):
    monkeypatch.setattr(paperfit, "SEARCH_STEPS", ((2.0, 1),))
    monkeypatch.setattr(
        paperfit, "GRID", {"damping_scale": (0.5,), "stiffness_scale": (1.0,), "tooth_strength_nm": (0.02,)}
    )
    lines = []
    doc = paperfit.run_paperfit(fit_positions=1, positions=1, workers=2, log=lines.append)
    assert lines and lines[0].startswith("paperfit: baseline and a 1-point grid")
    assert doc["metric"] == paperfit.METRIC
    assert len(doc["cells"]) == 18
    for c in doc["cells"]:
        assert {"name", "paper", "baseline", "extended", "held_out"} <= set(c)
    held = [c for c in doc["cells"] if c["held_out"]]
    assert len(held) == 8 and all(c["name"].split("/")[1] in paperfit.HELD_OUT_PRESETS for c in held)
    # The servo card's Ki is one value for both robots: listed once, not per robot.
    assert "ki" in doc["free_parameters"] and "robot1.ki" not in doc["free_parameters"]
    assert doc["settling_band"] == {
        "reading": "half-width",
        "half_width_mm": 0.12,
        "set": doc["settling_band"]["set"],
    }
    for name, f in doc["free_parameters"].items():
        assert f["range"][0] <= f["value"] <= f["range"][1], name
        assert f["reason"]
    ho = doc["held_out"]
    assert ho["baseline_distance"] > 0 and ho["extended_distance"] >= 0
    # The fit can only improve the fit cells on the positions it searched; on the report's
    # positions it is measured, not assumed.
    assert set(doc["fit"]) == {"baseline_distance", "extended_distance"}


def test_robot2_is_the_fitted_arm_within_the_ranges():
    from sim_backend.physics.robots import ROBOT2, ROBOT2_FIT

    fitted = paperfit.make_robot("robot2", ROBOT2_FIT)
    assert fitted.belts == ROBOT2.belts and fitted.effects == ROBOT2.effects
    for f in paperfit.FREE:  # the shared servo-card Ki stays the standard one (not adopted)
        value = ROBOT2_FIT.get(f.name, paperfit.baseline_params("robot2")[f.name])
        assert f.lo <= value <= f.hi, f.name


def test_the_peak_to_peak_band_reading_is_half_the_half_width_and_settles_later():
    from sim_backend.physics.robots import ROBOT1
    from tools.runners.standard import stop_positions_counts
    from tools.studies.table2 import Job, run_one

    assert paperfit.BANDS_MM == {"half-width": 0.12, "peak-to-peak": 0.06}
    stop = stop_positions_counts(ROBOT1, n=1)[0]
    wide = run_one(Job("robot1", "original", stop))
    narrow = run_one(Job("robot1", "original", stop, band_mm=paperfit.BANDS_MM["peak-to-peak"]))
    assert narrow.amplitude_mm == wide.amplitude_mm  # the band changes settling only
    assert narrow.settling_ms > wide.settling_ms > 0.0


def test_the_extra_mode_is_off_in_the_baseline_and_set_by_its_values():
    base = paperfit.baseline_params("robot1")
    assert "extra_mode_gain" not in base
    assert paperfit.make_robot("robot1", base).effects.extra_mode_gain == 0.0
    values = {**base, "extra_mode_hz": 8.0, "extra_mode_gain": 1e-6}
    effects = paperfit.make_robot("robot1", values).effects
    assert (effects.extra_mode_hz, effects.extra_mode_gain) == (8.0, 1e-6)
    for f in paperfit.EXTRA:
        assert f.lo < f.hi and not f.shared and f.reason
    for name, grid in paperfit.EXTRA_GRID.items():
        f = next(x for x in paperfit.EXTRA if x.name == name)
        assert all(f.lo <= g <= f.hi for g in grid), name


def test_ki_is_one_shared_value_inside_its_range():
    (ki,) = [f for f in paperfit.FREE if f.shared]
    assert ki.name == "ki" and paperfit.SHARED == ("ki",)
    assert all(ki.lo <= g <= ki.hi for g in paperfit.SHARED_GRID["ki"])
    assert [paperfit.baseline_params(r)["ki"] for r in paperfit.ROBOT_NAMES] == [1.0, 1.0]
