"""Numerical modes of lossy tunnel cross-sections against the closed forms, and the hybrid
ray-mode model against modal theory (simulator/tunnel/{modes,hybrid}.py).

References: Emslie et al. 1975 (rectangular EH11), Marcatili and Schmeltzer 1964
(circular EH11, TE01, TM01), Mahmoud and Wait 1974 (the strong-bend gallery rate), and a
1-D finite-difference eigenproblem of the conformally mapped bend (gentle bends) in
references/tunnel_modes.py, none of which shares code with the 2-D solver.
"""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, get_material
from raypath.simulator.tunnel.hybrid import HybridTunnelSolver
from raypath.simulator.tunnel.modes import Bend, cross_section_mesh, solve_modes, wall_nu
from raypath.simulator.tunnel.solver import TunnelSolver
from raypath.visibility.tunnel_geometry import (CircularProfile, RectangularProfile)
from references.tunnel_modes import (ROCK, bend_side_wall_factor, circular_case,
                                     circular_mode_sum, emslie_db_per_m, fit_db_per_100m,
                                     gallery_db_per_m, marcatili_db_per_m, modal_factors)

CONCRETE = get_material("itu_concrete")


def _least(modes, pol):
    return modes.attenuation_db_per_m[modes.polarization() == pol][0]


def _eh11(modes):
    """The two modes of lowest transverse wavenumber (the EH11 pair)."""
    return np.argsort(modes.transverse_wavenumber.real)[:2]


@pytest.mark.parametrize("f,w,h", [(9e8, 4.0, 3.0), (2.4e9, 1.6, 1.2)])
def test_rectangular_modes_match_emslie(f, w, h):
    """EH11 V and H within 1 % (measured -0.24 / +0.10 % and -0.39 / +0.02 %)."""
    m = solve_modes(RectangularProfile(w, h), {"walls": ROCK, "floor": ROCK, "ceiling": ROCK},
                    f, n_modes=8)
    eta = ROCK.eta(f)
    for pol in ("V", "H"):
        ref = emslie_db_per_m(f, w, h, eta, eta, pol)
        assert _least(m, pol) == pytest.approx(ref, rel=0.01), pol
    assert np.all(m.beta.imag < 0) and np.all(np.isfinite(m.beta))


@pytest.mark.parametrize("f,a", [(9e8, 2.0), (2.4e9, 1.0)])
def test_circular_modes_match_marcatili_schmeltzer(f, a):
    """The vector modes of a circle: EH11 (a V and an H one) within 1 % of M&S (measured
    +0.5 / +0.3 %), TE01 below it by M&S's factor (u01/u11)^2 nu_TE / nu_EH within 1 %
    (0.846 for eps_r 5), and TM01 above by (u01/u11)^2 nu_TM / nu_EH within 5 %."""
    m = solve_modes(CircularProfile(a), {"walls": ROCK}, f, n_modes=10)
    eta = ROCK.eta(f)
    ref = marcatili_db_per_m(f, a, eta)
    kt = m.transverse_wavenumber.real * a
    eh11 = np.flatnonzero(np.abs(kt - 2.405) < 0.02)
    assert eh11.size == 2 and set(m.polarization()[eh11]) == {"V", "H"}
    assert np.allclose(m.attenuation_db_per_m[eh11], ref, rtol=0.01)
    nu_eh, nu_te, nu_tm = modal_factors(eta)
    ratio = (3.8317 / 2.4048) ** 2
    assert m.attenuation_db_per_m[0] == pytest.approx(ref * ratio * nu_te / nu_eh, rel=0.01)
    assert np.abs(kt[0] - 3.8317) < 0.02                         # TE01, least attenuated
    tm01 = np.max(m.attenuation_db_per_m[np.abs(kt - 3.83) < 0.02])
    assert tm01 == pytest.approx(ref * ratio * nu_tm / nu_eh, rel=0.05)


def test_arched_modes_reduce_to_the_circle():
    """A circle with a flat floor: as the floor shrinks away, EH11 tends to the circular
    closed form (within 1 % for a floor 1 mm up in a 2 m tunnel); with the floor of the
    shipped tunnel (0.5 m up) the floor's TM share makes V lossier than H."""
    f, a = 9e8, 2.0
    ref = marcatili_db_per_m(f, a, ROCK.eta(f))
    tiny = solve_modes(CircularProfile(a, 1e-3), {"walls": ROCK, "floor": ROCK}, f, n_modes=6)
    pair = _eh11(tiny)
    assert set(tiny.polarization()[pair]) == {"V", "H"}
    assert np.allclose(tiny.attenuation_db_per_m[pair], ref, rtol=0.01)
    arch = solve_modes(CircularProfile(a, 0.5), {"walls": ROCK, "floor": ROCK}, f, n_modes=6)
    pair = _eh11(arch)
    att = dict(zip(arch.polarization()[pair], arch.attenuation_db_per_m[pair]))
    assert att["V"] > att["H"] > 0
    mesh = cross_section_mesh(CircularProfile(a, 0.5), 0.05)
    c = np.sqrt(a * a - 1.5 ** 2)
    seg = a * a * np.arccos(1.5 / a) - 1.5 * c             # the cut-off circular segment
    assert mesh.area == pytest.approx(np.pi * a * a - seg, rel=2e-3)
    assert set(mesh.edge_role) == {"walls", "floor"}


def test_strong_bend_modes_match_the_gallery_rate():
    """R = 200 m at 2.4 GHz, 4 m x 3 m concrete (a^3 / (lambda^2 R) = 20): the least
    attenuated V and H modes cling to the outer wall, and their extra loss over the
    straight tunnel is Mahmoud and Wait's gallery value within 10 % (measured +0.3 % V,
    +1.7 % H)."""
    f, R = 2.4e9, 200.0
    mats = {"walls": CONCRETE, "floor": CONCRETE, "ceiling": CONCRETE}
    prof = RectangularProfile(4.0, 3.0)
    m = solve_modes(prof, mats, f, n_modes=12, bend=Bend(R, "left"))
    eta = CONCRETE.eta(f)
    for pol in ("V", "H"):
        straight = emslie_db_per_m(f, 4.0, 3.0, eta, eta, pol)
        extra = _least(m, pol) - straight
        ref = gallery_db_per_m(f, R, 3.0, eta, eta, pol) - straight
        assert extra == pytest.approx(ref, rel=0.10), pol
    n = m.mesh.nodes.shape[0]
    power = np.abs(m.psi[:n, :6]) ** 2 + np.abs(m.psi[n:, :6]) ** 2
    outer = m.mesh.nodes[:, 0] < 0.0                      # a left turn: outer wall at u < 0
    assert np.all(power[outer].sum(axis=0) > 0.99 * power.sum(axis=0))


@pytest.mark.parametrize("radius", [2000.0, 1000.0])
def test_gentle_bend_mode_coupling(radius):
    """1.6 m x 1.2 m at 2.4 GHz with lossless (PEC) floor and ceiling: the extra side-wall
    loss of the H mode (E normal to the side walls) in a gentle bend equals the 1-D
    eigenproblem's within 2 % of the extra (measured 2.40 vs 2.38 % at R = 2 km,
    9.44 vs 9.35 % at 1 km)."""
    f = 2.4e9
    wall = ConstantMaterial(name="wall", relative_permittivity=5.0, conductivity_s_per_m=0.01)
    pec = ConstantMaterial(name="pec", relative_permittivity=1.0, conductivity_s_per_m=1e7)
    mats = {"walls": wall, "floor": pec, "ceiling": pec}
    prof = RectangularProfile(1.6, 1.2)
    straight = _least(solve_modes(prof, mats, f, n_modes=6), "H")
    bent = _least(solve_modes(prof, mats, f, n_modes=6, bend=Bend(radius, "right")), "H")
    ref = bend_side_wall_factor(1.6, SPEED_OF_LIGHT / f, radius)
    assert bent / straight - 1 == pytest.approx(ref - 1, rel=0.02)


def test_wall_parameters_are_the_fresnel_limit():
    te, tm = wall_nu(ROCK, 9e8)
    eta = ROCK.eta(9e8)
    assert te == pytest.approx(1 / np.sqrt(eta - 1), rel=1e-3)
    assert tm == pytest.approx(eta / np.sqrt(eta - 1), rel=1e-3)


@pytest.fixture(scope="module")
def circular_900():
    """The circular test case (r = 2 m, 900 MHz, source 0.18 m and receivers 0.11 m off the
    axis), receivers from 10 m to 1000 m, default transition (D^2 / lambda = 48 m)."""
    tun, tx, rx, x = circular_case(9e8)
    xs = np.concatenate([np.linspace(10.0, x[0], 20, endpoint=False), x])
    rxs = np.stack([xs, np.full_like(xs, rx[0, 1]), np.full_like(xs, rx[0, 2])], axis=1)
    rays = TunnelSolver(max_reflections=30, rays=40_000, cone_half_angle_deg=14)
    res = HybridTunnelSolver(rays, aperture_rays=100_000)(tun, tx, rxs, 9e8)
    return tun, tx, rxs, xs, x[0], rays, res


@pytest.mark.slow
def test_hybrid_circular_far_zone_is_eh11(circular_900):
    """The strict xfail of the ray engine (slope 2.08 / 2.16 vs 2.65 dB/100 m) passes with
    the hybrid: 400-1000 m within 5 % of Marcatili-Schmeltzer (measured +0.4 %) and the
    axis power within 1 dB of the mode sum (measured 0.56 / 0.55 dB)."""
    tun, tx, rxs, xs, x0, _, res = circular_900
    f = 9e8
    a = tun.profile.radius
    zc = tun.profile.axis_height
    far = xs >= x0
    assert np.all(res.method[far] == "modes")
    ref = 100 * marcatili_db_per_m(f, a, ROCK.eta(f))
    for pol, vec in (("V", [0.0, 1.0]), ("H", [1.0, 0.0])):
        g = 10 * np.log10(res.received_gain(f, pol))
        assert fit_db_per_100m(xs[far], g[far]) == pytest.approx(ref, rel=0.05), pol
        ms = 20 * np.log10(np.abs(circular_mode_sum(f, a, ROCK.eta(f), tx - [0, 0, zc],
                                                    rxs[far] - [0, 0, zc], vec, vec)))
        assert np.max(np.abs(g[far] - ms)) < 1.0, pol


@pytest.mark.slow
def test_hybrid_near_zone_is_the_ray_result_and_continuous(circular_900):
    """Up to the transition the hybrid is the ray result itself; beyond it, the modal
    power of the ray field projected on five sections over 50 m and that of the
    propagated modes differ by less than 1 dB on average (measured -0.80 / -0.78 dB, up
    to -2.1 dB on one section: the ray sum decays more slowly, the vector-wave effect
    that makes geometrical optics fail on curved walls). The aperture integral's two
    half-launches agree within 5 % (measured 1.3 %)."""
    tun, tx, rxs, xs, _, rays, res = circular_900
    near = res.method == "rays"
    assert near.sum() >= 3 and np.all(res.distance_m[near] <= res.transition_m)
    direct = rays(tun, tx, rxs[near])
    for pol in ("V", "H"):
        assert np.allclose(res.received_gain(9e8, pol)[near], direct.received_gain(9e8, pol),
                           rtol=1e-9)
        d = res.continuity[f"window_difference_db_{pol}"]
        assert abs(d) < 1.0, (pol, res.continuity)
        assert len(res.continuity[f"section_difference_db_{pol}"]) == 5
    assert res.continuity["window_m"] == pytest.approx([res.transition_m,
                                                        res.transition_m + 50.0])
    assert res.stats["aperture_error"] < 0.05
    delays, a, refl = res.arrivals(len(xs) - 1, "V")
    assert np.all(refl == -1) and np.all(np.diff(delays) >= 0) and delays.size > 0
    assert delays[0] > xs[-1] / SPEED_OF_LIGHT * 0.999       # no mode faster than light
    assert np.abs(np.sum(a * np.exp(-2j * np.pi * 9e8 * delays))) ** 2 == \
        pytest.approx(res.received_gain(9e8, "V")[-1], rel=1e-9)
