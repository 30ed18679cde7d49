"""Exact visibility of flat configurations: all connecting segments lie in one plane.

Two coplanar segments (parallel or meeting wedge edges) or a point and a segment
span only one plane ``Pi``; the lines joining them form a degenerate (measure
zero) set of 3-D line space, on which the 6-D subtraction of
:mod:`raypath.visibility.exact` proves nothing. Inside ``Pi`` the question is 2-D and is
decided exactly here:

1. **Occluders in the plane.** A convex occluder piece that crosses ``Pi``
   transversally (vertices strictly on both sides) meets it in a chord; a
   segment of ``Pi`` that crosses the chord's relative interior crosses the
   piece's interior. Pieces lying in ``Pi`` (or touching it from one side) are
   grazed, never crossed: they are not occluders (lossless), and witnesses are
   kept off them so that no ray caster sees a grazing hit.
2. **Between strip.** With A on the positive side of B's line and B on the
   positive side of A's line, the part of a line through ``a`` in A and ``b`` in
   B strictly inside both half-planes is the open segment ``(a, b)``, so chords
   are clipped to the strip first (for a point A, a line through it with B in
   front plays A's line).
3. **2-D line space.** In homogeneous coordinates the line through ``a`` and
   ``b`` is ``a x b``; for ``a = sum alpha_i a_i``, ``b = sum beta_j b_j`` it is
   ``sum alpha_i beta_j (a_i x b_j)``, so the lines from A to B are the cone of
   R^3 spanned by the vertex lines, and (unlike Plücker space) every point of it
   is a real line meeting both. A chord ``(o1, o2)`` blocks exactly the lines with
   ``(L . o1)(L . o2) < 0``: two convex cones. In a chart ``L = u + Q z`` of the
   cone (a convex polygon in z, or an interval for a point A) these are
   intersections of two open half-planes, and the cone is subtracted from
   convex piece by convex piece.
4. **Verdict.** Nothing left (up to slivers thinner than ``side_tolerance``, the
   regularisation of :mod:`raypath.visibility.exact`): ``INVISIBLE_PROVEN``. Otherwise
   lines from the largest remaining pieces give candidate segments, ray cast: a
   free one is the witness (``VISIBLE``); none: ``UNCERTAIN``.

Collinear configurations (A and B on one line) stay ``UNCERTAIN``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from raypath.visibility import compiled
from raypath.visibility.clipping import clip_chain, clip_open
from raypath.visibility.status import Status

FloatArray = npt.NDArray[np.float64]

MAX_PIECES = 4000
"""Most convex pieces of the remaining line set before the verdict is UNCERTAIN."""


def _h(x: FloatArray) -> FloatArray:
    """Homogeneous 2-D points (n, 3) of (n, 2) coordinates."""
    return np.column_stack([x, np.ones(len(x))])


def plane_frame(points: FloatArray, tol: float):
    """Origin, orthonormal in-plane axes (2, 3) and unit normal of a flat point set.

    Returns None when the points are (nearly) collinear.
    """
    c = points.mean(axis=0)
    _, sv, vt = np.linalg.svd(points - c)
    if len(sv) < 2 or sv[1] <= tol:
        return None
    return c, vt[:2], vt[2] if len(vt) > 2 else np.cross(vt[0], vt[1])


def chords(vs, pts3: FloatArray, exclude: tuple[int, ...], origin, axes, normal):
    """Chords (k, 2, 3) [m] of the pieces crossing the plane, and in-plane pieces (list).

    Candidate pieces come from the scene's spatial index around ``pts3``.
    """
    cand = vs.candidate_pieces(pts3, exclude)
    tol = vs.tol
    out, flat = [], []
    if not len(cand):
        return np.zeros((0, 2, 3)), flat
    off = float(normal @ origin)
    P = vs.piece_padded[cand]
    n = vs.piece_counts[cand]
    d = P @ normal - off
    K = P.shape[1]
    valid = np.arange(K)[None, :] < n[:, None]
    pos = np.any((d > tol) & valid, axis=1)
    neg = np.any((d < -tol) & valid, axis=1)
    on = np.all((np.abs(d) <= tol) | ~valid, axis=1)
    for r in np.flatnonzero(on):
        flat.append(P[r, :n[r]])
    for r in np.flatnonzero(pos & neg):
        poly, dd = P[r, :n[r]], d[r, :n[r]]
        s = np.where(np.abs(dd) <= tol, 0, np.sign(dd))
        pts = [poly[i] for i in range(len(poly)) if s[i] == 0]
        for i in range(len(poly)):
            j = (i + 1) % len(poly)
            if s[i] * s[j] < 0:
                t = dd[i] / (dd[i] - dd[j])
                pts.append(poly[i] + t * (poly[j] - poly[i]))
        pts = np.array(pts)
        if len(pts) < 2:
            continue
        # the chord is the extent of the crossing points along their spread
        direction = pts[np.argmax(np.linalg.norm(pts - pts[0], axis=1))] - pts[0]
        proj = pts @ direction
        out.append([pts[np.argmin(proj)], pts[np.argmax(proj)]])
    return (np.array(out) if out else np.zeros((0, 2, 3))), flat


class _Chart:
    """Chart ``L = u + Q z`` of a pointed cone of 2-D lines (rows of ``gens``)."""

    def __init__(self, gens: FloatArray, u: FloatArray) -> None:
        _, sv, vt = np.linalg.svd(gens)
        self.rank = int(np.sum(sv > 1e-12 * sv[0]))
        self.u = u
        # basis of u-perp inside the span of the generators
        span = vt[:self.rank]
        q = span - np.outer(span @ u, u)
        qq, sq, _ = np.linalg.svd(q.T, full_matrices=False)
        self.Q = qq[:, :self.rank - 1]                         # (3, rank - 1)
        self.z = (gens @ self.Q) / (gens @ u)[:, None]        # generator charts

    def affine(self, o: FloatArray) -> tuple[float, FloatArray]:
        """``L(z) . o = alpha + beta . z`` for a homogeneous point o (3,)."""
        return float(self.u @ o), self.Q.T @ o

    def line(self, z: FloatArray) -> FloatArray:
        return self.u + self.Q @ z


def _cross2(u: FloatArray, v: FloatArray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _hull2(z: FloatArray) -> FloatArray:
    """Convex hull (counter-clockwise) of 2-D points (monotone chain)."""
    pts = np.unique(np.round(z, 15), axis=0)
    if len(pts) < 3:
        return pts
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(seq):
        h = []
        for p in seq:
            while len(h) >= 2 and _cross2(h[-1] - h[-2], p - h[-2]) <= 0:
                h.pop()
            h.append(p)
        return h

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cut(poly: FloatArray, alpha: float, beta: FloatArray, sign: float) -> FloatArray:
    """Part of a convex polygon (k, 2) (or interval (k, 1)) with ``sign (alpha + beta.z) >= 0``."""
    f = sign * (alpha + poly @ beta)
    if np.all(f >= 0):
        return poly
    if np.all(f <= 0):
        return poly[:0]
    if poly.shape[1] == 1:      # interval [lo, hi]
        t = f[0] / (f[0] - f[1])
        x = poly[0] + t * (poly[1] - poly[0])
        return np.array([poly[0], x]) if f[0] > 0 else np.array([x, poly[1]])
    out = []
    k = len(poly)
    for i in range(k):
        j = (i + 1) % k
        if f[i] >= 0:
            out.append(poly[i])
        if f[i] * f[j] < 0:
            t = f[i] / (f[i] - f[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out) if out else poly[:0]


def _width(poly: FloatArray) -> float:
    """Smallest width of a convex polygon (k, 2), or the length of an interval."""
    if len(poly) < 2:
        return 0.0
    if poly.shape[1] == 1:
        return float(abs(poly[1, 0] - poly[0, 0]))
    if len(poly) < 3:
        return 0.0
    best = np.inf
    for i in range(len(poly)):
        e = poly[(i + 1) % len(poly)] - poly[i]
        ne = np.hypot(*e)
        if ne == 0:
            continue
        nrm = np.array([-e[1], e[0]]) / ne
        best = min(best, float(np.max(np.abs((poly - poly[i]) @ nrm))))
    return best if np.isfinite(best) else 0.0


def subtract(region: FloatArray, blockers: list[tuple[float, FloatArray, float, FloatArray]],
             eps: float) -> list[FloatArray] | None:
    """The part of a convex chart region not covered by the blocked sets.

    Each blocker ``(a1, b1, a2, b2)`` blocks ``{h1 > 0, h2 < 0}`` and ``{h1 < 0, h2 > 0}``
    with ``h = a + b . z``. Pieces thinner than ``eps`` are dropped (regularisation).
    Returns the remaining convex pieces, or None past :data:`MAX_PIECES`.
    """
    pieces = [region]
    for a1, b1, a2, b2 in blockers:
        for s1, s2 in ((1.0, -1.0), (-1.0, 1.0)):
            nxt = []
            for p in pieces:
                # p minus {s1 h1 > 0 and s2 h2 > 0} = (p, s1 h1 <= 0) + (p, s1 h1 >= 0, s2 h2 <= 0)
                for part in (_cut(p, a1, b1, -s1), _cut(_cut(p, a1, b1, s1), a2, b2, -s2)):
                    if len(part) and _width(part) > eps:
                        nxt.append(part)
            pieces = nxt
            if len(pieces) > MAX_PIECES:
                return None
            if not pieces:
                return []
    return pieces


def flat_visibility(vs, sp, exclude: tuple[int, ...], face_a: int, face_b: int):
    """Exact verdict for a flat sub-pair (see the module docstring).

    Returns ``(status, witness)`` with ``status`` a :class:`raypath.visibility.status.Status`.
    """
    pts3 = np.concatenate([sp.a, sp.b])
    frame = plane_frame(pts3, vs.tol)
    if frame is None or len(sp.b) != 2 or len(sp.a) > 2:
        return Status.UNCERTAIN, None
    origin, axes, normal = frame
    s = vs.scale
    to2 = lambda x: ((np.atleast_2d(x) - origin) @ axes.T) / s      # noqa: E731
    to3 = lambda z: origin + (np.atleast_2d(z) * s) @ axes          # noqa: E731
    A, B = to2(sp.a), to2(sp.b)
    tol2 = vs.tol / s
    eps = vs.options.side_tolerance
    line_b = np.cross(*_h(B))
    line_b = line_b / np.linalg.norm(line_b[:2])
    if line_b @ _h(A.mean(axis=0)[None])[0] < 0:
        line_b = -line_b
    if len(A) == 2:
        line_a = np.cross(*_h(A))
        line_a = line_a / np.linalg.norm(line_a[:2])
    else:   # a line through the point with B in front: normal = mean direction to B
        dirs = B - A[0]
        n = (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).mean(axis=0)
        if np.linalg.norm(n) < 1e-12:
            return Status.UNCERTAIN, None
        line_a = np.array([n[0], n[1], -n @ A[0]]) / np.linalg.norm(n)
    if line_a @ _h(B.mean(axis=0)[None])[0] < 0:
        line_a = -line_a
    hb = _h(B) @ line_a
    ha = _h(A) @ line_b
    if np.any(hb < -tol2) or np.any(ha < -tol2) or not (np.any(hb > tol2) and np.any(ha > tol2)):
        return Status.UNCERTAIN, None      # crossing or collinear: not the strip case
    ch, in_plane = chords(vs, pts3, exclude, origin, axes, normal)
    blockers = []
    for o1, o2 in ch:
        seg = _clip_strip(to2(np.stack([o1, o2])), line_a, line_b)
        if seg is None or np.linalg.norm(seg[1] - seg[0]) <= tol2:
            continue
        if np.all(np.abs(_h(seg) @ line_a) <= tol2) or np.all(np.abs(_h(seg) @ line_b) <= tol2):
            continue   # along A's or B's line: met only at the segment's ends (grazing)
        blockers.append(tuple(_h(seg)))
    # vertex lines (a_i x b_j), coincident pairs (touching ends) dropped
    G = np.array([np.cross(a, b) for a in _h(A) for b in _h(B)])
    norm = np.linalg.norm(G, axis=1)
    G = G[norm > 1e-12 * norm.max()] / norm[norm > 1e-12 * norm.max(), None]
    if not len(G):
        return Status.UNCERTAIN, None
    u = G.mean(axis=0)
    if np.any(G @ u <= 1e-9 * np.linalg.norm(u)):
        return Status.UNCERTAIN, None      # not a pointed cone
    u /= np.linalg.norm(u)
    chart = _Chart(G, u)
    if chart.rank == 3:
        region = _hull2(chart.z)
    elif chart.rank == 2:
        region = np.array([[chart.z[:, 0].min()], [chart.z[:, 0].max()]])
    else:
        return Status.UNCERTAIN, None
    forms = [(*chart.affine(o1), *chart.affine(o2)) for o1, o2 in blockers]
    rest = subtract(region, forms, eps)
    if rest is None:
        return Status.UNCERTAIN, None
    if not rest:
        return Status.INVISIBLE_PROVEN, None
    rest.sort(key=lambda p: -_width(p))
    starts, ends = [], []
    flat2 = [to2(p) for p in in_plane]
    for piece in rest[:8]:
        c = piece.mean(axis=0)
        for z in [c] + [c + 0.5 * (v - c) for v in piece]:
            a, b = _ends(chart.line(z), A, line_a, line_b)
            if a is None or any(_touches(a, b, f, tol2) for f in flat2):
                continue
            starts.append(a)
            ends.append(b)
    if not starts:
        return Status.UNCERTAIN, None
    starts, ends = to3(np.array(starts)), to3(np.array(ends))
    free = vs.free(starts, ends, face_a, face_b)
    if free.any():
        k = int(np.flatnonzero(free)[0])
        return Status.VISIBLE, np.stack([starts[k], ends[k]])
    return Status.UNCERTAIN, None


def _clip_strip(seg: FloatArray, line_a: FloatArray, line_b: FloatArray) -> FloatArray | None:
    """The part of a 2-D segment (2, 2) in the closed strip ``line_a . x >= 0, line_b . x >= 0``."""
    for line in (line_a, line_b):
        f = _h(seg) @ line
        if f[0] <= 0 and f[1] <= 0:
            return None     # outside, or touching the strip at one point at most
        out = np.empty((3, 2))
        seg = out[:compiled.use(clip_chain)(seg, 2, f, out, True, False)]
    return seg


def _ends(L: FloatArray, A: FloatArray, line_a: FloatArray, line_b: FloatArray):
    """The segment of line L (3,) from A to B's line (2-D ends), or (None, None)."""
    if len(A) == 1:
        a = A[0]
    else:
        p = np.cross(L, line_a)
        if abs(p[2]) < 1e-300:
            return None, None
        a = p[:2] / p[2]
    q = np.cross(L, line_b)
    if abs(q[2]) < 1e-300:
        return None, None
    return a, q[:2] / q[2]


def _touches(a: FloatArray, b: FloatArray, poly: FloatArray, tol: float) -> bool:
    """Whether the 2-D segment a-b comes within tol of an in-plane convex polygon (k, 2)."""
    seg = np.column_stack([np.stack([a, b]), np.zeros(2)])
    k = len(poly)
    area = sum(poly[i, 0] * poly[(i + 1) % k, 1] - poly[(i + 1) % k, 0] * poly[i, 1]
               for i in range(k))
    orient = 1.0 if area >= 0 else -1.0
    for i in range(k):
        e = poly[(i + 1) % k] - poly[i]
        ne = np.hypot(*e)
        if ne == 0:
            continue
        inward = orient * np.array([-e[1], e[0], 0.0]) / ne
        seg = clip_open(seg, inward, float(inward[:2] @ poly[i]) - tol)
        if len(seg) == 0:
            return False
    return True
