"""The "table" shaper: an off-line command per destination, played tick by tick (issue 17).

A table (``[[shaper.table]]``, ``controller.config.TableEntry``) holds, for each destination
it was designed for, the move from a start to a target as every axis's jerk at every tick,
designed off-line (``tools.studies.robust_bound``: a linear programme over the whole command
that keeps the belts quiet over +-20 % of their stiffness, within the ratings).  The
configuration reads it once: each entry's exact integral from rest (``JerkProfile``: the jerk
held over each tick) and its peaks are built then, and an entry that does not end at rest on its
target, leaves the axis travel or exceeds an axis's v_max, a_max or j_max is refused
(``config._check_table``: such a table was designed for another robot or other ratings).

At the tick that accepts a move (``plan_table``, bounded work: one pass over the entries):

- of the entries whose start and target are each within ``table_match_counts`` of the move's
  (the hold position the arm is at, read through the encoder, and the requested target), the
  nearest (``find_entry``: the smallest largest distance of start or target on any axis; a
  table with an entry per destination plays each move its own) is played,
  moved and scaled so that it starts and ends exactly there (``Fitted``: x = start + s (x_e -
  start_e), s = (target - start) / (target_e - start_e), a factor of 1 +- a few 1e-4 on the
  standard move); its peaks times |s| must be within the limits the move is planned with, or it
  is not played;
- a move with no entry, or whose scaled entry would exceed the limits, falls back to the
  kernel shaper when the configuration gives a kernel (``shaper.kernel_times_s``), else to the
  S-curve, and the reason is returned (``ControllerState.shaper_note`` keeps it).

Per tick the played move costs one bisection over the entry's ticks and one cubic
(``TableMove``, an ``Unshaped`` of the fitted profile, so the controlled stop's exact path and a
retarget read it like an S-curve; a retarget continues unshaped from the table's state).  The
loop's own checks (following error, position limits, faults) run as for any move.
"""

from __future__ import annotations

import math

from controller.config import ControllerConfig, ShaperConfig, TableEntry
from controller.retarget import JerkProfile
from controller.shaping import Unshaped
from controller.trajectory import AxisLimits, State

#: A fitted entry may exceed the planned limits by this fraction (the design's rounding).
LIMIT_SLACK = 1e-6


class Fitted:
    """``base`` (an entry's profile from its start to its target) moved and scaled to run from
    ``start`` to ``target``: x = start + s (x_base - base.start), v, a and jerk times s."""

    def __init__(self, base: JerkProfile, start: float, target: float) -> None:
        self.base = base
        self._start = start
        self._target = target
        distance = base.target - base.start
        self.scale = (target - start) / distance if distance else 1.0

    @property
    def start(self) -> float:
        return self._start

    @property
    def target(self) -> float:
        return self._target

    @property
    def duration(self) -> float:
        return self.base.duration

    def sample(self, t: float) -> State:
        if t >= self.base.duration:
            return (self._target, 0.0, 0.0)
        x, v, a = self.base.sample(t)
        s = self.scale
        return (self._start + s * (x - self.base.start), s * v, s * a)

    def jerk(self, t: float) -> float:
        return self.scale * self.base.jerk(t)


class TableMove(Unshaped):
    """One axis of a table entry, played at the loop's ticks; ``entry`` is its index."""

    def __init__(self, profile: Fitted, period_s: float, entry: int) -> None:
        super().__init__(profile, period_s)
        self.entry = entry


def entry_distance(
    entry: TableEntry,
    starts: list[float],
    targets: tuple[float, ...] | list[float],
    counts_per_rad: list[float],
) -> float:
    """How far (counts) ``entry`` is from the move: the largest of its start's and its target's
    distance from the move's on any axis."""
    return max(
        max(abs(s - es), abs(t - et)) * c
        for s, es, t, et, c in zip(
            starts, entry.start_rad, targets, entry.target_rad, counts_per_rad, strict=True
        )
    )


def find_entry(
    sh: ShaperConfig,
    starts: list[float],
    targets: tuple[float, ...] | list[float],
    counts_per_rad: list[float],
) -> int | None:
    """The entry nearest the move (``entry_distance``) among those whose start and target are
    within ``sh.table_match_counts`` of the move's on every axis (the first of equals), or None.
    One pass over the entries (at most ``config.TABLE_MAX_ENTRIES``)."""
    tol = sh.table_match_counts
    best, best_d = None, math.inf
    for i, e in enumerate(sh.table):
        d = entry_distance(e, starts, targets, counts_per_rad)
        if d <= tol and d < best_d:
            best, best_d = i, d
    return best


def _fits(entry: TableEntry, fitted: list[Fitted], limits: list[AxisLimits]) -> str:
    """'' if the entry scaled to the move stays within ``limits`` on every axis, else why not."""
    for axis, (f, (v, a, j), lim) in enumerate(zip(fitted, entry.peaks, limits, strict=True)):
        s = abs(f.scale)
        for what, peak, limit in (("v", v, lim.v_max), ("a", a, lim.a_max), ("j", j, lim.j_max)):
            if s * peak > limit * (1 + LIMIT_SLACK):
                scaled = s * peak
                return f"axis {axis} scaled by {s:.6g}: {what} {scaled:.6g} over {limit:.6g}"
    return ""


def plan_table(
    cfg: ControllerConfig,
    starts: list[float],
    targets: tuple[float, ...] | list[float],
    limits: list[AxisLimits],
) -> tuple[list[TableMove] | None, str]:
    """The table's move from ``starts`` to ``targets`` within ``limits``, or (None, why not)."""
    sh = cfg.shaper
    cprs = [a.counts_per_rad for a in cfg.axes]
    i = find_entry(sh, starts, targets, cprs)
    if i is None:
        where = ", ".join(
            f"{a.name} {s:.6g} -> {t:.6g}" for a, s, t in zip(cfg.axes, starts, targets, strict=True)
        )
        return None, f"no table entry within {sh.table_match_counts:g} counts of the move ({where} rad)"
    entry = sh.table[i]
    fitted = [Fitted(p, s, t) for p, s, t in zip(entry.profiles, starts, targets, strict=True)]
    over = _fits(entry, fitted, limits)
    if over:
        return None, f"table entry {i} not played: {over}"
    return [TableMove(f, cfg.period_s, i) for f in fitted], ""
