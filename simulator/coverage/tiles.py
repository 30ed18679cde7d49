"""Maps in tiles: a map rebuilt from its ``coverage.npz``, and bands of rows joined.

A plane grid's bands of rows (:meth:`~raypath.simulator.coverage.grid.Grid.rows`) are
computed apart (``raypath coverage --tile K/N``, batch tiles on several workers) and
joined here into the map of the whole grid, equal to it bit for bit for points cell
averaging: every cell's value depends only on its own points.
"""

from __future__ import annotations

import io
import json
from typing import Sequence

import numpy as np

from raypath.simulator.coverage.grid import Grid
from raypath.simulator.coverage.result import CoverageMap, canonical_types


def read_map_npz(data: bytes) -> CoverageMap:
    """The map a ``coverage.npz`` holds (written by
    :func:`raypath.simulator.io.coverage_io.coverage_npz_bytes`)."""
    with np.load(io.BytesIO(data)) as z:
        cell, height = float(z["cell_m"]), float(z["height_m"])
        grid = Grid(points=z["points"], shape=tuple(z["mask"].shape), x=z["x"], y=z["y"],
                    height_m=None if np.isnan(height) else height,
                    cell_m=None if np.isnan(cell) else cell)
        return CoverageMap(grid=grid, frequency_hz=float(z["frequency_hz"]),
                           transmitters=z["transmitters"], path_gain_db=z["path_gain_db_per_tx"],
                           rx_power_dbm=z["rx_power_dbm_per_tx"], num_paths=z["num_paths"],
                           strongest=z["strongest"], path_types=tuple(z["path_types"].tolist()),
                           mask=z["mask"], best_server=z["best_server"], sinr_db=z["sinr_db"],
                           metadata=json.loads(str(z["metadata"])))


def join_rows(parts: Sequence[CoverageMap]) -> CoverageMap:
    """One map from bands of rows of a plane grid, in order (batch tiles): equal, bit for
    bit, to the map of the whole grid (:meth:`Grid.rows` keeps the cell centres)."""
    first = parts[0]
    grid = Grid(points=np.concatenate([p.grid.points for p in parts]),
                shape=(sum(p.grid.shape[0] for p in parts), first.grid.shape[1]),
                x=first.grid.x, y=np.concatenate([p.grid.y for p in parts]),
                height_m=first.grid.height_m, cell_m=first.grid.cell_m)

    def rows(name: str, axis: int):
        return np.concatenate([getattr(p, name) for p in parts], axis=axis)

    types = canonical_types({t for p in parts for t in p.path_types})
    code = {t: k for k, t in enumerate(types)}
    strongest = []
    for p in parts:  # each tile's codes index its own path_types
        recode = np.array([code[t] for t in p.path_types] or [0], dtype=np.int64)
        strongest.append(np.where(p.strongest >= 0, recode[np.maximum(p.strongest, 0)], -1))

    seconds = sum(float(p.metadata.get("seconds", 0.0)) for p in parts)
    return CoverageMap(grid=grid, frequency_hz=first.frequency_hz,
                       transmitters=first.transmitters, path_gain_db=rows("path_gain_db", 1),
                       rx_power_dbm=rows("rx_power_dbm", 1), num_paths=rows("num_paths", 1),
                       strongest=np.concatenate(strongest, axis=1), path_types=types,
                       mask=rows("mask", 0), best_server=rows("best_server", 0),
                       sinr_db=rows("sinr_db", 0),
                       metadata={**first.metadata, "seconds": seconds, "tiles": len(parts)})
