"""The plant's discretization tables (issue 18): one [Ad | Bd] array per robot and step, grown in
blocks and bounded, the same matrices as ``arm.discretize`` one by one, and handed to pool workers
so that they start warm."""

from __future__ import annotations

import math
import pickle
import secrets
from dataclasses import replace

import numpy as np

from sim_backend.physics import plant as plant_module
from sim_backend.physics.arm import discretize
from sim_backend.physics.plant import PHI_GRID_RAD, Plant
from sim_backend.physics.robots import ROBOT1
from tools.studies.parallel import map_jobs, warm_plants

SEED = secrets.randbits(32)


def _robot(tag: str):
    return replace(ROBOT1, name=f"cache-test-{tag}-{SEED}")  # a table of its own


def test_warm_up_fills_one_array_equal_to_discretize_point_by_point() -> None:
    plant = Plant(_robot("fill"))
    rng = np.random.default_rng(SEED)
    r0 = float(rng.uniform(0.5, 2.0)) * plant.robot.motor_r.gear_ratio
    points = plant.warm_up(r0, r0 + 0.2)
    table = plant._grid_table
    assert len(table) >= points > 0
    for i in rng.choice(np.flatnonzero(table.have), size=5) + table.lo:
        a, b = plant.continuous(int(i) * PHI_GRID_RAD)
        ad, bd = discretize(a, b, plant.dt / plant.substeps)
        k = table.row(int(i))
        assert k is not None
        np.testing.assert_allclose(table.ab[k][:, : plant.n], ad, rtol=0, atol=1e-12, err_msg=f"seed {SEED}")
        np.testing.assert_allclose(table.ab[k][:, plant.n :], bd, rtol=0, atol=1e-12, err_msg=f"seed {SEED}")


def test_interpolation_between_grid_points_is_the_old_formula() -> None:
    plant = Plant(_robot("interp"))
    rng = np.random.default_rng(SEED)
    phi = float(rng.uniform(0.3, 2.8))
    ad, bd = (m.copy() for m in plant._discrete(phi))
    i = math.floor(phi / PHI_GRID_RAD)
    w = phi / PHI_GRID_RAD - i
    a0, b0 = discretize(*plant.continuous(i * PHI_GRID_RAD), plant.dt)
    a1, b1 = discretize(*plant.continuous((i + 1) * PHI_GRID_RAD), plant.dt)
    np.testing.assert_allclose(ad, a0 + w * (a1 - a0), rtol=0, atol=1e-12, err_msg=f"seed {SEED}")
    np.testing.assert_allclose(bd, b0 + w * (b1 - b0), rtol=0, atol=1e-12, err_msg=f"seed {SEED}")


def test_a_table_grows_both_ways_keeps_its_rows_and_is_bounded() -> None:
    plant = Plant(_robot("grow"))
    table = plant._grid_table
    first = 1000 + int(np.random.default_rng(SEED).integers(0, 500))
    plant._fill(first, first + 3)
    kept = table.ab[table.row(first)].copy()
    plant._fill(first - 700, first - 690)  # below: rows are prepended
    plant._fill(first + 900, first + 905)  # above: appended
    k = table.row(first)
    assert k is not None and np.array_equal(table.ab[k], kept), f"seed {SEED}"
    assert table.have.size <= plant_module.MAX_GRID_POINTS
    far = first + 2 * plant_module.MAX_GRID_POINTS
    plant._fill(far, far + 1)  # past the bound: the table starts again
    assert table.have.size <= plant_module.MAX_GRID_POINTS
    assert table.row(far) is not None and table.row(first) is None


def _rows_at(args: tuple) -> int:
    robot, i = args
    return int(Plant(robot)._grid_table.row(i) is not None)


def test_pool_workers_start_with_the_parents_tables() -> None:
    robot = _robot("pool")
    r0 = 1.5 * robot.motor_r.gear_ratio
    warm_plants([(robot, r0, r0 + 0.1)])
    i = round(robot.phi(r0 + 0.05) / PHI_GRID_RAD)
    assert Plant(robot)._grid_table.row(i) is not None
    snap = pickle.loads(pickle.dumps(plant_module.cache_snapshot()))
    assert any(key[0] == robot for key, _ in snap)
    cold = _robot("cold")
    rows = map_jobs(_rows_at, [(robot, i), (robot, i), (cold, i), (cold, i)], workers=2)
    assert rows == [1, 1, 0, 0]  # the warmed robot's table arrived; an unknown robot's is empty


def test_compare_warms_every_plant_its_moves_use(monkeypatch) -> None:
    """``scara compare``'s parent fills the tables of every belt condition and stroke before its
    pool starts: its moves then compute no matrix exponential, with the outcomes of a cold run."""
    from sim_backend.physics.robots import get_robot
    from tools.runners.standard import stop_positions_counts
    from tools.studies import compare

    stops = stop_positions_counts(get_robot("robot1"), n=16)
    stop = stops[secrets.randbelow(len(stops))]
    jobs = [("robot1", m, c, stop) for m in ("original", "zvd+zvd_fast") for c in compare.CONDITIONS]
    monkeypatch.setattr(plant_module, "_DISCRETE_CACHE", type(plant_module._DISCRETE_CACHE)())
    cold = [compare._one(j).outcome for j in jobs]
    monkeypatch.setattr(plant_module, "_DISCRETE_CACHE", type(plant_module._DISCRETE_CACHE)())
    compare._warm(jobs)
    missed: list[int] = []
    fill = Plant._fill

    def spy(self: Plant, first: int, last: int) -> None:
        missed.extend(i for i in range(first, last + 1) if self._grid_table.row(i) is None)
        fill(self, first, last)

    monkeypatch.setattr(Plant, "_fill", spy)
    warm = [compare._one(j).outcome for j in jobs]
    assert missed == [], f"stop {stop}: {len(missed)} grid points computed after the warm-up"
    assert warm == cold, f"stop {stop}"
