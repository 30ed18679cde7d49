"""Job processes with limits, and the bounded pool that feeds them from the store.

Every unit of heavy work (a job, or the parsing of an upload) runs in its own
process, started from a fork server that has the solvers imported:

- the process leads its own session (``setsid``), so it and any process it starts
  (coverage tile workers) form one group that is killed as a whole;
- it runs under ``RLIMIT_AS`` (memory) and ``RLIMIT_CPU`` from the settings, and
  the pool kills it past its wall-time limit; the solvers' cost
  estimates use the wall-time limit as their budget, so a run far over it is
  refused before its heavy stage starts;
- its pid and start time are recorded in the store: a restarted server kills the
  groups of jobs that were running before it marks them failed, and a watchdog
  thread in the job kills its group when the server process is gone;
- it publishes its result only through :meth:`JobStore.commit`, so a stale attempt
  never writes a result.

A crashing job (even a segfault in a native library) cannot take the server down:
the pool sees the process exit and marks the job failed with the reason.
"""

from __future__ import annotations

import asyncio
import errno
import multiprocessing
import os
import resource
import shutil
import signal
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from raypath.api.store import JobStore

_PR_SET_PDEATHSIG = 1
_DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


@dataclass(frozen=True)
class Limits:
    """Limits of one job process: address space [bytes], CPU and wall time [s]; ``None``
    (or 0 in the settings) leaves a limit unset."""

    memory_bytes: int | None = None
    cpu_s: float | None = None
    wall_s: float | None = None

    @classmethod
    def for_jobs(cls, settings) -> "Limits":
        return cls(settings.job_memory_bytes or None, settings.job_cpu_s or None,
                   settings.job_wall_s or None)

    @classmethod
    def for_uploads(cls, settings) -> "Limits":
        return cls(settings.job_memory_bytes or None, settings.upload_wall_s or None,
                   settings.upload_wall_s or None)


class CpuLimitExceeded(Exception):
    """Raised in a job process by SIGXCPU (its soft CPU-time limit)."""


def describe_limit_error(exc: BaseException, limits: Limits,
                         subject: str = "the job") -> str | None:
    """The message for an exception caused by one of the limits, else None."""
    if isinstance(exc, MemoryError):
        return (f"{subject} exceeded its memory limit of {_bytes(limits.memory_bytes)} "
                f"(RAYPATH_JOB_MEMORY_BYTES)")
    if isinstance(exc, CpuLimitExceeded):
        return (f"{subject} exceeded its CPU-time limit of {limits.cpu_s:g} s "
                f"({'RAYPATH_UPLOAD_WALL_S' if subject != 'the job' else 'RAYPATH_JOB_CPU_S'})")
    if isinstance(exc, OSError) and exc.errno in _DISK_ERRNOS:
        return (f"the result could not be written: the server's disk is full or over its "
                f"quota ({os.strerror(exc.errno)}); nothing was kept")
    return None


def _bytes(n: int | None) -> str:
    if n is None:
        return "none"
    return f"{n / 1024 ** 3:.3g} GiB" if n >= 1024 ** 3 else f"{n / 1024 ** 2:.3g} MiB"


def process_start_time(pid: int) -> str | None:
    """The start time of ``pid`` (clock ticks since boot, from /proc), None if gone.
    Together with the pid it names one process, whatever pids are reused later."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def kill_group(pid: int, leader_alive: bool = True) -> None:
    """SIGKILL the process group led by ``pid``, and ``pid`` itself (before its setsid)
    while it has not been reaped (after that its pid may belong to another process)."""
    kills = ((os.killpg, pid), (os.kill, pid)) if leader_alive else ((os.killpg, pid),)
    for kill, target in kills:
        try:
            kill(target, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def reap_leftovers(store: JobStore, wait_s: float = 2.0) -> int:
    """Kill the process groups of jobs a previous server left running (matched by pid
    and start time, so a reused pid is never touched). Returns how many were alive."""
    alive = []
    for rec in store.running_processes():
        started = process_start_time(rec["pid"])
        if started is not None and started == rec["pid_start"]:
            kill_group(rec["pid"])
            alive.append(rec["pid"])
    deadline = time.monotonic() + wait_s
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if process_start_time(p) is not None and not _zombie(p)]
        time.sleep(0.02)
    return len(alive)


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _raise_cpu_limit(signum, frame):
    raise CpuLimitExceeded()


def enter_limits(limits: Limits, server: tuple[int, str | None] | None) -> None:
    """In a fresh job process: own session, resource limits, and a watchdog that kills
    the group when the server process (pid, start time) is gone."""
    os.setsid()
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the restart reaping still applies
        pass
    if limits.memory_bytes:
        resource.setrlimit(resource.RLIMIT_AS, (limits.memory_bytes, limits.memory_bytes))
    if limits.cpu_s:
        soft = max(1, int(limits.cpu_s))
        resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 5))
        signal.signal(signal.SIGXCPU, _raise_cpu_limit)
    if limits.wall_s:
        budget = min(limits.wall_s, float(os.environ.get("RAYPATH_BUDGET_S") or "inf"))
        os.environ["RAYPATH_BUDGET_S"] = f"{budget:g}"
    if server is not None:
        threading.Thread(target=_watch_server, args=server, daemon=True,
                         name="raypath-watchdog").start()


def _watch_server(pid: int, started: str | None) -> None:
    while True:
        time.sleep(0.25)
        if process_start_time(pid) != started or _zombie(pid):
            os.killpg(0, signal.SIGKILL)


def run_job(data_dir: str, job_id: str, attempt: int, limits: Limits,
            server: tuple[int, str | None] | None) -> None:
    """Entry point of a job process: run the job's kind into its staging folder and
    publish the outcome for this attempt."""
    enter_limits(limits, server)
    from raypath.api.jobs import RUNNERS, JobInputError, public_message
    from raypath.simulator.errors import RaypathError

    store = JobStore(Path(data_dir))
    job = store.get(job_id)
    if job is None or job["state"] != "running" or job["attempt"] != attempt:
        return
    staging = store.staging_dir(job_id, attempt)
    t0 = time.perf_counter()
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.perf_counter()
        if now - last[0] > 0.2 or fraction >= 1.0:  # bound the write rate
            last[0] = now
            store.set_progress(job_id, fraction)

    def fail(message: str, kind: str) -> None:
        shutil.rmtree(staging, ignore_errors=True)
        store.finish(job_id, "failed", error=public_message(message, data_dir), error_kind=kind,
                     attempt=attempt)

    try:
        staging.mkdir(parents=True, exist_ok=True)
        timings = RUNNERS[job["kind"]](job["request"], staging, progress)
    except (JobInputError, RaypathError) as exc:    # the request's fault (or its budget)
        return fail(str(exc), "input")
    except BaseException as exc:  # report, never crash silently
        limit = describe_limit_error(exc, limits)
        if limit is not None:
            return fail(limit, "limit")
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return fail(f"internal error: {detail}", "internal")
    store.commit(job_id, attempt, {"total_s": time.perf_counter() - t0, **(timings or {})})


def _call_limited(limits: Limits, server, conn, target: Callable, args: tuple) -> None:
    """Entry point of a limited call: ``target(*args)`` sent back as ("ok", value) or
    ("error", message, kind)."""
    enter_limits(limits, server)
    try:
        conn.send(("ok", target(*args)))
    except BaseException as exc:
        limit = describe_limit_error(exc, limits, "parsing the upload")
        if limit is not None:
            conn.send(("error", limit, "limit"))
        elif isinstance(exc, (ValueError, UnicodeError)):  # SceneError is a ValueError
            conn.send(("error", str(exc), "input"))
        else:
            detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
            conn.send(("error", f"internal error: {detail}", "internal"))
    finally:
        conn.close()


class LimitedCallError(Exception):
    """A limited call that failed: ``kind`` is input, limit or internal."""

    def __init__(self, message: str, kind: str) -> None:
        super().__init__(message)
        self.kind = kind


def exit_reason(exitcode: int | None, limits: Limits) -> str:
    """Why a job process ended with ``exitcode`` (negative: killed by that signal)."""
    if exitcode is not None and exitcode < 0:
        sig = signal.Signals(-exitcode)
        if sig in (signal.SIGXCPU, signal.SIGKILL) and limits.cpu_s:
            return (f"the job process was killed by {sig.name}: it may have exceeded its "
                    f"CPU-time limit of {limits.cpu_s:g} s (RAYPATH_JOB_CPU_S)")
        return (f"the job process died ({sig.name}); a native library may have run out of "
                f"its memory limit of {_bytes(limits.memory_bytes)} (RAYPATH_JOB_MEMORY_BYTES)")
    return f"the job process exited with code {exitcode} without a result"


class WorkerPool:
    """Runs queued jobs, at most ``workers`` at a time, each in a fresh limited process;
    also runs limited calls (upload parsing) and the retention sweep."""

    PRELOAD = ["raypath.cli.app", "raypath.api.workers", "raypath.api.jobs",
               "raypath.api.scenes", "raypath.simulator.io.scenes",
               "raypath.simulator.coverage.solver", "raypath.simulator.optical.montecarlo",
               "raypath.simulator.io.coverage_io", "raypath.api.plotting", "raypath.api.warm"]
    """Imported once in the fork server. Every process it starts re-runs the main module
    (``raypath serve``: the CLI) and imports its target's module (this one), so those
    come from the cache too; :mod:`raypath.api.warm` loads the kernels and scenes."""

    def __init__(self, store: JobStore, workers: int, limits: Limits | None = None,
                 upload_limits: Limits | None = None, retention_s: float | None = None,
                 sweep_s: float = 300.0) -> None:
        self.store = store
        self.workers = max(1, int(workers))
        self.limits = limits or Limits()
        self.upload_limits = upload_limits or self.limits
        self.retention_s, self.sweep_s = retention_s, sweep_s
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(self.PRELOAD)  # each process starts warm
        self._server = (os.getpid(), process_start_time(os.getpid()))
        self._procs: dict[str, tuple[Any, int, float]] = {}  # id -> (process, attempt, t0)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="raypath-dispatch", daemon=True)
        self._last_sweep = 0.0

    def start(self) -> int:
        """Reap what a previous server left running, recover the store, start
        dispatching. Returns how many jobs were recovered as failed."""
        reap_leftovers(self.store)
        recovered = self.store.recover()
        self._thread.start()
        return recovered

    STOPPED = "the server stopped while the job was running"

    def stop(self) -> None:
        """Stop dispatching and fail every running job."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5)
        with self._lock:
            self._abandon_running()

    def _abandon_running(self) -> None:
        for job_id, (proc, attempt, _) in list(self._procs.items()):
            self._end(job_id, proc, attempt, "failed", self.STOPPED, "internal")
        self._procs.clear()

    def wake(self) -> None:
        self._wake.set()

    def running(self) -> int:
        with self._lock:
            return self.running_unlocked()

    def cancel(self, job_id: str) -> bool:
        """Cancel a queued or running job; False if it had already ended."""
        with self._lock:
            entry = self._procs.pop(job_id, None)
            if entry is not None:
                changed = self._end(job_id, entry[0], entry[1], "cancelled",
                                    "cancelled by request", "cancelled")
            else:
                changed = self.store.finish(job_id, "cancelled", error="cancelled by request",
                                            error_kind="cancelled")
        self._wake.set()
        return changed

    def _end(self, job_id: str, proc, attempt: int, state: str, error: str, kind: str) -> bool:
        """Mark the attempt ended (so it can no longer commit), then kill its group."""
        changed = self.store.finish(job_id, state, error=error, error_kind=kind,
                                    attempt=attempt)
        if proc.pid is not None:
            kill_group(proc.pid)
        proc.join(timeout=5)
        shutil.rmtree(self.store.staging_dir(job_id, attempt), ignore_errors=True)
        return changed

    def _reap(self) -> None:
        now = time.monotonic()
        with self._lock:
            for job_id, (proc, attempt, t0) in list(self._procs.items()):
                if proc.exitcode is None:
                    if self.limits.wall_s and now - t0 > self.limits.wall_s:
                        del self._procs[job_id]
                        self._end(job_id, proc, attempt, "failed",
                                  f"the job exceeded its wall-time limit of "
                                  f"{self.limits.wall_s:g} s (RAYPATH_JOB_WALL_S)", "limit")
                    continue
                proc.join()
                del self._procs[job_id]
                kill_group(proc.pid, leader_alive=False)  # tile workers it left behind
                if self.store.finish(job_id, "failed", error=exit_reason(proc.exitcode,
                                                                          self.limits),
                                     error_kind="internal", attempt=attempt):
                    shutil.rmtree(self.store.staging_dir(job_id, attempt), ignore_errors=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.clear()  # before the work: a wake-up during it is not lost
            self._reap()
            with self._lock:
                while self.running_unlocked() < self.workers:
                    job = self.store.claim_next()
                    if job is None:
                        break
                    self._launch(job)
            self._sweep()
            self._wake.wait(timeout=0.1)

    def running_unlocked(self) -> int:
        return len(self._procs)

    def _launch(self, job: dict[str, Any]) -> None:
        """Start a claimed job in a fresh limited process (under the lock)."""
        proc = self._ctx.Process(
            target=run_job, daemon=True,
            args=(str(self.store.data_dir), job["id"], job["attempt"], self.limits,
                  self._server))
        proc.start()
        self.store.set_process(job["id"], job["attempt"], proc.pid,
                               process_start_time(proc.pid))
        self._procs[job["id"]] = (proc, job["attempt"], time.monotonic())

    def _sweep(self) -> None:
        if self.retention_s is None or time.monotonic() - self._last_sweep < self.sweep_s:
            return
        self._last_sweep = time.monotonic()
        self.store.sweep(time.time() - self.retention_s)

    async def call(self, target: Callable, *args, wall_s: float | None = None) -> Any:
        """``target(*args)`` in a fresh process under the upload limits, awaited without
        blocking the event loop; LimitedCallError when it fails or runs out of time."""
        limits = self.upload_limits
        wall_s = wall_s or limits.wall_s
        receiver, sender = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(target=_call_limited, daemon=True,
                                 args=(limits, self._server, sender, target, args))
        await asyncio.to_thread(proc.start)
        sender.close()
        deadline = time.monotonic() + (wall_s or float("inf"))
        try:
            while not receiver.poll():
                if proc.exitcode is not None and not receiver.poll():
                    raise LimitedCallError(exit_reason(proc.exitcode, limits), "limit")
                if time.monotonic() > deadline:
                    raise LimitedCallError(f"parsing took longer than its limit of "
                                           f"{wall_s:g} s (RAYPATH_UPLOAD_WALL_S)", "limit")
                await asyncio.sleep(0.02)
            try:
                answer = receiver.recv()
            except EOFError:
                raise LimitedCallError(exit_reason(proc.exitcode, limits), "limit") from None
        finally:
            if proc.exitcode is None:
                kill_group(proc.pid)
            await asyncio.to_thread(proc.join, 5)
            receiver.close()
        if answer[0] == "ok":
            return answer[1]
        raise LimitedCallError(answer[1], answer[2])
