"""The image method over many receivers: beam screen, back-tracking, validation, occlusion.

For one group of equal-length candidate sequences (faces and interaction types,
:mod:`raypath.simulator.paths.candidates`) and all receivers at once:

1. a screen keeps the (candidate, receiver) pairs whose receiver lies in the cones
   from the final image through every unfolded face (:func:`_unfolded_beam`),
   tested on tiles of receivers (bounding spheres, :mod:`raypath.simulator.tiling`)
   by matrix products, then on the receivers of the tiles that remain;
2. back-tracking from each receiver towards the images, compiled
   (:mod:`raypath.simulator.paths.image_kernels`) or in numpy
   (:func:`_backtrack_numpy`, the reference), with the side and inside-face tests;
3. occlusion of every segment by batched Embree queries, the pairs still free
   compacted after each, and a chord test at each interaction point
   (:func:`_free_corners`).

:func:`assemble` joins the groups into one :class:`PathGeometry`, sorted by
receiver and unfolded length.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.simulator.interactions import InteractionType
from raypath.simulator.paths import image_kernels
from raypath.simulator.paths.candidates import (CandidateGroup, FaceGeometry, candidate_images,
                                                plane_crossing)
from raypath.simulator.paths.geometry import PathGeometry, path_lengths
from raypath.simulator.tiling import ReceiverTiles, receiver_tiles, tile_pairs
from raypath.visibility import compiled

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

BEAM_CHUNK = 1 << 21
"""(candidate, receiver tile) pairs tested per batch by the beam screen; bounds memory."""
PAIR_LIMIT = 1 << 22
"""Candidates per batch are also limited to PAIR_LIMIT / receivers (bounds expanded pairs)."""
IMAGE_CHUNK = 1 << 20
"""Candidates whose image sources are held at once ((C, j + 1, 3) floats: a group of
16 million depth-8 candidates would take 3.5 GB)."""
CANDIDATE_CHUNK = 1 << 17
"""And to this many (the screen's per-candidate arrays grow with the depth: with a few
receivers, PAIR_LIMIT alone let a batch of depth-8 candidates take gigabytes)."""
BEAM_SLACK = 1e-7
"""Slack of the beam filter (fraction of the scene size): it only removes clear misses."""
SIDE_TOLERANCE = 1e-9
"""A path point must be farther than this (times the scene size) from a face's plane."""


def solve_group(geometry: FaceGeometry, caster, tx: FloatArray, rx: FloatArray,
                 group: CandidateGroup, stats: dict, tiles: ReceiverTiles | None = None):
    """Image method for one group of equal-length candidates over all receivers (the
    image sources made :data:`IMAGE_CHUNK` candidates at a time)."""
    faces, types = group.faces, group.types
    j = faces.shape[1]
    found = []
    for c0 in range(0, len(faces), IMAGE_CHUNK):
        sub = slice(c0, c0 + IMAGE_CHUNK)
        c, r, p = solve_candidates(geometry, caster, tx, rx, faces[sub], types[sub],
                                   candidate_images(geometry, tx, faces[sub], types[sub]),
                                   stats, tiles)
        found.append((c + c0, r, p))
    cidx, ridx, pts = (np.concatenate([f[k] for f in found]) for k in range(3)) if found \
        else (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, j, 3)))
    if not len(cidx):
        return (np.zeros(0, np.int64), np.zeros((0, j), np.int64), np.zeros((0, j), np.uint8),
                np.zeros((0, j, 3)))
    return (ridx, faces[cidx], types[cidx], pts)


def solve_candidates(geometry: FaceGeometry, caster, tx: FloatArray, rx: FloatArray,
                     faces: IntArray, types: npt.NDArray[np.uint8], images: FloatArray,
                     stats: dict, tiles: ReceiverTiles | None = None
                     ) -> tuple[IntArray, IntArray, FloatArray]:
    """Every valid (candidate, receiver) path of one group: beam screen, then :func:`solve_pairs`.

    Parameters
    ----------
    faces, types : (C, j) int64, uint8
        The group's candidates; ``images`` (C, j + 1, 3) from :func:`candidate_images`.
    tiles : optional
        :func:`receiver_tiles` of ``rx`` (computed here when not given).

    Returns
    -------
    cidx, ridx : (P,) int64
        Candidate and receiver of each path.
    points : (P, j, 3) float64
        Interaction points [m].
    """
    n_c, j = faces.shape
    n_rx = len(rx)
    tiles = receiver_tiles(rx) if tiles is None else tiles
    per_chunk = int(max(1, min(BEAM_CHUNK // len(tiles.counts), PAIR_LIMIT // max(n_rx, 1),
                               CANDIDATE_CHUNK)))
    found = []
    for c0 in range(0, n_c, per_chunk):
        c1 = min(n_c, c0 + per_chunk)
        cidx, ridx = _unfolded_beam(geometry, faces[c0:c1], types[c0:c1], images[c0:c1, j], rx,
                                    tiles)
        found.append(solve_pairs(geometry, caster, tx, rx, faces, types, images, cidx + c0, ridx,
                                 stats))
    if not found:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, j, 3))
    return (np.concatenate([f[0] for f in found]), np.concatenate([f[1] for f in found]),
            np.concatenate([f[2] for f in found]))


def solve_pairs(geometry: FaceGeometry, caster, tx: FloatArray, rx: FloatArray, faces: IntArray,
                types: npt.NDArray[np.uint8], images: FloatArray, cidx: IntArray, ridx: IntArray,
                stats: dict) -> tuple[IntArray, IntArray, FloatArray]:
    """Exact back-tracking, validation and occlusion of given (candidate, receiver) pairs.

    ``cidx``/``ridx`` (P,) index ``faces``/``images`` and ``rx``; returns the pairs that
    are valid paths and their interaction points (P', j, 3) [m] (see :func:`solve_candidates`).
    The segments are tested for occlusion one position at a time, the pairs still
    free compacted after each (most candidates that pass the geometric tests are
    blocked by some building, so most pairs stop after one or two queries).
    """
    j = faces.shape[1]
    tol = SIDE_TOLERANCE * geometry.scale
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, j, 3)))
    if compiled.ENABLED:
        ok, pts = image_kernels.backtrack(geometry, tx, rx, faces, types, images, cidx, ridx, tol)
        keep = np.flatnonzero(ok)
        cidx, ridx = cidx[keep], ridx[keep]
        poly = np.concatenate([np.broadcast_to(tx, (len(cidx), 1, 3)), pts[keep],
                               rx[ridx][:, None, :]], axis=1)
    else:
        cidx, ridx, poly = _backtrack_numpy(geometry, tx, rx, faces, types, images, cidx, ridx,
                                            tol)
    if not len(cidx):
        return empty
    stats["pairs_validated"] = stats.get("pairs_validated", 0) + len(cidx)
    # Occlusion, one segment position at a time (the first segment last: candidate
    # generators already drop first faces the transmitter cannot see).
    f_pad = np.concatenate([np.full((len(cidx), 1), -1), faces[cidx], np.full((len(cidx), 1), -1)],
                           axis=1)
    alive = np.arange(len(cidx))
    for s in list(range(1, j + 1)) + [0]:
        blocked = caster.occluded(poly[alive, s], poly[alive, s + 1], f_pad[alive, s],
                                  f_pad[alive, s + 1])
        stats["segments_cast"] = stats.get("segments_cast", 0) + len(alive)
        alive = alive[~blocked]
        if not len(alive):
            return empty
    alive = alive[_free_corners(caster, poly[alive], f_pad[alive], geometry.scale)]
    return cidx[alive], ridx[alive], poly[alive, 1:-1]


CORNER_CHORD = 1e-6
"""Half-length of the chord across each interaction point, relative to the scene size
(see :func:`_free_corners`)."""


def _free_corners(caster, poly: FloatArray, f_pad: IntArray, scale: float
                  ) -> npt.NDArray[np.bool_]:
    """Whether each path (polylines (P, j + 2, 3)) keeps clear of other faces at its
    interaction points: the chord between the points a little before and after each
    vertex must meet no face but the vertex's own. The segment tests leave out hits at
    their ends, so without this a path could slip through the line where its face
    meets another (a ground reflection exactly on a wall's foot enters the building)."""
    ok = np.ones(len(poly), dtype=bool)
    for s in range(1, poly.shape[1] - 1):
        rows = np.flatnonzero(ok)
        if not len(rows):
            break
        p = poly[rows, s]
        u = poly[rows, s - 1] - p
        w = poly[rows, s + 1] - p
        lu = np.linalg.norm(u, axis=1)
        lw = np.linalg.norm(w, axis=1)
        half = np.minimum(CORNER_CHORD * scale, 0.25 * np.minimum(lu, lw))
        a = p + (half / lu)[:, None] * u
        b = p + (half / lw)[:, None] * w
        ok[rows] = ~caster.occluded(a, b, f_pad[rows, s], f_pad[rows, s])
    return ok


def _backtrack_numpy(geometry: FaceGeometry, tx, rx, faces, types, images, cidx, ridx, tol):
    """Numpy back-tracking and validation (the reference of :mod:`raypath.simulator.paths.image_kernels`):
    the pairs kept and their polylines (P, j + 2, 3) [m], transmitter to receiver."""
    j = faces.shape[1]
    p = rx[ridx]
    pts = np.empty((len(cidx), j, 3))
    for i in range(j - 1, -1, -1):
        x, ok = plane_crossing(geometry, faces[cidx, i], p, images[cidx, i + 1])
        keep = np.flatnonzero(ok)
        cidx, ridx, p, pts = cidx[keep], ridx[keep], x[keep], pts[keep]
        pts[:, i] = p
        if not len(keep):
            return cidx[:0], ridx[:0], np.zeros((0, j + 2, 3))
    # Sides: previous and next path points relative to each face's plane.
    poly = np.concatenate([np.broadcast_to(tx, (len(cidx), 1, 3)), pts,
                           rx[ridx][:, None, :]], axis=1)
    ok = np.ones(len(cidx), dtype=bool)
    for i in range(j):
        f = faces[cidx, i]
        n, d = geometry.normal[f], geometry.offset[f]
        sp = np.einsum("ij,ij->i", poly[:, i], n) - d
        sn = np.einsum("ij,ij->i", poly[:, i + 2], n) - d
        same = (types[cidx, i] == InteractionType.REFLECTION)
        ok &= (np.abs(sp) > tol) & (np.abs(sn) > tol)
        ok &= np.where(same, sp * sn > 0, sp * sn < 0)
    seg_len = np.linalg.norm(np.diff(poly, axis=1), axis=2)
    ok &= np.all(seg_len > tol, axis=1)
    keep = np.flatnonzero(ok)
    cidx, ridx, poly = cidx[keep], ridx[keep], poly[keep]
    return cidx, ridx, poly


def _unfolded_beam(geometry: FaceGeometry, faces: IntArray, types: npt.NDArray[np.uint8],
                   image: FloatArray, rx: FloatArray, tiles: ReceiverTiles) -> tuple[IntArray, IntArray]:
    """(candidate, receiver) pairs whose receiver lies in every unfolded face's cone.

    Unfolding a candidate across its reflecting faces turns its path into the
    straight segment from the final image (C, 3) to the receiver, which must cross
    every face mirrored across the reflecting faces after it (transmissions do not
    mirror). So the receiver must lie inside the cone from the final image through
    each mirrored face's convex hull, and on the far side of the last face's
    plane. The planes are first tested against the bounding spheres of receiver
    tiles with (C x 3) @ (3 x T) products, then against the receivers of the
    tiles that remain; the exact tests (intersection points inside the faces'
    triangles, sides, occlusion) follow on the pairs kept. Conservative: a pair is
    dropped only when outside by more than ``BEAM_SLACK * scale``.
    """
    slack = BEAM_SLACK * geometry.scale
    n_c, j = faces.shape
    last = faces[:, -1]
    n, d = geometry.normal[last], geometry.offset[last]
    s_img = np.sign(np.einsum("ij,ij->i", n, image) - d)                # (C,)
    hulls = geometry.hull[faces]                                        # (C, j, m, 3)
    for l in range(1, j):
        refl = types[:, l] == InteractionType.REFLECTION
        if not refl.any():
            continue
        nl, dl = geometry.normal[faces[:, l]], geometry.offset[faces[:, l]]
        h = hulls[:, :l]
        dist = np.einsum("cimk,ck->cim", h, nl) - dl[:, None, None]
        mirrored = h - 2.0 * dist[..., None] * nl[:, None, None, :]
        hulls[:, :l] = np.where(refl[:, None, None, None], mirrored, h)
    planes = [cone_planes(hulls[:, i], image) for i in range(j - 1, -1, -1)]
    # Tile level: a tile is out when its whole bounding sphere fails one test.
    c, r = tiles.centre, tiles.radius[None, :]
    keep = s_img[:, None] * (n @ c.T - d[:, None]) < r + slack          # (C, T)
    for m, offset in planes:
        for e in range(m.shape[1]):
            keep &= (m[:, e] @ c.T) + r >= offset[:, e, None] - slack
    cidx, ridx = tile_pairs(*np.nonzero(keep), tiles)
    # Receiver level, on the pairs of the remaining tiles.
    p = rx[ridx]
    ok = s_img[cidx] * (np.einsum("ij,ij->i", n[cidx], p) - d[cidx]) < 0
    cidx, ridx, p = cidx[ok], ridx[ok], p[ok]
    for m, offset in planes:
        ok = np.ones(len(cidx), dtype=bool)
        for e in range(m.shape[1]):
            ok &= np.einsum("ij,ij->i", m[cidx, e], p) >= offset[cidx, e] - slack
        cidx, ridx, p = cidx[ok], ridx[ok], p[ok]
    return cidx, ridx


def cone_planes(hull: FloatArray, apex: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit inward normals (C, m, 3) and offsets (C, m) of the cone from ``apex`` through ``hull``.

    A point x is in the cone when ``normal . x >= offset`` for every side; a
    degenerate side (repeated padding vertex) has a zero normal and never excludes.
    """
    e0 = hull - apex[:, None, :]
    e1 = np.roll(hull, -1, axis=1) - apex[:, None, :]
    m = np.cross(e0, e1)
    centre = hull.mean(axis=1) - apex
    m *= np.sign(np.einsum("cmi,ci->cm", m, centre))[..., None]
    norm = np.linalg.norm(m, axis=-1)
    m = np.where(norm[..., None] > 0, m / np.where(norm > 0, norm, 1.0)[..., None], 0.0)
    return m, np.einsum("cmi,ci->cm", m, apex)


def assemble(tx, rx, parts, max_depth, stats) -> PathGeometry:
    width = max([p[1].shape[1] for p in parts], default=0)
    width = max(width, 0)
    r_all, n_all, t_all, f_all, v_all = [], [], [], [], []
    for r, f, t, v in parts:
        k = f.shape[1]
        pad = width - k
        r_all.append(r)
        n_all.append(np.full(len(r), k, np.int64))
        f_all.append(np.pad(f, ((0, 0), (0, pad))))
        t_all.append(np.pad(t, ((0, 0), (0, pad))))
        v_all.append(np.pad(v, ((0, 0), (0, pad), (0, 0))))
    if r_all:
        r, n = np.concatenate(r_all), np.concatenate(n_all)
        f, t, v = np.concatenate(f_all), np.concatenate(t_all), np.concatenate(v_all)
    else:
        r, n = np.zeros(0, np.int64), np.zeros(0, np.int64)
        f, t, v = np.zeros((0, 0), np.int64), np.zeros((0, 0), np.uint8), np.zeros((0, 0, 3))
    # unfolded lengths, for a deterministic order: receiver, then length
    length = path_lengths(tx, rx, r, n, v)
    order = np.lexsort((length, r))
    return PathGeometry(transmitters=tx, receivers=rx, rx=r[order], num_interactions=n[order],
                        types=t[order].astype(np.uint8), primitives=f[order].astype(np.int64),
                        vertices=v[order], stats=stats)
