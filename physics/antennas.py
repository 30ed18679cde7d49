"""Antenna patterns: isotropic, dipoles, 3GPP TR 38.901 element, user tables.

An antenna is a complex far-field pattern ``(C_theta, C_phi)`` over the zenith
and azimuth angles ``(theta, phi)`` of its local frame, in the spherical basis
``(theta_hat, phi_hat)``. It is built, as in Sionna RT 2.2, from a vertically
polarised amplitude pattern ``C(theta, phi) >= 0`` and a slant angle ``zeta``
(polarisation model 2 of 3GPP TR 38.901, eq. 7.3-4/7.3-5)::

    C_theta = cos(zeta) C,    C_phi = sin(zeta) C

with ``zeta = 0`` (V), ``pi/2`` (H), ``+pi/4`` ("+45") and ``-pi/4`` ("-45").

Conventions
-----------
- Angles [rad]; ``theta`` from +z, ``phi`` from +x towards +y. At the poles
  ``phi = 0`` (as Sionna's ``theta_phi_from_unit_vec``).
- Normalisation as Sionna RT: the isotropic pattern has ``C = 1``, the short
  dipole ``sqrt(1.5)|sin theta|``, the half-wave dipole
  ``sqrt(1.643)|cos(pi/2 cos theta) / sin theta|`` (Balanis eqs. 4-26a, 4-84),
  so ``|C|^2`` is the directive gain (linear).
- The default antenna, ``Antenna()``, is isotropic and vertically polarised:
  Sionna's ``PlanarArray(1, 1, pattern="iso", polarization="V")``.
- Orientation ``(alpha, beta, gamma)`` [rad] is Sionna's: rotation
  ``R = Rz(alpha) Ry(beta) Rx(gamma)`` from the antenna frame to the world.

References
----------
.. [1] 3GPP TR 38.901 V17.0.0, Table 7.3-1 and Section 7.3.2.
.. [2] C. A. Balanis, Antenna Theory, 2nd ed., 1997, eqs. 4-26a and 4-84.
.. [3] Sionna RT 2.2.0, ``sionna/rt/antenna_pattern.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
AmplitudePattern = Callable[[FloatArray, FloatArray], FloatArray]
Polarization = Literal["V", "H", "+45", "-45"]

SLANT_ANGLE_RAD: dict[str, float] = {"V": 0.0, "H": np.pi / 2, "+45": np.pi / 4, "-45": -np.pi / 4}
"""Slant angle zeta [rad] of each linear polarisation (0 = vertical)."""

SHORT_DIPOLE_GAIN = 1.5        # [1] directivity of a short dipole, Balanis eq. 4-31
HALF_WAVE_DIPOLE_GAIN = 1.643  # [1] directivity of a half-wave dipole, Balanis eq. 4-91
TR38901_THETA_3DB_RAD = np.deg2rad(65.0)   # Table 7.3-1
TR38901_PHI_3DB_RAD = np.deg2rad(65.0)     # Table 7.3-1
TR38901_SLA_V_DB = 30.0                    # Table 7.3-1
TR38901_A_MAX_DB = 30.0                    # Table 7.3-1
TR38901_G_MAX_DBI = 8.0                    # Table 7.3-1


def iso_pattern(theta: FloatArray, phi: FloatArray) -> FloatArray:
    """Isotropic amplitude pattern: ``C = 1``."""
    return np.ones(np.broadcast_shapes(np.shape(theta), np.shape(phi)))


def short_dipole_pattern(theta: FloatArray, phi: FloatArray) -> FloatArray:
    """Short (Hertzian) dipole along z: ``C = sqrt(1.5) |sin theta|`` [2]_."""
    return np.broadcast_to(np.sqrt(SHORT_DIPOLE_GAIN) * np.abs(np.sin(theta)),
                           np.broadcast_shapes(np.shape(theta), np.shape(phi))).copy()


def half_wave_dipole_pattern(theta: FloatArray, phi: FloatArray) -> FloatArray:
    """Half-wave dipole along z: ``C = sqrt(1.643) |cos(pi/2 cos theta) / sin theta|`` [2]_.

    On the axis (``sin theta = 0``) the pattern's limit 0 is returned (Sionna
    divides by 1 there, which also gives ``cos(pi/2) ~ 0``).
    """
    theta = np.asarray(theta, dtype=np.float64)
    s = np.sin(theta)
    safe = np.where(np.abs(s) < 1e-12, 1.0, s)
    c = np.sqrt(HALF_WAVE_DIPOLE_GAIN) * np.abs(np.cos(0.5 * np.pi * np.cos(theta)) / safe)
    c = np.where(np.abs(s) < 1e-12, 0.0, c)
    return np.broadcast_to(c, np.broadcast_shapes(theta.shape, np.shape(phi))).copy()


def tr38901_pattern(theta: FloatArray, phi: FloatArray) -> FloatArray:
    """3GPP TR 38.901 Table 7.3-1 element: 65 deg beamwidths, 8 dBi, 30 dB floors [1]_.

    ``A(theta, phi) = G_max - min(-(A_V + A_H), A_max)`` [dB] with
    ``A_V = -min(12 ((theta - 90 deg) / theta_3dB)^2, SLA_V)`` and
    ``A_H = -min(12 (phi / phi_3dB)^2, A_max)``; ``C = sqrt(10^(A/10))``.
    The boresight is +x (``theta = pi/2, phi = 0``).
    """
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.mod(np.asarray(phi, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    a_v = -np.minimum(12.0 * ((theta - np.pi / 2) / TR38901_THETA_3DB_RAD) ** 2, TR38901_SLA_V_DB)
    a_h = -np.minimum(12.0 * (phi / TR38901_PHI_3DB_RAD) ** 2, TR38901_A_MAX_DB)
    a_db = -np.minimum(-(a_v + a_h), TR38901_A_MAX_DB) + TR38901_G_MAX_DBI
    return np.sqrt(10.0 ** (a_db / 10.0))


class PatternRegistry:
    """Named amplitude patterns (explicit registration, no ``globals()`` lookup)."""

    def __init__(self) -> None:
        self._patterns: dict[str, AmplitudePattern] = {}

    def register(self, name: str, pattern: AmplitudePattern) -> None:
        if name in self._patterns:
            raise ValueError(f"antenna pattern {name!r} is already registered")
        self._patterns[name] = pattern

    def get(self, name: str) -> AmplitudePattern:
        try:
            return self._patterns[name]
        except KeyError:
            raise ValueError(f"unknown antenna pattern {name!r}; known: "
                             f"{', '.join(sorted(self._patterns))}") from None

    def names(self) -> list[str]:
        return sorted(self._patterns)


PATTERNS = PatternRegistry()
PATTERNS.register("iso", iso_pattern)
PATTERNS.register("dipole", short_dipole_pattern)
PATTERNS.register("hw_dipole", half_wave_dipole_pattern)
PATTERNS.register("tr38901", tr38901_pattern)


@dataclass(frozen=True)
class TablePattern:
    """A user pattern table: complex ``C_theta``, ``C_phi`` on a (theta, phi) grid.

    Bilinear interpolation in ``theta`` (clamped to the grid) and ``phi``
    (periodic over 2 pi).

    Attributes
    ----------
    theta_rad : (n_theta,) float64, increasing, within [0, pi]
    phi_rad : (n_phi,) float64, increasing, spanning less than 2 pi
    c_theta, c_phi : (n_theta, n_phi) complex128
        Field patterns [1] (``|C|^2`` = gain, linear) for both polarisations.
    """

    theta_rad: FloatArray
    phi_rad: FloatArray
    c_theta: ComplexArray
    c_phi: ComplexArray
    name: str = "table"
    """Where the table came from (a file name), for titles and metadata."""

    def __post_init__(self) -> None:
        th, ph = np.asarray(self.theta_rad, float), np.asarray(self.phi_rad, float)
        shape = (len(th), len(ph))
        for name in ("c_theta", "c_phi"):
            c = np.asarray(getattr(self, name), dtype=np.complex128)
            if c.shape != shape or not np.all(np.isfinite(c)):
                raise ValueError(f"{name} must be a finite {shape} table, got shape {c.shape}")
            object.__setattr__(self, name, c)
        if len(th) < 2 or np.any(np.diff(th) <= 0) or th[0] < 0 or th[-1] > np.pi + 1e-12:
            raise ValueError("theta_rad must be increasing within [0, pi] with >= 2 values")
        if len(ph) < 2 or np.any(np.diff(ph) <= 0) or ph[-1] - ph[0] >= 2 * np.pi:
            raise ValueError("phi_rad must be increasing, >= 2 values, spanning < 2 pi")
        object.__setattr__(self, "theta_rad", th)
        object.__setattr__(self, "phi_rad", ph)

    @classmethod
    def from_gain_db(cls, theta_rad, phi_rad, gain_theta_db, gain_phi_db) -> "TablePattern":
        """A table from gains [dBi] of both polarisations (zero phase)."""
        return cls(np.asarray(theta_rad, float), np.asarray(phi_rad, float),
                   np.sqrt(10.0 ** (np.asarray(gain_theta_db, float) / 10.0)).astype(complex),
                   np.sqrt(10.0 ** (np.asarray(gain_phi_db, float) / 10.0)).astype(complex))

    def __call__(self, theta: FloatArray, phi: FloatArray) -> tuple[ComplexArray, ComplexArray]:
        th, ph = self.theta_rad, self.phi_rad
        t = np.clip(np.asarray(theta, float), th[0], th[-1])
        i = np.clip(np.searchsorted(th, t, side="right") - 1, 0, len(th) - 2)
        wt = (t - th[i]) / (th[i + 1] - th[i])
        # periodic phi: extend the grid by one period
        ph_ext = np.concatenate([ph, [ph[0] + 2 * np.pi]])
        p = ph[0] + np.mod(np.asarray(phi, float) - ph[0], 2 * np.pi)
        j = np.clip(np.searchsorted(ph_ext, p, side="right") - 1, 0, len(ph) - 1)
        wp = (p - ph_ext[j]) / (ph_ext[j + 1] - ph_ext[j])
        j1 = (j + 1) % len(ph)
        out = []
        for c in (self.c_theta, self.c_phi):
            out.append((1 - wt) * ((1 - wp) * c[i, j] + wp * c[i, j1])
                       + wt * ((1 - wp) * c[i + 1, j] + wp * c[i + 1, j1]))
        return out[0], out[1]


@dataclass(frozen=True)
class Antenna:
    """One antenna element: a registered pattern with a linear polarisation, or a table.

    Parameters
    ----------
    pattern : str or TablePattern
        ``"iso"`` (default), ``"dipole"``, ``"hw_dipole"``, ``"tr38901"`` or any
        name registered in :data:`PATTERNS`; or a :class:`TablePattern`, which
        already holds both polarisations (``polarization`` is then ignored).
    polarization : {"V", "H", "+45", "-45"}
        Slant of the linear polarisation (TR 38.901 model 2, as Sionna's default).
    """

    pattern: str | TablePattern = "iso"
    polarization: Polarization = "V"
    _fn: Callable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.pattern, TablePattern):
            object.__setattr__(self, "_fn", self.pattern)
            return
        if self.polarization not in SLANT_ANGLE_RAD:
            raise ValueError(f"polarization must be one of {sorted(SLANT_ANGLE_RAD)}, "
                             f"got {self.polarization!r}")
        amplitude = PATTERNS.get(self.pattern)
        zeta = SLANT_ANGLE_RAD[self.polarization]

        def fn(theta, phi):
            c = amplitude(theta, phi)
            return np.cos(zeta) * c + 0j, np.sin(zeta) * c + 0j

        object.__setattr__(self, "_fn", fn)

    def field(self, theta_rad: npt.ArrayLike, phi_rad: npt.ArrayLike
              ) -> tuple[ComplexArray, ComplexArray]:
        """``(C_theta, C_phi)`` [1] in the antenna frame, arrays of the broadcast shape."""
        return self._fn(np.asarray(theta_rad, float), np.asarray(phi_rad, float))

    def describe(self) -> dict:
        if isinstance(self.pattern, TablePattern):
            return {"pattern": "table", "table": self.pattern.name}
        return {"pattern": self.pattern, "polarization": self.polarization}

    def label(self) -> str:
        """A short name for titles: ``tr38901 V``, ``iso V``, ``table radar_horn.csv``."""
        if isinstance(self.pattern, TablePattern):
            return f"table {self.pattern.name}"
        return f"{self.pattern} {self.polarization}"


def rotation_matrix(orientation_rad: npt.ArrayLike) -> FloatArray:
    """Sionna's ``R = Rz(alpha) Ry(beta) Rx(gamma)`` (antenna frame to world), (3, 3)."""
    a, b, c = np.asarray(orientation_rad, dtype=np.float64).reshape(3)
    sa, ca, sb, cb, sc, cc = np.sin(a), np.cos(a), np.sin(b), np.cos(b), np.sin(c), np.cos(c)
    return np.array([[ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
                     [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
                     [-sb, cb * sc, cb * cc]])


def theta_phi(k: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Zenith and azimuth [rad] of unit vectors ``k`` (n, 3); ``phi = 0`` at the poles."""
    rho = np.hypot(k[..., 0], k[..., 1])
    theta = np.arctan2(rho, k[..., 2])
    phi = np.where(rho < 1e-12, 0.0, np.arctan2(k[..., 1], k[..., 0]))
    return theta, phi


def spherical_unit_vectors(theta: FloatArray, phi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``theta_hat`` and ``phi_hat`` (..., 3) at the given angles."""
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    th = np.stack([ct * cp, ct * sp, -st], axis=-1)
    ph = np.stack([-sp, cp, np.zeros_like(sp)], axis=-1)
    return th, ph


def world_field_vector(antenna: Antenna, orientation_rad: npt.ArrayLike,
                       k_world: FloatArray) -> ComplexArray:
    """The antenna's complex field vector in world coordinates, (n, 3) complex.

    ``F = R (C_theta theta_hat + C_phi phi_hat)`` evaluated at the local
    direction ``R^T k`` of each unit vector ``k_world`` (n, 3): the direction a
    wave leaves a transmitter, or the direction towards which a receiver looks
    (opposite to the incident wave's propagation).
    """
    r = rotation_matrix(orientation_rad)
    k_local = np.asarray(k_world, float) @ r          # rows: R^T k
    theta, phi = theta_phi(k_local)
    c_t, c_p = antenna.field(theta, phi)
    th, ph = spherical_unit_vectors(theta, phi)
    f_local = c_t[..., None] * th + c_p[..., None] * ph
    return f_local @ r.T
