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
