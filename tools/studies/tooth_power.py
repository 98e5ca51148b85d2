"""The tooth-engagement held-out test on the independent plant: power on tooth sets, size on clean ones.

``python -m tools.studies.tooth_power run CASE BASE_SEED N OUT.jsonl [RUNS]``: for seeds BASE_SEED ..
BASE_SEED + N - 1, an independent set (``tests/independent_plant.py``; CASE ``tooth_engagement``,
``none``, ``tooth_engagement+payload_change`` or ``payload_change``; RUNS overrides the number of
runs drawn) is identified and every run's arrival is predicted from its stop position
leave-one-out without and with the sinusoid (``gain.arrival_loo``, what ``diagnose`` compares).
Without a payload, under the baseline dynamics (what ``diagnose`` compares when nothing else is
found); with one, under the payload model fitted with the screening's groups
(``checks.check_payload``; the true groups if it does not nominate) and the grouped map. One JSON
row per set: the screening p (``checks.check_tooth``), every run's squared error under both maps
and the period. The comparison is computed whether or not the screening nominates it, so the
rows give the test's own null rate.

``python -m tools.studies.tooth_power table OUT.jsonl [...]``: per set the p of each test --
``t_log``: the paired t test on ln(RMS ratio) (``gain.paired_test``, the arrival test until
issue 11's second session), ``t_sq``: the paired t test on the differences of squared errors
(``gain.paired_sq_test``, the arrival test since), a Wilcoxon signed-rank test on the log
ratios -- and the gain; then, per case, how many sets each test names (screening p <= 0.05,
test p <= ALPHA_GAIN, gain >= MIN_GAIN) with a one-sided 95 % binomial bound. Not part of CI.

``python -m tools.studies.tooth_power bound RUNS DRAWS SEED``: the Cramer-Rao bound on the
tooth period from RUNS arrival states of the independent plant's model (``make_set``: a nominal
state times U(0.9, 1.1) plus 8 % of the set's amplitude scale per component, all times
1 + m sin(2 pi stop / P + ph), stops 71 counts apart), for the map ``diagnose`` fits (each
coefficient its own quadratic trend and its own sinusoid, one period) with the noise covariance
known: per draw the period's relative standard deviation at the bound, then its median and the
mean over the draws of P(|error| > 3 %) for an unbiased Gaussian estimate of that sd (an
efficient estimator's rate of missing the issue's 3 % on such sets; a real one does worse).

``python -m tools.studies.tooth_power beside SEED [SEED ...]``: why tooth engagement is missed beside
dry friction. For each seed, the independent tooth + friction set and the
same draws with the friction's share set to 0 (every other number drawn alike); the reference is
the friction model fitted on the training runs (``extensions.fit_model``) where there is
friction, Eq. (5) where not. Per set, the held-out arrival test (``gain.paired_sq_test``, what
``diagnose`` decides by) of the quadratic-trend map against: the map with the period searched
leave-one-out (``gain.arrival_loo``, what ``diagnose`` compares), the same map at the true period,
and an oracle that knows the true modulation, period and phase (each left-out run's arrival the
others' mean demodulated, times its own 1 + m sin); and a forecast-encompassing t (the paired t
on each run's sum of (y - yhat_trend) (yhat_sinusoid - yhat_trend), not adopted: see
docs/diagnosis.md).
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats


def run(case: str, base_seed: int, n: int, out_path: str, runs_override: int | None = None) -> None:
    from sim_backend.analysis.diagnosis import checks, extensions, gain
    from sim_backend.analysis.identify import identify, stack_y
    from sim_backend.measurement import read_set
    from tools.studies.bench_diagnosis import load_independent

    mod = load_independent()
    if mod is None:
        raise SystemExit("the independent plant (tests/independent_plant.py) is absent")
    effects = () if case == "none" else tuple(case.split("+"))
    with open(out_path, "a", encoding="utf-8") as out:
        for seed in range(base_seed, base_seed + n):
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                folder = Path(tmp) / "set"
                truth = mod.make_set(folder, seed, effects, runs=runs_override)
                mset = read_set(folder)
            base = identify(mset)
            views = checks.run_views(base)
            ref = extensions.baseline_model(base)
            heavier = None
            if "payload_change" in effects:
                pay = checks.check_payload(base, views, np.random.default_rng(0))
                found = pay.params.get("heavier_runs") if pay.nominated else None
                heavier = frozenset(found) if found else frozenset(truth.payload_runs)
                ref = extensions.fit_model(
                    base, ref.spec.with_effect("payload_change", {"heavier_runs": heavier}), ref
                )
            st = checks.check_tooth(views, np.random.default_rng(0), heavier)
            runs = sorted(base.train + base.test, key=lambda r: (r.stop_counts, r.run))
            y, _ = stack_y(runs)
            _, y_fit = gain.fitted_arrival(base, ref, runs)
            y_no, _ = gain.arrival_loo(base, ref, runs, False, heavier)
            y_yes, periods = gain.arrival_loo(base, ref, runs, True, heavier)

            def sse(yhat: np.ndarray, y: np.ndarray = y) -> list[float]:
                return [float(v) for v in np.sum((y - yhat) ** 2, axis=(1, 2))]

            row = {
                "case": case,
                "seed": seed,
                "runs": len(runs),
                "groups": heavier is not None,
                "screen_p": st.p_value,
                "nominated": bool(st.nominated),
                "sse_no": sse(y_no),
                "sse_yes": sse(y_yes),
                "sse_fit": sse(y_fit),
                # each run's sum of (y - yhat_no) (yhat_yes - yhat_no): the forecast-encompassing
                # statistic (``encompassing``)
                "cross": [float(v) for v in np.sum((y - y_no) * (y_yes - y_no), axis=(1, 2))],
                "period": float(np.median(periods)) if periods else None,
                "true_period": truth.effects.get("tooth_engagement", {}).get("period_counts"),
                "s": round(time.perf_counter() - t0, 1),
            }
            out.write(json.dumps(row) + "\n")
            out.flush()
            print(f"{case} seed {seed}: {len(runs)} runs, {row['s']} s", file=sys.stderr)


def both_tests(row: dict[str, Any]) -> dict[str, float]:
    """The p of each candidate test on one row, and the pooled gain."""
    from sim_backend.analysis.diagnosis import gain

    a, b = np.sqrt(np.array(row["sse_no"])), np.sqrt(np.array(row["sse_yes"]))
    d = np.log(a / b)
    return {
        "t_log": gain.paired_test(a, b)[1],
        "t_sq": gain.paired_sq_test(a, b)[1],
        "wilcoxon": float(stats.wilcoxon(d, alternative="greater").pvalue),
        "gain": 1.0 - math.sqrt(float(np.sum(b**2) / np.sum(a**2))),
    }


def encompassing(cross: Sequence[float]) -> tuple[float, float, float]:
    """(t, one-sided p, p with t / sqrt(2)) of the paired t test on each run's
    c_i = sum (y - yhat_no) (yhat_yes - yhat_no) (Harvey, Leybourne and Newbold's forecast
    encompassing). Its mean is 0 when the sinusoid adds nothing, but the leave-one-out maps make
    c_i and c_j share the product of runs i and j's scatter (run j is in run i's map and i in
    j's): with the near-symmetric weights of a least-squares map the variance of sum c_i is about
    twice what the t test assumes, hence the second p at t / sqrt(2)."""
    c = np.asarray(cross, dtype=float)
    t = float(c.mean() / (c.std(ddof=1) / math.sqrt(c.size)))
    return t, float(stats.t.sf(t, c.size - 1)), float(stats.t.sf(t / math.sqrt(2), c.size - 1))


def upper_bound(k: int, n: int, conf: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of a rate seen k times in n."""
    return 1.0 if k >= n else float(stats.beta.ppf(conf, k + 1, n - k))


def lower_bound(k: int, n: int, conf: float = 0.95) -> float:
    """One-sided Clopper-Pearson lower bound of a rate seen k times in n."""
    return 0.0 if k <= 0 else float(stats.beta.ppf(1 - conf, k, n - k + 1))


def table(paths: list[str]) -> str:
    from sim_backend.analysis.diagnosis.gain import ALPHA_GAIN, MIN_GAIN

    rows = [json.loads(ln) for p in paths for ln in Path(p).read_text(encoding="utf-8").splitlines() if ln]
    lines = [
        "| case | seed | runs | screening p | t_log p | t_sq p | wilcoxon p | gain | period error "
        "| encompassing p; at t / sqrt 2 (rows that carry it) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    named: dict[str, dict[str, int]] = {}
    for r in rows:
        t = both_tests(r)
        err = r["period"] / r["true_period"] - 1 if r.get("period") and r.get("true_period") else None
        enc = ""
        if "cross" in r:
            _, p_enc, p_half = encompassing(r["cross"])
            enc = f" {p_enc:.3g}; {p_half:.3g} |"
        lines.append(
            f"| {r['case']} | {r['seed']} | {r['runs']} | {r['screen_p']:.3g} | {t['t_log']:.3g} | "
            f"{t['t_sq']:.3g} | {t['wilcoxon']:.3g} | {t['gain']:.3f} | "
            f"{'—' if err is None else f'{100 * err:+.1f} %'} |{enc}"
        )
        c = named.setdefault(r["case"], {"sets": 0, "t_log": 0, "t_sq": 0, "wilcoxon": 0, "period": 0})
        c["sets"] += 1
        c["period"] += int(err is not None and abs(err) <= 0.03)
        for k in ("t_log", "t_sq", "wilcoxon"):
            c[k] += int(r["nominated"] and t[k] <= ALPHA_GAIN and t["gain"] >= MIN_GAIN)
    lines += [
        "",
        "| case | sets | named by t_log | named by t_sq | named by wilcoxon | period within 3 % |",
        "|---|---|---|---|---|---|",
    ]
    for case, c in named.items():
        n = c["sets"]

        def cell(k: int, n: int = n, case: str = case) -> str:
            if "tooth" not in case:  # no tooth hidden: a false-finding rate
                return f"{k}/{n} (rate <= {100 * upper_bound(k, n):.1f} %)"
            return f"{k}/{n} (rate >= {100 * lower_bound(k, n):.1f} %)"

        lines.append(
            f"| {case} | {n} | {cell(c['t_log'])} | {cell(c['t_sq'])} | {cell(c['wilcoxon'])} | "
            f"{c['period']}/{n if 'tooth' in case else 0} |"
        )
    return "\n".join(lines)


def arrival_model(rng: np.random.Generator, runs: int) -> dict[str, Any]:
    """One set of the independent plant's arrival model (``make_set``): stops 71 counts apart, the
    nominal state, the scatter's scale, the modulation m, the period and the phase."""
    s = 71.0 * np.arange(runs)
    s = s - s.mean()
    amp = rng.uniform(0.4e-3, 1.2e-3)
    nom = amp * np.array([1.0, rng.uniform(-0.6, 0.6), rng.uniform(-40, 40), rng.uniform(-60, 60)])
    scale = np.array([amp, amp, amp * 100, amp * 100])
    m, period, ph = rng.uniform(0.15, 0.35), rng.uniform(450, 700), rng.uniform(0, 2 * math.pi)
    return {"s": s, "nom": nom, "scale": scale, "m": m, "period": period, "phase": ph}


def period_bound(rng: np.random.Generator, runs: int) -> tuple[float, float]:
    """(relative sd of the period at the Cramer-Rao bound, modulation m) for one drawn set."""
    d = arrival_model(rng, runs)
    s, nom, scale, m, period, ph = (d[k] for k in ("s", "nom", "scale", "m", "period", "phase"))
    x = s / np.ptp(s)
    w = 2 * math.pi / period
    a, b = nom * m * math.sin(ph), nom * m * math.cos(ph)  # x_j = nom_j + a_j cos(w s) + b_j sin(w s)
    info = np.zeros((1 + 4 * 5, 1 + 4 * 5))
    for i in range(runs):
        mod = 1 + m * math.sin(w * s[i] + ph)
        cov = mod**2 * (0.2**2 / 12 * np.outer(nom, nom) + np.diag((0.08 * scale) ** 2))
        dx = np.zeros((4, 1 + 4 * 5))
        dx[:, 0] = (-a * math.sin(w * s[i]) + b * math.cos(w * s[i])) * 2 * math.pi * s[i]  # d/d(1/P)
        for j in range(4):
            dx[j, 1 + 5 * j : 6 + 5 * j] = [1.0, x[i], x[i] ** 2, math.cos(w * s[i]), math.sin(w * s[i])]
        info += dx.T @ np.linalg.solve(cov, dx)
    return math.sqrt(float(np.linalg.inv(info)[0, 0])) * period, m


def coverage(runs: int, draws: int, seed: int) -> str:
    """The leave-one-out period (median of ``checks.best_period`` on each run left out, what
    ``diagnose`` reports) and its jackknife standard error (``diagnosis.jackknife_se``) on arrival
    states drawn from ``arrival_model`` with the plant's scatter: how often the error is within
    3 % and within 1, 2 and 3 standard errors."""
    from sim_backend.analysis.diagnosis import checks, jackknife_se

    rng = np.random.default_rng(seed)
    err, z = [], []
    for _ in range(draws):
        d = arrival_model(rng, runs)
        mod = 1 + d["m"] * np.sin(2 * math.pi * d["s"] / d["period"] + d["phase"])
        u = rng.uniform(0.9, 1.1, (runs, 1))
        x = (d["nom"] * u + 0.08 * d["scale"] * rng.standard_normal((runs, 4))) * mod[:, None]
        keep = [np.arange(runs) != i for i in range(runs)]
        periods = [checks.best_period(d["s"][k], x[k]) for k in keep]
        found = [p for p in periods if p]
        est, se = float(np.median(found)), jackknife_se(found)
        err.append(est / d["period"] - 1)
        z.append(abs(est - d["period"]) / se if se > 0 else math.inf)
    e, zz = np.abs(np.array(err)), np.array(z)
    return (
        f"leave-one-out period, {runs} runs, {draws} draws (seed {seed}): "
        f"within 3 % {np.mean(e <= 0.03):.3f}, median |error| {100 * np.median(e):.2f} %; "
        "within 1, 2, 3 jackknife SE: "
        f"{np.mean(zz <= 1):.3f}, {np.mean(zz <= 2):.3f}, {np.mean(zz <= 3):.3f}"
    )


def bound(runs: int, draws: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    got = np.array([period_bound(rng, runs) for _ in range(draws)])
    sd, m = got[:, 0], got[:, 1]
    lines = [
        f"Cramer-Rao bound on the tooth period, {runs} runs, {draws} draws (seed {seed}):",
        f"  relative sd: median {100 * np.median(sd):.2f} %; P(|error| > 3 %) = "
        f"{np.mean(2 * stats.norm.sf(0.03 / sd)):.3f} for an unbiased Gaussian estimate at the bound",
    ]
    for lo in (0.15, 0.2, 0.25, 0.3):
        sel = (m >= lo) & (m < lo + 0.05)
        lines.append(
            f"  modulation {lo:.2f}-{lo + 0.05:.2f}: median sd {100 * np.median(sd[sel]):.2f} %, "
            f"P(|error| > 3 %) = {np.mean(2 * stats.norm.sf(0.03 / sd[sel])):.3f}"
        )
    return "\n".join(lines)


BESIDE_HEAD = (
    "| seed | runs | m | friction | p searched (gain) | p true period (gain) | p oracle (gain) "
    "| encompassing t (p; p at t / sqrt 2) |\n|---|---|---|---|---|---|---|---|"
)


def beside(seeds: list[int]) -> str:
    """The table of ``beside`` (see the module doc)."""
    from tools.studies.bench_diagnosis import load_independent

    mod = load_independent()
    if mod is None:
        raise SystemExit("the independent plant (tests/independent_plant.py) is absent")
    lines = [BESIDE_HEAD]
    for seed in seeds:
        for with_friction in (True, False):
            lines.append(_beside_row(mod, seed, with_friction))
            print(lines[-1], file=sys.stderr)
    return "\n".join(lines)


def _beside_row(mod: Any, seed: int, with_friction: bool) -> str:
    from sim_backend.analysis.diagnosis import extensions, gain
    from sim_backend.analysis.identify import identify, stack_y
    from sim_backend.measurement import read_set

    drawn = mod.draw_effect

    def draw(effect: str, rng: np.random.Generator) -> dict[str, Any]:
        d: dict[str, Any] = drawn(effect, rng)
        if effect == "coulomb_friction" and not with_friction:
            d["share"] = (0.0, 0.0)
        return d

    mod.draw_effect = draw
    try:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "set"
            truth = mod.make_set(folder, seed, ("tooth_engagement", "coulomb_friction"))
            base = identify(read_set(folder))
    finally:
        mod.draw_effect = drawn
    tooth = truth.effects["tooth_engagement"]
    ref = extensions.baseline_model(base)
    if with_friction:
        ref = extensions.fit_model(base, ref.spec.with_effect("coulomb_friction", {}), ref)
    runs = sorted(base.train + base.test, key=lambda r: (r.stop_counts, r.run))
    y, _ = stack_y(runs)
    stops = np.array([r.stop_counts for r in runs], dtype=float)
    period = float(tooth["period_counts"])
    scale = 1 + tooth["modulation"] * np.sin(2 * math.pi * stops / period + tooth["phase_rad"])
    lin, _ = gain.fitted_arrival(base, ref, runs)
    y_no, _ = gain.arrival_loo(base, ref, runs, False, None)
    y_yes, _ = gain.arrival_loo(base, ref, runs, True, None)
    searched = gain.best_period
    gain.best_period = lambda *a, **k: period
    try:
        y_true, _ = gain.arrival_loo(base, ref, runs, True, None)
    finally:
        gain.best_period = searched
    s = ref.spec.n_states
    pred = lin.copy()
    for i in range(len(runs)):
        keep = np.arange(len(runs)) != i
        pred[i, :s] = np.mean(lin[keep, :s] / scale[keep, None], axis=0) * scale[i]
    y_oracle = extensions.simulate(base, ref, runs, pred)
    cells = []
    for yhat in (y_yes, y_true, y_oracle):
        c = gain.compare("tooth_engagement", base, ref, ref, y_no, yhat, gain.METRIC_ARRIVAL, runs)
        cells.append(f"{c.p_value:.2g} ({c.relative_improvement:.3f})")
    e = y - gain.bounded(y_no)[0]
    cross = np.sum(e * (gain.bounded(y_yes)[0] - gain.bounded(y_no)[0]), axis=(1, 2))
    t, p_enc, p_half = encompassing(cross)
    return (
        f"| {seed} | {len(runs)} | {tooth['modulation']:.3f} | {'yes' if with_friction else 'no'} | "
        f"{' | '.join(cells)} | {t:.2f} ({p_enc:.2g}; {p_half:.2g}) |"
    )


def main(argv: list[str]) -> int:
    if len(argv) in (5, 6) and argv[0] == "run":
        run(argv[1], int(argv[2]), int(argv[3]), argv[4], int(argv[5]) if len(argv) == 6 else None)
        return 0
    if len(argv) == 4 and argv[0] in ("bound", "coverage"):
        print((bound if argv[0] == "bound" else coverage)(int(argv[1]), int(argv[2]), int(argv[3])))
        return 0
    if len(argv) >= 2 and argv[0] == "beside":
        print(beside([int(a) for a in argv[1:]]))
        return 0
    if len(argv) >= 2 and argv[0] == "table":
        print(table(argv[1:]))
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
