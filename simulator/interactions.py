"""Interaction types of a path, one enum for the tree, the image method, the field and the results.

Stored as ``uint8`` codes in the ``types`` arrays of candidates, path geometries and
path sets (``[num_paths, max_depth]``); positions past a path's last interaction
are masked, never filled with a code (0 is not an interaction).
"""

from __future__ import annotations

import enum


class InteractionType(enum.IntEnum):
    """What happens at a path vertex (codes as stored in ``types`` arrays)."""

    REFLECTION = 1
    """Specular reflection on a face."""
    TRANSMISSION = 2
    """Transmission through a face (the ray is not deflected, as in Sionna RT)."""
    DIFFRACTION = 3
    """Diffraction on a wedge (UTD)."""

    @property
    def letter(self) -> str:
        """``"R"``, ``"T"`` or ``"D"``, as in path names such as ``"RTD"``."""
        return self.name[0]


INTERACTION_LETTERS = {int(t): t.letter for t in InteractionType}
"""Code -> letter, for naming interaction sequences (``{1: "R", 2: "T", 3: "D"}``)."""
