"""Tasks of coverage maps run on forked workers (:mod:`raypath.simulator.tasks`).

Each reads the map's inputs from :data:`raypath.simulator.tasks.SHARED` and gets an
index range: :func:`points_task` a tile of points, :func:`pairs_task` a chunk of
(candidate, point) pairs of the adaptive refinement.
"""

from __future__ import annotations


import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator.coverage.evaluation import field_at, solve_keyed_pairs, trace_points
from raypath.simulator.paths.geometry import PathGeometry
from raypath.simulator.tasks import SHARED

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


PAIR_CHUNK = 1 << 20
"""(candidate, point) pairs refined together in adaptive cell averaging; bounds memory."""


def points_task(bounds: tuple[int, int]) -> tuple:
    """One tile of points ``bounds`` (flat indices: ``s["points"]`` or, given ``s["cells"]``,
    the k x k sub-points of those cells, made here so that memory follows the tile):
    per path (point, candidate key, a, delay), warnings, stats."""
    s = SHARED
    if "cells" in s:
        k2 = s["k"] ** 2
        first, last = bounds[0] // k2, -(-bounds[1] // k2)
        pts = s["grid"].cell_sub_points(s["cells"][first:last], s["k"])
        pts = pts[bounds[0] - first * k2:bounds[1] - first * k2]
    else:
        pts = s["points"][bounds[0]:bounds[1]]
    stats: dict = {}
    geom, key = trace_points(s["scene"], s["tree"], s["tx"], pts, s["los"], stats,
                              s["lit_region"])
    a, warnings = field_at(s["scene"], geom, s["tx"], s["frequency_hz"], s["surface_model"],
                         s["diffraction_model"])
    delay = geom.lengths() / SPEED_OF_LIGHT if geom.num_paths else np.zeros(0)
    return geom.rx + bounds[0], key, a, delay, warnings, stats


def pairs_task(bounds: tuple[int, int]) -> tuple:
    """Adaptive refinement, one chunk of (candidate key, point) pairs (chunks hold whole
    cells): per (candidate, cell) reached, the cell position, the key, the number of
    sub-sample points reached and the power of the path to the reached point nearest
    their centroid (one physical evaluation per candidate and cell), or, for the pairs
    marked in ``s["pair_every"]`` (steep fields), the mean power over the points reached."""
    s = SHARED
    pair_key = s["pair_key"][bounds[0]:bounds[1]]
    pair_every = s["pair_every"][bounds[0]:bounds[1]]
    ucells, cinv = np.unique(s["pair_cell"][bounds[0]:bounds[1]], return_inverse=True)
    k2 = s["k"] ** 2
    pts = s["grid"].cell_sub_points(ucells, s["k"])
    key = np.repeat(pair_key, k2)
    ridx = np.repeat(cinv.reshape(-1) * k2, k2) + np.tile(np.arange(k2), len(pair_key))
    stats: dict = {}
    geom, k = solve_keyed_pairs(s["scene"], s["tree"], s["tx"], pts, key, ridx, stats,
                                 s["lit_region"])
    if not geom.num_paths:
        return np.zeros(0, np.int64), k, np.zeros(0, np.int64), np.zeros(0), [], stats
    n_u = len(pts) // k2
    group = (k + 1) * n_u + geom.rx // k2
    uniq, inv, count = np.unique(group, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    xy = pts[geom.rx]
    centroid = np.stack([np.bincount(inv, weights=xy[:, i]) for i in range(3)], axis=1) / count[:, None]
    dist = np.linalg.norm(xy - centroid[inv], axis=1)
    order = np.lexsort((dist, inv))
    first = order[np.concatenate([[0], np.cumsum(count)[:-1]])]
    every = np.isin(uniq, (pair_key[pair_every] + 1) * n_u + cinv.reshape(-1)[pair_every])
    paths = np.concatenate([first[~every], np.flatnonzero(every[inv])])
    rep = PathGeometry(transmitters=geom.transmitters, receivers=pts, rx=geom.rx[paths],
                       num_interactions=geom.num_interactions[paths], types=geom.types[paths],
                       primitives=geom.primitives[paths], vertices=geom.vertices[paths],
                       stats=stats)
    a, warnings = field_at(s["scene"], rep, s["tx"], s["frequency_hz"], s["surface_model"],
                         s["diffraction_model"])
    power = np.zeros(len(uniq))
    power[~every] = np.abs(a[:np.count_nonzero(~every)]) ** 2
    power += np.bincount(inv[paths[np.count_nonzero(~every):]],
                         weights=np.abs(a[np.count_nonzero(~every):]) ** 2,
                         minlength=len(uniq)) / count
    return ucells[geom.rx[first] // k2], k[first], count, power, warnings, stats
