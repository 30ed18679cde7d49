"""Coverage maps: error versus run time against Sionna RT's RadioMapSolver, and scaling.

Scene sionna:simple_street_canyon, transmitter (0, 0, 10) m, 3.5 GHz, iso/V antennas,
Sionna's thin slabs, specular reflections up to depth 3 (refraction, diffraction
off on both sides), 90 x 60 cells of 2 m at 1.5 m (the setup of
``coverage_vs_sionna.py``). Both tools run in this one process, on this machine.

Ladder (``--ladder``): Sionna at 1e4 ... 1e7 rays (and the reference, 10^MAX rays),
raypath with uniform k x k sub-sampling (k = 1, 2, 4; its reference k = 8), with
adaptive cell averaging (k = 2, 4, 8) and with exact area averaging (``area``: lit
regions; k = 1 and 4, the sub-sampling of the cells next to the transmitter; and the
order knob, depth 2 against the depth-3 reference). Every map's RMSE [dB] over the
cells where both have signal is given against Sionna's reference map and against
raypath's k = 8 map. Timings:

- *cold*: the first call in the process (Sionna: Dr.Jit traces its kernels, with
  compiled kernels possibly on disk in ``~/.drjit``; raypath: ray-caster BVH, face
  arrays, visibility graph loaded from its cache, path tree);
- *warm*: a later call. raypath's warm time is measured with its path-tree cache
  emptied first (a new transmitter position, as in a placement search; the graph
  and BVH stay loaded), and separately with the tree reused (same transmitter, e.g.
  a new frequency or material).

Scaling (``--scaling``): raypath's run time and peak memory versus the number of
cells (1e3 ... 1e6 over the same area) and versus the depth, each in a fresh
subprocess: the peak of the memory allocated during the call (tracemalloc, which
numpy reports to; the call runs with it on) and the process's peak RSS (which
includes the ~0.6 GB of imported libraries).

Usage::

    .venv/bin/python validation/coverage_speed.py [--ladder] [--scaling] [--max-log-rays 8]
        [--max-cells 1e6]

Results go to validation/out/coverage_speed.json and .png.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")

SCENE = "simple_street_canyon"
TX = [0.0, 0.0, 10.0]
CENTER = [0.0, 0.0, 1.5]
SIZE = [180.0, 120.0]
CELL = 2.0
FREQUENCY = 3.5e9
DEPTH = 3
OUT = Path(__file__).parent / "out"


def rmse_db(a, b) -> tuple[float, int]:
    """RMSE [dB] of two linear path-gain maps over the cells where both have signal."""
    both = (a > 0) & (b > 0)
    if not both.any():
        return float("nan"), 0
    d = 10 * np.log10(a[both]) - 10 * np.log10(b[both])
    return float(np.sqrt(np.mean(d ** 2))), int(both.sum())


def sionna_ladder(samples: list[int], depth: int = DEPTH):
    """Sionna maps per ray count: {n: (linear gain (ny, nx), warm seconds)}, cold seconds."""
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_mono_polarized")
    import sionna.rt as rt

    scene = rt.load_scene(getattr(rt.scene, SCENE), merge_shapes=True)
    scene.frequency = FREQUENCY
    scene.tx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.add(rt.Transmitter(name="tx", position=mi.Point3f(TX)))
    solver = rt.RadioMapSolver()
    kwargs = dict(center=mi.Point3f(CENTER), orientation=mi.Point3f(0, 0, 0),
                  size=mi.Point2f(SIZE), cell_size=mi.Point2f(CELL, CELL), max_depth=depth,
                  los=True, specular_reflection=True, diffuse_reflection=False,
                  refraction=False, diffraction=False)

    def run(n, seed=1):
        t0 = time.perf_counter()
        rm = solver(scene, samples_per_tx=int(n), seed=seed, **kwargs)
        gain = np.array(rm.path_gain)[0]
        return gain, time.perf_counter() - t0

    _, cold = run(1e6, seed=7)
    out = {}
    for n in samples:
        out[n] = run(n)
    return out, cold


def raypath_grid():
    from raypath.simulator.coverage.grid import plane_grid

    cx, cy, cz = CENTER
    sx, sy = SIZE
    return plane_grid([cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2], cz, CELL)


def raypath_map(scene, grid, mode: str, k: int, keep_tree: bool, depth: int = DEPTH,
                workers: int = 1):
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.coverage.tree import clear_path_trees

    if not keep_tree:
        clear_path_trees()
    solver = CoverageSolver(max_num_reflections=depth, sub_samples=k, cell_average=mode,
                            mask_buildings=False, workers=workers)
    t0 = time.perf_counter()
    cmap = solver(scene, [TX], grid, FREQUENCY)
    seconds = time.perf_counter() - t0
    lin = np.where(np.isfinite(cmap.path_gain_db[0]), 10 ** (cmap.path_gain_db[0] / 10), 0.0)
    return lin, seconds, cmap


def ladder(max_log_rays: int) -> dict:
    from raypath.simulator.io.scenes import load_scene

    grid = raypath_grid()
    # raypath first call in the process (cold), then its reference and ladder
    t0 = time.perf_counter()
    scene = load_scene(f"sionna:{SCENE}")
    load_s = time.perf_counter() - t0
    from raypath.simulator.io.visibility_cache import cached_graph

    t0 = time.perf_counter()
    _, graph_loaded = cached_graph(scene)   # once per scene (seconds here), then on disk
    graph_s = time.perf_counter() - t0
    _, cold, cmap = raypath_map(scene, grid, "area", 4, keep_tree=False)
    rows = [{"tool": "raypath", "setting": "area k=4", "kind": "cold", "seconds": cold,
             "pruning": cmap.metadata["pruning_used"]}]
    ref_r, ref_r_s, _ = raypath_map(scene, grid, "points", 8, keep_tree=True)
    settings = [("points", 1, DEPTH), ("points", 2, DEPTH), ("points", 4, DEPTH),
                ("adaptive", 2, DEPTH), ("adaptive", 4, DEPTH), ("adaptive", 8, DEPTH),
                ("area", 1, DEPTH), ("area", 4, DEPTH), ("area", 1, 2), ("area", 4, 2)]
    maps = {}
    for mode, k, depth in settings:
        lin, warm_new, cmap = raypath_map(scene, grid, mode, k, keep_tree=False, depth=depth)
        _, warm_same, _ = raypath_map(scene, grid, mode, k, keep_tree=True, depth=depth)
        name = f"{mode} k={k}" + (f", depth {depth}" if depth != DEPTH else "")
        maps[name] = lin
        rows.append({"tool": "raypath", "setting": name, "kind": "warm",
                     "seconds": warm_new, "seconds_tree_reused": warm_same,
                     "timings": cmap.metadata["timings"], "stats": cmap.metadata["stats"],
                     "candidates": cmap.metadata["candidates_per_transmitter"][0]})
    lin, w2, _ = raypath_map(scene, grid, "adaptive", 4, keep_tree=False, workers=2)
    maps["adaptive k=4, 2 workers"] = lin
    rows.append({"tool": "raypath", "setting": "adaptive k=4, 2 workers", "kind": "warm",
                 "seconds": w2})
    rows.append({"tool": "raypath", "setting": "points k=8 (raypath reference)", "kind": "warm",
                 "seconds": ref_r_s})
    samples = sorted({10 ** e for e in range(4, max_log_rays + 1)}
                     | {int(m * 10 ** (max_log_rays - 1)) for m in (2, 3, 5)})
    s_maps, s_cold = sionna_ladder(samples)
    ref_s = s_maps[samples[-1]][0]
    rows.append({"tool": "sionna", "setting": "1e6 rays", "kind": "cold", "seconds": s_cold})
    for n in samples:
        gain, seconds = s_maps[n]
        rows.append({"tool": "sionna", "setting": f"{n:.0e} rays".replace("e+0", "e"),
                     "kind": "warm",
                     "seconds": seconds, "rmse_vs_sionna_ref_db": rmse_db(gain, ref_s)[0],
                     "rmse_vs_raypath_ref_db": rmse_db(gain, ref_r)[0],
                     "cells": rmse_db(gain, ref_s)[1]})
    for row in rows:
        if row["tool"] == "raypath" and row["kind"] == "warm" and "reference" not in row["setting"]:
            lin = maps[row["setting"]]
            row["rmse_vs_sionna_ref_db"] = rmse_db(lin, ref_s)[0]
            row["rmse_vs_raypath_ref_db"] = rmse_db(lin, ref_r)[0]
            row["cells"] = rmse_db(lin, ref_s)[1]
        if "reference" in row["setting"]:
            row["rmse_vs_sionna_ref_db"] = rmse_db(ref_r, ref_s)[0]
            row["rmse_vs_raypath_ref_db"] = 0.0
    return {"rows": rows, "scene_load_s": load_s, "graph_s": graph_s,
            "graph_from_cache": graph_loaded, "sionna_reference": f"1e{max_log_rays}",
            "ratios": time_to_error(rows)}


def time_to_error(rows: list[dict]) -> dict:
    """Per reference and target error: the fastest warm setting of each tool under it."""
    out = {}
    for ref in ("rmse_vs_sionna_ref_db", "rmse_vs_raypath_ref_db"):
        for target in (2.0, 1.0, 0.7, 0.5, 0.4, 0.3):
            best = {}
            for tool in ("raypath", "sionna"):
                ok = [r for r in rows if r["tool"] == tool and r["kind"] == "warm"
                      and r.get(ref, np.inf) <= target and "reference" not in r["setting"]
                      and not r["setting"].startswith(f"1e{99}")]
                if tool == "sionna":   # the reference itself has error 0 against itself
                    ok = [r for r in ok if r.get(ref) > 0 or ref != "rmse_vs_sionna_ref_db"]
                if ok:
                    r = min(ok, key=lambda r: r["seconds"])
                    best[tool] = (r["setting"], r["seconds"])
            if len(best) == 2:
                best["sionna_over_raypath"] = best["sionna"][1] / best["raypath"][1]
            out[f"{ref}<={target}"] = best
    return out


def sionna_equal_error(rows: list[dict], ref: str) -> list[dict]:
    """Sionna's time at each raypath setting's error, from fits to Sionna's warm ladder.

    Sionna's error falls as a power of the ray count N (about N^-1/2) and its time grows
    linearly with N: log(err) and log(time) are fitted linearly in log(N) over the
    ladder from 1e5 rays to a tenth of the reference (closer rungs share the reference's
    own noise, ~N_ref^-1/2), and N is solved for each raypath error.
    """
    n_ref = max(float(r["setting"].split()[0]) for r in rows if r["tool"] == "sionna")
    pts = [(float(r["setting"].split()[0]), r["seconds"], r[ref]) for r in rows
           if r["tool"] == "sionna" and r["kind"] == "warm" and r.get(ref, 0) > 0
           and 1e5 <= float(r["setting"].split()[0]) <= n_ref / 10]
    if len(pts) < 2:
        return []
    n, t, e = (np.log(np.array(x)) for x in zip(*pts))
    be, ae = np.polyfit(n, e, 1)
    bt, at = np.polyfit(n, t, 1)
    out = []
    for r in rows:
        if r["tool"] != "raypath" or r["kind"] != "warm" or not r.get(ref):
            continue
        log_n = (np.log(r[ref]) - ae) / be
        t_s = float(np.exp(at + bt * log_n))
        out.append({"setting": r["setting"], "raypath_s": r["seconds"], "error_db": r[ref],
                    "sionna_rays": float(np.exp(log_n)), "sionna_s": t_s,
                    "sionna_over_raypath": t_s / r["seconds"], "fit_error_exponent": be,
                    "fit_time_exponent": bt})
    return out


def scaling_child(mode: str, k: int, cells: int, depth: int) -> None:
    """One scaling run (in a fresh process): prints a JSON line."""
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.io.scenes import load_scene

    scene = load_scene(f"sionna:{SCENE}")
    cell = float(np.sqrt(SIZE[0] * SIZE[1] / cells))
    cx, cy, cz = CENTER
    grid = plane_grid([cx - SIZE[0] / 2, cy - SIZE[1] / 2, cx + SIZE[0] / 2, cy + SIZE[1] / 2],
                      cz, cell)
    solver = CoverageSolver(max_num_reflections=depth, sub_samples=k, cell_average=mode,
                            mask_buildings=False)
    small = plane_grid([-10, -10, 10, 10], cz, 5.0)
    solver(scene, [TX], small, FREQUENCY)          # BVH, graph, path tree loaded
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    t0 = time.perf_counter()
    cmap = solver(scene, [TX], grid, FREQUENCY)
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"mode": mode, "k": k, "depth": depth, "cells": grid.num_cells,
                      "cell_m": cell, "seconds": seconds, "peak_traced_mb": peak / 2 ** 20,
                      "peak_rss_mb": rss1 / 1024, "rss_before_mb": rss0 / 1024,
                      "cells_with_signal": int(np.isfinite(cmap.path_gain_db).sum())}))


def scaling(max_cells: float) -> list[dict]:
    runs = []
    for cells in (1e3, 1e4, 1e5, 1e6):
        if cells <= max_cells:
            runs += [("points", 1, int(cells), DEPTH), ("adaptive", 4, int(cells), DEPTH),
                     ("area", 4, int(cells), DEPTH)]
    runs += [(mode, k, 5400, d) for mode, k in (("points", 1), ("adaptive", 4), ("area", 4))
             for d in (1, 2, 4)]
    out = []
    for mode, k, cells, depth in runs:
        res = subprocess.run([sys.executable, __file__, "--child", mode, str(k), str(cells),
                              str(depth)], capture_output=True, text=True, cwd=ROOT)
        line = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
        if res.returncode or not line:
            print(res.stderr[-2000:])
            continue
        row = json.loads(line[-1])
        print(row, flush=True)
        out.append(row)
    return out


def report(result: dict) -> None:
    if "ladder" in result:
        lad = result["ladder"]
        print(f"\n{SCENE}: depth {DEPTH}, 90 x 60 cells of {CELL} m; Sionna reference "
              f"{lad['sionna_reference']} rays; raypath reference points k=8")
        print("| tool | setting | timing | time [s] | tree reused [s] | RMSE vs Sionna ref [dB] "
              "| RMSE vs raypath k=8 [dB] | cells |")
        for r in lad["rows"]:
            print(f"| {r['tool']} | {r['setting']} | {r['kind']} | {r['seconds']:.2f} | "
                  f"{r.get('seconds_tree_reused', float('nan')):.2f} | "
                  f"{r.get('rmse_vs_sionna_ref_db', float('nan')):.2f} | "
                  f"{r.get('rmse_vs_raypath_ref_db', float('nan')):.2f} | {r.get('cells', '')} |")
        for key, v in lad["ratios"].items():
            print(key, v)
        for ref in ("rmse_vs_sionna_ref_db", "rmse_vs_raypath_ref_db"):
            print(f"\nSionna at raypath's error ({ref}), fitted on Sionna's ladder:")
            print("| raypath setting | raypath [s] | error [dB] | Sionna rays | Sionna [s] "
                  "| Sionna / raypath |")
            for q in sionna_equal_error(lad["rows"], ref):
                print(f"| {q['setting']} | {q['raypath_s']:.2f} | {q['error_db']:.2f} | "
                      f"{q['sionna_rays']:.2g} | {q['sionna_s']:.2f} | "
                      f"{q['sionna_over_raypath']:.2f} |")
            fits = sionna_equal_error(lad["rows"], ref)
            if fits:
                print(f"(fit: error ~ N^{fits[0]['fit_error_exponent']:.2f}, "
                      f"time ~ N^{fits[0]['fit_time_exponent']:.2f})")
    if "scaling" in result:
        print("\n| mode | k | depth | cells | time [s] | us / cell | peak traced [MB] "
              "| peak RSS [MB] | RSS before [MB] |")
        for r in result["scaling"]:
            print(f"| {r['mode']} | {r['k']} | {r['depth']} | {r['cells']} | {r['seconds']:.2f} | "
                  f"{1e6 * r['seconds'] / r['cells']:.0f} | {r.get('peak_traced_mb', float('nan')):.0f} "
                  f"| {r['peak_rss_mb']:.0f} | {r['rss_before_mb']:.0f} |")


def plot(result: dict) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    rows = [r for r in result["ladder"]["rows"] if r["kind"] == "warm"
            and "reference" not in r["setting"] and "workers" not in r["setting"]]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, title in ((axes[0], "rmse_vs_sionna_ref_db", "vs Sionna reference"),
                           (axes[1], "rmse_vs_raypath_ref_db", "vs raypath k = 8")):
        for label, sel, marker in (("Sionna", lambda r: r["tool"] == "sionna", "o-"),
                                   ("raypath points", lambda r: "points" in r["setting"], "s-"),
                                   ("raypath adaptive", lambda r: "adaptive" in r["setting"], "^-"),
                                   ("raypath area", lambda r: "area" in r["setting"], "D-")):
            pts = [(r["seconds"], r[key]) for r in rows if sel(r) and r[key] > 0]
            if pts:
                ax.loglog(*zip(*pts), marker, label=label)
        ax.set_xlabel("warm run time [s]")
        ax.set_ylabel("RMSE [dB]")
        ax.set_title(f"coverage error {title}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.savefig(OUT / "coverage_speed.png", dpi=110, bbox_inches="tight")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ladder", action="store_true")
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--max-log-rays", type=int, default=8)
    ap.add_argument("--max-cells", type=float, default=1e6)
    ap.add_argument("--report", action="store_true", help="print the tables of the last run")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        mode, k, cells, depth = args.child
        scaling_child(mode, int(k), int(cells), int(depth))
        return
    if args.report:
        report(json.loads((OUT / "coverage_speed.json").read_text()))
        return
    if not (args.ladder or args.scaling):
        args.ladder = args.scaling = True
    OUT.mkdir(exist_ok=True)
    path = OUT / "coverage_speed.json"
    result = json.loads(path.read_text()) if path.is_file() else {}
    if args.ladder:
        result["ladder"] = ladder(args.max_log_rays)
    if args.scaling:
        result["scaling"] = scaling(args.max_cells)
    path.write_text(json.dumps(result, indent=1, default=str))
    report(result)
    if "ladder" in result:
        plot(result)


if __name__ == "__main__":
    main()
