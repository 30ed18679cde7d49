"""Benchmark: the wideband physical stage against recomputing the geometry per frequency.

Scene ``sionna:simple_street_canyon``, transmitter at 10 m, receivers in the
streets (1.5 m), depth 3 with transmissions (about 1,000 paths), Sionna's
single slab. Times (best of ``--repeats``, same process, warm):

- the geometric stage (``PathSolver.trace``) once;
- the physical stage (:func:`raypath.simulator.wideband.channel.channel`) for K frequencies,
  with the default chunk size and with fixed chunk sizes;
- one frequency done the narrowband way (trace + physical stage at one
  frequency), multiplied by K: what recomputing the geometry per frequency
  costs (measured on ``--per-frequency-samples`` frequencies, then scaled;
  printed as such).

Every ratio is against a baseline timed in the same run.

Usage::

    .venv/bin/python validation/wideband_speed.py [--rx 160] [--k 256,1024,4096,16384]
        [--chunks 16,256,1024,4096] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.simulator.io.scenes import load_scene  # noqa: E402
from raypath.simulator.paths.solver import PathSolver  # noqa: E402
from raypath.simulator.wideband import channel as wideband  # noqa: E402
from validation.paths_vs_sionna import street_receivers  # noqa: E402
from validation.timing import best_of  # noqa: E402

TX = np.array([0.0, 0.0, 10.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rx", type=int, default=160)
    ap.add_argument("--k", default="256,1024,4096,16384")
    ap.add_argument("--chunks", default="16,256,1024,4096")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--per-frequency-samples", type=int, default=5)
    args = ap.parse_args()
    scene = load_scene("sionna:simple_street_canyon")
    rx = street_receivers(scene, args.rx)
    solver = PathSolver(3, 2, max_depth=3)
    geometry = solver.trace(scene, TX, rx)
    p = geometry.num_paths
    t_geom = best_of(lambda: solver.trace(scene, TX, rx), args.repeats)
    print(f"{p} paths to {len(rx)} receivers; geometric stage {t_geom:.3f} s (best of "
          f"{args.repeats})\n")

    f4096 = np.linspace(3e9, 4e9, 4096)
    t_phys_4096 = best_of(lambda: wideband.channel(scene, geometry, f4096), args.repeats)
    fs = np.linspace(3e9, 4e9, args.per_frequency_samples)

    def per_frequency():
        for f in fs:
            wideband.channel(scene, solver.trace(scene, TX, rx), [f])

    t_one = best_of(per_frequency, 1) / len(fs)
    print("| way | time for 4096 frequencies [s] | ratio |")
    print("|---|---|---|")
    print(f"| geometry once + physical stage over 4096 frequencies | {t_geom + t_phys_4096:.2f} "
          f"| 1 |")
    print(f"| geometry and physics per frequency ({len(fs)} timed, x 4096) | {4096 * t_one:.1f} "
          f"| {4096 * t_one / (t_geom + t_phys_4096):.0f} |")
    print(f"| physical stage alone | {t_phys_4096:.2f} | {t_phys_4096 / (t_geom + t_phys_4096):.2f} |")
    t_flat = best_of(lambda: wideband.channel(scene, geometry, f4096, frequency_flat=True),
                     args.repeats)
    print(f"| frequency-flat physical stage | {t_flat:.3f} | {t_flat / (t_geom + t_phys_4096):.3f} |")
    print(f"\nphysical stage: {1e9 * t_phys_4096 / (p * 4096):.0f} ns per (path, frequency)\n")

    print("| K | physical stage [s] | per frequency, relative to K = 4096 timed next to it |")
    print("|---|---|---|")
    for k in [int(v) for v in args.k.split(",")]:
        f = np.linspace(3e9, 4e9, k)
        reps = 1 if k > 4096 else args.repeats
        t = best_of(lambda: wideband.channel(scene, geometry, f), reps)
        base = best_of(lambda: wideband.channel(scene, geometry, f4096), 1)
        print(f"| {k} | {t:.3f} | {(t / k) / (base / 4096):.2f} |")
    default = max(1, wideband.CHUNK_ELEMENTS // p)
    print(f"\n| frequencies per chunk (K = 4096) | (path, frequency) pairs | time [s] | "
          f"relative to the default ({default}) timed next to it | peak memory [MB] |")
    print("|---|---|---|---|---|")
    for c in [int(v) for v in args.chunks.split(",")]:
        t = best_of(lambda: wideband.channel(scene, geometry, f4096, chunk_frequencies=c),
                    args.repeats)
        base = best_of(lambda: wideband.channel(scene, geometry, f4096), args.repeats)
        print(f"| {c} | {c * p:,} | {t:.3f} | {t / base:.2f} | "
              f"{peak_mb(lambda: wideband.channel(scene, geometry, f4096[:2 * c], chunk_frequencies=c)):.0f} |")
    one = solver.trace(scene, TX, rx[:1])
    f_big = np.linspace(3e9, 4e9, 100_000)
    t_big = best_of(lambda: wideband.channel(scene, one, f_big), 1)
    print(f"\nK = 100,000 for one receiver ({one.num_paths} paths): {t_big:.2f} s, peak "
          f"{peak_mb(lambda: wideband.channel(scene, one, f_big)):.0f} MB "
          f"(the CFR itself is {16e-6 * 100_000:.1f} MB)")


def peak_mb(fn) -> float:
    """Peak traced allocation [MB] of ``fn()`` (numpy reports its buffers to tracemalloc)."""
    import tracemalloc

    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 1e6


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
