"""The paper's trend, reached by the model (Table 2 protocol, a subset of positions for speed)."""

import pytest

from sim_backend.physics.robots import ROBOT1, ROBOT2
from sim_backend.physics.servo import loop_modes
from tools.runners.standard import controller_config
from tools.studies.table2 import improvement, run_table2


@pytest.fixture(scope="module")
def doc():
    return run_table2(positions=16, workers=2)


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["robot1", "robot2"])
def test_smoother_trend(doc, robot):
    assert improvement(doc, robot, "smoother", "amplitude_mm") >= 40.0
    assert improvement(doc, robot, "smoother", "settling_ms") >= 35.0
    assert improvement(doc, robot, "smoother_pid", "amplitude_mm") >= 50.0


@pytest.mark.parametrize("robot", ["robot1", "robot2"])
def test_pid_tuning_alone_is_modest(doc, robot):
    assert 5.0 <= improvement(doc, robot, "pid_tuning", "amplitude_mm") <= 30.0


def test_robot2_vibrates_more_and_settles_slower(doc):
    r1, r2 = doc["robots"]["robot1"]["original"], doc["robots"]["robot2"]["original"]
    assert r2["amplitude_mm"] > 1.4 * r1["amplitude_mm"]
    assert r2["settling_ms"] > 3 * r1["settling_ms"]


def test_completion_increase_is_small(doc):
    assert 0.0 < doc["completion_time_increase_percent"] <= 5.0
    assert set(doc["robots"]["robot1"]) == {"original", "smoother", "pid_tuning", "smoother_pid"}


@pytest.mark.parametrize("robot", [ROBOT1, ROBOT2])
@pytest.mark.parametrize("axis", ["T", "R"])
def test_tuned_gains_raise_motor_loop_damping(robot, axis):
    zeta = {}
    for preset in ("original", "pid_tuning"):
        a = controller_config(robot, preset).axis(axis)
        motor = robot.motor_t if axis == "T" else robot.motor_r
        m = loop_modes(motor, a.kp, a.ki, a.kd, a.counts_per_rad, a.torque_per_unit, 1e-3)
        # No oscillatory mode at all means a damping ratio of at least one.
        zeta[preset] = m[0].damping_ratio if m else 1.0
    assert zeta["pid_tuning"] > zeta["original"] + 0.1
