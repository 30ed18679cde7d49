"""Analytic tunnel geometry: building, locating, and robust ray-surface intersection."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

from raypath.physics.materials import get_material
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection,
                                                RectangularProfile, StraightSection,
                                                TunnelGeometryError, build_tunnel, torus_distance)

CONCRETE = get_material("itu_concrete")
MATS = {"walls": CONCRETE, "floor": CONCRETE, "ceiling": CONCRETE}


def _torus_tunnel(R, a):
    return build_tunnel(CircularProfile(a), [CurvedSection(R, np.pi / 2, "left")], MATS)


def _mp_first_root(o, d, centre, R, a, skip_zero=False):
    """First positive root of the torus quartic in 60-digit arithmetic (textbook form)."""
    mpmath.mp.dps = 60
    p = [mpmath.mpf(float(x)) - mpmath.mpf(float(c)) for x, c in zip(o, centre)]
    v = [mpmath.mpf(float(x)) for x in d]
    R, a = mpmath.mpf(R), mpmath.mpf(a)

    def poly():
        # coefficients of (|x|^2 + R^2 - a^2)^2 - 4 R^2 (x^2 + y^2) along x = p + t v
        A = sum(vi * vi for vi in v)
        B = 2 * sum(pi * vi for pi, vi in zip(p, v))
        C = sum(pi * pi for pi in p) + R * R - a * a
        hA = v[0] ** 2 + v[1] ** 2
        hB = 2 * (p[0] * v[0] + p[1] * v[1])
        hC = p[0] ** 2 + p[1] ** 2
        return [A * A, 2 * A * B, B * B + 2 * A * C - 4 * R * R * hA,
                2 * B * C - 4 * R * R * hB, C * C - 4 * R * R * hC]

    roots = mpmath.polyroots(poly()[::-1], asc=True, maxsteps=400, extraprec=400)
    real = sorted(float(mpmath.re(r)) for r in roots
                  if abs(mpmath.im(r)) < mpmath.mpf(10) ** -25 and mpmath.re(r) > (1e-7 if skip_zero else 0))
    return real[0] if real else np.inf


def _random_inside(rng, n, R, a):
    phi = rng.uniform(0.1, np.pi / 2 - 0.1, n)
    rr = a * np.sqrt(rng.uniform(0, 0.95, n))
    ang = rng.uniform(0, 2 * np.pi, n)
    rho = R + rr * np.cos(ang)
    z = rr * np.sin(ang)
    pts = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return pts, d


@pytest.mark.parametrize("R,a", [(20.0, 2.0), (500.0, 2.0), (1e5, 2.0)])
def test_torus_exit_matches_high_precision_roots(R, a):
    tun = _torus_tunnel(R, a)
    arch = tun.surfaces[0]
    assert arch.kind == "torus"
    rng = np.random.default_rng(1)
    o, d = _random_inside(rng, 12, R, a)
    o = o + arch.point                    # points generated about the torus centre
    t = tun.exit_distance(arch, o, d)
    for k in range(o.shape[0]):
        ref = _mp_first_root(o[k], d[k], arch.point, R, a)
        assert np.isfinite(t[k])
        assert abs(t[k] - ref) <= 1e-9 * max(1.0, ref)
    f, _ = torus_distance(o + t[:, None] * d, arch.point, R, a)
    assert np.max(np.abs(f)) < 1e-10 * a


@pytest.mark.parametrize("R", [30.0, 500.0, 1e4])
@pytest.mark.parametrize("depth", [1e-2, 1e-5, 1e-8])
def test_torus_nearly_tangent_rays(R, depth):
    """Rays inside the tube, parallel to the core circle's tangent at the outer equator,
    at a depth below the wall: they exit after a chord ~ sqrt(8 (R + a) depth)."""
    a = 2.0
    tun = _torus_tunnel(R, a)
    arch = tun.surfaces[0]
    phi = np.pi / 4
    radial = np.array([np.cos(phi), np.sin(phi), 0.0])
    tang = np.array([-np.sin(phi), np.cos(phi), 0.0])
    o = arch.point + (R + a - depth) * radial
    d = np.stack([tang, -tang, tang + 1e-9 * radial])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    oo = np.repeat(o[None], 3, axis=0)
    t = tun.exit_distance(arch, oo, d)
    assert np.all(np.isfinite(t))
    expect = np.sqrt((R + a) ** 2 - (R + a - depth) ** 2)
    # float64 coordinates of size R + a fix the wall to ~eps (R + a); along a ray that
    # meets it at the slope expect / (R + a) that is this much of t:
    conditioning = 8 * np.finfo(float).eps * (R + a) ** 2 / expect
    assert np.allclose(t[:2], expect, rtol=1e-9, atol=conditioning)
    f, _ = torus_distance(oo + t[:, None] * d, arch.point, R, a)
    assert np.max(np.abs(f)) < 1e-9 * a


def test_torus_ray_starting_on_the_wall_deflates_the_zero_root():
    R, a = 200.0, 2.0
    tun = _torus_tunnel(R, a)
    arch = tun.surfaces[0]
    rng = np.random.default_rng(3)
    o, d = _random_inside(rng, 8, R, a)
    o = o + arch.point
    t = tun.exit_distance(arch, o, d)
    hit = o + t[:, None] * d
    nrm = tun.normals(arch, hit)
    refl = d - 2 * np.einsum("ij,ij->i", d, nrm)[:, None] * nrm
    t2 = tun.exit_distance(arch, hit, refl, np.ones(8, bool))
    assert np.all(np.isfinite(t2)) and np.all(t2 > 1e-6)
    for k in range(8):
        ref = _mp_first_root(hit[k], refl[k], arch.point, R, a, skip_zero=True)
        assert abs(t2[k] - ref) <= 1e-8 * max(1.0, ref)


def test_cylinder_exit_and_convex_inner_wall():
    tun = build_tunnel(RectangularProfile(4, 3), [CurvedSection(50, np.pi / 3, "right")], MATS)
    inner = next(s for s in tun.surfaces if s.name.endswith("inner"))
    outer = next(s for s in tun.surfaces if s.name.endswith("outer"))
    assert not inner.air_inside and outer.air_inside
    assert inner.radius == pytest.approx(48.0) and outer.radius == pytest.approx(52.0)
    # axis point at the start, a ray heading straight to the centre of curvature
    o = np.array([[0.0, 0.0, 1.5]])
    to_centre = (inner.point - o[0]) * np.array([1, 1, 0])
    to_centre /= np.linalg.norm(to_centre)
    assert tun.exit_distance(inner, o, to_centre[None])[0] == pytest.approx(2.0)
    assert tun.exit_distance(outer, o, -to_centre[None])[0] == pytest.approx(2.0)
    # grazing ray along the axis tangent misses the convex inner wall
    assert np.isinf(tun.exit_distance(inner, o, np.array([[1.0, 0.0, 0.0]]))[0])


def test_chain_of_sections_axis_and_locate():
    tun = build_tunnel(RectangularProfile(4, 3),
                       [StraightSection(100), CurvedSection(200, np.radians(120), "left"),
                        StraightSection(50)], MATS)
    assert tun.length == pytest.approx(150 + 200 * np.radians(120))
    assert len(tun.cells) == 4            # the 120-degree bend is split in two cells
    s = np.linspace(0, tun.length, 41)
    pts, tan = tun.axis_point(s)
    loc = tun.locate(pts)
    assert np.all(loc["inside"])
    assert np.allclose(loc["s"], s, atol=1e-9)
    assert np.allclose(loc["y"], 0, atol=1e-9)
    # the end of the bend heads at 120 degrees
    _, t_end = tun.axis_point([100 + 200 * np.radians(120) + 1])
    assert np.allclose(t_end[0], [np.cos(np.radians(120)), np.sin(np.radians(120)), 0])
    # the bend's cylinder pieces share one canonical id, floor planes too
    walls = [tun.canonical[s.index] for s in tun.surfaces if s.name.endswith("outer")]
    assert len(set(walls)) == 1
    floors = {tun.canonical[s.index] for s in tun.surfaces if s.role == "floor"}
    assert len(floors) == 1
    off = pts[5] + np.array([0, 0, 3.5])
    assert not tun.locate(off[None])["inside"][0]


@pytest.mark.parametrize("profile,sections,match", [
    (RectangularProfile(-1, 3), [StraightSection(10)], "width"),
    (RectangularProfile(4, 3), [], "at least one"),
    (RectangularProfile(4, 3), [CurvedSection(1.5, 1.0, "left")], "half-width"),
    (CircularProfile(2, 4.5), [StraightSection(10)], "floor_height"),
    (RectangularProfile(4, 3), [StraightSection(float("nan"))], "length"),
    (RectangularProfile(4, 3), [CurvedSection(100, 1.0, "up")], "turn"),
    (RectangularProfile(4, 3), [StraightSection(1e9)], "absurdly"),
])
def test_bad_geometry_is_a_clear_error(profile, sections, match):
    with pytest.raises(TunnelGeometryError, match=match):
        build_tunnel(profile, sections, MATS)
