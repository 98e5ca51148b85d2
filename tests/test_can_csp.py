"""CAN in cyclic synchronous position at a slower cycle, without processes or the wall clock: the
emulated drives step the communication cycle (0x1006) the host wrote per SYNC, CSP follows the
host's setpoints to the target, and the spec options (docs/can.md, "Across processes").  The
controller's following error of a late sample: tests/test_loop.py."""

from __future__ import annotations

import pytest

from hal.can.link import DriveState
from sim_backend.physics.robots import get_robot
from tools.backends.can import can_spec_options, csp_config, lockstep_reference_can, start_can_emulated
from tools.backends.trace import move_residual
from tools.errors import UserError
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

ROBOT = get_robot("robot1")
STOP = stop_positions_counts(ROBOT)[3]
START, _ = standard_targets(ROBOT, STOP)


@pytest.mark.parametrize(
    ("mode", "period_s", "steps"), [("cst", 0.001, 1), ("csp", 0.010, 10), ("csp", 0.005, 5)]
)
def test_the_drives_step_the_cycle_the_host_wrote_per_sync(mode, period_s, steps):
    cfg = controller_config(ROBOT, "original")
    cfg = csp_config(cfg, period_s) if mode == "csp" else cfg
    s = start_can_emulated(ROBOT, cfg, START, mode=mode)
    try:
        assert s.emulator.cycle_steps == steps
        assert all(ax.cycle_us == round(period_s * 1e6) for ax in s.emulator.axes)
        before = s.emulator.drive.ticks
        for tick in range(7):
            s.link.read(tick)
            s.link.write([0.0, START[1]] if mode == "csp" else [0.0, 0.0], enable=False, quick_stop=False)
            s.link.sync()
        assert s.emulator.drive.ticks - before == 7 * steps
        assert s.link.stats().extra["mode"] == mode
    finally:
        s.close()


def test_csp_enables_from_where_the_arm_stands_and_follows_a_setpoint():
    """Enabled in CSP the drives hold where they stand (no jump), then reach a setpoint 200
    counts away, interpolated over the cycle and held by their own loop."""
    cfg = csp_config(controller_config(ROBOT, "original"), 0.010)
    s = start_can_emulated(ROBOT, cfg, START, mode="csp")
    try:
        cpr = ROBOT.counts_per_rad
        rest = None
        for tick in range(8):
            fb = s.link.read(tick)
            if rest is None:
                rest = [a.counts for a in fb.axes]
            s.link.write([c / cpr for c in rest], enable=True, quick_stop=False)
            s.link.sync()
        assert s.emulator.states() == (DriveState.OPERATION_ENABLED,) * 2
        fb = s.link.read(8)
        assert all(abs(a.counts - r) <= 2 for a, r in zip(fb.axes, rest, strict=True)), (fb, rest)
        goal = [rest[0], rest[1] + 200]
        for tick in range(9, 60):
            s.link.read(tick)
            s.link.write([c / cpr for c in goal], enable=True, quick_stop=False)
            s.link.sync()
        fb = s.link.read(60)
        assert abs(fb.axes[1].counts - goal[1]) <= 2 and abs(fb.axes[0].counts - goal[0]) <= 2, fb
        assert s.emulator.command_counts() == (float(goal[0]), float(goal[1]))
    finally:
        s.close()


def test_the_lockstep_csp_reference_reaches_the_stop():
    tr, target = lockstep_reference_can(ROBOT, "original", STOP, 0.010)
    res, _, end = move_residual(tr, target)
    assert target[1] == STOP and all(abs(e - t) <= 1 for e, t in zip(end, target, strict=True)), end
    assert 0.0 < res.amplitude_mm < 1.0, res


def test_the_spec_options_of_a_csp_link():
    opts = can_spec_options(
        "can:x@slcan?mode=csp&cycle_ms=10&lost_budget=50", "slcan", "mode=csp&cycle_ms=10&lost_budget=50"
    )
    assert opts == {"mode": "csp", "period_s": 0.010, "lost_budget": 50}
    for bad in ("cycle_ms=10", "mode=csv", "mode=csp&cycle_ms=0", "mode=csp&cycle_ms=x"):
        with pytest.raises(UserError):
            can_spec_options(f"can:x?{bad}", "slcan", bad)  # a CST link runs at the loop's period


def test_csp_config_supervises_the_link_at_its_cycle():
    base = controller_config(ROBOT, "original")
    cfg = csp_config(base, 0.010, timeout_cycles=25)
    assert cfg.period_s == 0.010 and cfg.stale_limit_ticks == 27
    a, b = cfg.axes[0], base.axes[0]
    assert a.following_error_limit_counts == pytest.approx(
        b.following_error_limit_counts + 4 * 0.010 * b.v_max * b.counts_per_rad
    )
    assert csp_config(base, 0.010).stale_limit_ticks == 5  # 50 ms


def test_a_burst_of_answers_after_a_stall_is_read_late_not_new():
    """The drives' line stalls mid-move (the emulator holds its lock, as a stalled process or pty
    would): SYNCs and setpoints queue, then the answers to the older SYNCs come in a burst.  Each
    sample carries the tick of the SYNC it answers, so the controller checks it against that
    tick's command and the move goes on; read as the answer to the SYNC just sent (the soak's
    FOLLOWING_ERROR, docs/benchmarks.md "CAN at low load") a position 9 cycles old was compared
    with the present command at full speed."""
    from controller.loop import Mode, Request, new_state
    from tools.runners.cycle import run_cycle

    timeout_cycles, stalled = 25, 9
    cfg = csp_config(controller_config(ROBOT, "original"), 0.010, timeout_cycles)
    s = start_can_emulated(
        ROBOT, cfg, START, mode="csp", timeout_cycles=timeout_cycles, lost_budget=50, rx_timeout_s=0.03
    )
    state = new_state(cfg)
    tick = 0

    def cycle(request=None, targets=None):
        nonlocal tick
        fb, _ = run_cycle(s.link, state, tick, request, targets)
        tick += 1
        return fb

    try:
        cycle(Request.ENABLE)
        while state.mode is not Mode.IDLE and tick < 30:
            cycle()
        assert state.mode is Mode.IDLE, state.latch.first
        _, target = standard_targets(ROBOT, STOP)
        cycle(Request.MOVE, target)
        while max(abs(c) for c in state.recent_commands.latest()) == 0 or tick < 45:
            cycle()  # into the move, at speed
        now, before = state.recent_commands.latest(), state.recent_commands.latest(1)
        per_cycle = max(abs(a - b) for a, b in zip(now, before, strict=True)) * ROBOT.counts_per_rad
        limit = max(a.following_error_limit_counts for a in cfg.axes)
        assert per_cycle * stalled > 1.2 * limit, (per_cycle, limit)  # a stall's lag is over the limit
        with s.emulator.lock:  # the line stalls
            for _ in range(stalled):
                cycle()
        ages = []
        for _ in range(4):  # the burst
            fb = cycle()
            ages.append(fb.tick - min(a.sample_tick for a in fb.axes))
        while state.mode is Mode.MOVING and tick < 400:
            cycle()
        first = state.latch.first
        assert state.mode is Mode.IDLE and first is None, (first, ages, s.link.stats())
    finally:
        s.close()


class IdleCsp:
    """A CSP link at 10 ms to the emulated drives in lock-step (TIMEOUT after 25 cycles,
    ``lost_budget`` 50, as the deployment tests), enabled and at rest: ``cycle()`` runs one tick
    and returns its feedback."""

    def __init__(self, rx_timeout_s: float) -> None:
        from controller.loop import Mode, Request, new_state

        cfg = csp_config(controller_config(ROBOT, "original"), 0.010, 25)
        self.s = start_can_emulated(
            ROBOT, cfg, START, mode="csp", timeout_cycles=25, lost_budget=50, rx_timeout_s=rx_timeout_s
        )
        self.state = new_state(cfg)
        self.tick = 0
        try:
            self.cycle(Request.ENABLE)
            while self.state.mode is not Mode.IDLE and self.tick < 30:
                self.cycle()
            assert self.state.mode is Mode.IDLE, self.state.latch.first
        except BaseException:
            self.s.close()
            raise

    def cycle(self, request=None):
        from tools.runners.cycle import run_cycle

        fb, _ = run_cycle(self.s.link, self.state, self.tick, request, None)
        self.tick += 1
        return fb


def test_answers_read_late_are_late_not_lost_and_a_lost_tpdo_still_counts():
    """The answers stall again and again (the emulator holds its lock, as a receive thread kept
    from the interpreter by the console's screen leaves the TPDOs unread, docs/console.md): every
    TPDO comes, late, and answers the SYNC it was sent for, so none counts against
    ``lost_budget``. Before, an answer later than the next SYNC counted as lost: these 10 stalls
    of 7 cycles (140 late answers over both drives) latched LOST_FRAMES over the budget of 50,
    the console test's fault at load 14 (``test_deploy.py::test_console_over_a_real_path[can]``).
    A TPDO the drive never sent still counts, and the link's tallies say which is which."""
    from controller.loop import Mode

    stalled, stalls = 7, 10
    h = IdleCsp(rx_timeout_s=0.03)
    s, state, cycle = h.s, h.state, h.cycle
    try:
        for _ in range(stalls):
            with s.emulator.lock:  # the answers wait
                for _ in range(stalled):
                    cycle()
            for _ in range(5):
                cycle()
        st = s.link.stats()
        assert state.mode is Mode.IDLE and state.latch.first is None, (state.latch.first, st)
        assert st.extra["tpdo_lost_in_window"] == 0, st
        assert st.extra["tpdo_late"] >= 2 * stalls * stalled, st
        s.emulator.drop_tpdos("T", 1)  # one the drive never sends
        for _ in range(5):
            cycle()
        st = s.link.stats()
        assert st.extra["tpdo_lost_in_window"] == 1 and state.latch.first is None, (state.latch.first, st)
    finally:
        s.close()


def test_a_slow_receive_thread_drains_its_backlog_within_the_wait(monkeypatch):
    """The host's receive thread is slow (2 ms a TPDO, as one kept from the interpreter by the
    console's screen) and the line stalls for 12 cycles: after it the answers of the older SYNCs
    come first.  The wait is for the answer to the SYNC just sent, so the backlog drains within a
    wait or two and the samples are of the present tick again.  Before, the wait ended at the
    first TPDO of each drive, the host sent its next SYNC at once, and the backlog never drained:
    "answered 11 cycles in a row with earlier SYNC(s) unanswered", LOST_FRAMES (the console test
    at load 23, ``test_deploy.py::test_console_over_a_real_path[can]``)."""
    import time

    from hal.can.link import CanOpenLink

    quick = CanOpenLink._on_tpdo

    def slow(self, i, pmap):
        time.sleep(0.002)
        quick(self, i, pmap)

    monkeypatch.setattr(CanOpenLink, "_on_tpdo", slow)
    stalled = 12
    # lock-step: the wait (0.1 s) drains the backlog of 24 TPDOs at 2 ms each, and at 5x that
    # on a loaded machine within a few cycles
    h = IdleCsp(rx_timeout_s=0.1)
    s, state, cycle = h.s, h.state, h.cycle
    try:
        with s.emulator.lock:  # the line stalls
            for _ in range(stalled):
                cycle()
        ages = [max(fb.tick - a.sample_tick for a in fb.axes) for fb in (cycle() for _ in range(30))]
        assert state.latch.first is None, (state.latch.first, ages, s.link.stats())
        assert ages[-10:] == [0] * 10, ages
    finally:
        s.close()
