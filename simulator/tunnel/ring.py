"""Uniform field of ray families that focus on the tunnel axis: azimuthal ring integrals.

In a circular (or arched) tunnel the concave wall refocuses every reflected family of
rays from a source near the axis back onto the axis: in the cross-section each family
converges on a small caustic (a focal line for a source on the axis, a cusped curve of
the size of the source offset otherwise). A receiver near the axis lies inside that
caustic zone, where geometrical optics (GO) fails: its amplitudes grow like
``1 / sqrt(k_t delta)`` (``k_t`` the transverse wavenumber, ``delta`` the distance to
the caustic) and the 2-4 exact rays of a family no longer describe its field.

The uniform replacement used here is the Maslov (momentum-space) integral of the
family over its launch directions, evaluated by stationary phase in the polar launch
angle ``theta`` about the tunnel axis only, and by exact quadrature over the launch
azimuth ``phi``:

``u(r) = (k / 2 pi) int dphi int dtheta F exp(-j k Psi)``,
``Psi(theta, phi) = L + d . (r - X)``,
``F = (lambda / 4 pi) (e_rx . M e_tx) exp(j pi mu / 2) sin(theta) sqrt(|det D|)``,

where for the ray launched at (theta, phi) through the family's reflection sequence
``X`` is its point of closest approach to the receiver ``r``, ``L`` its unfolded length
there (so ``Psi = L``, since ``r - X`` is normal to the last direction ``d``), ``M`` the
product of the reflection operators (:func:`raypath.simulator.tunnel.results.reflection_jones`),
``D`` the 2x2 Jacobian of ``d`` with respect to orthonormal launch coordinates [1/rad]
and ``mu = n_c + sig(H) / 2`` the Maslov index of the momentum representation, with
``n_c`` the caustics crossed up to a point of the last segment and ``H = -D^T J`` the
Hessian of ``Psi`` there (``J`` the ray-tube Jacobian [m/rad]); ``mu`` is constant along
the ray and over the family away from momentum caustics (``det D = 0``). Stationary
phase in both angles gives back GO exactly (``sqrt(|det D|)`` and ``sqrt(|det H|)``
leave ``1 / sqrt(|det J|)``, and ``mu`` the caustic phase ``exp(j pi n_c / 2)``), so the
integral is the uniform extension of the engine's GO paths. The ``theta`` integral is
done by stationary phase: for each of ``N`` azimuths ``phi_i = 2 pi (i + 1/2) / N`` the
ray with ``dPsi/dtheta = (d_theta d) . (r - X) = 0`` is found by Newton steps (radially
the family is far from any caustic: ``|Psi_thetatheta| ~ L``), giving

``u(r) = sum_i (1 / N) sqrt(2 pi k / |Psi_thetatheta|) exp(-j pi sgn(Psi_thetatheta) / 4)
(lambda / 4 pi) (e_rx . M_i e_tx) exp(j pi mu_i / 2) w_i exp(-j k L_i)``,

``w_i = sin(theta_i) sqrt(|det D_i|)``, ``Psi_thetatheta = -(d_theta d) . (d_theta X)``
(the term ``(d_theta^2 d) . (r - X)``, of relative size ``|r - X| / L``, is left out).
The azimuthal sum is the trapezoidal rule of a smooth periodic integrand, exponentially
convergent once ``N`` resolves its phase, ``k_t`` times the size of the caustic.

For a source on the axis the ring is rotationally symmetric and its integral has a
closed form (:func:`bessel_pair`): a ring of rays converging at ``k_t`` on an observer
at ``delta`` from the axis gives ``2 pi J_0(k_t delta)`` times its amplitude (plus a
``J_1`` term for an amplitude varying as ``cos(phi)``), whose large-argument form is
the GO pair of rays on either side of the axis (the far one with one more caustic).
Tested (tests/test_tunnel_ring.py): the quadrature equals that Bessel form of the
engine's exact GO pair for an axial source, reproduces GO far outside the caustic
zone, is finite on the axis, and with scalar walls its sum over orders follows the
scalar mode sum of the circular guide.

Validity: a family is treated so only when every ring ray follows the family's
reflection sequence and reaches its closest approach to the receiver before its next
reflection (a complete ring of launch azimuths about the axis, as in circular tunnels);
otherwise (planar walls only, a floor that cuts the ring, rectangular bends) the family
keeps its GO paths, so the correction reduces to nothing for planar walls. Families
whose Newton iteration does not converge, or whose phase the ``N`` azimuths do not
resolve at the frequency asked, also keep GO; :func:`ring_gain` counts them.

Limits (validation/tunnel_caustics.py, validation/README.md "Tunnels"): the ring
integral is a scalar uniform asymptotic; it carries each ray's polarisation, so a
meridional ray of a near-axis ring stays TE or TM over all its bounces and the ring
sums to ``(r_TE^n + r_TM^n) / 2``. With scalar walls the sum over orders follows the
scalar mode sums (TE or TM wall factor) within a few per cent in slope, but with real
walls it decays at neither rate of the EH11 hybrid mode, whose loss per bounce is the
mean of TE and TM (a vector-wave effect at the sub-wavelength focus, outside ray
optics). This module is therefore a validation tool, not part of
:class:`raypath.simulator.tunnel.solver.TunnelSolver`'s physical stage.

References
----------
.. [1] V. P. Maslov, M. V. Fedoriuk, "Semi-classical approximation in quantum
   mechanics", Reidel, 1981 (canonical operator; momentum representation and index).
.. [2] Yu. A. Kravtsov, Yu. I. Orlov, "Caustics, catastrophes and wave fields",
   Springer, 1993 (uniform fields of caustics; the axial caustic and J_0).
.. [3] D. Ludwig, "Uniform asymptotic expansions at a caustic", Comm. Pure Appl. Math.
   19, 215-250, 1966.
.. [4] E. A. J. Marcatili, R. A. Schmeltzer, Bell Syst. Tech. J. 43, 1783-1809, 1964
   (hybrid EH modes: wall factor (K + 1) / (2 sqrt(K - 1)), the mean of TE and TM).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.simulator.tunnel.rays import (transverse_basis, caustics_on_segment, trace_free,
                                           trace_sequence)
from raypath.visibility.tunnel_geometry import Tunnel

FloatArray = npt.NDArray[np.float64]


def _sym_signature(h: FloatArray) -> np.ndarray:
    """Signature (positive minus negative eigenvalues) of the symmetric part of (n, 2, 2)."""
    a, d = h[:, 0, 0], h[:, 1, 1]
    b = 0.5 * (h[:, 0, 1] + h[:, 1, 0])
    tr = a + d
    det = a * d - b * b
    return np.where(det < 0.0, 0, np.where(tr > 0.0, 2, -2)).astype(np.int64)


def _conditioning(h: FloatArray) -> FloatArray:
    """|det| / squared Frobenius norm of the symmetric part (0: singular)."""
    a, d = h[:, 0, 0], h[:, 1, 1]
    b = 0.5 * (h[:, 0, 1] + h[:, 1, 0])
    return np.abs(a * d - b * b) / np.maximum(a * a + d * d + 2 * b * b, 1e-300)


def _hessian(dD: FloatArray, j: FloatArray, d: FloatArray) -> FloatArray:
    """``H = -D^T J_perp`` (n, 2, 2) for direction derivatives ``dD`` and position
    derivatives ``j`` (n, 3, 2) at a point of the last segment (direction ``d``)."""
    jp = j - d[:, :, None] * np.einsum("ij,ijk->ik", d, j)[:, None, :]
    return -np.einsum("ika,ikb->iab", dD, jp)


def trace_rings(tunnel: Tunnel, tx: FloatArray, axis: FloatArray, rx: FloatArray,
                seqs: np.ndarray, orders: np.ndarray, theta0: FloatArray, n_azimuth: int,
                *, tol_rad: float = 1e-11, max_iterations: int = 30) -> dict:
    """Trace the ring rays of ``F`` families and find their theta-stationary points.

    Parameters
    ----------
    tunnel, tx : the tunnel and the transmitter (3,) [m].
    axis : (3,) unit tunnel tangent at the transmitter (polar axis of the launch angles).
    rx : (F, 3) receiver of each family [m].
    seqs, orders : (F, K) surface sequences and (F,) reflection counts of the families.
    theta0 : (F,) starting polar angles [rad] (those of the family's exact paths).
    n_azimuth : azimuths ``N`` per family.

    Returns a dict of (F * N, ...) arrays (family-major): ``ok`` (converged, followed
    the sequence, closest approach before the next reflection), launch and arrival
    directions, reflection geometry, ``length_m``, ``psi_tt``, ``weight``, ``maslov``,
    and ``length_step_m``, the largest change of ``length_m`` to a neighbouring azimuth
    [m] (the quadrature needs ``k * length_step_m`` below pi; ring_gain asks pi / 2).
    """
    f = orders.size
    n = int(n_azimuth)
    b1, b2 = transverse_basis(axis[None, :])
    b1, b2 = b1[0], b2[0]
    phi = np.tile(2.0 * np.pi * (np.arange(n) + 0.5) / n, f)
    fam = np.repeat(np.arange(f), n)
    theta = np.repeat(np.asarray(theta0, float), n)
    seq, order, rxq = seqs[fam], orders[fam], rx[fam]
    radial = np.cos(phi)[:, None] * b1 + np.sin(phi)[:, None] * b2

    def theta_parts(th, rad, d0, tr):
        e1, e2 = transverse_basis(d0)
        t_th = np.cos(th)[:, None] * rad - np.sin(th)[:, None] * axis
        c1 = np.einsum("ij,ij->i", e1, t_th)
        c2 = np.einsum("ij,ij->i", e2, t_th)
        j_t = tr["J"][:, :, 0] * c1[:, None] + tr["J"][:, :, 1] * c2[:, None]
        d_t = tr["dD"][:, :, 0] * c1[:, None] + tr["dD"][:, :, 1] * c2[:, None]
        g = -np.einsum("ij,ij->i", d_t, tr["err"])
        gp = -np.einsum("ij,ij->i", d_t, j_t)
        return g, gp

    conv = np.zeros(theta.size, dtype=bool)
    ok = np.ones(theta.size, dtype=bool)
    active = np.arange(theta.size)
    for _ in range(max_iterations):
        if active.size == 0:
            break
        th = theta[active]
        d0 = np.sin(th)[:, None] * radial[active] + np.cos(th)[:, None] * axis
        tr = trace_sequence(tunnel, tx, d0, seq[active], order[active], rxq[active])
        g, gp = theta_parts(th, radial[active], d0, tr)
        step = np.where(tr["ok"] & (gp != 0.0), -g / np.where(gp != 0.0, gp, 1.0), np.nan)
        step = np.clip(step, -0.02, 0.02)
        bad = ~np.isfinite(step) | (th + step <= 0.0) | (th + step >= np.pi)
        ok[active[bad]] = False
        theta[active] = np.where(bad, th, th + step)
        done = ~bad & (np.abs(step) <= tol_rad)
        conv[active[done]] = True
        active = active[~bad & ~done]
    ok &= conv
    d0 = np.sin(theta)[:, None] * radial + np.cos(theta)[:, None] * axis
    tr = trace_sequence(tunnel, tx, d0, seq, order, rxq, details=True)
    ok &= tr["ok"]
    _, psi_tt = theta_parts(theta, radial, d0, tr)
    d = tr["d_last"]
    dD = tr["dD"]
    det_d = np.einsum("ij,ij->i", np.cross(dD[:, :, 0], dD[:, :, 1]), d)
    # Maslov index mu = n_c + sig(H)/2, evaluated where H is best conditioned: at the
    # closest approach, or at the last vertex (fewer caustics counted by those of the
    # last segment up to the closest approach)
    h_ca = _hessian(dD, tr["J"], d)
    h_lv = _hessian(dD, tr["dX_last"], d)
    n_last = caustics_on_segment(tr["dX_last"], dD, d, np.maximum(tr["s"], 0.0))
    mu_ca = tr["caustics"] + _sym_signature(h_ca) // 2
    mu_lv = tr["caustics"] - n_last + _sym_signature(h_lv) // 2
    use_lv = (_conditioning(h_lv) > _conditioning(h_ca)) & (order > 0)
    mu = np.where(use_lv, mu_lv, mu_ca)
    ok &= _reaches_before_next_wall(tunnel, tx, d0, order, seq, rxq)
    # largest length step between neighbouring azimuths: the quadrature resolves the
    # ring at wavenumber k when k * step is below pi (ring_gain asks pi / 2)
    lr = tr["length"].reshape(f, n)
    step = np.maximum(np.abs(np.roll(lr, 1, axis=1) - lr),
                      np.abs(np.roll(lr, -1, axis=1) - lr))
    return {"ok": ok, "length_step_m": step.reshape(-1), "family": fam, "order": order,
            "surfaces": seq, "k_in": tr["k_in"], "normals": tr["normals"],
            "cos_inc": tr["cos_inc"], "d_launch": d0, "d_arrival": d,
            "length_m": tr["length"], "psi_tt": psi_tt,
            "weight": np.sin(theta) * np.sqrt(np.abs(det_d)), "maslov": mu}


def _reaches_before_next_wall(tunnel, tx, d0, order, seq, rx) -> np.ndarray:
    """Free-trace the ring rays: True where the ray meets the walls of its sequence in
    that order and its segment of that order contains its closest approach to ``rx``."""
    m = d0.shape[0]
    kmax = max(int(order.max(initial=0)), 1)
    history = np.full((m, kmax), -1, dtype=np.int64)
    good = np.zeros(m, dtype=bool)

    def on_segment(sg):
        sel = sg.order == order[sg.ray]
        if not np.any(sel):
            return
        r = sg.ray[sel]
        s = np.einsum("ij,ij->i", rx[r] - sg.o[sel], sg.d[sel])
        good[r] = (s >= 0.0) & (s <= sg.length[sel])

    if m:
        trace_free(tunnel, tx, d0, order.astype(np.int64), on_segment, history=history)
    want = np.where(np.arange(kmax)[None, :] < order[:, None], seq[:, :kmax], -1)
    return good & np.all(history == want, axis=1)


def ring_field(tunnel: Tunnel, rings: dict, n_families: int, n_azimuth: int,
               frequency_hz: float) -> np.ndarray:
    """Uniform field of each family (F, 2, 2) [1], including ``exp(-j k L)``; ``rings``
    are the ring rays of :func:`trace_rings` (all valid: select whole families first).

    ``H_f = sum_i (1 / N) sqrt(2 pi k / |Psi_tt|) exp(-j pi sgn(Psi_tt) / 4)
    (lambda / 4 pi) M_i exp(j pi mu_i / 2) w_i exp(-j k L_i)`` over the ``N`` ring rays of
    family ``f`` (module docstring); rows and columns as in
    :func:`raypath.simulator.tunnel.results.reflection_jones`.
    """
    from raypath.physics.materials import SPEED_OF_LIGHT
    from raypath.simulator.tunnel.results import reflection_jones

    g = rings
    lam = SPEED_OF_LIGHT / float(frequency_hz)
    k = 2.0 * np.pi / lam
    n = int(n_azimuth)
    m = reflection_jones(tunnel, frequency_hz, g["d_launch"], g["d_arrival"], g["order"],
                         g["surfaces"], g["k_in"], g["normals"], g["cos_inc"])
    psi = g["psi_tt"]
    c = (np.sqrt(2.0 * np.pi * k / np.abs(psi)) / n * np.exp(-0.25j * np.pi * np.sign(psi))
         * (lam / (4.0 * np.pi)) * np.exp(0.5j * np.pi * g["maslov"]) * g["weight"]
         * np.exp(-1j * k * g["length_m"]))
    fam = np.repeat(np.arange(n_families), n)
    out = np.zeros((n_families, 2, 2), dtype=np.complex128)
    np.add.at(out, fam, m * c[:, None, None])
    return out


def ring_families(paths) -> dict:
    """Group the exact paths of a :class:`raypath.simulator.tunnel.results.TunnelPaths` into
    families: one receiver, one reflection sequence on curved walls only (a plane is not
    rotationally symmetric about the axis, so a sequence with a planar reflection
    cannot be followed by a complete ring of launch azimuths).

    Returns ``path_family`` (P,) (-1 for paths with a planar reflection or none), and
    per family ``rx`` (F,), ``seqs`` (F, K), ``orders`` (F,) and
    ``theta0`` (F,), the mean polar angle of its paths' launch directions about the
    tunnel axis at the transmitter [rad]; ``axis`` (3,) that axis.
    """
    tunnel = paths.tunnel
    loc = tunnel.locate(paths.transmitters[0][None, :])
    _, tangent = tunnel.axis_point(loc["s"])
    axis = tangent[0] / np.linalg.norm(tangent[0])
    curved = np.array([sf.kind not in ("plane", "facet") for sf in tunnel.surfaces])
    k = paths.primitives.shape[1] if paths.primitives.ndim == 2 else 0
    mask = np.arange(k)[None, :] < paths.num_interactions[:, None]
    on_curved = curved[np.where(mask, paths.primitives, 0)]
    all_curved = np.all(on_curved | ~mask, axis=1) & (paths.num_interactions > 0)
    keys: dict[tuple, int] = {}
    fam = np.full(paths.num_paths, -1, dtype=np.int64)
    for i in np.flatnonzero(all_curved):
        o = int(paths.num_interactions[i])
        fam[i] = keys.setdefault((int(paths.rx[i]),) + tuple(int(v) for v in paths.primitives[i, :o]),
                                 len(keys))
    nf = len(keys)
    seqs = np.full((nf, max(k, 1)), -1, dtype=np.int64)
    orders = np.zeros(nf, dtype=np.int64)
    rx = np.zeros(nf, dtype=np.int64)
    for key, f in keys.items():
        rx[f] = key[0]
        orders[f] = len(key) - 1
        seqs[f, :orders[f]] = key[1:]
    theta = np.arccos(np.clip(paths.d_launch @ axis, -1.0, 1.0))
    sel = fam >= 0
    theta0 = np.bincount(fam[sel], weights=theta[sel], minlength=nf) / \
        np.maximum(np.bincount(fam[sel], minlength=nf), 1)
    return {"path_family": fam, "rx": rx, "seqs": seqs, "orders": orders, "theta0": theta0,
            "axis": axis}


def ring_gain(paths, frequency_hz: float, polarization: str = "V", n_azimuth: int = 32,
              rings: tuple[dict, dict] | None = None) -> tuple[FloatArray, dict]:
    """Narrowband gain per receiver (M,) [1] with the families of curved-wall paths
    replaced by their ring integrals (module docstring).

    Paths with a planar reflection, and families whose ring is incomplete, did not
    converge or is not resolved by ``n_azimuth`` azimuths at ``frequency_hz`` [Hz]
    (``k * length_step_m > pi / 2``: fewer than four azimuths per local period of the
    phase), keep their GO terms. ``polarization``: "V" or "H" at both ends, as in
    :meth:`raypath.simulator.tunnel.results.TunnelPaths.coefficients`. ``rings``: the
    ``(families, ring rays)`` of an earlier call with the same ``n_azimuth``, to re-run
    only the physical stage at another frequency. Returns the gain and a dict with the
    families (``families``), the ring rays (``rays``), ``families_ring``,
    ``families_go`` and ``families_unresolved`` (complete rings kept as GO for want of
    azimuths).
    """
    from raypath.physics.materials import SPEED_OF_LIGHT

    if rings is None:
        fams = ring_families(paths)
        rays = trace_rings(paths.tunnel, paths.transmitters[0], fams["axis"],
                           paths.receivers[fams["rx"]],
                           fams["seqs"], fams["orders"], fams["theta0"], n_azimuth)
    else:
        fams, rays = rings
    nf = fams["rx"].size
    k = 2.0 * np.pi * frequency_hz / SPEED_OF_LIGHT
    ok = np.ones(nf, dtype=bool)
    np.logical_and.at(ok, rays["family"], rays["ok"])
    complete = ok.copy()
    np.logical_and.at(ok, rays["family"], k * rays["length_step_m"] <= 0.5 * np.pi)
    kk = 0 if polarization == "V" else 1
    u = np.zeros(nf, dtype=np.complex128)
    if ok.any():
        sel = ok[rays["family"]]                   # whole families, family-major order
        sub = {key: v[sel] for key, v in rays.items() if isinstance(v, np.ndarray)}
        u[ok] = ring_field(paths.tunnel, sub, int(ok.sum()), n_azimuth, frequency_hz)[:, kk, kk]
    a = paths.coefficients(frequency_hz, polarization) * np.exp(-1j * k * paths.length_m)
    pf = fams["path_family"]
    keep = (pf < 0) | ~ok[np.maximum(pf, 0)]
    tot = np.zeros(paths.receivers.shape[0], dtype=np.complex128)
    np.add.at(tot, paths.rx[keep], a[keep])
    np.add.at(tot, fams["rx"][ok], u[ok])
    return np.abs(tot) ** 2, {"families": fams, "rays": rays, "families_ring": int(ok.sum()),
                              "families_go": int((~ok).sum()),
                              "families_unresolved": int((complete & ~ok).sum())}


def bessel_pair(b_near: complex, b_far: complex, length_near: float, length_far: float,
                caustics_near: int, wavenumber: float) -> complex:
    """Uniform (Bessel) field of the two GO rays of a ring on either side of an axial
    caustic [1], including ``exp(-j k L)``.

    A ring of rays with amplitude ``A0 + A1 cos(phi)`` converging at transverse
    wavenumber ``k_t`` on an observer at ``delta`` from its axis (``phi`` measured from
    the observer's side) has the field ``2 pi e^{-j k Lbar} [A0 J0(z) + j A1 J1(z)]``,
    ``z = k_t delta`` (the azimuthal integral of ``exp(+j z cos phi)``, since the ray from
    the observer's side is shorter by ``delta sin(theta)``); for large ``z`` it is the GO
    pair: the near ray ``sqrt(2 pi / z) (A0 + A1)``, phase ``-k L_near + z - pi/4``, and the
    far one ``sqrt(2 pi / z) (A0 - A1)``, phase ``-k L_far + pi/4`` relative, which has
    crossed one more caustic. Hence, from GO: ``z = k (L_far - L_near) / 2``,
    ``A0 +- A1 = sqrt(z / 2 pi) b_near/far`` with ``b`` the GO amplitudes without their
    caustic phases (``a exp(-j pi n_c / 2)``, uncapped), and the prefactor
    ``exp(j (pi n_c,near / 2 + pi / 4))``. (``sqrt(z) b`` stays finite as the observer
    approaches the axis, ``z -> 0``, where GO diverges.)
    """
    from scipy.special import jv

    z = 0.5 * wavenumber * (length_far - length_near)
    if not z >= 0.0:
        raise ValueError("the far ray of a pair must be the longer one")
    a0 = np.sqrt(z / (2.0 * np.pi)) * 0.5 * (b_near + b_far)
    a1 = np.sqrt(z / (2.0 * np.pi)) * 0.5 * (b_near - b_far)
    lbar = 0.5 * (length_near + length_far)
    return complex(2.0 * np.pi * np.exp(1j * (0.5 * np.pi * caustics_near + 0.25 * np.pi))
                   * np.exp(-1j * wavenumber * lbar) * (a0 * jv(0, z) + 1j * a1 * jv(1, z)))
