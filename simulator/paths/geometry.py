"""Frequency-free description of traced paths, shared by the geometric and physical stages.

:class:`PathGeometry` is what :meth:`raypath.simulator.paths.solver.PathSolver.trace` returns
and what :mod:`raypath.simulator.paths.field` evaluates at one or many frequencies:
per path the receiver, the interaction types, the primitives (faces, or wedges
for diffractions) and the interaction points. :class:`~raypath.simulator.scene.devices.Transmitter`
and :class:`~raypath.simulator.scene.devices.Receivers` carry the orientations and
antennas the physical stage needs.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class PathGeometry:
    """Frequency-free result of the geometric stage (fields as in
    :class:`raypath.simulator.paths.pathset.PathSet`; ``transmitters`` (1, 3) [m], given as
    (3,) or (1, 3))."""

    transmitters: FloatArray
    receivers: FloatArray
    rx: IntArray
    num_interactions: IntArray
    types: npt.NDArray[np.uint8]
    primitives: IntArray
    vertices: FloatArray
    stats: dict

    def __post_init__(self) -> None:
        object.__setattr__(self, "transmitters",
                           np.asarray(self.transmitters, dtype=np.float64).reshape(1, 3))

    @property
    def num_paths(self) -> int:
        return len(self.rx)

    def polyline(self) -> FloatArray:
        """(P, w + 2, 3) points per path: tx, interactions, rx, then rx repeated past the last."""
        return polyline(self.transmitters[0], self.receivers, self.rx, self.num_interactions,
                        self.vertices)

    def lengths(self) -> FloatArray:
        """Unfolded path lengths (P,) [m]."""
        return path_lengths(self.transmitters[0], self.receivers, self.rx, self.num_interactions,
                            self.vertices)

    def to_dict(self) -> dict:
        """Strict-JSON data: devices [m] and, per path, its receiver, interaction types
        (uint8 codes of :class:`~raypath.simulator.interactions.InteractionType`),
        primitives and vertices [m] up to its ``num_interactions``."""
        paths = [{"rx": int(self.rx[i]), "types": self.types[i, :n],
                  "primitives": self.primitives[i, :n], "vertices": self.vertices[i, :n]}
                 for i, n in enumerate(int(k) for k in self.num_interactions)]
        return json_compatible({"transmitters": self.transmitters,
                                "receivers": self.receivers, "paths": paths})

    def save(self, path: str | Path) -> Path:
        """Write ``.npz`` (every array under its attribute name) or ``.json``
        (:meth:`to_dict`); returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            buf = io.BytesIO()
            np.savez_compressed(buf, transmitters=self.transmitters, receivers=self.receivers,
                                rx=self.rx, num_interactions=self.num_interactions,
                                types=self.types, primitives=self.primitives,
                                vertices=self.vertices)
            write_atomic(path, buf.getvalue())
        elif suffix == ".json":
            write_atomic(path, json_bytes(self.to_dict()))
        else:
            raise RaypathError(f"unknown path-geometry format {suffix or 'without suffix'!r} "
                               f"for {path}: use .npz or .json")
        return path


def polyline(tx: FloatArray, rx: FloatArray, r: IntArray, n: IntArray, v: FloatArray) -> FloatArray:
    """(P, w + 2, 3) polyline per path: tx, interactions, rx, then rx repeated (masked)."""
    p, w = v.shape[0], v.shape[1]
    poly = np.empty((p, w + 2, 3))
    poly[:, 0] = tx
    poly[:, 1:-1] = v
    poly[:, -1] = rx[r]
    after = np.arange(w + 2)[None, :] > n[:, None]   # slots past the last interaction: receiver
    return np.where(after[..., None], rx[r][:, None, :], poly)


def path_lengths(tx: FloatArray, rx: FloatArray, r: IntArray, n: IntArray, v: FloatArray) -> FloatArray:
    """Unfolded lengths (P,) [m] of the polylines of :func:`polyline`."""
    if len(r) == 0:
        return np.zeros(0)
    return np.linalg.norm(np.diff(polyline(tx, rx, r, n, v), axis=1), axis=2).sum(axis=1)
