"""Path trees of coverage maps: the candidate sequences of one transmitter, built once.

A :class:`PathTree` holds every candidate face/wedge sequence of a transmitter with
its images; maps reuse it across tiles, workers and calls (in-memory LRU cache keyed
by scene content, transmitter position, orders and pruning). :func:`resolve_pruning`
picks the pruning for ``"auto"``.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from raypath.simulator.paths import diffraction
from raypath.simulator.paths.candidates import CostCheck, FaceGeometry, candidate_images
from raypath.simulator.paths.pruning import get_generator
from raypath.simulator.paths.solver import PathSolver

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


TREE_CACHE_SIZE = 32
"""Path trees kept in memory (per process), least recently used dropped first."""


_TREES: "OrderedDict[tuple, PathTree]" = OrderedDict()


@dataclass(frozen=True, eq=False)
class PathTree:
    """Candidate sequences of one transmitter, reused across tiles and calls.

    ``groups`` holds per sequence length ``(faces (C, j) int64, types (C, j) uint8,
    images (C, j + 1, 3) float64 [m])``, the candidates with diffractions of each
    length in a group of their own with ``images = None`` (primitives: face ids, wedge
    ids for ``D``); ``offsets`` (len(groups) + 1,) numbers the candidates of all groups
    consecutively (the candidate key of a path). ``wedges`` is set when diffractions
    are allowed. Keyed in the cache by scene content hash, transmitter position, orders
    and pruning.
    """

    geometry: FaceGeometry
    groups: tuple[tuple[IntArray, npt.NDArray[np.uint8], FloatArray | None], ...]
    pruning: str
    seconds: float
    wedges: "diffraction.WedgeArrays | None" = None
    stats: dict = field(default_factory=dict)
    """How the tree was pruned: the root visibility's counts (``root_lit_faces``,
    ``root_unseen_faces``, ``root_exact_nodes``, ``root_visibility_s``) when the
    generator decides the transmitter's visible faces."""

    @property
    def offsets(self) -> IntArray:
        return np.concatenate([[0], np.cumsum([len(g[0]) for g in self.groups])]).astype(np.int64)

    @property
    def num_candidates(self) -> list[int]:
        return [len(g[0]) for g in self.groups]

    @property
    def level_sizes(self) -> list[float]:
        """Candidates per sequence length (index 0: length 1), for cost estimates."""
        sizes = [0.0] * max((g[0].shape[1] for g in self.groups), default=0)
        for g in self.groups:
            sizes[g[0].shape[1] - 1] += len(g[0])
        return sizes


def path_tree(scene, transmitter: npt.ArrayLike, solver: PathSolver, pruning: str,
              cost_check: CostCheck | None = None, wedges: bool = True) -> PathTree:
    """The candidate tree of ``transmitter`` (3,) [m] (from the in-memory cache when
    present); ``cost_check`` is the generator's budget check (see
    :meth:`raypath.simulator.paths.candidates.BruteForce.generate`); ``wedges=False``
    extracts no wedge (the plan needs none)."""
    tx = np.asarray(transmitter, dtype=np.float64).reshape(3)
    key = (scene.content_hash, tuple(tx.tolist()), solver.max_num_reflections,
           solver.max_num_transmissions, solver.max_num_diffractions, solver.max_depth, pruning)
    tree = _TREES.get(key)
    if tree is not None:
        _TREES.move_to_end(key)
        return tree
    t0 = time.perf_counter()
    geometry = FaceGeometry.from_scene(scene, wedges=wedges or bool(solver.max_num_diffractions))
    groups = []
    stats: dict = {}
    if solver.max_depth > 0 and len(geometry):
        gen = get_generator(pruning)
        gen = gen.for_scene(scene) if hasattr(gen, "for_scene") else gen
        extra = ({"max_num_diffractions": solver.max_num_diffractions}
                 if solver.max_num_diffractions else {})
        for g in gen.generate(geometry, tx, solver.max_num_reflections,
                              solver.max_num_transmissions, solver.max_depth,
                              cost_check=cost_check, **extra):
            g, d = diffraction.split_group(g)
            if len(g):
                groups.append((g.faces, g.types, candidate_images(geometry, tx, g.faces, g.types)))
            if len(d):
                groups.append((d.faces, d.types, None))
        stats = dict(getattr(gen, "root_stats", {}))
    wedges = diffraction.WedgeArrays.from_scene(scene) if solver.max_num_diffractions else None
    tree = PathTree(geometry, tuple(groups), pruning, time.perf_counter() - t0, wedges, stats)
    _TREES[key] = tree
    while len(_TREES) > TREE_CACHE_SIZE:
        _TREES.popitem(last=False)
    return tree


def clear_path_trees() -> None:
    """Empty the in-memory path-tree cache (for cold timings)."""
    _TREES.clear()
