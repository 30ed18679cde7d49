"""Atomic file writes: a reader never sees a partial file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def file_mode() -> int:
    """The mode a new file gets from the process umask (``0o644`` for the usual 022).

    :func:`tempfile.mkstemp` creates files ``0o600``; results are meant to be read by a
    colleague or a web server, so they get the mode ``open()`` would give them. The umask
    is read from ``/proc/self/status`` where there is one (setting it to read it back
    would race with other threads creating files).
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename
    (the file gets the umask's mode, :func:`file_mode`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def json_compatible(obj):
    """A copy of ``obj`` that strict JSON accepts: non-finite floats become None,
    numpy scalars and arrays become Python numbers and lists."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): json_compatible(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_compatible(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_compatible(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)


def json_bytes(data) -> bytes:
    """Strict JSON (indented, UTF-8) of ``data`` (made JSON-compatible first)."""
    import json

    return json.dumps(json_compatible(data), indent=2, allow_nan=False).encode()
