"""Strict JSON for every ``--json``: a value that is not a finite number (NaN, Inf) is ``null``.

Python's ``json.dumps`` writes ``NaN`` and ``Infinity`` by default, which no strict JSON parser
reads; ``dumps`` here replaces them by ``null`` (numpy scalars and arrays become plain numbers and
lists) and then refuses anything else that is not JSON (``allow_nan=False``).
"""

from __future__ import annotations

import json
import math
from typing import Any


def strict(value: Any) -> Any:
    """``value`` with non-finite floats replaced by None, tuples as lists, numpy as Python."""
    if isinstance(value, dict):
        return {str(k) if not isinstance(k, str) else k: strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if hasattr(value, "tolist") and not isinstance(value, int | float):  # numpy scalar or array
        return strict(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` of ``strict(value)``, with ``allow_nan=False``."""
    return json.dumps(strict(value), allow_nan=False, **kwargs)
