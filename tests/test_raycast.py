"""Embree ray casting against the brute-force float64 numpy intersector (same interface)."""

import numpy as np
import pytest

from raypath.simulator.io.scenes import load_scene
from raypath.visibility.raycast import RayCaster
from references.scene_builders import box, grid_plane, scene_of


def _edge_distance(caster, tri, points):
    """Distance of each point to the closest edge of its triangle."""
    c = caster.vertices[caster.triangles[tri]]
    best = np.full(len(points), np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        ab = c[:, b] - c[:, a]
        s = np.clip(np.einsum("ij,ij->i", points - c[:, a], ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(points - (c[:, a] + s[:, None] * ab), axis=1))
    return best


@pytest.fixture(scope="module")
def random_soup():
    rng = np.random.default_rng(7)
    centres = rng.uniform(-5, 5, (150, 3))
    corners = centres[:, None, :] + rng.normal(0, 0.8, (150, 3, 3))
    v = corners.reshape(-1, 3)
    t = np.arange(len(v)).reshape(-1, 3)
    return v, t


def test_random_rays_match_brute_force(random_soup):
    v, t = random_soup
    emb = RayCaster(v, t, backend="embree")
    ref = RayCaster(v, t, backend="numpy")
    rng = np.random.default_rng(11)
    o = rng.uniform(-8, 8, (3000, 3))
    d = rng.normal(size=(3000, 3))
    he, hr = emb.intersect(o, d), ref.intersect(o, d)
    agree = he.hit == hr.hit
    # float32 traversal may disagree only for rays passing within float32 precision of an edge
    dis = np.flatnonzero(~agree)
    for k in dis:
        h = he if he.hit[k] else hr
        p = h.points(o[[k]], d[[k]] / np.linalg.norm(d[k]))
        assert _edge_distance(ref, h.triangle[[k]], p)[0] < 1e-5
    assert agree.mean() > 0.999
    both = he.hit & hr.hit
    same_tri = both & (he.triangle == hr.triangle)
    assert same_tri.sum() > 0.99 * both.sum()
    np.testing.assert_allclose(he.distance[same_tri], hr.distance[same_tri], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(he.u[same_tri], hr.u[same_tri], atol=1e-10)
    # a different triangle at the same distance is a tie at a shared point; otherwise float32
    other = both & ~same_tri
    np.testing.assert_allclose(he.distance[other], hr.distance[other], rtol=1e-5)
    assert he.hit.sum() > 300  # the test is not vacuous


def test_occlusion_matches_brute_force(random_soup):
    v, t = random_soup
    emb = RayCaster(v, t, backend="embree")
    ref = RayCaster(v, t, backend="numpy")
    rng = np.random.default_rng(3)
    p, q = rng.uniform(-6, 6, (2000, 3)), rng.uniform(-6, 6, (2000, 3))
    oe, orf = emb.occluded(p, q), ref.occluded(p, q)
    assert 0.2 < orf.mean() < 0.95
    assert (oe == orf).mean() > 0.999


def test_rays_through_shared_edges_and_vertices_hit():
    # a subdivided plane: rays aimed exactly at shared edges and shared vertices must hit
    v, t = grid_plane(8, size=4.0)
    for backend in ("embree", "numpy"):
        rc = RayCaster(v, t, backend=backend)
        xs = np.linspace(0.5, 3.5, 7)
        gx, gy = np.meshgrid(xs, xs)
        vertices = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)      # 6 triangles meet
        edges = vertices + [0.25, 0.0, 0.0]                                       # shared edges
        diagonals = vertices + [0.25, 0.25, 0.0]                                  # diagonal edges
        targets = np.vstack([vertices, edges, diagonals])
        origins = targets + [0.3, -0.2, 2.0]
        hits = rc.intersect(origins, targets - origins)
        assert hits.hit.all(), backend
        np.testing.assert_allclose(hits.distance, np.linalg.norm(targets - origins, axis=1),
                                   rtol=1e-12)
        np.testing.assert_allclose(hits.points(origins, (targets - origins) / hits.distance[:, None]),
                                   targets, atol=1e-12)


def test_grazing_rays_along_a_face_and_past_an_edge():
    s = scene_of(box([0, 0, 0], [1, 1, 1]))
    rc = s.raycaster
    # a ray travelling in the plane of the top face misses or hits only at the far side wall
    o = np.array([[-1.0, 0.5, 1.0 + 1e-9], [-1.0, 0.5, 1.0 - 1e-9]])
    hits = rc.intersect(o, [[1, 0, 0], [1, 0, 0]])
    assert not hits.hit[0]
    assert hits.hit[1] and hits.distance[1] == pytest.approx(1.0)
    # a segment just above the box is free, just below it is blocked
    assert not rc.occluded([[-1, 0.5, 1 + 1e-6]], [[2, 0.5, 1 + 1e-6]])[0]
    assert rc.occluded([[-1, 0.5, 1 - 1e-6]], [[2, 0.5, 1 - 1e-6]])[0]


def test_occlusion_excludes_end_faces():
    s = scene_of(box([0, 0, 0], [1, 1, 1]), box([3, 0, 0], [4, 1, 1]))
    rc = s.raycaster
    # points on the facing sides of the two boxes see each other, at grazing angles too
    f1 = rc.intersect([[-1, 0.5, 0.5]], [[1, 0, 0]])
    p = np.array([[1.0, 0.5, 0.5], [1.0, 0.999999, 0.5], [1.0, 0.2, 0.7]])
    q = np.array([[3.0, 0.5, 0.5], [3.0, 0.0, 0.5], [3.0, 0.9, 0.1]])
    face_p = rc.intersect(p - [1e-3, 0, 0], [[1, 0, 0]] * 3).face
    face_q = rc.intersect(q + [1e-3, 0, 0], [[-1, 0, 0]] * 3).face
    assert not rc.occluded(p, q, face_p, face_q).any()
    # through the first box: blocked
    assert rc.occluded([[-0.5, 0.5, 0.5]], [[3.0, 0.5, 0.5]], [-1], face_q[:1])[0]
    assert f1.hit[0]


def test_empty_range_and_bad_input():
    s = scene_of(box([0, 0, 0], [1, 1, 1]))
    rc = s.raycaster
    assert not rc.intersect([[0.5, 0.5, -1]], [[0, 0, 1]], t_max=0.5).hit[0]
    assert rc.intersect([[0.5, 0.5, -1]], [[0, 0, 1]], t_min=1.5).distance[0] == pytest.approx(2.0)
    assert not rc.occluded([[0.5, 0.5, 0.5]], [[0.5, 0.5, 0.5]])[0]
    with pytest.raises(ValueError):
        rc.intersect([[0, 0, 0]], [[0, 0, 0]])
    with pytest.raises(ValueError):
        rc.intersect([[np.nan, 0, 0]], [[0, 0, 1]])
    with pytest.raises(ValueError):
        RayCaster(np.zeros((3, 3)), np.array([[0, 1, 2]]), backend="optix")


def test_street_canyon_backends_agree():
    s = load_scene("street_canyon")
    emb = s.raycaster
    ref = RayCaster(s.vertices, s.triangles, s.faces.triangle_face, backend="numpy")
    rng = np.random.default_rng(5)
    o = np.column_stack([rng.uniform(-90, 90, 2000), rng.uniform(-40, 40, 2000),
                         rng.uniform(0.5, 50, 2000)])
    d = rng.normal(size=(2000, 3))
    he, hr = emb.intersect(o, d), ref.intersect(o, d)
    assert (he.hit == hr.hit).mean() > 0.999
    both = he.hit & hr.hit
    np.testing.assert_allclose(he.distance[both], hr.distance[both], rtol=1e-9)
    # building floors lie on the ground plane: a different face is a tie between coplanar faces
    other = both & (he.face != hr.face)
    np.testing.assert_allclose(np.abs(s.faces.normal[he.face[other]] @ [0, 0, 1]), 1.0)
    np.testing.assert_allclose(he.points(o, d / np.linalg.norm(d, axis=1)[:, None])[other, 2], 0,
                               atol=1e-9)
