"""Files written so that a reader sees the old file or the new one, never half: one helper for the package."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

FILE_MODE = 0o644  # what a plain open() gives under the usual umask: outputs are meant to be read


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


def lock_folder(folder: str | os.PathLike, hint: str) -> None:
    """Hold an exclusive lock on ``folder`` for the rest of this process, or refuse naming who holds it (``hint``:
    what the refused launch can do instead).

    Two launches writing one folder would interleave their rows and overwrite each other's checkpoints; the second
    one is refused instead. The lock is an ``flock`` of ``folder/.lock``: the kernel drops it when its process ends,
    however it ends, so a killed launch leaves none behind. Not on platforms without ``fcntl``: there, nothing is
    locked.
    """
    import sys

    folder = Path(folder).resolve()
    if folder in _held:
        return
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return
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
