"""raypath's own scene description (YAML or JSON).

Format (every length in metres)::

    name: office                      # optional, defaults to the file stem
    description: free text
    materials:                        # optional named user materials
      partition: {layers: [[itu_plasterboard, 0.0125], [itu_vacuum, 0.07],
                           [itu_plasterboard, 0.0125]]}
      painted: {eps_r: 4.0, sigma: 0.01, thickness: 0.1}
    objects:
      - name: floor
        box: {min: [0, 0, -0.2], max: [10, 8, 0]}   # optional: sides: [...], inward: true
        material: itu_concrete        # a name, or an inline spec as under materials
        thickness: 0.2                # optional slab thickness override
        reflectance: 0.3              # optional optical (Lambertian) reflectance
      - name: window
        quad: [[0, 0, 1], [1, 0, 1], [1, 0, 2], [0, 0, 2]]
      - name: pillar                  # vertical cylinder, meshed as a closed prism
        cylinder: {centre: [3, 2], radius: 0.2, z: [0, 3], segments: 16}
      - name: chair
        mesh: meshes/chair.ply        # relative to this file
        transform: {scale: 1.0, rotate_z_deg: 90, translate: [2, 3, 0]}
    transmitters: [{name: tx, position: [1, 2, 2.5]}]
    receivers: [{name: rx, position: [4, 3, 1.5]}]
    optical: {...}                    # kept verbatim for the optical solver

Box sides are ``west/east/south/north/floor/ceiling`` (x-min, x-max, y-min, y-max,
z-min, z-max); ``inward: true`` points the normals into the box (a room).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from raypath.physics.keys import unknown_key_message
from raypath.physics.materials import (MaterialParameterError, SurfaceMaterial,
                                       UnknownMaterialError, material_from_spec)
from raypath.simulator.errors import SceneError
from raypath.simulator.io.meshes import read_triangles
from raypath.simulator.scene.model import Device, MeshObject
from raypath.simulator.scene.shapes import BOX_SIDES, box_mesh, cylinder_mesh, quad_mesh

SCENE_FILE_SUFFIXES = (".yaml", ".yml", ".json")
SCENE_KEYS = ("name", "description", "materials", "objects", "transmitters", "receivers",
              "optical", "radar", "tunnel")
"""Top-level keys of a scene file (``tunnel`` is read by the tunnel loader)."""
OBJECT_KEYS = ("name", "box", "quad", "cylinder", "mesh", "material", "thickness",
               "reflectance", "transform")
BOX_KEYS = ("min", "max", "sides", "inward")
CYLINDER_KEYS = ("centre", "radius", "z", "segments")
TRANSFORM_KEYS = ("scale", "rotate_z_deg", "translate")
DEVICE_KEYS = ("name", "position", "power_dbm", "antenna", "orientation_deg")
"""Keys of a transmitter or receiver (those beyond name and position are kept as properties)."""
OPTICAL_KEYS = ("sources", "receivers", "surfaces")
DEFAULT_MATERIAL = "itu_concrete"
"""The material of an object that names none (with a warning in the scene's warnings)."""


def check_keys(mapping: Any, allowed, where: str) -> None:
    """A SceneError naming the first unknown key of ``mapping`` (with a suggestion)."""
    if isinstance(mapping, dict):
        message = unknown_key_message(mapping, allowed, where)
        if message:
            raise SceneError(message)


def read_description(path: Path) -> dict[str, Any]:
    """The parsed YAML/JSON mapping of a scene file (data only: yaml.safe_load)."""
    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    text = path.read_text(encoding="utf-8")
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml
            data = yaml.safe_load(text)
    except Exception as exc:  # yaml.YAMLError, json.JSONDecodeError
        detail = " ".join(str(exc).split())
        raise SceneError(f"cannot parse scene file {path}: {detail}") from None
    if not isinstance(data, dict):
        raise SceneError(f"scene file {path} must hold a mapping at the top level")
    return data


def load_description_objects(path: Path, data: dict[str, Any]) -> tuple[
        list[MeshObject], dict[str, Any], list[str]]:
    """Mesh objects, devices/extras and warnings of a parsed scene description."""
    where = str(path)
    check_keys(data, SCENE_KEYS, where)
    check_keys(data.get("optical"), OPTICAL_KEYS, f"{where}: optical")
    known: dict[str, SurfaceMaterial] = {}
    if not isinstance(data.get("materials") or {}, dict):
        raise SceneError(f"{where}: 'materials' must be a mapping of name: specification")
    for name, spec in (data.get("materials") or {}).items():
        known[name] = _material(spec, name, known, where)
    entries = data.get("objects")
    if not isinstance(entries, list) or not entries:
        raise SceneError(f"{where}: 'objects' must be a non-empty list")
    objects: list[MeshObject] = []
    warnings: list[str] = []
    for k, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise SceneError(f"{where}: object #{k} must be a mapping")
        name = str(entry.get("name", f"object_{k}"))
        check_keys(entry, OBJECT_KEYS, f"{where}: object {name!r}")
        if "material" not in entry:
            warnings.append(f"object {name!r} names no material: {DEFAULT_MATERIAL} assumed")
        objects.extend(_object(path, entry, name, known))
    devices = {
        "transmitters": _devices(data.get("transmitters"), "transmitters", where),
        "receivers": _devices(data.get("receivers"), "receivers", where),
        "extras": {k: data[k] for k in ("optical", "description", "radar") if k in data},
    }
    return objects, devices, warnings


def _material(spec: Any, name: str, known: dict, where: str) -> SurfaceMaterial:
    try:
        return material_from_spec(spec, name=name, known=known)
    except (UnknownMaterialError, MaterialParameterError) as exc:
        raise SceneError(f"{where}: {exc}") from None


def _object(path: Path, entry: dict, name: str, known: dict) -> list[MeshObject]:
    where = f"{path}: object {name!r}"
    spec = entry.get("material", DEFAULT_MATERIAL)
    material = _material(spec, spec if isinstance(spec, str) else name, known, str(path))
    if "thickness" in entry:
        try:
            material = material.with_thickness(float(entry["thickness"]))
        except (AttributeError, MaterialParameterError) as exc:
            raise SceneError(f"{where}: thickness: {exc}") from None
    reflectance = entry.get("reflectance")
    if reflectance is not None:
        try:
            reflectance = float(reflectance)
        except (TypeError, ValueError):
            raise SceneError(f"{where}: reflectance must be a number in [0, 1], "
                             f"got {reflectance!r}") from None
        if not 0.0 <= reflectance <= 1.0:
            raise SceneError(f"{where}: reflectance must be in [0, 1], got {reflectance}")
    shapes = [k for k in ("box", "quad", "cylinder", "mesh") if k in entry]
    if len(shapes) != 1:
        raise SceneError(f"{where}: give exactly one of box, quad, cylinder, mesh "
                         f"(got {shapes or 'none'})")
    try:
        if "box" in entry:
            b = entry["box"]
            check_keys(b, BOX_KEYS, f"{where}: box")
            v, t = box_mesh(np.asarray(b["min"], float), np.asarray(b["max"], float),
                            sides=b.get("sides", BOX_SIDES), inward=bool(b.get("inward", False)))
            parts = [(name, v, t)]
        elif "quad" in entry:
            v, t = quad_mesh(np.asarray(entry["quad"], float))
            parts = [(name, v, t)]
        elif "cylinder" in entry:
            c = entry["cylinder"]
            check_keys(c, CYLINDER_KEYS, f"{where}: cylinder")
            v, t = cylinder_mesh(np.asarray(c["centre"], float), float(c["radius"]),
                                 tuple(c["z"]), c.get("segments", 16))
            parts = [(name, v, t)]
        else:
            mesh_path = (path.parent / str(entry["mesh"])).resolve()
            raw = read_triangles(mesh_path)
            parts = [(name if len(raw) == 1 else f"{name}/{n}", v, t) for n, v, t in raw]
    except KeyError as exc:
        raise SceneError(f"{where}: missing {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise SceneError(f"{where}: {exc}") from None
    transform = _transform(entry.get("transform"), where)
    inward = bool(entry.get("box", {}).get("inward", False)) if "box" in entry else False
    return [MeshObject(name=n, vertices=transform(v), triangles=t, material=material,
                       reflectance=reflectance, inward=inward) for n, v, t in parts]


def _transform(spec: dict | None, where: str):
    if not spec:
        return lambda v: v
    check_keys(spec, TRANSFORM_KEYS, f"{where}: transform")
    try:
        scale = float(spec.get("scale", 1.0))
        angle = np.radians(float(spec.get("rotate_z_deg", 0.0)))
        shift = np.asarray(spec.get("translate", [0.0, 0.0, 0.0]), dtype=float)
    except (TypeError, ValueError) as exc:
        raise SceneError(f"{where}: bad transform: {exc}") from None
    if not scale > 0 or shift.shape != (3,):
        raise SceneError(f"{where}: transform needs scale > 0 and translate [x, y, z]")
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return lambda v: (np.asarray(v) * scale) @ rot.T + shift


def _devices(spec: Any, kind: str, where: str) -> list[Device]:
    if spec is None:
        return []
    if not isinstance(spec, list):
        raise SceneError(f"{where}: {kind} must be a list of {{name, position}}")
    out = []
    for k, d in enumerate(spec):
        if not isinstance(d, dict):
            raise SceneError(f"{where}: {kind}[{k}] must be a mapping {{name, position}}")
        check_keys(d, DEVICE_KEYS, f"{where}: {kind}[{k}]")
        try:
            pos = tuple(float(x) for x in d["position"])
        except (KeyError, TypeError, ValueError):
            raise SceneError(f"{where}: {kind}[{k}] needs a position [x, y, z]") from None
        if len(pos) != 3 or not np.all(np.isfinite(pos)):
            raise SceneError(f"{where}: {kind}[{k}] position must be 3 finite numbers")
        extra = {key: val for key, val in d.items() if key not in ("name", "position")}
        out.append(Device(name=str(d.get("name", f"{kind[:-1]}_{k}")), position=pos,
                          properties=extra))
    return out
