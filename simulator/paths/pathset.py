"""The immutable result of the path solver: paths with named dimensions, masked, no sentinels.

Dimensions
----------
``rx``
    Receivers, in the order given to the solver (``receivers`` (num_rx, 3)).
``path``
    All paths of all receivers, sorted by receiver then delay; ``rx`` (num_paths,)
    says whose each path is.
``interaction``
    Interactions of a path in propagation order (transmitter side first), up to
    ``max_interactions``; ``interaction_mask`` (num_paths, max_interactions) marks
    the real ones. Entries outside the mask are zero and must not be read;
    :meth:`PathSet.masked` returns them as ``numpy.ma`` arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from raypath.simulator.interactions import INTERACTION_LETTERS
from raypath.simulator.io import paths_io

DIMS: dict[str, tuple[str, ...]] = {
    "rx": ("path",),
    "num_interactions": ("path",),
    "types": ("path", "interaction"),
    "primitives": ("path", "interaction"),
    "interaction_mask": ("path", "interaction"),
    "vertices": ("path", "interaction", "xyz"),
    "length_m": ("path",),
    "delay_s": ("path",),
    "a": ("path",),
    "jones": ("path", "pol_rx", "pol_tx"),
    "theta_t": ("path",), "phi_t": ("path",), "theta_r": ("path",), "phi_r": ("path",),
    "receivers": ("rx", "xyz"),
}
"""Named dimensions of every array of a :class:`PathSet`."""


@dataclass(frozen=True, eq=False)
class PathSet:
    """Paths from one transmitter to many receivers at one frequency.

    Attributes
    ----------
    frequency_hz : float
        Frequency [Hz] of ``a`` and ``jones``.
    transmitters : (1, 3) float64
        Transmitter position [m] (one transmitter per path set; given as (3,) or (1, 3)).
    receivers : (num_rx, 3) float64
        Receiver positions [m].
    rx : (num_paths,) int64
        Receiver index of each path.
    num_interactions : (num_paths,) int64
    types : (num_paths, max_interactions) uint8
        1 = "R" (specular reflection), 2 = "T" (transmission), 3 = "D" (edge
        diffraction); masked.
    primitives : (num_paths, max_interactions) int64
        Face ids (``Scene.faces``) for R and T, wedge ids (``Scene.wedges``) for D; masked.
    interaction_mask : (num_paths, max_interactions) bool
    vertices : (num_paths, max_interactions, 3) float64
        Interaction points [m]; masked.
    length_m : (num_paths,) float64
        Unfolded path length [m].
    delay_s : (num_paths,) float64
        Propagation delay ``length_m / c`` [s].
    a : (num_paths,) complex128
        Path coefficient [1] (Sionna RT convention: includes lambda/(4 pi L), the
        interaction matrices and both antenna patterns, not ``exp(-j 2 pi f tau)``).
    jones : (num_paths, 2, 2) complex128
        Polarimetric transfer matrix [1], ``lambda/(4 pi L) M`` with ``M`` the
        product of the interaction matrices, in the (theta_hat, phi_hat) bases of the departure
        direction (columns) and of the arrival propagation direction (rows).
    theta_t, phi_t : (num_paths,) float64
        Angles of departure [rad] (zenith, azimuth) in the world frame.
    theta_r, phi_r : (num_paths,) float64
        Angles of arrival [rad]: direction from the receiver towards the incoming wave.
    metadata : dict
        Solver settings, scene name and hash, antennas, warnings.
    """

    frequency_hz: float
    transmitters: npt.NDArray[np.float64]
    receivers: npt.NDArray[np.float64]
    rx: npt.NDArray[np.int64]
    num_interactions: npt.NDArray[np.int64]
    types: npt.NDArray[np.uint8]
    primitives: npt.NDArray[np.int64]
    interaction_mask: npt.NDArray[np.bool_]
    vertices: npt.NDArray[np.float64]
    length_m: npt.NDArray[np.float64]
    delay_s: npt.NDArray[np.float64]
    a: npt.NDArray[np.complex128]
    jones: npt.NDArray[np.complex128]
    theta_t: npt.NDArray[np.float64]
    phi_t: npt.NDArray[np.float64]
    theta_r: npt.NDArray[np.float64]
    phi_r: npt.NDArray[np.float64]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "transmitters",
                           np.asarray(self.transmitters, dtype=np.float64).reshape(1, 3))
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = np.array(v)          # own copy, then frozen
                v.flags.writeable = False
                object.__setattr__(self, f.name, v)

    dims = DIMS

    @property
    def num_paths(self) -> int:
        return len(self.rx)

    @property
    def num_rx(self) -> int:
        return len(self.receivers)

    @property
    def max_interactions(self) -> int:
        return self.types.shape[1]

    @property
    def gain_db(self) -> npt.NDArray[np.float64]:
        """Path gain ``10 log10 |a|^2`` [dB]; -inf for an exactly zero coefficient."""
        with np.errstate(divide="ignore"):
            return 10.0 * np.log10(np.abs(self.a) ** 2)

    def interaction_letters(self, i: int) -> list[str]:
        """Interaction codes of path ``i``, e.g. ``["R", "T"]``; ``[]`` for line of sight."""
        return [INTERACTION_LETTERS[int(t)] for t in self.types[i, :self.num_interactions[i]]]

    def masked(self, name: str) -> np.ma.MaskedArray:
        """A per-interaction array (``types``, ``primitives``, ``vertices``) as ``numpy.ma``."""
        v = getattr(self, name)
        mask = ~self.interaction_mask
        if v.ndim == 3:
            mask = np.broadcast_to(mask[..., None], v.shape)
        return np.ma.MaskedArray(v, mask=mask)

    def of_rx(self, r: int) -> npt.NDArray[np.int64]:
        """Indices of the paths of receiver ``r``."""
        return np.flatnonzero(self.rx == r)

    def dense(self, name: str) -> np.ma.MaskedArray:
        """A per-path array laid out ``[rx, path]`` (padded, masked), like Sionna's tensors."""
        v = getattr(self, name)
        counts = np.bincount(self.rx, minlength=self.num_rx)
        width = int(counts.max()) if len(counts) and self.num_paths else 0
        out = np.zeros((self.num_rx, width) + v.shape[1:], dtype=v.dtype)
        mask = np.ones((self.num_rx, width) + v.shape[1:], dtype=bool)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]]) if self.num_rx else np.zeros(0, int)
        slot = np.arange(self.num_paths) - start[self.rx]
        out[self.rx, slot] = v
        mask[self.rx, slot] = False
        return np.ma.MaskedArray(out, mask=mask)

    def to_dict(self) -> dict:
        """The path set as strict-JSON data (the ``.json`` schema of
        :mod:`raypath.simulator.io.paths_io`: ``tx``, ``receivers``, one record per path)."""
        return paths_io.pathset_to_json(self)

    def save(self, path: str | Path) -> Path:
        """Write the path set by suffix: ``.json`` (:meth:`to_dict`), ``.npz`` (every array
        under its attribute name; :meth:`load` reads it back) or ``.csv`` (one row per
        path). Returns the path written."""
        paths_io.write_paths(self, path)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> "PathSet":
        """A path set saved as ``.npz`` by :meth:`save`."""
        return cls(**paths_io.read_paths_arrays(path))
