"""The paper's trend, reached by the model (Table 2 protocol, a subset of positions for speed)."""

import pytest

from sim_backend.physics.robots import ROBOT1, ROBOT2
from sim_backend.physics.servo import loop_modes
from tools.runners.standard import KI, controller_config
from tools.studies.table2 import PAPER_TABLE2, Job, format_table, improvement, job_config, run_table2


@pytest.fixture(scope="module")
def doc():
    return run_table2(positions=16, workers=2)


@pytest.mark.slow
def test_smoother_trend_on_the_identified_arm(doc):
    # Robot1 is the paper's identified arm, not fitted to any row.
    robot = "robot1"
    assert improvement(doc, robot, "smoother", "amplitude_mm") >= 40.0
    # From the common instant (the S-curve's end) the truncated FIR's reduction is smaller.
    common = improvement(doc, robot, "smoother", "amplitude_common_mm")
    assert 30.0 <= common < improvement(doc, robot, "smoother", "amplitude_mm")
    assert improvement(doc, robot, "smoother", "settling_ms") >= 35.0
    # 45 (was 50 before the laser saw the tracking error): the smoother_pid row pays
    # the tuned gains' larger tracking lag.
    assert improvement(doc, robot, "smoother_pid", "amplitude_mm") >= 45.0


def test_the_fitted_robot2_reproduces_its_fit_rows_within_a_factor_1_5(doc):
    """Robot2 is ``scara paperfit``'s arm, fitted on its original and smoother rows (2 positions);
    on all 16 it stays within a factor 1.5 of those rows.  The smoother still reduces it."""
    for preset in ("original", "smoother"):
        for key, idx in (("amplitude_mm", 0), ("settling_ms", 1)):
            sim = doc["robots"]["robot2"][preset][key]
            assert sim is not None
            assert 1 / 1.5 < sim / PAPER_TABLE2["robot2"][preset][idx] < 1.5, (preset, key)
    assert improvement(doc, "robot2", "smoother", "amplitude_mm") >= 10.0
    assert improvement(doc, "robot2", "smoother_pid", "amplitude_mm") >= 30.0


def test_settling_is_null_where_the_laser_never_left_the_band(doc):
    for r in doc["robots"].values():
        for cell in r.values():
            assert (cell["settling_ms"] is None) == cell["never_left_band"]
            assert cell["never_left_band"] == (cell["never_left_band_runs"] == doc["positions"])


@pytest.mark.parametrize("robot", ["robot1", "robot2"])
def test_pid_tuning_helps_the_belts_but_the_laser_sees_the_tracking_lag(doc, robot):
    # The belt-only channel improves (Robot1, the unfitted arm: the paper's modest amount).
    assert improvement(doc, robot, "pid_tuning", "amplitude_belt_mm") >= 5.0
    if robot == "robot1":
        assert improvement(doc, robot, "pid_tuning", "amplitude_belt_mm") <= 30.0
    # The laser also sees the motors' tracking error, larger with the lower tuned Kp.
    assert improvement(doc, robot, "pid_tuning", "amplitude_mm") < improvement(
        doc, robot, "pid_tuning", "amplitude_belt_mm"
    )
    for cell in doc["robots"][robot].values():
        assert cell["amplitude_mm"] > cell["amplitude_belt_mm"]


def test_robot2_vibrates_more_and_settles_slower(doc):
    r1, r2 = doc["robots"]["robot1"]["original"], doc["robots"]["robot2"]["original"]
    assert r2["amplitude_mm"] > 1.4 * r1["amplitude_mm"]
    assert r2["settling_ms"] > 3 * r1["settling_ms"]


def test_completion_increase_is_small(doc):
    # The truncated form: set by landing_s (the paper's 30 ms), so this checks the wiring only.
    assert doc["smoother"]["set"]["form"] == "truncated"
    assert doc["completion_time_increase_ms"] == pytest.approx(30.0, abs=0.6)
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


def test_iir_lands_by_its_rule_and_costs_far_more():
    doc = run_table2(positions=2, robots=("robot1",), workers=2, form="iir")
    sm = doc["smoother"]["set"]
    assert sm["form"] == "iir" and sm["landing_counts"] == 1.0 and "landing_s" not in sm
    # The untruncated IIR is ~2000 counts short when the S-curve ends: hundreds of ms to land.
    assert doc["completion_time_increase_ms"] > 200.0
    r1 = doc["robots"]["robot1"]
    # Measured from the common instant, the laser sees the command still creeping to target.
    assert r1["smoother"]["amplitude_common_mm"] > 10 * r1["original"]["amplitude_common_mm"]
    assert r1["smoother"]["amplitude_mm"] < r1["original"]["amplitude_mm"]


def test_table_prints_what_the_simulator_gets_wrong_per_cell_class(doc):
    text = format_table(doc)
    tail = text.split("what the simulator gets wrong", 1)[1].splitlines()
    assert "scara paperfit" in tail[0]
    classes = [line.split("(")[0].split(":")[0].strip() for line in tail[1:] if line.startswith("  ")]
    assert classes == [
        "original amplitude",
        "original settling",
        "smoother amplitude",
        "smoother settling",
        "PID tuning amplitude",
        "completion cost",
    ]
    # Set values are labelled as such; the ratios are computed from the run.
    assert "smoother (set): form truncated" in text
    r1 = doc["robots"]["robot1"]["original"]["amplitude_mm"] / 0.280
    assert f"robot1 x{r1:.2f}" in text


def test_job_sets_the_servo_integral_gain_on_both_axes():
    job = Job("robot1", "pid_tuning", 0, ki=0.25)
    cfg = job_config(job, ROBOT1)
    assert [a.ki for a in cfg.axes] == [0.25, 0.25]
    assert [a.ki for a in job_config(Job("robot1", "pid_tuning", 0), ROBOT1).axes] == [KI, KI]


@pytest.mark.slow
def test_the_servo_integrator_decides_pid_tuning_on_the_laser(doc):
    """The laser sees the T motor's return to target after completion: the integrator's charge
    from the deceleration, held as Ki I / Kp of error, larger with the tuned lower Kp.  Without
    the integrator PID tuning improves the laser's amplitude, as in the paper."""
    r1 = doc["robots"]["robot1"]
    assert r1["pid_tuning"]["amplitude_rigid_mm"] > 1.1 * r1["original"]["amplitude_rigid_mm"]
    assert improvement(doc, "robot1", "pid_tuning", "amplitude_mm") < 0.0
    no_i = run_table2(positions=4, robots=("robot1",), workers=2, ki=0.0)
    assert no_i["servo"]["set"]["ki"] == 0.0
    assert improvement(no_i, "robot1", "pid_tuning", "amplitude_mm") > 10.0
    c = no_i["robots"]["robot1"]
    assert c["pid_tuning"]["amplitude_rigid_mm"] < 0.5 * r1["pid_tuning"]["amplitude_rigid_mm"]
    assert "Ki 0 on both axes" in format_table(no_i)
