"""Coverage maps against closed forms: one wall (LOS + one reflection), tiles, masks, SINR."""

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, get_material
from raypath.physics.multilayer import sionna_slab_coefficients
from raypath.simulator.coverage.grid import plane_grid, point_grid
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.scene.checks import inside_closed_bodies
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import box_mesh, quad_mesh
from references.scene_builders import street_scene

F = 3.5e9
LAM = SPEED_OF_LIGHT / F


def wall_scene():
    """A vertical concrete wall in the plane x = 0 (y in [-50, 50], z in [-20, 20])."""
    v, t = quad_mesh(np.array([[0, -50, -20], [0, 50, -20], [0, 50, 20], [0, -50, 20]], float))
    return build_scene("wall", [MeshObject("wall", v, t, get_material("itu_concrete"))])


def test_single_wall_map_equals_closed_form():
    scene = wall_scene()
    tx = np.array([5.0, 0.0, 1.5])
    grid = plane_grid([1.0, -20.0, 30.0, 20.0], 1.5, 1.0)   # the transmitter's height
    cmap = CoverageSolver(max_num_reflections=1)(scene, [tx], grid, F)
    p = grid.points
    d = np.linalg.norm(p - tx, axis=1)
    image = tx * [-1, 1, 1]
    d_img = np.linalg.norm(p - image, axis=1)
    theta = np.arccos(np.abs(p[:, 0] + tx[0]) / d_img)   # incidence angle on the wall
    eta = get_material("itu_concrete").eta(F)
    r_te = sionna_slab_coefficients(eta, 0.1, F, theta)[0]
    # V-polarised isotropic antennas at equal heights: the field is TE on the vertical wall
    expect = (LAM / (4 * np.pi * d)) ** 2 + np.abs(LAM / (4 * np.pi * d_img) * r_te) ** 2
    got = 10 ** (cmap.path_gain_db[0].ravel() / 10)
    near_tx = d < 1e-9
    np.testing.assert_allclose(got[~near_tx], expect[~near_tx], rtol=1e-9)
    assert np.all(cmap.num_paths[0].ravel()[~near_tx] == 2)
    assert set(cmap.path_types) == {"LOS", "R"}
    assert cmap.path_types[cmap.strongest[0].ravel()[0]] == "LOS"


def test_coherent_sum_matches_two_ray_formula():
    scene = wall_scene()
    tx = np.array([5.0, 0.0, 1.5])
    grid = point_grid([[12.0, 3.0, 1.5], [20.0, -7.0, 1.5]])
    cmap = CoverageSolver(max_num_reflections=1, coherent=True)(scene, [tx], grid, F)
    p = grid.points
    d = np.linalg.norm(p - tx, axis=1)
    d_img = np.linalg.norm(p - tx * [-1, 1, 1], axis=1)
    theta = np.arccos(np.abs(p[:, 0] + tx[0]) / d_img)
    r_te = sionna_slab_coefficients(get_material("itu_concrete").eta(F), 0.1, F, theta)[0]
    field = (LAM / (4 * np.pi * d) * np.exp(-2j * np.pi * d / LAM)
             + LAM / (4 * np.pi * d_img) * r_te * np.exp(-2j * np.pi * d_img / LAM))
    np.testing.assert_allclose(10 ** (cmap.path_gain_db[0] / 10), np.abs(field) ** 2, rtol=1e-8)


def test_tiles_give_the_same_map():
    v, t = box_mesh(np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 10.0]))
    g, gt = box_mesh(np.array([-40.0, -40.0, -1.0]), np.array([40.0, 40.0, 0.0]))
    scene = build_scene("block", [MeshObject("b", v, t, get_material("itu_brick")),
                                  MeshObject("g", g, gt, get_material("itu_concrete"))])
    grid = plane_grid([-31, -31, 31, 31], 1.5, 2.0)  # no cell centre on the block's walls
    tx = [[-20.0, -15.0, 6.0]]
    whole = CoverageSolver(max_num_reflections=2, tile_size=100_000)(scene, tx, grid, F)
    tiled = CoverageSolver(max_num_reflections=2, tile_size=97)(scene, tx, grid, F)
    np.testing.assert_array_equal(whole.path_gain_db, tiled.path_gain_db)
    np.testing.assert_array_equal(whole.num_paths, tiled.num_paths)
    np.testing.assert_array_equal(whole.strongest, tiled.strongest)
    # cells inside the block are masked, not reported as fades
    inside = (np.abs(grid.points[:, 0]) < 5) & (np.abs(grid.points[:, 1]) < 5)
    np.testing.assert_array_equal(whole.mask.ravel(), inside)
    # outside it, -inf exactly where no path arrives (the block's shadow without reflections)
    reached = whole.num_paths[0].ravel()[~inside] > 0
    np.testing.assert_array_equal(np.isfinite(whole.path_gain_db[0].ravel()[~inside]), reached)
    assert reached.mean() > 0.7


def test_inside_closed_bodies():
    v, t = box_mesh(np.zeros(3), np.ones(3))
    scene = build_scene("b", [MeshObject("b", v, t, get_material("itu_brick"))])
    pts = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [0.5, 0.5, 1.5], [0.5, 0.5, -0.5]])
    np.testing.assert_array_equal(inside_closed_bodies(scene, pts), [True, False, False, False])


def test_a_transmitter_inside_an_open_bottomed_building_is_warned_of():
    """City meshes (Sionna's etoile, munich) have buildings of walls and roofs on the
    ground, with no floor: a transmitter under such a roof is inside a building."""
    objs = [MeshObject("ground", *quad_mesh(np.array([[-30, -30, 0], [30, -30, 0], [30, 30, 0],
                                                       [-30, 30, 0]], float)),
                       get_material("itu_concrete")),
            MeshObject("house", *box_mesh(np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 8.0]),
                                          sides=("west", "east", "south", "north", "ceiling")),
                       get_material("itu_brick"))]
    scene = build_scene("house", objs)
    grid = plane_grid([-20.0, -20.0, 20.0, 20.0], 1.5, 4.0)
    inside = CoverageSolver(max_num_reflections=1)(scene, [[0.0, 0.0, 3.0]], grid, F,
                                                   transmitter_names=["roomtx"])
    assert any("roomtx" in w and "under a roof seen from inside" in w
               for w in inside.metadata["warnings"])
    for p in ([10.0, 0.0, 3.0], [0.0, 0.0, 12.0]):        # in the street, above the roof
        out = CoverageSolver(max_num_reflections=1)(scene, [p], grid, F)
        assert not any("inside" in w for w in out.metadata["warnings"])


def test_several_transmitters_best_server_and_sinr():
    # far-away plate only: pure free space between the transmitters and the points
    v, t = quad_mesh(np.array([[900, 900, 0], [901, 900, 0], [901, 901, 0], [900, 901, 0]], float))
    scene = build_scene("plate", [MeshObject("p", v, t, get_material("itu_metal"))])
    txs = np.array([[0.0, 0.0, 10.0], [100.0, 0.0, 10.0]])
    pts = np.array([[20.0, 0.0, 10.0], [70.0, 0.0, 10.0], [50.0, 0.0, 10.0]])
    cmap = CoverageSolver(max_num_reflections=0, tx_power_dbm=30.0,
                          noise_dbm=-90.0)(scene, txs, point_grid(pts), F)
    d = np.linalg.norm(pts[None] - txs[:, None], axis=2)
    gain = (LAM / (4 * np.pi * d)) ** 2
    np.testing.assert_allclose(10 ** (cmap.path_gain_db / 10), gain, rtol=1e-12)
    np.testing.assert_allclose(cmap.rx_power_dbm, 10 * np.log10(gain) + 30.0, rtol=1e-12)
    assert list(cmap.best_server) == [0, 1, 0]  # a tie goes to the first transmitter
    p = gain * 1e3  # 30 dBm = 1000 mW
    noise = 1e-9  # -90 dBm in mW
    best = p.max(axis=0)
    sinr = 10 * np.log10(best / (p.sum(axis=0) - best + noise))
    np.testing.assert_allclose(cmap.sinr_db, sinr, rtol=1e-9)
    # equal servers: 0 dB less the noise share (noise / signal = 5.4e-5 at 50 m)
    assert cmap.sinr_db[2] == pytest.approx(10 * np.log10(1 / (1 + noise / p[0, 2])), abs=1e-12)


def test_cell_average_of_sub_samples():
    scene = wall_scene()
    tx = np.array([5.0, 0.0, 1.5])
    grid = plane_grid([10.0, -2.0, 14.0, 2.0], 1.5, 2.0)
    k = 3
    avg = CoverageSolver(max_num_reflections=1, sub_samples=k)(scene, [tx], grid, F)
    pts = grid.sub_points(k).reshape(-1, 3)
    fine = CoverageSolver(max_num_reflections=1)(scene, [tx], point_grid(pts), F)
    per_cell = (10 ** (fine.path_gain_db[0] / 10)).reshape(grid.num_cells, k * k).mean(axis=1)
    np.testing.assert_allclose(10 ** (avg.path_gain_db[0].ravel() / 10), per_cell, rtol=1e-12)


def test_bad_grids():
    from raypath.simulator.errors import RaypathError
    with pytest.raises(RaypathError):
        plane_grid([0, 0, -1, 1], 1.5, 1.0)
    with pytest.raises(RaypathError):
        plane_grid([0, 0, 1, 1], 1.5, 0.0)
    with pytest.raises(RaypathError, match="limit"):
        plane_grid([0, 0, 1e5, 1e5], 1.5, 1.0)
    with pytest.raises(RaypathError):
        CoverageSolver(sub_samples=0)


def test_adaptive_cell_average_matches_dense_sub_sampling():
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 2.0)
    tx = [[-20.0, -1.0, 6.0]]
    dense = CoverageSolver(max_num_reflections=2, sub_samples=8)(scene, tx, grid, F)
    adaptive = CoverageSolver(max_num_reflections=2, sub_samples=8,
                              cell_average="adaptive")(scene, tx, grid, F)
    centre = CoverageSolver(max_num_reflections=2)(scene, tx, grid, F)
    np.testing.assert_array_equal(adaptive.mask, dense.mask)
    a, d, c = (m.path_gain_db[0][~dense.mask] for m in (adaptive, dense, centre))
    both = np.isfinite(a) & np.isfinite(d)
    assert both.mean() > 0.5 and np.array_equal(np.isfinite(a), np.isfinite(d))
    err = np.sqrt(np.mean((a[both] - d[both]) ** 2))
    both_c = both & np.isfinite(c)
    err_centre = np.sqrt(np.mean((c[both_c] - d[both_c]) ** 2))
    assert err < 0.1 and err < 0.3 * err_centre, (err, err_centre)
    assert set(adaptive.path_types) <= set(dense.path_types)
    with pytest.raises(Exception, match="coherent"):
        CoverageSolver(cell_average="adaptive", coherent=True)


def test_path_tree_is_reused_and_workers_give_the_same_map():
    from raypath.simulator.coverage import tree as coverage

    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 2.0)
    tx = [[-20.0, -1.0, 6.0], [20.0, 20.0, 8.0]]
    coverage.clear_path_trees()
    serial = CoverageSolver(max_num_reflections=2, tile_size=300)
    first = serial(scene, tx, grid, F)
    trees = dict(coverage._TREES)
    assert len(trees) == 2
    again = serial(scene, tx, grid, F)
    assert all(coverage._TREES[k] is v for k, v in trees.items())   # reused, not rebuilt
    parallel = CoverageSolver(max_num_reflections=2, tile_size=300, workers=2)(scene, tx, grid, F)
    adaptive_1 = CoverageSolver(max_num_reflections=2, sub_samples=4, cell_average="adaptive",
                                tile_size=300)(scene, tx, grid, F)
    adaptive_2 = CoverageSolver(max_num_reflections=2, sub_samples=4, cell_average="adaptive",
                                tile_size=300, workers=2)(scene, tx, grid, F)
    adaptive_whole = CoverageSolver(max_num_reflections=2, sub_samples=4, cell_average="adaptive",
                                    tile_size=100_000)(scene, tx, grid, F)   # one band of rows
    for a, b in ((first, again), (first, parallel), (adaptive_1, adaptive_2),
                 (adaptive_1, adaptive_whole)):
        np.testing.assert_array_equal(a.path_gain_db, b.path_gain_db)
        np.testing.assert_array_equal(a.num_paths, b.num_paths)
        np.testing.assert_array_equal(a.strongest, b.strongest)
        np.testing.assert_array_equal(a.sinr_db, b.sinr_db)


def test_pruning_modes_give_the_same_map():
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 3.0)
    tx = [[-20.0, -1.0, 6.0]]
    maps = [CoverageSolver(max_num_reflections=3, pruning=p)(scene, tx, grid, F)
            for p in ("none", "beam", "graph", "visible")]
    for m in maps[1:]:
        np.testing.assert_allclose(m.path_gain_db, maps[0].path_gain_db, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(m.num_paths, maps[0].num_paths)


def test_compiled_back_tracking_equals_numpy(monkeypatch):
    from raypath.visibility import compiled

    if not compiled.ENABLED:
        pytest.skip("numba not installed")
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 2.5)
    tx = [[-20.0, -1.0, 6.0]]
    # (two transmissions: a path through a closed block enters and leaves it)
    solver = CoverageSolver(max_num_reflections=2, max_num_transmissions=2, max_depth=3)
    fast = solver(scene, tx, grid, F)
    monkeypatch.setattr(compiled, "ENABLED", False)
    reference = solver(scene, tx, grid, F)
    np.testing.assert_array_equal(fast.path_gain_db, reference.path_gain_db)
    np.testing.assert_array_equal(fast.num_paths, reference.num_paths)
    assert any("T" in t for t in fast.path_types)   # transmissions were exercised


def test_face_only_root_visibility_equals_the_faces_of_the_full_one():
    """Without diffractions the tree's root needs the faces the transmitter sees, not the
    wedges (whose point-edge proofs dominate on large scenes): same faces either way."""
    from raypath.visibility.exact import VisibilityScene
    from raypath.visibility.graph import visible_from_point

    scene = street_scene()
    vs = VisibilityScene(scene)
    for p in ([-20.0, -1.0, 6.0], [3.0, 20.0, 1.5], [10.0, -10.0, 11.0]):
        full = visible_from_point(vs, p)
        faces = visible_from_point(vs, p, wedges=False)
        np.testing.assert_array_equal(faces.nodes, full.nodes[full.nodes < vs.num_faces])
        assert len(full.nodes) > len(faces.nodes)
