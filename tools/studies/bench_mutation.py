"""``scara bench mutation``: mutation testing (cosmic-ray) of controller/, hal/ and the analysis code.

Not in CI: it is slow (one test run per mutant). Each module is mutated in a private copy of the
repository (the working tree is never touched, and a run killed half-way leaves nothing behind),
against its own fast subset of the tests (``FAST_TESTS``, run with ``-m "not slow" -x``), so one
mutant costs one short pytest run. On a small machine the mutants of each module can be sampled
(``--mutants N`` per module, a seeded uniform sample; 0 runs them all): the score is then an
estimate and the report gives its 95 % interval. The score per package and every surviving mutant
are written into their own section of docs/benchmarks.md.

Install the tool with ``pip install -e .[mutation]`` (cosmic-ray).
"""

from __future__ import annotations

import ast
import datetime
import math
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: what a private copy holds (the tests import tools, the docs are read by some tests)
COPY = ("controller", "hal", "sim_backend", "tools", "tests", "docs", "pyproject.toml")

_BOUNDS = "tests/test_retry_bounds.py::test_"
MODBUS_BOUNDS = tuple(
    _BOUNDS + name
    for name in (
        "modbus_exactly_retries_failures_recover",
        "modbus_retries_plus_one_failures_fault",
        "modbus_random_failure_scripts_fault_only_beyond_the_bound",
    )
)
CAN_STANDARD_MOVE = "tests/test_can_link.py::test_standard_move_through_can_matches_sim"
MODBUS_BUDGETS = (
    "tests/test_modbus_link.py::test_rtu_budget_refuses_a_cycle_the_line_cannot_carry",
    "tests/test_modbus_link.py::test_tcp_budget_refusal_and_watchdog_consistency",
)
CAN_BOUNDS = (_BOUNDS + "can_budget_bound",)  # crc_budget, lost_budget, timeout_cycles
#: package -> module -> the fast subset of tests that covers it (run with -m "not slow" -x).
FAST_TESTS: dict[str, dict[str, tuple[str, ...]]] = {
    "controller": {
        "controller/config.py": (
            "tests/test_config.py",
            "tests/test_properties_config.py",
            "tests/test_properties_config_optional.py",
        ),
        "controller/faults.py": ("tests/test_properties_faults.py", "tests/test_loop.py"),
        "controller/loop.py": (
            "tests/test_properties_loop.py",
            "tests/test_loop.py",
            "tests/test_shapers.py",
            "tests/test_feedforward.py",
            "tests/test_stop.py",
            "tests/test_retarget.py",
            "tests/test_loop_late_moves.py",
            "tests/test_command_ring.py",
        ),
        "controller/pid.py": (
            "tests/test_properties_pid.py",
            "tests/test_pid.py",
            "tests/test_loop.py",
            "tests/test_pid_saturation_flag.py",
        ),
        "controller/shaping.py": (
            "tests/test_properties_loop.py",
            "tests/test_shapers.py",
            "tests/test_smoother.py",
            "tests/test_shaped_state.py",
            "tests/test_controller_edges.py",
        ),
        "controller/table.py": ("tests/test_table_shaper.py", "tests/test_properties_loop.py"),
        "controller/trajectory.py": (
            "tests/test_trajectory.py",
            "tests/test_smoother.py",
            "tests/test_controller_edges.py",
        ),
    },
    "hal": {
        "hal/interface.py": (
            "tests/test_properties_hal.py",
            "tests/test_properties_faults.py",
            "tests/test_loop.py",
            "tests/test_retry_bounds.py",
            "tests/test_hal_defaults.py",
        ),
        "hal/sim.py": ("tests/test_properties_hal.py", "tests/test_loop.py"),
        "hal/emulated_drive.py": (
            "tests/test_emulated_drive.py",
            *CAN_BOUNDS,
            "tests/test_can_link.py::test_standard_move_through_can_matches_sim",
        ),
        # test_modbus_link.py's TCP tests refuse the link when a loaded machine's round trip
        # exceeds the cycle: only its deterministic budget tests run per mutant
        "hal/modbus/link.py": (
            "tests/test_modbus_register_map.py",
            "tests/test_modbus_cycle.py",
            *MODBUS_BOUNDS,
            *MODBUS_BUDGETS,
            "tests/test_hal_defaults.py",
        ),
        "hal/can/link.py": (
            "tests/test_can_dictionary.py",
            "tests/test_properties_hal.py",
            *CAN_BOUNDS,
            "tests/test_can_link.py",
            "tests/test_hal_defaults.py",
            # the dictionary's every entry (name, type, access, PDO-mappable flag, default)
            # against the shipped EDS: milliseconds, and the only test of the flags of objects
            # the link does not map (0x6077, docs/benchmarks.md)
            "tests/test_can_eds.py::test_the_shipped_eds_is_the_dictionary_in_code",
        ),
    },
    "analysis": {
        "sim_backend/measurement.py": (
            "tests/test_measurement.py",
            "tests/test_properties_measurement.py",
            "tests/test_measurement_limits.py",
        ),
        "sim_backend/analysis/identify.py": (
            "tests/test_identify_fast.py",
            "tests/test_identify_edges.py",
            "tests/test_split_and_thresholds.py",
            "tests/test_record_identify.py",
        ),
        "sim_backend/analysis/diagnosis/gain.py": (
            "tests/test_split_and_thresholds.py",
            "tests/test_gain_position_map.py",
        ),
        "sim_backend/analysis/diagnosis/checks.py": (
            "tests/test_split_and_thresholds.py",
            "tests/test_checks_units.py",
        ),
        "sim_backend/analysis/metrics.py": (
            "tests/test_properties_metrics.py",
            "tests/test_metrics.py",
            "tests/test_metrics_settling.py",
        ),
    },
}
TARGETS = {"controller": 0.90, "hal": 0.90, "analysis": 0.80}
BEGIN = "<!-- scara bench mutation: begin -->"
END = "<!-- scara bench mutation: end -->"


@dataclass
class Survivor:
    module: str
    line: int
    operator: str
    diff: str


@dataclass
class ModuleScore:
    module: str
    total: int  # mutants cosmic-ray generates for the module
    run: int = 0  # mutants tested (all, or the sample)
    killed: int = 0  # a test failed (or the run timed out)
    survived: int = 0
    incompetent: int = 0  # the mutant could not be tested (not counted in the score)
    seconds: float = 0.0
    survivors: list[Survivor] = field(default_factory=list)
    error: str = ""
    annotations: int = 0  # mutants of a never-evaluated annotation, left out before sampling


def annotation_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Where a module's annotations are, (line, column) from and to, when the module never
    evaluates them (``from __future__ import annotations``, PEP 563: each stays a string that
    nothing here reads, no ``typing.get_type_hints``). A mutant inside one is equivalent by
    construction (``X | None`` -> ``X - None`` only changes that string), so the bench leaves
    them out before sampling and says how many. A module without the import evaluates its
    annotations at definition time: none is left out."""
    tree = ast.parse(source)
    future = any(
        isinstance(n, ast.ImportFrom)
        and n.module == "__future__"
        and any(a.name == "annotations" for a in n.names)
        for n in tree.body
    )
    if not future:
        return []
    found: list[ast.expr] = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            args = [*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg]
            found += [x.annotation for x in args if x is not None and x.annotation is not None]
            if node.returns is not None:
                found.append(node.returns)
        elif isinstance(node, ast.AnnAssign):
            found.append(node.annotation)
    return [((e.lineno, e.col_offset), (e.end_lineno or e.lineno, e.end_col_offset or 0)) for e in found]


def in_spans(pos: tuple[int, int], spans: Sequence[tuple[tuple[int, int], tuple[int, int]]]) -> bool:
    return any(lo <= tuple(pos) < hi for lo, hi in spans)


def pytest_command(tests: Sequence[str]) -> str:
    """The pytest command one mutant runs: the module's fast subset, first failure stops it."""
    return (
        f"{sys.executable} -m pytest -x -q -p no:cacheprovider -m 'not slow' -W ignore::DeprecationWarning "
        + " ".join(tests)
    )


def make_copy(dest: Path) -> Path:
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dest / name)
    return dest


def _config(module: str, tests: Sequence[str], timeout_s: float) -> str:
    return (
        "[cosmic-ray]\n"
        f'module-path = "{module}"\n'
        f"timeout = {timeout_s:.1f}\n"
        "excluded-modules = []\n"
        f'test-command = "{pytest_command(tests)}"\n'
        '\n[cosmic-ray.distributor]\nname = "local"\n'
    )


def _baseline_seconds(work: Path, tests: Sequence[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(
        pytest_command(tests), shell=True, cwd=work, env=env, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(f"the unmutated tests fail: {pytest_command(tests)}\n{proc.stdout[-2000:]}")
    return time.perf_counter() - t0


def mutate_module(
    module: str, tests: Sequence[str], mutants: int, seed: int, progress: Callable[[str], None] | None = None
) -> ModuleScore:
    """Mutation-test one module in a private copy; ``mutants`` > 0 samples that many."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

    with tempfile.TemporaryDirectory(prefix="scara-mutation-") as tmp:
        work = make_copy(Path(tmp))
        env = dict(os.environ, PYTHONPATH=str(work), SCARA_BLAS_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
        score = ModuleScore(module, 0)
        try:
            base = _baseline_seconds(work, tests, env)
        except RuntimeError as exc:
            score.error = str(exc)
            return score
        (work / "cr.toml").write_text(_config(module, tests, max(10.0, 4.0 * base)))
        subprocess.run(
            ["cosmic-ray", "init", "cr.toml", "cr.sqlite"], cwd=work, env=env, check=True, capture_output=True
        )
        with use_db(str(work / "cr.sqlite"), WorkDB.Mode.open) as db:
            items = sorted(
                db.work_items, key=lambda w: (w.mutations[0].operator_name, w.mutations[0].occurrence)
            )
            score.total = len(items)
            spans = annotation_spans((work / module).read_text(encoding="utf-8"))
            skip = [w.job_id for w in items if in_spans(w.mutations[0].start_pos, spans)]
            score.annotations = len(skip)
            left_out = set(skip)
            items = [w for w in items if w.job_id not in left_out]
            if 0 < mutants < len(items):
                keep = {w.job_id for w in random.Random(f"{seed}:{module}").sample(items, mutants)}
                skip += [w.job_id for w in items if w.job_id not in keep]
            if skip:
                db.set_multiple_results(skip, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
        if progress:
            left = score.total - score.annotations
            n = mutants if 0 < mutants < left else left
            progress(
                f"{module}: {n} of {score.total} mutants ({score.annotations} in annotations left out), "
                f"~{base:.1f} s each"
            )
        t0 = time.perf_counter()
        subprocess.run(
            ["cosmic-ray", "exec", "cr.toml", "cr.sqlite"],
            cwd=work,
            env=env,
            check=False,
            capture_output=True,
        )
        score.seconds = time.perf_counter() - t0
        with use_db(str(work / "cr.sqlite"), WorkDB.Mode.open) as db:
            for item, result in db.completed_work_items:
                if result.worker_outcome is WorkerOutcome.SKIPPED:
                    continue
                score.run += 1
                if result.worker_outcome is not WorkerOutcome.NORMAL or result.test_outcome is None:
                    score.incompetent += 1
                elif result.test_outcome is TestOutcome.INCOMPETENT:
                    score.incompetent += 1
                elif result.test_outcome is TestOutcome.SURVIVED:
                    score.survived += 1
                    m = item.mutations[0]
                    score.survivors.append(
                        Survivor(module, m.start_pos[0], m.operator_name, _diff_lines(result.diff or ""))
                    )
                else:
                    score.killed += 1
        score.survivors.sort(key=lambda s: s.line)
        return score


def _diff_lines(diff: str) -> str:
    """The changed lines of a unified diff, '-old' then '+new', stripped."""
    out = [
        line[0] + " " + line[1:].strip()
        for line in diff.splitlines()
        if line[:1] in "+-" and not line.startswith(("+++", "---"))
    ]
    return " / ".join(out)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def run(
    packages: Sequence[str],
    mutants: int,
    seed: int,
    jobs: int = 1,
    progress: Callable[[str], None] | None = None,
    on_update: Callable[[dict[str, list[ModuleScore]]], None] | None = None,
    modules: Sequence[str] | None = None,
) -> dict[str, list[ModuleScore]]:
    """Mutation-test every module of ``packages`` (``jobs`` modules at a time).

    ``on_update`` gets the results so far after each module (a module not yet done is absent),
    so a run stopped early still leaves what it measured.
    """
    todo = [
        (pkg, mod, tests)
        for pkg in packages
        for mod, tests in FAST_TESTS[pkg].items()
        if modules is None or mod in modules
    ]
    out: dict[str, list[ModuleScore]] = {pkg: [] for pkg in packages}
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {
            pool.submit(mutate_module, mod, tests, mutants, seed, progress): pkg for pkg, mod, tests in todo
        }
        for fut in as_completed(futures):
            score = fut.result()
            if progress:
                progress(
                    f"{score.module}: {score.killed} killed, {score.survived} survived, "
                    f"{score.incompetent} incompetent in {score.seconds:.0f} s {score.error[:200]}"
                )
            out[futures[fut]].append(score)
            order = {mod: k for k, (_, mod, _) in enumerate(todo)}
            for scores in out.values():
                scores.sort(key=lambda sc: order[sc.module])
            if on_update:
                on_update(out)
    return out


def section(results: dict[str, list[ModuleScore]], runs: Sequence[str]) -> str:
    """The markdown section of docs/benchmarks.md (between the BEGIN and END markers).

    ``runs``: each contributing command with its date (``"`command` on YYYY-MM-DD"``).
    """
    lines = [
        BEGIN,
        "## Mutation testing (`scara bench mutation`)",
        "",
        "Runs: " + "; ".join(runs) + ". cosmic-ray over a seeded sample of `--mutants` mutants per "
        "module (tested / generated below), each module against its fast test "
        "subset (`tools/studies/bench_mutation.py` `FAST_TESTS`, `-m 'not slow' -x`). Score = killed / "
        "(killed + survived); a time-out counts as killed, a mutant that cannot be tested is left out. "
        "Interval: 95 % Wilson interval of the sampled score.",
        "",
        "| package | mutants (tested / generated) | killed | survived | score | 95 % interval | target |",
        "|---|---:|---:|---:|---:|---|---:|",
    ]
    for pkg, scores in results.items():
        k = sum(s.killed for s in scores)
        sv = sum(s.survived for s in scores)
        n, total = sum(s.run for s in scores), sum(s.total for s in scores)
        lo, hi = wilson(k, k + sv)
        rate = f"{100 * k / (k + sv):.1f} %" if k + sv else "-"
        lines.append(
            f"| `{pkg}/` | {n} / {total} | {k} | {sv} | **{rate}** | {100 * lo:.0f}-{100 * hi:.0f} % | "
            f"{100 * TARGETS[pkg]:.0f} % |"
        )
    lines += [
        "",
        "| module | tested / generated | killed | survived | score | time (s) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for scores in results.values():
        for s in scores:
            rate = f"{100 * s.killed / (s.killed + s.survived):.1f} %" if s.killed + s.survived else "-"
            note = f" ({s.error.splitlines()[0]})" if s.error else ""
            lines.append(
                f"| `{s.module}`{note} | {s.run} / {s.total} | {s.killed} | {s.survived} | {rate} "
                f"| {s.seconds:.0f} |"
            )
    left_out = [(s.module, s.annotations) for scores in results.values() for s in scores if s.annotations]
    if left_out:
        lines += [
            "",
            "Left out before sampling, as equivalent by construction (a mutant inside an annotation "
            "of a module with `from __future__ import annotations`, which nothing evaluates; "
            "`annotation_spans`): " + ", ".join(f"`{m}` {n}" for m, n in left_out) + ".",
        ]
    done = {s.module for scores in results.values() for s in scores}
    missing = [m for pkg in results for m in FAST_TESTS[pkg] if m not in done]
    if missing:
        lines += [
            "",
            "Not measured yet (no run has reached them): " + ", ".join(f"`{m}`" for m in missing) + ".",
        ]
    survivors = [v for scores in results.values() for s in scores for v in s.survivors]
    lines += ["", f"Surviving mutants ({len(survivors)}):", ""]
    for v in survivors:
        lines.append(f"- `{v.module}:{v.line}` {v.operator}: `{v.diff[:220]}`")
    lines += ["", END]
    return "\n".join(lines)


def write_section(path: str | Path, text: str) -> None:
    """Put ``text`` in place of the doc's mutation section (or append it)."""
    p = Path(path)
    doc = p.read_text(encoding="utf-8") if p.exists() else "# Benchmarks\n"
    if BEGIN in doc and END in doc:
        head, rest = doc.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        doc = head + text + tail
    else:
        doc = doc.rstrip("\n") + "\n\n" + text + "\n"
    p.write_text(doc, encoding="utf-8")


def saved_section(path: str | Path) -> str | None:
    """The doc's mutation section, so a full ``scara bench`` rewrite can keep it."""
    p = Path(path)
    doc = p.read_text(encoding="utf-8") if p.exists() else ""
    if BEGIN in doc and END in doc:
        return BEGIN + doc.split(BEGIN, 1)[1].split(END, 1)[0] + END
    return None


_RUN = re.compile(r"`(scara bench mutation [^`]*)` on (\d{4}-\d{2}-\d{2})")
_ROW = re.compile(r"^\| `([^`]+)`(?: \(.*\))? \| (\d+) / (\d+) \| (\d+) \| (\d+) \| [^|]* \| (\d+) \|$")
_SURVIVOR = re.compile(r"^- `([^`:]+):(\d+)` (\S+): `(.*)`$")
_LEFT_OUT = re.compile(r"`([^`]+)` (\d+)")


def parse_section(text: str) -> tuple[list[str], dict[str, ModuleScore]]:
    """The runs and per-module scores of a section written by ``section`` (to merge a partial run)."""
    runs = [f"`{cmd}` on {date}" for cmd, date in _RUN.findall(text)]
    scores: dict[str, ModuleScore] = {}
    for line in text.splitlines():
        if m := _ROW.match(line):
            mod, n, total, k, sv, sec = m.groups()
            scores[mod] = ModuleScore(mod, int(total), int(n), int(k), int(sv), 0, float(sec))
        elif m := _SURVIVOR.match(line):
            mod, ln, op, diff = m.groups()
            if mod in scores:
                scores[mod].survivors.append(Survivor(mod, int(ln), op, diff))
        elif line.startswith("Left out before sampling"):
            for mod, n in _LEFT_OUT.findall(line.split("):", 1)[-1]):
                if mod in scores:
                    scores[mod].annotations = int(n)
    return runs, scores


def _run_packages(run: str) -> list[str]:
    """The packages a run's command measured (its ``--packages``, default all); none for an
    ``--only`` run, which measured some modules only."""
    if " --only " in run:
        return []
    m = re.search(r"--packages (\S+)", run)
    return m[1].strip("`").split(",") if m else list(FAST_TESTS)


def main(args) -> int:
    """The ``scara bench mutation`` command."""
    try:
        import cosmic_ray  # noqa: F401
    except ImportError:
        print(
            "scara bench mutation needs cosmic-ray: pip install 'scara-vibration[mutation]'", file=sys.stderr
        )
        return 2
    packages = [p.strip() for p in args.packages.split(",") if p.strip()]
    unknown = [p for p in packages if p not in FAST_TESTS]
    if unknown:
        print(f"unknown package {unknown[0]!r} (known: {', '.join(FAST_TESTS)})", file=sys.stderr)
        return 2
    only = [m.strip() for m in args.only.split(",") if m.strip()]
    known = {m for pkg in packages for m in FAST_TESTS[pkg]}
    if any(m not in known for m in only):
        print(f"--only: not a module of {', '.join(packages)}: {only}", file=sys.stderr)
        return 2
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    command = f"scara bench mutation --packages {','.join(packages)} --mutants {args.mutants} --seed {seed}"
    command += f" --only {','.join(only)}" if only else ""
    runs: list[str] = []
    previous: dict[str, ModuleScore] = {}
    if args.doc and (only or set(packages) != set(FAST_TESTS)):
        # keep what earlier runs measured of the modules this run does not measure
        old = saved_section(args.doc)
        if old:
            runs, previous = parse_section(old)
            if not only:  # every module of this run's packages is measured afresh
                previous = {
                    m: s for m, s in previous.items() if not any(m in FAST_TESTS[p] for p in packages)
                }
    if not only:  # an earlier run whose packages this one measures afresh no longer stands
        runs = [r for r in runs if not set(_run_packages(r)) <= set(packages)]
    runs = [*runs, f"`{command}` on {datetime.date.today().isoformat()}"]

    def merged(results: dict[str, list[ModuleScore]]) -> dict[str, list[ModuleScore]]:
        fresh = {s.module: s for scores in results.values() for s in scores}
        out: dict[str, list[ModuleScore]] = {}
        for pkg in FAST_TESTS:  # every package measured, by this run or an earlier one
            mods = [m for m in FAST_TESTS[pkg] if m in fresh or m in previous]
            if mods or pkg in packages:
                out[pkg] = [fresh.get(m) or previous[m] for m in mods]
        return out

    def update(results: dict[str, list[ModuleScore]]) -> None:
        if args.doc:
            write_section(args.doc, section(merged(results), runs))

    results = run(
        packages,
        args.mutants,
        seed,
        args.jobs or 1,
        progress=lambda m: print(f"mutation: {m}", file=sys.stderr),
        on_update=update,
        modules=only or None,
    )
    text = section(merged(results), runs)
    if args.doc:
        write_section(args.doc, text)
    print(text)
    return 0
