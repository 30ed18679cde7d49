"""Running a batch: content-addressed results, resume, summaries, reproducibility.

Each job's result folder is ``OUT/jobs/<name>-<key>`` where the key is the SHA-256
(first 16 hex digits) of its kind, parameters, seed, the bytes of its scene files and
the raypath version. A worker computes a job in its own temporary folder and returns
the files; the driver writes them into ``OUT/.staging`` and renames the folder into
place, with ``job.json`` (the job, its outcome and the SHA-256 of every file) inside.
So a result folder is complete or absent: a re-run skips jobs whose folder and file
hashes check out, and redoes the rest (missing, truncated or edited files).

Monte-Carlo jobs without a seed get one derived from their key (recorded, so a
re-run reproduces them); the solvers split it with numpy's ``SeedSequence``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import platform
import shutil
import subprocess
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from raypath.simulator.io.files import json_bytes, write_atomic
from raypath.simulator.jobs.executors import Executor, Outcome
from raypath.simulator.jobs.spec import JobSpec
from raypath.simulator.version import raypath_version

SEEDED_KINDS = ("optical-ir",)
"""Kinds whose result depends on a random seed."""
SEED_SCHEME = "numpy.random.SeedSequence(seed); per-start-device streams spawned from it"
HEADLINES = ("received_power_w", "mean_path_gain_db", "rms_delay_spread_s", "error_estimate")
SUMMARY_COLUMNS = ("name", "kind", "scene", "status", "seconds", *HEADLINES, "folder", "error")


@dataclass
class JobRecord:
    """One job of a batch as the summary reports it."""

    spec: JobSpec
    key: str
    folder: Path
    status: str = "pending"
    seconds: float | None = None
    figures: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    scene_hash: str = ""

    def row(self) -> dict[str, Any]:
        return {"name": self.spec.name, "kind": self.spec.kind, "scene": self.spec.scene,
                "status": self.status, "seconds": self.seconds,
                **{k: self.figures.get(k) for k in HEADLINES},
                "folder": str(self.folder), "error": self.error}


def git_commit() -> str | None:
    """The commit of the source tree raypath runs from, when it is a git checkout."""
    here = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def scene_files(scene: str) -> tuple[str, dict[str, bytes] | None]:
    """The identity hash of a job's scene and, for a file, the files that make it
    (the file and the meshes a description references, by relative path); named
    scenes (shipped, ``sionna:``) are found on every worker, so they ship nothing."""
    from raypath.simulator.errors import SceneError
    from raypath.simulator.io.scenes import resolve_scene

    path = Path(scene)
    named = scene.startswith("sionna:") or not path.exists()
    try:
        resolved = resolve_scene(scene)
    except SceneError:
        return hashlib.sha256(f"missing:{scene}".encode()).hexdigest(), None
    files = {resolved.name: resolved.read_bytes()}
    if resolved.suffix.lower() in (".yaml", ".yml", ".json"):
        files.update(_referenced_meshes(resolved))
    h = hashlib.sha256(b"raypath-batch-scene-v1\0" + (scene.encode() if named else b""))
    for name in sorted(files):
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return h.hexdigest(), (None if named else files)


def _referenced_meshes(path: Path) -> dict[str, bytes]:
    from raypath.simulator.errors import SceneError
    from raypath.simulator.io.scene_file import read_description

    try:
        description = read_description(path)
    except SceneError:
        return {}
    out = {}
    for obj in description.get("objects") or []:
        mesh = obj.get("mesh") if isinstance(obj, dict) else None
        if isinstance(mesh, str) and not Path(mesh).is_absolute():
            target = path.parent / mesh
            if target.is_file():
                out[mesh] = target.read_bytes()
    return out


def job_key(spec: JobSpec, scene_hash: str, version: str) -> str:
    text = json.dumps({"kind": spec.kind, "params": spec.params, "scene": scene_hash,
                       "version": version}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def with_seed(spec: JobSpec, scene_hash: str, version: str) -> JobSpec:
    """``spec`` with a seed derived from its key when its kind is random and it has none."""
    if spec.kind not in SEEDED_KINDS or "seed" in spec.params:
        return spec
    seed = int(job_key(spec, scene_hash, version), 16) % 2 ** 32
    return JobSpec(spec.name, spec.kind, spec.scene, {**spec.params, "seed": seed}, spec.index,
                   spec.tiles)


def is_complete(folder: Path, key: str) -> bool:
    """Whether ``folder`` holds the complete result of the job with ``key``."""
    try:
        record = json.loads((folder / "job.json").read_text())
    except (OSError, ValueError):
        return False
    if record.get("key") != key or record.get("status") != "done":
        return False
    for name, digest in (record.get("files") or {}).items():
        try:
            if hashlib.sha256((folder / name).read_bytes()).hexdigest() != digest:
                return False
        except OSError:
            return False
    return True


def publish(out: Path, folder: Path, files: dict[str, bytes], record: dict[str, Any]) -> None:
    """Write a job's files and ``job.json`` into a staging folder, then rename it to
    ``folder`` (replacing an incomplete one)."""
    staging = out / ".staging" / f"{folder.name}.{uuid.uuid4().hex[:8]}"
    staging.mkdir(parents=True)
    try:
        digests = {}
        for name, data in files.items():
            write_atomic(staging / name, data)
            digests[name] = hashlib.sha256(data).hexdigest()
        write_atomic(staging / "job.json", json_bytes({**record, "files": digests}))
        if folder.exists():
            shutil.rmtree(folder)
        folder.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging, folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def headline(summary: dict[str, Any], files: dict[str, bytes] | None = None) -> dict[str, Any]:
    """Received power [W], mean path gain [dB], RMS delay spread [s] and an error
    estimate from a command's ``summary.json`` (means over its links); a tunnel's mean
    path gain comes from its ``axis_power.csv`` (power mean over the receivers)."""
    found: dict[str, list[float]] = {}

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                    found.setdefault(k, []).append(float(v))
                else:
                    walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk({k: v for k, v in summary.items() if k not in ("metadata", "solver", "files")})

    def mean(*keys):
        for k in keys:
            if found.get(k):
                return sum(found[k]) / len(found[k])
        return None

    gain_db = mean("mean_path_gain_db", "path_gain_db", "median")
    axis = (files or {}).get("axis_power.csv")
    if gain_db is None and axis:
        rows = [line.split(",") for line in axis.decode().splitlines()[1:] if line]
        gains = [10 ** (float(r[1]) / 10) for r in rows if math.isfinite(float(r[1]))]
        gain_db = 10 * math.log10(sum(gains) / len(gains)) if gains else None
    return {"received_power_w": mean("total_power_w", "received_power_w"),
            "mean_path_gain_db": gain_db,
            "rms_delay_spread_s": mean("rms_delay_spread_s"),
            "error_estimate": mean("dc_gain_stderr", "completeness")}


def reproducibility(executor: Executor, jobs_file: str | None) -> dict[str, Any]:
    return {"raypath_version": raypath_version(), "git_commit": git_commit(),
            "python": platform.python_version(), "machine": platform.machine(),
            "cpu_count": os.cpu_count(), "seed_scheme": SEED_SCHEME,
            "jobs_file": jobs_file, **executor.describe()}


def run_batch(specs: list[JobSpec], out: Path, fn: Callable, argv_of: Callable[[JobSpec], list],
              executor: Executor, jobs_file: str | None = None,
              on_update: Callable[[JobRecord, int, int], None] | None = None,
              combine: Callable[[JobSpec, list[dict]], dict] | None = None) -> list[JobRecord]:
    """Run every job not already complete under ``out``; write ``summary.csv`` and
    ``summary.json``. ``fn(task, shared)`` runs one task on a worker and returns
    ``{"files": {name: bytes}, "summary": dict, "seconds": float}`` (or ``{"error": ...}``),
    or raises. A job of ``tiles`` > 1 runs as that many tasks (``task["tile"]`` is
    ``"K/N"``), joined by ``combine(spec, values)`` into one such answer."""
    out = Path(out)
    version = raypath_version()
    records, tasks, shared, owner = [], [], [], []
    scenes: dict[str, tuple[str, Any]] = {}
    ships = getattr(executor, "name", "") == "dask"
    for spec in specs:
        if spec.scene not in scenes:
            scenes[spec.scene] = scene_files(spec.scene)
        scene_hash, files = scenes[spec.scene]
        spec = with_seed(spec, scene_hash, version)
        key = job_key(spec, scene_hash, version)
        record = JobRecord(spec, key, out / "jobs" / f"{spec.name}-{key}",
                           scene_hash=scene_hash)
        records.append(record)
        if is_complete(record.folder, key):
            saved = json.loads((record.folder / "job.json").read_text())
            record.status, record.seconds = "skipped", saved.get("seconds")
            record.figures = saved.get("figures", {})
            continue
        for k in range(spec.tiles):
            task = {"name": spec.name, "kind": spec.kind, "argv": argv_of(spec),
                    "scene_hash": scene_hash}
            if spec.tiles > 1:
                task["tile"] = f"{k}/{spec.tiles}"
            tasks.append(task)
            shared.append(files if ships else None)
            owner.append((len(records) - 1, k))
    done = sum(r.status == "skipped" for r in records)
    if on_update is not None:
        for r in records:
            if r.status == "skipped":
                on_update(r, done, len(records))
    parts: dict[int, dict[int, Any]] = {}
    t0 = time.perf_counter()
    for i, outcome in executor.run(fn, tasks, shared):
        j, k = owner[i]
        record = records[j]
        if record.status == "failed":
            continue  # another tile of it failed already
        if outcome.error is None and outcome.value.get("error"):
            outcome = Outcome(error=outcome.value["error"], attempts=outcome.attempts)
        if outcome.error is not None:
            record.status, record.error = "failed", outcome.error
        else:
            parts.setdefault(j, {})[k] = outcome
            if len(parts[j]) < record.spec.tiles:
                continue
            done_parts = parts.pop(j)
            pieces = [done_parts[n] for n in range(record.spec.tiles)]
            value = pieces[0].value if record.spec.tiles == 1 else \
                combine(record.spec, [p.value for p in pieces])
            record.seconds = sum(p.value.get("seconds") or 0.0 for p in pieces)
            record.status = "done"
            record.figures = headline(value.get("summary") or {}, value["files"])
            publish(out, record.folder, value["files"],
                    {"key": record.key, "status": "done", "job": record.spec.describe(),
                     "scene_hash": record.scene_hash, "seconds": record.seconds,
                     "figures": record.figures, "attempts": max(p.attempts for p in pieces),
                     "workers": [p.value.get("worker") for p in pieces],
                     "reproducibility": reproducibility(executor, jobs_file)})
        done += 1
        if on_update is not None:
            on_update(record, done, len(records))
    write_summaries(out, records, executor, jobs_file, time.perf_counter() - t0)
    return records


def write_summaries(out: Path, records: Iterable[JobRecord], executor: Executor,
                    jobs_file: str | None, seconds: float) -> None:
    records = list(records)
    rows = [r.row() for r in records]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(out / "summary.csv", buf.getvalue().encode())
    counts: dict[str, int] = {}
    for r in records:
        counts[r.status] = counts.get(r.status, 0) + 1
    write_atomic(out / "summary.json", json_bytes({
        "jobs": rows, "counts": counts, "seconds": round(seconds, 3),
        "reproducibility": reproducibility(executor, jobs_file)}))
