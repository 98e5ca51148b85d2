"""``scara bench diagnosis``: detection rates of ``scara diagnose`` on sets of two generators.

Generators: this project's simulator (``tools.studies.record``, the closed-loop move on
``sim_backend``'s plant, with torques recorded) and the independent plant of the test suite
(``tests/independent_plant.py``: Eq. (5) in absolute coordinates by ``solve_ivp``, only the
format's required columns, arrival states scattered independently of stop position). The
independent plant is loaded from the repository's ``tests/`` folder by file path; an installed
package has no tests folder, and the bench then says so and runs the simulator's cases only.

Per case (no effect, each effect alone, some pairs) and seed: one set is generated into a
temporary folder, its truth kept in memory, and the folder diagnosed. Scored: whether every true
effect is named, how many findings are false, the parameter errors, the held-out gain and the
time. Seeds are ``base_seed + k``; the table in docs/diagnosis.md names the command that printed it.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import multiprocessing
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

FRICTION = "coulomb_friction"
INDEPENDENT_PATH = Path(__file__).resolve().parents[2] / "tests" / "independent_plant.py"
SINGLES = ("tooth_engagement", "coulomb_friction", "cubic_stiffness", "extra_mode", "payload_change")
PAIRS = (
    ("tooth_engagement", "coulomb_friction"),
    ("tooth_engagement", "payload_change"),
    ("payload_change", "extra_mode"),
    ("coulomb_friction", "cubic_stiffness"),
    ("cubic_stiffness", "extra_mode"),
)
CASES: tuple[tuple[str, ...], ...] = ((),) + tuple((e,) for e in SINGLES) + PAIRS
GENERATORS = ("independent", "simulator")
TARGETS = {
    "named": 0.95,  # every effect named in >= 95 % of sets
    "false": 0.05,  # false findings in <= 5 % of sets
    "clean": 0.95,  # clean sets clean in >= 95 %
    "gain": 0.2,  # held-out gain >= 0.2 on every set with a finding
    "tooth_period": 0.03,  # tooth period within 3 %
}


def load_independent() -> ModuleType | None:
    """The independent plant from the repository's tests folder, or None if it is absent."""
    if "independent_plant" in sys.modules:
        return sys.modules["independent_plant"]
    if not INDEPENDENT_PATH.is_file():
        return None
    spec = importlib.util.spec_from_file_location("independent_plant", INDEPENDENT_PATH)
    if spec is None or spec.loader is None:
        return None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["independent_plant"] = mod  # dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


SIMULATOR_POSITIONS = 32  # 2272 counts: >= 3.2 cycles of the longest tooth period drawn
SIMULATOR_PAIR_POSITIONS = 40  # a payload splits the runs in two groups, each must show the tooth period
SIMULATOR_RECORD_S = 0.8
SIMULATOR_NOISE_MM = 0.002  # laser noise at the 0.3 m radius: 6.7 micro-radians on each channel


@dataclass(frozen=True)
class Job:
    generator: str
    effects: tuple[str, ...]
    seed: int
    noise_mm: float = SIMULATOR_NOISE_MM  # the simulator's laser noise


def draw_simulator_effect(effect: str, rng: np.random.Generator) -> dict[str, Any]:
    """Random strength of one effect of the simulator, as ``RecordOptions`` fields (the ranges of
    tests/test_diagnose.py, which draws from here)."""
    if effect == "tooth_engagement":
        return {
            "tooth_strength_nm": rng.uniform(0.015, 0.03),
            "tooth_period_counts": rng.uniform(450, 700),
            "tooth_phase_rad": rng.uniform(0, 2 * math.pi),
        }
    if effect == "coulomb_friction":
        joint = int(rng.integers(2))
        f = rng.uniform(0.0012, 0.002) if joint == 0 else rng.uniform(0.002, 0.003)
        return {"coulomb_nm": (f, 0.0) if joint == 0 else (0.0, f)}
    if effect == "cubic_stiffness":
        return {"cubic_stiffness": rng.uniform(8e4, 1.5e5)}
    if effect == "extra_mode":
        return {
            "extra_mode_hz": rng.uniform(45, 80),
            "extra_mode_damping": rng.uniform(0.01, 0.04),
            "extra_mode_gain": rng.uniform(1.5e-6, 3e-6),
        }
    if effect == "payload_change":
        return {"payload_kg": rng.uniform(0.05, 0.2), "payload_fraction": rng.uniform(0.3, 0.7)}
    raise ValueError(f"unknown effect {effect}")


def simulator_options(effects: tuple[str, ...], seed: int, noise_mm: float = SIMULATOR_NOISE_MM) -> Any:
    """The ``RecordOptions`` of one simulator set: effects drawn from ``seed``."""
    from tools.studies.record import RecordOptions

    rng = np.random.default_rng(seed)
    opts: dict[str, Any] = {}
    for e in effects:
        opts |= draw_simulator_effect(e, rng)
    return RecordOptions(
        positions=SIMULATOR_PAIR_POSITIONS if len(effects) > 1 else SIMULATOR_POSITIONS,
        record_s=SIMULATOR_RECORD_S,
        seed=int(rng.integers(1000)),
        noise_mm=noise_mm,
        workers=1,
        **opts,
    )


def _simulator_set(
    folder: Path, effects: tuple[str, ...], seed: int, noise_mm: float = SIMULATOR_NOISE_MM
) -> dict[str, Any]:
    """A set from ``scara record``'s machinery (the truth kept in memory, never in the folder)."""
    from tools.studies.record import record_set, record_truth, robot_for

    options = simulator_options(effects, seed, noise_mm)
    record_set(options, folder)
    truth = record_truth(options)
    out: dict[str, Any] = {"noise_rad": noise_mm / (robot_for(options).laser_radius_m * 1000.0)}
    if "tooth_engagement" in effects:
        out["period_counts"] = options.tooth_period_counts
    if "coulomb_friction" in effects:
        out["friction_nm"] = list(options.coulomb_nm)
    if "cubic_stiffness" in effects:
        out["kappa_per_rad2"] = options.cubic_stiffness
    if "extra_mode" in effects:
        out["frequency_hz"] = options.extra_mode_hz
    if "payload_change" in effects:
        out["mass_kg"] = options.payload_kg
        out["payload_runs"] = truth["payload_runs"]
    return out


def _independent_set(folder: Path, effects: tuple[str, ...], seed: int) -> dict[str, Any]:
    mod = load_independent()
    if mod is None:
        raise RuntimeError(f"the independent plant {INDEPENDENT_PATH} is absent")
    truth = mod.make_set(folder, seed, effects)
    e = truth.effects
    out: dict[str, Any] = {
        "runs": truth.shape.runs,
        "dt": truth.shape.dt,
        "record_s": truth.shape.record_s,
        "belts": dict(truth.belts),
        "noise_rad": truth.shape.noise_rad,
    }
    if "tooth_engagement" in e:
        out["period_counts"] = e["tooth_engagement"]["period_counts"]
    if "coulomb_friction" in e:
        out["friction_nm"] = e["coulomb_friction"]["friction_nm"]
    if "cubic_stiffness" in e:
        out["kappa_per_rad2"] = e["cubic_stiffness"]["kappa_per_rad2"]
    if "extra_mode" in e:
        out["frequency_hz"] = e["extra_mode"]["frequency_hz"]
    if "payload_change" in e:
        out["mass_kg"] = e["payload_change"]["mass_kg"]
        out["payload_runs"] = truth.payload_runs
    return out


def param_errors(doc: dict[str, Any], truth: dict[str, Any]) -> dict[str, float]:
    """Relative errors of the named effects' parameters against the truth."""
    found = {f["effect"]: f["params"] for f in doc["findings"]}
    err: dict[str, float] = {}
    if "tooth_engagement" in found and "period_counts" in truth:
        err["tooth_period"] = abs(found["tooth_engagement"]["period_counts"] / truth["period_counts"] - 1)
    if "coulomb_friction" in found and "friction_nm" in truth:
        t = truth["friction_nm"]
        j = int(np.argmax(t))
        est = [
            found["coulomb_friction"]["friction_nm"]["theta2"],
            found["coulomb_friction"]["friction_nm"]["thetat"],
        ]
        err["friction"] = abs(est[j] / t[j] - 1)
    if "cubic_stiffness" in found and "kappa_per_rad2" in truth:
        err["kappa"] = abs(found["cubic_stiffness"]["kappa_per_rad2"] / truth["kappa_per_rad2"] - 1)
    if "extra_mode" in found and "frequency_hz" in truth:
        err["extra_frequency"] = abs(found["extra_mode"]["frequency_hz"] / truth["frequency_hz"] - 1)
    if "payload_change" in found and "mass_kg" in truth:
        err["payload_mass"] = abs(found["payload_change"]["mass_difference_kg"] / truth["mass_kg"] - 1)
    return err


def run_job(job: Job) -> dict[str, Any]:
    """Generate one set, diagnose it, score it (module level: runs in worker processes)."""
    from sim_backend.analysis.diagnosis import diagnose
    from sim_backend.analysis.diagnosis.gain import METRIC_DYNAMICS
    from sim_backend.measurement import read_set

    with tempfile.TemporaryDirectory(prefix="scara-bench-diag-") as tmp:
        folder = Path(tmp) / "set"
        t0 = time.perf_counter()
        if job.generator == "independent":
            truth = _independent_set(folder, job.effects, job.seed)
        else:
            truth = _simulator_set(folder, job.effects, job.seed, job.noise_mm)
        t1 = time.perf_counter()
        false_gain, false_p = 0.0, 1.0
        hidden: dict[str, dict[str, float]] = {}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            try:
                diag = diagnose(read_set(folder))
                doc = diag.as_json()
                error = ""
                # how close a false finding came: the best held-out gain and p of an effect not hidden
                wrong = [c for c in diag.comparisons if c.effect not in job.effects]
                false_gain = max((c.relative_improvement for c in wrong), default=0.0)
                false_p = min((c.p_value for c in wrong), default=1.0)
                # how close a miss came: each hidden effect's best comparison (gain, p)
                for e in job.effects:
                    mine = [c for c in diag.comparisons if c.effect == e]
                    if mine:
                        best = max(mine, key=lambda c: c.relative_improvement)
                        hidden[e] = {"gain": float(best.relative_improvement), "p": float(best.p_value)}
                        if "noise_rad" in truth and best.rms_reference > 0:  # the most it could gain
                            hidden[e]["ceiling"] = 1.0 - truth["noise_rad"] / best.rms_reference
                            hidden[e]["reference"] = "+".join(best.reference)
            except (ValueError, np.linalg.LinAlgError) as exc:
                doc = {"findings": [], "gain": {"relative_improvement": 0.0}}
                error = str(exc)
        t2 = time.perf_counter()
    named = {f["effect"] for f in doc["findings"]}
    # the dry friction's smoothing, a fitted parameter (the simulator's truth 1e-3 rad/s in tanh
    # form, the independent plant's 2e-4 in v / sqrt(v^2 + eps^2) form)
    eps = [f["params"]["friction_smoothing_rad_s"] for f in doc["findings"] if f["effect"] == FRICTION]
    g = doc["gain"]
    # The largest held-out gain any model can show on the dynamics metric: an exact model still
    # leaves the laser noise (sd noise_rad on each channel), so 1 - noise / baseline RMS.
    ceiling = None
    if g.get("baseline") and "noise_rad" in truth and g.get("metric") == METRIC_DYNAMICS:
        ceiling = 1.0 - truth["noise_rad"] / g["baseline"]
    base_err = {}
    if "belts" in truth and "baseline" in doc:
        b = doc["baseline"]["params"]
        base_err = {k: b[k] / truth["belts"][k] - 1 for k in ("c1", "c2", "k1", "k2")}
    return {
        "generator": job.generator,
        "effects": list(job.effects),
        "seed": job.seed,
        "named": sorted(named),
        "all_named": set(job.effects) <= named,
        "false": sorted(named - set(job.effects)),
        "gain": float(doc["gain"]["relative_improvement"]),
        "gain_rms_rad": [g.get("baseline"), g.get("extended")],
        "noise_rad": truth.get("noise_rad"),
        "gain_ceiling": ceiling,
        "false_gain_max": float(false_gain),
        "false_p_min": float(false_p),
        "hidden_best": hidden,
        "errors": param_errors(doc, truth),
        "friction_eps_rad_s": float(eps[0]) if eps else None,
        "baseline_errors": base_err,
        "generate_s": round(t1 - t0, 2),
        "diagnose_s": round(t2 - t1, 2),
        "error": error,
        "warnings": sorted({f"{Path(w.filename).name}:{w.lineno}: {w.message}" for w in caught}),
        "shape": {k: truth[k] for k in ("runs", "dt", "record_s") if k in truth},
    }


def _pool(workers: int) -> ProcessPoolExecutor:
    """Worker processes started fresh with single-threaded BLAS (2 workers share 2 cores)."""
    old = os.environ.get("OPENBLAS_NUM_THREADS")
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    finally:
        if old is None:
            del os.environ["OPENBLAS_NUM_THREADS"]
        else:
            os.environ["OPENBLAS_NUM_THREADS"] = old


def bench_diagnosis(
    seeds: int,
    generators: tuple[str, ...] = GENERATORS,
    base_seed: int = 1000,
    workers: int = 2,
    progress: Callable[[str], None] | None = None,
    simulator_seeds: int | None = None,
    partial: Callable[[dict[str, Any]], None] | None = None,
    cases: tuple[tuple[str, ...], ...] = CASES,
    simulator_noise_mm: float = SIMULATOR_NOISE_MM,
) -> dict[str, Any]:
    """Every case on every generator for ``seeds`` seeds: the rows and the summary per case."""
    notes = []
    gens = list(generators)
    if "independent" in gens and load_independent() is None:
        gens.remove("independent")
        notes.append(
            f"independent plant absent ({INDEPENDENT_PATH}): not run (an installed package has no tests/)"
        )
    per_gen = {"independent": seeds, "simulator": seeds if simulator_seeds is None else simulator_seeds}
    # seed-major order: a sweep stopped early has covered every case about equally
    jobs = [
        Job(g, case, base_seed + k, simulator_noise_mm)
        for k in range(max(per_gen[g] for g in gens))
        for g in gens
        for case in cases
        if k < per_gen[g]
    ]
    rows = []
    t0 = time.perf_counter()

    def doc_of(rows: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "seeds": seeds,
            "seeds_per_generator": {g: per_gen[g] for g in gens},
            "base_seed": base_seed,
            "simulator_noise_mm": simulator_noise_mm,
            "generators": gens,
            "notes": notes + ([f"partial: {len(rows)} of {len(jobs)} sets"] if len(rows) < len(jobs) else []),
            "wall_s": round(time.perf_counter() - t0, 1),
            "summary": summarize(rows),
            "targets": TARGETS,
            "rows": rows,
        }

    with _pool(workers) as pool:
        for row in pool.map(run_job, jobs):
            rows.append(row)
            if partial:
                partial(doc_of(rows))
            if progress:
                progress(
                    f"{len(rows)}/{len(jobs)} {row['generator']} {'+'.join(row['effects']) or 'none'} "
                    f"seed {row['seed']}: named {row['named']} gain {row['gain']:.2f} ({row['diagnose_s']} s)"
                )
    return doc_of(rows)


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    keys = sorted(
        {(r["generator"], tuple(r["effects"])) for r in rows}, key=lambda k: (k[0], len(k[1]), k[1])
    )
    for gen, effects in keys:
        sel = [r for r in rows if r["generator"] == gen and tuple(r["effects"]) == effects]
        n = len(sel)
        with_finding = [r for r in sel if r["named"]]
        gains = [r["gain"] for r in with_finding]
        errs: dict[str, list[float]] = {}
        for r in sel:
            for k, v in r["errors"].items():
                errs.setdefault(k, []).append(v)
        out.append(
            {
                "generator": gen,
                "effects": list(effects),
                "sets": n,
                "named_rate": sum(r["all_named"] for r in sel) / n if effects else None,
                "per_effect_rate": {e: sum(e in r["named"] for r in sel) / n for e in effects},
                "clean_rate": sum(not r["named"] for r in sel) / n if not effects else None,
                "false_sets_rate": sum(bool(r["false"]) for r in sel) / n,
                "false_per_set": sum(len(r["false"]) for r in sel) / n,
                "false_names": sorted({e for r in sel for e in r["false"]}),
                "gain_median": float(np.median(gains)) if gains else None,
                "gain_worst": float(np.min(gains)) if gains else None,
                "param_error_median": {k: float(np.median(v)) for k, v in errs.items()},
                "param_error_worst": {k: float(np.max(v)) for k, v in errs.items()},
                "diagnose_s_median": float(np.median([r["diagnose_s"] for r in sel])),
                "diagnose_s_max": float(np.max([r["diagnose_s"] for r in sel])),
                "false_gain_max": max(r.get("false_gain_max", 0.0) for r in sel),
                "false_p_min": min(r.get("false_p_min", 1.0) for r in sel),
                "baseline_k_error_worst": max(
                    (abs(r["baseline_errors"][k]) for r in sel if r.get("baseline_errors") for k in KS),
                    default=None,
                ),
                "friction_eps_rad_s": sorted(
                    r["friction_eps_rad_s"] for r in sel if r.get("friction_eps_rad_s") is not None
                ),
                "sets_with_warnings": sum(bool(r.get("warnings")) for r in sel),
                "errors": [r["error"] for r in sel if r["error"]],
                "failed_seeds": [r["seed"] for r in sel if (effects and not r["all_named"]) or r["false"]],
                "low_gain": [
                    {"seed": r["seed"], "gain": r["gain"], "ceiling": r.get("gain_ceiling")}
                    for r in with_finding
                    if r["gain"] < TARGETS["gain"]
                ],
            }
        )
    return out


MIN_GAIN_NOTE = "0.02 and p <= 0.01: gain.MIN_GAIN, gain.ALPHA_GAIN"
KS = ("k1", "k2")


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f} %"


def write_table(path: str | Path, doc: dict[str, Any], command: str) -> None:
    """Replace (or append) the detection-rate section of docs/diagnosis.md."""
    lines = [
        "## Detection rates (`scara bench diagnosis`)",
        "",
        f"Printed by `{command}` (seeds per case: "
        + ", ".join(f"{g} {n}" for g, n in doc["seeds_per_generator"].items())
        + f", from seed {doc['base_seed']}; wall {doc['wall_s']} s). Targets on the independent "
        "generator: every effect named in >= 95 % of sets, false findings in <= 5 % of sets, clean "
        "sets clean in >= 95 %, held-out gain >= 0.2 on every set with a finding, tooth period within 3 %. "
        "'Best false gain': the largest held-out gain (relative_improvement) of any comparison of an "
        "effect that was not hidden, those rejected as physically implausible included, and the "
        "smallest p of one (a false finding needs gain >= "
        f"{MIN_GAIN_NOTE}).",
        "",
    ]
    lines += [f"Note: {n}" for n in doc["notes"]] + ([""] if doc["notes"] else [])
    lines += [
        "| generator | effects | sets | named (all) | per effect | clean | sets with a false finding | "
        "false per set | best false gain (min p) | gain median | gain worst | "
        "parameter error median (worst) | diagnose s median (max) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in doc["summary"]:
        per = ", ".join(f"{k.split('_')[0]} {_pct(v)}" for k, v in s["per_effect_rate"].items())
        pe = ", ".join(
            f"{k} {100 * v:.1f} % ({100 * s['param_error_worst'][k]:.1f} %)"
            for k, v in s["param_error_median"].items()
        )
        false = _pct(s["false_sets_rate"]) + (f" ({', '.join(s['false_names'])})" if s["false_names"] else "")
        gm = "—" if s["gain_median"] is None else f"{s['gain_median']:.2f}"
        gw = "—" if s["gain_worst"] is None else f"{s['gain_worst']:.2f}"
        lines.append(
            f"| {s['generator']} | {' + '.join(s['effects']) or 'none'} | {s['sets']} | "
            f"{_pct(s['named_rate'])} | "
            f"{per or '—'} | {_pct(s['clean_rate'])} | {false} | {s['false_per_set']:.2f} | "
            f"{s['false_gain_max']:.3f} ({s['false_p_min']:.2g}) | {gm} | {gw} | "
            f"{pe or '—'} | {s['diagnose_s_median']:.1f} ({s['diagnose_s_max']:.1f}) |"
        )
    eps = [s for s in doc["summary"] if s.get("friction_eps_rad_s")]
    if eps:
        lines += [
            "",
            "The dry friction's smoothing eps (rad/s), a fitted parameter, where friction is named "
            "(truth: the simulator's 1e-3 in tanh(v / eps), the independent plant's 2e-4 in "
            "v / sqrt(v^2 + eps^2)): median (least, most):",
            "",
        ]
        for s in eps:
            v = s["friction_eps_rad_s"]
            lines.append(
                f"- {s['generator']} {' + '.join(s['effects'])}: {np.median(v):.3g} "
                f"({v[0]:.3g}, {v[-1]:.3g}) over {len(v)} sets"
            )
    low = [(s, x) for s in doc["summary"] for x in s.get("low_gain", ())]
    if low:
        lines += [
            "",
            "Sets with a finding and a held-out gain below 0.2, with the largest gain any model could show "
            "there (1 - laser noise / baseline held-out RMS; only for the dynamics metric):",
            "",
        ]
        for s, x in low:
            ceil = "—" if x["ceiling"] is None else f"{x['ceiling']:.3f}"
            case = " + ".join(s["effects"]) or "none"
            lines.append(f"- {s['generator']} {case} seed {x['seed']}: gain {x['gain']:.3f}, ceiling {ceil}")
    lines.append("")
    text = "\n".join(lines)
    p = Path(path)
    old = p.read_text(encoding="utf-8") if p.exists() else "# Diagnosis\n"
    marker = "## Detection rates (`scara bench diagnosis`)"
    if marker in old:
        head, _, rest = old.partition(marker)
        nxt = rest.find("\n## ")
        tail = rest[nxt + 1 :] if nxt >= 0 else ""
        new = head + text + ("\n" + tail if tail else "")
    else:
        new = old.rstrip("\n") + "\n\n" + text
    p.write_text(new, encoding="utf-8")


def parse_cases(text: str | None) -> tuple[tuple[str, ...], ...]:
    """``--cases`` as cases: comma-separated, ``none`` for the clean case, ``a+b`` for a pair,
    ``singles`` and ``pairs`` for the bench's own; default every case."""
    if not text:
        return CASES
    out: list[tuple[str, ...]] = []
    for item in text.split(","):
        item = item.strip()
        if item == "singles":
            out += [(e,) for e in SINGLES]
        elif item == "pairs":
            out += list(PAIRS)
        elif item == "none":
            out.append(())
        else:
            case = tuple(item.split("+"))
            bad = [e for e in case if e not in SINGLES]
            if bad:
                raise ValueError(f"unknown effect {bad[0]!r} (known: {', '.join(SINGLES)})")
            out.append(case)
    return tuple(dict.fromkeys(out))


def run_cli(args: argparse.Namespace, doc_path: Path | None) -> int:
    """The ``scara bench diagnosis`` command: run, write the table into ``doc_path`` (if given),
    print JSON or a line."""
    from tools.errors import UserError

    if not 1 <= args.seeds <= 1000:
        raise UserError(f"--seeds must be between 1 and 1000, got {args.seeds}")
    sim_seeds = args.seeds if args.simulator_seeds is None else args.simulator_seeds
    gens = tuple(args.generators.split(",")) if args.generators else GENERATORS
    if any(g not in GENERATORS for g in gens):
        raise UserError(f"--generators takes {', '.join(GENERATORS)}, got {args.generators}")
    try:
        cases = parse_cases(args.cases)
    except ValueError as exc:
        raise UserError(f"--cases: {exc}") from exc
    command = f"scara bench diagnosis --seeds {args.seeds}"
    if sim_seeds != args.seeds:
        command += f" --simulator-seeds {sim_seeds}"
    if args.generators:
        command += f" --generators {args.generators}"
    if args.cases:
        command += f" --cases {args.cases}"
    if args.base_seed != 1000:
        command += f" --base-seed {args.base_seed}"
    if args.simulator_noise_mm != SIMULATOR_NOISE_MM:
        command += f" --simulator-noise-mm {args.simulator_noise_mm:g}"
    workers = 2 if args.jobs is None else args.jobs
    if not 1 <= workers <= 8:
        raise UserError(f"--jobs must be between 1 and 8, got {workers}")
    doc = bench_diagnosis(
        args.seeds,
        generators=gens,
        workers=workers,
        base_seed=args.base_seed,
        cases=cases,
        simulator_noise_mm=args.simulator_noise_mm,
        progress=lambda m: print(f"bench diagnosis: {m}", file=sys.stderr),
        simulator_seeds=sim_seeds,
        # a sweep stopped early leaves its table
        partial=(lambda d: _write(doc_path, d, command)) if doc_path else None,
    )
    for note in doc["notes"]:
        print(f"scara bench diagnosis: {note}", file=sys.stderr)
    if doc_path is None:
        print(json.dumps(doc["summary"], indent=1))
        return 0
    _write(doc_path, doc, command)
    print(json.dumps(doc["summary"], indent=1) if args.json else f"wrote {doc_path}")
    return 0


def _write(doc_path: Path, doc: dict[str, Any], command: str) -> None:
    write_table(doc_path, doc, command)
    with open(doc_path.with_name("diagnosis-bench.json"), "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
