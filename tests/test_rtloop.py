"""The wall-clock runner: it really runs at a period, counts overruns, and faults on lateness.

Nothing here asserts a speed: timing figures are in `scara bench loop`. The assertions are on
counts the runner must get right whatever the machine's load.
"""

import ctypes
import ctypes.util
import threading
from dataclasses import replace

import pytest

from controller.faults import Fault
from controller.loop import Mode, Request
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOT1
from tools.runners.realtime import Mailbox, RealTimeRunner, RtOptions, histogram
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts


def _runner(opts=None, period_s=1e-3):
    cfg = replace(controller_config(ROBOT1, "original"), period_s=period_s)
    plant = Plant(ROBOT1, dt=period_s)
    start, target = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    plant.set_motor_positions(*start)
    plant.warm_up(start[1], target[1])
    # Functional tests must not depend on the machine's load: a generous lateness bound.
    opts = opts or RtOptions(lateness_bound_s=1.0)
    return RealTimeRunner(SimLink(plant), cfg, opts), plant, target


def test_runs_a_move_on_the_wall_clock():
    runner, plant, target = _runner()
    seen = {}

    def on_tick(tick, out):
        if tick == 1:
            runner.request(Request.ENABLE)
        if runner.mode is Mode.IDLE and "moved" not in seen and tick > 3:
            runner.request(Request.MOVE, target)
            seen["moved"] = tick
        if out.move_complete:
            seen["done"] = tick

    runner.on_tick = on_tick
    rep = runner.run(max_ticks=1100)
    assert rep.ticks == 1100 and "done" in seen
    assert abs(plant.x[0] - target[0]) * ROBOT1.counts_per_rad < 50
    s = rep.summary()
    assert set(s["stages_us"]) == {"read", "step", "write", "sync"}
    assert sum(s["histogram_us"].values()) == rep.ticks


def test_stall_is_counted_as_overruns_and_skip_policy_recovers():
    runner, _, _ = _runner(RtOptions(overrun_policy="skip", lateness_bound_s=0.5))
    runner.on_tick = lambda tick, out: setattr(runner, "stall_s", 0.03) if tick == 50 else None
    rep = runner.run(max_ticks=200)
    assert rep.overruns >= 25
    assert rep.ticks == 200 and rep.fault == ""


def test_catch_up_lateness_latches_timing_fault():
    runner, _, _ = _runner(
        RtOptions(overrun_policy="catch_up", lateness_bound_s=2e-3, lateness_faults_after=5)
    )
    runner.on_tick = lambda tick, out: setattr(runner, "stall_s", 0.05) if tick == 20 else None
    rep = runner.run(max_ticks=150)
    assert runner.state.latch.first.fault is Fault.TIMING
    assert "TIMING" in rep.fault


def test_estop_is_never_lost_to_a_later_request():
    runner, plant, target = _runner()

    def on_tick(tick, out):
        if tick == 1:
            runner.request(Request.ENABLE)
        if tick == 5:
            runner.request(Request.MOVE, target)
        if tick == 300:
            runner.estop()
            runner.request(Request.ENABLE)  # would overwrite a queued request
        if tick > 300:
            assert out.torque_nm == [0.0, 0.0]

    runner.on_tick = on_tick
    runner.run(max_ticks=320)
    assert runner.state.latch.first.fault is Fault.ESTOP


def test_real_time_requests_are_reported():
    runner, _, _ = _runner(RtOptions(fifo_priority=10, mlockall=True, timer_slack_ns=1, lateness_bound_s=1.0))
    # In a thread of its own: SCHED_FIFO and the timer slack apply to the calling thread only.
    out = []
    t = threading.Thread(target=lambda: out.append(runner.run(max_ticks=5)))
    t.start()
    t.join(10)
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.munlockall()
    rep = out[0]
    asked = " ".join(rep.granted + rep.refused)
    assert "SCHED_FIFO" in asked and "mlockall" in asked and "timer slack" in asked


def test_bad_options_and_helpers():
    with pytest.raises(ValueError, match="overrun_policy"):
        RtOptions(overrun_policy="hope")
    m = Mailbox()
    m.put(1)
    m.put(2)
    assert m.take() == 2 and m.take() is None
    from array import array

    h = histogram(array("q", [1000, 7000, 3_000_000]))
    assert h["0-5"] == 1 and h["5-10"] == 1 and h[">2000"] == 1


def test_stalled_loop_drive_watchdog_removes_torque():
    """Stall the wall-clock loop on purpose mid-move: the CAN drives' own watchdog (heartbeat
    consumer) quick-stops them within its timeout, and the controller faults when it resumes."""
    from tools.backends.can import start_can_emulated

    cfg = controller_config(ROBOT1, "original")
    start, target = standard_targets(ROBOT1, stop_positions_counts(ROBOT1)[0])
    s = start_can_emulated(ROBOT1, cfg, start, heartbeat_timeout_ms=300)
    try:
        s.plant.warm_up(start[1], target[1])
        runner = RealTimeRunner(s.link, cfg, RtOptions(lateness_bound_s=10.0))
        seen = {}

        def on_tick(tick, out):
            if tick == 1:
                runner.request(Request.ENABLE)
            if runner.mode is Mode.IDLE and "move" not in seen and tick > 3:
                runner.request(Request.MOVE, target)
                seen["move"] = tick
            if runner.mode is Mode.MOVING and "stall" not in seen and tick > seen["move"] + 200:
                seen["stall"] = tick
                seen["torque_before"] = s.emulator.applied_torque_nm()
                runner.stall_s = 0.3 + 0.5  # longer than the drive's 300 ms consumer time

        runner.on_tick = on_tick
        rep = runner.run(max_ticks=600)
    finally:
        s.close()
    assert "stall" in seen and seen["torque_before"] != (0.0, 0.0)
    assert s.emulator.trips, "the drives did not notice the stalled host"
    assert all(t.silent_s <= 0.3 + 0.2 for t in s.emulator.trips)
    assert runner.state.mode is Mode.FAULT and rep.overruns > 0
