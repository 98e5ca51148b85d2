"""Modbus RTU (RS-485) and Modbus TCP link to a position-mode servo drive (docs/modbus.md).

A Modbus link is far too slow for the host to close a 1 kHz torque loop, so this link streams
position setpoints (``command_mode = "position"``) at the link's cycle and the drive closes its
own position loop at its 1 kHz servo rate, interpolating linearly between the last two
setpoints.  With ``ModbusLinkConfig(profile=True)`` the drive runs in profile position
instead: ``profile_move`` sends a move once (its target and S-curve limits) and the drive
generates it at 1 kHz; the cyclic setpoints carry the host's command again after
``profile_abort``.  Per cycle ``sync()`` makes one fc23 (read/write multiple registers) transaction:
control word, setpoints, watchdog and cycle counter out; status, fault word, actual positions,
cycle echo and encoder sample counters back (or fc16 then fc03 with ``use_fc23=False``).

Errors.  The pymodbus client is built with ``retries=0``: this link retries itself so that it
can tell a garbled answer (bytes came back but never formed a valid frame: CRC or framing) from
silence (nothing came back: timeout).  A transaction that succeeds on a retry is counted in
``stats().retries`` and is not a fault; one that fails ``retries + 1`` times is ``LinkFault.CRC``
or ``LinkFault.TIMEOUT`` on the next ``read()``, with the readings of the last good transaction
(their ``sample_tick`` stays where it was, so the controller also sees them go stale).  A cycle's
answer must echo the cycle just sent (CYCLE_ECHO): a stale one (an earlier cycle's, on RTU the
late answer to an earlier request; a gateway's cached answer) is retried likewise, and
``retries + 1`` of them are ``LinkFault.PROTOCOL`` on the next ``read()``.

The register map is this module's constants; ``hal.modbus.emulator`` serves the same map.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntFlag
from typing import Any

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException

from hal.interface import AxisReading, AxisScale, CommandMode, DriveLink, Feedback, LinkFault, LinkStats

log = logging.getLogger(__name__)

# --- the register map (docs/modbus.md); 0-based PDU addresses, holding registers ----------
#: The drive's servo period: its position loop and interpolator run at 1 kHz.
DRIVE_PERIOD_S = 1e-3

REG_CONTROL = 0  # control word, ControlBit
REG_SETPOINT = 1  # 1-2 axis T, 3-4 axis R: int32 position setpoints, counts, high word first
REG_WATCHDOG = 5  # the host changes it every cycle; unchanged for the timeout -> torque off
REG_CYCLE = 6  # the host increments it every cycle: a change makes the new setpoint effective
REG_MODE = 7  # OperatingMode; written once at open
REG_WATCHDOG_TIMEOUT_MS = 8  # 1..60000 ms; written once at open
REG_CYCLE_TICKS = 9  # host cycle in drive periods (1..1000); written once at open
REG_QUICK_STOP_OPTION = 10  # the drive's own quick stop, QUICK_STOP_OPTIONS; written once at open
REG_WATCHDOG_REACTION = 11  # the reaction to a silent host, WATCHDOG_REACTIONS; written once at open
REG_QUICK_STOP_DECEL = 12  # 12-13: the drive's quick-stop ramp, uint32 counts/s^2; at open
HOST_REGS = 14  # registers 0..13 are the host's (read/write)

REG_STATUS = 16  # status word, StatusBit (read only, from here on)
REG_FAULT = 17  # fault word, DriveFault
REG_POSITION = 18  # 18-19 axis T, 20-21 axis R: int32 actual positions, counts, high word first
REG_CYCLE_ECHO = 22  # the cycle counter value the drive last took: a cycle's answer echoes its write
REG_ENCODER_SAMPLES = 23  # 23 axis T, 24 axis R: +1 per fresh encoder sample (1 kHz), mod 2^16
REG_DRIVE_TICKS = 25  # drive servo periods elapsed, mod 2^16
DRIVE_REGS = 10  # registers 16..25 are the drive's

# Profile position (OperatingMode.PROFILE_POSITION): the limits of the drive's own S-curve, per
# axis, unsigned 32-bit, high word first; written by the host when they change (fc16).  The
# target is REG_SETPOINT, taken on the rising edge of ControlBit.NEW_SETPOINT (as CiA 402's
# target position 0x607A serves both its cyclic and its profile modes).
REG_PROFILE_VELOCITY = 32  # 32-33 axis T, 34-35 axis R: counts/s
REG_PROFILE_ACCELERATION = 36  # 36-37 T, 38-39 R: counts/s^2
REG_PROFILE_JERK = 40  # 40-41 T, 42-43 R: counts/s^3
PROFILE_REGS = 12  # registers 32..43 are the host's (read/write)
UINT32_MAX = (1 << 32) - 1

#: Per cycle: write REG_CONTROL..REG_CYCLE (7 registers), read REG_STATUS..REG_ENCODER_SAMPLES+1.
CYCLE_WRITE_COUNT = REG_CYCLE - REG_CONTROL + 1
CYCLE_READ_COUNT = REG_ENCODER_SAMPLES + 2 - REG_STATUS


class ControlBit(IntFlag):
    ENABLE = 1 << 0  # torque on, following the setpoints (needs DISABLE clear and MODE valid)
    DISABLE = 1 << 1  # torque off now: the drive's safe stop (overrides ENABLE)
    #: profile position: rising edge starts a move from the present command to REG_SETPOINT
    #: with the profile registers' limits (CiA 402 controlword bit 4, "new set-point")
    NEW_SETPOINT = 1 << 4
    #: the drive's own quick stop (CiA 402 controlword bit 2, here active high): its ramp at
    #: REG_QUICK_STOP_DECEL, then as REG_QUICK_STOP_OPTION says; DISABLE overrides it
    QUICK_STOP = 1 << 2
    FAULT_RESET = 1 << 7  # rising edge clears the drive's latched faults (watchdog, mode)
    #: profile position: end the profile move now and follow REG_SETPOINT cyclically again,
    #: interpolated from the present command (the host takes the motion back: a stop, a retarget)
    PROFILE_ABORT = 1 << 8


class StatusBit(IntFlag):
    ENABLED = 1 << 0  # torque on
    FAULT = 1 << 1  # a bit of the fault word is set
    WATCHDOG_ARMED = 1 << 2  # enabled and supervising the watchdog counter
    LOCKSTEP = 1 << 3  # emulator only: the plant advances with the cycle counter
    PROFILE_ACTIVE = 1 << 4  # profile position: the drive is running its own move
    TARGET_REACHED = 1 << 5  # profile position: the last profile move ended at its target
    QUICK_STOP_ACTIVE = 1 << 6  # the drive's own quick stop: ramping, or holding after it


class DriveFault(IntFlag):
    NONE = 0
    AMPLIFIER_T = 1 << 0  # the axis T amplifier reports a fault
    AMPLIFIER_R = 1 << 1
    WATCHDOG = 1 << 2  # the watchdog counter did not change within the timeout: torque off
    BAD_MODE = 1 << 3  # ENABLE with a MODE the drive does not run


AXIS_FAULTS = (DriveFault.AMPLIFIER_T, DriveFault.AMPLIFIER_R)
SHARED_FAULTS = DriveFault.WATCHDOG | DriveFault.BAD_MODE  # faults of the drive, both axes


#: REG_QUICK_STOP_OPTION, as CiA 402 0x605A: 0 torque off at once, 2 the ramp then torque off,
#: 6 the ramp then hold position (torque on).
QUICK_STOP_OPTIONS = (0, 2, 6)
#: REG_WATCHDOG_REACTION, as CiA 402 0x6007: 1 fault (torque off, WATCHDOG latched: the default),
#: 3 quick stop as REG_QUICK_STOP_OPTION says (WATCHDOG latched too).
WATCHDOG_FAULT, WATCHDOG_QUICK_STOP = 1, 3
#: The quick-stop ramp's default, counts/s^2 (5000 rad/s^2 at 4000 counts per revolution; set).
QUICK_STOP_DECEL_DEFAULT = 3_183_099


class OperatingMode:
    NONE = 0
    POSITION_INTERPOLATED = 1  # cyclic position setpoints, linear interpolation at 1 kHz
    #: the drive generates the move itself at 1 kHz from a target and limits (CiA 402 "pp");
    #: between moves, and after PROFILE_ABORT, it follows the cyclic setpoints as in mode 1
    PROFILE_POSITION = 2


def int32_to_regs(value: int) -> tuple[int, int]:
    """A signed 32-bit value as two registers, high word first (big-endian word order)."""
    v = value & 0xFFFFFFFF
    return (v >> 16) & 0xFFFF, v & 0xFFFF


def regs_to_int32(high: int, low: int) -> int:
    v = ((high & 0xFFFF) << 16) | (low & 0xFFFF)
    return v - (1 << 32) if v & 0x80000000 else v


INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1

# --- the link budget ---------------------------------------------------------------------
#: Modbus over Serial Line V1.02 sec. 2.5.1.1: above 19200 baud t3.5 is fixed at 1.750 ms.
RTU_FIXED_T35_S = 1.750e-3
RTU_FIXED_T35_ABOVE_BAUD = 19200


def rtu_frame_bytes(use_fc23: bool) -> list[tuple[int, int]]:
    """(request, response) RTU frame lengths in bytes for each transaction of one cycle.

    RTU frame = device id (1) + PDU + CRC (2).  fc23 request PDU: fc, read addr, read qty,
    write addr, write qty, byte count, data = 10 + 2 n_write; response PDU: fc, byte count,
    data = 2 + 2 n_read.  fc16 request 6 + 2 n, response 5; fc03 request 5, response 2 + 2 n.
    """
    w, r = 2 * CYCLE_WRITE_COUNT, 2 * CYCLE_READ_COUNT
    if use_fc23:
        return [(3 + 10 + w, 3 + 2 + r)]
    return [(3 + 6 + w, 3 + 5), (3 + 5, 3 + 2 + r)]


@dataclass(frozen=True)
class ModbusBudget:
    """The time one host cycle takes on the link, with its parts (seconds)."""

    kind: str
    cycle_s: float
    detail: str

    @property
    def max_rate_hz(self) -> float:
        return 1.0 / self.cycle_s


@dataclass(frozen=True)
class ModbusLinkConfig:
    """Where the drive is and how the link behaves. ``kind`` is ``"rtu"`` or ``"tcp"``."""

    kind: str
    port: str = ""  # RTU: serial device path (RS-485 adapter, or a pty)
    host: str = "127.0.0.1"  # TCP
    tcp_port: int = 502
    device_id: int = 1
    baudrate: int = 115200
    parity: str = "E"  # the Modbus default; with "N" use stopbits=2 to keep 11 bits a character
    stopbits: int = 1
    timeout_s: float = 0.030  # per attempt
    retries: int = 2  # attempts after the first before the cycle is a link fault
    watchdog_timeout_ms: int = 200
    #: RTU: the drive's time from the end of the request's t3.5 to its first response byte.
    #: Assumed (a typical drive answers in under 1 ms); replace with the drive's datasheet value.
    turnaround_s: float = 1.0e-3
    #: TCP: assumed round trip of one transaction on a switched LAN, drive processing included;
    #: ``open()`` raises it to the median of 7 measured round trips if those are slower.
    tcp_round_trip_s: float = 1.0e-3
    use_fc23: bool = True
    #: The drive steps with the host's transactions (a lock-step emulator), not on a clock of its
    #: own: a cycle has no wall-clock budget, so ``open()`` does not raise ``tcp_round_trip_s``
    #: to the round trip it measures (that would measure this machine's load, and refuse the
    #: link on a busy one).
    host_paced: bool = False
    #: Run the drive in OperatingMode.PROFILE_POSITION: a move goes to the drive once, as its
    #: target and limits (``ModbusLink.profile_move``), and the drive generates it at 1 kHz;
    #: otherwise (the default) the host streams interpolated setpoints at the link cycle.
    profile: bool = False
    #: The drive's own reactions, written at open(): to its QUICK_STOP bit (QUICK_STOP_OPTIONS),
    #: to a silent host (WATCHDOG_FAULT or WATCHDOG_QUICK_STOP), and its ramp (counts/s^2).
    quick_stop_option: int = 6
    watchdog_reaction: int = WATCHDOG_FAULT
    quick_stop_decel_counts_s2: int = QUICK_STOP_DECEL_DEFAULT

    @property
    def bits_per_char(self) -> int:
        """Start bit + 8 data bits + parity bit (if any) + stop bits: 11 for 8E1 or 8N2."""
        return 1 + 8 + (0 if self.parity.upper() == "N" else 1) + self.stopbits

    def budget(self, tcp_round_trip_s: float | None = None) -> ModbusBudget:
        frames = rtu_frame_bytes(self.use_fc23)
        n = len(frames)
        if self.kind == "tcp":
            rtt = max(self.tcp_round_trip_s, tcp_round_trip_s or 0.0)
            return ModbusBudget("tcp", n * rtt, f"{n} transaction(s) x {rtt * 1e3:.2f} ms round trip")
        chars = sum(q + a for q, a in frames)
        char_s = self.bits_per_char / self.baudrate
        t35 = RTU_FIXED_T35_S if self.baudrate > RTU_FIXED_T35_ABOVE_BAUD else 3.5 * char_s
        wire = chars * char_s
        gaps = 2 * n * t35
        turn = n * self.turnaround_s
        sizes = " + ".join(f"{q} B request + {a} B response" for q, a in frames)
        detail = (
            f"{self.baudrate} baud, {self.bits_per_char} bits/char: {sizes} = {chars} chars"
            f" = {wire * 1e3:.2f} ms, {2 * n} x t3.5 {t35 * 1e3:.3f} ms = "
            f"{gaps * 1e3:.2f} ms, {n} x turnaround {self.turnaround_s * 1e3:.2f} ms"
        )
        return ModbusBudget("rtu", wire + gaps + turn, detail)


@dataclass
class _Answer:
    status: int
    fault_word: int
    counts: tuple[int, int]
    cycle_echo: int
    encoder_samples: tuple[int, int]


class ModbusLink(DriveLink):
    """One drive (two axes, T and R) behind one Modbus device id, in position mode.

    ``period_s`` is the host cycle (the controller's period): a whole number of drive periods,
    no shorter than the link budget (``open()`` raises ``ValueError`` with the numbers).
    """

    command_mode = CommandMode.POSITION

    def __init__(self, cfg: ModbusLinkConfig, scales: tuple[AxisScale, AxisScale], period_s: float) -> None:
        if cfg.kind not in ("rtu", "tcp"):
            raise ValueError(f"Modbus link kind must be 'rtu' or 'tcp', got {cfg.kind!r}")
        self.cfg = cfg
        self.scales = scales
        self.period_s = period_s
        self.cycle_ticks = round(period_s / DRIVE_PERIOD_S)
        self.profile_moves = cfg.profile
        self._client: ModbusSerialClient | ModbusTcpClient | None = None
        self._stats = LinkStats()
        self._stats.extra.update(
            {
                "link": f"modbus-{cfg.kind}",
                "crc_errors": 0,
                "timeouts": 0,
                "exception_responses": 0,
                "wrong_answers": 0,
                "stale_answers": 0,
            }
        )
        self._measured_rtt_s: float | None = None
        self._control = int(ControlBit.DISABLE)
        #: Set by a host that wants the drive's own quick stop (ControlBit.QUICK_STOP) while
        #: enabled; the controller's torque off is DISABLE, whatever this says.
        self.drive_quick_stop = False
        self._setpoint_counts = [0, 0]
        self._watchdog = 0
        self._cycle = 0
        self._fault_reset = False
        self._rx_bytes = 0
        self._answer: _Answer | None = None  # from the last good transaction
        self._pending: tuple[LinkFault, str] | _Answer | None = None
        self._last: list[AxisReading] = []
        self._last_samples: tuple[int, int] | None = None
        self._failing = False  # the last transaction failed: its successors log at DEBUG only
        # profile position (cfg.profile)
        self._new_setpoint = False  # NEW_SETPOINT high in the next cycle (then low: an edge)
        self._abort = False  # PROFILE_ABORT in the next cycle
        self._profile_running = False  # a profile move was started and not yet given back
        self._limits_sent: list[int] | None = None
        self._profile_fault: tuple[LinkFault, str] | None = None
        if cfg.profile:
            self._stats.extra.update({"profile_moves": 0, "profile_aborts": 0})

    # --- budget ----------------------------------------------------------------------------
    def budget(self) -> ModbusBudget:
        return self.cfg.budget(self._measured_rtt_s)

    def max_rate_hz(self) -> float:
        return self.budget().max_rate_hz

    @property
    def measured_round_trip_s(self) -> float | None:
        """TCP: the median round trip ``open()`` measured (None before, and on RTU)."""
        return self._measured_rtt_s

    def _check_period(self) -> None:
        b = self.budget()
        if abs(self.cycle_ticks * DRIVE_PERIOD_S - self.period_s) > 1e-9 or self.cycle_ticks < 1:
            raise ValueError(
                f"Modbus cycle {self.period_s * 1e3:g} ms is not a whole number of "
                f"the drive's {DRIVE_PERIOD_S * 1e3:g} ms servo periods"
            )
        if self.period_s < b.cycle_s:
            raise ValueError(
                f"Modbus {b.kind.upper()} cannot carry a {self.period_s * 1e3:g} ms cycle: one "
                f"cycle takes {b.cycle_s * 1e3:.2f} ms ({b.detail}), so the fastest rate is "
                f"{b.max_rate_hz:.1f} Hz; use a period of at least {b.cycle_s * 1e3:.2f} ms"
            )
        worst_ms = (self.cfg.retries + 1) * self.cfg.timeout_s * 1e3 + self.period_s * 1e3
        if self.cfg.watchdog_timeout_ms <= worst_ms:
            raise ValueError(
                f"watchdog timeout {self.cfg.watchdog_timeout_ms} ms would expire during a "
                f"recoverable retry: it must exceed (retries + 1) x timeout + period = "
                f"{worst_ms:.0f} ms"
            )

    # --- open / close ----------------------------------------------------------------------
    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending:
            self._rx_bytes += len(data)
        return data

    def open(self) -> None:
        c = self.cfg
        self._check_period()
        self._failing = True  # a drive that does not answer yet is the ConnectionError's to report
        if c.kind == "rtu":
            self._client = ModbusSerialClient(
                c.port,
                baudrate=c.baudrate,
                parity=c.parity,
                stopbits=c.stopbits,
                timeout=c.timeout_s,
                retries=0,
                trace_packet=self._trace,
            )
        else:
            self._client = ModbusTcpClient(
                c.host, port=c.tcp_port, timeout=c.timeout_s, retries=0, trace_packet=self._trace
            )
        # This link decides when a silent drive is lost; pymodbus must not drop the connection.
        self._client.set_max_no_responses(1 << 30)
        where = c.port if c.kind == "rtu" else f"{c.host}:{c.tcp_port}"
        if not self._client.connect():
            raise ConnectionError(f"Modbus {c.kind.upper()}: cannot connect to {where}")
        mode = OperatingMode.PROFILE_POSITION if c.profile else OperatingMode.POSITION_INTERPOLATED
        regs = [
            mode,
            c.watchdog_timeout_ms,
            self.cycle_ticks,
            c.quick_stop_option,
            c.watchdog_reaction,
            *int32_to_regs(c.quick_stop_decel_counts_s2),
        ]
        client = self._client
        first = self._transact(lambda: client.write_registers(REG_MODE, regs, device_id=c.device_id))
        if not isinstance(first, tuple):
            rtts = []
            for _ in range(7 if c.kind == "tcp" else 1):
                t0 = time.perf_counter()
                first = self._transact(self._read_request, CYCLE_READ_COUNT)
                rtts.append(time.perf_counter() - t0)
                if isinstance(first, tuple):
                    break
            if c.kind == "tcp" and not c.host_paced and not isinstance(first, tuple):
                # the median: the budget is the sustained rate; a stall is the timeout's job
                self._measured_rtt_s = sorted(rtts)[len(rtts) // 2]
        if isinstance(first, tuple):
            self.close()
            raise ConnectionError(
                f"Modbus {c.kind.upper()} drive at {where} (device id "
                f"{c.device_id}) does not answer: {first[1]}"
            )
        self._check_period()  # again, with the measured TCP round trip
        self._pending = self._decode(first.registers)
        self._setpoint_counts = list(self._pending.counts)
        # the next CYCLE differs from the one the drive last acted on (a host that reconnects)
        self._cycle = self._pending.cycle_echo
        self._failing = False
        serial = f", {c.baudrate} baud {c.parity}{c.stopbits}" if c.kind == "rtu" else ""
        rtt = f", round trip {self._measured_rtt_s * 1e3:.2f} ms" if self._measured_rtt_s else ""
        log.info(
            "Modbus %s link open: %s device id %d%s, cycle %g ms%s; the drive at %s counts",
            c.kind.upper(),
            where,
            c.device_id,
            serial,
            self.period_s * 1e3,
            rtt,
            list(self._setpoint_counts),
        )

    def close(self) -> None:
        if self._client is None:
            return
        try:  # best effort: leave the drive with its torque off
            self._control = int(ControlBit.DISABLE)
            self._client.write_registers(REG_CONTROL, [self._control], device_id=self.cfg.device_id)
        except (ModbusException, OSError):
            pass
        self._client.close()
        self._client = None

    # --- the cycle -------------------------------------------------------------------------
    def _read_request(self):
        return self._client.read_holding_registers(
            REG_STATUS, count=CYCLE_READ_COUNT, device_id=self.cfg.device_id
        )

    def _transact(self, request: Callable[[], Any], read_count: int = 0, cycle: int | None = None) -> Any:
        """Run ``request`` with this link's retries: its response, or (LinkFault, detail).

        ``read_count``: the registers a good answer carries.  An answer of another shape (on RTU,
        which has no transaction id, the late answer to an earlier request: a write's, with none)
        is not this request's: it counts as a bad answer and the request is retried.  ``cycle``:
        the CYCLE just written, which a good answer's CYCLE_ECHO repeats; another echo (the
        answer to an earlier cycle, a gateway's cached answer, a drive that did not act on the
        cycle) is stale: counted (``stale_answers``) and retried the same way, and
        ``retries + 1`` of them are ``LinkFault.PROTOCOL``."""
        causes = []
        extra = self._stats.extra
        for attempt in range(self.cfg.retries + 1):
            if attempt:
                self._stats.retries += 1
            self._rx_bytes = 0
            self._stats.frames_sent += 1
            t0 = time.perf_counter()
            try:
                rr = request()
            except (ModbusException, OSError) as exc:
                self._stats.errors += 1
                if self._rx_bytes:
                    extra["crc_errors"] += 1
                    causes.append(("crc", f"{self._rx_bytes} bytes without a valid frame"))
                else:
                    extra["timeouts"] += 1
                    what = (
                        "no connection"
                        if isinstance(exc, ConnectionException)
                        else f"no answer in {self.cfg.timeout_s * 1e3:g} ms"
                    )
                    causes.append(("timeout", what))
                log.debug(
                    "Modbus attempt %d of %d failed: %s", attempt + 1, self.cfg.retries + 1, causes[-1][1]
                )
                continue
            rtt = time.perf_counter() - t0
            self._stats.frames_received += 1
            self._stats.worst_round_trip_s = max(self._stats.worst_round_trip_s, rtt)
            if rr.isError():
                extra["exception_responses"] += 1
                return self._failed(LinkFault.PROTOCOL, f"the drive answered with an exception: {rr}")
            got = len(getattr(rr, "registers", None) or ())
            if read_count and got != read_count:
                self._stats.errors += 1
                extra["wrong_answers"] += 1
                causes.append(("crc", f"an answer with {got} registers, not {read_count}"))
                continue
            if cycle is not None and (echo := rr.registers[REG_CYCLE_ECHO - REG_STATUS]) != cycle:
                self._stats.errors += 1
                extra["stale_answers"] += 1
                why = f"a stale answer: cycle echo {echo}, not the cycle {cycle} just sent"
                causes.append(("stale", why))
                continue
            if attempt:
                log.info(
                    "Modbus transaction recovered on retry %d (%d retries so far)",
                    attempt,
                    self._stats.retries,
                )
            self._failing = False
            return rr
        fault = {"crc": LinkFault.CRC, "stale": LinkFault.PROTOCOL}.get(causes[-1][0], LinkFault.TIMEOUT)
        text = "; ".join(f"{k}: {d}" for k, d in causes)
        return self._failed(
            fault, f"Modbus {self.cfg.kind.upper()} {fault.name}: {len(causes)} attempts failed ({text})"
        )

    def _failed(self, fault: LinkFault, detail: str) -> tuple[LinkFault, str]:
        """A failed transaction, logged as a warning when it follows a good one."""
        log.log(logging.DEBUG if self._failing else logging.WARNING, "link fault %s", detail)
        self._failing = True
        return (fault, detail)

    @staticmethod
    def _decode(regs: list[int]) -> _Answer:
        p = REG_POSITION - REG_STATUS
        e = REG_ENCODER_SAMPLES - REG_STATUS
        return _Answer(
            status=regs[0],
            fault_word=regs[1],
            counts=(regs_to_int32(regs[p], regs[p + 1]), regs_to_int32(regs[p + 2], regs[p + 3])),
            cycle_echo=regs[REG_CYCLE_ECHO - REG_STATUS],
            encoder_samples=(regs[e], regs[e + 1]),
        )

    def read(self, tick: int) -> Feedback:
        pending, self._pending = self._pending, None
        if isinstance(pending, tuple) or pending is None:
            fault, detail = pending if pending else (LinkFault.NONE, "")
            return Feedback(tick=tick, axes=tuple(self._last), link_fault=fault, link_fault_detail=detail)
        self._answer = pending
        enabled = bool(pending.status & StatusBit.ENABLED)
        faults = DriveFault(pending.fault_word & 0xFF)
        axes = []
        for i in range(2):
            fresh = self._last_samples is None or pending.encoder_samples[i] != self._last_samples[i]
            if not fresh and self._last:
                sample_tick = self._last[i].sample_tick
            else:
                sample_tick = tick
            # One drive unit, one enable: a fault of either amplifier takes both axes down, so
            # it is a fault of both (the fault word says which amplifier).
            axis_fault = bool(faults & (AXIS_FAULTS[0] | AXIS_FAULTS[1] | SHARED_FAULTS))
            c = pending.counts[i]
            axes.append(
                AxisReading(
                    counts=c,
                    position_rad=self.scales[i].to_rad(c),
                    sample_tick=sample_tick,
                    enabled=enabled,
                    fault=axis_fault,
                    fault_code=int(faults),
                    fault_detail=f"fault word {int(faults):#x} ({faults.name})" if faults else "",
                )
            )
        self._last_samples = pending.encoder_samples
        self._last = axes
        return Feedback(tick=tick, axes=tuple(axes))

    def _set_setpoints(self, positions_rad: list[float]) -> None:
        """The next cycle's setpoints: counts, rounded, clamped to int32."""
        for i in range(2):
            c = round(positions_rad[i] * self.scales[i].counts_per_rad)
            self._setpoint_counts[i] = min(max(c, INT32_MIN), INT32_MAX)

    def write(self, commands: list[float], enable: bool, quick_stop: bool) -> None:
        self._set_setpoints(commands)
        on = enable and not quick_stop
        self._control = int(ControlBit.ENABLE if on else ControlBit.DISABLE)
        if on and self.drive_quick_stop:
            self._control |= ControlBit.QUICK_STOP

    def profile_move(self, targets_rad: list[float], limits: list[tuple[float, float, float]]) -> None:
        """Profile position: this cycle sends the move itself, ``targets_rad`` (motor rad) with
        the per-axis ``limits`` (v rad/s, a rad/s^2, j rad/s^3) of its S-curve.  The limits go
        out in one fc16 when they differ from those last sent; the target is the cycle's
        setpoint, with a rising edge of NEW_SETPOINT.  Call after ``write``, before ``sync``."""
        if not self.cfg.profile:
            raise RuntimeError("profile_move needs a link opened with profile=True")
        regs: list[int] = []
        for base in range(3):
            for i in range(2):
                c = round(limits[i][base] * self.scales[i].counts_per_rad)
                regs.extend(int32_to_regs(min(max(c, 1), UINT32_MAX)))
        if regs != self._limits_sent:
            client = self._client
            if client is None:
                raise ConnectionError("the Modbus link is not open")
            dev = self.cfg.device_id
            r = self._transact(lambda: client.write_registers(REG_PROFILE_VELOCITY, regs, device_id=dev))
            if isinstance(r, tuple):
                self._profile_fault = r  # no move: the next read reports the fault
                return
            self._limits_sent = regs
        self._set_setpoints(targets_rad)
        self._new_setpoint = True
        self._profile_running = True
        self._stats.extra["profile_moves"] += 1
        log.debug("profile move to %s counts", list(self._setpoint_counts))

    def profile_abort(self) -> None:
        """Profile position: take the motion back; from this cycle the drive follows the
        cyclic setpoints again (a no-op when no profile move is running)."""
        if self._profile_running:
            self._profile_running = False
            self._abort = True

    def profile_running(self) -> bool:
        return self._profile_running

    @property
    def target_reached(self) -> bool:
        """Profile position: the drive's last answer says its profile move ended at the target."""
        return bool(self._answer and self._answer.status & StatusBit.TARGET_REACHED)

    @property
    def drive_quick_stop_active(self) -> bool:
        """The drive's last answer says its own quick stop is ramping or holding."""
        return bool(self._answer and self._answer.status & StatusBit.QUICK_STOP_ACTIVE)

    def reset(self) -> None:
        """DriveLink.reset: the explicit fault reset."""
        self.reset_faults()

    def reset_faults(self) -> None:
        """Pulse FAULT_RESET in the next cycle: clears the drive's latched watchdog/mode faults
        (an amplifier fault stays until its cause is gone).  An explicit act, never automatic."""
        self._fault_reset = True

    def sync(self) -> None:
        self._watchdog = (self._watchdog + 1) & 0xFFFF
        self._cycle = (self._cycle + 1) & 0xFFFF
        control = self._control | (ControlBit.FAULT_RESET if self._fault_reset else 0)
        if self._new_setpoint:
            control |= ControlBit.NEW_SETPOINT
        if self._abort:
            control |= ControlBit.PROFILE_ABORT
            self._stats.extra["profile_aborts"] += 1
        self._fault_reset = self._new_setpoint = self._abort = False
        values = [control]
        for c in self._setpoint_counts:
            values.extend(int32_to_regs(c))
        values += [self._watchdog, self._cycle]
        dev = self.cfg.device_id
        client = self._client
        if client is None:
            raise ConnectionError("the Modbus link is not open")
        if self.cfg.use_fc23:
            r = self._transact(
                lambda: client.readwrite_registers(
                    read_address=REG_STATUS,
                    read_count=CYCLE_READ_COUNT,
                    write_address=REG_CONTROL,
                    values=values,
                    device_id=dev,
                ),
                CYCLE_READ_COUNT,
                self._cycle,
            )
        else:
            r = self._transact(lambda: client.write_registers(REG_CONTROL, values, device_id=dev))
            if not isinstance(r, tuple):
                r = self._transact(self._read_request, CYCLE_READ_COUNT, self._cycle)
        self._pending = r if isinstance(r, tuple) else self._decode(r.registers)
        if self._profile_fault is not None:
            self._pending, self._profile_fault = self._profile_fault, None

    def stats(self) -> LinkStats:
        b = self.budget()
        self._stats.extra["budget_ms"] = round(b.cycle_s * 1e3, 3)
        self._stats.extra["max_rate_hz"] = round(b.max_rate_hz, 1)
        return self._stats
