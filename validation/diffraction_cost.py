"""Added cost of diffraction orders 1 and 2 on the street canyon, with and without the graph.

Same scene (the shipped ``street_canyon``), transmitter and receivers (a grid of
``--receivers`` points at 1.5 m in the streets) for every configuration; total
depth fixed (``--depth``, as Sionna's ``max_depth``, which counts diffractions),
at most ``depth`` reflections and 0, 1 or 2 diffractions; candidate pruning
``beam`` (image beams) or ``graph`` (visibility graph and beams; the scene's graph
is built or loaded before timing). Each row: best of ``--repeats`` wall times of
the geometric stage (``trace``) and of the physical stage at one frequency, the
paths found, and the ratio of the total to the run without diffraction of the
same pruning, all timed in the same run.

Run: ``.venv/bin/python validation/diffraction_cost.py [--receivers 100] [--depth 2]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from timing import best_of  # noqa: E402

from raypath.simulator.io.scenes import load_scene  # noqa: E402
from raypath.simulator.paths.field import evaluate  # noqa: E402
from raypath.simulator.paths.solver import PathSolver  # noqa: E402

TX = (-60.0, 0.0, 8.0)


def receivers(scene, count: int) -> np.ndarray:
    """``count`` points at 1.5 m on a grid over the footprint, outside every building."""
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    side = int(np.ceil(np.sqrt(4 * count)))
    xs = np.linspace(lo[0] + 2, hi[0] - 2, side)
    ys = np.linspace(lo[1] + 2, hi[1] - 2, side)
    pts = np.array([[x, y, 1.5] for x in xs for y in ys])
    # outside buildings: a vertical ray up from the point hits no roof
    up = pts + np.array([0.0, 0.0, 1e3])
    free = ~scene.raycaster.occluded(pts, up)
    return pts[free][:count]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--receivers", type=int, default=100)
    ap.add_argument("--depth", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    scene = load_scene("street_canyon")
    rx = receivers(scene, args.receivers)
    rows = []
    for pruning in ("beam", "graph"):
        base = None
        for d in (0, 1, 2):
            solver = PathSolver(args.depth, 0, max_depth=args.depth, max_num_diffractions=d,
                                pruning=pruning)
            geometry = solver.trace(scene, TX, rx)          # warm-up (graph built or loaded)
            t_trace = best_of(lambda: solver.trace(scene, TX, rx), args.repeats)
            t_eval = best_of(lambda: evaluate(scene, geometry, 3.5e9), args.repeats)
            n_d = int(np.sum(np.any(geometry.types == 3, axis=1)))
            total = t_trace + t_eval
            base = total if d == 0 else base
            rows.append({"pruning": pruning, "max_diffractions": d, "depth": args.depth,
                         "receivers": len(rx), "paths": geometry.num_paths,
                         "diffracted_paths": n_d, "trace_s": t_trace, "evaluate_s": t_eval,
                         "total_s": total, "ratio": total / base,
                         "candidates": int(sum(geometry.stats["candidates"]))})
    print(f"street_canyon, {len(rx)} receivers, depth {args.depth}, best of {args.repeats}")
    print("| pruning | max D | candidates | paths (diffracted) | trace [s] | evaluate [s] | "
          "ratio to D=0 |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['pruning']} | {r['max_diffractions']} | {r['candidates']:,} | "
              f"{r['paths']:,} ({r['diffracted_paths']:,}) | {r['trace_s']:.3f} | "
              f"{r['evaluate_s']:.3f} | {r['ratio']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
