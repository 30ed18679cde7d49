"""Exact visibility between faces, wedges and points, in line space.

Question answered: does some segment from a point of primitive A to a point of
primitive B cross no occluder's interior? A **face** is given by its convex
pieces, a **wedge** by its edge segment, a **point** by itself. Every answer is
a :class:`Verdict` whose status is one of

``VISIBLE``
    with a **witness** segment that ray casting (:meth:`RayCaster.occluded`)
    confirms free;
``INVISIBLE_RULE``
    decided by a documented degenerate-input rule (below): no segment with the
    required sides exists at all;
``INVISIBLE_PROVEN``
    proven by line-space subtraction: every line carrying a segment from A to B
    stabs an occluder between them;
``UNCERTAIN``
    neither a witness nor a proof within the budget (:class:`ExactOptions`);
    callers keep the pair (the visibility graph is lossless), and statistics
    count these verdicts separately.

Method (per pair, after the side rules)
---------------------------------------
1. **Splitting rule.** Segments leaving face A from side ``s`` reach only the
   part of B in front of A's plane on that side: B's convex pieces are *split*
   by A's plane and the front halves kept for this side (the back halves belong
   to the query for the other side, so nothing is lost), and symmetrically for
   the side of B that is hit. A wedge's free region is the union of the two
   half-spaces bounded by its face planes (it contains the exterior sector);
   the other primitive is split into the part in front of the 0-face and the
   part behind it but in front of the n-face. After the split neither supporting
   plane cuts the other piece, which is the condition under which the lines
   stabbing both pieces are the convex hull of the lines joining their vertices.
2. **Witness sampling**: segments between stratified points of the two pieces,
   ray cast in one batch; a free one is the witness.
3. **Shaft culling**: occluder candidates are the convex pieces of other faces
   whose bounding sphere meets the bounding sphere of A u B (a k-d tree over
   piece centres, plus the largest pieces tested directly), whose bounding box
   meets the shaft's, that are not wholly outside a facet of the convex hull of
   A u B, and whose part between the two "between" planes (A's plane on the
   departure side, B's plane on the arrival side) is not empty. Only that part
   is an occluder: a line through a in A and b in B meets the region between
   the planes exactly in the open segment (a, b), so a line that stabs the
   clipped occluder carries a blocked segment.
4. **Line-space subtraction.** The lines from A to B, ``L(a, b)`` with
   ``a = sum alpha_i a_i``, ``b = sum beta_j b_j``, satisfy exactly
   ``L(a, b) = sum_ij alpha_i beta_j L(a_i, b_j)``: they lie in the cone spanned
   by the vertex lines. That cone is a cell of a binary space partition of R^6
   grown lazily: a cell is *blocked* when all its generators lie in the closed
   stabbing cone of one occluder (same sign against all its edges); an occluder
   is pushed into a cell only if the cell meets one of its two stabbing cones
   (rejection test on the generators); otherwise the cell is split by the
   hyperplane of one of the occluder's edges that separates its generators
   (double-description step: generators on each side plus the crossings of
   positive-negative pairs). Generators are normalised on the unit sphere of
   R^6 in scene-normalised coordinates. A cell with no occluder left is
   searched for a witness (parameter samples that satisfy the cell's split
   constraints, ray cast); the search stops at the first confirmed witness.
   When a cell's generators would exceed ``max_generators`` (or BSP depth
   ``max_bsp_depth``) the primal pieces are halved instead and the procedure
   restarts on each half with fresh vertex lines, up to ``max_subdivision``
   halvings; what remains open after that is ``UNCERTAIN``, with its reason
   (:data:`UNCERTAIN_REASONS`) in :attr:`Verdict.reason`.

Degenerate-input rules (all tested in ``tests/test_visibility_exact.py``)
-------------------------------------------------------------------------
- A face never sees itself; a wedge never sees itself.
- Closed surfaces separate: leaving a face of a closed (watertight) patch into
  its inside, a segment cannot reach a primitive strictly outside the patch's
  convex hull (and symmetrically at the arrival end), since it would cross the
  surface (Jordan-Brouwer). The same holds for a face lying flush against a
  convex closed body of another patch (a wall standing on a floor slab, a wall
  end against another wall): the side that faces into the body starts inside it.
- Coplanar primitives (B's part in front of A's plane has no extent off it) do
  not see each other: the only connecting segments graze both planes. A wedge
  does not see its own faces for the same reason.
- Faces sharing an edge see each other across a concave corner (each is in
  front of the other's plane) and not across a convex one (each is behind or on
  the other's plane).
- An occluder flush with A or B (lying in its plane) is not an occluder: its
  part strictly between the planes is empty. Nor is an occluder whose plane
  contains all of A or all of B (a wedge edge lying on a floor, a point on a
  wall's plane): a segment ending on that piece meets the plane only at its end.
- Visibility is regularised: segments that only touch occluder edges (grazing
  lines, a set of measure zero) do not make a pair visible, and side products
  within ``side_tolerance`` of zero (in scene-normalised coordinates) count as
  on the boundary. So "invisible" means: no free segment farther than about
  ``side_tolerance * scale`` from every occluder edge.
- Point classification against planes uses a tolerance of ``plane_tolerance *
  scale``; inside that band the sign is re-decided exactly (rational arithmetic
  on the float inputs) against the plane through three input points.
- Flat configurations (all connecting segments in one plane: two parallel or
  meeting wedge edges, a point and an edge) are decided in that plane by the exact
  2-D line-space subtraction of :mod:`raypath.visibility.planar`; occluders lying in the
  plane are grazed, not crossed, and do not occlude. Collinear ones stay
  ``UNCERTAIN``.
- An open cell of the line-space BSP whose generators' side products all have one
  sign holds no real line in its interior (the Plücker quadric is semi-definite
  on it), so it contributes no segment: it is closed as invisible.
- Pieces touching along a line give a root cone that is not pointed; the pair is
  halved (up to ``max_subdivision``) so that the parts away from the contact are
  decided; what stays open is ``UNCERTAIN`` (reason ``"cone"``).

Speed: the inner loops (occluder clipping, witness candidates in a cell, hull
planes, double-description adjacency counts, the sign test above, brute-force
ray hits) are compiled with numba in :mod:`raypath.visibility.kernels`, whose Python
source is the reference (same arithmetic in the same order; tested equal).

References
----------
S. Teller, "Computing the antipenumbra of an area light source", SIGGRAPH 1992.
F. Mora, L. Aveneau, M. Mériaux, "Coherent and exact polygon-to-polygon
visibility", WSCG 2005. S. Nirenstein, E. Blake, J. Gain, "Exact from-region
visibility culling", EGRW 2002. J. Bittner, "Hierarchical techniques for
visibility computations", PhD thesis, CTU Prague, 2002 (lazy line-space BSP).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from raypath.visibility import compiled, kernels
from raypath.visibility.clipping import clip_by_signs
from raypath.visibility.planar import flat_visibility
from raypath.visibility.plucker import Frame, dual, line_through, orientation_sign
from raypath.visibility.status import Status

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class ExactOptions:
    """Budget and tolerances of the exact test (all tolerances relative to the scene size).

    Attributes
    ----------
    samples : int
        Witness samples per piece before the proof (segments tried = samples); 16
        times as many are tried before an ``UNCERTAIN`` verdict.
    max_subdivision : int
        Most primal halvings of a piece pair in the proof.
    max_cells : int
        Most line-space cells per pair; past it the verdict is ``UNCERTAIN``.
    max_bsp_depth : int
        Most line-space splits along one path of a cell's BSP before halving.
    max_generators : int
        Most generators per line-space cell before halving instead.
    side_tolerance : float
        Side products of unit Plücker vectors (scene-normalised) below this are zero.
    plane_tolerance : float
        Point-plane distances below this fraction of the scene size are decided exactly.
    strict_adjacency : bool
        Use the full combinatorial adjacency test in double-description splits
        (minimal generator sets). Off by default: with floating-point incidences of
        thin cones the maximality half of the test can reject a truly adjacent pair
        and lose part of a cell (an unsound proof); only the necessary half (common
        tight set of at least rank - 2 members, on superset incidences) is applied,
        which keeps redundant generators but never loses an extreme ray.
    """

    samples: int = 24
    max_subdivision: int = 2
    max_cells: int = 100
    max_bsp_depth: int = 8
    max_generators: int = 600
    side_tolerance: float = 1e-10
    plane_tolerance: float = 1e-9
    strict_adjacency: bool = False

    def key(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


UNCERTAIN_REASONS = ("budget", "cone", "leaf", "flat")
"""Why a verdict stays uncertain: the cell/depth/generator ``budget`` ran out; a root
``cone`` was not pointed (pieces touching along a line) even after halving; an open
``leaf`` cell gave no confirmed witness; a ``flat`` (coplanar) configuration the 2-D
proof of :mod:`raypath.visibility.planar` left open (collinear, or no confirmed witness)."""


@dataclass(frozen=True)
class Verdict:
    """Outcome of one visibility question (see the module docstring for statuses).

    Attributes
    ----------
    status : Status
    witness : (2, 3) float64 or None
        Free segment [m] from A to B (only for ``VISIBLE``).
    cells : int
        Line-space cells examined (0 when decided by a rule or by sampling).
    reason : str
        Why an ``UNCERTAIN`` verdict stayed open (one of :data:`UNCERTAIN_REASONS`).
    """

    status: Status
    witness: FloatArray | None = None
    cells: int = 0
    reason: str = ""

    @property
    def visible(self) -> bool:
        """Kept by a lossless consumer: visible or not proven invisible."""
        return self.status in (Status.VISIBLE, Status.UNCERTAIN)

    @property
    def proven(self) -> bool:
        return self.status != Status.UNCERTAIN


# ------------------------------------------------------------------ geometry
@dataclass(frozen=True)
class Halfspace:
    """Closed half-space ``normal . x >= offset`` with three defining points for exact signs."""

    normal: FloatArray
    offset: float
    points: FloatArray  # (3, 3): positive side is where their CCW normal points

    def classify(self, x: FloatArray, tol: float,
                 exact: bool = True) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """Sign (-1, 0, +1) and float signed distance of points (n, 3).

        Within ``tol`` of the plane the sign is decided exactly (``exact``) or is 0.
        """
        d = x @ self.normal - self.offset
        s = np.sign(d).astype(np.int64)
        near = np.abs(d) <= tol
        if near.any() and not exact:
            s[near] = 0
        elif near.any():
            t = self.points
            k = np.flatnonzero(near)
            s[k] = orientation_sign(np.broadcast_to(t[0], (len(k), 3)),
                                    np.broadcast_to(t[1], (len(k), 3)),
                                    np.broadcast_to(t[2], (len(k), 3)), x[k])
        return s, d


def _shifted(self: Halfspace, distance: float) -> Halfspace:
    """The half-space moved ``distance`` [m] into itself (float classification only)."""
    return Halfspace(normal=self.normal, offset=self.offset + distance, points=self.points)


Halfspace.shifted = _shifted


def _halfspace(normal, point, tangent_a, tangent_b, flip=False) -> Halfspace:
    """Half-space through ``point`` with unit ``normal``; exact points span the plane."""
    n = np.asarray(normal, float)
    p = np.asarray(point, float)
    t = np.stack([p, p + tangent_a, p + tangent_b])
    if np.cross(t[1] - t[0], t[2] - t[0]) @ n < 0:
        t = t[[0, 2, 1]]
    return Halfspace(normal=n, offset=float(n @ p), points=t)


def clip_polygon(poly: FloatArray, h: Halfspace, tol: float, exact: bool = True) -> FloatArray:
    """The part of a convex polygon (k, 3) (or segment, k = 2) in the closed half-space.

    Vertices within ``tol`` of the plane are classified exactly (``exact``) or as on it;
    the cut is :func:`raypath.visibility.clipping.clip_by_signs`.
    """
    s, d = h.classify(poly, tol, exact)
    if np.all(s >= 0):
        return poly
    if np.all(s <= 0):
        return poly[s == 0]
    out = np.empty((len(poly) + 1, poly.shape[1]))
    m = compiled.use(clip_by_signs)(np.ascontiguousarray(poly, np.float64), len(poly), d, s, out)
    return out[:m]


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    """Row-wise cross product of (..., 3) arrays (cheaper than np.cross on small inputs)."""
    return np.stack([u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
                     u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
                     u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]], axis=-1)


def _extent(poly: FloatArray) -> float:
    """Area for polygons, length for segments, 0 for points [m^2 or m]."""
    if len(poly) < 2:
        return 0.0
    if len(poly) == 2:
        return float(np.linalg.norm(poly[1] - poly[0]))
    c = poly[0]
    return 0.5 * float(np.linalg.norm(_cross(poly[1:-1] - c, poly[2:] - c).sum(axis=0)))


def _clip_all(poly: FloatArray, halfspaces: list[Halfspace], tol: float) -> FloatArray:
    for h in halfspaces:
        poly = clip_polygon(poly, h, tol)
        if len(poly) == 0:
            break
    return poly


def _proper(clipped: FloatArray, original_size: int, tol: float) -> bool:
    """Whether a clipped piece keeps the dimension of the original (polygon/segment/point)."""
    if original_size >= 3:
        return len(clipped) >= 3 and _extent(clipped) > tol * tol
    if original_size == 2:
        return len(clipped) == 2 and _extent(clipped) > tol
    return len(clipped) == 1


def _off_plane(poly: FloatArray, h: Halfspace, tol: float) -> bool:
    """Whether some point of ``poly`` is strictly on the positive side of h's plane."""
    s, _ = h.classify(poly, tol)
    return bool(np.any(s > 0))


@dataclass(frozen=True)
class Piece:
    """A convex part of a primitive: polygon (k, 3), segment (2, 3) or point (1, 3)."""

    points: FloatArray

    @property
    def dim(self) -> int:
        return min(len(self.points) - 1, 2)


@dataclass(frozen=True)
class SubPair:
    """Pieces of A and B after the splitting rule, with the two 'between' half-spaces."""

    a: FloatArray
    b: FloatArray
    front_a: Halfspace  # contains b; its plane contains a (departure side)
    front_b: Halfspace  # contains a; its plane contains b (arrival side)


class VisibilityScene:
    """Per-scene data for exact visibility (built once; reused by every query).

    Parameters
    ----------
    scene
        Any object with ``vertices``, ``triangles``, ``faces``, ``wedges``,
        ``raycaster`` and ``scale`` (a :class:`raypath.simulator.scene.model.Scene`).
    options : ExactOptions
    """

    def __init__(self, scene, options: ExactOptions = ExactOptions()) -> None:
        self.scene = scene
        self.options = options
        self.faces = scene.faces
        self.wedges = scene.wedges
        self.scale = float(scene.scale)
        self.frame = Frame.of_points(scene.vertices)
        self.caster = scene.raycaster
        self.num_faces = len(self.faces)
        self.num_wedges = len(self.wedges)
        self.tol = options.plane_tolerance * self.scale
        v, t = scene.vertices, scene.triangles
        pieces, owner = [], []
        for f, face_pieces in enumerate(self.faces.convex_pieces):
            for cyc in face_pieces:
                pieces.append(v[cyc])
                owner.append(f)
        self.piece_points: list[FloatArray] = pieces
        self.piece_face = np.asarray(owner, dtype=np.int64)
        self.face_pieces: list[list[int]] = [[] for _ in range(self.num_faces)]
        for i, f in enumerate(owner):
            self.face_pieces[f].append(i)
        self.piece_centre = np.array([p.mean(axis=0) for p in pieces]).reshape(-1, 3)
        self.piece_radius = np.array([np.linalg.norm(p - c, axis=1).max()
                                      for p, c in zip(pieces, self.piece_centre)])
        self.piece_lo = np.array([p.min(axis=0) for p in pieces]).reshape(-1, 3)
        self.piece_hi = np.array([p.max(axis=0) for p in pieces]).reshape(-1, 3)
        self.piece_area = np.array([_extent(p) for p in pieces])
        K = max((len(p) for p in pieces), default=3)
        self.piece_counts = np.array([len(p) for p in pieces], dtype=np.int64)
        self.piece_padded = np.zeros((len(pieces), K, 3))
        for i, p in enumerate(pieces):
            self.piece_padded[i, :len(p)] = p
        first = np.array([tris[0] for tris in self.faces.triangles], dtype=np.int64)
        self._face_plane_points = v[t[first]] if len(first) else np.zeros((0, 3, 3))
        self._init_bodies()
        from scipy.spatial import cKDTree

        self._big_cut = np.quantile(self.piece_radius, 0.9) if len(pieces) else 0.0
        self._big = np.flatnonzero(self.piece_radius > self._big_cut)
        small = np.flatnonzero(self.piece_radius <= self._big_cut)
        self._small = small
        self._tree = cKDTree(self.piece_centre[small]) if len(small) else None

    # ------------------------------------------------------ closed bodies
    def _init_bodies(self) -> None:
        """Closed (watertight) triangle patches: their inside side and convex hull planes."""
        from scipy.spatial import ConvexHull, QhullError

        from raypath.visibility.mesh import connected_labels

        sc = self.scene
        n_tri = len(sc.triangles)
        closed = np.asarray(getattr(sc, "triangle_closed", np.zeros(n_tri, bool)), dtype=bool)
        pairs = [(t[0], t[1]) for t in sc.topology.edge_triangles
                 if len(t) == 2 and closed[t[0]] and closed[t[1]]]
        labels = connected_labels(n_tri, np.asarray(pairs, dtype=np.int64).reshape(-1, 2))
        first = np.array([tris[0] for tris in self.faces.triangles], dtype=np.int64)
        raw = np.where(closed[first], labels[first], -1) if len(first) else np.zeros(0, np.int64)
        ids, face_body = np.unique(raw, return_inverse=True)
        face_body = np.where(raw >= 0, face_body - (ids[0] < 0 if len(ids) else 0), -1)
        bodies = [b for b in ids if b >= 0]
        self.face_body = face_body.astype(np.int64)
        self.body_inside_side = np.zeros(len(bodies), dtype=np.int64)
        self.body_planes: list[FloatArray | None] = []
        self.body_convex = np.zeros(len(bodies), dtype=bool)
        v = sc.vertices
        for k, b in enumerate(bodies):
            tris = sc.triangles[labels == b]
            c = v[tris]
            volume = np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum() / 6.0
            # outward-wound closed surface: the inside is the side opposite the normals
            self.body_inside_side[k] = -1 if volume > 0 else 1
            try:
                hull = ConvexHull(v[np.unique(tris)])
                self.body_planes.append(hull.equations)
                self.body_convex[k] = abs(abs(volume) - hull.volume) <= 1e-9 * hull.volume
            except (QhullError, ValueError):
                self.body_planes.append(None)
        self._covered = self._covered_faces()

    def _covered_faces(self) -> dict[tuple[int, int], int]:
        """(face, side) -> convex closed body the face's side is flush against.

        A face lying in a facet plane of a convex closed body K (of another patch),
        inside K's hull, with the side's normal pointing into K: every segment leaving
        that side starts into K's interior.
        """
        out: dict[tuple[int, int], int] = {}
        v, t = self.scene.vertices, self.scene.triangles
        for f in range(self.num_faces):
            pts = v[np.unique(t[self.faces.triangles[f]])]
            for k, planes in enumerate(self.body_planes):
                if planes is None or not self.body_convex[k] or self.face_body[f] == k:
                    continue
                d = pts @ planes[:, :3].T + planes[:, 3]
                if np.any(d > self.tol):
                    continue                      # not inside K's hull
                flush = np.all(np.abs(d) <= self.tol, axis=0)
                for j in np.flatnonzero(flush):
                    side = -int(np.sign(planes[j, :3] @ self.faces.normal[f]))
                    if side != 0:               # that side's normal points into K
                        out[(f, side)] = k
        return out

    def outside_body(self, node: int, body: int) -> bool:
        """Whether a node lies strictly outside the convex hull of a closed body."""
        planes = self.body_planes[body]
        if planes is None:
            return False
        pts = np.concatenate(self.pieces_of(node))
        d = pts @ planes[:, :3].T + planes[:, 3]
        return bool(np.any(np.all(d > self.tol, axis=0)))

    def closed_body_rule(self, a: int, side_a: int, b: int, side_b: int) -> bool:
        """True when a segment would have to cross the surface of a closed body.

        Leaving face ``a`` into the inside of its closed surface, the segment must end
        inside that surface (or on it); if ``b`` lies strictly outside the surface's
        convex hull it cannot (Jordan-Brouwer separation); likewise at the arrival end.
        """
        for x, sx, y in ((a, side_a, b), (b, side_b, a)):
            if x < self.num_faces and self.face_body[x] >= 0:
                k = int(self.face_body[x])
                if sx == self.body_inside_side[k] and self.outside_body(y, k):
                    return True
            k = self._covered.get((x, sx), -1) if x < self.num_faces else -1
            if k >= 0 and self.outside_body(y, k):
                return True
        return False

    # ------------------------------------------------------------- nodes
    @property
    def num_nodes(self) -> int:
        return self.num_faces + self.num_wedges

    def is_face(self, node: int) -> bool:
        return node < self.num_faces

    def node_faces(self, node: int) -> tuple[int, ...]:
        """Faces whose pieces never occlude segments of this node (itself / its wedge faces)."""
        if node < self.num_faces:
            return (node,)
        w = node - self.num_faces
        return tuple({int(self.wedges.face0[w]), int(self.wedges.facen[w])})

    def face_front(self, f: int, side: int) -> Halfspace:
        """Half-space in front of face f on side +1 (its normal) or -1."""
        n = self.faces.normal[f] * side
        tri = self._face_plane_points[f]
        pts = tri if side > 0 else tri[[0, 2, 1]]
        if np.cross(pts[1] - pts[0], pts[2] - pts[0]) @ n < 0:
            pts = pts[[0, 2, 1]]
        return Halfspace(normal=n, offset=float(n @ tri[0]), points=pts)

    def wedge_regions(self, w: int) -> list[list[Halfspace]]:
        """The free region of a wedge as two convex parts (each a list of half-spaces).

        Part 1: in front of the 0-face plane; part 2: behind (or on) it and in front
        of the n-face plane. Their union contains the exterior sector.
        """
        W = self.wedges
        p, e = W.start[w], W.end[w] - W.start[w]
        h0 = _halfspace(W.n0[w], p, e, W.t0[w] * W.length[w])
        hn = _halfspace(W.nn[w], p, e, W.tn[w] * W.length[w])
        not0 = Halfspace(normal=-h0.normal, offset=-h0.offset, points=h0.points[[0, 2, 1]])
        return [[h0], [not0, hn]]

    def pieces_of(self, node: int) -> list[FloatArray]:
        if node < self.num_faces:
            return [self.piece_points[i] for i in self.face_pieces[node]]
        w = node - self.num_faces
        return [np.stack([self.wedges.start[w], self.wedges.end[w]])]

    def regions_of(self, node: int, side: int) -> list[list[Halfspace]]:
        """Constraints that node imposes on the other end (departure/arrival side ``side``)."""
        if node < self.num_faces:
            return [[self.face_front(node, side)]]
        return self.wedge_regions(node - self.num_faces)

    def face_id(self, node: int) -> int:
        """Face id to exclude in ray casts at this end (-1 for a wedge or point)."""
        return node if 0 <= node < self.num_faces else -1

    # -------------------------------------------------------- sub-pairs
    def subpairs(self, a: int, side_a: int, b: int, side_b: int) -> list[SubPair]:
        """Piece pairs after the splitting rule (empty when a rule forbids the pair)."""
        if a == b or self.closed_body_rule(a, side_a, b, side_b):
            return []
        return self._subpairs(self.pieces_of(a), self.regions_of(a, side_a),
                              self.pieces_of(b), self.regions_of(b, side_b),
                              a < self.num_faces, b < self.num_faces)

    def _subpairs(self, pieces_a, regions_a, pieces_b, regions_b, a_face, b_face):
        tol = self.tol
        out = []
        for pa in pieces_a:
            for ra in regions_a:
                for pb in pieces_b:
                    for rb in regions_b:
                        cb = _clip_all(pb, ra, tol)
                        if not _proper(cb, len(pb), tol):
                            continue
                        ca = _clip_all(pa, rb, tol)
                        if not _proper(ca, len(pa), tol):
                            continue
                        front_a, front_b = ra[-1], rb[-1]
                        # Coplanar rule: nothing of B off A's plane (or of A off B's).
                        if not _off_plane(cb, front_a, tol) or not _off_plane(ca, front_b, tol):
                            if a_face or b_face or len(pa) == 1:
                                continue
                        # Keep each end at least tol off the other's plane: segments that
                        # start or end in the other's plane graze it (measure zero), and
                        # without them the vertex lines span a pointed cone.
                        if len(pb) > 1 and _off_plane(cb, front_a, tol):
                            cb = clip_polygon(cb, front_a.shifted(tol), tol, exact=False)
                        if len(pa) > 1 and _off_plane(ca, front_b, tol):
                            ca = clip_polygon(ca, front_b.shifted(tol), tol, exact=False)
                        if not (_proper(cb, len(pb), tol) and _proper(ca, len(pa), tol)):
                            continue
                        out.append(SubPair(a=ca, b=cb, front_a=front_a, front_b=front_b))
        return out

    # ------------------------------------------------------- occluders
    def candidate_pieces(self, pts: FloatArray, exclude_faces: tuple[int, ...]) -> IntArray:
        """Convex pieces whose bounding box meets that of ``pts`` (n, 3) [m] (k-d tree over
        piece centres plus the largest pieces), less those of ``exclude_faces``."""
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        radius = float(np.linalg.norm(pts - centre, axis=1).max())
        cand = [self._big]
        if self._tree is not None:
            idx = self._tree.query_ball_point(centre, radius + self._big_cut + self.tol)
            cand.append(self._small[np.asarray(idx, dtype=np.int64)])
        cand = np.concatenate(cand).astype(np.int64)
        if not len(cand):
            return cand
        lo, hi = pts.min(axis=0) - self.tol, pts.max(axis=0) + self.tol
        ok = np.all(self.piece_lo[cand] <= hi, axis=1) & np.all(self.piece_hi[cand] >= lo, axis=1)
        ok &= ~np.isin(self.piece_face[cand], np.asarray(exclude_faces, dtype=np.int64))
        return cand[ok]

    def occluders(self, sp: SubPair, exclude_faces: tuple[int, ...],
                  planes: FloatArray | None | bool = True) -> list[FloatArray]:
        """Clipped occluder polygons (CCW about their face normals) for a sub-pair.

        ``planes`` are the shaft's hull planes when the caller has them (True: compute).
        """
        pts = np.concatenate([sp.a, sp.b])
        cand = self.candidate_pieces(pts, exclude_faces)
        if not len(cand):
            return []
        if planes is True:
            planes = _hull_planes(pts, self.tol)
        planes = np.zeros((0, 4)) if planes is None else np.ascontiguousarray(planes)
        keep, out, out_n, _ = compiled.use(kernels.clip_occluders)(
            self.piece_padded, self.piece_counts, cand, planes,
            sp.front_a.normal, sp.front_a.offset, sp.front_b.normal, sp.front_b.offset, self.tol,
            np.ascontiguousarray(sp.a), np.ascontiguousarray(sp.b))
        return [out[r, :out_n[r]] for r in np.flatnonzero(keep)]

    # ------------------------------------------------------- witnesses
    def free(self, starts: FloatArray, ends: FloatArray, face_a: int, face_b: int) -> npt.NDArray[np.bool_]:
        """Ray-casting check of segments (n, 3) -> (n, 3) leaving face_a, arriving at face_b."""
        if len(starts) == 0:
            return np.zeros(0, dtype=bool)
        fa, fb = np.full(len(starts), face_a), np.full(len(starts), face_b)
        # both directions: float32 traversal of a segment that grazes an edge can
        # differ with the direction; a witness must be free either way
        free = ~self.caster.occluded(starts, ends, fa, fb)
        if free.any():
            k = np.flatnonzero(free)
            free[k] = ~self.caster.occluded(ends[k], starts[k], fb[k], fa[k])
        return free


def _hull_planes(points: FloatArray, tol: float) -> FloatArray | None:
    """Outward supporting planes (m, 4) ``n . x + c <= 0`` of the convex hull of a few
    points (its facet planes, some repeated), None when the points are flat within tol."""
    planes, flat = compiled.use(kernels.hull_planes_small)(np.ascontiguousarray(points), tol)
    return None if flat else planes


def sample_points(poly: FloatArray, n: int, rng: np.random.Generator) -> FloatArray:
    """``n`` points strictly inside a convex piece (k, 3): centre, near-vertex and random.

    Points are pulled toward the centroid so they avoid the boundary.
    """
    c = poly.mean(axis=0)
    if len(poly) == 1:
        return np.repeat(poly, n, axis=0)
    base = [c]
    base.extend(c + 0.9137 * (poly - c))
    if len(poly) > 2:
        base.extend(c + 0.8761 * (0.5 * (poly + np.roll(poly, -1, axis=0)) - c))
    out = np.array(base)
    extra = n - len(out)
    if extra > 0:
        w = rng.dirichlet(np.ones(len(poly)), size=extra)
        out = np.concatenate([out, c + 0.9813 * (w @ poly - c)])
    return out[:n] if len(out) >= n else out


# ----------------------------------------------------------- line-space BSP
@dataclass
class _Occluders:
    """Edge hyperplanes of clipped occluders in scene-normalised coordinates."""

    W: FloatArray            # (E, 6) dual forms: side(x, edge) = x . W[e]
    owner: IntArray          # (E,) occluder of each edge
    starts: IntArray         # (O,) first edge of each occluder
    count: int

    @classmethod
    def build(cls, polys: list[FloatArray], frame: Frame) -> "_Occluders":
        if not polys:
            return cls(np.zeros((0, 6)), np.zeros(0, np.int64), np.zeros(0, np.int64), 0)
        order = np.argsort([-_extent(p) for p in polys], kind="stable")  # big first
        sizes = np.array([len(polys[i]) for i in order], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        p = frame.to_local(np.concatenate([polys[i] for i in order]))
        owner = np.repeat(np.arange(len(order), dtype=np.int64), sizes)
        nxt = np.arange(len(p)) + 1
        last = starts + sizes - 1
        nxt[last] = starts                                    # cyclic successor
        e = line_through(p, p[nxt])
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        return cls(dual(e), owner, starts, len(polys))


@dataclass
class _Cell:
    gens: FloatArray                      # (m, 6) unit generators (extreme rays)
    zero: npt.NDArray[np.bool_]           # (m, E) generator lies on edge hyperplane
    facets: npt.NDArray[np.bool_]         # (m, F) generator lies on a facet of the root cone
    rank: int                             # dimension of the root cone's span
    constraints: list = field(default_factory=list)   # [(edge, sign)] along the path


class _Prover:
    """Line-space subtraction for one sub-pair (see the module docstring)."""

    def __init__(self, vs: VisibilityScene, sp: SubPair, occluders: list[FloatArray],
                 face_a: int, face_b: int, rng: np.random.Generator) -> None:
        self.vs, self.sp, self.rng = vs, sp, rng
        self.face_a, self.face_b = face_a, face_b
        self.opt = vs.options
        self.occ = _Occluders.build(occluders, vs.frame)
        self.cells = 0
        self.witness: FloatArray | None = None
        self.reason = ""

    def _open(self, reason: str) -> Status:
        """An UNCERTAIN outcome, remembering the first reason."""
        self.reason = self.reason or reason
        return Status.UNCERTAIN

    def run(self) -> Status:
        return self._primal(self.sp.a, self.sp.b, 0)

    # primal halving --------------------------------------------------
    def _primal(self, pa: FloatArray, pb: FloatArray, depth: int) -> Status:
        root = _root_cone(self.vs.frame.to_local(pa), self.vs.frame.to_local(pb),
                          self.opt.side_tolerance)
        if root is None:
            # not a pointed cone (pieces touching along a line): halve, so that the
            # halves away from the contact are decided and the open part shrinks
            status = self._open("cone")
        else:
            gens, facets, rank = root
            cell = _Cell(gens, np.zeros((len(gens), len(self.occ.W)), dtype=bool), facets, rank)
            status = self._bsp(cell, pa, pb, 0, np.arange(self.occ.count))
        if status != Status.UNCERTAIN or depth >= self.opt.max_subdivision:
            return status
        halves_a = _halve(pa) if _extent_size(pa) >= _extent_size(pb) else None
        if halves_a is not None:
            parts = [(h, pb) for h in halves_a]
        else:
            halves_b = _halve(pb)
            if halves_b is None:
                return self._open("cone")
            parts = [(pa, h) for h in halves_b]
        result = Status.INVISIBLE_PROVEN
        for qa, qb in parts:
            s = self._primal(qa, qb, depth + 1)
            if s == Status.VISIBLE:
                return s
            if s == Status.UNCERTAIN:
                result = Status.UNCERTAIN
        return result

    # line-space BSP --------------------------------------------------
    def _bsp(self, cell: _Cell, pa, pb, depth: int, active: IntArray) -> Status:
        self.cells += 1
        if self.cells > self.opt.max_cells:
            return self._open("budget")
        tol = self.opt.side_tolerance
        occ = self.occ
        if len(active) == 0:
            return self._open_leaf(cell, pa, pb, depth)
        mask = np.zeros(occ.count, dtype=bool)
        mask[active] = True
        cols = np.flatnonzero(mask[occ.owner])
        S = cell.gens @ occ.W[cols].T                        # (m, c)
        if not np.isfinite(S).all():
            return self._open("budget")                      # never prove from bad numbers
        Z = cell.zero[:, cols] | (np.abs(S) <= tol)
        pos = (S > 0) & ~Z
        neg = (S < 0) & ~Z
        owner = occ.owner[cols]
        # per column: all generators >= 0 (closed), all <= 0, any strictly positive/negative
        col_all_nonneg = ~neg.any(axis=0)
        col_all_nonpos = ~pos.any(axis=0)
        col_flat = Z.all(axis=0)
        first = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])   # owner is sorted
        uniq = owner[first]
        in_plus = np.logical_and.reduceat(col_all_nonneg, first)
        in_minus = np.logical_and.reduceat(col_all_nonpos, first)
        flat = np.logical_or.reduceat(col_flat, first)
        # the cell is in the closed cone -> every line through it stabs (or grazes) the occluder
        blocked = (in_plus | in_minus) & ~flat
        if blocked.any():
            return Status.INVISIBLE_PROVEN
        excl_plus = np.logical_or.reduceat(col_all_nonpos & ~col_flat, first)
        excl_minus = np.logical_or.reduceat(col_all_nonneg & ~col_flat, first)
        relevant = uniq[~(excl_plus & excl_minus) & ~flat]
        if len(relevant) == 0:
            return self._open_leaf(cell, pa, pb, depth)
        if depth >= self.opt.max_bsp_depth:
            return self._open("budget")
        # split by an edge of the first (largest) relevant occluder that separates generators
        target = relevant[0]
        mine = np.flatnonzero((owner == target) & pos.any(axis=0) & neg.any(axis=0))
        if not len(mine):
            return self._open("budget")
        c = mine[np.argmax(np.minimum(pos[:, mine].sum(0), neg[:, mine].sum(0)))]
        edge = cols[c]
        children = self._split(cell, S[:, c], pos[:, c], neg[:, c], edge)
        if children is None:
            return self._open("budget")
        result = Status.INVISIBLE_PROVEN
        for child in children:
            s = self._bsp(child, pa, pb, depth + 1, relevant)
            if s == Status.VISIBLE:
                return s
            if s == Status.UNCERTAIN:
                result = Status.UNCERTAIN
        return result

    def _split(self, cell: _Cell, v: FloatArray, pos, neg, edge: int):
        """Double-description step: the two halves of a cell cut by an edge hyperplane.

        New generators are the crossings of positive-negative pairs that may be
        adjacent: their common tight set has at least rank - 2 members (the necessary
        half of Fukuda and Prodon's combinatorial test, 1996; the maximality half only
        with ``strict_adjacency``, see :class:`ExactOptions`).
        """
        P, N = np.flatnonzero(pos), np.flatnonzero(neg)
        Zs = np.flatnonzero(~pos & ~neg)
        tight = np.concatenate([cell.facets, cell.zero], axis=1)
        words = np.packbits(tight, axis=1)
        pad = -words.shape[1] % 8
        if pad:
            words = np.concatenate([words, np.zeros((len(words), pad), np.uint8)], axis=1)
        words = np.ascontiguousarray(words).view(np.uint64)
        ii, jj = compiled.use(kernels.candidate_adjacent_pairs_packed)(words, P, N, cell.rank - 2)
        if len(ii) and self.opt.strict_adjacency:
            common = tight[ii] & tight[jj]
            size = common.sum(axis=1)
            contains = (common.astype(np.int32) @ tight.T.astype(np.int32)) == size[:, None]
            contains[np.arange(len(ii)), ii] = False
            contains[np.arange(len(ii)), jj] = False
            adjacent = ~contains.any(axis=1)
            ii, jj = ii[adjacent], jj[adjacent]
        if len(ii) + max(len(P), len(N)) + len(Zs) > self.opt.max_generators:
            return None
        new = v[ii, None] * cell.gens[jj] - v[jj, None] * cell.gens[ii]
        norm = np.linalg.norm(new, axis=1)
        good = norm > 1e-300
        ii, jj = ii[good], jj[good]
        new = new[good] / norm[good, None]
        new_zero = cell.zero[ii] & cell.zero[jj]
        new_zero[:, edge] = True
        new_facets = cell.facets[ii] & cell.facets[jj]
        zs_zero = cell.zero[Zs].copy()
        zs_zero[:, edge] = True
        out = []
        for keep, sign in ((P, 1), (N, -1)):
            gens = np.concatenate([cell.gens[keep], cell.gens[Zs], new])
            zero = np.concatenate([cell.zero[keep], zs_zero, new_zero])
            facets = np.concatenate([cell.facets[keep], cell.facets[Zs], new_facets])
            out.append(_Cell(gens, zero, facets, cell.rank, cell.constraints + [(edge, sign)]))
        return out

    def _open_leaf(self, cell: _Cell, pa, pb, depth: int) -> Status:
        """No occluder meets the cell: any segment of A x B inside the cell is free."""
        a, b = self._candidates_in_cell(cell, pa, pb)
        if len(a):
            ok = self.vs.free(a, b, self.face_a, self.face_b)
            if ok.any():
                k = int(np.flatnonzero(ok)[0])
                self.witness = np.stack([a[k], b[k]])
                return Status.VISIBLE
        if _no_interior_real_line(cell.gens, self.opt.side_tolerance):
            return Status.INVISIBLE_PROVEN
        return self._open("leaf")

    def _candidates_in_cell(self, cell: _Cell, pa, pb, n: int = 8):
        """Segments from pa to pb whose lines satisfy the cell's split constraints strictly.

        For a fixed start point ``a`` every constraint ``sign * side(L(a, b), E) > 0``
        is a half-space in ``b`` (``side = b . (E_m + E_d x a) - a . E_m``), so the
        admissible ends form a convex part of ``pb``: its centroid is a candidate.
        The same with the roles swapped.
        """
        frame = self.vs.frame
        la, lb = frame.to_local(pa), frame.to_local(pb)
        if not cell.constraints:
            return pa.mean(axis=0)[None], pb.mean(axis=0)[None]
        W = self.occ.W
        tol = self.opt.side_tolerance
        kernel = compiled.use(kernels.cell_candidates)
        out_a, out_b = np.zeros((5, 3)), np.zeros((5, 3))   # 4 candidates, 1 more reversed
        rows = 0
        edges = np.array([e for e, _ in cell.constraints])
        signs = np.array([sg for _, sg in cell.constraints], dtype=np.float64)
        w1, w2 = W[edges, :3], W[edges, 3:]
        for fixed, free_piece, forward in ((la, lb, True), (lb, la, False)):
            pts = _probe_points(fixed, n, self.rng)
            # for every probe and constraint at once: b . (w1 + w2 x a) - a . w1 (forward),
            # or with a and b swapped and the sign flipped (side(L(a, b)) is antisymmetric)
            G = w1[None, :, :] + _cross(np.broadcast_to(w2, (len(pts),) + w2.shape),
                                        pts[:, None, :])
            C = pts @ w1.T
            if not forward:
                G, C = -G, -C
            G *= signs[None, :, None]
            C = C * signs[None, :] + tol * np.linalg.norm(G, axis=2)
            rows = kernel(np.ascontiguousarray(pts), np.ascontiguousarray(free_piece),
                          np.ascontiguousarray(G), np.ascontiguousarray(C), max(4, rows + 1),
                          forward,
                          out_a, out_b, rows)
        if rows == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return frame.to_world(out_a[:rows]), frame.to_world(out_b[:rows])


def _probe_points(piece: FloatArray, n: int, rng: np.random.Generator) -> FloatArray:
    """Points of a piece: centroid, vertices pulled in at several depths, random interior."""
    c = piece.mean(axis=0)
    if len(piece) == 1:
        return piece.copy()
    pts = [c]
    for f in (0.99917, 0.99137, 0.9137, 0.6181):
        pts.extend(c + f * (piece - c))
    w = rng.dirichlet(np.ones(len(piece)), size=n)
    pts.extend(c + 0.999 * (w @ piece - c))
    return np.array(pts)


def _no_interior_real_line(gens: FloatArray, tol: float) -> bool:
    """Whether the open cone spanned by ``gens`` (m, 6) holds no real line.

    The Plücker quadric of ``x = sum lambda_i g_i`` is ``1/2 lambda^T M lambda`` with
    ``M_ij = side(g_i, g_j)``. When every entry of M has one sign (within ``tol``) the
    quadric has that sign on the whole closed cone; a real line in the open cone
    would be an interior zero of an indefinite form whose gradient ``2 S x`` does not
    vanish there, so the form would take both signs near it. Hence the cone's real
    lines all lie on its boundary (occluder edge hyperplanes or the root cone's
    facets): a set of measure zero, invisible under the regularisation of the
    module docstring.
    """
    return bool(compiled.use(kernels.side_products_one_sign)(np.ascontiguousarray(gens), tol))


def _inside(x: FloatArray, piece: FloatArray, tol: float) -> bool:
    """Whether a point of a piece's support lies inside the piece, ``tol`` off its boundary
    (a segment: strictly between its ends; a polygon: inside every edge)."""
    if len(piece) == 1:
        return True
    if len(piece) == 2:
        e = piece[1] - piece[0]
        t = float((x - piece[0]) @ e / (e @ e))
        return tol < t < 1 - tol
    n = _cross(piece[1] - piece[0], piece[2] - piece[0])
    edges = np.roll(piece, -1, axis=0) - piece
    s = np.einsum("ij,ij->i", _cross(edges, x - piece), np.broadcast_to(n, edges.shape))
    return bool(np.all(s > tol * np.linalg.norm(n))) or bool(np.all(s < -tol * np.linalg.norm(n)))


def _meet(L: FloatArray, piece: FloatArray) -> FloatArray | None:
    """Where a line (6,) meets a piece's support: plane (k >= 3), line (k = 2), point."""
    d, m = L[:3], L[3:]
    if np.dot(d, d) == 0:
        return None
    p0 = np.cross(d, m) / np.dot(d, d)
    if len(piece) == 1:
        return piece[0]
    if len(piece) == 2:
        e = piece[1] - piece[0]
        w = np.cross(d, e)
        ww = np.dot(w, w)
        if ww == 0:
            return None
        s = np.dot(np.cross(p0 - piece[0], d), w) / ww
        return piece[0] + np.clip(s, 0.0, 1.0) * e
    n = np.cross(piece[1] - piece[0], piece[2] - piece[0])
    den = np.dot(n, d)
    if den == 0:
        return None
    t = np.dot(n, piece[0] - p0) / den
    return p0 + t * d


def _vertex_lines(la: FloatArray, lb: FloatArray) -> FloatArray | None:
    """Unit Plücker vectors of the lines joining every vertex of la to every vertex of lb.

    Coincident vertex pairs (touching pieces) give zero vectors; they contribute
    nothing to ``L(a, b) = sum alpha_i beta_j L(a_i, b_j)`` and are dropped. None
    when nothing is left.
    """
    a = np.repeat(la, len(lb), axis=0)
    b = np.tile(lb, (len(la), 1))
    L = line_through(a, b)
    n = np.linalg.norm(L, axis=1)
    keep = n > 1e-12 * max(float(n.max(initial=0.0)), 1e-300)
    if not keep.any():
        return None
    return L[keep] / n[keep, None]


def _root_cone(la: FloatArray, lb: FloatArray, tol: float):
    """Extreme rays and facet incidences of the cone spanned by the vertex lines.

    Returns ``(gens (m, 6), facets (m, F) bool, rank)`` or None when the cone is
    degenerate (not pointed, or qhull fails). The cone is cut by a hyperplane of its
    span into a polytope whose hull (qhull) gives the facets.
    """
    from scipy.spatial import ConvexHull, QhullError

    G = _vertex_lines(la, lb)
    if G is None:
        return None
    G = _dedupe_rows(G)
    _, sv, vt = np.linalg.svd(G, full_matrices=False)
    rank = int(np.sum(sv > 1e-12 * sv[0]))
    B = vt[:rank].T                                   # (6, k) basis of the span
    C = G @ B
    u = _interior_direction(C)
    if u is None:
        return None                                   # not a pointed cone
    h = C @ u
    m = len(G)
    if rank <= 2 or m == rank:
        # simplicial: generator i lies on every facet except the one opposite it
        keep = np.arange(m)
        if rank <= 2 and m > 2:   # a 2-D cone: the two extreme directions
            ang = np.arctan2(C @ _perp(u, B.shape[1]), h)
            keep = np.array([np.argmin(ang), np.argmax(ang)])
        g = G[keep]
        return g, ~np.eye(len(g), dtype=bool), rank
    Y = C / h[:, None]
    Q = np.linalg.svd(np.eye(rank) - np.outer(u, u))[0][:, :rank - 1]  # basis of u-perp
    Z = Y @ Q
    try:
        hull = ConvexHull(Z)
    except (QhullError, ValueError):
        return None
    # Facet incidences come from qhull's own (triangulated) facets, grouped by their
    # plane: a combinatorially consistent face lattice. Thresholding distances instead
    # mislabels incidences of thin cones, and the adjacency test then drops rays.
    eq = hull.equations                               # a . z + b <= 0 inside
    _, group = np.unique(np.round(eq / np.linalg.norm(eq[:, :-1], axis=1, keepdims=True), 9),
                         axis=0, return_inverse=True)
    group = group.reshape(-1)
    ext = np.sort(hull.vertices)
    position = np.full(len(Z), -1, dtype=np.int64)
    position[ext] = np.arange(len(ext))
    facets = np.zeros((len(ext), int(group.max()) + 1), dtype=bool)
    facets[position[hull.simplices], np.broadcast_to(group[:, None], hull.simplices.shape)] = True
    # and every incidence within 1e-9 of a facet plane: supersets of the true incidence
    # sets keep the necessary adjacency condition true for every adjacent pair
    H = -(eq[:, :-1] @ Q.T + eq[:, -1:] * u[None, :])  # (F', k): H . c >= 0 inside the cone
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    near = np.abs((C[ext] / np.linalg.norm(C[ext], axis=1, keepdims=True)) @ H.T) <= 1e-9
    rows, cols = np.nonzero(near)
    facets[rows, group[cols]] = True
    return G[ext], facets, rank


def _interior_direction(C: FloatArray) -> FloatArray | None:
    """A unit u with ``C @ u > 0`` (rows C are unit generators), or None if none is found.

    Perceptron iterations from the mean (they terminate for a pointed cone), then a
    small linear programme as the fallback.
    """
    u, ok = compiled.use(kernels.interior_direction)(np.ascontiguousarray(C), 200)
    if ok:
        return u
    from scipy.optimize import linprog

    k = C.shape[1]
    # maximise t subject to C u >= t, -1 <= u <= 1
    res = linprog(np.r_[np.zeros(k), -1.0], A_ub=np.c_[-C, np.ones(len(C))], b_ub=np.zeros(len(C)),
                  bounds=[(-1, 1)] * k + [(None, 1)], method="highs")
    if res.status != 0 or -res.fun <= 1e-9:
        return None
    u = res.x[:k]
    return u / np.linalg.norm(u)


def _perp(u: FloatArray, k: int) -> FloatArray:
    """A unit vector orthogonal to u in R^k (k = 2)."""
    if k < 2:
        return np.zeros(k)
    w = np.zeros(k)
    w[0], w[1] = -u[1], u[0]
    return w / max(np.linalg.norm(w), 1e-300)


def _dedupe_rows(x: FloatArray, decimals: int = 12) -> FloatArray:
    _, idx = np.unique(np.round(x, decimals), axis=0, return_index=True)
    return x[np.sort(idx)]


def _dedupe(gens: FloatArray, zero):
    key = np.round(gens, 12)
    _, idx = np.unique(key, axis=0, return_index=True)
    idx.sort()
    return gens[idx], zero[idx]


def _extent_size(poly: FloatArray) -> float:
    return float(np.ptp(poly, axis=0).max()) if len(poly) > 1 else 0.0


def _halve(poly: FloatArray) -> list[FloatArray] | None:
    """Split a convex piece in two through its centroid, across its longest extent."""
    if len(poly) < 2:
        return None
    if len(poly) == 2:
        mid = 0.5 * (poly[0] + poly[1])
        return [np.stack([poly[0], mid]), np.stack([mid, poly[1]])]
    c = poly.mean(axis=0)
    i, j = np.unravel_index(np.argmax(np.linalg.norm(poly[:, None] - poly[None], axis=2)),
                            (len(poly), len(poly)))
    axis = poly[j] - poly[i]
    axis /= np.linalg.norm(axis)
    h = Halfspace(normal=axis, offset=float(axis @ c), points=np.zeros((3, 3)))
    d = poly @ axis - h.offset
    out = []
    for sign in (1.0, -1.0):
        s = np.sign(sign * d).astype(np.int64)
        pts = []
        k = len(poly)
        for a in range(k):
            b = (a + 1) % k
            if s[a] >= 0:
                pts.append(poly[a])
            if s[a] * s[b] < 0:
                t = d[a] / (d[a] - d[b])
                pts.append(poly[a] + t * (poly[b] - poly[a]))
        if len(pts) < 3:
            return None
        out.append(np.array(pts))
    return out


# --------------------------------------------------------------- queries
def pair_visibility(vs: VisibilityScene, a: int, side_a: int, b: int, side_b: int,
                    *, samples: int | None = None) -> Verdict:
    """Exact visibility of node ``a`` (leaving from ``side_a``) and node ``b`` (hit on ``side_b``).

    Nodes are face ids ``0 .. F-1`` and wedge ids offset by F (``F + w``); sides are
    +1 (the face normal's side) or -1 for faces and ignored (0) for wedges.
    """
    subs = vs.subpairs(a, side_a, b, side_b)
    if not subs:
        return Verdict(Status.INVISIBLE_RULE)
    fa, fb = vs.face_id(a), vs.face_id(b)
    rng = np.random.default_rng([a, b, side_a + 1, side_b + 1])
    n = vs.options.samples if samples is None else samples
    if n > 0:
        found = _sampled_witness(vs, subs, n, fa, fb, rng)
        if found is not None:
            return Verdict(Status.VISIBLE, found)
    verdict = prove(vs, subs, a, b, rng)
    if verdict.status == Status.UNCERTAIN:   # a last, denser look before giving up
        found = _sampled_witness(vs, subs, 16 * vs.options.samples, fa, fb, rng)
        if found is not None:
            return Verdict(Status.VISIBLE, found, verdict.cells)
    return verdict


def _sampled_witness(vs: VisibilityScene, subs: list[SubPair], n: int, fa: int, fb: int,
                     rng: np.random.Generator) -> FloatArray | None:
    """A free segment among ``n`` sampled segments per sub-pair, or None."""
    starts, ends = [], []
    for sp in subs:
        pa = sample_points(sp.a, n, rng)
        pb = sample_points(sp.b, n, rng)
        pb = pb[rng.permutation(len(pb))]
        k = min(len(pa), len(pb))
        starts.append(pa[:k])
        ends.append(pb[:k])
    starts, ends = np.concatenate(starts), np.concatenate(ends)
    ok = vs.free(starts, ends, fa, fb)
    if ok.any():
        k = int(np.flatnonzero(ok)[0])
        return np.stack([starts[k], ends[k]])
    return None


def prove(vs: VisibilityScene, subs: list[SubPair], a: int, b: int,
          rng: np.random.Generator) -> Verdict:
    """Line-space proof over sub-pairs: invisible, a witness, or uncertain."""
    exclude = tuple(set(vs.node_faces(a)) | set(vs.node_faces(b))) if a >= 0 and b >= 0 else \
        tuple(vs.node_faces(max(a, b)))
    fa, fb = vs.face_id(a), vs.face_id(b)
    cells = 0
    result, reason = Status.INVISIBLE_PROVEN, ""
    for sp in subs:
        planes = _hull_planes(np.concatenate([sp.a, sp.b]), vs.tol)
        if planes is None:   # flat: all connecting segments in one plane, decided in 2-D
            status, witness = flat_visibility(vs, sp, exclude, fa, fb)
            if status == Status.VISIBLE:
                return Verdict(Status.VISIBLE, witness, cells)
            if status == Status.UNCERTAIN:
                result, reason = Status.UNCERTAIN, reason or "flat"
            continue
        prover = _Prover(vs, sp, vs.occluders(sp, exclude, planes), fa, fb, rng)
        prover.cells = cells           # the cell budget is shared by the sub-pairs
        status = prover.run()
        cells = prover.cells
        if status == Status.VISIBLE:
            return Verdict(Status.VISIBLE, prover.witness, cells)
        if status == Status.UNCERTAIN:
            result, reason = Status.UNCERTAIN, reason or prover.reason
    return Verdict(result, None, cells, reason if result == Status.UNCERTAIN else "")


def point_visibility(vs: VisibilityScene, point: npt.ArrayLike, node: int,
                     side: int | None = None) -> Verdict:
    """Exact visibility between a point (3,) [m] and a node (a face seen from ``side``).

    ``side`` defaults to the side of the face plane the point lies on. Lines through
    a point form a cone all of whose points are real lines, so every open cell has a
    witness: the verdict is never ``UNCERTAIN`` unless the budget runs out.
    """
    p = np.asarray(point, dtype=np.float64).reshape(1, 3)
    if node < vs.num_faces:
        h = vs.face_front(node, 1)
        s, _ = h.classify(p, vs.tol)
        if s[0] == 0:
            return Verdict(Status.INVISIBLE_RULE)  # the point lies in the face's plane
        side = int(s[0]) if side is None else side
        if side != s[0]:
            return Verdict(Status.INVISIBLE_RULE)
        regions_b = [[vs.face_front(node, side)]]
    else:
        regions_b = vs.wedge_regions(node - vs.num_faces)
    subs = []
    for pb in vs.pieces_of(node):
        for rb in regions_b:
            inside = all(h.classify(p, vs.tol)[0][0] > 0 for h in rb)
            if not inside:
                continue
            towards = -side * vs.faces.normal[node] if node < vs.num_faces else None
            subs.append(SubPair(a=p.copy(), b=pb, front_a=_around(p[0], pb, towards),
                                front_b=rb[-1]))
    subs = [sp for sp in subs if _extent(sp.b) > 0]
    if not subs:
        return Verdict(Status.INVISIBLE_RULE)
    rng = np.random.default_rng([node, 7])
    starts, ends = [], []
    for sp in subs:
        pb = sample_points(sp.b, vs.options.samples, rng)
        starts.append(np.repeat(sp.a, len(pb), axis=0))
        ends.append(pb)
    starts, ends = np.concatenate(starts), np.concatenate(ends)
    ok = vs.free(starts, ends, -1, vs.face_id(node))
    if ok.any():
        k = int(np.flatnonzero(ok)[0])
        return Verdict(Status.VISIBLE, np.stack([starts[k], ends[k]]))
    return prove(vs, subs, -1, node, rng)


def _around(p: FloatArray, piece: FloatArray, normal: FloatArray | None = None) -> Halfspace:
    """A plane through the point p with the piece in front of it (the 'between' plane).

    For a face seen from p the normal is the face normal turned towards the face
    (every vertex is then in front by its distance from p's side); for an edge it is
    the mean of the unit directions to its two end points.
    """
    if normal is None:
        dirs = piece - p
        n = (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).mean(axis=0)
    else:
        n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    u = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.5:
        u = np.cross(n, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    return _halfspace(n, p, u, w)
