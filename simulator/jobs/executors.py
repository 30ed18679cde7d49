"""Executors: where the tasks of a batch run, behind one small interface.

:meth:`Executor.run` takes a picklable function ``fn(task, shared)``, the tasks and the
*shared* data of each task (a scene's files, sent once per scene and not once per
task), and yields ``(index, Outcome)`` as tasks finish, in any order. A task that
raises, or whose process dies, becomes a failed outcome; the others go on.
:meth:`Executor.submit` sends one task and returns its future (``done()``,
``result()``, ``cancel()``): what the HTTP service's cluster pool uses, job by job
(:mod:`raypath.api.cluster`).

- :class:`LocalExecutor`: processes on this machine (all cores by default), started
  once from a fork server and reused, so per-process caches (built scenes) serve
  every task of a scene. A process lost mid-task (killed, out of memory) fails only
  that task, after one retry in a fresh pool.
- :class:`DaskExecutor`: a Dask distributed cluster (``tcp://HOST:PORT``). Shared
  data is scattered to every worker once (``broadcast``); tasks lost with a worker are
  rescheduled by Dask on the remaining ones (``retries``).
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import pickle
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Protocol


@dataclass
class Outcome:
    """What one task gave: its value, or the error that ended it."""

    value: Any = None
    error: str | None = None
    attempts: int = 1


class Executor(Protocol):
    name: str

    def run(self, fn: Callable[[Any, Any], Any], tasks: list[Any],
            shared: list[Any]) -> Iterator[tuple[int, Outcome]]: ...

    def submit(self, fn: Callable[[Any, Any], Any], task: Any, shared: Any = None,
               shared_key: Any = None) -> Any: ...

    @property
    def threads(self) -> int: ...

    def describe(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


def _call(fn, task, shared):
    return fn(task, shared)


class LocalExecutor:
    """Tasks on ``workers`` local processes (default: every core)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self._ctx = multiprocessing.get_context("forkserver")
        self._shared_pool: concurrent.futures.ProcessPoolExecutor | None = None

    @property
    def threads(self) -> int:
        return self.workers

    def submit(self, fn, task, shared=None, shared_key=None) -> concurrent.futures.Future:
        """One task on a pool kept for such calls (shared data goes with the task)."""
        if self._shared_pool is None:
            self._shared_pool = self._pool()
        return self._shared_pool.submit(_call, fn, task, shared)

    def describe(self) -> dict[str, Any]:
        return {"executor": "local processes", "workers": self.workers,
                "cpu_count": os.cpu_count()}

    def _pool(self) -> concurrent.futures.ProcessPoolExecutor:
        return concurrent.futures.ProcessPoolExecutor(self.workers, mp_context=self._ctx)

    def run(self, fn, tasks, shared) -> Iterator[tuple[int, Outcome]]:
        attempts = {i: 0 for i in range(len(tasks))}
        pending = list(range(len(tasks)))
        while pending:
            pool = self._pool()
            futures = {}
            for i in pending:
                attempts[i] += 1
                futures[pool.submit(_call, fn, tasks[i], shared[i])] = i
            pending = []
            broken = False
            try:
                for future in concurrent.futures.as_completed(futures):
                    i = futures[future]
                    try:
                        yield i, Outcome(future.result(), attempts=attempts[i])
                    except concurrent.futures.process.BrokenProcessPool:
                        broken = True
                        if attempts[i] < 2:
                            pending.append(i)  # lost with its process: once more
                        else:
                            yield i, Outcome(error="the worker process died twice running this "
                                                   "job (killed or out of memory)",
                                             attempts=attempts[i])
                    except Exception as exc:
                        yield i, Outcome(error=_describe(exc), attempts=attempts[i])
            finally:
                pool.shutdown(wait=not broken, cancel_futures=True)

    def close(self) -> None:
        if self._shared_pool is not None:
            self._shared_pool.shutdown(wait=False, cancel_futures=True)


class DaskExecutor:
    """Tasks on the Dask distributed cluster at ``address`` (``tcp://HOST:PORT``), or on
    a ``distributed.Client`` given directly."""

    name = "dask"

    def __init__(self, address: str | Any, retries: int = 2) -> None:
        try:
            from distributed import Client
        except ImportError:
            from raypath.simulator.errors import RaypathError

            raise RaypathError("--scheduler needs Dask: pip install 'raypath[distributed]'"
                               ) from None
        self.client = address if isinstance(address, Client) else Client(address, timeout="20s")
        self._own = not isinstance(address, Client)
        self.retries = retries
        self.bytes_scattered = 0
        self._scattered: dict[Any, Any] = {}

    def is_shared(self, key) -> bool:
        return key in self._scattered

    @property
    def threads(self) -> int:
        workers = self.client.scheduler_info().get("workers", {})
        return sum(w.get("nthreads", 1) for w in workers.values())

    def submit(self, fn, task, shared=None, shared_key=None):
        """One task; ``shared`` is scattered to every worker once per ``shared_key``
        (default: the object's identity) and passed to the task by reference. A key
        already shipped needs no data (:meth:`is_shared`)."""
        if shared_key is not None and shared_key in self._scattered:
            shared = self._scattered[shared_key]
        elif shared is not None:
            key = id(shared) if shared_key is None else shared_key
            if key not in self._scattered:
                self.bytes_scattered += len(pickle.dumps(shared, protocol=5))
                self._scattered[key] = self.client.scatter(shared, broadcast=True, hash=False)
            shared = self._scattered[key]
        return self.client.submit(_call, fn, task, shared, pure=False, retries=self.retries)

    def describe(self) -> dict[str, Any]:
        info = self.client.scheduler_info()
        workers = info.get("workers", {})
        return {"executor": "dask distributed", "scheduler": info.get("address"),
                "workers": len(workers),
                "threads": sum(w.get("nthreads", 0) for w in workers.values()),
                "cpu_count": os.cpu_count()}

    def run(self, fn, tasks, shared) -> Iterator[tuple[int, Outcome]]:
        from distributed import as_completed

        futures = {self.submit(fn, task, data): i
                   for i, (task, data) in enumerate(zip(tasks, shared))}
        for future in as_completed(futures):
            i = futures[future]
            try:
                yield i, Outcome(future.result())
            except Exception as exc:
                yield i, Outcome(error=_describe(exc))

    def close(self) -> None:
        if self._own:
            self.client.close()


def _describe(exc: BaseException) -> str:
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


def make_executor(scheduler: str | None = None, workers: int | None = None) -> Executor:
    """A Dask executor for ``scheduler`` (or ``RAYPATH_SCHEDULER``), else local processes."""
    scheduler = scheduler or os.environ.get("RAYPATH_SCHEDULER") or None
    if scheduler:
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)
