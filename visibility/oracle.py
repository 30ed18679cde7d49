"""Aggressive (lossy) visibility oracle: face-face arcs marked by launched rays.

A fast approximate alternative to the exact graph of :mod:`raypath.visibility.graph`,
offered only as an explicit choice: rays are launched from sample points of
every face side (cosine-weighted about the side's normal) and the first face each
ray hits gets an arc, with the ray's segment as its witness. Every arc it keeps is
real (its witness is a free segment), but a pair seen only through a narrow
opening that no ray found **is dropped**: the result is **lossy**. Arcs touching
a wedge are not sampled (a ray never hits an edge): they are kept from the side
rules, unproven (status 1, "uncertain").

The graph says so wherever it goes: ``graph.options["mode"] == "oracle"`` and
``graph.stats["lossy"] is True`` (the options are part of the cache key, so an
oracle graph never stands in for an exact one). :func:`miss_rate` measures what it
drops against an exact graph of the same scene.
"""

from __future__ import annotations

import time

import numpy as np

from raypath.visibility.exact import VisibilityScene
from raypath.visibility.graph import (GRAPH_FORMAT, VisibilityGraph, node_samples,
                                      side_rule_pair_arrays)
from raypath.visibility.raycast import END_OFFSET


def oracle_graph(scene, rays_per_side: int = 2000, seed: int = 0) -> VisibilityGraph:
    """Lossy visibility graph by Monte-Carlo ray marking (see the module docstring).

    Parameters
    ----------
    scene : raypath.simulator.scene.model.Scene
    rays_per_side : int
        Rays launched from each side of each face.
    seed : int
        Seed of the launch (results are deterministic for a seed).
    """
    t0 = time.perf_counter()
    vs = VisibilityScene(scene)
    F, W = vs.num_faces, vs.num_wedges
    rng = np.random.default_rng(seed)
    origins = node_samples(vs, rays_per_side, seed=seed)[:F]          # (F, n, 3)
    arcs: dict[tuple[int, int, int, int], tuple] = {}
    caster = scene.raycaster
    for side in (1, -1):
        n = side * scene.faces.normal                                  # (F, 3)
        # cosine-weighted directions about n
        u = rng.random((F, rays_per_side))
        phi = 2 * np.pi * rng.random((F, rays_per_side))
        r, z = np.sqrt(u), np.sqrt(1 - u)
        t1 = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
        t2 = np.cross(n, t1)
        d = (r * np.cos(phi))[..., None] * t1[:, None] + (r * np.sin(phi))[..., None] * t2[:, None] \
            + z[..., None] * n[:, None]
        o, d = origins.reshape(-1, 3), d.reshape(-1, 3)
        src = np.repeat(np.arange(F), rays_per_side)
        hits = caster.intersect(o, d, END_OFFSET * scene.scale)
        ok = hits.hit & (hits.face != src)
        q = hits.points(o, d)
        dst = hits.face
        dst_side = np.where(np.einsum("ij,ij->i", d, scene.faces.normal[dst]) < 0, 1, -1)
        for i in np.flatnonzero(ok):
            key = (int(src[i]), side, int(dst[i]), int(dst_side[i]))
            if key not in arcs:
                arcs[key] = (0, o[i], q[i])
    # wedge arcs: not sampled, kept from the side rules (unproven)
    a, sa, b, sb = side_rule_pair_arrays(vs)
    for x, sx, y, sy in zip(a, sa, b, sb):
        if x >= F or y >= F:
            arcs[(int(x), int(sx), int(y), int(sy))] = (1, None, None)
    rows = []
    for (x, sx, y, sy), (st, p, q) in arcs.items():
        w = np.zeros((2, 3)) if p is None else np.stack([p, q])
        rows.append((x, sx, y, sy, st, w))
        rows.append((y, sy, x, sx, st, w[::-1]))
    rows = list({(r[0], r[1], r[2], r[3]): r for r in rows}.values())
    src = np.array([r[0] for r in rows], dtype=np.int64)
    src_side = np.array([r[1] for r in rows], dtype=np.int8)
    dst = np.array([r[2] for r in rows], dtype=np.int64)
    dst_side = np.array([r[3] for r in rows], dtype=np.int8)
    status = np.array([r[4] for r in rows], dtype=np.uint8)
    witness = np.array([r[5] for r in rows]).reshape(-1, 2, 3)
    order = np.lexsort((dst_side, dst, src_side, src))
    stats = {"mode": "oracle", "lossy": True, "nodes": F + W, "faces": F, "wedges": W,
             "rays": int(2 * F * rays_per_side), "arcs": int(len(order)),
             "build_seconds": time.perf_counter() - t0}
    return VisibilityGraph(num_faces=F, num_wedges=W, src=src[order], dst=dst[order],
                           src_side=src_side[order], dst_side=dst_side[order],
                           status=status[order], witness=witness[order], stats=stats,
                           content_hash=scene.content_hash,
                           options={"format": GRAPH_FORMAT, "mode": "oracle", "lossy": True,
                                    "rays_per_side": rays_per_side, "seed": seed})


def miss_rate(oracle: VisibilityGraph, exact: VisibilityGraph) -> dict:
    """Face-face arcs of the exact graph that the oracle drops.

    Returns ``{"exact_rr_arcs", "missed", "miss_rate", "missed_witnessed"}``: directed
    RR arcs of ``exact`` (visible or uncertain), how many have no oracle arc, their
    fraction, and how many of those carry an exact witness (certainly real).
    """
    have = set(zip(oracle.src.tolist(), oracle.src_side.tolist(), oracle.dst.tolist(),
                   oracle.dst_side.tolist()))
    rr = np.flatnonzero((exact.src < exact.num_faces) & (exact.dst < exact.num_faces))
    missed = [k for k in rr if (int(exact.src[k]), int(exact.src_side[k]), int(exact.dst[k]),
                                int(exact.dst_side[k])) not in have]
    return {"exact_rr_arcs": int(len(rr)), "missed": len(missed),
            "miss_rate": len(missed) / max(len(rr), 1),
            "missed_witnessed": int(np.sum(exact.status[missed] == 0)) if missed else 0}
