"""Exact area-averaged coverage cells from lit regions (``cell_average="area"``).

Every reflection/transmission candidate of the path tree gets its exact lit region on
the grid plane (:func:`raypath.simulator.coverage.lit_regions.lit_polygons`: the unfolded beam through
its faces minus the shadows of the unfolded occluders), rasterised to cells with lit
area fractions (:func:`raypath.simulator.coverage.lit_regions.rasterise`). No receiver point is traced
and no ray is cast; the field is evaluated only where the candidate is known to arrive:

- a cell lit in full gets the mean of the path powers at its four corners (the
  trapezoidal rule), or, when the corner powers spread over more than ``refine_db``
  (cells next to the transmitter), the mean over ``k x k`` sub-cell centres;
- a partly lit cell gets its lit fraction times the path power at the centroid of
  its lit part.

So a cell's value is the area average of the incoherent path power over the cell,
which is what a cell-averaged radio map estimates, without sampling the visibility
boundaries (a footprint narrower than a cell is not missed). Candidates with edge
diffractions and candidates whose source image lies on the grid plane (their rays run
inside it; e.g. vertical-wall reflections with the transmitter at the grid height) go
through the adaptive point method (:meth:`CoverageSolver._adaptive_layer`), with the
same tree and the same accumulators.

The work is split into tasks of :data:`CANDIDATES_PER_TASK` candidates (lit regions,
cells and field in one task, on the forked workers when there are several), so memory
follows the task. An evaluation point where a path degenerates (two of its vertices
coincide: a grid corner on the line where two of its faces meet) has no field and is
left out of its cell's mean (``stats["area_degenerate_points"]``).
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

from raypath.simulator.coverage.evaluation import field_at, keyed_geometry
from raypath.simulator.coverage.lit_regions import (LitCells, lit_polygons, rasterise,
                                                    scene_pieces)
from raypath.simulator.paths.candidates import plane_crossing
from raypath.simulator.tasks import SHARED, chunks, merge_stats, run_tasks

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

DEGENERATE_TOLERANCE = 1e-9
"""Relative (to the scene size) segment length below which an evaluated path is
degenerate (no field)."""
POINTS_PER_CHUNK = 1 << 17
"""(candidate, point) path evaluations per physical-stage call (bounds memory)."""

CANDIDATES_PER_TASK = 4096
"""Candidates whose lit regions one task computes (the unit of work of the workers)."""


def lit_cells(tree, tx: FloatArray, los: bool, grid, stats: dict | None = None,
              workers: int = 1) -> tuple[LitCells, IntArray, list, bool]:
    """Lit cells of every candidate of ``tree`` that the lit-region method handles, in
    tasks of :data:`CANDIDATES_PER_TASK` candidates (on ``workers`` forked processes).

    Returns the cells (``candidate`` holds candidate keys, -1 for the line of sight),
    then the keys per group left to the point method (list of (group, local indices)),
    and whether the line of sight is left to it."""
    parts, left, los_left = _tasks(tree, tx, los, grid, None, stats, workers)
    cells = [p[0] for p in parts]
    cat = LitCells(*(np.concatenate([getattr(c, a) for c in cells]) if cells else
                     np.zeros((0, 2) if a == "centroid" else 0,
                              bool if a == "full" else float if a in ("fraction", "centroid")
                              else np.int64)
                     for a in ("candidate", "cell", "fraction", "centroid", "full")))
    keys = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, np.int64)
    return cat, keys, left, los_left


def area_contributions(scene, tree, tx: FloatArray, los: bool, grid, mask, frequency_hz: float,
                       surface_model: str, k: int, refine_db: float, stats: dict,
                       warnings: set, workers: int = 1):
    """Per-(candidate, cell) area-averaged powers of the lit-region candidates, computed
    task by task (lit regions, then the field, in the same task: memory follows the
    task): ``(cell (N,), key (N,), value (N,))`` per task, the candidates left to the
    point method per group and whether the line of sight is left to it."""
    field = (scene, mask, frequency_hz, surface_model, k, refine_db)
    parts, left, los_left = _tasks(tree, tx, los, grid, field, stats, workers)
    for _, _, _, warn in parts:
        warnings.update(warn)
    return [p[:3] for p in parts], left, los_left


def _tasks(tree, tx, los, grid, field, stats, workers):

    units = [(-1, 0, 1)] if los else []
    for g, (faces, _, images) in enumerate(tree.groups):
        units += [(g, c0, min(len(faces), c0 + CANDIDATES_PER_TASK))
                  for c0 in range(0, len(faces), CANDIDATES_PER_TASK)]
    scene_pieces(tree.geometry)                 # built once, before any fork
    SHARED["lit_args"] = (tree, np.asarray(tx, np.float64), grid, field)
    try:
        results = run_tasks(_lit_task, units, workers)
    finally:
        SHARED.pop("lit_args", None)
    left: dict[int, list[IntArray]] = {}
    los_left = False
    parts = []
    for (g, c0, _), (out, degenerate, st) in zip(units, results):
        if stats is not None:
            merge_stats(stats, st)
        if g < 0:
            los_left = bool(len(degenerate))
        elif len(degenerate):
            left.setdefault(g, []).append(c0 + degenerate)
        parts.append(out)
    return parts, [(g, np.concatenate(v)) for g, v in sorted(left.items())], los_left


def _lit_task(unit: tuple[int, int, int]) -> tuple[tuple, IntArray, dict]:
    """Candidates ``c0:c1`` of group ``g`` (-1: the line of sight): their lit cells and
    keys, or, given the field arguments, their cells, keys, values and warnings; a group
    with diffractions is left whole to the point method (all reported degenerate)."""

    tree, tx, grid, field = SHARED["lit_args"]
    g, c0, c1 = unit
    geometry = tree.geometry
    h = float(grid.cell_m)
    ny, nx = grid.shape
    x0, y0 = grid.x[0] - h / 2, grid.y[0] - h / 2
    rect = (x0, y0, x0 + nx * h, y0 + ny * h)
    stats: dict = {}
    z0 = np.zeros(0, np.int64)
    if g < 0:
        faces, types, images = np.zeros((1, 0), np.int64), np.zeros((1, 0), np.uint8), None
        offset = -1
    else:
        faces, types, images = tree.groups[g]
        offset = tree.offsets[g] + c0
        if images is None:                      # edge diffractions: point method
            empty = LitCells(z0, z0, np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool))
            out = (z0, z0, np.zeros(0), set()) if field else (empty, z0)
            return out, np.arange(c1 - c0), stats
        faces, types, images = faces[c0:c1], types[c0:c1], images[c0:c1]
    t0 = time.perf_counter()
    polys, degenerate = lit_polygons(scene_pieces(geometry), geometry.normal, geometry.offset,
                                     tx, faces, types, images, float(grid.height_m), rect,
                                     geometry.scale, stats=stats)
    cells = rasterise(polys, x0, y0, h, grid.shape)
    key = np.full(len(cells.cell), -1, np.int64) if g < 0 else offset + cells.candidate
    t1 = time.perf_counter()
    stats["lit_regions_s"] = t1 - t0
    if field is None:
        return (cells, key), np.flatnonzero(degenerate), stats
    scene, mask, frequency_hz, surface_model, k, refine_db = field
    live = ~mask[cells.cell]
    cells = LitCells(cells.candidate[live], cells.cell[live], cells.fraction[live],
                     cells.centroid[live], cells.full[live])
    warnings: set = set()
    value = cell_values(scene, tree, tx, cells, key[live], grid, frequency_hz, surface_model,
                        k, refine_db, stats, warnings)
    stats["area_field_s"] = time.perf_counter() - t1
    return (cells.cell, key[live], value, warnings), np.flatnonzero(degenerate), stats


def path_powers(scene, tree, tx: FloatArray, key: IntArray, points: FloatArray,
                frequency_hz: float, surface_model: str, stats: dict, warnings: set,
                workers: int = 1) -> FloatArray:
    """``|a|^2`` (N,) of the path of candidate ``key[i]`` (-1: LOS) to ``points[i]`` (N, 3),
    for pairs known to be valid (interaction points by back-tracking from the images,
    without validation or occlusion tests), in chunks of :data:`POINTS_PER_CHUNK`, on
    ``workers`` forked processes when there are several chunks."""

    bounds = chunks(len(key), POINTS_PER_CHUNK)
    if workers > 1 and len(bounds) > 1:
        SHARED.update(area_args=(scene, tree, tx, key, points, frequency_hz, surface_model))
        try:
            results = run_tasks(_powers_task, bounds, workers)
        finally:
            SHARED.pop("area_args", None)
        for _, warn, st in results:
            warnings.update(warn)
            merge_stats(stats, st)
        return np.concatenate([r[0] for r in results]) if results else np.zeros(0)
    out = np.zeros(len(key))
    for c0, c1 in bounds:
        out[c0:c1] = _chunk_powers(scene, tree, tx, key[c0:c1], points[c0:c1], frequency_hz,
                                   surface_model, stats, warnings)
    return out


def _powers_task(bounds: tuple[int, int]) -> tuple:

    scene, tree, tx, key, points, f, model = SHARED["area_args"]
    stats: dict = {}
    warnings: set = set()
    p = _chunk_powers(scene, tree, tx, key[bounds[0]:bounds[1]], points[bounds[0]:bounds[1]],
                      f, model, stats, warnings)
    return p, warnings, stats


def _chunk_powers(scene, tree, tx, k, pts, frequency_hz, surface_model, stats, warnings):
    """:func:`path_powers` of one chunk."""

    out = np.zeros(len(k))
    offsets = tree.offsets
    group = np.searchsorted(offsets, k, side="right") - 1
    parts, order = [], []
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        order.append(sel)
        if g < 0:
            parts.append((sel, np.zeros((len(sel), 0), np.int64),
                          np.zeros((len(sel), 0), np.uint8), np.zeros((len(sel), 0, 3)),
                          np.full(len(sel), -1, np.int64)))
            continue
        faces, types, images = tree.groups[g]
        local = k[sel] - offsets[g]
        j = faces.shape[1]
        verts = np.empty((len(sel), j, 3))
        p = pts[sel]
        for i in range(j - 1, -1, -1):
            p, _ = plane_crossing(tree.geometry, faces[local, i], p, images[local, i + 1])
            verts[:, i] = p
        parts.append((sel, faces[local], types[local], verts, k[sel]))
    # Points on degenerate geometry (the path runs through the line where two of its faces
    # meet: two vertices coincide) have no field; they are reported as NaN.
    tol = DEGENERATE_TOLERANCE * tree.geometry.scale
    good_parts = []
    for sel, f, t, v, kk in parts:
        poly = np.concatenate([np.broadcast_to(tx, (len(sel), 1, 3)), v, pts[sel][:, None]], 1)
        ok = np.all(np.linalg.norm(np.diff(poly, axis=1), axis=2) > tol, axis=1)
        ok &= np.all(np.isfinite(v.reshape(len(sel), -1)), axis=1)
        out[sel[~ok]] = np.nan
        good_parts.append((sel[ok], f[ok], t[ok], v[ok], kk[ok]))
    if sum(len(g[0]) for g in good_parts):
        geom, _ = keyed_geometry(tx, pts, good_parts, stats)
        a, warn = field_at(scene, geom, tx, frequency_hz, surface_model)
        warnings.update(warn)
        out[np.concatenate([g[0] for g in good_parts])] = np.abs(a) ** 2
    stats["area_degenerate_points"] = (stats.get("area_degenerate_points", 0)
                                       + int(np.isnan(out).sum()))
    return out


def cell_values(scene, tree, tx: FloatArray, cells: LitCells, key: IntArray, grid,
                frequency_hz: float, surface_model: str, k: int, refine_db: float,
                stats: dict, warnings: set, workers: int = 1) -> FloatArray:
    """Area-averaged power per (candidate, cell) of ``cells`` (see module)."""
    h = float(grid.cell_m)
    ny, nx = grid.shape
    x0, y0 = grid.x[0] - h / 2, grid.y[0] - h / 2
    z = float(grid.height_m)
    value = np.zeros(len(key))
    full = np.flatnonzero(cells.full)
    part = np.flatnonzero(~cells.full)
    if len(part):
        pts = np.concatenate([cells.centroid[part], np.full((len(part), 1), z)], axis=1)
        p = path_powers(scene, tree, tx, key[part], pts, frequency_hz, surface_model, stats,
                        warnings, workers)
        value[part] = cells.fraction[part] * np.nan_to_num(p, nan=0.0)
    stats["cells_x_candidates_partial"] = stats.get("cells_x_candidates_partial", 0) + len(part)
    stats["cells_x_candidates_full"] = stats.get("cells_x_candidates_full", 0) + len(full)
    if not len(full):
        return value
    iy, ix = np.divmod(cells.cell[full], nx)
    corner = np.stack([(iy + a) * (nx + 1) + ix + b for a in (0, 1) for b in (0, 1)], axis=1)
    pair = (key[full, None] + 1) * ((ny + 1) * (nx + 1)) + corner          # (n, 4)
    uniq, inv = np.unique(pair, return_inverse=True)
    u_key = uniq // ((ny + 1) * (nx + 1)) - 1
    cy, cx = np.divmod(uniq % ((ny + 1) * (nx + 1)), nx + 1)
    pts = np.stack([x0 + cx * h, y0 + cy * h, np.full(len(uniq), z)], axis=1)
    p = path_powers(scene, tree, tx, u_key, pts, frequency_hz, surface_model, stats, warnings,
                    workers)
    p4 = p[inv.reshape(-1, 4)]
    # a corner on degenerate geometry is left out of its cells' means
    value[full] = _nanmean_rows(p4)
    steep = np.max(np.nan_to_num(p4, nan=0.0), axis=1) > \
        np.min(np.where(np.isnan(p4), np.inf, p4), axis=1) * 10.0 ** (refine_db / 10.0)
    stats["cells_x_candidates_steep"] = (stats.get("cells_x_candidates_steep", 0)
                                         + int(steep.sum()))
    if k > 1 and steep.any():
        rows = full[steep]
        sub = grid.cell_sub_points(cells.cell[rows], k)
        ps = path_powers(scene, tree, tx, np.repeat(key[rows], k * k), sub, frequency_hz,
                         surface_model, stats, warnings, workers)
        value[rows] = _nanmean_rows(ps.reshape(-1, k * k))
    return value


def _nanmean_rows(p: FloatArray) -> FloatArray:
    """Mean of each row over its non-NaN entries (0 for a row of NaN only)."""
    n = np.sum(~np.isnan(p), axis=1)
    return np.where(n > 0, np.nansum(p, axis=1) / np.maximum(n, 1), 0.0)
