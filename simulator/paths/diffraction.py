"""Geometric stage of diffracted paths: diffraction points on wedges, validation, occlusion.

A candidate with diffractions is a sequence of faces (``R``, ``T``) and wedges
(``D``) in any order (``D``, ``RD``, ``DR``, ``RDR``, ``DD``, ...). The
diffractions cut it into *segments* of reflections and transmissions between
the anchors ``tx, Q_1, ..., Q_m, rx`` (``Q_i`` the diffraction points). Each
segment is unfolded by images: with ``F_s`` the isometry that mirrors across the
segment's reflecting faces in order (transmissions leave it unchanged, rays are
not deflected, as in Sionna RT), the unfolded length of segment ``s`` is
``|Q_{s+1} - F_s(Q_s)|``. The diffraction points make the total unfolded length

    L(t) = |Q_1 - F_0(tx)| + sum_s |Q_{s+1} - F_s(Q_s)| + |rx - F_m(Q_m)|,
    Q_i = start_i + t_i e_i,

stationary (Fermat's principle; at a stationary point every ``Q_i`` satisfies
Keller's law of edge diffraction, incident and diffracted rays on one cone
about the edge). Each term is the norm of an affine function of ``t``, so ``L``
is convex and its stationary point is its minimum:

- one edge (``m = 1``): closed form in the unfolded frame. With ``A`` the image
  of the transmitter and ``B`` the receiver mapped back through the reflections
  after the edge, ``(a, r_a)`` and ``(b, r_b)`` their abscissae along and
  distances from the edge line, ``t = a + (b - a) r_a / (r_a + r_b)`` (equal
  angles with the edge);
- several edges: first a conservative Keller screen at the last edge (interval
  bounds of the incident and outgoing edge cosines, :func:`_keller_screen`; the pairs
  it drops are counted in ``stats["diffraction_keller_screened"]``), then a few
  Gauss-Seidel sweeps of the one-edge closed form (each
  edge with its neighbours fixed) from the edge midpoints, then damped Newton
  (Levenberg-Marquardt) on ``L``, batched over (candidate, receiver) pairs, with backtracking so
  that ``L`` never increases; a pair is kept only if ``|grad L| <=
  NEWTON_GRAD_TOL`` (the sum of direction cosines along each edge) and the last
  step is below ``NEWTON_STEP_TOL * scale``. Pairs whose minimum is a kink of ``L``
  (a segment shrinking to zero, e.g. through the corner where two edges meet) are
  no diffracted paths (``stats["diffraction_degenerate"]``); pairs that did not
  converge are dropped and counted in ``stats["diffraction_unconverged"]``.

Then, for every pair: the diffraction points must lie strictly inside their edge
segments (``0 < t_i < length_i``); the reflection and transmission points of each
segment follow by back-tracking towards the images (inside their faces); the
neighbours of a face point lie on the correct sides of it, those of a
diffraction point in the wedge's exterior (free) sector and off the edge line;
optionally (``lit_region=False``, Sionna's ``diffraction_lit_region=False``)
the point after each diffraction must be in the shadow of the incident ray
(``|phi - phi'| > pi``); a segment that slides inside the plane of another face
and over it (grazing contact, invisible to ray casting) is rejected; finally
every segment is tested for occlusion in one
batched :meth:`raypath.visibility.raycast.RayCaster.occluded` call. A segment that
starts or ends on an edge is tested from a point moved off the edge into the
exterior sector by ``EDGE_NUDGE * scale`` along the sector's bisector (the two
faces of the wedge can then not block it), with the 0-face excluded as well.

Everything is vectorised over (candidate, receiver) pairs, one pass per pattern
of interaction types; there is no loop over rays or receivers. Before the pairs
are formed, a lossless receiver-side screen (:func:`_receiver_screen`) keeps only
the receivers that lie, in the unfolded frame of the last edge ``AB``, between
the Keller cones at ``A`` and ``B``, in the wedge's free sector and beyond the
unfolded planes of the faces after the edge, first on tiles of receivers, then per
receiver (``stats["diffraction_receiver_screened"]``; :func:`solve_candidates`
with ``screen=False`` gives the same paths). :func:`solve_candidates` also solves
given (candidate, receiver) pairs (adaptive coverage refinement).

References
----------
.. [1] J. B. Keller, "Geometrical theory of diffraction", J. Opt. Soc. Am. 52(2),
   116-130, 1962 (law of edge diffraction, Fermat's principle for edges).
.. [2] Sionna RT 2.2.0, ``utils/ray_tracing.py`` (``first_order_diffraction_point``)
   and ``path_solvers/image_method.py`` (validity tests of diffracted paths).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from raypath.simulator.interactions import InteractionType
from raypath.simulator.paths.candidates import (CandidateGroup, FaceGeometry, candidate_images,
                                                plane_crossing)
from raypath.simulator.paths.image_method import cone_planes
from raypath.simulator.tiling import receiver_tiles, tile_pairs

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

PAIR_LIMIT = 1 << 20
"""(candidate, receiver) pairs solved per batch; bounds memory."""
NEWTON_PAIRS = 1 << 15
"""Pairs per batch of the joint (several-edge) solve: small enough to stay in cache."""
SIDE_TOLERANCE = 1e-9
"""Path points must be farther than this (times the scene size) from face planes and
edge lines, and diffraction points this far inside their edge segments."""
EDGE_NUDGE = 1e-6
"""Segments leaving or reaching an edge are occlusion-tested from a point moved this far
(times the scene size) into the wedge's exterior sector."""
NEWTON_MAX_ITER = 60
SLOW_KINK_LENGTH = 1e-3
"""A pair not converged after NEWTON_MAX_ITER with a segment below this (times the scene
size) is approaching a kink (degenerate), not a failure."""
SWEEPS = 4
"""Closed-form coordinate sweeps before Newton (several diffractions)."""
DEGENERATE_LENGTH = 1e-6
"""A Newton iterate whose shortest unfolded segment is below this (times the scene size)
after 8 iterations is at a kink of the length (no diffracted path)."""
NEWTON_GRAD_TOL = 1e-11
"""Largest accepted |grad L| [1] at the solution of several diffraction points."""
NEWTON_STEP_TOL = 1e-10
"""Largest accepted last Newton step (times the scene size)."""


@dataclass(frozen=True, eq=False)
class WedgeArrays:
    """Per-wedge arrays the geometric stage needs (from ``Scene.wedges``), with ids as there."""

    start: FloatArray       # (W, 3) [m]
    direction: FloatArray   # (W, 3) unit edge vector e
    length: FloatArray      # (W,) [m]
    t0: FloatArray          # (W, 3) into the 0-face
    tn: FloatArray          # (W, 3) into the n-face
    n0: FloatArray          # (W, 3) 0-face normal, into the exterior
    nn: FloatArray          # (W, 3) n-face normal, into the exterior
    n: FloatArray           # (W,) exterior angle / pi
    face0: IntArray         # (W,)
    facen: IntArray         # (W,)
    bisector: FloatArray    # (W, 3) unit vector at angle n pi / 2 from the 0-face

    @classmethod
    def from_scene(cls, scene) -> "WedgeArrays":
        w = scene.wedges
        half = 0.5 * np.pi * w.n
        bis = np.cos(half)[:, None] * w.t0 + np.sin(half)[:, None] * w.n0
        return cls(start=w.start, direction=w.direction, length=w.length, t0=w.t0, tn=w.tn, n0=w.n0,
                   nn=w.nn, n=w.n, face0=w.face0, facen=w.facen, bisector=bis)


def _mirror_maps(geometry: FaceGeometry, faces: IntArray, types: npt.NDArray[np.uint8]
                 ) -> tuple[FloatArray, FloatArray]:
    """Isometries ``x -> H x + c`` (H (M, 3, 3), c (M, 3)) mirroring across the R faces in order."""
    m = len(faces)
    h = np.broadcast_to(np.eye(3), (m, 3, 3)).copy()
    c = np.zeros((m, 3))
    for i in range(faces.shape[1]):
        refl = types[:, i] == InteractionType.REFLECTION
        if not refl.any():
            continue
        n = geometry.normal[faces[:, i]]
        d = geometry.offset[faces[:, i]]
        hh = np.eye(3) - 2.0 * n[:, :, None] * n[:, None, :]
        h_new = np.einsum("mij,mjk->mik", hh, h)
        c_new = np.einsum("mij,mj->mi", hh, c) + 2.0 * d[:, None] * n
        h = np.where(refl[:, None, None], h_new, h)
        c = np.where(refl[:, None], c_new, c)
    return h, c


def _single_edge(a: FloatArray, b: FloatArray, start: FloatArray, e: FloatArray
                 ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Closed-form Keller point ``t`` (M,) on lines ``start + t e`` between ``a`` and ``b``."""
    ta = np.einsum("ij,ij->i", a - start, e)
    tb = np.einsum("ij,ij->i", b - start, e)
    ra = np.linalg.norm(a - start - ta[:, None] * e, axis=1)
    rb = np.linalg.norm(b - start - tb[:, None] * e, axis=1)
    den = ra + rb
    ok = den > 0
    t = ta + (tb - ta) * ra / np.where(ok, den, 1.0)
    return t, ok


def _terms(t: FloatArray, const: list, jac: list
           ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Length (M,), gradient (M, m), Hessian (M, m, m) of ``sum_k |const_k + jac_k t|`` and
    the shortest term (M,)."""
    m = t.shape[1]
    total = np.zeros(len(t))
    grad = np.zeros((len(t), m))
    hess = np.zeros((len(t), m, m))
    shortest = np.full(len(t), np.inf)
    for a, j in zip(const, jac):
        w = a + np.einsum("pim,pm->pi", j, t)
        r = np.linalg.norm(w, axis=1)
        rs = np.where(r > 0, r, 1.0)
        u = w / rs[:, None]
        total += r
        shortest = np.minimum(shortest, r)
        jt_u = np.einsum("pim,pi->pm", j, u)
        grad += jt_u
        jtj = np.einsum("pim,pin->pmn", j, j)
        hess += (jtj - jt_u[:, :, None] * jt_u[:, None, :]) / rs[:, None, None]
    return total, grad, hess, shortest


def _length_only(t: FloatArray, const: list, jac: list) -> FloatArray:
    total = np.zeros(len(t))
    for a, j in zip(const, jac):
        w = a.copy()
        for k in range(t.shape[1]):
            w += j[:, :, k] * t[:, k, None]
        total += np.sqrt(np.einsum("pi,pi->p", w, w))
    return total


def _coordinate_sweeps(t: FloatArray, start: FloatArray, e: FloatArray, maps: list,
                       cidx: IntArray, tx: FloatArray, rx: FloatArray, sweeps: int) -> FloatArray:
    """Gauss-Seidel sweeps of the closed-form Keller point of each edge, neighbours fixed.

    Edge ``k`` (1-based) sees ``A = F_{k-1}(anchor_{k-1})`` and ``B = F_k^{-1}(anchor_{k+1})``
    (anchors: tx, Q_1 .. Q_m, rx); each sweep decreases the convex length, and a few
    give Newton a start in its quadratic basin.
    """
    t = t.copy()
    m = t.shape[1]
    q = start + t[..., None] * e
    for _ in range(sweeps):
        for k in range(m):
            h_in, c_in = maps[k]
            h_out, c_out = maps[k + 1]
            prev = np.broadcast_to(tx, (len(t), 3)) if k == 0 else q[:, k - 1]
            nxt = rx if k == m - 1 else q[:, k + 1]
            a = np.einsum("mij,mj->mi", h_in[cidx], prev) + c_in[cidx]
            b = np.einsum("mji,mj->mi", h_out[cidx], nxt - c_out[cidx])
            tk, good = _single_edge(a, b, start[:, k], e[:, k])
            t[:, k] = np.where(good, tk, t[:, k])
            q[:, k] = start[:, k] + t[:, k, None] * e[:, k]
    return t


def _newton(t0: FloatArray, const: list, jac: list, scale: float
            ) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Minimise the convex ``L(t)`` by damped Newton with backtracking.

    Returns ``(t, converged, degenerate)``: ``degenerate`` marks pairs whose minimum
    is a kink of ``L`` (a segment of the unfolded path shrinks to zero, e.g. through
    the corner where two edges meet), which are no diffracted paths.
    """
    t = t0.copy()
    m = t.shape[1]
    done = np.zeros(len(t), dtype=bool)
    degenerate = np.zeros(len(t), dtype=bool)
    step_norm = np.full(len(t), np.inf)
    lam = 1e-12 / scale
    eye = np.eye(m)
    for it in range(NEWTON_MAX_ITER):
        live = np.flatnonzero(~done & ~degenerate)
        if not len(live):
            break
        cl = [a[live] for a in const]
        jl = [j[live] for j in jac]
        f, g, h, shortest = _terms(t[live], cl, jl)
        gnorm = np.linalg.norm(g, axis=1)
        conv = (gnorm <= NEWTON_GRAD_TOL) | ((step_norm[live] <= NEWTON_STEP_TOL * scale)
                                             & (gnorm <= 1e3 * NEWTON_GRAD_TOL))
        done[live[conv]] = True
        kink = ~conv & (shortest < DEGENERATE_LENGTH * scale)
        degenerate[live[kink]] = True
        sel = ~conv & ~kink
        live, f, g, h = live[sel], f[sel], g[sel], h[sel]
        if not len(live):
            break
        cl = [a[live] for a in const]
        jl = [j[live] for j in jac]
        step = -np.linalg.solve(h + lam * eye, g[..., None])[..., 0]
        alpha = np.ones(len(live))
        # Near the minimum the decrease falls below the round-off of L: take the full
        # Newton step there (quadratic convergence), the line search elsewhere.
        accepted = np.abs(np.einsum("pm,pm->p", g, step)) < 1e-12 * f
        t_new = t[live] + np.where(accepted[:, None], step, 0.0)
        for _ls in range(20):
            trial = t[live] + alpha[:, None] * step
            f_new = _length_only(trial, cl, jl)
            good = ~accepted & (f_new <= f)
            t_new[good] = trial[good]
            accepted |= good
            if accepted.all():
                break
            alpha = np.where(accepted, alpha, 0.5 * alpha)
        step_norm[live] = np.where(accepted, alpha * np.linalg.norm(step, axis=1), 0.0)
        t[live] = t_new
    # Newton converges slowly only towards a kink: left near one, a pair is degenerate.
    rest = np.flatnonzero(~done & ~degenerate)
    if len(rest):
        *_, shortest = _terms(t[rest], [a[rest] for a in const], [j[rest] for j in jac])
        degenerate[rest[shortest < SLOW_KINK_LENGTH * scale]] = True
    return t, done, degenerate


def _keller_screen(start: FloatArray, e: FloatArray, length: FloatArray, prev_map: tuple,
                   cidx: IntArray, target: FloatArray, m: int) -> npt.NDArray[np.bool_]:
    """(M,) pairs for which Keller's law at the last edge can hold (conservative).

    At ``Q_m`` the incident direction (from the previous edge, mirrored into this
    segment's frame) and the outgoing one (towards ``target``, the receiver mapped
    back) make equal angles with the edge. The outgoing cosine is monotonic along the
    edge, so its range is exact from the end points; the incident cosine lies in an
    interval bounded with the end points (numerator, linear) and the distance between
    the two edge lines (a lower bound of the distance). Disjoint ranges: no path.
    """
    k_last = m - 1
    s_m, e_m, l_m = start[cidx, k_last], e[cidx, k_last], length[cidx, k_last]
    q0, q1 = s_m, s_m + l_m[:, None] * e_m

    def cos_to(a, b):      # cos of the angle between (b - a) and e_m
        d = b - a
        return np.einsum("ij,ij->i", d, e_m) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)

    out = np.stack([cos_to(q0, target), cos_to(q1, target)])
    o_lo, o_hi = out.min(axis=0), out.max(axis=0)
    i_lo, i_hi = _incident_interval(start, e, length, prev_map, cidx, m)
    slack = 1e-9
    return (i_lo <= o_hi + slack) & (o_lo <= i_hi + slack)


def _incident_interval(start: FloatArray, e: FloatArray, length: FloatArray, prev_map: tuple,
                       cidx: IntArray, m: int) -> tuple[FloatArray, FloatArray]:
    """Bounds (M,), (M,) of the incident edge cosine at the last of ``m >= 2`` edges
    (see :func:`_keller_screen`)."""
    h, c = prev_map
    k_last, k_prev = m - 1, m - 2
    s_m, e_m, l_m = start[cidx, k_last], e[cidx, k_last], length[cidx, k_last]
    hp, cp = h[cidx], c[cidx]
    p0 = np.einsum("mij,mj->mi", hp, start[cidx, k_prev]) + cp
    u = np.einsum("mij,mj->mi", hp, e[cidx, k_prev])
    p1 = p0 + length[cidx, k_prev][:, None] * u
    q0, q1 = s_m, s_m + l_m[:, None] * e_m
    nums = np.stack([np.einsum("ij,ij->i", q - p, e_m) for q in (q0, q1) for p in (p0, p1)])
    dists = np.stack([np.linalg.norm(q - p, axis=1) for q in (q0, q1) for p in (p0, p1)])
    n_lo, n_hi, d_hi = nums.min(axis=0), nums.max(axis=0), dists.max(axis=0)
    cross = np.cross(u, e_m)
    cn = np.linalg.norm(cross, axis=1)
    rel = p0 - s_m
    line_d = np.where(cn > 1e-12, np.abs(np.einsum("ij,ij->i", rel, cross)) / np.maximum(cn, 1e-300),
                      np.linalg.norm(rel - np.einsum("ij,ij->i", rel, e_m)[:, None] * e_m, axis=1))
    d_lo = np.maximum(line_d, 1e-300)
    i_lo = np.where(n_lo > 0, n_lo / d_hi, np.maximum(-1.0, n_lo / d_lo))
    i_hi = np.where(n_hi < 0, n_hi / d_hi, np.minimum(1.0, n_hi / d_lo))
    return i_lo, i_hi


def _backtrack(geometry: FaceGeometry, a: FloatArray, b: FloatArray, faces: IntArray,
               types: npt.NDArray[np.uint8]) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Reflection/transmission points (M, k, 3) of segments ``a -> faces -> b``, and validity."""
    m, k = faces.shape
    pts = np.zeros((m, k, 3))
    ok = np.ones(m, dtype=bool)
    if k == 0:
        return pts, ok
    images = candidate_images(geometry, a, faces, types)
    p = b.copy()
    for i in range(k - 1, -1, -1):
        x, good = plane_crossing(geometry, faces[:, i], p, images[:, i + 1])
        ok &= good
        pts[:, i] = x
        p = x
    return pts, ok


def solve_group(geometry: FaceGeometry, wedges: WedgeArrays, caster, tx: FloatArray,
                rx: FloatArray, prims: IntArray, types: npt.NDArray[np.uint8], stats: dict,
                lit_region: bool = True, screen: bool = True):
    """Valid paths of candidates ``prims``/``types`` (C, j) with diffractions, over all receivers.

    Returns ``(rx_index (P,), prims (P, j), types (P, j), points (P, j, 3))`` like
    :func:`raypath.simulator.paths.image_method.solve_group`; ``screen`` as in :func:`solve_candidates`.
    """
    j = prims.shape[1]
    c, r, p = solve_candidates(geometry, wedges, caster, tx, rx, prims, types, stats,
                               lit_region, screen=screen)
    if not len(c):
        return (np.zeros(0, np.int64), np.zeros((0, j), np.int64), np.zeros((0, j), np.uint8),
                np.zeros((0, j, 3)))
    return r, prims[c], types[c], p


def solve_candidates(geometry: FaceGeometry, wedges: WedgeArrays, caster, tx: FloatArray,
                     rx: FloatArray, prims: IntArray, types: npt.NDArray[np.uint8], stats: dict,
                     lit_region: bool = True, pairs: tuple[IntArray, IntArray] | None = None,
                     screen: bool = True, tiles=None) -> tuple[IntArray, IntArray, FloatArray]:
    """Valid (candidate, receiver) paths of diffracted candidates ``prims``/``types`` (C, j).

    The interface of :func:`raypath.simulator.paths.image_method.solve_candidates` (``pairs=None``: every
    receiver) and of :func:`raypath.simulator.paths.image_method.solve_pairs` (``pairs=(cidx, ridx)`` (P,)
    into ``prims`` and ``rx``). ``screen`` applies :func:`_receiver_screen` first
    (lossless; ``False`` only for tests and timings); ``tiles`` are
    :func:`raypath.simulator.tiling.receiver_tiles` of ``rx`` (made here when needed).

    Returns
    -------
    cidx, ridx : (P',) int64
        Candidate and receiver of each path.
    points : (P', j, 3) float64
        Interaction points [m].
    """
    n_c, j = prims.shape
    out_c, out_r, out_p = [], [], []
    patterns, inverse = np.unique(types, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    if pairs is None and screen and len(rx) and n_c:
        if tiles is None:
            tiles = receiver_tiles(rx)
    for k in range(len(patterns)):
        rows = np.flatnonzero(inverse == k)
        limit = PAIR_LIMIT if np.count_nonzero(patterns[k] == InteractionType.DIFFRACTION) == 1 else NEWTON_PAIRS
        if pairs is None:
            per = max(1, limit // max(len(rx), 1))
            chunks = [(rows[c0:c0 + per], None) for c0 in range(0, len(rows), per)]
        else:
            local = np.full(n_c, -1, np.int64)
            local[rows] = np.arange(len(rows))
            sel = np.flatnonzero(local[pairs[0]] >= 0)
            chunks = [(rows, (local[pairs[0][sel[s0:s0 + limit]]], pairs[1][sel[s0:s0 + limit]]))
                      for s0 in range(0, len(sel), limit)]
        for cand, sub in chunks:
            r, c, p = _solve_pattern(geometry, wedges, caster, tx, rx, prims[cand],
                                     patterns[k], stats, lit_region, sub, screen, tiles)
            out_r.append(r)
            out_c.append(cand[c])
            out_p.append(p)
    if not out_r:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, j, 3))
    return np.concatenate(out_c), np.concatenate(out_r), np.concatenate(out_p)


SCREEN_ANGLE_SLACK = 1e-7
"""Slack [rad] of the receiver-side Keller screen: it only removes clear misses."""
SCREEN_CHUNK = 1 << 17
"""(candidate, receiver tile) pairs of the receiver-side screen per batch; bounds memory."""


def _edge_angle(d: FloatArray, e: FloatArray) -> FloatArray:
    """Angle [rad] in [0, pi] between directions ``d`` (..., 3) and ``e`` (..., 3) (unit)."""
    return np.arctan2(np.linalg.norm(np.cross(d, e), axis=-1), np.einsum("...i,...i->...", d, e))


def _receiver_screen(geometry: FaceGeometry, wedges: WedgeArrays, prims: IntArray,
                     pattern: npt.NDArray[np.uint8], dpos: IntArray, maps: list,
                     src: FloatArray, rx: FloatArray, tiles, cidx: IntArray | None = None,
                     ridx: IntArray | None = None) -> tuple[IntArray, IntArray]:
    """(candidate, receiver) pairs that can have a diffracted path (lossless screen).

    Let the last diffraction be on edge ``AB`` (``A = start``, ``B = start + length e``)
    and ``X`` the receiver mapped back through the reflections after it (the unfolded
    frame). The outgoing cosine ``e . (X - Q) / |X - Q|`` decreases strictly as ``Q``
    moves from ``A`` to ``B``, and Keller's law asks it to equal the incident cosine at
    ``Q``. With the incident cosine in ``[lo, hi]`` along the edge (one diffraction: it
    increases from its value at ``A`` to that at ``B``, the cone half-angles fixed by
    the source image; several: the interval bounds of :func:`_keller_screen`), a path
    needs ``angle(X - A, e) <= arccos(lo)`` and ``angle(X - B, e) >= arccos(hi)``: ``X``
    between the Keller cones at ``A`` and ``B``. ``X`` must also lie in the wedge's
    exterior (free) sector, which the unfolded outgoing ray never leaves, and, for each
    face after the edge, on the far side of that face's plane unfolded into the edge's
    frame, when both edge ends are strictly on its near side (the unfolded ray
    ``Q -> X`` crosses it), and then not outside one side of the cones from both ``A``
    and ``B`` through the face's unfolded hull (``det(F_k - Q, F_k+1 - Q, X - Q)`` is
    affine in ``Q``, so outside from both ends is outside from every ``Q`` on ``AB``).
    Tested on the bounding spheres of receiver tiles (angular radius ``asin(r / d)``),
    then on the receivers of the tiles kept; ``cidx``/``ridx`` given: on those pairs
    only.
    """
    n_c = len(prims)
    if cidx is None and not len(rx):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    screen = _ReceiverScreen.build(geometry, wedges, prims, pattern, dpos, maps, src)
    if cidx is None:
        t = len(tiles.counts)
        per = max(1, SCREEN_CHUNK // t)
        keep_c, keep_t = [], []
        for c0 in range(0, n_c, per):
            c = np.arange(c0, min(n_c, c0 + per))[:, None]
            x = screen.back(np.broadcast_to(tiles.centre, (len(c), t, 3)),
                            np.broadcast_to(c, (len(c), t)))
            ci, ti = np.nonzero(screen.test(c, x, np.broadcast_to(tiles.radius, (len(c), t))))
            keep_c.append(c[ci, 0])
            keep_t.append(ti)
        cidx, ridx = tile_pairs(np.concatenate(keep_c), np.concatenate(keep_t), tiles)
    ok = screen.test(cidx, screen.back(rx[ridx], cidx), np.zeros(len(cidx)))
    return cidx[ok], ridx[ok]


@dataclass(frozen=True)
class _ReceiverScreen:
    """The tests of :func:`_receiver_screen` for every candidate of a pattern: the last
    edge ``AB`` (``a_pt``, ``b_pt``, direction ``e``, face normals and tangents), the
    Keller half-angles at its ends, the last segment's mirror map, and the planes and
    cones of the faces after the edge unfolded into its frame."""

    a_pt: FloatArray
    b_pt: FloatArray
    e: FloatArray
    theta_a: FloatArray
    theta_b: FloatArray
    last_map: tuple
    normals: list
    planes: list
    cones: list
    plane_tol: float

    @classmethod
    def build(cls, geometry, wedges, prims, pattern, dpos, maps, src) -> "_ReceiverScreen":
        n_c = len(prims)
        m = len(dpos)
        w = prims[:, dpos[-1]]
        a_pt, e = wedges.start[w], wedges.direction[w]
        b_pt = a_pt + wedges.length[w][:, None] * e
        if m == 1:
            theta_a = _edge_angle(a_pt - src, e)
            theta_b = _edge_angle(b_pt - src, e)
        else:
            s_all = wedges.start[prims[:, dpos]]
            e_all = wedges.direction[prims[:, dpos]]
            l_all = wedges.length[prims[:, dpos]]
            lo, hi = _incident_interval(s_all, e_all, l_all, maps[m - 1], np.arange(n_c), m)
            theta_a = np.arccos(np.clip(lo, -1.0, 1.0))
            theta_b = np.arccos(np.clip(hi, -1.0, 1.0))
        plane_tol = SIDE_TOLERANCE * geometry.scale
        planes, cones = _faces_after_edge(geometry, prims, pattern, dpos[-1] + 1, a_pt, b_pt,
                                          plane_tol)
        return cls(a_pt, b_pt, e, theta_a, theta_b, maps[m],
                   [wedges.n0[w], wedges.nn[w], wedges.t0[w], wedges.tn[w]], planes, cones,
                   plane_tol)

    def back(self, x, c):
        """Receiver points mapped into the edge's frame: ``H^T (x - c)``."""
        hm, cm = self.last_map
        return np.einsum("...ji,...j->...i", hm[c], x - cm[c])

    def test(self, c, x, r):
        """Whether balls of radii ``r`` (...,) about ``x`` (..., 3) (edge frame) of
        candidates ``c`` may hold a receiver of a diffracted path."""
        slack, plane_tol = SCREEN_ANGLE_SLACK, self.plane_tol
        e = self.e
        da, db = x - self.a_pt[c], x - self.b_pt[c]
        na, nb = np.linalg.norm(da, axis=-1), np.linalg.norm(db, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            wa = np.where(r < na, np.arcsin(np.minimum(1.0, r / na)), np.pi)
            wb = np.where(r < nb, np.arcsin(np.minimum(1.0, r / nb)), np.pi)
        ok = _edge_angle(da, e[c]) - wa <= self.theta_a[c] + slack
        ok &= _edge_angle(db, e[c]) + wb >= self.theta_b[c] - slack
        d0, dn, dt0, dtn = (np.einsum("...i,...i->...", da, v[c]) for v in self.normals)
        tol = 1e-9 * (na + 1.0) + r
        ok &= (d0 > -tol) | (dn > -tol) | ((dt0 < tol) & (dtn < tol))
        for n_u, d_u, side in self.planes:
            dist = np.einsum("...i,...i->...", x, n_u[c]) - d_u[c]
            ok &= side[c] * dist < r + plane_tol
        for cone_a, off_a, cone_b, off_b in self.cones:
            for k in range(cone_a.shape[1]):
                out_a = np.einsum("...i,...i->...", x, cone_a[c, k]) + r < off_a[c, k] - plane_tol
                out_b = np.einsum("...i,...i->...", x, cone_b[c, k]) + r < off_b[c, k] - plane_tol
                ok &= ~(out_a & out_b)
        return ok


def _faces_after_edge(geometry, prims, pattern, lo, a_pt, b_pt, plane_tol):
    """For each face after the last edge (positions ``lo..``), unfolded into the edge's
    frame: its plane ``(n, d)`` with the side the edge's ends lie strictly on (0 when
    not both), and the cones from ``A`` and from ``B`` through the face's hull."""
    n_c = len(prims)
    planes, cones = [], []
    for i in range(lo, len(pattern)):
        h_i, c_i = _mirror_maps(geometry, prims[:, lo:i], np.broadcast_to(pattern[lo:i],
                                                                          (n_c, i - lo)))
        f = prims[:, i]
        n_u = np.einsum("cji,cj->ci", h_i, geometry.normal[f])
        d_u = geometry.offset[f] - np.einsum("ci,ci->c", geometry.normal[f], c_i)
        sa = np.einsum("ci,ci->c", n_u, a_pt) - d_u
        sb = np.einsum("ci,ci->c", n_u, b_pt) - d_u
        side = np.where((sa > plane_tol) & (sb > plane_tol), 1.0,
                        np.where((sa < -plane_tol) & (sb < -plane_tol), -1.0, 0.0))
        planes.append((n_u, d_u, side))
        # The cones from A and from B through the unfolded face: for each side of the
        # face, det(F_k - Q, F_k+1 - Q, X - Q) is affine in Q, so X outside that side
        # seen from both A and B is outside it from every Q on AB (ends on one side).
        hull = np.einsum("cji,cmj->cmi", h_i, geometry.hull[f] - c_i[:, None, :])
        cone_a, off_a = cone_planes(hull, a_pt)
        cone_b, off_b = cone_planes(hull, b_pt)
        usable = (side != 0)[:, None, None]
        cones.append((np.where(usable, cone_a, 0.0), off_a * usable[..., 0],
                      np.where(usable, cone_b, 0.0), off_b * usable[..., 0]))
    return planes, cones


def _solve_pattern(geometry, wedges, caster, tx, rx, prims, pattern, stats, lit_region,
                   pairs=None, screen=True, tiles=None):
    """Paths of candidates ``prims`` (C, j) sharing one interaction ``pattern`` (j,):
    diffraction points on the edges, polylines, side and sector tests, grazing and
    occlusion; returns ``(ridx, cidx, points (P, j, 3))``."""
    n_c, j = prims.shape
    tol = SIDE_TOLERANCE * geometry.scale
    dpos = np.flatnonzero(pattern == InteractionType.DIFFRACTION)
    m = len(dpos)
    bounds = np.concatenate([[-1], dpos, [j]])
    # Mirror maps of every face segment (per candidate).
    maps = []
    for s in range(m + 1):
        lo, hi = bounds[s] + 1, bounds[s + 1]
        seg_types = np.broadcast_to(pattern[lo:hi], (n_c, hi - lo))
        maps.append(_mirror_maps(geometry, prims[:, lo:hi], seg_types))
    h0, c0 = maps[0]
    src = np.einsum("cij,j->ci", h0, tx) + c0                # image of tx, (C, 3)
    cidx, ridx = _screened_pairs(geometry, wedges, prims, pattern, dpos, maps, src, rx, pairs,
                                 screen, tiles, stats)
    tail = bounds[m + 1] - bounds[m] - 1                     # faces after the last edge
    if m == 1:
        t, ok, ln = _single_edge_points(wedges, prims[:, dpos], maps[m], src, rx, cidx, ridx,
                                        tail)
    else:
        cidx, ridx, t, ok, ln = _joint_edge_points(geometry, wedges, prims[:, dpos], maps, src,
                                                   tx, rx, cidx, ridx, tail, stats)
    ok &= np.all((t > tol) & (t < ln - tol), axis=1)
    keep = np.flatnonzero(ok)
    cidx, ridx, t = cidx[keep], ridx[keep], t[keep]
    w_id = prims[:, dpos]
    q = wedges.start[w_id][cidx] + t[..., None] * wedges.direction[w_id][cidx]   # (M, m, 3)
    poly, ok = _pattern_polylines(geometry, tx, rx, prims, pattern, dpos, bounds, cidx, ridx, q)
    ok &= _valid_sides(geometry, wedges, poly, prims[cidx], pattern, tol, lit_region)
    seg_len = np.linalg.norm(np.diff(poly, axis=1), axis=2)
    ok &= np.all(seg_len > tol, axis=1)
    keep = np.flatnonzero(ok)
    cidx, ridx, poly = cidx[keep], ridx[keep], poly[keep]
    stats["pairs_validated"] = stats.get("pairs_validated", 0) + len(cidx)
    if not len(cidx):
        return ridx, cidx, poly[:, 1:-1]
    free = ~_grazing(geometry, wedges, poly, prims[cidx], pattern, tol)
    cidx, ridx, poly = cidx[free], ridx[free], poly[free]
    if not len(cidx):
        return ridx, cidx, poly[:, 1:-1]
    free = ~_occluded(geometry, wedges, caster, poly, prims[cidx], pattern)
    return ridx[free], cidx[free], poly[free, 1:-1]


def _screened_pairs(geometry, wedges, prims, pattern, dpos, maps, src, rx, pairs, screen,
                    tiles, stats):
    """The (candidate, receiver) pairs to solve: given, or all, then the receiver-side
    screen (:func:`_receiver_screen`); the number screened out goes to ``stats``."""
    n_c = len(prims)
    if pairs is not None:
        cidx, ridx = pairs
        n_all = len(cidx)
        if screen:
            cidx, ridx = _receiver_screen(geometry, wedges, prims, pattern, dpos, maps, src, rx,
                                          None, cidx, ridx)
    else:
        n_all = n_c * len(rx)
        if screen:
            cidx, ridx = _receiver_screen(geometry, wedges, prims, pattern, dpos, maps, src, rx,
                                          tiles)
        else:
            cidx = np.repeat(np.arange(n_c), len(rx))
            ridx = np.tile(np.arange(len(rx)), n_c)
    stats["diffraction_receiver_screened"] = (stats.get("diffraction_receiver_screened", 0)
                                              + n_all - len(cidx))
    return cidx, ridx


def _single_edge_points(wedges, w_id, last_map, src, rx, cidx, ridx, tail):
    """Keller points of one diffraction in closed form: the edge parameter ``t`` (M, 1)
    [m] where the unfolded path from the source image to the (mapped back) receiver is
    shortest, whether it is defined, and the edge lengths (M, 1) [m]."""
    hm, cm = last_map
    s0, e0 = wedges.start[w_id][:, 0], wedges.direction[w_id][:, 0]
    # the transmitter side is per candidate, the receiver side per pair
    ta = np.einsum("ij,ij->i", src - s0, e0)
    ra = np.linalg.norm(src - s0 - ta[:, None] * e0, axis=1)
    if tail:
        rel = np.einsum("mji,mj->mi", hm[cidx], rx[ridx] - cm[cidx]) - s0[cidx]
    else:
        rel = rx[ridx] - s0[cidx]
    tb = np.einsum("ij,ij->i", rel, e0[cidx])
    rb = np.linalg.norm(rel - tb[:, None] * e0[cidx], axis=1)
    den = ra[cidx] + rb
    ok = den > 0
    t = (ta[cidx] + (tb - ta[cidx]) * ra[cidx] / np.where(ok, den, 1.0))[:, None]
    return t, ok, wedges.length[w_id][cidx]


def _joint_edge_points(geometry, wedges, w_id, maps, src, tx, rx, cidx, ridx, tail, stats):
    """Keller points of several diffractions at once: a Keller screen at the last edge,
    then coordinate sweeps and joint Newton on the unfolded length. Returns the pairs
    kept, the edge parameters ``t`` (M, m) [m], the converged mask and the edge lengths."""
    start, e, length = wedges.start[w_id], wedges.direction[w_id], wedges.length[w_id]
    m = w_id.shape[1]
    hm, cm = maps[m]
    # receiver mapped back through the last segment's reflections: H^T (rx - c)
    rx_back = (np.einsum("mji,mj->mi", hm[cidx], rx[ridx] - cm[cidx]) if tail
               else rx[ridx])
    # Keller screen at the last edge (exact intervals): drop pairs where no direction
    # from the previous edge can match any direction towards the receiver.
    keep = _keller_screen(start, e, length, maps[m - 1], cidx, rx_back, m)
    stats["diffraction_keller_screened"] = stats.get("diffraction_keller_screened", 0) + int(
        (~keep).sum())
    cidx, ridx, rx_back = cidx[keep], ridx[keep], rx_back[keep]
    st, ee, ln = start[cidx], e[cidx], length[cidx]       # (M, m, 3), (M, m)
    const, jac = [], []
    mm = len(cidx)
    # term 0: Q_1 - src
    j0 = np.zeros((mm, 3, m))
    j0[:, :, 0] = ee[:, 0]
    const.append(st[:, 0] - src[cidx])
    jac.append(j0)
    for s in range(1, m):
        h, c = maps[s]
        hs, cs = h[cidx], c[cidx]
        js = np.zeros((mm, 3, m))
        js[:, :, s] = ee[:, s]
        js[:, :, s - 1] = -np.einsum("mij,mj->mi", hs, ee[:, s - 1])
        const.append(st[:, s] - np.einsum("mij,mj->mi", hs, st[:, s - 1]) - cs)
        jac.append(js)
    jl = np.zeros((mm, 3, m))
    jl[:, :, m - 1] = -ee[:, m - 1]
    const.append(rx_back - st[:, m - 1])
    jac.append(jl)
    t0 = _coordinate_sweeps(0.5 * ln, st, ee, maps, cidx, tx, rx[ridx], SWEEPS)
    t, ok, degenerate = _newton(t0, const, jac, geometry.scale)
    stats["diffraction_degenerate"] = stats.get("diffraction_degenerate", 0) + int(
        degenerate.sum())
    stats["diffraction_unconverged"] = stats.get("diffraction_unconverged", 0) + int(
        (~ok & ~degenerate).sum())
    return cidx, ridx, t, ok, ln


def _pattern_polylines(geometry, tx, rx, prims, pattern, dpos, bounds, cidx, ridx, q):
    """Polylines (M, j + 2, 3) of the pairs: transmitter, every face segment back-tracked
    between its anchors (transmitter, diffraction points ``q`` (M, m, 3), receiver),
    receiver; and whether every face point was found inside its face."""
    j = prims.shape[1]
    m = len(dpos)
    mm = len(cidx)
    poly = np.empty((mm, j + 2, 3))
    poly[:, 0] = tx
    poly[:, -1] = rx[ridx]
    poly[:, dpos + 1] = q
    ok = np.ones(mm, dtype=bool)
    anchors = [np.broadcast_to(tx, (mm, 3))] + [q[:, i] for i in range(m)] + [rx[ridx]]
    for s in range(m + 1):
        lo, hi = bounds[s] + 1, bounds[s + 1]
        if hi > lo:
            seg_types = np.broadcast_to(pattern[lo:hi], (mm, hi - lo))
            pts, good = _backtrack(geometry, anchors[s], anchors[s + 1], prims[cidx, lo:hi],
                                   seg_types)
            poly[:, lo + 1:hi + 1] = pts
            ok &= good
    return poly, ok


def _valid_sides(geometry, wedges, poly, prims, pattern, tol, lit_region):
    """Side tests of every interaction: face points strictly between the right sides of
    their planes (same side for R, opposite for T); diffraction points with both
    neighbours in the wedge's exterior sector, off the edge line, and in the incident
    shadow when ``lit_region`` is False."""
    ok = np.ones(len(poly), dtype=bool)
    for i in range(prims.shape[1]):
        prev, nxt = poly[:, i], poly[:, i + 2]
        if pattern[i] == InteractionType.DIFFRACTION:
            w = prims[:, i]
            qi = poly[:, i + 1]
            for x in (prev, nxt):
                rel = x - qi
                ok &= _exterior(wedges, w, rel, tol)
                ok &= np.linalg.norm(np.cross(rel, wedges.direction[w]), axis=1) > tol
            if not lit_region:
                ok &= _in_shadow(wedges, w, prev - qi, nxt - qi)
        else:
            f = prims[:, i]
            n, d = geometry.normal[f], geometry.offset[f]
            sp = np.einsum("ij,ij->i", prev, n) - d
            sn = np.einsum("ij,ij->i", nxt, n) - d
            ok &= (np.abs(sp) > tol) & (np.abs(sn) > tol)
            ok &= (sp * sn > 0) if pattern[i] == InteractionType.REFLECTION else (sp * sn < 0)
    return ok


def _grazing(geometry: FaceGeometry, wedges: WedgeArrays, poly: FloatArray, prims: IntArray,
             pattern: npt.NDArray[np.uint8], tol: float) -> npt.NDArray[np.bool_]:
    """(M,): some segment runs inside the plane of a face and over it (grazing contact).

    Ray casting cannot see a segment that slides along a face (it never crosses the
    plane), and such a ray lies on the boundary of a body or sheet: no free segment
    exists there (the visibility graph has no arc for it). Straight-edge scenes make
    it systematic for diffracted paths, e.g. from a building corner along the
    coplanar wall of the next building. The faces of the wedges and the faces the
    segment starts or ends on are not tested. The contact is decided exactly: the
    segment is clipped by every triangle of the face (:func:`_overlap_length`), so a
    contact anywhere along it counts, whatever its length beyond ``tol`` (a test at a
    few sample points missed a wall met between two of them, and the ray cast, which
    then decided, depends on the direction of a segment in a face's plane: the path
    was found one way and not the other).
    """
    m, jp2, _ = poly.shape
    bad = np.zeros(m, dtype=bool)
    n_faces = len(geometry)
    if n_faces == 0:
        return bad
    own = np.full((m, jp2, 2), -1, dtype=np.int64)          # faces each path point sits on
    for i in range(jp2 - 2):
        if pattern[i] == InteractionType.DIFFRACTION:
            own[:, i + 1, 0] = wedges.face0[prims[:, i]]
            own[:, i + 1, 1] = wedges.facen[prims[:, i]]
        else:
            own[:, i + 1, 0] = prims[:, i]
    near = np.abs(poly @ geometry.normal.T - geometry.offset) <= tol    # (M, j + 2, F)
    for k in range(jp2 - 1):
        a, b = poly[:, k], poly[:, k + 1]
        rows, faces = np.nonzero(near[:, k] & near[:, k + 1])
        if not len(rows):
            continue
        skip = np.any(own[rows, k] == faces[:, None], axis=1) | np.any(
            own[rows, k + 1] == faces[:, None], axis=1)
        rows, faces = rows[~skip], faces[~skip]
        if len(rows):
            hit = _overlap_length(geometry, a[rows], b[rows], faces, tol) > tol
            bad[rows[hit]] = True
    return bad


def _overlap_length(geometry: FaceGeometry, a: FloatArray, b: FloatArray, faces: IntArray,
                    tol: float) -> FloatArray:
    """(K,) longest part [m] of each segment ``a -> b`` (K, 3), lying in the plane of face
    ``faces`` (K,), inside one of that face's triangles (closed, grown by ``tol``)."""
    length = np.linalg.norm(b - a, axis=1)
    best = np.zeros(len(a))
    normal = geometry.normal[faces]
    for slot in range(geometry.tri_a.shape[1]):
        rows = np.flatnonzero(geometry.num_triangles[faces] > slot)
        if not len(rows):
            break
        f, n = faces[rows], normal[rows]
        p0 = geometry.tri_a[f, slot]
        corners = (p0, p0 + geometry.tri_e1[f, slot], p0 + geometry.tri_e2[f, slot])
        lo, hi = np.zeros(len(rows)), np.ones(len(rows))
        for i in range(3):
            pi, pj, opp = corners[i], corners[(i + 1) % 3], corners[(i + 2) % 3]
            m = np.cross(n, pj - pi)
            m *= np.sign(np.einsum("ij,ij->i", m, opp - pi))[:, None]
            m /= np.maximum(np.linalg.norm(m, axis=1), 1e-300)[:, None]     # inward, unit
            g0 = np.einsum("ij,ij->i", m, a[rows] - pi) + tol             # g0 + s c >= 0
            c = np.einsum("ij,ij->i", m, b[rows] - a[rows])
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                s = -g0 / c
            lo = np.where(c > 0, np.maximum(lo, s), lo)
            hi = np.where(c < 0, np.minimum(hi, s), hi)
            hi = np.where((c == 0) & (g0 < 0), -1.0, hi)
        best[rows] = np.maximum(best[rows], (hi - lo) * length[rows])
    return best


def _exterior(wedges: WedgeArrays, w: IntArray, rel: FloatArray, tol: float
              ) -> npt.NDArray[np.bool_]:
    """Whether ``Q + rel`` lies in the free sector of wedge ``w``: in front of a face, or
    behind both face directions (a half-plane's own plane beyond its edge, ``phi = pi``)."""
    def dot(v):
        return np.einsum("ij,ij->i", rel, v[w])

    return ((dot(wedges.n0) > tol) | (dot(wedges.nn) > tol)
            | ((dot(wedges.t0) < -tol) & (dot(wedges.tn) < -tol)))


def _angle(wedges: WedgeArrays, w: IntArray, d: FloatArray) -> FloatArray:
    """Angle [rad] of direction ``d`` about edge ``w`` from its 0-face, in [0, 2 pi)."""
    a = np.arctan2(np.einsum("ij,ij->i", d, wedges.n0[w]), np.einsum("ij,ij->i", d, wedges.t0[w]))
    return np.where(a < 0, a + 2.0 * np.pi, a)


def _in_shadow(wedges: WedgeArrays, w: IntArray, to_source: FloatArray, to_observer: FloatArray
               ) -> npt.NDArray[np.bool_]:
    """Whether the observer is in the incident shadow, ``|phi - phi'| > pi`` (strictly)."""
    phi_p = _angle(wedges, w, to_source)
    phi = _angle(wedges, w, to_observer)
    return np.abs(phi - phi_p) > np.pi + 1e-12


def _occluded(geometry, wedges, caster, poly, prims, pattern) -> npt.NDArray[np.bool_]:
    """(M,) whether any segment of the polylines (M, j + 2, 3) is blocked."""
    m, jp2, _ = poly.shape
    j = jp2 - 2
    pts = poly.copy()
    excl = np.full((m, jp2), -1, dtype=np.int64)
    nudge = EDGE_NUDGE * geometry.scale
    for i in range(j):
        if pattern[i] == InteractionType.DIFFRACTION:
            w = prims[:, i]
            pts[:, i + 1] = poly[:, i + 1] + nudge * wedges.bisector[w]
            excl[:, i + 1] = wedges.face0[w]
        else:
            excl[:, i + 1] = prims[:, i]
    starts = pts[:, :-1].reshape(-1, 3)
    ends = pts[:, 1:].reshape(-1, 3)
    blocked = caster.occluded(starts, ends, excl[:, :-1].reshape(-1), excl[:, 1:].reshape(-1))
    return blocked.reshape(m, j + 1).any(axis=1)


def split_group(group):
    """``(without, with)`` diffractions: the rows of a :class:`CandidateGroup` split in two."""
    has = np.any(group.types == InteractionType.DIFFRACTION, axis=1)
    if not has.any():
        return group, CandidateGroup(group.faces[:0], group.types[:0])
    return (CandidateGroup(group.faces[~has], group.types[~has]),
            CandidateGroup(group.faces[has], group.types[has]))
