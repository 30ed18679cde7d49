"""Plane-wave reflection and transmission by stacks of parallel lossy layers.

A wall is a stack of planar layers (front to back) between two half-spaces,
vacuum on both sides by default. This module gives its TE and TM reflection
and transmission coefficients for plane-wave incidence, vectorised over
frequencies and angles, in two models:

``multilayer``
    The exact plane-wave solution for any number of layers
    (:func:`multilayer_coefficients`), computed with the Rouard (Airy)
    reflection recursion. Only decaying exponentials ``exp(-j kz d)`` with
    ``Im(kz) <= 0`` appear, so no thickness, loss, frequency or angle can
    overflow: a thick, very lossy layer makes ``T`` underflow to exactly 0 and
    ``R`` tend to the half-space Fresnel coefficient, never ``inf`` or NaN.
``sionna_slab``
    Sionna RT's thin-slab model (:func:`sionna_slab_coefficients`): ITU-R
    P.2040-3 eqs. 43-44 for one homogeneous slab, exactly as Sionna RT 2.2's
    ``itu_coefficients_single_layer_slab`` evaluates them (in float64 here),
    so that comparisons with Sionna use the same physics.

Conventions
-----------
- SI units: frequency [Hz], thickness [m], angle of incidence [rad] measured
  from the surface normal in the incident half-space, ``0 <= theta <= pi/2``.
- Time factor ``exp(+j 2 pi f t)``; a plane wave travelling a distance ``z``
  along the normal carries ``exp(-j kz z)``. Complex relative permittivity
  ``eta = eps_r - j sigma / (2 pi f eps_0)``; non-magnetic media (mu_r = 1).
- Normal wavenumber ``kz = k0 sqrt(eta - eta_inc sin^2 theta)`` on the
  physical branch ``Im(kz) <= 0`` (decaying away from the interface), with
  ``Re(kz) >= 0`` for a propagating wave in a lossless medium and
  ``kz = -j |kz|`` beyond the critical angle (evanescent).
- Polarisation bases as in Sionna RT (``jones_matrix_to_world_implicit``): the
  TE vector ``s`` is along ``k_i x n`` and is shared by the incident, reflected
  and transmitted waves; each wave's second (TM) vector is ``p = k x s`` with
  its own direction ``k``. The coefficients are ratios of the complex
  amplitudes of ``E`` along these vectors (total field, not its tangential
  part). Choosing ``p = s x k`` for every wave instead flips both amplitudes
  of a ratio and gives the same coefficients. With this choice, at normal
  incidence ``r_TM = -r_TE``, a good conductor gives ``r_TE ~ -1`` and
  ``r_TM ~ +1``, and at exactly grazing incidence both reflection
  coefficients are -1 and both transmission coefficients 0.
- Phase reference of ``T`` (``t_reference``): the geometric stage counts a
  wall's thickness as free-space path. ``"free_space"`` (the default, and what
  a path through a wall must use) refers ``T`` to that path:
  ``T = t * exp(+j kz_inc D)``, where ``t`` is the ratio of the transmitted
  amplitude on the back face to the incident amplitude on the front face at
  the same transverse position and ``D`` the total thickness. A wall of vacuum
  of any thickness then gives ``T = 1`` exactly. ``"interfaces"`` returns
  ``t`` itself (this is the reference of Sionna's slab ``T``). The reflection
  coefficient is referred to the front face.
- Lateral displacement: a ray through a wall is kept straight, and ``T`` is
  the exact plane-wave coefficient referred to that straight free-space path
  (its phase already contains the extra phase of the refracted, displaced
  ray). The lateral shift of the ray and the change of spreading it causes,
  a relative effect of order (wall thickness / path length), are ignored.

References
----------
.. [1] ITU-R P.2040-3, "Effects of building materials and structures on
   radiowave propagation above about 100 MHz", 08/2023, Section 3 (eqs. 35-44).
.. [2] M. Born and E. Wolf, "Principles of Optics", 7th ed., Cambridge
   University Press, 1999, Section 1.6 (stratified media).
.. [3] O. S. Heavens, "Optical Properties of Thin Solid Films", Dover, 1991,
   Ch. 4 (the Rouard method).
.. [4] Sionna RT 2.2.0, ``sionna/rt/utils/electromagnetics.py``,
   ``itu_coefficients_single_layer_slab`` and
   ``sionna/rt/utils/jones.py``, ``jones_matrix_to_world_implicit``.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT, LayerStack, Material, SurfaceMaterial

__all__ = [
    "SlabCoefficients",
    "TReference",
    "SurfaceModel",
    "normal_wavenumber_ratio",
    "fresnel_coefficients",
    "multilayer_coefficients",
    "sionna_slab_coefficients",
    "stack_coefficients",
    "surface_coefficients",
]

ArrayLike = npt.ArrayLike
ComplexArray = npt.NDArray[np.complex128]

TReference = Literal["free_space", "interfaces"]
"""Phase reference of the transmission coefficient (see the module conventions)."""
SurfaceModel = Literal["multilayer", "sionna_slab"]
"""Interaction model of a face: exact layer stack, or Sionna RT's single slab."""

_HALF_PI = 0.5 * np.pi


class SlabCoefficients(NamedTuple):
    """TE/TM reflection and transmission coefficients of a wall.

    Each field is a complex128 array of the broadcast shape of the inputs.
    Unpacks as ``r_te, r_tm, t_te, t_tm = coefficients``.
    """

    r_te: ComplexArray
    """TE reflection coefficient [1], referred to the front face."""
    r_tm: ComplexArray
    """TM reflection coefficient [1], referred to the front face."""
    t_te: ComplexArray
    """TE transmission coefficient [1] (phase reference: see the function)."""
    t_tm: ComplexArray
    """TM transmission coefficient [1] (phase reference: see the function)."""


def _cos2_of_angle(angle_rad: ArrayLike) -> npt.NDArray[np.float64]:
    """cos^2(theta) for theta in [0, pi/2] [rad], exactly 0 at pi/2 and 1 at 0."""
    theta = np.asarray(angle_rad, dtype=np.float64)
    if not np.all(np.isfinite(theta)):
        raise ValueError("angle_rad must be finite")
    # 4 ulp of slack so that np.deg2rad(90) and friends are accepted.
    if np.any(theta < 0.0) or np.any(theta > _HALF_PI * (1.0 + 1e-15)):
        raise ValueError("angle_rad must lie in [0, pi/2] (angle from the surface normal)")
    # sin(pi/2 - theta) is exactly 0 at grazing and keeps full relative precision
    # near grazing, where cos^2 = 1 - sin^2 would lose it.
    cos_theta = np.sin(np.clip(_HALF_PI - theta, 0.0, _HALF_PI))
    return cos_theta * cos_theta


def _wavenumber_vacuum(frequency_hz: ArrayLike) -> npt.NDArray[np.float64]:
    f = np.asarray(frequency_hz, dtype=np.float64)
    if not np.all(np.isfinite(f)) or np.any(f <= 0.0):
        raise ValueError("frequency_hz must be positive and finite")
    return 2.0 * np.pi * f / SPEED_OF_LIGHT


def _incident_eta(eta_incident: ArrayLike) -> ComplexArray:
    eta0 = np.asarray(eta_incident, dtype=np.complex128)
    if np.any(eta0.imag != 0.0) or np.any(~(eta0.real > 0.0)) or not np.all(np.isfinite(eta0)):
        raise ValueError("eta_incident must be real, positive and finite: a plane wave at a "
                         "real angle of incidence needs a lossless incident half-space")
    return eta0


def _check_eta(eta: ComplexArray, what: str) -> None:
    if not np.all(np.isfinite(eta)):
        raise ValueError(f"{what}: relative permittivity must be finite")
    if np.any(eta.imag > 0.0):
        raise ValueError(f"{what}: Im(eta) > 0 is an active medium (eta = eps_r - j sigma/"
                         f"(2 pi f eps_0) has Im(eta) <= 0 for sigma >= 0)")


def _physical_sqrt(z: ComplexArray) -> ComplexArray:
    """Square root on the branch Im(w) <= 0 (for Im(z) <= 0: Re(w) >= 0 too)."""
    w = np.asarray(np.sqrt(z))
    # The principal root has Im(w) > 0 only for z on the negative real axis with
    # imaginary part +0 (lossless, beyond the critical angle): take -j|w| there.
    np.negative(w, out=w, where=w.imag > 0.0)
    return w


def normal_wavenumber_ratio(eta: ArrayLike, cos2_theta: ArrayLike,
                            eta_incident: ArrayLike = 1.0) -> ComplexArray:
    """Normal wavenumber over the vacuum wavenumber, ``kz / k0``, physical branch.

    ``kz / k0 = sqrt(eta - eta_inc sin^2 theta)``, evaluated as
    ``sqrt((eta - eta_inc) + eta_inc cos^2 theta)`` so that a medium identical
    to the incident one gives bitwise the same value as the incident medium
    itself, and grazing angles keep full relative precision.

    Parameters
    ----------
    eta : array_like of complex
        Complex relative permittivity of the medium [1], Im(eta) <= 0.
    cos2_theta : array_like of float
        cos^2 of the angle of incidence in the incident half-space [1].
    eta_incident : array_like of float, optional
        Relative permittivity of the (lossless) incident half-space [1].

    Returns
    -------
    complex128 array, broadcast shape of the inputs
        ``kz / k0`` with ``Im <= 0``.
    """
    eta = np.asarray(eta, dtype=np.complex128)
    eta0 = np.asarray(eta_incident, dtype=np.complex128)
    return _physical_sqrt((eta - eta0) + eta0 * np.asarray(cos2_theta, dtype=np.float64))


def _safe_ratio(num: ComplexArray, den: ComplexArray) -> ComplexArray:
    """num / den with 0 where den == 0 (an interface between identical media at grazing)."""
    zero = den == 0.0
    if np.any(zero):
        den = np.where(zero, 1.0, den)
        num = np.where(zero, 0.0, num)
    return num / den


def multilayer_coefficients(eta_layers: ArrayLike, thickness_m: ArrayLike,
                            frequency_hz: ArrayLike, angle_rad: ArrayLike, *,
                            eta_incident: ArrayLike = 1.0, eta_exit: ArrayLike = 1.0,
                            t_reference: TReference = "free_space") -> SlabCoefficients:
    """Reflection and transmission of a stack of parallel layers (exact, overflow-free).

    The layers lie between an incident half-space (front) and an exit half-space
    (back). The plane wave comes from the incident half-space at ``angle_rad``
    from the normal. The Rouard recursion [3]_ runs from the back face to the
    front face::

        Gamma_N = r_{N,N+1}
        Gamma_j = (r_{j,j+1} + Gamma_{j+1} e_{j+1}) / (1 + r_{j,j+1} Gamma_{j+1} e_{j+1})
        e_j     = exp(-2 j kz_j d_j)                      (|e_j| <= 1)
        R       = Gamma_0
        t       = C prod_j (1 + r_{j,j+1}) / (1 + r_{j,j+1} Gamma_{j+1} e_{j+1})
                    * exp(-j sum_j kz_j d_j)

    with the interface coefficients (media i -> j, amplitudes along the bases of
    the module conventions) ``r^TE_ij = (kz_i - kz_j) / (kz_i + kz_j)``,
    ``r^TM_ij = (eta_j kz_i - eta_i kz_j) / (eta_j kz_i + eta_i kz_j)``, and
    ``C = 1`` (TE) or ``n_inc / n_exit`` (TM, ``n = sqrt(eta)``). Every
    exponential decays, so nothing can overflow.

    Parameters
    ----------
    eta_layers : array_like of complex, shape ``S + (n_layers,)`` (broadcastable)
        Complex relative permittivity of each layer [1], front to back, last axis
        over layers. ``n_layers = 0`` is the single interface between the two
        half-spaces (Fresnel).
    thickness_m : array_like of float, shape (n_layers,)
        Layer thicknesses [m], >= 0. A layer of zero thickness is removed
        (exact identity).
    frequency_hz : array_like of float
        Frequency [Hz], > 0. Broadcasts against ``angle_rad`` to the shape ``S``
        (e.g. ``f[:, None]`` and ``theta[None, :]`` for a grid).
    angle_rad : array_like of float
        Angle of incidence from the normal [rad], in [0, pi/2], in the incident
        half-space.
    eta_incident : array_like of float, optional
        Relative permittivity of the incident half-space [1]; real and > 0.
        Default 1 (vacuum).
    eta_exit : array_like of complex, optional
        Complex relative permittivity of the exit half-space [1]. Default 1.
    t_reference : {"free_space", "interfaces"}, optional
        Phase reference of ``T``: ``"free_space"`` multiplies the face-to-face
        coefficient ``t`` by ``exp(+j kz_inc D)`` (``D`` the total thickness),
        i.e. refers it to a straight free-space path through the wall as the
        geometric stage counts it; ``"interfaces"`` returns ``t``.

    Returns
    -------
    SlabCoefficients
        ``r_te, r_tm, t_te, t_tm``, complex128 arrays of shape ``S`` (the
        broadcast shape of ``frequency_hz``, ``angle_rad``, the half-space
        permittivities and ``eta_layers[..., 0]``). ``T`` may underflow to 0
        (attenuation beyond about 6000 dB); it is never ``inf`` or NaN.

    Raises
    ------
    ValueError
        Non-positive or non-finite frequency, angle outside [0, pi/2], negative
        thickness, active medium (Im(eta) > 0), lossy incident half-space.
    FloatingPointError
        If a non-finite coefficient were produced (not expected for passive
        media at real angles; reported instead of returned).

    Notes
    -----
    Energy: for lossless media and a propagating wave in the exit half-space,
    ``|r|^2 + Re(kz_exit / kz_inc) |t|^2 = 1`` for both polarisations (with the
    amplitude convention above, the normal power flux of a plane wave is
    proportional to ``|E|^2 Re(kz)`` for TE and TM alike).

    References
    ----------
    .. [3] O. S. Heavens, "Optical Properties of Thin Solid Films", Ch. 4.
    """
    if t_reference not in ("free_space", "interfaces"):
        raise ValueError(f"t_reference must be 'free_space' or 'interfaces', got {t_reference!r}")
    thickness = np.atleast_1d(np.asarray(thickness_m, dtype=np.float64))
    if thickness.ndim != 1:
        raise ValueError("thickness_m must have shape (n_layers,)")
    if not np.all(np.isfinite(thickness)) or np.any(thickness < 0.0):
        raise ValueError("thickness_m must be finite and >= 0 m")
    eta_l = np.asarray(eta_layers, dtype=np.complex128)
    if eta_l.ndim == 0 or eta_l.shape[-1] != thickness.size:
        raise ValueError(f"eta_layers must have a last axis of length n_layers = {thickness.size}, "
                         f"got shape {eta_l.shape}")
    _check_eta(eta_l, "eta_layers")
    eta0 = _incident_eta(eta_incident)
    eta_out = np.asarray(eta_exit, dtype=np.complex128)
    _check_eta(eta_out, "eta_exit")

    k0 = _wavenumber_vacuum(frequency_hz)
    cos2 = _cos2_of_angle(angle_rad)
    keep = np.flatnonzero(thickness > 0.0)   # zero-thickness layers: exact identity
    layer_etas = [eta_l[..., j] for j in keep]
    layer_d = thickness[keep]
    shape = np.broadcast_shapes(k0.shape, cos2.shape, eta0.shape, eta_out.shape,
                                *(e.shape for e in layer_etas))

    out = tuple(np.empty(shape, dtype=np.complex128) for _ in range(4))
    for index in _chunks(shape):
        part = _rouard(*(_take(x, index, len(shape)) for x in (k0, cos2, eta0, eta_out)),
                       [_take(e, index, len(shape)) for e in layer_etas], layer_d, t_reference)
        for o, p in zip(out, part):
            o[index] = p
    result = SlabCoefficients(*out)
    _check_finite(result)
    return result


_CHUNK_ELEMENTS = 16384
"""Elements per block of the recursion: keeps the temporaries in cache (about 2x faster)."""


def _chunks(shape: tuple[int, ...]) -> list[tuple[slice, ...]]:
    """Index blocks of about ``_CHUNK_ELEMENTS`` elements along the longest axis of ``shape``."""
    size = int(np.prod(shape))
    if size <= _CHUNK_ELEMENTS:
        return [tuple(slice(None) for _ in shape)]
    axis = int(np.argmax(shape))
    step = max(1, _CHUNK_ELEMENTS * shape[axis] // size)
    head = tuple(slice(None) for _ in range(axis))
    return [head + (slice(a, a + step),) for a in range(0, shape[axis], step)]


def _take(x: np.ndarray, index: tuple[slice, ...], ndim: int) -> np.ndarray:
    """The block ``index`` of ``x`` broadcast against an array of ``ndim`` dimensions."""
    x = x.reshape((1,) * (ndim - x.ndim) + x.shape)
    axis = len(index) - 1
    if axis < 0 or x.shape[axis] == 1:
        return x
    return x[index]


def _rouard(k0: np.ndarray, cos2: np.ndarray, eta0: ComplexArray, eta_out: ComplexArray,
            layer_etas: list[ComplexArray], layer_d: np.ndarray,
            t_reference: TReference) -> tuple[ComplexArray, ...]:
    """The Rouard recursion on one block (see :func:`multilayer_coefficients`)."""
    etas = [eta0, *layer_etas, eta_out]                         # media 0 .. N+1
    u = [normal_wavenumber_ratio(e, cos2, eta0) for e in etas]  # kz / k0
    shape = np.broadcast_shapes(k0.shape, *(x.shape for x in u))

    def r_te(i: int, j: int) -> ComplexArray:
        return _safe_ratio(u[i] - u[j], u[i] + u[j])

    def r_tm(i: int, j: int) -> ComplexArray:
        a, b = etas[j] * u[i], etas[i] * u[j]
        return _safe_ratio(a - b, a + b)

    # Back interface (last layer -> exit half-space): Gamma = r, t factor = 1 + r.
    last = len(etas) - 2
    rs, rp = r_te(last, last + 1), r_tm(last, last + 1)
    gamma_s, gamma_p = rs, rp
    t_s, t_p = 1.0 + rs, 1.0 + rp
    phase = np.zeros(shape, dtype=np.complex128)   # sum_j (kz_j - kz_ref) d_j [rad]
    for j in range(last - 1, -1, -1):              # interface j: medium j -> j+1
        kd = k0 * layer_d[j]                       # layer_d[j]: thickness of medium j+1
        e = np.exp(-2j * kd * u[j + 1])
        phase += kd * (u[j + 1] if t_reference == "interfaces" else u[j + 1] - u[0])
        rs, rp = r_te(j, j + 1), r_tm(j, j + 1)
        g = gamma_s * e
        inv = 1.0 / (1.0 + rs * g)
        gamma_s = (rs + g) * inv
        t_s = t_s * (1.0 + rs) * inv
        g = gamma_p * e
        inv = 1.0 / (1.0 + rp * g)
        gamma_p = (rp + g) * inv
        t_p = t_p * (1.0 + rp) * inv
    propagation = np.exp(-1j * phase)
    t_te = t_s * propagation
    t_tm = t_p * propagation * (np.sqrt(eta0) / np.sqrt(eta_out))
    grazing = cos2 == 0.0
    if np.any(grazing):
        # Exactly grazing: the first interface to a different medium has r = -1, which
        # makes R = -1 and T = 0 whatever lies behind it; complex division only gets
        # there to within rounding. A wall identical to the incident medium is no wall.
        differs = np.zeros(np.broadcast_shapes(eta0.shape, *(e.shape for e in etas[1:])), bool)
        for e in etas[1:]:
            differs = differs | (e != eta0)
        wall = grazing & differs
        gamma_s, gamma_p = (np.where(wall, -1.0 + 0.0j, g) for g in (gamma_s, gamma_p))
        t_te, t_tm = (np.where(wall, 0.0j, t) for t in (t_te, t_tm))
    return gamma_s, gamma_p, t_te, t_tm


def _check_finite(c: SlabCoefficients) -> None:
    for name, value in zip(c._fields, c):
        if not np.all(np.isfinite(value)):
            raise FloatingPointError(
                f"multilayer: non-finite {name} ({np.count_nonzero(~np.isfinite(value))} "
                f"value(s)); check the layer permittivities")


def fresnel_coefficients(eta: ArrayLike, angle_rad: ArrayLike,
                         eta_incident: ArrayLike = 1.0) -> SlabCoefficients:
    """Fresnel coefficients of the interface between two half-spaces [1]_.

    ``r_TE = (kz_1 - kz_2) / (kz_1 + kz_2)``,
    ``r_TM = (eta_2 kz_1 - eta_1 kz_2) / (eta_2 kz_1 + eta_1 kz_2)``,
    ``t_TE = 1 + r_TE``, ``t_TM = (1 + r_TM) n_1 / n_2``; from vacuum these are
    ITU-R P.2040-3 eqs. 37 (and Sionna's
    ``fresnel_reflection_coefficients_simplified``).

    Parameters
    ----------
    eta : array_like of complex
        Complex relative permittivity of the second half-space [1].
    angle_rad : array_like of float
        Angle of incidence [rad] in [0, pi/2].
    eta_incident : array_like of float, optional
        Relative permittivity of the lossless incident half-space [1].

    Returns
    -------
    SlabCoefficients
        Arrays of the broadcast shape of ``eta`` and ``angle_rad``; ``t`` is
        referred to the interface.
    """
    eta = np.asarray(eta, dtype=np.complex128)
    # The frequency does not enter a single interface; any positive value works.
    return multilayer_coefficients(np.zeros(eta.shape + (0,)), np.zeros(0), 1.0, angle_rad,
                                   eta_incident=eta_incident, eta_exit=eta,
                                   t_reference="interfaces")


def sionna_slab_coefficients(eta: ArrayLike, thickness_m: float | ArrayLike,
                             frequency_hz: ArrayLike, angle_rad: ArrayLike) -> SlabCoefficients:
    """Sionna RT's single-slab coefficients, ITU-R P.2040-3 eqs. 43-44 [1]_ [4]_.

    The same operations as Sionna RT 2.2's ``itu_coefficients_single_layer_slab``
    (in float64 instead of Sionna's float32)::

        q   = (2 pi d / lambda) sqrt(eta - sin^2 theta)              (44)
        R   = r' (1 - exp(-2jq)) / (1 - r'^2 exp(-2jq))             (43a)
        T   = (1 - r'^2) exp(-jq) / (1 - r'^2 exp(-2jq))            (43b)

    with ``r'`` the Fresnel coefficients from vacuum (eq. 37). In Sionna the ray
    is not deflected and the slab adds no path length: the slab's whole phase is
    inside ``T``, whose phase reference is therefore the two faces of the slab
    (``t_reference="interfaces"`` of :func:`multilayer_coefficients`), not a
    free-space path through it.

    Parameters
    ----------
    eta : array_like of complex
        Complex relative permittivity of the slab [1]; broadcasts with the
        frequency and angle (shape ``S``).
    thickness_m : float or array_like
        Slab thickness [m], >= 0; broadcasts to ``S``.
    frequency_hz : array_like of float
        Frequency [Hz], > 0.
    angle_rad : array_like of float
        Angle of incidence [rad] in [0, pi/2].

    Returns
    -------
    SlabCoefficients
        Arrays of shape ``S``. Vacuum at grazing incidence and zero thickness,
        where the formula is 0/0, give the limits of the exact model
        (``R = 0`` for vacuum; ``R = 0, T = 1`` for zero thickness).

    Notes
    -----
    For one homogeneous slab in vacuum this is the exact plane-wave solution, so
    it equals :func:`multilayer_coefficients` with ``t_reference="interfaces"``
    to rounding; with the default ``"free_space"`` reference the two ``T`` differ
    by the factor ``exp(+j k0 d cos theta)`` only. ``exp(-jq)`` decays
    (``Im q <= 0`` for the principal root Sionna uses, as Im(eta) <= 0), so this
    formula cannot overflow either. Sionna cannot represent several layers; a
    multilayer wall modelled by one equivalent slab differs from the exact stack
    (see validation/README.md for measured differences).

    References
    ----------
    .. [4] Sionna RT 2.2.0, ``itu_coefficients_single_layer_slab``.
    """
    eta = np.asarray(eta, dtype=np.complex128)
    _check_eta(eta, "eta")
    d = np.asarray(thickness_m, dtype=np.float64)
    if not np.all(np.isfinite(d)) or np.any(d < 0.0):
        raise ValueError("thickness_m must be finite and >= 0 m")
    k0 = _wavenumber_vacuum(frequency_hz)
    cos2 = _cos2_of_angle(angle_rad)
    cos_theta = np.sqrt(cos2)
    sin2 = 1.0 - cos2                                    # as Sionna: 1 - cos^2
    a = np.sqrt(eta - sin2)                              # principal root, as Sionna
    q = (k0 * d) * a                                     # 2 pi d / lambda * a
    r_te_p = _safe_ratio(cos_theta - a, cos_theta + a)   # eq. 37a
    r_tm_p = _safe_ratio(eta * cos_theta - a, eta * cos_theta + a)   # eq. 37b
    exp_q = np.exp(-1j * q)
    exp_2q = np.exp(-2j * q)
    out = []
    for rp in (r_te_p, r_tm_p):
        rp2 = rp * rp
        out.append(_safe_ratio(rp * (1.0 - exp_2q), 1.0 - rp2 * exp_2q))
    for rp in (r_te_p, r_tm_p):
        rp2 = rp * rp
        den = 1.0 - rp2 * exp_2q
        t = _safe_ratio((1.0 - rp2) * exp_q, den)
        out.append(np.where(den == 0.0, 1.0 + 0.0j, t))   # d = 0 at grazing: identity
    wall = (cos2 == 0.0) & (eta != 1.0) & (d > 0.0)
    if np.any(wall):   # exactly grazing: r' = -1, so R = -1 and T = 0 (exact, not rounded)
        out = [np.where(wall, -1.0 + 0.0j, x) for x in out[:2]] + \
              [np.where(wall, 0.0j, x) for x in out[2:]]
    shape = np.broadcast_shapes(eta.shape, d.shape, k0.shape, cos2.shape)
    res = SlabCoefficients(*(np.broadcast_to(x, shape).astype(np.complex128, copy=False)
                             for x in out))
    _check_finite(res)
    return res


def _material_layers(material: SurfaceMaterial) -> tuple[list[Material], np.ndarray]:
    if isinstance(material, LayerStack):
        return [m for m, _ in material.layers], material.thicknesses_m
    if isinstance(material, Material):
        return [material], np.array([material.thickness_m], dtype=np.float64)
    raise TypeError(f"expected a raypath.physics.materials.Material or LayerStack, "
                    f"got {type(material).__name__}")


def stack_coefficients(material: SurfaceMaterial, frequency_hz: ArrayLike, angle_rad: ArrayLike,
                       *, incident: Material | None = None, exit: Material | None = None,
                       t_reference: TReference = "free_space") -> SlabCoefficients:
    """Exact coefficients of a material's wall: a slab of ``material.thickness_m`` or a stack.

    Parameters
    ----------
    material : Material or LayerStack
        A homogeneous material (one slab of ``material.thickness_m`` [m]) or a
        layer stack (front to back).
    frequency_hz : array_like of float
        Frequency [Hz], > 0, shape broadcastable with ``angle_rad``
        (e.g. ``(n_f, 1)`` against ``(1, n_theta)``).
    angle_rad : array_like of float
        Angle of incidence [rad] in [0, pi/2].
    incident, exit : Material, optional
        Half-space materials (default vacuum). The incident one must be lossless.
    t_reference : {"free_space", "interfaces"}, optional
        Phase reference of ``T`` (see :func:`multilayer_coefficients`).

    Returns
    -------
    SlabCoefficients
        Arrays of the broadcast shape of ``frequency_hz`` and ``angle_rad``.
    """
    layers, thickness = _material_layers(material)
    f = np.asarray(frequency_hz, dtype=np.float64)
    eta = np.stack([m.eta(f) for m in layers], axis=-1)
    eta0 = 1.0 if incident is None else incident.eta(f)
    eta_out = 1.0 if exit is None else exit.eta(f)
    return multilayer_coefficients(eta, thickness, f, angle_rad, eta_incident=eta0,
                                   eta_exit=eta_out, t_reference=t_reference)


def surface_coefficients(material: SurfaceMaterial, frequency_hz: ArrayLike,
                         angle_rad: ArrayLike, mode: SurfaceModel = "multilayer"
                         ) -> tuple[ComplexArray, ComplexArray, ComplexArray, ComplexArray]:
    """Coefficients of a face's material, as the path solver applies them.

    Parameters
    ----------
    material : Material or LayerStack
        The face's material: a homogeneous slab of ``material.thickness_m`` [m]
        or a layer stack, with vacuum on both sides.
    frequency_hz : array_like of float
        Frequency [Hz], > 0; broadcasts against ``angle_rad`` to the shape ``S``.
    angle_rad : array_like of float
        Local angle of incidence [rad] in [0, pi/2].
    mode : {"multilayer", "sionna_slab"}, optional
        ``"multilayer"``: exact stack, ``T`` referred to a straight free-space
        path through the wall's thickness (vacuum wall: ``T = 1``).
        ``"sionna_slab"``: Sionna RT's single slab (eqs. 43-44), ``T`` exactly
        as Sionna applies it at a surface that adds no path length. A layer
        stack is accepted in this mode only if it has a single layer.

    Returns
    -------
    (r_te, r_tm, t_te, t_tm) : tuple of complex128 arrays, shape ``S``
        In the Sionna RT (s, p) bases of the module conventions.
    """
    if mode == "multilayer":
        return tuple(stack_coefficients(material, frequency_hz, angle_rad))  # type: ignore[return-value]
    if mode == "sionna_slab":
        layers, thickness = _material_layers(material)
        if len(layers) != 1:
            raise ValueError(f"sionna_slab mode models one homogeneous slab; material "
                             f"{getattr(material, 'name', material)!r} has {len(layers)} layers "
                             f"(use mode='multilayer')")
        f = np.asarray(frequency_hz, dtype=np.float64)
        return tuple(sionna_slab_coefficients(layers[0].eta(f), float(thickness[0]), f,
                                              angle_rad))  # type: ignore[return-value]
    raise ValueError(f"mode must be 'multilayer' or 'sionna_slab', got {mode!r}")
