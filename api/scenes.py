"""Scene registration for the service: uploads parsed as data, shipped and Sionna names.

An uploaded scene is stored under a name the server chooses (its content hash and
the declared format), never under a name taken from the request, and YAML/JSON
uploads may only use inline primitives (boxes, quads): a ``mesh:`` entry would be
a file path chosen by the client and is refused.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from raypath.simulator.errors import SceneError
from raypath.simulator.io.meshes import MESH_SUFFIXES
from raypath.simulator.io.scene_file import SCENE_FILE_SUFFIXES, read_description
from raypath.simulator.io.scenes import load_scene, shipped_scenes
from raypath.simulator.scene.model import Scene

UPLOAD_FORMATS = tuple(s.lstrip(".") for s in MESH_SUFFIXES + SCENE_FILE_SUFFIXES + (".xml",)
                       if s not in (".xml", ".gltf"))
"""Formats accepted as uploads (self-contained files: no XML or glTF, which reference others)."""


def load_upload(data: bytes, fmt: str, folder: Path) -> tuple[Scene, Path]:
    """Build a scene from uploaded bytes; store the file as ``<content hash>.<fmt>``.

    Nothing is stored when the upload is invalid (``SceneError``).
    """
    fmt = fmt.lower().lstrip(".")
    if fmt not in UPLOAD_FORMATS:
        raise SceneError(f"unsupported upload format {fmt!r}; supported: {', '.join(UPLOAD_FORMATS)}")
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".upload-") as tmp:
        path = Path(tmp) / f"upload.{fmt}"
        path.write_bytes(data)
        if f".{fmt}" in SCENE_FILE_SUFFIXES:
            description = read_description(path)
            if any(isinstance(o, dict) and "mesh" in o for o in description.get("objects") or []):
                raise SceneError("uploaded scene descriptions may not reference mesh files; "
                                 "upload the mesh itself or use boxes and quads")
        scene = load_scene(path)
        final = folder / f"{scene.content_hash}.{fmt}"
        if not final.exists():
            path.replace(final)
    return scene, final


def resolve_reference(ref: str, stored: dict | None) -> str:
    """What ``load_scene`` should open for a request's ``scene`` field."""
    if stored is not None:
        return stored["file"] or stored["source"]
    if ref.startswith("sionna:") or ref in shipped_scenes():
        return ref
    raise SceneError(f"unknown scene {ref!r}: give a scene id from POST /v1/scenes, a shipped "
                     f"scene ({', '.join(shipped_scenes())}) or sionna:NAME")
