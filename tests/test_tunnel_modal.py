"""Far-zone attenuation along straight and curved tunnels against modal theory.

The received power along the axis (coherent sum of the exact paths, up to 30
reflections) is fitted with a straight line in dB over a far-zone window, and the
slope is compared with the attenuation of the dominant mode:

- rectangular: Emslie, Lagace and Strong 1975 (EH11, both polarisations);
- circular: Marcatili and Schmeltzer 1964 (EH11);
- curved rectangular, strong bend (``a^3 >> lambda^2 R``): the whispering-gallery
  rate ``2 Re(g) / R`` of the outer wall (:func:`gallery_db_per_m`); the gentle-bend
  mode-coupling factor (:func:`bend_loss_factor`) is reported in validation/, where
  geometrical optics does not reproduce it.

Far zone: the window must start where the next symmetric modes are 10-20 dB down
(a^3 / lambda^2 sets the distance), and the launch density must give a ray per
wall cell at the far end (``rays ~ Omega L^2 / (w h)``), else missing paths break
the interference between images and the fit drifts (see validation/README.md).
The 2.4 GHz case uses a 1.6 m x 1.2 m gallery so that its far zone lies within
30 reflections (a 4 m x 3 m tunnel reaches it only after several km at 2.4 GHz).
"""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, get_material
from raypath.simulator.tunnel.solver import TunnelSolver
from raypath.visibility.tunnel_geometry import (CurvedSection, RectangularProfile,
                                                StraightSection, build_tunnel)
from references.tunnel_modes import (ROCK, circular_case, circular_mode_sum, emslie_db_per_m,
                                     fit_db_per_100m, gallery_db_per_m, image_coefficients,
                                     image_paths, marcatili_db_per_m, rectangular_mode_sum)

CONCRETE = get_material("itu_concrete")


def _fits(tunnel, tx, rx, s_axis, frequency_hz, rays, cone_deg):
    p = TunnelSolver(max_reflections=30, rays=rays, cone_half_angle_deg=cone_deg)(tunnel, tx, rx)
    out = {}
    for pol in ("V", "H"):
        g = 10 * np.log10(p.received_gain(frequency_hz, pol))
        out[pol] = fit_db_per_100m(s_axis, g)
    return out, p


def _rect_case(width, height, mat, x0, x1, n_rx, length):
    tun = build_tunnel(RectangularProfile(width, height), [StraightSection(length)],
                       {"walls": mat, "floor": mat, "ceiling": mat})
    tx = np.array([1.0, 0.025 * width, 0.53 * height])
    x = np.linspace(x0, x1, n_rx)
    rx = np.stack([x, np.full_like(x, -0.025 * width), np.full_like(x, 0.485 * height)], 1)
    return tun, tx, rx, x


@pytest.mark.slow
def test_rectangular_gallery_2g4_emslie_default_run():
    """2.4 GHz, 1.6 m x 1.2 m concrete gallery, 200-400 m: measured V 10.4 vs 10.8 and
    H 6.2 vs 6.1 dB/100 m with 26 receivers (11 here)."""
    tun, tx, rx, x = _rect_case(1.6, 1.2, CONCRETE, 200.0, 400.0, 11, 500.0)
    fits, p = _fits(tun, tx, rx, x, 2.4e9, 250_000, 14)
    assert np.all(np.bincount(p.rx) == 2 * 30**2 + 2 * 30 + 1)   # complete image sets
    for pol in ("V", "H"):
        ref = 100 * emslie_db_per_m(2.4e9, 1.6, 1.2, CONCRETE.eta(2.4e9), CONCRETE.eta(2.4e9),
                                    pol)
        assert fits[pol] == pytest.approx(ref, rel=0.10), (pol, fits[pol], ref)


@pytest.mark.slow
def test_rectangular_tunnel_900mhz_emslie():
    """900 MHz, 4 m x 3 m rock tunnel (eps_r 5, 0.01 S/m), 500-1000 m, 50 reflections:
    measured 4.71 (V) / 2.75 (H) against 4.84 / 2.77 dB/100 m (Emslie EH11) and 4.79 /
    2.77 for the full mode sum at the same positions, which the axis power follows
    within 0.75 dB (V) and 0.14 dB (H). With the default 30 reflections the paths are
    the complete image set of that order but the fit is 5.28 / 2.97 (+9 %, +7 %): at
    500-1000 m the images of order 31-50 still take part in the cancellation that
    leaves EH11, so the far zone needs more reflections than the path count suggests."""
    tun, tx, rx, x = _rect_case(4.0, 3.0, ROCK, 500.0, 1000.0, 26, 1100.0)
    p = TunnelSolver(max_reflections=50, rays=250_000, cone_half_angle_deg=14)(tun, tx, rx)
    eta = ROCK.eta(9e8)
    for pol in ("V", "H"):
        g = 10 * np.log10(p.received_gain(9e8, pol))
        ref = 100 * emslie_db_per_m(9e8, 4.0, 3.0, eta, eta, pol)
        assert fit_db_per_100m(x, g) == pytest.approx(ref, rel=0.10), pol
        modes = 20 * np.log10(np.abs(rectangular_mode_sum(9e8, 4.0, 3.0, eta, eta, tx, rx, pol)))
        assert np.max(np.abs(g - modes)) < 1.0, pol


@pytest.mark.slow
def test_rectangular_gallery_2g4_emslie_full():
    tun, tx, rx, x = _rect_case(1.6, 1.2, CONCRETE, 200.0, 400.0, 26, 500.0)
    fits, _ = _fits(tun, tx, rx, x, 2.4e9, 250_000, 14)
    for pol in ("V", "H"):
        ref = 100 * emslie_db_per_m(2.4e9, 1.6, 1.2, CONCRETE.eta(2.4e9), CONCRETE.eta(2.4e9),
                                    pol)
        assert fits[pol] == pytest.approx(ref, rel=0.10), (pol, fits[pol], ref)


@pytest.fixture(scope="module")
def strong_bend():
    """4 m x 3 m concrete tunnel, 10 m straight then R = 200 m left (a^3 / (lambda^2 R) =
    20 at 2.4 GHz), 11 receivers over 150-350 m of arc, 0.3 m towards the outer wall."""
    R = 200.0
    tun = build_tunnel(RectangularProfile(4.0, 3.0),
                       [StraightSection(10.0), CurvedSection(R, 400.0 / R, "left")],
                       {"walls": CONCRETE, "floor": CONCRETE, "ceiling": CONCRETE})
    s = np.linspace(150.0, 350.0, 11)
    axis, tan = tun.axis_point(s)
    left = np.stack([-tan[:, 1], tan[:, 0], np.zeros_like(s)], 1)
    rx = axis - 0.3 * left + np.array([0.0, 0.0, -0.1])
    p = TunnelSolver(max_reflections=30, rays=150_000, cone_half_angle_deg=25)(
        tun, np.array([2.0, 0.1, 1.6]), rx)
    return tun, p, s, R


@pytest.mark.slow
def test_strong_bend_attenuation_matches_the_gallery_regime(strong_bend):
    """H polarisation (E normal to the curved walls, TM there): the bend turns the
    0.39 dB/100 m of the straight tunnel into the gallery rate of 11.2 dB/100 m;
    measured 11.31 (+1.1 %) with 150 000 rays, 11.00 (-1.6 %) with 400 000. Part of
    this agreement is a cancellation: the exact TM loss at the ~8 degree grazing angle of
    the gallery rays that reach these receivers is 12.0 dB/100 m (+7 % over the
    linearised rate), and the GO sum decays ~1 dB/100 m slower than its paths (see
    :func:`test_strong_bend_vertical_polarisation`)."""
    tun, p, s, R = strong_bend
    f = 2.4e9
    fit = fit_db_per_100m(s, 10 * np.log10(p.received_gain(f, "H")))
    eta = CONCRETE.eta(f)
    ref = 100 * gallery_db_per_m(f, R, 3.0, eta, eta, "H")
    straight = 100 * emslie_db_per_m(f, 4.0, 3.0, eta, eta, "H")
    assert ref > 20 * straight
    assert fit == pytest.approx(ref, rel=0.15), (fit, ref)


@pytest.mark.slow
def test_strong_bend_paths_turn_and_lose_as_gallery_rays(strong_bend):
    """The local physics on the curved walls is right: along the 20 strongest paths of
    each receiver, every side-wall reflection turns the horizontal heading by twice
    its horizontal grazing angle (the local normals and incidence angles are those of
    the cylinders: outer wall +, convex inner wall -), and for V (TE on the side
    walls, E tangential) the side-wall loss per radian of turning is the gallery value
    ``2 Re(1 / sqrt(K - 1))`` [Np/rad] within 2 %."""
    from raypath.physics.multilayer import fresnel_coefficients

    tun, p, s, R = strong_bend
    f = 2.4e9
    eta = CONCRETE.eta(f)
    a = np.abs(p.coefficients(f, "V")) ** 2
    kinds = np.array([sf.kind for sf in tun.surfaces])
    air_in = np.array([sf.air_inside for sf in tun.surfaces])
    g_te = (1 / np.sqrt(eta - 1)).real
    for r in range(p.receivers.shape[0]):
        idx = p.for_receiver(r)
        for i in idx[np.argsort(-a[idx])[:20]]:
            o = p.num_interactions[i]
            side = kinds[p.primitives[i, :o]] == "cylinder"
            sign = np.where(air_in[p.primitives[i, :o]], 1.0, -1.0)[side]
            k_in = p.k_in[i, :o][side]
            cos_e = np.hypot(k_in[:, 0], k_in[:, 1])
            psi_h = np.arcsin(np.clip(p.cos_inc[i, :o][side] / cos_e, 0.0, 1.0))
            turn = np.sum(sign * 2.0 * psi_h)
            h0 = np.arctan2(p.d_launch[i, 1], p.d_launch[i, 0])
            h1 = np.arctan2(p.d_arrival[i, 1], p.d_arrival[i, 0])
            assert np.angle(np.exp(1j * (h1 - h0))) == pytest.approx(turn, abs=1e-7)
            th = np.arccos(np.clip(p.cos_inc[i, :o][side], 0.0, 1.0))
            loss = -np.sum(np.log(np.abs(fresnel_coefficients(eta, th).r_te) ** 2))
            if np.all(sign > 0):
                assert loss / turn == pytest.approx(2 * g_te, rel=0.02)


@pytest.mark.slow
def test_strong_bend_vertical_polarisation_by_the_hybrid():
    """V polarisation in the strong bend, where the ray sum decays at 0.5 (coherent; -0.1
    with 400 000 rays) and 1.2-1.4 dB/100 m (incoherent) instead of 2.73: the paths lose
    2.2 dB/100 m at the side walls as the gallery theory says, but their tubes stop
    spreading (concave-wall focusing, receivers near the caustics of ~8 degree gallery
    rays). The hybrid method (the straight stretch by the image method, the bend's modes
    from its entrance; simulator/tunnel/hybrid.py) gets the cross-section mean power over
    500-1200 m of a 1250 m bend within 10 % of the straight rate plus Mahmoud and Wait's
    gallery extra, V and H (measured -1.2 % and +6.2 %). (Over the 150-350 m of the ray
    test the second gallery family, 8 dB/100 m in V, still takes part: +20 %.)"""
    from raypath.simulator.tunnel.method import plan_tunnel

    f, R = 2.4e9, 200.0
    mats = {"walls": CONCRETE, "floor": CONCRETE, "ceiling": CONCRETE}
    tun = build_tunnel(RectangularProfile(4.0, 3.0),
                       [StraightSection(10.0), CurvedSection(R, 1250.0 / R, "left")], mats)
    s = np.linspace(500.0, 1200.0, 11)
    uu, vv = np.meshgrid(np.linspace(-1.8, 1.8, 7), np.linspace(0.2, 2.8, 5))
    axis, tan = tun.axis_point(np.repeat(s, uu.size))
    left = np.stack([-tan[:, 1], tan[:, 0], np.zeros(len(tan))], axis=1)
    rx = axis + np.tile(uu.ravel(), s.size)[:, None] * left
    rx[:, 2] = np.tile(vv.ravel(), s.size)
    tx = np.array([2.0, 0.1, 1.6])
    plan = plan_tunnel(tun, tx, rx, f)
    assert plan.method == "hybrid" and plan.near_zone == "image"
    res = plan.solver()(tun, tx, rx, frequency_hz=f)
    eta = CONCRETE.eta(f)
    for pol in ("V", "H"):
        mean = res.received_gain(f, pol).reshape(s.size, -1).mean(axis=1)
        fit = fit_db_per_100m(s, 10 * np.log10(mean))
        straight = 100 * emslie_db_per_m(f, 4.0, 3.0, eta, eta, pol)
        ref = 100 * gallery_db_per_m(f, R, 3.0, eta, eta, pol)
        assert fit - straight == pytest.approx(ref - straight, rel=0.10), (pol, fit, ref)


def test_mode_sum_reference_matches_the_image_method():
    """The mode-sum reference (references/tunnel_modes.py) against the image method of a
    4 m x 3 m rock tunnel at 900 MHz, 150 m from the source, where many modes still
    interfere: within 0.3 dB for both polarisations (measured 0.06-0.26 dB at 150-300 m),
    which checks its normalisation and modal losses independently of the solver."""
    tun, tx, rx, _ = _rect_case(4.0, 3.0, ROCK, 150.0, 150.0, 1, 1100.0)
    eta = ROCK.eta(9e8)
    paths = image_paths(tx, rx[0], 4.0, 3.0, 18)
    lengths = np.array([q["length"] for q in paths])
    for pol in ("V", "H"):
        c = image_coefficients(paths, 9e8, eta, eta, pol)
        g_img = np.abs(np.sum(c * np.exp(-2j * np.pi * 9e8 * lengths / SPEED_OF_LIGHT))) ** 2
        g_mode = np.abs(rectangular_mode_sum(9e8, 4.0, 3.0, eta, eta, tx, rx, pol)[0]) ** 2
        assert abs(10 * np.log10(g_mode / g_img)) < 0.3, pol


@pytest.mark.parametrize("frequency_hz", [9e8, 2.4e9])
def test_circular_window_is_eh11_dominated(frequency_hz):
    """The full mode sum at the circular test's positions (900 MHz: 400-1000 m, source
    and receivers 0.18 m and 0.11 m off the axis of a 2 m tunnel; 2.4 GHz: 250-600 m, the
    same scaled to 1 m) is a straight line in dB (ripple below 0.5 dB, measured 0.33 and
    0.35) whose slope is the Marcatili-Schmeltzer EH11 rate within 1 % (measured 2.639 /
    2.642 vs 2.647 and 2.976 / 2.979 vs 2.978 dB/100 m): the reference, the windows and
    the fit are right, so the gap of the GO sum is the solver's. TE01 (0.85 x the EH11
    rate for eps_r 5) is excited about 30 dB below EH11 there."""
    f = frequency_hz
    tun, tx, rx, x = circular_case(f)
    zc = tun.profile.axis_height
    a_m = tun.profile.radius
    eta = ROCK.eta(f)
    ref = 100 * marcatili_db_per_m(f, a_m, eta)
    for pol in ([0.0, 1.0], [1.0, 0.0]):
        a = circular_mode_sum(f, a_m, eta, tx - [0, 0, zc], rx - [0, 0, zc], pol, pol)
        g = 20 * np.log10(np.abs(a))
        fit = fit_db_per_100m(x, g)
        assert fit == pytest.approx(ref, rel=0.01)
        line = np.polyval(np.polyfit(x, g, 1), x)
        assert np.max(np.abs(g - line)) < 0.5


@pytest.mark.slow
@pytest.mark.parametrize("frequency_hz", [9e8, 2.4e9])
def test_circular_tunnel_marcatili_schmeltzer(frequency_hz):
    """The circular far zone by the method ``auto`` picks, the hybrid: rays up to D^2 /
    lambda, the numerical vector modes beyond. Slope within 5 % of Marcatili-Schmeltzer
    (measured +0.4 % at 900 MHz, -0.3 / -0.1 % at 2.4 GHz), the axis power within 1 dB of
    the mode sum (0.26 and 0.53 dB) and rays and modes within 1 dB of each other over the
    50 m beyond the transition. The ray engine alone decays at 2.08 / 2.16 (900 MHz) and
    1.02 / 1.05 (2.4 GHz) vs 2.65 and 2.98 dB/100 m and lies 8-14 dB above the mode sum:
    each meridional ray stays TE or TM over all its bounces, never at EH11's mean of the
    two, a vector-wave effect of the sub-wavelength focus (validation/README.md,
    tunnel_caustics.py); uniform caustic fields (the ring integral of
    simulator/tunnel/ring.py) cut the excess but not the slope."""
    from raypath.simulator.tunnel.method import plan_tunnel

    f = frequency_hz
    tun, tx, rx, x = circular_case(f)
    plan = plan_tunnel(tun, tx, rx, f, rays=60_000, cone_half_angle_deg=14)
    assert plan.method == "hybrid"
    res = plan.solver()(tun, tx, rx, frequency_hz=f)
    a, zc = tun.profile.radius, tun.profile.axis_height
    eta = ROCK.eta(f)
    ref = 100 * marcatili_db_per_m(f, a, eta)
    for pol, vec in (("V", [0.0, 1.0]), ("H", [1.0, 0.0])):
        g = 10 * np.log10(res.received_gain(f, pol))
        assert fit_db_per_100m(x, g) == pytest.approx(ref, rel=0.05), pol
        ms = 20 * np.log10(np.abs(circular_mode_sum(f, a, eta, tx - [0, 0, zc], rx - [0, 0, zc],
                                                    vec, vec)))
        assert np.max(np.abs(g - ms)) < 1.0, pol
        assert abs(res.continuity[f"window_difference_db_{pol}"]) < 1.0, res.continuity

