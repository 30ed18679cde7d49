"""Receiver tiling: receivers grouped in cells of a regular grid, with bounding spheres.

The beam screens of the image method and of diffraction test candidates against
whole tiles (one sphere each) before they test single receivers, and the coverage
solver hands tiles of grid points to its workers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

RECEIVERS_PER_TILE = 32
"""Target receivers per tile of the beam screen."""


@dataclass(frozen=True)
class ReceiverTiles:
    """Receivers grouped in grid cells: ``order`` (N,) sorted by tile, ``starts``/``counts``
    (T,) into ``order``, bounding spheres ``centre`` (T, 3), ``radius`` (T,) [m]."""

    order: IntArray
    starts: IntArray
    counts: IntArray
    centre: FloatArray
    radius: FloatArray


def receiver_tiles(rx: FloatArray, per_tile: int = RECEIVERS_PER_TILE) -> ReceiverTiles:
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
    return ReceiverTiles(order, starts, counts, centre, radius)


def tile_pairs(c_s: IntArray, t_s: IntArray, tiles: ReceiverTiles) -> tuple[IntArray, IntArray]:
    """All (candidate, receiver) pairs of the (candidate, tile) pairs ``(c_s, t_s)``."""
    counts = tiles.counts[t_s]
    total = int(counts.sum())
    cidx = np.repeat(c_s, counts)
    shift = tiles.starts[t_s] - np.cumsum(counts) + counts
    ridx = tiles.order[np.arange(total) + np.repeat(shift, counts)]
    return cidx, ridx
