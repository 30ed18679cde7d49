"""Monte-Carlo impulse responses h(t) of indoor optical-wireless channels.

The light transport equation with a time term is solved by two unbiased estimators
that share one tally (:func:`trace_emitter`, :func:`trace_receiver`):

- **from the emitters** (light tracing): directions are drawn from each source's
  pattern (each path carries the source power P); at every surface hit the
  next-event contribution to every receiver is added (deterministic connection
  through the receiver's area and FOV, with an occlusion test); the path then
  continues by importance-sampling the reflectance, ended by Russian roulette
  or the bounce budget K;
- **from the receivers** (path tracing): directions are drawn cosine-weighted
  within each receiver's FOV (weight ``pi sin^2(FOV) A T_s g``); at every hit the
  point sources are connected by next-event estimation with their pattern and an
  occlusion test.

Order k is the number of reflections; order 0, the LOS term, is computed exactly
(Barry eq. 4 for point receivers; a converged quadrature over a surface detector).
Contributions go into per-order histograms on a fixed time grid (delay = path
length / c); power per order, delay moments and, per bin and per order, the
Monte-Carlo standard error (from the per-path sums of squares) are reported.
:func:`first_bounce_quadrature` is the deterministic reference for order 1
(tessellated surfaces, convergent under refinement), used by the tests.

Units: metres, seconds, watts. ``h`` is in 1/s per watt of source power (so
``sum(h) * dt`` is the DC gain); powers are in watts for the sources' powers.

Notes
-----
A point receiver follows Barry's small-receiver model (``A << d^2``): it collects
``A_eff(psi) / d^2`` of the radiant intensity towards it. A surface receiver (a scene
object named by ``Receiver.surface``) is an extended detector on the front (normal)
side of its triangles; it absorbs everything it receives (its reflectance is set to
0 in the transport). The emitter side scores it by the rays that land on it (a
next-event connection to a large detector has an unbounded 1/d^2 weight near its
edges); the receiver side starts its paths at points drawn uniformly on it.

References
----------
Barry et al., IEEE JSAC 11(3), 1993 (eqs. 2-8). E. Veach, "Robust Monte Carlo
methods for light transport simulation", PhD thesis, Stanford 1997 (ch. 4, 10).
F. J. Lopez-Hernandez, R. Perez-Jimenez, A. Santamaria, "Ray-tracing algorithms for
fast calculation of the channel impulse response on diffuse IR wireless indoor
channels", Opt. Eng. 39(10), 2000.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from raypath.physics.optics import (SPEED_OF_LIGHT, brdf, sample_brdf,
                                    sample_cosine_power, to_world)
from raypath.simulator import budget
from raypath.simulator.optical.quadrature import los_response
from raypath.simulator.optical.response import ImpulseResponse
from raypath.simulator.optical.setup import (RAY_EPSILON, Method, OpticalError, OpticalProgress,
                                             OpticalScene, TimeGrid)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class _Tally:
    """Accumulates per-path contributions: sums, sums of squares, moments."""

    def __init__(self, n_src: int, n_rx: int, bounces: int, grid: TimeGrid) -> None:
        self.shape = (n_src * n_rx, bounces + 1)
        self.nb = grid.n_bins
        self.dt = grid.bin_width_s
        self.s = np.zeros(self.shape + (self.nb,))
        self.q = np.zeros(self.shape + (self.nb,))
        self.q_total = np.zeros((self.shape[0], self.nb))
        self.p = np.zeros(self.shape)
        self.pq = np.zeros(self.shape)
        self.pq_total = np.zeros(self.shape[0])
        self.m = np.zeros(self.shape + (2,))
        self.outside = np.zeros(self.shape)

    def add(self, pair: IntArray, path: IntArray, order: int, delay: FloatArray,
            value: FloatArray) -> None:
        """Contributions of one order: at most one per (pair, path) (one vertex each)."""
        if not len(value):
            return
        b = np.floor(delay / self.dt).astype(np.int64)
        inside = b < self.nb
        np.add.at(self.outside[:, order], pair[~inside], value[~inside])
        np.add.at(self.p[:, order], pair, value)
        np.add.at(self.pq[:, order], pair, value * value)
        np.add.at(self.m[:, order, 0], pair, value * delay)
        np.add.at(self.m[:, order, 1], pair, value * delay * delay)
        pi, bi, vi = pair[inside], b[inside], value[inside]
        np.add.at(self.s[:, order], (pi, bi), vi)
        np.add.at(self.q[:, order], (pi, bi), vi * vi)
        self._batch.append((pair, path, b, value))

    def start_batch(self) -> None:
        self._batch: list = []

    def end_batch(self) -> None:
        """Per-path totals over orders (for the errors of the total h and power)."""
        if not self._batch:
            return
        pair, path, b, value = (np.concatenate(x) for x in zip(*self._batch))
        self._batch = []
        n_path = int(path.max()) + 1
        key = pair * n_path + path
        uniq, inv = np.unique(key, return_inverse=True)
        tot = np.bincount(inv, weights=value)
        np.add.at(self.pq_total, uniq // n_path, tot * tot)
        inside = b < self.nb
        key2 = (pair[inside] * n_path + path[inside]) * self.nb + b[inside]
        uniq2, inv2 = np.unique(key2, return_inverse=True)
        tot2 = np.bincount(inv2, weights=value[inside])
        np.add.at(self.q_total, (uniq2 // (n_path * self.nb), uniq2 % self.nb), tot2 * tot2)

    def relative_error(self, n: int) -> float:
        """Largest relative standard error of a pair's total power after n paths."""
        if n < 2:
            return float("inf")
        mean = self.p.sum(axis=1) / n
        var = np.maximum(self.pq_total / n - mean ** 2, 0.0) / (n - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(mean > 0, np.sqrt(var) / mean, 0.0)
        return float(rel.max())


def _stderr(sum_: FloatArray, sumsq: FloatArray, n: int) -> FloatArray:
    """Standard error of the mean of n paths from the sums of values and squares."""
    if n < 2:
        return np.zeros_like(sum_)
    mean = sum_ / n
    return np.sqrt(np.maximum(sumsq / n - mean * mean, 0.0) / (n - 1))


# --------------------------------------------------------------------------- estimators
def _receiver_points(opt: OpticalScene, j: int, n: int, rng: np.random.Generator):
    """Points, normals, area [m^2] and faces to connect to (or start from) on receiver j."""
    tris = opt.receiver_triangles[j]
    rx = opt.receivers[j]
    if not len(tris):
        return (np.broadcast_to(rx.position, (n, 3)), np.broadcast_to(rx.normal, (n, 3)),
                rx.area_m2, np.full(n, opt.receiver_face[j]))
    area = opt.triangle_areas[tris]
    pick = tris[np.minimum(np.searchsorted(np.cumsum(area) / area.sum(), rng.random(n)),
                           len(tris) - 1)]
    c = opt.scene.corners[pick]
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    p = c[:, 0] + u[:, None] * (c[:, 1] - c[:, 0]) + v[:, None] * (c[:, 2] - c[:, 0])
    return p, opt.normal[pick], float(area.sum()), opt.scene.faces.triangle_face[pick]


def _batches(paths: int, batch: int) -> list[int]:
    sizes = [batch] * (paths // batch)
    if paths % batch:
        sizes.append(paths % batch)
    return sizes


@dataclass
class _Counter:
    segments: int = 0
    shadow: int = 0


def _continue(opt: OpticalScene, tri: IntArray, nrm: FloatArray, w_in: FloatArray,
              weight: FloatArray, rng: np.random.Generator, roulette: bool):
    """Sample the next direction; Russian roulette on the sampling weight (q = min(1, w))."""
    w_out, bw = sample_brdf(nrm, w_in, opt.diffuse[tri], opt.specular[tri], opt.exponent[tri],
                            rng.random((len(tri), 3)))
    if roulette:
        q = np.minimum(1.0, bw)
        survive = rng.random(len(tri)) < q
        new_w = np.where(survive, weight * bw / np.where(q > 0, q, 1.0), 0.0)
    else:
        survive = bw > 0.0
        new_w = weight * bw
    return w_out, new_w, survive


def _trace(opt: OpticalScene, method: Method, paths: int, bounces: int, grid: TimeGrid,
           seed: int | None, roulette: bool, batch: int,
           progress: OpticalProgress | None) -> ImpulseResponse:
    if bounces < 0 or bounces > 10_000:
        raise OpticalError(f"bounces must be in [0, 10000], got {bounces}")
    if paths < 1 or paths > 10**11:
        raise OpticalError(f"paths must be in [1, 1e11], got {paths}")
    t0 = time.perf_counter()
    rc = opt.scene.raycaster
    eps = RAY_EPSILON * opt.scene.scale
    ns, nr = len(opt.sources), len(opt.receivers)
    tally = _Tally(ns, nr, bounces, grid)
    count = _Counter()
    starts = opt.sources if method == "emitter" else opt.receivers
    seeds = np.random.SeedSequence(seed).spawn(len(starts))
    sizes = _batches(paths, batch)
    done, total = 0, len(starts) * paths
    for e, seq in enumerate(seeds):
        for size, child in zip(sizes, seq.spawn(len(sizes))):
            rng = np.random.Generator(np.random.PCG64(child))
            tally.start_batch()
            if method == "emitter":
                _emitter_batch(opt, e, size, bounces, rng, roulette, tally, rc, eps, count)
            else:
                _receiver_batch(opt, e, size, bounces, rng, roulette, tally, rc, eps, count)
            tally.end_batch()
            done += size
            if progress is not None:
                progress(done / total, tally.relative_error(done // len(starts) or 1))
    los_p, los_h, los_m = los_response(opt, grid)
    n = paths
    s = tally.s.reshape(ns, nr, bounces + 1, -1) / n
    q = tally.q.reshape(ns, nr, bounces + 1, -1)
    power = tally.p.reshape(ns, nr, bounces + 1) / n
    pstd = _stderr(tally.p, tally.pq, n).reshape(ns, nr, bounces + 1)
    tot_std = _stderr(tally.p.sum(axis=1), tally.pq_total, n).reshape(ns, nr)
    hstd = _stderr(tally.s.reshape(ns, nr, bounces + 1, -1), q, n)
    htot_std = _stderr(tally.s.sum(axis=1).reshape(ns, nr, -1),
                       tally.q_total.reshape(ns, nr, -1), n)
    mom = tally.m.reshape(ns, nr, bounces + 1, 2) / n
    outside = tally.outside.reshape(ns, nr, bounces + 1) / n
    s[:, :, 0] = los_h
    power[:, :, 0] = los_p
    mom[:, :, 0] = los_m
    src_p = np.array([x.power_w for x in opt.sources])
    norm = (grid.bin_width_s * src_p)[:, None, None, None]
    warnings = list(opt.warnings)
    if outside.sum() > 0:
        warnings.append(f"{outside.sum():.3g} W arrived after t_max = {grid.t_max_s:.3g} s "
                        f"(counted in the powers, not in h)")
    return ImpulseResponse(
        method=method, transmitter_names=tuple(x.name for x in opt.sources),
        receiver_names=tuple(x.name for x in opt.receivers),
        transmitters=np.array([x.position for x in opt.sources], np.float64).reshape(-1, 3),
        receivers=np.array([x.position for x in opt.receivers], np.float64).reshape(-1, 3),
        source_power_w=src_p, grid=grid,
        h=s / norm, h_stderr=hstd / norm, h_total_stderr=htot_std / norm[..., 0],
        power_w=power, power_stderr_w=pstd, total_stderr_w=tot_std, delay_moments=mom,
        power_outside_grid_w=outside, paths=paths, segments=count.segments,
        shadow_segments=count.shadow,
        seconds=time.perf_counter() - t0, warnings=tuple(warnings))


def _connect(rc, x, target, face, target_face, live, val, count, tally, pair, pid, order,
             path_length) -> None:
    """Next-event connection: tally ``val`` of the rows ``live`` whose segment from ``x`` to
    ``target`` is free (ignoring the faces both ends lie on), at delay path_length / c."""
    good = val > 0
    live, val = live[good], val[good]
    blocked = rc.occluded(x[live], np.broadcast_to(target, (len(live), 3)),
                          start_faces=face[live], end_faces=np.full(len(live), target_face))
    count.segments += len(live)
    count.shadow += len(live)
    live, val = live[~blocked], val[~blocked]
    tally.add(np.full(len(live), pair), pid[live], order, path_length[live] / SPEED_OF_LIGHT, val)


def _emitter_batch(opt, i, n, bounces, rng, roulette, tally, rc, eps, count) -> None:
    src = opt.sources[i]
    nr = len(opt.receivers)
    point_rx = [j for j in range(nr) if not len(opt.receiver_triangles[j])]
    d = src.sample_directions(rng.random(n), rng.random(n))
    o = np.broadcast_to(src.position, (n, 3)).copy()
    w = np.full(n, src.power_w)
    length = np.zeros(n)
    pid = np.arange(n)
    # with a surface receiver, one more segment scores the light of order K landing on it
    last = bounces + 1 if any(len(t) for t in opt.receiver_triangles) else bounces
    for k in range(1, last + 1):
        hits = rc.intersect(o, d, t_min=eps)
        count.segments += len(o)
        keep = hits.hit
        tri, face = hits.triangle[keep], hits.face[keep]
        x = o[keep] + d[keep] * hits.distance[keep, None]
        d, w, pid = d[keep], w[keep], pid[keep]
        length = length[keep] + hits.distance[keep]
        if not len(x):
            return
        if k > 1:  # light of order k - 1 landing on a surface receiver (order 0 is exact)
            _surface_hits(opt, i, k - 1, tri, d, w, pid, length, tally)
        if k > bounces:
            return
        nrm = opt.shading_normals(tri, d)
        w_in = -d
        for j in point_rx:
            rx = opt.receivers[j]
            rface = opt.receiver_face[j]
            v = rx.position - x
            dist = np.linalg.norm(v, axis=1)
            ok = dist > 0
            u = v / np.where(ok, dist, 1.0)[:, None]
            cos_o = np.einsum("ij,ij->i", nrm, u)
            resp = rx.response(-(u @ rx.normal))
            # a hit on the face the receiver lies on connects tangentially: no light
            live = np.flatnonzero(ok & (cos_o > 0) & (resp > 0) & (face != rface))
            if not len(live):
                continue
            f = brdf(nrm[live], w_in[live], u[live], opt.diffuse[tri[live]],
                     opt.specular[tri[live]], opt.exponent[tri[live]])
            val = w[live] * f * cos_o[live] * resp[live] * rx.area_m2 / dist[live] ** 2
            _connect(rc, x, rx.position, face, rface, live, val, count, tally, i * nr + j,
                     pid, k, length + dist)
        if k == last:
            return
        d, w, alive = _continue(opt, tri, nrm, w_in, w, rng, roulette)
        o, d, w, pid, length = x[alive], d[alive], w[alive], pid[alive], length[alive]
        if not len(o):
            return


def _surface_hits(opt, i, order, tri, d, w, pid, length, tally) -> None:
    """Power w of rays landing on the front of a surface receiver, within its FOV.

    A surface receiver is scored by the hits themselves rather than by next-event
    connections: a connection to a large detector from a point near its edge has an
    unbounded 1/d^2 weight (infinite variance), while a hit carries at most the
    path weight. The cosine of incidence is already in the flux a ray carries.
    """
    j_of = opt.triangle_receiver[tri]
    on = np.flatnonzero(j_of >= 0)
    if not len(on):
        return
    nr = len(opt.receivers)
    for j in np.unique(j_of[on]):
        sel = on[j_of[on] == j]
        rx = opt.receivers[j]
        cos_psi = -np.einsum("ij,ij->i", d[sel], opt.normal[tri[sel]])
        gain = np.where((cos_psi > 0) & (cos_psi >= rx.cos_fov), rx.gain, 0.0)
        val = w[sel] * gain
        good = val > 0
        tally.add(np.full(int(good.sum()), i * nr + int(j)), pid[sel][good], order,
                  length[sel][good] / SPEED_OF_LIGHT, val[good])


def _receiver_batch(opt, j, n, bounces, rng, roulette, tally, rc, eps, count) -> None:
    rx = opt.receivers[j]
    nr = len(opt.receivers)
    o, rn, area, _ = _receiver_points(opt, j, n, rng)
    o = np.array(o)
    local = sample_cosine_power(rng.random(n), rng.random(n), 1.0, rx.cos_fov)
    d = to_world(local, np.ascontiguousarray(rn))
    w = np.full(n, area * rx.gain * rx.collection_solid_angle())
    length = np.zeros(n)
    pid = np.arange(n)
    for k in range(1, bounces + 1):
        hits = rc.intersect(o, d, t_min=eps)
        count.segments += len(o)
        keep = hits.hit
        tri, face = hits.triangle[keep], hits.face[keep]
        x = o[keep] + d[keep] * hits.distance[keep, None]
        d, w, pid = d[keep], w[keep], pid[keep]
        length = length[keep] + hits.distance[keep]
        if not len(x):
            return
        nrm = opt.shading_normals(tri, d)
        w_out = -d  # towards the receiver side of the path
        for i, src in enumerate(opt.sources):
            v = src.position - x
            dist = np.linalg.norm(v, axis=1)
            ok = dist > 0
            u = v / np.where(ok, dist, 1.0)[:, None]
            cos_i = np.einsum("ij,ij->i", nrm, u)
            inten = src.intensity(-(u @ src.direction))
            live = np.flatnonzero(ok & (cos_i > 0) & (inten > 0) & (face != opt.source_face[i]))
            if not len(live):
                continue
            f = brdf(nrm[live], u[live], w_out[live], opt.diffuse[tri[live]],
                     opt.specular[tri[live]], opt.exponent[tri[live]])
            val = w[live] * f * cos_i[live] * inten[live] / dist[live] ** 2
            _connect(rc, x, src.position, face, opt.source_face[i], live, val, count, tally,
                     i * nr + j, pid, k, length + dist)
        if k == bounces:
            return
        d, w, alive = _continue(opt, tri, nrm, w_out, w, rng, roulette)
        o, d, w, pid, length = x[alive], d[alive], w[alive], pid[alive], length[alive]
        if not len(o):
            return


def trace_emitter(opt: OpticalScene, paths: int, bounces: int, grid: TimeGrid, *,
                  seed: int | None = None, russian_roulette: bool = True, batch: int = 1 << 16,
                  progress: OpticalProgress | None = None) -> ImpulseResponse:
    """Emitter-side estimator: ``paths`` paths from every source, NEE to every receiver.

    Parameters
    ----------
    opt : OpticalScene
        From :func:`prepare`.
    paths : int
        Paths per source.
    bounces : int
        Bounce budget K: orders 0..K are estimated (paths stop after K reflections).
    grid : TimeGrid
    seed : int, optional
        Root of a ``numpy.random.SeedSequence``; each source, then each batch of
        ``batch`` paths, gets a spawned child, so results do not depend on how
        batches are scheduled.
    russian_roulette : bool
        End paths with probability ``1 - min(1, w)`` (w: the reflectance sampling
        weight, rho for Lambertian surfaces); otherwise multiply the path weight.
    """
    return _trace(opt, "emitter", paths, bounces, grid, seed, russian_roulette, batch, progress)


def trace_receiver(opt: OpticalScene, paths: int, bounces: int, grid: TimeGrid, *,
                   seed: int | None = None, russian_roulette: bool = True, batch: int = 1 << 16,
                   progress: OpticalProgress | None = None) -> ImpulseResponse:
    """Receiver-side estimator: ``paths`` paths from every receiver, NEE to every source.

    Parameters as :func:`trace_emitter` (``paths`` per receiver).
    """
    return _trace(opt, "receiver", paths, bounces, grid, seed, russian_roulette, batch, progress)


def impulse_response(opt: OpticalScene, method: Method, paths: int, bounces: int,
                     grid: TimeGrid, budget_s: float | None = None, **kw) -> ImpulseResponse:
    """Dispatch to :func:`trace_emitter` or :func:`trace_receiver` by ``method``, after
    checking the estimated time against ``budget_s`` (:mod:`raypath.simulator.budget`)."""
    starts, targets = ((len(opt.sources), len(opt.receivers)) if method == "emitter"
                       else (len(opt.receivers), len(opt.sources)))
    budget.check(budget.optical_segments(paths, bounces, starts, targets), budget_s)
    if method == "emitter":
        return trace_emitter(opt, paths, bounces, grid, **kw)
    if method == "receiver":
        return trace_receiver(opt, paths, bounces, grid, **kw)
    raise OpticalError(f"unknown method {method!r}; use 'emitter' or 'receiver'")


