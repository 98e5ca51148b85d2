"""Servo-card PID against a sequence computed by hand."""

from controller.pid import PidState, pid_step


def test_hand_computed_sequence():
    s = PidState()
    kp, ki, kd = 2.0, 0.5, 10.0
    errors = [4.0, 6.0, 5.0, -1.0]
    # by hand: I = 4, 10, 15, 14; D = 0 (first sample), 2, -1, -6
    expected = [
        2 * 4 + 0.5 * 4 + 10 * 0,
        2 * 6 + 0.5 * 10 + 10 * 2,
        2 * 5 + 0.5 * 15 + 10 * -1,
        2 * -1 + 0.5 * 14 + 10 * -6,
    ]
    got = [pid_step(s, e, kp, ki, kd, 1e9, 1e9) for e in errors]
    assert got == expected


def test_output_clamp_and_saturation_count():
    s = PidState()
    outs = [pid_step(s, 1000.0, 45.0, 1.0, 180.0, 32767.0, 1e9) for _ in range(3)]
    assert outs[0] == 32767.0 and s.saturated and s.saturated_count == 3


def test_anti_windup_holds_integrator_in_saturation():
    s = PidState()
    for _ in range(100):
        pid_step(s, 1000.0, 45.0, 1.0, 0.0, 32767.0, 1e9)
    # 45 * 1000 saturates at once: the integrator never grows while saturated.
    assert s.integrator == 0.0
    # Integrator limit clamps.
    s2 = PidState()
    for _ in range(100):
        pid_step(s2, 10.0, 1.0, 1.0, 0.0, 1e9, 50.0)
    assert s2.integrator == 50.0


def test_no_derivative_kick_on_first_sample():
    s = PidState()
    assert pid_step(s, 7.0, 0.0, 0.0, 100.0, 1e9, 1e9) == 0.0
