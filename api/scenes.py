"""Scene registration for the service: uploads parsed as data, shipped and Sionna names.

No file is opened because a request named it:

- a shipped name must be one of the package's scene index (:func:`shipped_scenes`),
  and is loaded from the package's own folder;
- ``sionna:NAME`` must be one of the scene names the installed sionna-rt ships
  (letters, digits, ``_`` and ``-``: no path separators, no dots), checked against
  the listing of that package's scene folder before anything is opened;
- everything else is an upload, stored under a name the server chooses (its id and
  the declared format). YAML/JSON uploads may only use inline primitives (boxes,
  quads): a ``mesh:`` entry would be a file path chosen by the client and is refused.

The heavy part (:func:`register_upload`, :func:`register_named`: parsing, building,
the footprint, the tree-growth statistic of :mod:`raypath.simulator.paths.cost_model`) runs in a limited worker process (:meth:`WorkerPool.call`).

A scene's id covers every byte that affects a result: for an upload, the SHA-256 of
its format and bytes (geometry, materials, devices, the optical block); for a named
scene, of its name, its file and the geometry hash. Identical uploads share one id;
different files never do.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

from raypath.simulator.errors import SceneError
from raypath.simulator.io.meshes import MESH_SUFFIXES
from raypath.simulator.io.scene_file import SCENE_FILE_SUFFIXES, read_description
from raypath.simulator.io.scenes import SCENES_DIR, load_scene, shipped_scenes, sionna_scene_dir
from raypath.simulator.paths.cost_model import measure_branching

UPLOAD_FORMATS = tuple(s.lstrip(".") for s in MESH_SUFFIXES + SCENE_FILE_SUFFIXES + (".xml",)
                       if s not in (".xml", ".gltf"))
"""Formats accepted as uploads (self-contained files: no XML or glTF, which reference others)."""

_SIONNA_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_-]{0,99}$")
_ID = re.compile(r"^[0-9a-f]{64}$")
FOOTPRINT_TRIANGLES = 20_000
"""Most roof triangles a stored footprint keeps."""


def is_scene_id(ref: str) -> bool:
    return bool(_ID.match(ref))


def sionna_scene_names() -> list[str]:
    """Scene names the installed sionna-rt ships ([] when it is not installed)."""
    try:
        folder = sionna_scene_dir()
    except SceneError:
        return []
    return sorted(p.name for p in folder.iterdir() if (p / f"{p.name}.xml").is_file())


def named_scene_path(ref: str) -> Path:
    """The package file behind a shipped name or ``sionna:NAME``; SceneError for any
    other text. Checks the text against the names before touching a file by it."""
    if ref.startswith("sionna:"):
        name = ref.removeprefix("sionna:")
        if not _SIONNA_NAME.match(name):
            raise SceneError(f"sionna:NAME takes a scene name of letters, digits, '_' and '-', "
                             f"not a path (got {ref[:80]!r})")
        known = sionna_scene_names()
        if name not in known:
            raise SceneError(f"sionna-rt ships no scene {name!r}"
                             + (f"; it ships: {', '.join(known)}" if known
                                else " (sionna-rt is not installed on the server)"))
        return sionna_scene_dir() / name / f"{name}.xml"
    if ref in shipped_scenes():
        for suffix in SCENE_FILE_SUFFIXES:
            path = SCENES_DIR / f"{ref}{suffix}"
            if path.is_file():
                return path
    raise SceneError(f"unknown scene {ref[:80]!r}: give a scene id from POST /v1/scenes, a "
                     f"shipped scene ({', '.join(shipped_scenes())}) or sionna:NAME")


def scene_record(scene, scene_id: str, source: str, file: str | None, size: int,
                 folder: Path) -> dict[str, Any]:
    """What the store keeps of a built scene; writes its footprint beside the files."""
    from raypath.simulator.io.coverage_io import footprint_polygons
    from raypath.simulator.io.files import write_atomic

    summary = scene.summary()
    info = {"id": scene_id, "name": scene.name, "source": source,
            "geometry_hash": scene.content_hash, "triangles": summary["triangles"],
            "faces": summary["faces"], "wedges": summary["wedges"],
            "bounds_m": summary["bounds_m"],
            "materials": [m["name"] for m in summary["materials"]],
            "warnings": summary["warnings"],
            "branching": measure_branching(scene).as_dict()}
    polys = footprint_polygons(scene, scene.bounds[0, 2] + 1e-6 * scene.scale)
    footprint = {"bounds_m": scene.bounds.tolist(),
                 "triangles": [[[round(float(x), 3), round(float(y), 3)] for x, y in p]
                               for p in polys[:FOOTPRINT_TRIANGLES]]}
    write_atomic(folder / f"{scene_id}.footprint.json", json.dumps(footprint).encode())
    return {"id": scene_id, "name": scene.name, "source": source, "file": file,
            "summary": info, "bytes": size}


def register_upload(incoming: str, fmt: str, folder: str) -> dict[str, Any]:
    """Parse an uploaded file (in a worker process) and store it as ``<id>.<fmt>``.

    ``incoming`` is the server's own temporary file of the body; it is moved or removed.
    Nothing is stored when the upload is invalid (``SceneError``).
    """
    incoming_path, folder_path = Path(incoming), Path(folder)
    try:
        return _register_upload(incoming_path, fmt.lower().lstrip("."), folder_path)
    except SceneError as exc:  # the server's file names are not the client's business
        text = re.sub(r"\.incoming-[0-9a-f]+(\.\w+)?(: )?", "", str(exc))
        raise SceneError(text) from None
    finally:
        for leftover in incoming_path.parent.glob(f"{incoming_path.name}*"):
            leftover.unlink(missing_ok=True)


def _register_upload(incoming: Path, fmt: str, folder: Path) -> dict[str, Any]:
    if fmt not in UPLOAD_FORMATS:
        raise SceneError(f"unsupported upload format {fmt[:20]!r}; supported: "
                         f"{', '.join(UPLOAD_FORMATS)}")
    data = incoming.read_bytes()
    scene_id = hashlib.sha256(b"raypath-upload-v1\0" + fmt.encode() + b"\0" + data).hexdigest()
    staged = incoming.with_name(f"{incoming.name}.{fmt}")  # the loaders dispatch on suffix
    os.replace(incoming, staged)
    if f".{fmt}" in SCENE_FILE_SUFFIXES:
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            raise SceneError(f"a {fmt.upper()} scene must be UTF-8 text") from None
        description = read_description(staged)
        if not isinstance(description, dict):
            raise SceneError(f"a {fmt.upper()} scene must be a mapping")
        if any(isinstance(o, dict) and "mesh" in o for o in description.get("objects") or []):
            raise SceneError("uploaded scene descriptions may not reference mesh files; "
                             "upload the mesh itself or use boxes and quads")
    scene = load_scene(staged)
    final = folder / f"{scene_id}.{fmt}"
    record = scene_record(scene, scene_id, "upload", str(final), len(data), folder)
    os.replace(staged, final)
    return record


def register_named(ref: str, folder: str) -> dict[str, Any]:
    """Load a shipped or Sionna scene by name (in a worker process) and describe it."""
    path = named_scene_path(ref)
    scene = load_scene(path)
    h = hashlib.sha256(b"raypath-named-v1\0" + ref.encode() + b"\0"
                       + scene.content_hash.encode() + b"\0" + path.read_bytes())
    return scene_record(scene, h.hexdigest(), ref, str(path), 0, Path(folder))
