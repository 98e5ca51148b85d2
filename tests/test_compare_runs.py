"""``compare.map_runs``: a sweep's job already run (``--choose``'s stops, ``--floor``'s chosen
move) is taken from the runs kept, not run again; every other job runs once, in order."""

from __future__ import annotations

import pytest

from tools.studies import compare
from tools.studies.outcome import MoveOutcome, StopRun


def test_a_job_already_run_is_not_run_again(monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[compare.Job] = []

    def fake_map(fn, jobs, workers=None, progress=None):  # each run numbered by its order
        out = []
        for job in jobs:
            ran.append(job)
            out.append(StopRun(*job, MoveOutcome(float(len(ran)), 0.0, 0.5, True)))
        return out

    monkeypatch.setattr(compare, "map_jobs", fake_map)
    monkeypatch.setattr(compare, "_warm", lambda jobs: None)  # no plant for faked runs
    runs: dict[compare.Job, StopRun] = {}
    first_jobs = [("robot1", "original", c, 39005) for c in compare.CONDITIONS]
    first = compare.map_runs(first_jobs, runs=runs)
    new = ("robot1", "zv", "nominal", 39005)
    second_jobs = [first_jobs[2], new, first_jobs[0], new]
    second = compare.map_runs(second_jobs, runs=runs)
    assert ran == [*first_jobs, new]  # the new job once, the others not again
    assert [r.outcome.amplitude_mm for r in first] == [1.0, 2.0, 3.0]
    assert [r.outcome.amplitude_mm for r in second] == [3.0, 4.0, 1.0, 4.0]
    assert [(r.robot, r.method, r.condition, r.stop_counts) for r in second] == second_jobs
    # without a dict of runs: every job runs (the default study has no repeated job)
    assert len(compare.map_runs(first_jobs)) == 3 and ran[-3:] == first_jobs
