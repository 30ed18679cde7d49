"""The front door: ``import raypath``, one calling convention, results alike.

- every public name resolves, and ``import raypath`` imports none of the heavy
  modules (numpy kernels, numba, Embree, trimesh, scipy, matplotlib) and stays under
  0.3 s of import time;
- the solvers share ``solver(scene, transmitters, receivers_or_grid, frequency_hz)``;
- the results name the same things alike and round-trip through ``save``/``to_dict``.
"""

from __future__ import annotations

import inspect
import json
import re
import subprocess
import sys

import numpy as np
import pytest

import raypath

HEAVY = ("numpy", "scipy", "numba", "embreex", "trimesh", "shapely", "matplotlib", "typer",
         "rich", "fastapi", "uvicorn", "sionna", "mitsuba", "dask")


def test_every_public_name_resolves():
    for name in raypath.__all__:
        assert getattr(raypath, name) is not None, name
    assert raypath.RadioMapSolver is raypath.CoverageSolver
    assert "load_scene" in dir(raypath)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        raypath.nope


def test_import_raypath_is_light():
    code = ("import sys, raypath; heavy = %r; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy))" % (HEAVY,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
    log = subprocess.run([sys.executable, "-X", "importtime", "-c", "import raypath"],
                         capture_output=True, text=True, check=True).stderr
    cumulative_us = [int(m.group(1)) for m in
                     re.finditer(r"^import time:\s+\d+ \|\s+(\d+) \| raypath$", log, re.M)]
    assert len(cumulative_us) == 1 and cumulative_us[0] < 300_000, log[-2000:]


def _params(fn) -> list[str]:
    return list(inspect.signature(fn).parameters)


def test_one_calling_convention():
    assert _params(raypath.PathSolver.__call__)[1:5] == ["scene", "transmitters", "receivers",
                                                          "frequency_hz"]
    assert _params(raypath.CoverageSolver.__call__)[1:5] == ["scene", "transmitters", "grid",
                                                              "frequency_hz"]
    assert _params(raypath.TunnelSolver.__call__)[1:5] == ["tunnel", "transmitters",
                                                            "receivers", "frequency_hz"]
    assert _params(raypath.OpticalSolver.__call__)[1:4] == ["scene", "transmitters",
                                                             "receivers"]
    assert _params(raypath.PathSolver.trace)[1:4] == ["scene", "transmitters", "receivers"]


@pytest.fixture(scope="module")
def street():
    return raypath.load_scene("street_canyon")


def _strict_json(data) -> dict:
    return json.loads(json.dumps(data, allow_nan=False))


def test_path_results_share_names_and_round_trip(street, tmp_path):
    rx = [[40, 2, 1.5], [15, 25, 1.5], [-20, -10, 1.5]]
    solver = raypath.PathSolver(max_num_reflections=2)
    ps = solver(street, [-60, 0, 8], rx, frequency_hz=3.5e9)
    geometry = solver.trace(street, [-60, 0, 8], rx)
    for result in (ps, geometry):
        assert result.transmitters.shape == (1, 3) and result.receivers.shape == (3, 3)
        assert result.vertices.shape[0] == len(result.rx) == ps.num_paths
    doc = _strict_json(ps.to_dict())
    assert len(doc["paths"]) == ps.num_paths and doc["tx"] == [-60.0, 0.0, 8.0]
    back = raypath.PathSet.load(ps.save(tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.a, ps.a)
    np.testing.assert_array_equal(back.transmitters, ps.transmitters)
    assert json.loads(ps.save(tmp_path / "p.json").read_text()) == doc
    assert geometry.save(tmp_path / "g.npz").stat().st_size > 0
    assert len(_strict_json(geometry.to_dict())["paths"]) == geometry.num_paths
    ch = raypath.channel(street, geometry, np.linspace(3.4e9, 3.6e9, 64))
    assert ch.transmitters.shape == (1, 3) and ch.receivers.shape == (3, 3)
    assert len(_strict_json(ch.to_dict())["H"]["re"]) == 3
    with np.load(ch.save(tmp_path / "cfr.npz")) as z:
        np.testing.assert_array_equal(z["H"], ch.H)
    with pytest.raises(raypath.RaypathError, match="one transmitter per call"):
        solver(street, [[-60, 0, 8], [0, 0, 8]], rx, frequency_hz=3.5e9)


def test_coverage_map_shares_names_and_saves(street, tmp_path):
    grid = raypath.plane_grid([-80, -30, 80, 30], height_m=1.5, cell_m=8.0)
    cmap = raypath.CoverageSolver(max_num_reflections=1)(street, [[-60, 0, 8]], grid,
                                                         frequency_hz=3.5e9)
    assert cmap.transmitters.shape == (1, 3)
    assert cmap.receivers.shape == (grid.num_cells, 3)
    doc = _strict_json(cmap.to_dict())
    assert np.array(doc["num_paths"]).shape == (1,) + grid.shape
    folder = cmap.save(tmp_path / "map")
    assert {p.name for p in folder.iterdir()} == {"coverage.npz", "coverage.png", "summary.json"}
    with np.load(cmap.save(tmp_path / "map.npz")) as z:
        np.testing.assert_array_equal(z["path_gain_db_per_tx"], cmap.path_gain_db)
    assert cmap.save(tmp_path / "map.png", street).read_bytes()[:4] == b"\x89PNG"
    points = raypath.CoverageSolver(max_num_reflections=1)(
        street, [[-60, 0, 8]], grid.points[:10], frequency_hz=3.5e9)
    np.testing.assert_array_equal(points.path_gain_db[0], cmap.path_gain_db[0].ravel()[:10])
    with pytest.raises(raypath.RaypathError, match="grid comes before the frequency"):
        raypath.CoverageSolver()(street, [[-60, 0, 8]], 3.5e9, grid)


def test_tunnel_results_share_names(tmp_path):
    tunnel, _ = raypath.load_tunnel("tunnel_straight_rect")
    rx = np.array([[40.0, 0.0, 1.5], [80.0, 0.5, 1.5]])
    paths = raypath.TunnelSolver(max_reflections=3, rays=4000, cone_half_angle_deg=30)(
        tunnel, [5.0, 0.0, 1.5], rx, frequency_hz=9e8)
    assert paths.transmitters.shape == (1, 3) and paths.receivers.shape == (2, 3)
    assert paths.vertices.shape[:2] == paths.primitives.shape
    ps = paths.to_pathset(9e8)
    np.testing.assert_array_equal(ps.num_interactions, paths.num_interactions)
    np.testing.assert_array_equal(ps.transmitters, paths.transmitters)
    doc = _strict_json(paths.to_dict())
    assert len(doc["paths"]) == paths.num_paths
    folder = paths.save(tmp_path / "tun", frequency_hz=9e8)
    assert (folder / "axis_power.csv").is_file() and (folder / "paths.json").is_file()
    with pytest.raises(raypath.RaypathError, match="frequency_hz"):
        paths.save(tmp_path / "again")


def test_optical_solver_is_the_cli_estimator(tmp_path):
    from raypath.simulator.optical.montecarlo import impulse_response
    from raypath.simulator.optical.setup import make_grid, prepare, scene_devices

    room = raypath.load_scene("barry1993_a")
    res = raypath.OpticalSolver(paths=3000, bounces=2, seed=4)(room)
    sources, receivers = scene_devices(room)
    opt = prepare(room, sources, receivers)
    ref = impulse_response(opt, "receiver", 3000, 2, make_grid(room, sources, receivers,
                                                               0.2e-9, 2), seed=4)
    np.testing.assert_array_equal(res.h, ref.h)
    assert res.transmitters.shape == (1, 3) and res.receivers.shape == (1, 3)
    assert res.transmitter_names == ("led",)
    doc = _strict_json(res.to_dict())
    assert doc["summary"]["pairs"][0]["dc_gain"] == pytest.approx(float(res.dc_gain[0, 0]))
    assert {p.name for p in res.save(tmp_path / "ir").iterdir()} >= {"h.npz", "h.csv",
                                                                       "summary.json"}
    moved = raypath.OpticalSolver(paths=3000, bounces=2, seed=4)(
        room, receivers=[{"name": "pd", "position": [1.0, 1.0, 0.0], "normal": [0, 0, 1],
                          "area_m2": 1e-4, "fov_deg": 85}])
    assert moved.receiver_names == ("pd",)
    with pytest.raises(raypath.RaypathError, match="method"):
        raypath.OpticalSolver(method="both")


def test_cli_help_imports_no_heavy_module():
    """``raypath --help`` (and every command's ``--help``) starts without the solvers'
    kernels, Embree, the plotting library, the server or the cluster client."""
    heavy = ("scipy", "numba", "embreex", "trimesh", "shapely", "matplotlib", "fastapi",
             "uvicorn", "sionna", "mitsuba", "dask", "distributed")
    for args in (["--help"], ["batch", "--help"], ["coverage", "--help"], ["serve", "--help"]):
        code = ("import sys; sys.argv = ['raypath', *%r]\n"
                "from raypath.cli.app import main\n"
                "try:\n    main()\nexcept SystemExit:\n    pass\n"
                "print(sorted(m for m in sys.modules if m.split('.')[0] in %r), file=sys.stderr)"
                % (args, heavy))
        err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stderr.strip().splitlines()[-1]
        assert err == "[]", (args, err)
