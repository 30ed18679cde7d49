"""The Scene: cleaned triangles with materials, and the structures derived from them.

A :class:`Scene` is immutable. It is built by :func:`build_scene` from mesh objects
(what every loader in ``raypath.simulator.io.scenes`` produces), which validates and cleans the
geometry:

- NaN or infinite coordinates, empty scenes and absurd sizes are errors
  (:class:`SceneError`), raised before anything is stored;
- vertices closer than ``WELD_TOLERANCE * scale`` are welded;
- zero-area and duplicate triangles are removed, with counts in ``warnings``;
- windings are made consistent per connected manifold patch and closed bodies are
  oriented outward (:func:`raypath.visibility.mesh.orient_consistently`); the number of
  flipped triangles is reported.

Derived structures (faces, wedges, ray caster, bounds, content hash) are computed on
first use and cached on the instance; they never change afterwards.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Sequence

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import ITU_P2040_REVISION, LayerStack, SurfaceMaterial
from raypath.simulator.errors import SceneError
from raypath.visibility.mesh import (AREA_TOLERANCE, WELD_TOLERANCE, EdgeTopology, edge_topology,
                                     orient_consistently, remove_degenerate_and_duplicates,
                                     scene_scale, weld_vertices)
from raypath.visibility.primitives import Faces, Wedges, extract_faces, extract_wedges
from raypath.visibility.raycast import RayCaster

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Progress = Callable[[str, float], None]
"""Progress callback: ``(stage description, fraction done in [0, 1])``."""


@dataclass(frozen=True)
class SceneLimits:
    """Size limits checked when a scene is built (absurd input is refused early)."""

    max_triangles: int = 20_000_000
    max_extent_m: float = 1.0e6
    min_extent_m: float = 1.0e-6
    max_abs_coordinate_m: float = 1.0e8


@dataclass(frozen=True)
class MeshObject:
    """One named object of a scene as a loader delivers it.

    Attributes
    ----------
    name : str
        Object name (unique within a scene).
    vertices : (n, 3) float64
        Vertex coordinates [m], already transformed to the world frame.
    triangles : (m, 3) int64
        Vertex indices, counter-clockwise seen from the side the normal points to.
    material : Material or LayerStack
        Radio material of every triangle of the object.
    reflectance : float or None
        Optical (Lambertian) reflectance in [0, 1], when the scene gives one.
    """

    name: str
    vertices: FloatArray
    triangles: IntArray
    material: SurfaceMaterial
    reflectance: float | None = None
    inward: bool = False
    """The object encloses free space (a room): if closed, its normals face inward."""


@dataclass(frozen=True)
class Device:
    """A named transmitter or receiver position from a scene file (antennas come later)."""

    name: str
    position: tuple[float, float, float]
    properties: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Scene:
    """Triangles with per-triangle material and object, plus cached derived structures.

    Attributes
    ----------
    name : str
        Scene name (file stem or shipped name).
    vertices : (n_vertices, 3) float64
        Welded vertex coordinates [m].
    triangles : (n_tri, 3) int64
        Cleaned, consistently wound triangles.
    triangle_material : (n_tri,) int64
        Index into ``materials``.
    triangle_object : (n_tri,) int64
        Index into ``object_names``.
    source_triangle : (n_tri,) int64
        Index of each triangle in the loaded file order (all objects concatenated in
        file order, before removal of degenerate and duplicate triangles).
    triangle_closed : (n_tri,) bool
        Whether the triangle belongs to a closed (watertight) patch.
    materials : tuple of Material or LayerStack
    object_names : tuple of str
    object_reflectance : tuple of (float or None)
        Optical reflectance per object, when the scene file gives one.
    transmitters, receivers : tuple of Device
    extras : dict
        Loader-specific data kept verbatim (e.g. optical sources and receivers).
    warnings : tuple of str
        What cleaning changed and anything else a user should know.
    stats : dict
        Counts from loading (triangles in file, removed, flipped).
    """

    name: str
    vertices: FloatArray
    triangles: IntArray
    triangle_material: IntArray
    triangle_object: IntArray
    source_triangle: IntArray
    triangle_closed: npt.NDArray[np.bool_]
    materials: tuple[SurfaceMaterial, ...]
    object_names: tuple[str, ...]
    object_reflectance: tuple[float | None, ...]
    transmitters: tuple[Device, ...] = ()
    receivers: tuple[Device, ...] = ()
    extras: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def num_triangles(self) -> int:
        return len(self.triangles)

    @cached_property
    def scale(self) -> float:
        """Length of the bounding-box diagonal [m]: the unit of every geometric tolerance."""
        return scene_scale(self.vertices)

    @cached_property
    def bounds(self) -> FloatArray:
        """Axis-aligned bounding box [m], shape (2, 3): rows min and max."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @cached_property
    def corners(self) -> FloatArray:
        """Triangle corner coordinates [m], shape (n_tri, 3, 3)."""
        return self.vertices[self.triangles]

    @cached_property
    def topology(self) -> EdgeTopology:
        return edge_topology(self.triangles)

    @cached_property
    def faces(self) -> Faces:
        """Maximal connected coplanar same-material triangle sets (see raypath.visibility.primitives)."""
        return extract_faces(self.vertices, self.triangles, self.triangle_material,
                             self.topology, self.scale)

    @cached_property
    def wedges(self) -> Wedges:
        """Diffracting edges with their exterior angles n*pi (see raypath.visibility.primitives)."""
        return extract_wedges(self.vertices, self.triangles, self.faces, self.topology,
                              self.triangle_closed)

    @cached_property
    def raycaster(self) -> RayCaster:
        """Embree ray caster over the scene's triangles, reporting face ids."""
        return RayCaster(self.vertices, self.triangles, self.faces.triangle_face)

    @cached_property
    def content_hash(self) -> str:
        """SHA-256 of geometry and materials: same triangles and materials, same hash.

        Covers the cleaned triangle corners (float64, in order), per-triangle material
        and the material definitions (including the ITU table revision); names and
        devices are not part of it, so renaming a scene keeps its caches.
        """
        h = hashlib.sha256()
        h.update(b"raypath-scene-v1\0")
        h.update(np.ascontiguousarray(self.corners, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.triangle_material, dtype="<i8").tobytes())
        h.update(json.dumps([_describe(m) for m in self.materials], sort_keys=True).encode())
        return h.hexdigest()

    def material_of_face(self, face: int) -> SurfaceMaterial:
        return self.materials[int(self.faces.material[face])]

    def summary(self) -> dict[str, Any]:
        """Counts, bounds and hash, as ``raypath info`` prints them (JSON-serialisable)."""
        faces, wedges = self.faces, self.wedges
        per_material = np.bincount(self.triangle_material, minlength=len(self.materials))
        return {
            "name": self.name,
            "triangles": self.num_triangles,
            "faces": len(faces),
            "wedges": len(wedges),
            "wedge_n_histogram": wedge_histogram(wedges.n),
            "objects": len(self.object_names),
            "materials": [
                {"name": m.name, "triangles": int(c), **_material_brief(m)}
                for m, c in zip(self.materials, per_material)],
            "bounds_m": self.bounds.tolist(),
            "content_hash": self.content_hash,
            "material_table": ITU_P2040_REVISION,
            "transmitters": [d.name for d in self.transmitters],
            "receivers": [d.name for d in self.receivers],
            "warnings": list(self.warnings),
            "stats": dict(self.stats),
        }


MAX_HISTOGRAM_KEYS = 12
"""Distinct exterior angles listed one by one in a scene summary; more are binned."""


def wedge_histogram(n: FloatArray) -> dict[str, int]:
    """Wedge counts by exterior angle ``n`` (wedge angle ``n pi``): one key per value when
    there are at most :data:`MAX_HISTOGRAM_KEYS`, else bins 0.1 wide (``"1.5-1.6"``)."""
    values, counts = np.unique(np.round(np.asarray(n, float), 6), return_counts=True)
    if len(values) <= MAX_HISTOGRAM_KEYS:
        return {f"{v:g}": int(c) for v, c in zip(values, counts)}
    lo = np.floor(np.asarray(n, float) * 10.0 + 1e-9) / 10.0
    bins, bin_counts = np.unique(np.round(lo, 1), return_counts=True)
    return {f"{b:.1f}-{b + 0.1:.1f}": int(c) for b, c in zip(bins, bin_counts)}


def _describe(m: SurfaceMaterial) -> dict:
    return m.describe()


def _material_brief(m: SurfaceMaterial) -> dict:
    if isinstance(m, LayerStack):
        return {"layers": len(m.layers), "thickness_m": m.thickness_m}
    return {"thickness_m": m.thickness_m}


def build_scene(name: str, objects: Sequence[MeshObject], *,
                transmitters: Sequence[Device] = (), receivers: Sequence[Device] = (),
                extras: dict[str, Any] | None = None, warnings: Sequence[str] = (),
                limits: SceneLimits = SceneLimits(),
                progress: Progress | None = None) -> Scene:
    """Validate, clean and assemble mesh objects into a :class:`Scene`.

    Raises
    ------
    SceneError
        Empty scene, NaN/inf coordinates, out-of-range indices, sizes over ``limits``.
    """
    report = progress or (lambda stage, fraction: None)
    total = _check_objects(name, objects, limits)
    materials, vertices, triangles, tri_mat, tri_obj, tri_inward = _concatenate(objects)
    _check_extent(name, vertices[np.unique(triangles)], limits)
    report("welding vertices", 0.1)
    scale = scene_scale(vertices[np.unique(triangles)])
    vertices, rep = weld_vertices(vertices, WELD_TOLERANCE * scale)
    triangles = rep[triangles]
    report("removing degenerate triangles", 0.3)
    keep, n_degenerate, n_duplicate = remove_degenerate_and_duplicates(
        triangles, vertices, AREA_TOLERANCE * scale * scale)
    source = np.flatnonzero(keep)
    triangles, tri_mat, tri_obj, tri_inward = (triangles[keep], tri_mat[keep], tri_obj[keep],
                                               tri_inward[keep])
    if len(triangles) == 0:
        raise SceneError(f"scene {name!r}: every triangle is degenerate (zero area)")
    # Drop unused vertices.
    used, triangles = np.unique(triangles, return_inverse=True)
    triangles = triangles.reshape(-1, 3).astype(np.int64)
    vertices = vertices[used]
    report("orienting normals", 0.5)
    topology = edge_topology(triangles)
    triangles, n_flipped, closed = orient_consistently(triangles, vertices, topology,
                                                      inward=tri_inward)
    n_nonmanifold = sum(1 for t in topology.edge_triangles if len(t) > 2)
    notes = list(warnings) + _cleaning_notes(n_degenerate, n_duplicate, n_flipped)
    scene = Scene(
        name=name, vertices=vertices, triangles=triangles, triangle_material=tri_mat,
        triangle_object=tri_obj, source_triangle=source.astype(np.int64),
        triangle_closed=closed, materials=tuple(materials),
        object_names=tuple(o.name for o in objects),
        object_reflectance=tuple(o.reflectance for o in objects),
        transmitters=tuple(transmitters), receivers=tuple(receivers), extras=dict(extras or {}),
        warnings=tuple(notes),
        stats={"file_triangles": total, "degenerate_removed": n_degenerate,
               "duplicates_removed": n_duplicate, "flipped": n_flipped,
               "non_manifold_edges": n_nonmanifold})
    report("done", 1.0)
    return scene


def _check_objects(name: str, objects: Sequence[MeshObject], limits: SceneLimits) -> int:
    """The total triangle count; a SceneError for no objects, duplicate object names, no
    triangles or more than ``limits.max_triangles``."""
    if not objects:
        raise SceneError(f"scene {name!r} has no objects")
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise SceneError(f"scene {name!r}: duplicate object names {dup}")
    total = sum(len(o.triangles) for o in objects)
    if total == 0:
        raise SceneError(f"scene {name!r} has no triangles")
    if total > limits.max_triangles:
        raise SceneError(f"scene {name!r} has {total} triangles, over the limit of "
                         f"{limits.max_triangles} (SceneLimits.max_triangles)")
    return total


def _concatenate(objects: Sequence[MeshObject]):
    """Every object's checked vertices and triangles in one soup: the distinct materials,
    vertices (V, 3), triangles (T, 3) and per triangle its material, object and whether
    its object is an inward-facing room."""
    materials: list[SurfaceMaterial] = []
    material_key: dict[str, int] = {}
    verts, tris, tri_mat, tri_obj, tri_inward = [], [], [], [], []
    offset = 0
    for k, obj in enumerate(objects):
        v = np.asarray(obj.vertices, dtype=np.float64)
        t = np.asarray(obj.triangles)
        if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
            raise SceneError(f"object {obj.name!r}: vertices must be (n, 3) and triangles (m, 3); "
                             f"got {v.shape} and {t.shape}")
        if not np.issubdtype(t.dtype, np.integer):
            raise SceneError(f"object {obj.name!r}: triangle indices must be integers")
        bad = ~np.isfinite(v).all(axis=1)
        if bad.any():
            raise SceneError(f"object {obj.name!r}: {int(bad.sum())} vertices have NaN or "
                             f"infinite coordinates (first: index {int(np.flatnonzero(bad)[0])})")
        if len(t) and (t.min() < 0 or t.max() >= len(v)):
            raise SceneError(f"object {obj.name!r}: triangle indices out of range [0, {len(v)})")
        key = json.dumps(_describe(obj.material), sort_keys=True)
        if key not in material_key:
            material_key[key] = len(materials)
            materials.append(obj.material)
        verts.append(v)
        tris.append(t.astype(np.int64) + offset)
        tri_mat.append(np.full(len(t), material_key[key], dtype=np.int64))
        tri_obj.append(np.full(len(t), k, dtype=np.int64))
        tri_inward.append(np.full(len(t), obj.inward, dtype=bool))
        offset += len(v)
    return (materials, np.concatenate(verts), np.concatenate(tris), np.concatenate(tri_mat),
            np.concatenate(tri_obj), np.concatenate(tri_inward))


def _check_extent(name: str, used_vertices: FloatArray, limits: SceneLimits) -> None:
    """A SceneError for coordinates or an extent outside ``limits``."""
    big = np.abs(used_vertices).max()
    if big > limits.max_abs_coordinate_m:
        raise SceneError(f"scene {name!r}: a coordinate of {big:.3g} m exceeds the limit of "
                         f"{limits.max_abs_coordinate_m:.3g} m (SceneLimits.max_abs_coordinate_m)")
    extent = float(np.ptp(used_vertices, axis=0).max())
    if extent > limits.max_extent_m:
        raise SceneError(f"scene {name!r} is {extent:.3g} m across, over the limit of "
                         f"{limits.max_extent_m:.3g} m (SceneLimits.max_extent_m)")
    if extent < limits.min_extent_m:
        raise SceneError(f"scene {name!r} is {extent:.3g} m across, under the limit of "
                         f"{limits.min_extent_m:.3g} m (SceneLimits.min_extent_m)")


def _cleaning_notes(n_degenerate: int, n_duplicate: int, n_flipped: int) -> list[str]:
    """The scene warnings of the cleaning steps (non-manifold edges are handled, by
    pairing angularly adjacent triangles into wedges, and only counted in ``stats``)."""
    notes = []
    if n_degenerate:
        notes.append(f"removed {n_degenerate} zero-area triangle(s)")
    if n_duplicate:
        notes.append(f"removed {n_duplicate} duplicate triangle(s)")
    if n_flipped:
        notes.append(f"flipped {n_flipped} triangle(s) to make windings consistent "
                     f"(closed bodies face outward, closed rooms inward)")
    return notes
