"""Files written so that a reader sees the old file or the new one, never half: one helper for the package."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

FILE_MODE = 0o644  # what a plain open() gives under the usual umask: outputs are meant to be read


def shown_path(path: str | os.PathLike) -> str:
    """``path`` as a written record names it: relative to the working directory when inside it (the record reads the
    same on any machine and checkout), else absolute as given."""
    rel = os.path.relpath(path)
    return str(path) if rel.startswith("..") else rel


def atomic_write(path: str | os.PathLike, data: bytes | str, *, fsync: bool = True) -> Path:
    """Write ``data`` to a temporary file beside ``path``, then ``os.replace`` it over ``path``.

    ``fsync=False`` skips forcing the file to disk before the rename (for markers of data that is itself only in
    the page cache: a killed process keeps both, a power loss neither). A failure leaves ``path`` as it was and no
    temporary file behind.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, FILE_MODE)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | os.PathLike, payload: dict[str, Any], *, fsync: bool = True) -> Path:
    """``payload`` as indented, key-sorted JSON (newline-terminated), written with :func:`atomic_write`."""
    return atomic_write(path, json.dumps(payload, indent=2, sort_keys=True) + "\n", fsync=fsync)


LOCK_FILE = ".lock"


class FolderInUseError(RuntimeError):
    """Another process holds the folder's lock (:func:`lock_folder`)."""


_held: dict[Path, Any] = {}  # folder -> the open lock file of this process (held until the process ends)


def lock_folder(folder: str | os.PathLike, hint: str) -> bool:
    """Hold an exclusive lock on ``folder`` until :func:`release_folder` or the end of this process, or refuse naming
    who holds it (``hint``: what the refused launch can do instead).

    Returns whether this call took the lock (false: this process held it already).

    Two launches writing one folder would interleave their rows and overwrite each other's checkpoints; the second
    one is refused instead. The lock is an ``flock`` of ``folder/.lock``: the kernel drops it when its process ends,
    however it ends, so a killed launch leaves none behind. Not on platforms without ``fcntl``: there, nothing is
    locked.
    """
    import sys

    folder = Path(folder).resolve()
    if folder in _held:
        return False
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return False
    handle = open(folder / LOCK_FILE, "a+")  # noqa: SIM115 - held open for the process's lifetime
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise FolderInUseError(
            f"{folder} is in use by {holder}: one launch at a time writes it; wait for it to end, {hint}"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()} ({' '.join(sys.argv[:1])})\n")
    handle.flush()
    _held[folder] = handle
    return True


@contextmanager
def holding_folder(folder: str | os.PathLike, hint: str) -> Iterator[None]:
    """:func:`lock_folder` for a block: the lock is given back at its end, unless this process held it before (a
    library call such as ``sample`` or ``train`` writes its folder and then lets another process resume it)."""
    taken = lock_folder(folder, hint)
    try:
        yield
    finally:
        if taken:
            release_folder(folder)


def release_folder(folder: str | os.PathLike) -> None:
    """Give back this process's lock on ``folder`` (:func:`lock_folder`), so that another process may write it: a
    library call (``sample``, ``train``) releases its folder when it returns or fails. Nothing if it holds none."""
    handle = _held.pop(Path(folder).resolve(), None)
    if handle is not None:
        handle.close()  # closing the file drops the flock


class DiskFullError(OSError):
    """A write failed because its filesystem is full; the message names the path and what is free (one line)."""


def is_disk_full(err: BaseException) -> bool:
    """Whether ``err`` is a full disk: ``ENOSPC`` (or a quota), itself or the error it was raised while handling;
    torch's writer says ``PytorchStreamWriter failed writing file`` or fails a check after the ``OSError``."""
    import errno

    seen = set()
    while err is not None and id(err) not in seen:  # torch's writer raises its own error while handling the OSError
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if isinstance(err, RuntimeError) and "failed writing file" in str(err):
            return True
        err = err.__cause__ or err.__context__
    return False


def free_bytes(path: str | os.PathLike) -> int:
    """Bytes free on the filesystem of ``path`` (its nearest existing parent)."""
    import shutil

    path = Path(path)
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


def disk_full(path: str | os.PathLike, what: str) -> DiskFullError:
    """The one-line error of a full disk while writing ``what`` at ``path``."""
    import errno

    free = free_bytes(path)
    return DiskFullError(
        errno.ENOSPC,
        f"no space left on device writing {what} ({free / 2**20:.1f} MiB free there); free space on that "
        "filesystem or write elsewhere, then run the same command again",
        str(path),
    )


def check_free_space(path: str | os.PathLike, needed: int, what: str) -> None:
    """Refuse before writing ``needed`` bytes of ``what`` at ``path`` when its filesystem has less free (with 5%
    and 1 MiB to spare): a memory-mapped write to a full disk ends the process with ``SIGBUS``, no message."""
    if free_bytes(path) < needed * 1.05 + 2**20:
        raise disk_full(path, f"{what}, ~{needed / 2**20:.1f} MiB")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(parent: str | os.PathLike, prefix: str) -> list[Path]:
    """Remove what a killed process left in ``parent``: entries named ``<prefix><pid>-...`` or ``<prefix><pid>``
    whose process is gone (this process's and live ones are kept). Returns what was removed."""
    import shutil

    removed = []
    parent = Path(parent)
    if not parent.is_dir():
        return removed
    for entry in parent.glob(f"{prefix}*"):
        pid = entry.name[len(prefix) :].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def staging_dir(parent: str | os.PathLike, name: str) -> Path:
    """A fresh hidden folder ``<parent>/.<name>.tmp-<pid>-<random>`` to write into before a rename, after removing
    the ones of killed runs (:func:`remove_stale`)."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{name}.tmp-"
    remove_stale(parent, prefix)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-", dir=parent))


def move_into(entries: list[Path], out: Path) -> None:
    """Move each of ``entries`` into ``out`` under its name; an old file or folder of that name is replaced (a
    folder is set aside first and removed after), everything else in ``out`` stays."""
    for entry in entries:
        target = out / entry.name
        if target.is_dir() and not target.is_symlink():
            old = out / f".{entry.name}.old-{os.getpid()}"
            os.rename(target, old)
            os.rename(entry, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(entry, target)
