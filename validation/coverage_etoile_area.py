"""Exact area-averaged coverage (``cell_average="area"``) on Sionna's etoile: run time
with the lossless occluder culling of :mod:`simulator.lit_regions`, and the RMSE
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

Measured (2-core shared machine, with other jobs running, 2026-12-12; numba kernels;
594 depth-1 and 112,362 depth-2 candidates; 8,526 convex pieces from 5,425 faces;
two runs of the script, run 2 with the final code, whose culling boxes map back with
``A^-1`` instead of ``A^T``: the same job counts and maps)::

                                                 run 1        run 2
    candidate tree (first call, tree_s)          136.4 s      167.3 s
    first call, total                            242.3 s      265.8 s
    lit regions (second call, lit_regions_s)      95.6 s      104.6 s
    area field (second call, area_field_s)         0.35 s       0.53 s
    second call, total (tree reused)              95.9 s      105.2 s
    occluder clipping jobs, without culling      383,864,984
    occluder clipping jobs, with culling          17,804,012  (21.6x fewer)
    (candidate, segment) sets left unboxed                 3
    Sionna RT, 1e7 rays (warm call)                2.06 s       2.40 s
    RMSE raypath area vs Sionna 1e7 rays         0.345 dB over the 4,983 cells with
                                                 signal in both; 31 cells have signal
                                                 in raypath only, none in Sionna only

No candidate went to the point method (no source image on the grid plane). On the
594 depth-1 candidates culling takes 5,080,900 jobs to 150,249. The unculled depth-2
run was not timed in full; on 10,000 depth-2 candidates drawn at random (seed 0)
the lit regions took 11.7 s culled (1,521,668 jobs) and 37.2 s unculled (33,808,654
jobs), with identical polygons (``equals_exact`` with tolerance 0), i.e. 0.79 us per
culled-away job: the ~366 M jobs culled away in the full run stand for about 290 s
more (the polygons they would produce are all empty, so the rest is unchanged).
What is left of the lit-region time is mostly shapely (building the projected
shadows, ``intersects`` with the windows, the unions), then the clipping kernel
(profile of 15,000 depth-2 candidates: shadow polygons 36 %, unions 26 %,
``intersects`` 14 %, clipping 16 %, culling 2 %).

Usage: .venv/bin/python validation/coverage_etoile_area.py [--sionna]
"""

from __future__ import annotations

import json
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")

from simulator import coverage_area  # noqa: E402
from simulator.coverage import CoverageSolver, clear_path_trees, plane_grid  # noqa: E402
from simulator.io import load_scene  # noqa: E402

ETOILE = {"tx": [-160.0, 70.0, 20.0], "center": [-150.0, 50.0, 1.5], "size": [300.0, 300.0],
          "cell": 4.0}
FREQUENCY = 3.5e9     # [Hz]
DEPTH = 2
SIONNA_RAYS = 10 ** 7
OUT = Path(__file__).resolve().parent / "out"


@contextmanager
def counting_jobs(stats: dict):
    """Collect ``lit_polygons``' clipping-job counts into ``stats`` while active."""
    inner = coverage_area.lit_polygons

    def counted(*args, **kwargs):
        return inner(*args, stats=stats, **kwargs)

    coverage_area.lit_polygons = counted
    try:
        yield stats
    finally:
        coverage_area.lit_polygons = inner


def main(sionna: bool = False) -> dict:
    scene = load_scene("sionna:etoile")
    cx, cy, cz = ETOILE["center"]
    sx, sy = ETOILE["size"]
    grid = plane_grid([cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2], cz, ETOILE["cell"])
    solver = CoverageSolver(max_num_reflections=DEPTH, cell_average="area", sub_samples=4,
                            mask_buildings=False, pruning="visible")
    clear_path_trees()
    t0 = time.perf_counter()
    first = solver(scene, [ETOILE["tx"]], FREQUENCY, grid)
    first_s = time.perf_counter() - t0
    print(f"first call {first_s:.1f} s  timings {first.metadata['timings']}", flush=True)
    with counting_jobs({}) as jobs:
        t0 = time.perf_counter()
        second = solver(scene, [ETOILE["tx"]], FREQUENCY, grid)
        second_s = time.perf_counter() - t0
    st = second.metadata["stats"]
    row = {"grid": list(grid.shape), "candidates": second.metadata["candidates_per_transmitter"],
           "tree_s": first.metadata["timings"]["tree_s"], "first_call_s": first_s,
           "lit_regions_s": st.get("lit_regions_s"), "area_field_s": st.get("area_field_s"),
           "second_call_s": second_s, "second_call_seconds": second.metadata["seconds"],
           **jobs, "point_method_candidates": st.get("candidates_point_method", 0)}
    print(json.dumps(row, indent=1), flush=True)
    gain = np.where(np.isfinite(second.path_gain_db[0]), 10 ** (second.path_gain_db[0] / 10), 0.0)
    assert np.array_equal(second.path_gain_db[0], first.path_gain_db[0], equal_nan=True)
    OUT.mkdir(exist_ok=True)
    maps = {"raypath_area": gain}
    if sionna:
        from coverage_vs_sionna import rmse_db, sionna_map

        s_maps, centers = sionna_map("etoile", ETOILE, [SIONNA_RAYS], DEPTH)
        ref, s_seconds = s_maps[SIONNA_RAYS]
        assert ref.shape == gain.shape, (ref.shape, gain.shape)
        assert np.allclose(grid.points[:, :2], centers.reshape(-1, 3)[:, :2], atol=1e-3)
        rmse, n = rmse_db(gain, ref)
        row.update(sionna_seconds=s_seconds, rmse_db=rmse, rmse_cells=n,
                   cells_raypath_only=int(np.sum((gain > 0) & (ref <= 0))),
                   cells_sionna_only=int(np.sum((gain <= 0) & (ref > 0))))
        maps["sionna_1e7"] = ref
        print(json.dumps({k: row[k] for k in ("sionna_seconds", "rmse_db", "rmse_cells",
                                              "cells_raypath_only", "cells_sionna_only")}),
              flush=True)
    np.savez(OUT / "coverage_etoile_area.npz", **maps,
             cell_centers=grid.points.reshape(*grid.shape, 3))
    return row


if __name__ == "__main__":
    main(sionna="--sionna" in sys.argv[1:])
