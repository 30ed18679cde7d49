"""Paths and fields of a path tree at given points: the work of one coverage tile.

:func:`trace_points` solves every candidate of a :class:`~raypath.simulator.coverage.tree.PathTree`
at a set of points, :func:`solve_keyed_pairs` given (candidate, point) pairs only (the
refinement of adaptive maps), and :func:`field_at` the path coefficients at one frequency.
Each path carries its candidate key (the candidate's index in the tree, -1 for LOS).
"""

from __future__ import annotations


import numpy as np
import numpy.typing as npt

from raypath.simulator.coverage.tree import PathTree
from raypath.simulator.paths import diffraction
from raypath.simulator.paths.field import path_response
from raypath.simulator.paths.geometry import PathGeometry
from raypath.simulator.paths.image_method import solve_candidates, solve_pairs
from raypath.simulator.scene.devices import Receivers, Transmitter
from raypath.simulator.tiling import receiver_tiles

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def trace_points(scene, tree: PathTree, tx: FloatArray, pts: FloatArray, los: bool,
                  stats: dict, lit_region: bool = True) -> tuple[PathGeometry, IntArray]:
    """All paths from ``tx`` to ``pts`` (n, 3); per path its candidate key (-1: LOS)."""
    geometry, caster = tree.geometry, scene.raycaster
    parts = []
    if los:
        c, r, v = solve_pairs(geometry, caster, tx, pts, np.zeros((1, 0), np.int64),
                              np.zeros((1, 0), np.uint8), tx[None, None, :],
                              np.zeros(len(pts), np.int64), np.arange(len(pts)), stats)
        parts.append((r, np.zeros((len(r), 0), np.int64), np.zeros((len(r), 0), np.uint8), v,
                      np.full(len(r), -1, np.int64)))
    if tree.groups and len(pts):
        tiles = receiver_tiles(pts)
        for (faces, types, images), offset in zip(tree.groups, tree.offsets):
            if images is None:
                c, r, v = diffraction.solve_candidates(geometry, tree.wedges, caster, tx, pts,
                                                       faces, types, stats, lit_region,
                                                       tiles=tiles)
            else:
                c, r, v = solve_candidates(geometry, caster, tx, pts, faces, types, images, stats,
                                           tiles)
            parts.append((r, faces[c], types[c], v, offset + c))
    return keyed_geometry(tx, pts, parts, stats)


def solve_keyed_pairs(scene, tree: PathTree, tx: FloatArray, pts: FloatArray, key: IntArray,
                       ridx: IntArray, stats: dict, lit_region: bool = True
                       ) -> tuple[PathGeometry, IntArray]:
    """Paths of given (candidate key, point) pairs (key -1: LOS)."""
    geometry, caster = tree.geometry, scene.raycaster
    parts = []
    offsets = tree.offsets
    group = np.searchsorted(offsets, key, side="right") - 1        # -1 for LOS
    for g in range(-1, len(tree.groups)):
        sel = np.flatnonzero(group == g)
        if not len(sel):
            continue
        if g < 0:
            faces, types, images = (np.zeros((1, 0), np.int64), np.zeros((1, 0), np.uint8),
                                    tx[None, None, :])
            local = np.zeros(len(sel), np.int64)
        else:
            faces, types, images = tree.groups[g]
            local = key[sel] - offsets[g]
        if images is None:
            c, r, v = diffraction.solve_candidates(geometry, tree.wedges, caster, tx, pts, faces,
                                                   types, stats, lit_region,
                                                   pairs=(local, ridx[sel]))
        else:
            c, r, v = solve_pairs(geometry, caster, tx, pts, faces, types, images, local,
                                  ridx[sel], stats)
        parts.append((r, faces[c], types[c], v, (c + offsets[g]) if g >= 0 else
                      np.full(len(c), -1, np.int64)))
    return keyed_geometry(tx, pts, parts, stats)


def keyed_geometry(tx, pts, parts, stats) -> tuple[PathGeometry, IntArray]:
    width = max([p[1].shape[1] for p in parts], default=0)
    if parts:
        r = np.concatenate([p[0] for p in parts])
        n = np.concatenate([np.full(len(p[0]), p[1].shape[1], np.int64) for p in parts])
        f = np.concatenate([np.pad(p[1], ((0, 0), (0, width - p[1].shape[1]))) for p in parts])
        t = np.concatenate([np.pad(p[2], ((0, 0), (0, width - p[2].shape[1]))) for p in parts])
        v = np.concatenate([np.pad(p[3], ((0, 0), (0, width - p[3].shape[1]), (0, 0)))
                            for p in parts])
        key = np.concatenate([p[4] for p in parts])
    else:
        r = n = key = np.zeros(0, np.int64)
        f, t, v = np.zeros((0, 0), np.int64), np.zeros((0, 0), np.uint8), np.zeros((0, 0, 3))
    geom = PathGeometry(transmitters=tx, receivers=pts, rx=r, num_interactions=n,
                        types=t.astype(np.uint8), primitives=f.astype(np.int64), vertices=v,
                        stats=stats)
    return geom, key


def field_at(scene, geom: PathGeometry, tx: FloatArray, frequency_hz: float,
           surface_model: str, diffraction_model: str = "luebbers"
           ) -> tuple[npt.NDArray[np.complex128], list[str]]:
    """Path coefficients ``a`` (P,) at ``frequency_hz`` (isotropic V antennas) and warnings."""
    if not geom.num_paths:
        return np.zeros(0, np.complex128), []
    resp = path_response(scene, geom, [frequency_hz], Transmitter(tuple(tx)),
                         Receivers(geom.receivers), surface_model,
                         diffraction_model=diffraction_model)
    return resp.a[:, 0], list(resp.warnings)
