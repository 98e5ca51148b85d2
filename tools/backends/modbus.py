"""Wiring for the Modbus backends: emulated drives for tests and ``scara run``, real drives by spec.

The host streams position setpoints at the link's cycle (``LINK_PERIOD_S``) and the drive closes
the position loop at 1 kHz with the project's PID (``controller.pid.pid_step``) and the axis
gains of the controller configuration: the same servo-card loop the simulator runs on the host.
Only here do the controller, the HAL and the simulator meet.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from controller.config import ControllerConfig
from controller.loop import Request, plan_move
from controller.shaping import ShapedMove
from controller.trajectory import AxisLimits
from hal.emulated_drive import EmulatedDrive
from hal.interface import AxisScale
from hal.modbus.emulator import ModbusDriveEmulator
from hal.modbus.link import DRIVE_PERIOD_S, ModbusLink, ModbusLinkConfig
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import RobotParams, get_robot
from tools.backends.registry import Session
from tools.backends.servo import DrivePositionPid, supervision_config
from tools.backends.trace import (
    ArmTrace,
    ask_for_fifo,
    freeze_heap,
    ignore_stop_signals,
    install_signals,
    save_trace_atomic,
    set_up_emulated_arm,
    warm_up_travel,
)
from tools.errors import UserError
from tools.runners.lockstep import MoveRecord, run_move_on_link
from tools.runners.standard import (
    STANDARD_MOVE,
    controller_config,
    standard_targets,
)

#: Link cycle of each emulated backend: the budget allows 1.0 ms (TCP) and 9.27 ms (RTU, fc23 at
#: 115200 baud 8E1); docs/modbus.md has the sums and the measured transaction rates.
LINK_PERIOD_S = {"tcp": 0.005, "rtu": 0.010}
EMULATED_BAUD = 115200
#: 8N2: 11 bits a character like the Modbus default 8E1 (Modbus over Serial Line V1.02 sec.
#: 2.5.1: no parity needs two stop bits).  Linux ptys refuse pyserial's re-configuration with
#: parity on (EINVAL), so the emulated line runs without it.
EMULATED_PARITY, EMULATED_STOPBITS = "N", 2
#: Wall-clock limits of a lock-step emulated link.  Simulated time does not pass between
#: cycles, but the emulator's plant takes up to tens of ms of wall time for one cycle (each new
#: arm angle costs a matrix exponential) and a loaded machine stalls threads for hundreds of
#: ms, far beyond a real drive's 1 ms; so the per-attempt timeout and the watchdog are loose
#: here.  A real drive gets the ``ModbusLinkConfig`` defaults (30 ms, 200 ms).
EMULATED_LINK_OPTIONS: dict[str, Any] = {
    "timeout_s": 1.0,
    "watchdog_timeout_ms": 5000,
}


class _DriveMove:
    """A profile move as the drive runs it: the controller's shaped moves, in counts."""

    def __init__(self, moves: list[ShapedMove], cprs: list[float]) -> None:
        self.moves, self.cprs = moves, cprs
        self.ticks = max(m.ticks for m in moves)

    def sample(self, k: int) -> list[float]:
        return [m.sample(k)[0] * c for m, c in zip(self.moves, self.cprs, strict=True)]


class DriveProfileGenerator:
    """The drive's profile-position trajectory generator: ``controller.loop.plan_move`` at the
    drive's 1 ms servo period, with the limits the host sent (counts/s, /s^2, /s^3) and the
    configuration's shaper: the move the simulator's controller commands in lock-step, generated
    in the drive instead of streamed to it."""

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = dataclasses.replace(cfg, period_s=DRIVE_PERIOD_S)
        self.cprs = [a.counts_per_rad for a in cfg.axes]

    def __call__(
        self, start: list[float], target: list[float], limits: list[tuple[float, float, float]]
    ) -> _DriveMove:
        c = self.cprs
        lims = [AxisLimits(v / k, a / k, j / k) for (v, a, j), k in zip(limits, c, strict=True)]
        moves = plan_move(
            self.cfg,
            [x / k for x, k in zip(start, c, strict=True)],
            tuple(x / k for x, k in zip(target, c, strict=True)),
            lims,
        )
        return _DriveMove(moves, c)


#: Cycles between the host's setpoint and the position it reads back for it, on the wall clock:
#: the drive starts a setpoint two cycles after it nominally arrives (its jitter buffer,
#: ``hal.modbus.emulator``) and interpolates it over the next cycle, and the position in the
#: answer is the one when the request arrived, read by the host at its next tick.
TRANSPORT_LAG_CYCLES = 4


def link_config(cfg: ControllerConfig, kind: str) -> ControllerConfig:
    """``cfg`` with the period of the Modbus cycle (the host streams setpoints at this rate)."""
    return dataclasses.replace(cfg, period_s=LINK_PERIOD_S[kind])


def deployment_config(cfg: ControllerConfig, kind: str) -> ControllerConfig:
    """``link_config`` for a drive on the wall clock (a real backend, or an emulator in another
    process; the lock-step emulators keep ``link_config``): ``supervision_config`` with the
    ``TRANSPORT_LAG_CYCLES`` of a streamed setpoint."""
    return supervision_config(link_config(cfg, kind), TRANSPORT_LAG_CYCLES)


def _scales(cfg: ControllerConfig) -> tuple[AxisScale, AxisScale]:
    return AxisScale(cfg.axes[0].counts_per_rad), AxisScale(cfg.axes[1].counts_per_rad)


class EmulatedProbe:
    """``probe()`` -> (theta2, theta_ee, laser_mm) of the emulated plant, for the runner; also
    holds the drive and emulator so that tests can inject faults."""

    def __init__(self, plant: Plant, drive: EmulatedDrive, emulator: ModbusDriveEmulator) -> None:
        self.plant, self.drive, self.emulator = plant, drive, emulator

    def __call__(self) -> tuple[float, float, float]:
        with self.drive.lock:
            return self.plant.observe()


def open_modbus_emulated(
    kind: str,
    robot: RobotParams,
    cfg: ControllerConfig,
    seed: int = 0,
    start: tuple[float, float] | None = None,
    lockstep: bool = True,
    **link_options,
) -> tuple[ModbusLink, EmulatedProbe, Callable[[], None]]:
    """An emulated drive on ``robot`` behind a Modbus ``kind`` ("tcp" or "rtu") link, open.

    ``cfg.period_s`` is the link cycle (see ``link_config``); ``start`` the motor angles the arm
    rests at (rad); ``profile=True`` (a link option) runs the drive in profile position.
    Returns (link, probe, close).
    """
    if kind not in ("tcp", "rtu"):
        raise ValueError(f"Modbus emulator kind must be 'tcp' or 'rtu', got {kind!r}")
    plant = Plant(robot, dt=DRIVE_PERIOD_S, seed=seed)
    if start is not None:
        plant.set_motor_positions(*start)
    drive = EmulatedDrive(plant, DrivePositionPid(cfg), DriveProfileGenerator(cfg))
    emulator = ModbusDriveEmulator(
        drive,
        kind,
        lockstep=lockstep,
        baudrate=EMULATED_BAUD,
        parity=EMULATED_PARITY,
        stopbits=EMULATED_STOPBITS,
        seed=seed,
    ).start()
    link_options = {**EMULATED_LINK_OPTIONS, "host_paced": lockstep, **link_options}
    if kind == "tcp":
        host, port = emulator.address.rsplit(":", 1)
        lcfg = ModbusLinkConfig("tcp", host=host, tcp_port=int(port), **link_options)
    else:
        lcfg = ModbusLinkConfig(
            "rtu",
            port=emulator.address,
            baudrate=EMULATED_BAUD,
            parity=EMULATED_PARITY,
            stopbits=EMULATED_STOPBITS,
            **link_options,
        )
    link = ModbusLink(lcfg, _scales(cfg), cfg.period_s)
    try:
        link.open()
    except BaseException:
        emulator.stop()
        raise

    def close() -> None:
        link.close()
        emulator.stop()

    return link, EmulatedProbe(plant, drive, emulator), close


#: Options of a Modbus ``--backend`` spec (``?key=value&...``): name -> (field, parser).
SPEC_OPTIONS: dict[str, tuple[str, Callable[[str], object]]] = {
    "baud": ("baudrate", int),
    "parity": ("parity", lambda v: v.upper()),
    "stopbits": ("stopbits", int),
    "id": ("device_id", int),
    "timeout_ms": ("timeout_s", lambda v: float(v) / 1e3),
    "retries": ("retries", int),
    "watchdog_ms": ("watchdog_timeout_ms", int),
    "mode": ("profile", lambda v: {"interpolated": False, "profile": True}[v]),
}
SPEC_HELP = (
    "modbus-rtu:PORT[?baud=115200&parity=N&stopbits=2] (the defaults: what `scara emulate "
    "modbus-rtu` serves) or modbus-tcp:HOST:PORT; options for both: id, timeout_ms, retries, "
    "watchdog_ms, mode=interpolated|profile (the drive generates the move: docs/modbus.md)"
)


def _spec_options(spec: str, query: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in filter(None, query.split("&")):
        key, eq, value = item.partition("=")
        if not eq or key not in SPEC_OPTIONS:
            raise UserError(f"bad option {item!r} in {spec!r}: use {', '.join(SPEC_OPTIONS)} as key=value")
        name, conv = SPEC_OPTIONS[key]
        if name in out:
            raise UserError(f"option {key!r} given twice in {spec!r}")
        try:
            out[name] = conv(value)
        except (ValueError, KeyError):
            raise UserError(f"bad value in {item!r} of {spec!r}") from None
    if out.get("parity", "N") not in ("N", "E", "O"):
        raise UserError(f"parity must be N, E or O in {spec!r}")
    if out.get("stopbits", 1) not in (1, 2):
        raise UserError(f"stopbits must be 1 or 2 in {spec!r}")
    return out


def parse_spec(spec: str) -> ModbusLinkConfig:
    """``modbus-rtu:PORT[?opts]`` or ``modbus-tcp:HOST:PORT[?opts]`` -> a link configuration.

    RTU serial settings default to the emulator's line (115200 baud 8N2, what ``scara emulate
    modbus-rtu`` prints); a drive on the Modbus default 8E1 needs ``?parity=E&stopbits=1``.
    """
    body, _, query = spec.partition("?")
    kind, _, rest = body.partition(":")
    opts = _spec_options(spec, query)
    if kind == "modbus-rtu" and rest:
        serial = {"baudrate": EMULATED_BAUD, "parity": EMULATED_PARITY, "stopbits": EMULATED_STOPBITS}
        return ModbusLinkConfig("rtu", port=rest, **{**serial, **opts})
    if kind == "modbus-tcp":
        host, _, port = rest.rpartition(":")
        if host and port.isdigit() and 0 < int(port) < 65536:
            return ModbusLinkConfig("tcp", host=host.strip("[]"), tcp_port=int(port), **opts)
    raise UserError(
        f"bad Modbus backend {spec!r}: use modbus-rtu:PORT (e.g. "
        f"modbus-rtu:/dev/ttyUSB0?baud=115200&parity=E&stopbits=1) or modbus-tcp:HOST:PORT (e.g. "
        f"modbus-tcp:192.168.0.10:502)"
    )


def open_modbus_real(spec: str, cfg: ControllerConfig, connect_s: float = 0.0) -> ModbusLink:
    """An open link to a real drive; ``cfg.period_s`` must be a cycle the link can carry.

    ``connect_s``: keep trying for this long (a drive, or an emulator, still coming up); a TCP
    round trip measured over the budget is measured again in that time (a busy moment of the
    drive's host), a budget the configuration cannot carry is refused at once.
    """
    lcfg = parse_spec(spec)
    deadline = time.monotonic() + connect_s
    while True:
        link = ModbusLink(lcfg, _scales(cfg), cfg.period_s)
        measured = False
        try:
            link.open()
            return link
        except ValueError as exc:
            link.close()
            measured = link.measured_round_trip_s is not None
            if not measured or time.monotonic() >= deadline:
                raise UserError(str(exc)) from None
        except ConnectionError as exc:
            link.close()
            if time.monotonic() >= deadline:
                raise UserError(str(exc)) from None
        time.sleep(0.2)


def lockstep_reference_mm(
    kind: str, robot: RobotParams, preset: str, stop_counts: int, profile: bool = False
) -> float:
    """The residual (mm p-p) of the lock-step run a deployment over ``kind`` ("tcp" or "rtu") is
    compared with: the same drive at the same link cycle, run over the in-process TCP lock-step
    emulator for both.  In lock-step the plant advances with the cycle counter, so the
    transport cannot change the motion -- except that over a pty on a loaded machine a retried
    RTU transaction did (0.532 mm with 8 timeouts against 0.297 mm without, 40 s against 1.2 s:
    docs/modbus.md, "Deployment"); the reference must not depend on the machine's load."""
    rec = simulate_move_modbus(
        "tcp", robot, preset, stop_counts, period_s=LINK_PERIOD_S[kind], profile=profile
    )
    return rec.residual().amplitude_mm


def simulate_move_modbus(
    kind: str,
    robot: RobotParams,
    preset: str,
    stop_counts: int,
    seed: int = 0,
    inject: Callable | None = None,
    period_s: float | None = None,
    profile: bool = False,
    stop_at_s: float | None = None,
    stop_request: Request = Request.QUICK_STOP,
) -> MoveRecord:
    """The standard move through an emulated Modbus drive: ``simulate_move``'s twin.

    The laser is an instrument of its own: it samples the arm every servo period (1 ms), as in
    ``simulate_move``, not at the link cycle, so the figures of the two compare.  Host signals
    (setpoint, encoder as read, torque) are held over their cycle.  ``completion_tick`` is the
    sample at which the drive's interpolated command reaches the final setpoint, one cycle
    after the host sent it; in profile position (``profile``) the sample at which the drive's
    own move reached its target.  ``inject(probe, link)``, if given, runs once before the move;
    ``period_s`` overrides the link cycle ``LINK_PERIOD_S[kind]``.  ``stop_at_s``: a stop
    (``stop_request``) that long after the move's start; the record's ``stop`` is the host's
    trace of it, in link cycles (``tools.runners.stops.stop_summary`` maps them onto the 1 ms
    samples).
    """
    cfg = link_config(controller_config(robot, preset), kind)
    if period_s is not None:
        cfg = dataclasses.replace(cfg, period_s=period_s)
    start, target = standard_targets(robot, stop_counts)
    link, probe, close = open_modbus_emulated(kind, robot, cfg, seed=seed, start=start, profile=profile)
    # a session by hand (open_backend would give the link its standard cycle, not ``period_s``)
    Session(f"modbus-{kind}-emu", link, cfg, None, close, probe.plant).aim_laser(target)
    plant = probe.plant
    trace: list[tuple[float, float, float]] = []
    probe.emulator.on_tick = lambda: trace.append(plant.observe())
    try:
        if inject is not None:
            inject(probe, link)
        rec = run_move_on_link(
            link, cfg, target, STANDARD_MOVE.record_s, stop_at_s=stop_at_s, stop_request=stop_request
        )
    finally:
        close()
    n = round(cfg.period_s / DRIVE_PERIOD_S)
    cycles = rec.laser_mm.size
    arm = np.asarray(trace[: cycles * n], dtype=float).reshape(-1, 3)
    size = arm.shape[0]
    # Cycle j (0-based) moves the plant from servo tick j n to (j + 1) n; the host's final
    # setpoint went out in cycle completion_tick - 1 and is reached at its end, sample j n - 1.
    completion = min(max(rec.completion_tick * n - 1, 0), size - 1)
    if profile and probe.emulator.profile_end_tick is not None:
        completion = min(probe.emulator.profile_end_tick, size - 1)
    held = [np.repeat(x, n)[:size] for x in (rec.cmd_counts, rec.enc_counts, rec.torque_cmd)]
    out = MoveRecord(
        period_s=DRIVE_PERIOD_S,
        completion_tick=completion,
        move_ticks=rec.move_ticks * n,
        t_s=(np.arange(size) + 1 - completion) * DRIVE_PERIOD_S,
        theta2=arm[:, 0],
        theta_ee=arm[:, 1],
        laser_mm=arm[:, 2],
        cmd_counts=held[0],
        enc_counts=held[1],
        torque_cmd=held[2],
        stop_counts=rec.stop_counts,
        phi_rad=robot.phi(target[1]),
        faults=rec.faults,
        stats=dict(rec.stats, cycle_ms=cfg.period_s * 1e3),
    )
    out.stop = rec.stop
    return out


def run_emulator(args) -> int:
    """``scara emulate modbus-tcp|modbus-rtu``: a free-running emulated drive until Ctrl-C.

    ``args``: ``.kind`` ("modbus-tcp" or "modbus-rtu"), ``.host``, ``.port`` (TCP; 0 = free
    port), ``.robot`` (a robot name); optional ``.preset`` (drive gains, default original),
    ``.duration`` (seconds, 0 = until Ctrl-C), ``.position`` (the arm rests at the start of the
    standard move to this stop, default 0) and ``.trace`` (an ``.npz`` of the arm, written at
    exit: ``tools.backends.trace``).  The plant runs on the wall clock at 1 kHz (its servo
    thread), whatever the host does.
    """
    kinds = {"modbus-tcp": "tcp", "modbus-rtu": "rtu"}
    if args.kind not in kinds:
        raise UserError(f"unknown Modbus emulator {args.kind!r} (use modbus-tcp or modbus-rtu)")
    kind = kinds[args.kind]
    host = getattr(args, "host", None) or "127.0.0.1"
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback:
        raise UserError(f"the emulated drive listens on the loopback interface only, not {host}")
    try:
        robot = get_robot(args.robot)
    except KeyError:
        raise UserError(f"unknown robot {args.robot!r}") from None
    cfg = controller_config(robot, getattr(args, "preset", None) or "original")
    plant = Plant(robot, dt=DRIVE_PERIOD_S)
    set_up_emulated_arm(plant, getattr(args, "position", None))
    warm_up_travel(plant, cfg)
    drive = EmulatedDrive(plant, DrivePositionPid(cfg), DriveProfileGenerator(cfg))
    trace_path = getattr(args, "trace", None)
    port = int(getattr(args, "port", 0) or 0)
    emulator = ModbusDriveEmulator(
        drive,
        kind,
        host=host,
        port=port,
        lockstep=False,
        baudrate=EMULATED_BAUD,
        parity=EMULATED_PARITY,
        stopbits=EMULATED_STOPBITS,
    )
    trace = ArmTrace(plant) if trace_path else None
    if trace is not None:
        emulator.on_tick = lambda: trace.record(
            tuple(drive.position_cmd_counts), drive.enabled, emulator.stream_slips
        )
    dump = threading.Event()
    install_signals(lambda on: emulator.inject(corrupt=-1) if on else emulator.clear_line_faults(), dump.set)
    ask_for_fifo(getattr(args, "fifo", None))
    freeze_heap()
    try:
        emulator.start()
    except RuntimeError as exc:
        raise UserError(str(exc)) from None
    counts = plant.encoder_counts()
    if kind == "tcp":
        where = emulator.address
        spec = f"modbus-tcp:{where}"
        print(
            f"emulated {robot.name} drive: Modbus TCP on {where}, device id 1 (register map: docs/modbus.md)",
            flush=True,
        )
        print(
            f"  try: mbpoll -m tcp -p {where.rsplit(':', 1)[1]} -0 -r 16 -c 10 -1 {where.rsplit(':', 1)[0]}",
            flush=True,
        )
    else:
        spec = f"modbus-rtu:{emulator.address}?baud={EMULATED_BAUD}&parity={EMULATED_PARITY}&stopbits=2"
        print(
            f"emulated {robot.name} drive: Modbus RTU on {emulator.address}, "
            f"{EMULATED_BAUD} baud 8N2, device id 1 (register map: docs/modbus.md)",
            flush=True,
        )
        print(
            f"  try: mbpoll -m rtu -b {EMULATED_BAUD} -P none -s 2 -0 -r 16 -c 10 -1 {emulator.address}",
            flush=True,
        )
    print(f"  arm at rest at counts T={counts[0]} R={counts[1]}; plant on the wall clock", flush=True)
    print(f"  connect: scara run --backend '{spec}'", flush=True)
    duration_s = float(getattr(args, "duration", 0.0) or 0.0)
    print(f"serving for {duration_s:g} s" if duration_s > 0 else "serving until Ctrl-C", flush=True)
    t_end = time.monotonic() + duration_s if duration_s > 0 else float("inf")
    try:
        while time.monotonic() < t_end:
            if dump.wait(min(0.1, max(t_end - time.monotonic(), 0.0))):
                dump.clear()
                if trace is not None and trace_path:
                    save_trace_atomic(trace, trace_path, drive.lock)
    except KeyboardInterrupt:
        pass
    finally:
        ignore_stop_signals()  # a second signal must not lose the trace
        emulator.stop()
        if trace is not None and trace_path:
            save_trace_atomic(trace, trace_path, drive.lock)
    return 0


def measure_transaction_rate(kind: str, cycles: int = 2000, robot: str = "robot1") -> dict:
    """Lock-step cycles per second through an emulated link: the host holds the arm enabled
    at rest, one fc23 transaction per cycle, the emulator advancing its plant each cycle.
    The figure for docs/modbus.md, beside the budget; a benchmark, not a test."""
    rb = get_robot(robot)
    cfg = link_config(controller_config(rb, "original"), kind)
    start = (0.0, rb.r_motor_rad(STANDARD_MOVE.r_start_m))
    link, _, close = open_modbus_emulated(kind, rb, cfg, start=start)
    try:
        rtts = []
        link.read(0)
        t0 = time.perf_counter()
        for tick in range(1, cycles + 1):
            link.write(list(start), enable=True, quick_stop=False)
            t1 = time.perf_counter()
            link.sync()
            rtts.append(time.perf_counter() - t1)
            link.read(tick)
        wall = time.perf_counter() - t0
        stats = link.stats()
    finally:
        close()
    rtts.sort()
    return {
        "kind": kind,
        "cycles": cycles,
        "cycles_per_s": cycles / wall,
        "median_rtt_ms": 1e3 * rtts[len(rtts) // 2],
        "p99_rtt_ms": 1e3 * rtts[int(len(rtts) * 0.99)],
        "budget_ms": stats.extra["budget_ms"],
        "cycle_ms": cfg.period_s * 1e3,
        "retries": stats.retries,
    }


if __name__ == "__main__":  # python -m tools.backends.modbus [cycles]
    import sys

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    for k in ("tcp", "rtu"):
        r = measure_transaction_rate(k, n)
        print(
            f"modbus-{k}: {r['cycles_per_s']:.0f} cycles/s in lock-step over {r['cycles']} "
            f"cycles (round trip median {r['median_rtt_ms']:.2f} ms, p99 "
            f"{r['p99_rtt_ms']:.2f} ms, retries {r['retries']}); budget "
            f"{r['budget_ms']:.2f} ms, link cycle {r['cycle_ms']:g} ms"
        )
