"""Polygon booleans of the lit regions that cannot fail a map.

The lit regions (:mod:`raypath.simulator.coverage.lit_regions`) are built from GEOS
overlays (shapely): unions of a window's pieces, intersections of windows, differences
with shadows. In floating point GEOS can throw (``TopologyException: side location
conflict``) on nearly coincident edges, nearly degenerate rings and the lines and
points an intersection leaves behind. Here every overlay

1. keeps only the polygonal parts of its result (an intersection of two polygons that
   touch along an edge is a GeometryCollection with a line: that line covers no area,
   and a mixed-dimension input fails the next overlay);
2. runs in floating point first, vectorised over the whole batch (the fast path; almost
   every batch passes);
3. redoes a batch that threw one pair at a time, and a pair that throws again is
   repaired (``make_valid``, polygonal parts only) and overlaid with snap rounding on a
   grid of :data:`SNAP_GRID` times the scene size (GEOS' fixed-precision OverlayNG,
   robust by construction), then on a grid :data:`SNAP_COARSEN` times coarser;
4. reports a pair that still fails as failed, so that the caller hands its candidate to
   another method instead of failing the map.

Counts go to ``stats``: ``boolean_retries`` (pairs redone one at a time),
``boolean_snapped`` (pairs overlaid with snap rounding), ``boolean_failed`` (pairs
given up).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

SNAP_GRID = 1e-9
"""Snap-rounding grid of a repaired overlay, relative to the scene size (about a
micrometre on a 1 km city: far below a cell)."""
SNAP_COARSEN = 1e3
"""Factor by which the grid is coarsened for a second snap-rounding try."""

POLYGON, MULTIPOLYGON = 3, 6


def polygonal(geoms: np.ndarray) -> np.ndarray:
    """Only the polygonal parts of each geometry (a copy; Polygon and MultiPolygon kept
    as they are, lines and points dropped, an empty polygon where nothing is left)."""
    import shapely

    geoms = np.asarray(geoms, dtype=object)
    out = geoms.copy()
    kind = shapely.get_type_id(geoms)
    mixed = np.flatnonzero((kind != POLYGON) & (kind != MULTIPOLYGON))
    if not len(mixed):
        return out
    parts, part_of = shapely.get_parts(geoms[mixed], return_index=True)
    # a collection may nest collections; one more level covers what GEOS overlays return
    nested = np.flatnonzero(shapely.get_type_id(parts) == 7)
    if len(nested):
        sub, sub_of = shapely.get_parts(parts[nested], return_index=True)
        parts = np.concatenate([np.delete(parts, nested), sub])
        part_of = np.concatenate([np.delete(part_of, nested), part_of[nested][sub_of]])
    kind = shapely.get_type_id(parts)
    area = (kind == POLYGON) | (kind == MULTIPOLYGON)
    parts, part_of = parts[area], part_of[area]
    polys, poly_of = shapely.get_parts(parts, return_index=True)   # MultiPolygon -> Polygon
    poly_of = part_of[poly_of]
    keep = ~shapely.is_empty(polys)
    polys, poly_of = polys[keep], poly_of[keep]
    out[mixed] = shapely.Polygon()
    if len(polys):
        order = np.argsort(poly_of, kind="stable")
        polys, poly_of = polys[order], poly_of[order]
        owners, first, counts = np.unique(poly_of, return_index=True, return_counts=True)
        single = counts == 1
        out[mixed[owners[single]]] = polys[first[single]]
        multi = ~single
        if multi.any():
            rows = np.repeat(first[multi], counts[multi]) + (
                np.arange(int(counts[multi].sum()))
                - np.repeat(np.cumsum(counts[multi]) - counts[multi], counts[multi]))
            out[mixed[owners[multi]]] = shapely.multipolygons(
                polys[rows], indices=np.repeat(np.arange(int(multi.sum())), counts[multi]))
    return out


def overlay(op: Callable, a: np.ndarray, b: np.ndarray, scale: float,
            stats: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``op(a[i], b[i])`` for a shapely binary overlay ``op`` (``shapely.difference``,
    ``shapely.intersection``, ...) over arrays of (Multi)Polygons, polygonal parts only.

    Returns the results (an empty polygon for a failed pair) and a mask of the pairs
    that failed every try (see module)."""
    import shapely

    a = np.asarray(a, dtype=object)
    b = np.asarray(b, dtype=object)
    failed = np.zeros(len(a), dtype=bool)
    try:
        return polygonal(op(a, b)), failed
    except shapely.errors.GEOSException:
        pass
    out = np.empty(len(a), dtype=object)
    retries = snapped = 0
    for i in range(len(a)):              # a batch that threw: rare; its pairs alone
        retries += 1
        try:
            out[i] = op(a[i], b[i])
            continue
        except shapely.errors.GEOSException:
            pass
        snapped += 1
        result = _snapped(op, a[i], b[i], scale)
        if result is None:
            failed[i] = True
            out[i] = shapely.Polygon()
        else:
            out[i] = result
    if stats is not None:
        for name, n in (("boolean_retries", retries), ("boolean_snapped", snapped),
                        ("boolean_failed", int(failed.sum()))):
            stats[name] = stats.get(name, 0) + n
    return polygonal(out), failed


def union(geoms: np.ndarray, scale: float, stats: dict | None = None):
    """The union of ``geoms`` (polygonal parts only), or None where every try failed."""
    import shapely

    geoms = np.asarray(geoms, dtype=object)
    try:
        return polygonal(np.array([shapely.union_all(geoms)], dtype=object))[0]
    except shapely.errors.GEOSException:
        pass
    if stats is not None:
        stats["boolean_snapped"] = stats.get("boolean_snapped", 0) + 1
    fixed = polygonal(shapely.make_valid(geoms))
    for grid in _grids(scale):
        try:
            return polygonal(np.array([shapely.union_all(fixed, grid_size=grid)],
                                      dtype=object))[0]
        except shapely.errors.GEOSException:
            continue
    if stats is not None:
        stats["boolean_failed"] = stats.get("boolean_failed", 0) + 1
    return None


def _grids(scale: float) -> tuple[float, float]:
    g = SNAP_GRID * max(float(scale), 1e-300)
    return g, g * SNAP_COARSEN


def _snapped(op: Callable, a, b, scale: float):
    """``op(a, b)`` on repaired inputs with snap rounding (None when every grid fails)."""
    import shapely

    a, b = polygonal(shapely.make_valid(np.array([a, b], dtype=object)))
    for grid in _grids(scale):
        try:
            return op(a, b, grid_size=grid)
        except shapely.errors.GEOSException:
            continue
    return None
