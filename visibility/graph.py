"""The visibility graph of a scene: which faces and wedges can see each other.

Nodes are the scene's faces (ids ``0 .. F-1``) and wedges (ids ``F .. F+W-1``).
An **arc** ``(a, side_a, b, side_b)`` says that some segment leaves node ``a``
from side ``side_a`` and reaches node ``b`` on side ``side_b`` without crossing
an occluder's interior. Sides are ``+1`` (the face normal's side) or ``-1`` for
faces and ``0`` for wedges. A reflection at face a leaves from the side it was
hit on, a transmission from the other side; so a path tree asks for the arcs
out of ``(a, side)`` with the side its interaction type gives. Arc types:
``"RR"`` face-face, ``"RD"`` face-wedge, ``"DR"`` wedge-face, ``"DD"`` wedge-wedge.

The graph is **lossless**: every arc whose existence is not disproved is kept.
Each arc carries its status: ``VISIBLE`` arcs have a witness segment confirmed by
ray casting; ``UNCERTAIN`` arcs (the exact test ran out of budget) are kept
without one. Missing arcs were disproved by a degenerate-input rule or by the
line-space proof of :mod:`raypath.visibility.exact`; the statistics count both.

Build (:func:`build_graph`):

1. side rules, vectorised over all node pairs: B must have a vertex strictly in
   front of A on the departure side and A in front of B on the arrival side,
   wedges in each other's free regions (:mod:`raypath.visibility.exact` rules);
2. witness sampling, vectorised: segments between stored sample points of both
   nodes that satisfy the side rules, ray cast in large batches;
3. the exact test (:func:`raypath.visibility.exact.pair_visibility`: more samples, then
   the line-space proof) for the pairs still without a witness, spread over
   worker processes.

Interiors of closed solids are decided like any other space: two faces of one closed
solid whose inside sides pass the side rules are an arc on those sides (across every
edge of a convex prism), because a path that enters a solid by a transmission,
reflects inside it and leaves by another (T R T inside a thick wall or a building)
needs them; a solid thinner than the plane tolerance is flat (its faces are coplanar
and see nothing). ``tests/test_visibility_interiors.py`` checks both on pencil-like
prisms, and the T R T paths against the unpruned tree.

Visibility is symmetric, so each unordered pair is decided once and stored in
both directions (the witness reversed). Storage is sparse (sorted arc arrays with
a CSR index over ``(node, side)``); this module never opens a file (the on-disk
cache lives in :mod:`raypath.simulator.io.visibility_cache`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
import numpy.typing as npt

from raypath.visibility.exact import (UNCERTAIN_REASONS, ExactOptions, Status, VisibilityScene,
                                      pair_visibility, point_visibility)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ArcType = Literal["RR", "RD", "DR", "DD"]

GRAPH_FORMAT = 2
"""Version of the stored graph (part of the cache key). 2: flat pairs decided in 2-D,
open cells without real lines closed, ``uncertain_reasons`` in the statistics."""
STATUS_CODES = {0: Status.VISIBLE, 1: Status.UNCERTAIN}
SIDE_INDEX = {-1: 0, 0: 1, 1: 2}


@dataclass(frozen=True)
class GraphOptions:
    """Build options (all part of the cache key).

    Attributes
    ----------
    exact : ExactOptions
        Budget and tolerances of the exact pair test.
    samples_per_node : int
        Sample points stored per node for the vectorised witness stage.
    sample_rounds : int
        Random pairings of the sample points tried per pair (segments = rounds x samples).
    workers : int
        Processes for the exact stage (1: in this process).
    """

    exact: ExactOptions = field(default_factory=ExactOptions)
    samples_per_node: int = 12
    sample_rounds: int = 2
    workers: int = 1

    def key(self) -> dict:
        """The options that change the result (``workers`` does not)."""
        return {"format": GRAPH_FORMAT, "exact": self.exact.key(),
                "samples_per_node": self.samples_per_node, "sample_rounds": self.sample_rounds}


@dataclass(frozen=True, eq=False)
class VisibilityGraph:
    """Sparse typed arcs between faces and wedges (immutable once built).

    Attributes
    ----------
    num_faces, num_wedges : int
    src, dst : (n_arcs,) int64
        Node ids, sorted by (src, src_side, dst, dst_side).
    src_side, dst_side : (n_arcs,) int8
        Departure and arrival sides (+1 / -1 for faces, 0 for wedges).
    status : (n_arcs,) uint8
        0 = visible with witness, 1 = uncertain (kept, no witness).
    witness : (n_arcs, 2, 3) float64
        Witness segment [m] from src to dst; rows of uncertain arcs hold zeros
        and are masked by ``has_witness``.
    stats : dict
        Counts and timings of the build (see :func:`build_graph`).
    content_hash : str
        Scene content hash the graph was built for.
    options : dict
        ``GraphOptions.key()`` of the build.
    """

    num_faces: int
    num_wedges: int
    src: IntArray
    dst: IntArray
    src_side: npt.NDArray[np.int8]
    dst_side: npt.NDArray[np.int8]
    status: npt.NDArray[np.uint8]
    witness: FloatArray
    stats: dict
    content_hash: str
    options: dict

    @property
    def num_nodes(self) -> int:
        return self.num_faces + self.num_wedges

    @property
    def num_arcs(self) -> int:
        return len(self.src)

    @property
    def has_witness(self) -> npt.NDArray[np.bool_]:
        return self.status == 0

    def is_face(self, node: int | IntArray) -> bool | npt.NDArray[np.bool_]:
        return np.asarray(node) < self.num_faces

    @cached_property
    def arc_type(self) -> npt.NDArray[np.str_]:
        """Type of each arc: "RR", "RD", "DR" or "DD" (shape (n_arcs,))."""
        a = np.where(self.src < self.num_faces, "R", "D")
        b = np.where(self.dst < self.num_faces, "R", "D")
        return np.char.add(a, b)

    @cached_property
    def _index(self) -> IntArray:
        """CSR offsets over keys ``3 * node + side_index`` (side -1, 0, +1)."""
        keys = 3 * self.src + (self.src_side.astype(np.int64) + 1)
        return np.searchsorted(keys, np.arange(3 * self.num_nodes + 1))

    def arcs_from(self, node: int, side: int | None = None) -> IntArray:
        """Arc indices leaving ``node`` (from ``side``, or from any side when None)."""
        idx = self._index
        sides = (-1, 0, 1) if side is None else (side,)
        parts = [np.arange(idx[3 * node + s + 1], idx[3 * node + s + 2]) for s in sides]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    def successors(self, node: int, side: int | None = None,
                   kind: Literal["face", "wedge"] | None = None) -> IntArray:
        """Distinct nodes reachable from ``node`` leaving from ``side`` (sorted)."""
        arcs = self.arcs_from(node, side)
        out = np.unique(self.dst[arcs])
        if kind == "face":
            out = out[out < self.num_faces]
        elif kind == "wedge":
            out = out[out >= self.num_faces]
        return out

    def arcs(self, arc_type: ArcType | None = None) -> IntArray:
        """Indices of all arcs of one type (all arcs when None)."""
        if arc_type is None:
            return np.arange(self.num_arcs)
        return np.flatnonzero(self.arc_type == arc_type)

    def has_arc(self, a: int, b: int, side_a: int | None = None,
                side_b: int | None = None) -> bool:
        arcs = self.arcs_from(a, side_a)
        ok = self.dst[arcs] == b
        if side_b is not None:
            ok &= self.dst_side[arcs] == side_b
        return bool(ok.any())

    @cached_property
    def _pair_mask(self):
        """Sparse (3 N) x N matrix: row 3 * a + side_index, column b -> arc exists."""
        from scipy.sparse import csr_matrix

        rows = 3 * self.src + (self.src_side.astype(np.int64) + 1)
        m = csr_matrix((np.ones(self.num_arcs, dtype=bool), (rows, self.dst)),
                       shape=(3 * self.num_nodes, self.num_nodes))
        m.sum_duplicates()
        return m

    def connected(self, a: IntArray, side_a: IntArray, b: IntArray) -> npt.NDArray[np.bool_]:
        """Vectorised: is there an arc a (leaving from side_a) -> b (any arrival side)?"""
        a = np.asarray(a, dtype=np.int64)
        rows = 3 * a + (np.asarray(side_a, dtype=np.int64) + 1)
        return np.asarray(self._pair_mask[rows, np.asarray(b, dtype=np.int64)]).reshape(-1)

    def adjacency(self):
        """Node-level adjacency (N, N) scipy.sparse CSR matrix (any sides)."""
        from scipy.sparse import csr_matrix

        m = csr_matrix((np.ones(self.num_arcs, dtype=bool), (self.src, self.dst)),
                       shape=(self.num_nodes, self.num_nodes))
        m.sum_duplicates()
        return m


# ------------------------------------------------------------------ build
def build_graph(scene, options: GraphOptions = GraphOptions(), progress=None) -> VisibilityGraph:
    """Build the visibility graph of ``scene`` (a :class:`raypath.simulator.scene.model.Scene`).

    Statistics (``graph.stats``): ``nodes``, ``faces``, ``wedges``, ``node_pairs``
    (ordered node pairs with sides, the brute-force count), ``side_rule_pairs``
    (unordered pairs left after the side rules), ``witnessed_by_sampling``,
    ``exact_tested``, ``visible``, ``uncertain``, ``invisible_rule``,
    ``invisible_proven`` (unordered pairs with sides), ``uncertain_reasons`` (uncertain
    pairs by :data:`raypath.visibility.exact.UNCERTAIN_REASONS`), ``arcs`` and ``arcs_by_type``
    (directed), ``density`` (directed arcs / ordered pairs with sides),
    ``build_seconds``, ``seconds_per_pair``, ``proof_cells``.
    """
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    vs = VisibilityScene(scene, options.exact)
    F, W = vs.num_faces, vs.num_wedges
    report("side rules", 0.0)
    cand = side_rule_pair_arrays(vs)
    n_cand = len(cand[0])
    report("witness sampling", 0.1)
    witnessed, witness = _sample_witnesses(vs, cand, options)
    rest = np.flatnonzero(~witnessed)
    report("single-occluder proofs", 0.3)
    blocked = _single_occluder_proofs(vs, tuple(c[rest] for c in cand))
    n_blocked = int(blocked.sum())
    rest = rest[~blocked]
    report("exact tests", 0.4)
    t_exact = time.perf_counter()
    verdicts = _exact_stage(vs, [tuple(int(c[k]) for c in cand) for k in rest], options, report)
    t_exact = time.perf_counter() - t_exact
    status = np.full(n_cand, -1, dtype=np.int64)   # -1 invisible
    status[witnessed] = 0
    wit = witness.copy()
    counts = {"invisible_rule": 0, "invisible_proven": n_blocked}
    cells = 0
    reasons = {r: 0 for r in UNCERTAIN_REASONS}
    for k, v in zip(rest, verdicts):
        st, w, c, why = v
        cells += c
        if st == Status.VISIBLE.value:
            status[k] = 0
            wit[k] = w
        elif st == Status.UNCERTAIN.value:
            status[k] = 1
            reasons[why] = reasons.get(why, 0) + 1
        else:
            counts[st] += 1
    keep = status >= 0
    a, sa, b, sb = (c[keep] for c in cand)
    st, wt = status[keep], wit[keep]
    # both directions
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    src_side = np.concatenate([sa, sb]).astype(np.int8)
    dst_side = np.concatenate([sb, sa]).astype(np.int8)
    stat = np.concatenate([st, st]).astype(np.uint8)
    wits = np.concatenate([wt, wt[:, ::-1]])
    order = np.lexsort((dst_side, dst, src_side, src))
    src, dst, src_side, dst_side, stat, wits = (x[order] for x in (src, dst, src_side, dst_side,
                                                                     stat, wits))
    n_nodes = F + W
    ordered_pairs = _ordered_pairs_with_sides(F, W)
    elapsed = time.perf_counter() - t0
    types = np.char.add(np.where(src < F, "R", "D"), np.where(dst < F, "R", "D"))
    stats = {
        "nodes": n_nodes, "faces": F, "wedges": W,
        "node_pairs": ordered_pairs,
        "side_rule_pairs": int(n_cand),
        "witnessed_by_sampling": int(witnessed.sum()),
        "single_occluder_proofs": n_blocked,
        "exact_tested": int(len(rest)),
        "visible": int(np.sum(st == 0)),
        "uncertain": int(np.sum(st == 1)),
        "uncertain_reasons": reasons,
        "invisible_rule": int(counts["invisible_rule"]),
        "invisible_proven": int(counts["invisible_proven"]),
        "arcs": int(len(src)),
        "arcs_by_type": {t: int(np.sum(types == t)) for t in ("RR", "RD", "DR", "DD")},
        "density": float(len(src) / ordered_pairs) if ordered_pairs else 0.0,
        "build_seconds": elapsed,
        "exact_seconds": t_exact,
        "seconds_per_pair": elapsed / max(n_cand, 1),
        "proof_cells": int(cells),
        "workers": int(options.workers),
    }
    report("done", 1.0)
    return VisibilityGraph(num_faces=F, num_wedges=W, src=src.astype(np.int64),
                           dst=dst.astype(np.int64), src_side=src_side, dst_side=dst_side,
                           status=stat, witness=wits, stats=stats,
                           content_hash=scene.content_hash, options=options.key())


def _ordered_pairs_with_sides(F: int, W: int) -> int:
    """Ordered pairs of distinct nodes, faces counted once per side."""
    n_sided = 2 * F + W           # (node, side) states
    # all ordered (state, state) pairs between distinct nodes
    return n_sided * n_sided - 4 * F - W


def _node_points(vs: VisibilityScene) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Padded vertex arrays (N, m, 3) of every node and a validity mask."""
    pts = []
    for f in range(vs.num_faces):
        ids = np.unique(vs.scene.triangles[vs.faces.triangles[f]])
        pts.append(vs.scene.vertices[ids])
    for w in range(vs.num_wedges):
        pts.append(np.stack([vs.wedges.start[w], vs.wedges.end[w]]))
    m = max((len(p) for p in pts), default=1)
    out = np.zeros((len(pts), m, 3))
    valid = np.zeros((len(pts), m), dtype=bool)
    for i, p in enumerate(pts):
        out[i, :len(p)] = p
        out[i, len(p):] = p[-1]
        valid[i, :len(p)] = True
    return out, valid


def side_rule_pair_arrays(vs: VisibilityScene):
    """Unordered candidate pairs (a < b) with sides that pass the side rules (vectorised).

    Returns arrays ``(a, side_a, b, side_b)``; sides are +-1 for faces, 0 for wedges.
    """
    F, W = vs.num_faces, vs.num_wedges
    N = F + W
    P, valid = _node_points(vs)
    tol = vs.tol
    # front[s][i, j]: some vertex of node j strictly in front of node i's region s.
    # Faces: regions side +1 / -1; wedges: the free region (one "side", 0).
    fn, fo = vs.faces.normal, vs.faces.offset
    W0 = vs.wedges
    rows = []
    for f in range(F):
        for s in (1, -1):
            rows.append((f, s))
    for w in range(W):
        rows.append((F + w, 0))
    rows_node = np.array([r[0] for r in rows], dtype=np.int64)
    rows_side = np.array([r[1] for r in rows], dtype=np.int64)
    R = len(rows)
    # in_front[r, j]: node j has a vertex strictly inside row r's region
    in_front = np.zeros((R, N), dtype=bool)
    chunk = max(1, 4_000_000 // max(N * P.shape[1], 1))
    face_rows = np.flatnonzero(rows_node < F)
    for s0 in range(0, len(face_rows), chunk):
        r = face_rows[s0:s0 + chunk]
        f = rows_node[r]
        d = (np.einsum("rk,njk->rnj", fn[f] * rows_side[r, None], P)
             - (fo[f] * rows_side[r])[:, None, None])
        in_front[r] = np.any((d > tol) & valid[None], axis=2)
    wedge_rows = np.flatnonzero(rows_node >= F)
    for s0 in range(0, len(wedge_rows), chunk):
        r = wedge_rows[s0:s0 + chunk]
        w = rows_node[r] - F
        rel = P[None] - W0.start[w][:, None, None, :]
        d0 = np.einsum("rk,rnjk->rnj", W0.n0[w], rel)
        dn = np.einsum("rk,rnjk->rnj", W0.nn[w], rel)
        in_front[r] = np.any(((d0 > tol) | (dn > tol)) & valid[None], axis=2)
    # pair of rows (r1, r2) with node(r1) < node(r2): r2's node in front of r1 and vice versa
    row_of_node_side = {}
    for k, (n, s) in enumerate(rows):
        row_of_node_side[(n, s)] = k
    out_a, out_sa, out_b, out_sb = [], [], [], []
    for r1 in range(R):
        n1 = rows_node[r1]
        ok_nodes = in_front[r1]                         # nodes in front of r1
        cand_rows = np.flatnonzero(ok_nodes[rows_node] & (rows_node > n1))
        if not len(cand_rows):
            continue
        back = in_front[cand_rows, n1]                  # r1's node in front of r2
        cand_rows = cand_rows[back]
        out_a.append(np.full(len(cand_rows), n1))
        out_sa.append(np.full(len(cand_rows), rows_side[r1]))
        out_b.append(rows_node[cand_rows])
        out_sb.append(rows_side[cand_rows])
    if not out_a:
        z = np.zeros(0, dtype=np.int64)
        return z, z, z, z
    return (np.concatenate(out_a), np.concatenate(out_sa), np.concatenate(out_b),
            np.concatenate(out_sb))


def _single_occluder_proofs(vs: VisibilityScene, rows) -> npt.NDArray[np.bool_]:
    """Vectorised proof that one convex occluder piece blocks every segment of a pair.

    Candidates are the faces met by the segment joining the two nodes' centres (up
    to three hits). A piece O blocks all segments between nodes A and B when A's
    vertices lie strictly on one side of O's plane and B's strictly on the other,
    and the points where the segments joining every vertex of A to every vertex of
    B cross the plane lie inside O with a margin of ``plane_tolerance * scale``:
    those points span the footprint of conv(A) x conv(B) on the plane (the lines
    of these segments generate the cone of all lines from A to B), and a convex
    footprint inside a convex O means every segment crosses O's interior. This is
    the line-space rejection test of :mod:`raypath.visibility.exact` for one occluder at
    the root cell, evaluated for many pairs at once.
    """
    a, sa, b, sb = rows
    n = len(a)
    out = np.zeros(n, dtype=bool)
    if n == 0 or len(vs.piece_points) == 0:
        return out
    P, valid = _node_points(vs)
    centre = np.where(valid[..., None], P, 0.0).sum(axis=1) / valid.sum(axis=1)[:, None]
    o, e = centre[a], centre[b]
    d = e - o
    length = np.linalg.norm(d, axis=1)
    live = length > 2e-7 * vs.scale
    own = np.full((vs.num_nodes, 2), -2, dtype=np.int64)   # faces never occluding a node
    for x in range(vs.num_nodes):
        f = sorted(vs.node_faces(x))
        own[x, :len(f)] = f
    hit_faces = np.full((n, 3), -1, dtype=np.int64)
    idx = np.flatnonzero(live)
    t_lo = np.full(len(idx), 1e-7 * vs.scale)
    for k in range(6):   # up to three faces that are not A's or B's own
        if not len(idx):
            break
        h = vs.caster.intersect(o[idx], d[idx], t_lo, length[idx] - 1e-7 * vs.scale)
        idx, t_lo, face = idx[h.hit], h.distance[h.hit], h.face[h.hit]
        foreign = ~((own[a[idx]] == face[:, None]).any(1) | (own[b[idx]] == face[:, None]).any(1))
        slots = hit_faces[idx]
        empty = slots < 0
        new = foreign & ~(slots == face[:, None]).any(1) & empty.any(1)
        hit_faces[idx[new], np.argmax(empty[new], axis=1)] = face[new]
        full = (hit_faces[idx] >= 0).all(axis=1)
        idx, t_lo = idx[~full], t_lo[~full] + 4e-6 * vs.scale
    pieces, polys = _padded_pieces(vs)
    rows_i, cols = np.nonzero(hit_faces >= 0)
    if not len(rows_i):
        return out
    hf = hit_faces[rows_i, cols]
    counts = np.array([len(p) for p in vs.face_pieces], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    flat = np.concatenate([np.asarray(p, dtype=np.int64) for p in vs.face_pieces])
    reps = counts[hf]
    pair_rows = np.repeat(rows_i, reps)
    offs = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
    piece_ids = flat[np.repeat(starts[hf], reps) + offs]
    tol = vs.tol
    chunk = max(1, 2_000_000 // max(P.shape[1] ** 2 * polys.shape[1], 1))
    for s0 in range(0, len(pair_rows), chunk):
        r = pair_rows[s0:s0 + chunk]
        pc = piece_ids[s0:s0 + chunk]
        nrm = vs.faces.normal[vs.piece_face[pc]]
        off = np.einsum("ij,ij->i", nrm, polys[pc, 0])
        A, B = P[a[r]], P[b[r]]
        va, vb = valid[a[r]], valid[b[r]]
        da = np.einsum("rmj,rj->rm", A, nrm) - off[:, None]
        db = np.einsum("rmj,rj->rm", B, nrm) - off[:, None]
        pos_a = np.all((da > tol) | ~va, axis=1)
        neg_a = np.all((da < -tol) | ~va, axis=1)
        pos_b = np.all((db > tol) | ~vb, axis=1)
        neg_b = np.all((db < -tol) | ~vb, axis=1)
        separated = (pos_a & neg_b) | (neg_a & pos_b)
        if not separated.any():
            continue
        keep = np.flatnonzero(separated)
        r, pc, nrm, A, B, va, vb, da, db = (x[keep] for x in (r, pc, nrm, A, B, va, vb, da, db))
        separated = separated[keep]
        den = da[:, :, None] - db[:, None, :]
        pair_valid = va[:, :, None] & vb[:, None, :]
        t = da[:, :, None] / np.where(pair_valid & (den != 0), den, 1.0)
        x = A[:, :, None, :] + t[..., None] * (B[:, None, :, :] - A[:, :, None, :])  # (r, ma, mb, 3)
        v0 = polys[pc]                                  # (r, K+1, 3) cyclic padding
        edge = v0[:, 1:] - v0[:, :-1]
        inward = np.cross(nrm[:, None, :], edge)         # (r, K, 3)
        inward /= np.maximum(np.linalg.norm(inward, axis=2, keepdims=True), 1e-300)
        rel = x[:, :, :, None, :] - v0[:, None, None, :-1, :]
        margin = np.einsum("rabkj,rkj->rabk", rel, inward)
        inside = np.all(margin > tol, axis=3)
        inside |= ~pair_valid
        ok = separated & np.all(inside, axis=(1, 2))
        out[r[ok]] = True
    return out


def _padded_pieces(vs: VisibilityScene):
    """Convex pieces padded cyclically to a common length (K+1 vertices, K edges)."""
    K = max(len(p) for p in vs.piece_points)
    polys = np.stack([p[np.arange(K + 1) % len(p)] for p in vs.piece_points])
    return K, polys


def node_samples(vs: VisibilityScene, n: int, seed: int = 0) -> FloatArray:
    """Sample points (N, n, 3) [m] inside every node: faces area-weighted over their
    triangles (kept off the triangle edges), wedges along the edge (off its ends).
    Kept on ``vs`` (read-only), which every transmitter of a scene shares."""
    cache = vs.__dict__.setdefault("_node_samples", {})
    if (n, seed) not in cache:
        cache[(n, seed)] = _node_samples(vs, n, seed)
        cache[(n, seed)].flags.writeable = False
    return cache[(n, seed)]


def _node_samples(vs: VisibilityScene, n: int, seed: int) -> FloatArray:
    rng = np.random.default_rng(seed)
    F, W = vs.num_faces, vs.num_wedges
    out = np.zeros((F + W, n, 3))
    corners = vs.scene.corners
    for f in range(F):
        tris = vs.faces.triangles[f]
        c = corners[tris]
        area = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
        k = rng.choice(len(tris), size=n, p=area / area.sum())
        w = rng.dirichlet(np.ones(3), size=n)
        w = 0.02 / 3 + 0.98 * w      # stay off the edges
        out[f] = np.einsum("nk,nkj->nj", w, c[k])
        out[f, 0] = vs.faces.centroid[f] if _inside_face(vs, f, vs.faces.centroid[f]) else out[f, 0]
    t = (np.arange(n) + 0.5) / n
    t = 0.0213 + 0.9574 * rng.permutation(t)
    for w in range(W):
        out[F + w] = vs.wedges.start[w] + t[:, None] * (vs.wedges.end[w] - vs.wedges.start[w])
    return out


def _inside_face(vs: VisibilityScene, f: int, x: FloatArray) -> bool:
    c = vs.scene.corners[vs.faces.triangles[f]]
    n = vs.faces.normal[f]
    e = np.roll(c, -1, axis=1) - c
    s = np.einsum("tkj,j->tk", np.cross(e, x - c), n)
    return bool(np.any(np.all(s > 0, axis=1)))


def _sample_witnesses(vs: VisibilityScene, cand, options: GraphOptions):
    """Vectorised witness search: which candidate pairs have a free sampled segment."""
    a, sa, b, sb = cand
    n = len(a)
    witnessed = np.zeros(n, dtype=bool)
    witness = np.zeros((n, 2, 3))
    if n == 0:
        return witnessed, witness
    S = node_samples(vs, options.samples_per_node)
    rng = np.random.default_rng(12345)
    F = vs.num_faces
    k = options.samples_per_node
    pending = np.arange(n)
    block = max(1, 2_000_000 // k)
    for rnd in range(options.sample_rounds):
        perm = rng.permutation(k) if rnd else np.arange(k)
        for s0 in range(0, len(pending), block):
            idx = pending[s0:s0 + block]
            idx = idx[~witnessed[idx]]
            if not len(idx):
                continue
            p = S[a[idx]]                            # (m, k, 3)
            q = S[b[idx]][:, perm]
            ok = _admissible(vs, a[idx], sa[idx], b[idx], sb[idx], p, q)
            rows, cols = np.nonzero(ok)
            if not len(rows):
                continue
            starts, ends = p[rows, cols], q[rows, cols]
            fa = np.where(a[idx] < F, a[idx], -1)[rows]
            fb = np.where(b[idx] < F, b[idx], -1)[rows]
            free = ~vs.caster.occluded(starts, ends, fa, fb)
            both = np.flatnonzero(free)     # a witness must be free in both directions
            free[both] = ~vs.caster.occluded(ends[both], starts[both], fb[both], fa[both])
            hit_rows = rows[free]
            if not len(hit_rows):
                continue
            first = np.unique(hit_rows, return_index=True)[1]
            sel = np.flatnonzero(free)[first]
            pairs = idx[rows[sel]]
            witnessed[pairs] = True
            witness[pairs, 0] = starts[sel]
            witness[pairs, 1] = ends[sel]
    return witnessed, witness


def _admissible(vs, a, sa, b, sb, p, q):
    """Sample segments p -> q (m, k, 3) that leave a on side sa and reach b on side sb."""
    F = vs.num_faces
    tol = vs.tol
    ok = np.ones(p.shape[:2], dtype=bool)
    for node, side, other in ((a, sa, q), (b, sb, p)):
        face = node < F
        fi = np.where(face, node, 0)
        d = (np.einsum("mkj,mj->mk", other, vs.faces.normal[fi]) - vs.faces.offset[fi][:, None])
        d *= np.where(face, side, 1)[:, None]
        wi = np.where(face, 0, node - F)
        if vs.num_wedges:
            rel = other - vs.wedges.start[wi][:, None]
            d0 = np.einsum("mkj,mj->mk", rel, vs.wedges.n0[wi])
            dn = np.einsum("mkj,mj->mk", rel, vs.wedges.nn[wi])
            wedge_ok = (d0 > tol) | (dn > tol)
        else:
            wedge_ok = np.zeros_like(ok)
        ok &= np.where(face[:, None], d > tol, wedge_ok)
    return ok


def _exact_stage(vs: VisibilityScene, pairs: list[tuple[int, int, int, int]],
                 options: GraphOptions, report) -> list[tuple[str, FloatArray | None, int]]:
    """Exact tests of pairs without a sampled witness (optionally in worker processes)."""
    if not pairs:
        return []
    workers = max(1, int(options.workers))
    if workers > 1 and len(pairs) >= 64 and hasattr(os, "fork"):
        import multiprocessing as mp

        global _WORKER_SCENE
        _WORKER_SCENE = vs
        ctx = mp.get_context("fork")
        chunks = [pairs[i::workers * 4] for i in range(workers * 4)]
        with ctx.Pool(workers) as pool:
            parts = pool.map(_exact_chunk, chunks)
        _WORKER_SCENE = None
        out: list = [None] * len(pairs)
        for i, part in enumerate(parts):
            for j, v in enumerate(part):
                out[i + j * workers * 4] = v
        return out
    out = []
    for i, (a, sa, b, sb) in enumerate(pairs):
        v = pair_visibility(vs, a, sa, b, sb, samples=0)   # sampled already
        out.append((v.status.value, v.witness, v.cells, v.reason))
        if i % 256 == 0:
            report("exact tests", 0.4 + 0.6 * i / len(pairs))
    return out


_WORKER_SCENE: VisibilityScene | None = None


def _exact_chunk(pairs):
    vs = _WORKER_SCENE
    out = []
    for a, sa, b, sb in pairs:
        v = pair_visibility(vs, a, sa, b, sb, samples=0)
        out.append((v.status.value, v.witness, v.cells, v.reason))
    return out


# -------------------------------------------------------------- from a point
@dataclass(frozen=True)
class PointVisibility:
    """Nodes seen from a point, with the side of faces that faces the point.

    Attributes
    ----------
    nodes : (k,) int64
    sides : (k,) int8
        The side of each seen face the point is on (0 for wedges).
    status : (k,) uint8
        0 visible with witness, 1 uncertain (kept).
    witness : (k, 2, 3) float64
        Segment from the point to the node (zeros where uncertain).
    """

    nodes: IntArray
    sides: npt.NDArray[np.int8]
    status: npt.NDArray[np.uint8]
    witness: FloatArray

    def faces(self, num_faces: int) -> IntArray:
        return self.nodes[self.nodes < num_faces]


def visible_from_point(vs: VisibilityScene, point: npt.ArrayLike, samples: int = 12,
                       wedges: bool = True, only: npt.ArrayLike | None = None
                       ) -> PointVisibility:
    """The faces and wedges that ``point`` (3,) [m] sees (exact, see :mod:`raypath.visibility.exact`).

    Vectorised sampling first (rays to stored node samples), then the exact
    point-to-node test for the nodes without a sampled witness. ``wedges=False``
    decides the faces only (for paths without diffraction; the wedges' point-edge
    proofs are most of the cost in large scenes); ``only`` (node ids) decides those
    nodes and no other.
    """
    p = np.asarray(point, dtype=np.float64).reshape(3)
    F, W = vs.num_faces, vs.num_wedges
    N = F + W
    if N == 0:
        z = np.zeros(0, np.int64)
        return PointVisibility(z, z.astype(np.int8), z.astype(np.uint8), np.zeros((0, 2, 3)))
    d = vs.faces.normal @ p - vs.faces.offset
    side = np.zeros(N, dtype=np.int64)
    side[:F] = np.sign(d)
    candidate = np.ones(N, dtype=bool)
    candidate[:F] = np.abs(d) > vs.tol
    if W:
        rel = p - vs.wedges.start
        in_free = (np.einsum("ij,ij->i", rel, vs.wedges.n0) > vs.tol) | (
            np.einsum("ij,ij->i", rel, vs.wedges.nn) > vs.tol)
        candidate[F:] = in_free & wedges
    if only is not None:
        chosen = np.zeros(N, dtype=bool)
        chosen[np.asarray(only, dtype=np.int64)] = True
        candidate &= chosen
    nodes = np.flatnonzero(candidate)
    S = node_samples(vs, samples)[nodes]                      # (m, k, 3)
    starts = np.broadcast_to(p, S.shape).reshape(-1, 3)
    ends = S.reshape(-1, 3)
    fb = np.repeat(np.where(nodes < F, nodes, -1), samples)
    free = ~vs.caster.occluded(starts, ends, np.full(len(ends), -1), fb)
    free = free.reshape(len(nodes), samples)
    seen = free.any(axis=1)
    status = np.zeros(len(nodes), dtype=np.int64)
    witness = np.zeros((len(nodes), 2, 3))
    first = np.argmax(free, axis=1)
    witness[seen, 0] = p
    witness[seen, 1] = S[np.flatnonzero(seen), first[seen]]
    for i in np.flatnonzero(~seen):
        node = int(nodes[i])
        v = point_visibility(vs, p, node, int(side[node]) if node < F else None)
        if v.status == Status.VISIBLE:
            status[i] = 0
            witness[i] = v.witness
            seen[i] = True
        elif v.status == Status.UNCERTAIN:
            status[i] = 1
            seen[i] = True
    keep = np.flatnonzero(seen)
    return PointVisibility(nodes=nodes[keep].astype(np.int64),
                           sides=side[nodes[keep]].astype(np.int8),
                           status=status[keep].astype(np.uint8), witness=witness[keep])
