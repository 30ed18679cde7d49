"""Candidate generation pruned by the visibility graph (and the image-source beams).

:class:`GraphPruned` expands the same sequence tree as the generators of
:mod:`raypath.simulator.paths.candidates` and keeps a child face only if

- at the first level, the transmitter sees the face or wedge (exact from-point
  visibility, :func:`raypath.visibility.graph.visible_from_point`);
- deeper, the visibility graph has an arc from the parent node, leaving from the
  side the ray leaves on (either side for a face after a diffraction, where no
  image source fixes it; side 0 for a wedge), to the child. The ray leaves the parent on the side
  opposite its image source (for a reflection the image is mirrored behind the
  face; for a transmission the source side is where the ray came from);
- and the child passes the image-beam test of :class:`BeamPruned`.

Every removed child is one that no valid path can use (the graph is lossless and
the beam test conservative), so the path set is that of brute force; the tests in
``tests/test_visibility_paths.py`` compare all three modes.

:class:`CachedGraphPruned` (pruning ``"graph"``) loads or builds the scene's graph on
first use; :func:`raypath.simulator.paths.solver.graph_path_solver` gives a configured
:class:`~raypath.simulator.paths.solver.PathSolver` with a given graph.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.visibility_cache import cached_graph
from raypath.simulator.paths.candidates import (BeamPruned, CandidateGenerator, CandidateGroup,
                                                FaceGeometry)
from raypath.visibility.exact import VisibilityScene
from raypath.visibility.graph import VisibilityGraph, visible_from_point

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class GraphPruned(BeamPruned):
    """Brute force minus children the graph or the beam proves unreachable.

    Parameters
    ----------
    graph : VisibilityGraph
        Graph of the scene the solver traces.
    scene
        The same scene (for the from-point visibility of the transmitter).
    beam : bool
        Also apply the image-beam test (default True).
    """

    name = "graph"

    def __init__(self, graph: VisibilityGraph, scene, beam: bool = True) -> None:
        if graph.content_hash != scene.content_hash:
            raise ValueError("the visibility graph was built for another scene")
        self.graph = graph
        self.scene = scene
        self.beam = beam
        self._vis = VisibilityScene(scene)
        self._first: np.ndarray | None = None

    def generate(self, geometry: FaceGeometry, source: FloatArray, max_num_reflections: int,
                 max_num_transmissions: int, max_depth: int,
                 max_num_diffractions: int = 0, **limits) -> list[CandidateGroup]:
        seen = visible_from_point(self._vis, np.asarray(source, dtype=np.float64),
                                  wedges=max_num_diffractions > 0)
        self._first = seen.nodes        # faces and wedges (graph node ids)
        return super().generate(geometry, source, max_num_reflections, max_num_transmissions,
                                max_depth, max_num_diffractions, **limits)

    def keep(self, geometry: FaceGeometry, last_face, images, parent, child) -> npt.NDArray[np.bool_]:
        """Which (parent, child) rows to expand (``last_face``, ``images`` are per parent)."""
        keep = (super().keep(geometry, last_face, images, parent, child) if self.beam
                else np.ones(len(child), dtype=bool))
        a_all = last_face[parent]
        root = a_all < 0
        if root.any():
            keep[root] &= np.isin(child[root], self._first)
        deep = np.flatnonzero(~root & keep)
        if len(deep):
            a = a_all[deep]
            img = images[parent[deep]]
            b = child[deep]
            n_faces = self.graph.num_faces
            face = a < n_faces
            known = face & np.isfinite(img[:, 0])
            af = np.where(face, a, 0)
            h = np.einsum("ij,ij->i", np.where(known[:, None], img, 0.0),
                          geometry.normal[af]) - geometry.offset[af]
            leave = -np.sign(h).astype(np.int64)
            # A face after a diffraction has no image source: it may be left from either side.
            ok = np.where(known, (leave != 0) & self.graph.connected(
                a, np.where(leave == 0, 1, leave), b), False)
            unknown = face & ~known
            if unknown.any():
                ok[unknown] = (self.graph.connected(a[unknown], np.ones(unknown.sum(), np.int64),
                                                    b[unknown])
                               | self.graph.connected(a[unknown],
                                                      -np.ones(unknown.sum(), np.int64),
                                                      b[unknown]))
            if (~face).any():               # wedges are left from their free region (side 0)
                ok[~face] = self.graph.connected(a[~face], np.zeros((~face).sum(), np.int64),
                                                 b[~face])
            keep[deep] = ok
        return keep


class CachedGraphPruned:
    """Pruning by the visibility graph, resolved per scene (:meth:`for_scene`).

    The graph of a scene is loaded from the on-disk cache, or built there on first
    use (:func:`raypath.simulator.io.visibility_cache.cached_graph`; seconds for a street
    canyon, minutes for hundreds of faces); the generator of the last scene is kept.
    """

    name = "graph"

    def __init__(self) -> None:
        self._last: tuple[str, CandidateGenerator] | None = None

    def for_scene(self, scene) -> CandidateGenerator:
        if self._last is None or self._last[0] != scene.content_hash:
            graph, _ = cached_graph(scene)
            self._last = (scene.content_hash, GraphPruned(graph, scene))
        return self._last[1]

    def generate(self, *args, **kwargs):
        raise RaypathError("graph pruning needs the scene: call for_scene(scene) first")


class RootVisibleBeam(BeamPruned):
    """Beam pruning, with the first faces restricted to those the transmitter sees.

    The first level of :class:`raypath.simulator.paths.graph_pruning.GraphPruned` without the
    graph: exact from-point visibility (:func:`raypath.visibility.graph.visible_from_point`,
    lossless: uncertain faces are kept), so the path set is that of brute force. For
    scenes whose visibility graph is too large to build (thousands of faces), where
    beam pruning alone would expand every face at the root.
    """

    name = "visible"

    def __init__(self, scene) -> None:
        self._vis = VisibilityScene(scene)
        self._first: IntArray | None = None
        self.root_stats: dict = {}

    def generate(self, geometry: FaceGeometry, source: FloatArray, max_num_reflections: int,
                 max_num_transmissions: int, max_depth: int,
                 max_num_diffractions: int = 0, **limits) -> list[CandidateGroup]:
        self._first, self.root_stats = root_visibility(
            self._vis, geometry, np.asarray(source, dtype=np.float64), max_num_diffractions > 0)
        return super().generate(geometry, source, max_num_reflections, max_num_transmissions,
                                max_depth, max_num_diffractions, **limits)

    def keep(self, geometry: FaceGeometry, last_face: IntArray, images: FloatArray,
             parent: IntArray, child: IntArray) -> npt.NDArray[np.bool_]:
        keep = super().keep(geometry, last_face, images, parent, child)
        root = last_face[parent] < 0
        if root.any():
            keep[root] &= np.isin(child[root], self._first)
        return keep


def root_visibility(vis: VisibilityScene, geometry: FaceGeometry, source: FloatArray,
                    wedges: bool) -> tuple[IntArray, dict]:
    """The nodes (faces, then wedges when ``wedges``) that ``source`` sees, as
    :func:`raypath.visibility.graph.visible_from_point` decides them, faster.

    Faces are decided first by their lit parts
    (:func:`raypath.simulator.coverage.lit_regions.faces_seen_from_point`): a face with a
    lit part is seen when the segment from the source to a point deep inside that part
    is free (ray cast); a face left with no lit part is unseen (every segment to it
    meets the interior of another piece, up to the growth of the shadows: a gap
    narrower than twice :data:`~raypath.simulator.coverage.lit_regions.SEEN_GAP` of the
    scene size is shut). The exact test decides the faces whose lit part is too thin
    for a witness, whose witness the ray cast rejects or whose booleans failed, and the
    wedges.
    Returns the node ids and counts (``root_lit_faces``, ``root_unseen_faces``,
    ``root_exact_nodes``, ``root_visibility_s``)."""
    from raypath.simulator.coverage.lit_regions import faces_seen_from_point, scene_pieces

    t0 = time.perf_counter()
    F = vis.num_faces
    d = geometry.normal @ source - geometry.offset
    faces = np.flatnonzero(np.abs(d) > vis.tol)
    witness, failed = faces_seen_from_point(scene_pieces(geometry), geometry.normal,
                                            geometry.offset, source, faces, geometry.scale)
    has = np.isfinite(witness[:, 0])
    free = np.zeros(len(faces), dtype=bool)
    if has.any():
        ends = witness[has]
        free[has] = ~vis.caster.occluded(np.broadcast_to(source, ends.shape), ends,
                                         np.full(len(ends), -1), faces[has])
    lit = faces[free]
    undecided = faces[(has & ~free) | failed]
    rest = list(undecided)
    if wedges:
        rest += list(range(F, F + vis.num_wedges))
    nodes = lit.astype(np.int64)
    if rest:
        exact = visible_from_point(vis, source, wedges=wedges, only=np.asarray(rest, np.int64))
        nodes = np.union1d(lit, exact.nodes).astype(np.int64)
    return nodes, {"root_lit_faces": int(len(lit)),
                   "root_unseen_faces": int(len(faces) - len(lit) - len(undecided)),
                   "root_exact_nodes": int(len(rest)),
                   "root_visibility_s": time.perf_counter() - t0}
