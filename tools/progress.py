"""Progress of long work on standard error: updated in place on a terminal, and one line every few
seconds when standard error is a file or a pipe (a CI log, ``2> log``); nothing with ``quiet``."""

from __future__ import annotations

import sys
import time
from typing import TextIO

PROGRESS_INTERVAL_S = 5.0  # seconds between lines when standard error is not a terminal


class Progress:
    """``progress(done, total)``: the callback ``tools.studies.parallel.map_jobs`` takes."""

    def __init__(
        self,
        label: str,
        unit: str = "runs",
        *,
        quiet: bool = False,
        interval_s: float = PROGRESS_INTERVAL_S,
        stream: TextIO | None = None,
    ) -> None:
        self.label = label
        self.unit = unit
        self.quiet = quiet
        self.interval_s = interval_s
        self.stream = stream
        self.t0 = time.monotonic()
        self.last: float | None = None

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        stream = self.stream or sys.stderr
        now = time.monotonic()
        elapsed = now - self.t0
        text = f"  {self.label}: {done}/{total} {self.unit} ({elapsed:.0f} s)"
        try:
            tty = stream.isatty()
        except (AttributeError, ValueError):
            tty = False
        if tty:
            print("\r" + text, end="" if done < total else "\n", file=stream, flush=True)
            return
        if done >= total or done == 1 or self.last is None or now - self.last >= self.interval_s:
            print(text, file=stream, flush=True)
            self.last = now
