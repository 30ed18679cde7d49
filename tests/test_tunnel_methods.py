"""The tunnel method chosen from the geometry, the exact image method, and the launch's
completeness estimate (simulator/tunnel/{method,images,solver}.py)."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator.tunnel.images import (ImageTunnelSolver, _geometry_kernel, _jones_kernel,
                                             paths_per_receiver)
from raypath.simulator.tunnel.method import plan_tunnel
from raypath.simulator.tunnel.rays import TunnelInputError
from raypath.simulator.tunnel.results import reflection_jones
from raypath.simulator.tunnel.solver import TunnelSolver
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection,
                                                RectangularProfile, StraightSection,
                                                build_tunnel)
from references.tunnel_modes import (ROCK, emslie_db_per_m, fit_db_per_100m, image_coefficients,
                                     image_paths, rectangular_mode_sum)

MATS = {"walls": ROCK, "floor": ROCK, "ceiling": ROCK}


@pytest.fixture(scope="module")
def rect():
    """The issue's tunnel: 4 m x 3 m, eps_r 5, 0.01 S/m; the transmitter off the axis."""
    return build_tunnel(RectangularProfile(4.0, 3.0), [StraightSection(1100.0)], MATS)


TX = np.array([1.0, 0.1, 1.59])


def _line(x, y=-0.1, z=1.455):
    x = np.atleast_1d(np.asarray(x, float))
    return np.stack([x, np.full_like(x, y), np.full_like(x, z)], axis=1)


@pytest.mark.parametrize("k", [6, 40])
def test_auto_is_the_image_method_and_complete_at_1000_m(rect, k):
    rx = _line([1000.0, 305.0])
    plan = plan_tunnel(rect, TX, rx, 9e8, "auto", max_reflections=k)
    assert plan.method == "image" and "flat walls" in plan.reason
    p = plan.solver()(rect, TX, rx, frequency_hz=9e8)
    counts = np.bincount(p.rx, minlength=2)
    assert np.all(counts == 2 * k * k + 2 * k + 1) and paths_per_receiver(k) == counts[0]
    assert p.stats["completeness"] == 1.0
    g = p.materialise([0])
    assert len(set(g.sequences())) == counts[0]                 # all distinct
    assert np.all(np.diff(p.length_m[p.rx == 0]) >= 0)


def test_image_method_equals_the_independent_reference(rect):
    """references/tunnel_modes.py builds its images and operators by other code:
    coefficients equal to 1e-12, V and H, up to 10 reflections."""
    rx = np.array([[150.0, -0.1, 1.455], [40.0, 1.2, 0.5]])
    p = ImageTunnelSolver(10)(rect, TX, rx)
    eta = ROCK.eta(9e8)
    for r in range(2):
        ref = image_paths(TX, rx[r], 4.0, 3.0, 10)
        lengths = np.array([q["length"] for q in ref])
        mine = p.rx == r
        for pol in ("V", "H"):
            c = image_coefficients(ref, 9e8, eta, eta, pol)
            a = p.coefficients(9e8, pol)[mine]
            o_ref, o_me = np.argsort(lengths, kind="stable"), np.argsort(p.length_m[mine],
                                                                         kind="stable")
            assert np.allclose(p.length_m[mine][o_me], lengths[o_ref], rtol=0, atol=1e-9)
            h_ref = np.sum(c * np.exp(-2j * np.pi * 9e8 * lengths / SPEED_OF_LIGHT))
            h_me = np.sum(a * np.exp(-2j * np.pi * 9e8 * p.length_m[mine] / SPEED_OF_LIGHT))
            assert abs(h_me - h_ref) <= 1e-12 * abs(h_ref)
            assert np.allclose(np.sort(np.abs(a)), np.sort(np.abs(c)), rtol=1e-12, atol=0)


def test_image_geometry_is_the_launchers(rect):
    """The materialised image paths are the launcher's exact paths (same sequences,
    lengths and coefficients) where the launcher found them, and the polarimetric
    product of the launcher's physical stage on the materialised geometry equals the
    image kernel's."""
    rx = _line([40.0], y=1.2, z=0.5)
    q = TunnelSolver(max_reflections=6, rays=60_000, cone_half_angle_deg=30)(rect, TX, rx)
    img = ImageTunnelSolver(6)(rect, TX, rx)
    g = img.materialise()
    mine = dict(zip(g.sequences(), zip(g.length_m, g.coefficients(9e8, "V"))))
    assert q.num_paths >= 0.95 * g.num_paths
    for s, length, a in zip(q.sequences(), q.length_m, q.coefficients(9e8, "V")):
        assert mine[s][0] == pytest.approx(length, abs=1e-9)
        assert abs(mine[s][1] - a) <= 1e-6 * abs(a)
    m = reflection_jones(rect, 9e8, g.d_launch, g.d_arrival, g.num_interactions, g.primitives,
                         g.k_in, g.normals, g.cos_inc)
    lam = SPEED_OF_LIGHT / 9e8
    assert np.allclose(m * (lam / (4 * np.pi * g.length_m))[:, None, None], img.jones(9e8),
                       rtol=1e-10, atol=1e-16)


def test_compiled_and_python_kernels_agree(rect, monkeypatch):
    from raypath.visibility import compiled

    rx = _line([60.0, 200.0])
    p = ImageTunnelSolver(8)(rect, TX, rx)
    jit_j, jit_g = p.jones(2.4e9), p.materialise().vertices
    monkeypatch.setattr(compiled, "ENABLED", False)
    assert _jones_kernel.py_func is not None and _geometry_kernel.py_func is not None
    assert np.allclose(p.jones(2.4e9), jit_j, rtol=1e-13, atol=0)
    assert np.array_equal(p.materialise().vertices, jit_g)


def test_image_far_zone_follows_emslie_and_the_mode_sum(rect):
    """500-1000 m, order 50 (2 K^2 + 2 K + 1 = 5101 paths per receiver): slopes within 3 %
    of Emslie (measured -2.2 % V, -0.6 % H with 200 receivers; the residual is the
    next modes, the mode sum at the same positions fits 4.79 / 2.77) and the axis power
    within 1 dB of the mode sum (measured 0.83 / 0.14 dB)."""
    x = np.linspace(500.0, 1000.0, 41)
    rx = _line(x)
    p = ImageTunnelSolver(50)(rect, TX, rx)
    eta = ROCK.eta(9e8)
    for pol in ("V", "H"):
        g = 10 * np.log10(p.received_gain(9e8, pol))
        ref = 100 * emslie_db_per_m(9e8, 4.0, 3.0, eta, eta, pol)
        assert fit_db_per_100m(x, g) == pytest.approx(ref, rel=0.03), pol
        modes = 20 * np.log10(np.abs(rectangular_mode_sum(9e8, 4.0, 3.0, eta, eta, TX, rx, pol)))
        assert np.max(np.abs(g - modes)) < 1.0, pol


def test_method_choice_follows_the_geometry():
    circ = build_tunnel(CircularProfile(2.0), [StraightSection(1100.0)], {"walls": ROCK})
    zc = circ.profile.axis_height
    tx = np.array([2.0, 0.1, zc])
    near = np.array([[30.0, 0.0, zc]])
    far = np.array([[30.0, 0.0, zc], [600.0, 0.0, zc]])
    p_near = plan_tunnel(circ, tx, near, 9e8)
    assert p_near.method == "rays" and "within the transition" in p_near.reason
    assert p_near.max_reflections == 30 and p_near.rays >= 20_000
    assert p_near.cone_half_angle_deg == 20.0 and "launch cone 20 deg" in p_near.reason
    assert plan_tunnel(circ, tx, near, 9e8, cone_half_angle_deg=180).cone_half_angle_deg == 180
    assert "Omega L^2 / A" in p_near.rays_reason
    p_far = plan_tunnel(circ, tx, far, 9e8)
    assert p_far.method == "hybrid" and p_far.near_zone == "rays"
    assert p_far.transition_m == pytest.approx(16.0 / (SPEED_OF_LIGHT / 9e8))   # D^2 / lambda
    assert plan_tunnel(circ, tx, far, 9e8, transition_m=80.0).transition_m == 80.0
    with pytest.raises(TunnelInputError, match="image method does not apply"):
        plan_tunnel(circ, tx, near, 9e8, "image")
    with pytest.raises(TunnelInputError, match="ahead of the transmitter"):
        plan_tunnel(circ, np.array([100.0, 0.0, zc]), far, 9e8, "hybrid")
    with pytest.raises(TunnelInputError, match="tunnel method must be one of"):
        plan_tunnel(circ, tx, near, 9e8, "modes")
    # a rectangular tunnel with a bend: the straight stretch before it by the image
    # method, the bend's modes from its entrance
    bend = build_tunnel(RectangularProfile(4.0, 3.0),
                        [StraightSection(10.0), CurvedSection(200.0, 2.0, "left")], MATS)
    axis, _ = bend.axis_point([300.0])
    p_bend = plan_tunnel(bend, np.array([2.0, 0.1, 1.6]), axis, 2.4e9)
    assert p_bend.method == "hybrid" and p_bend.near_zone == "image"
    assert p_bend.transition_m == pytest.approx(8.0) and "bend's entrance" in p_bend.reason
    rect = build_tunnel(RectangularProfile(4.0, 3.0), [StraightSection(100.0)], MATS)
    assert plan_tunnel(rect, TX, _line([50.0]), 9e8).max_reflections == 60


def test_under_launched_run_is_flagged(rect):
    """1e4 rays over the whole sphere for receivers at 300 and 1000 m (the rule asks for
    millions): the estimate falls well below 0.99 and the run warns; the image method
    tells how incomplete the launch really is."""
    rx = _line([300.0, 1000.0])
    k = 20
    p = TunnelSolver(max_reflections=k, rays=10_000)(rect, TX, rx)
    truth = np.bincount(p.rx, minlength=2) / paths_per_receiver(k)
    est = p.stats["completeness_per_receiver"]
    assert np.all(truth < 0.9) and np.all(est < 0.99)
    assert est[1] < est[0]                                    # the farther, the less complete
    assert any("launch incomplete" in w and "Omega L^2 / A" in w for w in p.stats["warnings"])
    assert p.stats["rays_rule"] > 100 * 10_000


def test_dense_launch_is_estimated_complete(rect):
    rx = _line([60.0, 80.0])
    k = 8
    p = TunnelSolver(max_reflections=k, rays=40_000, cone_half_angle_deg=60)(rect, TX, rx)
    assert np.all(np.bincount(p.rx, minlength=2) == paths_per_receiver(k))
    assert p.stats["completeness"] == 1.0
    assert not any("incomplete" in w for w in p.stats.get("warnings", []))


def test_image_method_refuses_what_it_cannot_do(rect):
    circ = build_tunnel(CircularProfile(2.0), [StraightSection(100.0)], {"walls": ROCK})
    with pytest.raises(TunnelInputError, match="does not apply"):
        ImageTunnelSolver(5)(circ, [5.0, 0.0, 2.0], [[50.0, 0.0, 2.0]])
    with pytest.raises(TunnelInputError, match="outside the tunnel"):
        ImageTunnelSolver(5)(rect, TX, [[50.0, 3.0, 1.0]])
    with pytest.raises(TunnelInputError, match="coincides"):
        ImageTunnelSolver(5)(rect, TX, [TX])
    with pytest.raises(TunnelInputError, match="split the receivers"):
        ImageTunnelSolver(400)(rect, TX, _line(np.linspace(10, 1000, 100)))
    with pytest.raises(TunnelInputError, match="max_reflections"):
        ImageTunnelSolver(-1)
