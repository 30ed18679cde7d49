"""Batch jobs: speed-up from one to two workers, per-task overhead and bytes sent.

Measures, in one run on this machine:

1. 50 optical impulse responses (Barry room A, 20,000 receiver-side paths, 3 bounces,
   50 receiver positions) on local processes with 1 and with 2 workers, and on a Dask
   LocalCluster of 2 single-threaded workers;
2. one large coverage map (street canyon, 0.25 m cells, depth 3) as one task on one
   worker, and split into 2 and 8 tiles (bands of rows) on 2 workers; one large optical
   run (400,000 paths) as one task and as 2 and 8 batches on 2 workers;
3. the overhead per task of the Dask executor: 200 tasks that do nothing (round trip
   per task, scheduling included) and the bytes of a task, of its answer and of a
   scene shipped to the workers.

Usage: .venv/bin/python validation/batch_scaling.py
"""

from __future__ import annotations

import pickle
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from raypath.cli.batch import kind_options, run_job  # noqa: E402
from raypath.simulator.jobs.batch import run_batch, scene_files  # noqa: E402
from raypath.simulator.jobs.executors import DaskExecutor, LocalExecutor  # noqa: E402
from raypath.simulator.jobs.spec import JobSpec, to_argv  # noqa: E402


def _noop(task, shared):
    return task


def optical_specs(n: int = 50) -> list[JobSpec]:
    specs = []
    for k in range(n):
        x, y = 0.5 + 4.0 * (k % 10) / 9, 0.5 + 4.0 * (k // 10) / 4
        specs.append(JobSpec(f"ir{k}", "optical-ir", "barry1993_a",
                             {"paths": 20000, "bounces": 3, "seed": k,
                              "receiver": [f"{{position: [{x:.3f}, {y:.3f}, 0], "
                                           f"normal: [0, 0, 1]}}"]}))
    return specs


def timed_batch(specs, executor, options) -> float:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        records = run_batch(specs, Path(out), run_job, lambda s: to_argv(s, options[s.kind]),
                            executor)
        seconds = time.perf_counter() - t0
    assert all(r.status == "done" for r in records), [r.error for r in records]
    return seconds


def main() -> None:
    from distributed import Client, LocalCluster

    options = kind_options()
    specs = optical_specs()
    t1 = timed_batch(specs, LocalExecutor(1), options)
    t2 = timed_batch(specs, LocalExecutor(2), options)
    print(f"50 optical IRs, local processes: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s, "
          f"speed-up {t1 / t2:.2f}x")
    from raypath.cli.batch import combine_tiles

    def tiled(spec, workers):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            records = run_batch([spec], Path(out), run_job,
                                lambda s: to_argv(s, options[s.kind]), LocalExecutor(workers),
                                combine=combine_tiles)
            assert records[0].status == "done", records[0].error
            return time.perf_counter() - t0

    params = {"tx": [[-60, 0, 8]], "frequency": 3.5e9, "cell": 0.25, "max-reflections": 3}
    base = tiled(JobSpec("map", "coverage", "street_canyon", params), 1)
    rows = [f"{n} tiles on 2 workers {tiled(JobSpec('map', 'coverage', 'street_canyon', params, tiles=n), 2):.1f} s"
            for n in (2, 8)]
    print(f"one coverage map (320,000 cells, depth 3): one task {base:.1f} s; " + "; ".join(rows))
    params = {"paths": 400000, "bounces": 5, "seed": 1}
    base = tiled(JobSpec("ir", "optical-ir", "barry1993_a", params), 1)
    rows = [f"{n} batches on 2 workers {tiled(JobSpec('ir', 'optical-ir', 'barry1993_a', params, tiles=n), 2):.1f} s"
            for n in (2, 8)]
    print(f"one optical run (400,000 paths, 5 bounces): one task {base:.1f} s; " + "; ".join(rows))
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        executor = DaskExecutor(client)
        td = timed_batch(specs, executor, options)
        print(f"50 optical IRs on a Dask LocalCluster of 2 workers: {td:.1f} s "
              f"({t1 / td:.2f}x the 1-worker local time)")
        tasks = [{"name": f"t{k}", "kind": "noop", "argv": ["x"] * 8, "scene_hash": "0" * 64}
                 for k in range(200)]
        list(executor.run(_noop, tasks[:10], [None] * 10))  # warm-up
        t0 = time.perf_counter()
        list(executor.run(_noop, tasks, [None] * len(tasks)))
        per_task = (time.perf_counter() - t0) / len(tasks)
        print(f"Dask overhead: {1e3 * per_task:.2f} ms per task (200 empty tasks, 2 workers)")
    spec = specs[0]
    task = {"name": spec.name, "kind": spec.kind, "argv": to_argv(spec, options[spec.kind]),
            "scene_hash": "0" * 64}
    answer = run_job(task, None)
    print(f"bytes: a task {len(pickle.dumps(task)):,}, its answer (h.csv, h.npz, h.png, "
          f"summary, log) {len(pickle.dumps(answer)):,}")
    for scene in (str(Path(__file__).resolve().parents[1] / "scenes" / "street_canyon.yaml"),
                  str(Path(__file__).resolve().parents[1] / "scenes" / "radar_wall.yaml")):
        _, files = scene_files(scene)
        print(f"bytes of scene {Path(scene).name} shipped once per worker: "
              f"{len(pickle.dumps(files)):,}")


if __name__ == "__main__":
    main()
