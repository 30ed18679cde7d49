"""The transmitter's root visibility by lit parts of faces
(raypath.simulator.paths.graph_pruning.root_visibility) against the exact from-point
test (raypath.visibility.graph.visible_from_point): the same nodes, on shipped scenes
and on cut-outs of Sionna's etoile and munich, from streets, rooftops, the ground and
inside buildings."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.candidates import FaceGeometry
from raypath.simulator.paths.graph_pruning import root_visibility
from raypath.visibility.exact import VisibilityScene
from raypath.visibility.graph import visible_from_point
from references.scene_builders import cut_out
from references.visibility_scenes import boxes_in_room, pencils, random_node_points


def _compare(scene, points, wedges=False):
    vis = VisibilityScene(scene)
    geometry = FaceGeometry.from_scene(scene, wedges=wedges)
    decided_by_polygons = 0
    rng = np.random.default_rng(0)
    for p in np.asarray(points, float):
        nodes, st = root_visibility(vis, geometry, p, wedges)
        exact = visible_from_point(vis, p, wedges=wedges)
        seen = exact.nodes[exact.status == 0]           # with a witness segment
        kept = exact.nodes[exact.status == 1]           # undecided in the exact budget
        # every node the exact test sees, unless its witness segment crosses another
        # triangle within the ray caster's end offset (1e-7 of the scene size) of its
        # end, which the lit parts do not overlook; and none it proves unseen
        for f in np.setdiff1d(seen, nodes):
            w = exact.witness[np.flatnonzero(exact.nodes == f)[0]]
            assert _strictly_blocked(scene, w[0], w[1], f), (p, f)
        assert np.isin(nodes, exact.nodes).all(), (p, np.setdiff1d(nodes, exact.nodes))
        # what the lit parts decide among the exact test's undecided faces holds against
        # dense ray sampling: no free segment to a face they call unseen
        dropped = np.setdiff1d(kept, nodes)
        for f in dropped[:20]:
            ends = random_node_points(scene, int(f), 2000, rng)
            assert vis.caster.occluded(np.broadcast_to(p, ends.shape), ends,
                                       np.full(len(ends), -1), np.full(len(ends), f)).all()
        decided_by_polygons += st["root_lit_faces"] + st["root_unseen_faces"]
    return decided_by_polygons


def _strictly_blocked(scene, p, q, face) -> bool:
    """Whether the segment p -> q crosses a triangle of another face than ``face``
    (Moller-Trumbore, no end offset)."""
    c = scene.corners[scene.faces.triangle_face != face]
    d = q - p
    e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-300
    s = p - c[:, 0]
    u = np.einsum("ij,ij->i", s, h) / np.where(ok, det, 1.0)
    qv = np.cross(s, e1)
    v = (qv @ d) / np.where(ok, det, 1.0)
    t = np.einsum("ij,ij->i", e2, qv) / np.where(ok, det, 1.0)
    return bool(np.any(ok & (u > 0) & (v > 0) & (u + v < 1) & (t > 1e-9) & (t < 1 - 1e-12)))


def _random_points(scene, n, seed, z=(1.0, 40.0)):
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    pts = lo + rng.uniform(0.02, 0.98, (n, 3)) * (hi - lo)
    pts[:, 2] = rng.uniform(*z, n)
    return pts


@pytest.mark.parametrize("name", ["street_canyon", "office", "boxes_in_room", "pencils"])
def test_same_root_nodes_as_the_exact_test_on_small_scenes(name):
    scene = {"boxes_in_room": boxes_in_room, "pencils": pencils}.get(name, lambda: load_scene(name))()
    lo, hi = scene.bounds
    pts = _random_points(scene, 6, 1, (lo[2] + 0.2, hi[2] - 0.2))
    assert _compare(scene, pts) > 0


def test_wedges_are_left_to_the_exact_test():
    scene = load_scene("street_canyon")
    assert _compare(scene, _random_points(scene, 3, 2, (1.0, 30.0)), wedges=True) > 0


CUTS = {"etoile": ([-300.0, -80.0], [0.0, 200.0]), "munich": ([-150.0, -150.0], [50.0, 50.0])}


@pytest.mark.slow
@pytest.mark.sionna
@pytest.mark.parametrize("name", sorted(CUTS))
def test_same_root_nodes_on_city_cut_outs(name):
    pytest.importorskip("sionna")
    scene = cut_out(load_scene(f"sionna:{name}"), *CUTS[name])
    assert len(scene.faces) > 400
    lo, hi = scene.bounds
    rng = np.random.default_rng(7)
    pts = np.concatenate([
        _random_points(scene, 3, 3, (1.5, 2.0)),            # streets (or inside buildings)
        _random_points(scene, 2, 4, (hi[2] + 2.0, hi[2] + 15.0)),   # above every roof
        _random_points(scene, 1, 5, (0.3, 0.5)),            # near the ground
    ])
    pts[:, :2] = np.clip(pts[:, :2], lo[:2] + 5, hi[:2] - 5) + rng.uniform(-1, 1, (len(pts), 2))
    assert _compare(scene, pts) > 0


def test_the_map_says_how_the_root_was_decided():
    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.coverage.tree import clear_path_trees

    clear_path_trees()
    scene = load_scene("street_canyon")
    grid = plane_grid([-40.0, -20.0, 40.0, 20.0], 1.5, 4.0)
    cmap = CoverageSolver(max_num_reflections=2, pruning="visible", cell_average="area")(
        scene, [[-30.0, 0.0, 10.0]], grid, 3.5e9)
    (tree,) = cmap.metadata["trees"]
    assert tree["root_lit_faces"] > 0 and tree["root_unseen_faces"] > 0
    assert tree["root_lit_faces"] + tree["root_unseen_faces"] + tree["root_exact_nodes"] <= \
        len(scene.faces)
    assert tree["tree_s"] > 0


@pytest.mark.parametrize("compiled", [True, False])
def test_grown_shadows_are_the_mitred_offsets(compiled):
    """Shadows grow by SEEN_GAP before they are subtracted: a unit square (either
    orientation, with a repeated vertex) by d becomes the square of side 1 + 2 d; a
    needle-sharp triangle's tip moves out by at most MITRE_LIMIT d."""
    from raypath.simulator.coverage import lit_regions as lr

    sq = [[0, 0], [1, 0], [1, 0], [1, 1], [0, 1]]
    needle = [[0, 0], [10, 0.001], [0, 0.002]]
    xy = np.array(sq + sq[::-1] + needle, float)
    start = np.array([0, 5, 10])
    count = np.array([5, 5, 3])
    out = np.empty_like(xy)
    kernel = lr._grow_convex if compiled else lr._grow_convex.py_func
    d = 1e-3
    kernel(xy, start, count, d, out)
    for r in range(2):
        ring = out[start[r]:start[r] + count[r]]
        np.testing.assert_allclose(ring.min(axis=0), [-d, -d], atol=1e-15)
        np.testing.assert_allclose(ring.max(axis=0), [1 + d, 1 + d], atol=1e-15)
    tip = out[11]
    assert 0 < tip[0] - 10 <= lr.MITRE_LIMIT * d + 1e-12
