"""Atomic file writes: a reader never sees a partial file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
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
