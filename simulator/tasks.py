"""The task runner: index ranges mapped over a task, serially or on forked worker processes.

Large inputs (the scene, a path tree, a grid) reach the workers by ``fork``, not by
pickling: the caller puts them in :data:`SHARED` before :func:`run_tasks` and takes
them out after; each task reads them from there and gets only its ``(start, stop)``
range as argument. Results come back in the order of the ranges, so what the caller
assembles does not depend on the number of workers (the coverage tests check maps
bit for bit for 1 and 2 workers and several chunk sizes).
"""

from __future__ import annotations

from typing import Any, Callable

SHARED: dict[str, Any] = {}
"""Inputs shared with forked workers (set before :func:`run_tasks`, cleared after)."""


def run_tasks(task: Callable[[tuple[int, int]], Any], bounds: list[tuple[int, int]],
              workers: int) -> list:
    """``task`` over ``bounds`` in order: serially, or on ``workers`` forked processes."""
    if workers <= 1 or len(bounds) <= 1:
        return [task(b) for b in bounds]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(bounds)),
                             mp_context=mp.get_context("fork")) as pool:
        return list(pool.map(task, bounds))


def chunks(n: int, size: int) -> list[tuple[int, int]]:
    """``[(0, size), (size, 2 size), ..., (., n)]``: ``n`` items in ranges of ``size``."""
    return [(s, min(n, s + size)) for s in range(0, n, size)]


def merge_stats(total: dict, part: dict) -> None:
    """Add the numeric entries of a task's ``part`` statistics into ``total``."""
    for k, v in part.items():
        if isinstance(v, (int, float)):
            total[k] = total.get(k, 0) + v
