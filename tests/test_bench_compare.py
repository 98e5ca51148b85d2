"""``scara bench compare``'s pieces (no timing asserted: speed lives in the bench's own output)."""

from __future__ import annotations

from sim_backend.physics.robots import get_robot
from tools.runners.standard import stop_positions_counts
from tools.studies import bench
from tools.studies.bench_compare import STAGES, _stages


def test_every_stage_of_a_compare_move_is_timed() -> None:
    stop = stop_positions_counts(get_robot("robot1"))[3]
    stages = _stages("robot1", "original", stop)
    assert set(stages) == set(STAGES) and all(v > 0 for v in stages.values()), stages


def test_the_section_lists_each_plant_form_with_its_stages(tmp_path) -> None:
    row = {"form": "NumPy form", "move_cpu_ms": 40.0, "ratio": 1.0, "stages_us": {s: 1.5 for s in STAGES}}
    doc = {"load": 2.5, "robot": "robot1", "methods": ["original"], "moves": 3, "rows": [row]}
    page = tmp_path / "benchmarks.md"
    bench.write_section(str(page), "compare", doc, "scara bench compare --doc X")
    text = page.read_text()
    assert "| NumPy form | 40.0 | 1.0 | 1.5 | 1.5 | 1.5 | 1.5 | 1.5 | 1.5 |" in text
    assert "load average 2.5" in text and text.count("scara bench compare: begin") == 1
