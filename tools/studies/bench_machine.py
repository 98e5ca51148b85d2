"""What this machine does to a real-time path, measured apart from the project's links
(docs/modbus.md "Deployment" and "RTU over a pty", docs/can.md "Across processes").

``python -m tools.studies.bench_machine steal SECONDS``: a SCHED_FIFO thread sleeps 1 ms at a
time and reports every gap over 20 ms with the steal time ``/proc/stat`` counted over it (a
virtual machine's hypervisor taking the vCPU away).

``python -m tools.studies.bench_machine pty SECONDS``: the round trip of 31 bytes every 5 ms
through one pty (slave -> master) and through a socket pair, SCHED_FIFO, as percentiles.

``python -m tools.studies.bench_machine slcan CYCLES``: SYNC -> both TPDOs over python-can's
``slcan`` interface against ``scara emulate can --interface slcan-pty`` in another process,
paced at 5 ms, as percentiles and the share over 0.9 of each cycle the CAN link could run at.
``slcan-rx-fifo CYCLES``: the same with SCHED_FIFO asked for before the link opens, so that
python-can's receive thread inherits it (with ``slcan`` only the sending thread has it).

Each asks for SCHED_FIFO priority 20 and says whether it was granted.  Not part of CI.
"""

from __future__ import annotations

import json
import os
import select
import socket
import sys
import time
import tty

import numpy as np

PRIORITY = 20


def _fifo() -> str:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))
        return f"SCHED_FIFO {PRIORITY} granted"
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO refused ({exc})"


def _steal_jiffies(f) -> list[int]:
    f.seek(0)
    lines = f.read(4096).split(b"\n")
    return [int(line.split()[8]) for line in lines[1:] if line.startswith(b"cpu")]


def steal(seconds: float) -> dict:
    out: dict = {"fifo": _fifo(), "gaps": []}
    with open("/proc/stat", "rb", buffering=0) as f:
        t_end = time.monotonic() + seconds
        last, s_last = time.monotonic(), _steal_jiffies(f)
        while last < t_end:
            time.sleep(0.001)
            now, s = time.monotonic(), _steal_jiffies(f)
            if now - last > 0.020:
                out["gaps"].append(
                    {
                        "at": time.strftime("%H:%M:%S"),
                        "gap_ms": round((now - last) * 1e3, 1),
                        "steal_jiffies_per_cpu": [a - b for a, b in zip(s, s_last, strict=True)],
                    }
                )
            last, s_last = now, s
    out["load"] = [round(x, 1) for x in os.getloadavg()]
    return out


def _round_trips(w: int, r: int, seconds: float) -> list[float]:
    lat = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        t0 = time.monotonic()
        os.write(w, b"x" * 31)
        got = 0
        while got < 31:
            ready, _, _ = select.select([r], [], [], 1.0)
            if ready:
                got += len(os.read(r, 4096))
        lat.append(time.monotonic() - t0)
        time.sleep(0.005)
    return lat


def _percentiles(values_ms) -> dict[str, float]:
    v = np.asarray(values_ms, dtype=float)
    return {f"p{p:g}": round(float(np.percentile(v, p)), 3) for p in (50, 90, 99, 99.7, 99.9, 100)}


def pty(seconds: float) -> dict:
    fifo = _fifo()
    master, slave = os.openpty()
    for fd in (master, slave):
        tty.setraw(fd)
    a, b = socket.socketpair()
    try:
        through_pty = _round_trips(slave, master, seconds / 2)
        through_socket = _round_trips(a.fileno(), b.fileno(), seconds / 2)
    finally:
        os.close(master)
        os.close(slave)
        a.close()
        b.close()
    return {
        "fifo": fifo,
        "load": [round(x, 1) for x in os.getloadavg()],
        "pty_ms": _percentiles(np.asarray(through_pty) * 1e3),
        "socketpair_ms": _percentiles(np.asarray(through_socket) * 1e3),
    }


def slcan(cycles: int, receive_fifo: bool = False) -> dict:
    from sim_backend.physics.robots import get_robot
    from tools.backends.emulator_process import EmulatorProcess
    from tools.backends.registry import open_backend
    from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

    robot = get_robot("robot1")
    start, _ = standard_targets(robot, stop_positions_counts(robot)[3])
    load = os.getloadavg()[0]
    extra = ("--interface", "slcan-pty", "--fifo", str(PRIORITY))
    with EmulatorProcess("can", position=3, extra=extra) as emu:
        # receive_fifo: SCHED_FIFO before the link opens, so that python-can's receive thread
        # (started by the open) inherits it; otherwise only this sending thread has it
        fifo = _fifo() if receive_fifo else ""
        spec = emu.spec.partition("?")[0] + "?rx_timeout_ms=50"
        session = open_backend(spec, robot, controller_config(robot, "original"), start, connect_s=20.0)
        fifo = fifo or _fifo()
        rt, missed = [], 0
        try:
            link = session.link
            for tick in range(cycles):
                link.write([0.0, 0.0], enable=False, quick_stop=False)
                t0 = time.perf_counter()
                link.sync()
                dt = time.perf_counter() - t0
                fb = link.read(tick)
                if all(a.sample_tick == tick for a in fb.axes):
                    rt.append(dt * 1e3)
                else:
                    missed += 1
                time.sleep(max(0.0, 0.005 - dt))
        finally:
            session.close()
    v = np.asarray(rt)
    return {
        "fifo": fifo,
        "receive_thread_fifo": receive_fifo,
        "load": [round(load, 1), round(os.getloadavg()[0], 1)],
        "cycles": cycles,
        "missed_50ms": missed,
        "round_trip_ms": _percentiles(v),
        "share_over_0.9_cycle": {f"{p} ms": round(float(np.mean(v > 0.9 * p)), 4) for p in (1, 2, 5, 10, 20)},
    }


def main(argv: list[str]) -> int:
    what, n = argv[0], float(argv[1])
    doc = {
        "steal": steal,
        "pty": pty,
        "slcan": lambda c: slcan(int(c)),
        "slcan-rx-fifo": lambda c: slcan(int(c), receive_fifo=True),
    }[what](n)
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
