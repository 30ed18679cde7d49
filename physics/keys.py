"""Checks of the keys of user mappings (scene, tunnel, material, job files), with suggestions.

Every loader of raypath refuses a key it does not know instead of ignoring it: a
misspelt ``materal: itu_glass`` must not silently leave an object in concrete.
"""

from __future__ import annotations

import difflib
from typing import Iterable, Mapping


def unknown_keys(mapping: Mapping, allowed: Iterable[str]) -> list[str]:
    """The keys of ``mapping`` that are not ``allowed``, in mapping order."""
    allowed = set(allowed)
    return [str(k) for k in mapping if k not in allowed]


def suggestion(key: str, allowed: Iterable[str]) -> str:
    """``" (did you mean 'material'?)"`` for the closest allowed key, else ``""``."""
    close = difflib.get_close_matches(str(key), sorted(allowed), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def unknown_key_message(mapping: Mapping, allowed: Iterable[str], where: str) -> str | None:
    """One line naming the first unknown key of ``mapping`` with a suggestion and the
    allowed keys, or None when every key is known."""
    allowed = sorted(set(allowed))
    bad = unknown_keys(mapping, allowed)
    if not bad:
        return None
    more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
    return (f"{where}: unknown key {bad[0]!r}{suggestion(bad[0], allowed)}{more}; "
            f"allowed: {', '.join(allowed)}")
