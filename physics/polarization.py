"""Ray-fixed polarisation bases and the Jones matrices of reflection and transmission.

A transverse wave travelling along the unit vector ``k`` is described in the
ray-fixed basis ``(s, p)`` with ``p = s x k`` (Sionna RT's convention). At a
planar interface with unit normal ``n`` the TE vector is
``s = k_i x n / |k_i x n|``, shared by the incident and the scattered wave;
each wave's TM vector is ``p = s x k`` with its own ``k``. A reflection or
transmission with coefficients ``(c_s, c_p)`` (TE, TM) maps a field ``E`` to::

    E' = c_s (s . E) s + c_p (p_i . E) p_o

i.e. the 3 x 3 operator ``M = c_s s s^T + c_p p_o p_i^T`` acting on world
field vectors, whose 2 x 2 Jones matrix in the (s, p) bases is
``diag(c_s, c_p)``. Choosing ``p = k x s`` instead, or ``-s`` for ``s``, flips
both factors of a product and leaves ``M`` unchanged; so ``M`` does not depend
on the choice of basis, and at normal incidence (``k_i x n = 0``) any ``s``
transverse to ``k_i`` gives the same ``M`` because ``c_p = -c_s`` there in
these conventions (ITU-R P.2040 / Sionna: a metal gives TE ~ -1, TM ~ +1).

Working with 3 x 3 world operators and projecting onto bases only at the ends
avoids every basis rotation in between; it reproduces Sionna's chain of 2 x 2
matrices and implicit-basis rotators exactly (both are the same linear map).

References
----------
.. [1] ITU-R P.2040-3, Section 2.2 (TE/TM decomposition), eqs. 31-37.
.. [2] Sionna RT 2.2.0, ``sionna/rt/utils/jones.py``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.physics.antennas import spherical_unit_vectors, theta_phi

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def te_vector(k: FloatArray, normal: FloatArray) -> FloatArray:
    """Unit TE vector ``k x n / |k x n|`` (..., 3); at normal incidence a fixed transverse vector.

    The fallback, as Sionna's ``transverse_basis_from_normal``, projects x (or y
    when ``k`` is close to x) on the plane transverse to ``k``.
    """
    s = np.cross(k, normal)
    n2 = np.einsum("...i,...i->...", s, s)
    degenerate = n2 < 1e-12
    if np.any(degenerate):
        ref = np.where((np.abs(k[..., 0]) < 0.9)[..., None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        fb = ref - np.einsum("...i,...i->...", ref, k)[..., None] * k
        s = np.where(degenerate[..., None], fb, s)
    return _unit(s)


def ray_basis(k: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The ray-fixed basis ``(s, p = s x k)`` of a wave along ``k`` with TE vector ``s``."""
    return s, np.cross(s, k)


def interface_operator(k_in: FloatArray, k_out: FloatArray, normal: FloatArray,
                       c_s: ComplexArray, c_p: ComplexArray) -> ComplexArray:
    """3 x 3 world operator of a reflection or transmission, shape (..., 3, 3) complex.

    Parameters
    ----------
    k_in, k_out : (..., 3) float64
        Unit propagation directions of the incident and scattered waves (equal
        for a transmission without deflection, as Sionna RT).
    normal : (..., 3) float64
        Unit surface normal (either orientation).
    c_s, c_p : (...,) complex128
        TE and TM coefficients (reflection or transmission).
    """
    s = te_vector(k_in, normal)
    _, p_in = ray_basis(k_in, s)
    _, p_out = ray_basis(k_out, s)
    return (c_s[..., None, None] * (s[..., :, None] * s[..., None, :])
            + c_p[..., None, None] * (p_out[..., :, None] * p_in[..., None, :]))


def apply_interface(k_in: FloatArray, k_out: FloatArray, normal: FloatArray,
                    c_s: ComplexArray, c_p: ComplexArray, fields: ComplexArray) -> ComplexArray:
    """``M @ fields`` for the operator ``M`` of :func:`interface_operator`, without forming ``M``.

    ``fields`` (..., 3, m): ``m`` world field vectors as columns. Computes
    ``c_s s (s . E) + c_p p_out (p_in . E)`` per column; the same result as
    ``interface_operator(...) @ fields`` at a third of the products for ``m = 2``.
    """
    s = te_vector(k_in, normal)
    _, p_in = ray_basis(k_in, s)
    _, p_out = ray_basis(k_out, s)
    s_e = np.einsum("...i,...im->...m", s, fields)
    p_e = np.einsum("...i,...im->...m", p_in, fields)
    return ((c_s[..., None, None] * s[..., :, None]) * s_e[..., None, :]
            + (c_p[..., None, None] * p_out[..., :, None]) * p_e[..., None, :])


def transverse_projector(k: FloatArray) -> FloatArray:
    """``I - k k^T`` (..., 3, 3): the identity on fields transverse to ``k`` (free space)."""
    return np.eye(3) - k[..., :, None] * k[..., None, :]


def spherical_basis(k: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(theta_hat, phi_hat)`` of the directions ``k`` (..., 3): a right-handed ray basis.

    ``theta_hat x phi_hat = k``; this is the basis of antenna patterns.
    """
    theta, phi = theta_phi(k)
    return spherical_unit_vectors(theta, phi)


def jones_matrix(operator: ComplexArray, k_departure: FloatArray,
                 k_arrival: FloatArray) -> ComplexArray:
    """2 x 2 Jones matrix of a 3 x 3 path operator in the spherical bases at both ends.

    Columns: the field leaving along ``k_departure`` in ``(theta_hat, phi_hat)``
    of that direction; rows: the field arriving along ``k_arrival`` in
    ``(theta_hat, phi_hat)`` of the propagation direction ``k_arrival``.
    """
    b_in = np.stack(spherical_basis(k_departure), axis=-1)    # (..., 3, 2)
    b_out = np.stack(spherical_basis(k_arrival), axis=-1)
    return np.swapaxes(b_out, -1, -2) @ operator @ b_in
