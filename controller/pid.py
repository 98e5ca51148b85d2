"""Servo-card PID for one axis, in the discrete form of motion-control cards (LM628 family).

Per sample k, with the position error in encoder counts ``e[k] = cmd_counts - enc_counts``::

    I[k] = clamp(I[k-1] + e[k], +-integrator_limit)     (held while the output saturates
                                                          in the direction of e: anti-windup)
    u[k] = Kp e[k] + Ki I[k] + Kd (e[k] - e[k-1]) + u_ff[k]
    u_out = clamp(u[k], +-output_limit)                  (PID units, a 16-bit DAC: 32767)
    torque = u_out * torque_per_unit                     (N m)

Gain units: Kp is PID units per count of error; Ki PID units per count-sample of summed error;
Kd PID units per count of error change in one sample (the derivative sample interval is one
loop period). The derivative acts on the error, so a step in the command kicks the output;
the trajectory generator's commands are continuous, so it never sees one.  ``u_ff`` is an
optional feed-forward (the commanded acceleration's torque, in PID units; 0 on the paper's card),
inside the clamp so that saturation and anti-windup see the whole output.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PidState:
    integrator: float = 0.0
    prev_error: float = 0.0
    primed: bool = False  # False until the first sample: no derivative kick at enable
    saturated: bool = False
    saturated_count: int = 0  # consecutive saturated samples (LinuxCNC's saturated-count)


def pid_step(
    state: PidState,
    error_counts: float,
    kp: float,
    ki: float,
    kd: float,
    output_limit: float,
    integrator_limit: float,
    feedforward: float = 0.0,
) -> float:
    """Advance one sample; returns the clamped output in PID units and updates ``state``."""
    prev = state.prev_error if state.primed else error_counts
    integ = state.integrator + error_counts
    if integ > integrator_limit:
        integ = integrator_limit
    elif integ < -integrator_limit:
        integ = -integrator_limit
    u = kp * error_counts + ki * integ + kd * (error_counts - prev) + feedforward
    if u > output_limit or u < -output_limit:
        # Anti-windup: keep the old integrator if integrating pushed further into saturation.
        if (u > 0) == (error_counts > 0):
            integ = state.integrator
            u = kp * error_counts + ki * integ + kd * (error_counts - prev) + feedforward
        u = output_limit if u > output_limit else (-output_limit if u < -output_limit else u)
        state.saturated = abs(u) >= output_limit
    else:
        state.saturated = False
    state.saturated_count = state.saturated_count + 1 if state.saturated else 0
    state.integrator = integ
    state.prev_error = error_counts
    state.primed = True
    return u


def reset(state: PidState) -> None:
    state.integrator = 0.0
    state.prev_error = 0.0
    state.primed = False
    state.saturated = False
    state.saturated_count = 0
