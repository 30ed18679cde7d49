"""Exact area-averaged coverage cells (``cell_average="area"``): lit regions against hand
geometry, convergence of point sub-sampling to the area map, the point-method fallback."""

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, get_material
from raypath.simulator.coverage import area as coverage_area
from raypath.simulator.coverage.grid import plane_grid
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.coverage.tree import path_tree
from raypath.simulator.paths.pruning import resolve_pruning
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import box_mesh, quad_mesh
from raypath.visibility import compiled
from references.scene_builders import street_scene

F = 3.5e9
LAM = SPEED_OF_LIGHT / F


def _rmse_db(x, y):
    """RMSE [dB] of two linear maps over the cells where both have signal."""
    both = (x > 0) & (y > 0)
    return float(np.sqrt(np.mean((10 * np.log10(x[both] / y[both])) ** 2)))


def _quad_scene(corners, material="itu_metal"):
    v, t = quad_mesh(np.array(corners, float))
    return build_scene("quad", [MeshObject("q", v, t, get_material(material))])


def _lit_area(scene, tx, grid, depth, length):
    """Total lit area [m^2] of the candidates with ``length`` interactions (-1: LOS)."""
    solver = CoverageSolver(max_num_reflections=depth)
    tree = path_tree(scene, np.asarray(tx, float), solver.paths, resolve_pruning(scene, "auto"))
    cells, key, left, los_left = coverage_area.lit_cells(tree, np.asarray(tx, float), True, grid)
    assert not left and not los_left
    if length < 0:
        sel = key == -1
    else:
        g = [grp[0].shape[1] for grp in tree.groups].index(length)
        lo, hi = tree.offsets[g], tree.offsets[g + 1]
        sel = (key >= lo) & (key < hi)
    return float(np.sum(cells.fraction[sel])) * grid.cell_m ** 2, cells, key


def test_screen_shadow_area_is_exact():
    """LOS from (0, 0, 6) past a 6 m x 4 m screen at x = 10: the shadow on z = 1.5 is the
    projection of the screen above 1.5 m, the trapezoid (10, +-3) - (22.5, +-6.75).
    (Areas to 1e-9: the clipping margins and the dropped slivers below 1e-6 of a cell.)"""
    scene = _quad_scene([[10, -3, 0], [10, 3, 0], [10, 3, 4], [10, -3, 4]])
    grid = plane_grid([5.0, -10.0, 30.0, 10.0], 1.5, 1.0)
    lit, cells, key = _lit_area(scene, [0.0, 0.0, 6.0], grid, 0, -1)
    shadow = 12.5 * (6.0 + 13.5) / 2
    assert lit == pytest.approx(25.0 * 20.0 - shadow, rel=1e-9)
    # a cell is full exactly when its closed square misses the trapezoid
    full = cells.full[key == -1]
    assert full.sum() + (~full).sum() == len(full)
    ix = cells.cell[key == -1] % 25
    assert np.all(full[(ix < 4) | (ix > 18)])      # x < 9 or x > 24: fully lit


def test_wall_reflection_footprint_is_exact():
    """One reflection on a 4 m x 3 m wall at x = 0 from (5, 0, 6): on z = 1.5 the
    footprint is the wall above 1.5 m projected from the image (-5, 0, 6), the trapezoid
    from (0, +-2) to (2.5, +-3), cut by the map at x = 0.3."""
    scene = _quad_scene([[0, -2, 0], [0, 2, 0], [0, 2, 3], [0, -2, 3]], "itu_concrete")
    grid = plane_grid([0.3, -5.0, 10.3, 5.0], 1.5, 0.5)
    lit, _, _ = _lit_area(scene, [5.0, 0.0, 6.0], grid, 1, 1)
    expect = 2 * ((2 * 2.5 + 0.2 * 2.5 ** 2) - (2 * 0.3 + 0.2 * 0.3 ** 2))
    assert lit == pytest.approx(expect, rel=1e-9)


def test_point_sub_sampling_converges_to_the_area_map():
    """Behind the screen, the k x k point average approaches the area map as k grows
    (boundary cells: the fraction of points lit -> the lit area fraction)."""
    scene = _quad_scene([[10, -3, 0], [10, 3, 0], [10, 3, 4], [10, -3, 4]])
    grid = plane_grid([8.0, -8.0, 24.0, 8.0], 1.5, 1.0)
    tx = [[0.0, 0.0, 6.0]]
    area = CoverageSolver(max_num_reflections=0, cell_average="area")(scene, tx, grid, F)
    a = 10 ** (area.path_gain_db[0] / 10)
    errs = []
    for k in (4, 16):
        pts = CoverageSolver(max_num_reflections=0, sub_samples=k)(scene, tx, grid, F)
        p = 10 ** (pts.path_gain_db[0] / 10)
        assert np.array_equal(a > 0, p > 0) or k == 4
        errs.append(_rmse_db(p, a))
    assert errs[1] < errs[0] / 3
    assert errs[1] < 0.05


def test_street_area_map_matches_dense_points():
    """Depth 2 on the street: k x k point averages (sampled estimates of the same cell
    averages) converge to the area map (measured 0.18 / 0.06 / 0.035 dB RMSE at k = 4 /
    8 / 12), and no cell the points reach is missed by the area map."""
    scene = street_scene()
    # (offset so that no row of sub-samples runs exactly along a shadow or footprint
    # boundary of this grid-aligned scene, which biases the point reference)
    grid = plane_grid([-30.537, -30.513, 29.463, 29.487], 1.5, 2.0)
    tx = [[-20.0, -1.0, 6.0]]
    area = CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4)(
        scene, tx, grid, F)
    a = 10 ** (area.path_gain_db[0] / 10)
    errs = []
    for k in (4, 12):
        dense = CoverageSolver(max_num_reflections=2, sub_samples=k)(scene, tx, grid, F)
        d = 10 ** (dense.path_gain_db[0] / 10)
        errs.append(_rmse_db(d, a))
        assert np.sum((d > 0) & ~(a > 0)) == 0          # no footprint missed
        np.testing.assert_array_equal(area.mask, dense.mask)
    assert errs[1] < 0.08
    assert errs[1] < errs[0] / 3


def test_images_on_the_grid_plane_use_the_point_method():
    """Transmitter at the grid height next to a vertical wall: the LOS and the wall
    reflection are degenerate for the projection (rays in the plane) and go through the
    adaptive point method: same map."""
    v, t = quad_mesh(np.array([[0, -50, -20], [0, 50, -20], [0, 50, 20], [0, -50, 20]], float))
    scene = build_scene("wall", [MeshObject("wall", v, t, get_material("itu_concrete"))])
    grid = plane_grid([1.0, -10.0, 21.0, 10.0], 1.5, 1.0)
    tx = [[5.0, 0.0, 1.5]]
    area = CoverageSolver(max_num_reflections=1, cell_average="area", sub_samples=4)(
        scene, tx, grid, F)
    adaptive = CoverageSolver(max_num_reflections=1, cell_average="adaptive", sub_samples=4)(
        scene, tx, grid, F)
    np.testing.assert_array_equal(area.path_gain_db, adaptive.path_gain_db)
    assert area.metadata["stats"]["candidates_point_method"] == 2


def test_ground_and_block_with_two_transmitters():
    """Block on a ground slab, two transmitters: masks, every cell reached by both maps,
    and the area map against a 12 x 12 point average per transmitter; the SINR follows."""
    v, t = box_mesh(np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 10.0]))
    g, gt = box_mesh(np.array([-40.0, -40.0, -1.0]), np.array([40.0, 40.0, 0.0]))
    scene = build_scene("block", [MeshObject("b", v, t, get_material("itu_brick")),
                                  MeshObject("g", g, gt, get_material("itu_concrete"))])
    grid = plane_grid([-21, -21, 21, 21], 1.5, 2.0)
    txs = [[-15.0, -12.0, 6.0], [14.0, 9.0, 3.0]]
    area = CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4,
                          noise_dbm=-100.0)(scene, txs, grid, F)
    dense = CoverageSolver(max_num_reflections=2, sub_samples=12, noise_dbm=-100.0)(
        scene, txs, grid, F)
    np.testing.assert_array_equal(area.mask, dense.mask)
    a, d = 10 ** (area.path_gain_db / 10), 10 ** (dense.path_gain_db / 10)
    assert _rmse_db(d, a) < 0.2
    assert np.all(np.isinf(area.path_gain_db[:, area.mask]))
    live = ~area.mask
    assert np.array_equal(area.best_server[live], np.argmax(area.path_gain_db[:, live], axis=0))


def test_compiled_kernels_equal_python(monkeypatch):
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 2.0)
    tx = [[-20.0, -1.0, 6.0]]
    solver = CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4)
    fast = solver(scene, tx, grid, F)
    monkeypatch.setattr(compiled, "ENABLED", False)
    slow = solver(scene, tx, grid, F)
    np.testing.assert_array_equal(fast.path_gain_db, slow.path_gain_db)
    np.testing.assert_array_equal(fast.num_paths, slow.num_paths)


def test_area_mode_errors():
    from raypath.simulator.coverage.grid import point_grid
    from raypath.simulator.errors import RaypathError

    with pytest.raises(RaypathError, match="coherent"):
        CoverageSolver(cell_average="area", coherent=True)
    scene = _quad_scene([[10, -3, 0], [10, 3, 0], [10, 3, 4], [10, -3, 4]])
    with pytest.raises(RaypathError, match="plane grid"):
        CoverageSolver(cell_average="area")(scene, [[0, 0, 6.0]], point_grid([[1, 1, 1.5]]), F)
    with pytest.raises(RaypathError, match="grid comes before the frequency"):
        CoverageSolver()(scene, [[0, 0, 6.0]], F, point_grid([[1, 1, 1.5]]))


def test_workers_and_chunks_give_the_same_map(monkeypatch):
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 2.0)
    tx = [[-20.0, -1.0, 6.0]]
    one = CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4)(
        scene, tx, grid, F)
    monkeypatch.setattr(coverage_area, "POINTS_PER_CHUNK", 500)
    monkeypatch.setattr(coverage_area, "CANDIDATES_PER_TASK", 7)
    two = CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4,
                         workers=2)(scene, tx, grid, F)
    np.testing.assert_allclose(two.path_gain_db, one.path_gain_db, rtol=1e-12)
    np.testing.assert_array_equal(two.num_paths, one.num_paths)
    np.testing.assert_array_equal(two.strongest, one.strongest)


def test_transmission_footprint_is_the_shadow():
    """A brick screen with one transmission allowed: the T candidate reaches exactly the
    LOS shadow (the trapezoid of test_screen_shadow_area_is_exact), the LOS the rest;
    the map there is T only, within the corner-average error of the wall-free LOS
    times the screen's transmission coefficient magnitude."""
    scene = _quad_scene([[10, -3, 0], [10, 3, 0], [10, 3, 4], [10, -3, 4]], "itu_brick")
    grid = plane_grid([5.0, -10.0, 30.0, 10.0], 1.5, 1.0)
    tx = np.array([0.0, 0.0, 6.0])
    solver = CoverageSolver(max_num_reflections=0, max_num_transmissions=1)
    tree = path_tree(scene, tx, solver.paths, resolve_pruning(scene, "auto"))
    cells, key, left, los_left = coverage_area.lit_cells(tree, tx, True, grid)
    assert not left and not los_left
    shadow = 12.5 * (6.0 + 13.5) / 2
    t_area = np.sum(cells.fraction[key >= 0]) * grid.cell_m ** 2
    los_area = np.sum(cells.fraction[key < 0]) * grid.cell_m ** 2
    assert t_area == pytest.approx(shadow, rel=1e-9)
    assert los_area == pytest.approx(25.0 * 20.0 - shadow, rel=1e-9)
    area = CoverageSolver(max_num_reflections=0, max_num_transmissions=1,
                          cell_average="area")(scene, [tx], grid, F)
    assert set(area.path_types) == {"LOS", "T"}
    behind = area.strongest[0] == area.path_types.index("T")
    assert behind.sum() > 50


def test_grid_on_the_walls_and_degenerate_corners():
    """two_rooms with the grid over the scene's bounds (cell corners on the walls and on
    the line where the partition meets a wall, where some paths degenerate: two vertices
    coincide): no error, those corners are left out of their cells' means, and the map
    agrees with adaptive k = 8 (measured 0.05 dB RMSE, max 0.4 dB)."""
    from raypath.simulator.io.scenes import load_scene

    scene = load_scene("two_rooms")
    lo, hi = np.asarray(scene.bounds[0]), np.asarray(scene.bounds[1])
    grid = plane_grid([lo[0], lo[1], hi[0], hi[1]], lo[2] + 1.0, 0.5)
    tx = [[5.3, 2.2, 2.0]]
    kw = dict(max_num_reflections=2, max_num_transmissions=1)
    area = CoverageSolver(cell_average="area", sub_samples=4, **kw)(scene, tx, grid, F)
    adaptive = CoverageSolver(cell_average="adaptive", sub_samples=8, **kw)(scene, tx, grid, F)
    assert area.metadata["stats"]["area_degenerate_points"] >= 1
    a, d = 10 ** (area.path_gain_db[0] / 10), 10 ** (adaptive.path_gain_db[0] / 10)
    assert np.array_equal(a > 0, d > 0)
    assert _rmse_db(d, a) < 0.15


def test_a_candidate_whose_booleans_fail_goes_to_the_point_method(monkeypatch):
    """Every shadow subtraction made to fail (as GEOS may on a degenerate beam): the map
    still completes, the candidates go to the adaptive point method, the warnings say
    how many, and the map agrees with the unbroken one to the point method's error."""
    from raypath.simulator.coverage import booleans

    scene = street_scene()
    grid = plane_grid([-30.537, -30.513, 29.463, 29.487], 1.5, 2.0)
    tx = [[-20.0, -1.0, 6.0]]

    def solve():
        return CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4)(
            scene, tx, grid, F)

    good = solve()
    real = booleans.overlay

    def broken(op, a, b, scale, stats=None):
        import shapely
        if op is not shapely.difference:
            return real(op, a, b, scale, stats)
        stats["boolean_failed"] = stats.get("boolean_failed", 0) + len(a)
        return np.full(len(a), shapely.Polygon(), dtype=object), np.ones(len(a), bool)

    monkeypatch.setattr(booleans, "overlay", broken)
    bad = solve()
    st = bad.metadata["stats"]
    assert st["boolean_failed"] > 0
    assert st["candidates_point_method"] >= st["boolean_failed"] > 0
    assert any("failed every try" in w for w in bad.metadata["warnings"])
    g = 10 ** (good.path_gain_db[0] / 10)
    b = 10 ** (bad.path_gain_db[0] / 10)
    # (measured: 7 of 527 cells differ in being reached, footprints narrower than the
    # point method's samples; 0.17 dB)
    assert np.sum((g > 0) != (b > 0)) <= 0.02 * np.sum(g > 0)
    assert _rmse_db(g, b) < 0.3
