"""Coverage maps with edge diffraction: against the path solver, a UTD half-plane, tiles and
workers, adaptive cell averaging, and the receiver-side Keller screen (lossless)."""

import numpy as np
import pytest
from scipy.special import fresnel

from raypath.physics.materials import SPEED_OF_LIGHT, get_material
from raypath.simulator.coverage.grid import plane_grid
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import quad_mesh
from references.scene_builders import street_scene

F = 3.5e9
LAM = SPEED_OF_LIGHT / F


@pytest.mark.parametrize("lit_region", [True, False])
def test_point_map_equals_path_solver_incoherent_sum(lit_region):
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 3.0)
    tx = np.array([-20.0, -1.0, 6.0])
    opts = dict(max_num_reflections=1, max_num_diffractions=1, diffraction_lit_region=lit_region,
                diffraction_model="luebbers")
    cmap = CoverageSolver(**opts)(scene, [tx], grid, F)
    ps = PathSolver(**opts)(scene, tx, grid.points, F)
    power = np.zeros(grid.num_cells)
    np.add.at(power, ps.rx, np.abs(ps.a) ** 2)
    count = np.bincount(ps.rx, minlength=grid.num_cells)
    live = ~cmap.mask.ravel()
    got = 10 ** (cmap.path_gain_db[0].ravel() / 10)
    np.testing.assert_allclose(got[live], power[live], rtol=1e-9, atol=0)
    np.testing.assert_array_equal(cmap.num_paths[0].ravel()[live], count[live])
    types = set(cmap.path_types)
    assert "D" in types and {"DR", "RD"} & types
    # somewhere behind the blocks a diffracted path is the strongest one
    strongest = np.asarray(cmap.path_types)[cmap.strongest[0][cmap.num_paths[0] > 0]]
    assert any("D" in s for s in strongest)
    assert any(m.startswith("diffraction") for m in cmap.metadata["mechanisms"])
    assert cmap.metadata["solver"]["max_num_diffractions"] == 1


def _soft_half_plane(src, obs, edge_x, edge_y, face_dir):
    """|D_s| spreading of a PEC half-plane with a vertical edge at (edge_x, edge_y), E parallel
    to the edge (soft), source and observer at the same height (beta_0 = 90 deg): the path
    coefficient magnitude lambda / (4 pi s') |D_s| sqrt(s' / (s (s + s'))) (Kouyoumjian-Pathak
    1974, eqs. 23-25, n = 2), with F through scipy's Fresnel integrals."""
    k = 2 * np.pi / LAM
    n = 2.0
    e = np.array([edge_x, edge_y])
    u = np.asarray(face_dir, float)
    v = np.array([-1.0, 0.0]) if abs(u[1]) > 0 else np.array([0.0, -1.0])

    def ang(p):
        d = p[..., :2] - e
        a = np.arctan2(d @ v, d @ u)
        return np.where(a < 0, a + 2 * np.pi, a)

    sp = np.linalg.norm(src[:2] - e)
    s = np.linalg.norm(obs[:, :2] - e, axis=1)
    phi_p, phi = ang(src), ang(obs)
    big_l = s * sp / (s + sp)

    def fresnel_f(x):
        z = np.sqrt(2 * x / np.pi)
        sz, cz = fresnel(z)
        tail = np.sqrt(np.pi / 2) * ((0.5 - cz) - 1j * (0.5 - sz))
        return 2j * np.sqrt(x) * np.exp(1j * x) * tail

    def a_pm(beta, sign):
        big_n = np.round((beta + sign * np.pi) / (2 * n * np.pi))
        return 2 * np.cos((2 * n * np.pi * big_n - beta) / 2) ** 2

    def pair(beta):
        return (1 / np.tan((np.pi + beta) / (2 * n)) * fresnel_f(k * big_l * a_pm(beta, 1))
                + 1 / np.tan((np.pi - beta) / (2 * n)) * fresnel_f(k * big_l * a_pm(beta, -1)))

    d_s = -np.exp(-1j * np.pi / 4) / (2 * n * np.sqrt(2 * np.pi * k)) * (
        pair(phi - phi_p) - pair(phi + phi_p))
    return LAM / (4 * np.pi * sp) * np.abs(d_s) * np.sqrt(sp / (s * (s + sp)))


def test_map_behind_a_half_plane_is_the_utd_value():
    """A large PEC screen x = 0, y < 0 (vertical edge on the z axis): behind it, the map is
    LOS (where it passes the edge) plus the edge's diffracted wave. The screen's far edges
    add paths over 1 km long, about 1e-5 of the near edge's power (hence the tolerance;
    in the lit part the map matches to 2e-9)."""
    size = 1000.0
    v, t = quad_mesh(np.array([[0, -size, -size], [0, 0, -size], [0, 0, size],
                               [0, -size, size]], float))
    scene = build_scene("screen", [MeshObject("screen", v, t, get_material("metal"))])
    tx = np.array([-12.0, 3.0, 1.5])
    grid = plane_grid([0.7, -20.3, 20.7, 19.7], 1.5, 2.0)
    cmap = CoverageSolver(max_num_reflections=1, max_num_diffractions=1, diffraction_model="pec",
                          mask_buildings=False)(scene, [tx], grid, F)
    p = grid.points
    y_cross = tx[1] + (p[:, 1] - tx[1]) * (-tx[0]) / (p[:, 0] - tx[0])
    los = np.where(y_cross > 0, (LAM / (4 * np.pi * np.linalg.norm(p - tx, axis=1))) ** 2, 0.0)
    diff = _soft_half_plane(tx, p, 0.0, 0.0, [0.0, -1.0]) ** 2
    got = 10 ** (cmap.path_gain_db[0].ravel() / 10)
    assert (y_cross < 0).sum() > 50      # cells in the shadow
    np.testing.assert_allclose(got, los + diff, rtol=3e-5)
    np.testing.assert_allclose(got[y_cross > 0], (los + diff)[y_cross > 0], rtol=1e-8)


def test_tiles_workers_and_adaptive_bands_give_the_same_map():
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 3.0)
    tx = [[-20.0, -1.0, 6.0]]
    opts = dict(max_num_reflections=1, max_num_diffractions=1)
    whole = CoverageSolver(tile_size=100_000, **opts)(scene, tx, grid, F)
    tiled = CoverageSolver(tile_size=97, **opts)(scene, tx, grid, F)
    forked = CoverageSolver(tile_size=150, workers=2, **opts)(scene, tx, grid, F)
    ad = dict(sub_samples=3, cell_average="adaptive", **opts)
    adaptive_1 = CoverageSolver(tile_size=100_000, **ad)(scene, tx, grid, F)
    adaptive_2 = CoverageSolver(tile_size=90, workers=2, **ad)(scene, tx, grid, F)
    for a, b in ((whole, tiled), (whole, forked), (adaptive_1, adaptive_2)):
        np.testing.assert_array_equal(a.path_gain_db, b.path_gain_db)
        np.testing.assert_array_equal(a.num_paths, b.num_paths)
        np.testing.assert_array_equal(a.strongest, b.strongest)
        assert a.path_types == b.path_types or (
            np.asarray(a.path_types)[a.strongest[a.num_paths > 0]].tolist()
            == np.asarray(b.path_types)[b.strongest[b.num_paths > 0]].tolist())


def test_adaptive_with_diffraction_matches_dense_sub_sampling():
    """A diffracted candidate is smooth across its own shadow boundary (lit region) and is
    refined, like any candidate, where its validity changes inside a cell (ends of its
    Keller-cone region, occlusion of its segments, the shadow without the lit region)."""
    scene = street_scene()
    grid = plane_grid([-30.5, -30.5, 29.5, 29.5], 1.5, 3.0)
    tx = [[-20.0, -1.0, 6.0]]
    for lit in (True, False):
        opts = dict(max_num_reflections=1, max_num_diffractions=1, diffraction_lit_region=lit,
                    sub_samples=6)
        dense = CoverageSolver(**opts)(scene, tx, grid, F)
        adaptive = CoverageSolver(cell_average="adaptive", **opts)(scene, tx, grid, F)
        centre = CoverageSolver(**{**opts, "sub_samples": 1})(scene, tx, grid, F)
        a, d, c = (m.path_gain_db[0][~dense.mask] for m in (adaptive, dense, centre))
        both = np.isfinite(a) & np.isfinite(d) & np.isfinite(c)
        assert both.mean() > 0.8
        err = np.sqrt(np.mean((a[both] - d[both]) ** 2))
        err_centre = np.sqrt(np.mean((c[both] - d[both]) ** 2))
        # (the rest: mostly cells cut by walls, whose sub-samples fall inside the blocks)
        assert err < 0.1 and err < 0.1 * err_centre, (lit, err, err_centre)
        assert adaptive.metadata["stats"]["cells_x_candidates_refined"] > 0


@pytest.mark.parametrize("orders", [(1, 1), (0, 2)])
def test_receiver_screen_is_lossless(orders):
    """The receiver-side Keller-cone screen keeps every diffracted path: the same path set,
    bit for bit, as the unscreened solve over every (candidate, receiver) pair."""
    from raypath.simulator.paths import diffraction
    from raypath.simulator.paths.candidates import FaceGeometry
    from raypath.simulator.paths.pruning import get_generator

    scene = street_scene()
    r, d = orders
    tx = np.array([-20.0, -1.0, 6.0])
    gx, gy = np.meshgrid(np.linspace(-30.3, 29.7, 31), np.linspace(-30.1, 29.9, 31))
    rx = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 1.5)], 1)
    geometry = FaceGeometry.from_scene(scene)
    wedges = diffraction.WedgeArrays.from_scene(scene)
    groups = get_generator("beam").generate(geometry, tx, r, 0, r + d, max_num_diffractions=d)
    screened_any = 0
    for g in groups:
        _, dg = diffraction.split_group(g)
        if not len(dg):
            continue
        out = []
        for screen in (False, True):
            stats = {}
            c, i, p = diffraction.solve_candidates(geometry, wedges, scene.raycaster, tx, rx,
                                                   dg.faces, dg.types, stats, screen=screen)
            order = np.lexsort((i, c))
            out.append((c[order], i[order], p[order]))
            screened_any += stats.get("diffraction_receiver_screened", 0) if screen else 0
        for a, b in zip(*out):
            np.testing.assert_array_equal(a, b)
        # the same with explicit pairs (the adaptive refinement's entry point)
        n = len(dg.faces) * len(rx)
        pick = np.arange(0, n, 3)
        c, i, p = diffraction.solve_candidates(geometry, wedges, scene.raycaster, tx, rx,
                                               dg.faces, dg.types, {},
                                               pairs=(pick // len(rx), pick % len(rx)))
        expect = np.isin(out[0][0] * len(rx) + out[0][1], pick)
        assert len(c) == expect.sum()
    assert screened_any > 0


def test_cli_coverage_with_diffraction(tmp_path):
    import json

    from typer.testing import CliRunner

    from raypath.cli.app import app

    result = CliRunner().invoke(app, [
        "coverage", "street_canyon", "--tx", "-60,0,8", "--frequency", "3.5e9", "--cell", "8",
        "--bounds", "-80,-30,80,30", "--max-reflections", "1", "--max-diffractions", "1",
        "--no-lit-region", "--diffraction-model", "sionna", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    npz = np.load(tmp_path / "coverage.npz", allow_pickle=False)
    assert npz["path_gain_db"].shape == (8, 20)
    summary = json.loads((tmp_path / "summary.json").read_text())
    text = json.dumps(summary)
    assert "diffraction (up to 1, sionna, lit region off)" in text
    bad = CliRunner().invoke(app, ["coverage", "street_canyon", "--tx", "-60,0,8",
                                   "--frequency", "3.5e9", "--max-diffractions", "1",
                                   "--diffraction-model", "nonsense", "--out", str(tmp_path)])
    assert bad.exit_code != 0 and "nonsense" in bad.output


def test_api_coverage_request_with_diffraction(tmp_path):
    import json

    from raypath.api.jobs import CoverageRequest, check_coverage, run_coverage
    from raypath.api.settings import Settings
    from raypath.simulator.io.scenes import load_scene

    class ApiError(Exception):
        def __init__(self, status, message):
            super().__init__(message)
            self.status = status

    req = CoverageRequest(scene="street_canyon", tx=[-60.0, 0.0, 8.0], frequency_hz=3.5e9,
                          cell_m=8.0, bounds_m=[-80, -30, 80, 30], max_reflections=1,
                          max_diffractions=1, diffraction_model="pec")
    scene = load_scene("street_canyon")
    bounds = [list(map(float, b)) for b in scene.bounds]
    request = check_coverage(req, Settings(), bounds, ApiError)
    run_coverage({**request, "scene_load": "street_canyon"}, tmp_path, lambda f: None)
    result = json.loads((tmp_path / "result.json").read_text())
    assert "diffraction (up to 1, pec, lit region on)" in json.dumps(result)
    cmap = CoverageSolver(max_num_reflections=1, max_num_diffractions=1,
                          diffraction_model="pec")(scene, [[-60.0, 0.0, 8.0]],
                                                   plane_grid([-80, -30, 80, 30], 1.5, 8.0),
                                                   3.5e9)
    npz = np.load(tmp_path / "result.npz")
    np.testing.assert_array_equal(npz["path_gain_db"], cmap.path_gain_db[0])
    with pytest.raises(ApiError, match="RAYPATH_MAX_COVERAGE_DIFFRACTIONS"):
        check_coverage(req.model_copy(update={"max_diffractions": 2}), Settings(), bounds,
                       ApiError)
    check_coverage(req.model_copy(update={"max_diffractions": 2}),
                   Settings(max_coverage_diffractions=2), bounds, ApiError)
