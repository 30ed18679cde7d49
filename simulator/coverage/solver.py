"""Coverage maps: deterministic path gain over receiver grids, with no Monte-Carlo noise.

``CoverageSolver(...)(scene, transmitters, frequency_hz, grid) -> CoverageMap``.

Every grid point is a receiver of the deterministic path solver
(:class:`raypath.simulator.paths.solver.PathSolver`): each candidate face sequence is solved for
all the receivers of a tile at once, tiles are processed in turn (or in parallel
processes), so memory is bounded by the tile size and the map has no sampling
noise. Per cell:

- ``path_gain_db``: ``10 log10 sum_i |a_i|^2`` (incoherent sum, the planning
  quantity; ``coherent=True`` gives ``|sum_i a_i exp(-j 2 pi f tau_i)|^2``);
  ``-inf`` where no path reaches;
- ``num_paths`` and ``strongest`` (the interaction string of the strongest path,
  ``"LOS"``, ``"R"``, ``"RT"``, ...);
- with ``sub_samples = k``, each cell is the linear average over a ``k x k`` set
  of points at the centres of its sub-cells (a cell-averaged map, comparable with
  Sionna RT's radio maps, which deposit power into cells); ``cell_average="area"``
  gives the exact area average instead, from each path's lit region on the plane;
- cells inside closed bodies (buildings) are masked: reported in ``mask``, not as
  deep fades.

With several transmitters the map holds one layer per transmitter, the
best-server index and the SINR of the best server against the sum of the others
(received powers from ``tx_power_dbm``; noise ``noise_dbm``).

Edge diffraction (``max_num_diffractions = D > 0``, ``diffraction_lit_region``,
``diffraction_model`` as in :class:`raypath.simulator.paths.solver.PathSolver`): the path tree then
holds the candidates with wedges (``D`` in any position, e.g. ``D``, ``RD``, ``DR``),
each length in a group of its own, solved for all the receivers of a tile by
:func:`raypath.simulator.paths.diffraction.solve_candidates`. Before any Keller point is solved,
a lossless receiver-side screen keeps only the (candidate, receiver) pairs whose
receiver, mapped back through the reflections after the last edge ``AB``, lies
between the Keller cones at ``A`` and ``B`` (half-angles fixed by the source image
for a first diffraction, interval bounds after an earlier edge), in the wedge's
free sector and beyond the unfolded planes of the faces after the edge, tested on
receiver tiles (bounding spheres) and then per receiver. Point maps equal the path
solver's incoherent sums at the same points (tests/test_coverage_diffraction.py,
1e-9). With adaptive cell averaging a diffracted candidate goes through the same
refinement as any other (cells where its validity changes between the corners and
their neighbours, and cells whose corner powers spread over ``refine_db``); its
refined cells take the mean power over the sub-sample points reached, since its
field is steep across its transition zones. ``strongest`` and the metadata's
``mechanisms`` name the diffracted types (``"D"``, ``"RD"``, ...).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Sequence

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator.paths import diffraction
from raypath.simulator.paths.candidates import BeamPruned, FaceGeometry
from raypath.simulator.paths.pruning import get_generator
from raypath.simulator.interactions import INTERACTION_LETTERS
from raypath.simulator.errors import RaypathError
from raypath.simulator.paths.geometry import PathGeometry, Receivers, Transmitter
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.tiling import receiver_tiles
from raypath.simulator.paths.candidates import candidate_images
from raypath.simulator.paths.image_method import solve_candidates, solve_pairs
from raypath.simulator.paths.field import path_response

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
MAX_CELLS = 10_000_000


@dataclass(frozen=True)
class Grid:
    """Receiver points of a coverage map.

    A plane grid has ``x`` (nx,) and ``y`` (ny,) cell-centre coordinates [m] at
    ``height_m`` and cell size ``cell_m``; a point grid has ``points`` (n, 3) and
    empty ``x``/``y``. ``shape`` is (ny, nx) or (n,).
    """

    points: FloatArray
    shape: tuple[int, ...]
    x: FloatArray = field(default_factory=lambda: np.zeros(0))
    y: FloatArray = field(default_factory=lambda: np.zeros(0))
    height_m: float | None = None
    cell_m: float | None = None

    @property
    def num_cells(self) -> int:
        return int(np.prod(self.shape))

    def sub_points(self, k: int) -> FloatArray:
        """(num_cells, k*k, 3) points at the centres of each cell's k x k sub-cells."""
        return self.points[:, None, :] + self._sub_offsets(k)[None, :, :]

    def cell_sub_points(self, cells: IntArray, k: int) -> FloatArray:
        """(len(cells) * k*k, 3): the sub-cell centres of the given cells, cell by cell."""
        return (self.points[cells][:, None, :] + self._sub_offsets(k)[None, :, :]).reshape(-1, 3)

    def _sub_offsets(self, k: int) -> FloatArray:
        if k == 1 or self.cell_m is None:
            return np.zeros((1, 3))
        offsets = (np.arange(k) + 0.5) / k - 0.5
        ox, oy = np.meshgrid(offsets, offsets, indexing="xy")
        return np.stack([ox.ravel(), oy.ravel(), np.zeros(k * k)], axis=1) * self.cell_m


def plane_grid(bounds_m: Sequence[float], height_m: float, cell_m: float) -> Grid:
    """Cells of size ``cell_m`` [m] covering (xmin, ymin, xmax, ymax) at ``height_m`` [m]."""
    xmin, ymin, xmax, ymax = (float(b) for b in bounds_m)
    if not (xmax > xmin and ymax > ymin):
        raise RaypathError(f"bounds must satisfy xmin < xmax and ymin < ymax, got {bounds_m}")
    if not (cell_m > 0 and np.isfinite(cell_m)):
        raise RaypathError(f"cell size must be a positive length [m], got {cell_m!r}")
    nx = max(1, int(np.ceil((xmax - xmin) / cell_m - 1e-9)))
    ny = max(1, int(np.ceil((ymax - ymin) / cell_m - 1e-9)))
    if nx * ny > MAX_CELLS:
        raise RaypathError(f"{nx} x {ny} = {nx * ny:,} cells exceed the limit of {MAX_CELLS:,}")
    x = xmin + (np.arange(nx) + 0.5) * cell_m
    y = ymin + (np.arange(ny) + 0.5) * cell_m
    gx, gy = np.meshgrid(x, y, indexing="xy")
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, float(height_m))], axis=1)
    return Grid(points=pts, shape=(ny, nx), x=x, y=y, height_m=float(height_m), cell_m=cell_m)


def point_grid(points: npt.ArrayLike) -> Grid:
    """An arbitrary list of receiver points (n, 3) [m] (a route, a facade ...)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(p)):
        raise RaypathError("grid points must be finite")
    return Grid(points=p, shape=(len(p),))


def inside_closed_bodies(scene, points: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether each point lies inside a closed (outward-oriented) body of the scene.

    A vertical ray upward from the point: if its first hit is a triangle of a closed
    patch seen from behind (normal along the ray), the point is inside that body.
    """
    hits = scene.raycaster.intersect(points, np.broadcast_to([0.0, 0.0, 1.0], points.shape))
    inside = np.zeros(len(points), dtype=bool)
    h = np.flatnonzero(hits.hit)
    tri = hits.triangle[h]
    normals = scene.faces.normal[scene.faces.triangle_face[tri]]
    inside[h] = scene.triangle_closed[tri] & (normals[:, 2] > 0)
    return inside


@dataclass(frozen=True, eq=False)
class CoverageMap:
    """A coverage map (immutable).

    Attributes
    ----------
    grid : Grid
    frequency_hz : float
    transmitters : (n_tx, 3) float64 [m]
    path_gain_db : (n_tx,) + grid.shape float64
        Path gain [dB]; -inf where no path reaches; masked cells hold -inf too.
    rx_power_dbm : same shape, received power [dBm] for ``tx_power_dbm``.
    num_paths : (n_tx,) + grid.shape int64
    strongest : (n_tx,) + grid.shape int64
        Index into ``path_types`` of the strongest path's interaction string; -1 where
        no path reaches (use together with ``num_paths > 0``).
    path_types : tuple of str
    mask : grid.shape bool
        True for cells inside closed bodies (not computed).
    best_server : grid.shape int64, index of the strongest transmitter (-1: none).
    sinr_db : grid.shape float64, best server against the others plus noise [dB].
    metadata : dict (orders, mechanisms, timings, warnings).
    """

    grid: Grid
    frequency_hz: float
    transmitters: FloatArray
    path_gain_db: FloatArray
    rx_power_dbm: FloatArray
    num_paths: npt.NDArray[np.int64]
    strongest: npt.NDArray[np.int64]
    path_types: tuple[str, ...]
    mask: npt.NDArray[np.bool_]
    best_server: npt.NDArray[np.int64]
    sinr_db: FloatArray
    metadata: dict[str, Any]


TREE_CACHE_SIZE = 32
"""Path trees kept in memory (per process), least recently used dropped first."""
PAIR_CHUNK = 1 << 20
"""(candidate, point) pairs refined together in adaptive cell averaging; bounds memory."""
CellAverage = Literal["points", "adaptive", "area"]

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

    @property
    def offsets(self) -> IntArray:
        return np.concatenate([[0], np.cumsum([len(g[0]) for g in self.groups])]).astype(np.int64)

    @property
    def num_candidates(self) -> list[int]:
        return [len(g[0]) for g in self.groups]


def graph_is_cached(scene) -> bool:
    """Whether the scene's visibility graph (default options) is in the on-disk cache."""
    from raypath.simulator.io.files import json_compatible
    from raypath.simulator.io.visibility_cache import cache_dir, graph_key
    from raypath.visibility.graph import GraphOptions

    key = graph_key(scene.content_hash, json_compatible(GraphOptions().key()))
    return (cache_dir() / f"{key}.npz").is_file()


VISIBLE_ROOT_FACES = 500
"""With ``pruning="auto"`` and no cached graph, scenes with more faces than this use
``"visible"`` pruning (the transmitter's exact visibility at the root), others beam pruning."""


def resolve_pruning(scene, pruning: str) -> str:
    """``"auto"``: graph pruning when the scene's graph is cached, else ``"visible"`` for
    large scenes (more than :data:`VISIBLE_ROOT_FACES` faces) and beam pruning otherwise."""
    if pruning != "auto":
        return pruning
    if graph_is_cached(scene):
        return "graph"
    return "visible" if len(scene.faces) > VISIBLE_ROOT_FACES else "beam"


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
        from raypath.visibility.exact import VisibilityScene

        self._vis = VisibilityScene(scene)
        self._first: IntArray | None = None

    def generate(self, geometry: FaceGeometry, source: FloatArray, *args, **kwargs):
        from raypath.visibility.graph import visible_from_point

        seen = visible_from_point(self._vis, np.asarray(source, dtype=np.float64),
                                  wedges=kwargs.get("max_num_diffractions", 0) > 0)
        self._first = seen.nodes            # faces and wedges (node ids, wedges after faces)
        return super().generate(geometry, source, *args, **kwargs)

    def keep(self, geometry: FaceGeometry, last_face: IntArray, images: FloatArray,
             parent: IntArray, child: IntArray) -> npt.NDArray[np.bool_]:
        keep = super().keep(geometry, last_face, images, parent, child)
        root = last_face[parent] < 0
        if root.any():
            keep[root] &= np.isin(child[root], self._first)
        return keep


def path_tree(scene, transmitter: npt.ArrayLike, solver: PathSolver, pruning: str) -> PathTree:
    """The candidate tree of ``transmitter`` (3,) [m] (from the in-memory cache when present)."""
    tx = np.asarray(transmitter, dtype=np.float64).reshape(3)
    key = (scene.content_hash, tuple(tx.tolist()), solver.max_num_reflections,
           solver.max_num_transmissions, solver.max_num_diffractions, solver.max_depth, pruning)
    tree = _TREES.get(key)
    if tree is not None:
        _TREES.move_to_end(key)
        return tree
    t0 = time.perf_counter()
    geometry = FaceGeometry.from_scene(scene)
    groups = []
    if solver.max_depth > 0 and len(geometry):
        if pruning == "visible":
            gen = RootVisibleBeam(scene)
        else:
            gen = get_generator(pruning)
            gen = gen.for_scene(scene) if hasattr(gen, "for_scene") else gen
        extra = ({"max_num_diffractions": solver.max_num_diffractions}
                 if solver.max_num_diffractions else {})
        for g in gen.generate(geometry, tx, solver.max_num_reflections,
                              solver.max_num_transmissions, solver.max_depth, **extra):
            g, d = diffraction.split_group(g)
            if len(g):
                groups.append((g.faces, g.types, candidate_images(geometry, tx, g.faces, g.types)))
            if len(d):
                groups.append((d.faces, d.types, None))
    wedges = diffraction.WedgeArrays.from_scene(scene) if solver.max_num_diffractions else None
    tree = PathTree(geometry, tuple(groups), pruning, time.perf_counter() - t0, wedges)
    _TREES[key] = tree
    while len(_TREES) > TREE_CACHE_SIZE:
        _TREES.popitem(last=False)
    return tree


def clear_path_trees() -> None:
    """Empty the in-memory path-tree cache (for cold timings)."""
    _TREES.clear()


def _trace_points(scene, tree: PathTree, tx: FloatArray, pts: FloatArray, los: bool,
                  stats: dict, lit_region: bool = True) -> tuple[PathGeometry, IntArray]:
    """All paths from ``tx`` to ``pts`` (n, 3); per path its candidate key (-1: LOS)."""
    geometry, caster = tree.geometry, scene.raycaster
    parts = []
    if los:
        c, r, v = solve_pairs(geometry, caster, tx, pts, np.zeros((1, 0), np.int64),
                              np.zeros((1, 0), np.uint8), tx[None, None, :],
                              np.zeros(len(pts), np.int64), np.arange(len(pts)), stats)
        parts.append((r, np.zeros((len(r), 0), np.int64), np.zeros((len(r), 0), np.uint8), v,
                      np.full(len(r), -1, np.int64)))
    if tree.groups and len(pts):
        tiles = receiver_tiles(pts)
        for (faces, types, images), offset in zip(tree.groups, tree.offsets):
            if images is None:
                c, r, v = diffraction.solve_candidates(geometry, tree.wedges, caster, tx, pts,
                                                       faces, types, stats, lit_region,
                                                       tiles=tiles)
            else:
                c, r, v = solve_candidates(geometry, caster, tx, pts, faces, types, images, stats,
                                           tiles)
            parts.append((r, faces[c], types[c], v, offset + c))
    return _geometry(tx, pts, parts, stats)


def _solve_keyed_pairs(scene, tree: PathTree, tx: FloatArray, pts: FloatArray, key: IntArray,
                       ridx: IntArray, stats: dict, lit_region: bool = True
                       ) -> tuple[PathGeometry, IntArray]:
    """Paths of given (candidate key, point) pairs (key -1: LOS)."""
    geometry, caster = tree.geometry, scene.raycaster
    parts = []
    offsets = tree.offsets
    group = np.searchsorted(offsets, key, side="right") - 1        # -1 for LOS
    for g in range(-1, len(tree.groups)):
        sel = np.flatnonzero(group == g)
        if not len(sel):
            continue
        if g < 0:
            faces, types, images = (np.zeros((1, 0), np.int64), np.zeros((1, 0), np.uint8),
                                    tx[None, None, :])
            local = np.zeros(len(sel), np.int64)
        else:
            faces, types, images = tree.groups[g]
            local = key[sel] - offsets[g]
        if images is None:
            c, r, v = diffraction.solve_candidates(geometry, tree.wedges, caster, tx, pts, faces,
                                                   types, stats, lit_region,
                                                   pairs=(local, ridx[sel]))
        else:
            c, r, v = solve_pairs(geometry, caster, tx, pts, faces, types, images, local,
                                  ridx[sel], stats)
        parts.append((r, faces[c], types[c], v, (c + offsets[g]) if g >= 0 else
                      np.full(len(c), -1, np.int64)))
    return _geometry(tx, pts, parts, stats)


def _geometry(tx, pts, parts, stats) -> tuple[PathGeometry, IntArray]:
    width = max([p[1].shape[1] for p in parts], default=0)
    if parts:
        r = np.concatenate([p[0] for p in parts])
        n = np.concatenate([np.full(len(p[0]), p[1].shape[1], np.int64) for p in parts])
        f = np.concatenate([np.pad(p[1], ((0, 0), (0, width - p[1].shape[1]))) for p in parts])
        t = np.concatenate([np.pad(p[2], ((0, 0), (0, width - p[2].shape[1]))) for p in parts])
        v = np.concatenate([np.pad(p[3], ((0, 0), (0, width - p[3].shape[1]), (0, 0)))
                            for p in parts])
        key = np.concatenate([p[4] for p in parts])
    else:
        r = n = key = np.zeros(0, np.int64)
        f, t, v = np.zeros((0, 0), np.int64), np.zeros((0, 0), np.uint8), np.zeros((0, 0, 3))
    geom = PathGeometry(transmitter=tx, receivers=pts, rx=r, num_interactions=n,
                        types=t.astype(np.uint8), primitives=f.astype(np.int64), vertices=v,
                        stats=stats)
    return geom, key


def _field(scene, geom: PathGeometry, tx: FloatArray, frequency_hz: float,
           surface_model: str, diffraction_model: str = "luebbers"
           ) -> tuple[npt.NDArray[np.complex128], list[str]]:
    """Path coefficients ``a`` (P,) at ``frequency_hz`` (isotropic V antennas) and warnings."""
    if not geom.num_paths:
        return np.zeros(0, np.complex128), []
    resp = path_response(scene, geom, [frequency_hz], Transmitter(tuple(tx)),
                         Receivers(geom.receivers), surface_model,
                         diffraction_model=diffraction_model)
    return resp.a[:, 0], list(resp.warnings)


# Work shared with forked worker processes (set before the pool is created).
_SHARED: dict[str, Any] = {}


def _points_task(bounds: tuple[int, int]) -> tuple:
    """One tile of points ``bounds`` (flat indices: ``s["points"]`` or, given ``s["cells"]``,
    the k x k sub-points of those cells, made here so that memory follows the tile):
    per path (point, candidate key, a, delay), warnings, stats."""
    s = _SHARED
    if "cells" in s:
        k2 = s["k"] ** 2
        first, last = bounds[0] // k2, -(-bounds[1] // k2)
        pts = s["grid"].cell_sub_points(s["cells"][first:last], s["k"])
        pts = pts[bounds[0] - first * k2:bounds[1] - first * k2]
    else:
        pts = s["points"][bounds[0]:bounds[1]]
    stats: dict = {}
    geom, key = _trace_points(s["scene"], s["tree"], s["tx"], pts, s["los"], stats,
                              s["lit_region"])
    a, warnings = _field(s["scene"], geom, s["tx"], s["frequency_hz"], s["surface_model"],
                         s["diffraction_model"])
    delay = geom.lengths() / SPEED_OF_LIGHT if geom.num_paths else np.zeros(0)
    return geom.rx + bounds[0], key, a, delay, warnings, stats


def _pairs_task(bounds: tuple[int, int]) -> tuple:
    """Adaptive refinement, one chunk of (candidate key, point) pairs (chunks hold whole
    cells): per (candidate, cell) reached, the cell position, the key, the number of
    sub-sample points reached and the power of the path to the reached point nearest
    their centroid (one physical evaluation per candidate and cell), or, for the pairs
    marked in ``s["pair_every"]`` (steep fields), the mean power over the points reached."""
    s = _SHARED
    pair_key = s["pair_key"][bounds[0]:bounds[1]]
    pair_every = s["pair_every"][bounds[0]:bounds[1]]
    ucells, cinv = np.unique(s["pair_cell"][bounds[0]:bounds[1]], return_inverse=True)
    k2 = s["k"] ** 2
    pts = s["grid"].cell_sub_points(ucells, s["k"])
    key = np.repeat(pair_key, k2)
    ridx = np.repeat(cinv.reshape(-1) * k2, k2) + np.tile(np.arange(k2), len(pair_key))
    stats: dict = {}
    geom, k = _solve_keyed_pairs(s["scene"], s["tree"], s["tx"], pts, key, ridx, stats,
                                 s["lit_region"])
    if not geom.num_paths:
        return np.zeros(0, np.int64), k, np.zeros(0, np.int64), np.zeros(0), [], stats
    n_u = len(pts) // k2
    group = (k + 1) * n_u + geom.rx // k2
    uniq, inv, count = np.unique(group, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    xy = pts[geom.rx]
    centroid = np.stack([np.bincount(inv, weights=xy[:, i]) for i in range(3)], axis=1) / count[:, None]
    dist = np.linalg.norm(xy - centroid[inv], axis=1)
    order = np.lexsort((dist, inv))
    first = order[np.concatenate([[0], np.cumsum(count)[:-1]])]
    every = np.isin(uniq, (pair_key[pair_every] + 1) * n_u + cinv.reshape(-1)[pair_every])
    paths = np.concatenate([first[~every], np.flatnonzero(every[inv])])
    rep = PathGeometry(transmitter=geom.transmitter, receivers=pts, rx=geom.rx[paths],
                       num_interactions=geom.num_interactions[paths], types=geom.types[paths],
                       primitives=geom.primitives[paths], vertices=geom.vertices[paths],
                       stats=stats)
    a, warnings = _field(s["scene"], rep, s["tx"], s["frequency_hz"], s["surface_model"],
                         s["diffraction_model"])
    power = np.zeros(len(uniq))
    power[~every] = np.abs(a[:np.count_nonzero(~every)]) ** 2
    power += np.bincount(inv[paths[np.count_nonzero(~every):]],
                         weights=np.abs(a[np.count_nonzero(~every):]) ** 2,
                         minlength=len(uniq)) / count
    return ucells[geom.rx[first] // k2], k[first], count, power, warnings, stats


def _run_tasks(task, bounds: list[tuple[int, int]], workers: int) -> list[tuple]:
    """``task`` over ``bounds`` in order: serially, or on ``workers`` forked processes."""
    if workers <= 1 or len(bounds) <= 1:
        return [task(b) for b in bounds]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(bounds)),
                             mp_context=mp.get_context("fork")) as pool:
        return list(pool.map(task, bounds))


def _chunks(n: int, size: int) -> list[tuple[int, int]]:
    return [(s, min(n, s + size)) for s in range(0, n, size)]


def _merge_stats(total: dict, part: dict) -> None:
    for k, v in part.items():
        if isinstance(v, (int, float)):
            total[k] = total.get(k, 0) + v


class CoverageSolver:
    """Configured coverage-map computation.

    Parameters
    ----------
    max_num_reflections, max_num_transmissions, max_depth, surface_model
        Passed to :class:`raypath.simulator.paths.solver.PathSolver`.
    los : bool
        Include the line-of-sight path (False: only the interaction orders, e.g. to add
        a map of one mechanism to another's).
    max_num_diffractions, diffraction_lit_region, diffraction_model
        Edge diffraction, as in :class:`raypath.simulator.paths.solver.PathSolver` (the path tree then
        holds candidates with wedges, solved by :mod:`raypath.simulator.paths.diffraction` behind its
        receiver-side Keller-cone screen).
    pruning : {"auto", "graph", "visible", "beam", "none"}
        Candidate generator (:mod:`raypath.simulator.paths.candidates`, :class:`RootVisibleBeam`);
        ``"auto"`` (default, :func:`resolve_pruning`) uses the visibility graph when the
        scene's graph is in the on-disk cache. All give the same paths.
    sub_samples : int
        k: each cell is averaged over k x k points (1: the cell centre).
    cell_average : {"points", "adaptive", "area"}
        ``"points"``: every cell averages its k x k sub-sample points (all candidates at
        every point). ``"area"`` (plane grids, incoherent sums; :mod:`raypath.simulator.coverage.area`):
        the exact area average of the path power over each cell: every reflection /
        transmission candidate's lit region on the grid plane is computed as polygons
        (its unfolded beam through its faces minus the shadows of the unfolded
        occluders, :mod:`raypath.simulator.coverage.lit_regions`); a cell lit in full gets the mean of
        the corner powers (k x k sub-cell centres where they spread over
        ``refine_db``), a partly lit cell its lit fraction times the power at the lit
        part's centroid. No receiver ray is cast and no footprint is missed; candidates
        with diffractions, and those whose source image lies on the grid plane, go
        through the adaptive method. ``"adaptive"`` (plane grids, incoherent sums):
        every candidate is solved at the cell *corners*; a cell where it reaches all four
        corners gets the mean of the four corner powers (trapezoidal rule), a cell where it reaches one to
        three corners (a shadow or footprint boundary crosses it), and its neighbours
        where it reaches no corner, is refined with that candidate alone at the k x k
        sub-sample points: the fraction of points reached times the power of the path to
        the reached point nearest their centroid (for a candidate with diffractions,
        whose field is steep across its transition zones where its validity changes
        without the lit region, the mean power over the points reached). A cell where
        it reaches all four
        corners with powers spread over more than ``refine_db`` (a diffracted field in
        its transition zone, a path near the transmitter) is refined with the mean power
        over the sub-sample points (the trapezoidal rule errs by ~0.16 dB for a
        log-linear spread of 3 dB). A candidate that reaches no corner of a
        cell nor of its neighbours is taken as absent there (a footprint smaller than a
        cell can be missed, as by any point sampling).
    refine_db : float
        Corner power spread [dB] above which adaptive averaging refines a (candidate,
        cell) pair that reaches all four corners (``inf``: never).
    coherent : bool
        Coherent sum of the path fields instead of the incoherent power sum (only with
        ``cell_average="points"``).
    tile_size : int
        Receivers solved together (bounds memory).
    workers : int
        Processes for the tiles (forked; 1: serial). The map does not depend on it.
    tx_power_dbm : float
        Transmit power for ``rx_power_dbm`` and the SINR [dBm].
    noise_dbm : float
        Noise power added to the interference in the SINR [dBm].
    mask_buildings : bool
        Mask cells inside closed bodies.
    """

    def __init__(self, max_num_reflections: int = 3, max_num_transmissions: int = 0,
                 max_depth: int | None = None, pruning: str = "auto",
                 surface_model: str = "sionna_slab", sub_samples: int = 1,
                 coherent: bool = False, tile_size: int = 32768, tx_power_dbm: float = 0.0,
                 noise_dbm: float = -np.inf, mask_buildings: bool = True,
                 cell_average: CellAverage = "points", workers: int = 1,
                 max_num_diffractions: int = 0, diffraction_lit_region: bool = True,
                 diffraction_model: str = "luebbers", refine_db: float = 3.0,
                 los: bool = True) -> None:
        if int(sub_samples) != sub_samples or not 1 <= sub_samples <= 16:
            raise RaypathError(f"sub_samples must be an integer in [1, 16], got {sub_samples!r}")
        if int(tile_size) != tile_size or tile_size < 1:
            raise RaypathError(f"tile_size must be a positive integer, got {tile_size!r}")
        if cell_average not in ("points", "adaptive", "area"):
            raise RaypathError("cell_average must be 'points', 'adaptive' or 'area', "
                               f"got {cell_average!r}")
        if cell_average != "points" and coherent:
            raise RaypathError(f"{cell_average} cell averaging sums powers: use "
                               "cell_average='points' for a coherent map")
        if int(workers) != workers or workers < 1:
            raise RaypathError(f"workers must be a positive integer, got {workers!r}")
        if pruning not in ("auto", "visible"):
            get_generator(pruning)  # validates the name
        self.paths = PathSolver(max_num_reflections=max_num_reflections,
                                max_num_transmissions=max_num_transmissions,
                                max_depth=max_depth, los=los, pruning="beam",
                                surface_model=surface_model,
                                max_num_diffractions=max_num_diffractions,
                                diffraction_lit_region=diffraction_lit_region,
                                diffraction_model=diffraction_model)
        if not refine_db > 0:
            raise RaypathError(f"refine_db must be a positive spread [dB], got {refine_db!r}")
        self.refine_db = float(refine_db)
        self.pruning = pruning
        self.sub_samples = int(sub_samples)
        self.cell_average = cell_average
        self.coherent = bool(coherent)
        self.tile_size = int(tile_size)
        self.workers = int(workers)
        self.tx_power_dbm = float(tx_power_dbm)
        self.noise_dbm = float(noise_dbm)
        self.mask_buildings = bool(mask_buildings)

    def settings(self) -> dict[str, Any]:
        return {**self.paths.settings(), "pruning": self.pruning,
                "sub_samples": self.sub_samples, "cell_average": self.cell_average,
                "refine_db": self.refine_db,
                "coherent": self.coherent, "tile_size": self.tile_size,
                "tx_power_dbm": self.tx_power_dbm, "noise_dbm": self.noise_dbm}

    def __call__(self, scene, transmitters: npt.ArrayLike, frequency_hz: float, grid: Grid,
                 progress: Callable[[float], None] | None = None) -> CoverageMap:
        t0 = time.perf_counter()
        txs = np.asarray(transmitters, dtype=np.float64).reshape(-1, 3)
        if not len(txs) or not np.all(np.isfinite(txs)):
            raise RaypathError("give at least one finite transmitter position")
        f = float(frequency_hz) if np.ndim(frequency_hz) == 0 else np.nan
        if not np.isfinite(f) or f <= 0:
            raise RaypathError(f"frequency must be a positive number of hertz, got {frequency_hz!r}")
        adaptive = self.cell_average != "points"
        if adaptive and grid.cell_m is None:
            raise RaypathError(f"{self.cell_average} cell averaging needs a plane grid "
                               "(plane_grid)")
        mask = (inside_closed_bodies(scene, grid.points) if self.mask_buildings
                else np.zeros(grid.num_cells, dtype=bool))
        pruning = resolve_pruning(scene, self.pruning)
        n_tx, n_cells = len(txs), grid.num_cells
        acc = _Layers(n_tx, n_cells)
        warnings: set[str] = set()
        stats: dict[str, float] = {}
        timings = {"tree_s": 0.0, "trace_and_field_s": 0.0}
        candidates = []
        for t, tx in enumerate(txs):
            t1 = time.perf_counter()
            tree = path_tree(scene, tx, self.paths, pruning)
            candidates.append(tree.num_candidates)
            t2 = time.perf_counter()
            timings["tree_s"] += t2 - t1
            _SHARED.update(scene=scene, tree=tree, tx=tx, los=self.paths.los, frequency_hz=f,
                           surface_model=self.paths.surface_model,
                           lit_region=self.paths.diffraction_lit_region,
                           diffraction_model=self.paths.diffraction_model)
            try:
                if self.cell_average == "area":
                    self._area_layer(acc, t, grid, mask, warnings, stats)
                elif adaptive:
                    self._adaptive_layer(acc, t, grid, mask, warnings, stats)
                else:
                    self._points_layer(acc, t, grid, mask, warnings, stats)
            finally:
                _SHARED.clear()
            timings["trace_and_field_s"] += time.perf_counter() - t2
            if progress:
                progress((t + 1) / n_tx)
        meta = {"solver": self.settings(), "pruning_used": pruning, "scene": scene.name,
                "scene_hash": scene.content_hash, "frequency_hz": f, "cells": n_cells,
                "masked_cells": int(mask.sum()), "mechanisms": _mechanisms(self.paths),
                "candidates_per_transmitter": candidates, "stats": stats, "timings": timings,
                "seconds": time.perf_counter() - t0, "warnings": sorted(warnings)}
        return acc.finish(grid, f, txs, mask, self.tx_power_dbm, self.noise_dbm, meta)

    # ------------------------------------------------------------- uniform points
    def _points_layer(self, acc: "_Layers", t: int, grid: Grid, mask, warnings, stats) -> None:
        live = np.flatnonzero(~mask)
        k2 = self.sub_samples ** 2
        _SHARED.update(cells=live, k=self.sub_samples, grid=grid)
        results = _run_tasks(_points_task, _chunks(len(live) * k2, self.tile_size), self.workers)
        for rx, key, a, delay, warn, st in results:
            warnings.update(warn)
            _merge_stats(stats, st)
            p = np.abs(a) ** 2
            cells = live[rx // k2]
            if self.coherent:
                phasor = a * np.exp(-2j * np.pi * _SHARED["frequency_hz"] * delay)
                touched, inv = np.unique(rx, return_inverse=True)
                field_sum = np.zeros(len(touched), dtype=np.complex128)
                np.add.at(field_sum, inv.reshape(-1), phasor)
                np.add.at(acc.power[t], live[touched // k2], np.abs(field_sum) ** 2 / k2)
            else:
                np.add.at(acc.power[t], cells, p / k2)
            np.add.at(acc.counts[t], cells, 1)
            acc.strongest_update(t, cells, p, key, _SHARED["tree"])
        acc.counts[t] //= k2

    # ------------------------------------------------------------ exact cell areas
    def _area_layer(self, acc: "_Layers", t: int, grid: Grid, mask, warnings, stats) -> None:
        """Exact area averaging (:mod:`raypath.simulator.coverage.area`); the candidates it cannot
        take (diffractions, source images on the grid plane) through the adaptive method."""
        from raypath.simulator.coverage import area as coverage_area

        s = _SHARED
        tree, tx = s["tree"], s["tx"]
        parts, left, los_left = coverage_area.area_contributions(
            s["scene"], tree, tx, s["los"], grid, mask, s["frequency_hz"], s["surface_model"],
            self.sub_samples, self.refine_db, stats, warnings, self.workers)
        for cells, key, value in parts:
            np.add.at(acc.power[t], cells, value)
            np.add.at(acc.counts[t], cells, 1)
            acc.strongest_update(t, cells, value, key, tree)
        if not left and not los_left:
            return
        groups = tuple((tree.groups[g][0][idx], tree.groups[g][1][idx],
                        None if tree.groups[g][2] is None else tree.groups[g][2][idx])
                       for g, idx in left)
        rest = PathTree(tree.geometry, groups, tree.pruning, 0.0, tree.wedges)
        stats["candidates_point_method"] = (stats.get("candidates_point_method", 0)
                                            + sum(len(g[0]) for g in groups) + int(los_left))
        s.update(tree=rest, los=los_left)
        try:
            self._adaptive_layer(acc, t, grid, mask, warnings, stats)
        finally:
            s.update(tree=tree, los=self.paths.los)

    # ------------------------------------------------------------ adaptive cells
    def _adaptive_layer(self, acc: "_Layers", t: int, grid: Grid, mask, warnings, stats) -> None:
        """Adaptive cell averaging, in bands of cell rows sized by ``tile_size`` corners.

        A band solves the corners of its rows plus one halo row of cells on each side,
        so that the cells next to the band are classified too (for the neighbour
        refinement); it keeps only its own rows, and the map does not depend on the band
        height."""
        ny, nx = grid.shape
        rows = max(1, self.tile_size // (nx + 1) - 3)
        for y0 in range(0, ny, rows):
            self._adaptive_band(acc, t, grid, ~mask, y0, min(ny, y0 + rows), warnings, stats)

    def _adaptive_band(self, acc: "_Layers", t: int, grid: Grid, live, y0: int, y1: int,
                       warnings, stats) -> None:
        ny, nx = grid.shape
        h = float(grid.cell_m)
        h0, h1 = max(0, y0 - 1), min(ny, y1 + 1)
        # Corner lattice (ny + 1, nx + 1); only corners of live cells (band and halo) are solved.
        cells_band = h0 * nx + np.flatnonzero(live[h0 * nx:h1 * nx])
        if not len(cells_band):
            return
        iy, ix = np.divmod(cells_band, nx)
        corner_ids = np.unique(np.concatenate([(iy + a) * (nx + 1) + (ix + b)
                                               for a in (0, 1) for b in (0, 1)]))
        cy, cx = np.divmod(corner_ids, nx + 1)
        corners = np.stack([grid.x[0] - h / 2 + cx * h, grid.y[0] - h / 2 + cy * h,
                            np.full(len(cx), grid.height_m)], axis=1)
        _SHARED["points"] = corners
        results = _run_tasks(_points_task, _chunks(len(corners), self.tile_size), self.workers)
        keys, cells, powers = [], [], []
        for rx, key, a, _, warn, st in results:
            warnings.update(warn)
            _merge_stats(stats, st)
            keys.append(key)
            cells.append(corner_ids[rx])
            powers.append(np.abs(a) ** 2)
        key = np.concatenate(keys)
        corner = np.concatenate(cells)
        p = np.concatenate(powers)
        # Each corner is shared by up to four cells (those of the band and its halo).
        ky, kx = np.divmod(corner, nx + 1)
        key4, cell4, p4 = [], [], []
        for a in (0, 1):
            for b in (0, 1):
                cyy, cxx = ky - a, kx - b
                ok = (cyy >= h0) & (cyy < h1) & (cxx >= 0) & (cxx < nx)
                c = cyy[ok] * nx + cxx[ok]
                ok2 = live[c]
                key4.append(key[ok][ok2])
                cell4.append(c[ok2])
                p4.append(p[ok][ok2])
        key4, cell4, p4 = np.concatenate(key4), np.concatenate(cell4), np.concatenate(p4)
        n_cells = ny * nx
        pair = (key4 + 1) * n_cells + cell4
        uniq, inv = np.unique(pair, return_inverse=True)
        count = np.bincount(inv.reshape(-1), minlength=len(uniq))
        total = np.bincount(inv.reshape(-1), weights=p4, minlength=len(uniq))
        pair_key, pair_cell = uniq // n_cells - 1, uniq % n_cells
        full = count == 4
        # A candidate reaching all four corners with powers spread over more than
        # refine_db (a diffracted field in its transition zone, a path close to the
        # transmitter) is refined too, its field evaluated at every sub-sample point.
        p_max = np.full(len(uniq), -np.inf)
        p_min = np.full(len(uniq), np.inf)
        np.maximum.at(p_max, inv.reshape(-1), p4)
        np.minimum.at(p_min, inv.reshape(-1), p4)
        steep = full & (p_max > p_min * 10.0 ** (self.refine_db / 10.0))
        full &= ~steep
        # Refine the (candidate, cell) pairs that reach only some corners, and the
        # neighbours of those cells where the candidate reaches no corner (the ends of
        # footprint slivers narrower than a cell).
        part = np.flatnonzero(~full & ~steep)
        pair_key, pair_cell, part = _dilate(pair_key, pair_cell, part, grid.shape, live)
        every = _diffracted(_SHARED["tree"], pair_key)
        every[np.flatnonzero(steep)] = True
        part = np.concatenate([part, np.flatnonzero(steep)])
        own = (pair_cell >= y0 * nx) & (pair_cell < y1 * nx)     # this band's rows only
        full = np.flatnonzero(full & own[:len(full)])
        part = part[own[part]]
        steep_own = np.flatnonzero(steep & own[:len(steep)])
        stats["cells_x_candidates_steep"] = (stats.get("cells_x_candidates_steep", 0)
                                             + len(steep_own))
        contrib_key, contrib_cell, contrib = [pair_key[full]], [pair_cell[full]], [total[full] / 4]
        stats["cells_x_candidates_full"] = stats.get("cells_x_candidates_full", 0) + len(full)
        stats["cells_x_candidates_refined"] = (stats.get("cells_x_candidates_refined", 0)
                                               + len(part))
        if len(part):
            k = self.sub_samples
            k2 = k * k
            _SHARED.update(grid=grid, k=k, pair_key=pair_key[part], pair_cell=pair_cell[part],
                           pair_every=every[part])
            results = _run_tasks(_pairs_task, _chunks(len(part), max(1, PAIR_CHUNK // k2)),
                                 self.workers)
            for cells, kk, count, p, warn, st in results:
                warnings.update(warn)
                _merge_stats(stats, st)
                contrib_key.append(kk)
                contrib_cell.append(cells)
                contrib.append(p * count / k2)
        ck, cc, cv = (np.concatenate(contrib_key), np.concatenate(contrib_cell),
                      np.concatenate(contrib))
        # One contribution per (candidate, cell).
        uniq, inv = np.unique((ck + 1) * n_cells + cc, return_inverse=True)
        value = np.bincount(inv.reshape(-1), weights=cv, minlength=len(uniq))
        ck, cc = uniq // n_cells - 1, uniq % n_cells
        np.add.at(acc.power[t], cc, value)
        np.add.at(acc.counts[t], cc, 1)
        acc.strongest_update(t, cc, value, ck, _SHARED["tree"])


def _diffracted(tree: PathTree, key: IntArray) -> npt.NDArray[np.bool_]:
    """(len(key),) whether each candidate key (-1: LOS) has a diffraction."""
    group = np.searchsorted(tree.offsets, key, side="right") - 1
    flags = np.array([g[2] is None for g in tree.groups] + [False], dtype=bool)
    return flags[group].copy()      # group -1 (LOS) reads the final False


def _dilate(pair_key: IntArray, pair_cell: IntArray, part: IntArray, shape: tuple[int, int],
            live: npt.NDArray[np.bool_]) -> tuple[IntArray, IntArray, IntArray]:
    """Add to the refined pairs ``part`` the 8 neighbours (live cells) of each refined cell,
    for the same candidate, that are not pairs yet; returns the extended pair arrays."""
    ny, nx = shape
    n_cells = ny * nx
    existing = (pair_key + 1) * n_cells + pair_cell
    ky, kx = np.divmod(pair_cell[part], nx)
    extra = []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            yy, xx = ky + dy, kx + dx
            ok = (yy >= 0) & (yy < ny) & (xx >= 0) & (xx < nx)
            c = yy[ok] * nx + xx[ok]
            ok2 = live[c]
            extra.append((pair_key[part][ok][ok2] + 1) * n_cells + c[ok2])
    extra = np.setdiff1d(np.concatenate(extra), existing) if extra else np.zeros(0, np.int64)
    start = len(pair_key)
    pair_key = np.concatenate([pair_key, extra // n_cells - 1])
    pair_cell = np.concatenate([pair_cell, extra % n_cells])
    return pair_key, pair_cell, np.concatenate([part, start + np.arange(len(extra))])


class _Layers:
    """Per-transmitter accumulators of a map: power, path counts, strongest path type."""

    def __init__(self, n_tx: int, n_cells: int) -> None:
        self.power = np.zeros((n_tx, n_cells))
        self.counts = np.zeros((n_tx, n_cells), dtype=np.int64)
        self.strongest = np.full((n_tx, n_cells), -1, dtype=np.int64)
        self.best_path = np.zeros((n_tx, n_cells))
        self.types: dict[str, int] = {}

    def strongest_update(self, t: int, cells: IntArray, p: FloatArray, key: IntArray,
                         tree: PathTree) -> None:
        """Record the type of the strongest contribution per cell (keys: candidate keys)."""
        if not len(p):
            return
        codes = _key_codes(key, tree, self.types)
        order = np.argsort(p, kind="stable")  # later (stronger) writes win
        better = p[order] > self.best_path[t, cells[order]]
        sel = order[better]
        self.best_path[t, cells[sel]] = p[sel]
        self.strongest[t, cells[sel]] = codes[sel]

    def finish(self, grid: Grid, frequency_hz: float, txs: FloatArray, mask, tx_power_dbm: float,
               noise_dbm: float, meta: dict) -> CoverageMap:
        with np.errstate(divide="ignore"):
            gain_db = 10.0 * np.log10(self.power)
        gain_db[:, mask] = -np.inf
        counts = np.where(np.isfinite(gain_db), self.counts, 0)
        strongest = np.where(np.isfinite(gain_db), self.strongest, -1)
        rx_dbm = gain_db + tx_power_dbm
        best = np.where(np.isfinite(gain_db).any(axis=0), np.argmax(gain_db, axis=0), -1)
        milliwatts = np.where(np.isfinite(rx_dbm), 10.0 ** (rx_dbm / 10.0), 0.0)
        signal = np.take_along_axis(milliwatts, np.maximum(best, 0)[None], axis=0)[0]
        noise = 10.0 ** (noise_dbm / 10.0) if np.isfinite(noise_dbm) else 0.0
        interference = milliwatts.sum(axis=0) - signal + noise
        with np.errstate(divide="ignore", invalid="ignore"):
            sinr = np.where(best >= 0, 10.0 * np.log10(signal / interference), -np.inf)
        shape, n_tx = grid.shape, len(txs)
        return CoverageMap(
            grid=grid, frequency_hz=frequency_hz, transmitters=txs,
            path_gain_db=gain_db.reshape((n_tx,) + shape),
            rx_power_dbm=rx_dbm.reshape((n_tx,) + shape),
            num_paths=counts.reshape((n_tx,) + shape),
            strongest=strongest.reshape((n_tx,) + shape),
            path_types=tuple(sorted(self.types, key=self.types.get)), mask=mask.reshape(shape),
            best_server=best.reshape(shape), sinr_db=sinr.reshape(shape), metadata=meta)


def _key_codes(key: IntArray, tree: PathTree, registry: dict[str, int]) -> IntArray:
    """Per candidate key (-1: LOS), the index in ``registry`` of its interaction string."""
    uniq, inverse = np.unique(key, return_inverse=True)
    offsets = tree.offsets
    codes = []
    for k in uniq:
        if k < 0:
            name = "LOS"
        else:
            g = int(np.searchsorted(offsets, k, side="right") - 1)
            row = tree.groups[g][1][k - offsets[g]]
            name = "".join(INTERACTION_LETTERS[int(c)] for c in row)
        codes.append(registry.setdefault(name, len(registry)))
    return np.asarray(codes, dtype=np.int64)[inverse.reshape(-1)]


def _mechanisms(solver: PathSolver) -> list[str]:
    out = ["LOS"] if solver.los else []
    if solver.max_num_reflections:
        out.append(f"reflection (up to {solver.max_num_reflections})")
    if solver.max_num_transmissions:
        out.append(f"transmission (up to {solver.max_num_transmissions})")
    if solver.max_num_diffractions:
        out.append(f"diffraction (up to {solver.max_num_diffractions}, "
                   f"{solver.diffraction_model}, lit region "
                   f"{'on' if solver.diffraction_lit_region else 'off'})")
    return out
