"""Double knife-edge diffraction by the paraxial Fresnel-Kirchhoff double integral.

Two parallel absorbing half-planes, the integral that Vogler's multiple knife-edge
series evaluates (L. E. Vogler, "An attenuation function for multiple knife-edge
diffraction", Radio Science 17(6), 1541-1546, 1982). With the source at height 0,
edges at heights ``h1, h2`` after distances ``d1, d2`` and the observer at height
``h_rx`` after ``d3``, the field relative to free space is::

    E/E0 = [int_{h1}^inf int_{h2}^inf G(d1; y1) G(d2; y2 - y1) G(d3; h_rx - y2) dy1 dy2]
           / G(D; h_rx),     G(d; u) = sqrt(j / (lambda d)) exp(-j k u^2 / (2 d))

(``D = d1 + d2 + d3``). The integrand is entire and its exponent a negative definite
quadratic form in ``(y1, y2)`` times ``-j``, so, measured from the unobstructed ray's
heights ``y*`` at the edges, both contours are turned by ``-pi/4`` (``y - y* = h - y* +
t exp(-j pi/4)``, ``t >= 0``; both edges must obstruct), where it decays like a
Gaussian, and the integral is evaluated by Gauss-Legendre quadrature in ``t``. An
independent numerical reference: it shares nothing with the UTD code.
"""

from __future__ import annotations

import numpy as np


def fresnel_kirchhoff_double(wavelength: float, d1: float, d2: float, d3: float, h1: float,
                             h2: float, h_rx: float = 0.0, nodes: int = 160) -> complex:
    """Field relative to free space behind two knife edges (paraxial Fresnel-Kirchhoff).

    Distances ``d1, d2, d3`` [m] along the path (source to edge 1, edge 1 to edge 2,
    edge 2 to observer), edge heights ``h1, h2`` [m] and observer height ``h_rx`` [m]
    relative to the source; the screens occupy heights below their edges.
    """
    k = 2.0 * np.pi / wavelength
    w = np.exp(-0.25j * np.pi)
    # exponent -j k/2 [y1^2/d1 + (y2-y1)^2/d2 + (h_rx-y2)^2/d3] = -j ((y-y*)^T A (y-y*) + c)
    a = 0.5 * k * np.array([[1 / d1 + 1 / d2, -1 / d2], [-1 / d2, 1 / d2 + 1 / d3]])
    b = 0.5 * k * np.array([0.0, h_rx / d3])
    y_star = np.linalg.solve(a, b)               # the unobstructed ray's heights at the edges
    c = 0.5 * k * h_rx ** 2 / d3 - float(b @ y_star)
    low = np.array([h1, h2]) - y_star
    if np.any(low < 0):
        raise ValueError("fresnel_kirchhoff_double: both edges must obstruct the direct ray "
                         "(edge heights above the line of sight at each edge)")
    lam_min = float(np.linalg.eigvalsh(a).min())
    grad = np.abs(2.0 * (a @ low))
    t_max = 12.0 / np.sqrt(lam_min) + np.sqrt(2.0) * float(grad.max()) / lam_min
    x, wt = np.polynomial.legendre.leggauss(nodes)
    t = 0.5 * t_max * (x + 1.0)
    wt = 0.5 * t_max * wt
    t1, t2 = np.meshgrid(t, t, indexing="ij")
    u1, u2 = low[0] + w * t1, low[1] + w * t2
    q = a[0, 0] * u1 ** 2 + 2 * a[0, 1] * u1 * u2 + a[1, 1] * u2 ** 2 + c
    integral = np.sum(np.exp(-1j * q) * wt[:, None] * wt[None, :]) * w * w
    total = d1 + d2 + d3
    norm = 1j / wavelength * np.sqrt(total / (d1 * d2 * d3))   # kernels sqrt(j / (lambda d))
    direct = np.exp(-0.5j * k * h_rx ** 2 / total)
    return complex(norm * integral / direct)
