"""Physical stage of the path solver: path coefficients at one or many frequencies.

The geometric stage (:meth:`raypath.simulator.paths.solver.PathSolver.trace`) stores per path
everything the physics needs (:class:`raypath.simulator.paths.geometry.PathGeometry`):
the sequence of interaction types and primitives and the interaction points.
This module turns it into coefficients, vectorised over paths x frequencies:

    a(f) = lambda(f) / (4 pi) * spreading * conj(F_rx(-k_N)) . M_N(f) ... M_1(f) F_tx(k_0)

with ``M_i`` the 3 x 3 world operator of interaction ``i`` (:mod:`raypath.physics.polarization`)
built from the face material's coefficients at each frequency (Sionna's single
slab, ITU-R P.2040-3 eqs. 43-44, or the exact multilayer stack; the ITU
materials' permittivity and conductivity depend on frequency), ``spreading``
``1 / L`` (unfolded length) for reflections and transmissions, and the
antenna field vectors at both ends. A diffraction's operator is ``D A`` (UTD
coefficient times its spreading factor, :mod:`raypath.simulator.paths.diffraction_field`) and
the path's spreading is then ``1 / s_1`` (length to the first edge), which gives
Sionna RT's ``1/sqrt(s s' (s + s'))`` for one edge. This is Sionna RT 2.2's ``a``: for
isotropic V antennas the LOS coefficient is ``+lambda/(4 pi d)``, real; the
delay is ``tau = L / c`` and the propagation phase ``exp(-j 2 pi f tau)`` is
not in ``a``.

Entry points
------------
:func:`path_response`
    ``a`` (P, K) and ``jones`` (P, K, 2, 2) at K frequencies; memory
    ``~200 P K`` bytes, so callers with many frequencies chunk them
    (:mod:`raypath.simulator.wideband.channel`).
:func:`evaluate`
    One frequency, as a :class:`raypath.simulator.paths.pathset.PathSet`.

References
----------
.. [1] ITU-R P.2040-3 (2023), eqs. 37, 43-44.
.. [2] Sionna RT 2.2.0, ``path_solvers/field_calculator.py``, ``utils/jones.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from raypath.physics.antennas import theta_phi, world_field_vector
from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.physics.polarization import apply_interface, spherical_basis
from raypath.simulator.errors import RaypathError
from raypath.simulator.interactions import InteractionType
from raypath.simulator.paths.diffraction_field import (diffraction_geometry,
                                                       diffraction_operators,
                                                       diffraction_slope_operators,
                                                       path_spreading)
from raypath.simulator.paths.geometry import PathGeometry
from raypath.simulator.paths.models import SURFACE_MODELS, SurfaceModel
from raypath.simulator.paths.pathset import PathSet
from raypath.simulator.paths.surfaces import face_coefficients
from raypath.simulator.scene.devices import Receivers, Transmitter

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, eq=False)
class PathKinematics:
    """Frequency-free directions of traced paths.

    Attributes
    ----------
    length : (P,) float64
        Unfolded length [m].
    segment_length : (P, w + 1) float64
        Length of each segment [m] (0 past the last interaction).
    k : (P, w + 1, 3) float64
        Unit propagation direction of each segment (NaN past the last; never read there).
    k_departure, k_arrival : (P, 3) float64
        First and last segments' directions.
    """

    length: FloatArray
    segment_length: FloatArray
    k: FloatArray
    k_departure: FloatArray
    k_arrival: FloatArray

    @classmethod
    def of(cls, geometry: PathGeometry) -> "PathKinematics":
        seg = np.diff(geometry.polyline(), axis=1)
        seg_len = np.linalg.norm(seg, axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            k = seg / seg_len[..., None]
        p = geometry.num_paths
        rows = np.arange(p)
        k0 = k[:, 0] if p else np.zeros((0, 3))
        k_last = k[rows, geometry.num_interactions] if p else np.zeros((0, 3))
        return cls(seg_len.sum(axis=1), seg_len, k, k0, k_last)


@dataclass(frozen=True, eq=False)
class PathResponse:
    """Coefficients of P paths at K frequencies.

    ``a`` (P, K) complex [1] and ``jones`` (P, K, 2, 2) complex [1] (columns:
    departure (theta_hat, phi_hat); rows: arrival propagation direction's basis),
    ``frequencies_hz`` (K,), the kinematics and the material warnings.
    """

    frequencies_hz: FloatArray
    a: ComplexArray
    jones: ComplexArray
    kinematics: PathKinematics
    warnings: list[str]


def check_frequencies(frequencies_hz: npt.ArrayLike) -> FloatArray:
    """Frequencies as a finite positive (K,) float64 array [Hz], or a clear error."""
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=np.float64))
    if f.ndim != 1 or not len(f):
        raise RaypathError(f"frequencies must be a non-empty 1-D list of hertz, got shape {f.shape}")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise RaypathError("frequencies must be positive finite numbers of hertz")
    return f


def interaction_operators(scene, geometry: PathGeometry, kinematics: PathKinematics,
                          frequencies_hz: FloatArray, surface_model: SurfaceModel = "sionna_slab",
                          diffraction_model: str = "luebbers", diffraction=None
                          ) -> tuple[ComplexArray, list[str]]:
    """Products ``M_N ... M_1 B`` (P, K, 3, 2) of every path's interaction operators.

    ``B`` (P, 3, 2) is the departure direction's (theta_hat, phi_hat) basis
    (:func:`raypath.physics.polarization.spherical_basis`): the operators act only on
    transverse fields, so transporting these two columns is the whole path
    operator (a LOS path returns ``B``) at a third of the products of the
    3 x 3 chain. Returns them and the material
    warnings (layer stacks evaluated exactly in ``"sionna_slab"`` mode,
    frequencies outside a material's validity ranges). Diffractions use the
    operators ``D A`` of :mod:`raypath.simulator.paths.diffraction_field` (``diffraction``: their
    :class:`~raypath.simulator.paths.diffraction_field.DiffractionGeometry`, computed when None).
    """
    if surface_model not in SURFACE_MODELS:
        raise RaypathError(f"surface_model must be one of {SURFACE_MODELS}, got {surface_model!r}")
    g, kin = geometry, kinematics
    f = frequencies_hz
    p_count, w = g.vertices.shape[0], g.vertices.shape[1]
    basis = np.stack(spherical_basis(kin.k_departure), axis=-1)         # (P, 3, 2)
    op = np.broadcast_to(basis[:, None], (p_count, len(f), 3, 2)).astype(np.complex128)
    faces = scene.faces
    warnings: list[str] = []
    d_op = slope = None
    if np.any(g.types == InteractionType.DIFFRACTION):
        dg = diffraction if diffraction is not None else diffraction_geometry(scene, g, kin)
        d_op = diffraction_operators(scene, dg, f, diffraction_model, surface_model)
        # DD paths: slope diffraction, accumulated beside op (diffraction_slope_operators)
        s_op = diffraction_slope_operators(scene, dg, f, diffraction_model, surface_model)
        pair = np.unique(dg.path[dg.slope_role > 0])
        if len(pair) and np.any(s_op):
            pos = np.full(p_count, -1)
            pos[pair] = np.arange(len(pair))
            slope = np.zeros((len(pair), len(f), 3, 2), np.complex128)
    for i in range(w):
        live = np.flatnonzero(g.num_interactions > i)
        if d_op is not None:
            rows = dg.rows_at(i)
            if len(rows):
                if slope is not None:
                    r1, r2 = (rows[dg.slope_role[rows] == r] for r in (1, 2))
                    slope[pos[dg.path[r1]]] = s_op[r1] @ op[dg.path[r1]]
                    extra = s_op[r2] @ slope[pos[dg.path[r2]]]
                op[dg.path[rows]] = d_op[rows] @ op[dg.path[rows]]
                if slope is not None:
                    op[dg.path[r2]] += extra
            live = live[g.types[live, i] != InteractionType.DIFFRACTION]
        if not len(live):
            continue
        fid = g.primitives[live, i]
        k_in, k_out = kin.k[live, i], kin.k[live, i + 1]
        normal = faces.normal[fid]
        cos_theta = np.clip(np.abs(np.einsum("ij,ij->i", normal, k_in)), 0.0, 1.0)
        theta = np.arccos(cos_theta)
        refl = g.types[live, i] == InteractionType.REFLECTION
        r_te, r_tm, t_te, t_tm = face_coefficients(scene, fid, theta, f, surface_model, warnings)
        c_s = np.where(refl[:, None], r_te, t_te)
        c_p = np.where(refl[:, None], r_tm, t_tm)
        k_out = np.where(refl[:, None], k_out, k_in)   # transmission: not deflected
        op[live] = apply_interface(k_in[:, None], k_out[:, None], normal[:, None], c_s, c_p,
                                   op[live])
        if slope is not None:
            c = np.flatnonzero(pos[live] >= 0)
            slope[pos[live[c]]] = apply_interface(k_in[c, None], k_out[c, None],
                                                  normal[c, None], c_s[c], c_p[c],
                                                  slope[pos[live[c]]])
    return op, warnings


def spreading(geometry: PathGeometry, kinematics: PathKinematics, diffraction=None) -> FloatArray:
    """Spreading factor (P,) [1/m] of every path: ``1 / L`` for LOS, reflections, transmissions;
    ``1 / s_1`` (length to the first edge) with diffractions, whose factors ``A`` are in
    their operators (:mod:`raypath.simulator.paths.diffraction_field`)."""
    if diffraction is None:
        return 1.0 / kinematics.length
    return path_spreading(diffraction)


def path_response(scene, geometry: PathGeometry, frequencies_hz: npt.ArrayLike,
                  transmitter: Transmitter | None = None, receivers: Receivers | None = None,
                  surface_model: SurfaceModel = "sionna_slab",
                  kinematics: PathKinematics | None = None,
                  diffraction_model: str = "luebbers") -> PathResponse:
    """Coefficients ``a`` (P, K) and Jones matrices (P, K, 2, 2) at K frequencies [Hz].

    ``transmitter`` and ``receivers`` supply orientations and antennas
    (defaults: isotropic, V, unrotated); their positions are not used.
    ``kinematics`` may be passed to reuse it across frequency chunks.
    """
    f = check_frequencies(frequencies_hz)
    tx = transmitter or Transmitter(tuple(geometry.transmitters[0]))
    rxs = receivers or Receivers(geometry.receivers)
    kin = kinematics if kinematics is not None else PathKinematics.of(geometry)
    dg = (diffraction_geometry(scene, geometry, kin) if np.any(geometry.types == InteractionType.DIFFRACTION)
          else None)
    op, warnings = interaction_operators(scene, geometry, kin, f, surface_model,
                                         diffraction_model, dg)
    f_tx = world_field_vector(tx.antenna, tx.orientation_rad, kin.k_departure)
    f_rx = world_field_vector(rxs.antenna, rxs.orientation_rad, -kin.k_arrival)
    scale = (SPEED_OF_LIGHT / (4.0 * np.pi * f))[None, :] * spreading(geometry, kin, dg)[:, None]
    basis_tx = np.stack(spherical_basis(kin.k_departure), axis=-1)      # (P, 3, 2)
    basis_rx = np.stack(spherical_basis(kin.k_arrival), axis=-1)
    # f_tx is transverse to the departure direction: f_tx = B (B^T f_tx)
    field_rx = np.einsum("pkim,pm->pki", op, np.einsum("pim,pi->pm", basis_tx, f_tx))
    a = scale * np.einsum("pi,pki->pk", np.conj(f_rx), field_rx)
    jones = scale[..., None, None] * np.einsum("pim,pkin->pkmn", basis_rx, op)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(jones))):
        raise RaypathError("non-finite path coefficient (degenerate geometry); please report")
    return PathResponse(f, a, jones, kin, sorted(set(warnings)))


def evaluate(scene, geometry: PathGeometry, frequency_hz: float,
             transmitter: Transmitter | None = None, receivers: Receivers | None = None,
             surface_model: SurfaceModel = "sionna_slab", metadata: dict | None = None,
             diffraction_model: str = "luebbers") -> PathSet:
    """Physical stage at one frequency [Hz]: the :class:`PathSet` of traced paths.

    Re-run this alone for a new frequency, material model or antenna; the
    geometry is reused.
    """
    f = float(frequency_hz) if np.ndim(frequency_hz) == 0 else np.nan
    if not np.isfinite(f) or f <= 0:
        raise RaypathError(f"frequency must be a positive number of hertz, got {frequency_hz!r}")
    tx = transmitter or Transmitter(tuple(geometry.transmitters[0]))
    rxs = receivers or Receivers(geometry.receivers)
    resp = path_response(scene, geometry, [f], tx, rxs, surface_model,
                         diffraction_model=diffraction_model)
    kin, g = resp.kinematics, geometry
    theta_t, phi_t = theta_phi(kin.k_departure)
    theta_r, phi_r = theta_phi(-kin.k_arrival)
    meta = dict(metadata or {})
    meta.update({"scene": scene.name, "scene_hash": scene.content_hash,
                 "tx_antenna": tx.antenna.describe(), "rx_antenna": rxs.antenna.describe(),
                 "tx_orientation_rad": list(tx.orientation_rad),
                 "rx_orientation_rad": list(rxs.orientation_rad),
                 "warnings": resp.warnings, "stats": g.stats})
    w = g.vertices.shape[1]
    mask = np.arange(w)[None, :] < g.num_interactions[:, None]
    return PathSet(frequency_hz=f, transmitters=g.transmitters, receivers=g.receivers, rx=g.rx,
                   num_interactions=g.num_interactions, types=g.types, primitives=g.primitives,
                   interaction_mask=mask, vertices=g.vertices, length_m=kin.length,
                   delay_s=kin.length / SPEED_OF_LIGHT, a=resp.a[:, 0], jones=resp.jones[:, 0],
                   theta_t=theta_t, phi_t=phi_t, theta_r=theta_r, phi_r=phi_r, metadata=meta)
