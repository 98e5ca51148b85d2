"""Shared test set-up: make the repository importable without installation."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tools.blas import limit_blas_threads  # noqa: E402

limit_blas_threads()  # as the CLI does: one BLAS thread per process, before numpy loads
