"""``scara emulate ...`` in a process of its own: what the deployment tests and ``scara bench
links`` talk to, as a user's second terminal would.  Faults are injected with signals: SIGUSR1
garbles every answer, SIGUSR2 clears it, SIGSTOP/SIGCONT stall and continue the drive, SIGKILL
kills it; SIGHUP writes the ``--trace`` now (``tools.backends.trace``)."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from tools.backends.trace import load

ROOT = Path(__file__).resolve().parents[2]


class EmulatorProcess:
    """``python -m tools.cli emulate KIND ...`` as a child process, up and serving; ``close()``
    (or the context manager) stops it, killing it if it does not stop."""

    def __init__(self, kind: str, trace: str | None = None, position: int = 0, extra: tuple = ()) -> None:
        self.trace = trace or ""
        cmd = [sys.executable, "-m", "tools.cli", "emulate", kind, "--position", str(position), *extra]
        if trace:
            cmd += ["--trace", trace]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT
        )
        self.lines: list[str] = []
        self.spec = ""
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [lines.put(x) for x in self.proc.stdout], daemon=True).start()
        deadline = time.monotonic() + 120.0  # imports and the plant's warm-up, on a loaded machine
        while time.monotonic() < deadline and self.proc.poll() is None:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            self.lines.append(line)
            if "connect: scara run --backend" in line:
                self.spec = line.split("--backend", 1)[1].strip().strip("'")
            if line.startswith("serving"):
                return
        self.close()
        raise RuntimeError(f"emulator did not come up: {''.join(self.lines)}")

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def dump_trace(self) -> dict:
        before = os.stat(self.trace).st_mtime_ns if os.path.exists(self.trace) else 0
        self.signal(signal.SIGHUP)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            if os.path.exists(self.trace) and os.stat(self.trace).st_mtime_ns != before:
                return load(self.trace)
            time.sleep(0.1)
        raise RuntimeError("the emulator wrote no trace")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGCONT)
                self.proc.terminate()
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        if self.proc.stdout is not None:
            self.proc.stdout.close()

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
