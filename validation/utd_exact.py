"""UTD wedge diffraction against exact 2-D solutions: error versus distance from the edge.

Run ``python validation/utd_exact.py`` from the repository root. It prints, for each
case, the largest relative error of the total field (geometrical optics + UTD,
:mod:`raypath.physics.utd`) against the exact solution over a ring of observation angles at
each distance from the edge, and writes ``validation/out/utd_exact.png``.

Exact references (written here, independent of :mod:`raypath.physics.utd`):

- :func:`sommerfeld_half_plane`: Sommerfeld's closed form for a plane wave on a
  perfectly conducting half-plane, through the Fresnel integrals of
  ``scipy.special.fresnel``;
- :func:`wedge_series_plane_wave` and :func:`wedge_series_line_source`: the
  eigenfunction (Bessel-Fourier) series for a perfectly conducting wedge of exterior
  angle ``n pi``, soft (Dirichlet) and hard (Neumann).

Conventions are those of :mod:`raypath.physics.utd`: exp(+j omega t), angles from the 0-face,
a plane wave arriving from direction ``phi'`` is ``exp(j k rho cos(phi - phi'))`` (unit
amplitude at the edge), a line source is ``H0^(2)(k R)``.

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

import sys
from pathlib import Path

import numpy as np
from scipy.special import fresnel, hankel2, jv

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from raypath.physics import utd  # noqa: E402

_EXP_J_PI_4 = np.exp(0.25j * np.pi)


# --------------------------------------------------------------------------------------
# Exact solutions
# --------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------
# Geometrical optics + UTD in 2-D
# --------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------
# Error tables
# --------------------------------------------------------------------------------------

STRONG = 0.3
"""Pointwise relative errors are reported where |u_exact| >= STRONG; the error
normalised by the incident amplitude (|u_i| = 1) is reported everywhere. (Near the
zeros of a soft field on the faces and in interference minima a relative error is
meaningless; the normalised one is what a path-gain computation sees.)"""


def observation_angles(n, phi_prime, count=241):
    """A ring of angles over [0, n pi] that includes every shadow and reflection boundary."""
    phi = np.linspace(0.0, n * np.pi, count)
    bounds = [phi_prime + np.pi, phi_prime - np.pi, np.pi - phi_prime,
              (2.0 * n - 1.0) * np.pi - phi_prime]
    bounds = [b for b in bounds if 0.0 <= b <= n * np.pi]
    return np.unique(np.concatenate([phi, bounds]))


def incidences(n):
    """Incidence angles used in the tables: near-grazing on both faces and three between."""
    return np.linspace(0.05, n * np.pi - 0.05, 5)


def errors(n, phi_prime, polarisation, distance_wl, *, k=2.0 * np.pi):
    """(max |err| / |u_i|, max relative error where |u| >= STRONG) at one distance [wavelengths]."""
    phi = observation_angles(n, phi_prime)
    rho = np.full_like(phi, distance_wl * 2.0 * np.pi / k)
    if n == 2.0:
        exact = sommerfeld_half_plane(k, rho, phi, phi_prime, polarisation)
    else:
        exact = wedge_series_plane_wave(n, k, rho, phi, phi_prime, polarisation)
    approx = utd_total_plane_wave(n, k, rho, phi, phi_prime, polarisation)
    err = np.abs(approx - exact)
    strong = np.abs(exact) >= STRONG
    return float(np.max(err)), float(np.max(err[strong] / np.abs(exact[strong]), initial=0.0))


def line_source_errors(n, rho_prime_wl, polarisation, distance_wl, phi_prime=np.pi / 3):
    """Max |err| / |u_i(edge)| of GO + UTD (cylindrical L) against the line-source series."""
    k = 2.0 * np.pi
    phi = observation_angles(n, phi_prime, 121)
    rho = np.full_like(phi, distance_wl)
    exact = wedge_series_line_source(n, k, rho, phi, rho_prime_wl, phi_prime, polarisation)
    approx = utd_total_line_source(n, k, rho, phi, rho_prime_wl, phi_prime, polarisation)
    return float(np.max(np.abs(approx - exact)) / abs(hankel2(0, k * rho_prime_wl)))


CASES = (("half-plane n=2", 2.0), ("wedge n=1.99", 1.99), ("wedge n=1.95", 1.95),
         ("wedge n=1.5", 1.5), ("wedge n=1.05", 1.05), ("wedge n=1.01", 1.01))
DISTANCES_WL = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(__file__).resolve().parent / "out"
    out_dir.mkdir(parents=True, exist_ok=True)
    print("Plane wave on a PEC wedge, GO + UTD vs exact; max over 5 incidences x ~243 "
          "observation angles (boundaries included).")
    print(f"Each cell: max |err|/|u_i|  /  max |err|/|u| where |u| >= {STRONG}")
    print(f"{'case':<15} {'pol':<5}" + "".join(f"{d:>18g}" for d in DISTANCES_WL))
    table = {}
    for label, n in CASES:
        for pol in ("soft", "hard"):
            row = []
            for d in DISTANCES_WL:
                e = np.array([errors(n, p, pol, d) for p in incidences(n)])
                row.append(e.max(axis=0))
            table[(label, pol)] = row
            print(f"{label:<15} {pol:<5}" + "".join(f"  {a:7.1e} / {r:7.1e}" for a, r in row))
    print("\nLine source H0(kR) at rho' from the edge of an n=1.5 PEC wedge (phi' = 60 deg), "
          "cylindrical L; max |err| / |u_i(edge)|")
    line_d = (1.0, 2.0, 5.0, 10.0, 20.0)
    print(f"{'rho_prime':<15} {'pol':<5}" + "".join(f"{d:>10g}" for d in line_d))
    for rho_prime in (3.0, 10.0):
        for pol in ("soft", "hard"):  # (the ring rho = rho' would pass through the source)
            print(f"{rho_prime:<15g} {pol:<5}" + "".join(
                f"{line_source_errors(1.5, rho_prime, pol, d):10.1e}" if d != rho_prime
                else f"{'-':>10}" for d in line_d))
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colours = {label: f"C{i}" for i, (label, _) in enumerate(CASES)}
    for (label, pol), row in table.items():
        ax.loglog(DISTANCES_WL, [max(a, 1e-17) for a, _ in row],
                  "-o" if pol == "soft" else "--s", color=colours[label],
                  label=f"{label}, {pol}", ms=3)
    ax.axhline(1e-2, color="k", lw=0.5)
    ax.axhline(1e-6, color="k", lw=0.5, ls=":")
    ax.set_xlabel("distance from the edge [wavelengths]")
    ax.set_ylabel("max |error| / |incident|")
    ax.set_title("GO + UTD vs exact solutions (plane wave, PEC wedge)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = out_dir / "utd_exact.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
