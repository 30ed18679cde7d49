"""Compiled kernels of the exact visibility test equal their Python source, and a graph
built with them equals one built without them."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from raypath.visibility import compiled, kernels
from raypath.visibility.graph import build_graph
from references.visibility_scenes import boxes_in_room, occluder_cluster

needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba not installed")


def _both(kernel, *args):
    return kernel(*args), kernel.py_func(*args)


def _equal(x, y):
    if isinstance(x, tuple):
        return all(_equal(a, b) for a, b in zip(x, y))
    return np.array_equal(np.asarray(x), np.asarray(y))


@needs_numba
def test_clip_occluders_compiled_equals_python():
    rng = np.random.default_rng(0)
    polys = np.zeros((40, 5, 3))
    counts = rng.integers(3, 6, 40)
    for i, k in enumerate(counts):
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        c, u, w = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        polys[i, :k] = c + np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w
    planes = np.array([[1.0, 0, 0, -2.0], [0, 1.0, 0, -2.0]])
    na, nb = np.array([0, 0, 1.0]), np.array([0, 0, -1.0])
    pa, pb = np.array([[0, 0, -1.5], [1, 0, -1.5]]), np.array([[0, 0, 1.5], [0, 1, 1.5]])
    got, ref = _both(kernels.clip_occluders, polys, counts, np.arange(40), planes, na, -1.5, nb,
                     -1.5, 1e-9, pa, pb)
    assert got[0].any() and _equal(got, ref)


@needs_numba
def test_cell_candidates_and_ray_hits_compiled_equal_python():
    rng = np.random.default_rng(1)
    pts, piece = rng.normal(size=(6, 3)), rng.normal(size=(4, 3))
    G, C = rng.normal(size=(6, 3, 3)), rng.normal(size=(6, 3)) - 3.0
    outs = []
    for fn in (kernels.cell_candidates, kernels.cell_candidates.py_func):
        a, b = np.zeros((5, 3)), np.zeros((5, 3))
        outs.append((fn(pts, piece, G, C, 4, True, a, b, 0), a, b))
    assert outs[0][0] > 0 and _equal(outs[0], outs[1])
    o, d = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    tri = rng.normal(size=(30, 3, 3))
    args = (o, d, np.zeros(50), np.full(50, 10.0), tri[:, 0], tri[:, 1] - tri[:, 0],
            tri[:, 2] - tri[:, 0])
    got, ref = _both(kernels.closest_hits, *args)
    assert (got[1] >= 0).any() and _equal(got, ref)


@needs_numba
def test_adjacency_counts_packed_equal_plain_and_python():
    rng = np.random.default_rng(2)
    tight = rng.random((30, 77)) < 0.3
    P, N = np.arange(0, 30, 2), np.arange(1, 30, 2)
    words = np.packbits(tight, axis=1)
    words = np.concatenate([words, np.zeros((30, -words.shape[1] % 8), np.uint8)], axis=1)
    words = np.ascontiguousarray(words).view(np.uint64)
    plain = kernels.candidate_adjacent_pairs(tight, P, N, 8)
    packed, packed_py = _both(kernels.candidate_adjacent_pairs_packed, words, P, N, 8)
    assert len(plain[0]) and _equal(plain, packed) and _equal(packed, packed_py)


def test_small_hull_planes_are_the_hull_facets():
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(8, 3))
    planes, flat = compiled.use(kernels.hull_planes_small)(pts, 1e-12)
    assert not flat
    eq = ConvexHull(pts).equations
    # every qhull facet is one of ours and every one of ours supports the hull
    assert all(np.min(np.linalg.norm(planes - e, axis=1)) < 1e-9 for e in eq)
    assert np.all(pts @ planes[:, :3].T + planes[:, 3] <= 1e-12)
    flat_pts = np.column_stack([rng.normal(size=(6, 2)), np.zeros(6)])
    assert compiled.use(kernels.hull_planes_small)(flat_pts, 1e-9)[1]


@pytest.mark.parametrize("make", [lambda: occluder_cluster(6), boxes_in_room])
def test_graph_is_identical_with_and_without_compiled_kernels(make, monkeypatch):
    scene = make()
    fast = build_graph(scene)
    monkeypatch.setattr(compiled, "ENABLED", False)
    slow = build_graph(scene)
    for k in ("src", "dst", "src_side", "dst_side", "status"):
        assert np.array_equal(getattr(fast, k), getattr(slow, k)), k
    assert np.allclose(fast.witness, slow.witness, rtol=0, atol=1e-12 * scene.scale)
    assert fast.stats["uncertain_reasons"] == slow.stats["uncertain_reasons"]
