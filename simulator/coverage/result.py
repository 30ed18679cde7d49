"""The immutable result of a coverage map: per-transmitter layers, best server, SINR."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from raypath.simulator.coverage.grid import Grid

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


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
