"""The PID's saturation flag and count: saturated only when the returned output sits at a limit,
and always when it was clamped to it, over random gains and error sequences (Hypothesis);
including the anti-windup case, where the recomputed output falls back inside. A survivor of
``scara bench mutation`` (pid.py's flag, docs/benchmarks.md)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from controller.pid import PidState, pid_step

errors = st.lists(st.floats(-5000, 5000, allow_nan=False), min_size=1, max_size=40)


@given(
    seq=errors,
    kp=st.floats(0, 20),
    ki=st.floats(0, 5),
    kd=st.floats(0, 20),
    out_lim=st.floats(1, 3e4),
    int_lim=st.floats(1, 1e5),
)
def test_saturated_exactly_when_the_output_is_at_a_limit(seq, kp, ki, kd, out_lim, int_lim) -> None:
    s = PidState()
    count = 0
    for e in seq:
        u = pid_step(s, e, kp, ki, kd, out_lim, int_lim)
        # (an output exactly at the limit without clamping is not counted as saturated)
        assert s.saturated is (abs(u) >= out_lim) or abs(u) == out_lim, (e, u, out_lim)
        assert not s.saturated or abs(u) == out_lim, (e, u, out_lim)
        count = count + 1 if s.saturated else 0
        assert s.saturated_count == count, (e, u, count)


def test_anti_windup_that_falls_back_inside_is_not_saturated() -> None:
    """Integrating would push past the limit; without that step the output is inside."""
    s = PidState(integrator=90.0)
    u = pid_step(s, 20.0, 0.0, 1.0, 0.0, 100.0, 1000.0)  # 90 + 20 > 100: keep the old 90
    assert u == 90.0 and not s.saturated and s.saturated_count == 0


def test_an_output_landing_exactly_on_the_limit_is_not_clamped_and_keeps_integrating() -> None:
    """u exactly at the output limit (integrator 99 + error 1, ki 1, limit 100) is inside the
    range: the integrator advances to 100 and the output is 100, unsaturated. Anti-windup acts
    only beyond the limit; at one count beyond it, the integrator holds and the output falls
    back inside."""
    for sign in (1.0, -1.0):
        s = PidState(integrator=99.0 * sign, primed=True, prev_error=sign)
        assert pid_step(s, sign, 0.0, 1.0, 0.0, 100.0, 1e6) == 100.0 * sign
        assert s.integrator == 100.0 * sign and not s.saturated and s.saturated_count == 0, s
        beyond = PidState(integrator=100.0 * sign, primed=True, prev_error=sign)
        assert pid_step(beyond, sign, 0.0, 1.0, 0.0, 100.0, 1e6) == 100.0 * sign
        assert beyond.integrator == 100.0 * sign, beyond  # held: integrating pushed beyond


def test_anti_windup_below_a_unit_output_limit() -> None:
    """An output limit under one unit: a negative output past the limit with a negative error
    keeps the old integrator (the sign test is ``u > 0``, not ``u > -1``; a survivor of
    ``scara bench mutation`` seed 1980388997, pid.py:53)."""
    s = PidState(integrator=-0.4)
    u = pid_step(s, -0.3, 0.0, 1.0, 0.0, 0.5, 10.0)  # -0.4 - 0.3 = -0.7 < -0.5: keep the old -0.4
    assert u == -0.4 and s.integrator == -0.4 and not s.saturated, (u, s)
