"""``scara bench deploy``: a real-time soak over each deployment link against ``scara emulate`` in
another process (docs/benchmarks.md, "Deployment links").

Per link: the emulator comes up in its own process (with ``--trace``), the host connects through
the real-hardware backend (``modbus-tcp:...``, ``modbus-rtu:...``), and one real-time runner
(``tools.runners.realtime.RealTimeRunner``, ``deployment_options``) runs the standard move to
stop 3 and back, resting ``REST_S`` between moves, for ``seconds`` or until the first fault.

Reported per link: the load average before and after; moves; the first fault with its latched
cause; the link's statistics (frames, retries, timeouts, worst round trip); the loop's timing
(overruns, lateness p99 / max, worst tick cost) and how often its TIMING rule (late past half a
cycle on more than 50 of the last 1000 ticks) was met -- counted, not faulted, unless
``timing_faults``; the oldest encoder sample the host was handed (cycles); the emulator's
longest gap in its servo clock; and the residual of every move to the stop (the emulator's laser
over the 1.5 s after completion) as a ratio to the lock-step run of the same drive
(``simulate_move_modbus``, in the mode ``link_options`` selects: ``mode=profile`` for profile
position): mean, min, max.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from controller.loop import LoopOutputs, Mode, Request
from sim_backend.physics.robots import get_robot
from tools.backends.emulator_process import EmulatorProcess
from tools.backends.registry import open_backend
from tools.backends.trace import move_residual, move_residuals
from tools.runners.realtime import LATENESS_WINDOW, RealTimeRunner
from tools.runners.realtime_move import deployment_options
from tools.runners.standard import controller_config, standard_targets, stop_positions_counts

LINKS = ("modbus-tcp", "modbus-rtu", "can")
#: The host's options over the CAN link, an SLCAN adapter on a pty in CSP at 10 ms (the spec
#: ``scara emulate can --interface slcan-pty`` suggests): tolerating one silence of 250 ms, from
#: the path's measured latency (docs/can.md, "Across processes"; tests/test_deploy.py CAN_OPTS).
CAN_OPTIONS = "timeout_cycles=25&lost_budget=50&heartbeat_timeout_ms=300"
#: At rest between moves: the residual's 1.5 s after completion, and a little.
REST_S = 1.7
POSITION = 3
CAN_CYCLE_S = 0.010  # the cycle_ms of the spec the emulator suggests (``--can-options`` may set another)


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def soak_link(
    kind: str,
    seconds: float,
    robot_name: str = "robot1",
    position: int = POSITION,
    timing_faults: bool = False,
    progress: Callable[[str], None] | None = None,
    fifo: int | None = None,
    link_options: str = "",
) -> dict[str, Any]:
    robot = get_robot(robot_name)
    cfg = controller_config(robot, "original")
    stop = stop_positions_counts(robot)[position]
    start, target = standard_targets(robot, stop)
    ref_mm = _reference_mm(kind, robot, stop, link_options)
    load_before = _load()
    with tempfile.TemporaryDirectory() as tmp:
        trace_path = str(Path(tmp) / "trace.npz")
        extra = ("--fifo", str(fifo)) if fifo is not None else ()
        if kind == "can":
            extra += ("--interface", "slcan-pty")
        with EmulatorProcess(kind, trace_path, position=position, extra=extra) as emu:
            spec = emu.spec + ("&" if "?" in emu.spec else "?") + link_options if link_options else emu.spec
            if kind == "can":  # the emulator's suggested mode and cycle, unless the options say
                spec = emu.spec.partition("?")[0] + "?" + _can_options(link_options)
            session = open_backend(spec, robot, cfg, start, connect_s=20.0, fifo=fifo)
            try:
                opts = deployment_options(session.cfg.period_s)
                if not timing_faults:  # counted below, not faulted: the soak is of the link
                    opts = dataclasses.replace(opts, lateness_faults_after=10**9)
                if fifo is not None:
                    opts = dataclasses.replace(opts, fifo_priority=fifo, timer_slack_ns=1)
                period = session.cfg.period_s
                bound_ns = round(deployment_options(period).lateness_bound_s * 1e9)
                limit = deployment_options(period).lateness_faults_after
                runner = RealTimeRunner(session.link, session.cfg, opts)
                rest_ticks = round(REST_S / period)
                st: dict[str, Any] = {
                    "moves": 0,
                    "idle_since": None,
                    "next": target,
                    "other": start,
                    "stale": 0,
                    "late": bytearray(LATENESS_WINDOW),
                    "late_n": 0,
                    "timing_ticks": 0,
                    "first_timing_s": None,
                    "t_last": None,
                }
                t0 = time.monotonic()

                def on_tick(tick: int, out: LoopOutputs) -> None:
                    fb = runner.feedback
                    if fb is not None and fb.axes:
                        st["stale"] = max(st["stale"], tick - min(a.sample_tick for a in fb.axes))
                    # the deployment TIMING rule, replayed on this tick's lateness
                    late = 1 if runner.lateness_ns > bound_ns else 0
                    w = tick % LATENESS_WINDOW
                    st["late_n"] += late - st["late"][w]
                    st["late"][w] = late
                    if st["late_n"] > limit:
                        st["timing_ticks"] += 1
                        if st["first_timing_s"] is None:
                            st["first_timing_s"] = round(time.monotonic() - t0, 1)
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
                    if progress is not None and tick % round(30.0 / period) == 0 and tick:
                        progress(f"bench deploy: {kind} {time.monotonic() - t0:.0f} s, {st['moves']} moves")

                runner.on_tick = on_tick
                runner.request(Request.ENABLE)
                report = runner.run(seconds=seconds)
                wall = time.monotonic() - t0
                link = session.link.stats().as_dict()
                target_counts = tuple(
                    round(x * a.counts_per_rad) for x, a in zip(target, session.cfg.axes, strict=True)
                )
            finally:
                session.close()
            tr = emu.dump_trace()
    load_after = _load()
    summary = report.summary()
    summary.pop("histogram_us", None)
    t_on = tr["t_s"][tr["enabled"] > 0]
    gaps = np.diff(t_on) if t_on.size > 1 else np.zeros(1)
    # what the drive's clock saw in the 2 s before the run ended (a fault ends it): a stall of
    # the emulator or of its line just before is the measured cause of a wall-clock fault
    recent = np.diff(t_on[t_on >= t_on[-1] - 2.0]) if t_on.size > 1 else np.zeros(1)
    ratios = [r.amplitude_mm / ref_mm for r, _, _ in move_residuals(tr, target_counts)]
    return {
        "link": kind,
        "spec": spec,
        "seconds": round(wall, 1),
        "period_ms": period * 1e3,
        "load_before": load_before,
        "load_after": load_after,
        "moves": st["moves"],
        "fault": report.fault,
        "real_time": {
            "host_granted": report.granted,
            "host_refused": report.refused,
            "emulator": [x.strip() for x in emu.lines if "real-time:" in x],
        },
        "link_stats": link,
        "timing_us": summary,
        "timing_rule": {
            "faults": timing_faults,
            "ticks_over": st["timing_ticks"],
            "first_s": st["first_timing_s"],
        },
        "oldest_sample_cycles": st["stale"],
        "stale_limit_cycles": session.cfg.stale_limit_ticks,
        "emulator_gap_ms": {
            "max": round(float(gaps.max()) * 1e3, 1) if gaps.size else 0.0,
            "over_10ms": int(np.sum(gaps > 0.010)),
            "last_2s_max": round(float(recent.max()) * 1e3, 1) if recent.size else 0.0,
        },
        "residual": {
            "lockstep_mm": round(ref_mm, 4),
            "moves": len(ratios),
            "ratio_mean": round(float(np.mean(ratios)), 3) if ratios else None,
            "ratio_min": round(float(np.min(ratios)), 3) if ratios else None,
            "ratio_max": round(float(np.max(ratios)), 3) if ratios else None,
        },
    }


def _can_options(link_options: str) -> str:
    """The CAN spec options of a soak: ``mode=csp&cycle_ms=10`` (what the emulator suggests)
    first unless ``link_options`` gives a mode, then ``link_options``."""
    if "mode=" in link_options:
        return link_options
    return f"mode=csp&cycle_ms={CAN_CYCLE_S * 1e3:g}" + ("&" + link_options if link_options else "")


def _can_cycle_s(link_options: str) -> float:
    for item in _can_options(link_options).split("&"):
        key, _, value = item.partition("=")
        if key == "cycle_ms":
            return float(value) / 1e3
    return CAN_CYCLE_S


def _reference_mm(kind: str, robot, stop: int, link_options: str) -> float:
    """The residual of the lock-step run of the same drive at the same cycle (mm p-p)."""
    if kind == "can":
        from tools.backends.can import lockstep_reference_can

        tr, target_counts = lockstep_reference_can(robot, "original", stop, _can_cycle_s(link_options))
        return move_residual(tr, target_counts)[0].amplitude_mm
    from tools.backends.modbus import lockstep_reference_mm

    profile = "mode=profile" in link_options.split("&")  # the same drive mode in lock-step
    return lockstep_reference_mm(kind.split("-")[1], robot, "original", stop, profile=profile)


def bench_links(
    seconds: float = 300.0,
    links=LINKS,
    timing_faults: bool = False,
    progress: Callable[[str], None] | None = None,
    fifo: int | None = None,
    link_options: str = "",
    can_options: str = CAN_OPTIONS,
) -> dict:
    """``link_options`` for the Modbus links, ``can_options`` for CAN."""
    out = {}
    for kind in links:
        if progress:
            progress(f"bench deploy: {kind} for {seconds:g} s (load {_load()})")
        out[kind] = soak_link(
            kind,
            seconds,
            timing_faults=timing_faults,
            progress=progress,
            fifo=fifo,
            link_options=can_options if kind == "can" else link_options,
        )
    return out


def markdown(doc: dict, command: str) -> str:
    lines = [
        "| link | cycle | run | load before / after | moves | fault | frames sent / received | retries "
        "(timeouts) | worst round trip | lateness p99 / max | overruns | TIMING rule met | oldest "
        "sample | emulator gap | residual / lock-step (mean, min-max, moves) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, r in doc.items():
        ls, t, res, tr = r["link_stats"], r["timing_us"], r["residual"], r["timing_rule"]
        ratio = (
            f"{res['ratio_mean']:.3f}, {res['ratio_min']:.3f}-{res['ratio_max']:.3f}, {res['moves']}"
            if res["moves"]
            else "none"
        )
        rule = f"{tr['ticks_over']} ticks (first at {tr['first_s']} s)" if tr["ticks_over"] else "never"
        lines.append(
            f"| {kind} | {r['period_ms']:g} ms | {r['seconds']:g} s | {r['load_before'][0]:g} / "
            f"{r['load_after'][0]:g} | {r['moves']} | {r['fault'] or 'none'} "
            f"| {ls['frames_sent']} / {ls['frames_received']} | {ls['retries']} ({ls.get('timeouts', 0)}) "
            f"| {ls['worst_round_trip_ms']:.1f} ms | {t['lateness_us']['p99']:.0f} / "
            f"{t['lateness_us']['max']:.0f} us | {t['overruns']} | {rule} "
            f"| {r['oldest_sample_cycles']} / {r['stale_limit_cycles']} cycles "
            f"| {r['emulator_gap_ms']['max']:.1f} ms ({r['emulator_gap_ms']['over_10ms']} over 10 ms; "
            f"{r['emulator_gap_ms'].get('last_2s_max', 0.0):.1f} ms in the last 2 s) "
            f"| {ratio} |"
        )
    lines.append("")
    lines.append(f"Printed by `{command}` (load: 1-minute average).")
    return "\n".join(lines)
