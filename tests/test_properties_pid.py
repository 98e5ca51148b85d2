"""The servo-card PID as properties over random error sequences (Hypothesis).

* odd symmetry: negated errors give negated outputs and integrator, saturation included (the
  negative clamps and limits are the mirror of the positive ones);
* against an independent statement of the algorithm in docs/controller.md: integrator clamped to
  +-integrator_limit, output clamped to +-output_limit, the integrator held when integrating pushed
  further into saturation, no derivative kick on the first sample.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from controller.pid import PidState, pid_step, reset

errors = st.lists(st.floats(-5000, 5000, allow_nan=False), min_size=1, max_size=30)
gains = st.tuples(st.floats(0, 60), st.floats(0, 5), st.floats(0, 400))
limits = st.tuples(st.floats(100, 40000), st.floats(10, 20000))


def _reference(seq: list[float], kp: float, ki: float, kd: float, out_lim: float, int_lim: float):
    integ, prev, primed, outs = 0.0, 0.0, False, []
    for e in seq:
        p = prev if primed else e
        i_new = min(max(integ + e, -int_lim), int_lim)
        u = kp * e + ki * i_new + kd * (e - p)
        if abs(u) > out_lim:
            if (u > 0) == (e > 0):
                i_new = integ
                u = kp * e + ki * i_new + kd * (e - p)
            u = max(-out_lim, min(out_lim, u))
        integ, prev, primed = i_new, e, True
        outs.append(u)
    return outs, integ


@settings(max_examples=200, deadline=None)
@given(errors, gains, limits)
def test_pid_is_odd_symmetric(seq, g, lim) -> None:
    a, b = PidState(), PidState()
    for e in seq:
        ua = pid_step(a, e, *g, *lim)
        ub = pid_step(b, -e, *g, *lim)
        assert ub == -ua or abs(ub + ua) <= 1e-9 * max(1.0, abs(ua)), (seq, g, lim)
        assert b.integrator == -a.integrator and b.saturated == a.saturated
        assert abs(ua) <= lim[0] and abs(a.integrator) <= lim[1]


@settings(max_examples=200, deadline=None)
@given(errors, gains, limits)
def test_pid_matches_the_documented_algorithm(seq, g, lim) -> None:
    s = PidState()
    got = [pid_step(s, e, *g, *lim) for e in seq]
    want, integ = _reference(seq, *g, *lim)
    assert got == want, (seq, g, lim)
    assert s.integrator == integ and s.prev_error == seq[-1] and s.primed
    reset(s)
    assert (s.integrator, s.prev_error, s.primed, s.saturated, s.saturated_count) == (
        0.0,
        0.0,
        False,
        False,
        0,
    )
