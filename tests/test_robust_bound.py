"""The robust time-optimal bound (tools/studies/robust_bound.py) on a small move, checked another
way: its command integrated through Eq. (5) by RK4 with phi from the command itself, and its
limits evaluated between the ticks."""

import numpy as np
import pytest

from sim_backend.physics.ratings import rated_limits
from sim_backend.physics.robots import ROBOT1
from tools.studies import robust_bound as rb

#: A short move of both axes (motor rad) from the test station's side, at the ratings.
START = (0.0, 30.0)
TARGET = (4.0, 31.5)
FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2)


def _problem(measure: str = "modal") -> rb.Problem:
    lims = tuple(rb.Limits(x.v_max, x.a_max, x.j_max) for x in rated_limits(ROBOT1))
    return rb.Problem(ROBOT1, START, TARGET, (lims[0], lims[1]), FACTORS, measure)


@pytest.fixture(scope="module")
def solved() -> rb.Command:
    cmd = rb.solve(_problem(), 70)
    assert cmd is not None
    return cmd


def test_command_is_rest_to_rest_within_the_ratings(solved):
    p = _problem()
    for axis in range(2):
        assert solved.position[axis, -1] == pytest.approx(TARGET[axis], abs=1e-6)
        assert abs(solved.velocity[axis, -1]) < 1e-6 * p.limits[axis].v_max
        assert abs(solved.accel[axis, -1]) < 1e-6 * p.limits[axis].a_max
    for name, ratio in rb.limit_ratios(p, solved, fine=50).items():
        assert ratio <= 1.0 + 1e-3, (name, ratio)  # between ticks too (v checked 50 x a tick)


def test_residual_of_the_command_integrated_independently(solved):
    """RK4 at 10 substeps a tick with phi from the command's own R position at every substep,
    then the free response: the peak to peak is within the programme's bound at each condition
    (the modal bound, 2 sum 2|beta| with |beta| from a polygon that circumscribes it), and the
    bound is tight (the integrated residual is not far below it: the programme measured the
    arm it claims to)."""
    assert solved.residual_mm > 1e-3  # a move this short cannot be quiet: the check has teeth
    sims = [rb.simulate_residual(ROBOT1, solved, s, record_s=1.0) for s in FACTORS]
    assert max(sims) <= solved.residual_mm + 1e-4, (sims, solved.residual_mm)
    assert max(sims) >= 0.5 * solved.residual_mm, (sims, solved.residual_mm)


def test_final_state_map_matches_rk4(solved):
    """The programme's end state (its exact per-tick discretisation) against RK4's, per condition."""
    phis = np.array([ROBOT1.phi(float(r)) for r in 0.5 * (solved.position[1, :-1] + solved.position[1, 1:])])
    g = rb.rigid_jacobian(ROBOT1)
    for s in (0.8, 1.2):
        xa = np.einsum("ijk,jl->ilk", rb.final_state_map(ROBOT1, phis, s, solved.period_s), g)
        mapped = xa[:, 0] @ solved.accel[0] + xa[:, 1] @ solved.accel[1]
        rk4 = rb.simulate_arm(ROBOT1, solved, s)
        np.testing.assert_allclose(mapped, rk4, rtol=1e-3, atol=1e-6 * np.max(np.abs(rk4)))


def test_samples_measure_is_the_weaker_and_longer_moves_are_quieter():
    """The samples measure (the peak to peak at ticks: necessary) never exceeds the modal bound
    (sufficient) at the same move time, and the quietest residual falls with the move time."""
    modal = [rb.solve(_problem("modal"), n).residual_mm for n in (60, 80)]
    samples = rb.solve(_problem("samples"), 60).residual_mm
    assert samples <= modal[0] + 1e-9, (samples, modal)
    assert modal[1] < modal[0], modal


def test_too_short_for_the_ratings_is_none():
    assert rb.solve(_problem(), 10) is None  # 4 rad at 314 rad/s needs 13 ticks


def test_a_table_file_for_another_robot_or_model_is_refused():
    """``check_table``: the table file names the robot, the model digest and the ratings it was
    designed for; another robot, a changed model or other ratings are refused by name."""
    from sim_backend.physics.robots import ROBOT2

    doc = rb.table_doc(ROBOT1, [], servo=False, points=5)
    rb.check_table(ROBOT1, doc)  # its own robot: accepted
    with pytest.raises(ValueError, match="designed for 'robot1', not 'robot2'"):
        rb.check_table(ROBOT2, doc)
    stiffer = ROBOT1.with_effects(tooth_strength_nm=0.0)
    with pytest.raises(ValueError, match="another robot1 model"):
        rb.check_table(stiffer, doc)
    doc["ratings"]["T"]["a_max"] *= 1.01
    with pytest.raises(ValueError, match="axis T a_max"):
        rb.check_table(ROBOT1, doc)
    with pytest.raises(ValueError, match="not a command table"):
        rb.check_table(ROBOT1, {"format": "something else"})


@pytest.fixture(scope="module")
def corrected() -> tuple[rb.Problem, rb.Command, list[float]]:
    """The small move at 0.9 of T's a and j ratings (perfect tracking), corrected for the position
    loops over 4, 12 and 24 half-sines."""
    base_p = _problem()
    t = base_p.limits[0]
    base_p = rb.replace(
        base_p, limits=(rb.replace(t, a_max=0.9 * t.a_max, j_max=0.9 * t.j_max), base_p.limits[1])
    )
    base = rb.solve(base_p, 80)
    assert base is not None
    p = rb.replace(_problem(), servo=rb.rated_servo(ROBOT1))
    cmds = [rb.servo_correction(p, base, k) for k in (4, 12, 24)]
    assert all(c is not None for c in cmds)
    return p, cmds[-1], [c.residual_mm for c in cmds]


def test_servo_correction_is_rest_to_rest_within_the_ratings(corrected):
    p, cmd, _ = corrected
    for axis in range(2):
        assert cmd.position[axis, -1] == pytest.approx(TARGET[axis], abs=1e-6)
        assert abs(cmd.velocity[axis, -1]) < 1e-6 * p.limits[axis].v_max
        assert abs(cmd.accel[axis, -1]) < 1e-6 * p.limits[axis].a_max
    assert (
        START[0] - 1e-9 <= cmd.position[0].min() and cmd.position[0].max() <= TARGET[0] + 1e-9
    )  # T stays within
    for name, ratio in rb.limit_ratios(p, cmd, fine=50).items():
        assert ratio <= 1.0 + 1e-3, (name, ratio)


def test_servo_correction_a_larger_basis_is_no_worse(corrected):
    """The bases are nested (the first 4 half-sines are among the first 12): the programme's
    residual in the closed-loop model cannot rise with the basis, and it falls (the correction
    does something)."""
    _, _, residuals = corrected
    assert residuals[1] <= residuals[0] + 1e-9 and residuals[2] <= residuals[1] + 1e-9, residuals
    assert residuals[2] < residuals[0] - 0.01, residuals  # 1.52 -> 1.43 mm when written
