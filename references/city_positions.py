"""Transmitter positions on a city scene as a planner would place them: in streets,
on rooftops, at ground level and inside buildings (the last must map with a warning)."""

from __future__ import annotations

import numpy as np

from raypath.simulator.scene.checks import inside_closed_bodies, under_roof_inside

KINDS = ("street", "rooftop", "ground", "inside")


def city_positions(scene, n: int, seed: int = 0, margin: float = 10.0) -> list[tuple[str, np.ndarray]]:
    """``n`` positions [m] (kind, (3,)) cycling through :data:`KINDS`, at random over the
    scene's footprint less ``margin`` [m]: streets at 1.5 m and ground level at 0.3 m
    outside every closed body, rooftops 3 m above the first roof hit from above, and
    inside buildings at half the roof height (closed bodies, or under a roof seen from
    inside)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    top = hi[2] + 50.0
    out: list[tuple[str, np.ndarray]] = []
    while len(out) < n:
        xy = rng.uniform(lo[:2] + margin, hi[:2] - margin, (64, 2))
        down = scene.raycaster.intersect(np.c_[xy, np.full(len(xy), top)],
                                         np.broadcast_to([0.0, 0.0, -1.0], (len(xy), 3)))
        roof = np.where(down.hit, top - down.distance, 0.0)
        kind = KINDS[len(out) % len(KINDS)]
        if kind in ("street", "ground"):
            z = 1.5 if kind == "street" else 0.3
            pts = np.c_[xy, np.full(len(xy), z)]
            ok = (roof < z) & ~inside_closed_bodies(scene, pts) & ~under_roof_inside(scene, pts)
        elif kind == "rooftop":
            pts = np.c_[xy, roof + 3.0]
            ok = roof > 5.0
        else:
            pts = np.c_[xy, 0.5 * roof]
            ok = (roof > 5.0) & (inside_closed_bodies(scene, pts) | under_roof_inside(scene, pts))
        if ok.any():
            out.append((kind, pts[np.flatnonzero(ok)[0]]))
    return out
