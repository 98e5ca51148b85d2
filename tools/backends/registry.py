"""One place that turns a ``--backend`` string into an opened link (and, when emulated, a probe).

``sim`` (lock-step simulator), ``can-emu``, ``modbus-tcp-emu``, ``modbus-rtu-emu`` (the emulated
drives around the simulator, through the real protocol stacks), and real hardware:
``can:CHANNEL[@INTERFACE]`` (any python-can interface; default socketcan),
``modbus-rtu:PORT`` and ``modbus-tcp:HOST:PORT``.  A Modbus backend takes ``?mode=profile``
(``modbus-rtu-emu?mode=profile``): the drive generates each move from its target and limits
(profile position, docs/modbus.md) instead of following interpolated setpoints.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass

from controller.config import ControllerConfig
from hal.interface import DriveLink
from hal.sim import SimLink
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import RobotParams
from tools.errors import UserError

EMULATED = ("sim", "can-emu", "modbus-tcp-emu", "modbus-rtu-emu")
REAL_FORMS = (
    "can:CHANNEL[@INTERFACE][?bitrate=&node_ids=T,R&eds=FILE[,FILE]&bus.KEY=VALUE&rx_timeout_ms=...&mode=csp&cycle_ms=...]",
    "modbus-rtu:PORT[?baud=B&parity=P&stopbits=S&mode=profile]",
    "modbus-tcp:HOST:PORT[?mode=profile]",
)
MODBUS_EMULATED = ("modbus-tcp-emu", "modbus-rtu-emu")
MODBUS_MODES = {"interpolated": False, "profile": True}


def modbus_emulated_spec(spec: str) -> tuple[str, bool] | None:
    """``modbus-tcp-emu`` or ``modbus-rtu-emu``, optionally ``?mode=interpolated|profile`` ->
    (kind "tcp"/"rtu", profile position?); None for any other backend."""
    body, _, query = spec.partition("?")
    if body not in MODBUS_EMULATED:
        return None
    profile = False
    for item in filter(None, query.split("&")):
        key, _, value = item.partition("=")
        if key != "mode" or value not in MODBUS_MODES:
            raise UserError(f"bad option {item!r} in {spec!r}: the emulators take mode=interpolated|profile")
        profile = MODBUS_MODES[value]
    return body.split("-")[1], profile


@dataclass
class Session:
    """An opened backend. ``cfg`` is the controller configuration to run with it (a Modbus link
    runs at its own cycle); ``probe`` reads the simulated end-effector (None on hardware)."""

    name: str
    link: DriveLink
    cfg: ControllerConfig
    probe: Callable[[], tuple[float, float, float]] | None
    close: Callable[[], None]
    plant: Plant | None = None

    def aim_laser(self, target: tuple[float, float]) -> None:
        """Zero the emulated arm's laser at the move's ``target`` motor angles (rad): the fixture
        sits at the destination, so the laser sees the belts and the motors' tracking error
        (``Plant.set_laser_reference``).  The one place any move on an emulated arm sets it;
        nothing on hardware, whose laser is an instrument of its own."""
        if self.plant is not None:
            self.plant.set_laser_reference(*target)


def _open(spec: str, link: DriveLink) -> None:
    """Open a link to hardware; any failure (no such port, no answer, a budget the link cannot
    carry) becomes one line for the person at the keyboard."""
    try:
        link.open()
    except Exception as exc:  # the boundary to hardware: every failure is the user's to fix
        try:
            link.close()
        except Exception:
            pass
        raise UserError(f"backend {spec}: cannot open the link: {exc}") from None


def describe() -> str:
    return ", ".join(EMULATED + REAL_FORMS)


def add_link_arguments(parser) -> None:
    """The bus flags of a command that takes ``--backend`` (``with_link_flags`` folds them into
    a ``can:`` or ``modbus-...:`` spec, the one place the options are read)."""
    g = parser.add_argument_group("CAN bus (a can:CHANNEL[@INTERFACE] backend)")
    g.add_argument(
        "-b",
        "--bitrate",
        type=int,
        metavar="BIT_S",
        help="the bus's bit rate, set on the adapter and used for the link budget (default: "
        "python-can's configuration, else 1000000)",
    )
    g.add_argument("--node-ids", metavar="T,R", help="the drives' CANopen node ids (default 1,2)")
    g.add_argument(
        "--eds",
        nargs="+",
        metavar="FILE",
        help="the drives' EDS files (one for both or one per node), checked on open for every "
        "object the link uses; default: the built-in dictionary (hal/can/cia402_cst_drive.eds)",
    )
    g.add_argument(
        "--bus-kwargs",
        metavar="JSON",
        help="more arguments for python-can's can.Bus, as a JSON object, e.g. '{\"fd\": false}'",
    )
    m = parser.add_argument_group("Modbus (a modbus-rtu:PORT or modbus-tcp:HOST:PORT backend)")
    m.add_argument("--unit-id", type=int, metavar="N", help="the drive's Modbus unit (device) id (default 1)")
    m.add_argument("--baud", type=int, metavar="B", help="RTU: the line's baud rate (default 115200)")
    m.add_argument("--parity", choices=("N", "E", "O"), help="RTU: parity (default N)")
    m.add_argument("--stopbits", type=int, choices=(1, 2), help="RTU: stop bits (default 2)")


def _modbus_flags(spec: str, args) -> list[str]:
    items = []
    if getattr(args, "unit_id", None) is not None:
        items.append(f"id={args.unit_id}")
    serial = [(k, getattr(args, k, None)) for k in ("baud", "parity", "stopbits")]
    if any(v is not None for _, v in serial) and not spec.startswith("modbus-rtu:"):
        raise UserError(f"--baud, --parity and --stopbits are for a modbus-rtu: backend, not {spec!r}")
    items += [f"{k}={v}" for k, v in serial if v is not None]
    if items and not spec.startswith(("modbus-rtu:", "modbus-tcp:")):
        raise UserError(f"--unit-id is for a modbus-rtu: or modbus-tcp: backend, not {spec!r}")
    return items


def with_link_flags(spec: str, args) -> str:
    """``spec`` with the flags of ``add_link_arguments`` as its ``?key=value`` options."""
    items = []
    if getattr(args, "bitrate", None) is not None:
        items.append(f"bitrate={args.bitrate}")
    if getattr(args, "node_ids", None):
        items.append(f"node_ids={args.node_ids}")
    if getattr(args, "eds", None):
        items.append("eds=" + ",".join(args.eds))
    if getattr(args, "bus_kwargs", None):
        try:
            extra = json.loads(args.bus_kwargs)
        except ValueError as exc:
            raise UserError(f"--bus-kwargs {args.bus_kwargs!r}: not JSON ({exc})") from None
        if not isinstance(extra, dict):
            raise UserError(f"--bus-kwargs {args.bus_kwargs!r}: give a JSON object of can.Bus arguments")
        items += [f"bus.{k}={json.dumps(v)}" for k, v in extra.items()]
    if items and not spec.startswith("can:"):
        raise UserError(f"--bitrate, --node-ids, --eds and --bus-kwargs are for a can: backend, not {spec!r}")
    items += _modbus_flags(spec, args)
    if not items:
        return spec
    return spec + ("&" if "?" in spec else "?") + "&".join(items)


def open_backend(
    spec: str,
    robot: RobotParams,
    cfg: ControllerConfig,
    start: tuple[float, float],
    seed: int = 0,
    can_log: str | None = None,
    connect_s: float = 0.0,
    fifo: int | None = None,
) -> Session:
    """Open ``spec``; the emulated robot rests at motor angles ``start`` (rad).

    ``can_log``: record a CAN backend's bus traffic there (python-can's .asc or .blf).
    ``connect_s``: how long a real link keeps trying to reach its drive (0: one try).
    ``fifo``: the SCHED_FIFO priority the loop will ask for; a real CAN link asks the same for
    its receive thread (``CanLinkConfig.rx_fifo_priority``)."""
    if can_log and not (spec == "can-emu" or spec.startswith("can:")):
        raise UserError(f"--can-log records a CAN bus; backend {spec!r} is not one")
    if spec == "sim":
        plant = Plant(robot, dt=cfg.period_s, seed=seed)
        plant.set_motor_positions(*start)
        link = SimLink(plant)

        return Session(spec, link, cfg, plant.observe, link.close, plant)
    if spec == "can-emu":
        from tools.backends.can import start_can_emulated

        s = start_can_emulated(robot, cfg, start, seed, log_path=can_log)
        return Session(spec, s.link, cfg, s.probe, s.close, s.plant)
    emu = modbus_emulated_spec(spec)
    if emu is not None:
        from tools.backends.modbus import link_config, open_modbus_emulated

        kind, profile = emu
        mcfg = link_config(cfg, kind)
        link, probe, close = open_modbus_emulated(kind, robot, mcfg, seed=seed, start=start, profile=profile)
        return Session(spec, link, mcfg, probe, close, probe.plant)
    if spec.startswith("can:"):
        from tools.backends.can import can_spec_options, csp_config, open_can_real, python_can_config

        rest, _, query = spec[4:].partition("?")
        channel, _, interface = rest.partition("@")
        channel, interface, configured_bitrate = python_can_config(channel, interface)
        options = can_spec_options(spec, interface, query)
        if options.get("mode") == "csp":  # the drives close the loop: the host supervises
            cfg = csp_config(cfg, options.pop("period_s", cfg.period_s), options.get("timeout_cycles", 3))
        if configured_bitrate and "bitrate" not in options:
            options["bitrate"] = configured_bitrate
        if can_log:
            options["log_path"] = can_log
        if fifo is not None:
            options["rx_fifo_priority"] = fifo
        try:
            link = open_can_real(channel, interface, cfg, **options)
        except ValueError as exc:  # CanLinkConfig's own checks (an EDS per node ...)
            raise UserError(f"backend {spec}: {exc}") from None
        deadline = time.monotonic() + connect_s
        while True:
            try:
                _open(spec, link)
                break
            except UserError:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.5)
                link = open_can_real(channel, interface or "socketcan", cfg, **options)
        return Session(spec, link, cfg, None, link.close)
    if spec.startswith(("modbus-rtu:", "modbus-tcp:")):
        from tools.backends.modbus import deployment_config, open_modbus_real

        kind = spec.split(":")[0].split("-")[1]
        mcfg = deployment_config(cfg, kind)
        link = open_modbus_real(spec, mcfg, connect_s)  # open, or a UserError
        return Session(spec, link, mcfg, None, link.close)
    raise UserError(f"unknown backend {spec!r} (backends: {describe()})")
