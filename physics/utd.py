"""Uniform theory of diffraction (UTD) for a straight wedge: coefficients and edge-fixed basis.

Conventions
-----------
- SI units: distances in metres [m], wavenumber in radians per metre [rad/m],
  angles in radians [rad].
- Time-harmonic factor exp(+j 2 pi f t): a wave travelling a distance r carries
  exp(-j k r). Kouyoumjian and Pathak [1]_ use the same factor, so their formulas are
  used as printed.
- The wedge has exterior angle ``n pi`` with ``1 <= n <= 2`` (``n = 2``: half-plane or
  thin screen; ``n = 1.5``: right-angled corner; ``n -> 1``: an almost flat face).
  The *0-face* lies at ``phi = 0`` and the *n-face* at ``phi = n pi``; ``phi`` (for the
  diffracted ray, towards the observer) and ``phi_prime`` (for the incident ray,
  towards the source) are measured around the edge from the 0-face through the
  exterior, so both lie in ``[0, n pi]``.
- ``beta0`` is the angle between the incident ray and the edge, in ``(0, pi)``; by
  the law of edge diffraction it is also the angle between the edge and the
  diffracted ray (Keller cone).
- The edge direction ``e`` is oriented so that ``t0 = n0 x e`` points from the edge
  into the 0-face, ``n0`` being the 0-face normal pointing into the exterior. Then
  ``(t0, n0, e)`` is right-handed and the direction of angle ``phi`` in the plane
  normal to the edge is ``cos(phi) t0 + sin(phi) n0`` (Sionna RT orients its wedges
  the same way).

Total field
-----------
For a scalar problem (soft: ``u`` = electric field along the edge, Dirichlet on a
perfect conductor; hard: ``u`` = magnetic field along the edge, Neumann) the total
field at distance ``s`` from the diffraction point is::

    u = U_i u_i + U_r0 u_r0 + U_rn u_rn + u_i(Q) D A(s) exp(-j k s)

with ``u_r0``, ``u_rn`` the fields reflected by the faces (``R u_i`` of the image
sources; ``R = -1`` soft, ``+1`` hard on a perfect conductor), ``u_i(Q)`` the
incident field at the diffraction point, ``D`` the coefficient ``Ds`` or ``Dh`` of
:func:`utd_coefficients`, ``A`` the spreading factor of :func:`spreading_factor`,
and ``U_i, U_r0, U_rn`` the lit indicators of :func:`go_indicators` (1 lit,
0 shadowed, 1/2 exactly on a boundary). In the vector form of [1]_ the diffracted
electric field is ``[E_beta0, E_phi]^d = M [E_beta0', E_phi']^i(Q) A exp(-j k s)``
with ``M = diag(-Ds, -Dh)`` (:func:`diffraction_matrix`) in the edge-fixed bases of
:func:`edge_fixed_basis`.
Both forms describe the same field: at normal incidence ``beta0_hat' = -e`` and
``beta0_hat = +e``, so the minus sign of ``M`` turns into ``u_d = +Ds u_i`` for the
soft scalar, and likewise for the hard one.

References
----------
.. [1] R. G. Kouyoumjian and P. H. Pathak, "A uniform geometrical theory of
   diffraction for an edge in a perfectly conducting surface", Proc. IEEE 62(11),
   1448-1461, 1974: the diffraction coefficients ``Ds``, ``Dh`` (the four
   cotangent terms), the transition function ``F(x)``, the integers ``N+-``, the
   functions ``a+-(beta)``, the distance parameter ``L`` for plane, cylindrical,
   conical and spherical incidence, and the edge-fixed ray coordinates.
.. [2] D. A. McNamara, C. W. I. Pistorius and J. A. G. Malherbe, "Introduction to the
   Uniform Geometrical Theory of Diffraction", Artech House, 1990 (the limiting
   form of ``cot(.) F(.)`` at the shadow and reflection boundaries).
.. [3] R. J. Luebbers, "Finite conductivity uniform GTD versus knife edge diffraction
   in prediction of propagation path loss", IEEE Trans. Antennas Propag. 32(1),
   70-76, 1984 (heuristic coefficient for lossy wedges).
.. [4] S. G. Johnson, "Faddeeva Package" (the algorithm behind
   ``scipy.special.wofz``): w(z) = exp(-z^2) erfc(-j z).
.. [5] P. D. Holm, "A new heuristic UTD diffraction coefficient for nonperfectly
   conducting wedges", IEEE Trans. Antennas Propag. 48(8), 1211-1219, 2000 (the form
   used is quoted from implementations; see :func:`holm_weights`).

Notes
-----
Equation, section and chapter numbers of [1]_ and [2]_ are not quoted because
they could not be checked against the texts while this module was written; the
formulas are identified by name and were verified against exact solutions
instead (``tests/test_utd.py``, ``validation/utd_exact.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.special import wofz

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

Incidence = Literal["plane", "cylindrical", "spherical"]

BOUNDARY_TOL_RAD = 1e-13
"""Angular distance [rad] under which a point counts as exactly on a shadow or
reflection boundary (a few hundred ulps of 2 pi; well below 1e-12 rad)."""

ANGLE_TOL_RAD = 1e-9
"""How far [rad] ``phi`` or ``phi_prime`` may lie outside ``[0, n pi]`` before it is an
error (values within it are clipped onto the face)."""

KELLER_TOL = 1e-9
"""Largest accepted ``|s_out . e - s_in . e|`` in :func:`edge_fixed_basis` [1]."""

_EXP_J_PI_4 = np.exp(0.25j * np.pi)
_EXP_J_3PI_4 = np.exp(0.75j * np.pi)
_SQRT_2PI = np.sqrt(2.0 * np.pi)

PEC_REFLECTION = (-1.0, 1.0)
"""Reflection coefficients (soft, hard) of a perfectly conducting face."""


class UtdDomainError(ValueError):
    """An input outside the domain where the UTD coefficient is defined."""


# --------------------------------------------------------------------------------------
# Transition function
# --------------------------------------------------------------------------------------

def transition_function(x: ArrayLike) -> ComplexArray:
    """Kouyoumjian-Pathak transition function ``F(x)`` [1]_, overflow-free.

    ``F(x) = 2 j sqrt(x) exp(j x) int_{sqrt(x)}^inf exp(-j tau^2) d tau``, evaluated as

    ``F(x) = sqrt(pi x) exp(j pi/4) w(sqrt(x) exp(j 3 pi/4))``

    with the Faddeeva function ``w(z) = exp(-z^2) erfc(-j z)`` [4]_. The argument of
    ``w`` lies on the ray ``arg z = 3 pi/4`` of the upper half-plane, where ``|w| <= 1``,
    so nothing overflows and no Fresnel integral is subtracted from 1/2 (the textbook
    form loses about ``log10(x)/2`` digits at large ``x``).

    Parameters
    ----------
    x : array_like
        Argument [1], ``x >= 0`` and finite (in the UTD, ``x = k L a+-(beta)``).

    Returns
    -------
    ndarray of complex128
        ``F(x)``, same shape as ``x``. ``F(0) = 0``; ``F(x) -> 1`` as ``x -> inf``;
        ``F(x) ~ sqrt(pi x) exp(j (pi/4 + x))`` as ``x -> 0``.

    Notes
    -----
    Derivation: with ``z = exp(j pi/4) tau``, ``int_a^inf exp(-j tau^2) d tau =
    exp(-j pi/4) (sqrt(pi)/2) erfc(exp(j pi/4) a)`` and ``erfc(z) = exp(-z^2) w(j z)``;
    the factor ``exp(-z^2) = exp(-j x)`` cancels ``exp(j x)``. Relative error against
    40-digit mpmath values (through the Fresnel integrals) for 1e-12 <= x <= 1e12:
    at most 1e-14 over 3000 log-uniform random points, median 2e-16
    (``tests/test_utd.py`` asserts 1e-13).
    """
    x = np.asarray(x, dtype=np.float64)
    if np.any(~np.isfinite(x)) or np.any(x < 0):
        raise UtdDomainError("transition_function: x must be finite and >= 0")
    r = np.sqrt(x)
    return np.sqrt(np.pi) * r * _EXP_J_PI_4 * wofz(r * _EXP_J_3PI_4)


# --------------------------------------------------------------------------------------
# N+-, a+- and the cotangent terms
# --------------------------------------------------------------------------------------

def n_integers(beta: ArrayLike, n: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The integers ``N+`` and ``N-`` of [1]_ that most nearly satisfy ``2 pi n N+- - beta = +-pi``.

    Parameters
    ----------
    beta : array_like
        ``phi -+ phi_prime`` [rad].
    n : array_like
        Exterior wedge angle over pi [1].

    Returns
    -------
    (N_plus, N_minus) : tuple of ndarray of float64
        Integer-valued, broadcast shape of the inputs. Where two integers are equally
        near (``|2 pi n N - beta -+ pi| = n pi``) the term they enter vanishes, so the
        choice does not matter.
    """
    beta = np.asarray(beta, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    two_pi_n = 2.0 * np.pi * n
    return np.round((beta + np.pi) / two_pi_n), np.round((beta - np.pi) / two_pi_n)


def a_functions(beta: ArrayLike, n: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``a+-(beta) = 2 cos^2((2 pi n N+- - beta) / 2)`` of [1]_.

    Parameters
    ----------
    beta : array_like
        ``phi -+ phi_prime`` [rad].
    n : array_like
        Exterior wedge angle over pi [1].

    Returns
    -------
    (a_plus, a_minus) : tuple of ndarray of float64
        Values in ``[0, 2]``; ``a`` vanishes on the shadow or reflection boundary of
        its term. With the offset ``eps`` of :func:`boundary_offsets`,
        ``a = 2 sin^2(eps / 2)`` exactly.
    """
    beta = np.asarray(beta, dtype=np.float64)
    n_plus, n_minus = n_integers(beta, n)
    two_pi_n = 2.0 * np.pi * np.asarray(n, dtype=np.float64)
    return (2.0 * np.cos((two_pi_n * n_plus - beta) / 2.0) ** 2,
            2.0 * np.cos((two_pi_n * n_minus - beta) / 2.0) ** 2)


def boundary_offsets(n: ArrayLike, phi: ArrayLike, phi_prime: ArrayLike
                     ) -> tuple[FloatArray, FloatArray]:
    """Signed angular offsets ``eps_i`` of the four cotangent terms from their boundaries.

    Term ``i`` of the coefficient is ``cot(theta_i) F(k L a_i)`` with [1]_

    - term 0: ``theta = (pi + (phi - phi'))/2n``, ``a = a+(phi - phi')``, singular on the
      incident shadow boundary ``phi = phi' - pi``;
    - term 1: ``theta = (pi - (phi - phi'))/2n``, ``a = a-(phi - phi')``, incident shadow
      boundary ``phi = phi' + pi``;
    - term 2: ``theta = (pi - (phi + phi'))/2n``, ``a = a-(phi + phi')``, reflection
      boundary of the 0-face ``phi + phi' = pi``;
    - term 3: ``theta = (pi + (phi + phi'))/2n``, ``a = a+(phi + phi')``, reflection
      boundary of the n-face ``phi + phi' = (2n - 1) pi``.

    ``eps_i = 2 n theta_i - 2 pi n m_i`` with ``m_i`` the integer of that term
    (``N+`` for the ``+`` terms, ``-N-`` for the ``-`` terms), so that
    ``cot(theta_i) = cot(eps_i / 2n)`` and ``a_i = 2 sin^2(eps_i / 2)`` exactly, and
    ``|eps_i| <= n pi``. ``eps_i > 0`` on the lit side of the boundary (the side where
    the incident or reflected field of that boundary exists), ``eps_i < 0`` on the
    shadow side.

    Parameters
    ----------
    n : array_like
        Exterior wedge angle over pi [1].
    phi, phi_prime : array_like
        Observation and incidence angles [rad], measured from the 0-face.

    Returns
    -------
    (eps, m) : tuple of ndarray of float64
        Each of shape ``(4,) + broadcast shape``: the offsets [rad] and the integers
        ``N+-`` of the terms (as float).
    """
    n, phi, phi_prime = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                              for v in (n, phi, phi_prime)))
    beta_m = phi - phi_prime
    beta_p = phi + phi_prime
    two_pi_n = 2.0 * np.pi * n
    np_m, nm_m = n_integers(beta_m, n)
    np_p, nm_p = n_integers(beta_p, n)
    eps = np.stack([np.pi + beta_m - two_pi_n * np_m,
                    np.pi - beta_m + two_pi_n * nm_m,
                    np.pi - beta_p + two_pi_n * nm_p,
                    np.pi + beta_p - two_pi_n * np_p])
    return eps, np.stack([np_m, nm_m, nm_p, np_p])


def _sign(eps: FloatArray, tol: float) -> FloatArray:
    return np.where(eps > tol, 1.0, np.where(eps < -tol, -1.0, 0.0))


def _scaled_cot_f(eps: FloatArray, n: FloatArray, kl: FloatArray, tol: float) -> ComplexArray:
    """``cot(eps/2n) F(2 k L sin^2(eps/2)) / sqrt(k L)``: uniform in eps, finite at kL = 0."""
    # cot(eps/2n) |sin(eps/2)| = sgn(eps) cos(eps/2n) sin(eps/2) / sin(eps/2n), and the
    # ratio of sines is n sinc(eps/2pi) / sinc(eps/2n pi): smooth, -> n at eps = 0.
    ratio = n * np.cos(eps / (2.0 * n)) * np.sinc(eps / (2.0 * np.pi)) / np.sinc(
        eps / (2.0 * np.pi * n))
    z = np.sqrt(2.0 * kl) * np.abs(np.sin(eps / 2.0)) * _EXP_J_3PI_4
    return _sign(eps, tol) * _SQRT_2PI * _EXP_J_PI_4 * ratio * wofz(z)


def scaled_cot_f_derivative(eps: FloatArray, n: FloatArray, kl: FloatArray,
                             tol: float) -> ComplexArray:
    """d/d eps of :func:`_scaled_cot_f`: continuous through eps = 0 (the jump's derivative,
    a delta, is left out: it is the geometrical-optics field's business)."""
    half = eps / 2.0
    ratio = n * np.cos(eps / (2.0 * n)) * np.sinc(eps / (2.0 * np.pi)) / np.sinc(
        eps / (2.0 * np.pi * n))
    small = np.abs(eps) < 1e-4
    e_safe = np.where(small, 1.0, eps)
    sn = np.sin(e_safe / (2.0 * n))
    big_s = np.sin(e_safe / 2.0) / sn
    d_s = (0.5 * np.cos(e_safe / 2.0) * sn
           - np.sin(e_safe / 2.0) * np.cos(e_safe / (2.0 * n)) / (2.0 * n)) / sn ** 2
    d_ratio = (-np.sin(e_safe / (2.0 * n)) / (2.0 * n) * big_s
               + np.cos(e_safe / (2.0 * n)) * d_s)
    d_ratio = np.where(small, -2.0 * n * eps * (1.0 / 24.0 + 1.0 / (12.0 * n * n)), d_ratio)
    root = np.sqrt(2.0 * kl)
    z = root * np.abs(np.sin(half)) * _EXP_J_3PI_4
    w = wofz(z)
    dw = -2.0 * z * w + 2.0j / np.sqrt(np.pi)
    sign = np.where(eps > tol, 1.0, np.where(eps < -tol, -1.0, 0.0))
    return _SQRT_2PI * _EXP_J_PI_4 * (sign * d_ratio * w
                                      + ratio * dw * root * 0.5 * np.cos(half) * _EXP_J_3PI_4)


def cot_f_term(eps: ArrayLike, n: ArrayLike, kl: ArrayLike, *,
               boundary_tol_rad: float = BOUNDARY_TOL_RAD) -> ComplexArray:
    """One cotangent term ``cot(eps / 2n) F(k L a)``, ``a = 2 sin^2(eps/2)``, uniformly in eps.

    Parameters
    ----------
    eps : array_like
        Offset [rad] of the term from its boundary (:func:`boundary_offsets`),
        ``|eps| <= n pi``.
    n : array_like
        Exterior wedge angle over pi [1].
    kl : array_like
        ``k L`` [1], >= 0.
    boundary_tol_rad : float
        ``|eps|`` at or below which the point is on the boundary [rad].

    Returns
    -------
    ndarray of complex128
        The term, broadcast shape of the inputs.

    Notes
    -----
    With ``F(x) = sqrt(pi x) exp(j pi/4) w(sqrt(x) exp(j 3pi/4))`` (see
    :func:`transition_function`) and ``sqrt(x) = sqrt(2kL) |sin(eps/2)|``, the product
    is exactly::

        sgn(eps) sqrt(2 pi k L) exp(j pi/4) [cos(eps/2n) sin(eps/2) / sin(eps/2n)]
                 w(sqrt(2kL) |sin(eps/2)| exp(j 3pi/4))

    which has no 0 * inf anywhere. Expanding ``w(z) = 1 + 2jz/sqrt(pi) + O(z^2)`` gives
    the limiting form of [1]_, [2]_ near the boundary::

        cot(eps/2n) F(k L a) ~ n [sqrt(2 pi k L) sgn(eps) - 2 k L eps exp(j pi/4)] exp(j pi/4)

    The term jumps by ``2 n sqrt(2 pi k L) exp(j pi/4)`` across the boundary; the jump
    cancels the jump of the geometrical-optics field, so the *total* field is
    continuous. Exactly on the boundary (``|eps| <= boundary_tol_rad``) ``sgn = 0``:
    the term takes the mean of its one-sided limits, to be used with the
    geometrical-optics indicator 1/2 of :func:`go_indicators`.
    """
    eps, n, kl = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (eps, n, kl)))
    if np.any(~np.isfinite(kl)) or np.any(kl < 0):
        raise UtdDomainError("cot_f_term: k L must be finite and >= 0")
    return np.sqrt(kl) * _scaled_cot_f(eps, n, kl, boundary_tol_rad)


# --------------------------------------------------------------------------------------
# Geometrical-optics indicators
# --------------------------------------------------------------------------------------

def _step(eps: FloatArray, tol: float) -> FloatArray:
    return np.where(eps > tol, 1.0, np.where(eps < -tol, 0.0, 0.5))


def go_indicators(n: ArrayLike, phi: ArrayLike, phi_prime: ArrayLike, *,
                  boundary_tol_rad: float = BOUNDARY_TOL_RAD
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Lit indicators of the incident and the two face-reflected fields of a wedge.

    Decided from the same offsets (:func:`boundary_offsets`) and tolerance as the
    diffraction coefficient, so that geometrical optics and diffraction switch at
    exactly the same angle and the total field is continuous.

    Parameters
    ----------
    n : array_like
        Exterior wedge angle over pi [1].
    phi, phi_prime : array_like
        Observation and incidence angles [rad] in ``[0, n pi]``.
    boundary_tol_rad : float
        Angular tolerance [rad] of "exactly on a boundary".

    Returns
    -------
    (u_inc, u_ref0, u_refn) : tuple of ndarray of float64
        1 where the field exists, 0 where it is shadowed, 1/2 on its boundary, for the
        incident field (lit for ``|phi - phi'| < pi``), the field reflected by the
        0-face (``phi + phi' < pi``) and by the n-face (``phi + phi' > (2n - 1) pi``).
        The reflected fields are ``R0 u_i`` from the image source at ``-phi'`` and
        ``Rn u_i`` from the image source at ``2 n pi - phi'``.
    """
    n_, phi_, phi_prime_ = _check_angles(n, phi, phi_prime)
    eps, m = boundary_offsets(n_, phi_, phi_prime_)
    tol = boundary_tol_rad
    # The ISB terms stay on their lit side wherever their integer is not 0.
    u_inc = (np.where(m[0] == 0, _step(eps[0], tol), 1.0)
             * np.where(m[1] == 0, _step(eps[1], tol), 1.0))
    u_ref0 = np.where(m[2] == 0, _step(eps[2], tol), 0.0)
    u_refn = np.where(m[3] == 1, _step(eps[3], tol), 0.0)
    return u_inc, u_ref0, u_refn


# --------------------------------------------------------------------------------------
# Distance parameter and spreading factor
# --------------------------------------------------------------------------------------

def distance_parameter(incidence: Incidence, s: ArrayLike, s_prime: ArrayLike | None = None,
                       beta0: ArrayLike = np.pi / 2) -> FloatArray:
    """Distance parameter ``L`` [m] of the transition functions [1]_.

    Parameters
    ----------
    incidence : {"plane", "cylindrical", "spherical"}
        ``"plane"``: ``L = s sin^2(beta0)``. ``"spherical"`` (point source; also
        conical): ``L = s s' sin^2(beta0) / (s + s')``. ``"cylindrical"`` (line source
        parallel to the edge): ``L = s s' sin^2(beta0) / (s + s')`` with ``s, s'`` the
        ray lengths, which at normal incidence is the ``rho rho' / (rho + rho')`` of
        [1]_ (for oblique incidence it follows from the general astigmatic form with
        ``rho_e = rho_2 = inf``, ``rho_1 = s'``; see
        :func:`distance_parameter_astigmatic`).
    s : array_like
        Distance [m] from the diffraction point to the observer along the ray, >= 0.
    s_prime : array_like, optional
        Distance [m] from the source (or its caustic) to the diffraction point, > 0;
        required for cylindrical and spherical incidence.
    beta0 : array_like
        Angle [rad] between the incident ray and the edge.

    Returns
    -------
    ndarray of float64
        ``L`` [m], broadcast shape of the inputs.
    """
    s = _nonnegative("s", s)
    sin2 = np.sin(np.asarray(beta0, dtype=np.float64)) ** 2
    if incidence == "plane":
        return s * sin2
    if incidence in ("cylindrical", "spherical"):
        if s_prime is None:
            raise UtdDomainError(f"distance_parameter: {incidence} incidence needs s_prime")
        sp = _positive("s_prime", s_prime)
        return s * sp * sin2 / (s + sp)
    raise UtdDomainError(f"distance_parameter: unknown incidence {incidence!r}; "
                         "use 'plane', 'cylindrical' or 'spherical'")


def distance_parameter_astigmatic(s: ArrayLike, rho_e: ArrayLike, rho_1: ArrayLike,
                                  rho_2: ArrayLike, beta0: ArrayLike) -> FloatArray:
    """General ``L = s (rho_e + s) rho_1 rho_2 sin^2(beta0) / (rho_e (rho_1 + s)(rho_2 + s))`` [1]_.

    Parameters
    ----------
    s : array_like
        Distance [m] from the diffraction point to the observer, >= 0.
    rho_e : array_like
        Radius of curvature [m] of the incident wavefront in the edge-fixed plane of
        incidence (containing the edge and the incident ray); ``inf`` allowed.
    rho_1, rho_2 : array_like
        Principal radii of curvature [m] of the incident wavefront at the diffraction
        point; ``inf`` allowed (plane wave: all three infinite).
    beta0 : array_like
        Angle [rad] between the incident ray and the edge.

    Returns
    -------
    ndarray of float64
        ``L`` [m]. Infinite radii are handled as limits (``rho / (rho + s) -> 1``).
    """
    s = _nonnegative("s", s)

    def ratio(rho):  # rho / (rho + s), 1 for rho = inf
        rho = _positive_or_inf("radius of curvature", rho)
        return np.where(np.isinf(rho), 1.0, rho / np.where(np.isinf(rho), 1.0, rho + s))

    rho_e = _positive_or_inf("rho_e", rho_e)
    edge = np.where(np.isinf(rho_e), 1.0, (rho_e + s) / np.where(np.isinf(rho_e), 1.0, rho_e))
    return s * edge * ratio(rho_1) * ratio(rho_2) * np.sin(np.asarray(beta0, np.float64)) ** 2


def spreading_factor(incidence: Incidence, s: ArrayLike,
                     s_prime: ArrayLike | None = None) -> FloatArray:
    """Spreading factor ``A(s)`` [m^-1/2] of the diffracted ray of a straight edge [1]_.

    ``1/sqrt(s)`` for plane and cylindrical incidence, ``sqrt(s' / (s (s + s')))`` for
    spherical incidence. Infinite at ``s = 0`` (the edge is a caustic); use
    :func:`diffracted_amplitude` for the product ``D A``, which is finite there.
    """
    s = _nonnegative("s", s)
    with np.errstate(divide="ignore"):
        if incidence in ("plane", "cylindrical"):
            return 1.0 / np.sqrt(s)
        if incidence == "spherical":
            if s_prime is None:
                raise UtdDomainError("spreading_factor: spherical incidence needs s_prime")
            sp = _positive("s_prime", s_prime)
            return np.sqrt(sp / (s * (s + sp)))
    raise UtdDomainError(f"spreading_factor: unknown incidence {incidence!r}")


# --------------------------------------------------------------------------------------
# The coefficients
# --------------------------------------------------------------------------------------

def _check_angles(n, phi, phi_prime, tol: float = ANGLE_TOL_RAD):
    n, phi, phi_prime = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                              for v in (n, phi, phi_prime)))
    for name, v in (("n", n), ("phi", phi), ("phi_prime", phi_prime)):
        if np.any(~np.isfinite(v)):
            raise UtdDomainError(f"{name} must be finite")
    if np.any(n < 1.0) or np.any(n > 2.0):
        raise UtdDomainError("the exterior wedge angle n pi must have 1 <= n <= 2 "
                             f"(got n in [{n.min():g}, {n.max():g}])")
    top = n * np.pi
    for name, v in (("phi", phi), ("phi_prime", phi_prime)):
        if np.any(v < -tol) or np.any(v > top + tol):
            raise UtdDomainError(f"{name} must lie in [0, n pi] (the exterior of the wedge), "
                                 f"within {tol:g} rad")
    return n, np.clip(phi, 0.0, top), np.clip(phi_prime, 0.0, top)


def _nonnegative(name, v):
    v = np.asarray(v, dtype=np.float64)
    if np.any(~np.isfinite(v)) or np.any(v < 0):
        raise UtdDomainError(f"{name} must be finite and >= 0")
    return v


def _positive(name, v):
    v = np.asarray(v, dtype=np.float64)
    if np.any(~np.isfinite(v)) or np.any(v <= 0):
        raise UtdDomainError(f"{name} must be finite and > 0")
    return v


def _positive_or_inf(name, v):
    v = np.asarray(v, dtype=np.float64)
    if np.any(np.isnan(v)) or np.any(v <= 0):
        raise UtdDomainError(f"{name} must be > 0 (inf allowed)")
    return v


def _face_weights(reflection):
    if reflection is None:
        return PEC_REFLECTION
    r_soft, r_hard = reflection
    return np.asarray(r_soft, dtype=np.complex128), np.asarray(r_hard, dtype=np.complex128)


def _isb_weights(incident):
    if incident is None:
        return (1.0, 1.0), (1.0, 1.0)
    (w0s, w0h), (w1s, w1h) = incident
    return ((np.asarray(w0s, np.complex128), np.asarray(w0h, np.complex128)),
            (np.asarray(w1s, np.complex128), np.asarray(w1h, np.complex128)))


def _term_sums(n, phi, phi_prime, kl, reflection_0, reflection_n, tol, incident=None):
    """Sum of the four scaled terms for soft and hard: W0 Q0 + W1 Q1 + R0 Q2 + Rn Q3."""
    eps, _ = boundary_offsets(n, phi, phi_prime)
    q = _scaled_cot_f(eps, n, kl, tol)
    r0s, r0h = _face_weights(reflection_0)
    rns, rnh = _face_weights(reflection_n)
    (w0s, w0h), (w1s, w1h) = _isb_weights(incident)
    return (w0s * q[0] + w1s * q[1] + r0s * q[2] + rns * q[3],
            w0h * q[0] + w1h * q[1] + r0h * q[2] + rnh * q[3])


def utd_coefficients(n: ArrayLike, phi: ArrayLike, phi_prime: ArrayLike, beta0: ArrayLike,
                     distance_parameter_m: ArrayLike, wavenumber: ArrayLike, *,
                     reflection_0: tuple[ArrayLike, ArrayLike] | None = None,
                     reflection_n: tuple[ArrayLike, ArrayLike] | None = None,
                     incident_weights: tuple[tuple[ArrayLike, ArrayLike],
                                             tuple[ArrayLike, ArrayLike]] | None = None,
                     boundary_tol_rad: float = BOUNDARY_TOL_RAD
                     ) -> tuple[ComplexArray, ComplexArray]:
    """Soft and hard UTD diffraction coefficients ``Ds``, ``Dh`` [m^1/2] of a wedge [1]_.

    ``D = -exp(-j pi/4) / (2 n sqrt(2 pi k) sin(beta0)) [T0 + T1 + R0 T2 + Rn T3]``

    with the four cotangent terms ``T_i = cot(theta_i) F(k L a_i)`` listed in
    :func:`boundary_offsets`. For a perfect conductor ``R0 = Rn = -1`` (soft) and
    ``+1`` (hard), which is the coefficient of [1]_; other face coefficients give the
    heuristic of Luebbers [3]_ (see :func:`luebbers_reflection_coefficients`).

    Parameters
    ----------
    n : array_like
        Exterior wedge angle over pi [1], ``1 <= n <= 2`` (2: half-plane).
    phi, phi_prime : array_like
        Angles [rad] of the diffracted and the incident ray, measured from the 0-face
        around the edge, in ``[0, n pi]`` (``phi_prime`` is the direction from the
        edge towards the source).
    beta0 : array_like
        Angle [rad] between the incident ray and the edge, ``0 < beta0 < pi``.
    distance_parameter_m : array_like
        ``L`` [m] (:func:`distance_parameter`), >= 0.
    wavenumber : array_like
        ``k = 2 pi f / c`` [rad/m], > 0.
    reflection_0, reflection_n : tuple of array_like, optional
        ``(R_soft, R_hard)`` weights of the reflection-boundary terms of the 0-face and
        the n-face; ``None`` means a perfect conductor ``(-1, +1)``.
    incident_weights : ((W0_soft, W0_hard), (W1_soft, W1_hard)), optional
        Weights of the two incident-shadow-boundary terms ``T0`` and ``T1``; ``None``
        means 1 (Kouyoumjian-Pathak, Luebbers). Holm's heuristic puts ``R0 Rn`` on one
        of them (:func:`holm_weights`).
    boundary_tol_rad : float
        Tolerance [rad] of "exactly on a shadow or reflection boundary".

    Returns
    -------
    (ds, dh) : tuple of ndarray of complex128
        Coefficients [m^1/2], broadcast shape of the inputs. Finite everywhere in the
        domain, including on and arbitrarily near the shadow and reflection
        boundaries (uniform form of :func:`cot_f_term`) and at ``L = 0`` (value 0).

    Raises
    ------
    UtdDomainError
        For ``n`` outside ``[1, 2]``, angles outside ``[0, n pi]``, ``beta0`` not in
        ``(0, pi)`` (incidence along the edge: the Keller cone degenerates and
        ``1/sin(beta0)`` is singular; :func:`diffracted_amplitude` gives the finite
        limit of ``D A`` there), negative ``L`` or non-positive ``k``.

    Notes
    -----
    Grazing incidence (``phi_prime = 0`` or ``n pi``): the incident and reflected
    fields coincide; with ``u_i`` the incident field *alone* (the reflected field
    counted separately by the geometrical optics), ``Dh`` is used as is and ``Ds``
    vanishes identically. The factor 1/2 of [1]_ for grazing incidence applies when
    ``u_i`` is taken to be the total (incident plus reflected) grazing field instead.
    Reciprocity: ``D(phi, phi') = D(phi', phi)`` for a perfect conductor.
    """
    n_, phi_, phi_prime_ = _check_angles(n, phi, phi_prime)
    sin_b = _sin_beta0(beta0, allow_zero=False)
    k = _positive("wavenumber", wavenumber)
    big_l = _nonnegative("distance_parameter_m", distance_parameter_m)
    n_, phi_, phi_prime_, sin_b, k, big_l = np.broadcast_arrays(n_, phi_, phi_prime_, sin_b,
                                                                k, big_l)
    kl = k * big_l
    sum_s, sum_h = _term_sums(n_, phi_, phi_prime_, kl, reflection_0, reflection_n,
                              boundary_tol_rad, incident_weights)
    # T_i = sqrt(kL) Q_i, so D = -exp(-j pi/4) sqrt(L) / (2 n sqrt(2 pi) sin b0) * sum Q.
    pre = -np.conj(_EXP_J_PI_4) * np.sqrt(big_l) / (2.0 * n_ * _SQRT_2PI * sin_b)
    return pre * sum_s, pre * sum_h


D_EPS_D_PHI = np.array([1.0, -1.0, -1.0, 1.0])
"""d eps_i / d phi of the four offsets of :func:`boundary_offsets` (eps = pi + beta-,
pi - beta-, pi - beta+, pi + beta+ minus multiples of 2 pi n; beta-/+ = phi -/+ phi')."""
D_EPS_D_PHI_PRIME = np.array([-1.0, 1.0, -1.0, 1.0])
"""d eps_i / d phi' of the same four offsets."""


def utd_coefficient_derivatives(n: ArrayLike, phi: ArrayLike, phi_prime: ArrayLike,
                                beta0: ArrayLike, distance_parameter_m: ArrayLike,
                                wavenumber: ArrayLike, wrt: Literal["phi", "phi_prime"], *,
                                reflection_0: tuple[ArrayLike, ArrayLike] | None = None,
                                reflection_n: tuple[ArrayLike, ArrayLike] | None = None,
                                incident_weights: tuple[tuple[ArrayLike, ArrayLike],
                                                        tuple[ArrayLike, ArrayLike]]
                                | None = None,
                                boundary_tol_rad: float = BOUNDARY_TOL_RAD
                                ) -> tuple[ComplexArray, ComplexArray]:
    """``dDs/d(wrt)``, ``dDh/d(wrt)`` [m^1/2 / rad] of :func:`utd_coefficients` at fixed ``L``.

    The slope-diffraction coefficients of Kouyoumjian-Pathak [1]_ are ``(1 / (j k
    sin(beta0))) dD/dphi'``; the diffracted field of an incident field with transverse
    derivative ``du/dn`` (along the direction of increasing ``phi'``) gains
    ``(1/(j k sin beta0)) (du/dn) dD/dphi' A exp(-j k s)``. The derivative of each uniform
    term is continuous through its boundary (the jump's delta belongs to the
    geometrical-optics field), so the slope term is continuous everywhere; the face
    weights are held constant (their angle dependence is a heuristic's, not a wave's).
    Parameters as in :func:`utd_coefficients`; ``wrt`` picks ``phi`` or ``phi_prime``.
    """
    n_, phi_, phi_prime_ = _check_angles(n, phi, phi_prime)
    sin_b = _sin_beta0(beta0, allow_zero=False)
    k = _positive("wavenumber", wavenumber)
    big_l = _nonnegative("distance_parameter_m", distance_parameter_m)
    n_, phi_, phi_prime_, sin_b, k, big_l = np.broadcast_arrays(n_, phi_, phi_prime_, sin_b,
                                                                k, big_l)
    if wrt not in ("phi", "phi_prime"):
        raise UtdDomainError("wrt must be 'phi' or 'phi_prime'")
    slope = D_EPS_D_PHI if wrt == "phi" else D_EPS_D_PHI_PRIME
    eps, _ = boundary_offsets(n_, phi_, phi_prime_)
    kl = k * big_l
    dq = scaled_cot_f_derivative(eps, n_, kl, boundary_tol_rad) * slope.reshape(
        (4,) + (1,) * n_.ndim)
    r0s, r0h = _face_weights(reflection_0)
    rns, rnh = _face_weights(reflection_n)
    (w0s, w0h), (w1s, w1h) = _isb_weights(incident_weights)
    sum_s = w0s * dq[0] + w1s * dq[1] + r0s * dq[2] + rns * dq[3]
    sum_h = w0h * dq[0] + w1h * dq[1] + r0h * dq[2] + rnh * dq[3]
    pre = -np.conj(_EXP_J_PI_4) * np.sqrt(big_l) / (2.0 * n_ * _SQRT_2PI * sin_b)
    return pre * sum_s, pre * sum_h


def diffracted_amplitude(n: ArrayLike, phi: ArrayLike, phi_prime: ArrayLike, beta0: ArrayLike,
                         wavenumber: ArrayLike, s: ArrayLike, s_prime: ArrayLike | None = None,
                         incidence: Incidence = "plane", *,
                         reflection_0: tuple[ArrayLike, ArrayLike] | None = None,
                         reflection_n: tuple[ArrayLike, ArrayLike] | None = None,
                         incident_weights: tuple[tuple[ArrayLike, ArrayLike],
                                                 tuple[ArrayLike, ArrayLike]] | None = None,
                         boundary_tol_rad: float = BOUNDARY_TOL_RAD
                         ) -> tuple[ComplexArray, ComplexArray]:
    """``D A(s)`` for soft and hard polarisation [1], finite on the edge and along it.

    The diffracted field is ``u_d = u_i(Q) D A(s) exp(-j k s)``. ``D`` grows like
    ``sqrt(L)`` and ``A`` like ``1/sqrt(s)``, so their product has a finite limit at the
    edge (``s -> 0``); and ``sqrt(L) / sin(beta0)`` stays finite for ``beta0 -> 0``
    because ``L`` is proportional to ``sin^2(beta0)``. Here the product is formed
    analytically, so both limits are evaluated without 0 * inf.

    Parameters
    ----------
    n, phi, phi_prime, beta0, wavenumber
        As in :func:`utd_coefficients`, except that ``beta0`` may be 0 or pi (the
        finite limit of the formula is returned; UTD, an asymptotic theory in ``k L``,
        is not accurate there, and the edge-fixed basis is undefined).
    s : array_like
        Distance [m] from the diffraction point to the observer, >= 0.
    s_prime : array_like, optional
        Distance [m] from the source (or the line source) to the diffraction point;
        required for cylindrical and spherical incidence.
    incidence : {"plane", "cylindrical", "spherical"}
        Wave type; ``L`` and ``A`` follow :func:`distance_parameter` and
        :func:`spreading_factor`.
    reflection_0, reflection_n, incident_weights, boundary_tol_rad
        As in :func:`utd_coefficients`.

    Returns
    -------
    (ds_a, dh_a) : tuple of ndarray of complex128
        ``Ds A`` and ``Dh A`` [1] (dimensionless: ``m^1/2 * m^-1/2``).
    """
    n_, phi_, phi_prime_ = _check_angles(n, phi, phi_prime)
    sin_b = _sin_beta0(beta0, allow_zero=True)
    k = _positive("wavenumber", wavenumber)
    s = _nonnegative("s", s)
    big_l = distance_parameter(incidence, s, s_prime, np.arcsin(sin_b))
    if incidence == "plane":
        root_l_a_over_sin = np.ones_like(s)
    else:
        sp = _positive("s_prime", s_prime)
        root_l_a_over_sin = (np.sqrt(sp / (s + sp)) if incidence == "cylindrical"
                             else sp / (s + sp))
    n_, phi_, phi_prime_, k, big_l, g = np.broadcast_arrays(n_, phi_, phi_prime_, k, big_l,
                                                            root_l_a_over_sin)
    sum_s, sum_h = _term_sums(n_, phi_, phi_prime_, k * big_l, reflection_0, reflection_n,
                              boundary_tol_rad, incident_weights)
    pre = -np.conj(_EXP_J_PI_4) * g / (2.0 * n_ * _SQRT_2PI)
    return pre * sum_s, pre * sum_h


def _sin_beta0(beta0, allow_zero: bool):
    b = np.asarray(beta0, dtype=np.float64)
    if np.any(~np.isfinite(b)) or np.any(b < 0) or np.any(b > np.pi):
        raise UtdDomainError("beta0 must lie in [0, pi]")
    sin_b = np.sin(b)
    if not allow_zero and np.any((b == 0) | (b == np.pi) | (sin_b <= 0)):
        raise UtdDomainError(
            "beta0 = 0 or pi: incidence along the edge, where the Keller cone degenerates "
            "into the edge line and D has a 1/sin(beta0) singularity; use "
            "diffracted_amplitude() for the finite limit of D*A")
    return np.abs(sin_b)


# --------------------------------------------------------------------------------------
# Lossy wedges (Luebbers 1984)
# --------------------------------------------------------------------------------------

def fresnel_half_space(cos_theta: ArrayLike, eta: ArrayLike) -> tuple[ComplexArray, ComplexArray]:
    """Fresnel reflection coefficients of a homogeneous half-space, soft and hard.

    ``r_soft = (c - r) / (c + r)``, ``r_hard = (eta c - r) / (eta c + r)`` with
    ``c = cos(theta)``, ``r = sqrt(eta - sin^2(theta))`` (principal root, ``Im r <= 0``
    for ``eta = eps_r - j sigma/(omega eps_0)``, i.e. a wave decaying into the medium
    with the exp(+j omega t) factor).

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the angle of incidence from the face normal [1], in ``[0, 1]``.
    eta : array_like
        Complex relative permittivity of the face material [1]
        (:meth:`raypath.physics.materials.Material.eta`).

    Returns
    -------
    (r_soft, r_hard) : tuple of ndarray of complex128
        ``r_soft``: electric field perpendicular to the plane of incidence (TE; the
        soft case at normal incidence on the edge), -> -1 on a perfect conductor.
        ``r_hard``: ratio of the tangential magnetic fields (TM; the hard case),
        -> +1 on a perfect conductor. Both -> -1 at grazing incidence.
    """
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)
    eta = np.asarray(eta, dtype=np.complex128)
    root = np.sqrt(eta - (1.0 - c * c))
    return (c - root) / (c + root), (eta * c - root) / (eta * c + root)


def luebbers_reflection_coefficients(n: ArrayLike, phi: ArrayLike, phi_prime: ArrayLike,
                                     beta0: ArrayLike, eta_0: ArrayLike, eta_n: ArrayLike
                                     ) -> tuple[tuple[ComplexArray, ComplexArray],
                                                tuple[ComplexArray, ComplexArray]]:
    """Face weights of Luebbers' heuristic lossy-wedge coefficient [3]_.

    Luebbers multiplies the reflection-boundary term of each face by that face's
    Fresnel coefficient: the 0-face term by ``R0`` evaluated at the grazing angle
    ``phi_prime`` of the incident ray on the 0-face, the n-face term by ``Rn`` at the
    grazing angle ``n pi - phi`` of the diffracted ray on the n-face. On the 0-face
    reflection boundary ``R0`` is then exactly the coefficient of the reflected
    geometrical-optics field, and likewise ``Rn`` on the n-face boundary, so the
    total field stays continuous across both.

    Pass the result as ``reflection_0, reflection_n`` to :func:`utd_coefficients`.

    Parameters
    ----------
    n, phi, phi_prime, beta0
        As in :func:`utd_coefficients`.
    eta_0, eta_n : array_like
        Complex relative permittivities [1] of the 0-face and n-face materials.

    Returns
    -------
    ((r0_soft, r0_hard), (rn_soft, rn_hard)) : tuple of tuples of ndarray of complex128

    Notes
    -----
    Deviations and choices, deliberate:

    - Oblique incidence: [3]_ works at ``beta0 = pi/2``. Here the angle of incidence
      on the face is the true one of the 3-D ray, ``cos(theta) = sin(beta0)
      |sin(psi)|`` (``psi`` the grazing angle in the plane normal to the edge); the
      coupling between soft/hard and the face's TE/TM at oblique incidence is
      neglected, as in [3]_.
    - Where a face is not illuminated (``psi > pi``) its term is smooth and ``|sin psi|``
      is used; for a perfect conductor the weights are exactly ``(-1, +1)`` whatever
      the angle.
    - Thin screens (``n = 2``) get half-space coefficients here; the solver may pass
      slab coefficients instead (any ``reflection_0/reflection_n`` are accepted).
    - Holm's heuristic (2000), which evaluates ``Rn`` at the incident ray's angle
      instead and weights one incident-shadow-boundary term by ``R0 Rn``, is
      :func:`holm_weights`.
    """
    n_, phi_, phi_prime_ = _check_angles(n, phi, phi_prime)
    sin_b = _sin_beta0(beta0, allow_zero=True)
    cos_0 = sin_b * np.abs(np.sin(phi_prime_))
    cos_n = sin_b * np.abs(np.sin(n_ * np.pi - phi_))
    return fresnel_half_space(cos_0, eta_0), fresnel_half_space(cos_n, eta_n)


HOLM_SOURCES = (
    "P. D. Holm, IEEE Trans. Antennas Propag. 48(8), 1211-1219, 2000 (not at hand)",
    "the formula as two independent public implementations quote it (a Julia UTD "
    "package's impedance_wedge_DsDh and a C++ CalculateDiffractionWaveLossHolm)",
)
"""Where the form of :func:`holm_weights` comes from (the paper itself was not read)."""


def holm_weights(n: ArrayLike, phi_prime: ArrayLike, beta0: ArrayLike, eta_0: ArrayLike,
                 eta_n: ArrayLike) -> dict[str, tuple[ComplexArray, ComplexArray]]:
    """Term weights of Holm's heuristic lossy-wedge coefficient [5]_.

    With the faces labelled so that the source is nearer the 0-face
    (``phi' < n pi / 2``), Holm's coefficient is::

        D = -exp(-j pi/4) / (2 n sqrt(2 pi k) sin(beta0))
            [R0 Rn T0 + T1 + R0 T2 + Rn T3]

    with ``T0..T3`` the Kouyoumjian-Pathak cotangent terms of :func:`boundary_offsets`
    (``T1`` the one singular on the incident shadow boundary ``phi = phi' + pi``,
    ``T0`` the other incident term, ``T2``/``T3`` the 0-face/n-face reflection
    terms) and ``R0 = R_0(phi')``, ``Rn = R_n(n pi - phi')`` the Fresnel coefficients
    of the faces at the grazing angles of the geometrical-optics rays *reflected* by
    each face (the incident ray's angle on that face; Luebbers [3]_ instead takes
    ``Rn`` at the diffracted ray's angle ``n pi - phi``). For ``phi' >= n pi / 2``
    the labels swap, so ``R0 Rn`` moves to ``T0``'s mirror ``T1``: the product never
    sits on the singular incident term, which keeps weight 1.

    Parameters
    ----------
    n, phi_prime, beta0
        As in :func:`utd_coefficients` [1], [rad], [rad].
    eta_0, eta_n : array_like
        Complex relative permittivities [1] of the 0-face and n-face materials.

    Returns
    -------
    dict
        ``incident_weights=((W0_s, W0_h), (W1_s, W1_h))``, ``reflection_0=(R0_s,
        R0_h)``, ``reflection_n=(Rn_s, Rn_h)``: pass as keywords to
        :func:`utd_coefficients` or :func:`diffracted_amplitude`.

    Notes
    -----
    Properties (tested in ``tests/test_utd.py``):

    - Perfect conductor: ``R0 Rn = (-1)(-1) = (+1)(+1) = 1``, so ``D`` is exactly
      Kouyoumjian-Pathak (:func:`holm_term_weights` with :data:`PEC_REFLECTION`). Through
      Fresnel coefficients of a very good conductor the limit is not uniform at exact
      grazing: ``R_hard(psi = 0) = -1`` for every finite ``eta``, so there the heuristic
      gives 0, not KP's doubled hard coefficient.
    - Continuity: the singular terms carry the weights of the geometrical-optics
      fields they pair with (1 on the incident shadow boundary; on each reflection
      boundary ``R`` at the reflected ray's angle, which is what the reflected field
      carries), so the total field is continuous across all three boundaries; the
      weights do not depend on ``phi``.
    - Against Luebbers: the same ``R0`` always; the same ``Rn`` on the n-face
      reflection boundary (``|sin(n pi - phi)| = |sin(n pi - phi')|`` there);
      ``D_holm - D_luebbers = (R0 Rn - 1) T0 + (Rn(n pi - phi') - Rn(n pi - phi)) T3``
      is continuous everywhere (both carry the same jumps).
    - Grazing incidence on a lossy 0-face (``phi' -> 0``): every Fresnel coefficient
      tends to -1, ``T0 -> T3`` and ``T1 -> T2``, so ``D -> T0 (R0 Rn + Rn) + T1 (1 +
      R0) -> 0`` for both polarisations: the incident and reflected grazing fields
      cancel and so does their diffraction (Luebbers' tends to ``(1 + Rn(n pi - phi))
      T0`` instead).
    - Deliberate choices: the swap at ``phi' = n pi / 2`` (where the source crosses
      the wedge bisector) makes ``D`` jump there by ``(R0 Rn - 1)(T1 - T0)`` unless
      the faces are perfect conductors; there is no geometrical-optics boundary there.
      The grazing factor 1/2 that the quoted form applies at ``phi' = 0`` is not
      applied (``u_i`` is the incident field alone here, see :func:`utd_coefficients`). Oblique incidence:
      the angle of incidence on a face is ``cos(theta) = sin(beta0) |sin(psi)|``, as
      in :func:`luebbers_reflection_coefficients`. A face the source does not see
      (``psi > pi``) gets ``|sin psi|``.
    - Near-flat limit ``n -> 1`` of a uniform lossy surface: Kouyoumjian-Pathak's
      terms cancel in pairs (``T0 = -T1``, ``T2 = -T3``), but Holm's weights leave
      ``(1 - R0^2) T1``, which does not vanish: the heuristic does not reduce to "no
      diffraction" for a flat lossy face (Luebbers' does not either).
    - Source of the formula: Holm's paper could not be read while this was written;
      the form above is the one two independent public implementations agree on
      (:data:`HOLM_SOURCES`); it reduces to KP exactly and makes the field continuous,
      which the tests check.
    """
    n_, phi_prime_ = np.broadcast_arrays(np.asarray(n, np.float64),
                                         np.asarray(phi_prime, np.float64))
    n_, _, phi_prime_ = _check_angles(n_, phi_prime_, phi_prime_)
    sin_b = _sin_beta0(beta0, allow_zero=True)
    r0 = fresnel_half_space(sin_b * np.abs(np.sin(phi_prime_)), eta_0)
    rn = fresnel_half_space(sin_b * np.abs(np.sin(n_ * np.pi - phi_prime_)), eta_n)
    return holm_term_weights(n_, phi_prime_, r0, rn)


def holm_term_weights(n: ArrayLike, phi_prime: ArrayLike,
                      reflection_0: tuple[ArrayLike, ArrayLike],
                      reflection_n: tuple[ArrayLike, ArrayLike]
                      ) -> dict[str, tuple[ComplexArray, ComplexArray]]:
    """Holm's term weights (:func:`holm_weights`) from given face coefficients.

    ``reflection_0``, ``reflection_n``: ``(R_soft, R_hard)`` of the 0-face at ``phi'`` and
    of the n-face at ``n pi - phi'`` (any surface model; :data:`PEC_REFLECTION` gives
    Kouyoumjian-Pathak exactly, since ``(-1)(-1) = (+1)(+1) = 1``).
    """
    n_ = np.asarray(n, np.float64)
    far = np.asarray(phi_prime, np.float64) >= 0.5 * n_ * np.pi
    r0 = tuple(np.asarray(r, np.complex128) for r in reflection_0)
    rn = tuple(np.asarray(r, np.complex128) for r in reflection_n)
    prod = (r0[0] * rn[0], r0[1] * rn[1])
    w0 = tuple(np.where(far, 1.0 + 0j, p) for p in prod)
    w1 = tuple(np.where(far, p, 1.0 + 0j) for p in prod)
    return {"incident_weights": (w0, w1), "reflection_0": r0, "reflection_n": rn}


# --------------------------------------------------------------------------------------
# Edge-fixed polarisation basis
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EdgeFixedBasis:
    """Angles and unit vectors of the edge-fixed ray coordinates of [1]_.

    ``...`` below is the broadcast batch shape of the inputs.

    Attributes
    ----------
    beta0 : (...) float64
        Angle [rad] between the incident ray and the edge.
    phi_prime, phi : (...) float64
        Angles [rad] of the source direction and of the observer direction around
        the edge, from the 0-face, in ``[0, 2 pi)``.
    beta0_hat_in, phi_hat_in : (..., 3) float64
        ``phi_hat' = -(e x s') / |e x s'|``, ``beta0_hat' = s' x phi_hat'``.
    beta0_hat_out, phi_hat_out : (..., 3) float64
        ``phi_hat = (e x s) / |e x s|``, ``beta0_hat = s x phi_hat``.
    """

    beta0: FloatArray
    phi_prime: FloatArray
    phi: FloatArray
    beta0_hat_in: FloatArray
    phi_hat_in: FloatArray
    beta0_hat_out: FloatArray
    phi_hat_out: FloatArray


def _unit(name: str, v: ArrayLike) -> FloatArray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise UtdDomainError(f"{name} must have shape (..., 3)")
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(~np.isfinite(norm)) or np.any(norm == 0):
        raise UtdDomainError(f"{name} must be finite and non-zero")
    return v / norm


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def edge_fixed_basis(edge: ArrayLike, face0_normal: ArrayLike, s_in: ArrayLike,
                     s_out: ArrayLike, *, keller_tol: float = KELLER_TOL,
                     parallel_tol: float = 1e-12) -> EdgeFixedBasis:
    """Edge-fixed bases and angles of a diffraction from the ray directions [1]_.

    Parameters
    ----------
    edge : (..., 3) array_like
        Edge direction ``e``, oriented so that ``t0 = n0 x e`` points from the edge into
        the 0-face (right-handed ``(t0, n0, e)``; Sionna RT's orientation).
    face0_normal : (..., 3) array_like
        Normal ``n0`` of the 0-face pointing into the exterior (the free space); must
        be perpendicular to ``e``.
    s_in : (..., 3) array_like
        Propagation direction ``s'`` of the incident ray (from the source to the edge).
    s_out : (..., 3) array_like
        Propagation direction ``s`` of the diffracted ray (from the edge to the
        observer). Need not be normalised; neither may be parallel to the edge.
    keller_tol : float
        Largest accepted ``|s . e - s' . e|`` (law of edge diffraction).
    parallel_tol : float
        ``|e x s'|`` or ``|e x s|`` at or below which a ray counts as along the edge.

    Returns
    -------
    EdgeFixedBasis
        ``E_i = E_beta0' beta0_hat_in + E_phi' phi_hat_in + (s' component = 0)``, and the
        diffracted field ``E_d = E_beta0 beta0_hat_out + E_phi phi_hat_out`` with
        ``[E_beta0, E_phi] = diag(-Ds, -Dh) [E_beta0', E_phi'] A exp(-j k s)``.
        Note that ``(phi_hat', beta0_hat', s')`` and ``(phi_hat, beta0_hat, s)`` are both
        right-handed (``phi_hat x beta0_hat = s``).

    Raises
    ------
    UtdDomainError
        For a ray along the edge, a normal not perpendicular to the edge, or ray
        directions that violate the Keller-cone condition.
    """
    e = _unit("edge", edge)
    n0 = _unit("face0_normal", face0_normal)
    si = _unit("s_in", s_in)
    so = _unit("s_out", s_out)
    if np.any(np.abs(_dot(e, n0)) > 1e-9):
        raise UtdDomainError("face0_normal must be perpendicular to the edge")
    cos_in, cos_out = _dot(si, e), _dot(so, e)
    if np.any(np.abs(cos_out - cos_in) > keller_tol):
        raise UtdDomainError("s_out is not on the Keller cone of s_in: |s.e - s'.e| = "
                             f"{np.max(np.abs(cos_out - cos_in)):.3g} > {keller_tol:g}")
    e_x_si, e_x_so = np.cross(e, si), np.cross(e, so)
    norm_in = np.linalg.norm(e_x_si, axis=-1, keepdims=True)
    norm_out = np.linalg.norm(e_x_so, axis=-1, keepdims=True)
    if np.any(norm_in <= parallel_tol) or np.any(norm_out <= parallel_tol):
        raise UtdDomainError("a ray along the edge (beta0 = 0 or pi): the edge-fixed basis "
                             "is undefined")
    phi_hat_in = -e_x_si / norm_in
    phi_hat_out = e_x_so / norm_out
    t0 = np.cross(n0, e)

    def angle(d):
        a = np.arctan2(_dot(d, n0), _dot(d, t0))
        return np.where(a < 0, a + 2.0 * np.pi, a)

    return EdgeFixedBasis(beta0=np.arccos(np.clip(cos_in, -1.0, 1.0)),
                          phi_prime=angle(-si), phi=angle(so),
                          beta0_hat_in=np.cross(si, phi_hat_in), phi_hat_in=phi_hat_in,
                          beta0_hat_out=np.cross(so, phi_hat_out), phi_hat_out=phi_hat_out)


def exterior_wedge_n(edge: ArrayLike, face0_normal: ArrayLike,
                     facen_normal: ArrayLike) -> FloatArray:
    """Exterior angle over pi, ``n``, of a wedge from its edge and outward face normals.

    With ``t0 = n0 x e``, the n-face's outward normal is ``sin(n pi) t0 - cos(n pi) n0``,
    so ``n pi = atan2(nn . t0, -nn . n0)`` taken in ``[pi, 2 pi]``.

    Parameters
    ----------
    edge, face0_normal, facen_normal : (..., 3) array_like
        Edge direction (oriented as in :func:`edge_fixed_basis`) and the outward
        normals of the 0-face and the n-face.

    Returns
    -------
    ndarray of float64
        ``n`` in ``[1, 2]`` (1: flat, 2: half-plane).

    Raises
    ------
    UtdDomainError
        When the normals describe a re-entrant corner (``n > 2``) or the edge is
        oriented the wrong way round (the 0-face would lie on the other side).
    """
    e = _unit("edge", edge)
    n0 = _unit("face0_normal", face0_normal)
    nn = _unit("facen_normal", facen_normal)
    t0 = np.cross(n0, e)
    a = np.mod(np.arctan2(_dot(nn, t0), -_dot(nn, n0)), 2.0 * np.pi)
    a = np.where(a < 0.5 * np.pi, a + 2.0 * np.pi, a)  # n = 2 with round-off
    if np.any(a < np.pi - 1e-9) or np.any(a > 2.0 * np.pi + 1e-9):
        raise UtdDomainError("the normals give an exterior angle below pi or above 2 pi: "
                             "flip the edge direction (t0 = n0 x e must point into the "
                             "0-face) or check the normals point out of the wedge")
    return np.clip(a / np.pi, 1.0, 2.0)


def diffraction_matrix(ds: ArrayLike, dh: ArrayLike) -> ComplexArray:
    """The 2x2 diffraction matrix ``diag(-Ds, -Dh)`` in the edge-fixed bases [1]_.

    Parameters
    ----------
    ds, dh : array_like
        Soft and hard coefficients (:func:`utd_coefficients`) or the products with the
        spreading factor (:func:`diffracted_amplitude`).

    Returns
    -------
    (..., 2, 2) ndarray of complex128
        Maps ``[E_beta0', E_phi']`` of the incident field at the edge (components on
        ``beta0_hat_in, phi_hat_in``) to ``[E_beta0, E_phi]`` of the diffracted field
        (on ``beta0_hat_out, phi_hat_out``), before ``A exp(-j k s)`` (or before
        ``exp(-j k s)`` when given ``D A``).
    """
    ds, dh = np.broadcast_arrays(np.asarray(ds, np.complex128), np.asarray(dh, np.complex128))
    m = np.zeros(ds.shape + (2, 2), dtype=np.complex128)
    m[..., 0, 0] = -ds
    m[..., 1, 1] = -dh
    return m
