"""The robots' ratings: the inertia the motors see through the gears, the rated limits, the physical limit."""

import math

import numpy as np
import pytest

from controller.trajectory import plan_synchronized
from sim_backend.physics.ratings import rated_limits, reflected_inertia, torque_available
from sim_backend.physics.robots import ROBOT1, ROBOT2
from tools.runners.standard import standard_targets, stop_positions_counts
from tools.studies.compare import physical_limit_s, rated_axis_limits, ratings_doc

ROBOTS = [ROBOT1, ROBOT2]


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_reflected_inertia_against_the_closed_form(robot):
    g = robot.geometry
    nr = robot.motor_r.gear_ratio
    for phi in np.linspace(0, math.pi / 2, 7):
        j = reflected_inertia(robot, float(phi))
        # R: L2 about the elbow plus Lt's mass at |l3 + lt e^(i phi)| (the law of cosines)
        closed_rr = (
            robot.motor_r.inertia
            + (g.m2 * g.l2**2 + g.I2 + g.mt * (g.l3**2 + g.lt**2 + 2 * g.l3 * g.lt * math.cos(phi))) / nr**2
        )
        assert j[1, 1] == pytest.approx(closed_rr, rel=1e-12)
        # T turns L2 and Lt together about the elbow (Table 1's M11); the coupling is the rigid
        # rates' cross term (1/N_T)(1/N_R)(M11 - M12), written out in Table 1's symbols
        m11 = g.m2 * g.l2**2 + g.I2 + g.It + g.mt * g.l3**2
        m12 = g.It - g.mt * g.l3 * g.lt * math.cos(phi)
        nt = robot.motor_t.gear_ratio
        assert j[0, 0] == pytest.approx(robot.motor_t.inertia + m11 / nt**2, rel=1e-12)
        assert j[0, 1] == pytest.approx((m11 - m12) / (nt * nr), rel=1e-12) and j[1, 0] == pytest.approx(
            j[0, 1], rel=1e-12
        )
        assert np.all(np.linalg.eigvalsh(j) > 0)


def test_the_r_motor_sees_more_inertia_extended():
    j = [reflected_inertia(ROBOT1, float(p))[1, 1] for p in np.linspace(0, math.pi / 2, 30)]
    assert all(a > b for a, b in zip(j, j[1:], strict=False)), j
    # the arm adds 11-17 % to the R motor's own inertia: not negligible, not dominant
    assert 0.10 < j[0] / ROBOT1.motor_r.inertia - 1 < 0.20


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_rated_acceleration_is_reachable_at_every_extension_and_tight_at_the_worst(robot):
    rt, rr = rated_limits(robot)
    a = np.array([rt.a_max, rr.a_max])
    tau = np.array(torque_available(robot))
    need = [np.abs(reflected_inertia(robot, float(p))) @ a for p in np.linspace(0, math.pi / 2, 901)]
    assert max(float(np.max(n / tau)) for n in need) <= 1 + 1e-9
    # tight: 1 % more acceleration on either axis needs more than the available torque somewhere
    for axis in (0, 1):
        more = a.copy()
        more[axis] *= 1.01
        assert (
            max(
                float(np.max(np.abs(reflected_inertia(robot, float(p))) @ more / tau))
                for p in (0.0, rt.phi_worst_rad)
            )
            > 1
        )
    assert rt.v_max == robot.motor_t.rated_speed_rad_s and rr.v_max == robot.motor_r.rated_speed_rad_s
    assert rt.j_max == pytest.approx(rt.a_max / robot.motor_t.torque_rise_s)
    # friction at rated speed and the R ripple come off the peak torque
    assert tau[0] == pytest.approx(robot.motor_t.torque_limit_nm - robot.motor_t.viscous * rt.v_max)
    assert tau[1] == pytest.approx(
        robot.motor_r.torque_limit_nm - robot.motor_r.viscous * rr.v_max - robot.effects.tooth_strength_nm
    )


def test_friction_that_eats_the_peak_torque_is_refused():
    from dataclasses import replace

    weak = replace(ROBOT1, motor_t=replace(ROBOT1.motor_t, coulomb_nm=3.5))
    with pytest.raises(ValueError, match="whole peak torque"):
        rated_limits(weak)


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_physical_limit_is_between_the_bounds(robot):
    pytest.importorskip("ruckig", reason="optional extra: pip install -e '.[ruckig]'")
    t = physical_limit_s(robot)
    start, target = standard_targets(robot, stop_positions_counts(robot)[0])
    lim = rated_axis_limits(robot)
    # lower bound: each axis at its rated speed for the whole stroke, plus v/a to get there
    lower = max(abs(b - a) / x.v_max + x.v_max / x.a_max for a, b, x in zip(start, target, lim, strict=True))
    # upper bound: our own synchronised S-curve at the same limits (time-optimal per axis too)
    upper = max(p.duration for p in plan_synchronized(list(start), target, lim))
    assert lower - 1e-9 <= t <= upper + 1e-6, (lower, t, upper)
    doc = ratings_doc(robot)
    assert doc["T"]["v_max_rad_s"] == pytest.approx(lim[0].v_max, abs=1e-3)
    assert doc["R"]["phi_worst_deg"] == 0.0


PROBE = """
import sys
sys.modules["ruckig"] = None
import tools.cli as cli
argv = ["compare", "--json", "--quiet", "--positions", "1", "--robot", "robot1", "--method", "original"]
sys.exit(cli.main(argv))
"""


@pytest.mark.slow
def test_compare_without_ruckig_says_so_in_one_line(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(root)},
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["physical_limit_s"] is None and doc["robots"]["robot1"]["physical_limit_s"] is None
    assert doc["robots"]["robot1"]["ratings"]["T"]["v_max_rad_s"] == pytest.approx(314.159, abs=1e-3)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'scara-vibration[ruckig]'" in lines[0], out.stderr


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_every_rated_candidate_is_within_the_ratings(robot):
    from tools.studies.compare import RatedMove, nominal_schedule, rated_candidates, rated_config

    lim = rated_axis_limits(robot)
    cands = rated_candidates(robot.name)
    assert len({c.name for c in cands}) == len(cands)
    for c in cands:
        assert RatedMove.parse(c.name).shaper == c.shaper
        cfg, _ = rated_config(robot, RatedMove.parse(c.name), nominal_schedule(robot.name))
        for ax, x, motor in zip(cfg.axes, lim, (robot.motor_t, robot.motor_r), strict=True):
            assert (
                ax.v_max <= x.v_max * (1 + 1e-12) and ax.a_max <= x.a_max and ax.j_max <= x.j_max * (1 + 1e-9)
            )
            assert ax.ff_inertia_kgm2 == motor.inertia
        assert cfg.axes[1].ripple_ff_nm == robot.effects.tooth_strength_nm
        assert cfg.shaper.method == "kernel"
        amps = cfg.shaper.kernel_amplitudes
        assert min(amps) >= 0 and sum(amps) == pytest.approx(1.0, abs=1e-12)  # a convex combination
        assert cfg.shaper.kernel_times_s[-1] == pytest.approx(float(c.shaper[len("kernel") :]) * 1e-3)


def _fake_rows(values: dict[str, tuple[float, float]], seen: list[str]):
    """StopRuns for every job, each candidate's outcome (time-to-settled, amplitude) as given;
    ``seen`` collects the candidates run."""
    from tools.studies.outcome import MoveOutcome, StopRun

    def fake_map(fn, jobs, workers=None, progress=None):
        out = []
        for robot, method, cond, stop in jobs:
            if method not in seen:
                seen.append(method)
            tts, amp = values.get(method, (9.0, 9.0))
            out.append(StopRun(robot, method, cond, stop, MoveOutcome(amp, 0.0, tts, True)))
        return out

    return fake_map


@pytest.mark.parametrize("first_within", range(10))
def test_the_choice_is_the_shortest_kernel_within_the_residual_target(monkeypatch, first_within):
    from tools.studies import compare

    monkeypatch.setattr(compare, "rated_kernel_of", lambda robot, spec: None)  # no design: faked runs
    monkeypatch.setattr(compare, "_warm", lambda jobs: None)  # no plant to warm for faked runs
    monkeypatch.setattr(compare, "has_table", lambda robot: False)  # the kernels' bisection alone
    cands = [c.name for c in compare.rated_candidates("robot1")]
    assert len(cands) == 9
    # the residual falls as the kernel lengthens: over the target before ``first_within``
    values = {
        m: (0.6 + 0.01 * i, compare.TARGET_RESIDUAL_MM * (1.01 if i < first_within else 1.0))
        for i, m in enumerate(cands)
    }
    seen: list[str] = []
    monkeypatch.setattr(compare, "map_jobs", _fake_rows(values, seen))
    best, table = compare.choose_rated("robot1", positions=2)
    if first_within < len(cands):
        assert best.name == cands[first_within]
    else:  # none within the target: the quietest run (the longest: residuals tie, then time)
        assert best.name == min(seen, key=lambda m: values[m][::-1])
    assert len(seen) <= math.ceil(math.log2(len(cands) + 1))  # a bisection, not the whole family
    assert [r["method"] for r in table] == [m for m in cands if m in seen]


@pytest.mark.parametrize("table_within", [True, False])
def test_the_chooser_takes_the_table_when_it_is_within(monkeypatch, table_within):
    """With a command table the chooser runs it first: within the residual target it is the
    choice and no kernel runs; otherwise the kernels' bisection follows as without it."""
    from tools.studies import compare

    monkeypatch.setattr(compare, "rated_kernel_of", lambda robot, spec: None)
    monkeypatch.setattr(compare, "rated_config", lambda robot, spec, schedule: None)  # no table read
    monkeypatch.setattr(compare, "_warm", lambda jobs: None)
    monkeypatch.setattr(compare, "has_table", lambda robot: True)
    table = compare.RatedMove(1.0, 0.001, compare.TABLE_SHAPER).name
    cands = [c.name for c in compare.rated_candidates("robot1")]
    limit = compare.TARGET_RESIDUAL_MM
    values = {table: (0.6, limit if table_within else 1.01 * limit)}
    values |= {m: (0.62 + 0.01 * i, limit) for i, m in enumerate(cands)}  # every kernel within
    seen: list[str] = []
    monkeypatch.setattr(compare, "map_jobs", _fake_rows(values, seen))
    best, rows = compare.choose_rated("robot1", positions=2)
    if table_within:
        assert best.shaper == compare.TABLE_SHAPER and seen == [table]
    else:
        assert best.name == cands[0] and seen[0] == table and len(seen) > 1
    assert rows[0]["method"] == table


def test_targets_at_their_boundaries():
    from tools.studies.compare import CONDITIONS, targets

    def doc(worst, base, residual):
        methods = {
            m: {
                c: {"amplitude_mm": residual if m == "rated" else 1.0, "max_amplitude_mm": 2 * residual}
                for c in CONDITIONS
            }
            for m in ("original", "rated")
        }
        summary = {"original": {"worst_time_to_settled_s": base}, "rated": {"worst_time_to_settled_s": worst}}
        return {"methods": methods, "summary": summary, "physical_limit_s": 0.5}

    t = targets(doc(0.6, 0.6 / 0.65, 0.05))
    assert t["worst_over_physical_limit_met"] and t["reduction_met"] and t["residual_met"], t
    assert t["worst_position_residual_mm"] == 0.1 and not t["worst_position_residual_met"]
    t = targets(doc(0.6001, 0.6001 / 0.651, 0.0501))
    assert not (t["worst_over_physical_limit_met"] or t["reduction_met"] or t["residual_met"]), t


def test_the_floor_variants_switch_the_feedforwards_off():
    from tools.studies.compare import FEEDFORWARDS, RatedMove, nominal_schedule, rated_config

    base = RatedMove(0.2, 0.001, "ei+ei")
    got = {}
    for ff in FEEDFORWARDS:
        spec = RatedMove(0.2, 0.001, "ei+ei", ff)
        assert RatedMove.parse(spec.name) == spec
        cfg, _ = rated_config(ROBOT2, spec, nominal_schedule("robot2"))
        got[ff] = (cfg.axes[0].ff_inertia_kgm2, cfg.axes[1].ripple_ff_nm)
    assert base.name == RatedMove(0.2, 0.001, "ei+ei", FEEDFORWARDS[-1]).name
    assert got == {
        "none": (None, None),
        "inertia": (ROBOT2.motor_t.inertia, None),
        "inertia+ripple": (ROBOT2.motor_t.inertia, ROBOT2.effects.tooth_strength_nm),
    }
