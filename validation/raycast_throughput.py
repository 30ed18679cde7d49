"""Ray-casting throughput on this machine: closest-hit and occlusion rays per second.

Runs on Sionna's etoile and munich scenes when sionna-rt is installed, else on the
shipped street canyon, and prints a table. The numpy brute-force intersector is
timed on a small batch in the same run as the baseline, and the ratio reported;
"raw embree" is the float32 traversal alone (no float64 refinement or checks), so the
difference to "closest-hit" is the wrapper's cost.

Usage: .venv/bin/python validation/raycast_throughput.py [N_RAYS]
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np

from timing import best_of

from raypath.simulator.io.scenes import load_scene
from raypath.visibility.raycast import RayCaster




def main(n_rays: int = 1_000_000) -> None:
    names = ["street_canyon"]
    if importlib.util.find_spec("sionna") is not None:
        names += ["sionna:etoile", "sionna:munich"]
    rng = np.random.default_rng(0)
    print(f"{'scene':<22}{'triangles':>10}{'closest-hit rays/s':>20}{'occlusion segs/s':>18}"
          f"{'raw embree/s':>14}{'numpy rays/s':>14}{'embree/numpy':>14}")
    for name in names:
        scene = load_scene(name)
        rc = scene.raycaster
        lo, hi = scene.bounds
        o = rng.uniform(lo, hi, (n_rays, 3))
        o[:, 2] = rng.uniform(lo[2], lo[2] + 0.3 * (hi[2] - lo[2]), n_rays)
        d = rng.normal(size=(n_rays, 3))
        q = rng.uniform(lo, hi, (n_rays, 3))
        rc.intersect(o[:1000], d[:1000])  # warm-up
        t_hit = best_of(lambda: rc.intersect(o, d))
        t_occ = best_of(lambda: rc.occluded(o, q))
        dn = d / np.linalg.norm(d, axis=1, keepdims=True)
        zeros, infs = np.zeros(n_rays), np.full(n_rays, np.inf)
        t_raw = best_of(lambda: rc._embree.closest(o - rc.center, dn, zeros, infs))
        ref = RayCaster(scene.vertices, scene.triangles, backend="numpy")
        n_ref = max(20, 2_000_000 // scene.num_triangles)
        t_ref = best_of(lambda: ref.intersect(o[:n_ref], d[:n_ref]), repeats=1)
        hit_rate = n_rays / t_hit
        ref_rate = n_ref / t_ref
        print(f"{name:<22}{scene.num_triangles:>10}{hit_rate:>20.3g}{n_rays / t_occ:>18.3g}"
              f"{n_rays / t_raw:>14.3g}{ref_rate:>14.3g}{hit_rate / ref_rate:>14.0f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000)
