"""Visibility graph break-even: after how many transmitters the graph build pays for itself.

For each scene (the shipped street canyon, two rooms and office, the generated office
floor of ``references/visibility_scenes.py`` with 1 x 2 rooms and no desks, and, when the
time left allows, with 2 x 2 rooms) this prints

- the graph build with the default ``GraphOptions`` on 2 workers: faces, wedges, nodes
  (faces + wedges), side-rule pairs (``graph.stats["side_rule_pairs"]``), build time;
- at reflection orders (depths) 1-4 (reflections only, no transmissions, no
  diffraction), one fixed transmitter inside the scene and 100 receivers (seed 0,
  random points at 1.5 m height inside the bounds, kept only in free space: most rays
  from the point must not first meet the back of a closed solid): the path solver's
  geometric stage timed with beam pruning and with graph + beam pruning (graph built
  beforehand, not counted), min of 2 runs after one untimed warm-up trace per scene; the
  path sets are checked to be identical. A depth is skipped (null) where beam pruning
  would exceed the solver's limits (candidate limit, or a time budget of 60 s) or the
  growth of the previous depths predicts more than 60 s;
- the saving per transmitter, t_beam - t_graph, and the break-even transmitter count,
  build_s / saving (inf where the graph saves nothing).

Across scenes it fits (a) the build seconds per side-rule pair (median), (b) the ratio
t_graph / t_beam per depth (median) and (c) the beam trace seconds per (candidate x
receiver) pair (median; candidates are the lengths of the generated groups, all depths of
the trace), so that the saving of a scene is predicted as (1 - ratio_d) * c * candidates
* receivers and the break-even as a * pairs / saving.

Results go to stdout (a markdown table and the fits) and
``validation/out/graph_break_even.json`` (rewritten after each scene).

Usage: .venv/bin/python validation/graph_break_even.py [--budget-min MINUTES] [--no-large]
(``--budget-min``: wall minutes the whole run should stay within, default 22; the
2 x 2 office floor runs only if its predicted time fits; ``--no-large`` never runs it.)
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # for references.visibility_scenes

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver, graph_path_solver
from raypath.visibility.graph import GraphOptions, build_graph
from references.visibility_scenes import office_floor

OUT = Path(__file__).parent / "out" / "graph_break_even.json"
DEPTHS = (1, 2, 3, 4)
N_RX = 100
LIMIT_S = 60.0          # a beam trace predicted longer than this is skipped
REPEATS = 2
T0 = time.perf_counter()


def arg(name, default):
    if name in sys.argv:
        return float(sys.argv[sys.argv.index(name) + 1])
    return default


BUDGET_S = 60.0 * arg("--budget-min", 22.0)


# ------------------------------------------------------------------ inputs
def free_space(scene, points, n_dir=7, seed=1):
    """True where a point lies in free space: most of ``n_dir`` random rays from it do not
    first meet the back side of a triangle of a closed solid."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n_dir, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    V, T = scene.vertices, scene.triangles
    normal = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    o = np.repeat(points, n_dir, axis=0)
    dd = np.tile(d, (len(points), 1))
    h = scene.raycaster.intersect(o, dd)
    tri = np.maximum(h.triangle, 0)
    back = h.hit & scene.triangle_closed[tri] & (np.einsum("ij,ij->i", normal[tri], dd) > 0)
    return back.reshape(len(points), n_dir).mean(axis=1) < 0.5


def receivers(scene, rng, n=N_RX, height=1.5, margin=0.3):
    lo, hi = scene.bounds
    out = []
    while sum(len(o) for o in out) < n:
        p = np.column_stack([rng.uniform(lo[0] + margin, hi[0] - margin, 4 * n),
                             rng.uniform(lo[1] + margin, hi[1] - margin, 4 * n),
                             np.full(4 * n, height)])
        out.append(p[free_space(scene, p)])
    return np.concatenate(out)[:n]


def scenes(include_large):
    for name in ("street_canyon", "two_rooms", "office"):
        s = load_scene(name)
        yield name, s, np.asarray(s.transmitters[0].position, float)
    yield "office_floor 1x2", office_floor(rooms_x=1, desks=False), np.array([2.5, 5.0, 2.5])
    if include_large():
        yield "office_floor 2x2", office_floor(rooms_x=2, desks=False), np.array([2.5, 5.0, 2.5])


# ------------------------------------------------------------------ timing
def timed(solver, scene, tx, rx, repeats=REPEATS):
    """(min seconds, result, runs); the second run is left out when the first is long."""
    best, res, runs = math.inf, None, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = solver.trace(scene, tx, rx)
        best = min(best, time.perf_counter() - t0)
        runs += 1
        if best > LIMIT_S / 2:
            break
    return best, res, runs


def same_paths(a, b):
    return (a.num_paths == b.num_paths and np.array_equal(a.primitives, b.primitives)
            and np.array_equal(a.rx, b.rx))


def run_scene(name, scene, tx, rx):
    F, W = len(scene.faces), len(scene.wedges)
    print(f"\n## {name}: {scene.num_triangles} triangles, {F} faces, {W} wedges; "
          f"tx {tx.tolist()}, {len(rx)} receivers", flush=True)
    t0 = time.perf_counter()
    graph = build_graph(scene, GraphOptions(workers=2))
    build = time.perf_counter() - t0
    s = graph.stats
    print(f"graph: {s['nodes']} nodes, {s['side_rule_pairs']:,} pairs, {s['arcs']:,} arcs, "
          f"build {build:.2f} s", flush=True)
    # warm-up (numba kernels, Embree scene), untimed
    for solver in (PathSolver(1, 0, 1, pruning="beam"),
                   graph_path_solver(scene, graph, max_num_reflections=1,
                                     max_num_transmissions=0, max_depth=1)):
        solver.trace(scene, tx, rx)
    base = {"scene": name, "triangles": int(scene.num_triangles), "faces": F, "wedges": W,
            "nodes": int(s["nodes"]), "pairs": int(s["side_rule_pairs"]), "arcs": int(s["arcs"]),
            "build_s": build, "tx": tx.tolist(), "receivers": len(rx)}
    rows, prev = [], None
    for d in DEPTHS:
        row = dict(base, d=d, t_beam_s=None, t_graph_s=None, saving_s=None, break_even_tx=None,
                   paths=None, identical=None, cand_beam=None, cand_graph=None, beam_runs=0,
                   graph_runs=0, skipped=None)
        ref = None
        pred = None
        if prev is not None and prev["t_beam_s"] is not None and len(prev["cand_beam"]) >= 2:
            c = prev["cand_beam"]
            growth = c[-1] / max(c[-2], 1)
            pred = prev["t_beam_s"] * (sum(c) + c[-1] * growth) / max(sum(c), 1)
        if prev is not None and prev["t_beam_s"] is None:
            row["skipped"] = "beam: skipped at a lower depth"
        elif pred is not None and pred > LIMIT_S:
            row["skipped"] = f"beam: predicted {pred:.0f} s from the growth of depth {d - 1}"
        else:
            try:
                solver = PathSolver(d, 0, d, pruning="beam", budget_s=LIMIT_S)
                row["t_beam_s"], ref, row["beam_runs"] = timed(solver, scene, tx, rx)
                row["cand_beam"] = [int(n) for n in ref.stats["candidates"]]
            except (RaypathError, MemoryError) as e:
                row["skipped"] = f"beam: {type(e).__name__}: {str(e)[:160]}"
        try:
            solver = graph_path_solver(scene, graph, max_num_reflections=d,
                                       max_num_transmissions=0, max_depth=d, budget_s=LIMIT_S)
            reps = REPEATS if ref is not None else 1
            row["t_graph_s"], got, row["graph_runs"] = timed(solver, scene, tx, rx, reps)
            row["cand_graph"] = [int(n) for n in got.stats["candidates"]]
            row["paths"] = int(got.num_paths)
            if ref is not None:
                row["identical"] = bool(same_paths(ref, got))
        except (RaypathError, MemoryError) as e:
            row["skipped"] = (row["skipped"] or "") + f"; graph: {type(e).__name__}"
        if row["t_beam_s"] is not None and row["t_graph_s"] is not None:
            row["saving_s"] = row["t_beam_s"] - row["t_graph_s"]
            row["break_even_tx"] = build / row["saving_s"] if row["saving_s"] > 0 else math.inf
        print(f"  d={d}: beam {fmt(row['t_beam_s'], 3)} s (cand {row['cand_beam']}), graph "
              f"{fmt(row['t_graph_s'], 3)} s (cand {row['cand_graph']}), paths {row['paths']}, "
              f"identical {row['identical']}{'; ' + row['skipped'] if row['skipped'] else ''}  "
              f"[{time.perf_counter() - T0:.0f} s]", flush=True)
        rows.append(row)
        prev = row
    return rows


# ------------------------------------------------------------------ report
def fmt(v, digits=3):
    if v is None:
        return "null"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return f"{v:,}" if isinstance(v, int) else str(v)


def table(rows):
    cols = ["scene", "faces", "wedges", "nodes", "pairs", "build_s", "d", "t_beam_s",
            "t_graph_s", "saving_s", "break_even_tx"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines)


def fits(rows):
    by_scene = {r["scene"]: r for r in rows}
    per_pair = [r["build_s"] / r["pairs"] for r in by_scene.values() if r["pairs"]]
    out = {"build_s_per_pair_median": float(np.median(per_pair)) if per_pair else None,
           "build_s_per_pair": {k: r["build_s"] / r["pairs"] for k, r in by_scene.items()},
           "ratio_graph_over_beam_median": {}, "ratio_graph_over_beam": {},
           "beam_s_per_candidate_receiver_pair": {}}
    done = [r for r in rows if r["t_beam_s"] is not None and r["t_graph_s"] is not None]
    for d in DEPTHS:
        ratios = {r["scene"]: r["t_graph_s"] / r["t_beam_s"] for r in done if r["d"] == d}
        out["ratio_graph_over_beam"][d] = ratios
        out["ratio_graph_over_beam_median"][d] = (float(np.median(list(ratios.values())))
                                                  if ratios else None)
    per = {f"{r['scene']} d={r['d']}": r["t_beam_s"] / (sum(r["cand_beam"]) * r["receivers"])
           for r in done if sum(r["cand_beam"])}
    out["beam_s_per_candidate_receiver_pair"] = per
    out["beam_s_per_candidate_receiver_pair_median"] = (float(np.median(list(per.values())))
                                                        if per else None)
    big = [r for r in done if r["t_beam_s"] > 0.5]     # past the fixed costs
    if big:
        out["beam_s_per_candidate_receiver_pair_median_over_0.5s"] = float(np.median(
            [r["t_beam_s"] / (sum(r["cand_beam"]) * r["receivers"]) for r in big]))
    # the prediction (1 - ratio_d) * c * pairs against the measured saving
    c, rd = out["beam_s_per_candidate_receiver_pair_median"], out["ratio_graph_over_beam_median"]
    for r in rows:
        if r in done and c is not None and rd[r["d"]] is not None:
            r["saving_predicted_s"] = (1 - rd[r["d"]]) * c * sum(r["cand_beam"]) * r["receivers"]
    return out


def save(rows, fit, extra):
    OUT.parent.mkdir(parents=True, exist_ok=True)
    clean = lambda v: None if isinstance(v, float) and math.isinf(v) else v   # noqa: E731
    data = {"rows": [{k: (("inf" if isinstance(v, float) and math.isinf(v) else v))
                      for k, v in r.items()} for r in rows],
            "fits": fit, **{k: clean(v) for k, v in extra.items()}}
    OUT.write_text(json.dumps(data, indent=2, default=float))


def main(include_large=True):
    rng = np.random.default_rng(0)
    rows = []
    last_floor = {}

    def large_fits():
        if not include_large or not last_floor:
            return False
        elapsed = time.perf_counter() - T0
        # build scales with the pairs (~ nodes^2), traces with faces^depth at worst;
        # the 2 x 2 floor has about 1.55x the nodes of the 1 x 2 floor
        pred = last_floor["build_s"] * 1.55 ** 2 + last_floor["trace_s"] * 1.55 ** 4
        print(f"\n[2 x 2 office floor predicted {pred:.0f} s; elapsed {elapsed:.0f} s of "
              f"{BUDGET_S:.0f} s]", flush=True)
        return elapsed + pred < BUDGET_S

    for name, scene, tx in scenes(large_fits):
        rx = receivers(scene, rng)
        t_scene = time.perf_counter()
        scene_rows = run_scene(name, scene, tx, rx)
        rows += scene_rows
        if name.startswith("office_floor 1x2"):
            last_floor.update(build_s=scene_rows[0]["build_s"],
                              trace_s=time.perf_counter() - t_scene - scene_rows[0]["build_s"])
        save(rows, fits(rows), {"total_s": time.perf_counter() - T0})
    fit = fits(rows)
    print("\n" + table(rows))
    print(f"\n(a) build seconds per side-rule pair (median over scenes): "
          f"{fit['build_s_per_pair_median']:.3g} s "
          f"({', '.join(f'{k} {v:.3g}' for k, v in fit['build_s_per_pair'].items())})")
    print("(b) t_graph / t_beam (median over scenes): " + ", ".join(
        f"d={d} {fmt(v)}" for d, v in fit["ratio_graph_over_beam_median"].items()))
    print(f"(c) beam seconds per (candidate x receiver) pair (median): "
          f"{fmt(fit['beam_s_per_candidate_receiver_pair_median'])}"
          + (f"; over traces > 0.5 s: "
             f"{fmt(fit['beam_s_per_candidate_receiver_pair_median_over_0.5s'])}"
             if "beam_s_per_candidate_receiver_pair_median_over_0.5s" in fit else ""))
    print("predicted saving (1 - ratio_d) * c * candidates * receivers vs measured:")
    for r in rows:
        if "saving_predicted_s" in r:
            print(f"  {r['scene']} d={r['d']}: predicted {r['saving_predicted_s']:.3g} s, "
                  f"measured {r['saving_s']:.3g} s")
    total = time.perf_counter() - T0
    save(rows, fit, {"total_s": total})
    print(f"\ntotal {total:.0f} s; written {OUT}")


if __name__ == "__main__":
    main(include_large="--no-large" not in sys.argv)
