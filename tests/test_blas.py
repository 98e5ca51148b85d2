"""The CLI and the pool's workers run BLAS on one thread (many small matrices on a shared machine)."""

import json
import os
import subprocess
import sys

from tools.studies.parallel import map_jobs

PROBE = (
    "import json, tools.cli, numpy, threadpoolctl;"
    "print(json.dumps([i['num_threads'] for i in threadpoolctl.threadpool_info()"
    " if i['user_api'] == 'blas']))"
)


def _threads(env: dict[str, str]) -> list[int]:
    clean = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


def test_cli_limits_blas_to_one_thread():
    assert _threads({}) and set(_threads({})) == {1}


def test_more_threads_on_request():
    wanted = min(2, os.cpu_count() or 1)
    assert set(_threads({"SCARA_BLAS_THREADS": str(wanted)})) == {wanted}


def _worker_threads(_: int) -> int:
    import numpy  # noqa: F401  (loads the BLAS library in the worker)
    import threadpoolctl

    return max(i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas")


def test_pool_workers_use_one_thread():
    assert map_jobs(_worker_threads, range(4), workers=2) == [1, 1, 1, 1]
