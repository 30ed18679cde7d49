"""Exact pair visibility: witnesses, line-space proofs and the degenerate-input rules."""

from __future__ import annotations

import numpy as np

from raypath.simulator.scene.shapes import quad_mesh
from raypath.visibility.exact import (ExactOptions, Halfspace, Status, VisibilityScene,
                                      pair_visibility, point_visibility)
from references.scene_builders import box, scene_of
from references.visibility_scenes import (closed_slit, crossing_planes, nearly_coplanar,
                                          numpy_caster, slit, wall_with_window)


def _free(scene, seg, fa=-1, fb=-1):
    return not numpy_caster(scene).occluded(seg[:1], seg[1:], [fa], [fb])[0]


def _crossing(seg, y=0.0):
    p, q = seg
    t = (y - p[1]) / (q[1] - p[1])
    return p + t * (q - p)


def test_slit_of_0_1_mm_is_found_in_line_space():
    scene = slit(1e-4)
    vs = VisibilityScene(scene)
    # the plates face each other on their back sides (normals point away from the slit)
    v = pair_visibility(vs, 0, -1, 1, -1)
    assert v.status == Status.VISIBLE
    assert v.cells > 0, "found by the line-space search, not by luck of sampling"
    x = _crossing(v.witness)
    assert abs(x[2] - 0.3137) < 0.5e-4
    assert _free(scene, v.witness, 0, 1)


def test_overlapping_walls_are_proven_opaque():
    v = pair_visibility(VisibilityScene(closed_slit(1e-4)), 0, -1, 1, -1)
    assert v.status == Status.INVISIBLE_PROVEN
    assert v.witness is None and v.cells > 0


def test_window_witness_passes_through_the_window():
    scene = wall_with_window(0.05)
    v = pair_visibility(VisibilityScene(scene), 0, -1, 1, -1)
    assert v.status == Status.VISIBLE
    x = _crossing(v.witness)
    assert abs(x[0] - 2.0) < 0.025 and abs(x[2] - 1.5) < 0.025
    assert _free(scene, v.witness, 0, 1)


def test_the_wrong_sides_are_ruled_out():
    vs = VisibilityScene(wall_with_window())
    for sa, sb in ((1, 1), (1, -1), (-1, 1)):
        assert pair_visibility(vs, 0, sa, 1, sb).status == Status.INVISIBLE_RULE


def test_a_face_and_a_wedge_never_see_themselves():
    vs = VisibilityScene(wall_with_window())
    assert pair_visibility(vs, 0, 1, 0, -1).status == Status.INVISIBLE_RULE
    w = vs.num_faces
    assert pair_visibility(vs, w, 0, w, 0).status == Status.INVISIBLE_RULE


def test_coplanar_faces_do_not_see_each_other_but_a_tilt_of_1e_6_does():
    scene = nearly_coplanar(1e-6)
    vs = VisibilityScene(scene)
    for sa in (1, -1):
        for sb in (1, -1):
            assert pair_visibility(vs, 0, sa, 2, sb).status == Status.INVISIBLE_RULE
    v = pair_visibility(vs, 0, 1, 1, 1)
    assert v.status == Status.VISIBLE and _free(scene, v.witness, 0, 1)
    # the tilted plate is seen only from the side it tilts towards
    assert pair_visibility(vs, 0, -1, 1, -1).status == Status.INVISIBLE_RULE


def test_shared_edges_concave_corner_sees_convex_does_not():
    room = box([0, 0, 0], [4, 4, 3], inward=True)
    scene = scene_of(room)
    vs = VisibilityScene(scene)
    # faces of a closed box are oriented outward: the inside is side -1 of every face
    floor = int(np.argmin(scene.faces.centroid[:, 2]))
    wall = int(np.argmin(scene.faces.centroid[:, 0]))
    inside = pair_visibility(vs, floor, -1, wall, -1)
    assert inside.status == Status.VISIBLE                  # concave corner (inside)
    assert _free(scene, inside.witness, floor, wall)
    for sa, sb in ((1, 1), (1, -1), (-1, 1)):               # across the convex corner
        assert pair_visibility(vs, floor, sa, wall, sb).status == Status.INVISIBLE_RULE


def test_a_wedge_does_not_see_its_own_faces():
    scene = scene_of(box([0, 0, 0], [1, 1, 1]))
    vs = VisibilityScene(scene)
    for w in range(len(scene.wedges)):
        for f in (scene.wedges.face0[w], scene.wedges.facen[w]):
            for s in (1, -1):
                assert pair_visibility(vs, vs.num_faces + w, 0, int(f), s).status == \
                    Status.INVISIBLE_RULE


def test_flush_occluder_is_not_an_occluder():
    # a plate on the floor, flush with it: the floor still sees the ceiling everywhere
    floor = quad_mesh(np.array([[0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]], float))
    ceiling = quad_mesh(np.array([[0, 0, 3], [0, 4, 3], [4, 4, 3], [4, 0, 3]], float))
    mat = quad_mesh(np.array([[1, 1, 0], [3, 1, 0], [3, 3, 0], [1, 3, 0]], float))
    scene = scene_of(floor, ceiling, mat)
    vs = VisibilityScene(scene)
    f_floor, f_ceiling = int(np.argmin(scene.faces.centroid[:, 2])), int(
        np.argmax(scene.faces.centroid[:, 2]))
    assert scene.faces.normal[f_floor][2] == 1.0 and scene.faces.normal[f_ceiling][2] == -1.0
    subs = vs.subpairs(f_floor, 1, f_ceiling, 1)
    assert subs
    assert vs.occluders(subs[0], (f_floor, f_ceiling)) == []
    assert pair_visibility(vs, f_floor, 1, f_ceiling, 1).status == Status.VISIBLE


def test_planes_cutting_each_other_are_split_not_clipped():
    scene = crossing_planes()
    vs = VisibilityScene(scene)
    # face 2 (tilted, cutting through face 0's plane) is seen from both sides of face 0
    seen = {sa: pair_visibility(vs, 0, sa, 2, sb).status
            for sa in (1, -1) for sb in (1,)}
    seen_other = {sa: pair_visibility(vs, 0, sa, 2, -1).status for sa in (1, -1)}
    for sa in (1, -1):
        assert Status.VISIBLE in (seen[sa], seen_other[sa])


def test_plane_signs_near_zero_are_exact():
    h = Halfspace(normal=np.array([0.0, 0.0, 1.0]), offset=0.0,
                  points=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    s, _ = h.classify(np.array([[0.3, 0.2, 1e-300], [0.3, 0.2, -1e-300], [5.0, 7.0, 0.0]]), 1e-9)
    assert s.tolist() == [1, -1, 0]


def test_point_visibility_behind_a_wall_and_in_a_plane():
    scene = closed_slit(1e-4)
    vs = VisibilityScene(scene)
    front = np.array([1.0, -1.5, 0.5])     # on the far side of plate 0 (its normal side)
    between = np.array([1.0, -0.5, 0.5])   # between plate 0 and the screen
    v = point_visibility(vs, between, 0)
    assert v.status == Status.VISIBLE and _free(scene, v.witness, -1, 0)
    assert point_visibility(vs, between, 1).status == Status.INVISIBLE_PROVEN
    assert point_visibility(vs, front, 1).status == Status.INVISIBLE_PROVEN
    assert point_visibility(vs, np.array([1.0, -1.0, 0.2]), 0).status == Status.INVISIBLE_RULE


def test_uncertain_verdicts_are_kept_by_a_lossless_consumer():
    scene = closed_slit(1e-4)
    vs = VisibilityScene(scene, ExactOptions(max_cells=0, samples=1))
    v = pair_visibility(vs, 0, -1, 1, -1)
    assert v.status == Status.UNCERTAIN and v.visible and not v.proven


def test_double_description_split_keeps_the_whole_cell():
    """Every point of a split cell lies in one of the two children (no generator lost)."""
    from scipy.optimize import linprog

    import raypath.visibility.exact as ex

    def in_cone(G, x):
        r = linprog(np.zeros(len(G)), A_eq=G.T, b_eq=x, bounds=[(0, None)] * len(G),
                    method="highs")
        return r.status == 0

    rng = np.random.default_rng(0)
    prover = ex._Prover.__new__(ex._Prover)
    prover.opt = ExactOptions()
    checked = 0
    for _ in range(12):
        la = rng.uniform(-0.3, 0.3, (4, 3))
        la[:, 2] = -0.4
        lb = rng.uniform(-0.3, 0.3, (3, 3))
        lb[:, 2] = 0.4
        gens, facets, rank = ex._root_cone(la, lb, 1e-10)
        cell = ex._Cell(gens, np.zeros((len(gens), 2), bool), facets, rank)
        for level in range(2):
            h = rng.normal(size=6)
            v = cell.gens @ h
            pos, neg = v > 1e-10, v < -1e-10
            if not (pos.any() and neg.any()):
                continue
            kids = prover._split(cell, v, pos, neg, level)
            # the parent's generators and the crossings of every pair are in a child
            P, N = np.flatnonzero(pos), np.flatnonzero(neg)
            cross = [v[i] * cell.gens[j] - v[j] * cell.gens[i] for i in P for j in N]
            for x, child in ([(cell.gens[i], kids[0]) for i in P]
                             + [(cell.gens[j], kids[1]) for j in N]
                             + [(c / np.linalg.norm(c), kids[0]) for c in cross]
                             + [(c / np.linalg.norm(c), kids[1]) for c in cross]):
                assert in_cone(child.gens, x)
                checked += 1
            cell = kids[0]
    assert checked > 200


def test_thin_cone_regression_corridor_sees_the_wall_end_in_a_notch():
    """Office floor: the corridor floor sees, through a 0.1 x 0.05 m notch, the end
    face of a corridor wall; the two touch along a line, so the vertex-line cone is
    thin. A split that trusted distance-thresholded facet incidences lost part of
    the cell and 'proved' this pair invisible."""
    from references.visibility_scenes import office_floor

    scene = office_floor()
    vs = VisibilityScene(scene)
    c, n = scene.faces.centroid, scene.faces.normal
    floor = int(np.argmax(np.where((n[:, 2] == 1.0) & (c[:, 2] == 0.0), scene.faces.area, 0)))
    end = int(np.flatnonzero(np.all(np.isclose(c, [4.95, 4.0, 1.5]), axis=1) & (n[:, 0] == 1.0))[0])
    v = pair_visibility(vs, floor, 1, end, 1, samples=0)   # the proof alone, no sampling
    assert v.status == Status.VISIBLE
    assert _free(scene, v.witness, floor, end)


# ------------------------------------------------------- degenerate classes (uncertain before)
def _pillars(slit: float | None):
    """Two 1 m pillars whose vertical edges at (1, 1) and (4, 0) are parallel (all segments
    between them lie in one vertical plane), with a wall at x = 2.5 between them; with
    ``slit`` the wall has a horizontal slit of that width at z = 1.3137 (off mid-height, so
    that symmetric samples do not find it by luck)."""
    parts = [box([0, 0, 0], [1, 1, 3]), box([4, -1, 0], [5, 0, 3])]
    z0 = 1.3137
    spans = [(-1.0, 4.0)] if slit is None else [(-1.0, z0 - slit / 2), (z0 + slit / 2, 4.0)]
    for lo, hi in spans:
        parts.append(quad_mesh(np.array([[2.5, -3, lo], [2.5, 3, lo], [2.5, 3, hi],
                                         [2.5, -3, hi]], float)))
    scene = scene_of(*parts)
    W = scene.wedges
    vertical = np.abs(W.end[:, 2] - W.start[:, 2]) > 1
    a = int(np.flatnonzero(vertical & np.all(np.isclose(W.start[:, :2], [1, 1]), axis=1))[0])
    b = int(np.flatnonzero(vertical & np.all(np.isclose(W.start[:, :2], [4, 0]), axis=1))[0])
    return scene, len(scene.faces) + a, len(scene.faces) + b


def test_parallel_edges_behind_a_wall_are_proven_in_2d():
    scene, a, b = _pillars(None)
    v = pair_visibility(VisibilityScene(scene), a, 0, b, 0)
    assert v.status == Status.INVISIBLE_PROVEN      # was UNCERTAIN (flat, never proven)


def test_parallel_edges_see_each_other_through_a_slit_found_in_2d():
    scene, a, b = _pillars(1e-4)
    v = pair_visibility(VisibilityScene(scene), a, 0, b, 0, samples=0)
    assert v.status == Status.VISIBLE
    p, q = v.witness
    x = p + (2.5 - p[0]) / (q[0] - p[0]) * (q - p)
    assert abs(x[2] - 1.3137) < 0.5e-4
    assert _free(scene, v.witness)


def test_a_point_and_an_edge_are_decided_in_2d():
    p = np.array([1.5, 2.0, 1.0])      # sees the edge only through the slit, if any
    scene, _, b = _pillars(None)
    assert point_visibility(VisibilityScene(scene), p, b).status == Status.INVISIBLE_PROVEN
    scene, _, b = _pillars(1e-4)
    v = point_visibility(VisibilityScene(scene), p, b)
    assert v.status == Status.VISIBLE and _free(scene, v.witness)


def test_a_wedge_lying_on_an_occluder_plane_is_not_blocked_by_it():
    """A box on a floor: its bottom edges lie in the floor's plane. Every segment from
    such an edge touches the floor at its start only; the floor must not block it (it
    did: all those lines graze the floor's boundary, a closed-cone inclusion)."""
    floor = quad_mesh(np.array([[-3, -3, 0], [6, -3, 0], [6, 6, 0], [-3, 6, 0]], float))
    wall = quad_mesh(np.array([[3, -1, 0.5], [3, 2, 0.5], [3, 2, 2.5], [3, -1, 2.5]], float))
    scene = scene_of(floor, box([0, 0, 0], [1, 1, 1]), wall)
    vs = VisibilityScene(scene)
    W = scene.wedges
    edge = int(np.flatnonzero(np.all(np.isclose(W.start[:, [0, 2]], [1, 0]), axis=1)
                              & np.all(np.isclose(W.end[:, [0, 2]], [1, 0]), axis=1))[0])
    wall_face = int(np.argmax(scene.faces.centroid[:, 0]))
    node = vs.num_faces + edge
    side = -1 if scene.faces.normal[wall_face][0] > 0 else 1
    for sp in vs.subpairs(node, 0, wall_face, side):
        occ = vs.occluders(sp, vs.node_faces(node) + (wall_face,))
        assert not any(np.all(np.abs(o[:, 2]) < 1e-12) for o in occ), "the floor occludes"
    v = pair_visibility(vs, node, 0, wall_face, side, samples=0)
    assert v.status == Status.VISIBLE and _free(scene, v.witness, -1, wall_face)


def test_open_cells_without_real_lines_are_recognised():
    import raypath.visibility.exact as ex

    rng = np.random.default_rng(4)
    a = rng.uniform(-0.3, 0.3, (3, 3)) + [0, 0, -0.4]
    b = rng.uniform(-0.3, 0.3, (3, 3)) + [0, 0, 0.4]
    gens = ex._vertex_lines(a, b)
    assert not ex._no_interior_real_line(gens, 1e-10)       # the lines from a to b are real
    # a small cone around a vector off the quadric (d . m > 0) holds no real line
    x0 = np.array([1.0, 0, 0, 0.5, 0, 0])
    cone = x0 + 0.01 * rng.normal(size=(8, 6))
    assert ex._no_interior_real_line(cone, 1e-10)
    assert not ex._no_interior_real_line(np.concatenate([cone, gens]), 1e-10)   # mixed signs
