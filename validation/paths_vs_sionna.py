"""Benchmark: raypath's PathSolver against Sionna RT's on simple_street_canyon.

Receivers on a grid in the streets (1.5 m high, outside the buildings), one
transmitter at 10 m; specular reflections only (refraction off on both sides),
depths 1..4, 1 / 100 / 10,000 receivers. Both tools run warm (one untimed call
first with the same arguments, so Dr.Jit's kernels are compiled and raypath's
caches filled), in the same process, on the same machine. Reports the times,
their ratio, the path counts of each tool, how many of Sionna's paths raypath
also finds (matched by receiver, interaction sequence and vertices) and how
raypath's time splits between its stages.

Usage::

    .venv/bin/python validation/paths_vs_sionna.py [--rx 1,100,10000] [--depths 1,2,3,4]
        [--sionna-max-work 30000]
    .venv/bin/python validation/paths_vs_sionna.py --agreement   # per-scene agreement table

``--sionna-max-work`` skips the Sionna runs whose receivers x depth exceed it
(Sionna's time grows about linearly with the receivers; the skipped cells are
printed as such, never estimated silently).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.simulator.io.scenes import load_scene  # noqa: E402
from raypath.simulator.paths.solver import PathSolver, evaluate  # noqa: E402

TX = np.array([0.0, 0.0, 10.0])
F = 3.5e9


def street_receivers(scene, n: int, height: float = 1.5) -> np.ndarray:
    """``n`` points on a regular grid at ``height``, outside every building."""
    lo, hi = scene.bounds
    side = int(np.ceil(np.sqrt(n * 3.0))) + 2
    xs = np.linspace(lo[0] + 1, hi[0] - 1, side)
    ys = np.linspace(lo[1] + 1, hi[1] - 1, side)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, height)])
    up = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    hits = scene.raycaster.intersect(pts, up)
    inside = hits.hit & (scene.faces.normal[hits.face][:, 2] > 0)
    pts = pts[~inside]
    if len(pts) < n:
        raise SystemExit(f"only {len(pts)} street points; refine the grid")
    idx = ((np.arange(n) + 0.5) * len(pts) / n).astype(int)
    return pts[idx]


def timed(fn, repeat: int = 1):
    fn()                                   # warm
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def fast_match(ours, theirs, tol: float) -> tuple[int, int]:
    """(Sionna paths raypath also finds, Sionna paths raypath misses)."""
    index: dict = {}
    for i in range(ours.num_paths):
        index.setdefault((int(ours.rx[i]), tuple(ours.interaction_letters(i))), []).append(i)
    found = missed = 0
    for j in range(len(theirs.rx)):
        cands = index.get((int(theirs.rx[j]), theirs.letters[j]), [])
        v = theirs.vertices[j]
        ok = any(len(v) == 0 or np.max(np.abs(ours.vertices[i, :len(v)] - v)) < tol for i in cands)
        found += ok
        missed += not ok
    return found, missed


def agreement() -> None:
    """Per-scene agreement table of tests/test_paths_sionna.py (depth 3, iso/V)."""
    from raypath.simulator.sionna_bridge import import_sionna_rt
    from references.sionna_paths import CASES, compare

    rt = import_sionna_rt()
    print("| scene | transmission | raypath paths | Sionna paths | matched | only raypath "
          "| only Sionna | max abs gain diff [dB] | max abs phase diff [rad] | max rel delay diff |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for refraction in (False, True):
        for name in CASES:
            _, ours, theirs, pairs, only_ours, only_sionna = compare(rt, name, refraction)
            live = [(i, j) for i, j in pairs if abs(theirs.a[j]) > 0]
            gain = max(abs(20 * np.log10(abs(ours.a[i]) / abs(theirs.a[j]))) for i, j in live)
            phase = max(abs(np.angle(ours.a[i] / theirs.a[j])) for i, j in live)
            delay = max(abs(ours.delay_s[i] / theirs.delay_s[j] - 1) for i, j in pairs)
            extra = ", ".join("".join(ours.interaction_letters(i)) for i in only_ours)
            print(f"| {name} | {'on' if refraction else 'off'} | {ours.num_paths} | "
                  f"{len(theirs.rx)} | {len(pairs)} | {len(only_ours)}{f' ({extra})' if extra else ''}"
                  f" | {len(only_sionna)} | {gain:.1e} | {phase:.1e} | {delay:.1e} |")


def _extras(scene, ours, theirs) -> str:
    """Paths raypath finds and Sionna does not, and how many pass the independent check."""
    from raypath.simulator.sionna_bridge import match
    from references.path_checks import check_geometry_independently

    if ours.num_paths > 20_000:
        return f"{ours.num_paths - len(theirs.rx)} (not checked)"
    _, only_ours, _ = match(ours, theirs, 1e-4 * scene.scale + 1e-4)
    valid = 0
    for i in only_ours:
        try:
            check_geometry_independently(scene, ours, i)
            valid += 1
        except AssertionError:
            pass
    return f"{len(only_ours)} ({valid})"


def main() -> None:
    if "--agreement" in sys.argv:
        agreement()
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--rx", default="1,100,1000,10000")
    ap.add_argument("--depths", default="1,2,3,4")
    ap.add_argument("--sionna-max-work", type=float, default=float("inf"),
                    help="skip Sionna where receivers x depth exceed this")
    ap.add_argument("--no-sionna", action="store_true")
    ap.add_argument("--sionna-cells", default="",
                    help="extra receivers:depth cells where Sionna runs regardless of "
                         "--sionna-max-work, e.g. 10000:3")
    ap.add_argument("--sionna-warm-rx", type=int, default=1000,
                    help="Sionna's untimed warm-up call uses at most this many receivers "
                         "(its kernels are compiled then; the time of one call with all "
                         "receivers is what is reported)")
    args = ap.parse_args()
    scene = load_scene("sionna:simple_street_canyon")
    rt = None
    if not args.no_sionna:
        from raypath.simulator.sionna_bridge import (flatten, import_sionna_rt, run_path_solver,
                                                     set_devices, sionna_scene)
        rt = import_sionna_rt()
        s_scene = sionna_scene(rt, "simple_street_canyon", F)
        s_solver = rt.PathSolver()
    print("| receivers | depth | raypath [s] | trace [s] | field [s] | Sionna [s] | "
          "Sionna / raypath | raypath paths | Sionna paths | Sionna paths found by raypath "
          "| raypath paths not in Sionna (independently valid) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in [int(x) for x in args.rx.split(",")]:
        rx = street_receivers(scene, n)
        if rt is not None:
            set_devices(rt, s_scene, TX, rx)
        for depth in [int(x) for x in args.depths.split(",")]:
            solver = PathSolver(depth)
            solver(scene, TX, rx, F)                                  # warm
            t = time.perf_counter()
            geometry = solver.trace(scene, TX, rx)
            t_trace = time.perf_counter() - t
            t = time.perf_counter()
            ours = evaluate(scene, geometry, F)
            t_field = time.perf_counter() - t
            t_all = t_trace + t_field
            row = [n, depth, f"{t_all:.3f}", f"{t_trace:.3f}", f"{t_field:.3f}"]
            forced = f"{n}:{depth}" in args.sionna_cells.split(",")
            if rt is None or (n * depth > args.sionna_max_work and not forced):
                row += ["not run", "", str(ours.num_paths), "", ""]
            else:
                if n > args.sionna_warm_rx:
                    set_devices(rt, s_scene, TX, rx[:args.sionna_warm_rx])
                    run_path_solver(rt, s_scene, depth, False, solver=s_solver)   # warm
                    set_devices(rt, s_scene, TX, rx)
                    t = time.perf_counter()
                    paths = run_path_solver(rt, s_scene, depth, False, solver=s_solver)
                    t_s = time.perf_counter() - t
                else:
                    t_s, paths = timed(lambda: run_path_solver(rt, s_scene, depth, False,
                                                               solver=s_solver))
                theirs = flatten(paths)
                found, missed = fast_match(ours, theirs, 1e-4 * scene.scale + 1e-4)
                row += [f"{t_s:.3f}", f"{t_s / t_all:.1f}", str(ours.num_paths),
                        str(len(theirs.rx)), f"{found} ({missed} missed)",
                        _extras(scene, ours, theirs)]
            print("| " + " | ".join(str(x) for x in row) + " |", flush=True)


if __name__ == "__main__":
    main()
