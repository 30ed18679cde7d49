"""Candidate interaction sequences for the image method, behind one pluggable interface.

A candidate is a sequence of primitives with one interaction type each (``R``
reflection and ``T`` transmission on faces, ``D`` diffraction on wedges, the
primitive then being the wedge id), no primitive repeated consecutively, at most
``max_num_reflections`` R, ``max_num_transmissions`` T, ``max_num_diffractions`` D
and ``max_depth`` in all. Generators return the candidates grouped by length as integer arrays, so
that the path solver processes each group in one vectorised pass.

Generators (registered by name in :data:`GENERATORS`):

``"none"`` (:class:`BruteForce`)
    Every admissible sequence: the reference.
``"beam"`` (:class:`BeamPruned`)
    Expands the same tree, removing a child only when no ray of the parent's
    image-source beam can reach it: the child face lies entirely on the
    image's side of the parent face's plane, or entirely outside one side
    plane of the pyramid from the image through the convex hull of the parent
    face. Both tests are conservative (a face is removed only if it is
    outside by more than ``BEAM_TOLERANCE * scale``), so the path set is that
    of brute force; the tests of ``tests/test_paths.py`` check it.
``"graph"``
    Pruning by the visibility graph and the beams
    (:class:`raypath.simulator.paths.graph_pruning.GraphPruned`), with the scene's graph loaded
    from the cache or built on first use.

Deviation noted: the beam after a transmission is the pyramid through the
transmitting face only (the intersection with the earlier beam is dropped),
which keeps the test conservative and cheap.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Protocol

import numpy as np
import numpy.typing as npt

from raypath.simulator.errors import RaypathError
from raypath.simulator.interactions import InteractionType
from raypath.visibility.compiled import jit, use

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


BEAM_TOLERANCE = 1e-7
"""A face is outside a beam only if outside by more than this fraction of the scene size."""
APERTURE_CHUNK = 1 << 15
"""Parents whose aperture planes the beam test holds at once (bounds memory)."""
MAX_CANDIDATES = int(os.environ.get("RAYPATH_MAX_CANDIDATES", 50_000_000))
"""Refuse to enumerate more candidate sequences than this (raise, never truncate); about
100 bytes each at depth 3 (set with the RAYPATH_MAX_CANDIDATES environment variable)."""
EXPANSION_CHUNK = 1 << 22
"""(parent, node) pairs expanded at a time: the tree's memory follows the kept children."""
EARLY_REFUSAL = 100.0
"""Refuse at once when the tree, grown to the last depth at its present growth per level,
would exceed the limit this many times over (a runaway such as 50 reflections); nearer
the limit, each depth is checked before it is built, so no legitimate run is refused
on an extrapolation (beam pruning slows the growth with depth)."""


CostCheck = Callable[[list, float], None]
"""``check(level_sizes, factor)``: raise when the tree with these level sizes (index 0
length 1, projected levels included) would cost more than ``factor`` times the budget."""


class TreeTooLarge(RaypathError):
    """The candidate tree would exceed its limit (raised before it is built, or as it is)."""

    def __init__(self, depth: int, built: int, projected: float | None, limit: int,
                 last_depth: int | None = None, growth: float | None = None) -> None:
        self.depth, self.built, self.projected, self.limit = depth, built, projected, limit
        if last_depth is not None:
            grow = (f": growing x{growth:.3g} per level, depths {depth}-{last_depth} would add "
                    f"about {projected:.2g} more")
        elif projected:
            grow = f": depth {depth} alone would add about {projected:.3g} more"
        else:
            grow = f" while building depth {depth}"
        super().__init__(f"the path tree would exceed {limit:,} candidate sequences ({built:,} "
                         f"up to depth {depth - 1}{grow}); lower the interaction orders "
                         f"(--max-reflections, --max-transmissions, --max-depth) or raise "
                         f"RAYPATH_MAX_CANDIDATES")


def _wedge_arrays(w) -> dict:
    return {"wedge_start": w.start, "wedge_end": w.end,
            "wedge_faces": np.stack([w.face0, w.facen], axis=1),
            "wedge_frame": np.stack([w.n0, w.nn, w.t0, w.tn], axis=1)}


GEOMETRY_CACHE_SIZE = 4
"""Face geometries kept in memory (:meth:`FaceGeometry.from_scene`)."""
_GEOMETRIES: "OrderedDict[tuple, FaceGeometry]" = OrderedDict()


@dataclass(frozen=True, eq=False)
class FaceGeometry:
    """Per-face arrays the image method needs (frequency-free, from ``Scene.faces``).

    Attributes
    ----------
    normal : (F, 3) float64, offset : (F,) float64
        Planes ``normal . x = offset`` [m].
    hull : (F, m, 3) float64
        Convex-hull vertices of each face in its plane, counter-clockwise about
        the normal, padded by repeating the last vertex.
    tri_a, tri_e1, tri_e2 : (F, k, 3) float64
        Corner and edge vectors of each face's triangles, padded by repetition;
        ``num_triangles`` (F,) gives the real count.
    scale : float
        Scene size [m] (unit of tolerances).
    wedge_start, wedge_end : (W, 3) float64
        End points [m] of the scene's wedges (``Scene.wedges``), for the beam tests of
        diffraction candidates; empty when not given.
    wedge_faces : (W, 2) int64
        The 0-face and n-face of each wedge.
    wedge_frame : (W, 4, 3) float64
        ``n0, nn, t0, tn`` of each wedge (free-sector tests).
    """

    normal: FloatArray
    offset: FloatArray
    hull: FloatArray
    tri_a: FloatArray
    tri_e1: FloatArray
    tri_e2: FloatArray
    num_triangles: IntArray
    scale: float
    wedge_start: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    wedge_end: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    wedge_faces: IntArray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    wedge_frame: FloatArray = field(default_factory=lambda: np.zeros((0, 4, 3)))

    @classmethod
    def from_scene(cls, scene, wedges: bool = True) -> "FaceGeometry":
        """The scene's face arrays; with ``wedges=False`` no wedge is extracted (a
        request without diffraction and without the visibility graph needs none).
        The last :data:`GEOMETRY_CACHE_SIZE` are kept by scene content (a city's take
        seconds to build, and every new transmitter needs them)."""
        key = (scene.content_hash, bool(wedges))
        hit = _GEOMETRIES.get(key)
        if hit is not None:
            _GEOMETRIES.move_to_end(key)
            return hit
        geometry = cls._build(scene, wedges)
        _GEOMETRIES[key] = geometry
        while len(_GEOMETRIES) > GEOMETRY_CACHE_SIZE:
            _GEOMETRIES.popitem(last=False)
        return geometry

    @classmethod
    def _build(cls, scene, wedges: bool) -> "FaceGeometry":
        faces, v, t = scene.faces, scene.vertices, scene.triangles
        n_faces = len(faces)
        kmax = max((len(x) for x in faces.triangles), default=1)
        hulls = []
        tri = np.zeros((n_faces, kmax), dtype=np.int64)
        for f, tris in enumerate(faces.triangles):
            tri[f, :len(tris)] = tris
            tri[f, len(tris):] = tris[-1]
            hulls.append(_planar_hull(v[np.unique(t[tris])], faces.normal[f]))
        m = max(len(h) for h in hulls) if hulls else 1
        hull = np.stack([np.concatenate([h, np.repeat(h[-1:], m - len(h), axis=0)])
                         for h in hulls]) if hulls else np.zeros((0, 1, 3))
        corners = v[t[tri]] if n_faces else np.zeros((0, kmax, 3, 3))
        return cls(normal=faces.normal, offset=faces.offset, hull=hull,
                   tri_a=corners[:, :, 0], tri_e1=corners[:, :, 1] - corners[:, :, 0],
                   tri_e2=corners[:, :, 2] - corners[:, :, 0],
                   num_triangles=np.array([len(x) for x in faces.triangles], dtype=np.int64),
                   scale=float(scene.scale), **(_wedge_arrays(scene.wedges) if wedges else {}))

    def __len__(self) -> int:
        return len(self.offset)

    @property
    def num_wedges(self) -> int:
        return len(self.wedge_start)

    def in_free_sector(self, wedge: IntArray, points: FloatArray, tol: float
                       ) -> npt.NDArray[np.bool_]:
        """(k,): whether any of ``points`` (k, m, 3) lies strictly in the free sector of
        ``wedge`` (k,): in front of one of its faces, or behind both (a half-plane's own
        plane beyond its edge). A convex primitive meets the free sector iff a vertex does."""
        rel = points - self.wedge_start[wedge][:, None, :]
        fr = self.wedge_frame[wedge]                                    # (k, 4, 3)
        d = np.einsum("kmi,kji->kmj", rel, fr)                          # (k, m, 4)
        free = (d[..., 0] > tol) | (d[..., 1] > tol) | ((d[..., 2] < -tol) & (d[..., 3] < -tol))
        return free.any(axis=1)

    @cached_property
    def hull_count(self) -> IntArray:
        """(F,): vertices of each face's hull before its padding (repeats of the last)."""
        return _unpadded_counts(self.hull)

    @cached_property
    def node_hull_count(self) -> IntArray:
        """(F + W,): :attr:`hull_count`, then the wedges' vertex counts (2, or 1 when
        the hull rows are narrower)."""
        return _unpadded_counts(self.node_hull)

    @cached_property
    def node_hull(self) -> FloatArray:
        """(F + W, m, 3): face hulls, then each wedge's two end points padded by repetition."""
        m = self.hull.shape[1]
        seg = np.stack([self.wedge_start, self.wedge_end], axis=1)
        if m > 2:
            seg = np.concatenate([seg, np.repeat(seg[:, -1:], m - 2, axis=1)], axis=1)
        elif m < 2:
            return np.concatenate([np.concatenate([self.hull, self.hull], axis=1), seg], axis=0)
        return np.concatenate([self.hull, seg], axis=0)

    @cached_property
    def gram(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Per face triangle (F, k): the Gram entries ``e1.e1``, ``e1.e2``, ``e2.e2`` of its
        edge vectors and their determinant, for barycentric point-in-triangle tests."""
        d00 = np.einsum("fki,fki->fk", self.tri_e1, self.tri_e1)
        d01 = np.einsum("fki,fki->fk", self.tri_e1, self.tri_e2)
        d11 = np.einsum("fki,fki->fk", self.tri_e2, self.tri_e2)
        return d00, d01, d11, d00 * d11 - d01 * d01

    def contains(self, points: FloatArray, face: IntArray, eps: float = 1e-9) -> npt.NDArray[np.bool_]:
        """Whether each point (M, 3), assumed on its face's plane, lies in face ``face`` (M,).

        Inclusive by ``eps`` in barycentric coordinates, so a point on the seam of
        two triangles of one face is inside (once: the face is one primitive).
        """
        inside = np.zeros(len(points), dtype=bool)
        d00, d01, d11, den = self.gram
        for slot in range(self.tri_a.shape[1]):
            rows = np.flatnonzero(~inside & (self.num_triangles[face] > slot))
            if not len(rows):
                break
            f = face[rows]
            w = points[rows] - self.tri_a[f, slot]
            d20 = np.einsum("ij,ij->i", w, self.tri_e1[f, slot])
            d21 = np.einsum("ij,ij->i", w, self.tri_e2[f, slot])
            dd = den[f, slot]
            b1 = (d11[f, slot] * d20 - d01[f, slot] * d21) / dd
            b2 = (d00[f, slot] * d21 - d01[f, slot] * d20) / dd
            inside[rows] = (b1 >= -eps) & (b2 >= -eps) & (1.0 - b1 - b2 >= -eps)
        return inside


def _planar_hull(points: FloatArray, normal: FloatArray) -> FloatArray:
    """Convex hull (Andrew's monotone chain) of coplanar points, CCW about ``normal``."""
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.5:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    xy = np.stack([points @ u, points @ w], axis=1)
    order = np.lexsort((xy[:, 1], xy[:, 0]))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[int] = []
    for i in order:
        while len(lower) >= 2 and cross(xy[lower[-2]], xy[lower[-1]], xy[i]) <= 0:
            lower.pop()
        lower.append(i)
    upper: list[int] = []
    for i in order[::-1]:
        while len(upper) >= 2 and cross(xy[upper[-2]], xy[upper[-1]], xy[i]) <= 0:
            upper.pop()
        upper.append(i)
    hull = lower[:-1] + upper[:-1]
    return points[hull] if hull else points[:1]


@dataclass(frozen=True)
class CandidateGroup:
    """Candidates of one length ``j``: ``faces`` (n, j) int64 and ``types`` (n, j) uint8."""

    faces: IntArray
    types: npt.NDArray[np.uint8]

    def __len__(self) -> int:
        return len(self.faces)


class CandidateGenerator(Protocol):
    """Interface of a candidate generator (see module docstring)."""

    name: str

    def generate(self, geometry: FaceGeometry, source: FloatArray, max_num_reflections: int,
                 max_num_transmissions: int, max_depth: int) -> list[CandidateGroup]:
        """Candidate groups of lengths 1 .. max_depth (index 0 holds length 1)."""
        ...


def _unpadded_counts(rows: FloatArray) -> IntArray:
    """(N,): per row of points (N, m, 3) padded by repeating its last point, the points
    before the padding."""
    if not len(rows):
        return np.zeros(0, np.int64)
    same = np.all(rows == rows[:, -1:], axis=2)            # (N, m): equal to the last
    trailing = np.cumprod(same[:, ::-1], axis=1).sum(axis=1)
    return np.ascontiguousarray(rows.shape[1] - trailing + 1, dtype=np.int64)


def _reflect(points: FloatArray, normal: FloatArray, offset: FloatArray) -> FloatArray:
    dist = np.einsum("ij,ij->i", points, normal) - offset
    return points - 2.0 * dist[:, None] * normal


def candidate_images(geometry: FaceGeometry, tx: FloatArray, faces: IntArray,
                     types: npt.NDArray[np.uint8]) -> FloatArray:
    """Source images (C, j + 1, 3) [m] of ``tx`` ((3,) or one per candidate (C, 3)):
    ``[:, i + 1]`` is the image after interactions 0..i.

    A reflection mirrors the previous image across the face's plane; a transmission
    leaves it unchanged (rays are not deflected, as in Sionna RT).
    """
    n_c, j = faces.shape
    images = np.empty((n_c, j + 1, 3))
    images[:, 0] = tx
    for i in range(j):
        f = faces[:, i]
        prev = images[:, i]
        dist = np.einsum("ij,ij->i", prev, geometry.normal[f]) - geometry.offset[f]
        refl = (types[:, i] == InteractionType.REFLECTION)[:, None]
        images[:, i + 1] = np.where(refl, prev - 2.0 * dist[:, None] * geometry.normal[f], prev)
    return images


def plane_crossing(geometry: FaceGeometry, face: IntArray, p: FloatArray, target: FloatArray
                   ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Where the segments ``p -> target`` (M, 3) cross the planes of faces ``face`` (M,).

    Returns the points (M, 3) [m] and whether each crossing lies strictly between the
    ends and inside its face (the image method's back-tracking step); rows that miss
    hold ``p``.
    """
    n = geometry.normal[face]
    dirv = target - p
    den = np.einsum("ij,ij->i", n, dirv)
    num = geometry.offset[face] - np.einsum("ij,ij->i", n, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    ok = (den != 0) & (t > 0.0) & (t < 1.0)
    x = p + np.where(ok, t, 0.0)[:, None] * dirv
    return x, ok & geometry.contains(x, face)


class _TreeExpansion:
    """Level-by-level expansion of the sequence tree; subclasses choose which children to keep.

    Children are *nodes*: faces ``0 .. F-1`` and, when diffractions are allowed,
    wedges ``F .. F+W-1`` (the node ids of :mod:`raypath.visibility.graph`); a wedge child
    becomes a ``D`` interaction with primitive ``node - F``. Rules shared by every
    generator (exact, so that all give the same path set): no node twice in a
    row, and no wedge directly before or after one of its own faces (the ray
    would run inside that face's plane).
    """

    name = "tree"

    def keep(self, geometry: FaceGeometry, last_face: IntArray, images: FloatArray,
             parent: IntArray, child: IntArray) -> npt.NDArray[np.bool_]:
        """Which (parent, child) pairs to expand; ``last_face`` (last node, -1 at the root) and
        ``images`` (image source, NaN once the sequence has a diffraction) are per parent."""
        return np.ones(len(child), dtype=bool)

    def generate(self, geometry: FaceGeometry, source: FloatArray, max_num_reflections: int,
                 max_num_transmissions: int, max_depth: int,
                 max_num_diffractions: int = 0, max_candidates: int | None = None,
                 cost_check: CostCheck | None = None) -> list[CandidateGroup]:
        """Candidate groups of lengths 1 .. max_depth (index 0 holds length 1).

        Before each depth is built, the tree's size is projected from its growth per
        level: over ``max_candidates`` (default :data:`MAX_CANDIDATES`) for the next
        depth, or :data:`EARLY_REFUSAL` times over it for the last, raises
        :class:`TreeTooLarge`; ``cost_check`` (the solver's time budget) is called with
        the level sizes and the next one projected (factor 1), then with every level
        up to ``max_depth`` projected (factor :data:`EARLY_REFUSAL`).
        """
        n_faces = len(geometry)
        n_wedges = geometry.num_wedges if max_num_diffractions > 0 else 0
        n_nodes = n_faces + n_wedges
        faces = np.zeros((1, 0), dtype=np.int64)
        types = np.zeros((1, 0), dtype=np.uint8)
        images = np.asarray(source, dtype=np.float64).reshape(1, 3)
        counts = {c: np.zeros(1, dtype=np.int64) for c in (InteractionType.REFLECTION, InteractionType.TRANSMISSION, InteractionType.DIFFRACTION)}
        limits = {InteractionType.REFLECTION: max_num_reflections, InteractionType.TRANSMISSION: max_num_transmissions,
                  InteractionType.DIFFRACTION: max_num_diffractions}
        last = np.full(1, -1, dtype=np.int64)
        wedge_faces = geometry.wedge_faces
        groups: list[CandidateGroup] = []
        total = 0
        max_candidates = MAX_CANDIDATES if max_candidates is None else int(max_candidates)
        for depth in range(max_depth):
            if n_nodes == 0 or len(faces) == 0:
                groups.append(CandidateGroup(np.zeros((0, depth + 1), np.int64),
                                             np.zeros((0, depth + 1), np.uint8)))
                faces = faces[:0]
                continue
            if depth >= 2 and len(groups[-2].faces):
                growth = len(faces) / len(groups[-2].faces)
                if total + len(faces) * growth > max_candidates:
                    raise TreeTooLarge(depth + 1, total, len(faces) * growth, max_candidates)
                ahead = projected_levels(len(faces), growth, max_depth - depth)
                if total + sum(ahead) > EARLY_REFUSAL * max_candidates:
                    raise TreeTooLarge(depth + 1, total, sum(ahead), max_candidates, max_depth,
                                       growth)
                if cost_check is not None:
                    sizes = [float(len(g)) for g in groups]
                    cost_check(sizes + ahead[:1], 1.0)
                    cost_check(sizes + ahead, EARLY_REFUSAL)
            level = [[] for _ in range(7)]
            per = max(1, EXPANSION_CHUNK // max(n_nodes, 1))
            for p0 in range(0, len(faces), per):
                out = self._children(geometry, faces, types, images, last, counts, limits,
                                     np.arange(p0, min(len(faces), p0 + per)), n_faces,
                                     n_wedges, wedge_faces)
                for acc, part in zip(level, out):
                    acc.append(part)
                if total + sum(len(a) for codes in level[0] for a in codes) > max_candidates:
                    raise TreeTooLarge(depth + 1, total, None, max_candidates)
            faces, types, images, last = (_join(level[0]), _join(level[1]), _join(level[2]),
                                          _join(level[3]))
            counts = {code: _join(level[4 + i]) for i, code in enumerate(counts)}
            total += len(faces)
            groups.append(CandidateGroup(faces, types))
        return groups

    def _children(self, geometry, faces, types, images, last, counts, limits, parents,
                  n_faces, n_wedges, wedge_faces):
        """The kept children of ``parents``: faces, types, images, last node and the
        interaction counts, each as per-code lists (reflection, transmission, diffraction
        order; concatenated by :func:`_join` in that order over all chunks)."""
        n_nodes = n_faces + n_wedges
        parent = np.repeat(parents, n_nodes)
        child = np.tile(np.arange(n_nodes), len(parents))
        lp = last[parent]
        ok = child != lp
        if n_wedges:
            w_after = child >= n_faces          # wedge child after one of its faces
            ok &= ~(w_after & np.any(wedge_faces[np.where(w_after, child - n_faces, 0)]
                                     == lp[:, None], axis=1))
            f_after = (lp >= n_faces) & (child < n_faces)   # face child after its wedge
            ok &= ~(f_after & np.any(wedge_faces[np.where(f_after, lp - n_faces, 0)]
                                     == child[:, None], axis=1))
        parent, child = parent[ok], child[ok]
        keep = self.keep(geometry, last, images, parent, child)
        parent, child = parent[keep], child[keep]
        is_wedge = child >= n_faces
        new_f, new_t, new_img, new_last = [], [], [], []
        new_counts: dict[int, list] = {c: [] for c in counts}
        for code in (InteractionType.REFLECTION, InteractionType.TRANSMISSION,
                     InteractionType.DIFFRACTION):
            sel = (counts[code][parent] < limits[code]) & (
                is_wedge if code == InteractionType.DIFFRACTION else ~is_wedge)
            p, c = parent[sel], child[sel]
            prim = c - n_faces if code == InteractionType.DIFFRACTION else c
            new_f.append(np.concatenate([faces[p], prim[:, None]], axis=1))
            new_t.append(np.concatenate([types[p], np.full((len(p), 1), code, np.uint8)], 1))
            img = images[p]
            if code == InteractionType.REFLECTION:
                img = _reflect(img, geometry.normal[c], geometry.offset[c])
            elif code == InteractionType.DIFFRACTION:
                img = np.full_like(img, np.nan)     # no image source past an edge
            new_img.append(img)
            new_last.append(c)
            for k in counts:
                new_counts[k].append(counts[k][p] + (k == code))
        return (new_f, new_t, new_img, new_last, *(new_counts[k] for k in counts))


class BruteForce(_TreeExpansion):
    """Every sequence with no node repeated consecutively (the reference)."""

    name = "none"


class BeamPruned(_TreeExpansion):
    """Brute force minus children outside the parent's image-source beam (conservative).

    Wedge children are tested like faces, with the edge segment's two end points
    as the hull. Past a diffraction there is no image source (the next segment
    leaves from a point on an edge), so the children of such parents are kept.
    """

    name = "beam"

    def keep(self, geometry: FaceGeometry, last_face: IntArray, images: FloatArray,
             parent: IntArray, child: IntArray) -> npt.NDArray[np.bool_]:
        tol = BEAM_TOLERANCE * geometry.scale
        n_faces = len(geometry)
        keep = np.ones(len(child), dtype=bool)
        if not len(child):
            return keep
        has_image = np.isfinite(images[:, 0])
        # The source or image must not lie in the child's plane (no reflection or crossing).
        rows = np.flatnonzero(has_image[parent] & (child < n_faces))
        h = (np.einsum("ij,ij->i", images[parent[rows]], geometry.normal[child[rows]])
             - geometry.offset[child[rows]])
        keep[rows] = np.abs(h) > 0.0
        if geometry.num_wedges and (child.max() >= n_faces or last_face.max() >= n_faces):
            keep &= self._free_sectors(geometry, last_face, images, parent, child, tol)
        aperture = has_image & (last_face >= 0) & (last_face < n_faces)   # per parent
        has = np.flatnonzero(keep & aperture[parent])
        if not len(has):
            return keep
        # The tests depend on the parent (aperture face, image) and the child's hull only:
        # the aperture's planes once per parent, then each (parent, child) pair in a
        # compiled loop over the child's own hull vertices (early exits).
        hull = geometry.node_hull if child.max() >= n_faces else geometry.hull
        counts = geometry.node_hull_count if child.max() >= n_faces else geometry.hull_count
        hull = np.ascontiguousarray(hull)
        has = has[np.argsort(parent[has], kind="stable")]
        bounds = np.searchsorted(parent[has], np.arange(0, len(images) + APERTURE_CHUNK,
                                                        APERTURE_CHUNK))
        for k, p0 in enumerate(range(0, len(images), APERTURE_CHUNK)):
            rows = has[bounds[k]:bounds[k + 1]]
            if not len(rows):
                continue
            ok_p = aperture[p0:p0 + APERTURE_CHUNK]
            a = np.where(ok_p, last_face[p0:p0 + APERTURE_CHUNK], 0)
            img = np.where(ok_p[:, None], images[p0:p0 + APERTURE_CHUNK], 0.0)
            planes, nplanes = self._aperture_planes(geometry, a, img)
            out = np.empty(len(rows), dtype=np.bool_)
            use(_outside_pairs)(planes, nplanes, (parent[rows] - p0).astype(np.int64),
                                child[rows].astype(np.int64), hull, counts, float(tol), out)
            keep[rows] = ~out
        return keep

    @staticmethod
    def _free_sectors(geometry: FaceGeometry, last_face: IntArray, images: FloatArray,
                      parent: IntArray, child: IntArray, tol: float) -> npt.NDArray[np.bool_]:
        """A ray reaches a wedge from, and leaves it towards, its free sector only: the
        previous node (the source at the root) and the next one must each have a point in
        it (exact, since the sector does not depend on the point of the edge)."""
        n_faces = len(geometry)
        keep = np.ones(len(child), dtype=bool)
        hull = geometry.node_hull
        rows = np.flatnonzero(child >= n_faces)                 # wedge children
        if len(rows):
            w = child[rows] - n_faces
            lp = last_face[parent[rows]]
            root = lp < 0
            pts = hull[np.where(root, 0, lp)]
            pts = np.where(root[:, None, None], images[parent[rows]][:, None, :], pts)
            keep[rows] = geometry.in_free_sector(w, pts, tol)
        rows = np.flatnonzero(last_face[parent] >= n_faces)     # children of wedges
        if len(rows):
            w = last_face[parent[rows]] - n_faces
            keep[rows] &= geometry.in_free_sector(w, hull[child[rows]], tol)
        return keep

    @staticmethod
    def _aperture_planes(geometry: FaceGeometry, a: IntArray, img: FloatArray
                         ) -> tuple[FloatArray, IntArray]:
        """Per parent (U,): the half-spaces ``n . x - d > t`` (U, 1 + m, 5) whose
        complement a child must leave no vertex in: the image's side of the aperture
        face ``a`` (``t = tol``), then the cone from the image through each edge of the
        aperture's hull (``t = -tol |n|``, column 4 holding ``|n|``), with their count."""
        n_a = geometry.normal[a]
        side = np.sign(np.einsum("ij,ij->i", img, n_a) - geometry.offset[a])
        ap = geometry.hull[a]                                              # (U, m, 3)
        e0 = ap - img[:, None, :]
        e1 = np.roll(ap, -1, axis=1) - img[:, None, :]
        side_n = np.cross(e0, e1)                                          # (U, m, 3)
        centre = ap.mean(axis=1) - img
        side_n *= np.sign(np.einsum("kmi,ki->km", side_n, centre))[..., None]
        norm = np.linalg.norm(side_n, axis=-1)                              # (U, m)
        m = ap.shape[1]
        planes = np.zeros((len(a), 1 + m, 5))
        planes[:, 0, :3] = side[:, None] * n_a
        planes[:, 0, 3] = side * geometry.offset[a]
        planes[:, 0, 4] = -1.0                     # marks the aperture plane (beyond: > tol)
        live = norm > 0                             # padded hull vertices give no edge
        nplanes = 1 + live.sum(axis=1)
        order = np.argsort(~live, axis=1, kind="stable")
        sn = np.take_along_axis(side_n, order[..., None], axis=1)
        nm = np.take_along_axis(norm, order, axis=1)
        planes[:, 1:, :3] = sn
        planes[:, 1:, 3] = np.einsum("kmi,ki->km", sn, img)
        planes[:, 1:, 4] = nm
        return np.ascontiguousarray(planes), nplanes.astype(np.int64)


@jit
def _outside_pairs(planes, nplanes, parent, child, hull, counts, tol, out):
    """Kernel of :meth:`BeamPruned.keep`: ``out[r]`` whether child ``child[r]`` lies
    entirely beyond the aperture of parent ``parent[r]`` (every hull vertex more than
    ``tol`` on the image's side of the aperture plane) or entirely outside one plane of
    its cone (every vertex beyond ``tol |n|``), from :meth:`BeamPruned._aperture_planes`."""
    for r in range(parent.shape[0]):
        p = parent[r]
        c = child[r]
        m = counts[c]
        result = False
        for k in range(nplanes[p]):
            nx = planes[p, k, 0]
            ny = planes[p, k, 1]
            nz = planes[p, k, 2]
            d = planes[p, k, 3]
            beyond = planes[p, k, 4] < 0.0
            limit = tol if beyond else -tol * planes[p, k, 4]
            every = True
            for v in range(m):
                h = nx * hull[c, v, 0] + ny * hull[c, v, 1] + nz * hull[c, v, 2] - d
                if (beyond and not h > limit) or (not beyond and not h < limit):
                    every = False
                    break
            if every:
                result = True
                break
        out[r] = result


def projected_levels(last_level: int, growth: float, levels: int) -> list[float]:
    """Candidates of each of the next ``levels`` depths when each has ``growth`` times
    the previous (``last_level`` in the last one built); capped at 1e300."""
    out, size = [], float(last_level)
    log_size = math.log10(max(size, 1.0))
    for _ in range(max(levels, 0)):
        log_size += math.log10(growth) if growth > 0 else -math.inf
        size = 1e300 if log_size > 300 else size * growth
        out.append(size)
    return out


def _join(parts: list) -> np.ndarray:
    """Concatenate per-code chunk outputs in code order: ``parts`` is a list (chunks) of
    lists (codes) of arrays."""
    return np.concatenate([a for codes in zip(*parts) for a in codes])
