"""Exact area-averaged coverage (``cell_average="area"``) on Sionna's etoile: run time
with the lossless occluder culling of :mod:`raypath.simulator.coverage.lit_regions`, and the RMSE
against Sionna RT's RadioMapSolver.

Setup (``ETOILE``, as ``SETUPS["etoile"]`` in validation/coverage_vs_sionna.py):
transmitter (-160, 70, 20) m, 3.5 GHz, 75 x 75 cells of 4 m over the 300 m square
centred on (-150, 50) at z = 1.5 m, specular reflections up to depth 2 (no
refraction, no diffraction), ``CoverageSolver(max_num_reflections=2,
cell_average="area", sub_samples=4, mask_buildings=False, pruning="visible")``.
The first call builds the candidate tree; the second (same process) reuses it and is
the one timed for the lit regions and the field. The clipping-job counts come from
``lit_polygons(stats=...)``, collected by wrapping the function for the second call
(the solver's metadata does not carry them). With ``--sionna`` the script also
computes Sionna's map at 1e7 rays (``samples_per_tx``, seed 1) and the RMSE [dB] over
the cells where both maps have signal; both maps go to
validation/out/coverage_etoile_area.npz.

Measured (2-core machine, load average ~1, 2026-12-12 19:08; numba kernels; 594
depth-1 and 112,362 depth-2 candidates; 8,526 convex pieces from 5,425 faces)::

    candidate tree (first call, tree_s)                135.4 s (29.5 s since the
                                                       root visibility skips the wedges
                                                       without diffraction; first call
                                                       45.6 s, rerun 19:40)
    first call, total                                  148.8 s
    tree reused, 1 process: total / lit regions       12.55 s / 12.32 s
        windows / occluder clipping / shadow subtraction   0.95 / 3.99 / 7.26 s
        area field                                      0.23 s
    tree reused, 2 workers: total                       6.83 s
    occluder clipping jobs, without / with culling    383,864,984 / 17,804,012 (21.6x)
    shadows subtracted (after box tests)                5,460,456
    Sionna RT 1e6 / 1e7 / 1e8 rays (warm)               0.13 / 1.04 / 10.33 s
    Sionna 1e6 / 1e7 vs its 1e8-ray map                 1.09 / 0.37 dB
    raypath area vs Sionna 1e8 / 1e7 rays               0.161 / 0.345 dB over 5,004 /
                                                        4,983 cells; 10 cells with
                                                        signal in raypath only, none
                                                        in Sionna only

Earlier versions of the lit regions on the same map: 95-105 s (tree reused, one
process) with all shadows of a candidate merged before the difference and fixed-size
(padded) clipping output; culling was checked lossless against the unculled run
(identical polygons on 10,000 random depth-2 candidates: 11.7 s culled, 37.2 s
unculled at that time).

Usage: .venv/bin/python validation/coverage_etoile_area.py [--sionna]
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")

from raypath.simulator.coverage.grid import plane_grid  # noqa: E402
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.coverage.tree import clear_path_trees
from raypath.simulator.io.scenes import load_scene  # noqa: E402

ETOILE = {"tx": [-160.0, 70.0, 20.0], "center": [-150.0, 50.0, 1.5], "size": [300.0, 300.0],
          "cell": 4.0}
FREQUENCY = 3.5e9     # [Hz]
DEPTH = 2
SIONNA_RAYS = [10 ** 6, 10 ** 7, 10 ** 8]
OUT = Path(__file__).resolve().parent / "out"


def main(sionna: bool = False) -> dict:
    scene = load_scene("sionna:etoile")
    cx, cy, cz = ETOILE["center"]
    sx, sy = ETOILE["size"]
    grid = plane_grid([cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2], cz, ETOILE["cell"])

    def solver(workers):
        return CoverageSolver(max_num_reflections=DEPTH, cell_average="area", sub_samples=4,
                              mask_buildings=False, pruning="visible", workers=workers)

    clear_path_trees()
    t0 = time.perf_counter()
    first = solver(1)(scene, [ETOILE["tx"]], grid, FREQUENCY)
    first_s = time.perf_counter() - t0
    print(f"first call {first_s:.1f} s  timings {first.metadata['timings']}", flush=True)
    row = {"grid": list(grid.shape), "candidates": first.metadata["candidates_per_transmitter"],
           "tree_s": first.metadata["timings"]["tree_s"], "first_call_s": first_s}
    for workers in (1, 2):
        t0 = time.perf_counter()
        again = solver(workers)(scene, [ETOILE["tx"]], grid, FREQUENCY)
        st = again.metadata["stats"]
        row[f"tree_reused_{workers}w"] = {
            "seconds": time.perf_counter() - t0, "lit_regions_s": st.get("lit_regions_s"),
            "area_field_s": st.get("area_field_s"), "windows_s": st.get("windows_s"),
            "occluder_clipping_s": st.get("occluder_clipping_s"),
            "shadow_subtraction_s": st.get("shadow_subtraction_s")}
        assert np.array_equal(again.path_gain_db, first.path_gain_db)
    row.update({k: st.get(k) for k in ("occluder_jobs", "occluder_jobs_unculled",
                                       "occluder_sets_unboxed", "shadows")},
               point_method_candidates=st.get("candidates_point_method", 0))
    print(json.dumps(row, indent=1), flush=True)
    gain = np.where(np.isfinite(first.path_gain_db[0]), 10 ** (first.path_gain_db[0] / 10), 0.0)
    OUT.mkdir(exist_ok=True)
    maps = {"raypath_area": gain}
    if sionna:
        from coverage_vs_sionna import rmse_db, sionna_map

        s_maps, centers = sionna_map("etoile", ETOILE, SIONNA_RAYS, DEPTH)
        assert np.allclose(grid.points[:, :2], centers.reshape(-1, 3)[:, :2], atol=1e-3)
        ref = s_maps[SIONNA_RAYS[-1]][0]
        rows = []
        for n in SIONNA_RAYS:
            g, seconds = s_maps[n]
            maps[f"sionna_{n:.0e}".replace("e+0", "e")] = g
            rows.append({"tool": "sionna", "rays": n, "seconds": seconds,
                         "rmse_vs_sionna_ref_db": rmse_db(g, ref)[0]})
        rmse, n_both = rmse_db(gain, ref)
        rows.append({"tool": "raypath area k=4", "seconds": row["tree_reused_1w"]["seconds"],
                     "seconds_2_workers": row["tree_reused_2w"]["seconds"],
                     "rmse_vs_sionna_ref_db": rmse, "cells": n_both,
                     "rmse_vs_sionna_1e7_db": rmse_db(gain, s_maps[10 ** 7][0])[0],
                     "cells_raypath_only": int(np.sum((gain > 0) & (ref <= 0))),
                     "cells_sionna_only": int(np.sum((gain <= 0) & (ref > 0)))})
        row["ladder"] = rows
        print(json.dumps(rows, indent=1), flush=True)
    np.savez(OUT / "coverage_etoile_area.npz", **maps,
             cell_centers=grid.points.reshape(*grid.shape, 3))
    (OUT / "coverage_etoile_area.json").write_text(json.dumps(row, indent=1))
    return row


if __name__ == "__main__":
    main(sionna="--sionna" in sys.argv[1:])
