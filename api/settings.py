"""Service settings and limits, from keyword arguments or environment variables.

Every limit has an environment variable (read when the app is created):

==================================  =======================================  =============
variable                            meaning                                  default
==================================  =======================================  =============
RAYPATH_API_KEY                     if set, every /v1 request needs the      unset
                                    header ``X-API-Key`` with this value
RAYPATH_API_KEYS_FILE               multi-key mode: a file of ``NAME KEY``   unset
                                    lines; each key sees only its own jobs
                                    and uploaded scenes
RAYPATH_SCHEDULER                   run the jobs on this Dask scheduler      unset
                                    (tcp://HOST:PORT) instead of local
                                    processes
RAYPATH_WORKERS                     jobs running at once (processes; on a    1 (cluster:
                                    cluster: tasks)                          its threads)
RAYPATH_MAX_QUEUE                   queued jobs before 429 Too Many Requests 8
RAYPATH_MAX_QUEUE_PER_KEY           queued jobs of one key before 429        max queue
RAYPATH_MAX_UPLOAD_BYTES            largest scene upload (413 above it)      50 MiB
RAYPATH_MAX_BODY_BYTES              largest JSON request body (413)          8 MiB
RAYPATH_MAX_CELLS                   largest coverage grid (cells)            1,000,000
RAYPATH_MAX_RECEIVERS               receivers of one paths request           100,000
RAYPATH_SYNC_MAX_RECEIVERS          paths requests answered synchronously    16
RAYPATH_SYNC_WAIT_S                 how long a synchronous paths request     5
                                    waits for its job before answering 202
RAYPATH_MAX_ORDER                   reflections, diffractions, transmissions 6
RAYPATH_MAX_COVERAGE_DIFFRACTIONS   diffractions per path of a coverage map  1
RAYPATH_MAX_OPTICAL_PATHS           Monte-Carlo paths of one IR job          10,000,000
RAYPATH_JOB_MEMORY_BYTES            address space of one job or upload       8 GiB
                                    parser (RLIMIT_AS)
RAYPATH_JOB_CPU_S                   CPU time of one job (RLIMIT_CPU) [s]     7200
RAYPATH_JOB_WALL_S                  wall time of one job [s]; also the       3600
                                    solvers' cost-estimate budget
RAYPATH_UPLOAD_WALL_S               wall time of parsing one upload [s]      300
RAYPATH_MAX_SCENES                  uploaded scenes stored per key           100
RAYPATH_MAX_SCENE_BYTES             bytes of uploaded scenes per key         1 GiB
RAYPATH_RETENTION_S                 age after which finished jobs' results   604800 (7 d)
                                    and unused scenes are removed [s]
RAYPATH_SWEEP_S                     period of the retention sweep [s]        300
RAYPATH_RETRY_AFTER_S               Retry-After of a 429 answer [s]          5
==================================  =======================================  =============
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

GIB = 1024 ** 3
MIB = 1024 ** 2


class SettingsError(ValueError):
    """A setting that cannot be used (named with its variable)."""


def _number(name: str, default, cast):
    text = os.environ.get(name)
    if text in (None, ""):
        return default
    try:
        value = cast(float(text)) if cast is int and "e" in text.lower() else cast(text)
    except ValueError:
        raise SettingsError(f"{name}={text!r}: must be a number") from None
    if not math.isfinite(value) or value < 0:
        raise SettingsError(f"{name}={text!r}: must be a finite number >= 0")
    return value


@dataclass(frozen=True)
class Settings:
    """Configuration of one service instance (see the module table for the variables)."""

    data_dir: Path = Path("raypath-data")
    api_key: str | None = None
    api_keys_file: Path | None = None
    scheduler: str | None = None
    workers: int = 1
    max_queue: int = 8
    max_queue_per_key: int | None = None
    max_upload_bytes: int = 50 * MIB
    max_body_bytes: int = 8 * MIB
    max_cells: int = 1_000_000
    max_receivers: int = 100_000
    sync_max_receivers: int = 16
    sync_wait_s: float = 5.0
    max_order: int = 6
    max_coverage_diffractions: int = 1
    max_optical_paths: int = 10_000_000
    job_memory_bytes: int = 8 * GIB
    job_cpu_s: float = 7200.0
    job_wall_s: float = 3600.0
    upload_wall_s: float = 300.0
    max_scenes: int = 100
    max_scene_bytes: int = GIB
    retention_s: float = 7 * 86400.0
    sweep_s: float = 300.0
    retry_after_s: int = 5

    @property
    def queue_per_key(self) -> int:
        return self.max_queue if self.max_queue_per_key is None else self.max_queue_per_key

    @classmethod
    def from_env(cls, data_dir: str | os.PathLike, **overrides) -> "Settings":
        values = {}
        for f in fields(cls):
            if f.name == "data_dir":
                continue
            var = "RAYPATH_" + f.name.upper()
            if f.name in ("api_key", "api_keys_file", "scheduler"):
                text = os.environ.get(var)
                if text:
                    values[f.name] = Path(text) if f.name == "api_keys_file" else text
                continue
            cast = float if f.type in ("float", "float | None") else int
            value = _number(var, None, cast)
            if value is not None:
                values[f.name] = value
        known = {f.name for f in fields(cls)}
        values.update({k: v for k, v in overrides.items() if k in known and v is not None})
        return cls(data_dir=Path(data_dir), **values)
