"""The emulated CAN drives: two CiA 402 servo drives (canopen ``LocalNode``s) around an EmulatedDrive.

The emulator has its own ``canopen.Network`` (its own python-can bus and Notifier) on the channel
the host uses; python-can's ``virtual`` interface delivers between bus instances on one channel
name, and the same code runs on a socketcan ``vcan`` or a real bus.  Each node carries the object
dictionary of ``hal.can.link.cia402_dictionary`` and implements:

* the CiA 402 power state machine, driven by the controlword (RPDO, applied at SYNC as a
  synchronous RPDO is, or SDO, applied at once); fault reset on the rising edge of bit 7;
* cyclic synchronous torque: on each SYNC the torque last received (0x6071, per mille of the
  rated torque 0x6076) is applied to the plant for one communication cycle (0x1006, which the
  host writes at open: ``cycle_steps`` plant periods of 1 ms; one period while 0x1006 is 0) by
  every axis in Operation Enabled (zero otherwise), then TPDO1 (statusword, position counts) is
  transmitted.  Statusword bit 14 toggles on each new encoder sample;
* cyclic synchronous position (mode 8, offered when the wiring gives the drive a position loop
  of its own, ``position_loop``): on each SYNC the target position last received (0x607A) is
  reached by linear interpolation from the previous one over the cycle, the drive's loop
  closed every plant period (CiA 402 CSP with linear interpolation); an axis entering
  Operation Enabled starts from where it stands;
* quick stop (controlword bit 2 low) as the quick stop option code 0x605A says: 0 torque off
  at once (Switch On Disabled); 1, 2, 5, 6 the drive's own ramp at 0x6085 (counts/s^2) in Quick
  Stop Active, a speed loop of its own (``hal.emulated_drive.ramp_torque``), then Switch On
  Disabled (1, 2) or holding zero speed there (5, 6, the default 6);
* heartbeat producer (0x1017, canopen's NMT slave) and consumer of the host (0x1016): if the host's
  heartbeat or its SYNC stops for the consumer time while an axis is in Operation Enabled, the
  drive reacts as the abort connection option code 0x6007 says (0 nothing, 1 fault, 2 disable
  voltage, 3 quick stop as 0x605A says, the default) and sends EMCY 0x8130.  A pause of the emulator's
  own (``hal.emulated_drive.SELF_STALL_S``: its process not running) is not counted as silence.

Fault injection hooks (for tests and for a person at ``scara emulate can``): drop N TPDOs, stop
answering, corrupt frames (a CRC error frame, then the controller's retransmission), a drive fault
(statusword bit 3, 0x603F, EMCY), a frozen encoder, dropping out of Operation Enabled, bus-off /
error-passive (an error frame on the bus, and ``bus_state`` for a host-side hook).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from functools import partial

import can
import canopen

from hal.can.link import (
    ABORT_DISABLE_VOLTAGE,
    ABORT_FAULT,
    ABORT_QUICK_STOP,
    CW_FAULT_RESET,
    EMCY_HEARTBEAT,
    HOST_NODE_ID,
    MODE_CSP,
    MODE_CST,
    QUICK_STOP_DECEL_DEFAULT,
    QUICK_STOP_OPTIONS,
    SW_SAMPLE_TOGGLE,
    SYNC_COB_ID,
    DriveState,
    cia402_dictionary,
    error_frame,
)
from hal.emulated_drive import RAMP_STILL_RAD_S, SELF_STALL_S, AxisServo, EmulatedDrive, ramp_torque

S = DriveState
EMCY_DRIVE_FAULT = 0x2310  # CiA 402 error code: continuous over-current (the default injected)
SDO_ABORT_VALUE_RANGE = 0x06090030
WATCHDOG_POLL_S = 0.002  # how often the drive checks its heartbeat/SYNC consumer
NOTIFIER_CYCLE_S = 0.05  # the receive thread's poll: bounds how long stop() waits for it
#: Peak torque of a typical servo amplifier is 300 % of the motor's rated torque (calibrated
#: assumption): the emulated drive reports rated = plant torque limit / 3 in 0x6076.
PEAK_OVER_RATED = 3.0


@dataclass
class _Axis:
    node: canopen.LocalNode
    name: str
    rated_torque_nm: float
    state: DriveState = S.SWITCH_ON_DISABLED
    controlword: int = 0
    pending: tuple[int, int] | None = None  # (controlword, torque units or target counts) from the last RPDO
    torque_units: int = 0
    mode: int = 0
    error_code: int = 0
    counts: int = 0
    toggle: int = 0
    pdo_ready: bool = False
    consumer_ms: int = 0
    cycle_us: int = 0  # 0x1006 communication cycle period (0: not set)
    target: float | None = None  # CSP: the last target position (counts), where the next segment starts
    goal: float | None = None  # CSP: the target of this cycle's segment (counts)
    command: float = float("nan")  # CSP: the position command of the present plant period (counts)
    quick_stop_option: int = 6  # 0x605A
    abort_option: int = ABORT_QUICK_STOP  # 0x6007: the reaction to a lost master
    decel_counts_s2: int = QUICK_STOP_DECEL_DEFAULT  # 0x6085
    ramp_rad_s: float | None = None  # the drive's own quick-stop ramp: its speed reference
    # injected faults
    fault_code: int = 0  # non-zero: the drive is in fault with this 0x603F code
    drop_tpdos: int = 0
    corrupt_tpdos: int = 0
    silent: bool = False
    drop_enable: bool = False

    @property
    def statusword(self) -> int:
        return self.state.statusword | (SW_SAMPLE_TOGGLE if self.toggle else 0)


@dataclass(frozen=True)
class WatchdogTrip:
    axis: str
    cause: str  # "host heartbeat" or "SYNC"
    silent_s: float  # how long the host had been silent when the drive stopped


class CanDriveEmulator:
    """Two emulated CiA 402 drives (node ids T, R) on one python-can channel."""

    axis_names = ("T", "R")

    def __init__(
        self,
        drive: EmulatedDrive,
        channel: str,
        interface: str = "virtual",
        node_ids: tuple[int, int] = (1, 2),
        sample_at_sync: bool = False,
        bus_kwargs: dict | None = None,
        position_loop: AxisServo | None = None,
    ) -> None:
        """``sample_at_sync=True`` latches the encoder at SYNC before stepping (a real drive's
        timing: the TPDO then carries the position one period old); the default samples after
        the step, so that lock-step runs match the simulated link exactly.  ``position_loop``:
        the drive's own position loop (torque N m from command and encoder counts, every plant
        period), which makes it offer cyclic synchronous position (mode 8)."""
        self.drive = drive
        self.position_loop = position_loop
        self.modes = (MODE_CST, MODE_CSP) if position_loop is not None else (MODE_CST,)
        self.channel = channel
        self.interface = interface
        self.node_ids = node_ids
        self.sample_at_sync = sample_at_sync
        self.bus_kwargs = bus_kwargs or {}
        self.lock = drive.lock
        self.network: canopen.Network | None = None
        self.axes: list[_Axis] = []
        self.syncs = 0
        self.last_sync: float | None = None
        self.last_host_heartbeat: float | None = None
        self.trips: list[WatchdogTrip] = []
        self.self_stalled_s = 0.0  # pauses of this emulator over SELF_STALL_S, not counted
        self.bus_state = can.BusState.ACTIVE
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None

    # --- life cycle ---------------------------------------------------------------------
    def start(self) -> CanDriveEmulator:
        net = canopen.Network()
        net.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        net.connect(interface=self.interface, channel=self.channel, **self.bus_kwargs)
        self.network = net
        robot = self.drive.plant.robot
        for i, (name, node_id, motor) in enumerate(
            zip(self.axis_names, self.node_ids, (robot.motor_t, robot.motor_r), strict=True)
        ):
            rated_mnm = round(motor.torque_limit_nm / PEAK_OVER_RATED * 1000)
            node = canopen.LocalNode(node_id, cia402_dictionary(node_id, rated_mnm))
            ax = _Axis(node=node, name=name, rated_torque_nm=rated_mnm / 1000.0)
            node.add_read_callback(partial(self._on_read, i))
            node.add_write_callback(partial(self._on_write, i))
            net.add_node(node)
            node.rpdo[1].add_callback(partial(self._on_rpdo, i))
            self.axes.append(ax)
        # canopen types the callbacks' data as bytearray; they only read it
        net.subscribe(0, self._on_nmt)  # type: ignore[arg-type]  # after the nodes' own NMT handlers
        net.subscribe(SYNC_COB_ID, self._on_sync)  # type: ignore[arg-type]
        net.subscribe(0x700 + HOST_NODE_ID, self._on_host_heartbeat)  # type: ignore[arg-type]
        with self.lock:
            self.axes_counts(self.drive.counts())
        for ax in self.axes:
            ax.node.nmt.state = "INITIALISING"  # boot-up message
            ax.node.nmt.state = "PRE-OPERATIONAL"
        self._stop.clear()
        self._watchdog = threading.Thread(target=self._watch, name="can-drive-watchdog", daemon=True)
        self._watchdog.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(1.0)
            self._watchdog = None
        if self.network is not None:
            for ax in self.axes:
                ax.node.nmt.stop_heartbeat()
            self.network.disconnect()
            self.network = None

    def __enter__(self) -> CanDriveEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def axes_counts(self, counts: tuple[int, int]) -> None:
        for ax, c in zip(self.axes, counts, strict=True):
            ax.counts = c

    # --- object dictionary callbacks (notifier thread) ----------------------------------
    def _on_read(self, i: int, index: int, subindex: int, od):
        ax = self.axes[i]
        with self.lock:
            return {
                0x6041: ax.statusword,
                0x6064: ax.counts,
                0x6061: ax.mode,
                0x603F: ax.error_code,
                0x1001: 1 if ax.error_code else 0,
                0x6077: ax.torque_units if ax.state is S.OPERATION_ENABLED else 0,
            }.get(index)

    def _on_write(self, i: int, index: int, subindex: int, od, data: bytes) -> None:
        ax = self.axes[i]
        value = od.decode_raw(data)
        with self.lock:
            if index == 0x6060:
                if value not in self.modes:
                    raise canopen.SdoAbortedError(SDO_ABORT_VALUE_RANGE)
                ax.mode = value
            elif index == 0x1006:
                ax.cycle_us = value
            elif index == 0x6040:
                self._apply_controlword(ax, value)
            elif index == 0x1016 and subindex == 1:
                host_id, ms = value >> 16 & 0x7F, value & 0xFFFF
                ax.consumer_ms = ms if host_id == HOST_NODE_ID else 0
            elif index == 0x605A:
                if value not in QUICK_STOP_OPTIONS:
                    raise canopen.SdoAbortedError(SDO_ABORT_VALUE_RANGE)
                ax.quick_stop_option = value
            elif index == 0x6007:
                if not 0 <= value <= ABORT_QUICK_STOP:
                    raise canopen.SdoAbortedError(SDO_ABORT_VALUE_RANGE)
                ax.abort_option = value
            elif index == 0x6085:
                if value <= 0:
                    raise canopen.SdoAbortedError(SDO_ABORT_VALUE_RANGE)
                ax.decel_counts_s2 = value

    def _on_rpdo(self, i: int, pmap) -> None:
        values = {var.index: var.raw for var in pmap.map}
        with self.lock:
            ax = self.axes[i]
            target = values.get(0x607A) if ax.mode == MODE_CSP else values.get(0x6071)
            ax.pending = (values.get(0x6040, 0), int(target or 0))

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self.lock:
            for ax in self.axes:
                operational = ax.node.nmt.state == "OPERATIONAL"
                if operational and not ax.pdo_ready:
                    ax.node.rpdo.read()  # the mapping the host wrote by SDO
                    ax.node.tpdo.read()
                    ax.pdo_ready = True
                elif not operational:
                    ax.pdo_ready = False
                    if ax.state is S.OPERATION_ENABLED:
                        ax.state = S.QUICK_STOP_ACTIVE  # PDOs stop outside Operational
                        ax.torque_units = 0

    def _on_host_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        self.last_host_heartbeat = time.monotonic()

    # --- the 402 state machine ----------------------------------------------------------
    def _fault_active(self, i: int) -> int:
        ax = self.axes[i]
        if ax.fault_code:
            return ax.fault_code
        if self.drive.faults.drive_fault[i]:
            return EMCY_DRIVE_FAULT
        return 0

    def _apply_controlword(self, ax: _Axis, cw: int) -> None:
        prev, ax.controlword = ax.controlword, cw
        st = ax.state
        if st in (S.FAULT, S.FAULT_REACTION_ACTIVE):
            if cw & CW_FAULT_RESET and not prev & CW_FAULT_RESET:
                i = self.axes.index(ax)
                if not self._fault_active(i):
                    ax.state = S.SWITCH_ON_DISABLED
                    ax.error_code = 0
                    ax.node.emcy.reset()
            return
        if cw & CW_FAULT_RESET:
            return
        if not cw & 0x02:  # disable voltage
            new = S.SWITCH_ON_DISABLED
        elif not cw & 0x04:  # quick stop: the reaction 0x605A names
            if st is S.OPERATION_ENABLED:
                self._quick_stop(ax)
                return
            new = st if st is S.QUICK_STOP_ACTIVE else S.SWITCH_ON_DISABLED
        elif cw & 0x07 == 0x06:  # shutdown
            new = st if st is S.QUICK_STOP_ACTIVE else S.READY_TO_SWITCH_ON
        elif cw & 0x0F == 0x07:  # switch on (or disable operation)
            new = S.SWITCHED_ON if st in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED) else st
        elif cw & 0x0F == 0x0F:  # enable operation
            new = {
                S.SWITCHED_ON: S.OPERATION_ENABLED,
                S.READY_TO_SWITCH_ON: S.SWITCHED_ON,
                S.OPERATION_ENABLED: S.OPERATION_ENABLED,
            }.get(st, st)
        else:
            new = st
        if new is S.OPERATION_ENABLED and ax.mode not in self.modes:
            new = st  # no operation without the configured mode
        if new is S.OPERATION_ENABLED and st is not S.OPERATION_ENABLED and ax.mode == MODE_CSP:
            ax.target = float(ax.counts)  # the first segment starts where the axis stands
            if self.position_loop is not None:
                self.position_loop.reset_axis(self.axes.index(ax))
        ax.state = new
        if new is not S.OPERATION_ENABLED:
            ax.torque_units = 0
            ax.target = ax.goal = None
        if new is not S.QUICK_STOP_ACTIVE:
            ax.ramp_rad_s = None

    def _quick_stop(self, ax: _Axis) -> None:
        """Quick stop from Operation Enabled, as 0x605A says: code 0 disables the drive function
        (torque off, Switch On Disabled); 1, 2, 5, 6 brake on the drive's own ramp (0x6085) in
        Quick Stop Active, ending in Switch On Disabled (1, 2) or holding there (5, 6)."""
        ax.torque_units = 0
        if ax.quick_stop_option == 0:
            ax.state = S.SWITCH_ON_DISABLED
            ax.ramp_rad_s = None
            return
        ax.state = S.QUICK_STOP_ACTIVE
        ax.ramp_rad_s = self.drive.plant.motor_speeds[self.axes.index(ax)]

    def _ramp_step(self, i: int, ax: _Axis) -> float:
        """One plant period of the drive's own quick-stop ramp: its torque (N m)."""
        assert ax.ramp_rad_s is not None
        plant = self.drive.plant
        decel = ax.decel_counts_s2 / plant.robot.counts_per_rad * plant.dt
        ref = ax.ramp_rad_s
        ax.ramp_rad_s = ref = max(0.0, ref - decel) if ref > 0 else min(0.0, ref + decel)
        if ref == 0.0 and abs(plant.motor_speeds[i]) < RAMP_STILL_RAD_S and ax.quick_stop_option in (1, 2):
            ax.state = S.SWITCH_ON_DISABLED  # at rest: the ramp's end
            ax.ramp_rad_s = None
            return 0.0
        return ramp_torque(plant, i, ref)

    def _ramping(self, ax: _Axis) -> bool:
        return ax.state is S.QUICK_STOP_ACTIVE and ax.ramp_rad_s is not None

    # --- the cycle ----------------------------------------------------------------------
    @property
    def cycle_steps(self) -> int:
        """Plant periods per SYNC: the communication cycle 0x1006 the host wrote (the first axis
        that has one), in whole plant periods; 1 while none is set."""
        us = next((ax.cycle_us for ax in self.axes if ax.cycle_us > 0), 0)
        return max(1, round(us * 1e-6 / self.drive.plant.dt)) if us else 1

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        drive = self.drive
        with self.lock:
            self.last_sync = time.monotonic()
            self.syncs += 1
            for i, ax in enumerate(self.axes):
                ax.goal = ax.target  # no new setpoint this cycle: hold the last one
                if ax.pdo_ready and ax.pending is not None:
                    cw, value = ax.pending
                    ax.pending = None
                    self._apply_controlword(ax, cw)
                    csp = ax.state is S.OPERATION_ENABLED and ax.mode == MODE_CSP
                    if csp:
                        ax.goal = float(value)
                    ax.torque_units = value if ax.state is S.OPERATION_ENABLED and not csp else 0
                code = self._fault_active(i)
                if code and ax.state not in (S.FAULT, S.FAULT_REACTION_ACTIVE):
                    ax.state = S.FAULT
                    ax.error_code = code
                    ax.node.emcy.send(code, 1)
                if (ax.drop_enable or drive.faults.drop_enable) and ax.state is S.OPERATION_ENABLED:
                    ax.drop_enable = False
                    ax.state = S.SWITCH_ON_DISABLED
                if ax.state is not S.OPERATION_ENABLED:
                    ax.torque_units = 0
                    ax.target = ax.goal = None
            n = self.cycle_steps
            # a real drive latches its encoder at SYNC and answers at once (``sample_at_sync``):
            # the TPDO goes out before the cycle is computed; otherwise after it
            frames = self._latch(drive.counts()) if self.sample_at_sync else None
        if frames is not None:
            self._transmit(frames)
        with self.lock:
            for k in range(n):
                self._servo_period(k, n)
            after = self._latch(drive.counts()) if frames is None else None
        if after is not None:
            self._transmit(after)

    def _latch(self, counts: tuple[int, int]) -> list[list[str | tuple[int, int]]]:
        """The encoder sample of this SYNC into each axis (its toggle flipped unless the encoder is
        frozen), and the TPDO frames that carry it."""
        fresh = not self.drive.faults.freeze_encoder
        for ax, c in zip(self.axes, counts, strict=True):
            if fresh:
                ax.toggle ^= 1
            ax.counts = c
        return [self._tpdo_frames(ax) for ax in self.axes]

    def _transmit(self, frames: list[list[str | tuple[int, int]]]) -> None:
        for ax, kinds in zip(self.axes, frames, strict=True):
            for kind in kinds:
                if kind == "crc":
                    self._bus().send(error_frame("crc"))
                else:
                    pmap = ax.node.tpdo[1]
                    pmap[0x6041].raw = kind[0]
                    pmap[0x6064].raw = kind[1]
                    pmap.transmit()

    def _servo_period(self, k: int, n: int) -> None:
        """Plant period ``k`` of the ``n`` in this cycle: each axis' torque (held CST torque, the
        CSP loop on the interpolated command, or the drive's own quick-stop ramp), then the step."""
        drive = self.drive
        enc = drive.plant.encoder_counts()
        torques = []
        for i, ax in enumerate(self.axes):
            if self._ramping(ax):
                torques.append(self._ramp_step(i, ax))
            elif ax.state is S.OPERATION_ENABLED and ax.target is not None and ax.goal is not None:
                assert self.position_loop is not None  # CSP is offered only with a loop
                ax.command = ax.target + (ax.goal - ax.target) * (k + 1) / n
                torques.append(self.position_loop(i, ax.command, enc[i]))
            else:
                max_units = 3000  # 0x6072 default, per mille of rated
                units = max(-max_units, min(max_units, ax.torque_units))
                torques.append(units * ax.rated_torque_nm / 1000.0)
        drive.set_enabled(any(ax.state is S.OPERATION_ENABLED or self._ramping(ax) for ax in self.axes))
        if drive.enabled:
            drive.torque_nm = torques
        drive.step(1)
        if k == n - 1:
            for ax in self.axes:
                if ax.target is not None:
                    ax.target = ax.goal  # the segment's end: where the next one starts

    def command_counts(self) -> tuple[float, float] | None:
        """The CSP position commands of the present plant period (counts; after a disable the
        last one, NaN before the first), or None when no axis is in CSP: the trace's command
        columns."""
        with self.lock:
            if not any(ax.mode == MODE_CSP for ax in self.axes):
                return None
            return self.axes[0].command, self.axes[1].command

    def _bus(self) -> can.BusABC:
        if self.network is None or self.network.bus is None:
            raise RuntimeError("the emulated drives' bus is not open")
        return self.network.bus

    def _tpdo_frames(self, ax: _Axis) -> list[str | tuple[int, int]]:
        if not ax.pdo_ready or ax.silent:
            return []
        if ax.drop_tpdos > 0:
            ax.drop_tpdos -= 1
            return []
        frames: list[str | tuple[int, int]] = []
        if ax.corrupt_tpdos > 0:
            ax.corrupt_tpdos -= 1
            frames.append("crc")  # receivers flag the CRC error; the transmitter repeats
        frames.append((ax.statusword, ax.counts))
        return frames

    def _watch(self) -> None:
        """The drive's heartbeat/SYNC consumer: quick stop when the host falls silent."""
        awake = time.monotonic()
        while not self._stop.wait(WATCHDOG_POLL_S):
            now = time.monotonic()
            gap, awake = now - awake, now
            with self.lock:
                if gap > SELF_STALL_S:  # this drive was not running: deaf, not the host silent
                    self.self_stalled_s += gap
                    if self.last_host_heartbeat is not None:
                        self.last_host_heartbeat += gap
                    if self.last_sync is not None:
                        self.last_sync += gap
                for ax in self.axes:
                    if ax.state is not S.OPERATION_ENABLED or ax.consumer_ms <= 0:
                        continue
                    limit = ax.consumer_ms / 1e3
                    cause, silent = "", 0.0
                    if self.last_host_heartbeat is not None and now - self.last_host_heartbeat > limit:
                        cause, silent = "host heartbeat", now - self.last_host_heartbeat
                    elif self.last_sync is not None and now - self.last_sync > limit:
                        cause, silent = "SYNC", now - self.last_sync
                    if cause and ax.abort_option:
                        self._lost_master(ax)
                        ax.error_code = EMCY_HEARTBEAT
                        self.trips.append(WatchdogTrip(ax.name, cause, silent))
                        ax.node.emcy.send(EMCY_HEARTBEAT, 0x10)  # error register: comm.
                if not any(ax.state is S.OPERATION_ENABLED or self._ramping(ax) for ax in self.axes):
                    self.drive.set_enabled(False)
                else:
                    self.drive.torque_nm = [
                        t if ax.state is S.OPERATION_ENABLED else 0.0
                        for t, ax in zip(self.drive.torque_nm, self.axes, strict=True)
                    ]

    def _lost_master(self, ax: _Axis) -> None:
        """The reaction 0x6007 names to a silent host: fault, disable voltage, or quick stop (as
        0x605A says; the ramp runs on the SYNCs that still arrive: the emulated plant advances
        only on SYNC, so with the host silent the axis holds its state).  0: no action."""
        ax.torque_units = 0
        if ax.abort_option == ABORT_FAULT:
            ax.state = S.FAULT
        elif ax.abort_option == ABORT_DISABLE_VOLTAGE:
            ax.state = S.SWITCH_ON_DISABLED
        else:
            self._quick_stop(ax)

    # --- fault injection ----------------------------------------------------------------
    def _axis(self, axis: int | str) -> _Axis:
        return self.axes[self.axis_names.index(axis) if isinstance(axis, str) else axis]

    def drop_tpdos(self, axis: int | str, n: int = 1) -> None:
        """The next ``n`` TPDOs of ``axis`` are lost."""
        with self.lock:
            self._axis(axis).drop_tpdos = n

    def stop_answering(self, axis: int | str, silent: bool = True) -> None:
        """The drive stops transmitting TPDOs (it still listens)."""
        with self.lock:
            self._axis(axis).silent = silent

    def corrupt_tpdos(self, axis: int | str, n: int = 1) -> None:
        """The next ``n`` TPDOs of ``axis`` are hit by a CRC error (error frame, then resent)."""
        with self.lock:
            self._axis(axis).corrupt_tpdos = n

    def inject_drive_fault(self, axis: int | str, code: int = EMCY_DRIVE_FAULT) -> None:
        with self.lock:
            self._axis(axis).fault_code = code

    def clear_drive_fault(self, axis: int | str) -> None:
        """Remove the cause; the drive stays in FAULT until the host's fault reset."""
        with self.lock:
            self._axis(axis).fault_code = 0

    def freeze_encoder(self, frozen: bool = True) -> None:
        with self.lock:
            self.drive.faults.freeze_encoder = frozen

    def drop_out_of_operation(self, axis: int | str) -> None:
        """At the next SYNC the drive leaves Operation Enabled on its own (to Switch on
        disabled, as after a safe-torque-off input)."""
        with self.lock:
            self._axis(axis).drop_enable = True

    def stop_heartbeat(self, axis: int | str) -> None:
        self._axis(axis).node.nmt.stop_heartbeat()

    def signal_bus_state(self, state: can.BusState) -> None:
        """What the host's CAN controller would report: an error frame on the bus (socketcan
        style), and ``bus_state`` for a host-side hook."""
        self.bus_state = state
        kind = {can.BusState.ERROR: "bus_off", can.BusState.PASSIVE: "error_passive"}.get(state)
        if kind is not None:
            self._bus().send(error_frame(kind))

    # --- introspection ------------------------------------------------------------------
    def states(self) -> tuple[DriveState, ...]:
        with self.lock:
            return tuple(ax.state for ax in self.axes)

    def applied_torque_nm(self) -> tuple[float, ...]:
        """The torque each axis applies now (zero unless in Operation Enabled)."""
        with self.lock:
            if not self.drive.enabled:
                return (0.0, 0.0)
            return tuple(
                t if ax.state is S.OPERATION_ENABLED or self._ramping(ax) else 0.0
                for t, ax in zip(self.drive.torque_nm, self.axes, strict=True)
            )
