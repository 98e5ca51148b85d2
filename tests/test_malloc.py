"""The CLI and the pool's workers keep freed memory (``tools.malloc``): arrays of several MB freed
and allocated again are reused, not faulted in page by page (issue 18: two diagnoses side by side
fought over the page-fault path)."""

import json
import os
import subprocess
import sys

import pytest

from tools.malloc import keep_freed_memory
from tools.studies.parallel import map_jobs

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")

# Three 8 MB arrays allocated and freed 30 times: 24 MB of free heap top each time, past glibc's
# default trim threshold (twice the last large block freed), so by default it is returned and
# faulted in again (measured 25 600-26 200 faults); kept, 1 800 (the first allocation's, 5 900 pages
# of 4 kB at most).
PROBE = """
import json, resource, sys
if sys.argv[1] == "cli":
    import tools.cli
import numpy as np
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
f0 = faults()
for _ in range(30):
    a = [np.ones(1_000_000) for _ in range(3)]
    del a
print(json.dumps(faults() - f0))
"""


def _faults(mode: str) -> int:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], env=clean, capture_output=True, text=True, check=True
    )
    return int(json.loads(out.stdout))


def test_the_cli_reuses_freed_arrays():
    default, kept = _faults("plain"), _faults("cli")
    pages = 3 * 8_000_000 // 4096  # one allocation's pages, faulted in once
    if default < 3 * pages:  # transparent huge pages for every allocation: few faults either way
        pytest.skip(f"the default allocator faulted only {default} times here")
    assert kept < default / 5, f"{kept} faults with the CLI's settings, {default} without"
    assert kept < 2 * pages, f"{kept} faults with the CLI's settings ({default} without)"


def _worker_settings(_: int) -> list[str | None]:
    return [os.environ.get("MALLOC_MMAP_THRESHOLD_"), os.environ.get("MALLOC_TRIM_THRESHOLD_")]


def test_pool_workers_keep_freed_memory():
    keep_freed_memory()
    got = map_jobs(_worker_settings, range(2), workers=2)
    assert got == [[str(32 * 1024 * 1024), str(256 * 1024 * 1024)]] * 2


def test_a_setting_of_the_user_is_left_alone(monkeypatch):
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "12345")
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    assert keep_freed_memory() is False
    assert os.environ["MALLOC_TRIM_THRESHOLD_"] == "12345"
    assert os.environ["MALLOC_MMAP_THRESHOLD_"] == str(32 * 1024 * 1024)
