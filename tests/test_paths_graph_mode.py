"""PathSolver(pruning="graph") loads or builds the scene's graph and finds the same paths."""

import numpy as np

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver


def test_graph_mode_equals_beam_mode(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path))
    scene = load_scene("street_canyon")
    rx = np.array([[40.0, 2.0, 1.5], [-20.0, -3.0, 1.5], [15.0, 25.0, 1.5], [60.0, -5.0, 3.0]])
    tx = [-60.0, 0.0, 8.0]
    beam = PathSolver(max_num_reflections=3, pruning="beam")(scene, tx, rx, 3.5e9)
    solver = PathSolver(max_num_reflections=3, pruning="graph")
    graph = solver(scene, tx, rx, 3.5e9)
    assert list((tmp_path / "visibility").glob("*.npz"))  # built into the cache once
    again = solver(load_scene("street_canyon"), tx, rx, 3.5e9)  # same scene: same generator
    for other in (graph, again):
        assert other.num_paths == beam.num_paths > 10
        np.testing.assert_array_equal(other.rx, beam.rx)
        np.testing.assert_allclose(other.delay_s, beam.delay_s, rtol=1e-12)
        np.testing.assert_allclose(other.a, beam.a, rtol=1e-9, atol=0)
    assert sum(graph.metadata["stats"]["candidates"]) <= sum(beam.metadata["stats"]["candidates"])
