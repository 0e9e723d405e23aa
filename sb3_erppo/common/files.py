"""Files that are never half-written: :func:`atomic_write` (temporary file, fsync, rename, directory fsync),
:func:`atomic_write_json`, and :func:`json_safe` for metadata that goes into JSON."""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["atomic_write", "atomic_write_json", "json_safe"]


def atomic_write(path: str | os.PathLike, write: Callable[[io.BufferedWriter], None]) -> None:
    """Write a file atomically: ``write(f)`` into a temporary file in the same directory, flush, fsync, then
    ``os.replace`` it over ``path``. If anything fails, the temporary file is removed and ``path`` (if it existed)
    is left untouched, so a failed save never replaces a good file."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates 0600 files: give the result the mode a plain open() would (or the replaced file's)
        try:
            mode = os.stat(path).st_mode & 0o7777
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    # make the rename itself durable (best effort: not every platform can open a directory)
    with contextlib.suppress(OSError):
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)



def json_safe(value: Any) -> Any:
    """Convert numpy scalars/arrays and tuples in metadata into JSON types."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise ValueError(f"metadata value {value!r} of type {type(value).__name__} is not JSON-serializable")


def atomic_write_json(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """:func:`atomic_write` of ``payload`` as indented JSON (values JSON cannot hold are written as ``str``)."""
    atomic_write(path, lambda handle: handle.write(json.dumps(payload, indent=2, default=str).encode()))
