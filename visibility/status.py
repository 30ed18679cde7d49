"""The status of a visibility decision between two primitives (faces, wedges, points)."""

from __future__ import annotations

from enum import Enum


class Status(str, Enum):
    """How a pair of primitives was decided (stored per arc of the visibility graph)."""

    VISIBLE = "visible"
    """A witness segment joins them and ray casting confirmed it free."""
    INVISIBLE_RULE = "invisible_rule"
    """A side, coplanarity or closed-surface rule excludes every joining segment."""
    INVISIBLE_PROVEN = "invisible_proven"
    """The line-space subtraction of the occluders left no line."""
    UNCERTAIN = "uncertain"
    """Neither proven nor witnessed (kept in the graph, so nothing is lost)."""
