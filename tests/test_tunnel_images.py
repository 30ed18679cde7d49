"""Tunnel launcher + refinement against an independent image method (straight rectangular)."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, get_material
from raypath.simulator.tunnel.solver import TunnelInputError, TunnelSolver, hammersley_directions
from raypath.visibility.tunnel_geometry import RectangularProfile, StraightSection, build_tunnel
from references.tunnel_modes import image_coefficients, image_paths

CONCRETE = get_material("itu_concrete")
MATS = {"walls": CONCRETE, "floor": CONCRETE, "ceiling": CONCRETE}
W, H = 4.0, 3.0


@pytest.fixture(scope="module")
def tunnel():
    return build_tunnel(RectangularProfile(W, H), [StraightSection(200.0)], MATS)


def _db(x):
    return 20 * np.log10(np.abs(x))


@pytest.mark.parametrize("k_max,rx,rays", [(1, (60.0, -0.5, 1.2), 8000),
                                           (4, (60.0, -0.5, 1.2), 8000),
                                           (10, (60.0, -0.5, 1.2), 8000),
                                           (10, (130.0, 1.7, 0.25), 32000)])
def test_exact_image_set_and_powers(tunnel, k_max, rx, rays):
    """2K^2 + 2K + 1 paths, no duplicate, none missing; the launch density must give
    about one ray per image cell at the receiver's distance (see validation/)."""
    tx = np.array([10.0, 0.3, 1.7])
    rx = np.array([rx])
    paths = TunnelSolver(max_reflections=k_max, rays=rays, cone_half_angle_deg=60)(tunnel, tx, rx)
    ref = image_paths(tx, rx[0], W, H, k_max)
    assert len(ref) == 2 * k_max**2 + 2 * k_max + 1
    # exactly the image set: same count, no duplicate, every length matched
    assert paths.num_paths == len(ref)
    seqs = paths.sequences()
    assert len(set(seqs)) == len(seqs)
    ref_len = np.sort([r["length"] for r in ref])
    assert np.max(np.abs(paths.length_m - ref_len)) < 1e-8
    assert np.allclose(paths.delay_s, paths.length_m / SPEED_OF_LIGHT)
    order = np.argsort([r["length"] for r in ref])
    counts = np.array([abs(r["m"]) + abs(r["n"]) for r in ref])[order]
    assert np.array_equal(paths.num_interactions, counts)
    for f in (9e8, 2.4e9):
        eta = CONCRETE.eta(f)
        for pol in ("V", "H"):
            a_ref = image_coefficients(ref, f, eta, eta, pol)[order]
            a = paths.coefficients(f, pol)
            assert np.max(np.abs(_db(a) - _db(a_ref))) < 0.1
            # and the complex coefficients (phase included) agree to rounding
            assert np.max(np.abs(a - a_ref)) < 1e-6 * np.max(np.abs(a_ref))


def test_line_of_sight_is_friis(tunnel):
    tx = np.array([20.0, 0.0, 1.5])
    rx = np.array([[80.0, 0.5, 1.0]])
    p = TunnelSolver(max_reflections=0, rays=500)(tunnel, tx, rx)
    d = np.linalg.norm(rx[0] - tx)
    assert p.num_paths == 1 and p.length_m[0] == pytest.approx(d, rel=1e-12)
    lam = SPEED_OF_LIGHT / 1e9
    for pol in ("V", "H"):
        a = p.coefficients(1e9, pol)[0]
        assert a == pytest.approx(lam / (4 * np.pi * d), rel=1e-12)


def test_receiver_close_to_a_wall_and_far_end(tunnel):
    """Receiver 1 mm from a side wall (its image is 2 mm away: two nearly equal paths
    that must both be found, not merged), and the far end of the tunnel."""
    tx = np.array([5.0, 0.0, 1.5])
    rx = np.array([[40.0, W / 2 - 1e-3, 1.4], [199.0, 0.2, 1.6]])
    p = TunnelSolver(max_reflections=3, rays=8000, cone_half_angle_deg=30)(tunnel, tx, rx)
    for i in range(2):
        ref = image_paths(tx, rx[i], W, H, 3)
        got = np.sort(p.length_m[p.rx == i])
        assert got.size == len(ref) == 25
        assert np.allclose(got, np.sort([r["length"] for r in ref]), atol=1e-8)


def test_no_duplicates_with_dense_launch(tunnel):
    """Many rays per path (a small tunnel section, many rays): duplicates are merged."""
    tx = np.array([10.0, 0.3, 1.7])
    rx = np.array([[30.0, -0.5, 1.2]])
    p = TunnelSolver(max_reflections=4, rays=40000, cone_half_angle_deg=90)(tunnel, tx, rx)
    assert p.stats["merged_duplicates"] + p.stats["same_direction"] > 0
    assert p.num_paths == 2 * 16 + 8 + 1


def test_hammersley_cone_and_sphere():
    d, omega = hammersley_directions(2000, (0, 1, 0), np.radians(30))
    assert np.allclose(np.linalg.norm(d, axis=1), 1)
    assert np.min(d[:, 1]) >= np.cos(np.radians(30)) - 1e-12
    assert omega == pytest.approx(2 * np.pi * (1 - np.cos(np.radians(30))))
    full, om = hammersley_directions(4096)
    assert om == pytest.approx(4 * np.pi)
    assert np.linalg.norm(full.mean(axis=0)) < 1e-3       # uniform over the sphere


def test_bad_positions_and_parameters(tunnel):
    with pytest.raises(TunnelInputError, match="outside the tunnel"):
        TunnelSolver(rays=100)(tunnel, [10, 0, 3.5], [[20, 0, 1]])
    with pytest.raises(TunnelInputError, match="receiver 1"):
        TunnelSolver(rays=100)(tunnel, [10, 0, 1], [[20, 0, 1], [20, 5, 1]])
    with pytest.raises(TunnelInputError, match="finite"):
        TunnelSolver(rays=100)(tunnel, [10, np.nan, 1], [[20, 0, 1]])
    with pytest.raises(TunnelInputError, match="max_reflections"):
        TunnelSolver(max_reflections=-1)
    p = TunnelSolver(max_reflections=1, rays=500)(tunnel, [10, 0, 1], [[20, 0, 1]])
    with pytest.raises(TunnelInputError, match="polarization"):
        p.coefficients(1e9, "X")
    with pytest.raises(TunnelInputError, match="frequency"):
        p.coefficients(-1.0)


def test_power_threshold_stops_weak_rays(tunnel):
    """min_power_db drops rays whose reflection loss exceeds it: the strong (grazing)
    paths stay, steep high-order ones go, and the kept paths are a subset of the
    full set with identical coefficients."""
    tx = np.array([10.0, 0.3, 1.7])
    rx = np.array([[60.0, -0.5, 1.2]])
    full = TunnelSolver(max_reflections=10, rays=20000, cone_half_angle_deg=60)(tunnel, tx, rx)
    assert full.stats["completeness"] == 1.0
    cut = TunnelSolver(max_reflections=10, rays=20000, cone_half_angle_deg=60,
                       min_power_db=-20.0)(tunnel, tx, rx, frequency_hz=9e8)
    assert cut.stats["launch_power_cut"] > 0
    assert 0 < cut.num_paths < full.num_paths
    idx = np.searchsorted(full.length_m, cut.length_m)
    assert np.allclose(full.length_m[idx], cut.length_m, atol=1e-9)
    a_full, a_cut = full.coefficients(9e8, "V"), cut.coefficients(9e8, "V")
    assert np.allclose(a_full[idx], a_cut, rtol=1e-9)
    with pytest.raises(TunnelInputError, match="frequency_hz"):
        TunnelSolver(rays=100, min_power_db=-20.0)(tunnel, tx, rx)


def test_agrees_with_the_deterministic_path_solver():
    """The repository's image-method PathSolver on a mesh of the same tunnel (four quads,
    exact multilayer walls 20 m thick, i.e. half-spaces to exp(-220)): the same 25 paths
    per receiver up to 3 reflections, lengths to 1e-12 m and V-V coefficients to 1e-6."""
    from raypath.simulator.paths.solver import PathSolver, evaluate
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import quad_mesh

    mat = get_material("itu_concrete").with_thickness(20.0)
    quads = [[[0, -2, 0], [300, -2, 0], [300, 2, 0], [0, 2, 0]],
             [[0, -2, 3], [0, 2, 3], [300, 2, 3], [300, -2, 3]],
             [[0, 2, 0], [300, 2, 0], [300, 2, 3], [0, 2, 3]],
             [[0, -2, 0], [0, -2, 3], [300, -2, 3], [300, -2, 0]]]
    objs = []
    for i, q in enumerate(quads):
        v, t = quad_mesh(np.array(q, float))
        objs.append(MeshObject(name=f"wall{i}", vertices=v, triangles=t, material=mat))
    scene = build_scene("tunnel", objs)
    tun = build_tunnel(RectangularProfile(W, H), [StraightSection(300.0)],
                       {"walls": mat, "floor": mat, "ceiling": mat})
    tx = np.array([10.0, 0.3, 1.7])
    rx = np.array([[60.0, -0.5, 1.2], [120.0, 0.9, 2.1]])
    f = 2.4e9
    solver = PathSolver(max_num_reflections=3, surface_model="multilayer")
    ref = evaluate(scene, solver.trace(scene, tx, rx), f, surface_model="multilayer")
    got = TunnelSolver(max_reflections=3, rays=20000, cone_half_angle_deg=40)(tun, tx, rx)
    a = got.coefficients(f, "V")
    for i in range(2):
        mine = got.rx == i
        theirs = np.flatnonzero(ref.rx == i)
        theirs = theirs[np.argsort(ref.length_m[theirs])]
        assert mine.sum() == theirs.size == 25
        assert np.allclose(got.length_m[mine], ref.length_m[theirs], atol=1e-9)
        assert np.max(np.abs(a[mine] - ref.a[theirs])) < 1e-6 * np.max(np.abs(a[mine]))


def test_layer_stack_walls_tend_to_the_half_space():
    """A wall given as a layer stack is applied as an exact multilayer with vacuum behind;
    a 20 m concrete layer reflects like the concrete half-space, a 5 cm one does not."""
    from raypath.physics.materials import LayerStack

    concrete = get_material("itu_concrete")
    thick = LayerStack(name="lining", layers=((concrete, 20.0),))
    thin = LayerStack(name="thin", layers=((concrete, 0.05),))
    tx = np.array([10.0, 0.3, 1.7])
    rx = np.array([[40.0, -0.5, 1.2]])
    out = {}
    for name, mat in (("half", concrete), ("thick", thick), ("thin", thin)):
        tun = build_tunnel(RectangularProfile(W, H), [StraightSection(100.0)],
                           {"walls": mat, "floor": mat, "ceiling": mat})
        p = TunnelSolver(max_reflections=2, rays=8000, cone_half_angle_deg=60)(tun, tx, rx)
        out[name] = p.coefficients(2.4e9, "V")
    assert np.allclose(out["thick"], out["half"], rtol=1e-9)
    assert not np.allclose(out["thin"], out["half"], rtol=1e-2)
