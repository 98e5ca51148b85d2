"""The "table" shaper (controller/table.py): an off-line command per destination, played tick by
tick within the limits; a move it has no entry for falls back and says so; a table that does not
match the controller is refused."""

import pytest
from controller_fixture import base_dict

from controller import config as ccfg
from controller.loop import (
    AxisFeedback,
    LoopInputs,
    Mode,
    Request,
    new_state,
    plan_move_noted,
    retarget_moves,
    step,
)
from controller.shaping import InputShaped, Unshaped
from controller.table import TableMove
from controller.trajectory import AxisLimits

PERIOD = 0.001
#: The fixture's limits (both axes): v 200 rad/s, a 2500 rad/s^2, j 50000 rad/s^3.
V, A, J = 200.0, 2500.0, 50000.0
START = (0.0, 20.0)


def _jerk(m: int, cruise: int, j: float) -> list[float]:
    """A rest-to-rest jerk per tick: +j m ticks, -j m, (cruise at zero acceleration), -j m, +j m."""
    return [j] * m + [-j] * m + [0.0] * cruise + [-j] * m + [j] * m


def _distance(jerk: list[float]) -> float:
    """The exact integral of a held jerk from rest (what the table's entry reaches)."""
    x = v = a = 0.0
    for j in jerk:
        x += v * PERIOD + a * PERIOD**2 / 2 + j * PERIOD**3 / 6
        v += a * PERIOD + j * PERIOD**2 / 2
        a += j * PERIOD
    return x


#: Two axes' commands: T peaks at a 0.8 a_max, R at 0.4; 360 ticks each.
JERK_T = _jerk(40, 200, J)
JERK_R = _jerk(50, 160, 0.5 * J * 40 / 50)
TARGET = (START[0] + _distance(JERK_T), START[1] + _distance(JERK_R))


def _entry(start=START, target=TARGET, jt=JERK_T, jr=JERK_R) -> dict:
    return {"start_rad": list(start), "target_rad": list(target), "jerk_T": list(jt), "jerk_R": list(jr)}


def table_dict(entries=None, kernel: bool = True, **shaper) -> dict:
    d = base_dict()
    for a in d["axis"].values():
        a.update(kp=45.0, ki=1.0, kd=180.0)
    d["shaper"] = {
        "method": "table",
        "table_period_s": PERIOD,
        "table": entries if entries is not None else [_entry()],
        **shaper,
    }
    if kernel:  # the fallback: a ZVD of 17 Hz
        d["shaper"] |= {
            "kernel_times_s": [0.0, 0.5 / 17.0, 1.0 / 17.0],
            "kernel_amplitudes": [0.25, 0.5, 0.25],
        }
    return d


def test_table_entry_is_played_tick_by_tick_within_the_limits():
    cfg = ccfg.from_dict(table_dict())
    moves, note = plan_move_noted(cfg, list(START), TARGET)
    assert note == ""
    assert all(isinstance(m, TableMove) for m in moves)
    n = len(JERK_T)
    assert [m.ticks for m in moves] == [n, n]
    for m, lim_a in zip(moves, (0.8 * A, 0.4 * A), strict=True):
        prev_a = 0.0
        peak_a = 0.0
        for k in range(n + 3):
            x, v, a = m.sample(k)
            assert abs(v) <= V * (1 + 1e-9), (k, v)
            assert abs(a) <= A * (1 + 1e-9), (k, a)
            assert abs(a - prev_a) / PERIOD <= J * (1 + 1e-9), (k, a, prev_a)  # jerk each tick
            prev_a, peak_a = a, max(peak_a, abs(a))
        assert peak_a == pytest.approx(lim_a, rel=1e-9)  # the entry's own acceleration was played
        assert m.sample(n) == (m.target, 0.0, 0.0)
    # the positions are the entry's exact integral: tick 100 of T against a direct sum
    assert moves[0].sample(100)[0] == pytest.approx(START[0] + _distance(JERK_T[:100]), abs=1e-12)


def _run(cfg: ccfg.ControllerConfig, start, target, ticks: int):
    """The loop with a perfect plant (each axis at its last command): commands per tick."""
    state = new_state(cfg)
    pos = list(start)
    out_cmds = []
    for tick in range(ticks):
        req, tgt = None, None
        if tick == 0:
            req = Request.ENABLE
        elif tick == 3:
            req, tgt = Request.MOVE, tuple(target)
        fb = tuple(AxisFeedback(p, tick, True, False) for p in pos)
        out = step(state, LoopInputs(tick, fb, request=req, move_targets_rad=tgt))
        assert not out.refused, out.refused
        assert state.mode is not Mode.FAULT, state.latch.first
        out_cmds.append(list(out.command_rad))
        pos = list(out.command_rad)
    return state, out_cmds


def test_the_loop_plays_the_table_and_completes_on_target():
    cfg = ccfg.from_dict(table_dict())
    n = len(JERK_T)
    state, cmds = _run(cfg, START, TARGET, n + 10)
    assert state.shaper_note == ""
    assert state.last_move_ticks == n
    assert cmds[-1] == pytest.approx(list(TARGET), abs=0.0)
    assert state.mode is Mode.IDLE


def test_a_start_within_the_match_is_fitted_to_it_exactly():
    cfg = ccfg.from_dict(table_dict())
    off = 0.4 / cfg.axes[0].counts_per_rad  # 0.4 count: the encoder's hold position
    start = [START[0] + off, START[1] - off]
    target = (TARGET[0] - off, TARGET[1])
    moves, note = plan_move_noted(cfg, start, target)
    assert note == "" and all(isinstance(m, TableMove) for m in moves)
    for m, s, t in zip(moves, start, target, strict=True):
        assert m.sample(0)[0] == pytest.approx(s, abs=1e-12)
        assert m.sample(m.ticks - 1)[0] == pytest.approx(t, abs=1e-3)
        assert m.sample(m.ticks) == (t, 0.0, 0.0)


@pytest.mark.parametrize("kernel", [True, False])
def test_a_move_with_no_entry_falls_back_and_says_so(kernel):
    cfg = ccfg.from_dict(table_dict(kernel=kernel))
    target = (TARGET[0] + 0.5, TARGET[1])  # 318 counts off the entry's target
    moves, note = plan_move_noted(cfg, list(START), target)
    assert "no table entry" in note
    if kernel:
        assert "the kernel instead" in note
        assert all(isinstance(m, InputShaped) for m in moves)
    else:
        assert "the S-curve instead" in note
        assert all(type(m) is Unshaped for m in moves)
    assert [m.target for m in moves] == list(target)
    state, cmds = _run(cfg, START, target, 1200)
    assert "no table entry" in state.shaper_note
    assert cmds[-1] == pytest.approx(list(target), abs=0.0)


def test_an_entry_over_the_planned_limits_is_not_played():
    cfg = ccfg.from_dict(table_dict())
    tight = [AxisLimits(V, 0.7 * A, J), AxisLimits(V, A, J)]  # a drive that passes lower limits
    moves, note = plan_move_noted(cfg, list(START), TARGET, tight)
    assert "table entry 0 not played" in note and "a 2000 over 1750" in note
    assert all(isinstance(m, InputShaped) for m in moves)


def test_a_retarget_continues_from_the_tables_state():
    cfg = ccfg.from_dict(table_dict())
    moves, _ = plan_move_noted(cfg, list(START), TARGET)
    k = 150
    before = [m.sample(k) for m in moves]
    limits = [AxisLimits(a.v_max, a.a_max, a.j_max) for a in cfg.axes]
    new = retarget_moves(cfg, moves, k, (TARGET[0] - 1.0, TARGET[1]), limits)
    for b, m in zip(before, new, strict=True):
        assert m.sample(k) == pytest.approx(b, rel=1e-9, abs=1e-9)
    assert new[0].sample(new[0].ticks)[0] == TARGET[0] - 1.0


def test_table_round_trips_through_toml():
    cfg = ccfg.from_dict(table_dict())
    again = ccfg.loads(ccfg.dumps(cfg))
    assert again.shaper.table == cfg.shaper.table
    assert again.shaper.method == "table" and again.shaper.table_period_s == PERIOD


@pytest.mark.parametrize(
    "change, match",
    [
        (
            lambda d: d["axis"]["T"].update(j_max=0.9 * J),
            r"peak jerk 50000 is over axis.T.j_max .* does not match",
        ),
        (lambda d: d["axis"]["R"].update(a_max=0.3 * A), r"peak acceleration .* over axis.R.a_max"),
        (lambda d: d["axis"]["T"].update(v_max=50.0), r"peak velocity .* over axis.T.v_max"),
        (lambda d: d["loop"].update(period_s=0.002), r"table_period_s = 0.001 does not match loop.period_s"),
        (
            lambda d: d["shaper"]["table"][0].update(target_rad=[TARGET[0] + 0.01, TARGET[1]]),
            "does not end at rest",
        ),
        (lambda d: d["shaper"]["table"][0].update(jerk_R=JERK_R[:-1]), "same number of ticks"),
        (lambda d: d["shaper"]["table"][0].update(start_rad=[0.0]), "one per axis"),
        (lambda d: d["axis"]["R"].update(min_rad=25.0), r"start_rad of axis R = 20 rad is outside"),
        (lambda d: d["shaper"].update(table=[]), r"needs at least one \[\[shaper.table\]\] entry"),
        (lambda d: d["shaper"]["table"][0].update(extra=1), r"unknown key shaper.table\[0\].extra"),
    ],
)
def test_a_table_that_does_not_match_is_refused(change, match):
    d = table_dict()
    change(d)
    with pytest.raises(ccfg.ConfigError, match=match):
        ccfg.from_dict(d)


# --- several entries: the nearest plays ---------------------------------------------------------

#: A second destination 200 counts of R beyond the first: R's command stretched to reach it.
FAR_R = [x * (_distance(JERK_R) + 200 / 636.62) / _distance(JERK_R) for x in JERK_R]
TARGET_FAR = (TARGET[0], START[1] + _distance(FAR_R))


def _two(match: float, **shaper) -> ccfg.ControllerConfig:
    """A table with entries at TARGET and TARGET_FAR (``match`` counts)."""
    entries = [_entry(), _entry(target=TARGET_FAR, jr=FAR_R)]
    return ccfg.from_dict(table_dict(entries, table_match_counts=match, **shaper))


def _counts(cfg: ccfg.ControllerConfig, rad: float) -> float:
    return rad * cfg.axes[1].counts_per_rad


@pytest.mark.parametrize("order", [(0, 1), (1, 0)])
def test_several_entries_the_nearest_to_the_move_plays(order):
    entries = [_entry(), _entry(target=TARGET_FAR, jr=FAR_R)]
    entries = [entries[i] for i in order]
    cfg = ccfg.from_dict(table_dict(entries, table_match_counts=300.0))
    apart = _counts(cfg, TARGET_FAR[1] - TARGET[1])
    assert 150 < apart < 300  # both entries within the match of a target between them
    for frac, want in ((0.0, 0), (0.3, 0), (0.7, 1), (1.0, 1)):
        target = (TARGET[0], TARGET[1] + frac * (TARGET_FAR[1] - TARGET[1]))
        moves, note = plan_move_noted(cfg, list(START), target)
        assert note == "", (frac, note)
        assert all(isinstance(m, TableMove) for m in moves)
        played = {m.entry for m in moves}
        assert played == {order.index(want)}, (frac, played)
        for m, t in zip(moves, target, strict=True):
            assert m.sample(m.ticks) == (t, 0.0, 0.0)
    # the loop plays the nearest entry too and lands on the target exactly
    target = (TARGET[0], TARGET[1] + 0.8 * (TARGET_FAR[1] - TARGET[1]))
    state, cmds = _run(cfg, START, target, len(JERK_T) + 10)
    assert state.shaper_note == "" and cmds[-1] == pytest.approx(list(target), abs=0.0)


def test_several_entries_a_move_far_from_all_falls_back_and_says_so():
    cfg = _two(50.0)
    between = (TARGET[0], 0.5 * (TARGET[1] + TARGET_FAR[1]))  # about 100 counts from each
    moves, note = plan_move_noted(cfg, list(START), between)
    assert "no table entry within 50 counts" in note and "the kernel instead" in note
    assert all(isinstance(m, InputShaped) for m in moves)
    state, cmds = _run(cfg, START, between, 1200)
    assert "no table entry" in state.shaper_note
    assert cmds[-1] == pytest.approx(list(between), abs=0.0)


def test_several_entries_the_nearest_over_the_limits_is_not_played_and_named():
    # the far entry's R peaks higher; R's a_max between the two entries' peaks
    cfg = _two(300.0)
    near, far = (cfg.shaper.table[i].peaks[1][1] for i in (0, 1))
    assert near < far
    tight = [AxisLimits(V, A, J), AxisLimits(V, 0.5 * (near + far), J)]
    moves, note = plan_move_noted(cfg, list(START), TARGET, tight)
    assert note == "" and {m.entry for m in moves} == {0}
    moves, note = plan_move_noted(cfg, list(START), TARGET_FAR, tight)
    assert "table entry 1 not played: axis 1" in note and "a " in note
    assert all(isinstance(m, InputShaped) for m in moves)


@pytest.mark.parametrize(
    "entries, match",
    [
        (
            lambda: [
                _entry(),
                _entry(
                    target=(START[0] + 1.3 * _distance(JERK_T), TARGET_FAR[1]),
                    jt=[1.3 * x for x in JERK_T],
                    jr=FAR_R,
                ),
            ],
            r"shaper.table\[1\]: axis T's peak acceleration 2600 is over axis.T.a_max",
        ),
        (
            lambda: [_entry(), _entry(target=TARGET_FAR, jr=FAR_R), _entry()],
            r"shaper.table\[2\] has the start and target of shaper.table\[0\]",
        ),
        (lambda: [_entry()] * (ccfg.TABLE_MAX_ENTRIES + 1), r"entries, at most 64"),
        (
            lambda: [_entry(), _entry(target=(TARGET_FAR[0], TARGET_FAR[1] + 0.01), jr=FAR_R)],
            r"shaper.table\[1\]: axis R's jerk does not end at rest",
        ),
    ],
)
def test_several_entries_one_that_does_not_match_is_refused_by_name(entries, match):
    with pytest.raises(ccfg.ConfigError, match=match):
        ccfg.from_dict(table_dict(entries(), table_match_counts=300.0))
