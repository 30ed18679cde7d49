"""Visibility graph benchmark: build time, arcs kept, candidate sequences, path-solver speed-up.

For each scene (the generated office floor of ``references/visibility_scenes.py`` and
the shipped street canyon) this prints

- the graph build: nodes, side-rule pairs, verdicts (visible with witness,
  uncertain and kept, invisible by a rule, invisible proven in line space),
  directed arcs against all ordered (node, side) pairs, build time on 2 workers;
- candidate sequences of the path tree at depths 1-4 (reflections only) with no
  pruning (counted in closed form, F (F - 1)^(d - 1), where enumerating would
  exceed the solver's limit), beam pruning and graph + beam pruning;
- the path solver's geometric stage timed with beam pruning and with graph + beam
  pruning in the same run (same transmitter and receivers), and their ratio; the
  path sets are checked to be identical.

Results go to stdout (a markdown table) and
``validation/out/visibility_graph_<ROOMS_X>x2.json``.

Usage: .venv/bin/python validation/visibility_graph.py [ROOMS_X] [--check]   (default 4)
(``--check`` also runs the tests' losslessness checks on the built graphs.)
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # for references.visibility_scenes

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.io.visibility_cache import save_graph
from raypath.simulator.paths.candidates import BeamPruned, FaceGeometry
from raypath.simulator.paths.graph_pruning import GraphPruned
from raypath.simulator.paths.solver import graph_path_solver
from raypath.simulator.paths.solver import PathSolver
from raypath.visibility.graph import GraphOptions, build_graph
from references.visibility_scenes import check_witnesses, missed_visible_pairs, office_floor

OUT_DIR = Path(__file__).parent / "out"
CHECK = "--check" in sys.argv


def candidates_per_depth(generator, geometry, tx, max_depth=4):
    out = []
    for d in range(1, max_depth + 1):
        try:
            groups = generator.generate(geometry, tx, d, 0, d)
            out.append(int(len(groups[-1])))
        except RaypathError:
            out.append(None)   # over the solver's enumeration limit
    return out


def run(name, scene, tx, rx, depth_for_timing=3):
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    print(f"\n## {name}: {scene.num_triangles} triangles, {len(scene.faces)} faces, "
          f"{len(scene.wedges)} wedges", flush=True)
    t0 = time.perf_counter()
    stages = []

    def progress(stage, fraction):
        if stage not in stages:
            stages.append(stage)
            print(f"  {time.perf_counter() - t0:7.1f} s  {stage}", flush=True)

    graph = build_graph(scene, GraphOptions(workers=2), progress=progress)
    build = time.perf_counter() - t0
    s = graph.stats
    save_graph(graph, OUT_DIR / f"visibility_graph_{name.split()[0]}_{scene.num_triangles}.npz")
    print(f"graph: {s['nodes']} nodes, {s['side_rule_pairs']} pairs after side rules; visible "
          f"{s['visible']}, uncertain (kept) {s['uncertain']} "
          f"({100 * s['uncertain'] / max(s['side_rule_pairs'], 1):.2f} %; by reason "
          f"{s.get('uncertain_reasons', {})}), invisible by rule "
          f"{s['invisible_rule']}, proven invisible {s['invisible_proven']} "
          f"({s['single_occluder_proofs']} by one occluder); arcs {s['arcs']} of "
          f"{s['node_pairs']} ordered pairs ({100 * s['density']:.2f} %); build {build:.1f} s "
          f"on 2 workers ({1e3 * s['seconds_per_pair']:.2f} ms per pair)", flush=True)
    checks = {}
    if CHECK:   # the losslessness checks of the tests, on the same graph
        checks["witnesses_checked"] = check_witnesses(scene, graph, caster=scene.raycaster)
        missed = missed_visible_pairs(scene, graph, per_pair=24)
        checks["missed_visible_pairs"] = len(missed)
        print(f"checks: {checks['witnesses_checked']} witnesses free; dense sampling (24 "
              f"segments per node pair) finds {len(missed)} visible pairs without an arc",
              flush=True)
    F = len(scene.faces)
    geometry = FaceGeometry.from_scene(scene)
    brute = [F * (F - 1) ** (d - 1) for d in range(1, 5)]
    # beam pruning alone at depth 4 needs more than 24 GB past ~300 faces (the 8 x 2 floor)
    beam_depth = 4 if F <= 300 else 3
    beam = candidates_per_depth(BeamPruned(), geometry, tx, beam_depth) + [None] * (4 - beam_depth)
    gp = candidates_per_depth(GraphPruned(graph, scene), geometry, tx)
    # timing of the geometric stage, same inputs, one run
    solver_beam = PathSolver(depth_for_timing, 0, depth_for_timing, pruning="beam")
    solver_graph = graph_path_solver(scene, graph, max_num_reflections=depth_for_timing,
                                     max_num_transmissions=0, max_depth=depth_for_timing)
    t0 = time.perf_counter()
    ref = solver_beam.trace(scene, tx, rx)
    t_beam = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = solver_graph.trace(scene, tx, rx)
    t_graph = time.perf_counter() - t0
    same = (ref.num_paths == got.num_paths and np.array_equal(ref.primitives, got.primitives)
            and np.array_equal(ref.rx, got.rx))
    result = {"scene": name, "triangles": scene.num_triangles, "faces": F,
              "wedges": len(scene.wedges), "graph": s, "build_seconds_wall": build,
              "candidates": {"none": brute, "beam": beam, "graph": gp},
              "trace": {"depth": depth_for_timing, "receivers": len(rx), "paths": ref.num_paths,
                        "beam_seconds": t_beam, "graph_seconds": t_graph,
                        "speedup": t_beam / t_graph if t_graph > 0 else None,
                        "identical_paths": bool(same)}, "checks": checks}
    print("| depth | no pruning | beam | graph + beam |\n|---:|---:|---:|---:|")
    for d in range(4):
        fmt = lambda v: "> 5e7 (limit) or not run" if v is None else f"{v:,}"  # noqa: E731
        print(f"| {d + 1} | {brute[d]:,} | {fmt(beam[d])} | {fmt(gp[d])} |")
    print(f"geometric stage, depth {depth_for_timing}, {len(rx)} receivers, {ref.num_paths} paths: "
          f"beam {t_beam:.2f} s, graph + beam {t_graph:.2f} s, speed-up "
          f"{t_beam / t_graph:.2f}x; identical path sets: {same}", flush=True)
    return result


def main(rooms_x: int = 4) -> None:
    rng = np.random.default_rng(0)
    results = []
    floor = office_floor(rooms_x=rooms_x)
    lo, hi = floor.bounds
    rx = np.column_stack([rng.uniform(lo[0] + 0.3, hi[0] - 0.3, 200),
                          rng.uniform(lo[1] + 0.3, hi[1] - 0.3, 200), np.full(200, 1.2)])
    results.append(run(f"office floor ({rooms_x} x 2 rooms)", floor, np.array([2.5, 5.0, 2.5]), rx))
    street = load_scene("street_canyon")
    lo, hi = street.bounds
    rx = np.column_stack([rng.uniform(lo[0], hi[0], 200), rng.uniform(lo[1], hi[1], 200),
                          np.full(200, 1.5)])
    tx = np.asarray(street.transmitters[0].position if street.transmitters else 0.5 * (lo + hi))
    results.append(run("street canyon", street, tx, rx))
    out = OUT_DIR / f"visibility_graph_{rooms_x}x2.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=float))
    print(f"\nwritten {out}")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(int(args[0]) if args else 4)
