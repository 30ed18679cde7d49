"""The installed raypath version (``0+unknown`` in a source tree that is not installed)."""

from __future__ import annotations


def raypath_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("raypath")
    except PackageNotFoundError:
        return "0+unknown"
