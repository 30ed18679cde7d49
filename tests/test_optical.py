"""Optical impulse responses: LOS and first bounce against quadrature, emitter vs receiver,
energy conservation, extreme inputs, reflectance models, pulses, errors.

Monte-Carlo checks compare within Z standard errors (Z = 4.5, a false alarm about once
in 1e5 per comparison); seeds are fixed so the suite is deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from raypath.physics.materials import get_material
from raypath.physics.optics import (SPEED_OF_LIGHT, LambertianSource, OpticsParameterError,
                                    Receiver, brdf, phong, sample_brdf, surface_optics)
from raypath.simulator.optical.montecarlo import impulse_response, trace_emitter, trace_receiver
from raypath.simulator.optical.quadrature import first_bounce_quadrature, los_response
from raypath.simulator.optical.response import convolve_pulse
from raypath.simulator.optical.setup import OpticalError, make_grid, prepare, scene_devices
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import box_mesh

Z = 4.5
SIDES = ("west", "east", "south", "north", "floor", "ceiling")


def room(size=(5.0, 5.0, 3.0), rho=None, detector=None):
    """An empty box room, one object per side, inward normals, Lambertian reflectances."""
    rho = rho or {"west": 0.8, "east": 0.8, "south": 0.8, "north": 0.8, "ceiling": 0.8,
                  "floor": 0.3}
    objs = []
    for side in SIDES:
        v, t = box_mesh(np.zeros(3), np.asarray(size, float), sides=[side], inward=True)
        objs.append(MeshObject(name=side, vertices=v, triangles=t,
                               material=get_material("itu_concrete"), reflectance=rho[side],
                               inward=True))
    return build_scene("room", objs)


def barry_a_devices(**rx):
    src = LambertianSource("led", [2.5, 2.5, 3.0], [0, 0, -1], 1.0, 1.0)
    kw = dict(position=[0.5, 1.0, 0.0], normal=[0, 0, 1], area_m2=1e-4, fov_deg=85.0)
    kw.update(rx)
    return src, Receiver("pd", **kw)


def setup(src, rx, scene=None, bounces=3, dt=0.2e-9, surfaces=None):
    scene = scene or room()
    opt = prepare(scene, [src], [rx], surfaces=surfaces)
    return opt, make_grid(scene, [src], [rx], dt, bounces)


def agree(a, sa, b, sb=0.0, z=Z):
    return abs(a - b) <= z * math.hypot(sa, sb)


# ----------------------------------------------------------------------------- LOS
def test_los_is_barry_eq4():
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx)
    power, hist, mom = los_response(opt, grid)
    d = math.dist([2.5, 2.5, 3.0], [0.5, 1.0, 0.0])
    cos = 3.0 / d  # source axis and receiver normal are both vertical
    expected = 2.0 / (2 * math.pi * d * d) * cos * cos * 1e-4
    assert power[0, 0] == pytest.approx(expected, rel=1e-12)
    assert hist[0, 0].sum() == pytest.approx(expected, rel=1e-12)
    assert hist[0, 0, int(d / SPEED_OF_LIGHT / grid.bin_width_s)] == pytest.approx(expected)
    assert mom[0, 0, 0] / power[0, 0] == pytest.approx(d / SPEED_OF_LIGHT, rel=1e-12)


def test_los_blocked_by_an_obstacle_and_outside_fov():
    src, rx = barry_a_devices()
    plate_v = np.array([[1.0, 1.0, 1.5], [2.0, 1.0, 1.5], [2.0, 2.5, 1.5], [1.0, 2.5, 1.5]])
    objs = list(room().object_names)
    scene = room()
    blocker = MeshObject("plate", plate_v, np.array([[0, 1, 2], [0, 2, 3]]),
                         get_material("itu_concrete"), reflectance=0.5)
    walls = [MeshObject(n, *box_mesh(np.zeros(3), np.array([5.0, 5, 3]), sides=[n], inward=True),
                        get_material("itu_concrete"), reflectance=0.5) for n in objs]
    scene = build_scene("blocked", walls + [blocker])
    opt, grid = setup(src, rx, scene)
    assert los_response(opt, grid)[0][0, 0] == 0.0
    opt, grid = setup(src, Receiver("pd", [0.5, 1.0, 0.0], [0, 0, 1], 1e-4, fov_deg=30.0))
    assert los_response(opt, grid)[0][0, 0] == 0.0  # the source is 50 degrees off axis


# ---------------------------------------------------------------------- quadrature
def test_first_bounce_quadrature_converges_under_refinement():
    # smooth integrand (FOV 90 degrees): second-order convergence of the midpoint rule
    src, rx = barry_a_devices(fov_deg=90.0)
    opt, grid = setup(src, rx)
    p = np.array([first_bounce_quadrature(opt, grid, level=L)[0][0, 0]
                  for L in (16, 32, 64, 128, 256)])
    err = np.abs(p[:-1] - p[-1])
    assert np.all(err[1:-1] / err[:-2] < 0.3)  # about 1/4 per halving
    assert err[-1] < 1e-4 * p[-1]
    # an independent check: the west wall alone by scipy's adaptive cubature
    from scipy.integrate import dblquad

    def integrand(z, y):
        x = np.array([0.0, y, z])
        v1, v2 = x - src.position, rx.position - x
        d1, d2 = np.linalg.norm(v1), np.linalg.norm(v2)
        cos_phi, cos_i = -v1[2] / d1, -v1[0] / d1
        cos_o, cos_psi = v2[0] / d2, -v2[2] / d2
        if cos_psi <= 0 or cos_o <= 0 or cos_i <= 0:
            return 0.0
        return (2 / (2 * math.pi) * cos_phi * cos_i / d1 ** 2 * 0.8 / math.pi * cos_o
                * cos_psi * 1e-4 / d2 ** 2)

    west, _ = dblquad(integrand, 0, 5, 0, 3, epsabs=1e-17, epsrel=1e-7)
    walls = {n: 0.0 for n in SIDES}
    walls["west"] = 0.8
    opt_w = prepare(room(rho=walls), [src], [rx])
    assert first_bounce_quadrature(opt_w, grid, level=256)[0][0, 0] == pytest.approx(
        west, rel=1e-4)
    # with the 85 degree FOV edge (a discontinuity) convergence is first order but the
    # level used by the Monte-Carlo tests is still within 2e-4
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx)
    fine = first_bounce_quadrature(opt, grid, level=384)[0][0, 0]
    assert first_bounce_quadrature(opt, grid, level=192)[0][0, 0] == pytest.approx(fine, rel=2e-4)


# --------------------------------------------------------- Monte Carlo vs quadrature
@pytest.mark.parametrize("method", ["emitter", "receiver"])
def test_first_bounce_matches_quadrature(method):
    src, rx = barry_a_devices()
    opt, _ = setup(src, rx)
    grid = make_grid(opt.scene, [src], [rx], 1e-9, 1)
    q_power, q_hist = first_bounce_quadrature(opt, grid, level=192)
    r = impulse_response(opt, method, 150_000, 1, grid, seed=11)
    assert agree(r.power_w[0, 0, 1], r.power_stderr_w[0, 0, 1], q_power[0, 0])
    assert r.power_stderr_w[0, 0, 1] < 0.02 * q_power[0, 0]
    # per bin: h within its error bars (chi-square per bin near 1)
    mc, se = r.h[0, 0, 1], r.h_stderr[0, 0, 1]
    ref = q_hist[0, 0] / grid.bin_width_s
    used = (ref > 1e-3 * ref.max()) & (se > 0)
    zb = (mc[used] - ref[used]) / se[used]
    assert used.sum() >= 15
    assert np.mean(zb ** 2) < 2.0 and np.max(np.abs(zb)) < Z
    assert np.all(mc[ref == 0] == 0)  # nothing arrives before the first reflection can


def test_emitter_and_receiver_agree_on_every_order():
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, bounces=4, dt=1e-9)
    e = trace_emitter(opt, 200_000, 4, grid, seed=1)
    r = trace_receiver(opt, 100_000, 4, grid, seed=2)
    assert e.power_w[0, 0, 0] == r.power_w[0, 0, 0] > 0  # the exact LOS term
    for k in range(1, 5):
        assert agree(e.power_w[0, 0, k], e.power_stderr_w[0, 0, k],
                     r.power_w[0, 0, k], r.power_stderr_w[0, 0, k]), k
        assert e.power_w[0, 0, k] > 0
    assert agree(e.power_w.sum(), e.total_stderr_w[0, 0], r.power_w.sum(), r.total_stderr_w[0, 0])
    # per-bin agreement of the total h(t)
    dz = (e.h_total[0, 0] - r.h_total[0, 0]) / np.hypot(e.h_total_stderr[0, 0],
                                                         r.h_total_stderr[0, 0]).clip(1e-300)
    live = (e.h_total_stderr[0, 0] > 0) & (r.h_total_stderr[0, 0] > 0)
    assert np.mean(dz[live] ** 2) < 2.0
    assert e.rms_delay_spread_s[0, 0] == pytest.approx(r.rms_delay_spread_s[0, 0], rel=0.05)


def test_histogram_and_errors_are_consistent():
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, bounces=3)
    r = trace_receiver(opt, 40_000, 3, grid, seed=5)
    dt = grid.bin_width_s
    np.testing.assert_allclose(r.h[0, 0].sum(axis=1) * dt, r.power_w[0, 0], rtol=1e-10)
    assert np.all(r.power_outside_grid_w == 0)
    assert np.all(r.h_stderr >= 0) and np.all(np.isfinite(r.h_stderr))
    assert np.all(r.h_total_stderr[0, 0] <= r.h_stderr[0, 0].sum(axis=0) + 1e-30)
    # the standard error falls as 1 / sqrt(N)
    r4 = trace_receiver(opt, 160_000, 3, grid, seed=6)
    ratio = r.power_stderr_w[0, 0, 1:] / r4.power_stderr_w[0, 0, 1:]
    assert np.all((ratio > 1.7) & (ratio < 2.3))
    again = trace_receiver(opt, 40_000, 3, grid, seed=5)
    np.testing.assert_array_equal(again.h, r.h)


def test_multiple_sources_and_receivers_match_single_runs():
    s1, r1 = barry_a_devices()
    s2 = LambertianSource("led2", [1.0, 4.0, 3.0], [0, 0, -1], 2.0, 0.5)
    r2 = Receiver("pd2", [4.0, 4.0, 0.8], [0, 0, 1], 2e-4, 60.0)
    scene = room()
    opt = prepare(scene, [s1, s2], [r1, r2])
    grid = make_grid(scene, [s1, s2], [r1, r2], 1e-9, 2)
    mimo = trace_emitter(opt, 60_000, 2, grid, seed=3)
    single = trace_emitter(prepare(scene, [s2], [r2]), 60_000, 2, grid, seed=4)
    assert mimo.h.shape[:3] == (2, 2, 3)
    assert agree(mimo.power_w[1, 1, 1], mimo.power_stderr_w[1, 1, 1], single.power_w[0, 0, 1],
                 single.power_stderr_w[0, 0, 1])
    assert mimo.power_w[1, 1, 0] == single.power_w[0, 0, 0]
    # receiver side, every pair, against the emitter side
    back = trace_receiver(opt, 30_000, 2, grid, seed=5)
    for i in range(2):
        for j in range(2):
            assert agree(mimo.power_w[i, j, 1:].sum(), mimo.total_stderr_w[i, j],
                         back.power_w[i, j, 1:].sum(), back.total_stderr_w[i, j]), (i, j)
    seen = []
    trace_receiver(opt, 3_000, 2, grid, seed=5, batch=1_000,
                   progress=lambda f, e: seen.append((f, e)))
    assert [round(f, 3) for f, _ in seen] == [round(k / 6, 3) for k in range(1, 7)]
    assert all(math.isfinite(e) and e >= 0 for _, e in seen)


# -------------------------------------------------------------- energy conservation
@pytest.mark.parametrize("method", ["emitter", "receiver"])
def test_closed_white_room_with_detector_wall_receives_all_power(method):
    """Reflectance 1 everywhere except a detector covering the floor: all of P arrives."""
    rho = {n: 1.0 for n in SIDES}
    scene = room((2.0, 2.0, 2.0), rho)
    src = LambertianSource("led", [1.0, 1.0, 1.2], [0.3, 0.2, 1.0], 1.0, 2.0)
    det = Receiver("floor_detector", surface="floor", fov_deg=90.0)
    opt = prepare(scene, [src], [det])
    k = 120  # a path survives about 0.8 per bounce: 0.8^120 ~ 2e-12 is left
    grid = make_grid(scene, [src], [det], 5e-9, k)
    r = impulse_response(opt, method, 20_000, k, grid, seed=7)
    total = r.power_w.sum()
    assert agree(total, r.total_stderr_w[0, 0], 2.0)  # analytic: the source's 2 W
    assert r.total_stderr_w[0, 0] < 0.02 * 2.0
    assert opt.receiver_area(0) == pytest.approx(4.0)


def test_received_power_never_exceeds_what_geometry_allows():
    rho = {n: 0.7 for n in SIDES}
    rho["floor"] = 0.0
    scene = room((3.0, 2.0, 2.5), rho)
    src = LambertianSource("led", [1.5, 1.0, 2.5], [0, 0, -1], 1.0, 1.0)
    det = Receiver("floor_detector", surface="floor", fov_deg=90.0)
    opt = prepare(scene, [src], [det])
    grid = make_grid(scene, [src], [det], 1e-9, 8)
    for method in ("emitter", "receiver"):
        r = impulse_response(opt, method, 20_000, 8, grid, seed=8)
        p, s = r.power_w[0, 0], r.power_stderr_w[0, 0]
        # after k - 1 reflections at most 0.7^(k-1) of P is still travelling
        for k in range(1, 9):
            assert p[k] <= 0.7 ** (k - 1) + Z * s[k]
        assert p.sum() <= 1.0 + Z * r.total_stderr_w[0, 0]
        # LOS: the floor subtends exactly half the source's (m = 1) output below it
        los_exact = _lambertian_fraction_on_rectangle(1.5, 1.0, 2.5, 3.0, 2.0)
        assert p[0] == pytest.approx(los_exact, rel=2e-3)


def _lambertian_fraction_on_rectangle(x0, y0, h, lx, ly):
    """Power fraction of an m = 1 downward source at height h on [0, lx] x [0, ly].

    For m = 1 the irradiance is h^2 / (pi r^4); its integral over a rectangle
    with a corner below the source is (1/2pi)[a/sqrt(a^2+h^2) atan(b/sqrt(a^2+h^2)) + (a<->b)]
    (the configuration factor of a differential element to a parallel rectangle).
    """
    def corner(a, b):
        sa, sb = math.hypot(a, h), math.hypot(b, h)
        return (a / sa * math.atan(b / sa) + b / sb * math.atan(a / sb)) / (2 * math.pi)
    return sum(corner(a, b) for a in (x0, lx - x0) for b in (y0, ly - y0))


def test_reflectance_zero_leaves_only_los():
    rho = {n: 0.0 for n in SIDES}
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, room(rho=rho))
    for method in ("emitter", "receiver"):
        r = impulse_response(opt, method, 5_000, 3, grid, seed=1)
        assert np.all(r.power_w[0, 0, 1:] == 0) and np.all(r.power_stderr_w == 0)
        assert r.power_w[0, 0, 0] > 0


# ------------------------------------------------------------------ extreme inputs
def _check_pair(opt, grid, bounces=2, paths=60_000, orders=(1, 2), quad_level=128):
    e = trace_emitter(opt, paths, bounces, grid, seed=21)
    r = trace_receiver(opt, paths, bounces, grid, seed=22)
    for res in (e, r):
        for arr in (res.h, res.h_stderr, res.power_w, res.power_stderr_w):
            assert np.all(np.isfinite(arr)) and np.all(arr >= 0)
    for k in orders:
        assert agree(e.power_w[0, 0, k], e.power_stderr_w[0, 0, k], r.power_w[0, 0, k],
                     r.power_stderr_w[0, 0, k]), k
    if quad_level and 1 in orders:
        q = first_bounce_quadrature(opt, grid, level=quad_level)[0][0, 0]
        for res in (e, r):
            assert agree(res.power_w[0, 0, 1], res.power_stderr_w[0, 0, 1], q)
    return e, r


def test_receiver_fov_near_zero():
    # looking straight up at the ceiling through a narrow cone: no LOS, no first bounce
    # (the ceiling holds the source), a small but finite second order
    src, rx = barry_a_devices(fov_deg=5.0)
    opt, grid = setup(src, rx, bounces=2)
    e, r = _check_pair(opt, grid, orders=(2,), quad_level=0)
    assert r.power_w[0, 0, 0] == 0 and r.power_w[0, 0, 1] == 0 and e.power_w[0, 0, 1] == 0
    # 0.5 degrees: the emitter side almost never lands in the 2.6 cm ceiling patch the
    # receiver sees; the receiver side resolves it, and the second order scales as
    # sin^2(FOV) (the ceiling radiance is smooth)
    out = []
    for fov in (0.5, 1.0):
        src, rx = barry_a_devices(fov_deg=fov)
        res = trace_receiver(prepare(room(), [src], [rx]), 60_000, 2, grid, seed=23)
        assert np.all(np.isfinite(res.h)) and res.power_w[0, 0, 2] > 0
        assert res.power_stderr_w[0, 0, 2] < 0.05 * res.power_w[0, 0, 2]
        out.append(res.power_w[0, 0, 2])
    ratio = (math.sin(math.radians(1.0)) / math.sin(math.radians(0.5))) ** 2
    assert out[1] / out[0] == pytest.approx(ratio, rel=0.1)
    assert out[1] / r.power_w[0, 0, 2] == pytest.approx(
        (math.sin(math.radians(1.0)) / math.sin(math.radians(5.0))) ** 2, rel=0.1)


def test_receiver_fov_ninety_degrees_and_on_a_wall():
    src, rx = barry_a_devices(fov_deg=90.0)
    _check_pair(*setup(src, rx))
    # exactly on the west wall, facing into the room
    src, rx = barry_a_devices(position=[0.0, 2.0, 1.0], normal=[1, 0, 0], fov_deg=90.0)
    opt, grid = setup(src, rx)
    assert opt.receiver_face[0] >= 0
    e, r = _check_pair(opt, grid)
    assert e.power_w[0, 0, 0] > 0


@pytest.mark.parametrize("order", [0.0, 1000.0])
def test_lambertian_order_extremes(order):
    if order == 0:
        src = LambertianSource("led", [2.5, 2.5, 3.0], [0, 0, -1], 0.0, 1.0)
        rx = Receiver("pd", [0.5, 1.0, 0.0], [0, 0, 1], 1e-4, 85.0)
        _check_pair(*setup(src, rx))
    else:
        # a pencil beam onto the floor centre, seen from a ceiling receiver
        src = LambertianSource("led", [2.5, 2.5, 3.0], [0, 0, -1], 1000.0, 1.0)
        rx = Receiver("pd", [0.5, 1.0, 3.0], [0, 0, -1], 1e-4, 85.0)
        opt, grid = setup(src, rx)
        e = trace_emitter(opt, 40_000, 2, grid, seed=3)
        q = first_bounce_quadrature(opt, grid, level=320)[0][0, 0]
        assert agree(e.power_w[0, 0, 1], e.power_stderr_w[0, 0, 1], q)
        # closed form: the beam lands at the floor centre (radius ~ 3 m / sqrt(1000))
        p = np.array([2.5, 2.5, 0.0])
        v = rx.position - p
        d = np.linalg.norm(v)
        spot = 0.3 / math.pi * (v[2] / d) * (v[2] / d) * 1e-4 / d ** 2
        assert q == pytest.approx(spot, rel=0.01)
        assert e.power_stderr_w[0, 0, 1] < 0.002 * q


def test_source_facing_away():
    # on the ceiling, pointing into it: nothing enters the room
    src = LambertianSource("led", [2.5, 2.5, 3.0], [0, 0, 1], 1.0, 1.0)
    rx = Receiver("pd", [0.5, 1.0, 0.0], [0, 0, 1], 1e-4, 85.0)
    opt, grid = setup(src, rx)
    for method in ("emitter", "receiver"):
        r = impulse_response(opt, method, 5_000, 3, grid, seed=1)
        assert np.all(r.power_w == 0) and np.all(np.isfinite(r.h))
        assert r.mean_delay_s[0, 0] == 0 and r.rms_delay_spread_s[0, 0] == 0
    # in the room, turned away from the receiver: no LOS, diffuse light still arrives
    src = LambertianSource("led", [2.5, 2.5, 1.5], [1, 1, 0], 1.0, 1.0)
    e, r = _check_pair(*setup(src, rx))
    assert e.power_w[0, 0, 0] == 0 and e.power_w[0, 0, 1] > 0


@pytest.mark.parametrize("dt", [1e-6, 1e-12])
def test_bins_much_wider_and_narrower_than_the_room_delays(dt):
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, bounces=3, dt=dt)
    ref_grid = make_grid(opt.scene, [src], [rx], 0.2e-9, 3)
    r = trace_emitter(opt, 20_000, 3, grid, seed=9)
    ref = trace_emitter(opt, 20_000, 3, ref_grid, seed=9)
    # unbinned powers and delays do not depend on the bins
    np.testing.assert_allclose(r.power_w, ref.power_w, rtol=1e-12)
    np.testing.assert_allclose(r.rms_delay_spread_s, ref.rms_delay_spread_s, rtol=1e-9)
    np.testing.assert_allclose(r.h[0, 0].sum(axis=1) * dt, r.power_w[0, 0], rtol=1e-9)
    if dt == 1e-6:
        assert grid.n_bins == 1
    else:
        assert grid.n_bins > 50_000
    assert np.all(np.isfinite(r.h_total_stderr))


# ------------------------------------------------------------- reflectance models
def test_phong_conserves_energy_and_is_sampled_without_bias():
    rng = np.random.default_rng(0)
    n = 100_000
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    for theta in (0.0, 40.0, 80.0):
        t = math.radians(theta)
        w_in = np.tile([math.sin(t), 0.0, math.cos(t)], (n, 1))
        for d, s, e in ((0.8, 0.0, 0.0), (0.3, 0.6, 20.0), (0.0, 1.0, 5.0), (0.1, 0.9, 500.0)):
            args = (np.full(n, d), np.full(n, s), np.full(n, e))
            _, w = sample_brdf(normal, w_in, *args, rng.random((n, 3)))
            # reference albedo: stratified quadrature of f cos over the hemisphere
            m = 200
            ct = (np.arange(m) + 0.5) / m
            ph = (np.arange(4 * m) + 0.5) / (4 * m) * 2 * np.pi
            C, P = np.meshgrid(ct, ph, indexing="ij")
            S = np.sqrt(1 - C * C)
            wo = np.stack([S * np.cos(P), S * np.sin(P), C], -1).reshape(-1, 3)
            k = len(wo)
            f = brdf(np.tile([0, 0, 1.0], (k, 1)), np.tile(w_in[0], (k, 1)), wo,
                     np.full(k, d), np.full(k, s), np.full(k, e))
            albedo = (f * wo[:, 2]).sum() * (1.0 / m) * (2 * np.pi / (4 * m))
            assert albedo <= d + s + 1e-3
            if e < 100:
                assert w.mean() == pytest.approx(albedo, abs=5 * w.std() / math.sqrt(n) + 2e-3)
            if theta == 0.0:
                assert w.mean() == pytest.approx(d + s, abs=5 * w.std() / math.sqrt(n) + 1e-9)


def test_phong_is_reciprocal_and_validated():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(100, 3))
    a[:, 2] = np.abs(a[:, 2])
    b = rng.normal(size=(100, 3))
    b[:, 2] = np.abs(b[:, 2])
    a /= np.linalg.norm(a, axis=1)[:, None]
    b /= np.linalg.norm(b, axis=1)[:, None]
    nrm = np.tile([0, 0, 1.0], (100, 1))
    p = (np.full(100, 0.2), np.full(100, 0.7), np.full(100, 30.0))
    np.testing.assert_allclose(brdf(nrm, a, b, *p), brdf(nrm, b, a, *p), rtol=1e-12)
    with pytest.raises(OpticsParameterError, match="energy"):
        phong(0.6, 0.6, 10)
    with pytest.raises(OpticsParameterError, match="unknown reflectance model"):
        surface_optics({"model": "mirrorball"})


def test_glossy_walls_emitter_receiver_and_quadrature_agree():
    src, rx = barry_a_devices()
    glossy = {"model": "phong", "diffuse": 0.3, "specular": 0.5, "exponent": 15.0}
    opt, grid = setup(src, rx, surfaces={n: glossy for n in ("west", "east", "south", "north")})
    assert opt.specular.max() == 0.5
    _check_pair(opt, grid, paths=80_000)


# --------------------------------------------------------------------------- pulses
def test_pulse_convolution():
    h = np.zeros(100)
    h[10], h[30] = 2.0e8, 1.0e8
    dt = 1e-10
    y = convolve_pulse(h, dt, np.array([1.0]))
    np.testing.assert_allclose(y[:100], h * dt, atol=1e-15)
    rect = np.ones(20) * 0.5
    y = convolve_pulse(h, dt, rect)
    assert y.sum() == pytest.approx(h.sum() * dt * rect.sum(), rel=1e-12)
    y2 = convolve_pulse(h, dt, np.ones(11) * 0.5, pulse_dt_s=2 * dt)  # resampled to dt
    assert len(y2) == 100 + 21 - 1
    with pytest.raises(OpticalError):
        convolve_pulse(h, dt, np.array([np.nan]))


# --------------------------------------------------------------------------- errors
def test_bad_input_is_refused_clearly():
    with pytest.raises(OpticsParameterError, match="fov_deg"):
        Receiver("pd", [0, 0, 0], [0, 0, 1], 1e-4, fov_deg=0.0)
    with pytest.raises(OpticsParameterError, match="area_m2"):
        Receiver("pd", [0, 0, 0], [0, 0, 1], -1.0)
    with pytest.raises(OpticsParameterError, match="position"):
        LambertianSource("s", [np.nan, 0, 0], [0, 0, 1])
    with pytest.raises(OpticsParameterError, match="order"):
        LambertianSource("s", [0, 0, 0], [0, 0, 1], order=-1)
    with pytest.raises(OpticsParameterError, match="direction"):
        LambertianSource("s", [0, 0, 0], [0, 0, 0])
    src, rx = barry_a_devices()
    scene = room()
    with pytest.raises(OpticalError, match="no optical receivers"):
        prepare(scene, [src], [])
    with pytest.raises(OpticalError, match="surface 'ceilin'"):
        prepare(scene, [src], [Receiver("d", surface="ceilin")])
    with pytest.raises(OpticalError, match="cells"):
        make_grid(scene, [src], [rx], 1e-15, 10)
    with pytest.raises(OpticalError, match="bin width"):
        make_grid(scene, [src], [rx], 0.0, 3)
    bare = build_scene("bare", [MeshObject("w", *box_mesh(np.zeros(3), np.ones(3), inward=True),
                                           get_material("itu_concrete"))])
    with pytest.raises(OpticalError, match="no optical reflectance"):
        prepare(bare, [src], [rx])
    assert prepare(bare, [src], [rx], default_reflectance=0.5).diffuse.max() == 0.5


def test_shipped_barry_scenes_define_their_devices():
    from raypath.simulator.io.scenes import load_scene

    for name, rho_min in (("barry1993_a", 0.3), ("barry1993_b", 0.09)):
        scene = load_scene(name)
        sources, receivers = scene_devices(scene)
        assert len(sources) == 1 and len(receivers) == 1
        opt = prepare(scene, sources, receivers)
        assert opt.diffuse.min() == pytest.approx(rho_min)


# ------------------------------------------------------------------------------ CLI
def test_cli_ir_writes_h_and_summary(tmp_path):
    import json

    from typer.testing import CliRunner

    from raypath.cli.app import app

    pulse = tmp_path / "pulse.csv"
    pulse.write_text("t_s,power_w\n" + "".join(f"{k * 0.5e-9},{1.0 if k < 4 else 0.0}\n"
                                               for k in range(8)))
    out = tmp_path / "ir"
    result = CliRunner().invoke(app, ["ir", "barry1993_a", "--method", "emitter", "--paths",
                                      "20000", "--bounces", "3", "--bin-width", "0.5e-9",
                                      "--seed", "4", "--pulse", str(pulse), "--no-png",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    assert len(s["power_by_order_w"]) == len(s["stderr_by_order_w"]) == 4
    assert s["paths"] == 20000 and s["seconds"] > 0 and s["method"] == "emitter"
    assert s["power_by_order_w"][0] == pytest.approx(1.2318e-6, rel=1e-3)
    assert 0 < s["rms_delay_spread_s"] < 1e-7 and s["mean_delay_s"] > 13e-9
    data = np.load(out / "h.npz")
    assert data["h"].shape == (1, 1, 4, len(data["t_s"]))
    np.testing.assert_allclose(data["h"][0, 0].sum(axis=1) * 0.5e-9, s["power_by_order_w"],
                               rtol=1e-9)
    rows = (out / "h.csv").read_text().splitlines()
    assert rows[0].startswith("source,receiver,t_start_s") and len(rows) == len(data["t_s"]) + 1
    wave = np.genfromtxt(out / "waveform.csv", delimiter=",", skip_header=1)
    # a 2 ns, 1 W pulse: the received energy is the DC gain times 2 ns (within the grid)
    assert wave[:, 1].sum() * 0.5e-9 == pytest.approx(sum(s["power_by_order_w"]) * 2e-9,
                                                      rel=1e-9)


def test_cli_ir_devices_on_the_command_line_and_errors(tmp_path):
    import json

    from typer.testing import CliRunner

    from raypath.cli.app import app

    runner = CliRunner()
    out = tmp_path / "ir"
    args = ["ir", "barry1993_b", "--paths", "3000", "--bounces", "2", "--out", str(out),
            "--no-png", "--seed", "1"]
    result = runner.invoke(app, args + ["--source", "{position: [3, 2, 2], direction: [0, 0, -1]}",
                                        "--receiver", "{name: a, position: [1, 1, 0.5]}",
                                        "--receiver", "{name: b, position: [6, 4, 0.5], "
                                                      "fov_deg: 60}"])
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    assert s["receivers"] == ["a", "b"] and len(s["pairs"]) == 2
    assert s["power_by_order_w"][0] > 0  # the LOS of the command-line source
    for bad in (["--method", "both"], ["--receiver", "[1, 2]"], ["--bin-width", "-1"],
                ["--source", "{position: [nan, 0, 0]}"], ["--source", "{position: abc}"],
                ["--receiver", "{position: [1, 1, 1], fov_deg: 0}"],
                ["--pulse", str(tmp_path / "none")]):
        result = runner.invoke(app, args + bad)
        assert result.exit_code == 2, (bad, result.output)
        assert "error:" in result.output and "Traceback" not in result.output


def test_russian_roulette_and_fixed_budget_agree():
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, bounces=4, dt=1e-9)
    rr = trace_receiver(opt, 40_000, 4, grid, seed=31, russian_roulette=True)
    fixed = trace_receiver(opt, 40_000, 4, grid, seed=32, russian_roulette=False)
    for k in range(1, 5):
        assert agree(rr.power_w[0, 0, k], rr.power_stderr_w[0, 0, k], fixed.power_w[0, 0, k],
                     fixed.power_stderr_w[0, 0, k]), k
    # without roulette every path runs the whole budget: more segments, less variance
    assert fixed.segments > rr.segments
    assert fixed.power_stderr_w[0, 0, 4] < rr.power_stderr_w[0, 0, 4]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["barry1993_a", "barry1993_b"])
def test_barry_configurations_emitter_receiver_and_quadrature_agree_closely(name):
    from raypath.simulator.io.scenes import load_scene

    scene = load_scene(name)
    sources, receivers = scene_devices(scene)
    opt = prepare(scene, sources, receivers)
    grid = make_grid(scene, sources, receivers, 0.5e-9, 6)
    e = trace_emitter(opt, 1_000_000, 6, grid, seed=41)
    r = trace_receiver(opt, 1_000_000, 6, grid, seed=42)
    q = first_bounce_quadrature(opt, grid, level=384)[0][0, 0]
    for res in (e, r):
        assert agree(res.power_w[0, 0, 1], res.power_stderr_w[0, 0, 1], q)
        assert res.power_stderr_w[0, 0, 1] < 0.006 * q
    for k in range(1, 7):
        assert agree(e.power_w[0, 0, k], e.power_stderr_w[0, 0, k], r.power_w[0, 0, k],
                     r.power_stderr_w[0, 0, k]), k


def test_zero_bounces_is_the_exact_los():
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, bounces=0)
    for method in ("emitter", "receiver"):
        r = impulse_response(opt, method, 1_000, 0, grid, seed=1)
        assert r.h.shape[2] == 1 and r.segments == 0
        assert r.power_w[0, 0, 0] == los_response(opt, grid)[0][0, 0]


@pytest.mark.parametrize("method", ["emitter", "receiver"])
def test_standard_errors_are_calibrated(method):
    """The spread of independent runs matches the standard error each run reports."""
    src, rx = barry_a_devices()
    opt, grid = setup(src, rx, bounces=3, dt=1e-9)
    runs = [impulse_response(opt, method, 2_000, 3, grid, seed=500 + s) for s in range(50)]
    p = np.array([r.power_w[0, 0, 1:] for r in runs])
    s = np.array([r.power_stderr_w[0, 0, 1:] for r in runs])
    ratio = p.std(axis=0, ddof=1) / s.mean(axis=0)
    assert np.all((ratio > 0.7) & (ratio < 1.35)), ratio  # 50 runs: +-20 % (2 sigma) noise
    h = np.array([r.h_total[0, 0] for r in runs])
    hs = np.array([r.h_total_stderr[0, 0] for r in runs])
    live = hs.mean(axis=0) > 0.2 * hs.mean(axis=0).max()
    assert np.median(h.std(axis=0, ddof=1)[live] / hs.mean(axis=0)[live]) == pytest.approx(
        1.0, abs=0.25)
