"""The receiver-side Keller-cone screen of diffracted candidates: same map, run time saved.

Street canyon (sionna:simple_street_canyon), transmitter (0, 0, 10) m, 3.5 GHz, cells of
CELL m at 1.5 m, cell centres (``cell_average="points"``). For each order setting, the
map is computed with the screen (:func:`raypath.simulator.paths.diffraction._receiver_screen`) and
without it (every diffracted candidate tried against every receiver), in the same
process, warm (path trees built by a first call); the maps must be identical.

Usage: .venv/bin/python validation/coverage_diffraction_screen.py [CELL_M]
"""

from __future__ import annotations

import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.simulator.coverage import solver as coverage
from raypath.simulator.coverage.grid import plane_grid  # noqa: E402
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.io.scenes import load_scene  # noqa: E402
from raypath.simulator.paths import diffraction  # noqa: E402

SETTINGS = {
    "D only (first order from tx)": dict(max_num_reflections=0, max_num_diffractions=1,
                                         max_depth=1, los=False),
    "R <= 1, D <= 1 (depth 2)": dict(max_num_reflections=1, max_num_diffractions=1,
                                     max_depth=2),
    "R <= 2, D <= 1 (depth 3)": dict(max_num_reflections=2, max_num_diffractions=1,
                                     max_depth=3),
}


def main(cell: float = 4.0) -> None:
    scene = load_scene("sionna:simple_street_canyon")
    grid = plane_grid([-90, -60, 90, 60], 1.5, cell)
    tx = [[0.0, 0.0, 10.0]]
    original = diffraction.solve_candidates
    print(f"street canyon, {grid.shape[1]} x {grid.shape[0]} cells of {cell} m, cell centres")
    print(f"{'orders':<30}{'screened pairs':>16}{'of':>12}{'with [s]':>10}{'without [s]':>13}"
          f"{'ratio':>7}  identical")
    for name, opts in SETTINGS.items():
        solver = CoverageSolver(mask_buildings=False, diffraction_model="sionna", **opts)
        solver(scene, tx, grid, 3.5e9)                      # build the tree (warm below)
        t0 = time.perf_counter()
        with_screen = solver(scene, tx, grid, 3.5e9)
        t_with = time.perf_counter() - t0
        coverage.diffraction.solve_candidates = partial(original, screen=False)
        try:
            t0 = time.perf_counter()
            without = solver(scene, tx, grid, 3.5e9)
            t_without = time.perf_counter() - t0
        finally:
            coverage.diffraction.solve_candidates = original
        same = (np.array_equal(with_screen.path_gain_db, without.path_gain_db)
                and np.array_equal(with_screen.num_paths, without.num_paths))
        st = with_screen.metadata["stats"]
        tree = coverage.path_tree(scene, tx[0], solver.paths, with_screen.metadata["pruning_used"])
        n_diff = sum(len(g[0]) for g in tree.groups if g[2] is None)
        total = n_diff * grid.num_cells
        print(f"{name:<30}{st.get('diffraction_receiver_screened', 0):>16,}{total:>12,}"
              f"{t_with:>10.2f}{t_without:>13.2f}{t_without / t_with:>7.2f}  {same}", flush=True)


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 4.0)
