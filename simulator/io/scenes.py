"""Scene loaders and result writers: the only place where raypath reads or writes files.

:func:`load_scene` accepts a file path, the name of a scene shipped in ``scenes/``
(e.g. ``office``) or ``sionna:NAME`` for a scene inside the installed sionna-rt
package (e.g. ``sionna:simple_street_canyon``), and dispatches on the suffix:
``.xml`` Mitsuba/Sionna scenes, ``.yaml``/``.yml``/``.json`` raypath scene
descriptions, and PLY/OBJ/STL/GLB/glTF/OFF meshes.
"""

from __future__ import annotations

import importlib.resources
import importlib.util
import os
import threading
from pathlib import Path

from raypath.simulator.errors import SceneError
from raypath.simulator.io.meshes import MESH_SUFFIXES, load_mesh_objects
from raypath.simulator.io.mitsuba import load_mitsuba_objects
from raypath.simulator.io.scene_file import (SCENE_FILE_SUFFIXES, load_description_objects,
                                             read_description)
from raypath.simulator.scene.model import Progress, Scene, SceneLimits, build_scene

SCENES_DIR = Path(os.environ.get("RAYPATH_SCENES_DIR",
                                 str(importlib.resources.files("raypath.scenes"))))
"""Folder of the shipped scenes, package data of ``raypath.scenes`` (override with the
RAYPATH_SCENES_DIR environment variable)."""

SUPPORTED_SUFFIXES = (".xml",) + SCENE_FILE_SUFFIXES + MESH_SUFFIXES


def shipped_scenes() -> list[str]:
    """Names of the scenes shipped in ``scenes/``."""
    if not SCENES_DIR.is_dir():
        return []
    return sorted(p.stem for p in SCENES_DIR.iterdir() if p.suffix in SCENE_FILE_SUFFIXES)


def sionna_scene_dir() -> Path:
    """Folder of the scenes inside the installed sionna-rt package (not imported)."""
    spec = importlib.util.find_spec("sionna")
    if spec is None or not spec.submodule_search_locations:
        raise SceneError("sionna-rt is not installed: `sionna:NAME` scenes need the validation "
                         "extra (pip install 'raypath[validation]')")
    folder = Path(list(spec.submodule_search_locations)[0]) / "rt" / "scenes"
    if not folder.is_dir():
        raise SceneError(f"the installed sionna package has no rt/scenes folder ({folder})")
    return folder


def resolve_scene(spec: str | os.PathLike) -> Path:
    """The file a scene argument names: ``sionna:NAME``, a shipped name, or a path."""
    text = str(spec)
    if text.startswith("sionna:"):
        name = text.removeprefix("sionna:")
        folder = sionna_scene_dir()
        path = folder / name / f"{name}.xml"
        if not path.is_file():
            known = sorted(p.name for p in folder.iterdir() if (p / f"{p.name}.xml").is_file())
            raise SceneError(f"sionna-rt ships no scene {name!r}; it ships: {', '.join(known)}")
        return path
    path = Path(text)
    if path.exists():
        return path
    if "/" not in text and "\\" not in text:
        for suffix in SCENE_FILE_SUFFIXES:
            candidate = SCENES_DIR / f"{text}{suffix}"
            if candidate.is_file():
                return candidate
    shipped = ", ".join(shipped_scenes()) or "none"
    raise SceneError(f"scene not found: {text!r} is neither a file nor a shipped scene "
                     f"(shipped: {shipped}; or use sionna:NAME)")


def load_scene(spec: str | os.PathLike, *, progress: Progress | None = None,
               limits: SceneLimits = SceneLimits()) -> Scene:
    """Load and build a scene from a path, a shipped name or ``sionna:NAME``.

    Raises
    ------
    SceneError
        With a one-line message for every kind of bad input (missing file,
        unsupported format, unknown material, broken geometry, sizes over ``limits``).
    """
    path = resolve_scene(spec)
    if _REMEMBERED is not None:
        key = _memo_key(path, limits)
        with _REMEMBERED_LOCK:
            if key in _REMEMBERED:
                return _REMEMBERED[key]
        scene = _load(path, progress, limits)
        with _REMEMBERED_LOCK:
            _REMEMBERED[key] = scene
            while len(_REMEMBERED) > _REMEMBERED_LIMIT[0]:
                _REMEMBERED.pop(next(iter(_REMEMBERED)))
        return scene
    return _load(path, progress, limits)


_REMEMBERED: dict | None = None
_REMEMBERED_LIMIT = [8]
_REMEMBERED_LOCK = threading.Lock()


def remember_scenes(limit: int = 8) -> None:
    """From now on, this process keeps the ``limit`` most recently loaded scenes, with the
    structures built on them (faces, wedges, ray caster, ...), and serves a later
    :func:`load_scene` of the same unchanged file from memory (batch workers)."""
    global _REMEMBERED
    _REMEMBERED_LIMIT[0] = max(1, int(limit))
    if _REMEMBERED is None:
        _REMEMBERED = {}


def _memo_key(path: Path, limits: SceneLimits) -> tuple:
    stat = path.stat()
    return str(path.resolve()), stat.st_mtime_ns, stat.st_size, limits


def _load(path: Path, progress: Progress | None, limits: SceneLimits) -> Scene:
    read_progress = build_progress = None
    if progress is not None:  # reading takes the first half of the bar, building the second
        read_progress = lambda stage, f: progress(stage, 0.5 * f)  # noqa: E731
        build_progress = lambda stage, f: progress(stage, 0.5 + 0.5 * f)  # noqa: E731
    suffix = path.suffix.lower()
    name = path.stem
    devices: dict = {}
    if suffix == ".xml":
        objects, notes = load_mitsuba_objects(path, progress=read_progress)
    elif suffix in SCENE_FILE_SUFFIXES:
        data = read_description(path)
        name = str(data.get("name", name))
        objects, devices, notes = load_description_objects(path, data)
    elif suffix in MESH_SUFFIXES:
        objects, notes = load_mesh_objects(path)
    else:
        raise SceneError(f"unsupported scene format {path.suffix!r} ({path}); supported: "
                         f"{', '.join(SUPPORTED_SUFFIXES)}")
    return build_scene(name, objects, transmitters=devices.get("transmitters", ()),
                       receivers=devices.get("receivers", ()), extras=devices.get("extras"),
                       warnings=notes, limits=limits, progress=build_progress)
