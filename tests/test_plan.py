"""The planner (simulator/plan.py): every run builds only what its scene and request need,
says what it used and skipped, times its stages and reports its errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import raypath
from raypath.simulator import plan as planner
from raypath.simulator.plan import STRUCTURES, graph_build_seconds, plan_paths

BOX_YAML = """name: box
objects:
  - {name: room, box: {min: [0, 0, 0], max: [6, 5, 3], inward: true},
     material: itu_concrete, reflectance: 0.7}
optical:
  sources: [{name: led, position: [3, 2.5, 3], direction: [0, 0, -1]}]
  receivers: [{name: pd, position: [1, 1, 0], normal: [0, 0, 1]}]
"""
TX, RX = [1.0, 1.5, 2.0], [[4.5, 3.7, 1.2], [2.0, 4.0, 1.0]]


def _forbid(monkeypatch, target: str, what: str):
    """Replace ``target`` (module.attr) by a function that fails the test."""
    def refuse(*args, **kwargs):
        raise AssertionError(f"{what} was built, though the plan skips it")
    monkeypatch.setattr(target, refuse)


@pytest.fixture()
def box(tmp_path):
    path = tmp_path / "box.yaml"
    path.write_text(BOX_YAML)
    return raypath.load_scene(path)


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))


# ------------------------------------------------------------------ what is built
def test_no_diffraction_request_builds_no_wedge(monkeypatch, cache):
    scene = raypath.load_scene("street_canyon")          # 76 wedges, none needed
    _forbid(monkeypatch, "raypath.simulator.scene.model.extract_wedges", "wedges")
    _forbid(monkeypatch, "raypath.simulator.paths.diffraction.solve_group", "UTD paths")
    paths = raypath.PathSolver(max_num_reflections=2)(scene, [-60, 0, 8], [[40, 2, 1.5]], 3.5e9)
    assert paths.num_paths > 0
    plan = paths.metadata["plan"]
    assert plan["skipped"]["wedges"] == "no diffraction requested"
    assert "utd" in plan["skipped"] and "wedges" not in plan["used"]
    grid = raypath.plane_grid([-80, -30, 80, 30], height_m=1.5, cell_m=10.0)
    for average in ("points", "area"):
        cmap = raypath.CoverageSolver(max_num_reflections=2, pruning="beam",
                                      cell_average=average)(scene, [[-60, 0, 8]], grid, 3.5e9)
        assert "wedges" in cmap.metadata["plan"]["skipped"]
    assert "wedges" not in scene.__dict__


def test_scene_without_wedges_runs_no_utd(box, monkeypatch):
    assert len(box.wedges) == 0                           # a closed room: concave edges only
    _forbid(monkeypatch, "raypath.simulator.paths.diffraction.solve_group", "UTD paths")
    _forbid(monkeypatch, "raypath.simulator.paths.diffraction.WedgeArrays.from_scene", "wedges")
    _forbid(monkeypatch, "raypath.simulator.paths.diffraction_field.diffraction_geometry", "UTD")
    solver = raypath.PathSolver(max_num_reflections=2, max_num_diffractions=1)
    paths = solver(box, TX, RX, 3.5e9)
    plan = paths.metadata["plan"]
    assert "D" not in plan["mechanisms"] and plan["skipped"]["utd"].startswith("the scene has")
    assert any("no diffracting edge" in r for r in plan["reasons"])
    assert paths.metadata["errors"]["truncation"]["last_order"] == 2   # D dropped: depth 2
    # the same paths as without the diffraction request
    plain = raypath.PathSolver(max_num_reflections=2)(box, TX, RX, 3.5e9)
    assert paths.num_paths == plain.num_paths
    np.testing.assert_allclose(np.sort(np.abs(paths.a)), np.sort(np.abs(plain.a)))
    cmap = raypath.CoverageSolver(max_num_reflections=1, max_num_diffractions=1, pruning="beam")(
        box, [TX], raypath.plane_grid([0.5, 0.5, 5.5, 4.5], 1.2, 1.0), 3.5e9)
    assert "D" not in cmap.metadata["plan"]["mechanisms"]


def test_optical_run_builds_no_graph_and_no_em_tables(box, monkeypatch):
    for target, what in [
            ("raypath.simulator.io.visibility_cache.cached_graph", "visibility graph"),
            ("raypath.visibility.graph.build_graph", "visibility graph"),
            ("raypath.simulator.paths.surfaces.face_coefficients", "EM tables"),
            ("raypath.physics.multilayer.surface_coefficients", "EM tables"),
            ("raypath.simulator.scene.model.extract_wedges", "wedges")]:
        _forbid(monkeypatch, target, what)
    ir = raypath.OpticalSolver(paths=2000, bounces=2, seed=1)(box)
    assert ir.dc_gain[0, 0] > 0
    plan = ir.metadata["plan"]
    assert plan["kind"] == "optical"
    assert {"visibility_graph", "em_tables", "utd", "wedges"} <= set(plan["skipped"])
    assert set(ir.metadata["timings_s"]) >= {"plan", "structures"}


def test_tunnel_run_builds_no_mesh_structure(monkeypatch):
    for target, what in [("raypath.visibility.graph.build_graph", "visibility graph"),
                         ("raypath.simulator.io.visibility_cache.cached_graph", "graph"),
                         ("raypath.simulator.scene.model.extract_faces", "faces"),
                         ("raypath.simulator.scene.model.RayCaster", "Embree")]:
        _forbid(monkeypatch, target, what)
    tunnel, _ = raypath.load_tunnel("tunnel_straight_rect")
    rx = [[x, 0.3, 1.5] for x in (100.0, 300.0)]
    plan = raypath.plan_tunnel(tunnel, [5.0, 0.2, 1.8], rx, 9e8, max_reflections=10)
    result = plan.run(tunnel, [5.0, 0.2, 1.8], rx, 9e8)
    record = result.stats["plan"]
    assert record["kind"] == "tunnel" and "image_lattice" in record["used"]
    assert record["skipped"]["visibility_graph"] == "every wall of a tunnel sees every other"
    assert result.stats["errors"]["completeness"] == 1.0


def test_single_frequency_run_never_enters_the_wideband_stage(monkeypatch):
    from raypath.simulator.paths import field

    _forbid(monkeypatch, "raypath.simulator.wideband.channel.channel", "the wideband stage")
    seen = []
    original = field.path_response

    def one_frequency(scene, geometry, frequencies_hz, *args, **kwargs):
        seen.append(len(np.atleast_1d(frequencies_hz)))
        return original(scene, geometry, frequencies_hz, *args, **kwargs)

    monkeypatch.setattr(field, "path_response", one_frequency)
    scene = raypath.load_scene("street_canyon")
    paths = raypath.PathSolver(max_num_reflections=2)(scene, [-60, 0, 8], [[40, 2, 1.5]], 3.5e9)
    assert seen == [1]
    assert paths.metadata["plan"]["skipped"]["wideband_stage"] == "one frequency"
    geometry = raypath.PathSolver(max_num_reflections=2).trace(scene, [-60, 0, 8], [[40, 2, 1.5]])
    monkeypatch.undo()
    ch = raypath.channel(scene, geometry, np.linspace(3.4e9, 3.6e9, 16))
    assert "wideband_stage" in ch.metadata["plan"]["used"]


def test_info_and_help_need_no_embree_or_kernels():
    heavy = ("numba", "embreex", "matplotlib", "fastapi", "uvicorn", "sionna", "dask")
    code = ("import sys; sys.argv = ['raypath', 'info', 'two_rooms']\n"
            "from raypath.cli.app import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in %r), file=sys.stderr)"
            % (heavy,))
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stderr.strip().splitlines()[-1]
    assert err == "[]", err


# ------------------------------------------------------------------ the graph's cost model
def test_graph_cost_model_builds_the_graph_only_where_it_pays(cache):
    scene = raypath.load_scene("street_canyon")
    low = plan_paths(scene, raypath.PathSolver(max_num_reflections=2, pruning="auto"))
    assert low.settings["pruning"] == "beam" and "does not pay" in low.skipped_dict()["visibility_graph"]
    deep = plan_paths(scene, raypath.PathSolver(max_num_reflections=4, pruning="auto"),
                      n_transmitters=50, n_receivers=1000)
    assert deep.settings["pruning"] == "graph" and deep.uses("visibility_graph")
    assert deep.estimates["graph_saving_s"] > planner.GRAPH_MARGIN * deep.estimates["graph_build_s"]
    # a city-sized scene: the build alone is over the limit, nothing is measured
    assert graph_build_seconds(5425, 10_000) > planner.GRAPH_MAX_BUILD_S


def test_plan_names_only_known_structures(box):
    plans = [plan_paths(box, raypath.PathSolver(max_num_reflections=3)),
             planner.plan_optical("receiver", 3)]
    for plan in plans:
        assert set(plan.structures) | set(plan.skipped_dict()) == set(STRUCTURES)
        assert not set(plan.structures) & set(plan.skipped_dict())
        json.dumps(plan.as_dict())
        with pytest.raises(KeyError):
            plan.uses("nonsense")


# ------------------------------------------------------------------ errors next to run times
def test_truncation_estimate_falls_as_the_order_rises(box):
    ratios = []
    for order in (1, 2, 3, 4, 5):
        paths = raypath.PathSolver(max_num_reflections=order)(box, TX, RX, 3.5e9)
        ratios.append(paths.metadata["errors"]["truncation"]["per_receiver"])
    ratios = np.array(ratios)
    assert np.all(np.diff(ratios, axis=0) < 0)
    assert ratios[-1].max() < 1e-3 < ratios[0].min()
    optical = [raypath.OpticalSolver(paths=4000, bounces=k, seed=2)(box).errors()
               ["truncation"]["max"] for k in (1, 3, 6)]
    assert optical[0] > optical[1] > optical[2]


def test_every_result_kind_carries_its_error_fields(box):
    scene = raypath.load_scene("street_canyon")
    paths = raypath.PathSolver(max_num_reflections=1, max_num_diffractions=1)(
        scene, [-60, 0, 8], [[40, 2, 1.5], [15, 25, 1.5]], 3.5e9)
    errors = paths.metadata["errors"]
    assert len(errors["truncation"]["per_receiver"]) == 2
    assert errors["utd"]["min_ks"] > 0 and errors["utd"]["threshold"] == 10.0
    assert errors["materials_outside_validity"] == []
    assert set(paths.metadata["timings_s"]) >= {"plan", "structures", "geometric", "physical"}

    low = raypath.PathSolver(max_num_reflections=1)(scene, [-60, 0, 8], [[40, 2, 1.5]], 1e6)
    assert low.metadata["errors"]["materials_outside_validity"]      # ITU tables start at 1 GHz

    grid = raypath.plane_grid([-80, -30, 80, 30], height_m=1.5, cell_m=8.0)
    point = raypath.CoverageSolver(max_num_reflections=1, pruning="beam")(
        scene, [[-60, 0, 8]], grid, 3.5e9)
    area = raypath.CoverageSolver(max_num_reflections=1, pruning="beam", cell_average="area")(
        scene, [[-60, 0, 8]], grid, 3.5e9)
    assert point.metadata["errors"]["cell_averaging"]["median"] > 0
    assert area.metadata["errors"]["cell_averaging"]["bound_db"] == 0.0
    assert 0 < area.metadata["errors"]["truncation"]["median"] <= 1

    ir = raypath.OpticalSolver(paths=2000, bounces=2, seed=1)(box)
    e = ir.metadata["errors"]
    assert 0 < e["monte_carlo"]["max"] < 0.2 and e["truncation"]["last_order"] == 2

    geometry = raypath.PathSolver(max_num_reflections=2).trace(scene, [-60, 0, 8], [[40, 2, 1.5]])
    ch = raypath.channel(scene, geometry, np.linspace(3.4e9, 3.6e9, 8))
    assert len(ch.metadata["errors"]["truncation"]["per_receiver"]) == 1


def test_under_launched_tunnel_run_is_flagged_in_its_errors():
    tunnel, _ = raypath.load_tunnel("tunnel_straight_rect")
    rx = [[300.0, 0.3, 1.5], [600.0, 0.3, 1.5]]
    plan = raypath.plan_tunnel(tunnel, [5.0, 0.2, 1.8], rx, 9e8, method="rays",
                               max_reflections=12, rays=5_000)
    result = plan.run(tunnel, [5.0, 0.2, 1.8], rx, 9e8)
    assert result.stats["errors"]["completeness"] < 0.99
    assert any("launch incomplete" in w for w in result.stats["warnings"])


def test_cli_summary_holds_plan_stage_times_and_errors(tmp_path):
    out = tmp_path / "out"
    exe = Path(sys.executable).parent / "raypath"
    proc = subprocess.run([str(exe), "paths", "street_canyon",
                           "--max-reflections", "2", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "plan: image method" in proc.stdout and "errors: truncation max" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["timings_s"]) >= {"load", "plan", "structures", "geometric", "physical",
                                         "output"}
    assert "wedges" in summary["plan"]["skipped"]
    assert len(summary["errors"]["truncation"]["per_receiver"]) >= 1


def test_large_scene_prunes_roots_only_from_depth_two(cache):
    """The transmitter's exact root visibility pays on large scenes from depth 2, never at
    depth 1 (on etoile it took 60 s where beam pruning takes 4 s)."""
    from references.visibility_scenes import random_triangles

    scene = random_triangles(n=600)
    assert len(scene.faces) > 500
    one = plan_paths(scene, raypath.PathSolver(max_num_reflections=1, pruning="auto"))
    two = plan_paths(scene, raypath.PathSolver(max_num_reflections=2, pruning="auto"))
    assert one.settings["pruning"] == "beam" and "depth 1" in one.skipped_dict()["visible_roots"]
    assert two.settings["pruning"] == "visible" and two.uses("visible_roots")
    assert "over 600 s" in two.skipped_dict()["visibility_graph"]
