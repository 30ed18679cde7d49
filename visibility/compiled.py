"""The numba shim: every compiled kernel of raypath goes through :func:`jit`.

A kernel is plain scalar Python over numpy arrays. :func:`jit` compiles it with
numba (``njit(cache=True, nogil=True)``) when numba is installed, and keeps the
Python original as ``kernel.py_func`` either way, so the same source is the
reference implementation. Callers pick one with :func:`use`, which follows the
single switch :data:`ENABLED` (tests flip it to compare the two). Set
``RAYPATH_NO_JIT=1`` to run everything as Python.

numba is imported by the first module of kernels that is imported, never by
``import raypath`` itself.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Callable, TypeVar

F = TypeVar("F", bound=Callable)

ENABLED = (importlib.util.find_spec("numba") is not None
           and os.environ.get("RAYPATH_NO_JIT", "") in ("", "0"))
"""Whether kernels run compiled (numba installed and ``RAYPATH_NO_JIT`` unset)."""


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (cached on disk) when available; keep ``fn.py_func``."""
    if importlib.util.find_spec("numba") is None:
        fn.py_func = fn
        return fn
    import numba

    return numba.njit(cache=True, nogil=True)(fn)


def use(kernel: F) -> F:
    """The compiled ``kernel`` when :data:`ENABLED`, else its Python source."""
    return kernel if ENABLED else kernel.py_func
