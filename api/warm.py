"""Warm-up of the job fork server: imported there once, it loads the shipped scenes
and runs one tiny paths solve and one tiny coverage map, so that every job process it
forks starts with those scenes built, the compiled kernels and the ray caster's
library loaded (a small synchronous paths request on a shipped scene then takes
about 0.1 s instead of 0.6 s)."""

from __future__ import annotations

import logging
from pathlib import Path

SHIPPED: dict[str, object] = {}
"""Built shipped scenes by their file's path (shared copy-on-write with the jobs)."""


def job_scene(path: str):
    """The scene a job names by its server-chosen path: a preloaded shipped scene when it
    is one (and its file is unchanged), else loaded from the file."""
    from raypath.simulator.io.scenes import load_scene

    entry = SHIPPED.get(str(path))
    if entry is not None and entry[0] == _stamp(path):
        return entry[1]
    return load_scene(path)


def _stamp(path) -> tuple[int, int] | None:
    try:
        stat = Path(path).stat()
    except OSError:
        return None
    return stat.st_mtime_ns, stat.st_size


def warm_up() -> None:
    """Solve a few paths and a 16-cell map in the shipped office (errors only logged)."""
    try:
        from raypath.simulator.coverage.grid import plane_grid
        from raypath.simulator.coverage.solver import CoverageSolver
        from raypath.simulator.io.scenes import load_scene
        from raypath.simulator.paths.solver import PathSolver

        from raypath.simulator.io.scenes import shipped_scenes
        from raypath.api.scenes import named_scene_path

        for name in shipped_scenes():
            path = named_scene_path(name)
            SHIPPED[str(path)] = (_stamp(path), load_scene(path))
        scene = SHIPPED[str(named_scene_path("office"))][1]
        centre = scene.bounds.mean(axis=0)
        PathSolver(max_num_reflections=2, max_num_transmissions=1)(
            scene, centre, [centre + [0.5, 0.3, -0.2]], 3.5e9)
        (x0, y0, _), (x1, y1, _) = scene.bounds
        grid = plane_grid([x0, y0, x1, y1], float(centre[2]) - 0.3, (x1 - x0) / 4)
        CoverageSolver(max_num_reflections=1)(scene, [centre], grid, 3.5e9)
    except Exception:  # a failed warm-up costs time, never the service
        logging.getLogger("raypath.api").exception("warm-up of the job fork server failed")


warm_up()
