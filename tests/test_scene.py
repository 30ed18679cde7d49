"""Scene building: face merging, wedge extraction, orientation, hashing, bad geometry."""

import numpy as np
import pytest

from raypath.physics.materials import get_material
from raypath.simulator.errors import SceneError
from raypath.simulator.scene.model import MeshObject, SceneLimits, build_scene
from references.scene_builders import box, grid_plane, scene_of, subdivided_box


def test_box_has_six_faces_and_twelve_convex_wedges():
    s = scene_of(box([0, 0, 0], [2, 3, 4]))
    assert len(s.faces) == 6
    assert len(s.wedges) == 12
    np.testing.assert_allclose(s.wedges.n, 1.5)
    # every face normal points outward: from the box centre to the face centroid
    outward = np.einsum("ij,ij->i", s.faces.normal, s.faces.centroid - [1, 1.5, 2])
    assert np.all(outward > 0)
    np.testing.assert_allclose(sorted(s.faces.area), sorted([6, 6, 8, 8, 12, 12]))


def test_subdivided_plane_is_one_face():
    s = scene_of(grid_plane(7))
    assert s.num_triangles == 98
    assert len(s.faces) == 1
    assert s.faces.area[0] == pytest.approx(1.0)
    (outer,) = s.faces.boundary[0]
    assert len(outer) == 28  # 7 segments per side
    (piece,) = s.faces.convex_pieces[0]  # the whole square is one convex piece
    # free edges of an open plane: four half-plane wedges after merging collinear segments
    assert len(s.wedges) == 4
    np.testing.assert_allclose(s.wedges.n, 2.0)
    np.testing.assert_allclose(sorted(s.wedges.length), [1, 1, 1, 1])


def test_subdivided_box_merges_faces_and_wedge_segments():
    s = scene_of(subdivided_box(4))
    assert len(s.faces) == 6
    assert len(s.wedges) == 12
    np.testing.assert_allclose(s.wedges.length, 1.0)
    np.testing.assert_allclose(s.wedges.n, 1.5)


def test_wedge_orientation_convention():
    s = scene_of(box([0, 0, 0], [1, 1, 1]))
    w = s.wedges
    # n0 = e x t0, both normals point into the exterior sector (outward on a box)
    np.testing.assert_allclose(np.cross(w.direction, w.t0), w.n0, atol=1e-12)
    for k in range(len(w)):
        assert w.n0[k] @ s.faces.normal[w.face0[k]] == pytest.approx(1.0)
        assert w.nn[k] @ s.faces.normal[w.facen[k]] == pytest.approx(1.0)
        # rotating t0 by n*pi about e gives tn
        ang = w.n[k] * np.pi
        rot = np.cos(ang) * w.t0[k] + np.sin(ang) * np.cross(w.direction[k], w.t0[k])
        np.testing.assert_allclose(rot, w.tn[k], atol=1e-12)


def test_room_seen_from_inside_has_no_wedges():
    v, t = box([0, 0, 0], [5, 5, 3], inward=True)
    room = build_scene("room", [MeshObject("room", v, t, get_material("itu_concrete"),
                                           inward=True)])
    assert len(room.faces) == 6 and len(room.wedges) == 0
    inward = np.einsum("ij,ij->i", room.faces.normal, [2.5, 2.5, 1.5] - room.faces.centroid)
    assert np.all(inward > 0)


def test_open_sheet_crease_gives_both_sides():
    # two rectangles meeting at 90 degrees (Sionna's simple_wedge): the 270 degree side diffracts
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1], [0, 1, 0], [1, 1, 0]], float)
    t = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5], [0, 5, 1]])
    s = scene_of((v, t))
    n = s.wedges.n
    assert np.sum(np.isclose(n, 1.5)) == 1
    assert np.sum(np.isclose(n, 2.0)) == 6


def test_concave_edge_is_not_a_wedge():
    # L-shaped solid: one concave edge (exterior 90 degrees) among convex ones
    a = box([0, 0, 0], [2, 1, 1])
    b = box([0, 1, 0], [1, 2, 1])
    s = scene_of(a, b)
    assert np.all(s.wedges.n > 1.0)


def test_coplanar_different_materials_stay_separate_faces():
    v, t = grid_plane(2)
    # squares 0-1 (triangles 0, 1, 4, 5) in concrete, squares 2-3 in glass
    objs = [MeshObject("a", v, t[[0, 1, 4, 5]], get_material("itu_concrete")),
            MeshObject("b", v, t[[2, 3, 6, 7]], get_material("itu_glass"))]
    s = build_scene("two", objs)
    assert len(s.faces) == 2
    # the seam is flat (n = 1): not a diffracting wedge
    assert np.all(s.wedges.n == pytest.approx(2.0))


def test_inconsistent_winding_is_repaired():
    v, t = box([0, 0, 0], [1, 1, 1])
    t = t.copy()
    t[[1, 4, 7]] = t[[1, 4, 7]][:, [0, 2, 1]]
    s = scene_of((v, t))
    assert any("flipped 3" in w for w in s.warnings)
    assert len(s.faces) == 6 and len(s.wedges) == 12
    outward = np.einsum("ij,ij->i", s.faces.normal, s.faces.centroid - 0.5)
    assert np.all(outward > 0)


def test_inverted_closed_body_is_turned_outward():
    v, t = box([0, 0, 0], [1, 1, 1])
    s = scene_of((v, t[:, [0, 2, 1]]))
    assert s.stats["flipped"] == 12
    assert len(s.wedges) == 12


def test_degenerate_and_duplicate_triangles_removed_with_counts():
    v, t = box([0, 0, 0], [1, 1, 1])
    v = np.vstack([v, [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]]])
    extra = np.array([[0, 1, 1], [8, 9, 0], t[0], t[3][[0, 2, 1]]])
    s = scene_of((v, np.vstack([t, extra])))
    assert s.num_triangles == 12
    assert s.stats["degenerate_removed"] == 2 and s.stats["duplicates_removed"] == 2
    assert any("zero-area" in w for w in s.warnings)
    assert any("duplicate" in w for w in s.warnings)
    # source_triangle maps back to the file order
    assert list(s.source_triangle) == list(range(12))


def test_non_manifold_edge_is_handled():
    # three half-planes sharing one edge (a T junction of sheets)
    v = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0]], float)
    t = np.array([[0, 2, 1], [0, 1, 3], [0, 1, 4]])
    s = scene_of((v, t))
    assert s.stats["non_manifold_edges"] == 1
    # handled, so a fact of the scene (stats), not a warning on every run
    assert not any("non-manifold" in w for w in s.warnings)
    # sectors around the shared edge: 90, 90 and 180 degrees: none wider than pi
    shared = np.isclose(s.wedges.start[:, :2], 0).all(1) & np.isclose(s.wedges.end[:, :2], 0).all(1)
    assert not shared.any()


def test_content_hash_is_stable_and_sensitive():
    a = scene_of(box([0, 0, 0], [1, 1, 1]))
    b = scene_of(box([0, 0, 0], [1, 1, 1]), name="other name")
    c = scene_of(box([0, 0, 0], [1, 1, 1.001]))
    d = scene_of(box([0, 0, 0], [1, 1, 1]), material="itu_glass")
    assert a.content_hash == b.content_hash
    assert len({a.content_hash, c.content_hash, d.content_hash}) == 3
    e = build_scene("t", [MeshObject("o", *box([0, 0, 0], [1, 1, 1]),
                                     get_material("itu_concrete", thickness_m=0.3))])
    assert e.content_hash != a.content_hash


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_coordinates_rejected(bad):
    v, t = box([0, 0, 0], [1, 1, 1])
    v = v.copy()
    v[3, 1] = bad
    with pytest.raises(SceneError, match="NaN or infinite"):
        scene_of((v, t))


def test_absurd_sizes_rejected():
    v, t = box([0, 0, 0], [1, 1, 1])
    with pytest.raises(SceneError, match="max_extent_m"):
        scene_of((v * 1e7, t))
    with pytest.raises(SceneError, match="min_extent_m"):
        scene_of((v * 1e-9, t))
    with pytest.raises(SceneError, match="max_triangles"):
        scene_of((v, t), limits=SceneLimits(max_triangles=5))
    with pytest.raises(SceneError, match="out of range"):
        scene_of((v, t + 8))
    with pytest.raises(SceneError, match="no triangles"):
        scene_of((v, np.zeros((0, 3), int)))
    with pytest.raises(SceneError, match="degenerate"):
        scene_of((v, np.array([[0, 0, 1]])))


@pytest.mark.parametrize("size", [1e-3, 1e5])
def test_tiny_and_huge_scenes(size):
    s = scene_of(subdivided_box(2, hi=(size, size, size)))
    assert len(s.faces) == 6 and len(s.wedges) == 12
    hits = s.raycaster.intersect([[size / 2, size / 2, -size]], [[0, 0, 1]])
    assert hits.hit[0] and hits.distance[0] == pytest.approx(size, rel=1e-12)


def test_scene_far_from_origin():
    # projected (UTM-like) coordinates: float32 traversal is centred, results refined in float64
    shift = np.array([5.0e5, 4.2e6, 100.0])
    v, t = box([0, 0, 0], [10, 10, 10])
    s = scene_of((v + shift, t))
    o = shift + [5, 5, -3]
    hits = s.raycaster.intersect([o], [[0, 0, 1]])
    assert hits.hit[0] and hits.distance[0] == pytest.approx(3.0, abs=1e-9)
