"""The registry of candidate generators, by pruning name (``"none"``, ``"beam"``, ``"graph"``).

Every generator yields the same path set (brute force is the reference): beam
pruning drops children outside the image-source beams, graph pruning also those
the visibility graph proves unreachable.
"""

from __future__ import annotations

from raypath.simulator.errors import RaypathError
from raypath.simulator.paths.candidates import BeamPruned, BruteForce, CandidateGenerator
from raypath.simulator.paths.graph_pruning import CachedGraphPruned

GENERATORS: dict[str, type] = {"none": BruteForce, "beam": BeamPruned, "graph": CachedGraphPruned}
"""Registered candidate generators by pruning name."""


def get_generator(name: str) -> CandidateGenerator:
    """A new generator for pruning ``name``; a RaypathError listing the names otherwise."""
    try:
        return GENERATORS[name]()
    except KeyError:
        raise RaypathError(f"unknown pruning {name!r}; use one of "
                           f"{', '.join(GENERATORS)}") from None
