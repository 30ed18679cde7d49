"""Batch job files: schema, validation and sweep expansion.

A job file (YAML or JSON) is a mapping with a top-level ``jobs`` list. Each entry::

    - name: led-sweep            # optional; default "<kind>-<index>"
      kind: optical-ir           # optical-ir | cir | paths | coverage | tunnel | radar
      scene: barry1993_a         # file (relative to the job file), shipped name, sionna:NAME
      params:                    # the options of the kind's CLI command, without "--"
        paths: 20000             # ("max-reflections" or "max_reflections")
        seed: 1
      tiles: 4                   # optional (coverage, optical-ir): split into 4 tasks
      sweep:                     # optional: lists of values, expanded into jobs
        mode: product            # product (default: every combination) or zip
        params:
          receiver: ["{position: [1, 1, 0]}", "{position: [2, 2, 0]}"]
          bounces: [3, 5]

Any parameter, ``scene`` included, may be swept. Values are what the CLI takes:
numbers, strings, booleans (flags), lists of three numbers for positions (written
``x,y,z``), and lists of strings for repeatable options (``rx``, ``source``, ...).
Errors name the job (index and name) and the field, with the closest known name.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from raypath.physics.keys import unknown_key_message
from raypath.simulator.errors import RaypathError

ENTRY_KEYS = ("name", "kind", "scene", "params", "sweep", "tiles")
TILED_KINDS = ("coverage", "optical-ir")
"""Kinds whose one job may be split into ``tiles`` tasks: a map into bands of grid rows
(joined bit for bit), a Monte-Carlo run into batches of its paths (merged as independent
runs; identical for a given seed and number of tiles)."""
SWEEP_KEYS = ("mode", "params")
MAX_JOBS = 100_000
"""Most jobs one file may expand to."""


class JobFileError(RaypathError):
    """A job file that cannot be run (the message names the job and the field)."""


@dataclass(frozen=True)
class JobSpec:
    """One concrete job: its kind, scene and CLI parameters (no lists left to sweep)."""

    name: str
    kind: str
    scene: str
    params: dict[str, Any] = field(default_factory=dict)
    index: int = 0
    """Position of the entry in the file (jobs of one sweep share it)."""
    tiles: int = 1
    """Tasks the job is split into (:data:`TILED_KINDS`)."""

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "scene": self.scene,
                "params": self.params, "tiles": self.tiles}


def read_job_file(path: str | Path) -> list[dict[str, Any]]:
    """The ``jobs`` entries of a YAML or JSON job file (JobFileError when unreadable)."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise JobFileError(f"{path}: cannot read the job file ({exc})") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        raise JobFileError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'YAML'}: "
                           f"{' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise JobFileError(f"{path}: expected a mapping with a top-level 'jobs' list")
    message = unknown_key_message(data, ("jobs",), f"{path}")
    if message:
        raise JobFileError(message)
    if "jobs" not in data:
        raise JobFileError(f"{path}: expected a mapping with a top-level 'jobs' list")
    if not isinstance(data["jobs"], list) or not data["jobs"]:
        raise JobFileError(f"{path}: 'jobs' must be a non-empty list")
    return data["jobs"]


def _label(index: int, entry: Any) -> str:
    name = entry.get("name") if isinstance(entry, dict) else None
    return f"jobs[{index}]" + (f" ({name!r})" if name else "")


def normalise_name(key: str) -> str:
    """``max-reflections`` and ``max_reflections`` both name option ``--max-reflections``."""
    return str(key).strip().lstrip("-").replace("_", "-")


def expand(entries: list[Any], options: Mapping[str, Mapping[str, str]],
           base_dir: Path | None = None) -> list[JobSpec]:
    """Validate the entries and expand their sweeps into concrete jobs.

    ``options`` maps each kind to ``{option name: kind of value}`` where the kind is
    "flag" (``--x/--no-x``), "switch" (``--x``), "multiple" or "value" (from the kind's
    CLI command). Scene paths are made
    relative to ``base_dir`` (the job file's folder) when they name a file there.
    """
    jobs: list[JobSpec] = []
    names: set[str] = set()
    for index, entry in enumerate(entries):
        where = _label(index, entry)
        if not isinstance(entry, dict):
            raise JobFileError(f"{where}: must be a mapping with kind, scene and params")
        message = unknown_key_message(entry, ENTRY_KEYS, where)
        if message:
            raise JobFileError(message)
        kind = entry.get("kind")
        if kind not in options:
            raise JobFileError(f"{where}: kind {kind!r} is not one of {', '.join(options)}")
        allowed = options[kind]
        params = _params(entry.get("params") or {}, allowed, where, "params")
        sweep = entry.get("sweep") or {}
        if not isinstance(sweep, dict):
            raise JobFileError(f"{where}: sweep must be a mapping with mode and params")
        message = unknown_key_message(sweep, SWEEP_KEYS, f"{where}.sweep")
        if message:
            raise JobFileError(message)
        mode = sweep.get("mode", "product")
        if mode not in ("product", "zip"):
            raise JobFileError(f"{where}.sweep.mode: {mode!r} is not product or zip")
        swept = sweep.get("params") or {}
        if not isinstance(swept, dict):
            raise JobFileError(f"{where}.sweep.params: must be a mapping of lists")
        axes: dict[str, list] = {}
        for key, values in swept.items():
            name = "scene" if key == "scene" else _option(key, allowed, where, "sweep.params")
            if not isinstance(values, list) or not values:
                raise JobFileError(f"{where}.sweep.params.{key}: must be a non-empty list of "
                                   f"values")
            if name in params or (name == "scene" and "scene" in entry):
                raise JobFileError(f"{where}.sweep.params.{key}: also given outside the sweep")
            axes[name] = [_value(v, allowed.get(name, "value"), where, f"sweep.params.{key}")
                          for v in values]
        if "scene" not in entry and "scene" not in axes:
            raise JobFileError(f"{where}: no scene (give scene: FILE, a shipped name or "
                               f"sionna:NAME)")
        tiles = entry.get("tiles", 1)
        if not isinstance(tiles, int) or isinstance(tiles, bool) or not 1 <= tiles <= 4096:
            raise JobFileError(f"{where}.tiles: {tiles!r} must be an integer from 1 to 4096")
        if tiles > 1 and kind not in TILED_KINDS:
            raise JobFileError(f"{where}.tiles: only {', '.join(TILED_KINDS)} jobs split into "
                               f"tiles")
        combos = _combinations(axes, mode, where)
        base_name = str(entry.get("name") or f"{kind}-{index}")
        for k, combo in enumerate(combos):
            scene = str(combo.pop("scene", entry.get("scene")))
            name = base_name if len(combos) == 1 else f"{base_name}-{k}"
            if name in names:
                raise JobFileError(f"{where}: job name {name!r} is used twice")
            names.add(name)
            jobs.append(JobSpec(name, kind, _scene(scene, base_dir), {**params, **combo}, index,
                                tiles))
            if len(jobs) > MAX_JOBS:
                raise JobFileError(f"the job file expands to more than {MAX_JOBS:,} jobs")
    return jobs


def _combinations(axes: dict[str, list], mode: str, where: str) -> list[dict[str, Any]]:
    if not axes:
        return [{}]
    keys = list(axes)
    if mode == "zip":
        lengths = {len(axes[k]) for k in keys}
        if len(lengths) > 1:
            raise JobFileError(f"{where}.sweep: zip needs lists of one length, got "
                               + ", ".join(f"{k}: {len(axes[k])}" for k in keys))
        rows = zip(*(axes[k] for k in keys))
    else:
        total = 1
        for k in keys:
            total *= len(axes[k])
        if total > MAX_JOBS:
            raise JobFileError(f"{where}.sweep: the product has {total:,} jobs, over "
                               f"{MAX_JOBS:,}")
        rows = itertools.product(*(axes[k] for k in keys))
    return [dict(zip(keys, row)) for row in rows]


def _option(key: str, allowed: Mapping[str, str], where: str, section: str) -> str:
    name = normalise_name(key)
    if name not in allowed:
        message = unknown_key_message({name: None}, allowed, f"{where}.{section}")
        raise JobFileError(message or f"{where}.{section}: unknown parameter {key!r}")
    return name


def _params(params: Any, allowed: Mapping[str, str], where: str, section: str) -> dict:
    if not isinstance(params, dict):
        raise JobFileError(f"{where}.{section}: must be a mapping of CLI options")
    out = {}
    for key, value in params.items():
        name = _option(key, allowed, where, section)
        out[name] = _value(value, allowed[name], where, f"{section}.{key}")
    return out


def _value(value: Any, kind: str, where: str, field_name: str) -> Any:
    """A parameter value checked against its option's kind."""
    if kind in ("flag", "switch"):
        if not isinstance(value, bool):
            raise JobFileError(f"{where}.{field_name}: {value!r} must be true or false")
        return value
    if kind == "multiple":
        items = value if isinstance(value, list) and not _is_vector(value) else [value]
        return [_scalar(v, where, field_name) for v in items]
    return _scalar(value, where, field_name)


def _is_vector(value: list) -> bool:
    return bool(value) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               for v in value)


def _scalar(value: Any, where: str, field_name: str) -> Any:
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, list) and _is_vector(value):
        return list(value)
    if isinstance(value, dict):
        return dict(value)  # a mapping option (--source, --receiver): passed as JSON
    raise JobFileError(f"{where}.{field_name}: {value!r} is not a number, string, list of "
                       f"numbers or mapping")


def _scene(scene: str, base_dir: Path | None) -> str:
    if base_dir is None or scene.startswith("sionna:"):
        return scene
    candidate = (base_dir / scene)
    return str(candidate.resolve()) if candidate.is_file() else scene


def to_argv(spec: JobSpec, options: Mapping[str, str]) -> list[str]:
    """The CLI arguments of a job (scene first, then ``--option value`` pairs)."""
    argv = [spec.scene]
    for name, value in sorted(spec.params.items()):
        kind = options.get(name, "value")
        if kind in ("flag", "switch"):
            if value or kind == "flag":  # a switch has no --no- form: off is its default
                argv.append(f"--{name}" if value else f"--no-{name}")
            continue
        for item in (value if kind == "multiple" else [value]):
            argv.append(f"--{name}={_text(item)}")
    return argv


def _text(value: Any) -> str:
    if isinstance(value, dict):
        return json.dumps(value)
    if isinstance(value, list):
        return ",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)
