"""The sweeps' pool sizes itself to the free cores (``tools.studies.parallel.free_cores``): the
affinity mask less the other tasks the kernel has running, read a few times; and the load
benchmark's ratio to perfect sharing (``tools.studies.bench_load``)."""

from __future__ import annotations

import pytest

from tools.studies import bench_load, parallel


@pytest.fixture
def four_cores(monkeypatch):
    monkeypatch.setattr(parallel.os, "sched_getaffinity", lambda _pid: {0, 1, 2, 3})
    monkeypatch.setattr(parallel, "RUNNING_GAP_S", 0.0)


def running(monkeypatch, reads):
    it = iter(reads)
    monkeypatch.setattr(parallel, "running_tasks", lambda: next(it))


def test_an_idle_machine_gives_every_core_of_the_mask(four_cores, monkeypatch):
    running(monkeypatch, [1] * parallel.RUNNING_SAMPLES)  # only the reading thread runs
    assert parallel.free_cores() == 4


def test_each_other_running_task_takes_a_core_and_one_is_always_left(four_cores, monkeypatch):
    running(monkeypatch, [2, 2, 2, 2, 2])  # a second copy of a sweep beside this one
    assert parallel.free_cores() == 3
    running(monkeypatch, [30] * 5)  # a loaded machine
    assert parallel.free_cores() == 1


def test_one_read_is_a_moment_the_median_of_the_reads_counts(four_cores, monkeypatch):
    running(monkeypatch, [9, 1, 1, 3, 1])  # a burst in one read
    assert parallel.free_cores() == 4
    running(monkeypatch, [1, 3, 3, 3, 1])
    assert parallel.free_cores() == 2


def test_the_kernels_count_is_read_here():
    assert parallel.running_tasks() >= 1  # this thread, reading it


def test_a_sweep_asks_the_free_cores_once_and_one_job_not_at_all(monkeypatch):
    asked = []
    monkeypatch.setattr(parallel, "free_cores", lambda: asked.append(1) or 1)
    assert parallel.map_jobs(abs, [-1, -2, 3]) == [1, 2, 3] and asked == [1]
    assert parallel.map_jobs(abs, [-4]) == [4] and asked == [1]  # one job: no pool to size


def test_the_ratio_to_sharing_of_a_job_on_every_core():
    """Alone on 2 cores a pool uses both (CPU 2 x wall): beside a copy the cores shared perfectly
    give twice its wall time, the ratio's floor; a one-core job's sharing is its time alone."""
    assert bench_load.shared_s(5.0, 9.6, 2) == pytest.approx(9.6)
    assert bench_load.shared_s(5.0, 4.8, 2) == 5.0  # one core: beside a copy, the other core
    assert bench_load.shared_s(5.0, 4.8, 1) == pytest.approx(9.6)
    doc = {
        "cores": 2,
        "ratio_target": 1.3,
        "jobs": {
            "table2": {
                "command": "scara table2 --json",
                "idle_s": 5.0,
                "beside_a_copy_s": 10.5,
                "ratio": 2.1,
                "cpu_alone_s": 9.6,
                "cpu_beside_s": 9.9,
                "cpu_ratio": 1.03,
                "cores_used_alone": 1.92,
                "shared_s": 9.6,
                "ratio_to_sharing": 1.09,
                "met": False,
            }
        },
    }
    text = "\n".join(bench_load.load_markdown(doc, "scara bench load"))
    assert "| 2.1 | 9.6 / 9.9 | 1.03 | 1.92 | 9.6 | 1.09 | not met |" in text, text
