"""What a study keeps of one simulated move: the residual-vibration figures at one stop."""

from __future__ import annotations

from dataclasses import dataclass

from tools.runners.lockstep import MoveRecord


@dataclass(frozen=True, slots=True)
class MoveOutcome:
    """Amplitude (mm peak to peak), settling (s after completion), commanded completion (s)."""

    amplitude_mm: float
    settling_s: float
    completion_s: float
    settled: bool
    #: Why the configured shaper did not play ("table": a destination with no entry), or "".
    shaper_note: str = ""

    @property
    def time_to_settled_s(self) -> float:
        return self.completion_s + self.settling_s

    @classmethod
    def of(cls, rec: MoveRecord, what: str) -> MoveOutcome:
        """The outcome of ``rec``; a faulted move is an error naming ``what`` was run."""
        if rec.faults:
            raise RuntimeError(f"{what}: {rec.faults}")
        res = rec.residual()
        return cls(res.amplitude_mm, res.settling_s, rec.completion_s, res.settled, rec.shaper_note)


@dataclass(frozen=True, slots=True)
class StopRun:
    """One job of a sweep: which robot, method and belt condition, at which stop, and its outcome."""

    robot: str
    method: str
    condition: str
    stop_counts: int
    outcome: MoveOutcome
