"""Lossless occluder culling of the lit regions (:mod:`raypath.simulator.coverage.lit_regions`): the lit
polygons with and without the beam-box prefilter agree, with fewer clipping jobs; no
piece whose clipping leaves something is culled, even for needle-thin beams; the
Python and compiled culling kernels select the same pieces."""

import numpy as np
import pytest
import shapely

from raypath.physics.materials import get_material
from raypath.simulator.coverage import lit_regions as lr
from raypath.simulator.coverage.area import scene_pieces
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.coverage.tree import path_tree
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import box_mesh
from raypath.visibility import compiled


def _lit_both(scene, tx, height, rect, **orders):
    """Per group (LOS first): (types, polygons without culling, polygons with culling),
    and the stats of the runs without and with culling."""
    tx = np.asarray(tx, float)
    tree = path_tree(scene, tx, CoverageSolver(**orders).paths, "beam")
    g = tree.geometry
    pieces = scene_pieces(g)
    groups = [(np.zeros((1, 0), np.int64), np.zeros((1, 0), np.uint8), None)]
    groups += [grp for grp in tree.groups if grp[2] is not None]
    out, stats = [], ({}, {})
    for faces, types, images in groups:
        polys = [lr.lit_polygons(pieces, g.normal, g.offset, tx, faces, types, images, height,
                                 rect, g.scale, cull=cull, stats=st)[0]
                 for cull, st in zip((False, True), stats)]
        out.append((types, *polys))
    return out, stats


def _assert_same(groups):
    for _, off, on in groups:
        area = shapely.area(off)
        diff = shapely.area(shapely.symmetric_difference(off, on))
        assert np.all(diff <= 1e-9 * area + 1e-18), (diff.max(), area[np.argmax(diff)])
        assert np.array_equal(shapely.is_empty(off), shapely.is_empty(on))
        # the same shadows in the same order: the same coordinates
        assert np.all(shapely.equals_exact(off, on, tolerance=0.0) | shapely.is_empty(off))


def test_street_canyon_lit_polygons_identical_with_fewer_jobs():
    scene = load_scene("sionna:simple_street_canyon")
    groups, (off, on) = _lit_both(scene, [0.0, 0.0, 10.0], 1.5, (-90.0, -60.0, 90.0, 60.0),
                                  max_num_reflections=3)
    _assert_same(groups)
    assert sum(int((~shapely.is_empty(p)).sum()) for _, p, _ in groups) > 300
    assert off["occluder_jobs"] == off["occluder_jobs_unculled"] == on["occluder_jobs_unculled"]
    assert on["occluder_jobs"] < off["occluder_jobs"] / 4
    assert on["occluder_sets_unboxed"] == 0


def _random_boxes(seed, n=8):
    rng = np.random.default_rng(seed)
    objs = [MeshObject("ground", *box_mesh(np.array([-60.0, -60.0, -1.0]),
                                           np.array([60.0, 60.0, 0.0])),
                       get_material("itu_concrete"))]
    for k in range(n):
        c = rng.uniform(-40.0, 40.0, 2)
        half = rng.uniform(3.0, 9.0, 2)
        top = rng.uniform(4.0, 25.0)
        objs.append(MeshObject(f"b{k}", *box_mesh(np.array([*(c - half), 0.0]),
                                                  np.array([*(c + half), top])),
                               get_material("itu_glass" if k % 2 else "itu_brick")))
    return build_scene("boxes", objs)


@pytest.mark.parametrize("seed", [3, 11])
def test_random_boxes_with_transmissions_identical(seed):
    scene = _random_boxes(seed)
    groups, (off, on) = _lit_both(scene, [1.0, -2.0, 30.0], 2.0, (-55.0, -55.0, 55.0, 55.0),
                                  max_num_reflections=2, max_num_transmissions=1,
                                  max_depth=2)
    _assert_same(groups)
    transmitted = [np.any(types == 2, axis=1) & ~shapely.is_empty(p)
                   for types, p, _ in groups]
    assert sum(int(t.sum()) for t in transmitted) > 0      # a lit candidate with a T
    assert on["occluder_jobs"] < off["occluder_jobs"]


def _beams(rng, n_sets, margin):
    """Random beams as lit_polygons builds them, many through windows a few margins
    wide (their widened cones reach far behind the apex), with random mirror frames
    and ordering planes."""
    apex = np.column_stack([rng.uniform(-20, 20, n_sets), rng.uniform(-20, 20, n_sets),
                            rng.choice([-1.0, 1.0], n_sets) * rng.uniform(0.5, 30, n_sets) + 1.5])
    lo = rng.uniform(-30, 25, (n_sets, 2))
    kind = rng.integers(0, 3, (n_sets, 1))      # needle (a few margins), thin, wide
    size = np.where(kind == 0, rng.uniform(0, 3 * margin, (n_sets, 2)),
                    np.where(kind == 1, 10 ** rng.uniform(4, 6, (n_sets, 2)) * margin,
                             rng.uniform(0.1, 10.0, (n_sets, 2))))
    rect = np.concatenate([lo, lo + size], axis=1)
    cone = lr._cone_planes(apex, rect + np.array([-1, -1, 1, 1]) * margin, 1.5, margin)
    planes = np.zeros((n_sets, lr.MAX_PLANES, 4))
    planes[:, :5] = cone
    nplanes = rng.integers(5, 8, n_sets)
    for k in (5, 6):
        nn = rng.normal(size=(n_sets, 3))
        nn /= np.linalg.norm(nn, axis=1, keepdims=True)
        dd = np.einsum("ij,ij->i", nn, apex + rng.normal(0, 8, (n_sets, 3)))
        planes[:, k] = lr._half_space(nn, dd, apex, bool(k == 5), margin)
    n = rng.normal(size=(n_sets, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    mirror = rng.random(n_sets) < 0.7
    set_a = np.where(mirror[:, None, None], np.eye(3) - 2 * n[:, :, None] * n[:, None, :],
                     np.eye(3))
    set_b = np.where(mirror[:, None], rng.normal(0, 10, (n_sets, 3)), 0.0)
    return apex, planes, nplanes, set_a, set_b, kind[:, 0]


def _random_pieces(rng, n):
    centre = rng.uniform(-40, 40, (n, 3))
    verts = centre[:, None, :] + rng.normal(0, 4.0, (n, 4, 3)) * rng.uniform(0.01, 1, (n, 1, 1))
    verts[:, 3] = verts[:, 2]                  # triangles padded to 4
    return lr.Pieces(verts=verts, count=np.full(n, 3, np.int64), face=np.arange(n),
                     face_start=np.arange(n + 1))


def test_culling_keeps_every_piece_that_survives_clipping():
    """Exhaustive: every (set, piece) job whose clipping leaves a polygon is selected."""
    rng = np.random.default_rng(7)
    scale, margin = 100.0, lr.MARGIN * 100.0
    n_sets, n_q = (600, 1500) if compiled.ENABLED else (120, 300)      # Python: smaller
    apex, planes, nplanes, set_a, set_b, kind = _beams(rng, n_sets, margin)
    pieces = _random_pieces(rng, n_q)
    job_set = np.repeat(np.arange(n_sets), n_q)
    job_piece = np.tile(np.arange(n_q), n_sets)
    _, cnt = lr._run_jobs(pieces, job_piece, job_set, set_a, set_b, planes, nplanes,
                          apex, 1.5)
    survives = (cnt >= 3).reshape(n_sets, n_q)
    none = np.full(n_sets, -1, np.int64)
    selected = np.zeros((n_sets, n_q), bool)
    for s, q in lr._occluder_jobs(pieces, planes, nplanes, set_a, set_b, none, none, scale,
                                  True, stats := {}):
        selected[s, q] = True
    assert not np.any(survives & ~selected)
    for k in range(3):          # every kind of beam has pieces to keep
        assert survives[kind == k].sum() >= (10 if compiled.ENABLED else 1)
    assert selected[kind > 0].mean() < 0.1                   # and it does cull
    assert stats["occluder_jobs"] == selected.sum()
    assert 0 < stats["occluder_sets_unboxed"] <= np.sum(kind == 0)


def test_culling_kernels_python_equals_compiled(monkeypatch):
    rng = np.random.default_rng(5)
    scale, margin = 100.0, lr.MARGIN * 100.0
    apex, planes, nplanes, set_a, set_b, _ = _beams(rng, 60, margin)
    pieces = _random_pieces(rng, 120)
    own = rng.integers(-1, 120, 60)

    def jobs():
        return [np.concatenate(c) for c in zip(*lr._occluder_jobs(
            pieces, planes, nplanes, set_a, set_b, own, own[::-1].copy(), scale, True, None))]

    fast = jobs()
    monkeypatch.setattr(compiled, "ENABLED", False)
    python = jobs()
    assert all(np.array_equal(a, b) for a, b in zip(fast, python))
    assert len(fast[0]) > 0


def test_line_of_sight_without_pieces():
    """No scene pieces: the LOS region is the whole map, with or without culling."""
    empty = lr.Pieces(verts=np.zeros((0, 3, 3)), count=np.zeros(0, np.int64),
                      face=np.zeros(0, np.int64), face_start=np.zeros(1, np.int64))
    for cull in (False, True):
        polys, degenerate = lr.lit_polygons(empty, np.zeros((0, 3)), np.zeros(0),
                                            np.array([0.0, 0.0, 10.0]),
                                            np.zeros((1, 0), np.int64), np.zeros((1, 0), np.uint8),
                                            None, 1.5, (-5.0, -5.0, 5.0, 5.0), 10.0, cull=cull)
        assert not degenerate[0] and shapely.area(polys[0]) == pytest.approx(100.0)
