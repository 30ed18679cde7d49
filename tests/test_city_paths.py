"""Per-scene pruning on city cut-outs is lossless: the "visible" pruning (the
transmitter's root faces by their lit parts, then beam pruning) gives the path set of
the beam-pruned tree on cut-outs of Sionna's etoile and munich, at depth 2 with one
edge diffraction and at depth 4 with two transmissions (paths that cross a building
and reflect inside it)."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.simulator.interactions import InteractionType
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from references.scene_builders import cut_out

T, R = int(InteractionType.TRANSMISSION), int(InteractionType.REFLECTION)

CASES = [  # scene, cut-out (x0, y0, x1, y1), reflections, transmissions, depth, diffractions
    ("etoile", (-200, 0, -120, 80), 2, 0, 2, 1),
    pytest.param("munich", (-60, -60, 20, 20), 2, 0, 2, 1, marks=pytest.mark.slow),
    pytest.param("etoile", (-180, 20, -130, 70), 2, 2, 4, 0, marks=pytest.mark.slow),
    pytest.param("munich", (-40, -40, 10, 10), 2, 2, 4, 0, marks=pytest.mark.slow),
]


@pytest.mark.sionna
@pytest.mark.parametrize("name,box,max_r,max_t,depth,max_d", CASES)
def test_visible_pruning_keeps_every_path_on_city_cut_outs(name, box, max_r, max_t, depth,
                                                           max_d):
    pytest.importorskip("sionna")
    x0, y0, x1, y1 = box
    scene = cut_out(load_scene(f"sionna:{name}"), [x0, y0], [x1, y1])
    rng = np.random.default_rng(1)
    lo, hi = np.array([x0, y0], float), np.array([x1, y1], float)
    tx = np.r_[lo + 0.3 * (hi - lo), 20.0]
    rx = np.c_[rng.uniform(lo, hi, (8, 2)), np.full(8, 1.5)]
    sets = {mode: PathSolver(max_r, max_t, depth, pruning=mode,
                             max_num_diffractions=max_d).trace(scene, tx, rx)
            for mode in ("beam", "visible")}
    ref, got = sets["beam"], sets["visible"]
    assert ref.num_paths > 10
    for field in ("rx", "num_interactions", "types", "primitives"):
        np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
    np.testing.assert_allclose(got.vertices, ref.vertices, rtol=0, atol=1e-9 * scene.scale)
    assert sum(got.stats["candidates"]) < sum(ref.stats["candidates"])
    kinds = [list(ref.types[k, :ref.num_interactions[k]]) for k in range(ref.num_paths)]
    if max_d:
        assert any(int(InteractionType.DIFFRACTION) in k for k in kinds)
    if max_t >= 2:     # through a wall, a reflection inside the building, out again
        assert any(k[i:i + 3] == [T, R, T] for k in kinds for i in range(len(k) - 2))
