"""``scara bench``: run the benchmarks and print them; ``--doc PATH`` writes the markdown.

Nothing is written without ``--doc``: an installed package's own folder is site-packages, not a
place for results.  In a checkout the benchmark pages are ``--doc docs/benchmarks.md`` (every
benchmark, and the mutation section), ``--doc docs/soak.md``, ``--doc docs/diagnosis.md`` (its
detection-rate table, with ``diagnosis-bench.json`` beside it).
"""

from __future__ import annotations

import sys
from pathlib import Path

from tools.errors import UserError
from tools.files import write_atomic
from tools.runners.realtime import RtOptions
from tools.studies import bench


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks: speed, links, detection rates (--doc writes the markdown)")
    p.add_argument(
        "name",
        nargs="?",
        choices=["loop", "soak", "deploy", "diagnosis", "modal", "mutation", *bench.BENCHES],
        help="one benchmark (soak: --seconds of CAN moves, default 600; deploy: --seconds over each "
        "deployment link against `scara emulate` in another process, default 300; diagnosis: "
        "detection rates of scara diagnose over --seeds per case, docs/diagnosis.md; modal: against "
        "sdypy-EMA and nfoursid; mutation: cosmic-ray over the packages; not in CI)",
    )
    p.add_argument("--seconds", type=float, default=10.0, help="real-time loop duration")
    p.add_argument("--period-us", type=float, default=1000.0)
    p.add_argument("--fifo", type=int, default=None, metavar="PRIO", help="ask for SCHED_FIFO")
    p.add_argument("--cpu", type=int, default=None, help="pin the loop to this CPU")
    p.add_argument("--mlockall", action="store_true")
    p.add_argument("--spin-us", type=float, default=200.0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--seeds", type=int, default=20, help="diagnosis: seeds per case")
    p.add_argument("--sets", type=int, default=None, help="modal: synthesized structures (default 3)")
    p.add_argument("--simulator-seeds", type=int, default=None, help="diagnosis: seeds on the simulator")
    p.add_argument("--generators", default=None, help="diagnosis: independent,simulator (default both)")
    p.add_argument(
        "--cases",
        default=None,
        help="diagnosis: comma-separated cases: none, singles, pairs, an effect, or a+b (default all)",
    )
    p.add_argument("--base-seed", type=int, default=1000, help="diagnosis: the first seed")
    p.add_argument(
        "--simulator-noise-mm", type=float, default=0.002, help="diagnosis: the simulator's laser noise"
    )
    p.add_argument(
        "--link",
        choices=["modbus-tcp", "modbus-rtu", "can"],
        action="append",
        help="deploy: soak only this link (repeatable; default all three; can: an SLCAN adapter on a "
        "pty, cyclic synchronous position at 10 ms)",
    )
    p.add_argument(
        "--link-options",
        default="",
        metavar="OPTS",
        help="deploy: Modbus spec options for the host, e.g. timeout_ms=100&retries=2&watchdog_ms=1000 "
        "(default: a real drive's, 30 ms a try, 2 retries, watchdog 200 ms)",
    )
    p.add_argument(
        "--can-options",
        default=None,
        metavar="OPTS",
        help="deploy: CAN spec options for the host (default: "
        "timeout_cycles=25&lost_budget=50&heartbeat_timeout_ms=300, one 250 ms silence tolerated)",
    )
    p.add_argument(
        "--timing-faults",
        action="store_true",
        help="deploy: the runner's TIMING rule faults the soak as in deployment (default: counted)",
    )
    p.add_argument(
        "--doc",
        default=None,
        metavar="PATH",
        help="write the markdown there (nothing is written without it): docs/benchmarks.md for every "
        "benchmark or mutation's section, docs/soak.md for soak, docs/diagnosis.md for diagnosis",
    )
    # mutation (cosmic-ray, not in CI): tools.studies.bench_mutation is imported only to run it
    p.add_argument("--mutants", type=int, default=40, help="mutation: mutants sampled per module (0: all)")
    p.add_argument("--packages", default="controller,hal,analysis", help="mutation: comma-separated packages")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="mutation: modules tested at a time (default 1); diagnosis: worker processes (default 2)",
    )
    p.add_argument("--seed", type=int, default=None, help="mutation: sample seed (default: fresh)")
    p.add_argument(
        "--only",
        default="",
        help="mutation: comma-separated modules to (re)run; the section keeps the other modules' results; "
        "load: comma-separated jobs (record, diagnose, table2, compare)",
    )
    p.add_argument(
        "--runs",
        default="",
        help="growth: comma-separated numbers of runs of the diagnosed sets (default 12,48,192,1000)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    if not 0.1 <= args.seconds <= 3600:
        raise UserError(f"--seconds must be between 0.1 and 3600, got {args.seconds}")
    if not 50 <= args.period_us <= 100000:
        raise UserError(f"--period-us must be between 50 and 100000, got {args.period_us}")
    if args.name == "mutation":
        from tools.studies import bench_mutation

        return bench_mutation.main(args)
    if args.name == "diagnosis":
        from tools.studies import bench_diagnosis

        return bench_diagnosis.run_cli(args, Path(args.doc) if args.doc else None)
    if args.name == "soak":
        seconds = args.seconds if args.seconds != 10.0 else 600.0
        doc = bench.bench_soak(seconds, progress=lambda m: print(m, file=sys.stderr))
        if args.doc:
            bench.write_soak_doc(args.doc, doc, seconds)
        print(bench.dumps(doc) if args.json or not args.doc else f"wrote {args.doc}")
        return 0
    if args.name == "deploy":
        from tools.studies import bench_links

        seconds = args.seconds if args.seconds != 10.0 else 300.0
        links = tuple(args.link) if args.link else bench_links.LINKS
        doc = bench_links.bench_links(
            seconds,
            links,
            args.timing_faults,
            progress=lambda m: print(m, file=sys.stderr),
            fifo=args.fifo,
            link_options=args.link_options,
            can_options=args.can_options if args.can_options is not None else bench_links.CAN_OPTIONS,
        )
        cmd = "scara bench deploy" + (f" --seconds {seconds:g}" if seconds != 300.0 else "")
        cmd += "".join(f" --link {k}" for k in args.link or ()) + (
            " --timing-faults" if args.timing_faults else ""
        )
        if args.fifo is not None:
            cmd += f" --fifo {args.fifo}"
        if args.link_options:
            cmd += f" --link-options '{args.link_options}'"
        if args.can_options is not None:
            cmd += f" --can-options '{args.can_options}'"
        print(bench.dumps(doc) if args.json else bench_links.markdown(doc, cmd))
        return 0
    if args.name == "modal":  # modal analysis against sdypy-EMA and nfoursid (docs/real-data.md)
        from tools.studies import bench_modal

        sets = bench_modal.SYNTH_SETS if args.sets is None else args.sets
        if sets < 1:
            raise UserError(f"--sets {sets}: at least one synthesized structure")
        doc = bench_modal.bench_modal(sets=sets, progress=lambda m: print(m, file=sys.stderr))
        print(bench.dumps(bench_modal.jsonable(doc)) if args.json else bench_modal.markdown(doc))
        return 0
    if args.name == "loop":
        opts = RtOptions(
            spin_s=args.spin_us * 1e-6,
            fifo_priority=args.fifo,
            cpu=args.cpu,
            mlockall=args.mlockall,
            timer_slack_ns=1 if args.fifo else None,
            lateness_faults_after=10**9,
        )
        doc = bench.bench_loop(seconds=args.seconds, period_s=args.period_us * 1e-6, opts=opts)
        for r in doc["refused"]:
            print(f"scara bench: real-time request refused: {r}", file=sys.stderr)
        print(bench.dumps(doc) if args.json else _loop_text(doc))
        return 0
    if args.name:
        command = f"scara bench {args.name}"
        if args.name == "load":
            only = tuple(x.strip() for x in args.only.split(",") if x.strip())
            doc = bench._load(only)
            command += f" --only {args.only}" if only else ""
        elif args.name == "growth":
            runs = _runs(args.runs)
            doc = bench._growth(runs)
            command += f" --runs {args.runs}" if args.runs else ""
        else:
            doc = bench.BENCHES[args.name][1]()
        if args.doc and args.name in bench.SECTIONS:
            bench.write_section(args.doc, args.name, doc, command + f" --doc {args.doc}")
            print(bench.dumps(doc) if args.json else f"wrote {args.doc}")
            return 0
        print(bench.dumps(doc))
        return 0
    results = bench.run_all(
        loop_seconds=args.seconds, progress=lambda s: print(f"bench: {s}", file=sys.stderr)
    )
    if not args.doc:
        print(bench.dumps(results))
        return 0
    from tools.studies import bench_mutation  # only its doc section: kept across the rewrite

    kept = bench_mutation.saved_section(args.doc)
    bench.write_doc(args.doc, results)
    if kept:  # the mutation section is written by its own, slower, command
        bench_mutation.write_section(args.doc, kept)
    text = bench.dumps(results) + "\n"
    write_atomic(Path(args.doc).with_suffix(".json"), lambda tmp: tmp.write_text(text), backup=False)
    print(bench.dumps(results) if args.json else f"wrote {args.doc}")
    return 0


def _runs(text: str) -> tuple[int, ...]:
    if not text:
        return (12, 48, 192, 1000)
    try:
        runs = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"--runs must be comma-separated integers, got {text!r}") from None
    if not runs or any(not 8 <= n <= 5000 for n in runs):
        raise UserError(f"--runs: each between 8 and 5000 (a diagnosis needs 8), got {text}")
    return runs


def _loop_text(doc: dict) -> str:
    lat = doc["lateness_us"]
    return (
        f"period {doc['period_us']:g} us, {doc['ticks']} ticks, {doc['overruns']} overruns\n"
        f"lateness us: p50 {lat['p50']}, p99 {lat['p99']}, max {lat['max']}\n"
        f"tick cost us: p50 {doc['tick_cost_us']['p50']}, p99 {doc['tick_cost_us']['p99']}\n"
        + (f"fault: {doc['fault']}\n" if doc["fault"] else "")
    )
