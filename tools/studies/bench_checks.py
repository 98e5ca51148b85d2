"""``scara bench checks``: the diagnosis' screening statistics, vectorised, against the loop forms
they replaced (issue 18), as ratios measured in one run (a shared, noisy machine: never a timed
test). The loop forms live here, once: ``tests/test_vectorised_checks.py`` checks the vectorised
ones give their results."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sim_backend.analysis.diagnosis import checks


def loop_best_split(d: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The former ``checks._best_split``: one Python iteration per cut, slice means."""
    order = np.sort(d)
    total = np.sum((d - d.mean()) ** 2)
    if total == 0:
        return 0.0, float(d[0]), np.zeros(d.size, dtype=int)
    best, cut = 0.0, order[0]
    for k in range(1, d.size):
        a, b = order[:k], order[k:]
        between = k * (a.mean() - d.mean()) ** 2 + (d.size - k) * (b.mean() - d.mean()) ** 2
        if between / total > best:
            best, cut = between / total, 0.5 * (order[k - 1] + order[k])
    return float(best), float(cut), (d > cut).astype(int)


def einsum_share(q: np.ndarray, resid: np.ndarray) -> np.ndarray:
    """The former ``checks._share``: one einsum over (freqs, runs, basis) x (perms, runs, features)."""
    proj = np.einsum("fnk,mnj->mfkj", q, resid)
    num = np.sum(proj**2, axis=2)
    den = np.sum(resid**2, axis=1)[:, None, :]
    den[den == 0] = 1.0
    return np.asarray(np.mean(num / den, axis=2))


def _best_of(fn: Callable[[], object], repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_checks(permutations: int = checks.PERMUTATIONS) -> dict:
    rng = np.random.default_rng(0)
    rows = []
    for n in (12, 48, 192):
        x = rng.standard_normal((permutations, n))
        before = _best_of(lambda x=x: [loop_best_split(r)[0] for r in x])
        after = _best_of(lambda x=x: checks._best_split_shares(x))
        rows.append({"statistic": "best-split null", "runs": n, "before_s": before, "after_s": after})
        q = rng.standard_normal((200, n, 2))
        resid = rng.standard_normal((permutations, n, 4))
        before = _best_of(lambda q=q, r=resid: einsum_share(q, r))
        after = _best_of(lambda q=q, r=resid: checks._share(q, r))
        rows.append(
            {"statistic": "sinusoid share, 200 periods", "runs": n, "before_s": before, "after_s": after}
        )
    for r in rows:
        r["ratio"] = r["before_s"] / r["after_s"] if r["after_s"] > 0 else float("inf")
    return {"permutations": permutations, "rows": rows}
