"""Exact lit regions of image-method candidates on a horizontal receiver plane.

A candidate is a face sequence ``f_1 .. f_j`` (reflections ``R``, transmissions ``T``)
with final source image ``I`` (:func:`raypath.simulator.paths.candidates.candidate_images`). In the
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

Occluder culling (lossless): a piece is clipped for segment ``s`` only when its
axis-aligned box meets a box, in the segment's real frame, that contains the
segment's clipping region (the cone through the window's bounding box, between the
ordering planes; see :func:`_beam_boxes`), found in a uniform bucket grid of the
pieces. Every piece left out would have been clipped away entirely, so the shadows
are those of clipping every piece, in the same order (``lit_polygons(cull=False)``
runs without it).

Convex pieces: a face whose convex hull has the area of its triangles is one piece
(its hull), any other face contributes its triangles. Clipping and projection run in
compiled kernels (numba; the same source runs as Python when numba is absent, see
:mod:`raypath.visibility.compiled`); polygon booleans use shapely (GEOS) through
:mod:`raypath.simulator.coverage.booleans`, which hands a candidate whose booleans fail
every try to the point method instead of failing the map.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from raypath.simulator.coverage import booleans
from raypath.simulator.interactions import InteractionType
from raypath.visibility.clipping import clip_chain, ring_box_moments
from raypath.visibility.compiled import jit, use

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

REFLECTION = int(InteractionType.REFLECTION)   # a plain int: numba compiles it as a constant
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

    @cached_property
    def sphere(self) -> FloatArray:
        """(Q, 4): a bounding sphere of each piece, centre [m] and radius [m] (the
        clipping kernel rejects a piece wholly outside one plane by it)."""
        live = np.arange(self.verts.shape[1])[None] < self.count[:, None]
        centre = 0.5 * (np.where(live[..., None], self.verts, np.inf).min(axis=1)
                        + np.where(live[..., None], self.verts, -np.inf).max(axis=1))
        r = np.where(live, np.linalg.norm(self.verts - centre[:, None], axis=2), 0.0).max(
            axis=1) if len(self.verts) else np.zeros(0)
        # slack for the rounding of the maps and planes (unit to ~1e-16)
        return np.ascontiguousarray(np.c_[centre, r + 1e-9 * (np.abs(centre).max(axis=1) + r)])

    @classmethod
    def from_geometry(cls, geometry) -> "Pieces":
        """From a :class:`raypath.simulator.paths.candidates.FaceGeometry` (hulls and triangles)."""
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
                    polys.append(np.stack([a, a + geometry.tri_e1[f, t],
                                           a + geometry.tri_e2[f, t]]))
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


_PIECES: dict[int, tuple[object, Pieces]] = {}


def scene_pieces(geometry) -> Pieces:
    """Convex pieces of a :class:`FaceGeometry` (kept while the geometry lives)."""
    hit = _PIECES.get(id(geometry))
    if hit is not None and hit[0] is geometry:
        return hit[1]
    pieces = Pieces.from_geometry(geometry)
    _PIECES.clear()
    _PIECES[id(geometry)] = (geometry, pieces)
    return pieces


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
@jit
def _clip_project(verts, count, sphere, job_piece, job_set, set_a, set_b, set_planes,
                  set_nplanes, set_apex, height, out, out_count):
    """Unfold, clip and project pieces: job ``n`` maps piece ``job_piece[n]`` by
    ``x -> A x + b`` of set ``job_set[n]``, keeps the part with ``p . x > d`` for each of
    the set's planes ``(p, d)``, and projects it from the set's apex onto ``z = height``
    (2-D, ``out_count[n]`` vertices; 0 when fewer than 3 are left). The vertices of
    the polygons left are written one after the other to the rows of ``out`` (M, 2),
    in job order; returns how many rows were written. A piece whose bounding sphere
    (``sphere``; the maps are isometries and the plane normals unit) lies wholly
    outside one plane is rejected before it is mapped."""
    cap = verts.shape[1] + set_planes.shape[1] + 1
    cur = np.empty((cap, 3))
    nxt = np.empty((cap, 3))
    dist = np.empty(cap)
    row = 0
    for n in range(job_piece.shape[0]):
        q = job_piece[n]
        s = job_set[n]
        out_count[n] = 0
        c0 = (set_a[s, 0, 0] * sphere[q, 0] + set_a[s, 0, 1] * sphere[q, 1]
              + set_a[s, 0, 2] * sphere[q, 2] + set_b[s, 0])
        c1 = (set_a[s, 1, 0] * sphere[q, 0] + set_a[s, 1, 1] * sphere[q, 1]
              + set_a[s, 1, 2] * sphere[q, 2] + set_b[s, 1])
        c2 = (set_a[s, 2, 0] * sphere[q, 0] + set_a[s, 2, 1] * sphere[q, 1]
              + set_a[s, 2, 2] * sphere[q, 2] + set_b[s, 2])
        outside = False
        for p in range(set_nplanes[s]):
            if (set_planes[s, p, 0] * c0 + set_planes[s, p, 1] * c1 + set_planes[s, p, 2] * c2
                    - set_planes[s, p, 3]) < -sphere[q, 3]:
                outside = True
                break
        if outside:
            continue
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
            for v in range(m):
                dist[v] = px * cur[v, 0] + py * cur[v, 1] + pz * cur[v, 2] - d
            m = clip_chain(cur, m, dist, nxt, False, True)
            for v in range(m):
                for c in range(3):
                    cur[v, c] = nxt[v, c]
            if m < 3:
                m = 0
                break
        ax = set_apex[s, 0]
        ay = set_apex[s, 1]
        az = set_apex[s, 2]
        out_count[n] = m
        for v in range(m):
            t = (height - az) / (cur[v, 2] - az)
            out[row, 0] = ax + t * (cur[v, 0] - ax)
            out[row, 1] = ay + t * (cur[v, 1] - ay)
            row += 1
    return row


@jit
def _beam_boxes(planes, nplanes, set_inv, set_b, slack, pad, limit, out_box, out_state):
    """Real-frame boxes of the occluder clipping regions (see :func:`_occluder_jobs`).

    Set ``s`` keeps the part of space with ``p . x > d`` for its planes (0-3: the cone
    sides, each with a zero x or y component; 4: the apex side of the receiver plane;
    5..: ordering planes). With every ``d`` lowered by ``slack`` the cone and the base
    plane bound the solid ``P`` whose cross-section at height ``z`` is the box
    ``[Lx(z), Ux(z)] x [Ly(z), Uy(z)]``, linear in ``z`` from the base ``z_b`` to the
    height ``z_f`` where one width closes: ``P`` is the hull of its 8 corners at
    ``z_b`` and (a little beyond) ``z_f``. Each ordering half-space ``H`` cuts it into
    ``P & H``, whose vertices are the corners in ``H`` and the crossings of ``dH`` by
    the segments between corners (all 28 pairs, a superset of the edges). The box of
    set ``s`` is the intersection over ``H`` of the real-frame boxes of those points
    (``x_real = A^-1 (x - b)``, ``set_inv`` = ``A^-1``), padded by ``pad``:
    ``out_box[s]`` = (lo xyz, hi xyz) [m].
    ``out_state[s]``: 1 box valid, 2 nothing can survive (an empty ``P & H``), 0 no
    box (a plane layout other than the above, an ill-conditioned closing, or a solid
    larger than ``limit``: every piece is kept).

    Why it contains every clipped point: the clipping kernel's output vertices satisfy
    its half-spaces up to its rounding (about 1e-15 of the coordinates), far below
    ``slack``, so they lie in the slackened region ``R``. ``R`` lies in ``P & H`` for
    each ordering ``H`` separately, hence in the intersection of their boxes (two
    ordering planes together can meet inside ``P`` along a line whose points are not
    in the hull of the single-plane points, so the two cuts are not combined). A
    convex polytope cut by one half-space has as vertices its own vertices in the
    half-space and the crossings of its edges with the plane; the pairs of corners
    include every edge, and crossings of the other pairs lie inside ``P & H``, so
    they do not enlarge the box. The widening cone sides let ``R`` reach past the
    apex (up to where a width closes): ``z_f`` is taken there, with the rounding of
    the widths and slopes bounded, and sets where the closing is ill-conditioned
    (windows narrower than about 1e-6 of their distance) are not boxed."""
    corners = np.empty((8, 3))
    pts = np.empty((8 + 28, 3))
    val = np.empty(8)
    lines = np.empty((4, 2))          # rows: lo alpha, lo gamma, hi alpha, hi gamma (x, y)
    box_lo = np.empty(3)
    box_hi = np.empty(3)
    for s in range(planes.shape[0]):
        out_state[s] = 0
        sigma = planes[s, 4, 2]
        if (planes[s, 4, 0] != 0.0 or planes[s, 4, 1] != 0.0 or
                (sigma != 1.0 and sigma != -1.0)):
            continue
        z_b = sigma * (planes[s, 4, 3] - slack)
        if not _cone_lines(planes, s, slack, lines):
            continue
        reach = _closing_reach(lines, z_b, sigma)
        if reach < 0.0:
            continue
        reach = reach + slack
        _solid_corners(lines, z_b, z_b + sigma * reach, corners)
        big = reach > limit
        for c in range(8):
            for i in range(3):
                if not (abs(corners[c, i]) <= limit):
                    big = True
        if big:
            continue
        box_lo[:] = -np.inf
        box_hi[:] = np.inf
        n_ord = nplanes[s] - 5
        empty = False
        for h in range(max(n_ord, 1)):
            m = _cut_points(planes, s, h, n_ord, slack, corners, val, pts)
            if m == 0:
                empty = True
                break
            _intersect_real_box(pts, m, set_inv, set_b, s, box_lo, box_hi)
        if empty:
            out_state[s] = 2
            continue
        for r in range(3):
            out_box[s, r] = box_lo[r] - pad
            out_box[s, 3 + r] = box_hi[r] + pad
        out_state[s] = 1


@jit
def _cone_lines(planes, s, slack, lines):
    """The cone sides of set ``s`` (planes 0-3, each with a zero x or y component, d
    lowered by ``slack``) as lines ``x = alpha + gamma z`` and ``y = alpha + gamma z``
    into ``lines`` (lo alpha, lo gamma, hi alpha, hi gamma per axis); False for any
    other layout (not exactly one lower and one upper side per axis)."""
    n_lo_x = 0
    n_hi_x = 0
    n_lo_y = 0
    n_hi_y = 0
    for e in range(4):
        px = planes[s, e, 0]
        py = planes[s, e, 1]
        pz = planes[s, e, 2]
        d = planes[s, e, 3] - slack
        if py == 0.0 and px != 0.0:
            ax = 0
            pa = px
        elif px == 0.0 and py != 0.0:
            ax = 1
            pa = py
        else:
            return False
        if pa > 0.0:
            lines[0, ax] = d / pa
            lines[1, ax] = -pz / pa
            if ax == 0:
                n_lo_x += 1
            else:
                n_lo_y += 1
        else:
            lines[2, ax] = d / pa
            lines[3, ax] = -pz / pa
            if ax == 0:
                n_hi_x += 1
            else:
                n_hi_y += 1
    return n_lo_x == 1 and n_hi_x == 1 and n_lo_y == 1 and n_hi_y == 1


@jit
def _closing_reach(lines, z_b, sigma):
    """Distance from the base ``z_b`` towards the apex (direction ``sigma``) where the
    first width of the cone's cross-section closes, widened by bounds on the rounding of
    the widths and slopes; -1 where the closing is ill-conditioned (a width that does not
    shrink towards the apex, or slopes nearly equal)."""
    reach = np.inf
    for ax in range(2):
        lo_a, lo_g, hi_a, hi_g = lines[0, ax], lines[1, ax], lines[2, ax], lines[3, ax]
        w_b = (hi_a + hi_g * z_b) - (lo_a + lo_g * z_b)
        beta = hi_g - lo_g
        if not (w_b > 0.0) or not (beta * sigma < 0.0) or \
                abs(beta) <= 1e-6 * (abs(hi_g) + abs(lo_g)):
            return -1.0
        w_err = 1e-14 * (abs(hi_a) + abs(lo_a) + (abs(hi_g) + abs(lo_g)) * abs(z_b))
        reach = min(reach, (w_b + w_err) / (abs(beta) * (1.0 - 1e-9)))
    return reach


@jit
def _solid_corners(lines, z_b, z_f, corners):
    """The 8 corners of the solid: the cross-section boxes at ``z_b`` (0-3) and ``z_f`` (4-7)."""
    for c in range(8):
        z = z_b if c < 4 else z_f
        k = c % 4
        corners[c, 0] = (lines[2, 0] + lines[3, 0] * z) if (k == 1 or k == 2) else \
            (lines[0, 0] + lines[1, 0] * z)
        corners[c, 1] = (lines[2, 1] + lines[3, 1] * z) if k >= 2 else \
            (lines[0, 1] + lines[1, 1] * z)
        corners[c, 2] = z


@jit
def _cut_points(planes, s, h, n_ord, slack, corners, val, pts):
    """Vertices of the solid cut by ordering half-space ``h`` of set ``s`` (all 8 corners
    when the set has none): the corners inside and the crossings of the plane by the 28
    corner pairs, written to ``pts``; returns their count."""
    m = 0
    if n_ord == 0:
        for c in range(8):
            for i in range(3):
                pts[m, i] = corners[c, i]
            m += 1
        return m
    px = planes[s, 5 + h, 0]
    py = planes[s, 5 + h, 1]
    pz = planes[s, 5 + h, 2]
    d = planes[s, 5 + h, 3] - slack
    for c in range(8):
        val[c] = px * corners[c, 0] + py * corners[c, 1] + pz * corners[c, 2] - d
        if val[c] > 0.0:
            for i in range(3):
                pts[m, i] = corners[c, i]
            m += 1
    for c in range(8):
        for c2 in range(c + 1, 8):
            if (val[c] > 0.0) != (val[c2] > 0.0):
                t = val[c] / (val[c] - val[c2])
                for i in range(3):
                    pts[m, i] = corners[c, i] + t * (corners[c2, i] - corners[c, i])
                m += 1
    return m


@jit
def _intersect_real_box(pts, m, set_inv, set_b, s, box_lo, box_hi):
    """Shrink ``box_lo``/``box_hi`` to the real-frame box (``x_real = A^-1 (x - b)``) of
    ``pts[:m]``."""
    for r in range(3):
        lo = np.inf
        hi = -np.inf
        for v in range(m):
            x = (set_inv[s, r, 0] * (pts[v, 0] - set_b[s, 0])
                 + set_inv[s, r, 1] * (pts[v, 1] - set_b[s, 1])
                 + set_inv[s, r, 2] * (pts[v, 2] - set_b[s, 2]))
            lo = min(lo, x)
            hi = max(hi, x)
        box_lo[r] = max(box_lo[r], lo)
        box_hi[r] = min(box_hi[r], hi)


@jit
def _bucket_fill(piece_box, origin, inv_cell, dims, cell_start, fill, items):
    """Uniform bucket grid over piece boxes (Q, 6): with ``fill`` false, the number of
    pieces of each cell into ``cell_start[1:]``; with ``fill`` true (``cell_start`` the
    prefix sums), the pieces of cell ``c`` into ``items[cell_start[c]:cell_start[c+1]]``
    (ascending)."""
    n_c = dims[0] * dims[1] * dims[2]
    at = np.zeros(n_c, dtype=np.int64)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for q in range(piece_box.shape[0]):
        for r in range(3):
            lo[r] = _cell_index(piece_box[q, r], origin[r], inv_cell[r], dims[r])
            hi[r] = _cell_index(piece_box[q, 3 + r], origin[r], inv_cell[r], dims[r])
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    c = (i * dims[1] + j) * dims[2] + k
                    if fill:
                        items[cell_start[c] + at[c]] = q
                        at[c] += 1
                    else:
                        cell_start[c + 1] += 1


@jit
def _cell_index(x, origin, inv_cell, n):
    """Bucket of coordinate ``x`` along one axis, clamped to ``[0, n)`` (monotone)."""
    t = (x - origin) * inv_cell
    if not (t >= 0.0):
        return 0
    if t >= n - 1:
        return n - 1
    return int(t)


@jit
def _select_pieces(set_box, set_state, own_lo, own_hi, piece_box, piece_face, origin,
                   inv_cell, dims, cell_start, items, stamp, fill, start, out):
    """Pieces to clip per set: those whose box overlaps the set's box (state 1; all
    pieces for state 0, none for state 2), less the pieces of faces ``own_lo[s]`` and
    ``own_hi[s]``. With ``fill`` false, their number into ``out[s]``; with ``fill``
    true, the pieces (ascending) into ``out[start[s]:start[s + 1]]``. ``stamp`` (Q,)
    int64, negative on entry, marks the pieces already seen by set ``s`` (a piece
    lies in several buckets)."""
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    n_q = piece_box.shape[0]
    for s in range(set_box.shape[0]):
        m = 0
        at = start[s] if fill else 0
        if set_state[s] == 0:
            for q in range(n_q):
                f = piece_face[q]
                if f != own_lo[s] and f != own_hi[s]:
                    if fill:
                        out[at + m] = q
                    m += 1
        elif set_state[s] == 1:
            for r in range(3):
                lo[r] = _cell_index(set_box[s, r], origin[r], inv_cell[r], dims[r])
                hi[r] = _cell_index(set_box[s, 3 + r], origin[r], inv_cell[r], dims[r])
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    for k in range(lo[2], hi[2] + 1):
                        c = (i * dims[1] + j) * dims[2] + k
                        for e in range(cell_start[c], cell_start[c + 1]):
                            q = items[e]
                            if stamp[q] == s:
                                continue
                            stamp[q] = s
                            f = piece_face[q]
                            if f == own_lo[s] or f == own_hi[s]:
                                continue
                            if (piece_box[q, 0] <= set_box[s, 3]
                                    and set_box[s, 0] <= piece_box[q, 3]
                                    and piece_box[q, 1] <= set_box[s, 4]
                                    and set_box[s, 1] <= piece_box[q, 4]
                                    and piece_box[q, 2] <= set_box[s, 5]
                                    and set_box[s, 2] <= piece_box[q, 5]):
                                if fill:
                                    out[at + m] = q
                                m += 1
            if fill and m > 1:
                out[at:at + m] = np.sort(out[at:at + m])
        if not fill:
            out[s] = m


@jit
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
        touched = _boundary_cells(xy, ring_start, cand_ring[c], cand_ring[c + 1], x0, y0, h,
                                  i0, i1, j0, j1)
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
                        ar, mx, my = ring_box_moments(xy, ring_start[r], ring_start[r + 1],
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
                elif _inside_rings(xy, ring_start, cand_ring[c], cand_ring[c + 1],
                                   bx0 + 0.5 * h, by0 + 0.5 * h):
                    # untouched by the boundary: all in (or all out, as preset)
                    out_frac[k] = 1.0
                    out_cx[k] = bx0 + 0.5 * h
                    out_cy[k] = by0 + 0.5 * h
                    out_full[k] = True
                k += 1


@jit
def _boundary_cells(xy, ring_start, r0, r1, x0, y0, h, i0, i1, j0, j1):
    """(rows, columns) of the box ``i0..i1`` x ``j0..j1``: the cells the boundary of rings
    ``r0:r1`` passes through (the supercover of every boundary segment: per column slab,
    the rows its y-range spans, widened by 1e-9 of a cell)."""
    touched = np.zeros((j1 - j0 + 1, i1 - i0 + 1), dtype=np.bool_)
    eps = 1e-9 * h
    for r in range(r0, r1):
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
    return touched


@jit
def _inside_rings(xy, ring_start, r0, r1, px, py):
    """Whether ``(px, py)`` is inside rings ``r0:r1`` (crossing number: outer rings and
    holes alike)."""
    inside = False
    for r in range(r0, r1):
        a = ring_start[r]
        b = ring_start[r + 1]
        for v in range(a, b):
            w = v + 1 if v + 1 < b else a
            if (xy[v, 1] > py) != (xy[w, 1] > py):
                xc = xy[v, 0] + (py - xy[v, 1]) * (xy[w, 0] - xy[v, 0]) / \
                    (xy[w, 1] - xy[v, 1])
                if xc > px:
                    inside = not inside
    return inside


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
    """Run :func:`_clip_project`: the vertices (M, 2) of the projected polygons left (those
    of the jobs with ``count >= 3``, one after the other in job order) and the vertex
    count per job."""
    cnt = np.zeros(len(job_piece), dtype=np.int64)
    if not len(job_piece):
        return np.zeros((0, 2)), cnt
    bound = int(np.sum(pieces.count[job_piece] + nplanes[job_set]))
    out = np.empty((bound, 2))          # an upper bound; only the rows written are touched
    n = use(_clip_project)(pieces.verts, pieces.count, pieces.sphere,
                           job_piece.astype(np.int64), job_set.astype(np.int64),
                           np.ascontiguousarray(set_a), np.ascontiguousarray(set_b),
                           np.ascontiguousarray(planes),
                           nplanes.astype(np.int64), np.ascontiguousarray(apex), float(height),
                           out, cnt)
    return out[:n].copy(), cnt


def _ragged_polygons(xy: FloatArray, start: IntArray, count: IntArray, ids: IntArray):
    """shapely polygons of the rings ``xy[start[i]:start[i] + count[i]]`` for ``i`` in ids."""
    import shapely

    if not len(ids):
        return np.empty(0, dtype=object)
    n = count[ids]
    first = np.repeat(start[ids] - np.concatenate([[0], np.cumsum(n)[:-1]]), n)
    rows = first + np.arange(int(n.sum()))
    rings = shapely.linearrings(xy[rows], indices=np.repeat(np.arange(len(ids)), n))
    return shapely.polygons(rings)


def _ring_area_box(xy: FloatArray, start: IntArray, count: IntArray
                   ) -> tuple[FloatArray, FloatArray]:
    """Areas (M,) and bounding boxes (M, 4) of the consecutive rings of ``xy``."""
    area = np.zeros(len(count))
    box = np.zeros((len(count), 4))
    if len(count):
        use(_area_box)(np.ascontiguousarray(xy), np.ascontiguousarray(start, np.int64),
                       np.ascontiguousarray(count, np.int64), area, box)
    return area, box


@jit
def _area_box(xy, start, count, area, box):
    """Kernel of :func:`_ring_area_box` (shoelace; min/max)."""
    for r in range(count.shape[0]):
        a = start[r]
        m = count[r]
        acc = 0.0
        x0 = xy[a, 0]
        y0 = xy[a, 1]
        x1 = x0
        y1 = y0
        for v in range(m):
            p = a + v
            q = a + (v + 1) % m
            acc += xy[p, 0] * xy[q, 1] - xy[q, 0] * xy[p, 1]
            x0 = min(x0, xy[p, 0])
            y0 = min(y0, xy[p, 1])
            x1 = max(x1, xy[p, 0])
            y1 = max(y1, xy[p, 1])
        area[r] = 0.5 * abs(acc)
        box[r, 0] = x0
        box[r, 1] = y0
        box[r, 2] = x1
        box[r, 3] = y1


def _polygons(xy: FloatArray, cnt: IntArray, tiny: float):
    """shapely polygons of the projected pieces (``xy``, ``cnt`` from :func:`_run_jobs`)
    with area > tiny; returns (geometries, job index of each)."""
    keep = np.flatnonzero(cnt >= 3)
    if not len(keep):
        return np.empty(0, dtype=object), keep
    n = cnt[keep]
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    area, _ = _ring_area_box(xy, start, n)
    ok = np.flatnonzero(area > tiny)
    return _ragged_polygons(xy, start, n, ok), keep[ok]


# ------------------------------------------------------------------ occluder culling
CULL = True
"""Default of ``lit_polygons(cull=...)``: clip only the pieces that can meet a beam."""
CULL_SLACK = 1e-9
"""Relative slack (to the scene size) by which the culling solids exceed the clipping
half-spaces: it covers the rounding of the clipping kernel (about 1e-15 of the scene)."""
CULL_PAD = 1e-6
"""Relative padding (to the scene size) of the culling boxes (rounding of the boxes)."""
CULL_LIMIT = 1e4
"""Culling solids larger than this (relative to the scene size) keep every piece."""


def _piece_boxes(pieces: Pieces) -> FloatArray:
    """(Q, 6) [m]: each piece's axis-aligned box (lo xyz, hi xyz)."""
    return np.ascontiguousarray(np.concatenate([pieces.verts.min(axis=1),
                                                pieces.verts.max(axis=1)], axis=1))


def _bucket_grid(piece_box: FloatArray) -> tuple:
    """Uniform grid of about one bucket per piece over the pieces' boxes: (origin (3,),
    inverse bucket size (3,) [1/m], dims (3,), cell_start (B + 1,), items)."""
    lo = piece_box[:, :3].min(axis=0)
    hi = piece_box[:, 3:].max(axis=0)
    ext = hi - lo
    ext = np.maximum(ext, 1e-3 * max(float(ext.max()), 1e-300))
    side = (np.prod(ext) / max(len(piece_box), 1)) ** (1.0 / 3.0)
    dims = np.clip(np.ceil(ext / side), 1, 1024).astype(np.int64)
    inv = dims / ext
    cell_start = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
    dummy = np.zeros(0, dtype=np.int64)
    use(_bucket_fill)(piece_box, lo, inv, dims, cell_start, False, dummy)
    np.cumsum(cell_start, out=cell_start)
    items = np.empty(cell_start[-1], dtype=np.int64)
    use(_bucket_fill)(piece_box, lo, inv, dims, cell_start, True, items)
    return lo, inv, dims, cell_start, items


def _occluder_jobs(pieces: Pieces, planes: FloatArray, nplanes: IntArray, set_a: FloatArray,
                   set_b: FloatArray, own_lo: IntArray, own_hi: IntArray, scale: float,
                   cull: bool, stats: dict | None):
    """Chunks ``(job_set, job_piece)`` (at most :data:`TRIPLES_PER_CHUNK` jobs unless one
    set has more) of the (set, piece) clipping jobs, sets ascending, each set's pieces
    ascending, less the pieces of faces ``own_lo[s]``, ``own_hi[s]`` (-1: none).

    With ``cull``, only the pieces whose box meets the set's culling box
    (:func:`_beam_boxes`), found in a bucket grid: a conservative test, so the clipped
    pieces that are dropped would all have come out empty (the culling solid contains
    the clipping region widened by :data:`CULL_SLACK`, and the boxes are padded by
    :data:`CULL_PAD`), and the shadows are those of the unculled run, in its order.
    """
    n_s = len(own_lo)
    n_q = len(pieces.face)
    per_face = np.append(np.diff(pieces.face_start), 0)          # [-1]: no face, 0
    unculled = n_q - per_face[own_lo] - np.where(own_hi != own_lo, per_face[own_hi], 0)
    cull = cull and n_q > 0
    if cull:
        piece_box = _piece_boxes(pieces)
        grid = _bucket_grid(piece_box)
        box = np.empty((n_s, 6))
        state = np.empty(n_s, dtype=np.int64)
        # the inverse rather than A^T: face normals are unit only to their rounding
        use(_beam_boxes)(np.ascontiguousarray(planes), nplanes.astype(np.int64),
                         np.ascontiguousarray(np.linalg.inv(set_a)),
                         np.ascontiguousarray(set_b),
                         CULL_SLACK * scale, CULL_PAD * scale, CULL_LIMIT * scale, box, state)
        own_lo = own_lo.astype(np.int64)
        own_hi = own_hi.astype(np.int64)
        counts = np.empty(n_s, dtype=np.int64)

        def select(s0, s1, fill, start, out):
            stamp = np.full(n_q, -1, dtype=np.int64)
            use(_select_pieces)(box[s0:s1], state[s0:s1], own_lo[s0:s1], own_hi[s0:s1],
                                piece_box, pieces.face, *grid, stamp, fill, start, out)

        select(0, n_s, False, counts, counts)
    else:
        counts = unculled
    if stats is not None:
        stats["occluder_jobs"] = stats.get("occluder_jobs", 0) + int(counts.sum())
        stats["occluder_jobs_unculled"] = (stats.get("occluder_jobs_unculled", 0)
                                           + int(unculled.sum()))
        if cull:
            stats["occluder_sets_unboxed"] = (stats.get("occluder_sets_unboxed", 0)
                                              + int(np.sum(state == 0)))
    ends = np.cumsum(counts)
    s0 = 0
    while s0 < n_s:
        done = ends[s0 - 1] if s0 else 0
        s1 = max(s0 + 1, int(np.searchsorted(ends, done + TRIPLES_PER_CHUNK, side="right")))
        job_set = np.repeat(np.arange(s0, s1), counts[s0:s1])
        if cull:
            start = np.concatenate([[0], np.cumsum(counts[s0:s1])]).astype(np.int64)
            job_piece = np.empty(int(start[-1]), dtype=np.int64)
            select(s0, s1, True, start, job_piece)
        else:
            job_piece = np.tile(np.arange(n_q), s1 - s0)
            every = np.repeat(np.arange(s0, s1), n_q)
            f = pieces.face[job_piece]
            keep = (f != own_lo[every]) & (f != own_hi[every])
            job_piece = job_piece[keep]
        if len(job_set):
            yield job_set, job_piece
        s0 = s1


# ------------------------------------------------------------------ lit polygons
def lit_polygons(pieces: Pieces, normal: FloatArray, offset: FloatArray, tx: FloatArray,
                 faces: IntArray, types: npt.NDArray[np.uint8], images: FloatArray | None,
                 height: float, rect: tuple[float, float, float, float], scale: float,
                 cull: bool | None = None, stats: dict | None = None
                 ) -> tuple[np.ndarray, npt.NDArray[np.bool_]]:
    """Lit regions (C,) of candidates on the plane ``z = height`` within ``rect``.

    Parameters
    ----------
    pieces, normal, offset
        The scene's convex pieces and face planes ``normal . x = offset`` [m].
    tx : (3,) [m]
        Source. ``faces``, ``types`` (C, j) with ``images`` (C, j + 1, 3) from
        :func:`raypath.simulator.paths.candidates.candidate_images` (``j = 0``: line of sight).
    rect : (x0, y0, x1, y1) [m]
        The map rectangle on the plane.
    scale : float [m]
        Scene size (tolerances).
    cull : bool, optional
        Clip only the pieces whose box meets the box of a segment's beam
        (:func:`_occluder_jobs`; lossless); default :data:`CULL`.
    stats : dict, optional
        Adds ``occluder_jobs`` (the (candidate, segment, piece) clipping jobs run),
        ``occluder_jobs_unculled`` (those without culling) and, with culling,
        ``occluder_sets_unboxed`` (the (candidate, segment) sets that kept every piece).

    Returns
    -------
    polygons : (C,) object
        shapely (Multi)Polygons [m] (empty geometry where the candidate reaches no point).
    degenerate : (C,) bool
        Candidates left to another method (polygon empty): their final image lies on
        the plane, or one of their polygon booleans failed every try of
        :mod:`raypath.simulator.coverage.booleans` (counted in ``stats``).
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
    clock = [time.perf_counter()]
    a, b = unfolding_maps(normal, offset, faces, types)
    nn, dd = _unfolded_planes(normal, offset, faces, a, b)
    window, failed = _windows(pieces, faces, apex, a, b, nn, dd, rect, height, margin, tiny,
                              scale, stats)
    alive = np.flatnonzero(~shapely.is_empty(window) & (shapely.area(window) > tiny))
    if not len(alive):
        result[live] = window
        degenerate[live[failed]] = True
        return result, degenerate
    clock.append(time.perf_counter())
    bounds = shapely.bounds(window[alive])
    shadows = _occluder_shadows(pieces, faces[alive], apex[alive], a[alive], b[alive],
                                nn[alive], dd[alive], bounds, height, margin, scale,
                                CULL if cull is None else cull, stats)
    clock.append(time.perf_counter())
    if shadows is not None:
        xy, count, owner = shadows
        window[alive], bad = _subtract_shadows(window[alive], xy, count, owner, bounds, tiny,
                                               scale, stats)
        failed[alive[bad]] = True
    # a ring with a non-finite vertex covers no cells that can be named: hand it over
    box = shapely.bounds(window)
    failed |= ~shapely.is_empty(window) & ~np.isfinite(box).all(axis=1)
    window[failed] = shapely.Polygon()
    result[live] = window
    degenerate[live[failed]] = True
    clock.append(time.perf_counter())
    if stats is not None:
        for name, t0, t1 in zip(("windows_s", "occluder_clipping_s", "shadow_subtraction_s"),
                                clock[:-1], clock[1:]):
            stats[name] = stats.get(name, 0.0) + t1 - t0
    return result, degenerate


def _windows(pieces: Pieces, faces: IntArray, apex: FloatArray, a: FloatArray, b: FloatArray,
             nn: FloatArray, dd: FloatArray, rect: tuple[float, float, float, float],
             height: float, margin: float, tiny: float, scale: float, stats: dict | None
             ) -> tuple[np.ndarray, npt.NDArray[np.bool_]]:
    """The window of each candidate (C,) on the plane: its faces unfolded into the last
    segment's frame, each clipped beyond the previous one's plane, projected from the
    final image ``apex`` (C, 3) and intersected (the map rectangle for line of sight);
    and the candidates whose polygon booleans failed (:mod:`booleans`; window empty)."""
    import shapely

    n_l, j = faces.shape
    window = np.full(n_l, shapely.box(*rect), dtype=object)
    if not j:
        return window, np.zeros(n_l, dtype=bool)
    full_rect = np.broadcast_to(np.asarray(rect, float), (n_l, 4))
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
    failed = np.zeros(n_l * j, dtype=bool)
    for s, f0, m in zip(uniq[~single], first[~single], counts[~single]):
        per_set[s] = booleans.union(geoms[f0:f0 + m], scale, stats)
        failed[s] = per_set[s] is None
    failed = failed.reshape(n_l, j).any(axis=1)
    per_set = per_set.reshape(n_l, j)
    dark = np.array([[g is None for g in row] for row in per_set], dtype=bool).any(axis=1)
    for k in range(j):
        ok = np.flatnonzero(~dark)
        window[ok], bad = booleans.overlay(shapely.intersection, window[ok], per_set[ok, k],
                                           scale, stats)
        failed[ok[bad]] = True
        dark[ok[bad]] = True
    window[dark] = shapely.Polygon()
    return window, failed


def _segment_sets(apex: FloatArray, a: FloatArray, b: FloatArray, nn: FloatArray,
                  dd: FloatArray, bounds: FloatArray, height: float, margin: float):
    """The clipping sets of every (candidate, segment): the cone from the final image
    through the window's bounding box, and the planes that bound the segment (between
    the faces before and after it), with the segment's unfolding map ``x -> A x + b``.
    Returns ``planes``, ``nplanes``, ``set_a``, ``set_b``, ``set_apex`` of
    ``C (j + 1)`` sets (set ``c (j + 1) + s`` for segment ``s`` of candidate ``c``)."""
    n_a, j = nn.shape[0], a.shape[1] - 1
    cone = _cone_planes(apex, bounds + np.array([-1, -1, 1, 1]) * margin, height, margin)
    n_s = n_a * (j + 1)
    planes = np.zeros((n_s, MAX_PLANES, 4))
    nplanes = np.full(n_s, 5, dtype=np.int64)
    set_a = np.empty((n_s, 3, 3))
    set_b = np.empty((n_s, 3))
    set_apex = np.repeat(apex, j + 1, axis=0)
    for s in range(j + 1):
        sets = np.arange(n_a) * (j + 1) + s
        planes[sets, :5] = cone
        set_a[sets] = a[:, s]
        set_b[sets] = b[:, s]
        extra = 5
        if s >= 1:
            planes[sets, extra] = _half_space(nn[:, s - 1], dd[:, s - 1], apex, True, margin)
            extra += 1
        if s < j:
            planes[sets, extra] = _half_space(nn[:, s], dd[:, s], apex, False, margin)
            extra += 1
        nplanes[sets] = extra
    return planes, nplanes, set_a, set_b, set_apex


def _occluder_shadows(pieces: Pieces, faces: IntArray, apex: FloatArray, a: FloatArray,
                      b: FloatArray, nn: FloatArray, dd: FloatArray, bounds: FloatArray,
                      height: float, margin: float, scale: float, cull: bool,
                      stats: dict | None):
    """Shadows on the plane of every scene piece mirrored into each segment's frame and
    clipped to the segment's set (:func:`_segment_sets`; culled by :func:`_occluder_jobs`):
    their vertices ``xy`` (M, 2) one polygon after the other, vertex counts and the
    candidate each belongs to (None when no clipping job ran)."""
    n_a, j = faces.shape
    planes, nplanes, set_a, set_b, set_apex = _segment_sets(apex, a, b, nn, dd, bounds,
                                                            height, margin)
    f_pad = np.concatenate([np.full((n_a, 1), -1), faces, np.full((n_a, 1), -1)], axis=1)
    own_lo = np.ascontiguousarray(f_pad[:, :-1]).reshape(-1)      # set c (j + 1) + s: f_s
    own_hi = np.ascontiguousarray(f_pad[:, 1:]).reshape(-1)       # and f_{s+1}
    found = []
    for job_set, job_piece in _occluder_jobs(pieces, planes, nplanes, set_a, set_b, own_lo,
                                             own_hi, scale, cull, stats):
        xy, cnt = _run_jobs(pieces, job_piece, job_set, set_a, set_b, planes, nplanes,
                            set_apex, height)
        found.append((xy, cnt[cnt >= 3], job_set[cnt >= 3] // (j + 1)))
    if not found:
        return None
    return (np.concatenate([f[0] for f in found]), np.concatenate([f[1] for f in found]),
            np.concatenate([f[2] for f in found]))


SEQUENTIAL_ROUNDS = 1024
"""Shadows subtracted one at a time (largest first) before the rest are merged."""


def _subtract_shadows(lit: np.ndarray, xy: FloatArray, count: IntArray, owner: IntArray,
                      bounds: FloatArray, tiny: float, scale: float, stats: dict | None
                      ) -> tuple[np.ndarray, npt.NDArray[np.bool_]]:
    """``lit[c]`` minus the shadows of candidate ``owner``: convex polygons of ``count``
    vertices each, one after the other in ``xy``; ``bounds`` (C, 4) of ``lit``.

    The shadows of each candidate are taken largest first and subtracted one at a time
    for :data:`SEQUENTIAL_ROUNDS` rounds (vectorised over the candidates; a beam
    blocked by a building is usually emptied by its largest shadows and stops there),
    then the rest that still overlap the lit part's bounding box are merged and
    subtracted at once. Returns the lit parts and the candidates whose booleans failed
    (:mod:`booleans`; lit part empty)."""
    import shapely

    start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
    area, box = _ring_area_box(xy, start, count)
    b = bounds[owner]
    ok = (area > tiny) & (box[:, 0] <= b[:, 2]) & (box[:, 2] >= b[:, 0]) & \
        (box[:, 1] <= b[:, 3]) & (box[:, 3] >= b[:, 1])
    idx = np.flatnonzero(ok)
    idx = idx[np.lexsort((-area[idx], owner[idx]))]
    own = owner[idx]
    bounds_of = np.searchsorted(own, np.arange(len(lit) + 1))
    ptr = bounds_of[:-1].copy()
    end = bounds_of[1:]
    lit = lit.copy()
    failed = np.zeros(len(lit), dtype=bool)
    if stats is not None:
        stats["shadows"] = stats.get("shadows", 0) + len(idx)
    for _ in range(SEQUENTIAL_ROUNDS):
        act = np.flatnonzero(ptr < end)
        if not len(act):
            break
        act = act[~shapely.is_empty(lit[act])]
        if not len(act):
            break
        sh = idx[ptr[act]]
        lb = shapely.bounds(lit[act])
        ov = (box[sh, 0] <= lb[:, 2]) & (box[sh, 2] >= lb[:, 0]) & \
             (box[sh, 1] <= lb[:, 3]) & (box[sh, 3] >= lb[:, 1])
        if ov.any():
            hit = act[ov]
            lit[hit], bad = booleans.overlay(shapely.difference, lit[hit],
                                             _ragged_polygons(xy, start, count, sh[ov]),
                                             scale, stats)
            failed[hit[bad]] = True
            ptr[hit[bad]] = end[hit[bad]]
        ptr[act] += 1
    rest = np.flatnonzero(ptr < end)
    rest = rest[~shapely.is_empty(lit[rest])]
    for c in rest:
        sh = idx[ptr[c]:end[c]]
        lb = shapely.bounds(lit[c])
        sh = sh[(box[sh, 0] <= lb[2]) & (box[sh, 2] >= lb[0]) & (box[sh, 1] <= lb[3])
                & (box[sh, 3] >= lb[1])]
        if not len(sh):
            continue
        merged = booleans.union(_ragged_polygons(xy, start, count, sh), scale, stats)
        if merged is None:
            failed[c] = True
            continue
        out, bad = booleans.overlay(shapely.difference, lit[c:c + 1],
                                    np.array([merged], dtype=object), scale, stats)
        lit[c] = out[0]
        failed[c] |= bad[0]
    lit[failed] = shapely.Polygon()
    return lit, failed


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
        # only polygons cover area: intersections can leave lines and points behind
        # (a GeometryCollection), and an empty part has no ring
        area_parts = (shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)
        parts, part_of = parts[area_parts], part_of[area_parts]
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


# ------------------------------------------------------------------ faces seen from a point
SEEN_GAP = 1e-9
"""Relative (to the scene size) distance by which :func:`faces_seen_from_point` grows
each shadow: a face seen only through gaps narrower than twice this counts as unseen
(the rounding slivers along the edges that a face shares with its occluders close),
and a lit part left is at least this far from every shadow, so its witness segment
is robust."""
WITNESS_DEPTH = 1e-6
"""Relative (to the scene size) depth inside a lit part of the witness point that
:func:`faces_seen_from_point` returns (100x the ray caster's end offset)."""
MITRE_LIMIT = 10.0
"""Longest corner offset of a grown shadow, in units of the growth."""


@jit
def _edge_normal(xy, a, m, v, direction, orient):
    """Outward unit normal of the first edge of non-zero length of ring
    ``xy[a:a + m]`` (orientation sign ``orient``) that ends at vertex ``v``
    (``direction = -1``, scanning back) or starts there (``+1``, scanning on)."""
    for k in range(m - 1):
        if direction < 0:
            i0 = a + (v - 1 - k + 2 * m) % m
            i1 = a + (v - k + 2 * m) % m
        else:
            i0 = a + (v + k) % m
            i1 = a + (v + k + 1) % m
        ex = xy[i1, 0] - xy[i0, 0]
        ey = xy[i1, 1] - xy[i0, 1]
        ln = np.sqrt(ex * ex + ey * ey)
        if ln > 0.0:
            return orient * ey / ln, -orient * ex / ln
    return 0.0, 0.0


@jit
def _grow_convex(xy, start, count, delta, out):
    """Each convex ring ``xy[start[r]:start[r] + count[r]]`` with its edges moved out by
    ``delta`` (mitred corners, at most :data:`MITRE_LIMIT` ``delta`` out; zero-length
    edges take their neighbour's normal), written to the same rows of ``out``."""
    for r in range(count.shape[0]):
        a = start[r]
        m = count[r]
        acc = 0.0
        for v in range(m):
            p = a + v
            q = a + (v + 1) % m
            acc += xy[p, 0] * xy[q, 1] - xy[q, 0] * xy[p, 1]
        orient = 1.0 if acc >= 0 else -1.0
        for v in range(m):
            p = a + v
            # outward normals of the edges before and after vertex v (skipping zero edges)
            nx0, ny0 = _edge_normal(xy, a, m, v, -1, orient)
            nx1, ny1 = _edge_normal(xy, a, m, v, 1, orient)
            c = 1.0 + nx0 * nx1 + ny0 * ny1
            bx = nx0 + nx1
            by = ny0 + ny1
            f = 1.0 / c if c > 0.0 else 0.0
            lb = np.sqrt(bx * bx + by * by) * f
            if lb > MITRE_LIMIT or c <= 0.0:
                norm = np.sqrt(bx * bx + by * by)
                f = MITRE_LIMIT / norm if norm > 0.0 else 0.0
            out[p, 0] = xy[p, 0] + delta * bx * f
            out[p, 1] = xy[p, 1] + delta * by * f


def faces_seen_from_point(pieces: Pieces, normal: FloatArray, offset: FloatArray,
                          point: FloatArray, faces: IntArray, scale: float,
                          stats: dict | None = None) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """The lit part of each face (C,) seen from ``point`` (3,) [m]: the face minus the
    shadows that every other scene piece strictly between the point and the face's
    plane casts on it (central projection from the point, in the face's own frame).

    The same computation as :func:`lit_polygons` for the line of sight, with the
    receiver plane turned into each face's plane: the frame ``x -> Q x + b`` puts the
    face at ``z = 0`` with the point above it, the window is the face itself, and the
    occluders are culled, clipped to the cone from the point through the face's box,
    projected and subtracted with the same kernels and booleans. Faces must not
    contain the point in their plane.

    Returns
    -------
    witness : (C, 3) [m]
        A point of each face's lit part at least :data:`WITNESS_DEPTH` inside it (NaN
        where the face has no lit part, counting gaps narrower than :data:`SEEN_GAP`
        as shut).
    undecided : (C,) bool
        Faces whose lit part is thinner than :data:`WITNESS_DEPTH` or whose booleans
        failed every try (witness NaN): for an exact test to decide.
    """
    import shapely

    p = np.asarray(point, dtype=np.float64).reshape(3)
    faces = np.asarray(faces, dtype=np.int64)
    n_c = len(faces)
    witness = np.full((n_c, 3), np.nan)
    if not n_c:
        return witness, np.zeros(0, dtype=bool)
    margin = MARGIN * scale
    tiny = (1e-12 * scale) ** 2
    d = normal[faces] @ p - offset[faces]
    side = np.where(d >= 0, 1.0, -1.0)
    w = normal[faces] * side[:, None]                       # the frame's z: towards the point
    helper = np.where(np.abs(w[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]),
                      np.array([[0.0, 1.0, 0.0]]))
    u = np.cross(w, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(w, u)
    q = np.stack([u, v, w], axis=1)                         # rows: the frame's axes
    b = np.zeros((n_c, 3))
    b[:, 2] = -side * offset[faces]
    apex = np.einsum("cij,j->ci", q, p) + b
    # the window: the face's own pieces in its frame (they lie at z = 0)
    per_face = pieces.face_start[faces + 1] - pieces.face_start[faces]
    owner = np.repeat(np.arange(n_c), per_face)
    piece = (np.repeat(pieces.face_start[faces], per_face) + np.arange(len(owner))
             - np.repeat(np.cumsum(per_face) - per_face, per_face))
    local = np.einsum("nij,nvj->nvi", q[owner], pieces.verts[piece]) + b[owner][:, None]
    m = pieces.count[piece]
    mask = np.arange(local.shape[1])[None] < m[:, None]
    xy = local[..., :2][mask]
    start = np.concatenate([[0], np.cumsum(m)[:-1]]).astype(np.int64)
    geoms = _ragged_polygons(xy, start, m, np.arange(len(m)))
    failed = np.zeros(n_c, dtype=bool)
    first = np.searchsorted(owner, np.arange(n_c))
    window = geoms[first].copy()                        # faces of one piece (most)
    for c in np.flatnonzero(per_face > 1):
        window[c] = booleans.union(geoms[first[c]:first[c] + per_face[c]], scale, stats)
        if window[c] is None:
            failed[c] = True
            window[c] = shapely.Polygon()
    window = booleans.polygonal(shapely.make_valid(window))
    bounds = shapely.bounds(window)
    alive = np.flatnonzero(~failed & ~shapely.is_empty(window) & (shapely.area(window) > tiny))
    if not len(alive):
        return witness, failed
    q_a, b_a, w_a, apex_a = q[alive], b[alive], w[alive], apex[alive]
    box = bounds[alive] + np.array([-1, -1, 1, 1]) * margin
    planes = np.zeros((len(alive), MAX_PLANES, 4))
    planes[:, :5] = _cone_planes(apex_a, box, 0.0, margin)
    # occluders from the face's plane up, with no margin: a wall standing on the face
    # shadows it from its foot (a margin would leave a lit strip along the foot); the
    # pieces flush with the face are dropped from the jobs instead
    planes[:, 4, 3] = 0.0
    nplanes = np.full(len(alive), 5, dtype=np.int64)
    own = faces[alive]
    found = []
    flush_tol = PLANE_TOLERANCE * scale
    for job_set, job_piece in _occluder_jobs(pieces, planes, nplanes, q_a, b_a, own,
                                             own, scale, CULL, stats):
        # a piece flush with the face (in its plane, e.g. the other side of a wall of zero
        # thickness) is not an occluder of it
        par = np.abs(np.einsum("ij,ij->i", normal[pieces.face[job_piece]],
                               w_a[job_set])) > 1.0 - 1e-9
        if par.any():
            k = np.flatnonzero(par)
            z = (np.einsum("kvj,kj->kv", pieces.verts[job_piece[k]], w_a[job_set[k]])
                 + b_a[job_set[k], 2][:, None])
            drop = k[np.abs(z).max(axis=1) <= flush_tol]
            if len(drop):
                keep = np.ones(len(job_piece), dtype=bool)
                keep[drop] = False
                job_set, job_piece = job_set[keep], job_piece[keep]
        sxy, cnt = _run_jobs(pieces, job_piece, job_set, q_a, b_a, planes, nplanes, apex_a,
                             0.0)
        found.append((sxy, cnt[cnt >= 3], job_set[cnt >= 3]))
    lit = window[alive]
    if found:
        count = np.concatenate([f[1] for f in found])
        shadow_of = np.concatenate([f[2] for f in found])
        sxy = np.concatenate([f[0] for f in found])
        grown = np.empty_like(sxy)
        use(_grow_convex)(np.ascontiguousarray(sxy),
                          np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64),
                          count.astype(np.int64), SEEN_GAP * scale, grown)
        sxy = grown
        lit, bad = _subtract_shadows(lit, sxy, count, shadow_of, bounds[alive], tiny, scale,
                                     stats)
        failed[alive[bad]] = True
    seen = np.flatnonzero(~shapely.is_empty(lit) & (shapely.area(lit) > tiny))
    if len(seen):
        # a point deep inside each lit part (WITNESS_DEPTH from its boundary), so that its
        # segment from the point can be confirmed by a ray cast; thinner lit parts are
        # left undecided
        core = booleans.polygonal(shapely.buffer(lit[seen], -WITNESS_DEPTH * scale,
                                                 quad_segs=2))
        thick = ~shapely.is_empty(core)
        failed[alive[seen[~thick]]] = True
        seen, core = seen[thick], core[thick]
        at = shapely.get_coordinates(shapely.point_on_surface(core))
        c = alive[seen]
        local_pt = np.c_[at, np.zeros(len(c))] - b[c]
        witness[c] = np.einsum("cji,cj->ci", q[c], local_pt)
    return witness, failed
