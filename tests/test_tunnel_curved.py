"""Curved walls: ray-tube Jacobians, caustics, and limits of the radius of curvature."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, get_material
from raypath.physics.multilayer import fresnel_coefficients
from raypath.simulator.tunnel.solver import TunnelSolver, transverse_basis, trace_sequence
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection,
                                                RectangularProfile, StraightSection, build_tunnel)

ROCK = ConstantMaterial(name="rock", relative_permittivity=5.0, conductivity_s_per_m=0.01)
MATS = {"walls": ROCK, "floor": ROCK, "ceiling": ROCK}


def test_axial_source_in_a_circular_tunnel_matches_the_closed_form():
    """Source on the axis of a circular cylinder, receiver at r off the axis: the two
    single-reflection paths lie in the receiver's meridional plane. The wall is flat
    along the meridian and focuses azimuthally onto the axis (a line caustic), so
    |det J| = L r / cos(psi) (psi: elevation of the ray above the cross-section)
    and the path that crosses the axis gets the caustic phase +pi/2."""
    a = 2.0
    tun = build_tunnel(CircularProfile(a), [StraightSection(200.0)], MATS)
    zc = tun.profile.axis_height
    tx = np.array([10.0, 0.0, zc])
    r = 0.8
    rx = np.array([[40.0, r, zc]])
    p = TunnelSolver(max_reflections=1, rays=20000, cone_half_angle_deg=90)(tun, tx, rx)
    refl = np.flatnonzero(p.num_interactions == 1)
    assert p.num_paths == 3 and refl.size == 2
    f = 9e8
    lam = SPEED_OF_LIGHT / f
    a_num = p.coefficients(f, "V")
    for i in refl:
        near = p.vertices[i, 0, 1] > 0            # reflection on the receiver's side
        rad = (a - r) if near else (a + r)     # in-plane distance wall -> receiver
        trans = a + rad                        # in-plane length of the path
        L = np.hypot(trans, 30.0)
        cos_psi = trans / L
        assert p.length_m[i] == pytest.approx(L, rel=1e-12)
        # the refinement stops at a miss of 1e-9 L, which leaves det J a few 1e-9 off
        assert abs(p.tube_det[i]) == pytest.approx(L * r / cos_psi, rel=1e-8)
        assert p.caustics[i] == (0 if near else 1)
        # rays in the horizontal plane z = zc, wall normal horizontal there: V (E along
        # z) is tangential to the wall (TE), H (E horizontal, in the plane of incidence)
        # is TM; the local angle of incidence is that of the meridional geometry
        theta = np.arccos(cos_psi)
        assert p.cos_inc[i, 0] == pytest.approx(np.cos(theta), rel=1e-8)
        c = fresnel_coefficients(ROCK.eta(f), theta)
        for pol, r_wall in (("V", complex(c.r_te)), ("H", complex(c.r_tm))):
            a_pol = p.coefficients(f, pol)[i]
            expect = lam / (4 * np.pi) * r_wall / np.sqrt(L * r / cos_psi) * (1 if near else 1j)
            assert a_pol == pytest.approx(-expect, rel=1e-9) or \
                a_pol == pytest.approx(expect, rel=1e-9), pol
    assert a_num[refl] == pytest.approx(p.coefficients(f, "V")[refl])


@pytest.mark.parametrize("profile,section", [
    (CircularProfile(2.0), CurvedSection(60.0, np.pi / 2, "left")),          # torus
    (RectangularProfile(4.0, 3.0), CurvedSection(40.0, np.pi / 2, "right")),  # cylinders
])
def test_ray_tube_jacobian_matches_finite_differences(profile, section):
    tun = build_tunnel(profile, [StraightSection(20.0), section], MATS)
    s_rx = 20.0 + 0.6 * section.radius * section.angle_rad
    (ax_tx, ax_rx), _ = tun.axis_point([5.0, s_rx])
    tx = ax_tx + np.array([0.0, 0.2, 0.1])
    rx = (ax_rx + np.array([0.0, 0.0, -0.2]))[None, :]
    p = TunnelSolver(max_reflections=4, rays=20000, cone_half_angle_deg=60)(tun, tx, rx)
    curved = [i for i in range(p.num_paths)
              if any(tun.surfaces[s].kind != "plane" for s in p.primitives[i, :p.num_interactions[i]])]
    assert len(curved) >= 5
    rel_focus = []
    for i in curved[:12]:
        d0 = p.d_launch[i:i + 1]
        seq = p.primitives[i:i + 1]
        od = p.num_interactions[i:i + 1]
        base = trace_sequence(tun, tx, d0, seq, od, rx)
        assert base["ok"][0] and np.linalg.norm(base["err"][0]) < 1e-6
        e1, e2 = transverse_basis(d0)
        h = 1e-6
        fd = []
        for e in (e1, e2):
            plus = trace_sequence(tun, tx, (d0 + h * e), seq, od, rx)
            minus = trace_sequence(tun, tx, (d0 - h * e), seq, od, rx)
            g = (plus["err"][0] - minus["err"][0]) / (2 * h)
            dl = base["d_last"][0]
            fd.append(g - dl * (dl @ g))
        fd = np.stack(fd, axis=1)
        J = base["J"][0]
        assert np.max(np.abs(fd - J)) < 1e-5 * np.max(np.abs(J))
        rel_focus.append(abs(p.tube_det[i]) / p.length_m[i] ** 2)
    # the curved walls do focus or spread: the tube differs from free space
    assert np.max(np.abs(np.log(rel_focus))) > 0.05


def test_huge_radius_tends_to_the_straight_tunnel():
    """R = 1e5 m over 100 m (sagitta 1.25 cm): same path count as the straight tunnel and
    the same power per reflection order within 0.1 dB."""
    tx = np.array([5.0, 0.3, 1.7])
    straight = build_tunnel(RectangularProfile(4, 3), [StraightSection(110.0)], MATS)
    bent = build_tunnel(RectangularProfile(4, 3), [CurvedSection(1e5, 110.0 / 1e5, "left")],
                        MATS)
    out = []
    for tun in (straight, bent):
        (ax,), _ = tun.axis_point([80.0])
        rx = (ax + np.array([0.0, 0.0, -0.3]))[None, :]
        p = TunnelSolver(max_reflections=5, rays=20000, cone_half_angle_deg=45)(tun, tx, rx)
        a = p.coefficients(9e8, "H")
        out.append((p.num_paths, np.bincount(p.num_interactions, weights=np.abs(a) ** 2)))
    assert out[0][0] == out[1][0] == 2 * 25 + 10 + 1
    assert np.max(np.abs(10 * np.log10(out[0][1] / out[1][1]))) < 0.1


def test_tiny_radius_and_grazing_whispering_gallery_are_finite():
    """R = 2.05 m for a 4 m wide tunnel (inner wall radius 5 cm): strongly focusing and
    defocusing walls, rays grazing the convex inner wall."""
    tun = build_tunnel(RectangularProfile(4, 3), [StraightSection(10.0),
                       CurvedSection(2.05, np.pi, "left"), StraightSection(10.0)], MATS)
    (a0, a1), _ = tun.axis_point([3.0, 10.0 + 2.05 * np.pi + 4.0])
    p = TunnelSolver(max_reflections=8, rays=30000)(tun, a0, (a1 + [0, 0, 0.2])[None, :])
    assert p.num_paths > 5
    a = p.coefficients(2.4e9, "V")
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(p.tube_det))
    assert np.all(p.num_interactions >= 1)               # the bend hides the line of sight
    gain = p.received_gain(2.4e9, "V")
    assert np.isfinite(gain[0]) and gain[0] > 0


def test_caustic_receiver_gives_finite_flagged_paths():
    """Receiver exactly on the axis focus of an axial source (a continuum of paths in
    exact GO): the solver returns finite coefficients and flags caustic paths."""
    tun = build_tunnel(CircularProfile(2.0), [StraightSection(100.0)], MATS)
    zc = tun.profile.axis_height
    tx = np.array([10.0, 0.0, zc])
    rx = np.array([[30.0, 1e-2, zc]])         # 1 cm off the caustic line
    p = TunnelSolver(max_reflections=1, rays=20000, cone_half_angle_deg=90)(tun, tx, rx)
    a = p.coefficients(9e8, "V")
    assert np.all(np.isfinite(a))
    flagged = p.caustic_flags(9e8)
    assert flagged.sum() == 2                  # both single reflections
    lam = SPEED_OF_LIGHT / 9e8
    # regularised: never above the diffraction-limited cap lambda/(4 pi sqrt(lambda L))
    assert np.all(np.abs(a[flagged]) <= lam / (4 * np.pi * np.sqrt(lam * p.length_m[flagged]))
                  * (1 + 1e-12))


@pytest.mark.parametrize("offset_m", [1e-3, 1e-4, 1e-6])
def test_receiver_next_to_a_line_caustic_converges_quickly(offset_m):
    """Receiver 1 mm to 1 um off the axis focus of an axial source: LM steps in polar
    angle and azimuth about the tunnel axis follow the ring of near-solutions, so both
    single-reflection paths converge in a few iterations (tangent-plane steps needed
    over 100 at 1 mm and lost both paths); the two rays, of equal length to 1e-7 m,
    are not merged."""
    tun = build_tunnel(CircularProfile(2.0), [StraightSection(100.0)], MATS)
    zc = tun.profile.axis_height
    tx = np.array([10.0, 0.0, zc])
    rx = np.array([[30.0, offset_m, zc]])
    p = TunnelSolver(max_reflections=1, rays=20000, cone_half_angle_deg=90)(tun, tx, rx)
    assert p.num_paths == 3 and np.sum(p.num_interactions == 1) == 2
    assert p.stats["lm_iterations"] <= 30
    assert p.stats["not_converged_close"] == 0 and "warnings" not in p.stats
    refl = np.flatnonzero(p.num_interactions == 1)
    assert np.sign(p.vertices[refl[0], 0, 1]) != np.sign(p.vertices[refl[1], 0, 1])


def test_iteration_bound_is_reported():
    """A bound too small to converge drops the candidates and says so."""
    tun = build_tunnel(CircularProfile(2.0), [StraightSection(100.0)], MATS)
    zc = tun.profile.axis_height
    p = TunnelSolver(max_reflections=1, rays=20000, cone_half_angle_deg=90, max_iterations=2)(
        tun, np.array([10.0, 0.0, zc]), np.array([[30.0, 1e-3, zc]]))
    assert p.stats["lm_iterations"] == 2
    assert p.stats["not_converged_close"] >= 1
    assert "raise max_iterations" in p.stats["warnings"][0]


def test_concrete_material_at_grazing_high_order_is_finite():
    tun = build_tunnel(RectangularProfile(4, 3), [StraightSection(1000.0)],
                       {r: get_material("itu_concrete") for r in ("walls", "floor", "ceiling")})
    tx = np.array([2.0, 0.0, 1.5])
    rx = np.array([[999.0, 0.0, 1.5]])        # on the axis at the far end
    p = TunnelSolver(max_reflections=30, rays=60000, cone_half_angle_deg=8)(tun, tx, rx)
    assert p.num_interactions.max() == 30
    a = p.coefficients(2.4e9, "V")
    assert np.all(np.isfinite(a))
    assert np.max(p.cos_inc[p.num_interactions == 30][:, :30]) < 0.13   # grazing, about 7 degrees


def test_facetted_mode_flat_facets_reduce_to_planar_tunnels():
    """Facetted comparison mode: four flat facets of a circle of radius 2 m form a
    square tunnel rotated by 45 degrees (side 2 sqrt 2): the image-method path count
    2K^2 + 2K + 1; a facetted straight rectangular tunnel is the analytic one."""
    from raypath.visibility.tunnel_geometry import facet_tunnel

    circ = build_tunnel(CircularProfile(2.0), [StraightSection(120.0)], {"walls": ROCK})
    sq = facet_tunnel(circ, facets=4, interpolate_normals=False)
    zc = circ.profile.axis_height
    tx = np.array([5.0, 0.2, zc + 0.1])
    rx = np.array([[45.0, -0.3, zc - 0.2]])
    p = TunnelSolver(max_reflections=3, rays=20000, cone_half_angle_deg=60)(sq, tx, rx)
    assert p.num_paths == 2 * 9 + 6 + 1
    rect = build_tunnel(RectangularProfile(4, 3), [StraightSection(120.0)], MATS)
    tx = np.array([5.0, 0.3, 1.7])
    rx = np.array([[45.0, -0.5, 1.2]])
    ref = TunnelSolver(max_reflections=4, rays=20000, cone_half_angle_deg=60)(rect, tx, rx)
    fac = TunnelSolver(max_reflections=4, rays=20000, cone_half_angle_deg=60)(
        facet_tunnel(rect), tx, rx)
    assert fac.num_paths == ref.num_paths == 41
    assert np.allclose(fac.length_m, ref.length_m, atol=1e-9)
    assert np.allclose(fac.coefficients(9e8, "V"), ref.coefficients(9e8, "V"), rtol=1e-9)


def test_facetted_mode_interpolated_normals_on_a_torus_are_finite():
    from raypath.visibility.tunnel_geometry import facet_tunnel

    tun = build_tunnel(CircularProfile(2.0, 0.5), [StraightSection(10.0),
                       CurvedSection(100.0, np.pi / 8, "left")], {"walls": ROCK, "floor": ROCK})
    fac = facet_tunnel(tun, facets=12, max_angle_deg=5.0)
    (a0, a1), _ = fac.axis_point([5.0, 40.0])
    p = TunnelSolver(max_reflections=3, rays=10000, cone_half_angle_deg=60)(fac, a0, a1[None])
    assert p.num_paths > 3
    assert np.all(np.isfinite(p.coefficients(9e8, "V")))


def test_reciprocity_in_a_circular_tunnel():
    """Swapping transmitter and receiver gives the same multi-bounce paths on the
    cylinder: lengths, tube determinants, caustic counts and coefficients (an
    independent check of the curved-wall amplitudes and caustic phases)."""
    tun = build_tunnel(CircularProfile(2.0), [StraightSection(200.0)], {"walls": ROCK})
    zc = tun.profile.axis_height
    a_pos = np.array([10.0, 0.15, zc + 0.1])
    b_pos = np.array([60.0, -0.1, zc - 0.05])
    solver = TunnelSolver(max_reflections=6, rays=60000, cone_half_angle_deg=80)
    p = solver(tun, a_pos, b_pos[None])
    q = solver(tun, b_pos, a_pos[None])
    assert p.num_paths == q.num_paths == 13
    assert np.allclose(p.length_m, q.length_m, rtol=1e-12)
    assert np.allclose(p.tube_det, q.tube_det, rtol=1e-6)
    assert np.array_equal(p.caustics, q.caustics)
    assert np.max(p.caustics) >= 5                    # multi-caustic paths are exercised
    for pol in ("V", "H"):
        assert np.allclose(p.coefficients(9e8, pol), q.coefficients(9e8, pol), rtol=1e-5)
