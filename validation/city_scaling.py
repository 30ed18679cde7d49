"""City-scale coverage: first-map time and memory against triangles, cells and depth.

Each row is one fresh process (cold: the scene is loaded, then one exact area map,
``CoverageSolver(cell_average="area", sub_samples=4)``, specular reflections, is made
for a new transmitter, so the time includes the path tree); the time is split into the
candidate tree (``tree_s``: the root visibility, ``root_visibility_s``, and the beam
expansion), the lit regions (windows, occluder clipping, shadow subtraction) and the
field, and the memory is the process's peak RSS. The transmitter stands at the
footprint's centre, 10 m above the highest roof. Growth: the log-log slopes of the
time between consecutive rows (triangles, cells), the time ratio per order (depth).

Series:

- triangles: the street canyon (shipped), Sionna's etoile (13,098) and munich
  (38,936), and etoile tiled 4 x 2 (104,784), depth 1, about 1e4 cells over the
  footprint;
- cells: etoile, depth 1, 1e4 / 1e5 / 1e6 cells;
- depth: the street canyon, depth 1-4, and etoile, depth 1-2 (depth 3 on etoile grows
  the tree by about 30x again: see validation/README.md).

Usage: .venv/bin/python validation/city_scaling.py [--series triangles,cells,depth]
Writes validation/out/city_scaling.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")
OUT = Path(__file__).resolve().parent / "out"
FREQUENCY = 3.5e9

SERIES = {
    "triangles": [("street_canyon", 1, 1e4), ("sionna:etoile", 1, 1e4),
                  ("sionna:munich", 1, 1e4), ("etoile_4x2", 1, 1e4)],
    "cells": [("sionna:etoile", 1, 1e4), ("sionna:etoile", 1, 1e5), ("sionna:etoile", 1, 1e6)],
    "depth": [("street_canyon", d, 1e4) for d in (1, 2, 3, 4)]
    + [("sionna:etoile", d, 1e4) for d in (1, 2)],
}


def _scene(name: str):
    from raypath.simulator.io.scenes import load_scene
    from references.scene_builders import tiled

    if name == "etoile_4x2":
        return tiled(load_scene("sionna:etoile"), 4, 2)
    return load_scene(name)


def child(name: str, depth: int, cells: float) -> dict:
    """One row, in this (fresh) process."""
    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.errors import RaypathError

    scene = _scene(name)
    lo, hi = scene.bounds
    cell = float(np.sqrt((hi[0] - lo[0]) * (hi[1] - lo[1]) / cells))
    grid = plane_grid([lo[0], lo[1], hi[0], hi[1]], 1.5, cell)
    tx = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2] + 10.0]
    solver = CoverageSolver(max_num_reflections=depth, cell_average="area", sub_samples=4,
                            mask_buildings=False)
    row = {"scene": name, "triangles": int(len(scene.triangles)), "faces": int(len(scene.faces)),
           "depth": depth, "cells": grid.num_cells, "cell_m": cell}
    t0 = time.perf_counter()
    try:
        cmap = solver(scene, [tx], grid, FREQUENCY)
    except RaypathError as exc:
        row.update(error=str(exc).splitlines()[0], seconds=time.perf_counter() - t0)
        return row
    st, meta = cmap.metadata["stats"], cmap.metadata
    row.update(seconds=time.perf_counter() - t0, tree_s=meta["timings"]["tree_s"],
               root_visibility_s=meta["trees"][0].get("root_visibility_s"),
               candidates=int(sum(meta["candidates_per_transmitter"][0])),
               **{k: st.get(k) for k in ("lit_regions_s", "windows_s", "occluder_clipping_s",
                                         "shadow_subtraction_s", "area_field_s",
                                         "occluder_jobs", "shadows")},
               cells_with_signal=int(np.isfinite(cmap.path_gain_db).sum()),
               peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    return row


def exponents(rows: list[dict], x: str) -> list[float | None]:
    """Log-log slopes of the time between consecutive rows against ``x``."""
    out = []
    for a, b in zip(rows, rows[1:]):
        ok = "error" not in a and "error" not in b and b[x] != a[x]
        out.append(float(np.log(b["seconds"] / a["seconds"]) / np.log(b[x] / a[x]))
                   if ok else None)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--series", default="triangles,cells,depth")
    ap.add_argument("--child", nargs=3)
    args = ap.parse_args()
    if args.child:
        name, depth, cells = args.child
        print(json.dumps(child(name, int(depth), float(cells))))
        return
    OUT.mkdir(exist_ok=True)
    path = OUT / "city_scaling.json"
    result = json.loads(path.read_text()) if path.exists() else {}
    for series in args.series.split(","):
        rows = []
        for name, depth, cells in SERIES[series]:
            res = subprocess.run([sys.executable, __file__, "--child", name, str(depth),
                                  str(cells)], capture_output=True, text=True, cwd=ROOT)
            line = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
            row = json.loads(line[-1]) if line else {
                "scene": name, "depth": depth, "cells": cells, "seconds": None,
                "error": res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "?"}
            print(series, row, flush=True)
            rows.append(row)
        done = [r for r in rows if r.get("seconds") and "error" not in r]
        if series == "depth":        # geometric in the depth: the time ratio per order
            growth = [b["seconds"] / a["seconds"] for a, b in zip(done, done[1:])
                      if a["scene"] == b["scene"]]
        else:
            growth = exponents(done, series)
        result[series] = {"rows": rows, "growth": growth}
        path.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: v["growth"] for k, v in result.items()}, indent=1))


if __name__ == "__main__":
    main()
