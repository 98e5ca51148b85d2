"""The emulated Modbus drive: an ``EmulatedDrive`` served by a pymodbus server (docs/modbus.md).

TCP binds 127.0.0.1 only (port 0 picks a free one).  RTU runs over real pseudo-terminals: two
``os.openpty`` pairs joined by a relay thread (the RS-485 cable), the pymodbus serial server on
one slave, the host's client on the other (``address``), so both ends are real ttys.

The server's datastore is the register map of ``hal.modbus.link``; its action hook maps the
registers to the drive.  Clocks:

* lock-step (tests, CI): each cycle-counter change advances the plant by ``CYCLE_TICKS`` drive
  periods at once, so a run is the same whatever the wall clock does; a retried request (the
  same cycle counter) does not advance it again;
* free-running (``scara emulate``): a servo thread advances the plant at 1 kHz of wall time.

Both interpolate linearly from the previous setpoint to the new one over the cycle, then hold.
In profile position (``OperatingMode.PROFILE_POSITION``, with the drive's injected
``profile_generator``) a rising edge of ``NEW_SETPOINT`` starts a move the drive generates
itself at 1 kHz, from its present command to the setpoint with the profile registers' limits; it
then holds the target, deaf to the cyclic setpoints, until ``PROFILE_ABORT`` (or the next
``NEW_SETPOINT``).  Both control bits take effect with their cycle: at once in lock-step, at
the cycle's due tick free-running.
Free-running, a setpoint does not take effect when it arrives (the host's transaction time and
its scheduler jitter, and this process's own, would each shift it): the drive locks to the
host's cycle counter (``_CyclePhase``: the earliest arrival of cycle ``c`` at servo tick
``phase + c n``) and starts setpoint ``c`` at ``phase + (c + JITTER_BUFFER_CYCLES) n``, the way
a drive synchronised to its master's cycle does.  A setpoint later than the buffer starts when
it arrives (counted in ``stream_slips``, with the moves of the phase).
The watchdog is wall-clock in both: while the drive is enabled, a watchdog counter unchanged for
``WATCHDOG_TIMEOUT_MS`` removes the torque and latches ``DriveFault.WATCHDOG``; a pause of the
emulator itself (``SELF_STALL_S``: its process stopped or not scheduled, deaf to the host) is not
counted, so that a loaded machine's scheduler does not pass for a silent host.

Fault hooks: ``inject(silent=, lose=, corrupt=, garbage=, stale=)`` for the line, ``drive.faults``
(``EmulatedDrive.faults``) for an amplifier fault, a frozen encoder or a dropped enable.
"""

from __future__ import annotations

import asyncio
import collections
import os
import random
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from hal.emulated_drive import SELF_STALL_S, EmulatedDrive, ProfilePlan
from hal.modbus.link import (
    AXIS_FAULTS,
    DRIVE_PERIOD_S,
    DRIVE_REGS,
    HOST_REGS,
    PROFILE_REGS,
    QUICK_STOP_DECEL_DEFAULT,
    QUICK_STOP_OPTIONS,
    REG_CONTROL,
    REG_CYCLE,
    REG_CYCLE_ECHO,
    REG_CYCLE_TICKS,
    REG_DRIVE_TICKS,
    REG_ENCODER_SAMPLES,
    REG_FAULT,
    REG_MODE,
    REG_POSITION,
    REG_PROFILE_ACCELERATION,
    REG_PROFILE_JERK,
    REG_PROFILE_VELOCITY,
    REG_QUICK_STOP_DECEL,
    REG_QUICK_STOP_OPTION,
    REG_SETPOINT,
    REG_STATUS,
    REG_WATCHDOG,
    REG_WATCHDOG_REACTION,
    REG_WATCHDOG_TIMEOUT_MS,
    WATCHDOG_FAULT,
    WATCHDOG_QUICK_STOP,
    ControlBit,
    DriveFault,
    OperatingMode,
    StatusBit,
    int32_to_regs,
    regs_to_int32,
)

DEFAULT_WATCHDOG_TIMEOUT_MS = 200
MAX_CATCH_UP_TICKS = 50  # free-running: a stalled servo thread skips ahead rather than race
#: Free-running: cycles a setpoint waits after its nominal arrival before it takes effect.
JITTER_BUFFER_CYCLES = 2
#: Free-running: every this many cycles the phase follows arrivals that have all come later
#: (a host clock slower than the drive's), so that the buffer is not eaten by drift.
PHASE_WINDOW_CYCLES = 200


class _CyclePhase:
    """The servo tick at which the host's cycle 0 nominally arrived: the earliest arrival seen
    (arrival tick - c n), moved later only when a whole window of arrivals was later."""

    def __init__(self) -> None:
        self.phase: int | None = None
        self._window_min: int | None = None
        self._count = 0

    def reset(self) -> None:
        self.phase, self._window_min, self._count = None, None, 0

    def update(self, offset: int) -> int:
        if self.phase is None or offset < self.phase:
            self.phase = offset
        late = offset - self.phase
        self._window_min = late if self._window_min is None else min(self._window_min, late)
        self._count += 1
        if self._count >= PHASE_WINDOW_CYCLES:
            self.phase += self._window_min
            self._window_min, self._count = None, 0
        return self.phase


@dataclass
class LineFaults:
    """Counts of the next requests or responses to spoil (-1: every one, until cleared)."""

    silent: int = 0  # requests ignored: not processed, no answer (a deaf drive)
    lose: int = 0  # requests processed, answer dropped (a lost response)
    corrupt: int = 0  # answers sent with a broken CRC (RTU) or broken header (TCP)
    garbage: int = 0  # answers preceded by line noise
    #: reads answered with the registers of the answer before (a caching gateway's replay, or
    #: the late answer to an earlier request): its CYCLE_ECHO is the cycle before
    stale: int = 0


def _take(faults: LineFaults, name: str) -> bool:
    n = getattr(faults, name)
    if n == 0:
        return False
    if n > 0:
        setattr(faults, name, n - 1)
    return True


class _PtyCable:
    """Two pty pairs joined master to master: a null-modem cable between two real ttys."""

    def __init__(self) -> None:
        self.drive_master, self.drive_slave = os.openpty()
        self.host_master, self.host_slave = os.openpty()
        for fd in (self.drive_slave, self.host_slave):
            tty.setraw(fd)  # no echo, no line discipline, before either end opens its path
        self.drive_path = os.ttyname(self.drive_slave)
        self.host_path = os.ttyname(self.host_slave)
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._relay, name="modbus-pty-cable", daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        peer = {self.drive_master: self.host_master, self.host_master: self.drive_master}
        while True:
            ready, _, _ = select.select([self.drive_master, self.host_master, self._wake_r], [], [])
            if self._wake_r in ready:
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:  # the other side not open (yet): nothing to carry
                    time.sleep(0.001)
                    continue
                if data:
                    os.write(peer[fd], data)

    def close(self) -> None:
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2)
        for fd in (
            self.drive_master,
            self.drive_slave,
            self.host_master,
            self.host_slave,
            self._wake_r,
            self._wake_w,
        ):
            os.close(fd)


class ModbusDriveEmulator:
    """The drive behind a Modbus server. ``start()``, then connect a client to ``address``."""

    def __init__(
        self,
        drive: EmulatedDrive,
        kind: str,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        lockstep: bool = True,
        device_id: int = 1,
        baudrate: int = 115200,
        parity: str = "N",
        stopbits: int = 2,
        seed: int = 0,
    ) -> None:
        if kind not in ("tcp", "rtu"):
            raise ValueError(f"emulator kind must be 'tcp' or 'rtu', got {kind!r}")
        if abs(drive.period_s - DRIVE_PERIOD_S) > 1e-12:
            raise ValueError(
                f"the emulated drive's plant must step the servo period "
                f"{DRIVE_PERIOD_S} s, got {drive.period_s} s"
            )
        self.drive = drive
        self.kind = kind
        self.host, self.port = host, port
        self.lockstep = lockstep
        self.device_id = device_id
        self.serial = (baudrate, parity, stopbits)
        self.line = LineFaults()
        self._last_answer: list[int] | None = None  # the drive's registers as last answered
        self._rng = random.Random(seed)
        self.address = ""  # "127.0.0.1:PORT" or the host-side pty path, once started
        # drive state (under drive.lock)
        self._regs_init = False
        self._mode = OperatingMode.NONE
        self._wd_timeout_s = DEFAULT_WATCHDOG_TIMEOUT_MS * 1e-3
        self._cycle_ticks = 1
        self._latched = DriveFault.NONE
        self._last_feed = time.monotonic()
        self._alive_at = self._last_feed
        self.self_stalls = 0  # pauses of the emulator itself over SELF_STALL_S (not the host's)
        self.worst_self_stall_s = 0.0
        self.self_stalled_s = 0.0  # their sum: time the watchdog did not count
        self._host_wants = False
        start = [float(c) for c in drive.plant.encoder_counts()]
        self._from, self._to, self._cmd = list(start), list(start), list(start)
        self._seg_tick = 0
        # free-running: cycle lock (servo ticks are counted from _t0, minus any skipped)
        self._t0 = time.monotonic()
        self._skipped = 0
        self._servo_k = 0
        self._cycle_index = 0
        self._phase = _CyclePhase()
        self._queue: collections.deque[tuple[int, list[float], tuple[bool, bool]]] = collections.deque()
        #: free-running, enabled: setpoints that did not start on the drive's grid of the host's
        #: cycles: one past the jitter buffer (the command held before it: a real drive's
        #: interpolation underflow), or the grid itself moved (``_CyclePhase``: an arrival
        #: earlier than any before shortens a segment, a window of late ones lengthens one) --
        #: a motion the lock-step run, whose stream never slips, does not make
        self.stream_slips = 0
        # profile position: the move under way (held at its target once done), its tick
        self._profile: ProfilePlan | None = None
        self._prev_cmd = list(self._cmd)  # the command one servo period ago (its velocity)
        self._qs_velocity: list[float] | None = None  # the own quick stop: counts per period
        self._qs_option, self._wd_reaction = 6, WATCHDOG_FAULT
        self._qs_decel = float(QUICK_STOP_DECEL_DEFAULT)
        self._profile_k = 0
        self._target_reached = False
        self._limits: list[tuple[float, float, float]] = []
        self.ticks_run = 0  # servo periods this emulator has stepped
        #: ``ticks_run`` when the last profile move reached its target (None: none has)
        self.profile_end_tick: int | None = None
        self.profile_moves = 0
        self._samples = [0, 0]
        self._cycle_echo = 0
        self.requests = 0  # requests the server processed
        #: called after every servo period, under the drive lock (instrumentation: 1 kHz traces)
        self.on_tick: Callable[[], None] | None = None
        # threads
        self._cable: _PtyCable | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._server_thread: threading.Thread | None = None
        self._servo_thread: threading.Thread | None = None
        self._running = False

    # --- fault injection -------------------------------------------------------------------
    def inject(
        self, *, silent: int = 0, lose: int = 0, corrupt: int = 0, garbage: int = 0, stale: int = 0
    ) -> None:
        """Spoil the next requests/answers on the line (counts add up; -1: until cleared)."""
        with self.drive.lock:
            spoils = (("silent", silent), ("lose", lose), ("corrupt", corrupt), ("garbage", garbage))
            for name, n in (*spoils, ("stale", stale)):
                if n:
                    old = getattr(self.line, name)
                    setattr(self.line, name, -1 if n < 0 or old < 0 else old + n)

    def clear_line_faults(self) -> None:
        with self.drive.lock:
            self.line = LineFaults()

    def _trace_pdu(self, sending: bool, pdu):
        if not sending:
            with self.drive.lock:
                if _take(self.line, "silent"):
                    return None  # the request is never handled: no answer
        return pdu

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        if not sending or not data:
            return data
        with self.drive.lock:
            if _take(self.line, "lose"):
                return b""
            if _take(self.line, "corrupt"):
                spoilt = bytearray(data)
                if self.kind == "rtu":
                    spoilt[-1] ^= 0xA5  # the CRC no longer matches
                else:
                    spoilt[2] ^= 0x5A  # MBAP protocol id no longer 0: not a Modbus frame
                data = bytes(spoilt)
            if _take(self.line, "garbage"):
                noise = bytes(self._rng.randrange(256) for _ in range(7))
                data = noise + data
        return data

    # --- the datastore ---------------------------------------------------------------------
    async def _action(
        self,
        func_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | None,
    ) -> ExcCodes | None:
        _ = func_code, count
        with self.drive.lock:
            self.requests += 1
            base = -start_address
            if values is not None:
                rc = self._on_write(registers, base, address, list(values))
                if rc is not None:
                    return rc
            # (fc23 calls this twice: the write, with values, then the read of the answer)
            self._refresh(registers, base, answer=values is None)
        return None

    def _on_write(self, regs: list[int], base: int, address: int, values: list[int]) -> ExcCodes | None:
        """Apply a host write (before pymodbus stores it: ``regs`` still hold the old values)."""
        old = regs[base : base + REG_PROFILE_VELOCITY + PROFILE_REGS]
        new = list(old)
        for k, v in enumerate(values):
            new[address + k] = v
        modes = [OperatingMode.NONE, OperatingMode.POSITION_INTERPOLATED]
        if self.drive.profile_generator is not None:
            modes.append(OperatingMode.PROFILE_POSITION)
        if not (
            new[REG_MODE] in modes
            and 1 <= new[REG_WATCHDOG_TIMEOUT_MS] <= 60000
            and 1 <= new[REG_CYCLE_TICKS] <= 1000
            and new[REG_QUICK_STOP_OPTION] in QUICK_STOP_OPTIONS
            and new[REG_WATCHDOG_REACTION] in (WATCHDOG_FAULT, WATCHDOG_QUICK_STOP)
            and regs_to_int32(new[REG_QUICK_STOP_DECEL], new[REG_QUICK_STOP_DECEL + 1]) > 0
        ):
            return ExcCodes.ILLEGAL_VALUE
        control = ControlBit(new[REG_CONTROL] & 0xFFFF)
        start = bool(
            control & ControlBit.NEW_SETPOINT
            and not old[REG_CONTROL] & ControlBit.NEW_SETPOINT
            and new[REG_MODE] == OperatingMode.PROFILE_POSITION
        )
        abort = bool(control & ControlBit.PROFILE_ABORT)
        if start:
            limits = [
                tuple(
                    float(regs_to_int32(new[r + 2 * i], new[r + 2 * i + 1]) & 0xFFFFFFFF)
                    for r in (REG_PROFILE_VELOCITY, REG_PROFILE_ACCELERATION, REG_PROFILE_JERK)
                )
                for i in range(2)
            ]
            if not all(x > 0 for lim in limits for x in lim):
                return ExcCodes.ILLEGAL_VALUE  # a move without its limits
            self._limits = limits  # type: ignore[assignment]  # three floats an axis
        self._mode = new[REG_MODE]
        self._qs_option, self._wd_reaction = new[REG_QUICK_STOP_OPTION], new[REG_WATCHDOG_REACTION]
        self._qs_decel = float(regs_to_int32(new[REG_QUICK_STOP_DECEL], new[REG_QUICK_STOP_DECEL + 1]))
        self._wd_timeout_s = new[REG_WATCHDOG_TIMEOUT_MS] * 1e-3
        self._cycle_ticks = new[REG_CYCLE_TICKS]
        now = time.monotonic()
        self._check_watchdog(now)
        if new[REG_WATCHDOG] != old[REG_WATCHDOG]:
            self._last_feed = now
        if control & ControlBit.FAULT_RESET and not old[REG_CONTROL] & ControlBit.FAULT_RESET:
            self._latched = DriveFault.NONE
        wants = bool(control & ControlBit.ENABLE) and not control & ControlBit.DISABLE
        if wants and self._mode not in (OperatingMode.POSITION_INTERPOLATED, OperatingMode.PROFILE_POSITION):
            self._latched |= DriveFault.BAD_MODE
        setpoint = [
            float(regs_to_int32(new[REG_SETPOINT + 2 * i], new[REG_SETPOINT + 2 * i + 1])) for i in range(2)
        ]
        drive = self.drive
        was_enabled = drive.is_enabled()
        if not wants:
            drive.set_enabled(False)
        elif not was_enabled and not self._host_wants and not self._latched:
            drive.set_enabled(True)  # only on the host's rising edge of ENABLE
            if drive.is_enabled():
                reset = getattr(drive.position_loop, "reset", None)
                if reset is not None:
                    reset()
                self._last_feed = now
                self._from, self._to, self._cmd = list(setpoint), list(setpoint), list(setpoint)
                self._phase.reset()
                self._queue.clear()
                self._profile, self._target_reached = None, False
        self._host_wants = wants
        if wants and drive.is_enabled() and control & ControlBit.QUICK_STOP:
            if self._qs_velocity is None:
                self._quick_stop()
        elif self._qs_velocity is not None and drive.is_enabled():  # the bit cleared: follow again
            self._qs_velocity = None
            self._from, self._to, self._seg_tick = list(self._cmd), list(self._cmd), 0
        new_cycle = new[REG_CYCLE] != old[REG_CYCLE]
        event = (abort, start and drive.is_enabled())
        if new_cycle:
            self._cycle_echo = new[REG_CYCLE]
            if self.lockstep:
                self._apply(setpoint, event)
                self._from, self._to, self._seg_tick = list(self._cmd), setpoint, 0
            else:
                self._cycle_index += (new[REG_CYCLE] - old[REG_CYCLE]) & 0xFFFF
                n = self._cycle_ticks
                arrival = int((now - self._t0) / DRIVE_PERIOD_S) - self._skipped
                before = self._phase.phase
                phase = self._phase.update(arrival - self._cycle_index * n)
                due = phase + (self._cycle_index + JITTER_BUFFER_CYCLES) * n
                if drive.is_enabled() and (arrival > due or before not in (None, phase)):
                    self.stream_slips += 1
                self._queue.append((max(arrival, due), setpoint, event))
        elif any(event):  # the control word alone (no new cycle): at once
            self._apply(setpoint, event)
        if not drive.is_enabled():  # a drive without torque follows its setpoint at once
            self._from, self._to, self._cmd = list(setpoint), list(setpoint), list(setpoint)
            self._queue.clear()
            self._profile = None
        if new_cycle and self.lockstep:
            for _ in range(self._cycle_ticks):
                self._tick()
        return None

    def _apply(self, setpoint: list[float], event: tuple[bool, bool]) -> None:
        """A cycle's profile control bits: (PROFILE_ABORT, a NEW_SETPOINT edge), in that order."""
        abort, start = event
        if abort:
            self._profile = None  # the cyclic setpoints again, from the present command
        gen = self.drive.profile_generator
        if start and gen is not None:
            self._profile = gen(list(self._cmd), list(setpoint), self._limits)
            self._profile_k = 0
            self._target_reached = False
            self.profile_moves += 1

    def latched_faults(self) -> DriveFault:
        """The drive's latched faults (watchdog, mode), as its fault word reports them."""
        with self.drive.lock:
            return self._latched

    def _quick_stop(self) -> None:
        """The drive's own quick stop, as REG_QUICK_STOP_OPTION says: 0 torque off now; 2, 6 its
        command brakes at REG_QUICK_STOP_DECEL from its present velocity to rest, then torque
        off (2) or holding there (6).  The cyclic setpoints and a profile move are ignored."""
        if self._qs_option == 0:
            self.drive.set_enabled(False)
            return
        self._profile = None
        self._qs_velocity = [c - p for c, p in zip(self._cmd, self._prev_cmd, strict=True)]

    def _quick_stop_tick(self) -> None:
        assert self._qs_velocity is not None
        step = self._qs_decel * DRIVE_PERIOD_S * DRIVE_PERIOD_S
        v = [max(0.0, x - step) if x > 0 else min(0.0, x + step) for x in self._qs_velocity]
        self._qs_velocity = v
        self._cmd = [c + x for c, x in zip(self._cmd, v, strict=True)]
        if self._qs_option == 2 and not any(v):
            self.drive.set_enabled(False)  # at rest: torque off

    def _tick(self) -> None:
        """One servo period: interpolate the command (or run the profile move, or the drive's own
        quick stop), step the drive, sample the encoders."""
        n = self._cycle_ticks
        if not self.lockstep:
            while self._queue and self._queue[0][0] <= self._servo_k:
                _, setpoint, event = self._queue.popleft()
                self._apply(setpoint, event)
                self._from, self._to, self._seg_tick = list(self._cmd), setpoint, 0
            self._servo_k += 1
        self._seg_tick = j = min(self._seg_tick + 1, n)
        plan = self._profile
        self._prev_cmd = list(self._cmd)
        if self._qs_velocity is not None and self.drive.is_enabled():
            self._quick_stop_tick()
        elif plan is not None:
            self._profile_k = k = min(self._profile_k + 1, plan.ticks)
            self._cmd = list(plan.sample(k))
            if k >= plan.ticks and not self._target_reached:
                self._target_reached = True
                self.profile_end_tick = self.ticks_run + 1
        else:
            self._cmd = [f + (t - f) * j / n for f, t in zip(self._from, self._to, strict=True)]
        self.ticks_run += 1
        self.drive.position_cmd_counts = list(self._cmd)
        self.drive.step(1)
        if not self.drive.faults.freeze_encoder:
            self._samples = [(s + 1) & 0xFFFF for s in self._samples]
        if self.on_tick is not None:
            self.on_tick()

    def _note_alive(self, now: float) -> None:
        """The emulator runs at ``now``; a pause since it last ran longer than ``SELF_STALL_S``
        was its own (no request could be heard): the watchdog's deadline moves by it."""
        gap = now - self._alive_at
        if gap > SELF_STALL_S:
            self._last_feed += gap
            self.self_stalls += 1
            self.worst_self_stall_s = max(self.worst_self_stall_s, gap)
            self.self_stalled_s += gap
        self._alive_at = max(self._alive_at, now)

    def _check_watchdog(self, now: float) -> None:
        self._note_alive(now)
        if self.drive.enabled and now - self._last_feed > self._wd_timeout_s:
            if not self._latched & DriveFault.WATCHDOG:
                self._latched |= DriveFault.WATCHDOG
                if self._wd_reaction == WATCHDOG_QUICK_STOP:
                    if self._qs_velocity is None:
                        self._quick_stop()
                    return
            if self._qs_velocity is None:
                self.drive.set_enabled(False)

    def _refresh(self, regs: list[int], base: int, answer: bool = False) -> None:
        """The drive's registers; for a read's ``answer`` a ``stale`` line fault replays those of
        the answer before."""
        if answer and self._last_answer is not None and _take(self.line, "stale"):
            regs[base + REG_STATUS : base + REG_STATUS + DRIVE_REGS] = self._last_answer
            return
        drive = self.drive
        faults = self._latched
        for i, bit in enumerate(AXIS_FAULTS):
            if drive.faults.drive_fault[i]:
                faults |= bit
        enabled = drive.is_enabled()
        status = StatusBit(0)
        if enabled:
            status |= StatusBit.ENABLED | StatusBit.WATCHDOG_ARMED
        if faults:
            status |= StatusBit.FAULT
        if self.lockstep:
            status |= StatusBit.LOCKSTEP
        if self._profile is not None and not self._target_reached:
            status |= StatusBit.PROFILE_ACTIVE
        if self._qs_velocity is not None and enabled:
            status |= StatusBit.QUICK_STOP_ACTIVE
        if self._target_reached:
            status |= StatusBit.TARGET_REACHED
        out = [0] * DRIVE_REGS
        out[REG_STATUS - REG_STATUS] = int(status)
        out[REG_FAULT - REG_STATUS] = int(faults)
        for i, c in enumerate(drive.counts()):
            p = REG_POSITION - REG_STATUS + 2 * i
            out[p], out[p + 1] = int32_to_regs(c)
        out[REG_CYCLE_ECHO - REG_STATUS] = self._cycle_echo
        e = REG_ENCODER_SAMPLES - REG_STATUS
        out[e], out[e + 1] = self._samples
        out[REG_DRIVE_TICKS - REG_STATUS] = drive.ticks & 0xFFFF
        regs[base + REG_STATUS : base + REG_STATUS + DRIVE_REGS] = out
        if answer:
            self._last_answer = out

    def _device(self) -> SimDevice:
        start = [int(c) for c in self.drive.plant.encoder_counts()]
        host = [0] * HOST_REGS
        host[REG_CONTROL] = int(ControlBit.DISABLE)
        for i, c in enumerate(start):
            host[REG_SETPOINT + 2 * i : REG_SETPOINT + 2 * i + 2] = int32_to_regs(c)
        host[REG_WATCHDOG_TIMEOUT_MS] = DEFAULT_WATCHDOG_TIMEOUT_MS
        host[REG_CYCLE_TICKS] = 1
        host[REG_QUICK_STOP_OPTION] = 6
        host[REG_WATCHDOG_REACTION] = WATCHDOG_FAULT
        host[REG_QUICK_STOP_DECEL : REG_QUICK_STOP_DECEL + 2] = int32_to_regs(QUICK_STOP_DECEL_DEFAULT)
        return SimDevice(
            id=self.device_id,
            simdata=[
                SimData(REG_CONTROL, values=host, datatype=DataType.REGISTERS),
                SimData(REG_STATUS, values=[0] * DRIVE_REGS, datatype=DataType.REGISTERS, readonly=True),
                SimData(REG_PROFILE_VELOCITY, values=[0] * PROFILE_REGS, datatype=DataType.REGISTERS),
            ],
            action=self._action,  # type: ignore[arg-type]  # holding registers only: never list[bool]
        )

    # --- threads ---------------------------------------------------------------------------
    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        device = self._device()
        server: ModbusTcpServer | ModbusSerialServer
        if self.kind == "tcp":
            server = ModbusTcpServer(
                device,
                address=(self.host, self.port),
                trace_packet=self._trace_packet,
                trace_pdu=self._trace_pdu,
            )
        else:
            baud, parity, stopbits = self.serial
            assert self._cable is not None  # made with the emulator, for RTU
            server = ModbusSerialServer(
                device,
                port=self._cable.drive_path,
                baudrate=baud,
                parity=parity,
                stopbits=stopbits,
                trace_packet=self._trace_packet,
                trace_pdu=self._trace_pdu,
            )
        await server.serve_forever(background=True)
        if self.kind == "tcp":
            host, port = server.transport.sockets[0].getsockname()[:2]  # type: ignore[attr-defined]
            self.address = f"{host}:{port}"
        else:
            assert self._cable is not None
            self.address = self._cable.host_path
        self._ready.set()
        await self._stop.wait()
        await server.shutdown()

    def _server_main(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported to start()'s caller
            self._error = exc
            self._ready.set()
        finally:
            self._loop.close()

    def _servo_main(self) -> None:
        t0 = self._t0
        done = 0
        while self._running:
            time.sleep(DRIVE_PERIOD_S / 2)
            now = time.monotonic()
            with self.drive.lock:
                self._check_watchdog(now)
                if self.lockstep:
                    continue
                due = int((now - t0) / DRIVE_PERIOD_S)
                if due - done > MAX_CATCH_UP_TICKS:
                    self._skipped += due - MAX_CATCH_UP_TICKS - done
                    done = due - MAX_CATCH_UP_TICKS
                while done < due:
                    self._tick()
                    done += 1

    def start(self) -> ModbusDriveEmulator:
        if self.kind == "rtu":
            self._cable = _PtyCable()
        self._running = True
        self._server_thread = threading.Thread(
            target=self._server_main, name=f"modbus-{self.kind}-server", daemon=True
        )
        self._server_thread.start()
        if not self._ready.wait(timeout=10) or self._error is not None:
            self.stop()
            raise RuntimeError(f"Modbus {self.kind} emulator did not start: {self._error}")
        with self.drive.lock:
            self._t0 = self._alive_at = time.monotonic()
            self._skipped = self._servo_k = 0
        self._servo_thread = threading.Thread(target=self._servo_main, name="modbus-drive-servo", daemon=True)
        self._servo_thread.start()
        return self

    def stop(self) -> None:
        self._running = False
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:
                pass
        for t in (self._server_thread, self._servo_thread):
            if t is not None and t is not threading.current_thread():
                t.join(timeout=5)
        if self._cable is not None:
            self._cable.close()
            self._cable = None
        with self.drive.lock:
            self.drive.set_enabled(False)

    def __enter__(self) -> ModbusDriveEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
