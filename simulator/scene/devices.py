"""Radio devices: a transmitter and a set of receivers, with orientations and antennas.

Positions are in metres; orientations are Sionna RT's (alpha, beta, gamma) rotations
[rad] about z, y and x (:func:`raypath.physics.antennas.rotation_matrix`); antennas
are :class:`raypath.physics.antennas.Antenna` (isotropic V-polarised by default).
The geometric stage uses only the positions; the physical stage the orientations and
antennas too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from raypath.physics.antennas import Antenna

FloatArray = npt.NDArray[np.float64]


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
