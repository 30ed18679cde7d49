"""What the planner saves on the shipped scenes, and how fast the command line starts.

For each shipped radio scene and a typical request (its own transmitter, 50 receivers
on a 1.5 m plane inside its bounds, reflections to depth 2 and 3), a cold run (scene
loaded afresh, no structure built; the fastest of three) is timed three ways in one
process:

- ``planned``: the planner's run (``PathSolver(pruning="auto")``): only the
  structures it asks for, and the pruning its graph cost model picks;
- ``always_wedges``: the behaviour before the planner: wedges extracted for every
  request, graph pruning whenever the graph is cached (here it is: built first);
- ``everything``: every scene structure built first (faces, wedges, Embree, the
  visibility graph built from scratch), then graph pruning.

The optical rooms (Barry A and B) are timed with and without the radio structures
(wedges, visibility graph) a planner-less engine would build. Then ``import raypath``
(``-X importtime``) and ``raypath --help`` are timed in fresh interpreters.

Results go to stdout (markdown) and validation/out/planner_savings.json.

Usage: .venv/bin/python validation/planner_savings.py
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).parent / "out" / "planner_savings.json"
RADIO = ("street_canyon", "office", "two_rooms", "radar_wall")
OPTICAL = ("barry1993_a", "barry1993_b")


def receivers(scene, n=50, seed=0):
    lo, hi = scene.bounds
    rng = np.random.default_rng(seed)
    z = min(1.5, lo[2] + 0.5 * (hi[2] - lo[2]))
    pts = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                           np.full(n, z)])
    return 0.98 * pts + 0.02 * (lo + hi) / 2


def transmitter(scene):
    if scene.transmitters:
        return np.asarray(scene.transmitters[0].position, dtype=np.float64)
    lo, hi = scene.bounds
    return (lo + hi) / 2 + np.array([0.1, 0.13, 0.0])


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def best_of(fn, repeats: int = 3):
    """The fastest of ``repeats`` cold runs (each loads the scene afresh)."""
    runs = [timed(fn) for _ in range(repeats)]
    return min(t for t, _ in runs), runs[-1][1]


def radio_rows(raypath, cache_dir: str):
    from raypath.simulator.io.visibility_cache import cached_graph
    from raypath.simulator.paths.solver import graph_path_solver

    rows = []
    for name in RADIO:
        for depth in (2, 3):
            tx = transmitter(raypath.load_scene(name))
            rx = receivers(raypath.load_scene(name))
            # graph cached for the "always_wedges" and "planned" runs (as on a service)
            cached_graph(raypath.load_scene(name))

            def planned():
                s = raypath.load_scene(name)
                p = raypath.PathSolver(max_num_reflections=depth, pruning="auto")(s, tx, rx, 3.5e9)
                return p

            def always_wedges():
                s = raypath.load_scene(name)
                s.wedges                                   # noqa: B018  (built, as before)
                return graph_path_solver(s, max_num_reflections=depth)(s, tx, rx, 3.5e9)

            def everything():
                s = raypath.load_scene(name)
                s.faces, s.wedges, s.raycaster            # noqa: B018
                os.environ["RAYPATH_CACHE_DIR"] = tempfile.mkdtemp(dir=cache_dir)
                try:
                    return graph_path_solver(s, max_num_reflections=depth)(s, tx, rx, 3.5e9)
                finally:
                    os.environ["RAYPATH_CACHE_DIR"] = cache_dir

            planned()                                      # warm numba kernels
            t_plan, p = best_of(planned)
            t_old, q = best_of(always_wedges)
            t_all, r = best_of(everything)
            assert p.num_paths == q.num_paths == r.num_paths, (name, depth)
            rows.append({"scene": name, "depth": depth, "paths": int(p.num_paths),
                         "pruning": p.metadata["plan"]["settings"]["pruning"],
                         "skipped": sorted(p.metadata["plan"]["skipped"]),
                         "planned_s": t_plan, "always_wedges_s": t_old, "everything_s": t_all,
                         "stages_s": p.metadata["timings_s"]})
            print(f"| {name} | {depth} | {p.num_paths} | {rows[-1]['pruning']} | {t_plan:.3f} "
                  f"| {t_old:.3f} ({t_old / t_plan:.2f}x) | {t_all:.3f} ({t_all / t_plan:.1f}x) |",
                  flush=True)
    return rows


def optical_rows(raypath):
    from raypath.simulator.io.visibility_cache import cached_graph

    rows = []
    for name in OPTICAL:
        def planned():
            s = raypath.load_scene(name)
            return raypath.OpticalSolver(paths=20_000, bounces=3, seed=1)(s)

        def with_radio():
            s = raypath.load_scene(name)
            s.wedges                                       # noqa: B018
            cached_graph(s)
            return raypath.OpticalSolver(paths=20_000, bounces=3, seed=1)(s)

        planned()
        t_plan, _ = best_of(planned)
        t_old, _ = best_of(with_radio)
        rows.append({"scene": name, "planned_s": t_plan, "with_radio_structures_s": t_old})
        print(f"| {name} | {t_plan:.3f} | {t_old:.3f} ({t_old / t_plan:.2f}x) |", flush=True)
    return rows


def startup():
    exe = Path(sys.executable).parent / "raypath"
    log = subprocess.run([sys.executable, "-X", "importtime", "-c", "import raypath"],
                         capture_output=True, text=True, check=True).stderr
    us = [int(m.group(1)) for m in re.finditer(r"^import time:\s+\d+ \|\s+(\d+) \| raypath$",
                                               log, re.M)]
    helps = []
    for _ in range(3):
        t, _ = timed(lambda: subprocess.run([str(exe), "--help"], capture_output=True, check=True))
        helps.append(t)
    python = min(timed(lambda: subprocess.run([sys.executable, "-c", "pass"], check=True))[0]
                 for _ in range(3))
    return {"import_raypath_s": us[0] / 1e6, "raypath_help_s": min(helps),
            "bare_python_s": python}


def main():
    import raypath

    cache_dir = tempfile.mkdtemp(prefix="raypath-planner-")
    os.environ["RAYPATH_CACHE_DIR"] = cache_dir
    print("| scene | depth | paths | pruning chosen | planned [s] | before the planner [s] | "
          "everything built [s] |\n|---|---:|---:|---|---:|---:|---:|")
    radio = radio_rows(raypath, cache_dir)
    print("\n| optical scene | planned [s] | with wedges and graph [s] |\n|---|---:|---:|")
    optical = optical_rows(raypath)
    start = startup()
    print(f"\nimport raypath {start['import_raypath_s'] * 1e3:.0f} ms; raypath --help "
          f"{start['raypath_help_s'] * 1e3:.0f} ms (bare python {start['bare_python_s'] * 1e3:.0f} ms)")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"radio": radio, "optical": optical, "startup": start}, indent=1))


if __name__ == "__main__":
    main()
