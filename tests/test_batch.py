"""raypath batch: job files and sweeps, local processes against a Dask LocalCluster,
failure isolation, a worker killed mid-batch, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from raypath.cli.batch import kind_options, run_job
from raypath.simulator.jobs.batch import run_batch
from raypath.simulator.jobs.executors import DaskExecutor, LocalExecutor
from raypath.simulator.jobs.spec import JobFileError, JobSpec, expand, to_argv

RAYPATH = str(Path(sys.executable).parent / "raypath")
MIXED = """
jobs:
  - name: led
    kind: optical-ir
    scene: barry1993_a
    params: {paths: 3000, bounces: 2, seed: 7}
    sweep:
      params:
        receiver: ["{position: [1, 1, 0], normal: [0, 0, 1]}",
                   "{position: [2.5, 2.5, 0], normal: [0, 0, 1]}"]
  - name: order
    kind: optical-ir
    scene: barry1993_b
    params: {paths: 2000}
    sweep: {params: {bounces: [1, 2]}}
  - name: track
    kind: cir
    scene: street_canyon
    params: {tx: [-60, 0, 8], rx-line: "0,0,1.5:40,0,1.5:4", max_reflections: 1, points: 256}
  - name: map
    kind: coverage
    scene: street_canyon
    params: {tx: [-60, 0, 8], frequency: 3.5e9, cell: 10, max-reflections: 1}
  - name: tunnel
    kind: tunnel
    scene: tunnel_straight_rect
    params: {rx-axis: "20:100:5", rays: 3000, max-reflections: 8}
"""


@pytest.fixture(scope="module")
def options():
    return kind_options()


def _expand(text: str, options):
    import yaml

    return expand(yaml.safe_load(text)["jobs"], options)


# ------------------------------------------------------------------ job files
def test_sweeps_expand_as_product_and_zip(options):
    jobs = _expand("""
jobs:
  - kind: paths
    scene: street_canyon
    params: {tx: [-60, 0, 8], frequency: 3.5e9}
    sweep: {params: {rx: [[40, 2, 1.5], [20, 2, 1.5]], max_reflections: [1, 2, 3]}}
  - name: z
    kind: coverage
    sweep:
      mode: zip
      params: {scene: [office, two_rooms], cell: [1, 2]}
""", options)
    assert len(jobs) == 6 + 2
    assert [j.name for j in jobs[:2]] == ["paths-0-0", "paths-0-1"]
    assert {(tuple(j.params["rx"][0]), j.params["max-reflections"]) for j in jobs[:6]} == {
        (r, m) for r in ((40, 2, 1.5), (20, 2, 1.5)) for m in (1, 2, 3)}
    assert [(j.scene, j.params["cell"]) for j in jobs[6:]] == [("office", 1), ("two_rooms", 2)]
    argv = to_argv(jobs[0], options["paths"])
    assert argv[0] == "street_canyon" and "--tx=-60,0,8" in argv and "--frequency=3.5e9" in argv


def test_a_ten_by_ten_receiver_sweep_is_one_entry(options):
    jobs = _expand("""
jobs:
  - kind: cir
    scene: street_canyon
    params: {tx: [-60, 0, 8]}
    sweep: {params: {rx: %s}}
""" % [[x, y, 1.5] for x in range(10) for y in range(10)], options)
    assert len(jobs) == 100 and len({j.name for j in jobs}) == 100


@pytest.mark.parametrize("text,words", [
    ("jobs: []", "non-empty list"),
    ("job: [{kind: paths}]", "unknown key 'job'"),
    ("jobs: [{kind: rays, scene: office}]", "jobs[0]: kind 'rays' is not one of"),
    ("jobs: [{name: a, kind: paths, scene: office, params: {max_reflection: 2}}]",
     "jobs[0] ('a').params: unknown key 'max-reflection' (did you mean 'max-reflections'?)"),
    ("jobs: [{kind: paths, params: {tx: [0, 0, 1]}}]", "jobs[0]: no scene"),
    ("jobs: [{kind: paths, scene: office, sweep: {mode: zip, params: {rx: [[1, 1, 1]], "
     "max-reflections: [1, 2]}}}]", "zip needs lists of one length"),
    ("jobs: [{kind: paths, scene: office, sweep: {params: {max-reflections: 3}}}]",
     "must be a non-empty list"),
    ("jobs: [{kind: coverage, scene: office, params: {coherent: 1}}]", "must be true or false"),
    ("jobs: [{kind: paths, scene: office, params: {out: x}}]", "unknown key 'out'"),
    ("jobs: [{name: a, kind: paths, scene: office}, {name: a, kind: paths, scene: office}]",
     "used twice"),
    ("jobs: [{kind: paths, scene: office, params: {tx: [0, 0, 1]}, sweep: {params: "
     "{tx: [[0, 0, 1]]}}}]", "also given outside the sweep"),
])
def test_job_file_errors_name_the_job_and_the_field(options, tmp_path, text, words):
    from raypath.simulator.jobs.spec import read_job_file

    path = tmp_path / "jobs.yaml"
    path.write_text(text)
    with pytest.raises(JobFileError) as err:
        expand(read_job_file(path), options)
    assert words in str(err.value)


def test_cli_reports_a_bad_job_file_in_one_line(tmp_path):
    jobs = tmp_path / "jobs.yaml"
    jobs.write_text("jobs: [{kind: paths, scene: office, params: {frequncy: 1e9}}]\n")
    r = subprocess.run([RAYPATH, "batch", str(jobs), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("error:")
    assert "did you mean 'frequency'" in r.stderr
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ running
def _arrays(folder: Path) -> dict:
    """Every array of every result file (npz and csv), timing metadata left out."""
    out = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if path.suffix == ".npz":
            with np.load(path) as data:
                for k in data.files:
                    if not k.startswith("metadata") and k != "seconds":
                        out[f"{rel}:{k}"] = data[k]
        elif path.suffix == ".csv" and "summary" not in path.name:
            out[rel] = path.read_text()
    return out


def _specs(options, tmp_path):
    jobs = tmp_path / "jobs.yaml"
    jobs.write_text(MIXED)
    from raypath.simulator.jobs.spec import read_job_file

    return expand(read_job_file(jobs), options)


def _run(specs, options, out, executor):
    return run_batch(specs, out, run_job, lambda s: to_argv(s, options[s.kind]), executor)


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=True) as c:
        with distributed.Client(c) as client:
            yield c, client


def test_mixed_batch_is_identical_on_local_processes_and_a_dask_cluster(options, tmp_path,
                                                                        cluster):
    specs = _specs(options, tmp_path)
    assert len(specs) == 7
    local = _run(specs, options, tmp_path / "local", LocalExecutor(2))
    dask = _run(specs, options, tmp_path / "dask", DaskExecutor(cluster[1]))
    assert [r.status for r in local] == ["done"] * 7, [r.error for r in local]
    assert [r.status for r in dask] == ["done"] * 7, [r.error for r in dask]
    for a, b in zip(local, dask):
        assert a.folder.name == b.folder.name  # same content address
        left, right = _arrays(a.folder), _arrays(b.folder)
        assert left.keys() == right.keys() and left
        for k in left:
            assert np.array_equal(left[k], right[k]) if isinstance(left[k], np.ndarray) \
                else left[k] == right[k], (a.spec.name, k)
    summary = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert summary["reproducibility"]["executor"] == "dask distributed"
    assert summary["reproducibility"]["workers"] == 2
    rows = (tmp_path / "local" / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("name,kind,scene,status,seconds,received_power_w") and len(rows) == 8
    ir = next(r for r in local if r.spec.kind == "optical-ir")
    assert ir.figures["received_power_w"] > 0 and ir.figures["error_estimate"] > 0
    record = json.loads((ir.folder / "job.json").read_text())
    assert record["reproducibility"]["raypath_version"] and record["job"]["params"]["seed"] == 7
    assert len(record["scene_hash"]) == 64 and record["workers"][0]["cpu_count"] >= 1


def test_a_failing_job_is_reported_and_the_others_finish(options, tmp_path):
    specs = [JobSpec("good", "paths", "street_canyon",
                     {"tx": [-60, 0, 8], "rx": [[40, 2, 1.5]], "frequency": 3.5e9}),
             JobSpec("missing", "paths", "atlantis", {"frequency": 3.5e9}),
             JobSpec("bad-value", "optical-ir", "barry1993_a", {"bin-width": -1.0})]
    records = _run(specs, options, tmp_path / "out", LocalExecutor(2))
    status = {r.spec.name: (r.status, r.error) for r in records}
    assert status["good"][0] == "done"
    assert status["missing"][0] == "failed" and "atlantis" in status["missing"][1]
    assert status["bad-value"][0] == "failed" and "--bin-width" in status["bad-value"][1]
    rows = json.loads((tmp_path / "out" / "summary.json").read_text())["jobs"]
    assert {r["name"]: r["status"] for r in rows} == {"good": "done", "missing": "failed",
                                                      "bad-value": "failed"}
    assert not list((tmp_path / "out" / "jobs").glob("missing-*"))


def test_rerun_skips_complete_jobs_and_redoes_a_truncated_one(options, tmp_path):
    specs = [JobSpec(f"ir{k}", "optical-ir", "barry1993_a", {"paths": 1000, "bounces": 1,
                                                             "seed": k}) for k in range(3)]
    first = _run(specs, options, tmp_path, LocalExecutor(2))
    assert [r.status for r in first] == ["done"] * 3
    h = first[1].folder / "h.npz"
    original = _arrays(first[1].folder)
    h.write_bytes(h.read_bytes()[: h.stat().st_size // 2])  # a truncated result
    second = _run(specs, options, tmp_path, LocalExecutor(2))
    assert [r.status for r in second] == ["skipped", "done", "skipped"]
    again = _arrays(first[1].folder)  # redone, same seed: the same arrays
    assert again.keys() == original.keys()
    assert all(np.array_equal(again[k], original[k]) for k in original)
    assert not list((tmp_path / ".staging").iterdir())


def test_killing_a_worker_mid_batch_leaves_the_batch_finishing(options, tmp_path, cluster):
    _, client = cluster
    specs = [JobSpec(f"ir{k}", "optical-ir", "barry1993_a", {"paths": 20000, "bounces": 3,
                                                             "seed": k}) for k in range(6)]
    executor = DaskExecutor(client)
    seen = []
    killed = threading.Event()

    def on_update(record, done, total):
        seen.append(record.status)
        if not killed.is_set():
            pids = client.run(os.getpid)
            os.kill(next(iter(pids.values())), signal.SIGKILL)
            killed.set()

    records = run_batch(specs, tmp_path, run_job, lambda s: to_argv(s, options[s.kind]),
                        executor, on_update=on_update)
    assert killed.is_set()
    assert [r.status for r in records] == ["done"] * 6, [r.error for r in records]
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker


def test_local_worker_lost_mid_job_is_retried(options, tmp_path):
    specs = [JobSpec(f"ir{k}", "optical-ir", "barry1993_a", {"paths": 1000, "bounces": 1,
                                                             "seed": k}) for k in range(2)]
    marker = tmp_path / "die-once"
    marker.write_text("")
    records = run_batch(specs, tmp_path / "out", _dies_once, lambda s: [str(marker)],
                        LocalExecutor(2))
    assert [r.status for r in records] == ["done", "done"]
    assert not marker.exists()


def _dies_once(task, shared):
    """A worker function whose first call kills its own process (a lost worker)."""
    marker = Path(task["argv"][0])
    try:
        marker.unlink()
    except FileNotFoundError:
        return {"files": {"ok.txt": task["name"].encode()}, "summary": {}, "seconds": 0.0}
    os.kill(os.getpid(), signal.SIGKILL)


def test_coverage_tiles_on_the_cluster_equal_the_one_piece_local_map(options, tmp_path,
                                                                    cluster):
    from raypath.cli.batch import combine_tiles

    params = {"tx": [[-60, 0, 8], [40, 10, 6]], "frequency": 3.5e9, "cell": 3,
              "max-reflections": 2}
    whole = JobSpec("map", "coverage", "street_canyon", params)
    tiled = JobSpec("map", "coverage", "street_canyon", params, tiles=4)
    one = _run([whole], options, tmp_path / "one", LocalExecutor(1))
    four = run_batch([tiled], tmp_path / "four", run_job, lambda s: to_argv(s, options[s.kind]),
                     DaskExecutor(cluster[1]), combine=combine_tiles)
    assert one[0].status == four[0].status == "done", (one[0].error, four[0].error)
    a, b = _arrays(one[0].folder), _arrays(four[0].folder)
    assert a.keys() == b.keys() and "coverage.npz:path_gain_db_per_tx" in a
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert json.loads((four[0].folder / "summary.json").read_text())["tiles"] == 4
    assert {p.name for p in four[0].folder.iterdir()} >= {"coverage.png", "best_server.png",
                                                          "sinr.png", "job.log"}


def test_tiles_are_refused_where_they_cannot_be_exact(options):
    with pytest.raises(JobFileError, match="only coverage, optical-ir jobs split into tiles"):
        _expand("jobs: [{kind: paths, scene: office, tiles: 2}]", options)
    with pytest.raises(JobFileError, match="tiles: 0 must be an integer"):
        _expand("jobs: [{kind: coverage, scene: office, tiles: 0}]", options)
    r = subprocess.run([RAYPATH, "coverage", "office", "--tile", "0/2", "--cell-average", "area",
                        "--out", "/tmp/never"], capture_output=True, text=True)
    assert r.returncode == 2 and "only points cell averaging" in r.stderr


def test_an_optical_run_in_batches_agrees_with_one_run_and_repeats_exactly(options, tmp_path,
                                                                          cluster):
    from raypath.cli.batch import combine_tiles

    params = {"paths": 40000, "bounces": 3, "seed": 5}
    one = _run([JobSpec("ir", "optical-ir", "barry1993_a", params)], options, tmp_path / "one",
               LocalExecutor(1))[0]
    split = JobSpec("ir", "optical-ir", "barry1993_a", params, tiles=4)
    runs = [run_batch([split], tmp_path / out, run_job, lambda s: to_argv(s, options[s.kind]),
                      executor, combine=combine_tiles)[0]
            for out, executor in (("dask", DaskExecutor(cluster[1])), ("local", LocalExecutor(2)))]
    assert all(r.status == "done" for r in runs), [r.error for r in runs]
    a, b = (np.load(r.folder / "h.npz") for r in runs)
    for k in ("h", "h_stderr", "power_w", "power_stderr_w"):
        assert np.array_equal(a[k], b[k]), k  # same seed and tiling: the same bytes
    assert int(a["paths"]) == 40000
    whole = np.load(one.folder / "h.npz")
    p1, p4 = whole["power_w"].sum(axis=2), a["power_w"].sum(axis=2)
    sigma = np.hypot(whole["total_stderr_w"], a["total_stderr_w"])
    assert np.all(np.abs(p1 - p4) < 4 * sigma)  # within the stated standard errors
    assert np.allclose(a["total_stderr_w"], whole["total_stderr_w"], rtol=0.3)
    assert np.array_equal(a["power_w"][..., 0], whole["power_w"][..., 0])  # exact LOS kept
    summary = json.loads((runs[0].folder / "summary.json").read_text())
    assert summary["tiles"] == 4 and summary["seed"] == 5
