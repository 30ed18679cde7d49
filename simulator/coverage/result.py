"""The immutable result of a coverage map: per-transmitter layers, best server, SINR."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from raypath.simulator.coverage.grid import Grid
from raypath.simulator.io import coverage_io
from raypath.simulator.io.files import json_compatible, write_atomic

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def canonical_types(types) -> tuple[str, ...]:
    """Interaction strings in a fixed order (shortest first, then alphabetical), so a map's
    ``path_types`` and ``strongest`` codes do not depend on the order cells were solved in
    (a map joined from tiles equals the map solved in one piece)."""
    return tuple(sorted(types, key=lambda t: (len(t), t)))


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
    receivers : (num_cells, 3) float64
        The receiver points [m] (cell centres, row by row), a property of ``grid``.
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

    @property
    def receivers(self) -> FloatArray:
        """Receiver points (num_cells, 3) [m]: the grid's cell centres, row by row."""
        return self.grid.points

    def to_dict(self) -> dict:
        """The whole map as strict-JSON data: grid, transmitters, per-transmitter layers,
        best server and SINR (``-inf`` gains and absent SINR values become ``null``)."""
        g = self.grid
        return json_compatible({
            "frequency_hz": self.frequency_hz, "transmitters": self.transmitters,
            "grid": {"shape": list(g.shape), "x_m": g.x, "y_m": g.y, "height_m": g.height_m,
                     "cell_m": g.cell_m, "points_m": None if len(g.x) else g.points},
            "path_gain_db": self.path_gain_db, "rx_power_dbm": self.rx_power_dbm,
            "num_paths": self.num_paths, "strongest": self.strongest,
            "path_types": list(self.path_types), "mask": self.mask,
            "best_server": self.best_server, "sinr_db": self.sinr_db,
            "metadata": self.metadata})

    def save(self, path: str | Path, scene=None) -> Path:
        """Write the map: ``.npz`` (every layer, :func:`raypath.simulator.io.coverage_io.
        coverage_npz_bytes`), ``.png`` (the picture; ``scene`` adds building outlines),
        ``.json`` (:meth:`to_dict`), or, for a path without one of these suffixes, a folder
        with coverage.npz, coverage.png and summary.json (as ``raypath coverage --out``).
        Returns the path written."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            write_atomic(path, coverage_io.coverage_npz_bytes(self))
        elif suffix == ".png":
            write_atomic(path, coverage_io.coverage_png_bytes(self, scene))
        elif suffix == ".json":
            write_atomic(path, coverage_io.json_bytes(self.to_dict()))
        else:
            path.mkdir(parents=True, exist_ok=True)
            coverage_io.write_coverage(self, path, scene)
        return path
