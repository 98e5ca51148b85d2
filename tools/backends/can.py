"""Wiring for the CAN backend: emulated drives on a private virtual channel, or real hardware.

``open_can_emulated`` builds Plant + EmulatedDrive + CanDriveEmulator + CanOpenLink on a fresh
``virtual`` channel and returns the opened link, a probe of the emulated plant and a close
function.  ``open_can_real`` builds the link for a python-can channel (socketcan ``can0``, ...).
Bus traffic can be recorded (``log_path``: python-can's ``can.Logger``, .asc or .blf) and a
recording decoded back into per-cycle torque and position (``read_can_log``, ``decode_cycles``).
"""

from __future__ import annotations

import dataclasses
import json
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import canopen
import numpy as np
from canopen import objectdictionary as odict

from controller.config import ControllerConfig
from hal.can.emulator import CanDriveEmulator
from hal.can.link import MODES, SYNC_COB_ID, CanLinkConfig, CanOpenLink, cia402_dictionary
from hal.emulated_drive import EmulatedDrive
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import RobotParams
from tools.backends.servo import DrivePositionPid, supervision_config
from tools.errors import UserError

#: In lock-step nothing is late, only slow: wait this long for a TPDO before counting it lost
#: (a scheduler hiccup on a loaded CI machine, measured up to ~60 ms, must not look like a
#: lost frame).  Heartbeats are wall-clock too: period and consumer time are widened to match.
LOCKSTEP_RX_TIMEOUT_S = 0.25
LOCKSTEP_HEARTBEAT_PERIOD_MS = 50
LOCKSTEP_HEARTBEAT_TIMEOUT_MS = 500
#: The emulated drives' servo period in cyclic synchronous position: their plant's step, and the
#: sample their PID gains are per (the controller's 1 ms, ``tools.runners.standard.PERIOD_S``).
SERVO_PERIOD_S = 1e-3
#: Cycles between the host's position setpoint on a CSP link and the position it reads back for
#: it, on the wall clock: the setpoint and its SYNC travel to the drive (through a USB-CAN
#: adapter's serial line, a cycle at the line's p99.9), the drive interpolates it over the cycle
#: after the SYNC and answers at the end of it, the answer travels back, and the host reads it at
#: its next tick -- as ``tools.backends.modbus.TRANSPORT_LAG_CYCLES`` for a streamed Modbus
#: setpoint.  With 2 the 10 ms soak over the SLCAN pty faulted FOLLOWING_ERROR at 4.8 s with its
#: oldest sample 4 cycles old (docs/can.md, "Across processes").
CSP_LAG_CYCLES = 4

Probe = Callable[[], tuple[float, float, float]]


def link_config(cfg: ControllerConfig, channel: str, interface: str, **overrides) -> CanLinkConfig:
    """The CAN link configuration for the controller configuration ``cfg``."""
    return CanLinkConfig(
        channel=channel,
        interface=interface,
        period_s=cfg.period_s,
        counts_per_rad=tuple(a.counts_per_rad for a in cfg.axes),
        **overrides,
    )


@dataclass
class CanEmulatedSession:
    """Everything an emulated CAN run holds (tests reach the emulator's fault hooks here)."""

    link: CanOpenLink
    emulator: CanDriveEmulator
    plant: Plant
    channel: str

    def probe(self) -> tuple[float, float, float]:
        with self.emulator.lock:
            return self.plant.observe()

    def close(self) -> None:
        try:
            self.link.close()
        finally:
            self.emulator.stop()


def start_can_emulated(
    robot: RobotParams,
    cfg: ControllerConfig,
    preset_start: tuple[float, float],
    seed: int = 0,
    log_path: str | None = None,
    sample_at_sync: bool = False,
    **link_overrides,
) -> CanEmulatedSession:
    """Emulated drives and an opened CAN link on a fresh virtual channel.  ``mode="csp"`` (a link
    override): cyclic synchronous position at the cycle ``cfg.period_s``, the drives' own loop
    (``DrivePositionPid``) on a 1 ms plant, ``cfg.period_s / 1 ms`` plant periods per SYNC."""
    csp = link_overrides.get("mode") == "csp"
    plant = Plant(robot, dt=SERVO_PERIOD_S if csp else cfg.period_s, seed=seed)
    plant.set_motor_positions(*preset_start)
    drive = EmulatedDrive(plant)
    # The name must not end in a digit: python-can's BLF writer takes a channel name's trailing
    # digits as the channel number (can.util.channel2int) and packs number + 1 as an unsigned
    # short, so "scara-can-<hex>" ending in e.g. "123456" broke every .blf recording of that run.
    channel = f"scara-{uuid.uuid4().hex[:12]}-can"
    emulator = CanDriveEmulator(
        drive, channel, sample_at_sync=sample_at_sync, position_loop=DrivePositionPid(cfg)
    ).start()
    link_overrides.setdefault("rx_timeout_s", LOCKSTEP_RX_TIMEOUT_S)
    link_overrides.setdefault("heartbeat_period_ms", LOCKSTEP_HEARTBEAT_PERIOD_MS)
    link_overrides.setdefault("heartbeat_timeout_ms", LOCKSTEP_HEARTBEAT_TIMEOUT_MS)
    link = CanOpenLink(
        link_config(cfg, channel, "virtual", log_path=log_path, **link_overrides),
        bus_state_hook=lambda: emulator.bus_state,
    )
    try:
        link.open()
    except Exception:
        emulator.stop()
        raise
    return CanEmulatedSession(link=link, emulator=emulator, plant=plant, channel=channel)


def open_can_emulated(
    robot: RobotParams, cfg: ControllerConfig, preset_start: tuple[float, float], seed: int = 0, **options
) -> tuple[CanOpenLink, Probe, Callable[[], None]]:
    """(link, probe, close): the opened link, (theta2, theta_ee, laser_mm) of the emulated
    plant after each sync, and the function that closes link and emulator."""
    s = start_can_emulated(robot, cfg, preset_start, seed, **options)
    return s.link, s.probe, s.close


def csp_config(cfg: ControllerConfig, period_s: float, timeout_cycles: int = 3) -> ControllerConfig:
    """The controller configuration for a CSP link at the cycle ``period_s`` on the wall clock:
    the host streams setpoints at that cycle and supervises (``supervision_config``).  The
    encoder-staleness bound is at least 2 cycles past the link's own TPDO timeout
    (``timeout_cycles``), so that a drive that falls silent is named by the link's rule
    (TIMEOUT) and one silence the link is set to tolerate does not stop the arm."""
    out = supervision_config(dataclasses.replace(cfg, period_s=period_s), CSP_LAG_CYCLES)
    return dataclasses.replace(out, stale_limit_ticks=max(out.stale_limit_ticks, timeout_cycles + 2))


def lockstep_reference_can(
    robot: RobotParams, preset: str, stop_counts: int, period_s: float, record_s: float = 1.6
) -> tuple[dict[str, np.ndarray], tuple[int, int]]:
    """The lock-step run a CSP deployment at the cycle ``period_s`` is compared with: the same
    emulated drives in this process, stepped by the host's SYNCs (``start_can_emulated``), the
    standard move to ``stop_counts``, the encoder latched at SYNC as ``scara emulate can``
    does, the arm recorded every plant period as ``scara emulate --trace`` records it
    (``ArmTrace``).  Returns (the trace's columns, the target counts):
    ``tools.backends.trace.move_residual`` of them is the reference residual.  On this path the
    wall clock cannot change the motion: the plant advances one cycle per SYNC."""
    from tools.backends.trace import ArmTrace, warm_up_travel
    from tools.runners.lockstep import run_move_on_link
    from tools.runners.standard import controller_config, standard_targets

    cfg = csp_config(controller_config(robot, preset), period_s)
    start, target = standard_targets(robot, stop_counts)
    # the encoder latched at SYNC as ``scara emulate can`` does; nothing is late in lock-step,
    # only slow (a loaded machine): the TPDO wait of the Modbus lock-step references, 1 s
    s = start_can_emulated(robot, cfg, start, mode="csp", sample_at_sync=True, rx_timeout_s=1.0)
    try:
        warm_up_travel(s.plant, cfg)  # every discretization of the standard moves, as the emulator's
        s.plant.set_laser_reference(*target)  # the fixture at the destination, as the emulator's
        trace = ArmTrace(s.plant)
        drive, plain_step = s.emulator.drive, s.emulator.drive.step

        def step(n: int = 1) -> None:
            for _ in range(n):
                plain_step(1)
                trace.record(s.emulator.command_counts(), drive.enabled)

        drive.step = step  # type: ignore[method-assign]
        rec = run_move_on_link(s.link, cfg, target, record_s)
    finally:
        s.close()
    if rec.faults:
        raise RuntimeError(f"the lock-step CSP reference faulted: {rec.faults}")
    counts = tuple(round(x * a.counts_per_rad) for x, a in zip(target, cfg.axes, strict=True))
    return trace.columns(), (counts[0], counts[1])


def _node_ids(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(x, 0) for x in text.split(","))
    except ValueError:
        ids = ()
    if len(ids) != 2 or not all(1 <= i <= 127 for i in ids) or ids[0] == ids[1]:
        raise ValueError(f"two different node ids in 1..127 (T,R), got {text!r}")
    return ids


def parse_node_ids(text: str, option: str) -> tuple[int, int]:
    """``T,R`` node ids for a command line option; a UserError naming it otherwise."""
    try:
        t, r = _node_ids(text)
    except ValueError as exc:
        raise UserError(f"{option}: {exc}") from None
    return t, r


def _bus_value(text: str) -> object:
    """A ``bus.KEY=VALUE`` value: a JSON literal (numbers, true/false, null, strings in quotes),
    else the text itself (a channel name, a file path)."""
    try:
        return json.loads(text)
    except ValueError:
        return text


#: Options of a CAN ``--backend`` spec (``?key=value&...``): name -> (CanLinkConfig field, parser).
#: ``bus.KEY=VALUE`` goes to python-can's ``can.Bus`` as KEY (``bus_kwargs``).
CAN_SPEC_OPTIONS: dict[str, tuple[str, Callable[[str], object]]] = {
    "bitrate": ("bitrate", int),
    "node_ids": ("node_ids", _node_ids),
    "eds": ("eds", lambda v: tuple(filter(None, v.split(",")))),
    "rx_timeout_ms": ("rx_timeout_s", lambda v: float(v) / 1e3),
    "timeout_cycles": ("timeout_cycles", int),
    "lost_budget": ("lost_budget", int),
    "unanswered_cycles": ("unanswered_cycles", int),
    "heartbeat_ms": ("heartbeat_period_ms", int),
    "heartbeat_timeout_ms": ("heartbeat_timeout_ms", int),
    "mode": ("mode", lambda v: v if v in MODES else _bad_mode(v)),
    "cycle_ms": ("period_s", lambda v: _positive(float(v)) / 1e3),
}


def _bad_mode(v: str) -> str:
    raise ValueError(f"mode {v!r}: use {' or '.join(MODES)}")


def _positive(x: float) -> float:
    if not x > 0:
        raise ValueError(f"{x:g} is not > 0")
    return x


def can_spec_options(spec: str, interface: str, query: str) -> dict[str, Any]:
    """The ``?key=value`` options of ``can:CHANNEL@INTERFACE?...`` as CanLinkConfig fields (a key
    given twice is refused: the spec and a flag saying two things)."""
    out: dict[str, Any] = {}
    bus: dict[str, object] = {}
    for item in filter(None, query.split("&")):
        key, eq, value = item.partition("=")
        if eq and key.startswith("bus.") and len(key) > 4:
            if key[4:] in bus:
                raise UserError(f"option {key!r} given twice in {spec!r}")
            bus[key[4:]] = _bus_value(value)
            continue
        if not eq or key not in CAN_SPEC_OPTIONS:
            raise UserError(
                f"bad option {item!r} in {spec!r}: use {', '.join(CAN_SPEC_OPTIONS)} or bus.KEY "
                "(an argument of python-can's can.Bus) as key=value"
            )
        name, conv = CAN_SPEC_OPTIONS[key]
        if name in out:
            raise UserError(f"option {key!r} given twice in {spec!r}")
        try:
            out[name] = conv(value)
        except ValueError as exc:
            raise UserError(f"bad value in {item!r} of {spec!r}: {exc}") from None
    if "bitrate" in bus:
        raise UserError(f"give the bit rate as bitrate= (the link budget is computed from it), in {spec!r}")
    if "period_s" in out and out.get("mode") != "csp":
        raise UserError(
            f"cycle_ms is for mode=csp (the drives close the loop), in {spec!r}: a CST link runs at the "
            "controller's loop period (loop.period_s in the configuration; its gains are per sample)"
        )
    if bus:
        out["bus_kwargs"] = bus
    return out


def python_can_config(channel: str, interface: str) -> tuple[str, str, int | None]:
    """(channel, interface, bitrate) with what the spec leaves out taken from python-can's own
    configuration (its config file, ``~/.canrc`` or ``can.ini``, and the ``CAN_INTERFACE``,
    ``CAN_CHANNEL``, ``CAN_BITRATE`` environment variables); the interface defaults to socketcan."""
    try:
        found: dict[str, Any] = dict(can.util.load_config())
    except can.CanInterfaceNotImplementedError:  # nothing configured
        found = {}
    channel = channel or str(found.get("channel") or "")
    if not channel:
        raise UserError(
            "backend can: give a channel, as in can:can0 or can:vcan0@socketcan, or configure "
            "python-can (~/.canrc, or CAN_INTERFACE and CAN_CHANNEL in the environment)"
        )
    bitrate = found.get("bitrate")
    return channel, interface or str(found.get("interface") or "socketcan"), int(bitrate) if bitrate else None


def open_can_real(
    channel: str, interface: str, cfg: ControllerConfig, network: canopen.Network | None = None, **options
) -> CanOpenLink:
    """The link to real CiA 402 drives (node ids 1 = T, 2 = R unless ``node_ids=``), not yet
    opened: use ``with link:`` or ``link.open()``.  ``options`` are CanLinkConfig fields (bitrate,
    node_ids, eds, bus_kwargs, log_path, ...); ``network``: a cell's connected canopen.Network
    to join instead of opening a bus."""
    return CanOpenLink(link_config(cfg, channel, interface, **options), network=network)


# --- recordings -----------------------------------------------------------------------------


def read_can_log(path: str) -> list[tuple[float, int, bytes]]:
    """A python-can recording (.asc, .blf, ...) as (timestamp s, arbitration id, data)."""
    return [
        (float(m.timestamp), int(m.arbitration_id), bytes(m.data))
        for m in can.LogReader(path)
        if not m.is_error_frame and not m.is_remote_frame
    ]


@dataclass(frozen=True)
class CanCycles:
    """A recording decoded per SYNC cycle (one row per SYNC; NaN where a frame was missing)."""

    t_s: np.ndarray  # SYNC time, s from the first SYNC
    controlword: np.ndarray  # (n, 2)
    torque_permille: np.ndarray  # (n, 2): 0x6071 sent before this SYNC
    statusword: np.ndarray  # (n, 2)
    position_counts: np.ndarray  # (n, 2): 0x6064 answered to this SYNC

    def torque_nm(self, rated_torque_nm: tuple[float, float]) -> np.ndarray:
        return self.torque_permille * np.asarray(rated_torque_nm) / 1000.0


#: numpy's little-endian dtype of a CANopen data type in a PDO
_PDO_DTYPES = {
    odict.UNSIGNED8: "<u1",
    odict.UNSIGNED16: "<u2",
    odict.UNSIGNED32: "<u4",
    odict.INTEGER8: "<i1",
    odict.INTEGER16: "<i2",
    odict.INTEGER32: "<i4",
}


@dataclass(frozen=True)
class PdoLayout:
    """Where a PDO is and what it carries: COB-ID, length, and per object (index) its byte offset
    and numpy dtype; read from a dictionary's PDO communication and mapping records."""

    cob_id: int
    length: int
    fields: dict[int, tuple[int, str]]

    def decode(self, data: bytes, index: int) -> float:
        offset, dtype = self.fields[index]
        return float(np.frombuffer(data[offset : offset + np.dtype(dtype).itemsize], dtype)[0])


def pdo_layout(od: odict.ObjectDictionary, com_index: int, map_index: int) -> PdoLayout:
    """The layout of the PDO whose records are ``com_index`` (COB-ID at sub 1) and ``map_index``
    (sub 0 the count, subs 1.. ``index << 16 | sub << 8 | bits``)."""
    com, mapping = od[com_index], od[map_index]
    fields: dict[int, tuple[int, str]] = {}
    offset = 0
    for sub in range(1, int(mapping[0].default) + 1):
        entry = int(mapping[sub].default)
        index, bits = entry >> 16, entry & 0xFF
        fields[index] = (offset, _PDO_DTYPES[od[index].data_type])
        offset += bits // 8
    return PdoLayout(int(com[1].default) & 0x7FF, offset, fields)


def link_pdo_layouts(node_id: int) -> tuple[PdoLayout, PdoLayout]:
    """(RPDO1, TPDO1) of a drive as the link maps them at open: the defaults of
    ``hal.can.link.cia402_dictionary``, the mapping ``CanOpenLink._configure`` writes."""
    od = cia402_dictionary(node_id)
    return pdo_layout(od, 0x1400, 0x1600), pdo_layout(od, 0x1800, 0x1A00)


def decode_cycles(records: list[tuple[float, int, bytes]], node_ids: tuple[int, int] = (1, 2)) -> CanCycles:
    """Group frames into cycles: the RPDOs sent before a SYNC and the TPDOs answering it, decoded
    by the PDO mapping of each node's dictionary (``link_pdo_layouts``)."""
    layouts = [link_pdo_layouts(nid) for nid in node_ids]
    rows = []
    pending_rpdo = [(np.nan, np.nan), (np.nan, np.nan)]
    current = None
    for t, cob, data in records:
        if cob == SYNC_COB_ID:
            current = {"t": t, "rpdo": pending_rpdo, "tpdo": [(np.nan, np.nan)] * 2}
            rows.append(current)
            pending_rpdo = [(np.nan, np.nan), (np.nan, np.nan)]
            continue
        for i, (rx, tx) in enumerate(layouts):
            if cob == rx.cob_id and len(data) == rx.length:
                pending_rpdo[i] = (rx.decode(data, 0x6040), rx.decode(data, 0x6071))
            elif cob == tx.cob_id and len(data) == tx.length and current is not None:
                current["tpdo"][i] = (tx.decode(data, 0x6041), tx.decode(data, 0x6064))
    n = len(rows)
    t0 = rows[0]["t"] if rows else 0.0
    arr = {k: np.full((n, 2), np.nan) for k in ("cw", "tq", "sw", "pos")}
    for j, r in enumerate(rows):
        for i in range(2):
            arr["cw"][j, i], arr["tq"][j, i] = r["rpdo"][i]
            arr["sw"][j, i], arr["pos"][j, i] = r["tpdo"][i]
    return CanCycles(
        t_s=np.array([r["t"] - t0 for r in rows]),
        controlword=arr["cw"],
        torque_permille=arr["tq"],
        statusword=arr["sw"],
        position_counts=arr["pos"],
    )
