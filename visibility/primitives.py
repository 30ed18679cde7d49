"""Faces and wedges of a triangle mesh: the primitives that paths interact with.

A **face** is a maximal set of coplanar triangles with the same material, connected
through shared edges. Reflections and transmissions happen on faces, so two
coplanar triangles never give two copies of one path.

A **wedge** is a diffracting edge: a free-space sector between two half-planes that
meet along a mesh edge, with exterior angle ``n * pi`` in the UTD convention of
Kouyoumjian & Pathak (1974). Only sectors wider than pi diffract (n > 1); concave
corners (n < 1, e.g. the inside corner of a room) do not and are not listed. A
free edge of an open surface (one incident triangle) is a half-plane, n = 2.

Orientation convention of a wedge: ``direction`` is the unit edge vector e, ``t0``
the unit vector in the 0-face perpendicular to e pointing away from the edge,
``n0`` the normal of the 0-face that points into the exterior sector, with
``n0 = e x t0``; angles are measured from the 0-face rotating about e (right-hand),
and the n-face lies at angle ``n * pi``. ``nn`` is the n-face normal pointing into
the exterior sector.

Which sector is free space: for a triangle in a closed patch (a watertight body,
made outward-oriented by :func:`raypath.visibility.mesh.orient_consistently`) the free side
is the side its normal points to; a triangle of an open surface has free space on
both sides. A sector is solid only if both bounding triangles are in closed patches
and neither normal points into it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from raypath.visibility.mesh import EdgeTopology, connected_labels, triangle_normals

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

COPLANAR_TOLERANCE = 1e-9
"""Distance from a neighbour's plane, as a fraction of the scene size, below which
triangles are coplanar."""
WEDGE_ANGLE_TOLERANCE = 1e-6
"""Sectors wider than pi by less than this [rad] are flat: no wedge."""


@dataclass(frozen=True, eq=False)
class Faces:
    """The faces of a scene (arrays indexed by face id).

    Attributes
    ----------
    triangle_face : (n_tri,) int64
        Face id of every triangle.
    normal : (n_faces, 3) float64
        Unit normal (the oriented triangle normals' common direction).
    offset : (n_faces,) float64
        Plane offset d [m], so that the plane is ``normal . x = d``.
    area : (n_faces,) float64
        Area [m^2].
    centroid : (n_faces, 3) float64
        Area-weighted centroid [m].
    material : (n_faces,) int64
        Material index of the face.
    triangles : tuple of (k,) int64 arrays
        Triangle ids of each face.
    mesh_vertices, mesh_triangles, scale
        The mesh the faces were extracted from (for the lazily derived polygons).
    boundary : tuple of tuple of (m,) int64 arrays, computed on first use
        Boundary loops of each face as vertex-index cycles (outer boundary and holes).
    convex_pieces : tuple of tuple of (m,) int64 arrays, computed on first use
        A decomposition of each face into convex polygons, each a vertex-index cycle
        counter-clockwise about ``normal`` (Hertel-Mehlhorn merging of its triangles).
    """

    triangle_face: IntArray
    normal: FloatArray
    offset: FloatArray
    area: FloatArray
    centroid: FloatArray
    material: IntArray
    triangles: tuple[IntArray, ...]
    mesh_vertices: FloatArray
    mesh_triangles: IntArray
    scale: float

    def __len__(self) -> int:
        return len(self.normal)

    @cached_property
    def boundary(self) -> tuple[tuple[IntArray, ...], ...]:
        return tuple(_boundary_loops(self.mesh_triangles[t]) for t in self.triangles)

    @cached_property
    def convex_pieces(self) -> tuple[tuple[IntArray, ...], ...]:
        return tuple(_convex_pieces(self.mesh_vertices, self.mesh_triangles[t], self.normal[f],
                                    self.scale) for f, t in enumerate(self.triangles))


@dataclass(frozen=True, eq=False)
class Wedges:
    """The diffracting edges of a scene (arrays indexed by wedge id).

    Attributes
    ----------
    start, end : (n_wedges, 3) float64
        Edge segment end points [m], ``end - start`` along ``direction``.
    direction : (n_wedges, 3) float64
        Unit edge vector e.
    length : (n_wedges,) float64
        Edge length [m].
    face0, facen : (n_wedges,) int64
        Face ids of the 0-face and the n-face (equal for a half-plane).
    t0, tn : (n_wedges, 3) float64
        Unit in-face vectors perpendicular to the edge, pointing away from it.
    n0, nn : (n_wedges, 3) float64
        Face normals pointing into the exterior (free-space) sector.
    n : (n_wedges,) float64
        Exterior angle divided by pi (1 < n <= 2).
    """

    start: FloatArray
    end: FloatArray
    direction: FloatArray
    length: FloatArray
    face0: IntArray
    facen: IntArray
    t0: FloatArray
    tn: FloatArray
    n0: FloatArray
    nn: FloatArray
    n: FloatArray

    def __len__(self) -> int:
        return len(self.n)


def extract_faces(vertices: FloatArray, triangles: IntArray, triangle_material: IntArray,
                  topology: EdgeTopology, scale: float) -> Faces:
    """Group coplanar, same-material, edge-connected triangles into faces."""
    corners = vertices[triangles]
    normals, areas = triangle_normals(corners)
    tol = COPLANAR_TOLERANCE * scale
    candidate = []
    for tris in topology.edge_triangles:
        if len(tris) < 2:
            continue
        for i in range(len(tris)):
            for j in range(i + 1, len(tris)):
                candidate.append((tris[i], tris[j]))
    pairs = np.array(candidate, dtype=np.int64).reshape(-1, 2)
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        same_side = np.einsum("ij,ij->i", normals[a], normals[b]) > 0
        # Distance of every corner of b from a's plane, and vice versa.
        da = np.abs(np.einsum("ikj,ij->ik", corners[b] - corners[a][:, :1], normals[a])).max(1)
        db = np.abs(np.einsum("ikj,ij->ik", corners[a] - corners[b][:, :1], normals[b])).max(1)
        coplanar = same_side & (da <= tol) & (db <= tol)
        same_material = triangle_material[a] == triangle_material[b]
        pairs = pairs[coplanar & same_material]
    triangle_face = connected_labels(len(triangles), pairs)
    n_faces = int(triangle_face.max()) + 1 if len(triangles) else 0

    area = np.bincount(triangle_face, weights=areas, minlength=n_faces)
    weighted = np.zeros((n_faces, 3))
    np.add.at(weighted, triangle_face, normals * areas[:, None])
    normal = weighted / np.linalg.norm(weighted, axis=1, keepdims=True)
    tri_centroid = corners.mean(axis=1)
    centroid = np.zeros((n_faces, 3))
    np.add.at(centroid, triangle_face, tri_centroid * areas[:, None])
    centroid /= area[:, None]
    offset = np.einsum("ij,ij->i", normal, centroid)
    material = np.zeros(n_faces, dtype=np.int64)
    material[triangle_face] = triangle_material

    order = np.argsort(triangle_face, kind="stable")
    splits = np.cumsum(np.bincount(triangle_face, minlength=n_faces))[:-1]
    face_tris = tuple(np.split(order, splits))
    return Faces(triangle_face=triangle_face, normal=normal, offset=offset, area=area,
                 centroid=centroid, material=material, triangles=face_tris,
                 mesh_vertices=vertices, mesh_triangles=triangles, scale=scale)


def _boundary_loops(face_triangles: IntArray) -> tuple[IntArray, ...]:
    """Vertex cycles of the edges used once by a face's triangles (winding kept)."""
    directed = np.concatenate([face_triangles[:, [0, 1]], face_triangles[:, [1, 2]],
                               face_triangles[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.reshape(-1)] == 1]
    successors: dict[int, list[int]] = {}
    for u, v in boundary.tolist():
        successors.setdefault(u, []).append(v)
    loops = []
    while successors:
        start = next(iter(successors))
        loop = [start]
        current = start
        while True:
            nxt = successors[current].pop()
            if not successors[current]:
                del successors[current]
            if nxt == start or nxt not in successors:
                break
            loop.append(nxt)
            current = nxt
        loops.append(np.array(loop, dtype=np.int64))
    return tuple(loops)


def _convex_pieces(vertices: FloatArray, face_triangles: IntArray, normal: FloatArray,
                   scale: float) -> tuple[IntArray, ...]:
    """Hertel-Mehlhorn: merge triangles across shared edges while the union stays convex."""
    pieces: list[list[int] | None] = [list(t) for t in face_triangles.tolist()]
    if len(pieces) == 1:  # fast path: most faces of large meshes are single triangles
        return (np.asarray(pieces[0], dtype=np.int64),)
    # 2-D coordinates in the face plane.
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.5:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    used = np.unique(face_triangles)
    xy = {int(i): (float(vertices[i] @ u), float(vertices[i] @ w)) for i in used}
    tol = 1e-12 * scale * scale
    owner = {}  # directed edge -> piece index
    for p, poly in enumerate(pieces):
        for k in range(len(poly)):
            owner[(poly[k], poly[(k + 1) % len(poly)])] = p

    def convex_at(a: int, b: int, c: int) -> bool:
        (ax, ay), (bx, by), (cx, cy) = xy[a], xy[b], xy[c]
        return (bx - ax) * (cy - by) - (by - ay) * (cx - bx) >= -tol

    changed = True
    while changed:
        changed = False
        for (a, b), p in list(owner.items()):
            q = owner.get((b, a))
            if q is None or q == p or pieces[p] is None or pieces[q] is None:
                continue
            P, Q = pieces[p], pieces[q]
            i = P.index(a)
            if P[(i + 1) % len(P)] != b:
                continue
            j = Q.index(b)
            # P: ... a b ...; Q: ... b a ...  merged: P from b to a, then Q from a to b.
            p_path = [P[(i + 1 + k) % len(P)] for k in range(len(P))]  # b ... a
            q_path = [Q[(j + 1 + k) % len(Q)] for k in range(len(Q))]  # a ... b
            merged = p_path + q_path[1:-1]
            n = len(merged)
            if all(convex_at(merged[k - 1], merged[k], merged[(k + 1) % n]) for k in range(n)):
                pieces[p] = merged
                pieces[q] = None
                for k in range(n):
                    owner[(merged[k], merged[(k + 1) % n])] = p
                owner.pop((a, b), None)
                owner.pop((b, a), None)
                changed = True
    return tuple(np.asarray(poly, dtype=np.int64) for poly in pieces if poly is not None)


def extract_wedges(vertices: FloatArray, triangles: IntArray, faces: Faces,
                   topology: EdgeTopology, closed: npt.NDArray[np.bool_]) -> Wedges:
    """Diffracting edges (sectors wider than pi) of an oriented mesh; see the module notes."""
    normals, _ = triangle_normals(vertices[triangles])
    edges = topology.edges
    counts = np.array([len(t) for t in topology.edge_triangles])
    p0, p1 = vertices[edges[:, 0]], vertices[edges[:, 1]]
    axis = p1 - p0
    length = np.linalg.norm(axis, axis=1)
    ok = length > 0
    axis = np.divide(axis, length[:, None], out=np.zeros_like(axis), where=ok[:, None])
    flip = _lexicographically_negative(axis)  # canonical direction, so collinear pieces merge
    p0, p1 = np.where(flip[:, None], p1, p0), np.where(flip[:, None], p0, p1)
    axis = np.where(flip[:, None], -axis, axis)

    def in_plane(e: IntArray, t: IntArray) -> FloatArray:
        """Unit vector in triangle t, perpendicular to edge e, pointing away from it."""
        tri = triangles[t]
        lo, hi = edges[e, 0], edges[e, 1]
        third = np.where((tri[:, 0] != lo) & (tri[:, 0] != hi), tri[:, 0],
                         np.where((tri[:, 1] != lo) & (tri[:, 1] != hi), tri[:, 1], tri[:, 2]))
        d = vertices[third] - p0[e]
        d -= np.einsum("ij,ij->i", d, axis[e])[:, None] * axis[e]
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    sectors = []  # (edge, triangle a, triangle b, sector angle) from a rotating to b about axis
    single = np.flatnonzero(ok & (counts == 1))
    if len(single):
        t = np.array([topology.edge_triangles[e][0] for e in single])
        sectors.append((single, t, t, np.full(len(single), 2 * np.pi)))
    double = np.flatnonzero(ok & (counts == 2))
    if len(double):
        ta = np.array([topology.edge_triangles[e][0] for e in double])
        tb = np.array([topology.edge_triangles[e][1] for e in double])
        distinct = faces.triangle_face[ta] != faces.triangle_face[tb]  # else a face's inner edge
        double, ta, tb = double[distinct], ta[distinct], tb[distinct]
        ua, ub = in_plane(double, ta), in_plane(double, tb)
        psi = np.mod(np.arctan2(np.einsum("ij,ij->i", ub, np.cross(axis[double], ua)),
                                np.einsum("ij,ij->i", ub, ua)), 2 * np.pi)
        sectors.append((double, ta, tb, psi))
        sectors.append((double, tb, ta, 2 * np.pi - psi))
    for e in np.flatnonzero(ok & (counts > 2)):  # non-manifold: angularly adjacent pairs
        tris = np.asarray(topology.edge_triangles[e])
        ee = np.full(len(tris), e)
        u = in_plane(ee, tris)
        psi = np.mod(np.arctan2(u @ np.cross(axis[e], u[0]), u @ u[0]), 2 * np.pi)
        order = np.argsort(psi, kind="stable")
        nxt = np.roll(order, -1)
        sectors.append((ee, tris[order], tris[nxt], np.mod(psi[nxt] - psi[order], 2 * np.pi)))
    if not sectors:
        return _merge_collinear([], 1.0)
    e = np.concatenate([s[0] for s in sectors])
    ta = np.concatenate([s[1] for s in sectors])
    tb = np.concatenate([s[2] for s in sectors])
    angle = np.concatenate([s[3] for s in sectors])
    wide = angle > np.pi + WEDGE_ANGLE_TOLERANCE
    e, ta, tb, angle = e[wide], ta[wide], tb[wide], angle[wide]
    ua, ub = in_plane(e, ta), in_plane(e, tb)
    into_a = np.cross(axis[e], ua)    # normal of half-plane a pointing into the sector
    into_b = -np.cross(axis[e], ub)   # normal of half-plane b pointing into the sector
    a_in = np.einsum("ij,ij->i", normals[ta], into_a) > 0
    b_in = np.einsum("ij,ij->i", normals[tb], into_b) > 0
    solid = closed[ta] & closed[tb] & ~a_in & ~b_in  # the sector is inside a body
    keep = ~solid
    records = list(zip(p0[e][keep], p1[e][keep], axis[e][keep], length[e][keep],
                       faces.triangle_face[ta][keep], faces.triangle_face[tb][keep],
                       ua[keep], ub[keep], into_a[keep], into_b[keep], angle[keep] / np.pi))
    return _merge_collinear(records, scale=float(np.ptp(vertices, axis=0).max(initial=1.0)))


def _lexicographically_negative(v: FloatArray, tol: float = 1e-12) -> npt.NDArray[np.bool_]:
    """Row-wise: is the first component with |c| > tol negative?"""
    big = np.abs(v) > tol
    first = np.argmax(big, axis=1)
    return big.any(axis=1) & (v[np.arange(len(v)), first] < 0)


def _merge_collinear(records: list, scale: float) -> Wedges:
    """Join wedge segments that continue each other (same faces, same direction, shared end)."""
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(records):
        key = (int(r[4]), int(r[5]), round(float(r[10]), 9),
               tuple(np.round(r[2], 9)), tuple(np.round(r[6], 9)))
        groups.setdefault(key, []).append(i)
    tol = 1e-9 * max(scale, 1e-300)
    merged = []
    for members in groups.values():
        segs = [[records[i][0].copy(), records[i][1].copy()] for i in members]
        axis = records[members[0]][2]
        # Sort along the axis and join those that touch.
        segs.sort(key=lambda s: float(s[0] @ axis))
        chain = [segs[0]]
        for s in segs[1:]:
            last = chain[-1]
            offline = np.linalg.norm(np.cross(s[0] - last[0], axis))
            if offline <= tol and float((s[0] - last[1]) @ axis) <= tol:
                if float(s[1] @ axis) > float(last[1] @ axis):
                    last[1] = s[1]
            else:
                chain.append(s)
        base = records[members[0]]
        for start, end in chain:
            merged.append((start, end, base[2], float(np.linalg.norm(end - start)), *base[4:]))
    if not merged:
        z3 = np.zeros((0, 3))
        zi = np.zeros(0, dtype=np.int64)
        return Wedges(start=z3, end=z3, direction=z3, length=np.zeros(0), face0=zi, facen=zi,
                      t0=z3, tn=z3, n0=z3, nn=z3, n=np.zeros(0))
    cols = list(zip(*merged))
    return Wedges(start=np.array(cols[0]), end=np.array(cols[1]), direction=np.array(cols[2]),
                  length=np.array(cols[3]), face0=np.array(cols[4], dtype=np.int64),
                  facen=np.array(cols[5], dtype=np.int64), t0=np.array(cols[6]),
                  tn=np.array(cols[7]), n0=np.array(cols[8]), nn=np.array(cols[9]),
                  n=np.array(cols[10]))
