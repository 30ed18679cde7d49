"""Uniform field at axial caustics (simulator/tunnel/ring.py): the Bessel form of a GO
pair, the ring integral against it and against GO, and the scalar modal limit."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial
from raypath.physics.multilayer import fresnel_coefficients
import raypath.simulator.tunnel.results as tunnel_paths
from raypath.simulator.tunnel.ring import bessel_pair, ring_families, ring_field, trace_rings
from raypath.simulator.tunnel.solver import TunnelSolver
from raypath.visibility.tunnel_geometry import CircularProfile, StraightSection, build_tunnel
from references.tunnel_modes import fit_db_per_100m, l0_mode_sum

ROCK = ConstantMaterial(name="rock", relative_permittivity=5.0, conductivity_s_per_m=0.01)
AXIS = np.array([1.0, 0.0, 0.0])


class _Same:
    def __init__(self, r):
        self.r_te = self.r_tm = r


@pytest.fixture
def te_walls(monkeypatch):
    """Scalar walls: the TE Fresnel coefficient for both polarisations (a diagnostic
    that removes the polarisation dependence of the ring's amplitude)."""
    monkeypatch.setattr(tunnel_paths, "fresnel_coefficients",
                        lambda eta, th: _Same(fresnel_coefficients(eta, th).r_te))


def _tunnel(radius=2.0, length=1200.0):
    return build_tunnel(CircularProfile(radius), [StraightSection(length)], {"walls": ROCK})


@pytest.mark.parametrize("zeta", [0.03, 0.4, 2.0, 9.0, 40.0])
def test_bessel_pair_is_the_ring_integral_of_its_go_pair(zeta):
    """The uniform form equals the numerical azimuthal integral of a ring of amplitude
    A0 + A1 cos(phi) with phase k_t delta cos(phi), and tends to the GO pair."""
    k, l0, c = 20.0, 300.0, 5
    a0, a1 = 0.7 - 0.2j, 0.15 + 0.1j
    phi = np.linspace(0.0, 2 * np.pi, 4001)[:-1]
    ring = np.mean((a0 + a1 * np.cos(phi)) * np.exp(1j * zeta * np.cos(phi))) * 2 * np.pi
    pref = np.exp(1j * (0.5 * np.pi * c + 0.25 * np.pi)) * np.exp(-1j * k * l0)
    b_near = np.sqrt(2 * np.pi / zeta) * (a0 + a1)
    b_far = np.sqrt(2 * np.pi / zeta) * (a0 - a1)
    l_near, l_far = l0 - zeta / k, l0 + zeta / k
    u = bessel_pair(b_near, b_far, l_near, l_far, c, k)
    assert u == pytest.approx(pref * ring, rel=1e-9, abs=1e-12)
    go = (b_near * np.exp(-1j * k * l_near) * 1j**c
          + b_far * np.exp(-1j * k * l_far) * 1j**(c + 1))
    if zeta >= 40.0:
        assert abs(u - go) < 0.02 * abs(go)
    if zeta <= 0.03:
        assert abs(go) > 3.0 * abs(u)          # GO is far off deep in the caustic zone


def _family_fields(paths, f, n_azimuth=32, polarization=0):
    fams = ring_families(paths)
    rays = trace_rings(paths.tunnel, paths.transmitters[0], fams["axis"], paths.receivers[fams["rx"]],
                       fams["seqs"], fams["orders"], fams["theta0"], n_azimuth)
    assert rays["ok"].all()
    u = ring_field(paths.tunnel, rays, fams["rx"].size, n_azimuth, f)[:, polarization,
                                                                   polarization]
    return fams, u


@pytest.mark.parametrize("delta", [0.02, 0.3, 1.2])
def test_ring_of_an_axial_source_is_the_bessel_form(te_walls, delta):
    """Source on the axis, scalar walls: the ring of a reflection order is rotationally
    symmetric, so the engine's azimuthal quadrature must equal the Bessel form of the
    order's two exact GO rays (near and far side of the axis) at any distance delta from
    the axis, from deep inside the caustic zone (k_t delta = 0.03, where the capped GO
    pair is 3.4 x too strong) to outside (4.6): measured within 0.07 %, except 1.7 % at
    order 1 with delta = 1.2 m (0.6 a: the near and far rays' polar angles differ by
    half, and the ring's phase is no longer k_t delta cos(phi))."""
    f = 9e8
    k = 2 * np.pi * f / SPEED_OF_LIGHT
    lam = SPEED_OF_LIGHT / f
    tun = _tunnel(2.0, 200.0)
    zc = tun.profile.axis_height
    tx = np.array([2.0, 0.0, zc])
    rx = np.array([[60.0, 0.0, zc + delta]])
    p = TunnelSolver(max_reflections=3, rays=40_000, cone_half_angle_deg=25)(tun, tx, rx)
    fams, u = _family_fields(p, f)
    a = p.coefficients(f, "V")
    b = a * np.sqrt(np.maximum(np.abs(p.tube_det), lam * p.length_m) / np.abs(p.tube_det)) \
        * np.exp(-0.5j * np.pi * p.caustics)
    for o in (1, 2, 3):
        idx = np.flatnonzero(p.num_interactions == o)
        assert idx.size == 2
        near, far = idx[np.argsort(p.caustics[idx])]
        assert p.caustics[far] == p.caustics[near] + 1
        ref = bessel_pair(b[near], b[far], p.length_m[near], p.length_m[far],
                          int(p.caustics[near]), k)
        got = u[fams["path_family"][near]]
        assert fams["path_family"][far] == fams["path_family"][near]
        tol = 0.03 if (delta > 1.0 and o == 1) else 0.005
        assert abs(got - ref) < tol * abs(ref), (o, got, ref)


def test_ring_is_finite_on_the_axis_and_continuous(te_walls):
    """Source and receiver on the axis (every ray of an order meets the receiver; GO
    is infinite): the ring field is finite and the limit of receivers approaching it."""
    f = 9e8
    tun = _tunnel(2.0, 200.0)
    zc = tun.profile.axis_height
    tx = np.array([2.0, 0.0, zc])
    rx = np.array([[60.0, 0.0, zc], [60.0, 0.0, zc + 1e-4], [60.0, 1e-4, zc]])
    orders = np.array([1, 2, 3] * 3)
    frx = np.repeat([0, 1, 2], 3)
    seqs = np.where(np.arange(3)[None, :] < orders[:, None], 0, -1)
    th0 = np.arctan(4.0 * orders / 58.0)
    rays = trace_rings(tun, tx, AXIS, rx[frx], seqs, orders, th0, 16)
    assert rays["ok"].all()
    u = ring_field(tun, rays, 9, 16, f)
    assert np.all(np.isfinite(u))
    assert np.all(np.abs(u[:3, 0, 0]) > 0)
    for pol in (0, 1):
        np.testing.assert_allclose(u[3:6, pol, pol], u[:3, pol, pol], rtol=1e-3)
        np.testing.assert_allclose(u[6:9, pol, pol], u[:3, pol, pol], rtol=1e-3)


def test_ring_reproduces_go_outside_the_caustic_zone():
    """Off-axis source and receiver far from the axis at 10 GHz (k_t delta ~ 100): the
    ring of each order must give back the GO sum of its two exact paths (true Fresnel
    walls, V), which checks the normalisation and the Maslov index of the quadrature
    (measured 0.4-1.0 %; 0.7-2.3 % at 5 GHz: the next asymptotic order). With too few
    azimuths for that phase the ring is not resolved and ring_gain keeps GO."""
    from raypath.simulator.tunnel.ring import ring_gain

    f = 1e10
    tun = _tunnel(2.0, 100.0)
    zc = tun.profile.axis_height
    tx = np.array([2.0, 0.2, zc - 0.1])
    rx = np.array([[22.0, 1.0, zc + 1.1]])
    p = TunnelSolver(max_reflections=3, rays=60_000, cone_half_angle_deg=40)(tun, tx, rx)
    fams, u = _family_fields(p, f, n_azimuth=1024)
    k = 2 * np.pi * f / SPEED_OF_LIGHT
    a = p.coefficients(f, "V") * np.exp(-1j * k * p.length_m)
    for fam in range(fams["rx"].size):
        m = fams["path_family"] == fam
        assert m.sum() == 2
        go = a[m].sum()
        assert abs(u[fam] - go) < 0.02 * abs(go), (fams["orders"][fam], u[fam], go)
    g, info = ring_gain(p, f, "V", n_azimuth=2048)
    assert info["families_ring"] == 3
    assert g[0] == pytest.approx(p.received_gain(f, "V")[0], rel=0.06)
    g, info = ring_gain(p, f, "V", n_azimuth=16)
    assert info["families_unresolved"] == 3 and info["families_ring"] == 0
    assert g[0] == pytest.approx(p.received_gain(f, "V")[0], rel=1e-9)


def _axial_rings(a, x, orders, n_azimuth):
    """Rings of reflection orders 1..``orders`` from a source on the axis of a 1100 m
    circular tunnel of radius ``a`` to receivers on the axis at ``x`` [m]: the tunnel,
    the source, the receiver of each ring and the traced rings."""
    tun = _tunnel(a, 1100.0)
    zc = tun.profile.axis_height
    tx = np.array([2.0, 0.0, zc])
    rx = np.stack([x, np.zeros_like(x), np.full_like(x, zc)], 1)
    n = np.arange(1, orders + 1)
    frx = np.repeat(np.arange(x.size), n.size)
    ford = np.tile(n, x.size)
    seqs = np.where(np.arange(n.size)[None, :] < ford[:, None], 0, -1)
    rays = trace_rings(tun, tx, AXIS, rx[frx], seqs, ford, np.arctan(2 * a * ford / x[frx]),
                       n_azimuth)
    return tun, tx, frx, rays


def test_ring_sum_of_scalar_walls_follows_the_scalar_mode_sum(te_walls):
    """Source and receivers on the axis of the 2 m circular tunnel at 900 MHz, walls with
    the TE coefficient for both polarisations: the ring sums of orders 1-40 plus the line
    of sight follow the l = 0 mode sum with the TE wall factor Re(1/sqrt(K-1)) at
    400-1000 m (measured: slope 0.685 vs 0.669 dB/100 m, level within 1.0 dB), where
    the plain GO sum is 10-14 dB too strong (validation/tunnel_caustics.py). With true
    walls the same sum decays at 0.96 instead of the EH11 2.64: ray theory keeps TE and
    TM apart (see validation/README.md, Tunnels)."""
    f, a = 9e8, 2.0
    x = np.linspace(400.0, 1000.0, 13)
    tun, tx, frx, rays = _axial_rings(a, x, 40, 32)
    assert rays["ok"].all()
    lam = SPEED_OF_LIGHT / f
    d = x - tx[0]
    tot = lam / (4 * np.pi * d) * np.exp(-2j * np.pi * d / lam)
    np.add.at(tot, frx, ring_field(tun, rays, frx.size, 32, f)[:, 0, 0])
    nu_te = (1 / np.sqrt(ROCK.eta(f) - 1)).real
    g = 20 * np.log10(np.abs(tot))
    m = 20 * np.log10(np.abs(l0_mode_sum(f, a, nu_te, d)))
    assert fit_db_per_100m(x, g) == pytest.approx(fit_db_per_100m(x, m), rel=0.05)
    assert np.max(np.abs(g - m)) < 1.5


def test_ring_of_true_walls_is_the_mean_of_te_and_tm_rings(monkeypatch):
    """Why rays miss EH11 in a circular tunnel: on the axis of an axial source each
    meridional ray of a ring stays TE or TM over all its bounces (it meets opposite walls
    at the same azimuth), so the ring field with true walls is the mean of the rings with
    TE-only and TM-only walls, to O(theta^2) (orders 1-30 at 400-1000 m: median 0.2 %,
    at most 2.2 % of the rings' size at the steepest, theta ~ 8 degrees): two series that
    decay at the TE and TM rates, whereas EH11 loses the mean of the two per bounce."""
    f, a = 9e8, 2.0
    x = np.array([400.0, 700.0, 1000.0])
    tun, tx, frx, rays = _axial_rings(a, x, 30, 16)
    u_true = ring_field(tun, rays, frx.size, 16, f)[:, 0, 0]
    u = {}
    for which in ("r_te", "r_tm"):
        monkeypatch.setattr(tunnel_paths, "fresnel_coefficients",
                            lambda eta, th, w=which: _Same(getattr(fresnel_coefficients(eta, th),
                                                                   w)))
        u[which] = ring_field(tun, rays, frx.size, 16, f)[:, 0, 0]
    mean = 0.5 * (u["r_te"] + u["r_tm"])
    scale = 0.5 * (np.abs(u["r_te"]) + np.abs(u["r_tm"]))
    assert np.max(np.abs(u_true - mean) / scale) < 0.03
    # and the two series do decay at different rates: TM-only falls far below TE-only
    assert np.abs(u["r_tm"][-1]) < 1e-3 * np.abs(u["r_te"][-1])
