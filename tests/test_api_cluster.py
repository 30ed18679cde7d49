"""raypath serve --scheduler: the service's jobs on a Dask LocalCluster give the results
of the local process pool."""

from __future__ import annotations

import io
import time

import httpx
import numpy as np
import pytest

from references.api_server import Server

COVERAGE = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
            "height_m": 1.5, "cell_m": 5.0, "max_reflections": 2}
PATHS = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "receivers": [[40.0, 2.0, 1.5]],
         "frequency_hz": 3.5e9, "max_reflections": 2}
ROOM = b"""name: room
objects:
  - {name: r, box: {min: [0, 0, 0], max: [4, 4, 3], inward: true}, material: itu_concrete,
     reflectance: 0.7}
optical:
  sources: [{name: led, position: [2, 2, 3], direction: [0, 0, -1]}]
  receivers: [{name: pd, position: [1, 1, 0], normal: [0, 0, 1]}]
"""


def _wait(c, job_id, timeout_s=120):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = c.get(f"/v1/jobs/{job_id}").json()
        if job["state"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job['state']}")


def _results(url: str) -> dict:
    with httpx.Client(base_url=url, timeout=120) as c:
        out = {"paths": c.post("/v1/paths", json=PATHS).json()}
        job = c.post("/v1/coverage", json=COVERAGE).json()
        assert _wait(c, job["id"])["state"] == "done"
        with np.load(io.BytesIO(c.get(f"/v1/jobs/{job['id']}/result.npz").content)) as z:
            out["coverage"] = {k: z[k] for k in z.files if k != "metadata"}
        sid = c.post("/v1/scenes?format=yaml", content=ROOM).json()["id"]
        job = c.post("/v1/optical-ir", json={"scene": sid, "paths": 2000, "bounces": 2,
                                             "seed": 3}).json()
        assert _wait(c, job["id"])["state"] == "done", c.get(f"/v1/jobs/{job['id']}").json()
        with np.load(io.BytesIO(c.get(f"/v1/jobs/{job['id']}/result.npz").content)) as z:
            out["optical"] = {k: z[k] for k in z.files if k not in ("seconds", "metadata")}
        slow = c.post("/v1/coverage", json={**COVERAGE, "cell_m": 0.4, "max_reflections": 3})
        assert c.delete(f"/v1/jobs/{slow.json()['id']}").json()["state"] == "cancelled"
        out["health"] = c.get("/healthz").json()
    return out


@pytest.mark.slow
def test_jobs_on_a_dask_cluster_match_the_local_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = Server(tmp_path / "remote", env={"RAYPATH_SCHEDULER":
                                                  cluster.scheduler_address}).start()
        try:
            on_cluster = _results(remote.url)
        finally:
            remote.stop()
    local = Server(tmp_path / "local").start()
    try:
        here = _results(local.url)
    finally:
        local.stop()
    assert on_cluster["health"]["executor"] == "dask" and on_cluster["health"]["workers"] == 2
    assert here["health"]["executor"] == "local"
    assert on_cluster["paths"]["paths"] == here["paths"]["paths"]
    for kind in ("coverage", "optical"):
        assert on_cluster[kind].keys() == here[kind].keys()
        for k in here[kind]:
            assert np.array_equal(on_cluster[kind][k], here[kind][k]), (kind, k)
