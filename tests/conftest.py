"""Shared test set-up: make the repository importable without installation."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tools.blas import limit_blas_threads  # noqa: E402

limit_blas_threads()  # as the CLI does: one BLAS thread per process, before numpy loads

# No timed unit tests: Hypothesis' per-example deadline (200 ms by default) and its too_slow
# health check time the test on the wall clock, which a loaded machine fails (a fresh run of
# test_properties_faults at load 20 raised Flaky(DeadlineExceeded) once in 66). Examples stay
# fresh (no derandomize); every other health check stays on.
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile("scara", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("scara")
