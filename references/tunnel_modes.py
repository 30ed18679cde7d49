"""Independent references for the tunnel tests: image method and modal attenuation.

The image method here shares no code with simulator/tunnel/solver.py: images of the
receiver in the walls of an infinite rectangular tunnel (floor z = 0, ceiling
z = h, side walls y = +-w/2), the reflection sequence read from the crossings
of the straight image line with the image grid, polarisation carried by 3x3
operators built from the Fresnel coefficients of raypath.physics.multilayer (the
material physics has its own tests).

Modal references:

- Emslie, Lagace, Strong 1975, eqs. (4)-(5): EH11 power attenuation of a
  rectangular tunnel of width a and height b with walls of relative
  permittivity K1 (sides) and K2 (floor, ceiling) [dB/m],
  ``L_h = 4.343 lambda^2 (K1 / (a^3 sqrt(K1 - 1)) + 1 / (b^3 sqrt(K2 - 1)))``
  (horizontal E) and ``L_v = 4.343 lambda^2 (1 / (a^3 sqrt(K1 - 1)) +
  K2 / (b^3 sqrt(K2 - 1)))`` (vertical E); the complex permittivity enters as
  Re(K / sqrt(K - 1)), as in Mahmoud & Wait 1974.
- Marcatili & Schmeltzer 1964, eq. (24)-(25): EH11 field attenuation of a
  hollow dielectric circular guide of radius a,
  ``alpha = (u11 / 2 pi)^2 lambda^2 / a^3 Re[(nu^2 + 1) / (2 sqrt(nu^2 - 1))]``
  [Np/m] with u11 = 2.405 and nu^2 = K, so 8.686 alpha dB/m of power.
  For K = 5 the TE01 mode (u = 3.832, factor Re(1/sqrt(K - 1))) is less
  attenuated (0.85 x EH11): M&S note that TE01 is the lowest-loss mode when
  nu > 2.02. A source near the axis barely excites it (TE01 vanishes on the axis),
  so EH11 still sets the rate over the test windows (:func:`circular_mode_sum`).

Mode sums (:func:`circular_mode_sum`, :func:`rectangular_mode_sum`): the field of
a short dipole as the sum over the waveguide modes to first order in lambda / a,
``a = lambda sum_j (p . e_j(tx)) (q . e_j(rx)) exp(-j beta_j x - alpha_j x) /
(2 beta_j N_j)``, with the modes' transverse fields e_j those of the Dirichlet
problem of the cross-section (the hollow-guide modes' fields vanish at the wall
to this order), N_j = integral of |e_j|^2 over the cross-section,
beta_j = sqrt(k^2 - k_t^2), and alpha_j the modal attenuation above (Emslie's
per-wall terms with m^2 and n^2; M&S's per-type Re(nu_n)). The normalisation is
the reciprocity one of a current element in a guide of nearly TEM modes; it is
in the path-coefficient convention (line of sight lambda / (4 pi d)), and
agrees with the image method of a rectangular tunnel within 0.5 dB in its far
zone (tests/test_tunnel_modal.py). Near the source (modes close to cut-off)
the first-order losses do not hold; use the sums beyond a few hundred metres.
"""

from __future__ import annotations

import numpy as np
from scipy.special import jn_zeros, jv

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial
from raypath.physics.multilayer import fresnel_coefficients
from raypath.visibility.tunnel_geometry import CircularProfile, StraightSection, build_tunnel


def _theta_hat(k):
    rho = np.hypot(k[..., 0], k[..., 1])
    c, s = k[..., 0] / rho, k[..., 1] / rho
    return np.stack([k[..., 2] * c, k[..., 2] * s, -rho], axis=-1)


def _phi_hat(k):
    rho = np.hypot(k[..., 0], k[..., 1])
    return np.stack([-k[..., 1] / rho, k[..., 0] / rho, np.zeros_like(rho)], axis=-1)


def image_paths(tx, rx, width, height, k_max):
    """Image-method paths of an infinite rectangular tunnel up to ``k_max`` reflections.

    Returns a list of dicts with ``length``, ``m``, ``n``, and ``walls`` (the ordered
    list of 'side'/'fc' reflections with their real-space incident directions and
    normals).
    """
    tx = np.asarray(tx, float)
    rx = np.asarray(rx, float)
    out = []
    for m in range(-k_max, k_max + 1):
        for n in range(-(k_max - abs(m)), k_max - abs(m) + 1):
            y = m * width + (-1) ** m * rx[1]
            z = n * height + (-1) ** n * (rx[2] - height / 2) + height / 2
            img = np.array([rx[0], y, z])
            v = img - tx
            L = np.linalg.norm(v)
            D = v / L
            events = []
            # crossings with side-wall images y = width/2 + j width between tx and image
            lo, hi = sorted((tx[1], y))
            j0 = int(np.ceil((lo - width / 2) / width))
            for j in range(j0, j0 + abs(m) + 2):
                yc = width / 2 + j * width
                if lo < yc < hi:
                    events.append(((yc - tx[1]) / v[1], "side"))
            lo, hi = sorted((tx[2], z))
            j0 = int(np.ceil(lo / height))
            for j in range(j0, j0 + abs(n) + 2):
                zc = j * height
                if lo < zc < hi:
                    events.append(((zc - tx[2]) / v[2], "fc"))
            events.sort()
            assert len(events) == abs(m) + abs(n)
            sy = sz = 1.0
            walls = []
            for _, kind in events:
                d = np.array([D[0], sy * D[1], sz * D[2]])
                if kind == "side":
                    nrm = np.array([0.0, -np.sign(d[1]), 0.0])
                    sy = -sy
                else:
                    nrm = np.array([0.0, 0.0, -np.sign(d[2])])
                    sz = -sz
                walls.append((kind, d, nrm))
            d_arr = np.array([D[0], sy * D[1], sz * D[2]])
            out.append({"length": L, "m": m, "n": n, "walls": walls, "d0": D,
                        "d_arr": d_arr})
    return out


def image_coefficients(paths, frequency_hz, eta_side, eta_fc, polarization="V"):
    """Complex path coefficients of :func:`image_paths` (Sionna-style a, free-space
    spreading lambda / (4 pi L) between planes)."""
    lam = SPEED_OF_LIGHT / frequency_hz
    pol = _theta_hat if polarization == "V" else _phi_hat
    res = []
    for p in paths:
        e = pol(p["d0"]).astype(complex)
        for kind, d, nrm in p["walls"]:
            cos_i = -d @ nrm
            th = np.arccos(np.clip(cos_i, 0, 1))
            c = fresnel_coefficients(eta_side if kind == "side" else eta_fc, th)
            s = np.cross(d, nrm)
            s = s / np.linalg.norm(s)
            kr = d + 2 * cos_i * nrm
            pi_, pr = np.cross(d, s), np.cross(kr, s)
            e = complex(c.r_te) * (e @ s) * s + complex(c.r_tm) * (e @ pi_) * pr
        res.append(lam / (4 * np.pi * p["length"]) * (pol(p["d_arr"]) @ e))
    return np.array(res)


def emslie_db_per_m(frequency_hz, width, height, eta_side, eta_fc, polarization):
    """EH11 attenuation of a rectangular tunnel [dB/m] (Emslie et al. 1975, eqs. 4-5)."""
    lam = SPEED_OF_LIGHT / frequency_hz
    k1, k2 = complex(eta_side), complex(eta_fc)
    te1, tm1 = (1 / np.sqrt(k1 - 1)).real, (k1 / np.sqrt(k1 - 1)).real
    te2, tm2 = (1 / np.sqrt(k2 - 1)).real, (k2 / np.sqrt(k2 - 1)).real
    if polarization == "H":
        return 4.343 * lam**2 * (tm1 / width**3 + te2 / height**3)
    return 4.343 * lam**2 * (te1 / width**3 + tm2 / height**3)


def marcatili_db_per_m(frequency_hz, radius, eta):
    """EH11 power attenuation of a hollow dielectric circular guide [dB/m]
    (Marcatili and Schmeltzer 1964)."""
    lam = SPEED_OF_LIGHT / frequency_hz
    k = complex(eta)
    nu = ((k + 1) / (2 * np.sqrt(k - 1))).real
    alpha = (2.405 / (2 * np.pi)) ** 2 * lam**2 / radius**3 * nu
    return 8.686 * alpha


def fit_db_per_100m(distance_m, gain_db):
    """Least-squares slope of gain against distance, as attenuation [dB/100 m] (> 0)."""
    slope = np.polyfit(np.asarray(distance_m), np.asarray(gain_db), 1)[0]
    return -100.0 * slope


def modal_factors(eta):
    k = complex(eta)
    return ((k + 1) / (2 * np.sqrt(k - 1))).real, (1 / np.sqrt(k - 1)).real, \
        (k / np.sqrt(k - 1)).real


def circular_mode_sum(frequency_hz, radius, eta, tx, rx, p_tx, q_rx, u_max=12.0):
    """Mode sum of a hollow dielectric circular guide (Marcatili and Schmeltzer 1964).

    ``tx`` (3,) and ``rx`` (n, 3) are positions relative to the guide's axis (x along
    the axis, the cross-section in (y, z)); ``p_tx``, ``q_rx`` the transverse (y, z)
    unit polarisations of the dipoles. Modes with ``u = k_t a < u_max`` are summed:
    for the Bessel order l and root u of J_l, the transverse fields
    ``J_l(u r / a) (sin l th, cos l th)`` and ``(cos l th, -sin l th)`` (EH_{l+1,m},
    factor nu_h), ``(-sin l th, cos l th)`` and ``(cos l th, sin l th)`` (TE_0m and
    TM_0m for l = 1, else EH_{1-l,m}, factor nu_h); for l = 0 the two linear
    polarisations of EH_1m. Returns the complex path coefficient at each receiver (n,).
    """
    lam = SPEED_OF_LIGHT / frequency_hz
    k = 2 * np.pi / lam
    nu_h, nu_te, nu_tm = modal_factors(eta)
    a = float(radius)
    tx = np.asarray(tx, float)
    rx = np.atleast_2d(np.asarray(rx, float))
    x = rx[:, 0] - tx[0]
    rt, tht = np.hypot(tx[1], tx[2]), np.arctan2(tx[2], tx[1])
    rr, thr = np.hypot(rx[:, 1], rx[:, 2]), np.arctan2(rx[:, 2], rx[:, 1])
    p_tx, q_rx = np.asarray(p_tx, float), np.asarray(q_rx, float)
    total = np.zeros(rx.shape[0], dtype=complex)
    for l in range(0, 200):
        roots = jn_zeros(l, 50)
        roots = roots[roots < u_max]
        if roots.size == 0:
            break
        if l == 0:
            pols = [(lambda th: (1.0 + 0 * th, 0 * th), nu_h),
                    (lambda th: (0 * th, 1.0 + 0 * th), nu_h)]
        else:
            pols = [(lambda th: (np.sin(l * th), np.cos(l * th)), nu_h),
                    (lambda th: (np.cos(l * th), -np.sin(l * th)), nu_h),
                    (lambda th: (-np.sin(l * th), np.cos(l * th)), nu_te if l == 1 else nu_h),
                    (lambda th: (np.cos(l * th), np.sin(l * th)), nu_tm if l == 1 else nu_h)]
        for u in roots:
            norm = np.pi * a**2 * jv(l + 1, u) ** 2
            beta = np.sqrt(k**2 - (u / a) ** 2)
            alpha0 = (u / (2 * np.pi)) ** 2 * lam**2 / a**3
            jt, jr = jv(l, u * rt / a), jv(l, u * rr / a)
            for field, nu in pols:
                ft, fr = field(tht), field(thr)
                c = (p_tx[0] * ft[0] + p_tx[1] * ft[1]) * jt * \
                    (q_rx[0] * fr[0] + q_rx[1] * fr[1]) * jr
                total += lam * c * np.exp(-1j * beta * x - alpha0 * nu * x) / (2 * beta * norm)
    return total


def rectangular_mode_sum(frequency_hz, width, height, eta_side, eta_fc, tx, rx, polarization,
                         n_max=40):
    """Mode sum of a rectangular tunnel (floor z = 0, side walls y = +-w/2), with the
    EH_mn attenuation of Emslie et al. 1975 (m^2 and n^2 times the EH11 wall terms).
    ``polarization`` 'V' (E along z) or 'H' (E along y). Returns (n,) coefficients."""
    lam = SPEED_OF_LIGHT / frequency_hz
    k = 2 * np.pi / lam
    _, te1, tm1 = modal_factors(eta_side)
    _, te2, tm2 = modal_factors(eta_fc)
    tx = np.asarray(tx, float)
    rx = np.atleast_2d(np.asarray(rx, float))
    x = rx[:, 0] - tx[0]
    total = np.zeros(rx.shape[0], dtype=complex)
    for m in range(1, n_max):
        for n in range(1, n_max):
            ky, kz = m * np.pi / width, n * np.pi / height
            if ky**2 + kz**2 > (0.5 * k) ** 2:
                continue
            beta = np.sqrt(k**2 - ky**2 - kz**2)
            side, fc = (tm1, te2) if polarization == "H" else (te1, tm2)
            alpha = 0.5 * lam**2 * (m**2 * side / width**3 + n**2 * fc / height**3)
            c = np.sin(ky * (tx[1] + width / 2)) * np.sin(kz * tx[2]) * \
                np.sin(ky * (rx[:, 1] + width / 2)) * np.sin(kz * rx[:, 2])
            total += lam * c * np.exp(-1j * beta * x - alpha * x) / (2 * beta * width * height / 4)
    return total


def l0_mode_sum(f: float, a: float, nu: float, x: np.ndarray) -> np.ndarray:
    """Axis field of an on-axis source in a circular guide of radius ``a`` [m] at ``f``
    [Hz], distances ``x`` [m]: the l = 0 (EH1m) terms of the mode sum with wall factor
    ``nu`` (Re(1/sqrt(K-1)) for TE walls, Re(K/sqrt(K-1)) TM, their mean EH)."""
    lam = SPEED_OF_LIGHT / f
    k = 2 * np.pi / lam
    tot = np.zeros(x.size, complex)
    for u in jn_zeros(0, 60):
        if u > 0.9 * k * a:
            break
        beta = np.sqrt(k**2 - (u / a) ** 2)
        al = (u / (2 * np.pi)) ** 2 * lam**2 / a**3
        norm = np.pi * a**2 * jv(1, u) ** 2
        tot += lam * np.exp(-1j * beta * x - al * nu * x) / (2 * beta * norm)
    return tot


ROCK = ConstantMaterial(name="rock", relative_permittivity=5.0, conductivity_s_per_m=0.01)


def bend_loss_factor(width, wavelength, radius):
    """Side-wall loss of EH11 in a gentle bend over that of the straight guide.

    Conformal mapping of the bend (radius R, width a) gives a straight guide with
    ``n^2 = 1 + 2 y / R``; first-order perturbation couples the symmetric mode
    ``cos(pi y / a)`` to the antisymmetric ``sin(2 pi y / a)`` with
    ``c2 = 32 k^2 a^3 / (27 pi^4 R)``, ``2 c2 = 256 a^3 / (27 pi^2 lambda^2 R)``. The
    wall loss goes with the squared normal derivative at the two walls,
    ``(pi/a)^2 [(1 + 2 c2)^2 + (1 - 2 c2)^2]``, over the mode's norm ``1 + c2^2``:
    factor ``(1 + 4 c2^2) / (1 + c2^2) = 1 + 3 c2^2 + O(c2^4)``. (An earlier version
    left out the norm, ``1 + 4 c2^2``, a third too much extra loss.) Valid for
    ``2 c2 << 1`` (method: Marcuse, "Light Transmission Optics", 2nd ed., 1982,
    Sect. 9.3). Returns ``(factor, 2 c2)``. Used by validation/tunnel_modal.py to
    show where geometrical optics departs from the wave result (see the README).

    This two-mode truncation is incomplete at the order it claims: the wall flux is
    second order in ``c2``, and the second-order correction of the mode (its
    ``cos(pi y / a)`` part and the coupling to ``sin(4 pi y / a)`` and beyond) adds a term
    of the same order to the cross product with the unperturbed flux. The exact
    factor (:func:`bend_side_wall_factor`, and the 2-D mode solver) is ``1 + 6 c2^2``:
    twice the extra loss given here. Kept to document the discrepancy.
    """
    two_c2 = 256.0 * width**3 / (27.0 * np.pi**2 * wavelength**2 * radius)
    c2 = 0.5 * two_c2
    return (1.0 + 4.0 * c2**2) / (1.0 + c2**2), two_c2


def bend_side_wall_factor(width, wavelength, radius, n=6000):
    """Side-wall loss of the lowest mode in a bend over that of the straight guide,
    from the 1-D eigenproblem of the conformally mapped guide (independent of the 2-D
    mode solver of raypath.simulator.tunnel.modes).

    ``-Y'' - (2 k^2 y / R) Y = kt^2 Y`` on ``[-a/2, a/2]`` with ``Y = 0`` at the walls
    (the first-order wall loss goes with ``Y'^2`` there, Mahmoud and Wait 1974), by
    second-order finite differences on ``n`` interior points; the factor is
    ``(Y'(a/2)^2 + Y'(-a/2)^2) / int Y^2`` over its straight value ``4 pi^2 / a^3``.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    a = float(width)
    k = 2 * np.pi / float(wavelength)
    y = np.linspace(-a / 2, a / 2, n + 2)[1:-1]
    h = y[1] - y[0]
    op = sp.diags([np.full(n - 1, -1 / h**2), 2 / h**2 - 2 * k * k * y / radius,
                   np.full(n - 1, -1 / h**2)], [-1, 0, 1]).tocsc()
    _, v = spla.eigsh(op, k=1, sigma=-2 * k * k * (a / 2) / radius - 1.0)
    Y = v[:, 0] / np.sqrt(np.sum(v[:, 0] ** 2) * h)
    d_lo = (4 * Y[0] - Y[1]) / (2 * h)                 # one-sided, second order
    d_hi = (4 * Y[-1] - Y[-2]) / (2 * h)
    return float((d_lo**2 + d_hi**2) / (4 * np.pi**2 / a**3))


def gallery_db_per_m(frequency_hz, radius, height, eta_side, eta_fc, polarization):
    """Attenuation in a strong bend (``a^3 >> lambda^2 R``), whispering-gallery regime.

    The field hugs the concave outer wall; a ray grazing it at angle psi loses
    ``4 psi Re(g)`` of its power per bounce (g = 1/sqrt(K-1) for TE, K/sqrt(K-1) for
    TM) every ``2 R psi`` metres, i.e. ``2 Re(g) / R`` per metre whatever psi, the
    leading term of the gallery-mode attenuation on a concave impedance wall (Mahmoud
    and Wait, Radio Sci. 9(5), 1974: curvature makes the low-order modes cling to the
    outer wall). Floor and ceiling keep their straight-guide (Emslie) term.
    Leading order in ``g psi``: the exact Fresnel loss per bounce exceeds ``4 psi Re(g)``
    by about ``(|g| psi)^2 / 3``, 0.2 % for TE and 4-7 % for TM at the 8 degrees of the
    gallery rays in the test below.
    """
    lam = SPEED_OF_LIGHT / frequency_hz
    te_s, tm_s = (1 / np.sqrt(eta_side - 1)).real, (eta_side / np.sqrt(eta_side - 1)).real
    te_f, tm_f = (1 / np.sqrt(eta_fc - 1)).real, (eta_fc / np.sqrt(eta_fc - 1)).real
    side, fc = (tm_s, te_f) if polarization == "H" else (te_s, tm_f)
    return 4.343 * (2.0 * side / radius + lam**2 * fc / height**3)


def circular_case(frequency_hz=9e8):
    """900 MHz: radius 2 m, source 0.18 m and receivers 0.11 m off the axis, 400-1000 m.
    2.4 GHz: the same scaled by 1/2 across (radius 1 m, offsets 0.09 m and 0.056 m), at
    250-600 m, where the mode sum is EH11 (fits 2.976 / 2.979 vs 2.978 dB/100 m, ripple
    0.35 dB; a 2 m tunnel reaches its far zone at 2.4 GHz only after several km)."""
    if frequency_hz == 9e8:
        a, scale, x0, x1 = 2.0, 1.0, 400.0, 1000.0
    elif frequency_hz == 2.4e9:
        a, scale, x0, x1 = 1.0, 0.5, 250.0, 600.0
    else:
        raise ValueError(frequency_hz)
    tun = build_tunnel(CircularProfile(a), [StraightSection(x1 + 100.0)], {"walls": ROCK})
    zc = tun.profile.axis_height
    x = np.linspace(x0, x1, 31)
    rx = np.stack([x, np.full_like(x, -0.1 * scale), np.full_like(x, zc - 0.05 * scale)], 1)
    return tun, np.array([2.0, 0.15 * scale, zc + 0.1 * scale]), rx, x
