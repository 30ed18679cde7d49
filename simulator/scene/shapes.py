"""Built-in primitive shapes for scene descriptions: axis-aligned boxes, planar quads and
vertical cylinders (meshed as prisms)."""

from __future__ import annotations

from typing import Iterable

import numpy as np

BOX_SIDES = ("west", "east", "south", "north", "floor", "ceiling")
"""Box sides by the axis they face: x-min, x-max, y-min, y-max, z-min, z-max."""

# Corner indices of a box: bit 0 -> x, bit 1 -> y, bit 2 -> z (0 = min, 1 = max).
# Each side as two triangles wound counter-clockwise seen from outside the box.
_SIDE_TRIANGLES = {
    "west": [[0, 4, 6], [0, 6, 2]],
    "east": [[1, 3, 7], [1, 7, 5]],
    "south": [[0, 1, 5], [0, 5, 4]],
    "north": [[2, 6, 7], [2, 7, 3]],
    "floor": [[0, 2, 3], [0, 3, 1]],
    "ceiling": [[4, 5, 7], [4, 7, 6]],
}


def box_mesh(lo: np.ndarray, hi: np.ndarray, sides: Iterable[str] = BOX_SIDES,
             inward: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) [m] and triangles (2 k, 3) of an axis-aligned box.

    ``inward=True`` winds the triangles so that normals point into the box (a room
    seen from inside). ``sides`` selects which of :data:`BOX_SIDES` to include.
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise ValueError(f"box needs min < max in every coordinate; got min={lo}, max={hi}")
    corners = np.array([[hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1],
                         hi[2] if i & 4 else lo[2]] for i in range(8)])
    chosen = list(sides)
    unknown = [s for s in chosen if s not in _SIDE_TRIANGLES]
    if unknown:
        raise ValueError(f"unknown box side(s) {unknown}; sides are {', '.join(BOX_SIDES)}")
    tris = np.array([t for s in chosen for t in _SIDE_TRIANGLES[s]], dtype=np.int64)
    if inward:
        tris = tris[:, [0, 2, 1]]
    return corners, tris.reshape(-1, 3)


def quad_mesh(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A planar convex quadrilateral (4, 3) [m] as two triangles; winding follows corner order."""
    c = np.asarray(corners, dtype=np.float64)
    if c.shape != (4, 3):
        raise ValueError(f"a quad needs 4 corners [x, y, z]; got shape {c.shape}")
    normal = np.cross(c[1] - c[0], c[2] - c[0])
    size = np.ptp(c, axis=0).max()
    if np.linalg.norm(normal) == 0 or abs((c[3] - c[0]) @ normal) > 1e-9 * size * np.linalg.norm(normal):
        raise ValueError("quad corners must be planar and not collinear")
    return c, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)


def cylinder_mesh(centre_xy: np.ndarray, radius: float, z_range: tuple[float, float],
                  segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A vertical circular cylinder meshed as a closed right prism with ``segments`` sides.

    Vertices (2 segments, 3) [m]: the bottom ring at ``z_range[0]`` then the top
    ring at ``z_range[1]``, on a circle of ``radius`` [m] about ``centre_xy``
    (x, y) [m], the first vertex at azimuth 0. The sides are flat rectangles
    (each one face) and the caps flat polygons, wound counter-clockwise seen from
    outside. The prism is inscribed in the circle; a specular solver sees flat
    facets, so a facet reflects only towards its own normal.
    """
    c = np.asarray(centre_xy, dtype=np.float64).reshape(-1)
    z0, z1 = (float(z) for z in z_range)
    n = int(segments)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"cylinder centre must be [x, y], got {centre_xy!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"cylinder radius must be positive, got {radius!r}")
    if not (np.isfinite(z0) and np.isfinite(z1) and z1 > z0):
        raise ValueError(f"cylinder z range must be [z_min, z_max] with z_min < z_max, got {z_range!r}")
    if n < 3 or n != segments or n > 4096:
        raise ValueError(f"cylinder segments must be an integer in 3..4096, got {segments!r}")
    ang = 2.0 * np.pi * np.arange(n) / n
    ring = np.column_stack([c[0] + radius * np.cos(ang), c[1] + radius * np.sin(ang)])
    verts = np.vstack([np.column_stack([ring, np.full(n, z0)]),
                       np.column_stack([ring, np.full(n, z1)])])
    i = np.arange(n)
    j = (i + 1) % n
    sides = np.vstack([np.column_stack([i, j, n + j]), np.column_stack([i, n + j, n + i])])
    fan = np.arange(1, n - 1)
    bottom = np.column_stack([np.zeros(n - 2, np.int64), fan + 1, fan])
    top = np.column_stack([np.full(n - 2, n), n + fan, n + fan + 1])
    return verts, np.vstack([sides, bottom, top]).astype(np.int64)
