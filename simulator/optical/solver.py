"""Impulse responses h(t) of indoor optical-wireless channels, by Monte Carlo and quadrature.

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

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Literal, Sequence

import numpy as np
import numpy.typing as npt

from raypath.physics.optics import (SPEED_OF_LIGHT, LambertianSource, OpticsParameterError,
                                    Receiver, SurfaceOptics, brdf, lambertian, sample_brdf,
                                    sample_cosine_power, surface_optics, to_world)
from raypath.simulator.errors import RaypathError
from raypath.simulator.scene.model import Scene

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Method = Literal["emitter", "receiver"]
OpticalProgress = Callable[[float, float], None]
"""Progress callback ``(fraction done, current relative standard error of the total power)``."""

RAY_EPSILON = 1e-6
"""Rays leaving a surface start this fraction of the scene size away (no self-hits)."""
SUPPORT_TOLERANCE = 1e-7
"""A source or receiver within this fraction of the scene size of a face lies on it."""
MAX_TALLY_CELLS = 50_000_000
"""Largest histogram (pairs x orders x bins) accepted; wider bins or --t-max otherwise."""
LOS_SUBDIVISION = 48
"""Tessellation level of a surface receiver for its LOS quadrature (48^2 pieces a triangle)."""


class OpticalError(RaypathError, ValueError):
    """Bad optical input: sources, receivers, reflectances, time grid."""


# --------------------------------------------------------------------------- set-up
@dataclass(frozen=True)
class TimeGrid:
    """Fixed histogram grid: bins ``[i dt, (i + 1) dt)`` for ``i < n_bins``.

    Attributes
    ----------
    bin_width_s : float
        Bin width dt [s].
    n_bins : int
    """

    bin_width_s: float
    n_bins: int

    @property
    def t_max_s(self) -> float:
        return self.bin_width_s * self.n_bins

    @property
    def centres_s(self) -> FloatArray:
        """Bin centres [s], shape (n_bins,)."""
        return (np.arange(self.n_bins) + 0.5) * self.bin_width_s

    @property
    def edges_s(self) -> FloatArray:
        return np.arange(self.n_bins + 1) * self.bin_width_s


def make_grid(scene: Scene, sources: Sequence[LambertianSource], receivers: Sequence[Receiver],
              bin_width_s: float, bounces: int, t_max_s: float | None = None,
              n_pairs: int = 1) -> TimeGrid:
    """The grid for ``bounces`` reflections; by default long enough for every path.

    A path with K reflections inside the bounding box of the scene and the devices
    has K + 1 segments no longer than its diagonal, so ``t_max = (K + 1) D / c``
    holds every delay (nothing is truncated).
    """
    if not (math.isfinite(bin_width_s) and bin_width_s > 0.0):
        raise OpticalError(f"bin width must be a positive number of seconds, got {bin_width_s}")
    if t_max_s is None:
        pts = [scene.bounds] + [s.position[None] for s in sources] + [
            r.position[None] for r in receivers if r.surface is None]
        allp = np.concatenate(pts)
        diag = float(np.linalg.norm(allp.max(0) - allp.min(0)))
        t_max_s = (bounces + 1) * diag / SPEED_OF_LIGHT
    elif not (math.isfinite(t_max_s) and t_max_s > 0.0):
        raise OpticalError(f"t_max must be a positive number of seconds, got {t_max_s}")
    n_bins = max(1, int(math.ceil(t_max_s / bin_width_s - 1e-9)))
    cells = n_pairs * (bounces + 1) * n_bins
    if cells > MAX_TALLY_CELLS:
        raise OpticalError(f"the histogram would need {cells:,} cells ({n_bins:,} bins of "
                           f"{bin_width_s:g} s x {bounces + 1} orders x {n_pairs} pairs), over "
                           f"{MAX_TALLY_CELLS:,}: use wider bins, fewer bounces or a smaller t_max")
    return TimeGrid(float(bin_width_s), n_bins)


def parse_source(spec: dict[str, Any], index: int = 0) -> LambertianSource:
    """A source from a mapping as in a scene's ``optical.sources`` list."""
    if not isinstance(spec, dict):
        raise OpticalError(f"optical source #{index} must be a mapping, got {spec!r}")
    known = {"name", "position", "direction", "lambertian_order", "power_w"}
    extra = sorted(set(spec) - known)
    if extra:
        raise OpticalError(f"optical source #{index}: unknown key(s) {extra}; known: {sorted(known)}")
    try:
        return LambertianSource(name=str(spec.get("name", f"source{index}")),
                                position=spec.get("position"),
                                direction=spec.get("direction", [0.0, 0.0, -1.0]),
                                order=spec.get("lambertian_order", 1.0),
                                power_w=spec.get("power_w", 1.0))
    except OpticsParameterError as exc:
        raise OpticalError(str(exc)) from None


def parse_receiver(spec: dict[str, Any], index: int = 0) -> Receiver:
    """A receiver from a mapping as in a scene's ``optical.receivers`` list."""
    if not isinstance(spec, dict):
        raise OpticalError(f"optical receiver #{index} must be a mapping, got {spec!r}")
    known = {"name", "position", "normal", "area_m2", "fov_deg", "filter_gain", "concentrator",
             "concentrator_index", "surface"}
    extra = sorted(set(spec) - known)
    if extra:
        raise OpticalError(f"optical receiver #{index}: unknown key(s) {extra}; known: "
                           f"{sorted(known)}")
    if spec.get("surface") is None and spec.get("position") is None:
        raise OpticalError(f"optical receiver #{index}: give a position (or a surface)")
    try:
        return Receiver(name=str(spec.get("name", f"receiver{index}")),
                        position=spec.get("position", [0.0, 0.0, 0.0]),
                        normal=spec.get("normal", [0.0, 0.0, 1.0]),
                        area_m2=spec.get("area_m2", 1e-4), fov_deg=spec.get("fov_deg", 90.0),
                        filter_gain=spec.get("filter_gain", 1.0),
                        concentrator=spec.get("concentrator", "none"),
                        concentrator_index=spec.get("concentrator_index", 1.0),
                        surface=spec.get("surface"))
    except OpticsParameterError as exc:
        raise OpticalError(str(exc)) from None


def scene_devices(scene: Scene) -> tuple[list[LambertianSource], list[Receiver]]:
    """The sources and receivers a scene file defines in its ``optical:`` block."""
    block = scene.extras.get("optical") or {}
    if not isinstance(block, dict):
        raise OpticalError(f"scene {scene.name!r}: 'optical' must be a mapping")
    return ([parse_source(s, k) for k, s in enumerate(block.get("sources") or [])],
            [parse_receiver(r, k) for k, r in enumerate(block.get("receivers") or [])])


@dataclass(frozen=True, eq=False)
class OpticalScene:
    """A scene prepared for optical transport: per-triangle reflectance, devices.

    Attributes
    ----------
    scene : Scene
    sources : tuple of LambertianSource
    receivers : tuple of Receiver
    diffuse, specular, exponent : (n_tri,) float64
        Modified-Phong parameters of every triangle (0 on surface-receiver triangles).
    normal : (n_tri, 3) float64
        Unit triangle normals.
    source_face, receiver_face : (n,) int64
        Face a point device lies on, or -1 (its hits are ignored in occlusion tests).
    receiver_triangles : tuple of (k,) int64
        Triangles of each surface receiver (empty for point receivers).
    triangle_receiver : (n_tri,) int64
        Surface receiver a triangle belongs to, or -1.
    """

    scene: Scene
    sources: tuple[LambertianSource, ...]
    receivers: tuple[Receiver, ...]
    diffuse: FloatArray
    specular: FloatArray
    exponent: FloatArray
    normal: FloatArray
    source_face: IntArray
    receiver_face: IntArray
    receiver_triangles: tuple[IntArray, ...]
    triangle_receiver: IntArray
    warnings: tuple[str, ...] = ()

    @property
    def n_pairs(self) -> int:
        return len(self.sources) * len(self.receivers)

    def receiver_area(self, j: int) -> float:
        """Detector area [m^2] of receiver j."""
        tris = self.receiver_triangles[j]
        if len(tris) == 0:
            return self.receivers[j].area_m2
        return float(self._triangle_area[tris].sum())

    @property
    def _triangle_area(self) -> FloatArray:
        c = self.scene.corners
        return 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)


def prepare(scene: Scene, sources: Sequence[LambertianSource], receivers: Sequence[Receiver], *,
            surfaces: dict[str, Any] | None = None,
            default_reflectance: float | None = None) -> OpticalScene:
    """Resolve reflectances and device supports of ``scene`` for the estimators.

    Parameters
    ----------
    surfaces : dict, optional
        Per-object reflectance specs overriding the scene's ``reflectance`` values,
        ``{object name: reflectance or {"model": "phong", "diffuse": ..., ...}}``;
        by default the scene's ``optical.surfaces`` block.
    default_reflectance : float, optional
        Lambertian reflectance of objects that give none; without it such objects
        are an error.
    """
    if not sources:
        raise OpticalError("no optical sources: give --source or an optical.sources block")
    if not receivers:
        raise OpticalError("no optical receivers: give --receiver or an optical.receivers block")
    for kind, items in (("source", sources), ("receiver", receivers)):
        names = [d.name for d in items]
        if len(set(names)) != len(names):
            raise OpticalError(f"duplicate {kind} names: {names}")
    if surfaces is None:
        surfaces = (scene.extras.get("optical") or {}).get("surfaces") or {}
    unknown = sorted(set(surfaces) - set(scene.object_names))
    if unknown:
        raise OpticalError(f"optical surfaces name unknown object(s) {unknown}; objects are "
                           f"{list(scene.object_names)}")
    per_object: list[SurfaceOptics] = []
    missing = []
    for name, rho in zip(scene.object_names, scene.object_reflectance):
        try:
            if name in surfaces:
                per_object.append(surface_optics(surfaces[name]))
            elif rho is not None:
                per_object.append(lambertian(rho))
            elif default_reflectance is not None:
                per_object.append(lambertian(default_reflectance))
            else:
                missing.append(name)
                per_object.append(lambertian(0.0))
        except OpticsParameterError as exc:
            raise OpticalError(f"object {name!r}: {exc}") from None
    if missing:
        raise OpticalError(f"object(s) {missing} have no optical reflectance: add `reflectance:` "
                           f"to them in the scene file or give a default reflectance")
    obj = scene.triangle_object
    diffuse = np.array([p.diffuse for p in per_object])[obj]
    specular = np.array([p.specular for p in per_object])[obj]
    exponent = np.array([p.exponent for p in per_object])[obj]
    c = scene.corners
    nrm = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    receiver_tris = []
    tri_rx = np.full(len(obj), -1, np.int64)
    for j, r in enumerate(receivers):
        if r.surface is None:
            receiver_tris.append(np.zeros(0, np.int64))
            continue
        if r.surface not in scene.object_names:
            raise OpticalError(f"receiver {r.name!r}: surface {r.surface!r} is not an object of "
                               f"the scene; objects are {list(scene.object_names)}")
        tris = np.flatnonzero(obj == scene.object_names.index(r.surface))
        if np.any(tri_rx[tris] >= 0):
            raise OpticalError(f"receiver {r.name!r}: surface {r.surface!r} is already a receiver")
        tri_rx[tris] = j
        receiver_tris.append(tris)
        diffuse[tris] = specular[tris] = 0.0  # a detector absorbs what it receives
    src_face = np.array([_support_face(scene, nrm, s.position) for s in sources], np.int64)
    rx_face = np.array([_support_face(scene, nrm, r.position) if r.surface is None else -1
                        for r in receivers], np.int64)
    return OpticalScene(scene, tuple(sources), tuple(receivers), diffuse, specular, exponent,
                        nrm, src_face, rx_face, tuple(receiver_tris), tri_rx)


def _support_face(scene: Scene, nrm: FloatArray, p: FloatArray) -> int:
    """The face the point p lies on (within SUPPORT_TOLERANCE of the scene size), or -1."""
    c = scene.corners
    tol = SUPPORT_TOLERANCE * scene.scale
    dist = np.einsum("ij,ij->i", p - c[:, 0], nrm)
    near = np.flatnonzero(np.abs(dist) <= tol)
    for t in near:
        e1, e2, w = c[t, 1] - c[t, 0], c[t, 2] - c[t, 0], p - c[t, 0]
        g = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
        u, v = np.linalg.solve(g, [w @ e1, w @ e2])
        if u >= -1e-9 and v >= -1e-9 and u + v <= 1 + 1e-9:
            return int(scene.faces.triangle_face[t])
    return -1


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class ImpulseResponse:
    """Per-bounce impulse responses of every (source, receiver) pair, with errors.

    Attributes
    ----------
    method : {"emitter", "receiver", "quadrature"}
    sources, receivers : tuple of str
        Names; pair ``(i, j)`` is source i to receiver j.
    grid : TimeGrid
    h : (n_src, n_rx, K + 1, n_bins) float64
        h(t) per order [1/s per W emitted]; order 0 is the exact LOS term.
    h_stderr : (n_src, n_rx, K + 1, n_bins) float64
        Monte-Carlo standard error of ``h`` per bin [1/s per W].
    h_total_stderr : (n_src, n_rx, n_bins) float64
        Standard error of the total ``h.sum(axis=2)`` per bin (orders correlated).
    power_w, power_stderr_w : (n_src, n_rx, K + 1) float64
        Received power per order and its standard error [W].
    total_stderr_w : (n_src, n_rx) float64
        Standard error of the total received power [W].
    delay_moments : (n_src, n_rx, K + 1, 2) float64
        Sum over contributions of ``power t`` [W s] and ``power t^2`` [W s^2], unbinned.
    power_outside_grid_w : (n_src, n_rx, K + 1) float64
        Power whose delay falls beyond the grid (in ``power_w``, not in ``h``).
    paths : int
        Paths traced per source (emitter) or per receiver (receiver method).
    segments : int
        Ray segments cast (continuation rays plus shadow rays).
    shadow_segments : int
        Of which occlusion (next-event) segments.
    seconds : float
        Wall time [s].
    """

    method: str
    sources: tuple[str, ...]
    receivers: tuple[str, ...]
    source_power_w: FloatArray
    grid: TimeGrid
    h: FloatArray
    h_stderr: FloatArray
    h_total_stderr: FloatArray
    power_w: FloatArray
    power_stderr_w: FloatArray
    total_stderr_w: FloatArray
    delay_moments: FloatArray
    power_outside_grid_w: FloatArray
    paths: int
    segments: int
    seconds: float
    shadow_segments: int = 0
    warnings: tuple[str, ...] = ()

    @property
    def bounces(self) -> int:
        return self.h.shape[2] - 1

    @property
    def h_total(self) -> FloatArray:
        """Total h(t) [1/s per W], shape (n_src, n_rx, n_bins)."""
        return self.h.sum(axis=2)

    @property
    def dc_gain(self) -> FloatArray:
        """H(0) = received / emitted power per pair, all orders, shape (n_src, n_rx)."""
        return self.power_w.sum(axis=2) / self.source_power_w[:, None]

    @property
    def mean_delay_s(self) -> FloatArray:
        """Power-weighted mean delay [s] over all orders, (n_src, n_rx); NaN-free (0 if no power)."""
        p = self.power_w.sum(axis=2)
        m1 = self.delay_moments[..., 0].sum(axis=2)
        return np.divide(m1, p, out=np.zeros_like(p), where=p > 0)

    @property
    def rms_delay_spread_s(self) -> FloatArray:
        """RMS delay spread [s] over all orders (Barry eq. 13 of the moments), (n_src, n_rx)."""
        p = self.power_w.sum(axis=2)
        m2 = self.delay_moments[..., 1].sum(axis=2)
        mu = self.mean_delay_s
        var = np.divide(m2, p, out=np.zeros_like(p), where=p > 0) - mu * mu
        return np.sqrt(np.maximum(var, 0.0))

    def pair(self, source: int | str = 0, receiver: int | str = 0) -> tuple[int, int]:
        i = self.sources.index(source) if isinstance(source, str) else int(source)
        j = self.receivers.index(receiver) if isinstance(receiver, str) else int(receiver)
        return i, j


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


# --------------------------------------------------------------------------- exact LOS
def los_response(opt: OpticalScene, grid: TimeGrid) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact LOS power (Barry eq. 4) with occlusion, per pair.

    Returns
    -------
    power : (n_src, n_rx) float64
        LOS power [W].
    hist : (n_src, n_rx, n_bins) float64
        Binned LOS power [W] (a delta at d / c; a surface receiver spreads over its area).
    moments : (n_src, n_rx, 2) float64
        ``sum power t``, ``sum power t^2``.
    """
    ns, nr = len(opt.sources), len(opt.receivers)
    power = np.zeros((ns, nr))
    hist = np.zeros((ns, nr, grid.n_bins))
    mom = np.zeros((ns, nr, 2))
    rc = opt.scene.raycaster
    for j, rx in enumerate(opt.receivers):
        if len(opt.receiver_triangles[j]):
            pts, nrm, area, faces = _tessellate(opt, opt.receiver_triangles[j], LOS_SUBDIVISION)
        else:
            pts, nrm = rx.position[None], rx.normal[None]
            area, faces = np.array([rx.area_m2]), np.array([opt.receiver_face[j]])
        for i, src in enumerate(opt.sources):
            v = pts - src.position
            d = np.linalg.norm(v, axis=1)
            ok = d > 0
            u = v / np.where(ok, d, 1.0)[:, None]
            val = np.where(ok, src.intensity(u @ src.direction) * rx.response(
                -np.einsum("ij,ij->i", u, nrm)) * area / np.where(ok, d * d, 1.0), 0.0)
            live = np.flatnonzero(val > 0)
            if len(live):
                blocked = rc.occluded(np.broadcast_to(src.position, (len(live), 3)), pts[live],
                                      start_faces=np.full(len(live), opt.source_face[i]),
                                      end_faces=faces[live])
                val[live[blocked]] = 0.0
            t = d / SPEED_OF_LIGHT
            power[i, j] = val.sum()
            mom[i, j] = [(val * t).sum(), (val * t * t).sum()]
            b = np.floor(t / grid.bin_width_s).astype(np.int64)
            inside = b < grid.n_bins
            np.add.at(hist[i, j], b[inside], val[inside])
    return power, hist, mom


# --------------------------------------------------------------------------- estimators
def _shading(opt: OpticalScene, tri: IntArray, d: FloatArray) -> FloatArray:
    """Triangle normals turned against the arriving direction d (two-sided surfaces)."""
    n = opt.normal[tri]
    flip = np.einsum("ij,ij->i", n, d) > 0.0
    n[flip] *= -1.0
    return n


def _receiver_points(opt: OpticalScene, j: int, n: int, rng: np.random.Generator):
    """Points, normals, area [m^2] and faces to connect to (or start from) on receiver j."""
    tris = opt.receiver_triangles[j]
    rx = opt.receivers[j]
    if not len(tris):
        return (np.broadcast_to(rx.position, (n, 3)), np.broadcast_to(rx.normal, (n, 3)),
                rx.area_m2, np.full(n, opt.receiver_face[j]))
    area = opt._triangle_area[tris]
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
        method=method, sources=tuple(x.name for x in opt.sources),
        receivers=tuple(x.name for x in opt.receivers), source_power_w=src_p, grid=grid,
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
        nrm = _shading(opt, tri, d)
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
        nrm = _shading(opt, tri, d)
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
                     grid: TimeGrid, **kw) -> ImpulseResponse:
    """Dispatch to :func:`trace_emitter` or :func:`trace_receiver` by ``method``."""
    if method == "emitter":
        return trace_emitter(opt, paths, bounces, grid, **kw)
    if method == "receiver":
        return trace_receiver(opt, paths, bounces, grid, **kw)
    raise OpticalError(f"unknown method {method!r}; use 'emitter' or 'receiver'")


# --------------------------------------------------------------------------- quadrature
def _tessellate(opt: OpticalScene, tris: IntArray, level: int):
    """Centroids, normals, areas and faces of ``level^2`` congruent pieces per triangle."""
    i, j = np.meshgrid(np.arange(level), np.arange(level), indexing="ij")
    up = (i + j) < level
    dn = (i + j) < level - 1
    bu = np.concatenate([(i[up] + 1 / 3) / level, (i[dn] + 2 / 3) / level])
    bv = np.concatenate([(j[up] + 1 / 3) / level, (j[dn] + 2 / 3) / level])
    c = opt.scene.corners[tris]
    pts = (c[:, None, 0] + bu[None, :, None] * (c[:, None, 1] - c[:, None, 0])
           + bv[None, :, None] * (c[:, None, 2] - c[:, None, 0]))
    k = len(bu)
    area = np.repeat(opt._triangle_area[tris] / level ** 2, k)
    return (pts.reshape(-1, 3), np.repeat(opt.normal[tris], k, axis=0), area,
            np.repeat(opt.scene.faces.triangle_face[tris], k))


def first_bounce_quadrature(opt: OpticalScene, grid: TimeGrid, level: int = 64,
                            chunk: int = 1 << 18) -> tuple[FloatArray, FloatArray]:
    """Deterministic order-1 response by midpoint quadrature over tessellated surfaces.

    Every scene triangle is cut into ``level^2`` congruent pieces; each piece at x
    with area dA contributes (Barry eq. 5, general BRDF)
    ``I(phi) cos(theta_i) / d1^2 * f * cos(theta_o) * A_eff(psi) / d2^2 * dA``
    when both segments are free, at delay ``(d1 + d2) / c``. The error falls as
    ``level^-2`` for smooth integrands (tests check the convergence).

    Returns
    -------
    power : (n_src, n_rx) float64
        First-bounce power [W].
    hist : (n_src, n_rx, n_bins) float64
        Binned first-bounce power [W].
    """
    if any(len(t) for t in opt.receiver_triangles):
        raise OpticalError("the first-bounce quadrature supports point receivers only")
    ns, nr = len(opt.sources), len(opt.receivers)
    power = np.zeros((ns, nr))
    hist = np.zeros((ns, nr, grid.n_bins))
    rc = opt.scene.raycaster
    tris = np.flatnonzero(opt.diffuse + opt.specular > 0)
    per = max(1, chunk // (level * level))
    for s0 in range(0, len(tris), per):
        pts, _, area, faces = _tessellate(opt, tris[s0:s0 + per], level)
        tri_of = np.repeat(tris[s0:s0 + per], level * level)
        for i, src in enumerate(opt.sources):
            v1 = pts - src.position
            d1 = np.linalg.norm(v1, axis=1)
            u1 = v1 / d1[:, None]
            nrm = _shading(opt, tri_of, u1)
            inten = src.intensity(u1 @ src.direction)
            cos_i = -np.einsum("ij,ij->i", nrm, u1)
            for j, rx in enumerate(opt.receivers):
                v2 = rx.position - pts
                d2 = np.linalg.norm(v2, axis=1)
                u2 = v2 / d2[:, None]
                cos_o = np.einsum("ij,ij->i", nrm, u2)
                resp = rx.response(-(u2 @ rx.normal))
                live = np.flatnonzero((inten > 0) & (cos_i > 0) & (cos_o > 0) & (resp > 0))
                if not len(live):
                    continue
                t = tri_of[live]
                f = brdf(nrm[live], -u1[live], u2[live], opt.diffuse[t], opt.specular[t],
                         opt.exponent[t])
                val = (inten[live] * cos_i[live] / d1[live] ** 2 * f * cos_o[live] * resp[live]
                       * rx.area_m2 / d2[live] ** 2 * area[live])
                b1 = rc.occluded(np.broadcast_to(src.position, (len(live), 3)), pts[live],
                                 start_faces=np.full(len(live), opt.source_face[i]),
                                 end_faces=faces[live])
                b2 = rc.occluded(pts[live], np.broadcast_to(rx.position, (len(live), 3)),
                                 start_faces=faces[live],
                                 end_faces=np.full(len(live), opt.receiver_face[j]))
                val = np.where(b1 | b2, 0.0, val)
                delay = (d1[live] + d2[live]) / SPEED_OF_LIGHT
                power[i, j] += val.sum()
                b = np.floor(delay / grid.bin_width_s).astype(np.int64)
                inside = b < grid.n_bins
                np.add.at(hist[i, j], b[inside], val[inside])
    return power, hist


# --------------------------------------------------------------------------- pulses
def convolve_pulse(h: FloatArray, bin_width_s: float, pulse_w: FloatArray,
                   pulse_dt_s: float | None = None) -> FloatArray:
    """Received optical power [W] for a transmitted power waveform ``pulse_w`` [W].

    ``y(t) = (h * x)(t)``, discretised on the grid of ``h`` (``y[n] = sum_k h[k]
    x[n - k] dt``). A pulse sampled with another step ``pulse_dt_s`` is linearly
    interpolated onto the grid first. Output length ``len(h) + len(x) - 1``.

    Parameters
    ----------
    h : (n_bins,) float64
        Impulse response [1/s] (per watt).
    pulse_w : (m,) float64
        Transmitted power samples [W], starting at t = 0.
    """
    x = np.asarray(pulse_w, dtype=np.float64)
    if x.ndim != 1 or not len(x) or not np.all(np.isfinite(x)):
        raise OpticalError("the pulse must be a non-empty 1-D array of finite samples")
    if pulse_dt_s is not None and pulse_dt_s != bin_width_s:
        if not (math.isfinite(pulse_dt_s) and pulse_dt_s > 0):
            raise OpticalError(f"pulse sample step must be positive, got {pulse_dt_s}")
        t_end = (len(x) - 1) * pulse_dt_s
        grid_t = np.arange(int(math.floor(t_end / bin_width_s + 1e-9)) + 1) * bin_width_s
        x = np.interp(grid_t, np.arange(len(x)) * pulse_dt_s, x)
    from scipy.signal import fftconvolve

    return fftconvolve(np.asarray(h, dtype=np.float64), x) * bin_width_s
