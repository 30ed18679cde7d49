"""A bounded pool of job processes, fed from the durable store.

Each job runs in its own process, so a crashing job (even a segfault in a native
library) cannot take the server down: the dispatcher sees the process exit and
marks the job failed. Cancelling a running job terminates its process. Job
processes die with the server (Linux parent-death signal), so after ``kill -9``
no orphan keeps writing; the restarted server marks those jobs failed.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
import time
import traceback
from pathlib import Path

from raypath.api.store import JobStore

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: jobs may outlive a killed server
        pass


def run_job(data_dir: str, job_id: str) -> None:
    """Entry point of a job process: run the job's kind and record the outcome."""
    _die_with_parent()
    from raypath.api.jobs import RUNNERS, JobInputError
    from raypath.simulator.errors import RaypathError

    store = JobStore(Path(data_dir))
    job = store.get(job_id)
    if job is None or job["state"] != "running":
        return
    t0 = time.perf_counter()
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.perf_counter()
        if now - last[0] > 0.2 or fraction >= 1.0:  # bound the write rate
            last[0] = now
            store.set_progress(job_id, fraction)

    try:
        timings = RUNNERS[job["kind"]](job["request"], store.job_dir(job_id), progress)
    except (JobInputError, RaypathError) as exc:    # the request's fault (or its budget)
        store.finish(job_id, "failed", error=str(exc))
        return
    except Exception as exc:  # report, never crash silently
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        store.finish(job_id, "failed", error=f"internal error: {detail}")
        return
    store.finish(job_id, "done", timings={"total_s": time.perf_counter() - t0, **(timings or {})})


class WorkerPool:
    """Runs queued jobs, at most ``workers`` at a time, each in a fresh process."""

    def __init__(self, store: JobStore, workers: int) -> None:
        self.store = store
        self.workers = max(1, int(workers))
        self._ctx = multiprocessing.get_context("forkserver")
        # imported once in the fork server, so each job process starts warm
        self._ctx.set_forkserver_preload([
            "raypath.api.jobs", "raypath.simulator.io.scenes", "raypath.simulator.coverage.solver",
            "raypath.simulator.optical.montecarlo", "raypath.simulator.io.coverage_io",
            "raypath.api.plotting"])
        self._procs: dict[str, multiprocessing.process.BaseProcess] = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="raypath-dispatch", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5)
        with self._lock:
            for job_id, proc in list(self._procs.items()):
                proc.kill()
                proc.join(timeout=5)
                self.store.finish(job_id, "failed", error="the server stopped while the job "
                                                          "was running")
            self._procs.clear()

    def wake(self) -> None:
        self._wake.set()

    def running(self) -> int:
        with self._lock:
            return len(self._procs)

    def cancel(self, job_id: str) -> bool:
        """Cancel a queued or running job; False if it had already ended."""
        with self._lock:
            proc = self._procs.pop(job_id, None)
            changed = self.store.finish(job_id, "cancelled", error="cancelled by request")
            if proc is not None:
                proc.kill()
                proc.join(timeout=5)
        self._wake.set()
        return changed

    def _reap(self) -> None:
        with self._lock:
            for job_id, proc in list(self._procs.items()):
                if proc.exitcode is None:
                    continue
                proc.join()
                del self._procs[job_id]
                if proc.exitcode != 0:
                    self.store.finish(job_id, "failed",
                                      error=f"the job process exited with code {proc.exitcode}")
                else:  # a clean exit always records an outcome; guard anyway
                    self.store.finish(job_id, "failed", error="the job ended without a result")

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._reap()
            with self._lock:
                while len(self._procs) < self.workers:
                    job = self.store.claim_next()
                    if job is None:
                        break
                    proc = self._ctx.Process(target=run_job, args=(str(self.store.data_dir),
                                                                   job["id"]), daemon=True)
                    proc.start()
                    self._procs[job["id"]] = proc
            self._wake.wait(timeout=0.1)
            self._wake.clear()
