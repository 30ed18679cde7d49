"""The path solver with brute force, beam pruning and graph + beam pruning: same paths."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.graph_pruning import GraphPruned
from raypath.simulator.paths.solver import graph_path_solver
from raypath.simulator.paths.solver import PathSolver
from raypath.visibility.graph import build_graph
from references.visibility_scenes import boxes_in_room

F = 3.5e9


def _scene(name):
    if name == "boxes_in_room":
        return boxes_in_room()
    if name.startswith("sionna:"):
        pytest.importorskip("sionna")
    return load_scene(name)


CASES = [  # scene, tx, receivers box (lo, hi), max_r, max_t, depth
    ("office", [4.0, 3.0, 2.7], ([0.3, 0.3, 0.5], [7.7, 5.7, 2.5]), 3, 0, 3),
    ("office", [1.5, 4.5, 1.2], ([0.3, 0.3, 0.5], [7.7, 5.7, 2.5]), 2, 1, 3),
    ("boxes_in_room", [1.0, 1.0, 1.5], ([0.3, 0.3, 0.3], [9.7, 7.7, 2.7]), 3, 0, 3),
    ("street_canyon", None, None, 3, 0, 3),
    ("sionna:simple_street_canyon", [5.0, 2.0, 12.0], None, 2, 1, 3),
]


@pytest.mark.parametrize("name,tx,box,max_r,max_t,depth", CASES)
def test_three_pruning_modes_give_identical_path_sets(name, tx, box, max_r, max_t, depth):
    scene = _scene(name)
    rng = np.random.default_rng(3)
    lo, hi = (np.asarray(b, float) for b in box) if box else scene.bounds
    if tx is None:
        tx = list(scene.transmitters[0].position) if scene.transmitters else list(
            0.5 * (lo + hi))
    n_rx = 25
    rx = lo + rng.uniform(0.05, 0.95, (n_rx, 3)) * (hi - lo)
    if not box:
        rx[:, 2] = rng.uniform(1.0, 3.0, n_rx)
    graph = build_graph(scene)
    results, examined = {}, {}
    for mode in ("none", "beam", "graph"):
        if mode == "graph":
            solver = graph_path_solver(scene, graph, max_num_reflections=max_r,
                                       max_num_transmissions=max_t, max_depth=depth)
        else:
            solver = PathSolver(max_r, max_t, depth, pruning=mode)
        geo = solver.trace(scene, tx, rx)
        results[mode] = geo
        examined[mode] = list(geo.stats["candidates"])
    ref = results["none"]
    assert ref.num_paths > 10
    for mode in ("beam", "graph"):
        got = results[mode]
        assert got.num_paths == ref.num_paths, (mode, examined)
        for field in ("rx", "num_interactions", "types", "primitives"):
            np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
        np.testing.assert_allclose(got.vertices, ref.vertices, rtol=0, atol=1e-9 * scene.scale)
    # graph + beam examines no more candidates than beam alone, at every depth
    assert all(g <= b for g, b in zip(examined["graph"], examined["beam"]))
    assert sum(examined["graph"]) < sum(examined["none"])
    print(name, examined)


def test_graph_for_another_scene_is_refused():
    a, b = boxes_in_room(), _scene("office")
    with pytest.raises(ValueError):
        GraphPruned(build_graph(b), a)
