"""The visibility graph on scenes built for it: witnesses free, nothing visible dropped."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.visibility.exact import VisibilityScene
from raypath.visibility.graph import GraphOptions, build_graph, visible_from_point
from references.visibility_scenes import (boxes_in_room, check_witnesses, closed_slit,
                                          crossing_planes, missed_visible_pairs, nearly_coplanar,
                                          occluder_cluster, office_floor, random_triangles, slit,
                                          wall_with_window)

SCENES = {
    "boxes_in_room": boxes_in_room,
    "window": lambda: wall_with_window(0.05),
    "slit": lambda: slit(1e-4),
    "closed_slit": lambda: closed_slit(1e-4),
    "nearly_coplanar": lambda: nearly_coplanar(1e-6),
    "crossing_planes": crossing_planes,
    "cluster": lambda: occluder_cluster(12),
    "random_triangles": lambda: random_triangles(30),
}


@pytest.fixture(scope="module", params=sorted(SCENES))
def built(request):
    scene = SCENES[request.param]()
    return scene, build_graph(scene)


def test_every_witness_is_a_free_segment(built):
    scene, graph = built
    assert check_witnesses(scene, graph) == int(graph.has_witness.sum())


def test_dense_sampling_finds_no_visible_pair_the_graph_drops(built):
    scene, graph = built
    missed = missed_visible_pairs(scene, graph, per_pair=48)
    assert missed == []


def test_arcs_are_symmetric_with_reversed_witnesses(built):
    _, g = built
    fwd = {(int(a), int(sa), int(b), int(sb)): k for k, (a, sa, b, sb) in
           enumerate(zip(g.src, g.src_side, g.dst, g.dst_side))}
    for (a, sa, b, sb), k in fwd.items():
        r = fwd[(b, sb, a, sa)]
        assert g.status[r] == g.status[k]
        if g.has_witness[k]:
            assert np.array_equal(g.witness[r], g.witness[k][::-1])


def test_statistics_add_up(built):
    _, g = built
    s = g.stats
    assert s["visible"] + s["uncertain"] + s["invisible_rule"] + s["invisible_proven"] == \
        s["side_rule_pairs"]
    assert s["arcs"] == g.num_arcs == 2 * (s["visible"] + s["uncertain"])
    assert sum(s["arcs_by_type"].values()) == g.num_arcs
    assert 0.0 <= s["density"] <= 1.0 and s["build_seconds"] >= 0.0


def test_slit_and_closed_slit_differ_only_where_the_slit_is():
    open_g, closed_g = build_graph(slit(1e-4)), build_graph(closed_slit(1e-4))
    assert open_g.has_arc(0, 1, -1, -1) and not closed_g.has_arc(0, 1, -1, -1)
    k = open_g.arcs_from(0, -1)
    k = k[open_g.dst[k] == 1]
    assert open_g.has_witness[k].all()
    assert closed_g.stats["invisible_proven"] > 0


def test_successors_and_arc_types_respect_sides():
    scene = boxes_in_room()
    g = build_graph(scene)
    F = g.num_faces
    # a box face seen from outside (+1) sees room walls; from inside (-1) only its own
    # box and the floor under it (flush with the box's bottom, so not an occluder)
    box_face = int(np.flatnonzero(scene.faces.centroid[:, 0] == 3.0)[0])   # x = 3 side of box 1
    out = g.successors(box_face, 1, kind="face")
    inside = g.successors(box_face, -1, kind="face")
    assert len(out) > len(inside) > 0
    body = VisibilityScene(scene).face_body
    own = body[inside] == body[box_face]
    assert np.all(own | (np.abs(scene.faces.centroid[inside, 2]) < 1e-12))
    assert set(np.unique(g.arc_type)) <= {"RR", "RD", "DR", "DD"}
    rr = g.arcs("RR")
    assert np.all((g.src[rr] < F) & (g.dst[rr] < F))
    dd = g.arcs("DD")
    assert np.all((g.src[dd] >= F) & (g.dst[dd] >= F) & (g.src_side[dd] == 0))
    assert g.connected(g.src[rr[:5]], g.src_side[rr[:5]], g.dst[rr[:5]]).all()


def test_from_point_visibility_matches_ray_casting():
    scene = boxes_in_room()
    vs = VisibilityScene(scene)
    p = np.array([1.0, 1.0, 1.5])
    pv = visible_from_point(vs, p)
    assert np.mean(pv.status == 0) > 0.9      # the rest are kept unproven (uncertain)
    w = pv.status == 0
    free = ~scene.raycaster.occluded(pv.witness[w, 0], pv.witness[w, 1], np.full(w.sum(), -1),
                                     np.where(pv.nodes[w] < vs.num_faces, pv.nodes[w], -1))
    assert free.all()
    # dense rays from the point: every face they reach first is in the set
    rng = np.random.default_rng(5)
    d = rng.normal(size=(20000, 3))
    hits = scene.raycaster.intersect(np.broadcast_to(p, d.shape), d)
    assert set(np.unique(hits.face[hits.hit])) <= set(pv.faces(vs.num_faces).tolist())


@pytest.mark.slow
def test_office_floor_one_room_pair_is_lossless():
    scene = office_floor(rooms_x=1, desks=False)
    g = build_graph(scene, GraphOptions(workers=2))
    check_witnesses(scene, g, caster=scene.raycaster)
    assert missed_visible_pairs(scene, g, per_pair=16) == []
    assert g.stats["density"] < 0.5


@pytest.mark.slow
def test_office_floor_4x2_rooms_is_lossless():
    scene = office_floor()          # 552 triangles, 260 faces, 520 wedges (16 min, 2 cores)
    assert scene.num_triangles == 552
    g = build_graph(scene, GraphOptions(workers=2))
    check_witnesses(scene, g, caster=scene.raycaster)
    assert missed_visible_pairs(scene, g, per_pair=24) == []


def test_worker_processes_give_the_same_graph():
    scene = occluder_cluster(8)
    one = build_graph(scene, GraphOptions(workers=1))
    two = build_graph(scene, GraphOptions(workers=2))
    assert one.stats["exact_tested"] >= 64          # the parallel path is taken
    for k in ("src", "dst", "src_side", "dst_side", "status", "witness"):
        assert np.array_equal(getattr(one, k), getattr(two, k))


@pytest.mark.slow
def test_office_floor_8x2_rooms_is_lossless():
    scene = office_floor(rooms_x=8)  # 1,032 triangles, 484 faces, 968 wedges (see validation/)
    assert scene.num_triangles == 1032
    g = build_graph(scene, GraphOptions(workers=2))
    check_witnesses(scene, g, caster=scene.raycaster)
    assert missed_visible_pairs(scene, g, per_pair=24) == []
    assert g.stats["uncertain"] < 0.03 * g.stats["side_rule_pairs"]
