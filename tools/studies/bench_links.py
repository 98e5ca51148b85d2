"""``scara bench deploy``: a real-time soak over each deployment link against ``scara emulate`` in
another process (docs/benchmarks.md, "Deployment links").

Per link: the emulator comes up in its own process, the host connects through the real-hardware
backend (``modbus-tcp:...``, ``modbus-rtu:...``), and one real-time runner
(``tools.runners.realtime.RealTimeRunner``, ``deployment_options``) runs the standard move back
and forth, with 0.5 s at rest between moves, for ``seconds``.  Reported: moves, the first fault
(none expected), the link's statistics and the loop's timing.  Late ticks are counted, not
faulted (``lateness_faults_after`` off, as in ``scara bench loop``); every other fault ends the
soak of that link.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from controller.loop import LoopOutputs, Mode, Request
from sim_backend.physics.robots import get_robot
from tools.backends.emulator_process import EmulatorProcess
from tools.backends.registry import open_backend
from tools.runners.realtime import RealTimeRunner
from tools.runners.realtime_move import deployment_options
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

LINKS = ("modbus-tcp", "modbus-rtu")
REST_S = 0.5


def soak_link(kind: str, seconds: float, robot_name: str = "robot1", position: int = 3) -> dict:
    robot = get_robot(robot_name)
    cfg = controller_config(robot, "original")
    start, target = standard_targets(robot, stop_positions_counts(robot)[position])
    with EmulatorProcess(kind, position=position) as emu:
        session = open_backend(emu.spec, robot, cfg, start, connect_s=20.0)
        try:
            # lateness is measured, not a fault here (as in ``scara bench loop``): the soak is of the link
            opts = dataclasses.replace(deployment_options(session.cfg.period_s), lateness_faults_after=10**9)
            runner = RealTimeRunner(session.link, session.cfg, opts)
            rest_ticks = round(REST_S / session.cfg.period_s)
            st = {"moves": 0, "idle_since": None, "next": target, "other": start}

            def on_tick(tick: int, out: LoopOutputs) -> None:
                mode = runner.state.mode
                if mode is Mode.FAULT:
                    runner.stop_flag.set()
                elif mode is Mode.IDLE:
                    if st["idle_since"] is None:
                        st["idle_since"] = tick
                    elif tick - st["idle_since"] >= rest_ticks:
                        runner.request(Request.MOVE, tuple(st["next"]))
                        st["next"], st["other"] = st["other"], st["next"]
                        st["idle_since"] = None
                elif mode is Mode.MOVING:
                    st["idle_since"] = None
                if out.move_complete:
                    st["moves"] += 1

            runner.on_tick = on_tick
            runner.request(Request.ENABLE)
            t0 = time.monotonic()
            report = runner.run(seconds=seconds)
            wall = time.monotonic() - t0
            link = session.link.stats().as_dict()
        finally:
            session.close()
    summary = report.summary()
    summary.pop("histogram_us", None)
    return {
        "link": kind,
        "spec": emu.spec,
        "seconds": round(wall, 1),
        "period_ms": session.cfg.period_s * 1e3,
        "moves": st["moves"],
        "fault": report.fault,
        "link_stats": link,
        "timing_us": summary,
    }


def bench_links(seconds: float = 300.0, links=LINKS, progress: Callable[[str], None] | None = None) -> dict:
    out = {}
    for kind in links:
        if progress:
            progress(f"bench deploy: {kind} for {seconds:g} s")
        out[kind] = soak_link(kind, seconds)
    return out


def markdown(doc: dict, command: str) -> str:
    lines = [
        "| link | cycle | run | moves | fault | frames sent / received | retries | errors | worst "
        "round trip | lateness p99 / max | overruns |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, r in doc.items():
        ls, t = r["link_stats"], r["timing_us"]
        lines.append(
            f"| {kind} | {r['period_ms']:g} ms | {r['seconds']:g} s | {r['moves']} | {r['fault'] or 'none'} "
            f"| {ls['frames_sent']} / {ls['frames_received']} | {ls['retries']} | {ls['errors']} "
            f"| {ls['worst_round_trip_ms']:.1f} ms | {t['lateness_us']['p99']:.0f} / "
            f"{t['lateness_us']['max']:.0f} us | {t['overruns']} |"
        )
    lines.append("")
    lines.append(f"Printed by `{command}`.")
    return "\n".join(lines)
