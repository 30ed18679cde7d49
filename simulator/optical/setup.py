"""Set-up of an optical run: sources, receivers, the time grid and the scene's reflectances.

:func:`parse_source` / :func:`parse_receiver` read device descriptions (scene files,
API requests), :func:`scene_devices` the scene's own, :func:`make_grid` the histogram
grid that holds every delay, and :func:`prepare` the :class:`OpticalScene` the
estimators trace (reflectances per triangle, surface receivers, supporting faces).
Units: metres, seconds, watts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Literal, Sequence

import numpy as np
import numpy.typing as npt

from raypath.physics.keys import unknown_key_message
from raypath.physics.optics import (SPEED_OF_LIGHT, LambertianSource, OpticsParameterError,
                                    Receiver, SurfaceOptics, lambertian, surface_optics)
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


SOURCE_KEYS = ("name", "position", "direction", "lambertian_order", "power_w")
RECEIVER_KEYS = ("name", "position", "normal", "area_m2", "fov_deg", "filter_gain",
                 "concentrator", "concentrator_index", "surface")


def parse_source(spec: dict[str, Any], index: int = 0) -> LambertianSource:
    """A source from a mapping as in a scene's ``optical.sources`` list."""
    if not isinstance(spec, dict):
        raise OpticalError(f"optical source #{index} must be a mapping, got {spec!r}")
    message = unknown_key_message(spec, SOURCE_KEYS, f"optical source #{index}")
    if message:
        raise OpticalError(message)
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
    message = unknown_key_message(spec, RECEIVER_KEYS, f"optical receiver #{index}")
    if message:
        raise OpticalError(message)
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
        return float(self.triangle_areas[tris].sum())

    @property
    def triangle_areas(self) -> FloatArray:
        """Area of every scene triangle (T,) [m^2]."""
        c = self.scene.corners
        return 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)

    def shading_normals(self, tri: IntArray, d: FloatArray) -> FloatArray:
        """Normals (n, 3) of triangles ``tri`` (n,) turned against the arriving directions
        ``d`` (n, 3): surfaces are two-sided."""
        n = self.normal[tri]
        flip = np.einsum("ij,ij->i", n, d) > 0.0
        n[flip] *= -1.0
        return n


def device_warnings(scene: Scene, sources: Sequence[LambertianSource],
                    receivers: Sequence[Receiver]) -> list[str]:
    """Warnings for sources and free-standing receivers outside the scene's bounding box
    (the room): they get, or give, no light."""
    out = []
    for role, devices in (("source", sources), ("receiver", receivers)):
        free = [d for d in devices if getattr(d, "surface", None) is None]
        if not free:
            continue
        pts = np.array([d.position for d in free], dtype=np.float64)
        lo, hi = scene.bounds
        tol = 1e-6 * scene.scale
        outside = np.flatnonzero(np.any((pts < lo - tol) | (pts > hi + tol), axis=1))
        if len(outside):
            listed = ", ".join(free[i].name for i in outside[:5])
            more = f" and {len(outside) - 5} more" if len(outside) > 5 else ""
            out.append(f"optical {role} {listed}{more} outside the scene's bounds "
                       f"(no light reaches it)")
    return out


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
