"""UTD wedge diffraction against exact 2-D solutions: error versus distance from the edge.

Run ``python validation/utd_exact.py`` from the repository root. It prints, for each
case, the largest relative error of the total field (geometrical optics + UTD,
:mod:`raypath.physics.utd`) against the exact solution over a ring of observation angles at
each distance from the edge, and writes ``validation/out/utd_exact.png``.

The exact references (Sommerfeld's half-plane, the wedge eigenfunction series for
plane waves and line sources) and their conventions are in references/wedge_exact.py,
independent of :mod:`raypath.physics.utd`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.special import hankel2

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from references.wedge_exact import (observation_angles, sommerfeld_half_plane,  # noqa: E402
                                    utd_total_line_source, utd_total_plane_wave,
                                    wedge_series_line_source, wedge_series_plane_wave)


# --------------------------------------------------------------------------------------
# Exact solutions
# --------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------
# Geometrical optics + UTD in 2-D
# --------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------
# Error tables
# --------------------------------------------------------------------------------------

STRONG = 0.3
"""Pointwise relative errors are reported where |u_exact| >= STRONG; the error
normalised by the incident amplitude (|u_i| = 1) is reported everywhere. (Near the
zeros of a soft field on the faces and in interference minima a relative error is
meaningless; the normalised one is what a path-gain computation sees.)"""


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
