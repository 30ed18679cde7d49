"""Whole-footprint area maps on Sionna's city scenes never fail (slow: minutes per map).

Tried as a new user would: 4 m cells at 1.5 m over the scene's whole footprint,
specular reflections up to depth 2, exact area averaging, one transmitter after
another at random positions in streets, on rooftops, at ground level and inside
buildings (references/city_positions.py). Every map completes with finite values
(or no signal), and a transmitter inside a building is warned of.
``RAYPATH_ROBUSTNESS_POSITIONS`` sets the number of positions per scene (default 50).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from raypath.simulator.coverage.grid import plane_grid
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.io.scenes import load_scene
from references.city_positions import city_positions

POSITIONS = int(os.environ.get("RAYPATH_ROBUSTNESS_POSITIONS", "50"))


@pytest.mark.slow
@pytest.mark.sionna
@pytest.mark.parametrize("name,seed", [("etoile", 11), ("munich", 12)])
def test_whole_footprint_maps_never_fail(name, seed):
    pytest.importorskip("sionna")
    scene = load_scene(f"sionna:{name}")
    lo, hi = scene.bounds
    grid = plane_grid([lo[0], lo[1], hi[0], hi[1]], 1.5, 4.0)
    solver = CoverageSolver(max_num_reflections=2, cell_average="area", sub_samples=4)
    for kind, p in city_positions(scene, POSITIONS, seed):
        cmap = solver(scene, [p], grid, 3.5e9)
        gain = cmap.path_gain_db[0]
        assert not np.isnan(gain).any() and not np.isposinf(gain).any(), (kind, p)
        warned = any("inside" in w for w in cmap.metadata["warnings"])
        assert warned == (kind == "inside"), (kind, p, cmap.metadata["warnings"])
        if kind != "inside":
            assert np.isfinite(gain).sum() > 100, (kind, p)
