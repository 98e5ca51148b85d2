"""Files and sets the user owns: written atomically, never destroyed; configurations read.

Every file or folder the project writes goes to a temporary path beside its target and is renamed
into place, so an interrupted write leaves the old file (or set) or the new one, and nothing else
that reads as one: a half-written set is a hidden ``.NAME.*.partial`` folder, never ``NAME``.
Replacing an existing file keeps the old one as ``PATH.bak``; replacing a set keeps the old folder
as ``NAME.bak`` (or the first free ``NAME.bakN``).  The ``check_*`` functions refuse a path before
any work starts: a folder where a file is meant (or the reverse), a parent folder that does not
exist, or an existing config or set without ``force``.  The controller itself does no file I/O;
this is where its TOML is read.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from controller import config as ccfg
from tools.errors import UserError


def _folder_of(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _fsync_folder(folder: Path) -> None:
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def check_output_file(path: str | Path, what: str = "file", *, force: bool = True) -> Path:
    """Refuse (``UserError``) a file target that cannot be written: an existing folder, a parent
    that does not exist or is not a folder, or an existing file when ``force`` is False."""
    path = Path(path)
    folder = _folder_of(path)
    if path.is_dir():
        raise UserError(f"{what} {path} is a folder; give a file name")
    if not folder.is_dir():
        kind = "is not a folder" if folder.exists() else "does not exist"
        raise UserError(f"{what} {path}: folder {folder} {kind}")
    if path.exists() and not force:
        raise UserError(f"{what} {path} exists; give --force to replace it (the old one is kept as .bak)")
    return path


def _occupied(folder: Path) -> bool:
    """A folder that exists and holds anything (an empty folder is free to be replaced)."""
    return folder.is_dir() and any(folder.iterdir())


def check_output_folder(path: str | Path, what: str = "folder", *, force: bool = True) -> Path:
    """Refuse (``UserError``) a folder target that cannot be written: an existing file, a parent
    that does not exist, or an existing non-empty folder when ``force`` is False."""
    path = Path(path)
    folder = _folder_of(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{what} {path} is a file, not a folder")
    if not folder.is_dir():
        kind = "is not a folder" if folder.exists() else "does not exist"
        raise UserError(f"{what} {path}: folder {folder} {kind}")
    if _occupied(path) and not force:
        raise UserError(
            f"{what} {path} exists; give --force to replace it (the old one is kept as {path.name}.bak)"
        )
    return path


def _umask_mode(base: int) -> int:
    """``base`` (0o666 for files, 0o777 for folders) less the process umask: what ``open`` and
    ``mkdir`` would have given (``tempfile`` creates its files 0o600 and folders 0o700)."""
    mask = os.umask(0)
    os.umask(mask)
    return base & ~mask


def write_atomic(path: str | Path, write: Callable[[Path], None], *, backup: bool = True) -> Path | None:
    """Call ``write(tmp)`` for a temporary file beside ``path`` (same suffix, so a plot library
    picks the format from it), fsync it, keep the old file as ``PATH.bak`` (``backup``) and rename
    the new one into place.  A crash at any point leaves the old file or the new one.  Returns the
    backup's path (None if there was no previous file or ``backup`` is False)."""
    path = Path(path)
    folder = _folder_of(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if not folder.is_dir():
        raise FileNotFoundError(errno.ENOENT, "folder does not exist", str(folder))
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    bak = None
    try:
        # the new file gets the old one's permissions, or those a plain open() would give
        os.chmod(tmp, path.stat().st_mode & 0o7777 if path.exists() else _umask_mode(0o666))
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        if backup and path.exists():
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
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(folder)
    return bak


def save_atomic(path: str | Path, text: str | bytes) -> Path | None:
    """Write ``text`` (or bytes) to ``path`` so that a crash at any point leaves the old file or
    the new one; the previous file is kept as ``PATH.bak``.  Returns the backup's path (None if
    there was no previous file)."""
    path = Path(path)
    _folder_of(path).mkdir(parents=True, exist_ok=True)

    def write(tmp: Path) -> None:
        if isinstance(text, bytes):
            tmp.write_bytes(text)
        else:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(text)

    return write_atomic(path, write)


def _free_backup(path: Path) -> Path:
    bak = path.with_name(path.name + ".bak")
    n = 2
    while bak.exists() or bak.is_symlink():
        bak = path.with_name(f"{path.name}.bak{n}")
        n += 1
    return bak


def save_folder_atomic(
    path: str | Path, write: Callable[[Path], None], *, force: bool = False, what: str = "set"
) -> Path | None:
    """Call ``write(tmp)`` for a fresh temporary folder beside ``path`` and rename it whole into
    place.  Until the rename nothing named ``path`` is new; an interrupted write leaves a hidden
    ``.NAME.*.partial`` folder (removed here when the interruption is an exception) and the old
    set untouched.  An existing non-empty ``path`` is refused unless ``force``; then it is renamed to
    ``NAME.bak`` (or the first free ``NAME.bakN``) and that backup's path is returned."""
    path = check_output_folder(path, what, force=force)
    folder = _folder_of(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=folder))
    try:
        os.chmod(tmp, _umask_mode(0o777))
        write(tmp)
        for child in tmp.iterdir():
            if child.is_file():
                with open(child, "rb") as fh:
                    os.fsync(fh.fileno())
        _fsync_folder(tmp)
        bak = None
        if _occupied(path):
            if not force:  # appeared while the set was written
                raise UserError(f"{what} {path} exists; give --force to replace it")
            bak = _free_backup(path)
            os.rename(path, bak)
        os.replace(tmp, path)  # onto nothing or an empty folder
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_folder(folder)
    return bak


def load_config(path: str | Path) -> ccfg.ControllerConfig:
    """Read a controller configuration (TOML); any problem is a ``ConfigError`` naming the file."""
    path = Path(path)
    if path.is_dir():
        raise ccfg.ConfigError(f"configuration {path} is a folder, not a TOML file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ccfg.ConfigError(f"cannot read configuration {path}: {exc.strerror}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ccfg.ConfigError(
            f"{path}: {len(raw)} bytes; a configuration is at most {MAX_CONFIG_BYTES} bytes of TOML"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ccfg.ConfigError(f"{path}: not a text file (a configuration is TOML)") from None
    if "\x00" in text:
        raise ccfg.ConfigError(f"{path}: not a text file (a configuration is TOML)")
    try:
        return ccfg.loads(text)
    except ccfg.ConfigError as exc:
        raise ccfg.ConfigError(f"{path}: {exc}") from None


MAX_CONFIG_BYTES = 1 << 20  # 1 MiB: a configuration is a page of TOML
