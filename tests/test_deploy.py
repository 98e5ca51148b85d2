"""The deployment path end to end: ``scara emulate ...`` in another process, the host on the wall
clock (``tools.runners.realtime``) through the real-hardware backends (docs/modbus.md, docs/can.md).

One emulator process per link (Modbus TCP, Modbus RTU, CAN through an SLCAN adapter on a pty in
cyclic synchronous position) serves, in order: the standard move (the emulator's trace of the
arm compared with the in-process lock-step run of the same drive), a garbled line (SIGUSR1), a
stalled drive (SIGSTOP), and a killed drive (SIGKILL).  Bounds are generous for a loaded 2-core
machine and stated with each test; timing targets live in ``scara bench deploy``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from controller.loop import Mode
from hal.modbus.link import DRIVE_PERIOD_S
from sim_backend.physics.robots import get_robot
from tools.backends.emulator_process import EmulatorProcess
from tools.backends.registry import open_backend
from tools.backends.trace import disturbance, last_enable, move_residual
from tools.runners.realtime import RtOptions
from tools.runners.realtime_move import deployment_options, run_move_realtime
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

ROOT = Path(__file__).resolve().parents[1]
ROBOT = get_robot("robot1")
PRESET = "original"
POSITION = 3
STOP = stop_positions_counts(ROBOT)[POSITION]
START, TARGET = standard_targets(ROBOT, STOP)


#: SCHED_FIFO for the host's loop and the emulator's threads, as a deployment asks for it (a
#: drive's servo is hardware, it does not wait for a loaded scheduler); where the system refuses,
#: both run without it, and the stall rule below still applies.  The runner gives the policy
#: back when its run ends.
FIFO_PRIORITY = 20


#: Loaded-machine timing: a tick counts as late past a whole cycle, and only 300 late ticks in
#: 1000 make a TIMING fault (the deployment default is half a cycle and 50: ``deployment_options``).
def loose(period_s: float) -> RtOptions:
    return dataclasses.replace(
        deployment_options(period_s),
        lateness_bound_s=period_s,
        lateness_faults_after=300,
        fifo_priority=FIFO_PRIORITY,
    )


#: Host link options for the fault tests: 100 ms a try, 2 retries (300 ms of silence is a fault),
#: the drive's watchdog at 1 s.
MODBUS_OPTS = "timeout_ms=100&retries=2&watchdog_ms=1000"
#: Detection bound: (retries + 1) attempts of up to two timeouts each (pymodbus waits one timeout
#: for the first bytes and, when bytes came but no frame, one more for the rest) + 2 cycles,
#: plus 0.7 s for a loaded scheduler.
SLACK_S = 0.7

#: The CSP cycle over the SLCAN adapter on a pty (what ``scara emulate can --interface slcan-pty``
#: suggests): the drives close the position loop at 1 kHz and interpolate the host's setpoints
#: over the cycle (docs/can.md, "Across processes", has the measured round trips).
CAN_CYCLE_S = 0.010
#: Host link options for every CAN phase, from the path's measured latency (docs/can.md,
#: "Across processes": a pty pass waits up to 205 ms at load 19, a vCPU is stolen for 100 ms):
#: one silence of up to 250 ms is tolerated -- TIMEOUT after 25 cycles without a TPDO, LOST_FRAMES
#: past 50 missing TPDOs (two a cycle) in 1000 cycles, HEARTBEAT after 300 ms on both sides (the
#: drives' consumer time) -- and a dead drive is still detected within ``can_bound_s``.  CRC
#: after more than 3 corrupt frames in 1000 cycles, as by default.
CAN_OPTS = "timeout_cycles=25&lost_budget=50&heartbeat_timeout_ms=300"


def spec_with(spec: str, opts: str) -> str:
    return spec + ("&" if "?" in spec else "?") + opts if opts else spec


def open_session(spec: str):
    """The backend as a deployment opens it: the loop's SCHED_FIFO priority also for a CAN link's
    receive thread (``open_backend(fifo=)``; a Modbus link has none)."""
    cfg = controller_config(ROBOT, PRESET)
    return open_backend(spec, ROBOT, cfg, START, connect_s=20.0, fifo=FIFO_PRIORITY)


def fresh_status(link, tries: int = 20):
    """The drive's status from a good transaction (after a stall the line may need a few)."""
    for _ in range(tries):
        link.sync()
        fb = link.read(0)
        if not fb.link_fault:
            return fb
        time.sleep(0.05)
    return None


def inject_after_start(sig: int, emu: EmulatorProcess, started: threading.Event, fault_seen: threading.Event):
    """A thread: wait until the drives are enabled, hold 0.3 s, send ``sig``; after a stall,
    continue the emulator once the host has seen the fault.  Returns (thread, times)."""
    times: dict = {}

    def run() -> None:
        if not started.wait(30):
            return
        time.sleep(0.3)
        times["t0"] = time.monotonic()
        emu.signal(sig)
        if sig == signal.SIGSTOP:
            fault_seen.wait(10)
            time.sleep(0.3)
            emu.signal(signal.SIGCONT)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, times


def fault_phase(emu: EmulatorProcess, spec: str, sig: int, expect: str, bound_of=None):
    """One injected fault: detected as a LINK fault naming ``expect`` within the bound
    (``bound_of(link, cfg)``, s; default the Modbus one), then zero torque."""
    session = open_session(spec)
    link, cfg = session.link, session.cfg
    started, fault_seen = threading.Event(), threading.Event()
    th, times = inject_after_start(sig, emu, started, fault_seen)
    try:
        link.reset()  # the drive may still latch the previous phase's fault: an explicit reset
        link.sync()  # sent before the runner's first read
        link.read(0)
        mv = run_move_realtime(
            link,
            cfg,
            None,
            0.0,
            loose(cfg.period_s),
            hold_s=6.0,
            after_fault_s=1.0,
            started=started,
            on_tick=lambda tick, out: fault_seen.set() if out.mode is Mode.FAULT else None,
        )
        th.join(15)
        fb = fresh_status(link) if sig != signal.SIGKILL else None
    finally:
        session.close()
    assert "t0" in times, mv.faults
    assert mv.faults.startswith("LINK") and expect in mv.faults, mv.faults
    if bound_of is not None:
        bound = bound_of(link, cfg)
    else:
        lcfg = link.cfg
        bound = 2 * (lcfg.retries + 1) * lcfg.timeout_s + 2 * cfg.period_s + SLACK_S
    delay = mv.fault_time_s - times["t0"]
    assert 0.0 < delay <= bound, (delay, bound)
    # zero torque: from the fault on, the host sends its safe stop every cycle
    k = mv.log.mode.index("fault")
    assert not any(mv.log.drive_enable[k:]) and all(t == (0.0, 0.0) for t in mv.log.torque_nm[k:])
    if fb is not None:  # and the drive reports its torque off
        assert not any(a.enabled for a in fb.axes), fb
    return delay, bound, mv.link


@pytest.mark.parametrize("kind", ["modbus-tcp", "modbus-rtu"])
def test_modbus_deployment_end_to_end(kind, tmp_path):
    """The standard move over a real Modbus backend against ``scara emulate`` in another process,
    then a garbled line, a stalled drive and a killed drive, each detected within
    2 (retries + 1) x timeout + 2 cycles + 0.7 s, leaving zero torque."""
    import tools.backends.modbus as bm

    emu = EmulatorProcess(
        kind, str(tmp_path / f"{kind}-trace.npz"), POSITION, extra=("--fifo", str(FIFO_PRIORITY))
    )
    try:
        assert emu.spec.startswith(kind + ":"), emu.lines
        # 1. the standard move, planned from where the drive reports the arm.  Up to 3 attempts:
        # one the wall clock disturbed -- a slip of the drive's setpoint stream (a setpoint past
        # its jitter buffer: the host or the link stalled, the drive's command held; or the
        # drive's grid of the host's cycles moved a tick mid-move), or a gap of over 3 cycles in the
        # emulator's servo clock -- measures the machine, not the link, and is repeated (from
        # the start again), also when the disturbance made the host fault (a following error).
        # This VM's hypervisor takes a vCPU away for 100 ms a few times a minute under load (a
        # SCHED_FIFO sleeper sees the gap, /proc/stat the 10 jiffies of steal: docs/modbus.md,
        # "Deployment").  If all 3 are disturbed, every other check still runs and the residual
        # comparison is reported as not made (an expected failure naming the disturbances).
        ref_mm = bm.lockstep_reference_mm(kind.split("-")[1], ROBOT, PRESET, STOP)
        stalls = []
        for attempt in range(3):
            mv, tr, dist = _standard_move_attempt(emu, attempt)
            period = mv.period_s
            host_gap = float(np.max(np.diff(mv.log.t_s))) if len(mv.log.t_s) > 1 else 0.0
            print(
                f"{kind}: attempt {attempt}: {mv.faults or 'no fault'}; {dist}, host tick gap "
                f"{host_gap * 1e3:.1f} ms; link {mv.link}"
            )
            if not dist.over(period):
                break
            stalls.append((dist.stream_slips, round(dist.servo_gap_s * 1e3, 1), mv.faults[:40]))
        compared = not mv.faults
        if compared:
            assert mv.link["frames_received"] > 100 and mv.link["crc_errors"] == 0, mv.link
            res, first, end = move_residual(tr, mv.target_counts)
            ratio = res.amplitude_mm / ref_mm
            print(f"{kind}: amplitude {res.amplitude_mm:.4f} mm vs {ref_mm:.4f} mm ({ratio:.3f})")
            assert all(abs(e - t) <= 1 for e, t in zip(end, mv.target_counts, strict=True)), (
                end,
                mv.target_counts,
            )
            assert all(abs(e - t) <= 1 for e, t in zip(mv.final_counts, mv.target_counts, strict=True))
        if attempt == 0 and compared:
            # the host planned from where the drive had the arm when it came up enabled (not
            # from the standard start it would have assumed); within 10 counts: the host's
            # reading is a cycle older, the disabled arm creeps
            on = int(np.flatnonzero(tr["enabled"] > 0)[0])
            drive_start = (tr["counts_t"][on], tr["counts_r"][on])
            assert all(abs(h - d) <= 10 for h, d in zip(mv.start_counts, drive_start, strict=True)), (
                mv.start_counts,
                drive_start,
            )
        # The residual against the lock-step run, within 10 % (docs/modbus.md "Deployment": the
        # emulator's laser fixture at the destination as in lock-step; measured 0.97-1.01 here,
        # 0.966-1.014 over unstalled soak moves), checked at the end, after the fault phases.
        # 2.-4. faults in the emulator process
        spec = spec_with(emu.spec, MODBUS_OPTS)
        for sig, expect in (
            (signal.SIGUSR1, "CRC"),
            (signal.SIGSTOP, "TIMEOUT"),
            (signal.SIGKILL, "TIMEOUT"),
        ):
            if sig == signal.SIGUSR1:
                try:
                    delay, bound, _ = fault_phase(emu, spec, sig, expect)
                finally:
                    emu.signal(signal.SIGUSR2)
            else:
                delay, bound, _ = fault_phase(emu, spec, sig, expect)
            name = signal.Signals(sig).name
            print(f"{kind}: {name} detected after {delay * 1e3:.0f} ms (bound {bound * 1e3:.0f} ms)")
    finally:
        emu.close()
    if len(stalls) == 3:
        pytest.xfail(
            f"{kind}: the residual not compared: the wall clock disturbed every attempt (stream "
            f"slips, emulator gap ms, fault): {stalls}"
            + (f"; the last gave {ratio:.2f} x the lock-step run's" if compared else "")
        )
    # an undisturbed attempt that faulted is a failure of the link, named as such
    assert compared, f"{kind}: the undisturbed attempt {attempt} faulted: {mv.faults}"
    assert abs(ratio - 1.0) <= 0.10, f"{kind}: residual {ratio:.3f} x the lock-step run's (within 10 %)"


def _standard_move_attempt(emu: EmulatorProcess, attempt: int, opts: str = MODBUS_OPTS):
    """One attempt at the standard move (after the first, back to the start untimed first):
    (RealtimeMove, the emulator's trace, the Disturbance over the move).  A fault the wall clock
    did not cause (no disturbance) fails here."""
    mv = None
    if attempt:  # back to the start, untimed, in a session of its own: closing it disables the
        # drive, so that the measured move, as the first attempt's, starts from the drive's
        # enable (where it locks to the host's cycles afresh; still locked to the back move's
        # runner, every setpoint of the move would come off its grid)
        session = open_session(spec_with(emu.spec, opts))
        try:
            # (the watchdog may have latched while the last attempt was closing, or the last
            # attempt faulted: a reset)
            session.link.reset()
            session.link.sync()  # the reset goes out (drive disabled) before the runner reads
            session.link.read(0)
            back = run_move_realtime(session.link, session.cfg, START, 1.5, loose(session.cfg.period_s))
        finally:
            session.close()
        if back.faults:
            mv = back
    if mv is None:
        session = open_session(spec_with(emu.spec, opts))
        try:
            mv = run_move_realtime(
                session.link,
                session.cfg,
                TARGET,
                1.6,  # the residual's 1.5 s, and the drive's lag behind the host's completion
                loose(session.cfg.period_s),
            )
        finally:
            session.close()
    tr = emu.dump_trace()
    if mv.faults:  # from the drive's last enable on
        dist = disturbance(tr, last_enable(tr), tr["t_s"].size)
        assert dist.over(mv.period_s), f"{mv.faults} ({dist}; link {mv.link})"
    else:  # over the move: the drive's command from the move's start to the target (a slip
        # before it, while the drive holds the start and settles its grid, moves nothing)
        _, first, _ = move_residual(tr, mv.target_counts)
        cycle_ticks = round(mv.period_s / DRIVE_PERIOD_S)
        dist = disturbance(tr, max(0, first - mv.move_ticks * cycle_ticks), first + 1)
    return mv, tr, dist


# --- the console over a real path ------------------------------------------------------------


@pytest.fixture
def _pilot_does_not_wait_for_an_idle_process(monkeypatch):
    """As in tests/test_console.py: the control loop never lets the process's CPU go idle."""
    import textual.app
    import textual.pilot

    async def settle(min_sleep: float = 0.0, max_sleep: float = 1.0) -> None:
        await asyncio.sleep(0.02)

    monkeypatch.setattr(textual.pilot, "wait_for_idle", settle)
    monkeypatch.setattr(textual.app, "wait_for_idle", settle)


#: The console over each real path: (emulator kind, its extra arguments, the host's options, cycle).
CONSOLE_PATHS = {
    "modbus-tcp": ("modbus-tcp", (), "MODBUS", 0.005),
    "modbus-rtu": ("modbus-rtu", (), "MODBUS", 0.010),
    "can": ("can", ("--interface", "slcan-pty"), "CAN", CAN_CYCLE_S),
}


@pytest.mark.parametrize("path", list(CONSOLE_PATHS))
def test_console_over_a_real_path(path, tmp_path, _pilot_does_not_wait_for_an_idle_process):
    """``scara console --backend modbus-tcp:127.0.0.1:PORT`` (and ``modbus-rtu:PTY``,
    ``can:PTY@slcan?mode=csp&cycle_ms=10``) against ``scara emulate`` in another process: enable,
    a capture trigger, a test move that ends at its stop, and the capture written as a link
    capture (a drive has no end-effector sensor: the command, the motor encoders as read over
    the link and the following error, labelled as such), in which the move's response shows:
    the encoders go from the start to the stop."""
    from tools.console.app import ConsoleApp
    from tools.console.engine import CaptureSettings, MoveSettings, build_engine, set_switch_interval
    from tools.console.link_capture import KIND, read_link_capture

    kind, extra, opts, period = CONSOLE_PATHS[path]
    opts = {"MODBUS": MODBUS_OPTS, "CAN": CAN_OPTS}[opts]
    with EmulatorProcess(kind, position=POSITION, extra=(*extra, "--fifo", str(FIFO_PRIORITY))) as emu:
        engine = build_engine(
            # the screen's start-up stalls this loaded machine's loop for many cycles: lateness
            # is the benchmarks' business here, not a fault (``--lateness-ms 1000``); the link
            # gets the fault tests' timeouts (100 ms a try, or CAN's 250 ms) for the same reason
            spec_with(emu.spec, opts),
            "robot1",
            PRESET,
            None,
            captures=str(tmp_path / "captures"),
            lateness_ms=1000.0,
            fifo=FIFO_PRIORITY,  # the loop thread, as a deployment asks (given back at its end)
            connect_s=20.0,  # a round trip measured over the budget at a busy moment: measured again
        )
        engine.move = MoveSettings(t_deg=10.0, position=POSITION, record_s=0.3, dwell_s=0.1)
        # from 20 cycles before the move's first tick to 300 after it (1.5 s at 5 ms, 3 s at 10)
        engine.capture = CaptureSettings(pre=20, post=300)
        app = ConsoleApp(engine)

        async def until(pilot, cond, what, timeout=30.0):
            t0 = time.monotonic()
            while not cond():
                assert time.monotonic() - t0 < timeout, (what, engine.messages[-6:], engine.mode)
                await pilot.pause(0.05)

        async def main():
            async with app.run_test(size=(160, 48)) as pilot:
                await pilot.pause()
                await pilot.press("f2")
                await until(pilot, lambda: engine.mode is Mode.IDLE, "IDLE after F2")
                await pilot.press("f8")  # trigger: the move's start
                await until(pilot, lambda: engine.capture.trigger == "start", "trigger after F8")
                await pilot.press("f5")
                await until(pilot, lambda: engine.seq is None and engine.result is not None, "move result")
                await pilot.press("f9")
                await until(pilot, lambda: engine.last_capture_dir is not None, "capture written after F9")

        old = set_switch_interval()
        try:
            asyncio.run(main())
        finally:
            engine.close()
            sys.setswitchinterval(old)
        assert engine.opts.overrun_policy == "catch_up" and engine.cfg.period_s == period
        r = engine.results[0]
        assert r.stop_counts == STOP and r.amplitude_mm is None and 0.1 < r.completion_s < 1.5
        # after the move, only the runner's own TIMING fault is allowed: a scheduler stall of this
        # loaded machine (over a second: --lateness-ms 1000), which the runner is right to fault.
        # On CAN the TPDOs are taken by python-can's receive thread, which waits for the
        # interpreter while the screen and the capture writer hold it: its answers come late, and
        # the link reads them late, not lost (before, LOST_FRAMES in 9 of 10 runs at load 14-17
        # during the move, docs/console.md), so no LINK fault is allowed here either
        fault = engine.fault_text()
        assert engine.mode is not Mode.FAULT or set(fault[0].split("|")) <= {"TIMING"}, fault
        assert abs(engine.runner.state.hold_rad[1] * engine.cfg.axes[1].counts_per_rad - STOP) < 1e-6
        log = "\n".join(t for _, t in engine.messages)
        assert "does not measure the end effector" in log, log
        meta, cols = read_link_capture(engine.last_capture_dir)
        assert meta["kind"] == KIND and "no end-effector measurement" in meta["not_measured"], meta
        assert meta["backend"].startswith(kind + ":") and meta["period_s"] == period, meta
        # a position link (Modbus, CAN in CSP) carries no torque: the capture has none
        assert set(cols) == {
            "run",
            "position",
            "stop_counts",
            "t_s",
            "cmd_T",
            "cmd_R",
            "enc_T",
            "enc_R",
            "ferr_T",
            "ferr_R",
        }
        assert cols["t_s"].size == 320 and np.all(cols["stop_counts"] == STOP), cols["t_s"].size
        # the response: the R encoder from where the move started to the stop, behind the
        # command (the position is read a cycle or more after it is sampled); 1.5 s after the
        # start it rests at the stop within 2 counts.  Where the encoder is against the command
        # at the first sample is not asserted: the drive's hold after enable still moves it
        # (2.1 and 13.1 counts behind were seen on clean-clone CI runs)
        enc, cmd = cols["enc_R"], cols["cmd_R"]
        assert abs(enc[-1] - STOP) <= 2 and abs(cmd[-1] - STOP) < 1, (enc[-1], cmd[-1])
        assert abs(enc[0] - STOP) > 1000 and abs(cmd[0] - STOP) > 1000, (enc[0], cmd[0])
        assert np.max(np.abs(cols["ferr_R"])) > 10, "the capture shows no following error: no move"


# --- CAN across processes: an SLCAN adapter on a pty ------------------------------------------


def can_bound_s(link, cfg) -> float:
    """The detection bound of a CAN link fault: the slowest of its rules to trip on a silent or
    garbled drive -- ``timeout_cycles`` cycles without a TPDO, the heartbeat timeout, or
    ``crc_budget + 1`` corrupt TPDOs at two a cycle -- plus 2 cycles (the fault's tick and the
    one the TPDO wait ends in), plus ``SLACK_S`` for a loaded scheduler."""
    lc = link.cfg
    rules = (
        lc.timeout_cycles * cfg.period_s,
        lc.heartbeat_timeout_ms / 1e3,
        (lc.lost_budget + 2) // 2 * cfg.period_s,
        (lc.crc_budget + 2) // 2 * cfg.period_s,
    )
    return max(rules) + 2 * cfg.period_s + SLACK_S


def test_can_deployment_end_to_end_over_slcan(tmp_path):
    """``scara emulate can --interface slcan-pty`` in another process, the host through
    python-can's ``slcan`` interface in cyclic synchronous position at 10 ms on the real-time
    runner: the standard move (the emulator's trace against the lock-step run of the same drives
    at the same cycle, within 10 %; at rest within 1 count), then a garbled line (SIGUSR1:
    CRC), a stalled drive (SIGSTOP) and a killed one (SIGKILL), each detected within
    ``can_bound_s`` with zero torque.  Attempts the wall clock disturbed are repeated, as for
    Modbus (a gap of over 3 cycles in the drives' SYNC clock: this path's plant advances only on
    SYNC, so nothing else of the machine's can change the motion)."""
    from tools.backends.can import lockstep_reference_can

    emu = EmulatorProcess(
        "can",
        str(tmp_path / "can-trace.npz"),
        POSITION,
        extra=("--interface", "slcan-pty", "--fifo", str(FIFO_PRIORITY)),
    )
    try:
        assert emu.spec.startswith("can:/dev/pts/") and "@slcan?mode=csp&cycle_ms=10" in emu.spec, emu.lines
        ref_tr, ref_target = lockstep_reference_can(ROBOT, PRESET, STOP, CAN_CYCLE_S)
        ref_mm = move_residual(ref_tr, ref_target)[0].amplitude_mm
        stalls = []
        for attempt in range(3):
            mv, tr, dist = _standard_move_attempt(emu, attempt, CAN_OPTS)
            host_gap = float(np.max(np.diff(mv.log.t_s))) if len(mv.log.t_s) > 1 else 0.0
            print(
                f"can: attempt {attempt}: {mv.faults or 'no fault'}; {dist}, host tick gap "
                f"{host_gap * 1e3:.1f} ms; link {mv.link}"
            )
            assert mv.period_s == CAN_CYCLE_S and mv.link["mode"] == "csp", mv.link
            if not dist.over(mv.period_s):
                break
            stalls.append((round(dist.servo_gap_s * 1e3, 1), mv.faults[:60]))
        compared = not mv.faults
        if compared:
            assert mv.target_counts == ref_target, (mv.target_counts, ref_target)
            res, _, end = move_residual(tr, mv.target_counts)
            ratio = res.amplitude_mm / ref_mm
            print(f"can: amplitude {res.amplitude_mm:.4f} mm vs {ref_mm:.4f} mm ({ratio:.3f})")
            assert all(abs(e - t) <= 1 for e, t in zip(end, mv.target_counts, strict=True)), end
            assert all(abs(e - t) <= 1 for e, t in zip(mv.final_counts, mv.target_counts, strict=True))
        spec = spec_with(emu.spec, CAN_OPTS)
        for sig, expect in (
            (signal.SIGUSR1, "CRC"),
            (signal.SIGSTOP, "TIMEOUT"),  # 25 cycles; LOST_FRAMES would be at the 26th
            # the adapter dies with the emulator here: its line closes and the next frame the
            # host sends fails (a real adapter outlives its drives: TIMEOUT, as for SIGSTOP)
            (signal.SIGKILL, "BUS_OFF"),
        ):
            try:
                delay, bound, link = fault_phase(emu, spec, sig, expect, can_bound_s)
            finally:
                if sig == signal.SIGUSR1:
                    emu.signal(signal.SIGUSR2)
            name = signal.Signals(sig).name
            print(f"can: {name} detected after {delay * 1e3:.0f} ms (bound {bound * 1e3:.0f} ms); {link}")
    finally:
        emu.close()
    if len(stalls) == 3:
        pytest.xfail(
            "can: the residual not compared: the wall clock disturbed every attempt (SYNC gap ms, "
            f"fault): {stalls}"
        )
    assert compared, f"can: the undisturbed attempt {attempt} faulted: {mv.faults}"
    assert abs(ratio - 1.0) <= 0.10, f"can: residual {ratio:.3f} x the lock-step run's (within 10 %)"


def test_can_over_slcan_in_torque_mode():
    """The same adapter in cyclic synchronous torque at the controller's 1 ms (``can:PTY@slcan``
    without options): the link opens (SDO configuration of both drives, heartbeats both ways),
    reads the drives' 402 state, sees fresh TPDOs after SYNC, and closes.  The 1 kHz move over
    this path is not asserted: the SLCAN round trip through two Python processes misses the
    0.9 ms TPDO deadline most cycles (docs/can.md, "Across processes")."""
    from hal.can.link import DriveState

    with EmulatorProcess("can", position=POSITION, extra=("--interface", "slcan-pty")) as emu:
        plain = emu.spec.partition("?")[0]
        assert plain.startswith("can:/dev/pts/") and plain.endswith("@slcan"), emu.lines
        session = open_session(plain + "?rx_timeout_ms=50")
        try:
            link = session.link
            assert link.drive_states() == (DriveState.SWITCH_ON_DISABLED,) * 2
            assert session.cfg.period_s == 0.001 and link.stats().extra["mode"] == "cst"
            fresh = 0
            for tick in range(20):
                link.write([0.0, 0.0], enable=False, quick_stop=False)
                link.sync()
                fb = link.read(tick)
                fresh += sum(a.sample_tick == tick for a in fb.axes)
            assert fresh >= 20, fresh  # most TPDOs arrive within 50 ms
            assert abs(fb.axes[1].counts - START[1] * ROBOT.counts_per_rad) < 200, fb
            stats = link.stats().as_dict()
            print(f"can over slcan: {stats}")
        finally:
            session.close()


# --- the pieces, without processes ------------------------------------------------------------


def test_backend_specs_carry_the_serial_and_link_options():
    from tools.backends.can import can_spec_options
    from tools.backends.modbus import parse_spec
    from tools.errors import UserError

    rtu = parse_spec("modbus-rtu:/dev/pts/3")  # what `scara emulate modbus-rtu` serves
    assert (rtu.port, rtu.baudrate, rtu.parity, rtu.stopbits) == ("/dev/pts/3", 115200, "N", 2)
    rtu = parse_spec("modbus-rtu:/dev/ttyUSB0?baud=19200&parity=e&stopbits=1&id=7&timeout_ms=50")
    assert (rtu.baudrate, rtu.parity, rtu.stopbits, rtu.device_id, rtu.timeout_s) == (19200, "E", 1, 7, 0.05)
    tcp = parse_spec("modbus-tcp:127.0.0.1:15020?retries=1&watchdog_ms=500")
    assert (tcp.host, tcp.tcp_port, tcp.retries, tcp.watchdog_timeout_ms) == ("127.0.0.1", 15020, 1, 500)
    for bad in ("modbus-rtu:/dev/x?baud", "modbus-rtu:/dev/x?speed=9600", "modbus-rtu:/dev/x?parity=X"):
        with pytest.raises(UserError):
            parse_spec(bad)
    opts = can_spec_options("can:/dev/pts/4@slcan?rx_timeout_ms=5", "slcan", "rx_timeout_ms=5")
    # the bit rate reaches can.Bus from CanLinkConfig.bitrate on every interface, an slcan
    # adapter's S command included (tests/test_can_eds.py::test_the_bitrate_and_bus_arguments_reach_can_bus)
    assert opts == {"rx_timeout_s": 0.005}
    with pytest.raises(UserError):
        can_spec_options("can:x?nope=1", "socketcan", "nope=1")


def test_slcan_frames_round_trip():
    import can

    from hal.can.slcan_adapter import decode, encode

    for msg in (
        can.Message(arbitration_id=0x181, data=bytes([0x37, 0x02, 0x10, 0x27, 0, 0]), is_extended_id=False),
        can.Message(arbitration_id=0x80, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE, data=b"\x01\x02", is_extended_id=True),
    ):
        line = encode(msg)
        assert line.endswith(b"\r")
        back = decode(line[:-1].decode())
        assert (back.arbitration_id, bytes(back.data), back.is_extended_id) == (
            msg.arbitration_id,
            bytes(msg.data),
            msg.is_extended_id,
        )
    assert encode(can.Message(arbitration_id=0x181, data=b"\xab", is_extended_id=False)) == b"t1811AB\r"
    with pytest.raises(ValueError):
        decode("t18120")  # two bytes announced, one sent


def test_cycle_phase_locks_to_the_earliest_arrival_and_follows_a_slow_host():
    from hal.modbus.emulator import PHASE_WINDOW_CYCLES, _CyclePhase

    ph = _CyclePhase()
    assert ph.update(10) == 10
    assert ph.update(13) == 10  # late arrivals do not move it
    assert ph.update(8) == 8  # an earlier one does
    for _ in range(2 * PHASE_WINDOW_CYCLES):
        ph.update(12)  # a whole window 4 ticks late (the second one): the host's clock is slower
    assert ph.phase == 12
