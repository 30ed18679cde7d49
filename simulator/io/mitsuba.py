"""Mitsuba 3 XML scenes in the form Sionna RT ships and exports, parsed without mitsuba.

Supported: ``<default>`` parameters and ``$name`` substitution; ``<bsdf>`` of type
``itu-radio-material`` (``type``, ``thickness``) and ``radio-material``
(``relative_permittivity``, ``conductivity``, ``thickness``), also nested inside
``twosided``; ``<shape>`` of type ``ply``, ``obj``, ``stl``, ``rectangle`` and
``cube`` with a referenced or nested bsdf and a ``to_world`` transform made of
``matrix``, ``translate``, ``scale``, ``rotate`` and ``lookat`` elements, composed in
document order as Mitsuba does (each one applied after the previous ones).

Radio materials map to raypath materials: ITU types to the ITU-R P.2040-3 materials
(``itu_<type>``) with the XML's thickness (Sionna's default 0.1 m if absent), and
``radio-material`` to a constant (eps_r, sigma) material.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from raypath.physics.materials import (DEFAULT_THICKNESS_M, ConstantMaterial,
                                       MaterialParameterError, SurfaceMaterial,
                                       UnknownMaterialError, get_material)
from raypath.simulator.errors import SceneError
from raypath.simulator.io.meshes import read_triangles
from raypath.simulator.scene.model import MeshObject

_SHAPE_TYPES = ("ply", "obj", "stl", "rectangle", "cube")


def load_mitsuba_objects(path: Path, progress=None) -> tuple[list[MeshObject], list[str]]:
    """Mesh objects (world coordinates, raypath materials) of a Mitsuba XML scene, and warnings."""
    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SceneError(f"cannot parse XML scene {path}: {exc}") from None
    if root.tag != "scene":
        raise SceneError(f"{path}: the root element is <{root.tag}>, not <scene>")
    defaults = {d.get("name"): d.get("value") for d in root.findall("default")}
    materials: dict[str, SurfaceMaterial] = {}
    for bsdf in root.findall("bsdf"):
        bid = bsdf.get("id")
        if bid:
            materials[bid] = _material(bsdf, defaults, path)
    shapes = root.findall("shape")
    objects: list[MeshObject] = []
    notes: list[str] = []
    seen: dict[str, int] = {}
    for k, shape in enumerate(shapes):
        kind = shape.get("type")
        sid = shape.get("id") or f"shape_{k}"
        name = sid.removeprefix("mesh-")
        if name in seen:
            seen[name] += 1
            name = f"{name}#{seen[name]}"
        else:
            seen[name] = 0
        if kind not in _SHAPE_TYPES:
            raise SceneError(f"{path}: shape {sid!r} has type {kind!r}; supported: "
                             f"{', '.join(_SHAPE_TYPES)}")
        material = _shape_material(shape, materials, defaults, path, sid)
        transform = _transform(shape.find("transform[@name='to_world']"), defaults, path)
        if kind in ("ply", "obj", "stl"):
            fname = _value(shape, "string", "filename", defaults)
            if fname is None:
                raise SceneError(f"{path}: shape {sid!r} has no filename")
            mesh_path = (path.parent / fname).resolve()
            parts = read_triangles(mesh_path)
            v = np.concatenate([p[1] for p in parts])
            offsets = np.cumsum([0] + [len(p[1]) for p in parts[:-1]])
            t = np.concatenate([p[2] + o for p, o in zip(parts, offsets)])
        elif kind == "rectangle":
            v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64)
            t = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
        else:  # cube
            from raypath.simulator.scene.shapes import box_mesh
            v, t = box_mesh(np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]))
        v = v @ transform[:3, :3].T + transform[:3, 3]
        if np.linalg.det(transform[:3, :3]) < 0:
            t = t[:, [0, 2, 1]]  # a mirroring transform reverses the winding
        objects.append(MeshObject(name=name, vertices=v, triangles=t, material=material))
        if progress:
            progress(f"reading {name}", (k + 1) / len(shapes))
    if not objects:
        raise SceneError(f"{path}: the scene has no shapes")
    return objects, notes


def _substitute(text: str | None, defaults: dict) -> str | None:
    if text is None:
        return None
    return re.sub(r"\$(\w+)", lambda m: str(defaults.get(m.group(1), m.group(0))), text)


def _value(element: ET.Element, tag: str, name: str, defaults: dict) -> str | None:
    child = element.find(f"{tag}[@name='{name}']")
    return None if child is None else _substitute(child.get("value"), defaults)


def _float(element: ET.Element, name: str, defaults: dict, path: Path) -> float | None:
    text = _value(element, "float", name, defaults)
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise SceneError(f"{path}: {name}={text!r} is not a number") from None


def _material(bsdf: ET.Element, defaults: dict, path: Path) -> SurfaceMaterial:
    kind = bsdf.get("type")
    bid = bsdf.get("id", "?")
    if kind == "twosided":
        inner = bsdf.find("bsdf")
        if inner is None:
            raise SceneError(f"{path}: twosided bsdf {bid!r} has no nested bsdf")
        inner.set("id", bid)
        return _material(inner, defaults, path)
    thickness = _float(bsdf, "thickness", defaults, path)
    thickness = DEFAULT_THICKNESS_M if thickness is None else thickness
    try:
        if kind == "itu-radio-material":
            itu_type = _value(bsdf, "string", "type", defaults)
            if itu_type is None:
                raise SceneError(f"{path}: itu-radio-material {bid!r} has no type")
            return get_material(f"itu_{itu_type}", thickness_m=thickness)
        if kind == "radio-material":
            eps = _float(bsdf, "relative_permittivity", defaults, path)
            sigma = _float(bsdf, "conductivity", defaults, path)
            return ConstantMaterial(name=bid.removeprefix("mat-"),
                                    relative_permittivity=1.0 if eps is None else eps,
                                    conductivity_s_per_m=0.0 if sigma is None else sigma,
                                    thickness_m=thickness)
    except (UnknownMaterialError, MaterialParameterError) as exc:
        raise SceneError(f"{path}: bsdf {bid!r}: {exc}") from None
    raise SceneError(f"{path}: bsdf {bid!r} has type {kind!r}; supported: itu-radio-material, "
                     f"radio-material (optionally inside twosided)")


def _shape_material(shape: ET.Element, materials: dict, defaults: dict, path: Path,
                    sid: str) -> SurfaceMaterial:
    ref = shape.find("ref")
    if ref is not None:
        rid = ref.get("id")
        if rid not in materials:
            raise SceneError(f"{path}: shape {sid!r} refers to unknown bsdf {rid!r}; "
                             f"defined: {', '.join(sorted(materials)) or 'none'}")
        return materials[rid]
    nested = shape.find("bsdf")
    if nested is not None:
        return _material(nested, defaults, path)
    raise SceneError(f"{path}: shape {sid!r} has no radio material")


def _numbers(text: str | None, path: Path) -> list[float]:
    try:
        return [float(x) for x in re.split(r"[,\s]+", (text or "").strip()) if x]
    except ValueError:
        raise SceneError(f"{path}: bad numbers in transform: {text!r}") from None


def _xyz(el: ET.Element, defaults: dict, path: Path, default: float) -> np.ndarray:
    if el.get("value") is not None:
        vals = _numbers(_substitute(el.get("value"), defaults), path)
        return np.array(vals * 3 if len(vals) == 1 else vals, dtype=np.float64)
    return np.array([float(_substitute(el.get(c), defaults) or default) for c in "xyz"])


def _transform(element: ET.Element | None, defaults: dict, path: Path) -> np.ndarray:
    """4x4 world transform; children composed in document order (later ones applied last)."""
    m = np.eye(4)
    if element is None:
        return m
    for child in element:
        step = np.eye(4)
        if child.tag == "matrix":
            vals = _numbers(_substitute(child.get("value"), defaults), path)
            if len(vals) == 16:
                step = np.array(vals).reshape(4, 4)
            elif len(vals) == 9:
                step[:3, :3] = np.array(vals).reshape(3, 3)
            else:
                raise SceneError(f"{path}: matrix needs 9 or 16 numbers, got {len(vals)}")
        elif child.tag == "translate":
            step[:3, 3] = _xyz(child, defaults, path, 0.0)
        elif child.tag == "scale":
            step[:3, :3] = np.diag(_xyz(child, defaults, path, 1.0))
        elif child.tag == "rotate":
            if child.get("axis") is not None:
                axis = np.array(_numbers(child.get("axis"), path))
            else:
                axis = np.array([float(child.get(c, 0)) for c in "xyz"])
            angle = np.radians(float(_substitute(child.get("angle"), defaults) or 0.0))
            step[:3, :3] = _rotation(axis, angle)
        elif child.tag == "lookat":
            origin = np.array(_numbers(child.get("origin"), path))
            target = np.array(_numbers(child.get("target"), path))
            up = np.array(_numbers(child.get("up", "0 0 1"), path))
            fwd = target - origin
            fwd /= np.linalg.norm(fwd)
            left = np.cross(up, fwd)
            left /= np.linalg.norm(left)
            step[:3, :3] = np.stack([left, np.cross(fwd, left), fwd], axis=1)
            step[:3, 3] = origin
        else:
            raise SceneError(f"{path}: unsupported transform element <{child.tag}>")
        m = step @ m
    return m


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    n = np.linalg.norm(axis)
    if n == 0:
        return np.eye(3)
    x, y, z = axis / n
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])
