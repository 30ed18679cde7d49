"""Whole-footprint area maps of Sionna's etoile against Sionna RT's RadioMapSolver, in
one process: first map (a new transmitter: the path tree is built), warm map (tree
reused), Sionna at 1e6 / 1e7 / 1e8 rays and a second 1e8-ray map with another seed
(Sionna's own noise floor).

Setup: the whole footprint in 4 m cells at 1.5 m (213 x 169 cells, the grids of both
tools are the same), 3.5 GHz, specular reflections up to depth 2 (no refraction, no
diffraction on either side), ``CoverageSolver(max_num_reflections=2,
cell_average="area", sub_samples=4, mask_buildings=False)``; three transmitters: one
10 m above the highest roof and two small cells 6 m up in streets
(references/city_positions.py, seed 3). RMSE [dB]
over the cells where both maps have signal, against Sionna's 1e8-ray map (seed 1).

Usage: .venv/bin/python validation/city_vs_sionna.py [--workers 1]
Writes validation/out/city_vs_sionna.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")

from coverage_vs_sionna import rmse_db, sionna_map  # noqa: E402

from raypath.simulator.coverage.grid import plane_grid  # noqa: E402
from raypath.simulator.coverage.solver import CoverageSolver  # noqa: E402
from raypath.simulator.coverage.tree import clear_path_trees  # noqa: E402
from raypath.simulator.io.scenes import load_scene  # noqa: E402
from references.city_positions import city_positions  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
CELL, HEIGHT, DEPTH = 4.0, 1.5, 2
STREET_TX_M = 6.0
RAYS = [10 ** 6, 10 ** 7, 10 ** 8]


def setups(scene) -> list[dict]:
    lo, hi = scene.bounds
    size = [CELL * np.floor((hi[0] - lo[0]) / CELL), CELL * np.floor((hi[1] - lo[1]) / CELL)]
    centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), HEIGHT]
    # small cells on lamp posts, 6 m up (at the grid height the direct rays would run in
    # the measurement plane, which Sionna's radio map never records)
    streets = [p for kind, p in city_positions(scene, 8, 3) if kind == "street"][:2]
    txs = [[centre[0], centre[1], hi[2] + 10.0]] + [[p[0], p[1], STREET_TX_M] for p in streets]
    return [{"tx": [float(v) for v in tx], "center": [float(v) for v in centre],
             "size": [float(v) for v in size], "cell": CELL} for tx in txs]


def main(workers: int = 1, only: list[int] | None = None) -> list[dict]:
    scene = load_scene("sionna:etoile")
    rows = []
    for k, setup in enumerate(setups(scene)):
        if only and k not in only:
            continue
        cx, cy, _ = setup["center"]
        sx, sy = setup["size"]
        grid = plane_grid([cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2], HEIGHT, CELL)
        solver = CoverageSolver(max_num_reflections=DEPTH, cell_average="area", sub_samples=4,
                                mask_buildings=False, workers=workers)
        clear_path_trees()
        t0 = time.perf_counter()
        first = solver(scene, [setup["tx"]], grid, 3.5e9)
        first_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        solver(scene, [setup["tx"]], grid, 3.5e9)
        warm_s = time.perf_counter() - t0
        gain = np.where(np.isfinite(first.path_gain_db[0]), 10 ** (first.path_gain_db[0] / 10), 0)
        maps, centers = sionna_map("etoile", setup, RAYS, DEPTH)
        assert np.allclose(grid.points[:, :2], centers.reshape(-1, 3)[:, :2], atol=1e-3)
        second, _ = sionna_map("etoile", setup, [RAYS[-1]], DEPTH, seed=2)
        ref = maps[RAYS[-1]][0]
        row = {"tx": setup["tx"], "cells": grid.num_cells, "workers": workers,
               "raypath_first_s": first_s, "raypath_warm_s": warm_s,
               "tree_s": first.metadata["timings"]["tree_s"],
               "root_visibility_s": first.metadata["trees"][0].get("root_visibility_s"),
               "candidates": first.metadata["candidates_per_transmitter"][0],
               "raypath_rmse_db": rmse_db(gain, ref)[0], "cells_both": rmse_db(gain, ref)[1],
               "cells_raypath_only": int(np.sum((gain > 0) & (ref <= 0))),
               "cells_sionna_only": int(np.sum((gain <= 0) & (ref > 0))),
               "sionna_noise_floor_db": rmse_db(second[RAYS[-1]][0], ref)[0],
               "sionna": [{"rays": n, "seconds": maps[n][1],
                           "rmse_db": rmse_db(maps[n][0], ref)[0]} for n in RAYS]}
        print(json.dumps(row), flush=True)
        rows.append(row)
    OUT.mkdir(exist_ok=True)
    path = OUT / "city_vs_sionna.json"
    old = json.loads(path.read_text()) if path.exists() and only else []
    done = {tuple(r["tx"]) for r in rows}
    rows = [r for r in old if tuple(r["tx"]) not in done] + rows
    path.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--only", type=int, nargs="*", help="indices of the transmitters to run")
    args = ap.parse_args()
    main(args.workers, args.only)
