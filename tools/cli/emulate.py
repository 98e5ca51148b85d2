"""``scara emulate {can,modbus-tcp,modbus-rtu}``: an emulated drive on its own, for a person or
another program to talk to.

``can``: two CiA 402 drives (node ids 1 = T, 2 = R; docs/can.md) on a python-can channel, the
plant stepping one communication cycle (0x1006, written by the host) per SYNC the host sends,
in cyclic synchronous torque or position (the drives' own loop: ``DrivePositionPid``).
``--interface virtual`` is in-process only (another program cannot reach it): use
``--interface socketcan --channel vcan0`` where the kernel has vcan, or ``--interface slcan-pty``
anywhere (an SLCAN USB-CAN adapter emulated on a pty: ``hal.can.slcan_adapter``; the host uses
``--backend 'can:/dev/pts/N@slcan?mode=csp&cycle_ms=10'``).
The Modbus kinds are served by ``tools.backends.modbus.run_emulator``.
"""

from __future__ import annotations

import os
import threading
import time

import can

from hal.can.emulator import CanDriveEmulator
from hal.can.slcan_adapter import SlcanPtyAdapter
from hal.emulated_drive import EmulatedDrive
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import ROBOTS, get_robot
from tools.backends.servo import DrivePositionPid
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
from tools.runners.standard import PERIOD_S, controller_config

KINDS = ("can", "modbus-tcp", "modbus-rtu")
#: The spec options an SLCAN adapter on a pty is suggested with: cyclic synchronous position at
#: a cycle the path holds on a loaded machine (docs/can.md, "Across processes").
SLCAN_OPTIONS = "?mode=csp&cycle_ms=10"


def register(sub) -> None:
    p = sub.add_parser(
        "emulate",
        help="run an emulated drive (CAN CiA 402, Modbus TCP or RTU) until Ctrl-C",
        description="An emulated drive around the simulated robot, for a person or another "
        "program to talk to. CAN: docs/can.md; Modbus: docs/modbus.md.",
    )
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--robot", default="robot1", choices=sorted(ROBOTS))
    p.add_argument("--preset", default="original", help="controller preset (Modbus drive PID)")
    p.add_argument(
        "--position",
        type=int,
        default=None,
        help="the arm comes up at rest at the start of the standard move to this stop (0-15); "
        "default: the standard move's start (r = 0.10 m)",
    )
    p.add_argument(
        "--trace",
        metavar="NPZ",
        help="record the emulated arm every servo period (laser, counts, command) into NPZ at exit",
    )
    p.add_argument(
        "--fifo",
        type=int,
        default=None,
        metavar="PRIO",
        help="ask for SCHED_FIFO at this priority for the emulator's threads (a drive's servo is "
        "hardware and does not wait for a busy machine's scheduler; refused: said, and run without)",
    )
    can_opts = p.add_argument_group("can")
    can_opts.add_argument(
        "--channel",
        default="scara-can",
        help="python-can channel: a virtual channel name (in-process only) "
        "or a socketcan interface such as vcan0 / can0",
    )
    can_opts.add_argument(
        "--interface",
        default="virtual",
        help="python-can interface (virtual: this process only; socketcan: vcan0/can0; slcan-pty: "
        "an SLCAN adapter on a pty that another process opens with can:PTY@slcan)",
    )
    can_opts.add_argument("--node-ids", default="1,2", metavar="T,R")
    can_opts.add_argument(
        "--duration",
        type=float,
        default=0.0,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C)",
    )
    can_opts.add_argument("--status-interval", type=float, default=1.0, metavar="S")
    tcp = p.add_argument_group("modbus-tcp")
    tcp.add_argument("--host", default="127.0.0.1")
    tcp.add_argument("--port", type=int, default=0, help="TCP port (0: a free port)")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.kind != "can":
        from tools.backends.modbus import run_emulator  # only this branch needs it

        return run_emulator(args)
    return run_can(args)


def _node_ids(text: str) -> tuple[int, int]:
    try:
        ids = tuple(int(x, 0) for x in text.split(","))
    except ValueError:
        raise UserError(f"--node-ids {text!r}: expected two integers, e.g. 1,2") from None
    if len(ids) != 2 or not all(1 <= i <= 127 for i in ids) or ids[0] == ids[1]:
        raise UserError(f"--node-ids {text!r}: two different node ids in 1..127")
    return ids


def run_can(args) -> int:
    try:
        robot = get_robot(args.robot)
    except KeyError:
        raise UserError(f"unknown robot {args.robot!r}") from None
    node_ids = _node_ids(args.node_ids)
    if args.status_interval <= 0:
        raise UserError(f"--status-interval must be > 0, got {args.status_interval}")
    plant = Plant(robot, dt=PERIOD_S)
    set_up_emulated_arm(plant, args.position)
    slcan = args.interface == "slcan-pty"
    if slcan:  # another process reaches the drives through an SLCAN adapter on a pty
        warm_up_travel(plant, controller_config(robot, args.preset or "original"))
    drive = EmulatedDrive(plant)
    channel = f"scara-slcan-{os.getpid()}" if slcan else args.channel
    interface = "virtual" if slcan else args.interface
    servo = DrivePositionPid(controller_config(robot, args.preset or "original"))
    # a real drive's timing: the encoder latched at SYNC and answered at once, before the cycle
    # is computed (the host's wait for the TPDOs then does not include the plant's steps)
    emulator = CanDriveEmulator(
        drive, channel, interface=interface, node_ids=node_ids, position_loop=servo, sample_at_sync=True
    )
    trace = ArmTrace(plant) if args.trace else None
    if trace is not None:
        plain_step = drive.step

        def step(n: int = 1) -> None:
            for _ in range(n):
                plain_step(1)
                trace.record(emulator.command_counts(), drive.enabled)

        drive.step = step  # type: ignore[method-assign]
    adapter = SlcanPtyAdapter(channel) if slcan else None
    dump = threading.Event()

    def garble(on: bool) -> None:
        if adapter is not None:
            adapter.garble = on

    install_signals(garble, dump.set)
    ask_for_fifo(args.fifo)
    freeze_heap()
    try:
        emulator.start()
        if adapter is not None:
            adapter.start()
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        emulator.stop()
        raise UserError(f"cannot open {args.interface} channel {args.channel!r}: {exc}") from None
    where = f"slcan on {adapter.path}" if adapter is not None else f"{args.interface}:{args.channel}"
    print(
        f"emulated {robot.name} drives: CiA 402 CST/CSP, node ids T={node_ids[0]} "
        f"R={node_ids[1]} on {where} (docs/can.md)",
        flush=True,
    )
    counts = plant.encoder_counts()
    print(f"  arm at rest at counts T={counts[0]} R={counts[1]}", flush=True)
    if adapter is not None:
        # through a serial line the cycle is the line's, not the loop's: the drives close the
        # position loop (CSP) and the host streams setpoints (docs/can.md, "Across processes")
        print(f"  connect: scara run --backend 'can:{adapter.path}@slcan{SLCAN_OPTIONS}'", flush=True)
    elif args.interface != "virtual":
        print(f"  connect: scara run --backend 'can:{args.channel}@{args.interface}'", flush=True)
    print("stepping one communication cycle (0x1006) per SYNC; Ctrl-C to stop", flush=True)
    print("serving until Ctrl-C" if args.duration <= 0 else f"serving for {args.duration:g} s", flush=True)
    t_end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
    last_syncs, last_t = 0, time.monotonic()
    next_status = last_t + args.status_interval
    try:
        while time.monotonic() < t_end:
            if dump.wait(min(0.1, max(0.0, t_end - time.monotonic()))):
                dump.clear()
                if trace is not None:
                    save_trace_atomic(trace, args.trace, emulator.lock)
            now = time.monotonic()
            if now < next_status:
                continue
            next_status = now + args.status_interval
            with emulator.lock:
                syncs = emulator.syncs
                states = emulator.states()
                counts = [ax.counts for ax in emulator.axes]
                torque = emulator.applied_torque_nm()
            rate = (syncs - last_syncs) / max(now - last_t, 1e-9)
            last_syncs, last_t = syncs, now
            axes = "  ".join(
                f"{n}: {s.name.lower():<18} {c:>8d} counts {t:+.3f} N m"
                for n, s, c, t in zip(emulator.axis_names, states, counts, torque, strict=True)
            )
            print(f"SYNC {syncs:>8d} ({rate:6.0f}/s)  {axes}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        ignore_stop_signals()
        if adapter is not None:
            adapter.stop()
        emulator.stop()
        if trace is not None:
            save_trace_atomic(trace, args.trace, emulator.lock)
    return 0
