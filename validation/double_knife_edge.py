"""Double knife-edge diffraction: UTD (DD paths of the solver) against Fresnel-Kirchhoff.

Reference: the Fresnel-Kirchhoff double integral in the paraxial (Fresnel)
approximation for two parallel absorbing half-planes, the integral that
Vogler's multiple knife-edge series evaluates (L. E. Vogler, "An attenuation
function for multiple knife-edge diffraction", Radio Science 17(6), 1541-1546,
1982). With the source at height 0, edges at heights ``h1, h2`` after
distances ``d1, d2`` and the observer at height ``h_rx`` after ``d3``, the field
relative to free space is::

    E/E0 = [int_{h1}^inf int_{h2}^inf G(d1; y1) G(d2; y2 - y1) G(d3; h_rx - y2) dy1 dy2]
           / G(D; h_rx),     G(d; u) = sqrt(j / (lambda d)) exp(-j k u^2 / (2 d))

(``D = d1 + d2 + d3``; the transverse direction along the edges separates and
cancels against free space). The integrand is entire and its exponent a negative
definite quadratic form in ``(y1, y2)`` times ``-j``, so, measured from the unobstructed ray's heights ``y*`` at the edges, both contours
are turned by ``-pi/4`` (``y - y* = h - y* + t exp(-j pi/4)``, ``t >= 0``; both edges
must obstruct, ``h > y*``), where it decays like a
Gaussian, and the integral is evaluated by Gauss-Legendre quadrature in ``t``
(``fresnel_kirchhoff_double`` of references/knife_edge.py). This is an independent
numerical reference: it shares nothing with the UTD code.

``python validation/double_knife_edge.py`` prints, for two PEC screens of the
two-screen test scene (``tests/test_paths_diffraction.py``), the solver's DD
field against the reference along a vertical sweep of the receiver through the
double shadow (soft and hard polarisation), then a sweep of the source through the
line of both edges (each edge in the other's transition zone) at 3 and 30 GHz.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from references.knife_edge import fresnel_kirchhoff_double  # noqa: E402


def nearly_in_line_sweep(pol: str, frequency_hz: float,
                         offsets_m=(-0.3, -0.1, -0.03, -0.01, 0.01, 0.03, 0.1, 0.3)):
    """(source offset [m], UTD [dB], Fresnel-Kirchhoff [dB]) with the source moving
    through the line of both edges (edges 3 m and 2 m high, 100 m apart, receiver at
    height 0 100 m behind the second): DD, slope diffraction and the edge-2 path."""
    from raypath.physics.antennas import Antenna
    from raypath.physics.materials import SPEED_OF_LIGHT
    from raypath.simulator.scene.devices import Receivers, Transmitter
    from raypath.simulator.paths.solver import PathSolver
    from references.diffraction_cases import field, on_edges, two_screens

    d, (h1, h2) = 100.0, (3.0, 2.0)
    scene, top = two_screens(d, (h1, h2))
    lam = SPEED_OF_LIGHT / frequency_hz
    ant = Antenna("iso", pol)
    rx = np.array([[3 * d, 0.0, 0.0]])
    rows = []
    for dz in offsets_m:
        zs = 2 * h1 - h2 + dz
        ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(
            scene, Transmitter((0.0, 0.0, zs), antenna=ant), Receivers(rx, antenna=ant),
            frequency_hz)
        u = field(ps, on_edges(ps, top))[0]
        free = lam / (4 * np.pi * np.linalg.norm(rx[0] - [0.0, 0.0, zs]))
        ref = fresnel_kirchhoff_double(lam, d, d, d, h1 - zs, h2 - zs, -zs)
        rows.append((dz, float(20 * np.log10(abs(u) / free)), float(20 * np.log10(abs(ref)))))
    return rows


def main() -> int:
    from raypath.simulator.paths.field import evaluate  # noqa: F401  (import check)
    from references.diffraction_cases import two_screens_dd_sweep

    for pol in ("H", "V"):
        rows = two_screens_dd_sweep(pol)
        print(f"polarisation {pol} ({'soft' if pol == 'H' else 'hard'}): "
              "h_rx [m], UTD DD [dB], Fresnel-Kirchhoff [dB], difference [dB]")
        for h, u, r in rows:
            print(f"  {h:7.3f} {u:8.3f} {r:8.3f} {u - r:+7.3f}")
    for f in (3e9, 30e9):
        for pol in ("H", "V"):
            print(f"source through the line of both edges, {f / 1e9:g} GHz, {pol}: "
                  "offset [m], UTD [dB], Fresnel-Kirchhoff [dB], difference [dB]")
            for dz, u, r in nearly_in_line_sweep(pol, f):
                print(f"  {dz:+7.3f} {u:8.3f} {r:8.3f} {u - r:+7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
