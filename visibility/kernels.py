"""Compiled inner loops of the exact visibility test (numba, with a pure-Python fallback).

Each kernel is plain scalar Python over numpy arrays, compiled with numba when it
is installed and :data:`raypath.visibility.compiled.ENABLED` (:mod:`raypath.visibility.compiled`);
otherwise the same source runs as Python (the
reference: ``tests/test_visibility_kernels.py`` checks that both give identical
results, and that a graph built either way is identical). Scalar loops in a fixed
order, no fast-math: the compiled and the interpreted kernels round alike.

Kernels
-------
:func:`clip_occluders`
    Shaft culling and clipping of candidate occluder pieces to the region between
    the two primitives (:meth:`raypath.visibility.exact.VisibilityScene.occluders`).
:func:`cell_candidates`
    Witness candidates inside a line-space cell: for fixed probe points on one
    piece, the part of the other piece whose joining lines satisfy every split
    constraint (:meth:`raypath.visibility.exact._Prover._candidates_in_cell`).
:func:`interior_direction`
    Perceptron iterations for a direction strictly inside a cone.
"""

from __future__ import annotations

import numpy as np

from raypath.visibility.clipping import clip_band, clip_chain
from raypath.visibility.compiled import jit


# ------------------------------------------------------------------ helpers
@jit
def _area(poly, n):
    """Area of the planar polygon poly[:n] [m^2] (0 for fewer than 3 vertices)."""
    if n < 3:
        return 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for i in range(1, n - 1):
        ux = poly[i, 0] - poly[0, 0]
        uy = poly[i, 1] - poly[0, 1]
        uz = poly[i, 2] - poly[0, 2]
        vx = poly[i + 1, 0] - poly[0, 0]
        vy = poly[i + 1, 1] - poly[0, 1]
        vz = poly[i + 1, 2] - poly[0, 2]
        sx += uy * vz - uz * vy
        sy += uz * vx - ux * vz
        sz += ux * vy - uy * vx
    return 0.5 * np.sqrt(sx * sx + sy * sy + sz * sz)


@jit
def _any_positive(poly, n, normal, offset, tol):
    for i in range(n):
        x = poly[i, 0] * normal[0] + poly[i, 1] * normal[1] + poly[i, 2] * normal[2] - offset
        if x > tol:
            return True
    return False


# ------------------------------------------------------------------ kernels
@jit
def _contains_all(poly, n, pts, tol):
    """Whether every point of ``pts`` lies within tol of the plane of poly[:n] (Newell)."""
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for i in range(n):
        j = (i + 1) % n
        nx += (poly[i, 1] - poly[j, 1]) * (poly[i, 2] + poly[j, 2])
        ny += (poly[i, 2] - poly[j, 2]) * (poly[i, 0] + poly[j, 0])
        nz += (poly[i, 0] - poly[j, 0]) * (poly[i, 1] + poly[j, 1])
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    if norm == 0:
        return False
    nx /= norm
    ny /= norm
    nz /= norm
    off = nx * poly[0, 0] + ny * poly[0, 1] + nz * poly[0, 2]
    for k in range(pts.shape[0]):
        if abs(nx * pts[k, 0] + ny * pts[k, 1] + nz * pts[k, 2] - off) > tol:
            return False
    return True


@jit
def clip_occluders(polys, counts, cand, planes, na, oa, nb, ob, tol, pa, pb):
    """Clip candidate occluder pieces to the region between the two primitives.

    Parameters
    ----------
    polys : (P, K, 3) float64
        Convex pieces, vertex-padded; ``counts`` (P,) int64 gives each one's size.
    cand : (c,) int64
        Candidate piece ids (after the sphere and box tests).
    planes : (m, 4) float64
        Outward hull planes of the shaft (``n . x + c <= 0`` inside); m = 0: none.
    na, oa, nb, ob
        The two 'between' half-spaces ``na . x >= oa`` and ``nb . x >= ob``.
    tol : float
        Plane tolerance [m].
    pa, pb : (k, 3) float64
        The two pieces: an occluder whose plane contains all of one of them is
        dropped (a segment ending on a piece meets such a plane only at its end).

    Returns
    -------
    keep : (c,) bool
        Which candidates are occluders.
    out : (c, K + 4, 3) float64, out_n : (c,) int64
        Their clipped polygons (vertex counts ``out_n``); ``area`` (c,) their areas.
    """
    c = len(cand)
    K = polys.shape[1]
    out = np.zeros((c, K + 4, 3))
    out_n = np.zeros(c, dtype=np.int64)
    area = np.zeros(c)
    keep = np.zeros(c, dtype=np.bool_)
    tmp = np.empty((K + 4, 3))
    m = planes.shape[0]
    for r in range(c):
        i = cand[r]
        n = counts[i]
        poly = polys[i]
        outside = False
        for j in range(m):
            every = True
            for v in range(n):
                dist = (poly[v, 0] * planes[j, 0] + poly[v, 1] * planes[j, 1]
                        + poly[v, 2] * planes[j, 2] + planes[j, 3])
                if not dist > tol:
                    every = False
                    break
            if every:
                outside = True
                break
        if outside:
            continue
        if _contains_all(poly, n, pa, tol) or _contains_all(poly, n, pb, tol):
            continue
        k = clip_band(poly, n, na, oa, tol, tmp)
        if k >= 3:
            k = clip_band(tmp.copy(), k, nb, ob, tol, tmp)
        if k < 3:
            continue
        a = _area(tmp, k)
        if a <= tol * tol:
            continue
        if not (_any_positive(tmp, k, na, oa, tol) and _any_positive(tmp, k, nb, ob, tol)):
            continue   # flush with A or B
        keep[r] = True
        out[r, :k] = tmp[:k]
        out_n[r] = k
        area[r] = a
    return keep, out, out_n, area


@jit
def cell_candidates(pts, free_piece, G, C, limit, forward, out_a, out_b, start):
    """Witness candidates for fixed probe points ``pts`` (p, 3) on one piece.

    For probe k the admissible part of ``free_piece`` (v, 3) is the intersection of
    the strict half-spaces ``x . G[k, j] > C[k, j]`` (j over the cell's split
    constraints); its vertex mean is the other end. Pairs are written to
    ``out_a``/``out_b`` (start end, arrival end) from row ``start`` until ``limit``
    rows are filled; returns the new row count.
    """
    v = free_piece.shape[0]
    J = G.shape[1]
    buf = np.empty((v + J + 2, 3))
    nxt = np.empty((v + J + 2, 3))
    dist = np.empty(v + J + 2)
    row = start
    for k in range(pts.shape[0]):
        if row >= limit:
            break
        n = v
        for i in range(v):
            buf[i, :] = free_piece[i, :]
        for j in range(J):
            g = G[k, j]
            for i in range(n):
                dist[i] = buf[i, 0] * g[0] + buf[i, 1] * g[1] + buf[i, 2] * g[2] - C[k, j]
            n = clip_chain(buf, n, dist, nxt, False, False)
            if n == 0:
                break
            for i in range(n):
                buf[i, :] = nxt[i, :]
        if n == 0:
            continue
        y0 = 0.0
        y1 = 0.0
        y2 = 0.0
        for i in range(n):
            y0 += buf[i, 0]
            y1 += buf[i, 1]
            y2 += buf[i, 2]
        y0 /= n
        y1 /= n
        y2 /= n
        if forward:
            out_a[row, :] = pts[k, :]
            out_b[row, 0], out_b[row, 1], out_b[row, 2] = y0, y1, y2
        else:
            out_b[row, :] = pts[k, :]
            out_a[row, 0], out_a[row, 1], out_a[row, 2] = y0, y1, y2
        row += 1
    return row


@jit
def interior_direction(C, iterations):
    """Perceptron search for u with ``C @ u > 1e-6 |u|`` (rows of C unit vectors).

    Returns ``(u, ok)``; ``ok`` is False when the iterations ran out.
    """
    m, k = C.shape
    u = np.zeros(k)
    for i in range(m):
        for j in range(k):
            u[j] += C[i, j]
    for j in range(k):
        u[j] /= m
    for _ in range(iterations):
        nu = 0.0
        for j in range(k):
            nu += u[j] * u[j]
        nu = np.sqrt(nu)
        thr = 1e-6 * max(nu, 1e-300)
        step = np.zeros(k)
        nbad = 0
        for i in range(m):
            h = 0.0
            for j in range(k):
                h += C[i, j] * u[j]
            if h <= thr:
                nbad += 1
                for j in range(k):
                    step[j] += C[i, j]
        if nbad == 0:
            for j in range(k):
                u[j] /= nu
            return u, True
        for j in range(k):
            u[j] += step[j] / nbad
    return u, False


@jit
def candidate_adjacent_pairs(tight, P, N, need):
    """Positive-negative generator pairs whose common tight set has >= ``need`` members.

    ``tight`` (m, t) bool incidences; ``P``, ``N`` generator indices. Returns
    ``(ii, jj)`` in the order ``for i in P: for j in N`` (the necessary adjacency
    condition of the double-description method).
    """
    t = tight.shape[1]
    ii = np.empty(len(P) * len(N), dtype=np.int64)
    jj = np.empty(len(P) * len(N), dtype=np.int64)
    n = 0
    for a in range(len(P)):
        i = P[a]
        for b in range(len(N)):
            j = N[b]
            c = 0
            for k in range(t):
                if tight[i, k] and tight[j, k]:
                    c += 1
            if c >= need:
                ii[n] = i
                jj[n] = j
                n += 1
    return ii[:n], jj[:n]


@jit
def closest_hits(o, d, t_min, t_max, a, e1, e2):
    """Brute-force float64 closest hit of each ray against every triangle.

    The Moller-Trumbore arithmetic of :meth:`raypath.visibility.raycast.RayCaster._barycentric`
    in the same order (so the same rounding), without the (rays x triangles)
    temporaries. Returns ``(t, tri, u, v)``; ``tri`` is -1 and ``t`` inf where no
    triangle is hit with ``t_min < t < t_max``; the first triangle wins ties.
    """
    n = o.shape[0]
    m = a.shape[0]
    best = np.full(n, np.inf)
    best_tri = np.full(n, -1, dtype=np.int64)
    best_u = np.zeros(n)
    best_v = np.zeros(n)
    for r in range(n):
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        for k in range(m):
            px = dy * e2[k, 2] - dz * e2[k, 1]
            py = dz * e2[k, 0] - dx * e2[k, 2]
            pz = dx * e2[k, 1] - dy * e2[k, 0]
            det = e1[k, 0] * px + e1[k, 1] * py + e1[k, 2] * pz
            if det == 0:
                continue
            inv = 1.0 / det
            tx = o[r, 0] - a[k, 0]
            ty = o[r, 1] - a[k, 1]
            tz = o[r, 2] - a[k, 2]
            u = (tx * px + ty * py + tz * pz) * inv
            if not u >= 0:
                continue
            qx = ty * e1[k, 2] - tz * e1[k, 1]
            qy = tz * e1[k, 0] - tx * e1[k, 2]
            qz = tx * e1[k, 1] - ty * e1[k, 0]
            v = (dx * qx + dy * qy + dz * qz) * inv
            if not (v >= 0 and u + v <= 1):
                continue
            t = (e2[k, 0] * qx + e2[k, 1] * qy + e2[k, 2] * qz) * inv
            if t > t_min[r] and t < t_max[r] and t < best[r]:
                best[r] = t
                best_tri[r] = k
                best_u[r] = u
                best_v[r] = v
    return best, best_tri, best_u, best_v


@jit
def _popcount(x):
    """Number of set bits of a uint64 (SWAR)."""
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (x * np.uint64(0x0101010101010101)) >> np.uint64(56)


@jit
def candidate_adjacent_pairs_packed(words, P, N, need):
    """:func:`candidate_adjacent_pairs` on incidence rows packed into uint64 words (m, w)."""
    nw = words.shape[1]
    ii = np.empty(len(P) * len(N), dtype=np.int64)
    jj = np.empty(len(P) * len(N), dtype=np.int64)
    n = 0
    for a in range(len(P)):
        i = P[a]
        for b in range(len(N)):
            j = N[b]
            c = 0
            for k in range(nw):
                c += _popcount(words[i, k] & words[j, k])
            if c >= need:
                ii[n] = i
                jj[n] = j
                n += 1
    return ii[:n], jj[:n]


@jit
def side_products_one_sign(gens, tol):
    """Whether all side products ``side(g_i, g_j)`` of rows (m, 6) are >= -tol, or all <= tol."""
    m = gens.shape[0]
    nonneg = True
    nonpos = True
    for i in range(m):
        for j in range(i, m):
            s = (gens[i, 0] * gens[j, 3] + gens[i, 1] * gens[j, 4] + gens[i, 2] * gens[j, 5]
                 + gens[j, 0] * gens[i, 3] + gens[j, 1] * gens[i, 4] + gens[j, 2] * gens[i, 5])
            if s < -tol:
                nonneg = False
            if s > tol:
                nonpos = False
            if not (nonneg or nonpos):
                return False
    return True


@jit
def hull_planes_small(pts, tol):
    """Supporting planes of the convex hull of a few points (n, 3), by all triples.

    Returns ``(planes (k, 4), flat)``: outward unit planes ``n . x + c <= 0`` inside
    (facets of coplanar points appear once per spanning triple, which only repeats
    a plane), and whether the points are flat (every point within ``tol`` of the
    plane of the widest triple, or fewer than 4 points).
    """
    n = pts.shape[0]
    out = np.zeros((n * (n - 1) * (n - 2) // 6 + 1, 4))
    k = 0
    flat = True
    for a in range(n):
        for b in range(a + 1, n):
            for c in range(b + 1, n):
                ux = pts[b, 0] - pts[a, 0]
                uy = pts[b, 1] - pts[a, 1]
                uz = pts[b, 2] - pts[a, 2]
                vx = pts[c, 0] - pts[a, 0]
                vy = pts[c, 1] - pts[a, 1]
                vz = pts[c, 2] - pts[a, 2]
                nx = uy * vz - uz * vy
                ny = uz * vx - ux * vz
                nz = ux * vy - uy * vx
                norm = np.sqrt(nx * nx + ny * ny + nz * nz)
                if norm <= tol * tol:
                    continue
                nx /= norm
                ny /= norm
                nz /= norm
                off = nx * pts[a, 0] + ny * pts[a, 1] + nz * pts[a, 2]
                pos = False
                neg = False
                for e in range(n):
                    dist = nx * pts[e, 0] + ny * pts[e, 1] + nz * pts[e, 2] - off
                    if dist > tol:
                        pos = True
                    elif dist < -tol:
                        neg = True
                if pos or neg:
                    flat = False
                if pos and neg:
                    continue
                if pos:          # points on the positive side: outward is -n
                    nx, ny, nz, off = -nx, -ny, -nz, -off
                out[k, 0] = nx
                out[k, 1] = ny
                out[k, 2] = nz
                out[k, 3] = -off
                k += 1
    return out[:k], flat
