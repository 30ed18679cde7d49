"""Checks of device positions against a scene: inside buildings, below the floor, outside.

A device there is usually a mistake (a receiver 1.5 m above a roofless footprint
placed inside a building gets no path; a photodiode outside the room gets no light);
every front door reports it as a warning, and :func:`device_warnings` words them.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

MAX_LISTED = 5
"""Devices named in one warning (the rest are counted)."""


def inside_closed_bodies(scene, points: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether each point lies inside a closed (outward-oriented) body of the scene.

    A vertical ray upward from the point: if its first hit is a triangle of a closed
    patch seen from behind (normal along the ray), the point is inside that body.
    """
    hits = scene.raycaster.intersect(points, np.broadcast_to([0.0, 0.0, 1.0], points.shape))
    inside = np.zeros(len(points), dtype=bool)
    h = np.flatnonzero(hits.hit)
    tri = hits.triangle[h]
    normals = scene.faces.normal[scene.faces.triangle_face[tri]]
    inside[h] = scene.triangle_closed[tri] & (normals[:, 2] > 0)
    return inside


def below_open_floor(scene, points: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether each point lies under an open upward-facing surface with nothing below it
    (under the ground plane of a street scene)."""
    up = scene.raycaster.intersect(points, np.broadcast_to([0.0, 0.0, 1.0], points.shape))
    down = scene.raycaster.intersect(points, np.broadcast_to([0.0, 0.0, -1.0], points.shape))
    below = np.zeros(len(points), dtype=bool)
    h = np.flatnonzero(up.hit & ~down.hit)
    tri = up.triangle[h]
    normals = scene.faces.normal[scene.faces.triangle_face[tri]]
    below[h] = ~scene.triangle_closed[tri] & (normals[:, 2] > 0)
    return below


def under_roof_inside(scene, points: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether each point lies inside an open-bottomed building: the first surface
    above it is seen from behind (an outward roof, not of a closed patch) and there is
    a surface below it (city meshes such as Sionna's etoile and munich model buildings
    as walls and roofs standing on the ground, with no floor)."""
    up = scene.raycaster.intersect(points, np.broadcast_to([0.0, 0.0, 1.0], points.shape))
    down = scene.raycaster.intersect(points, np.broadcast_to([0.0, 0.0, -1.0], points.shape))
    inside = np.zeros(len(points), dtype=bool)
    h = np.flatnonzero(up.hit & down.hit)
    tri = up.triangle[h]
    normals = scene.faces.normal[scene.faces.triangle_face[tri]]
    inside[h] = ~scene.triangle_closed[tri] & (normals[:, 2] > 0)
    return inside


def outside_footprint(scene, points: FloatArray, slack: float = 1e-3) -> npt.NDArray[np.bool_]:
    """Whether each point lies outside the scene's bounding box in x or y (by more than
    ``slack`` times the scene size)."""
    lo, hi = scene.bounds
    tol = slack * scene.scale
    xy = points[:, :2]
    return np.any((xy < lo[:2] - tol) | (xy > hi[:2] + tol), axis=1)


def _listed(role: str, names: list[str], points: FloatArray, idx) -> str:
    shown = ", ".join(f"{names[i]} ({', '.join(f'{c:g}' for c in points[i])})"
                      for i in idx[:MAX_LISTED])
    more = f" and {len(idx) - MAX_LISTED} more" if len(idx) > MAX_LISTED else ""
    return f"{role} {shown}{more}"


def device_warnings(scene, points: npt.ArrayLike, role: str = "receiver",
                    names: list[str] | None = None) -> list[str]:
    """Warnings for devices (positions (n, 3) [m]) inside closed bodies, below an open
    floor or outside the scene's footprint; ``role`` and ``names`` word them."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(pts):
        return []
    names = names or [f"{i}" for i in range(len(pts))]
    out = []
    checks = ((inside_closed_bodies(scene, pts), "inside a closed object (a building?): it "
                                                 "gets no path unless transmissions are allowed"),
              (under_roof_inside(scene, pts), "under a roof seen from inside (inside a "
                                               "building?): it gets no path unless "
                                               "transmissions are allowed"),
              (below_open_floor(scene, pts), "below the floor"),
              (outside_footprint(scene, pts), "outside the scene's footprint"))
    for mask, what in checks:
        idx = np.flatnonzero(mask)
        if len(idx):
            out.append(f"{_listed(role, names, pts, idx)} {'is' if len(idx) == 1 else 'are'} "
                       f"{what}")
    return out


def no_path_warnings(rx_of_paths, labels: list[str], n_rx: int) -> list[str]:
    """A warning naming the receivers that got no path."""
    counts = np.bincount(np.asarray(rx_of_paths, dtype=np.int64), minlength=n_rx)
    idx = np.flatnonzero(counts == 0)
    if not len(idx):
        return []
    shown = ", ".join(labels[i] for i in idx[:5]) + (f" and {len(idx) - 5} more"
                                                    if len(idx) > 5 else "")
    return [f"no path reaches receiver{'s' if len(idx) > 1 else ''} {shown} (zero power)"]
