"""Batched ray casting: closest hits and segment occlusion, Embree or numpy backend.

Both backends share one interface and one test suite (trimesh's habit). Geometry is
float64 metres at the interface. Embree works in float32, so:

- the scene is translated to its bounding-box centre before conversion (float32
  keeps relative precision near the origin, which matters for city-scale scenes in
  projected coordinates);
- every Embree hit is refined in float64 against the plane of the triangle it
  reports (distance and barycentrics are recomputed exactly), so hit points lie on
  their triangle to float64 precision; a hit that float64 places clearly outside its
  triangle (grazing rays and rays within float32 precision of an edge, rare) is
  re-decided by the exact float64 intersector, so float64 geometry has the last word;
- self-intersection is avoided by **excluding primitives**, not by large offsets: an
  occlusion query between two points may name the face each end lies on, and hits
  on those faces are skipped (a ray leaving a planar face cannot hit it again, so a
  skipped hit is re-launched just past itself at most a few times). In addition both
  ends of every segment are shortened by ``END_OFFSET * scale`` so that a point lying
  exactly on an unnamed surface does not occlude itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

END_OFFSET = 1e-7
"""Segment ends are pulled in by this fraction of the scene size (about 0.01 mm for
a 100 m scene) before testing occlusion."""
FLOAT32_GUARD = 4e-6
"""Relative float32 uncertainty (of the scene size) used to skip a re-hit of an
excluded face when re-launching past it."""
BARYCENTRIC_SLACK = 1e-12
"""A float32 hit is confirmed when float64 barycentrics are inside the triangle within
this slack (relative to the triangle); otherwise the ray is re-decided exactly."""
CHUNK = 1 << 20
"""Rays per Embree call; bounds temporary memory."""

Backend = Literal["embree", "numpy"]


@dataclass(frozen=True)
class RayHits:
    """Closest hits of a batch of rays (masked where a ray hits nothing).

    Attributes
    ----------
    hit : (n,) bool
        Whether the ray hit a triangle within its range.
    distance : (n,) float64
        Distance along the unit direction to the hit [m]; ``inf`` where ``~hit``.
    triangle : (n,) int64
        Triangle id; only meaningful where ``hit`` (0 elsewhere, see ``hit``).
    face : (n,) int64
        Face id of the triangle (when the caster knows faces), only where ``hit``.
    u, v : (n,) float64
        Barycentric coordinates of the hit point (p = (1-u-v) a + u b + v c).
    """

    hit: npt.NDArray[np.bool_]
    distance: FloatArray
    triangle: IntArray
    face: IntArray
    u: FloatArray
    v: FloatArray

    def points(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        """Hit points [m], shape (n, 3); NaN-free: rows without a hit hold the origin."""
        d = np.where(self.hit, self.distance, 0.0)
        return origins + directions * d[:, None]


class RayCaster:
    """Closest-hit and occlusion queries over a fixed triangle set.

    Parameters
    ----------
    vertices : (n_vertices, 3) float64
        Vertex coordinates [m].
    triangles : (n_tri, 3) int64
        Vertex indices of each triangle.
    triangle_face : (n_tri,) int64, optional
        Face id of each triangle (identity when omitted).
    backend : {"embree", "numpy"}
        Embree (fast, float32 traversal refined in float64) or a brute-force float64
        numpy intersector (reference; O(rays x triangles)).
    """

    def __init__(self, vertices: FloatArray, triangles: IntArray,
                 triangle_face: IntArray | None = None, backend: Backend = "embree") -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        self.triangle_face = (np.arange(len(self.triangles)) if triangle_face is None
                              else np.asarray(triangle_face, dtype=np.int64))
        self.backend = backend
        lo = self.vertices.min(axis=0) if len(self.vertices) else np.zeros(3)
        hi = self.vertices.max(axis=0) if len(self.vertices) else np.zeros(3)
        self.center = 0.5 * (lo + hi)
        diag = float(np.linalg.norm(hi - lo))
        self.scale = diag if diag > 0 else 1.0
        corners = self.vertices[self.triangles]
        self._a = corners[:, 0]
        self._e1 = corners[:, 1] - corners[:, 0]
        self._e2 = corners[:, 2] - corners[:, 0]
        self._normal = np.cross(self._e1, self._e2)
        if backend == "embree":
            self._embree = _EmbreeScene(corners - self.center)
        elif backend != "numpy":
            raise ValueError(f"unknown ray-casting backend {backend!r}; use 'embree' or 'numpy'")

    # ------------------------------------------------------------------ queries
    def intersect(self, origins: npt.ArrayLike, directions: npt.ArrayLike,
                  t_min: float | npt.ArrayLike = 0.0,
                  t_max: float | npt.ArrayLike = np.inf) -> RayHits:
        """Closest hit of each ray with ``t_min < t < t_max``.

        Parameters
        ----------
        origins, directions : (n, 3) float64
            Ray origins [m] and directions (normalised here).
        t_min, t_max : float or (n,) float64
            Range along the unit direction [m].
        """
        o = np.atleast_2d(np.asarray(origins, dtype=np.float64))
        d = np.atleast_2d(np.asarray(directions, dtype=np.float64))
        if o.shape != d.shape or o.shape[-1] != 3:
            raise ValueError(f"origins and directions must both be (n, 3); got {o.shape}, {d.shape}")
        norm = np.linalg.norm(d, axis=1)
        if np.any(~(norm > 0)) or not np.all(np.isfinite(o)):
            raise ValueError("ray directions must be non-zero and origins finite")
        d = d / norm[:, None]
        n = len(o)
        t_min = np.broadcast_to(np.asarray(t_min, dtype=np.float64), (n,))
        t_max = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (n,))
        # Origins far outside the scene are moved along their rays to just outside the
        # sphere of radius ``scale`` about the centre (no triangle lies before it): float32
        # cannot hold a far origin precisely (a transmitter 1e7 m away has ~1 m ulps).
        along = -np.einsum("ij,ij->i", o - self.center, d)
        shift = np.maximum(0.0, along - self.scale)
        if np.any(shift > 0):
            # Not recursive: after the move, rounding can leave a tiny positive shift again.
            hits = self._closest_near(o + shift[:, None] * d, d, np.maximum(t_min - shift, 0.0),
                                      np.maximum(t_max - shift, 0.0))
            hits.distance[hits.hit] += shift[hits.hit]
            return hits
        return self._closest_near(o, d, t_min, t_max)

    def _closest_near(self, o: FloatArray, d: FloatArray, t_min: FloatArray,
                      t_max: FloatArray) -> RayHits:
        """Closest hits of rays with unit directions whose origins are near the scene."""
        if self.backend == "numpy":
            return self._numpy_closest(o, d, t_min, t_max)
        tri = self._embree.closest(o - self.center, d, t_min, t_max)
        hits, confirmed = self._refine(o, d, tri, t_min, t_max)
        # Float64 is the arbiter: a float32 hit that float64 puts clearly outside its
        # triangle (grazing rays, rays just past an edge) is re-decided exactly.
        doubtful = np.flatnonzero(hits.hit & ~confirmed)
        if len(doubtful):
            exact = self._numpy_closest(o[doubtful], d[doubtful], t_min[doubtful], t_max[doubtful])
            for name in ("hit", "distance", "triangle", "face", "u", "v"):
                getattr(hits, name)[doubtful] = getattr(exact, name)
        return hits

    def occluded(self, starts: npt.ArrayLike, ends: npt.ArrayLike,
                 start_faces: npt.ArrayLike | None = None,
                 end_faces: npt.ArrayLike | None = None) -> npt.NDArray[np.bool_]:
        """Whether each segment ``starts[i] -> ends[i]`` is blocked by a triangle.

        Hits on ``start_faces[i]`` / ``end_faces[i]`` (face ids; -1 for none) are
        ignored: they are the faces the segment leaves from and arrives on. Both ends
        are pulled in by ``END_OFFSET * scale``. Zero-length segments are free.
        """
        p = np.atleast_2d(np.asarray(starts, dtype=np.float64))
        q = np.atleast_2d(np.asarray(ends, dtype=np.float64))
        n = len(p)
        seg = q - p
        length = np.linalg.norm(seg, axis=1)
        live = length > 2 * END_OFFSET * self.scale
        blocked = np.zeros(n, dtype=bool)
        if not live.any() or len(self.triangles) == 0:
            return blocked
        sf = np.full(n, -1, np.int64) if start_faces is None else np.broadcast_to(
            np.asarray(start_faces, np.int64), (n,))
        ef = np.full(n, -1, np.int64) if end_faces is None else np.broadcast_to(
            np.asarray(end_faces, np.int64), (n,))
        idx = np.flatnonzero(live)
        o, d = p[idx], seg[idx] / length[idx, None]
        t_lo = np.full(len(idx), END_OFFSET * self.scale)
        t_hi = length[idx] - END_OFFSET * self.scale
        excluded = (sf[idx], ef[idx])
        for _ in range(8):  # each pass skips one excluded face; planar faces are left once
            hits = self.intersect(o, d, t_lo, t_hi)
            on_excluded = hits.hit & ((hits.face == excluded[0]) | (hits.face == excluded[1]))
            blocked[idx[hits.hit & ~on_excluded]] = True
            if not on_excluded.any():
                break
            keep = on_excluded
            idx, o, d = idx[keep], o[keep], d[keep]
            t_lo = hits.distance[keep] + FLOAT32_GUARD * self.scale
            t_hi = t_hi[keep]
            excluded = (excluded[0][keep], excluded[1][keep])
            still = t_lo < t_hi
            idx, o, d, t_lo, t_hi = idx[still], o[still], d[still], t_lo[still], t_hi[still]
            excluded = (excluded[0][still], excluded[1][still])
            if not len(idx):
                break
        return blocked

    # ----------------------------------------------------------------- internals
    def _barycentric(self, o: FloatArray, d: FloatArray, tri: IntArray):
        """Float64 Moller-Trumbore against given triangles: t, u, v, det (row-wise)."""
        e1, e2, a = self._e1[tri], self._e2[tri], self._a[tri]
        pvec = _cross(d, e2)
        det = _dot(e1, pvec)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tvec = o - a
            u = _dot(tvec, pvec) * inv
            qvec = _cross(tvec, e1)
            v = _dot(d, qvec) * inv
            t = _dot(e2, qvec) * inv
        return t, u, v, det

    def _refine(self, o, d, tri, t_min, t_max) -> tuple[RayHits, npt.NDArray[np.bool_]]:
        """Float64 distance and barycentrics of Embree's hits, and which ones float64 confirms
        (inside the triangle within BARYCENTRIC_SLACK and within range)."""
        hit = tri >= 0
        n = len(o)
        dist = np.full(n, np.inf)
        u = np.zeros(n)
        v = np.zeros(n)
        confirmed = np.ones(n, dtype=bool)
        tri_safe = np.where(hit, tri, 0)
        if hit.any():
            lo, hi = t_min[hit], t_max[hit]
            t, uu, vv, _ = self._barycentric(o[hit], d[hit], tri_safe[hit])
            slack = BARYCENTRIC_SLACK
            with np.errstate(invalid="ignore"):
                confirmed[hit] = (np.isfinite(t) & (uu >= -slack) & (vv >= -slack)
                                  & (uu + vv <= 1 + slack) & (t >= lo - slack * self.scale)
                                  & (t <= hi + slack * self.scale))
            good = np.isfinite(t)
            # Embree found it; float64 may put a grazing hit a hair outside the range.
            t = np.where(good, np.clip(t, lo, hi), 0.5 * (lo + np.minimum(hi, 1e300)))
            dist[hit] = t
            u[hit], v[hit] = np.nan_to_num(uu), np.nan_to_num(vv)
        hits = RayHits(hit=hit, distance=dist, triangle=tri_safe.astype(np.int64),
                       face=self.triangle_face[tri_safe], u=u, v=v)
        return hits, confirmed

    def _numpy_closest(self, o, d, t_min, t_max) -> RayHits:
        from raypath.visibility import compiled, kernels

        if compiled.ENABLED and len(o):   # the same arithmetic, compiled
            best, best_tri, best_u, best_v = kernels.closest_hits(
                np.ascontiguousarray(o), np.ascontiguousarray(d), np.ascontiguousarray(t_min),
                np.ascontiguousarray(t_max), self._a, self._e1, self._e2)
            hit = best_tri >= 0
            tri_safe = np.where(hit, best_tri, 0)
            return RayHits(hit=hit, distance=best, triangle=tri_safe,
                           face=self.triangle_face[tri_safe], u=best_u, v=best_v)
        n, m = len(o), len(self.triangles)
        best = np.full(n, np.inf)
        best_tri = np.full(n, -1, dtype=np.int64)
        best_u = np.zeros(n)
        best_v = np.zeros(n)
        rows = max(1, (1 << 22) // max(m, 1))
        for s in range(0, n, rows):
            oo, dd = o[s:s + rows], d[s:s + rows]
            k = len(oo)
            tri = np.broadcast_to(np.arange(m), (k, m)).reshape(-1)
            orep = np.repeat(oo, m, axis=0)
            drep = np.repeat(dd, m, axis=0)
            t, u, v, det = self._barycentric(orep, drep, tri)
            with np.errstate(invalid="ignore"):  # rays parallel to a triangle: det = 0
                ok = ((det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1)
                      & (t > np.repeat(t_min[s:s + rows], m))
                      & (t < np.repeat(t_max[s:s + rows], m)))
            t = np.where(ok, t, np.inf).reshape(k, m)
            j = np.argmin(t, axis=1)
            tj = t[np.arange(k), j]
            found = np.isfinite(tj)
            best[s:s + rows] = tj
            best_tri[s:s + rows] = np.where(found, j, -1)
            best_u[s:s + rows] = np.where(found, u.reshape(k, m)[np.arange(k), j], 0.0)
            best_v[s:s + rows] = np.where(found, v.reshape(k, m)[np.arange(k), j], 0.0)
        hit = best_tri >= 0
        tri_safe = np.where(hit, best_tri, 0)
        return RayHits(hit=hit, distance=best, triangle=tri_safe, face=self.triangle_face[tri_safe],
                       u=best_u, v=best_v)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (n, 3) arrays (faster than np.cross for this shape)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


class _EmbreeScene:
    """An embreex scene over float32 triangles (coordinates already centred)."""

    def __init__(self, corners: FloatArray) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self._scene = rtcore_scene.EmbreeScene()
        self._empty = len(corners) == 0
        if not self._empty:
            self._mesh = TriangleMesh(self._scene, np.ascontiguousarray(corners, dtype=np.float32))

    def closest(self, o: FloatArray, d: FloatArray, t_min: FloatArray,
                t_max: FloatArray) -> IntArray:
        """Triangle id of the closest hit in (t_min, t_max), -1 for none."""
        n = len(o)
        out = np.full(n, -1, dtype=np.int64)
        if self._empty:
            return out
        for s in range(0, n, CHUNK):
            sl = slice(s, s + CHUNK)
            tmin = np.maximum(t_min[sl], 0.0)
            start = (o[sl] + d[sl] * tmin[:, None]).astype(np.float32)
            far = np.minimum(t_max[sl] - tmin, 3.0e38).astype(np.float32)
            valid = far > 0
            far = np.where(valid, far, np.float32(1e-30))
            res = self._scene.run(start, d[sl].astype(np.float32), dists=far, output=1)
            prim = np.asarray(res["primID"], dtype=np.int64)
            prim[~valid] = -1
            out[sl] = prim
        return out
