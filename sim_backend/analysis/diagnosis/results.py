"""Typed results of a diagnosis: screening statistics, held-out comparisons, findings (frozen dataclasses).

The spec's JSON (docs/measurement-format.md) is produced from these by ``Diagnosis.as_json``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_backend.analysis.identify import Identification

EFFECTS = ("tooth_engagement", "coulomb_friction", "cubic_stiffness", "extra_mode", "payload_change")


@dataclass(frozen=True)
class Statistic:
    """A screening statistic of one effect: it may nominate the effect, it never decides it."""

    effect: str
    name: str  # what is computed
    value: float
    unit: str
    p_value: float
    null: str  # the null distribution the p-value comes from
    effect_size: float
    effect_size_name: str
    nominated: bool
    params: Mapping[str, Any] = field(default_factory=dict)  # what the extension starts from
    note: str = ""
    plot: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True)
class Comparison:
    """Held-out comparison of an extended model against a reference model, run by run."""

    effect: str  # the effect added (or "combined")
    reference: tuple[str, ...]  # effects already in the reference model
    extended: tuple[str, ...]
    metric: str
    runs: tuple[int, ...]
    err_reference: tuple[float, ...]  # per held-out run RMS error, rad
    err_extended: tuple[float, ...]
    rms_reference: float  # rad, over all held-out runs and both channels
    rms_extended: float
    test: str
    statistic: float
    p_value: float
    significant: bool
    belts_reference: Mapping[str, float] = field(default_factory=dict)
    belts_extended: Mapping[str, float] = field(default_factory=dict)
    params: Mapping[str, Any] = field(default_factory=dict)  # fitted parameters of the extension
    diverged_runs: tuple[int, ...] = ()  # held-out runs the extended model's simulation lost
    rms_signal: float = 0.0  # rad, the held-out runs' motion about each run's mean (both channels)
    single_split_p: float | None = None  # where the rotated test decided: the single split's p

    @property
    def signal_share(self) -> float:
        """The RMS error removed, as a share of the held-out motion's RMS (0 without a signal)."""
        if not self.rms_signal or not np.isfinite(self.rms_reference):
            return 0.0
        return float((self.rms_reference - self.rms_extended) / self.rms_signal)

    @property
    def relative_improvement(self) -> float:
        if not self.rms_reference or not np.isfinite(self.rms_reference):
            return 0.0
        return float((self.rms_reference - self.rms_extended) / self.rms_reference)

    @property
    def baseline_shift(self) -> dict[str, float]:
        """Relative change of c1, c2, k1, k2 when the effect is added to the reference model."""
        return {
            k: float(self.belts_extended[k] / self.belts_reference[k] - 1)
            for k in ("c1", "c2", "k1", "k2")
            if k in self.belts_extended and self.belts_reference.get(k)
        }


@dataclass(frozen=True)
class Finding:
    effect: str
    confidence: float
    params: Mapping[str, Any]
    evidence: str
    screening: Statistic
    comparison: Comparison

    def as_json(self) -> dict[str, Any]:
        return {
            "effect": self.effect,
            "confidence": round(self.confidence, 6),
            "params": _plain(self.params),
            "evidence": self.evidence,
        }


@dataclass(frozen=True)
class HeldOutPredictions:
    """The held-out runs as measured, under the baseline and under the combined extension (the
    predictions of the combined comparison; the report's figures)."""

    runs: tuple[int, ...]
    t_s: np.ndarray
    measured: np.ndarray  # (runs, n, 2) rad
    baseline: np.ndarray
    extended: np.ndarray
    dt: float


@dataclass(frozen=True)
class Diagnosis:
    baseline: Identification
    findings: tuple[Finding, ...]
    statistics: tuple[Statistic, ...]  # every screening statistic, nominated or not
    comparisons: tuple[Comparison, ...]  # every held-out comparison tried
    combined: Comparison | None  # the combined extension of all findings against the baseline
    extended_params: Mapping[str, Any]
    fit_baseline: float
    fit_extended: float
    held_out: HeldOutPredictions | None = None

    @property
    def gain(self) -> Comparison | None:
        return self.combined

    def as_json(self) -> dict[str, Any]:
        b = self.baseline.belts
        c = self.combined
        return {
            "baseline": {
                "params": {"c1": b.c1, "c2": b.c2, "k1": b.k1, "k2": b.k2},
                "fit_percent": round(self.fit_baseline, 3),
            },
            "findings": [f.as_json() for f in self.findings],
            "extended": {
                "effects": [f.effect for f in self.findings],
                "params": _plain(self.extended_params),
                "fit_percent": round(self.fit_extended, 3),
            },
            "gain": {
                "metric": c.metric if c else "no held-out runs",
                "baseline": c.rms_reference if c else float("nan"),
                "extended": c.rms_extended if c else float("nan"),
                "relative_improvement": round(c.relative_improvement, 6) if c else 0.0,
                "signal_share": float(f"{c.signal_share:.4g}") if c else 0.0,
                "test": c.test if c else "",
                "p_value": c.p_value if c else 1.0,
            },
        }


def _plain(d: Any) -> Any:
    """JSON-ready copy: mappings to dicts, arrays and tuples to lists, floats to 6 significant digits."""
    if isinstance(d, Mapping):
        return {str(k): _plain(v) for k, v in d.items()}
    if isinstance(d, list | tuple | frozenset | set | np.ndarray):
        items = sorted(d) if isinstance(d, frozenset | set) else list(d)
        return [_plain(v) for v in items]
    if isinstance(d, bool | int | np.integer):
        return int(d) if not isinstance(d, bool) else d
    if isinstance(d, float | np.floating):
        return float(f"{float(d):.6g}")
    return d
