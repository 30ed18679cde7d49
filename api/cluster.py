"""The service's jobs on a Dask cluster (``raypath serve --scheduler tcp://HOST:PORT``).

:class:`ClusterPool` is the :class:`~raypath.api.workers.WorkerPool` whose jobs run as
Dask tasks instead of local processes; everything else (the store, the API process,
the parsing of uploads in local limited processes, the commit of results) stays.
A task runs the job's runner in a temporary folder on a worker and returns the
files; the pool writes them into the job's staging folder and publishes them with
the same :meth:`JobStore.commit`, so a cancelled or timed-out job never publishes.
An uploaded scene's file is scattered to every worker once (per scene, broadcast);
shipped and ``sionna:`` scenes are loaded from the workers' own install.

Limits on the cluster: the wall-time limit is enforced by the pool (the task's result
is dropped and the job failed; a task that is already running on a worker finishes
there, as Dask cannot interrupt it); the solvers' budgets use it as on a local pool;
memory is bounded by the workers' own ``--memory-limit`` (a worker over it is
restarted by its nanny and the job fails or is retried by Dask).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from raypath.api.store import JobStore
from raypath.api.workers import Limits, WorkerPool


def remote_job(task: dict[str, Any], scene_bytes: bytes | None) -> dict[str, Any]:
    """Run a job on a cluster worker (``task``: kind, request, scene_source, scene_file,
    budget_s; ``scene_bytes``: an upload's file, shipped once per scene):
    ``{"files", "timings"}`` or ``{"error", "kind"}``."""
    import os

    from raypath.api.jobs import RUNNERS, JobInputError
    from raypath.simulator.errors import RaypathError
    from raypath.simulator.io.scenes import remember_scenes

    remember_scenes()
    kind = task["kind"]
    if task.get("budget_s"):
        os.environ["RAYPATH_BUDGET_S"] = f"{task['budget_s']:g}"
    request = {**task["request"], "scene_load": _scene_path(task["scene_source"],
                                                            task["scene_file"], scene_bytes)}
    with tempfile.TemporaryDirectory(prefix="raypath-api-job-") as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        try:
            timings = RUNNERS[kind](request, out, lambda fraction: None)
        except (JobInputError, RaypathError) as exc:
            return {"error": str(exc), "kind": "input"}
        except MemoryError:
            return {"error": "the job ran out of memory on its cluster worker", "kind": "limit"}
        files = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    return {"files": files, "timings": {"total_s": time.perf_counter() - t0, **(timings or {})}}


_SCENES: dict[str, str] = {}


def _scene_path(source: str, file: str | None, data: bytes | None) -> str:
    """Where this worker finds the scene: its own package file for a named scene, the
    shipped upload written once per worker process otherwise."""
    if source != "upload":
        from raypath.api.scenes import named_scene_path

        return str(named_scene_path(source))
    key = Path(file or "scene").name
    if key not in _SCENES:
        folder = Path(tempfile.mkdtemp(prefix="raypath-api-scene-"))
        (folder / key).write_bytes(data or b"")
        _SCENES[key] = str(folder / key)
    return _SCENES[key]


class ClusterPool(WorkerPool):
    """Runs queued jobs as tasks on the Dask cluster at ``scheduler``, at most
    ``workers`` at a time (default: the cluster's threads)."""

    def __init__(self, store: JobStore, scheduler: str, workers: int | None = None,
                 limits: Limits | None = None, upload_limits: Limits | None = None,
                 retention_s: float | None = None, sweep_s: float = 300.0) -> None:
        from raypath.simulator.jobs.executors import DaskExecutor

        super().__init__(store, 1, limits, upload_limits, retention_s, sweep_s)
        self.executor = DaskExecutor(scheduler, retries=1)
        self.workers = max(1, int(workers or self.executor.threads or 1))
        self._tasks: dict[str, tuple[Any, int, float]] = {}  # id -> (future, attempt, t0)

    def running_unlocked(self) -> int:
        return len(self._tasks)

    def _launch(self, job: dict[str, Any]) -> None:
        scene = self.store.get_scene(job["scene_id"]) if job.get("scene_id") else None
        source = scene["source"] if scene else "upload"
        file = scene["file"] if scene else job["request"].get("scene_load")
        task = {"kind": job["kind"], "request": job["request"], "scene_source": source,
                "scene_file": file, "budget_s": self.limits.wall_s}
        shipped = source != "upload" or self.executor.is_shared(file)
        data = None if shipped else Path(file).read_bytes()
        future = self.executor.submit(remote_job, task, data, shared_key=file)
        self._tasks[job["id"]] = (future, job["attempt"], time.monotonic())

    def _reap(self) -> None:
        now = time.monotonic()
        with self._lock:
            for job_id, (future, attempt, t0) in list(self._tasks.items()):
                if not future.done():
                    if self.limits.wall_s and now - t0 > self.limits.wall_s:
                        del self._tasks[job_id]
                        future.cancel()
                        self.store.finish(job_id, "failed", error=(
                            f"the job exceeded its wall-time limit of {self.limits.wall_s:g} s "
                            f"(RAYPATH_JOB_WALL_S)"), error_kind="limit", attempt=attempt)
                    continue
                del self._tasks[job_id]
                self._publish(job_id, attempt, future)

    def _publish(self, job_id: str, attempt: int, future) -> None:
        try:
            answer = future.result()
        except Exception as exc:
            self.store.finish(job_id, "failed", error=f"the cluster task failed: "
                                                      f"{type(exc).__name__}: {exc}",
                              error_kind="internal", attempt=attempt)
            return
        if "error" in answer:
            self.store.finish(job_id, "failed", error=answer["error"],
                              error_kind=answer["kind"], attempt=attempt)
            return
        staging = self.store.staging_dir(job_id, attempt)
        try:
            staging.mkdir(parents=True, exist_ok=True)
            for name, data in answer["files"].items():
                (staging / name).write_bytes(data)
        except OSError as exc:
            shutil.rmtree(staging, ignore_errors=True)
            self.store.finish(job_id, "failed", error=f"the result could not be written "
                                                      f"({exc.strerror}); nothing was kept",
                              error_kind="limit", attempt=attempt)
            return
        self.store.commit(job_id, attempt, answer["timings"])

    def cancel(self, job_id: str) -> bool:
        with self._lock:
            entry = self._tasks.pop(job_id, None)
            changed = self.store.finish(job_id, "cancelled", error="cancelled by request",
                                        error_kind="cancelled",
                                        attempt=None if entry is None else entry[1])
            if entry is not None:
                entry[0].cancel()
        self._wake.set()
        return changed

    def _abandon_running(self) -> None:
        for job_id, (future, attempt, _) in list(self._tasks.items()):
            future.cancel()
            self.store.finish(job_id, "failed", error=self.STOPPED, error_kind="internal",
                              attempt=attempt)
        self._tasks.clear()

    def stop(self) -> None:
        super().stop()
        self.executor.close()
