"""Receiver grids of coverage maps: plane grids of cells, point lists, and the cells
inside closed bodies (buildings), which maps mask."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import numpy.typing as npt

from raypath.simulator.errors import RaypathError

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

    def rows(self, start: int, stop: int) -> "Grid":
        """The plane grid's rows ``start`` .. ``stop - 1`` (the same cell centres, bit for
        bit: a band of a map computed apart, as batch tiles are)."""
        if not len(self.x):
            raise RaypathError("rows: only a plane grid has rows")
        ny, nx = self.shape
        if not 0 <= start < stop <= ny:
            raise RaypathError(f"rows {start}:{stop}: the grid has rows 0:{ny}")
        return Grid(points=self.points[start * nx:stop * nx], shape=(stop - start, nx), x=self.x,
                    y=self.y[start:stop], height_m=self.height_m, cell_m=self.cell_m)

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
