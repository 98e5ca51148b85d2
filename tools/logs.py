"""Logging for the ``scara`` command: one handler on standard error, ``-v``/``-q`` choose what shows.

``hal`` and the runners log through the standard library (``logging.getLogger(__name__)``: link
opened, PDO mapping, retries, fault latched) and set no level and no handler, like any library.
The command is the application: it adds one handler to the root logger for the run and removes
it after.  The protocol libraries' own loggers (pymodbus logs every failed attempt as an error,
which the links count and report themselves) are held back by the handler's filter, never by
changing their level, so a program that imports ``hal`` keeps its own logging as it set it.

| flag    | ours (hal, tools) | pymodbus, can, canopen |
|---------|-------------------|------------------------|
| ``-q``  | ERROR             | CRITICAL               |
| (none)  | WARNING           | CRITICAL               |
| ``-v``  | INFO              | WARNING                |
| ``-vv`` | DEBUG             | INFO                   |
| ``-vvv``| DEBUG             | DEBUG                  |
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator

LIBRARIES = ("pymodbus", "can", "canopen")
OURS = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}
THEIRS = {-1: logging.CRITICAL, 0: logging.CRITICAL, 1: logging.WARNING, 2: logging.INFO}
FORMAT = "%(levelname)s %(name)s: %(message)s"


def thresholds(verbosity: int) -> tuple[int, int]:
    """(our level, the libraries' level) for a verbosity (-1 quiet, 0 default, 1.. per ``-v``)."""
    v = max(-1, verbosity)
    return OURS.get(v, logging.DEBUG), THEIRS.get(v, logging.DEBUG)


class _ByOrigin(logging.Filter):
    """Pass a record at or above its origin's threshold: a protocol library's, or ours."""

    def __init__(self, ours: int, theirs: int) -> None:
        super().__init__()
        self.ours, self.theirs = ours, theirs

    def filter(self, record: logging.LogRecord) -> bool:
        library = record.name.split(".", 1)[0] in LIBRARIES
        return record.levelno >= (self.theirs if library else self.ours)


class _Stderr(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is at each record (pytest and Textual replace it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


@contextlib.contextmanager
def configured(verbosity: int) -> Iterator[logging.Handler]:
    """The command's logging for the duration of the block: the handler, and the root logger's
    level low enough for the most verbose origin; both as they were afterwards."""
    ours, theirs = thresholds(verbosity)
    handler = _Stderr()
    handler.setFormatter(logging.Formatter(FORMAT))
    handler.addFilter(_ByOrigin(ours, theirs))
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(min(ours, theirs))
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
