"""Polygon clipping: the one module every clipper of raypath comes from.

Convex polygons, segments and points (``(n, 3)`` or ``(n, 2)`` vertex rows) are
clipped against half-spaces, one half-space per pass, in compiled kernels
(:mod:`raypath.visibility.compiled`; the Python source is the reference). Two
algorithms, because the callers need two different rules on the plane itself:

:func:`clip_by_signs`
    Three-valued classification: every vertex is given a sign ``s`` (+1, 0 or -1)
    by the caller, and vertices with ``s = 0`` count as *on* the plane (kept, never
    cut). The line-space proofs use it with signs from exact predicates, or from a
    tolerance band (:func:`clip_band`), so that a vertex within the band never
    creates a sliver. Where an exact sign disagrees with its float distance, the
    cut point is taken half-way (both ends then lie within the band).
:func:`clip_chain`
    One Sutherland-Hodgman pass on float distances: keep ``d > 0`` (open) or
    ``d >= 0`` (closed) and cut each edge whose ends fall on different sides at
    ``t = d_i / (d_i - d_j)``. It works on rings that need not be convex (the area
    moments of :func:`ring_box_moments`, exact for any simple ring) and emits the
    vertices either vertex-first (as the witness search of the visibility proofs
    does) or crossing-first (as the lit-region kernels do); the order only rotates
    the ring, but the callers' floating-point sums follow it, so each keeps its own.

:func:`clip_open` is the Python-facing form of an open-half-space clip, and
:func:`ring_box_moments` clips a 2-D ring to an axis-aligned box and integrates
its area and first moments.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.visibility.compiled import jit, use

FloatArray = npt.NDArray[np.float64]


@jit
def clip_by_signs(poly, n, d, s, out):
    """Part of the convex ``poly[:n]`` (polygon, segment ``n = 2`` or point) with ``s >= 0``.

    ``d`` (n,) are the vertices' float distances to the plane and ``s`` (n,) their
    signs (+1, 0: on the plane, -1). Writes the vertices kept and the cut points
    into ``out`` and returns their count (``out`` needs ``n + 1`` rows).
    """
    all_nonneg = True
    all_nonpos = True
    for i in range(n):
        if s[i] < 0:
            all_nonneg = False
        if s[i] > 0:
            all_nonpos = False
    m = 0
    if all_nonneg:
        for i in range(n):
            out[m, :] = poly[i, :]
            m += 1
        return m
    if all_nonpos:
        for i in range(n):
            if s[i] == 0:
                out[m, :] = poly[i, :]
                m += 1
        return m
    closed = n > 2
    dim = poly.shape[1]
    for i in range(n):
        j = (i + 1) % n
        if s[i] >= 0:
            out[m, :] = poly[i, :]
            m += 1
        if (closed or j > i) and s[i] * s[j] < 0:
            den = d[i] - d[j]
            if den != 0 and d[i] * d[j] < 0:
                t = min(max(d[i] / den, 0.0), 1.0)
            else:
                t = 0.5
            for k in range(dim):
                out[m, k] = poly[i, k] + t * (poly[j, k] - poly[i, k])
            m += 1
    return m


@jit
def clip_band(poly, n, normal, offset, tol, out):
    """Part of the convex ``poly[:n]`` (3-D) in ``normal . x >= offset``, vertices within
    ``tol`` of the plane counted as on it (:func:`clip_by_signs`); returns the count."""
    d = np.empty(n)
    s = np.empty(n, dtype=np.int64)
    for i in range(n):
        x = poly[i, 0] * normal[0] + poly[i, 1] * normal[1] + poly[i, 2] * normal[2] - offset
        d[i] = x
        if abs(x) <= tol:
            s[i] = 0
        elif x > 0:
            s[i] = 1
        else:
            s[i] = -1
    return clip_by_signs(poly, n, d, s, out)


@jit
def clip_chain(src, m, dist, dst, closed, crossing_first):
    """One Sutherland-Hodgman pass: the part of ``src[:m]`` with ``dist > 0`` (or ``>= 0``
    when ``closed``), written to ``dst``; returns the vertex count.

    ``src`` is a ring (``m >= 3``, any dimension, not necessarily convex), a segment
    (``m = 2``) or a point; ``dist`` (m,) are the vertices' signed distances. An edge
    ``(i, j)`` whose ends lie on different sides is cut at
    ``src[i] + t (src[j] - src[i])``, ``t = dist[i] / (dist[i] - dist[j])``. Rings are
    written vertex-first (``src[i]`` then the cut of edge ``(i, i + 1)``, from ``i = 0``)
    or, with ``crossing_first``, cut-first (the cut of edge ``(i - 1, i)`` then
    ``src[i]``, from the closing edge ``(m - 1, 0)``). ``dst`` needs ``m + 1`` rows for a
    convex ``src``, ``2 m`` in general.
    """
    dim = src.shape[1]
    k = 0
    if crossing_first:
        prev = m - 1
        for v in range(m):
            sv = dist[v]
            sp = dist[prev]
            inside_v = sv >= 0.0 if closed else sv > 0.0
            inside_p = sp >= 0.0 if closed else sp > 0.0
            if inside_v != inside_p:
                t = sp / (sp - sv)
                for c in range(dim):
                    dst[k, c] = src[prev, c] + t * (src[v, c] - src[prev, c])
                k += 1
            if inside_v:
                for c in range(dim):
                    dst[k, c] = src[v, c]
                k += 1
            prev = v
        return k
    last = m if m > 2 else 1
    for i in range(last):
        j = (i + 1) % m
        inside_i = dist[i] >= 0.0 if closed else dist[i] > 0.0
        inside_j = dist[j] >= 0.0 if closed else dist[j] > 0.0
        if inside_i:
            for c in range(dim):
                dst[k, c] = src[i, c]
            k += 1
        if inside_i != inside_j:
            t = dist[i] / (dist[i] - dist[j])
            for c in range(dim):
                dst[k, c] = src[i, c] + t * (src[j, c] - src[i, c])
            k += 1
    if m == 2 and (dist[1] >= 0.0 if closed else dist[1] > 0.0):
        for c in range(dim):
            dst[k, c] = src[1, c]
        k += 1
    return k


def clip_open(poly: FloatArray, normal: FloatArray, offset: float) -> FloatArray:
    """The part of a convex polygon, segment or point ``poly`` (k, dim) with
    ``normal . x > offset`` (open half-space, float distances), as a new (k', dim) array."""
    d = poly @ normal - offset
    out = np.empty((2 * len(poly) + 1, poly.shape[1]))
    m = use(clip_chain)(np.ascontiguousarray(poly, np.float64), len(poly),
                        np.ascontiguousarray(d, np.float64), out, False, False)
    return out[:m]


@jit
def ring_box_moments(xy, start, stop, bx0, by0, bx1, by1, buf_a, buf_b):
    """Signed area and first moments ``(A, Sx, Sy)`` of the 2-D ring ``xy[start:stop]``
    clipped to the box ``[bx0, bx1] x [by0, by1]`` (four closed :func:`clip_chain`
    passes, exact for the area and moments of non-convex rings). ``buf_a``/``buf_b``
    are scratch rows (at least ``2 (stop - start) + 8``)."""
    m = stop - start
    for v in range(m):
        buf_a[v, 0] = xy[start + v, 0]
        buf_a[v, 1] = xy[start + v, 1]
    dist = np.empty(buf_a.shape[0])
    for e in range(4):
        if m == 0:
            break
        for v in range(m):
            if e == 0:
                dist[v] = buf_a[v, 0] - bx0
            elif e == 1:
                dist[v] = bx1 - buf_a[v, 0]
            elif e == 2:
                dist[v] = buf_a[v, 1] - by0
            else:
                dist[v] = by1 - buf_a[v, 1]
        m = clip_chain(buf_a, m, dist, buf_b, True, True)
        for v in range(m):
            buf_a[v, 0] = buf_b[v, 0]
            buf_a[v, 1] = buf_b[v, 1]
    area = 0.0
    sx = 0.0
    sy = 0.0
    for v in range(m):
        w = (v + 1) % m
        cr = buf_a[v, 0] * buf_a[w, 1] - buf_a[w, 0] * buf_a[v, 1]
        area += cr
        sx += (buf_a[v, 0] + buf_a[w, 0]) * cr
        sy += (buf_a[v, 1] + buf_a[w, 1]) * cr
    return 0.5 * area, sx / 6.0, sy / 6.0
