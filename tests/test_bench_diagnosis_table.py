"""``scara bench diagnosis``'s table: rows are summarized per case and a low gain names its noise ceiling."""

from __future__ import annotations

from tools.studies import bench_diagnosis as bd


def _row(effects, seed, named, gain, ceiling=None):
    return {
        "generator": "independent",
        "effects": list(effects),
        "seed": seed,
        "named": sorted(named),
        "all_named": set(effects) <= set(named),
        "false": sorted(set(named) - set(effects)),
        "gain": gain,
        "gain_ceiling": ceiling,
        "errors": {},
        "baseline_errors": {},
        "diagnose_s": 1.0,
        "error": "",
    }


def test_a_set_with_a_finding_below_the_gain_target_is_listed_with_its_ceiling(tmp_path):
    rows = [
        _row(("cubic_stiffness",), 7, ["cubic_stiffness"], 0.15, 0.148),
        _row(("cubic_stiffness",), 8, ["cubic_stiffness"], 0.6, 0.7),
        _row(("cubic_stiffness",), 9, [], 0.0),
        _row((), 7, ["extra_mode"], 0.03),
    ]
    summary = bd.summarize(rows)
    cubic = next(s for s in summary if s["effects"] == ["cubic_stiffness"])
    assert cubic["named_rate"] == 2 / 3 and cubic["failed_seeds"] == [9]
    assert cubic["low_gain"] == [{"seed": 7, "gain": 0.15, "ceiling": 0.148}]
    clean = next(s for s in summary if s["effects"] == [])
    assert clean["clean_rate"] == 0.0 and clean["false_names"] == ["extra_mode"]
    doc = {
        "seeds_per_generator": {"independent": 3},
        "base_seed": 7,
        "wall_s": 1.0,
        "notes": [],
        "summary": summary,
    }
    path = tmp_path / "diagnosis.md"
    path.write_text(
        "# Diagnosis\n\n## Detection rates (`scara bench diagnosis`)\n\nold\n\n## Later\n\nkept\n"
    )
    bd.write_table(path, doc, "scara bench diagnosis --seeds 3")
    text = path.read_text()
    assert "independent cubic_stiffness seed 7: gain 0.150, ceiling 0.148" in text
    assert "independent none seed 7: gain 0.030, ceiling —" in text
    assert "old" not in text and text.endswith("## Later\n\nkept\n")
