"""First-order diffracted paths of raypath against Sionna RT 2.2 on its shipped scenes
(tests/test_paths_diffraction_sionna.py and validation/diffraction_vs_sionna.py)."""

from __future__ import annotations

import numpy as np

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.sionna_bridge import (flatten, match, run_path_solver, set_devices,
                                             sionna_scene)

F = 3.5e9


CASES = {
    "simple_wedge": ([10.0, 10.0, 1.0], [[-10.0, -20.0, 2.0], [-10.0, 5.0, 1.5],
                                         [-20.0, -10.0, -3.0], [5.0, 20.0, 4.0],
                                         [-15.0, 3.0, 0.0], [-3.0, -25.0, 8.0]]),
    "simple_street_canyon": ([0.0, 0.0, 10.0], [[30.0, 5.0, 1.5], [-40.0, -3.0, 2.0],
                                                [20.0, 30.0, 1.5], [45.0, -20.0, 1.5],
                                                [-20.0, 35.0, 1.5]]),
}


def sionna_diffracted(rt, name, tx, rx, lit_region, samples=1_000_000):
    scene = sionna_scene(rt, name, F)
    set_devices(rt, scene, tx, rx)
    paths = run_path_solver(rt, scene, 1, False, samples_per_src=samples, diffraction=True,
                            edge_diffraction=True, diffraction_lit_region=lit_region)
    return flatten(paths)


def compare(rt, name, lit_region):
    tx, rx = CASES[name]
    scene = load_scene(f"sionna:{name}")
    kw = dict(max_depth=1, max_num_diffractions=1, diffraction_lit_region=lit_region)
    ours = PathSolver(1, 0, diffraction_model="sionna", **kw)(scene, tx, rx, F)
    ours_l = PathSolver(1, 0, diffraction_model="luebbers", **kw)(scene, tx, rx, F)
    theirs = sionna_diffracted(rt, name, tx, rx, lit_region)
    pairs, only_ours, only_sionna = match(ours, theirs, 1e-3 * scene.scale)
    d_pairs = [(i, j) for i, j in pairs if theirs.letters[j] == ("D",)]
    d_ours = [i for i in only_ours if tuple(ours.interaction_letters(i)) == ("D",)]
    d_sionna = [j for j in only_sionna if theirs.letters[j] == ("D",)]
    row = {"scene": name, "lit_region": lit_region, "matched": len(d_pairs),
           "only_raypath": len(d_ours), "only_sionna": len(d_sionna),
           "only_raypath_gain_db_max": (float(np.max(ours.gain_db[d_ours])) if d_ours else None)}
    if d_pairs:
        i, j = map(np.array, zip(*d_pairs))
        vert = max(float(np.max(np.abs(ours.vertices[a, 0] - theirs.vertices[b][0])))
                   for a, b in d_pairs) / scene.scale
        g_s = 20 * np.log10(np.abs(theirs.a[j]))
        row.update(
            point_rel=vert,
            delay_rel=float(np.max(np.abs(ours.delay_s[i] - theirs.delay_s[j]) / theirs.delay_s[j])),
            gain_db_sionna_model=float(np.max(np.abs(ours.gain_db[i] - g_s))),
            phase_rad_sionna_model=float(np.max(np.abs(np.angle(ours.a[i] * np.conj(theirs.a[j]))))),
            gain_db_luebbers=float(np.max(np.abs(ours_l.gain_db[i] - g_s))),
            gain_db_range=[float(g_s.min()), float(g_s.max())])
    return row
