"""The service probed as an attacker or a careless client would, against real uvicorn
servers on 127.0.0.1 (issue: bounded work, no file read by name, crash isolation,
strict numbers, identity, tenancy, quotas and retention)."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import threading
import time
from pathlib import Path

import httpx
import pytest

from references.api_server import Server, process_rss

COVERAGE = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
            "height_m": 1.5, "cell_m": 5.0, "max_reflections": 1}
SLOW = {**COVERAGE, "cell_m": 0.4, "max_reflections": 3}  # minutes on this machine
HEAVY_PATHS = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0],
               "receivers": [[40.0, 2.0, 1.5], [20.0, -3.0, 1.5], [0.0, 4.0, 1.5],
                             [-20.0, 2.0, 1.5]],
               "frequency_hz": 3.5e9, "max_reflections": 6, "max_diffractions": 2,
               "max_transmissions": 6, "max_depth": 12}
OPTICAL = {"scene": "barry1993_a", "paths": 2000, "bounces": 1, "seed": 1}
BOX_YAML = """name: {name}
objects:
  - {{name: room, box: {{min: [0, 0, 0], max: [4, 4, 3], inward: true}},
      material: itu_concrete, reflectance: 0.7}}
"""
OPTICAL_YAML = BOX_YAML + """optical:
  sources: [{{name: led, position: [2, 2, 3], direction: [0, 0, -1]}}]
  receivers: [{{name: pd, position: [1, 1, 0], normal: [0, 0, 1]}}]
"""


def _wait(client, job_id, states=("done", "failed", "cancelled"), timeout_s=120.0,
          headers=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}", headers=headers).json()
        if job["state"] in states:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job['state']} after {timeout_s} s")


def _job_process(data_dir: Path, job_id: str, timeout_s: float = 30.0) -> int:
    """The pid the store recorded for a running job."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with sqlite3.connect(data_dir / "raypath.sqlite3") as db:
            row = db.execute("SELECT pid FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row and row[0]:
            return row[0]
        time.sleep(0.05)
    raise AssertionError("no job process recorded")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("hostile"), env={
        "RAYPATH_MAX_BODY_BYTES": "100000", "RAYPATH_JOB_MEMORY_BYTES": str(3 * 1024 ** 3),
        "RAYPATH_JOB_WALL_S": "60"}).start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server.url, timeout=60.0) as c:
        yield c


# ------------------------------------------------------------- bounded work
def test_heavy_paths_request_is_refused_and_memory_stays_bounded(client, server):
    peak = [0]
    done = threading.Event()

    def watch():
        while not done.is_set():
            peak[0] = max(peak[0], process_rss(server.proc.pid))
            time.sleep(0.05)

    watcher = threading.Thread(target=watch)
    watcher.start()
    jobs_before = client.get("/healthz").json()["jobs"]
    t0 = time.monotonic()
    try:
        r = client.post("/v1/paths", json=HEAVY_PATHS)
    finally:
        elapsed = time.monotonic() - t0
        done.set()
        watcher.join()
    assert r.status_code == 422, r.text
    assert "candidate sequences" in r.json()["detail"]
    assert "a-priori estimate" in r.json()["detail"]
    assert client.get("/healthz").json()["jobs"] == jobs_before  # refused before any job
    assert elapsed < 30
    assert peak[0] < 3 * 1024 ** 3 + 2 * 1024 ** 3  # job limit + the server itself
    assert client.get("/healthz").json()["status"] == "ok"


def test_a_job_refuses_what_the_a_priori_estimate_lets_through(client):
    # within 100x of the budget a priori, but the tree's own projection refuses it
    r = client.post("/v1/paths", json={**HEAVY_PATHS, "max_reflections": 6,
                                       "max_diffractions": 0, "max_transmissions": 0,
                                       "max_depth": 6})
    assert r.status_code == 422, r.text
    assert "a-priori" not in r.json()["detail"]


def test_small_paths_request_answers_at_once_through_a_job(client):
    r = client.post("/v1/paths", json={**HEAVY_PATHS, "receivers": [[40.0, 2.0, 1.5]],
                                       "max_reflections": 1, "max_diffractions": 0,
                                       "max_transmissions": 0, "max_depth": None})
    assert r.status_code == 200, r.text
    assert r.json()["paths"]


def test_wall_time_limit_kills_a_hung_job(tmp_path):
    srv = Server(tmp_path, env={"RAYPATH_JOB_WALL_S": "4", "RAYPATH_BUDGET_S": "1e6"}).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            job = c.post("/v1/coverage", json=COVERAGE).json()
            pid = _job_process(tmp_path, job["id"])
            os.kill(pid, signal.SIGSTOP)  # a job that makes no progress
            t0 = time.monotonic()
            end = _wait(c, job["id"], timeout_s=30)
            assert end["state"] == "failed"
            assert "wall-time limit of 4 s (RAYPATH_JOB_WALL_S)" in end["error"]
            assert time.monotonic() - t0 < 8
            time.sleep(0.5)
            assert not _alive(pid)
            assert not (tmp_path / "jobs" / job["id"] / "result").exists()
    finally:
        srv.stop()


def test_cpu_and_memory_limits_fail_jobs_with_the_limit_named(tmp_path):
    srv = Server(tmp_path, env={"RAYPATH_JOB_CPU_S": "3", "RAYPATH_BUDGET_S": "1e6",
                                "RAYPATH_JOB_MEMORY_BYTES": str(1300 * 1024 ** 2),
                                "RAYPATH_MAX_CELLS": "100000000"}).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            slow = c.post("/v1/coverage", json=SLOW).json()
            end = _wait(c, slow["id"], timeout_s=60)
            assert end["state"] == "failed"
            assert "RAYPATH_JOB_CPU_S" in end["error"] or "RAYPATH_JOB_MEMORY_BYTES" in end["error"]
            huge = c.post("/v1/coverage", json={**COVERAGE, "cell_m": 0.045}).json()
            end = _wait(c, huge["id"], timeout_s=60)
            assert end["state"] == "failed"
            assert "memory limit" in end["error"] and "RAYPATH_JOB_MEMORY_BYTES" in end["error"]
            assert c.get("/healthz").json()["status"] == "ok"
    finally:
        srv.stop()


# -------------------------------------------------------- crash isolation
def test_kill9_of_the_server_leaves_no_job_process_and_no_late_result(tmp_path):
    srv = Server(tmp_path).start()
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        slow = c.post("/v1/coverage", json=SLOW).json()
        _wait(c, slow["id"], states=("running",))
    pid = _job_process(tmp_path, slow["id"])
    os.kill(pid, signal.SIGSTOP)  # the worst case: an orphan that cannot react
    srv.kill9()
    srv2 = Server(tmp_path)
    srv2.start()
    t_restart = time.monotonic()
    try:
        while _alive(pid) and time.monotonic() - t_restart < 2.0:
            time.sleep(0.02)
        assert not _alive(pid)
        folder = tmp_path / "jobs" / slow["id"]
        before = sorted(p.name for p in folder.rglob("*")) if folder.exists() else []
        with httpx.Client(base_url=srv2.url, timeout=30) as c:
            job = c.get(f"/v1/jobs/{slow['id']}").json()
            assert job["state"] == "failed" and "stopped" in job["error"]
            time.sleep(2.0)
            assert c.get(f"/v1/jobs/{slow['id']}/result.png").status_code == 404
        after = sorted(p.name for p in folder.rglob("*")) if folder.exists() else []
        assert after == before and "result" not in after
    finally:
        srv2.stop()


# ------------------------------------------------------ no file by a name
@pytest.mark.parametrize("name", ["sionna:{dir}/evil", "sionna:../{rel}/evil",
                                  "sionna:simple_street_canyon/../../{rel}/evil",
                                  "{dir}/evil", "../evil", "office/../../{rel}/evil"])
def test_scene_names_never_open_a_file(client, tmp_path, name):
    fifo = tmp_path / "evil.xml"
    os.mkfifo(fifo)
    (tmp_path / "evil").symlink_to(fifo)
    rel = os.path.relpath(tmp_path, "/")
    text = name.format(dir=tmp_path, rel=rel)
    for method, url, body in (("POST", "/v1/scenes", {"name": text}),
                              ("POST", "/v1/coverage", {**COVERAGE, "scene": text}),
                              ("POST", "/v1/paths", {**HEAVY_PATHS, "scene": text}),
                              ("POST", "/v1/optical-ir", {**OPTICAL, "scene": text})):
        r = client.request(method, url, json=body, timeout=10)  # an open() would block
        assert r.status_code == 422, (url, r.text)
    with pytest.raises(OSError):  # ENXIO: nobody ever opened the FIFO for reading
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))


# -------------------------------------------------------------- body limits
def test_json_bodies_are_limited_while_streaming(client):
    big = b'{"scene": "' + b"x" * 200_000 + b'"}'
    r = client.post("/v1/coverage", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "RAYPATH_MAX_BODY_BYTES" in r.json()["detail"]

    def chunks():  # no Content-Length: the limit applies to what streams in
        for _ in range(50):
            yield b" " * 10_000

    r = client.post("/v1/paths", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert client.get("/healthz").status_code == 200


def test_footprint_is_stored_at_upload(client, server):
    r = client.post("/v1/scenes?format=yaml", content=BOX_YAML.format(name="fp").encode())
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    fp = client.get(f"/v1/scenes/{sid}/footprint")
    assert fp.status_code == 200 and fp.json()["bounds_m"][1][2] == 3.0
    # the scene's file gone: the footprint is still served, jobs are refused by name
    (server.data_dir / "scenes" / f"{sid}.yaml").unlink()
    assert client.get(f"/v1/scenes/{sid}/footprint").status_code == 200
    r = client.post("/v1/coverage", json={**COVERAGE, "scene": sid, "tx": [2, 2, 2]})
    assert r.status_code == 422 and "gone" in r.json()["detail"]
    (server.data_dir / "scenes" / f"{sid}.footprint.json").unlink()
    r = client.get(f"/v1/scenes/{sid}/footprint")
    assert r.status_code == 404 and "gone" in r.json()["detail"]


# --------------------------------------------------------- strict numbers
RAW_CASES = [
    ("/v1/coverage", {"cell_m": 1e-300}, "cell_m"),
    ("/v1/coverage", {"cell_m": "Infinity"}, "cell_m"),
    ("/v1/coverage", {"height_m": "NaN"}, "height_m"),
    ("/v1/coverage", {"height_m": "Infinity"}, "height_m"),
    ("/v1/coverage", {"height_m": 1e308}, "height_m"),
    ("/v1/coverage", {"bounds_m": [-1e308, -1e308, 1e308, 1e308]}, "bounds_m"),
    ("/v1/coverage", {"tx": ["NaN", 0, 8]}, "tx"),
    ("/v1/coverage", {"frequency_hz": 1e-300}, "frequency_hz"),
    ("/v1/paths", {"frequency_hz": 1e-300}, "frequency_hz"),
    ("/v1/paths", {"receivers": [[1e308, 0, 1.5]]}, "receivers"),
    ("/v1/optical-ir", {"sources": [{"position": [2.5, 2.5, 3.0], "lambertian_order": 1e300}]},
     "sources[0]"),
    ("/v1/optical-ir", {"receivers": [{"position": [1, 1, 0], "fov_deg": "NaN"}]},
     "receivers[0]"),
    ("/v1/optical-ir", {"bin_width_s": 1e-300}, "bin_width_s"),
    ("/v1/optical-ir", {"bin_width_s": 1e-13, "bounces": 100}, "bin_width_s"),
]


def _raw_json(value) -> str:
    """JSON with NaN / Infinity literals where a test gives them as strings."""
    text = json.dumps(value)
    return text.replace('"NaN"', "NaN").replace('"Infinity"', "Infinity")


@pytest.mark.parametrize("url,change,field", RAW_CASES)
def test_bad_numbers_are_4xx_naming_the_field(client, url, change, field):
    base = {"/v1/coverage": COVERAGE, "/v1/paths": HEAVY_PATHS, "/v1/optical-ir": OPTICAL}[url]
    r = client.post(url, content=_raw_json({**base, **change}),
                    headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500, r.text
    assert field in r.json()["detail"], r.text


@pytest.mark.parametrize("fmt", ["yaml", "json"])
def test_non_utf8_description_uploads_are_422(client, fmt):
    r = client.post(f"/v1/scenes?format={fmt}", content=b"name: \xff\xfe\x00bad\n")
    assert r.status_code == 422 and "UTF-8" in r.json()["detail"]


def test_ids_are_not_echoed_whole_and_errors_hide_server_paths(client, server):
    long_id = "a" * 60_000  # httpx sends at most 64 KiB of URL
    for url in (f"/v1/jobs/{long_id}", f"/v1/scenes/{long_id}"):
        r = client.get(url)
        assert r.status_code in (404, 414, 431) and len(r.content) < 1000
    r = client.post("/v1/scenes?format=ply", content=b"ply\nformat ascii 1.0\nelement vertex x\n")
    assert r.status_code == 422
    assert str(server.data_dir) not in r.text and "/tmp" not in r.text


# -------------------------------------------------------------- identity
def test_different_uploads_get_different_ids_and_identical_ones_share(client):
    a = OPTICAL_YAML.format(name="first").encode()
    b = BOX_YAML.format(name="second").encode()
    ida = client.post("/v1/scenes?format=yaml", content=a).json()["id"]
    idb = client.post("/v1/scenes?format=yaml", content=b).json()["id"]
    assert ida != idb
    assert client.post("/v1/scenes?format=yaml", content=a).json()["id"] == ida
    assert (client.get(f"/v1/scenes/{ida}").json()["geometry_hash"]
            == client.get(f"/v1/scenes/{idb}").json()["geometry_hash"])
    # the optical job of the first upload runs on the first file (the second has no sources)
    job = client.post("/v1/optical-ir", json={**OPTICAL, "scene": ida}).json()
    assert _wait(client, job["id"])["state"] == "done"
    job = client.post("/v1/optical-ir", json={**OPTICAL, "scene": idb}).json()
    end = _wait(client, job["id"])
    assert end["state"] == "failed" and "source" in end["error"]


# -------------------------------------------------------------- tenancy
def test_keys_see_only_their_own_jobs_and_scenes(tmp_path):
    keys = tmp_path / "keys"
    keys.write_text("# tenants\nalice aaaaaaaaaaaaaaaaaaaaaaaa\nbob   bbbbbbbbbbbbbbbbbbbbbbbb\n")
    srv = Server(tmp_path / "data", env={"RAYPATH_API_KEYS_FILE": str(keys),
                                         "RAYPATH_MAX_SCENES": "1"}).start()
    alice, bob = {"X-API-Key": "a" * 24}, {"X-API-Key": "b" * 24}
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            assert c.get("/healthz").json() == {"status": "ok"}
            assert c.get("/v1/scenes", headers={"X-API-Key": "a" * 23}).status_code == 401
            job = c.post("/v1/coverage", json=SLOW, headers=alice).json()
            assert c.get(f"/v1/jobs/{job['id']}", headers=bob).status_code == 404
            assert c.delete(f"/v1/jobs/{job['id']}", headers=bob).status_code == 404
            assert c.get(f"/v1/jobs/{job['id']}", headers=alice).json()["state"] in (
                "queued", "running")
            sid = c.post("/v1/scenes?format=yaml", content=BOX_YAML.format(name="a").encode(),
                         headers=alice).json()["id"]
            assert c.get(f"/v1/scenes/{sid}", headers=bob).status_code == 404
            assert sid not in json.dumps(c.get("/v1/scenes", headers=bob).json())
            r = c.post("/v1/scenes?format=yaml", content=BOX_YAML.format(name="b").encode(),
                       headers=alice)
            assert r.status_code == 429 and "RAYPATH_MAX_SCENES" in r.json()["detail"]
            assert c.delete(f"/v1/scenes/{sid}", headers=alice).json()["deleted"]
            r = c.post("/v1/scenes?format=yaml", content=BOX_YAML.format(name="b").encode(),
                       headers=alice)
            assert r.status_code == 201
            assert c.delete(f"/v1/jobs/{job['id']}", headers=alice).json()["state"] == "cancelled"
    finally:
        srv.stop()


# ------------------------------------------------------------- retention
def test_retention_removes_expired_results_but_not_a_running_job(tmp_path):
    # a short retention, so the sweep comes while SLOW is surely still running
    srv = Server(tmp_path, env={"RAYPATH_RETENTION_S": "1", "RAYPATH_SWEEP_S": "0.2",
                                "RAYPATH_WORKERS": "2"}).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            quick = c.post("/v1/coverage", json=COVERAGE).json()
            assert _wait(c, quick["id"])["state"] == "done"
            assert (tmp_path / "jobs" / quick["id"] / "result").is_dir()
            slow = c.post("/v1/coverage", json=SLOW).json()
            _wait(c, slow["id"], states=("running",))
            deadline = time.monotonic() + 20
            while (tmp_path / "jobs" / quick["id"]).exists() and time.monotonic() < deadline:
                time.sleep(0.2)
            assert not (tmp_path / "jobs" / quick["id"]).exists()
            assert c.get(f"/v1/jobs/{quick['id']}").status_code == 404
            running = c.get(f"/v1/jobs/{slow['id']}").json()
            assert running["state"] == "running"
            assert (tmp_path / "jobs" / slow["id"]).is_dir()
            c.delete(f"/v1/jobs/{slow['id']}")
    finally:
        srv.stop()


def test_delete_of_a_finished_job_removes_its_results(client, server):
    job = client.post("/v1/coverage", json=COVERAGE).json()
    assert _wait(client, job["id"])["state"] == "done"
    assert (server.data_dir / "jobs" / job["id"] / "result" / "result.png").is_file()
    assert client.delete(f"/v1/jobs/{job['id']}").json()["state"] == "done"
    assert not (server.data_dir / "jobs" / job["id"]).exists()
    assert client.get(f"/v1/jobs/{job['id']}").status_code == 404


# ------------------------------------------------------------- disk full
def _no_partial_files(folder: Path) -> bool:
    return not folder.exists() or not any(p.is_file() for p in folder.rglob("*"))


def test_full_disk_fails_the_job_cleanly(tmp_path):
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24k", "tmpfs", str(jobs)],
                           capture_output=True)
    if mount.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mount.stderr.decode().strip()}")
    try:
        srv = Server(tmp_path).start()
        try:
            with httpx.Client(base_url=srv.url, timeout=30) as c:
                job = c.post("/v1/coverage", json=COVERAGE).json()
                end = _wait(c, job["id"])
                assert end["state"] == "failed" and "disk is full" in end["error"]
                assert _no_partial_files(jobs / job["id"])
                ok = c.post("/v1/paths", json={**HEAVY_PATHS, "receivers": [[40.0, 2.0, 1.5]],
                                               "max_reflections": 1, "max_diffractions": 0,
                                               "max_transmissions": 0, "max_depth": None})
                assert ok.status_code in (200, 422)
        finally:
            srv.stop()
    finally:
        subprocess.run(["umount", "-l", str(jobs)], capture_output=True)
