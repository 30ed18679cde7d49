"""Mesh files (PLY, OBJ, STL, GLB/glTF, OFF) through trimesh, as raypath mesh objects."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from raypath.physics.materials import SurfaceMaterial, UnknownMaterialError, get_material
from raypath.simulator.errors import SceneError
from raypath.simulator.scene.model import MeshObject

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".glb", ".gltf", ".off")
"""File suffixes read as plain meshes."""
DEFAULT_MESH_MATERIAL = "itu_concrete"
"""Material of mesh objects whose name is not a material name."""


def read_triangles(path: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, vertices (n, 3) float64, triangles (m, 3) int64)`` per geometry in a mesh file.

    Scene graphs (GLB/glTF, multi-object OBJ) are flattened with their node transforms;
    files are read as data (no processing, no vertex merging: cleaning is the Scene's job).
    """
    import trimesh

    if not path.is_file():
        raise SceneError(f"mesh file not found: {path}")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise SceneError(f"unsupported mesh format {path.suffix!r} ({path}); "
                         f"supported: {', '.join(MESH_SUFFIXES)}")
    try:
        loaded = trimesh.load(str(path), process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many types for broken files
        raise SceneError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from None
    parts: list[tuple[str, np.ndarray, np.ndarray]] = []
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry[geom_name]
            if not isinstance(geom, trimesh.Trimesh):
                continue
            v = trimesh.transform_points(np.asarray(geom.vertices, dtype=np.float64), transform)
            parts.append((str(node), v, np.asarray(geom.faces, dtype=np.int64)))
    elif isinstance(loaded, trimesh.Trimesh):
        parts.append((path.stem, np.asarray(loaded.vertices, dtype=np.float64),
                      np.asarray(loaded.faces, dtype=np.int64)))
    if not parts or all(len(t) == 0 for _, _, t in parts):
        raise SceneError(f"mesh {path} contains no triangles")
    return parts


def load_mesh_objects(path: Path, material: SurfaceMaterial | None = None) -> tuple[
        list[MeshObject], list[str]]:
    """Mesh objects of a file and warnings.

    Each geometry gets ``material`` if given; otherwise the material its name names
    (e.g. an OBJ group ``itu_brick``), or the file's stem names (``itu_brick.glb``),
    else ``DEFAULT_MESH_MATERIAL`` with a warning.
    """
    objects, notes = [], []
    defaulted = []
    for name, v, t in read_triangles(path):
        mat = material
        for candidate in (name, path.stem):
            if mat is None:
                try:
                    mat = get_material(candidate)
                except UnknownMaterialError:
                    pass
        if mat is None:
            mat = get_material(DEFAULT_MESH_MATERIAL)
            defaulted.append(name)
        objects.append(MeshObject(name=name, vertices=v, triangles=t, material=mat))
    if defaulted:
        notes.append(f"{len(defaulted)} object(s) without a material name got "
                     f"{DEFAULT_MESH_MATERIAL} (e.g. {defaulted[0]!r})")
    return objects, notes
