"""Exact lit regions of image-method candidates on a horizontal receiver plane.

A candidate is a face sequence ``f_1 .. f_j`` (reflections ``R``, transmissions ``T``)
with final source image ``I`` (:func:`simulator.candidates.candidate_images`). In the
*unfolded* frame (the frame of the last segment; segment ``s`` mirrored across the
reflecting faces after it, the map ``U_s``) every path of the candidate is the straight
segment ``I -> r``. A receiver ``r`` on the plane ``z = h`` is reached when that segment
crosses the unfolded faces in order and meets no unfolded occluder. Under the central
projection ``P`` from ``I`` onto the plane this is a polygon computation::

    lit = (P(W_1) & ... & P(W_j)) - union_{s, q} P(O_{s, q})

- ``W_k``: face ``f_k`` (in the frame ``U_k``, which it shares with ``U_{k-1}``) clipped
  beyond the unfolded plane of ``f_{k-1}`` (seen from ``I``), so that the crossings are
  in order along every ray;
- ``O_{s, q}``: scene piece ``q`` mapped by ``U_s`` and clipped to the part of space
  between the planes of the faces that bound segment ``s`` (beyond ``f_s``, before
  ``f_{s+1}``); the faces of those two interactions are not occluders of ``s``;
- everything clipped to the cone from ``I`` through the map rectangle and to ``I``'s
  side of the receiver plane (points strictly between ``I`` and the plane along their
  ray), so that ``P`` is finite.

For planar faces this is exact, up to floating point: no receiver point is sampled,
so footprints narrower than a cell are not missed. Candidates whose image lies on the
receiver plane (``|I_z - h|`` below ``PLANE_TOLERANCE`` times the scene size: their
rays run inside the plane) are reported as degenerate and left to the point solver.

:func:`rasterise` turns the lit polygons into cells: per (candidate, cell) the lit
area fraction and the centroid of the lit part (exact polygon clipping per cell,
Sutherland-Hodgman on each ring, whose signed area and first moments are exact
even for non-convex rings), and whether the whole cell is lit.

Convex pieces: a face whose convex hull has the area of its triangles is one piece
(its hull), any other face contributes its triangles. Clipping and projection run in
compiled kernels (numba; the same source runs as Python when numba is absent, see
:mod:`visibility.kernels`); polygon booleans use shapely (GEOS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from visibility.kernels import _jit, use

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

REFLECTION = 1
PLANE_TOLERANCE = 1e-9
"""Relative distance (to the scene size) of an image to the receiver plane below which
a candidate is degenerate (its rays lie in the plane)."""
MARGIN = 1e-10
"""Relative margin (to the scene size) of the strict clipping half-spaces."""
TRIPLES_PER_CHUNK = 1 << 21
"""(candidate, segment, piece) clipping jobs per kernel call (bounds memory)."""
MAX_PLANES = 8


# ------------------------------------------------------------------ pieces
@dataclass(frozen=True)
class Pieces:
    """Convex planar pieces of a scene's faces.

    ``verts`` (Q, V, 3) [m] with ``count`` (Q,) vertices each (padded by repetition),
    ``face`` (Q,) the face of each piece; ``face_start`` (F + 1,) indexes the pieces
    of face ``f`` as ``face_start[f]:face_start[f + 1]`` (pieces are sorted by face).
    """

    verts: FloatArray
    count: IntArray
    face: IntArray
    face_start: IntArray

    @classmethod
    def from_geometry(cls, geometry) -> "Pieces":
        """From a :class:`simulator.candidates.FaceGeometry` (hulls and triangles)."""
        n_faces = len(geometry.normal)
        polys, faces = [], []
        for f in range(n_faces):
            hull = _distinct(geometry.hull[f])
            nt = int(geometry.num_triangles[f])
            tri_area = 0.5 * np.linalg.norm(np.cross(geometry.tri_e1[f, :nt],
                                                     geometry.tri_e2[f, :nt]), axis=1).sum()
            if len(hull) >= 3 and abs(_area3(hull, geometry.normal[f]) - tri_area) <= \
                    1e-9 * max(tri_area, 1e-300):
                polys.append(hull)
                faces.append(f)
            else:
                for t in range(nt):
                    a = geometry.tri_a[f, t]
                    polys.append(np.stack([a, a + geometry.tri_e1[f, t], a + geometry.tri_e2[f, t]]))
                    faces.append(f)
        v = max((len(p) for p in polys), default=3)
        verts = np.zeros((len(polys), v, 3))
        for i, p in enumerate(polys):
            verts[i, :len(p)] = p
            verts[i, len(p):] = p[-1]
        face = np.asarray(faces, dtype=np.int64)
        start = np.searchsorted(face, np.arange(n_faces + 1)).astype(np.int64)
        return cls(verts=verts, count=np.array([len(p) for p in polys], dtype=np.int64),
                   face=face, face_start=start)


def _distinct(hull: FloatArray) -> FloatArray:
    keep = np.ones(len(hull), dtype=bool)
    keep[1:] = np.any(hull[1:] != hull[:-1], axis=1)
    out = hull[keep]
    if len(out) > 1 and np.all(out[-1] == out[0]):
        out = out[:-1]
    return out


def _area3(poly: FloatArray, normal: FloatArray) -> float:
    return 0.5 * abs(float(np.dot(np.cross(poly, np.roll(poly, -1, axis=0)).sum(axis=0), normal)))


# ------------------------------------------------------------------ kernels
@_jit
def _clip_project(verts, count, job_piece, job_set, set_a, set_b, set_planes, set_nplanes,
                  set_apex, height, out, out_count):
    """Unfold, clip and project pieces: job ``n`` maps piece ``job_piece[n]`` by
    ``x -> A x + b`` of set ``job_set[n]``, keeps the part with ``p . x > d`` for each of
    the set's planes ``(p, d)``, and projects it from the set's apex onto ``z = height``
    into ``out[n]`` (2-D, ``out_count[n]`` vertices; 0 when nothing is left)."""
    cap = out.shape[1]
    cur = np.empty((cap, 3))
    nxt = np.empty((cap, 3))
    for n in range(job_piece.shape[0]):
        q = job_piece[n]
        s = job_set[n]
        m = count[q]
        for v in range(m):
            for c in range(3):
                cur[v, c] = (set_a[s, c, 0] * verts[q, v, 0] + set_a[s, c, 1] * verts[q, v, 1]
                             + set_a[s, c, 2] * verts[q, v, 2] + set_b[s, c])
        for p in range(set_nplanes[s]):
            px = set_planes[s, p, 0]
            py = set_planes[s, p, 1]
            pz = set_planes[s, p, 2]
            d = set_planes[s, p, 3]
            k = 0
            prev = m - 1
            sp = px * cur[prev, 0] + py * cur[prev, 1] + pz * cur[prev, 2] - d
            for v in range(m):
                sv = px * cur[v, 0] + py * cur[v, 1] + pz * cur[v, 2] - d
                if (sv > 0.0) != (sp > 0.0):
                    t = sp / (sp - sv)
                    for c in range(3):
                        nxt[k, c] = cur[prev, c] + t * (cur[v, c] - cur[prev, c])
                    k += 1
                if sv > 0.0:
                    for c in range(3):
                        nxt[k, c] = cur[v, c]
                    k += 1
                prev = v
                sp = sv
            m = k
            for v in range(m):
                for c in range(3):
                    cur[v, c] = nxt[v, c]
            if m < 3:
                m = 0
                break
        ax = set_apex[s, 0]
        ay = set_apex[s, 1]
        az = set_apex[s, 2]
        for v in range(m):
            t = (height - az) / (cur[v, 2] - az)
            out[n, v, 0] = ax + t * (cur[v, 0] - ax)
            out[n, v, 1] = ay + t * (cur[v, 1] - ay)
        for v in range(m, cap):
            out[n, v, 0] = out[n, m - 1, 0] if m else 0.0
            out[n, v, 1] = out[n, m - 1, 1] if m else 0.0
        out_count[n] = m


@_jit
def _ring_clip_moments(xy, start, stop, bx0, by0, bx1, by1, buf_a, buf_b):
    """Signed area and first moments (A, Sx, Sy) of ring ``xy[start:stop]`` clipped to
    the box (Sutherland-Hodgman; exact for the area and moments of non-convex rings)."""
    m = stop - start
    for v in range(m):
        buf_a[v, 0] = xy[start + v, 0]
        buf_a[v, 1] = xy[start + v, 1]
    for e in range(4):
        k = 0
        if m == 0:
            break
        prev = m - 1
        for v in range(m):
            if e == 0:
                sv = buf_a[v, 0] - bx0
                sp = buf_a[prev, 0] - bx0
            elif e == 1:
                sv = bx1 - buf_a[v, 0]
                sp = bx1 - buf_a[prev, 0]
            elif e == 2:
                sv = buf_a[v, 1] - by0
                sp = buf_a[prev, 1] - by0
            else:
                sv = by1 - buf_a[v, 1]
                sp = by1 - buf_a[prev, 1]
            if (sv >= 0.0) != (sp >= 0.0):
                t = sp / (sp - sv)
                buf_b[k, 0] = buf_a[prev, 0] + t * (buf_a[v, 0] - buf_a[prev, 0])
                buf_b[k, 1] = buf_a[prev, 1] + t * (buf_a[v, 1] - buf_a[prev, 1])
                k += 1
            if sv >= 0.0:
                buf_b[k, 0] = buf_a[v, 0]
                buf_b[k, 1] = buf_a[v, 1]
                k += 1
            prev = v
        m = k
        for v in range(m):
            buf_a[v, 0] = buf_b[v, 0]
            buf_a[v, 1] = buf_b[v, 1]
    area = 0.0
    sx = 0.0
    sy = 0.0
    for v in range(m):
        w = (v + 1) % m
        cr = buf_a[v, 0] * buf_a[w, 1] - buf_a[w, 0] * buf_a[v, 1]
        area += cr
        sx += (buf_a[v, 0] + buf_a[w, 0]) * cr
        sy += (buf_a[v, 1] + buf_a[w, 1]) * cr
    return 0.5 * area, sx / 6.0, sy / 6.0


@_jit
def _raster(xy, ring_start, ring_sign, cand_ring, cand_box, x0, y0, h, out_start,
            out_cell_x, out_cell_y, out_frac, out_cx, out_cy, out_full):
    """Cells of each candidate's lit polygon (rings ``cand_ring[c]:cand_ring[c+1]``, each
    ``xy[ring_start[r]:ring_start[r+1]]`` with orientation sign ``ring_sign[r]`` making
    outer rings positive and holes negative) inside its cell box ``(i0, i1, j0, j1)``
    (columns i, rows j, inclusive). Writes from ``out_start[c]``: cell column and row,
    lit fraction, lit centroid, whether the whole cell is lit; unused slots get
    fraction -1."""
    max_ring = 4
    for r in range(ring_start.shape[0] - 1):
        max_ring = max(max_ring, ring_start[r + 1] - ring_start[r])
    buf_a = np.empty((2 * max_ring + 8, 2))
    buf_b = np.empty((2 * max_ring + 8, 2))
    cell_area = h * h
    for c in range(cand_ring.shape[0] - 1):
        i0 = cand_box[c, 0]
        i1 = cand_box[c, 1]
        j0 = cand_box[c, 2]
        j1 = cand_box[c, 3]
        ni = i1 - i0 + 1
        nj = j1 - j0 + 1
        touched = np.zeros((nj, ni), dtype=np.bool_)
        eps = 1e-9 * h
        # Supercover of every boundary segment: per column slab, the rows its y-range spans.
        for r in range(cand_ring[c], cand_ring[c + 1]):
            a = ring_start[r]
            b = ring_start[r + 1]
            for v in range(a, b):
                w = v + 1 if v + 1 < b else a
                xa = (xy[v, 0] - x0) / h
                ya = (xy[v, 1] - y0) / h
                xb = (xy[w, 0] - x0) / h
                yb = (xy[w, 1] - y0) / h
                lo = min(xa, xb) - eps
                hi = max(xa, xb) + eps
                ca = max(i0, int(np.floor(lo)))
                cb = min(i1, int(np.floor(hi)))
                for i in range(ca, cb + 1):
                    s0 = max(lo, float(i))
                    s1 = min(hi, float(i + 1))
                    if xb != xa:
                        ta = min(max((s0 - xa) / (xb - xa), 0.0), 1.0)
                        tb = min(max((s1 - xa) / (xb - xa), 0.0), 1.0)
                        ya_ = ya + ta * (yb - ya)
                        yb_ = ya + tb * (yb - ya)
                    else:
                        ya_ = ya
                        yb_ = yb
                    ra = max(j0, int(np.floor(min(ya_, yb_) - eps)))
                    rb = min(j1, int(np.floor(max(ya_, yb_) + eps)))
                    for j in range(ra, rb + 1):
                        touched[j - j0, i - i0] = True
        k = out_start[c]
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                bx0 = x0 + i * h
                by0 = y0 + j * h
                out_cell_x[k] = i
                out_cell_y[k] = j
                out_frac[k] = -1.0
                if touched[j - j0, i - i0]:
                    area = 0.0
                    sx = 0.0
                    sy = 0.0
                    for r in range(cand_ring[c], cand_ring[c + 1]):
                        ar, mx, my = _ring_clip_moments(xy, ring_start[r], ring_start[r + 1],
                                                        bx0, by0, bx0 + h, by0 + h, buf_a, buf_b)
                        area += ring_sign[r] * ar
                        sx += ring_sign[r] * mx
                        sy += ring_sign[r] * my
                    if area >= (1.0 - 1e-12) * cell_area:     # touched, but all lit
                        out_frac[k] = 1.0
                        out_cx[k] = bx0 + 0.5 * h
                        out_cy[k] = by0 + 0.5 * h
                        out_full[k] = True
                    elif area > 1e-12 * cell_area:
                        out_frac[k] = area / cell_area
                        out_cx[k] = sx / area
                        out_cy[k] = sy / area
                        out_full[k] = False
                else:
                    # Untouched by the boundary: all in or all out; crossing number at the centre.
                    px = bx0 + 0.5 * h
                    py = by0 + 0.5 * h
                    inside = False
                    for r in range(cand_ring[c], cand_ring[c + 1]):
                        a = ring_start[r]
                        b = ring_start[r + 1]
                        for v in range(a, b):
                            w = v + 1 if v + 1 < b else a
                            if (xy[v, 1] > py) != (xy[w, 1] > py):
                                xc = xy[v, 0] + (py - xy[v, 1]) * (xy[w, 0] - xy[v, 0]) / \
                                    (xy[w, 1] - xy[v, 1])
                                if xc > px:
                                    inside = not inside
                    if inside:
                        out_frac[k] = 1.0
                        out_cx[k] = px
                        out_cy[k] = py
                        out_full[k] = True
                k += 1


# ------------------------------------------------------------------ unfolding
def unfolding_maps(normal: FloatArray, offset: FloatArray, faces: IntArray,
                   types: npt.NDArray[np.uint8]) -> tuple[FloatArray, FloatArray]:
    """Affine maps ``x -> A x + b`` (C, j + 1, 3, 3), (C, j + 1, 3) from the frame of
    segment ``s`` (between interactions ``s`` and ``s + 1``; 0 starts at the source) to
    the frame of the last segment: the mirrors of the reflecting faces after ``s``."""
    n_c, j = faces.shape
    a = np.empty((n_c, j + 1, 3, 3))
    b = np.empty((n_c, j + 1, 3))
    a[:, j] = np.eye(3)
    b[:, j] = 0.0
    for s in range(j - 1, -1, -1):
        f = faces[:, s]
        n = normal[f]
        refl = (types[:, s] == REFLECTION)[:, None, None]
        m_a = np.where(refl, np.eye(3) - 2.0 * n[:, :, None] * n[:, None, :], np.eye(3))
        m_b = np.where(refl[:, :, 0], 2.0 * offset[f][:, None] * n, 0.0)
        # U_s = U_{s+1} o M_{s+1}
        a[:, s] = a[:, s + 1] @ m_a
        b[:, s] = np.einsum("cij,cj->ci", a[:, s + 1], m_b) + b[:, s + 1]
    return a, b


def _unfolded_planes(normal, offset, faces, a, b):
    """Unfolded planes ``n' . x = d'`` (C, j, 3), (C, j) of each candidate's faces (face
    ``k`` lies in the frame of segment ``k + 1``)."""
    n_c, j = faces.shape
    nn = np.empty((n_c, j, 3))
    dd = np.empty((n_c, j))
    for k in range(j):
        f = faces[:, k]
        nk = np.einsum("cij,cj->ci", a[:, k + 1], normal[f])
        nn[:, k] = nk
        dd[:, k] = offset[f] + np.einsum("ci,ci->c", nk, b[:, k + 1])
    return nn, dd


def _cone_planes(apex: FloatArray, rect: FloatArray, height: float, margin: float) -> FloatArray:
    """(C, 5, 4) half-spaces ``p . x > d``: the cone from each apex (C, 3) through its
    rectangle (C, 4) = (x0, y0, x1, y1) at ``z = height``, and the apex side of the plane."""
    x0, y0, x1, y1 = rect.T
    corners = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1),
                        np.stack([x0, y1], 1)], axis=1)                      # (C, 4, 2)
    corners = np.concatenate([corners, np.full(corners.shape[:2] + (1,), height)], axis=2)
    centre = corners.mean(axis=1)
    out = np.empty((len(apex), 5, 4))
    for e in range(4):
        u = corners[:, e] - apex
        v = corners[:, (e + 1) % 4] - apex
        m = np.cross(u, v)
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        flip = np.einsum("ij,ij->i", m, centre - apex) < 0
        m[flip] *= -1.0
        out[:, e, :3] = m
        out[:, e, 3] = np.einsum("ij,ij->i", m, apex) - margin
    side = np.sign(apex[:, 2] - height)
    out[:, 4, :3] = 0.0
    out[:, 4, 2] = side
    out[:, 4, 3] = side * height + margin
    return out


def _half_space(nn: FloatArray, dd: FloatArray, apex: FloatArray, beyond: bool,
                margin: float) -> FloatArray:
    """(C, 4): the side of planes (C, 3), (C,) away from (``beyond``) or towards the apex."""
    side = np.sign(np.einsum("ij,ij->i", nn, apex) - dd)
    sign = -side if beyond else side
    return np.concatenate([sign[:, None] * nn, (sign * dd + margin)[:, None]], axis=1)


def _run_jobs(pieces: Pieces, job_piece, job_set, set_a, set_b, planes, nplanes, apex,
              height) -> tuple[FloatArray, IntArray]:
    cap = pieces.verts.shape[1] + MAX_PLANES
    out = np.empty((len(job_piece), cap, 2))
    cnt = np.zeros(len(job_piece), dtype=np.int64)
    if len(job_piece):
        use(_clip_project)(pieces.verts, pieces.count, job_piece.astype(np.int64),
                           job_set.astype(np.int64), np.ascontiguousarray(set_a),
                           np.ascontiguousarray(set_b), np.ascontiguousarray(planes),
                           nplanes.astype(np.int64), np.ascontiguousarray(apex), float(height),
                           out, cnt)
    return out, cnt


def _polygons(xy: FloatArray, cnt: IntArray, tiny: float):
    """shapely polygons of the projected pieces with at least 3 vertices and area > tiny;
    returns (geometries, index of each into ``xy``)."""
    import shapely

    keep = np.flatnonzero(cnt >= 3)
    if not len(keep):
        return np.empty(0, dtype=object), keep
    geoms = shapely.polygons(xy[keep])
    ok = shapely.area(geoms) > tiny
    return geoms[ok], keep[ok]


# ------------------------------------------------------------------ lit polygons
def lit_polygons(pieces: Pieces, normal: FloatArray, offset: FloatArray, tx: FloatArray,
                 faces: IntArray, types: npt.NDArray[np.uint8], images: FloatArray | None,
                 height: float, rect: tuple[float, float, float, float], scale: float
                 ) -> tuple[np.ndarray, npt.NDArray[np.bool_]]:
    """Lit regions (C,) of candidates on the plane ``z = height`` within ``rect``.

    Parameters
    ----------
    pieces, normal, offset
        The scene's convex pieces and face planes ``normal . x = offset`` [m].
    tx : (3,) [m]
        Source. ``faces``, ``types`` (C, j) with ``images`` (C, j + 1, 3) from
        :func:`simulator.candidates.candidate_images` (``j = 0``: line of sight).
    rect : (x0, y0, x1, y1) [m]
        The map rectangle on the plane.

    Returns
    -------
    polygons : (C,) object
        shapely (Multi)Polygons [m] (empty geometry where the candidate reaches no point).
    degenerate : (C,) bool
        Candidates whose final image lies on the plane (not computed; polygon empty).
    """
    import shapely

    n_c, j = faces.shape
    if images is None:
        images = np.broadcast_to(np.asarray(tx, float), (n_c, 1, 3))
    apex = np.ascontiguousarray(images[:, j])
    degenerate = np.abs(apex[:, 2] - height) <= PLANE_TOLERANCE * scale
    margin = MARGIN * scale
    tiny = (1e-12 * scale) ** 2
    result = np.full(n_c, shapely.Polygon(), dtype=object)
    live = np.flatnonzero(~degenerate)
    if not len(live):
        return result, degenerate
    faces, types, apex = faces[live], types[live], apex[live]
    n_l = len(live)
    a, b = unfolding_maps(normal, offset, faces, types)
    nn, dd = _unfolded_planes(normal, offset, faces, a, b)
    full_rect = np.broadcast_to(np.asarray(rect, float), (n_l, 4))
    window = np.full(n_l, shapely.box(*rect), dtype=object)
    # Windows: piece jobs per (candidate, k).
    if j:
        cone = _cone_planes(apex, full_rect, height, margin)
        planes = np.zeros((n_l * j, MAX_PLANES, 4))
        nplanes = np.full(n_l * j, 5, dtype=np.int64)
        set_a = np.empty((n_l * j, 3, 3))
        set_b = np.empty((n_l * j, 3))
        set_apex = np.repeat(apex, j, axis=0)
        for k in range(j):
            sets = np.arange(n_l) * j + k
            planes[sets, :5] = cone
            set_a[sets] = a[:, k + 1]
            set_b[sets] = b[:, k + 1]
            if k:
                planes[sets, 5] = _half_space(nn[:, k - 1], dd[:, k - 1], apex, True, margin)
                nplanes[sets] = 6
        f_of_set = faces.reshape(-1)
        n_pieces = pieces.face_start[f_of_set + 1] - pieces.face_start[f_of_set]
        job_set = np.repeat(np.arange(n_l * j), n_pieces)
        job_piece = (np.repeat(pieces.face_start[f_of_set], n_pieces)
                     + np.arange(len(job_set)) - np.repeat(np.cumsum(n_pieces) - n_pieces,
                                                           n_pieces))
        xy, cnt = _run_jobs(pieces, job_piece, job_set, set_a, set_b, planes, nplanes,
                            set_apex, height)
        geoms, idx = _polygons(xy, cnt, tiny)
        owner = job_set[idx]
        per_set = np.full(n_l * j, None, dtype=object)
        uniq, first, counts = np.unique(owner, return_index=True, return_counts=True)
        single = counts == 1
        per_set[uniq[single]] = geoms[first[single]]
        for s, f0, m in zip(uniq[~single], first[~single], counts[~single]):
            per_set[s] = shapely.union_all(geoms[f0:f0 + m])
        per_set = per_set.reshape(n_l, j)
        dark = np.array([[g is None for g in row] for row in per_set], dtype=bool).any(axis=1)
        for k in range(j):
            ok = ~dark
            window[ok] = shapely.intersection(window[ok], per_set[ok, k])
        window[dark] = shapely.Polygon()
    alive = np.flatnonzero(~shapely.is_empty(window) & (shapely.area(window) > tiny))
    if not len(alive):
        result[live] = window
        return result, degenerate
    # Occluders: piece jobs per (candidate, segment), culled by the cone through the
    # window's bounding box.
    bounds = shapely.bounds(window[alive])
    cone = _cone_planes(apex[alive], bounds + np.array([-1, -1, 1, 1]) * margin, height,
                        margin)
    n_a = len(alive)
    n_s = n_a * (j + 1)
    planes = np.zeros((n_s, MAX_PLANES, 4))
    nplanes = np.full(n_s, 5, dtype=np.int64)
    set_a = np.empty((n_s, 3, 3))
    set_b = np.empty((n_s, 3))
    set_apex = np.repeat(apex[alive], j + 1, axis=0)
    for s in range(j + 1):
        sets = np.arange(n_a) * (j + 1) + s
        planes[sets, :5] = cone
        set_a[sets] = a[alive, s]
        set_b[sets] = b[alive, s]
        extra = 5
        if s >= 1:
            planes[sets, extra] = _half_space(nn[alive, s - 1], dd[alive, s - 1], apex[alive],
                                              True, margin)
            extra += 1
        if s < j:
            planes[sets, extra] = _half_space(nn[alive, s], dd[alive, s], apex[alive], False,
                                              margin)
            extra += 1
        nplanes[sets] = extra
    n_q = len(pieces.face)
    shadows_of = [[] for _ in range(n_a)]
    per_chunk = max(1, TRIPLES_PER_CHUNK // (n_q * (j + 1)))
    f_pad = np.concatenate([np.full((n_a, 1), -1), faces[alive], np.full((n_a, 1), -1)], axis=1)
    for c0 in range(0, n_a, per_chunk):
        c1 = min(n_a, c0 + per_chunk)
        sets = np.arange(c0 * (j + 1), c1 * (j + 1))
        job_set = np.repeat(sets, n_q)
        job_piece = np.tile(np.arange(n_q), len(sets))
        seg = job_set % (j + 1)
        cand = job_set // (j + 1)
        own = (pieces.face[job_piece] == f_pad[cand, seg]) | \
              (pieces.face[job_piece] == f_pad[cand, seg + 1])
        job_set, job_piece = job_set[~own], job_piece[~own]
        xy, cnt = _run_jobs(pieces, job_piece, job_set, set_a, set_b, planes, nplanes,
                            set_apex, height)
        geoms, idx = _polygons(xy, cnt, tiny)
        owner = job_set[idx] // (j + 1)
        hit = shapely.intersects(geoms, window[alive[owner]])
        for g, o in zip(geoms[hit], owner[hit]):
            shadows_of[o].append(g)
    for i, sh in enumerate(shadows_of):
        if sh:
            w = window[alive[i]]
            window[alive[i]] = shapely.difference(w, shapely.union_all(np.array(sh, dtype=object)))
    result[live] = window
    return result, degenerate


# ------------------------------------------------------------------ rasterisation
@dataclass(frozen=True)
class LitCells:
    """Per (candidate, cell) with lit area: ``candidate`` (N,) index into the polygons,
    ``cell`` (N,) flat cell index (row-major, ``iy * nx + ix``), ``fraction`` (N,) lit
    area fraction in (0, 1], ``centroid`` (N, 2) [m] of the lit part, ``full`` (N,)
    whether the whole closed cell is lit (no boundary touches it)."""

    candidate: IntArray
    cell: IntArray
    fraction: FloatArray
    centroid: FloatArray
    full: npt.NDArray[np.bool_]


CELLS_PER_CHUNK = 1 << 22
"""Cells of the candidates' bounding boxes rasterised per kernel call (bounds memory)."""
FRACTION_FLOOR = 1e-6
"""Lit area fractions below this are dropped: slivers of that size are the rounding
residue of faces that meet along a line (a real footprint that small adds a power 60 dB
below the candidate's)."""


def rasterise(polygons: np.ndarray, x0: float, y0: float, cell: float, shape: tuple[int, int]
              ) -> LitCells:
    """Cells (ny, nx) = ``shape`` of size ``cell`` [m] from corner (x0, y0) covered by
    each polygon, with exact lit fractions and centroids (see module)."""
    import shapely

    ny, nx = shape
    polys = np.asarray(polygons, dtype=object)
    nonempty = np.flatnonzero(~shapely.is_empty(polys))
    parts_out = []
    if len(nonempty):
        parts, part_of = shapely.get_parts(polys[nonempty], return_index=True)
        rings, ring_of = shapely.get_rings(parts, return_index=True)
        xy, coord_of = shapely.get_coordinates(rings, return_index=True)
        n_r = len(rings)
        ring_start = np.searchsorted(coord_of, np.arange(n_r + 1)).astype(np.int64)
        # drop each ring's closing vertex
        keep = np.ones(len(xy), dtype=bool)
        keep[ring_start[1:] - 1] = False
        xy = np.ascontiguousarray(xy[keep])
        ring_start = ring_start - np.arange(n_r + 1)
        # outer ring first in each part: +1 for exteriors, -1 for holes (by own orientation)
        first_of_part = np.searchsorted(ring_of, np.arange(len(parts)))
        role = -np.ones(n_r)
        role[first_of_part] = 1.0
        x, y = xy[:, 0], xy[:, 1]
        nxt = np.arange(len(xy)) + 1
        nxt[ring_start[1:] - 1] = ring_start[:-1]
        cr = x * y[nxt] - x[nxt] * y
        signed = np.add.reduceat(cr, ring_start[:-1]) if len(xy) else np.zeros(0)
        ring_sign = role * np.sign(signed)
        cand_of_ring = part_of[ring_of]                       # index into ``nonempty``
        cand_ring = np.searchsorted(cand_of_ring, np.arange(len(nonempty) + 1)).astype(np.int64)
        b = shapely.bounds(polys[nonempty])
        box = np.stack([np.floor((b[:, 0] - x0) / cell), np.floor((b[:, 2] - x0) / cell),
                        np.floor((b[:, 1] - y0) / cell), np.floor((b[:, 3] - y0) / cell)], 1)
        box = np.clip(box, 0, [nx - 1, nx - 1, ny - 1, ny - 1]).astype(np.int64)
        n_cells = (box[:, 1] - box[:, 0] + 1) * (box[:, 3] - box[:, 2] + 1)
        c0 = 0
        while c0 < len(nonempty):
            c1 = c0 + 1
            tot = n_cells[c0]
            while c1 < len(nonempty) and tot + n_cells[c1] <= CELLS_PER_CHUNK:
                tot += n_cells[c1]
                c1 += 1
            parts_out.append(_raster_chunk(xy, ring_start, ring_sign, cand_ring[c0:c1 + 1],
                                           box[c0:c1], n_cells[c0:c1], x0, y0, cell, nx,
                                           nonempty[c0:c1]))
            c0 = c1
    if not parts_out:
        z = np.zeros(0, np.int64)
        return LitCells(z, z, np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool))
    return LitCells(*(np.concatenate([p[i] for p in parts_out]) for i in range(5)))


def _raster_chunk(xy, ring_start, ring_sign, cand_ring, box, n_cells, x0, y0, cell, nx, cands):
    total = int(n_cells.sum())
    start = np.concatenate([[0], np.cumsum(n_cells)[:-1]]).astype(np.int64)
    ix = np.empty(total, np.int64)
    iy = np.empty(total, np.int64)
    frac = np.empty(total)
    cx = np.empty(total)
    cy = np.empty(total)
    full = np.zeros(total, dtype=np.bool_)
    use(_raster)(xy, ring_start, np.ascontiguousarray(ring_sign), np.ascontiguousarray(cand_ring),
                 np.ascontiguousarray(box), float(x0), float(y0), float(cell), start, ix, iy,
                 frac, cx, cy, full)
    ok = frac >= FRACTION_FLOOR
    cand = np.repeat(cands, n_cells)
    return (cand[ok], (iy * nx + ix)[ok], frac[ok], np.stack([cx[ok], cy[ok]], 1), full[ok])
