"""Coverage maps side by side with Sionna RT's RadioMapSolver: accuracy and error versus run time.

Same scene, transmitter, frequency, materials (Sionna's thin slabs), grid and orders
(specular reflections only, refraction and diffraction off on both sides). Sionna's
map is an incoherent, cell-averaged path gain from shooting rays; raypath's is the
deterministic incoherent path gain averaged over k x k points per cell.

For each Sionna ray count (samples_per_tx) and each raypath sub-sampling k it prints
the run time (warm: Sionna's kernels are compiled by a first call outside the timing)
and the RMSE [dB] against Sionna's largest-ray-count map, over the cells where both
have signal; a plot of error versus time goes to validation/out/.

Usage: .venv/bin/python validation/coverage_vs_sionna.py [SCENE] [MAX_LOG10_RAYS]
          [--depth 3] [--raypath points:1,points:2,points:4,points:8] [--min-log-rays 4]
          [--diffraction] [--no-lit-region] [--diffraction-model sionna]
   e.g. ... simple_street_canyon 8
        ... etoile 7 --depth 2 --raypath points:1,adaptive:4 --min-log-rays 5
        ... simple_street_canyon 7 --diffraction --raypath points:1,adaptive:4

With ``--diffraction`` Sionna's RadioMapSolver runs with ``diffraction=True``
(``edge_diffraction=False``: the scene's buildings are closed, they have no free
edges) and ``diffraction_lit_region`` as given. Its radio map adds *first-order
diffraction from the transmitter only* (LOS -> wedge -> cell; no reflection before
or after the edge) to the reflections up to ``depth``. raypath's like-for-like map
is therefore the sum of its reflection map (``depth``) and a diffraction-only map
(``max_num_reflections=0, max_num_diffractions=1, max_depth=1, los=False``), both
with the ``sionna`` diffraction model by default; the run times add up. A last line
gives raypath's full map with one diffraction anywhere in paths of up to ``depth``
interactions (RD, DR, RDR, ...), which Sionna's radio map does not have.

``--raypath`` lists raypath settings as MODE:K (``points``: k x k sub-samples per
cell; ``adaptive``: adaptive cell averaging refined with k x k points); the
self-convergence line uses the last setting as raypath's reference.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")

from raypath.simulator.coverage.grid import plane_grid  # noqa: E402
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.io.scenes import load_scene  # noqa: E402

SETUPS = {
    "simple_street_canyon": {"tx": [0.0, 0.0, 10.0], "center": [0.0, 0.0, 1.5],
                             "size": [180.0, 120.0], "cell": 2.0},
    "etoile": {"tx": [-160.0, 70.0, 20.0], "center": [-150.0, 50.0, 1.5],
               "size": [300.0, 300.0], "cell": 4.0},
}
FREQUENCY = 3.5e9
DEPTH = 3


def sionna_map(name, setup, samples, depth=DEPTH, diffraction=False, lit_region=True, seed=1):
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_mono_polarized")
    import sionna.rt as rt

    scene = rt.load_scene(getattr(rt.scene, name), merge_shapes=True)
    scene.frequency = FREQUENCY
    scene.tx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.add(rt.Transmitter(name="tx", position=mi.Point3f(setup["tx"])))
    solver = rt.RadioMapSolver()
    kwargs = dict(center=mi.Point3f(setup["center"]), orientation=mi.Point3f(0, 0, 0),
                  size=mi.Point2f(setup["size"]), cell_size=mi.Point2f(setup["cell"], setup["cell"]),
                  max_depth=depth, los=True, specular_reflection=True, diffuse_reflection=False,
                  refraction=False, diffraction=bool(diffraction), edge_diffraction=False,
                  diffraction_lit_region=bool(lit_region))
    solver(scene, samples_per_tx=1000, **kwargs)  # compile kernels (warm timings below)
    out = {}
    for n in samples:
        t0 = time.perf_counter()
        rm = solver(scene, samples_per_tx=int(n), seed=seed, **kwargs)
        gain = np.array(rm.path_gain)[0]
        out[n] = (gain, time.perf_counter() - t0)
        centers = np.array(rm.cell_centers)
    return out, centers


def rmse_db(a, b):
    both = (a > 0) & (b > 0)
    if not both.any():
        return float("nan"), 0
    d = 10 * np.log10(a[both]) - 10 * np.log10(b[both])
    return float(np.sqrt(np.mean(d ** 2))), int(both.sum())


def _raypath_map(scene, setup, grid, depth, mode, k, diffraction, lit_region, model,
                 mixed=False):
    """raypath's map (linear path gain) comparable with Sionna's, and its run time [s]."""
    from raypath.simulator.coverage.tree import clear_path_trees

    common = dict(sub_samples=k, cell_average=mode, mask_buildings=False)
    diff = dict(diffraction_lit_region=lit_region, diffraction_model=model)
    if mixed:
        solvers = [CoverageSolver(max_num_reflections=depth, max_num_diffractions=1,
                                  max_depth=depth, **diff, **common)]
    else:
        solvers = [CoverageSolver(max_num_reflections=depth, **common)]
        if diffraction:
            solvers.append(CoverageSolver(max_num_reflections=0, max_num_diffractions=1,
                                          max_depth=1, los=False, **diff, **common))
    lin, seconds, meta = 0.0, 0.0, []
    for solver in solvers:
        clear_path_trees()          # a new transmitter: the tree is part of the time
        t0 = time.perf_counter()
        cmap = solver(scene, [setup["tx"]], grid, FREQUENCY)
        seconds += time.perf_counter() - t0
        lin = lin + np.where(np.isfinite(cmap.path_gain_db[0]),
                             10 ** (cmap.path_gain_db[0] / 10), 0.0)
        meta.append((cmap.metadata["pruning_used"], cmap.metadata["timings"],
                     cmap.metadata["candidates_per_transmitter"]))
    return lin, seconds, meta


def main(name="simple_street_canyon", max_log_rays=7, depth=DEPTH,
         raypath=(("points", 1), ("points", 2), ("points", 4), ("points", 8)), min_log_rays=4,
         diffraction=False, lit_region=True, model="sionna"):
    setup = SETUPS[name]
    samples = [10 ** k for k in range(int(min_log_rays), int(max_log_rays) + 1)]
    s_maps, centers = sionna_map(name, setup, samples, depth, diffraction, lit_region)
    ref, _ = s_maps[samples[-1]]
    scene = load_scene(f"sionna:{name}")
    cx, cy, cz = setup["center"]
    sx, sy = setup["size"]
    grid = plane_grid([cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2], cz, setup["cell"])
    assert grid.shape == ref.shape, (grid.shape, ref.shape)
    assert np.allclose(grid.points[:, :2], centers.reshape(-1, 3)[:, :2], atol=1e-3)
    rows = []
    for n in samples:
        gain, seconds = s_maps[n]
        err, cells = rmse_db(gain, ref)
        rows.append(("sionna", f"samples_per_tx=1e{int(np.log10(n))}", seconds, err, cells))
    r_maps = {}
    for mode, k in raypath:
        lin, seconds, meta = _raypath_map(scene, setup, grid, depth, mode, k, diffraction,
                                          lit_region, model)
        r_maps[(mode, k)] = lin
        err, cells = rmse_db(lin, ref)
        rows.append(("raypath", f"{mode} k={k}", seconds, err, cells))
        print(rows[-1], meta, flush=True)
    if diffraction:
        mode, k = raypath[-1]
        lin, seconds, meta = _raypath_map(scene, setup, grid, depth, mode, k, diffraction,
                                          lit_region, model, mixed=True)
        err, cells = rmse_db(lin, ref)
        rows.append(("raypath", f"{mode} k={k} +RD,DR..", seconds, err, cells))
        print(rows[-1], meta, flush=True)
    last = tuple(raypath[-1])
    self_err = {f"{m} k={k}": rmse_db(r_maps[(m, k)], r_maps[last])[0] for m, k in raypath[:-1]}
    what = (f"reflections + first-order diffraction ({model}, lit region "
            f"{'on' if lit_region else 'off'})" if diffraction else "reflections")
    print(f"{name}: tx {setup['tx']}, {FREQUENCY / 1e9:g} GHz, depth {depth} ({what}), "
          f"{grid.shape[1]} x {grid.shape[0]} cells of {setup['cell']} m")
    print(f"{'tool':<9}{'setting':<22}{'time [s]':>10}{'RMSE vs Sionna 1e' + str(int(np.log10(samples[-1]))) + ' [dB]':>30}{'cells':>8}")
    for tool, setting, seconds, err, cells in rows:
        print(f"{tool:<9}{setting:<22}{seconds:>10.2f}{err:>30.2f}{cells:>8}")
    print(f"raypath self-convergence (RMSE vs {last[0]} k={last[1]}) [dB]: "
          + ", ".join(f"{k}: {v:.2f}" for k, v in self_err.items()))
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    tag = f"{name}_depth{depth}" + ("_diffraction" if diffraction else "")
    (out / f"coverage_vs_sionna_{tag}.json").write_text(json.dumps(
        {"rows": rows, "self_convergence_db": self_err}, indent=1))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for tool, marker in (("sionna", "o-"), ("raypath", "s-")):
            pts = [(r[2], r[3]) for r in rows if r[0] == tool]
            ax.loglog(*zip(*pts), marker, label=tool)
        ax.set_xlabel("run time [s]")
        ax.set_ylabel(f"RMSE vs Sionna 1e{int(np.log10(samples[-1]))} rays [dB]")
        ax.set_title(f"coverage error vs run time: {name}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.savefig(out / f"coverage_vs_sionna_{tag}.png", dpi=110,
                    bbox_inches="tight")
    except ImportError:
        pass


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("scene", nargs="?", default="simple_street_canyon")
    ap.add_argument("max_log_rays", nargs="?", type=int, default=7)
    ap.add_argument("--depth", type=int, default=DEPTH)
    ap.add_argument("--raypath", default="points:1,points:2,points:4,points:8")
    ap.add_argument("--min-log-rays", type=int, default=4)
    ap.add_argument("--diffraction", action="store_true",
                    help="first-order diffraction on both sides (see the module docstring)")
    ap.add_argument("--no-lit-region", dest="lit_region", action="store_false")
    ap.add_argument("--diffraction-model", default="sionna")
    a = ap.parse_args()
    settings = tuple((m, int(k)) for m, k in (x.split(":") for x in a.raypath.split(",")))
    main(a.scene, a.max_log_rays, a.depth, settings, a.min_log_rays, a.diffraction,
         a.lit_region, a.diffraction_model)
