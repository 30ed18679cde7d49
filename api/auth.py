"""API keys: none, one shared key, or a file of named keys (one tenant each).

A request's key is compared with every configured key in constant time
(:func:`hmac.compare_digest`, all keys tried), and maps to the *owner* its jobs and
uploaded scenes are stored under: ``""`` without keys, ``"default"`` with one key,
the key's name in multi-key mode. Keys are never stored.
"""

from __future__ import annotations

import hmac
import re
from pathlib import Path

_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
MIN_KEY_CHARS = 16


class KeysError(ValueError):
    """A keys file that cannot be used (the line is named; the key is not echoed)."""


def read_keys_file(path: Path) -> dict[str, str]:
    """``{name: key}`` from a file of ``NAME KEY`` lines (``#`` comments, blank lines)."""
    keys: dict[str, str] = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 2 or not _NAME.match(parts[0]):
            raise KeysError(f"{path}: line {number}: expected 'NAME KEY' (name: letters, "
                            f"digits, '_', '.', '-')")
        name, key = parts
        if len(key) < MIN_KEY_CHARS:
            raise KeysError(f"{path}: line {number}: the key of {name!r} is shorter than "
                            f"{MIN_KEY_CHARS} characters")
        if name in keys:
            raise KeysError(f"{path}: line {number}: {name!r} appears twice")
        keys[name] = key
    if not keys:
        raise KeysError(f"{path}: no keys")
    return keys


class Keys:
    """The configured keys; :meth:`owner` maps a request's header to its owner."""

    def __init__(self, api_key: str | None = None, keys_file: Path | None = None) -> None:
        if keys_file is not None:
            self.keys = {name: key.encode() for name, key in read_keys_file(keys_file).items()}
        elif api_key:
            self.keys = {"default": api_key.encode()}
        else:
            self.keys = {}

    @property
    def enabled(self) -> bool:
        return bool(self.keys)

    def owner(self, presented: str | None) -> str | None:
        """The owner of ``presented`` (``""`` when no keys are configured), None if it
        matches no key. Every key is compared, in constant time each."""
        if not self.keys:
            return ""
        given = (presented or "").encode()
        found = None
        for name, key in self.keys.items():
            if hmac.compare_digest(given, key) and found is None:
                found = name
        return found
