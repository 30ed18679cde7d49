"""Interiors of closed solids are in the visibility graph, on purpose.

Rule (stated in raypath.visibility.graph): a face pair of one closed solid is an arc
on the inside sides whenever the side rules pass, exactly as any other pair: two
faces of a convex prism see each other from inside across every edge (each lies in
front of the other's inside half-space), and a path that enters a solid by a
transmission, reflects inside it and leaves by another transmission (T R T inside a
thick wall or a building) uses those arcs. A solid thinner than the plane tolerance
(``1e-9`` of the scene size) is flat: its faces are coplanar and see nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from raypath.simulator.paths.solver import PathSolver, graph_path_solver
from raypath.simulator.interactions import InteractionType
from raypath.visibility.graph import build_graph
from references.scene_builders import box, scene_of
from references.visibility_scenes import missed_visible_pairs, numpy_caster, pencils


def _solid_faces(scene):
    """Face ids per object (each pencil is one closed object)."""
    tri_obj = np.asarray(scene.triangle_object)
    face_obj = np.array([tri_obj[t[0]] for t in scene.faces.triangles])
    return [np.flatnonzero(face_obj == k) for k in np.unique(face_obj)]


@pytest.fixture(scope="module", params=[0.1, 1e-4], ids=["width 0.1 m", "width 0.1 mm"])
def pencil_graph(request):
    scene = pencils(3, width=request.param)
    assert np.asarray(scene.triangle_closed).all()
    return scene, build_graph(scene)


def test_every_face_pair_of_a_convex_solid_sees_each_other_from_inside(pencil_graph):
    scene, graph = pencil_graph
    for faces in _solid_faces(scene):
        for a in faces:
            for b in faces:
                if a == b:
                    continue
                assert graph.has_arc(int(a), int(b), -1, -1), (a, b)      # inside: always
                assert not graph.has_arc(int(a), int(b), 1, 1), (a, b)    # outside: never
                assert not graph.has_arc(int(a), int(b), 1, -1)           # through the wall


def test_dense_sampling_finds_no_pair_the_graph_drops_on_pencils():
    """The independent checker (float64 ray caster, fresh random segments) on pencils
    wide enough that its segments cannot slip past a face's edge (its margins are 1e-7
    of the scene size)."""
    scene = pencils(3, width=0.1)
    graph = build_graph(scene)
    assert missed_visible_pairs(scene, graph, per_pair=96, caster=numpy_caster(scene)) == []


def test_paths_that_reflect_inside_a_block_use_the_interior_arcs():
    """Depth 3, two transmissions, one reflection around a 6 x 4 x 3 m block: the
    brute-force tree, beam pruning and graph pruning give the same paths, and some of
    them cross the block with one reflection inside it (T R T)."""
    scene = scene_of(box([0, 0, 0], [6, 4, 3]), material="itu_brick", name="block")
    tx = np.array([-3.0, 1.0, 1.5])
    rng = np.random.default_rng(4)
    rx = np.c_[rng.uniform(8, 12, 12), rng.uniform(-3, 7, 12), rng.uniform(0.5, 2.5, 12)]
    graph = build_graph(scene)
    sets = {}
    for mode in ("none", "beam", "graph"):
        solver = (graph_path_solver(scene, graph, max_num_reflections=1, max_num_transmissions=2,
                                    max_depth=3) if mode == "graph"
                  else PathSolver(1, 2, 3, pruning=mode))
        sets[mode] = solver.trace(scene, tx, rx)
    ref = sets["none"]
    for mode in ("beam", "graph"):
        for field in ("rx", "num_interactions", "types", "primitives"):
            np.testing.assert_array_equal(getattr(sets[mode], field), getattr(ref, field))
    T, R = int(InteractionType.TRANSMISSION), int(InteractionType.REFLECTION)
    trt = [k for k in range(ref.num_paths) if ref.num_interactions[k] == 3
           and list(ref.types[k, :3]) == [T, R, T]]
    assert len(trt) >= 5
    inside = ref.vertices[trt, 1]                       # the reflection point
    assert np.all((inside >= -1e-9) & (inside <= np.array([6, 4, 3]) + 1e-9))
