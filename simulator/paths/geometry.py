"""Frequency-free description of traced paths, shared by the geometric and physical stages.

:class:`PathGeometry` is what :meth:`raypath.simulator.paths.solver.PathSolver.trace` returns
and what :mod:`raypath.simulator.paths.field` evaluates at one or many frequencies:
per path the receiver, the interaction types, the primitives (faces, or wedges
for diffractions) and the interaction points. :class:`Transmitter` and
:class:`Receivers` carry the orientations and antennas the physical stage needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from raypath.physics.antennas import Antenna

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Transmitter:
    """A transmitter: position [m], orientation (alpha, beta, gamma) [rad], antenna."""

    position: tuple[float, float, float]
    orientation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    antenna: Antenna = field(default_factory=Antenna)


@dataclass(frozen=True)
class Receivers:
    """Receivers sharing one orientation and antenna: positions (n, 3) [m]."""

    positions: FloatArray
    orientation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    antenna: Antenna = field(default_factory=Antenna)


@dataclass(frozen=True, eq=False)
class PathGeometry:
    """Frequency-free result of the geometric stage (fields as in :class:`raypath.simulator.paths.pathset.PathSet`)."""

    transmitter: FloatArray
    receivers: FloatArray
    rx: IntArray
    num_interactions: IntArray
    types: npt.NDArray[np.uint8]
    primitives: IntArray
    vertices: FloatArray
    stats: dict

    @property
    def num_paths(self) -> int:
        return len(self.rx)

    def polyline(self) -> FloatArray:
        """(P, w + 2, 3) points per path: tx, interactions, rx, then rx repeated past the last."""
        return polyline(self.transmitter, self.receivers, self.rx, self.num_interactions,
                        self.vertices)

    def lengths(self) -> FloatArray:
        """Unfolded path lengths (P,) [m]."""
        return path_lengths(self.transmitter, self.receivers, self.rx, self.num_interactions,
                            self.vertices)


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
