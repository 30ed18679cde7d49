"""Deterministic radio paths: line of sight, reflections, transmissions (image method), diffractions.

``PathSolver(...)(scene, transmitter, receivers, frequency_hz) -> PathSet``: a
configured callable returning an immutable result (as Sionna RT's
``PathSolver``). It runs two stages that can also be called separately:

Geometric stage (:meth:`PathSolver.trace`, frequency-free, :class:`PathGeometry`)
    1. Candidate face sequences from a pluggable generator
       (:mod:`raypath.simulator.paths.candidates`: brute force or beam-pruned, same result).
    2. For each group of candidates of one length, the image method over all
       receivers at once: the transmitter's images across the reflecting faces
       (a transmission leaves the image unchanged: rays are not deflected, as in
       Sionna RT), then back-tracking from every receiver towards the images.
       A screen first keeps the pairs whose receiver lies in the cones from the
       final image through every unfolded face (:func:`_unfolded_beam`), tested
       on tiles of receivers (bounding spheres) by matrix products, then on the
       receivers of the tiles that remain; the pairs
       are then compacted after each interaction, so the cost of the exact
       tests follows the pairs still alive, not candidates x receivers.
    3. Validation: each interaction point inside its face (point in one of the
       face's triangles, inclusive, so a point on the seam of two coplanar
       triangles counts once), the neighbouring path points strictly on the
       same side of a reflecting face and on opposite sides of a transmitting
       one, and every segment free of occluders except the faces it starts and
       ends on (one batched :meth:`RayCaster.occluded` call per group).
    Candidates with edge diffractions (``max_num_diffractions > 0``; wedges are
    candidate nodes in every generator) are split off each group and solved by
    :func:`raypath.simulator.paths.diffraction.solve_group` (Keller points by closed form or
    joint Newton on the unfolded length, same validation and occlusion).
Physical stage (:mod:`raypath.simulator.paths.field`: :func:`evaluate` at one frequency,
:func:`raypath.simulator.paths.field.path_response` vectorised over many)
    Interaction operators from the face materials (UTD operators of
    :mod:`raypath.simulator.paths.diffraction_field` for diffractions), spreading and antenna
    patterns at both ends; Sionna RT 2.2's ``a`` convention.

Notes
-----
Deliberate limits, each a measure-zero geometry:

- A path whose two consecutive reflection points coincide (it passes exactly
  through the edge of a concave corner, e.g. integer positions in a box room)
  has a zero-length segment and is dropped, as Sionna RT drops it; move a
  device by any amount and both orders of the double reflection are solved.
- Two coplanar triangles of *different* materials are different faces, so a
  reflection exactly on their common edge is found on both (one face's
  triangles are merged, so the seams inside a face never duplicate).
- A receiver exactly on a face is not reflected by that face (the segment
  would have zero length); its other paths are solved as usual.

References
----------
.. [1] ITU-R P.2040-3 (2023), eqs. 37, 43-44.
.. [2] Sionna RT 2.2.0, ``path_solvers/field_calculator.py``, ``utils/jones.py``.
.. [3] J. B. Allen, D. A. Berkley, "Image method for efficiently simulating
   small-room acoustics", JASA 65(4), 1979 (image sources for planar walls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from raypath.simulator.paths.candidates import (REFLECTION, CandidateGroup, FaceGeometry,
                                                candidate_images, get_generator, plane_crossing)
from raypath.simulator.paths import diffraction, image_kernels
from raypath.simulator.errors import RaypathError
from raypath.simulator.paths.geometry import PathGeometry, Receivers, Transmitter, path_lengths
from raypath.simulator.paths.pathset import PathSet
from raypath.simulator.paths.field import SURFACE_MODELS, SurfaceModel, evaluate

__all__ = ["PathSolver", "PathGeometry", "Receivers", "Transmitter", "evaluate"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

BEAM_CHUNK = 1 << 21
"""(candidate, receiver tile) pairs tested per batch by the beam screen; bounds memory."""
PAIR_LIMIT = 1 << 22
"""Candidates per batch are also limited to PAIR_LIMIT / receivers (bounds expanded pairs)."""
RECEIVERS_PER_TILE = 32
"""Target receivers per tile of the beam screen."""
BEAM_SLACK = 1e-7
"""Slack of the beam filter (fraction of the scene size): it only removes clear misses."""
SIDE_TOLERANCE = 1e-9
"""A path point must be farther than this (times the scene size) from a face's plane."""
MAX_RECEIVERS = 10_000_000


def _check_points(p: npt.ArrayLike, what: str) -> FloatArray:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] != 3:
        raise RaypathError(f"{what} must be (x, y, z) points, got shape {np.shape(p)}")
    if not np.all(np.isfinite(a)):
        raise RaypathError(f"{what} must be finite (got NaN or inf)")
    return a


class PathSolver:
    """Configured deterministic path solver (image method), see the module docstring.

    Parameters
    ----------
    max_num_reflections : int
        Most specular reflections per path (>= 0).
    max_num_transmissions : int
        Most transmissions through faces per path (>= 0).
    max_depth : int, optional
        Most interactions in all (Sionna's ``max_depth``); default the sum of both.
    los : bool
        Include the line-of-sight path.
    pruning : {"beam", "none", "graph"}
        Candidate generator (:mod:`raypath.simulator.paths.candidates`).
    surface_model : {"sionna_slab", "multilayer"}
        ``"sionna_slab"`` (default): Sionna RT's single slab, for direct comparison;
        ``"multilayer"``: the exact layer stack.
    max_num_diffractions : int
        Most edge diffractions per path, in any position (:mod:`raypath.simulator.paths.diffraction`).
    diffraction_lit_region : bool
        Keep diffracted paths outside the incident shadow too (Sionna's
        ``diffraction_lit_region``); False keeps only ``|phi - phi'| > pi``.
    diffraction_model : {"luebbers", "holm", "pec", "sionna"}
        Lossy-wedge coefficient (:mod:`raypath.simulator.paths.diffraction_field`).
    """

    def __init__(self, max_num_reflections: int = 3, max_num_transmissions: int = 0,
                 max_depth: int | None = None, los: bool = True, pruning: str = "beam",
                 surface_model: SurfaceModel = "sionna_slab", max_num_diffractions: int = 0,
                 diffraction_lit_region: bool = True, diffraction_model: str = "luebbers") -> None:
        from raypath.simulator.paths.diffraction_field import check_model

        for name, v in (("max_num_reflections", max_num_reflections),
                        ("max_num_transmissions", max_num_transmissions),
                        ("max_num_diffractions", max_num_diffractions)):
            if int(v) != v or v < 0:
                raise RaypathError(f"{name} must be an integer >= 0, got {v!r}")
        if max_depth is None:
            max_depth = max_num_reflections + max_num_transmissions + max_num_diffractions
        if int(max_depth) != max_depth or max_depth < 0:
            raise RaypathError(f"max_depth must be an integer >= 0, got {max_depth!r}")
        if surface_model not in SURFACE_MODELS:
            raise RaypathError(f"surface_model must be one of {SURFACE_MODELS}, "
                               f"got {surface_model!r}")
        self.max_num_reflections = int(max_num_reflections)
        self.max_num_transmissions = int(max_num_transmissions)
        self.max_depth = int(min(max_depth, max_num_reflections + max_num_transmissions
                                 + max_num_diffractions))
        self.max_num_diffractions = int(max_num_diffractions)
        self.diffraction_lit_region = bool(diffraction_lit_region)
        self.diffraction_model = check_model(diffraction_model)
        self.los = bool(los)
        self.generator = get_generator(pruning)
        self.pruning = pruning
        self.surface_model = surface_model

    def settings(self) -> dict:
        return {"max_num_reflections": self.max_num_reflections,
                "max_num_transmissions": self.max_num_transmissions,
                "max_depth": self.max_depth, "los": self.los, "pruning": self.pruning,
                "surface_model": self.surface_model,
                "max_num_diffractions": self.max_num_diffractions,
                "diffraction_lit_region": self.diffraction_lit_region,
                "diffraction_model": self.diffraction_model}

    # ------------------------------------------------------------------ stages
    def trace(self, scene, transmitter: npt.ArrayLike, receivers: npt.ArrayLike) -> PathGeometry:
        """Geometric stage: all valid paths from ``transmitter`` (3,) to ``receivers`` (n, 3)."""
        tx = _check_points(transmitter, "transmitter position")
        if len(tx) != 1:
            raise RaypathError("give exactly one transmitter position")
        tx = tx[0]
        rx = _check_points(receivers, "receiver positions")
        if len(rx) > MAX_RECEIVERS:
            raise RaypathError(f"at most {MAX_RECEIVERS:,} receivers per call, got {len(rx):,}")
        geometry = FaceGeometry.from_scene(scene)
        caster = scene.raycaster
        out: list[tuple] = []
        stats = {"candidates": [], "pairs_validated": 0}
        if self.los and len(rx):
            blocked = caster.occluded(np.broadcast_to(tx, rx.shape), rx)
            keep = np.flatnonzero(~blocked & (np.linalg.norm(rx - tx, axis=1) > 0))
            out.append((keep, np.zeros((len(keep), 0), np.int64), np.zeros((len(keep), 0), np.uint8),
                        np.zeros((len(keep), 0, 3))))
        if self.max_depth > 0 and len(rx):
            generator = (self.generator.for_scene(scene) if hasattr(self.generator, "for_scene")
                         else self.generator)
            extra = {"max_num_diffractions": self.max_num_diffractions} if (
                self.max_num_diffractions) else {}
            groups = generator.generate(geometry, tx, self.max_num_reflections,
                                        self.max_num_transmissions, self.max_depth, **extra)
            for group in groups:
                stats["candidates"].append(len(group))
                group, diffracted = diffraction.split_group(group)
                if len(group):
                    out.append(_solve_group(geometry, caster, tx, rx, group, stats))
                if len(diffracted):
                    out.append(diffraction.solve_group(
                        geometry, diffraction.WedgeArrays.from_scene(scene), caster, tx, rx,
                        diffracted.faces, diffracted.types, stats, self.diffraction_lit_region))
        return _assemble(tx, rx, out, self.max_depth, stats)

    def __call__(self, scene, transmitter: npt.ArrayLike | Transmitter,
                 receivers: npt.ArrayLike | Receivers, frequency_hz: float) -> PathSet:
        """Both stages: the :class:`PathSet` at ``frequency_hz`` [Hz]."""
        tx = transmitter if isinstance(transmitter, Transmitter) else Transmitter(
            tuple(np.asarray(transmitter, float).reshape(3)))
        rxs = receivers if isinstance(receivers, Receivers) else Receivers(
            _check_points(receivers, "receiver positions"))
        geometry = self.trace(scene, tx.position, rxs.positions)
        return evaluate(scene, geometry, frequency_hz, tx, rxs, self.surface_model,
                        metadata={"solver": self.settings()},
                        diffraction_model=self.diffraction_model)


# ---------------------------------------------------------------- geometric stage
def _solve_group(geometry: FaceGeometry, caster, tx: FloatArray, rx: FloatArray,
                 group: CandidateGroup, stats: dict, tiles: "_Tiles | None" = None):
    """Image method for one group of equal-length candidates over all receivers."""
    faces, types = group.faces, group.types
    j = faces.shape[1]
    cidx, ridx, pts = solve_candidates(geometry, caster, tx, rx, faces, types,
                                       candidate_images(geometry, tx, faces, types), stats, tiles)
    if not len(cidx):
        return (np.zeros(0, np.int64), np.zeros((0, j), np.int64), np.zeros((0, j), np.uint8),
                np.zeros((0, j, 3)))
    return (ridx, faces[cidx], types[cidx], pts)


def solve_candidates(geometry: FaceGeometry, caster, tx: FloatArray, rx: FloatArray,
                     faces: IntArray, types: npt.NDArray[np.uint8], images: FloatArray,
                     stats: dict, tiles: "_Tiles | None" = None
                     ) -> tuple[IntArray, IntArray, FloatArray]:
    """Every valid (candidate, receiver) path of one group: beam screen, then :func:`solve_pairs`.

    Parameters
    ----------
    faces, types : (C, j) int64, uint8
        The group's candidates; ``images`` (C, j + 1, 3) from :func:`candidate_images`.
    tiles : optional
        :func:`_receiver_tiles` of ``rx`` (computed here when not given).

    Returns
    -------
    cidx, ridx : (P,) int64
        Candidate and receiver of each path.
    points : (P, j, 3) float64
        Interaction points [m].
    """
    n_c, j = faces.shape
    n_rx = len(rx)
    tiles = _receiver_tiles(rx) if tiles is None else tiles
    per_chunk = int(max(1, min(BEAM_CHUNK // len(tiles.counts), PAIR_LIMIT // max(n_rx, 1))))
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
    if image_kernels.ENABLED:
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
        same = (types[cidx, i] == REFLECTION)
        ok &= (np.abs(sp) > tol) & (np.abs(sn) > tol)
        ok &= np.where(same, sp * sn > 0, sp * sn < 0)
    seg_len = np.linalg.norm(np.diff(poly, axis=1), axis=2)
    ok &= np.all(seg_len > tol, axis=1)
    keep = np.flatnonzero(ok)
    cidx, ridx, poly = cidx[keep], ridx[keep], poly[keep]
    return cidx, ridx, poly


@dataclass(frozen=True)
class _Tiles:
    """Receivers grouped in grid cells: ``order`` (N,) sorted by tile, ``starts``/``counts``
    (T,) into ``order``, bounding spheres ``centre`` (T, 3), ``radius`` (T,) [m]."""

    order: IntArray
    starts: IntArray
    counts: IntArray
    centre: FloatArray
    radius: FloatArray


def _receiver_tiles(rx: FloatArray, per_tile: int = RECEIVERS_PER_TILE) -> _Tiles:
    """Group receivers in cells of a regular grid sized for ~``per_tile`` receivers each."""
    n = len(rx)
    lo, hi = rx.min(axis=0), rx.max(axis=0)
    ext = hi - lo
    dims = ext > 1e-9 * max(float(ext.max()), 1e-300)
    n_tiles = max(1, n // per_tile)
    cell_idx = np.zeros((n, 3), dtype=np.int64)
    if dims.any() and n_tiles > 1:
        cell = (float(np.prod(ext[dims])) / n_tiles) ** (1.0 / int(dims.sum()))
        cell_idx[:, dims] = np.floor((rx[:, dims] - lo[dims]) / cell).astype(np.int64)
    _, tile = np.unique(cell_idx, axis=0, return_inverse=True)
    tile = tile.reshape(-1)
    order = np.argsort(tile, kind="stable")
    counts = np.bincount(tile)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    srt = rx[order]
    centre = 0.5 * (np.minimum.reduceat(srt, starts, axis=0) + np.maximum.reduceat(srt, starts, axis=0))
    dist = np.linalg.norm(srt - np.repeat(centre, counts, axis=0), axis=1)
    radius = np.maximum.reduceat(dist, starts)
    return _Tiles(order, starts, counts, centre, radius)


def _expand(c_s: IntArray, t_s: IntArray, tiles: _Tiles) -> tuple[IntArray, IntArray]:
    """All (candidate, receiver) pairs of the (candidate, tile) pairs ``(c_s, t_s)``."""
    counts = tiles.counts[t_s]
    total = int(counts.sum())
    cidx = np.repeat(c_s, counts)
    shift = tiles.starts[t_s] - np.cumsum(counts) + counts
    ridx = tiles.order[np.arange(total) + np.repeat(shift, counts)]
    return cidx, ridx


def _unfolded_beam(geometry: FaceGeometry, faces: IntArray, types: npt.NDArray[np.uint8],
                   image: FloatArray, rx: FloatArray, tiles: _Tiles) -> tuple[IntArray, IntArray]:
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
        refl = types[:, l] == REFLECTION
        if not refl.any():
            continue
        nl, dl = geometry.normal[faces[:, l]], geometry.offset[faces[:, l]]
        h = hulls[:, :l]
        dist = np.einsum("cimk,ck->cim", h, nl) - dl[:, None, None]
        mirrored = h - 2.0 * dist[..., None] * nl[:, None, None, :]
        hulls[:, :l] = np.where(refl[:, None, None, None], mirrored, h)
    planes = [_cone_planes(hulls[:, i], image) for i in range(j - 1, -1, -1)]
    # Tile level: a tile is out when its whole bounding sphere fails one test.
    c, r = tiles.centre, tiles.radius[None, :]
    keep = s_img[:, None] * (n @ c.T - d[:, None]) < r + slack          # (C, T)
    for m, offset in planes:
        for e in range(m.shape[1]):
            keep &= (m[:, e] @ c.T) + r >= offset[:, e, None] - slack
    cidx, ridx = _expand(*np.nonzero(keep), tiles)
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


def _cone_planes(hull: FloatArray, apex: FloatArray) -> tuple[FloatArray, FloatArray]:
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


def _assemble(tx, rx, parts, max_depth, stats) -> PathGeometry:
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
    return PathGeometry(transmitter=tx, receivers=rx, rx=r[order], num_interactions=n[order],
                        types=t[order].astype(np.uint8), primitives=f[order].astype(np.int64),
                        vertices=v[order], stats=stats)


