"""Results of the tunnel engine: :class:`TunnelPaths` (geometry of every exact path) and
its physical stage (Fresnel reflections, ray-tube spreading, caustic phases).

Conventions and references: see :mod:`raypath.simulator.tunnel.solver`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT, LayerStack
from raypath.physics.multilayer import fresnel_coefficients, stack_coefficients
from raypath.simulator.io import tunnel_io
from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic
from raypath.simulator.tunnel.rays import TunnelInputError, transverse_basis
from raypath.visibility.tunnel_geometry import Tunnel

FloatArray = npt.NDArray[np.float64]
Polarization = Literal["V", "H"]


# -- results ----------------------------------------------------------------------------

def pol_vector(k: FloatArray, pol: Polarization) -> FloatArray:
    """theta-hat (V) or phi-hat (H) of the direction k (n, 3)."""
    rho = np.hypot(k[:, 0], k[:, 1])
    safe = rho > 1e-12
    cphi = np.where(safe, k[:, 0] / np.where(safe, rho, 1.0), 1.0)
    sphi = np.where(safe, k[:, 1] / np.where(safe, rho, 1.0), 0.0)
    if pol == "V":
        return np.stack([k[:, 2] * cphi, k[:, 2] * sphi, -rho], axis=1)
    return np.stack([-sphi, cphi, np.zeros_like(rho)], axis=1)


def readonly(a: np.ndarray) -> np.ndarray:
    """A contiguous, write-protected copy (or view) of ``a``: result arrays never change."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def reflection_jones(tunnel: Tunnel, frequency_hz: float, d_launch: FloatArray,
                     d_arrival: FloatArray, order: np.ndarray, surfaces: np.ndarray,
                     k_in: FloatArray, normals: FloatArray, cos_inc: FloatArray) -> np.ndarray:
    """Polarimetric reflection products of rays (P, 2, 2) [1], without spreading or phase.

    Rows: (theta-hat, phi-hat) of the arrival direction ``d_arrival`` (P, 3); columns:
    the same of the departure direction ``d_launch`` (P, 3). Each of the ``order`` (P,)
    reflections applies ``r_TE s s^T + r_TM p_r p_i^T`` with the Fresnel (or layer
    stack) coefficients of the surface's material at ``frequency_hz`` [Hz] and the
    incidence angle ``arccos(cos_inc)``; ``surfaces``, ``k_in``, ``normals`` and
    ``cos_inc`` are (P, K[, 3]) as in :class:`TunnelPaths`.
    """
    f = float(frequency_hz)
    field = np.stack([pol_vector(d_launch, "V"), pol_vector(d_launch, "H")],
                     axis=1).astype(np.complex128)                     # (P, 2, 3)
    kmax = surfaces.shape[1] if surfaces.ndim == 2 else 0
    roles = np.array([s.role for s in tunnel.surfaces])
    for j in range(kmax):
        act = np.flatnonzero(order > j)
        if act.size == 0:
            break
        kin = k_in[act, j]
        nrm = normals[act, j]
        theta = np.arccos(np.clip(cos_inc[act, j], 0.0, 1.0))
        r_te = np.empty(act.size, dtype=np.complex128)
        r_tm = np.empty(act.size, dtype=np.complex128)
        role = roles[surfaces[act, j]]
        for rname in np.unique(role):
            mm = role == rname
            mat = tunnel.materials[rname]
            if isinstance(mat, LayerStack):
                c = stack_coefficients(mat, f, theta[mm])
            else:
                c = fresnel_coefficients(mat.eta(f), theta[mm])
            r_te[mm], r_tm[mm] = c.r_te, c.r_tm
        s = np.cross(kin, nrm)
        sn = np.linalg.norm(s, axis=1)
        normal_inc = sn < 1e-12
        if np.any(normal_inc):
            s[normal_inc] = transverse_basis(kin[normal_inc])[0]
            sn[normal_inc] = 1.0
        s /= sn[:, None]
        kr = kin - 2.0 * np.einsum("ij,ij->i", kin, nrm)[:, None] * nrm
        p_i = np.cross(kin, s)
        p_r = np.cross(kr, s)
        e = field[act]
        es = np.einsum("itj,ij->it", e, s)
        ep = np.einsum("itj,ij->it", e, p_i)
        field[act] = (r_te[:, None] * es)[:, :, None] * s[:, None, :] + \
            (r_tm[:, None] * ep)[:, :, None] * p_r[:, None, :]
    rx_basis = np.stack([pol_vector(d_arrival, "V"), pol_vector(d_arrival, "H")],
                        axis=1)                                        # (P, 2, 3)
    return np.einsum("irj,itj->irt", rx_basis, field)


@dataclass(frozen=True)
class TunnelPaths:
    """Exact tunnel paths (immutable): geometry of every path and the physics stage.

    Arrays are over paths ``P`` (sorted by receiver, then length) and reflection
    columns ``K`` (padded beyond each path's ``num_interactions``, the mask). Field
    names are those of :class:`~raypath.simulator.paths.pathset.PathSet`.
    """

    tunnel: Tunnel
    transmitters: FloatArray
    """Transmitter position (1, 3) [m]."""
    receivers: FloatArray
    """Receiver positions (M, 3) [m]."""
    rx: np.ndarray
    """Receiver index of each path (P,)."""
    num_interactions: np.ndarray
    """Number of reflections (P,)."""
    primitives: np.ndarray
    """Canonical surface index of each reflection (P, K); valid where k < num_interactions."""
    vertices: FloatArray
    """Reflection points (P, K, 3) [m]."""
    k_in: FloatArray
    """Incident unit directions at each reflection (P, K, 3)."""
    normals: FloatArray
    """Wall normals into the air at each reflection (P, K, 3)."""
    cos_inc: FloatArray
    """Cosine of the angle of incidence at each reflection (P, K)."""
    d_launch: FloatArray
    """Departure directions (P, 3)."""
    d_arrival: FloatArray
    """Propagation directions at the receiver (P, 3)."""
    length_m: FloatArray
    """Unfolded path lengths (P,) [m]."""
    tube_det: FloatArray
    """Signed transverse ray-tube determinant at the receiver (P,) [m^2/sr]."""
    caustics: np.ndarray
    """Number of caustics crossed (P,)."""
    stats: dict = field(default_factory=dict)
    """Counters and timings of the run (launched rays, candidates, refined, ...)."""

    @property
    def num_paths(self) -> int:
        return int(self.rx.size)

    @property
    def delay_s(self) -> FloatArray:
        """Propagation delays (P,) [s]."""
        return self.length_m / SPEED_OF_LIGHT

    def caustic_flags(self, frequency_hz: float) -> np.ndarray:
        """Paths whose receiver is within the regularised caustic zone (P,) bool."""
        lam = SPEED_OF_LIGHT / frequency_hz
        return np.abs(self.tube_det) < lam * self.length_m

    def jones(self, frequency_hz: float) -> np.ndarray:
        """Polarimetric path coefficients (P, 2, 2) [1] at ``frequency_hz`` [Hz].

        Rows: (theta-hat, phi-hat) of the arrival propagation direction; columns:
        (theta-hat, phi-hat) of the departure direction. Includes the spreading
        ``1 / sqrt(max(|det J|, lambda L))``, the caustic phase and ``lambda / (4 pi)``;
        ``jones[:, 0, 0]`` is ``a`` for V-V, ``jones[:, 1, 1]`` for H-H.
        """
        f = float(frequency_hz)
        if not (np.isfinite(f) and f > 0.0):
            raise TunnelInputError(f"frequency must be positive and finite, got {frequency_hz!r}")
        p = self.num_paths
        if p == 0:
            return np.zeros((0, 2, 2), dtype=np.complex128)
        lam = SPEED_OF_LIGHT / f
        m = reflection_jones(self.tunnel, f, self.d_launch, self.d_arrival,
                             self.num_interactions, self.primitives, self.k_in, self.normals,
                             self.cos_inc)
        det_eff = np.maximum(np.abs(self.tube_det), lam * self.length_m)
        scale = (lam / (4.0 * np.pi)) * np.exp(0.5j * np.pi * self.caustics) / np.sqrt(det_eff)
        return m * scale[:, None, None]

    def coefficients(self, frequency_hz: float, polarization: Polarization = "V") -> np.ndarray:
        """Complex path coefficients ``a`` (P,) [1] at ``frequency_hz`` [Hz].

        ``H(f) = sum a exp(-j 2 pi f tau)`` with ``tau = delay_s``; the line of
        sight gives ``lambda / (4 pi d)``.
        """
        if polarization not in ("V", "H"):
            raise TunnelInputError(f"polarization must be 'V' or 'H', got {polarization!r}")
        k = 0 if polarization == "V" else 1
        return self.jones(frequency_hz)[:, k, k]

    def to_pathset(self, frequency_hz: float, polarization: Polarization = "V",
                   metadata: dict | None = None):
        """The paths as a :class:`raypath.simulator.paths.pathset.PathSet` (the deterministic solver's
        result type, so its JSON/npz/CSV writers apply). Primitives are canonical
        tunnel surface indices; their names are in ``metadata["surfaces"]``."""
        from raypath.simulator.interactions import InteractionType
        from raypath.simulator.paths.pathset import PathSet

        jones = self.jones(frequency_hz)
        a = self.coefficients(frequency_hz, polarization)
        k = self.primitives.shape[1] if self.primitives.ndim == 2 else 0
        mask = np.arange(k)[None, :] < self.num_interactions[:, None]
        types = np.where(mask, InteractionType.REFLECTION, 0).astype(np.uint8)
        prims = np.where(mask, self.primitives, 0)
        verts = np.where(mask[:, :, None], self.vertices, 0.0)
        dep = self.d_launch
        arr = -self.d_arrival
        meta = {"solver": "tunnel", "polarization": polarization,
                "surfaces": [s.name for s in self.tunnel.surfaces],
                "tunnel": self.tunnel.describe(),
                "caustic_paths": int(self.caustic_flags(frequency_hz).sum()),
                "stats": dict(self.stats)}
        meta.update(metadata or {})
        return PathSet(frequency_hz=float(frequency_hz), transmitters=self.transmitters,
                       receivers=self.receivers, rx=self.rx.astype(np.int64),
                       num_interactions=self.num_interactions.astype(np.int64), types=types,
                       primitives=prims.astype(np.int64), interaction_mask=mask,
                       vertices=verts, length_m=self.length_m, delay_s=self.delay_s, a=a,
                       jones=jones, theta_t=np.arccos(np.clip(dep[:, 2], -1, 1)),
                       phi_t=np.arctan2(dep[:, 1], dep[:, 0]),
                       theta_r=np.arccos(np.clip(arr[:, 2], -1, 1)),
                       phi_r=np.arctan2(arr[:, 1], arr[:, 0]), metadata=meta)

    def received_gain(self, frequency_hz: float, polarization: Polarization = "V",
                      coherent: bool = True) -> FloatArray:
        """Narrowband path gain per receiver (M,) [1]: ``|H(f)|^2`` with
        ``H(f) = sum a exp(-j 2 pi f tau)`` (``coherent=False``: ``sum |a|^2``)."""
        a = self.coefficients(frequency_hz, polarization)
        m = self.receivers.shape[0]
        if coherent:
            tot = np.zeros(m, dtype=np.complex128)
            np.add.at(tot, self.rx, a * np.exp(-2j * np.pi * frequency_hz * self.delay_s))
            return np.abs(tot) ** 2
        tot = np.zeros(m)
        np.add.at(tot, self.rx, np.abs(a) ** 2)
        return tot

    def sequences(self) -> list[tuple[int, ...]]:
        """Reflection sequences (canonical surface indices) of every path."""
        return [tuple(int(x) for x in self.primitives[i, :self.num_interactions[i]])
                for i in range(self.num_paths)]

    def for_receiver(self, i: int) -> np.ndarray:
        """Indices of the paths of receiver ``i``, sorted by length."""
        return np.flatnonzero(self.rx == i)

    def to_dict(self) -> dict:
        """The frequency-free geometry as strict-JSON data: devices [m], per path the
        receiver, the reflections (surface ids, points [m]), length [m], delay [s],
        caustics crossed; surface names and the run's counters."""
        paths = []
        for i in range(self.num_paths):
            n = int(self.num_interactions[i])
            paths.append({"rx": int(self.rx[i]), "primitives": self.primitives[i, :n],
                          "vertices": self.vertices[i, :n], "length_m": self.length_m[i],
                          "delay_s": self.length_m[i] / SPEED_OF_LIGHT,
                          "caustics": int(self.caustics[i])})
        return json_compatible({
            "transmitters": self.transmitters, "receivers": self.receivers, "paths": paths,
            "surfaces": [s.name for s in self.tunnel.surfaces], "stats": self.stats})

    def save(self, path: str | Path, frequency_hz: float | None = None,
             polarization: Polarization = "V", cir_rx: int = -1) -> Path:
        """Write ``.json`` (:meth:`to_dict`, frequency-free) or, for a path without that
        suffix, a folder with paths.json, axis_power.csv, cir.csv and tunnel.png at
        ``frequency_hz`` [Hz] (as ``raypath tunnel --out``; ``cir_rx`` the receiver of the
        CIR, default the last). Returns the path."""
        path = Path(path)
        if path.suffix.lower() == ".json":
            write_atomic(path, json_bytes(self.to_dict()))
            return path
        if frequency_hz is None:
            raise TunnelInputError("saving a tunnel result folder needs frequency_hz [Hz]")
        tunnel_io.write_tunnel_results(path, self, frequency_hz, polarization,
                                       cir_rx % len(self.receivers))
        return path
