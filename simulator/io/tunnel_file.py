"""Tunnel descriptions (YAML or JSON) -> :class:`raypath.visibility.tunnel_geometry.Tunnel`.

Format (lengths in metres, angles in degrees)::

    name: tunnel_curved                     # optional, defaults to the file stem
    description: free text                  # optional
    tunnel:
      profile: {shape: rectangular, width: 4.0, height: 3.0}
      # or {shape: circular, radius: 2.0, floor_height: 0.5}   (floor_height optional)
      sections:
        - {kind: straight, length: 500}
        - {kind: curved, radius: 500, angle_deg: 30, turn: left}
      materials: {walls: itu_concrete, floor: itu_concrete, ceiling: itu_concrete}
      # each material: an ITU name, {eps_r: 5, sigma: 0.01}, or any form that
      # raypath.physics.materials.material_from_spec accepts; a single name or spec for all
    objects: [...]                          # optional: a facetted mesh of the same
                                            # tunnel for the mesh-based solvers

The axis starts at the origin along +x, the floor is at z = 0 and the
cross-section is centred on y = 0. ``floor_height`` is the height of the flat
floor above the lowest point of the circle (absent or 0: no floor). For a
circular profile the arch takes the ``walls`` material; ``ceiling`` is then not
used (a warning says so when it is given).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from raypath.physics.keys import unknown_key_message
from raypath.physics.materials import (MaterialParameterError, UnknownMaterialError,
                                       material_from_spec)
from raypath.simulator.errors import SceneError
from raypath.simulator.io.scene_file import SCENE_KEYS, read_description
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection,
                                                RectangularProfile, StraightSection, Tunnel,
                                                TunnelGeometryError, build_tunnel)

__all__ = ["load_tunnel", "tunnel_from_description", "resolve_tunnel"]

_ROLES = ("walls", "floor", "ceiling")


def resolve_tunnel(spec: str | os.PathLike) -> Path:
    """A tunnel file path, or the name of a shipped scene (``tunnel_straight_rect``)."""
    from raypath.simulator.io.scenes import SCENES_DIR

    path = Path(spec)
    if path.is_file():
        return path
    for suffix in (".yaml", ".yml", ".json"):
        candidate = SCENES_DIR / f"{spec}{suffix}"
        if candidate.is_file():
            return candidate
    shipped = sorted(p.stem for p in SCENES_DIR.glob("tunnel*.yaml")) if SCENES_DIR.is_dir() else []
    raise SceneError(f"tunnel file not found: {str(spec)!r} (shipped tunnels: "
                     f"{', '.join(shipped) or 'none'})")


def load_tunnel(spec: str | os.PathLike) -> tuple[Tunnel, dict[str, Any]]:
    """Load a tunnel description; returns the tunnel and ``{name, description, warnings}``.

    Raises :class:`raypath.simulator.errors.SceneError` with one line for any bad input.
    """
    path = resolve_tunnel(spec)
    data = read_description(path)
    info = {"name": str(data.get("name", path.stem)), "description": data.get("description", ""),
            "file": str(path),
            **{kind: [{"name": str(d.get("name", f"{kind[:2]}_{k}")), "position": d["position"]}
                      for k, d in enumerate(data.get(kind) or [])
                      if isinstance(d, dict) and "position" in d]
               for kind in ("transmitters", "receivers")}}
    tunnel, warnings = tunnel_from_description(data, where=str(path))
    info["warnings"] = warnings
    return tunnel, info


def _number(value: Any, what: str, where: str) -> float:
    if isinstance(value, bool):
        raise SceneError(f"{where}: {what} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: {what} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise SceneError(f"{where}: {what} must be finite, got {value!r}")
    return v


def _mapping(value: Any, what: str, where: str) -> dict:
    if not isinstance(value, dict):
        raise SceneError(f"{where}: {what} must be a mapping, got {value!r}")
    return value


def tunnel_from_description(data: dict[str, Any], where: str = "tunnel"
                            ) -> tuple[Tunnel, list[str]]:
    """Build a tunnel from a parsed description (the mapping holding ``tunnel:``)."""
    spec = _mapping(data.get("tunnel"), "'tunnel'", where)
    _only(data, set(SCENE_KEYS), "the file", where)
    _only(spec, {"profile", "sections", "materials"}, "tunnel", where)
    prof = _mapping(spec.get("profile"), "tunnel.profile", where)
    shape = prof.get("shape")
    warnings: list[str] = []
    if shape == "rectangular":
        _only(prof, {"shape", "width", "height"}, "tunnel.profile", where)
        profile = RectangularProfile(_number(prof.get("width"), "profile width", where),
                                     _number(prof.get("height"), "profile height", where))
    elif shape == "circular":
        _only(prof, {"shape", "radius", "floor_height"}, "tunnel.profile", where)
        profile = CircularProfile(_number(prof.get("radius"), "profile radius", where),
                                  _number(prof.get("floor_height", 0.0), "floor_height", where))
    else:
        raise SceneError(f"{where}: tunnel.profile.shape must be 'rectangular' or 'circular', "
                         f"got {shape!r}")
    secs = spec.get("sections")
    if not isinstance(secs, list) or not secs:
        raise SceneError(f"{where}: tunnel.sections must be a non-empty list")
    sections = []
    for k, s in enumerate(secs):
        s = _mapping(s, f"tunnel.sections[{k}]", where)
        kind = s.get("kind")
        if kind == "straight":
            _only(s, {"kind", "length"}, f"tunnel.sections[{k}]", where)
            sections.append(StraightSection(_number(s.get("length"), f"sections[{k}].length",
                                                    where)))
        elif kind == "curved":
            _only(s, {"kind", "radius", "angle_deg", "turn"}, f"tunnel.sections[{k}]", where)
            angle = _number(s.get("angle_deg"), f"sections[{k}].angle_deg", where)
            sections.append(CurvedSection(_number(s.get("radius"), f"sections[{k}].radius", where),
                                          float(np.radians(angle)), s.get("turn", "left")))
        else:
            raise SceneError(f"{where}: tunnel.sections[{k}].kind must be 'straight' or "
                             f"'curved', got {kind!r}")
    mats = spec.get("materials", "itu_concrete")
    if not isinstance(mats, dict) or "eps_r" in mats or "layers" in mats or "material" in mats:
        mats = {r: mats for r in _ROLES if r != "ceiling" or shape == "rectangular"}
    _only(mats, set(_ROLES), "tunnel.materials", where)
    materials = {}
    for role in _ROLES:
        if role not in mats:
            if role == "ceiling" and shape == "circular":
                continue
            if role == "floor" and shape == "circular" and not profile.floor_height:
                continue
            materials[role] = _material(mats.get("walls", "itu_concrete"), role, where)
            warnings.append(f"tunnel.materials: no {role!r}, using the walls material")
            continue
        materials[role] = _material(mats[role], role, where)
    if shape == "circular" and "ceiling" in mats:
        warnings.append("tunnel.materials.ceiling is not used by a circular profile "
                        "(the arch takes 'walls')")
    try:
        tunnel = build_tunnel(profile, sections, materials)
    except TunnelGeometryError as exc:
        raise SceneError(f"{where}: {exc}") from None
    return tunnel, warnings


def _only(spec: dict, allowed: set, what: str, where: str) -> None:
    message = unknown_key_message(spec, allowed, f"{where}: {what}")
    if message:
        raise SceneError(message)


def _material(spec: Any, role: str, where: str):
    try:
        return material_from_spec(spec, name=role if not isinstance(spec, str) else spec)
    except (UnknownMaterialError, MaterialParameterError) as exc:
        raise SceneError(f"{where}: tunnel.materials.{role}: {exc}") from None
