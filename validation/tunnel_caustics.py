"""Circular tunnel: why the exact-path GO sum misses the EH11 rate, and what caustic
corrections do and do not fix.

Cases of tests/test_tunnel_modal.py (``circular_case``): straight circular tunnel,
eps_r 5, 0.01 S/m; 900 MHz: radius 2 m, source 0.18 m and receivers 0.11 m off the
axis, 31 receivers at 400-1000 m; 2.4 GHz: the same scaled by 1/2 across (radius 1 m),
31 receivers at 250-600 m. 30 reflections, 250 000 rays in a 14-degree cone. Compared
along the axis:

- ``mode sum``: the mode sum of references/tunnel_modes.py (Marcatili-Schmeltzer modes,
  normalisation checked against the image method of a rectangular tunnel);
- ``GO``: the engine (ray-tube amplitudes, caustic phases, cap ``|det J| >= lambda L``);
- ``KL (Airy pairs)``: the pairs of rays of one reflection order whose caustic counts
  differ by one, nearest in launch direction (the two rays of a fold; always the longer
  one has the extra caustic), replaced by the uniform Airy form of Kravtsov and Ludwig,
  ``e^{-jk Lbar} sqrt(pi) [e^{j pi/4} zeta^{1/4} (b1 + b2) Ai(-zeta)
  + e^{-j pi/4} zeta^{-1/4} (b2 - b1) Ai'(-zeta)]``, ``(2/3) zeta^{3/2} = k (L2 - L1) / 2``,
  with the uncapped GO amplitudes b1, b2 (Yu. A. Kravtsov, Radiophys. Quantum
  Electron. 7, 1964; D. Ludwig, Comm. Pure Appl. Math. 19, 1966);
- ``Bessel pairs``: the same caustic-count pairs, but paired across the axis (launch
  azimuths closest to opposite), replaced by the uniform form of an axial caustic,
  ``2 pi e^{j(pi c/2 + pi/4)} e^{-jk Lbar} [A0 J0(z) + j A1 J1(z)]``,
  ``z = k (L2 - L1) / 2``, ``A0 +- A1 = sqrt(z / 2 pi) b1,2``
  (:func:`raypath.simulator.tunnel.ring.bessel_pair`);
- ``ring, N``: every family (receiver, reflection sequence) replaced by its ring
  integral (:mod:`raypath.simulator.tunnel.ring`: Maslov integral, stationary phase in the
  polar launch angle, N-point quadrature over the launch azimuth), at N = 16, 32, 64;
- ``RDN``: ray-density normalisation (Didascalou et al., IEEE TAP 48(9), 2001), 900 MHz
  only: the amplitude of each exact path from the number of launched rays of its order
  that pass within ``alpha L / sqrt(3)`` of the receiver, nearest to it in launch
  direction, ``|a|^2 = |M|^2 (lambda / 4 pi)^2 N alpha^2 / (pi r^2)``, with the exact
  path's phase; at 250 000 and 1 000 000 launched rays.

Then the diagnostic that separates caustic from polarisation effects: source and
receivers on the axis, ring sums of orders 1-40 plus the line of sight with walls whose
reflection coefficient is the TE one for both polarisations, the TM one, or the true
pair, against the l = 0 (EH_1m) mode sums with the matching wall factor
``Re(1/sqrt(K-1))``, ``Re(K/sqrt(K-1))`` or their mean (EH).

Run: ``.venv/bin/python validation/tunnel_caustics.py`` (about 8 minutes on 2 cores).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import airy

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from raypath.physics.materials import SPEED_OF_LIGHT  # noqa: E402
from raypath.physics.multilayer import fresnel_coefficients  # noqa: E402
from raypath.simulator.tunnel.rays import trace_free, hammersley_directions  # noqa: E402
import raypath.simulator.tunnel.results as tunnel_paths  # noqa: E402
from raypath.simulator.tunnel.ring import bessel_pair, ring_field, ring_gain, trace_rings  # noqa: E402
from raypath.simulator.tunnel.solver import TunnelSolver  # noqa: E402
from references.tunnel_modes import ROCK, circular_case  # noqa: E402
from references.tunnel_modes import (modal_factors, circular_mode_sum, fit_db_per_100m,
                                     l0_mode_sum, marcatili_db_per_m)

POLS = {"V": (0, np.array([0.0, 1.0])), "H": (1, np.array([1.0, 0.0]))}


def _caustic_pairs(p, closeness):
    """(i, j) path pairs of one receiver and order with caustic counts c and c + 1, the
    partner of each path the one maximising ``closeness(i, j)``."""
    out = []
    for r in range(p.receivers.shape[0]):
        for o in np.unique(p.num_interactions[p.rx == r]):
            idx = np.flatnonzero((p.rx == r) & (p.num_interactions == o))
            used: set[int] = set()
            for i in idx[np.argsort(p.caustics[idx], kind="stable")]:
                if i in used:
                    continue
                cand = [j for j in idx if j not in used and j != i
                        and p.caustics[j] == p.caustics[i] + 1]
                if cand:
                    j = max(cand, key=lambda j: closeness(i, j))
                    out.append((int(i), int(j)))
                    used |= {int(i), int(j)}
    return out


def _fold_pairs(p):
    """Pairs of a fold: nearest in launch direction."""
    return _caustic_pairs(p, lambda i, j: p.d_launch[i] @ p.d_launch[j])


def _go_terms(p, pol, f):
    """Wavenumber, the uncapped GO amplitudes without the caustic phase (b) and the
    engine's GO phasors (field) of every path, for polarisation ``pol`` at ``f``."""
    lam = SPEED_OF_LIGHT / f
    k = 2 * np.pi / lam
    kk = POLS[pol][0]
    a = p.jones(f)[:, kk, kk]
    det_eff = np.maximum(np.abs(p.tube_det), lam * p.length_m)
    b = a * np.sqrt(det_eff / np.abs(p.tube_det)) * np.exp(-0.5j * np.pi * p.caustics)
    return k, b, a * np.exp(-1j * k * p.length_m)


def kl_gain(p, pol, f):
    k, b, field = _go_terms(p, pol, f)
    pairs = _fold_pairs(p)
    for i, j in pairs:
        if p.length_m[j] <= p.length_m[i]:
            continue
        zeta = (0.75 * k * (p.length_m[j] - p.length_m[i])) ** (2.0 / 3.0)
        ai, aip, _, _ = airy(-zeta)
        lbar = 0.5 * (p.length_m[i] + p.length_m[j])
        field[i] = (np.exp(0.5j * np.pi * p.caustics[i]) * np.exp(-1j * k * lbar) * np.sqrt(np.pi)
                    * (np.exp(0.25j * np.pi) * zeta**0.25 * (b[i] + b[j]) * ai
                       + np.exp(-0.25j * np.pi) * zeta**-0.25 * (b[j] - b[i]) * aip))
        field[j] = 0.0
    tot = np.zeros(p.receivers.shape[0], complex)
    np.add.at(tot, p.rx, field)
    longer = float(np.mean([p.length_m[j] > p.length_m[i] for i, j in pairs]))
    return np.abs(tot) ** 2, len(pairs), longer


def rdn_gains(p, tun, tx, rx, rays, f):
    """Ray-density normalised gains (V, H) with ``rays`` launched rays (forward cone)."""
    lam = SPEED_OF_LIGHT / f
    n_fw = (rays + 1) // 2
    dirs, om = hammersley_directions(n_fw, [1.0, 0.0, 0.0], np.radians(14.0))
    alpha = np.sqrt(om / n_fw)
    rec = []

    def on_segment(sg):
        rel = rx[None, :, :] - sg.o[:, None, :]
        s = np.einsum("ijk,ik->ij", rel, sg.d)
        dist = np.linalg.norm(rel - s[..., None] * sg.d[:, None, :], axis=2)
        hit = (s > 0) & (s <= sg.length[:, None]) & \
            (dist <= alpha * (sg.l0[:, None] + s) / np.sqrt(3.0))
        i, j = np.nonzero(hit)
        rec.append((sg.ray[i], j, sg.order[i]))

    trace_free(tun, tx, dirs, np.full(n_fw, 30), on_segment)
    ray, rxi, order = (np.concatenate(v) for v in zip(*rec))
    count = np.zeros(p.num_paths)
    for r in range(rx.shape[0]):
        for o in np.unique(order[rxi == r]):
            m = (rxi == r) & (order == o)
            cand = np.flatnonzero((p.rx == r) & (p.num_interactions == o))
            if cand.size:
                near = np.argmax(dirs[ray[m]] @ p.d_launch[cand].T, axis=1)
                np.add.at(count, cand[near], 1)
    det_eff = np.maximum(np.abs(p.tube_det), lam * p.length_m)
    r_s = alpha * p.length_m / np.sqrt(3.0)
    out = {}
    for pol, (kk, _) in POLS.items():
        a = p.jones(f)[:, kk, kk] * np.sqrt(det_eff) * np.sqrt(count * alpha**2 / (np.pi * r_s**2))
        tot = np.zeros(rx.shape[0], complex)
        np.add.at(tot, p.rx, a * np.exp(-2j * np.pi * f * p.delay_s))
        out[pol] = np.abs(tot) ** 2
    return out


def _azimuth(d):
    return np.arctan2(d[..., 2], d[..., 1])


def _axial_pairs(p):
    """(near, far) pairs across the axial caustic: launch azimuths closest to opposite."""
    return _caustic_pairs(p, lambda i, j: abs(np.angle(np.exp(
        1j * (_azimuth(p.d_launch[i]) - _azimuth(p.d_launch[j]))))))


def bessel_gain(p, pol, f):
    """GO pairs across the axial caustic replaced by their uniform Bessel form
    (:func:`raypath.simulator.tunnel.ring.bessel_pair`), other paths GO."""
    k, b, field = _go_terms(p, pol, f)
    pairs = _axial_pairs(p)
    for i, j in pairs:
        field[i] = bessel_pair(b[i], b[j], p.length_m[i], p.length_m[j], int(p.caustics[i]), k)
        field[j] = 0.0
    tot = np.zeros(p.receivers.shape[0], complex)
    np.add.at(tot, p.rx, field)
    return np.abs(tot) ** 2, len(pairs)


class _ScalarWalls:
    """Walls with one reflection coefficient for both polarisations (``"te"`` or
    ``"tm"``): a scalar diagnostic, not a material."""

    def __init__(self, which):
        self.which = which

    def __enter__(self):
        def coeff(eta, theta):
            c = fresnel_coefficients(eta, theta)
            r = c.r_te if self.which == "te" else c.r_tm
            return type("C", (), {"r_te": r, "r_tm": r})()
        if self.which != "true":
            tunnel_paths.fresnel_coefficients = coeff
        return self

    def __exit__(self, *exc):
        tunnel_paths.fresnel_coefficients = fresnel_coefficients


def scalar_diagnostic(f, orders=40, n_azimuth=32):
    """Source and receivers on the axis of the case's tunnel: ring sums over orders
    1..``orders`` plus line of sight, with TE-only, TM-only and true walls, against the
    l = 0 mode sums with the matching wall factor. Rows (walls, ring fit, mode fit,
    mean and max abs level difference)."""
    tun, tx, rx, x = circular_case(f)
    a = tun.profile.radius
    zc = tun.profile.axis_height
    tx = np.array([tx[0], 0.0, zc])
    rx = np.stack([x, np.zeros_like(x), np.full_like(x, zc)], 1)
    n = np.arange(1, orders + 1)
    frx = np.repeat(np.arange(x.size), orders)
    ford = np.tile(n, x.size)
    seqs = np.where(np.arange(orders)[None, :] < ford[:, None], 0, -1)
    th0 = np.arctan(2 * a * ford / (x[frx] - tx[0]))
    rays = trace_rings(tun, tx, np.array([1.0, 0, 0]), rx[frx], seqs, ford, th0, n_azimuth)
    lam = SPEED_OF_LIGHT / f
    k = 2 * np.pi / lam
    nu_eh, nu_te, nu_tm = modal_factors(ROCK.eta(f))
    rows = []
    for walls, nu in (("TE", nu_te), ("TM", nu_tm), ("true", nu_eh)):
        with _ScalarWalls(walls.lower()):
            u = ring_field(tun, rays, frx.size, n_azimuth, f)[:, 0, 0]
        d = x - tx[0]
        tot = lam / (4 * np.pi * d) * np.exp(-1j * k * d)
        np.add.at(tot, frx, u)
        g = 20 * np.log10(np.abs(tot))
        m = 20 * np.log10(np.abs(l0_mode_sum(f, a, nu, d)))
        rows.append((walls, nu, fit_db_per_100m(x, g), fit_db_per_100m(x, m),
                     float(np.mean(g - m)), float(np.max(np.abs(g - m)))))
    return rows, bool(rays["ok"].all())


def _row(x, g, mode):
    gdb = 10 * np.log10(g)
    return (fit_db_per_100m(x, gdb), float(np.mean(gdb - 10 * np.log10(mode))),
            float(np.max(np.abs(gdb - np.polyval(np.polyfit(x, gdb, 1), x)))))


def main() -> None:
    for f in (9e8, 2.4e9):
        tun, tx, rx, x = circular_case(f)
        a = tun.profile.radius
        zc = tun.profile.axis_height
        t0 = time.perf_counter()
        p = TunnelSolver(max_reflections=30, rays=250_000, cone_half_angle_deg=14)(tun, tx, rx)
        t_go = time.perf_counter() - t0
        rings, infos, t_ring = {}, {}, {}
        for n_az in (16, 32, 64):
            t0 = time.perf_counter()
            _, infos[n_az] = ring_gain(p, f, "V", n_azimuth=n_az)
            t_ring[n_az] = time.perf_counter() - t0
            rings[n_az] = (infos[n_az]["families"], infos[n_az]["rays"])
        info = infos[32]
        ref = 100 * marcatili_db_per_m(f, a, ROCK.eta(f))
        print(f"\n### {f / 1e9:g} GHz, radius {a:g} m, {x[0]:.0f}-{x[-1]:.0f} m "
              f"(Marcatili-Schmeltzer EH11 {ref:.3f} dB/100 m)\n")
        print(f"{p.num_paths} paths; exact-path GO solver {t_go:.1f} s; ring families "
              f"{info['families_ring']} (kept GO: {info['families_go']}, of which not "
              f"resolved at N = 32: {info['families_unresolved']}), ring tracing "
              + ", ".join(f"{t_ring[n]:.1f} s at N = {n}" for n in t_ring)
              + f" (N = 32: {t_ring[32] / t_go:.2f} x the solver)\n")
        print("| pol | field | fit [dB/100 m] | mean level - mode sum [dB] | max ripple [dB] |")
        print("|---|---|---|---|---|")
        rdn = ({n: rdn_gains(p, tun, tx, rx, n, f) for n in (250_000, 1_000_000)}
               if f == 9e8 else {})
        for pol, (_, vec) in POLS.items():
            mode = np.abs(circular_mode_sum(f, a, ROCK.eta(f), tx - [0, 0, zc], rx - [0, 0, zc],
                                            vec, vec)) ** 2
            kl, _, _ = kl_gain(p, pol, f)
            bes, npairs = bessel_gain(p, pol, f)
            curves = {"mode sum": mode, "GO": p.received_gain(f, pol), "KL (Airy pairs)": kl,
                      f"Bessel pairs ({npairs})": bes}
            for n_az in (16, 32, 64):
                curves[f"ring, N = {n_az}"] = ring_gain(p, f, pol, n_azimuth=n_az,
                                                        rings=rings[n_az])[0]
            for n, g in rdn.items():
                curves[f"RDN {n // 1000}k"] = g[pol]
            for name, g in curves.items():
                fit, dl, rip = _row(x, g, mode)
                print(f"| {pol} | {name} | {fit:.2f} | {dl:+.1f} | {rip:.1f} |")
        rows, ok = scalar_diagnostic(f)
        print(f"\nsource and receivers on the axis, ring sums (orders 1-40, all rings "
              f"complete: {ok}) vs l = 0 mode sums:\n")
        print("| walls | nu | ring fit [dB/100 m] | mode-sum fit [dB/100 m] | "
              "mean / max abs level difference [dB] |")
        print("|---|---|---|---|---|")
        for walls, nu, fr, fm, dm, dx in rows:
            print(f"| {walls} | {nu:.2f} | {fr:.2f} | {fm:.2f} | {dm:+.2f} / {dx:.2f} |")


if __name__ == "__main__":
    main()
