"""Exact 2-D solutions of perfectly conducting wedges, independent of raypath.physics.utd.

- :func:`sommerfeld_half_plane`: Sommerfeld's closed form for a plane wave on a
  perfectly conducting half-plane, through the Fresnel integrals of
  ``scipy.special.fresnel``;
- :func:`wedge_series_plane_wave` and :func:`wedge_series_line_source`: the
  eigenfunction (Bessel-Fourier) series for a perfectly conducting wedge of exterior
  angle ``n pi``, soft (Dirichlet) and hard (Neumann);
- :func:`utd_total_plane_wave` and :func:`utd_total_line_source`: geometrical optics
  plus UTD (:mod:`raypath.physics.utd`) in the same 2-D setting, the field the exact
  solutions are compared with.

Conventions are those of :mod:`raypath.physics.utd`: exp(+j omega t), angles from the
0-face, a plane wave arriving from direction ``phi'`` is ``exp(j k rho cos(phi - phi'))``
(unit amplitude at the edge), a line source is ``H0^(2)(k R)``.

References
----------
.. [1] A. Sommerfeld, "Mathematische Theorie der Diffraction", Math. Ann. 47, 1896;
   in this time convention ``u = exp(jk rho cos(phi - phi')) G(xi_-) -+
   exp(jk rho cos(phi + phi')) G(xi_+)``, ``G(xi) = exp(j pi/4)/sqrt(pi)
   int_{-inf}^{xi} exp(-j tau^2) d tau``, ``xi_-+ = sqrt(2 k rho) cos((phi -+ phi')/2)``.
.. [2] J. J. Bowman, T. B. A. Senior and P. L. E. Uslenghi, "Electromagnetic and
   Acoustic Scattering by Simple Shapes", North-Holland, 1969, Ch. 6 (wedge
   eigenfunction series), conjugated to exp(+j omega t).
"""

from __future__ import annotations

import numpy as np
from scipy.special import fresnel, hankel2, jv

from raypath.physics import utd

_EXP_J_PI_4 = np.exp(0.25j * np.pi)


def _sommerfeld_g(xi):
    """G(xi) = e^{j pi/4}/sqrt(pi) int_{-inf}^{xi} e^{-j t^2} dt = 1/2 + e^{j pi/4}(C-jS)/sqrt2."""
    s, c = fresnel(xi * np.sqrt(2.0 / np.pi))  # scipy returns (S, C)
    return 0.5 + _EXP_J_PI_4 * (c - 1j * s) / np.sqrt(2.0)


def sommerfeld_half_plane(k, rho, phi, phi_prime, polarisation):
    """Exact total field of a unit plane wave on a perfectly conducting half-plane [1]_.

    The screen occupies ``phi = 0`` (and ``phi = 2 pi``); ``polarisation`` is
    ``"soft"`` (Dirichlet) or ``"hard"`` (Neumann).
    """
    k, rho, phi, phi_prime = np.broadcast_arrays(*(np.asarray(v, float)
                                                   for v in (k, rho, phi, phi_prime)))
    root = np.sqrt(2.0 * k * rho)
    sign = -1.0 if polarisation == "soft" else 1.0
    return (np.exp(1j * k * rho * np.cos(phi - phi_prime))
            * _sommerfeld_g(root * np.cos((phi - phi_prime) / 2.0))
            + sign * np.exp(1j * k * rho * np.cos(phi + phi_prime))
            * _sommerfeld_g(root * np.cos((phi + phi_prime) / 2.0)))


def _orders(n, x_max, extra=0.0):
    """Orders nu = m/n, m = 1..M, with M chosen so that J_nu(x_max) is negligible."""
    nu_max = x_max + 12.0 * np.cbrt(x_max) + 30.0 + extra
    m = np.arange(1, int(np.ceil(n * nu_max)) + 1)
    return m / n


def wedge_series_plane_wave(n, k, rho, phi, phi_prime, polarisation):
    """Exact total field of a unit plane wave on a perfectly conducting wedge [2]_.

    ``soft: u = (4/n) sum_{m>=1} j^nu J_nu(k rho) sin(nu phi) sin(nu phi')``,
    ``hard: u = (2/n) [J_0(k rho) + 2 sum_{m>=1} j^nu J_nu(k rho) cos(nu phi) cos(nu phi')]``,
    ``nu = m/n``, ``j^nu = exp(j pi nu / 2)``. 1-D arrays ``rho``, ``phi`` of equal
    length (or broadcastable); ``phi_prime`` a scalar.
    """
    rho, phi = np.broadcast_arrays(np.asarray(rho, float), np.asarray(phi, float))
    shape = rho.shape
    x_unique, where = np.unique((k * rho).ravel(), return_inverse=True)
    x = x_unique[where]
    ph = phi.ravel()
    nu = _orders(n, x_unique.max())[:, None]
    # Bessel functions once per distinct distance (a ring of angles shares one rho)
    bessel = (jv(nu, x_unique[None, :]) * np.exp(0.5j * np.pi * nu))[:, where]
    if polarisation == "soft":
        out = (4.0 / n) * np.sum(bessel * np.sin(nu * ph) * np.sin(nu * phi_prime), axis=0)
    else:
        out = (2.0 / n) * (jv(0, x) + 2.0 * np.sum(
            bessel * np.cos(nu * ph) * np.cos(nu * phi_prime), axis=0))
    return out.reshape(shape)


def wedge_series_line_source(n, k, rho, phi, rho_prime, phi_prime, polarisation):
    """Exact total field of a line source ``H0^(2)(k R)`` at ``(rho', phi')`` near a PEC wedge [2]_.

    ``soft: (4/n) sum J_nu(k rho<) H_nu^(2)(k rho>) sin(nu phi) sin(nu phi')``;
    ``hard: (2/n) [J_0 H_0^(2) + 2 sum J_nu H_nu^(2) cos(nu phi) cos(nu phi')]``.
    """
    rho, phi = np.broadcast_arrays(np.asarray(rho, float), np.asarray(phi, float))
    shape = rho.shape
    r_lo = np.minimum(rho, rho_prime).ravel()
    r_hi = np.maximum(rho, rho_prime).ravel()
    ratio = np.max(r_lo / r_hi)
    extra = 37.0 / max(-np.log(ratio), 0.05)
    nu = _orders(n, k * r_hi.max(), extra)[:, None]
    j = jv(nu, k * r_lo[None, :])
    with np.errstate(all="ignore"):
        h = hankel2(nu, k * r_hi[None, :])
        prod = np.where(np.isfinite(h) & (j != 0), j * h, 0.0)
    ph = phi.ravel()
    if polarisation == "soft":
        out = (4.0 / n) * np.sum(prod * np.sin(nu * ph) * np.sin(nu * phi_prime), axis=0)
    else:
        out = (2.0 / n) * (jv(0, k * r_lo) * hankel2(0, k * r_hi) + 2.0 * np.sum(
            prod * np.cos(nu * ph) * np.cos(nu * phi_prime), axis=0))
    return out.reshape(shape)


def utd_total_plane_wave(n, k, rho, phi, phi_prime, polarisation, *, reflection=None):
    """GO + UTD total field of a unit plane wave on a wedge (``beta0 = pi/2``, ``L = rho``).

    ``u = U_i u_i + U_r0 R u_r0 + U_rn R u_rn + D A exp(-j k rho)``; ``reflection`` is
    ``None`` (perfect conductor: ``R = -1`` soft, ``+1`` hard).
    """
    rho, phi = np.broadcast_arrays(np.asarray(rho, float), np.asarray(phi, float))
    u_i, u_r0, u_rn = utd.go_indicators(n, phi, phi_prime)
    r = -1.0 if polarisation == "soft" else 1.0
    go = (u_i * np.exp(1j * k * rho * np.cos(phi - phi_prime))
          + r * u_r0 * np.exp(1j * k * rho * np.cos(phi + phi_prime))
          + r * u_rn * np.exp(1j * k * rho * np.cos(phi + phi_prime - 2.0 * n * np.pi)))
    ds_a, dh_a = utd.diffracted_amplitude(n, phi, phi_prime, np.pi / 2, k, rho,
                                          incidence="plane")
    return go + (ds_a if polarisation == "soft" else dh_a) * np.exp(-1j * k * rho)


def utd_total_line_source(n, k, rho, phi, rho_prime, phi_prime, polarisation):
    """GO + UTD total field of a line source ``H0^(2)(k R)`` near a PEC wedge.

    Images at ``(rho', -phi')`` and ``(rho', 2 n pi - phi')``; the diffracted field is
    ``H0^(2)(k rho') D(L = rho rho'/(rho + rho')) exp(-j k rho) / sqrt(rho)``.
    """
    rho, phi = np.broadcast_arrays(np.asarray(rho, float), np.asarray(phi, float))
    u_i, u_r0, u_rn = utd.go_indicators(n, phi, phi_prime)
    r = -1.0 if polarisation == "soft" else 1.0

    def h0(source_angle):
        dist = np.sqrt(rho ** 2 + rho_prime ** 2
                       - 2.0 * rho * rho_prime * np.cos(phi - source_angle))
        return hankel2(0, k * dist)

    go = (u_i * h0(phi_prime) + r * u_r0 * h0(-phi_prime)
          + r * u_rn * h0(2.0 * n * np.pi - phi_prime))
    ds_a, dh_a = utd.diffracted_amplitude(n, phi, phi_prime, np.pi / 2, k, rho, rho_prime,
                                          incidence="cylindrical")
    d_a = ds_a if polarisation == "soft" else dh_a
    return go + hankel2(0, k * rho_prime) * d_a * np.exp(-1j * k * rho)


def observation_angles(n, phi_prime, count=241):
    """A ring of angles over [0, n pi] that includes every shadow and reflection boundary."""
    phi = np.linspace(0.0, n * np.pi, count)
    bounds = [phi_prime + np.pi, phi_prime - np.pi, np.pi - phi_prime,
              (2.0 * n - 1.0) * np.pi - phi_prime]
    bounds = [b for b in bounds if 0.0 <= b <= n * np.pi]
    return np.unique(np.concatenate([phi, bounds]))
