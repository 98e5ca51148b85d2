"""Files the user owns: replaced atomically (the old one kept as a backup); configurations read.

The one writer for every file a user owns (configs, reports): no instant at which no file exists
at the path.  The controller itself does no file I/O; this is where its TOML is read.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from controller import config as ccfg


def save_atomic(path: str | Path, text: str) -> Path | None:
    """Write ``text`` to ``path`` so that a crash at any point leaves the old file or the new one.

    A temporary file in the same folder is written and fsynced, the previous file is copied to
    ``PATH.bak`` (itself through a temporary and ``os.replace``), then ``os.replace`` puts the new
    file in place and the folder is fsynced.  Returns the backup's path (None if there was no
    previous file)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    bak = None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
            bak = path.with_name(path.name + ".bak")
            fd2, tmp_bak = tempfile.mkstemp(prefix=f".{bak.name}.", suffix=".tmp", dir=folder)
            os.close(fd2)
            try:
                shutil.copyfile(path, tmp_bak)
                with open(tmp_bak, "rb") as fh:
                    os.fsync(fh.fileno())
                os.replace(tmp_bak, bak)
            except BaseException:
                Path(tmp_bak).unlink(missing_ok=True)
                raise
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return bak
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    return bak


def load_config(path: str | Path) -> ccfg.ControllerConfig:
    """Read a controller configuration (TOML); any problem is a ``ConfigError`` naming the file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ccfg.ConfigError(f"cannot read configuration {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ccfg.ConfigError(f"{path}: not a text file (a configuration is TOML)") from None
    try:
        return ccfg.loads(text)
    except ccfg.ConfigError as exc:
        raise ccfg.ConfigError(f"{path}: {exc}") from None
