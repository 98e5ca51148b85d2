"""The CAN link: two CiA 402 servo drives (T, R) in cyclic synchronous torque over CANopen.

One ``canopen.Network`` on a python-can bus (``interface="virtual"`` for the emulator, socketcan
or any other python-can interface for hardware).  ``open()`` configures each drive by SDO (mode
of operation 10 = CST, RPDO1 = controlword + target torque, TPDO1 = statusword + position actual
value, both synchronous, the cycle period 0x1006, producer heartbeat), checks the link budget
and starts the nodes.  Per cycle ``write()`` sends the two RPDOs, ``sync()`` sends SYNC and
waits for the two TPDOs of that cycle, ``read()`` returns the latest values with the tick they
arrived.  With ``mode="csp"`` the drives run cyclic synchronous position (mode 8, RPDO1 =
controlword + target position): they close the position loop at their own servo rate and
interpolate the host's setpoint over the cycle, so the host's cycle can be slower than the loop
(a USB-CAN adapter's serial line: docs/can.md, "Across processes").

Fault detection (sticky until ``reset()``; bounds in docs/can.md):

* TIMEOUT        no TPDO from a drive for ``timeout_cycles`` consecutive cycles;
* LOST_FRAMES    more than ``lost_budget`` missing TPDOs within ``budget_window_cycles``: not
                 come in their cycle's wait and not come since (an answer that comes later,
                 within ``PENDING_SYNCS`` (256) cycles, is late, ``tpdo_late``, not lost; a single miss
                 that recovers is counted in ``stats()``, not a fault); or a
                 drive's TPDOs answering in their cycle's wait with an earlier SYNC still
                 unanswered for more than ``unanswered_cycles`` cycles in a row;
* CRC            more than ``crc_budget`` CAN protocol error frames or malformed TPDOs in the
                 window;
* BUS_OFF, ERROR_PASSIVE   CAN error frames (socketcan reports them) or the bus state (polled
                 through ``bus_state_hook``, or ``bus.state`` for interfaces that implement it);
* HEARTBEAT      no heartbeat from a drive for ``heartbeat_timeout_ms``.

While a link fault is latched every write sends quick stop with zero torque, whatever the
controller asks: the last torque is never left applied.  Drive faults (statusword bit 3) and a
drive leaving Operation Enabled are reported per axis in ``AxisReading``; the controller latches
them.  A fault reset (controlword bit 7 rising edge) is sent only by ``reset()``.

The per-axis encoder-refresh check uses statusword bit 14 (manufacturer specific in CiA 402):
the drive toggles it each time it latches a new encoder sample.  A TPDO whose toggle did not
flip carries a stale position; the reading keeps its old ``sample_tick`` so the controller's
stale-encoder check fires.  Set ``sample_toggle_bit=None`` for drives without it.

Each sample carries the tick of the SYNC it answers: a drive answers every SYNC with one TPDO and
one adapter keeps the frames in order, so the link counts, per drive, the SYNCs not yet answered
and gives each TPDO the oldest.  After a stall of the line (a serial adapter, a busy machine) the
answers to the older SYNCs arrive in a burst and are read as late (the controller checks a late
sample against the command of its own tick, and faults STALE_ENCODER past its limit), not as the
answer to the SYNC just sent.  A lost TPDO is found by the toggle (it did not flip although a
later SYNC is outstanding) and the count moves on.  An even run of lost TPDOs does not flip it: the
samples then read that many ticks older than they are (the safe side: STALE_ENCODER if more than
the limit), and each later TPDO leaves earlier SYNCs unanswered, which past ``unanswered_cycles``
cycles in a row is LOST_FRAMES (so is a drive answering over a cycle late for as long);
``reset()`` forgets the SYNCs not answered.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import Enum
from functools import partial

import can
import canopen
from canopen import objectdictionary as odict

from hal.can.eds import load_checked
from hal.interface import AxisReading, AxisScale, CommandMode, DriveLink, Feedback, LinkFault, LinkStats

log = logging.getLogger(__name__)

# --- CiA 402 / CiA 301 constants ------------------------------------------------------------

MODE_CST = 10  # 0x6060 modes of operation: cyclic synchronous torque (CiA 402)
MODE_CSP = 8  # cyclic synchronous position: the drive closes the position loop between SYNCs
#: ``CanLinkConfig.mode`` names -> 0x6060 values
MODES = {"cst": MODE_CST, "csp": MODE_CSP}
DEVICE_TYPE_402 = 0x00020192  # 0x1000: profile 402 (0x192), additional info 2 = servo drive
HOST_NODE_ID = 0x7F  # the host's heartbeat producer id (drives consume it through 0x1016)
TRANS_TYPE_SYNC = 1  # PDO transmission type: synchronous, every SYNC (CiA 301)
PDO_NOT_VALID = 1 << 31  # COB-ID bit 31: PDO disabled
SYNC_COB_ID = 0x80
EMCY_HEARTBEAT = 0x8130  # CiA 301 emergency code: life guard / heartbeat error

# Controlword commands (CiA 402 Table 32, bit patterns of bits 0-3 and 7).
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_FAULT_RESET = 0x80

SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_REMOTE = 1 << 9
#: SYNCs a drive may leave unanswered before the oldest is forgotten (TIMEOUT latches long before)
PENDING_SYNCS = 256
SW_SAMPLE_TOGGLE = 1 << 14  # manufacturer specific: toggles on each new encoder sample


class DriveState(Enum):
    """The CiA 402 power state machine, with its statusword pattern (mask, value)."""

    NOT_READY = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def statusword(self) -> int:
        """The statusword a drive in this state reports (voltage-enabled where it applies)."""
        sw = self.value[1] | SW_REMOTE
        if self in (
            DriveState.READY_TO_SWITCH_ON,
            DriveState.SWITCHED_ON,
            DriveState.OPERATION_ENABLED,
            DriveState.QUICK_STOP_ACTIVE,
        ):
            sw |= SW_VOLTAGE_ENABLED
        return sw


def decode_statusword(sw: int) -> DriveState:
    for state in DriveState:
        mask, value = state.value
        if sw & mask == value:
            return state
    return DriveState.NOT_READY


# --- link budget ----------------------------------------------------------------------------


def frame_bits(n_bytes: int) -> int:
    """Worst-case bits of a standard (11-bit id) CAN data frame with ``n_bytes`` of data.

    47 + 8n fixed bits (SOF, id, control, CRC, delimiters, ACK, EOF, 3-bit intermission) plus
    worst-case stuffing of the 34 + 8n bits from SOF to the CRC: floor((34 + 8n - 1) / 4).
    """
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0..8 data bytes, not {n_bytes}")
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


SYNC_BYTES = 0
RPDO_BYTES = 4  # controlword U16 + target torque I16
RPDO_CSP_BYTES = 6  # controlword U16 + target position I32 (cyclic synchronous position)
TPDO_BYTES = 6  # statusword U16 + position actual value I32


def cycle_bits(n_drives: int = 2, rpdo_bytes: int = RPDO_BYTES) -> int:
    """Bits on the bus per control cycle: SYNC + one RPDO and one TPDO per drive."""
    return frame_bits(SYNC_BYTES) + n_drives * (frame_bits(rpdo_bytes) + frame_bits(TPDO_BYTES))


# --- the drives' object dictionary ----------------------------------------------------------


def _var(
    name: str, index: int, sub: int, dtype: int, access: str, default=None, mappable: bool = False
) -> odict.ODVariable:
    v = odict.ODVariable(name, index, sub)
    v.data_type = dtype
    v.access_type = access
    v.default = default
    v.pdo_mappable = mappable
    return v


def _pdo_records(
    od: odict.ObjectDictionary, com_index: int, map_index: int, kind: str, cob_id: int, mapping: list[int]
) -> None:
    com = odict.ODRecord(f"{kind} communication parameter", com_index)
    com.add_member(_var("Highest sub-index supported", com_index, 0, odict.UNSIGNED8, "ro", 5))
    com.add_member(_var("COB-ID", com_index, 1, odict.UNSIGNED32, "rw", cob_id))
    com.add_member(_var("Transmission type", com_index, 2, odict.UNSIGNED8, "rw", TRANS_TYPE_SYNC))
    com.add_member(_var("Inhibit time", com_index, 3, odict.UNSIGNED16, "rw", 0))
    com.add_member(_var("Event timer", com_index, 5, odict.UNSIGNED16, "rw", 0))
    od.add_object(com)
    mp = odict.ODRecord(f"{kind} mapping parameter", map_index)
    mp.add_member(_var("Number of mapped objects", map_index, 0, odict.UNSIGNED8, "rw", len(mapping)))
    for sub in range(1, 9):
        entry = mapping[sub - 1] if sub <= len(mapping) else 0
        mp.add_member(_var(f"Mapped object {sub}", map_index, sub, odict.UNSIGNED32, "rw", entry))
    od.add_object(mp)


def _map_entry(index: int, sub: int, bits: int) -> int:
    return index << 16 | sub << 8 | bits


#: CiA 402 0x605A quick stop option codes the emulated drive implements: 0 disable the drive
#: function (torque off at once), 1 / 2 slow down on the slow-down / quick-stop ramp then Switch
#: On Disabled, 5 / 6 the same ramps then stay in Quick Stop Active (both ramps are 0x6085 here).
QUICK_STOP_OPTIONS = (0, 1, 2, 5, 6)
#: CiA 402 0x6007 abort connection option codes (the drive's reaction to a lost master: heartbeat
#: or SYNC silent for the consumer time): 0 none, 1 fault, 2 disable voltage, 3 quick stop.
ABORT_NONE, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3
#: 0x6085 quick stop deceleration in encoder counts/s^2 (the drive's own ramp; a set value:
#: 5000 rad/s^2 at the motor, the fast shaped move's acceleration, at 4000 counts per revolution).
QUICK_STOP_DECEL_DEFAULT = 3_183_099


def cia402_dictionary(node_id: int, rated_torque_mnm: int = 1000) -> odict.ObjectDictionary:
    """The object dictionary of one CST servo drive (docs/can.md has the table).

    Used by the host as the description of the drive (as an EDS would be) and by the emulator
    as its own dictionary.  PDO defaults are the configuration ``open()`` writes.
    """
    od = odict.ObjectDictionary()
    od.node_id = node_id
    for v in (
        _var("Device type", 0x1000, 0, odict.UNSIGNED32, "ro", DEVICE_TYPE_402),
        _var("Error register", 0x1001, 0, odict.UNSIGNED8, "ro", 0, True),
        _var("Communication cycle period", 0x1006, 0, odict.UNSIGNED32, "rw", 0),
        _var("Producer heartbeat time", 0x1017, 0, odict.UNSIGNED16, "rw", 0),
        _var("Error code", 0x603F, 0, odict.UNSIGNED16, "ro", 0, True),
        _var("Controlword", 0x6040, 0, odict.UNSIGNED16, "rw", 0, True),
        _var("Statusword", 0x6041, 0, odict.UNSIGNED16, "ro", 0, True),
        _var("Abort connection option code", 0x6007, 0, odict.INTEGER16, "rw", ABORT_QUICK_STOP),
        _var("Quick stop option code", 0x605A, 0, odict.INTEGER16, "rw", 6),
        _var("Modes of operation", 0x6060, 0, odict.INTEGER8, "rw", 0, True),
        _var("Modes of operation display", 0x6061, 0, odict.INTEGER8, "ro", 0, True),
        _var("Position actual value", 0x6064, 0, odict.INTEGER32, "ro", 0, True),
        _var("Target torque", 0x6071, 0, odict.INTEGER16, "rw", 0, True),
        _var("Target position", 0x607A, 0, odict.INTEGER32, "rw", 0, True),
        _var("Max torque", 0x6072, 0, odict.UNSIGNED16, "rw", 3000),
        _var("Motor rated torque", 0x6076, 0, odict.UNSIGNED32, "rw", rated_torque_mnm),
        _var("Torque actual value", 0x6077, 0, odict.INTEGER16, "ro", 0, True),
        _var("Quick stop deceleration", 0x6085, 0, odict.UNSIGNED32, "rw", QUICK_STOP_DECEL_DEFAULT),
        # bit 7: CSP, bit 9: CST
        _var("Supported drive modes", 0x6502, 0, odict.UNSIGNED32, "ro", 1 << 7 | 1 << 9),
    ):
        od.add_object(v)
    hb = odict.ODArray("Consumer heartbeat time", 0x1016)
    hb.add_member(_var("Highest sub-index supported", 0x1016, 0, odict.UNSIGNED8, "ro", 1))
    hb.add_member(_var("Consumer heartbeat time 1", 0x1016, 1, odict.UNSIGNED32, "rw", 0))
    od.add_object(hb)
    _pdo_records(
        od, 0x1400, 0x1600, "RPDO 1", 0x200 + node_id, [_map_entry(0x6040, 0, 16), _map_entry(0x6071, 0, 16)]
    )
    _pdo_records(
        od, 0x1800, 0x1A00, "TPDO 1", 0x180 + node_id, [_map_entry(0x6041, 0, 16), _map_entry(0x6064, 0, 32)]
    )
    return od


# --- CAN error frames (Linux can/error.h classes; socketcan delivers them as messages) -------

CAN_ERR_CRTL = 0x004  # controller problems, detail in data[1]
CAN_ERR_PROT = 0x008  # protocol violations (bit/form/stuff/CRC errors)
CAN_ERR_BUSOFF = 0x040
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20


def error_frame(kind: str) -> can.Message:
    """An error frame as socketcan reports it: ``bus_off``, ``error_passive`` or ``crc``."""
    data = bytearray(8)
    if kind == "bus_off":
        arb = CAN_ERR_BUSOFF
    elif kind == "error_passive":
        arb = CAN_ERR_CRTL
        data[1] = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
    elif kind == "crc":
        arb = CAN_ERR_PROT
        data[3] = 0x08  # CAN_ERR_PROT_LOC_CRC_SEQ
    else:
        raise ValueError(f"unknown error frame kind {kind!r}")
    return can.Message(arbitration_id=arb, is_error_frame=True, is_extended_id=False, data=bytes(data))


#: What python-can's serial interfaces raise on a line they cannot decode as a frame.
DECODE_ERRORS = (ValueError, IndexError)


class _ErrorFrameListener(can.Listener):
    """Sees error frames (canopen's own listener drops them) and hands them to the link; and a
    frame the interface cannot decode (a serial adapter's line noise: python-can's ``slcan``
    reader raises ValueError on an identifier that is not hex), which would otherwise stop the
    receive thread, is handed over as a corrupt frame and the thread goes on."""

    def __init__(
        self, on_error_frame: Callable[[can.Message], None], on_bad_frame: Callable[[Exception], None]
    ) -> None:
        self.on_error_frame = on_error_frame
        self.on_bad_frame = on_bad_frame

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.on_error_frame(msg)

    def on_error(self, exc: Exception) -> None:
        if not isinstance(exc, DECODE_ERRORS):
            raise NotImplementedError  # not a frame's fault: python-can stops the thread as before
        self.on_bad_frame(exc)

    def stop(self) -> None:
        pass


class _LockedLogger(can.Listener):
    """One writer (``can.Logger``: .asc, .blf ...) fed by the notifier thread (received frames)
    and by the host's sends, serialised by a lock."""

    def __init__(self, path: str) -> None:
        self.writer = can.Logger(path)
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self.lock:
            self.writer.on_message_received(msg)

    def stop(self) -> None:
        with self.lock:
            self.writer.stop()


class _Network(canopen.Network):
    """canopen's Network, with the host's own transmissions copied to a logger if one is set."""

    tx_logger: _LockedLogger | None = None
    NOTIFIER_CYCLE = 0.05  # s; bounds how long close() waits for the receive thread

    def check(self) -> None:
        """canopen raises the receive thread's last exception at every send and at disconnect:
        not one the link has counted as a corrupt frame (``_ErrorFrameListener.on_error``),
        after which the thread went on receiving."""
        notifier = self.notifier
        if notifier is not None and isinstance(notifier.exception, DECODE_ERRORS):
            notifier.exception = None
        super().check()

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        if self.tx_logger is not None:
            self.tx_logger.on_message_received(
                can.Message(
                    timestamp=time.time(),
                    arbitration_id=can_id,
                    data=bytes(data),
                    is_extended_id=can_id > 0x7FF,
                    is_remote_frame=remote,
                    is_rx=False,
                )
            )


# --- the link -------------------------------------------------------------------------------


@contextlib.contextmanager
def _scheduling_for_new_threads(priority: int | None) -> Iterator[str]:
    """SCHED_FIFO ``priority`` for the calling thread while the block runs (threads started in
    it inherit the policy), then the thread's own policy back.  Yields what happened, for the
    log: "" (nothing asked), "granted" or the refusal."""
    if priority is None:
        yield ""
        return
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        yield f"refused ({exc})"
        return
    try:
        yield "granted"
    finally:
        os.sched_setscheduler(0, policy, param)


class CanLinkError(RuntimeError):
    """The CAN link could not be opened (no drive answered, wrong device type ...)."""


@dataclass(frozen=True)
class CanLinkConfig:
    """Everything the CAN link needs; ``tools`` fills it from the controller configuration."""

    channel: str
    counts_per_rad: tuple[float, float]
    period_s: float = 1e-3  # the cycle: SYNC period, written to the drives' 0x1006
    interface: str = "virtual"
    bitrate: int = 1_000_000  # bit/s; the budget is computed from it
    node_ids: tuple[int, int] = (1, 2)  # T, R
    rx_timeout_s: float | None = None  # wait for the TPDOs after SYNC; None: 0.9 period
    timeout_cycles: int = 3
    lost_budget: int = 3
    #: consecutive cycles in which a drive's TPDO came in the cycle's wait and yet an earlier SYNC
    #: of it stayed unanswered: beyond them LOST_FRAMES (TPDOs lost unseen by the toggle bit, or
    #: a drive answering more than a cycle late)
    unanswered_cycles: int = 10
    crc_budget: int = 3
    budget_window_cycles: int = 1000
    heartbeat_period_ms: int = 20  # drives' producer heartbeat (0x1017) and the host's
    heartbeat_timeout_ms: int = 100  # consumer time, both sides (0x1016 on the drives)
    sample_toggle_bit: int | None = 14
    sdo_timeout_s: float = 0.3
    log_path: str | None = None  # record the bus traffic (.asc, .blf: can.Logger)
    bus_kwargs: dict = field(default_factory=dict)  # more for can.Bus (the bitrate is passed too)
    # the drives' EDS files (hal.can.eds): none, the built-in dictionary; one, every node's; or
    # one per node. Each is checked on open for every object the link uses.
    eds: tuple[str, ...] = ()
    # The drives' own reactions, written at open() where the drive's dictionary has them:
    # 0x605A to a quick stop (QUICK_STOP_OPTIONS), 0x6007 to a lost master (ABORT_*), 0x6085 the
    # quick-stop ramp in counts/s^2 (None: leave the drive's).
    quick_stop_option: int = 6
    abort_connection_option: int = ABORT_QUICK_STOP
    quick_stop_decel_counts_s2: int | None = None
    # "cst": the host closes the position loop and sends torque (0x6071) every cycle; "csp": the
    # drives close it at their own servo rate and the host sends a position setpoint (0x607A)
    # every cycle, which the drive interpolates over the cycle 0x1006 (a slow cycle: an SLCAN
    # adapter, a bus shared with other nodes)
    mode: str = "cst"
    # SCHED_FIFO at this priority for python-can's receive thread (canopen's notifier, which
    # runs the TPDO callbacks): asked for while the bus opens, so that the thread inherits it.
    # A loop thread at SCHED_FIFO waits for TPDOs that a normal-priority receive thread hands
    # over behind the machine's load (docs/can.md, "Across processes"); None: not asked.
    rx_fifo_priority: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"CanLinkConfig.mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.quick_stop_option not in QUICK_STOP_OPTIONS:
            raise ValueError(
                f"CanLinkConfig.quick_stop_option must be one of {QUICK_STOP_OPTIONS}, "
                f"got {self.quick_stop_option}"
            )
        if not ABORT_NONE <= self.abort_connection_option <= ABORT_QUICK_STOP:
            raise ValueError(
                f"CanLinkConfig.abort_connection_option must be 0..3, got {self.abort_connection_option}"
            )
        budgets = ("timeout_cycles", "lost_budget", "crc_budget", "budget_window_cycles", "unanswered_cycles")
        for name in budgets:
            if getattr(self, name) < 1:
                raise ValueError(f"CanLinkConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not self.period_s > 0:
            raise ValueError(f"CanLinkConfig.period_s must be > 0, got {self.period_s}")
        if len(self.eds) not in (0, 1, len(self.node_ids)):
            raise ValueError(
                f"CanLinkConfig.eds: give no EDS, one for every node or one per node "
                f"({len(self.node_ids)}), got {len(self.eds)}"
            )
        if self.heartbeat_timeout_ms <= self.heartbeat_period_ms:
            raise ValueError(
                f"heartbeat_timeout_ms ({self.heartbeat_timeout_ms}) must exceed "
                f"heartbeat_period_ms ({self.heartbeat_period_ms})"
            )


@dataclass
class _Axis:
    node: canopen.RemoteNode
    name: str
    scale: AxisScale
    rated_torque_nm: float = 1.0
    statusword: int = 0
    counts: int = 0
    sample_tick: int = 0
    toggle: int | None = None
    fault_code: int = 0
    missed_in_row: int = 0
    behind_in_row: int = 0  # cycles in a row answered with an earlier SYNC still unanswered
    prev_cw: int = 0
    rx: tuple[int, int] | None = None  # (statusword, counts) received this cycle
    rx_t: float = 0.0
    # the (sample tick, cycle) of each SYNC sent and not yet answered, oldest first: the drive
    # answers every SYNC with one TPDO, in order, so each TPDO answers the oldest (a burst after
    # a stall of the line is late, not new)
    pending: deque[tuple[int, int]] = field(default_factory=lambda: deque(maxlen=PENDING_SYNCS))
    sample: tuple[int, int] | None = None  # (counts, sample tick) of the newest new sample, not yet read


class CanOpenLink(DriveLink):
    """CiA 402 CST (or CSP) drives on CANopen. See the module docstring for the cycle and the
    faults."""

    command_mode = CommandMode.TORQUE  # CommandMode.POSITION for a CSP link (set per instance)

    def __init__(
        self,
        cfg: CanLinkConfig,
        bus_state_hook: Callable[[], can.BusState] | None = None,
        network: canopen.Network | None = None,
    ) -> None:
        """``network``: a connected ``canopen.Network`` the cell already runs (its bus carries other
        nodes): the link adds its drives to it and removes them on close, and leaves it connected;
        ``cfg.channel``, ``interface`` and ``bus_kwargs`` are then not used."""
        self.cfg = cfg
        self.csp = cfg.mode == "csp"
        self.command_mode = CommandMode.POSITION if self.csp else CommandMode.TORQUE
        self.bus_state_hook = bus_state_hook
        self.given_network = network
        self._error_listener: _ErrorFrameListener | None = None
        self.network: canopen.Network | None = None
        self._axes: list[_Axis] = []
        self._cond = threading.Condition()
        self._stats = LinkStats()
        self._fault = LinkFault.NONE
        self._fault_detail = ""
        self._cycle = 0
        self._read_tick = 0
        #: (cycle, axis) of each TPDO not come in its cycle's wait and not come since (lost_budget)
        self._lost_cycles: deque[tuple[int, int]] = deque()
        self._crc_cycles: deque[int] = deque()
        self._crc_this_cycle = 0
        self._late = 0  # TPDOs that came after their cycle's wait (answers read late, not lost)
        self._bus_state_frames = can.BusState.ACTIVE
        self._reset_pending = False
        self._next_heartbeat = 0.0
        self._logger: _LockedLogger | None = None
        self._opened = False
        self.rx_fifo = ""  # what became of ``cfg.rx_fifo_priority`` at open: "", "granted", a refusal

    # --- budget -------------------------------------------------------------------------
    @property
    def rpdo_bytes(self) -> int:
        return RPDO_CSP_BYTES if self.csp else RPDO_BYTES

    def max_rate_hz(self) -> float:
        return self.cfg.bitrate / cycle_bits(len(self.cfg.node_ids), self.rpdo_bytes)

    def check_budget(self) -> None:
        """Refuse a period the bus cannot carry, with the numbers."""
        bits = cycle_bits(len(self.cfg.node_ids), self.rpdo_bytes)
        rate = self.max_rate_hz()
        if 1.0 / self.cfg.period_s > rate:
            raise ValueError(
                f"CAN link budget: a {self.cfg.period_s * 1e3:.3g} ms cycle "
                f"({1.0 / self.cfg.period_s:.0f} Hz) needs {bits} bits per cycle "
                f"(SYNC {frame_bits(SYNC_BYTES)} + 2 x RPDO {frame_bits(self.rpdo_bytes)} + "
                f"2 x TPDO {frame_bits(TPDO_BYTES)}, worst-case stuffing) = "
                f"{bits / self.cfg.period_s / 1e3:.0f} kbit/s; the bus at "
                f"{self.cfg.bitrate / 1e3:.0f} kbit/s carries at most {rate:.0f} cycles/s "
                f"(period >= {1e3 / rate:.3f} ms)"
            )

    @property
    def rx_timeout_s(self) -> float:
        return self.cfg.rx_timeout_s if self.cfg.rx_timeout_s is not None else 0.9 * self.cfg.period_s

    def _net(self) -> canopen.Network:
        """The open network (every cyclic call comes after ``open``)."""
        if self.network is None:
            raise CanLinkError("the CAN link is not open")
        return self.network

    # --- open / close -------------------------------------------------------------------
    def open(self) -> None:
        self.check_budget()
        cfg = self.cfg
        # each drive's dictionary, a given EDS checked for what the link uses: before the bus opens
        dictionaries = [
            load_checked(cfg.eds[i % len(cfg.eds)], node_id, MODES[cfg.mode])
            if cfg.eds
            else cia402_dictionary(node_id)
            for i, node_id in enumerate(cfg.node_ids)
        ]
        self._error_listener = _ErrorFrameListener(self._on_error_frame, self._on_bad_frame)
        if self.given_network is not None:
            net: canopen.Network = self.given_network
            if cfg.log_path:
                raise CanLinkError("log_path records the link's own bus: on a given network add a can.Logger")
            if net.notifier is None:
                raise CanLinkError("the given canopen.Network is not connected")
            net.notifier.add_listener(self._error_listener)
        else:
            own = _Network()
            own.listeners.append(self._error_listener)  # type: ignore[arg-type]
            if cfg.log_path:
                self._logger = _LockedLogger(cfg.log_path)
                own.listeners.append(self._logger)  # type: ignore[arg-type]
                own.tx_logger = self._logger
            # the bus runs at the rate the budget assumes (PCAN, Kvaser ... open at their own default)
            with _scheduling_for_new_threads(cfg.rx_fifo_priority) as rx_fifo:
                own.connect(
                    interface=cfg.interface, channel=cfg.channel, **{"bitrate": cfg.bitrate, **cfg.bus_kwargs}
                )
            self.rx_fifo = rx_fifo
            if rx_fifo:
                log.info("CAN receive thread SCHED_FIFO %d: %s", cfg.rx_fifo_priority, rx_fifo)
            net = own
        self.network = net
        try:
            for name, node_id, cpr, od in zip(
                self.axis_names, cfg.node_ids, cfg.counts_per_rad, dictionaries, strict=True
            ):
                node = canopen.RemoteNode(node_id, od)
                node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_s
                net.add_node(node)
                self._axes.append(_Axis(node=node, name=name, scale=AxisScale(cpr)))
            for ax in self._axes:
                self._configure(ax)
            self._wait_heartbeats()
            for i, ax in enumerate(self._axes):
                ax.node.tpdo[1].add_callback(partial(self._on_tpdo, i))
                ax.node.emcy.add_callback(partial(self._on_emcy, i))
                ax.node.nmt.state = "OPERATIONAL"
        except Exception:
            self._disconnect()
            raise
        self._send_host_heartbeat(time.monotonic())
        self._opened = True
        log.info(
            "CAN link open: %s at %d bit/s, nodes %s (%s), cycle %g ms, budget %.0f cycles/s",
            "a given network" if net is self.given_network else f"{cfg.channel} on {cfg.interface}",
            cfg.bitrate,
            list(cfg.node_ids),
            ", ".join(self.axis_names),
            cfg.period_s * 1e3,
            self.max_rate_hz(),
        )

    def _configure(self, ax: _Axis) -> None:
        cfg = self.cfg
        node = ax.node
        node.nmt.state = "PRE-OPERATIONAL"
        try:
            device_type = node.sdo[0x1000].raw
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
            raise CanLinkError(
                f"drive {ax.name} (node {node.id}) on {cfg.interface}:"
                f"{cfg.channel} does not answer SDO: {exc}"
            ) from exc
        if device_type & 0xFFFF != DEVICE_TYPE_402 & 0xFFFF:
            raise CanLinkError(f"node {node.id} is not a CiA 402 drive (device type 0x{device_type:08X})")
        mode = MODES[cfg.mode]
        name = "cyclic synchronous position" if self.csp else "cyclic synchronous torque"
        try:
            node.sdo[0x6060].raw = mode
        except canopen.SdoAbortedError as exc:
            raise CanLinkError(
                f"drive {ax.name} (node {node.id}) refused mode {mode} ({name}): {exc}"
            ) from exc
        if node.sdo[0x6061].raw != mode:
            raise CanLinkError(f"drive {ax.name} (node {node.id}) refused mode {mode} ({name})")
        ax.rated_torque_nm = node.sdo[0x6076].raw / 1000.0  # 0x6076 in mN m
        if ax.rated_torque_nm <= 0:
            raise CanLinkError(f"drive {ax.name}: rated torque 0x6076 is zero")
        ax.scale = AxisScale(ax.scale.counts_per_rad, 1000.0 / ax.rated_torque_nm)
        node.sdo[0x1006].raw = round(cfg.period_s * 1e6)  # communication cycle period, us
        node_id = node.id
        assert node_id is not None  # a RemoteNode always has its id
        for pdo, entries, base in (
            (node.rpdo, (0x6040, 0x607A if self.csp else 0x6071), 0x200),
            (node.tpdo, (0x6041, 0x6064), 0x180),
        ):
            assert pdo.map is not None  # a RemoteNode's PDO maps exist once it is on a network
            for num, pmap in pdo.map.items():
                if num != 1:  # drives may ship other PDOs enabled: switch them off
                    pmap.com_record[1].raw = PDO_NOT_VALID | (base + (num - 1) * 0x100 + node_id)
            pmap = pdo[1]
            pmap.clear()
            for index in entries:
                pmap.add_variable(index)
            pmap.cob_id = base + node_id
            pmap.trans_type = TRANS_TYPE_SYNC
            pmap.enabled = True
            pmap.save()
            log.debug(
                "drive %s (node %d): %s on COB-ID 0x%03X, sync, mapping %s",
                ax.name,
                node_id,
                pmap.name,
                pmap.cob_id,
                ", ".join(f"0x{v.index:04X} {v.name}" for v in pmap.map),
            )
        node.sdo[0x1016][1].raw = HOST_NODE_ID << 16 | cfg.heartbeat_timeout_ms
        node.sdo[0x1017].raw = cfg.heartbeat_period_ms
        for index, value in (
            (0x605A, cfg.quick_stop_option),
            (0x6007, cfg.abort_connection_option),
            (0x6085, cfg.quick_stop_decel_counts_s2),
        ):
            if value is not None and index in node.object_dictionary:
                node.sdo[index].raw = value
        ax.statusword = node.sdo[0x6041].raw
        ax.counts = node.sdo[0x6064].raw
        ax.toggle = self._toggle_of(ax.statusword)

    def _wait_heartbeats(self) -> None:
        deadline = time.monotonic() + 2 * self.cfg.heartbeat_timeout_ms / 1e3
        while any(ax.node.nmt.timestamp is None for ax in self._axes):
            if time.monotonic() > deadline:
                missing = [ax.name for ax in self._axes if ax.node.nmt.timestamp is None]
                raise CanLinkError(
                    f"no heartbeat from drive(s) {', '.join(missing)} within "
                    f"{2 * self.cfg.heartbeat_timeout_ms} ms"
                )
            time.sleep(0.002)

    def close(self) -> None:
        if self._opened and self.network is not None:
            try:
                for ax in self._axes:
                    self._send_rpdo(ax, CW_DISABLE_VOLTAGE, ax.counts if self.csp else 0)
                self.network.sync.transmit()
                for ax in self._axes:
                    ax.node.nmt.state = "PRE-OPERATIONAL"
            except (can.CanError, RuntimeError):
                pass
        self._opened = False
        self._disconnect()

    def _disconnect(self) -> None:
        net, self.network = self.network, None
        if net is None:
            return
        if net is not self.given_network:
            try:
                net.disconnect()  # stops the notifier, which stops the logger
            except can.CanError as exc:  # an adapter that is gone (its serial line closed)
                log.warning("CAN bus did not close cleanly: %s", exc)
            return
        for ax in self._axes:  # a cell's network: take our drives off it, leave it running
            if ax.node.id is not None and ax.node.id in net:
                del net[ax.node.id]
        if net.notifier is not None and self._error_listener in net.notifier.listeners:
            net.notifier.remove_listener(self._error_listener)

    # --- notifier-thread callbacks ------------------------------------------------------
    def _on_tpdo(self, i: int, pmap) -> None:
        now = time.perf_counter()
        with self._cond:
            if len(pmap.data) != TPDO_BYTES:
                self._crc_this_cycle += 1
                return
            ax = self._axes[i]
            sw, counts = pmap[0x6041].raw, pmap[0x6064].raw
            ax.rx = (sw, counts)
            ax.rx_t = now
            answered = ax.pending.popleft() if ax.pending else None
            tick = answered[0] if answered is not None else self._read_tick + 1
            toggle = self._toggle_of(sw)
            if toggle is None or toggle != ax.toggle:
                ax.sample = (counts, tick)
            elif ax.pending:
                # the toggle did not flip and a later SYNC is outstanding: the TPDO before this one
                # was lost (two flips), this one answers the next SYNC. Its sample is still taken
                # as stale (a frozen encoder looks the same): the reading keeps its old tick
                answered = ax.pending.popleft()
            if answered is not None and (answered[1], i) in self._lost_cycles:
                # the answer to a SYNC whose wait ended without it: late (a busy receive thread,
                # a stalled line), not lost; its cycle still counted towards TIMEOUT
                self._lost_cycles.remove((answered[1], i))
                self._late += 1
            ax.toggle = toggle
            if all(a.rx is not None for a in self._axes):
                self._cond.notify_all()

    def _on_emcy(self, i: int, err) -> None:
        with self._cond:
            self._axes[i].fault_code = err.code  # 0: the drive's "error reset" EMCY

    def _on_bad_frame(self, exc: Exception) -> None:
        """A frame the interface could not decode (notifier thread): a corrupt frame, counted
        against ``crc_budget`` (``_Network.check`` does not raise it again)."""
        with self._cond:
            self._stats.errors += 1
            self._crc_this_cycle += 1
        log.debug("CAN frame the interface could not decode: %s", exc)

    def _on_error_frame(self, msg: can.Message) -> None:
        with self._cond:
            self._stats.errors += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self._bus_state_frames = can.BusState.ERROR
            elif (
                msg.arbitration_id & CAN_ERR_CRTL
                and len(msg.data) > 1
                and msg.data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)
            ):
                if self._bus_state_frames is can.BusState.ACTIVE:
                    self._bus_state_frames = can.BusState.PASSIVE
            if msg.arbitration_id & CAN_ERR_PROT:
                self._crc_this_cycle += 1

    # --- the cycle ----------------------------------------------------------------------
    def read(self, tick: int) -> Feedback:
        self._read_tick = tick
        axes = []
        with self._cond:
            for ax in self._axes:
                state = decode_statusword(ax.statusword)
                axes.append(
                    AxisReading(
                        counts=ax.counts,
                        position_rad=ax.scale.to_rad(ax.counts),
                        sample_tick=ax.sample_tick,
                        enabled=state is DriveState.OPERATION_ENABLED,
                        fault=bool(ax.statusword & SW_FAULT),
                        fault_code=ax.fault_code,
                        fault_detail=f"EMCY {ax.fault_code:#06x}" if ax.fault_code else "",
                    )
                )
        return Feedback(
            tick=tick, axes=tuple(axes), link_fault=self._fault, link_fault_detail=self._fault_detail
        )

    def write(self, commands: list[float], enable: bool, quick_stop: bool) -> None:
        """Torques (N m) on a CST link; position setpoints (motor rad) on a CSP link, where an
        axis not in Operation Enabled is sent its own position (enabling starts from rest)."""
        stop = quick_stop or bool(self._fault)
        for ax, cmd in zip(self._axes, commands, strict=True):
            state = decode_statusword(ax.statusword)
            value = ax.counts if self.csp else 0
            if self._reset_pending and state is DriveState.FAULT:
                cw = CW_FAULT_RESET  # rising edge: in FAULT the previous word had bit 7 low
            elif stop:
                cw = CW_QUICK_STOP if state is DriveState.OPERATION_ENABLED else CW_DISABLE_VOLTAGE
            elif not enable:
                cw = (
                    CW_DISABLE_VOLTAGE
                    if state in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT)
                    else CW_SHUTDOWN
                )
            else:
                cw = {
                    DriveState.READY_TO_SWITCH_ON: CW_SWITCH_ON,
                    DriveState.SWITCHED_ON: CW_ENABLE_OPERATION,
                    DriveState.OPERATION_ENABLED: CW_ENABLE_OPERATION,
                    DriveState.SWITCH_ON_DISABLED: CW_SHUTDOWN,
                }.get(state, CW_DISABLE_VOLTAGE)
                if state is DriveState.OPERATION_ENABLED:
                    value = self._position_counts(ax, cmd) if self.csp else self._torque_units(ax, cmd)
            self._send_rpdo(ax, cw, value)
        self._reset_pending = False

    @staticmethod
    def _torque_units(ax: _Axis, torque_nm: float) -> int:
        """N m -> 0x6071 units (per mille of the rated torque 0x6076), clamped to INTEGER16."""
        if not math.isfinite(torque_nm):
            return 0
        units = round(torque_nm * ax.scale.torque_units_per_nm)
        return max(-32768, min(32767, units))

    @staticmethod
    def _position_counts(ax: _Axis, position_rad: float) -> int:
        """Motor rad -> 0x607A counts, clamped to INTEGER32 (a non-finite command: hold)."""
        if not math.isfinite(position_rad):
            return ax.counts
        return max(-(2**31), min(2**31 - 1, round(position_rad * ax.scale.counts_per_rad)))

    def _send_rpdo(self, ax: _Axis, cw: int, value: int) -> None:
        """RPDO1: the controlword and the target torque (CST) or target position (CSP)."""
        pmap = ax.node.rpdo[1]
        pmap[0x6040].raw = cw
        pmap[0x607A if self.csp else 0x6071].raw = value
        ax.prev_cw = cw
        try:
            pmap.transmit()
            self._stats.frames_sent += 1
        except can.CanError as exc:
            self._latch(LinkFault.BUS_OFF, f"RPDO to drive {ax.name} not sent: {exc}")

    def sync(self) -> None:
        with self._cond:
            for ax in self._axes:
                ax.rx = None
            self._crc_this_cycle = 0
        self._cycle += 1
        with self._cond:  # before the SYNC goes out: its answer may come at once
            for ax in self._axes:
                ax.pending.append((self._read_tick + 1, self._cycle))  # the tick the next read serves
        t0 = time.perf_counter()
        try:
            self._net().sync.transmit()
            self._stats.frames_sent += 1
        except can.CanError as exc:
            self._latch(LinkFault.BUS_OFF, f"SYNC not sent: {exc}")
        deadline = t0 + self.rx_timeout_s
        with self._cond:
            # until every drive has answered this SYNC (none left unanswered), not just sent a
            # TPDO: after a backlog (a receive thread kept from the interpreter, a stalled line)
            # the first TPDOs are the older SYNCs' answers, and the one of this SYNC is often a
            # moment behind them; the wait then reads the freshest sample, and ``behind_in_row``
            # counts only what is still unanswered at the deadline (an even run of lost TPDOs, a
            # drive over a cycle late), not a backlog drained within the wait
            while not all(ax.rx is not None and not ax.pending for ax in self._axes):
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    break
                self._cond.wait(remaining)
            received = [(ax.rx, ax.rx_t) for ax in self._axes]
            unanswered = [len(ax.pending) for ax in self._axes]
            crc = self._crc_this_cycle
            bus_frames = self._bus_state_frames
        self._evaluate(received, crc, bus_frames, t0, unanswered)
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._send_host_heartbeat(now)

    def _evaluate(
        self, received, crc: int, bus_frames: can.BusState, t0: float, unanswered: list[int]
    ) -> None:
        cfg = self.cfg
        cycle = self._cycle
        last_rx = t0
        for ax, (rx, _), left in zip(self._axes, received, unanswered, strict=True):
            # answered in its wait, with a SYNC still unanswered: each TPDO answers the oldest, so
            # one was lost (an even run does not flip the toggle) or the drive is a cycle late
            ax.behind_in_row = ax.behind_in_row + 1 if rx is not None and left else 0
        for i, (ax, (rx, rx_t)) in enumerate(zip(self._axes, received, strict=True)):
            with self._cond:
                if ax.sample is not None:  # with the tick of the SYNC it answers (``_on_tpdo``)
                    ax.counts, ax.sample_tick = ax.sample
                    ax.sample = None
                if rx is not None:
                    ax.statusword = rx[0]
                elif any(c == cycle for _, c in ax.pending):
                    # lost until its answer comes: a late TPDO takes it back (``_on_tpdo``), so
                    # ``lost_budget`` counts the TPDOs that never came and the SYNCs still waiting
                    self._lost_cycles.append((cycle, i))
                else:  # answered between the wait's end and here: late
                    self._late += 1
            if rx is None:
                ax.missed_in_row += 1
                self._stats.errors += 1
                continue
            last_rx = max(last_rx, rx_t)
            self._stats.frames_received += 1
            if ax.missed_in_row:
                self._stats.retries += 1  # recovered on the next SYNC
            ax.missed_in_row = 0
        if all(rx is not None for rx, _ in received):
            self._stats.worst_round_trip_s = max(self._stats.worst_round_trip_s, last_rx - t0)
        for _ in range(crc):
            self._crc_cycles.append(cycle)
        self._stats.retries += crc  # a CRC error makes the transmitter repeat the frame
        window = cycle - cfg.budget_window_cycles
        with self._cond:
            while self._lost_cycles and self._lost_cycles[0][0] <= window:
                self._lost_cycles.popleft()
        while self._crc_cycles and self._crc_cycles[0] <= window:
            self._crc_cycles.popleft()
        # Causes in order of specificity: the first one latched is the one reported.
        state = bus_frames
        if self.bus_state_hook is not None:
            hooked = self.bus_state_hook()
            if hooked is not can.BusState.ACTIVE:
                state = hooked
        else:
            try:
                polled = self._net().bus.state  # type: ignore[union-attr]
            except (NotImplementedError, AttributeError, can.CanError):
                polled = can.BusState.ACTIVE
            if polled is not can.BusState.ACTIVE:
                state = polled
        if state is can.BusState.ERROR:
            self._latch(LinkFault.BUS_OFF, f"CAN bus-off at cycle {cycle}")
        elif state is can.BusState.PASSIVE:
            self._latch(LinkFault.ERROR_PASSIVE, f"CAN controller error-passive at cycle {cycle}")
        if len(self._crc_cycles) > cfg.crc_budget:
            self._latch(
                LinkFault.CRC,
                f"{len(self._crc_cycles)} corrupt frames in "
                f"{cfg.budget_window_cycles} cycles (budget {cfg.crc_budget}) "
                f"at cycle {cycle}",
            )
        for ax in self._axes:
            if ax.missed_in_row >= cfg.timeout_cycles:
                self._latch(
                    LinkFault.TIMEOUT,
                    f"no TPDO from drive {ax.name} (node "
                    f"{ax.node.id}) for {ax.missed_in_row} cycles at cycle {cycle}",
                )
        if len(self._lost_cycles) > cfg.lost_budget:
            self._latch(
                LinkFault.LOST_FRAMES,
                f"{len(self._lost_cycles)} TPDOs lost in "
                f"{cfg.budget_window_cycles} cycles (budget {cfg.lost_budget}) "
                f"at cycle {cycle}",
            )
        for ax, left in zip(self._axes, unanswered, strict=True):
            if ax.behind_in_row > cfg.unanswered_cycles:
                self._latch(
                    LinkFault.LOST_FRAMES,
                    f"drive {ax.name} (node {ax.node.id}) answered {ax.behind_in_row} cycles in a row "
                    f"with {left} earlier SYNC(s) unanswered (budget {cfg.unanswered_cycles}) at cycle "
                    f"{cycle}: TPDOs lost unseen by the toggle bit (an even run), or answers over a "
                    "cycle late",
                )
        now = time.time()
        for ax in self._axes:
            ts = ax.node.nmt.timestamp
            if ts is not None and (now - ts) * 1e3 > cfg.heartbeat_timeout_ms:
                self._latch(
                    LinkFault.HEARTBEAT,
                    f"no heartbeat from drive {ax.name} for "
                    f"{(now - ts) * 1e3:.0f} ms (timeout {cfg.heartbeat_timeout_ms} ms) "
                    f"at cycle {cycle}",
                )

    def _toggle_of(self, sw: int) -> int | None:
        bit = self.cfg.sample_toggle_bit
        return None if bit is None else (sw >> bit) & 1

    def _latch(self, fault: LinkFault, detail: str) -> None:
        if not self._fault:
            self._fault_detail = f"{fault.name}: {detail}"
            log.warning("CAN link fault latched: %s", self._fault_detail)
        self._fault |= fault

    def _send_host_heartbeat(self, now: float) -> None:
        self._next_heartbeat = now + self.cfg.heartbeat_period_ms / 1e3
        try:
            self._net().send_message(0x700 + HOST_NODE_ID, bytes([0x05]))  # operational
            self._stats.frames_sent += 1
        except can.CanError as exc:
            self._latch(LinkFault.BUS_OFF, f"heartbeat not sent: {exc}")

    # --- explicit reset -----------------------------------------------------------------
    def reset(self) -> None:
        """Clear the link's latched faults and send the drives a fault reset (bit 7 edge) on
        the next writes.  The only way a fault reset reaches a drive."""
        with self._cond:
            self._fault = LinkFault.NONE
            self._fault_detail = ""
            self._lost_cycles.clear()
            self._crc_cycles.clear()
            self._bus_state_frames = can.BusState.ACTIVE
            for ax in self._axes:
                ax.missed_in_row = ax.behind_in_row = 0
                ax.pending.clear()  # SYNCs a silent drive never answered: not waited for again
        self._reset_pending = True

    # --- introspection ------------------------------------------------------------------
    def drive_states(self) -> tuple[DriveState, ...]:
        with self._cond:
            return tuple(decode_statusword(ax.statusword) for ax in self._axes)

    @property
    def rated_torque_nm(self) -> tuple[float, ...]:
        return tuple(ax.rated_torque_nm for ax in self._axes)

    def stats(self) -> LinkStats:
        s = self._stats
        lost = sum(1 for _ in self._lost_cycles)
        s.extra = {"receive_fifo": self.rx_fifo} if self.rx_fifo else {}
        s.extra |= {
            "cycles": self._cycle,
            "tpdo_lost_in_window": lost,
            "tpdo_late": self._late,
            "crc_in_window": len(self._crc_cycles),
            "bus_budget_hz": round(self.max_rate_hz(), 1),
            "cycle_ms": round(self.cfg.period_s * 1e3, 3),
            "mode": self.cfg.mode,
        }
        return s
