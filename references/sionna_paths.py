"""Sionna RT path sets on its shipped scenes, for side-by-side comparison with raypath
(tests/test_paths_sionna.py and validation/paths_vs_sionna.py).
"""

from __future__ import annotations


from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.sionna_bridge import (flatten, match, run_path_solver, set_devices,
                                             sionna_scene)


CASES = {
    "simple_reflector": ([-0.5, 0.0, 1.0], [[0.5, 0.0, 1.0], [0.3, 0.2, 0.5], [0.1, -0.4, 2.0]]),
    "double_reflector": ([-15.0, 0.0, 5.0], [[-5.0, 0.0, 5.0], [-3.0, 2.0, 3.0], [-10.0, -4.0, 8.0]]),
    "triple_reflector": ([-10.0, 0.0, 5.0], [[10.0, 0.0, 5.0], [5.0, 3.0, 2.0], [15.0, -2.0, 7.0]]),
    "floor_wall": ([-1.0, 0.2, 1.5], [[1.5, -0.3, 1.0], [-1.5, 1.0, 2.0], [1.0, 1.0, 0.5]]),
    "box": ([1.0, -1.0, 2.0], [[-2.0, 3.0, 1.5], [3.0, 3.0, 4.0]]),
    "simple_street_canyon": ([0.0, 0.0, 10.0], [[30.0, 5.0, 1.5], [-40.0, -3.0, 2.0],
                                               [20.0, 30.0, 1.5]]),
}


def sionna_paths(rt, name, tx, rx, refraction):
    key = (name, refraction)
    if key not in _cache:
        scene = sionna_scene(rt, name, F)
        set_devices(rt, scene, tx, rx)
        _cache[key] = flatten(run_path_solver(rt, scene, 3, refraction))
    return _cache[key]


def compare(rt, name, refraction):
    tx, rx = CASES[name]
    scene = load_scene(f"sionna:{name}")
    ours = PathSolver(3, 3 if refraction else 0, max_depth=3)(scene, tx, rx, F)
    theirs = sionna_paths(rt, name, tx, rx, refraction)
    pairs, only_ours, only_sionna = match(ours, theirs, 1e-4 * scene.scale + 1e-4)
    return scene, ours, theirs, pairs, only_ours, only_sionna


F = 3.5e9


_cache: dict = {}
