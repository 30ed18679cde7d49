"""The HTTP API against a real uvicorn server on 127.0.0.1 (started by the tests)."""

from __future__ import annotations

import io

import httpx
import numpy as np
import pytest
import trimesh

from raypath.simulator.scene.shapes import box_mesh
from references.api_server import Server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("api-data"), env={"RAYPATH_MAX_UPLOAD_BYTES": "200000"})
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server.url, timeout=30.0) as c:
        yield c


def _ply_bytes(hi=(2.0, 1.0, 1.0)) -> bytes:
    v, t = box_mesh(np.zeros(3), np.array(hi))
    buf = io.BytesIO()
    trimesh.Trimesh(v, t, process=False).export(buf, file_type="ply")
    return buf.getvalue()


def test_health_and_materials(client):
    h = client.get("/healthz").json()
    assert h["status"] == "ok" and h["workers"] >= 1
    mats = client.get("/v1/materials").json()
    concrete = [m for m in mats if m["name"] == "itu_concrete"][0]
    assert concrete["validity_hz"][0] == [1e9, 100e9]
    assert concrete["coefficients"][0] == [5.24, 0.0, 0.0462, 0.7822]
    assert "P.2040-3" in concrete["revision"]


def test_register_shipped_and_sionna_scenes(client):
    r = client.post("/v1/scenes", json={"name": "office"})
    assert r.status_code == 201, r.text
    info = r.json()
    assert info["faces"] == 35 and len(info["id"]) == 64
    assert client.get(f"/v1/scenes/{info['id']}").json() == info
    if pytest.importorskip("sionna"):
        s = client.post("/v1/scenes", json={"name": "sionna:box"}).json()
        assert s["triangles"] == 12 and s["wedges"] == 12


def test_upload_mesh_is_content_addressed(client, server):
    data = _ply_bytes()
    r1 = client.post("/v1/scenes?format=ply", content=data,
                     headers={"content-type": "application/octet-stream"})
    assert r1.status_code == 201, r1.text
    r2 = client.post("/v1/scenes?format=ply", content=data,
                     headers={"content-type": "application/octet-stream"})
    assert r1.json()["id"] == r2.json()["id"]
    stored = list((server.data_dir / "scenes").glob("*.ply"))
    assert [p.name for p in stored] == [f"{r1.json()['id']}.ply"]


def test_upload_yaml_may_not_name_files(client):
    text = b"objects: [{name: x, mesh: /etc/passwd.ply}]"
    r = client.post("/v1/scenes?format=yaml", content=text)
    assert r.status_code == 422 and "mesh files" in r.json()["detail"]


@pytest.mark.parametrize("body,fmt,status,words", [
    (b"not a mesh", "ply", 422, "cannot read mesh"),
    (b"objects: [{name: a, box: {min: [0,0,0], max: [1,1,1]}, material: kryptonite}]", "yaml",
     422, "unknown material 'kryptonite'"),
    (b"objects: [{name: a, box: {min: [0,0,0], max: [1,1,1]}, materal: itu_glass}]", "yaml",
     422, "unknown key 'materal' (did you mean 'material'?)"),
    (b"objects: [{name: a, box: {min: [0,0,0], max: [1,1,1]}, material: {eps_r: four}}]",
     "yaml", 422, "eps_r"),
    (b"x", "exe", 422, "unsupported upload format"),
    (b"x" * 300_000, "ply", 413, "RAYPATH_MAX_UPLOAD_BYTES"),
])
def test_bad_uploads(client, server, body, fmt, status, words):
    before = sorted(p.name for p in (server.data_dir / "scenes").iterdir())
    r = client.post(f"/v1/scenes?format={fmt}", content=body)
    assert r.status_code == status, r.text
    assert words in r.json()["detail"]
    assert sorted(p.name for p in (server.data_dir / "scenes").iterdir()) == before


def test_unknown_ids_and_names(client):
    assert client.get("/v1/scenes/abc").status_code == 404
    assert client.get("/v1/jobs/abc").status_code == 404
    assert client.delete("/v1/jobs/abc").status_code == 404
    r = client.post("/v1/scenes", json={"name": "atlantis"})
    assert r.status_code in (404, 422) and "atlantis" in r.json()["detail"]
    r = client.post("/v1/scenes", json={"nam": "office"})
    assert r.status_code == 422


def test_api_key(tmp_path):
    srv = Server(tmp_path, env={"RAYPATH_API_KEY": "s3cret"}).start()
    try:
        assert httpx.get(f"{srv.url}/healthz").status_code == 200
        assert httpx.get(f"{srv.url}/v1/materials").status_code == 401
        assert httpx.get(f"{srv.url}/v1/materials", headers={"X-API-Key": "wrong"}).status_code == 401
        assert httpx.get(f"{srv.url}/v1/materials", headers={"X-API-Key": "s3cret"}).status_code == 200
    finally:
        srv.stop()


def test_openapi_schema_documents_endpoints(client):
    schema = client.get("/openapi.json").json()
    for path in ("/v1/scenes", "/v1/scenes/{scene_id}", "/v1/jobs/{job_id}", "/v1/materials"):
        assert path in schema["paths"]


# ------------------------------------------------------------------- jobs
import concurrent.futures
import time

COVERAGE = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
            "height_m": 1.5, "cell_m": 5.0, "max_reflections": 1}
SLOW = {**COVERAGE, "cell_m": 0.4, "max_reflections": 3}  # minutes on this machine


def _wait(client, job_id, states=("done", "failed", "cancelled"), timeout_s=120.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["state"] in states:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} still {job['state']} after {timeout_s} s")


def test_upload_coverage_poll_result(client):
    v, t = box_mesh(np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 8.0]))
    g, gt = box_mesh(np.array([-40.0, -40.0, -1.0]), np.array([40.0, 40.0, 0.0]))
    buf = io.BytesIO()
    trimesh.util.concatenate([trimesh.Trimesh(v, t), trimesh.Trimesh(g, gt)]).export(
        buf, file_type="ply")
    scene = client.post("/v1/scenes?format=ply", content=buf.getvalue()).json()
    r = client.post("/v1/coverage", json={**COVERAGE, "scene": scene["id"], "tx": [-20, -20, 5],
                                          "cell_m": 4.0})
    assert r.status_code == 202, r.text
    job = _wait(client, r.json()["id"])
    assert job["state"] == "done", job
    assert job["progress"] == 1.0 and job["timings"]["total_s"] > 0
    result = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert result["grid"]["shape"] == [20, 20] and result["cells_with_signal"] > 0
    npz = np.load(io.BytesIO(client.get(f"/v1/jobs/{job['id']}/result.npz").content))
    assert npz["path_gain_db"].shape == (20, 20) and npz["mask"].sum() > 0
    png = client.get(f"/v1/jobs/{job['id']}/result.png")
    assert png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"


@pytest.mark.parametrize("change,words", [
    ({"tx": [500.0, 0.0, 8.0]}, "outside the scene bounds"),
    ({"max_reflections": 9}, "RAYPATH_MAX_ORDER"),
    ({"cell_m": 0.01}, "RAYPATH_MAX_CELLS"),
    ({"frequency_hz": -1}, "frequency_hz"),
    ({"scene": "atlantis"}, "unknown scene"),
    ({"max_diffractions": 2}, "RAYPATH_MAX_COVERAGE_DIFFRACTIONS"),
    ({"max_diffractions": 3}, "max_diffractions"),
    ({"transmitters": [[0, 0, 5]]}, "exactly one of tx and transmitters"),
    ({"cell_m": "big"}, "cell_m"),
])
def test_coverage_request_errors_name_the_field(client, change, words):
    r = client.post("/v1/coverage", json={**COVERAGE, **change})
    assert r.status_code == 422, r.text
    assert words in r.json()["detail"]


def test_result_before_done_and_cancel(client):
    job = client.post("/v1/coverage", json=SLOW).json()
    r = client.get(f"/v1/jobs/{job['id']}/result")
    assert r.status_code == 409
    _wait(client, job["id"], states=("running",))
    cancelled = client.delete(f"/v1/jobs/{job['id']}").json()
    assert cancelled["state"] == "cancelled"
    assert client.get(f"/v1/jobs/{job['id']}/result.png").status_code == 404
    assert client.delete(f"/v1/jobs/{job['id']}").json()["state"] == "cancelled"


def test_kill9_during_a_job_and_restart(tmp_path):
    srv = Server(tmp_path).start()
    with httpx.Client(base_url=srv.url, timeout=30) as c:
        done = c.post("/v1/coverage", json=COVERAGE).json()
        assert _wait(c, done["id"])["state"] == "done"
        png_before = c.get(f"/v1/jobs/{done['id']}/result.png").content
        slow = c.post("/v1/coverage", json=SLOW).json()
        _wait(c, slow["id"], states=("running",))
    srv.kill9()
    time.sleep(1.0)
    srv2 = Server(tmp_path).start()  # same data directory, new port
    try:
        with httpx.Client(base_url=srv2.url, timeout=30) as c:
            job = c.get(f"/v1/jobs/{slow['id']}").json()
            assert job["state"] == "failed" and "stopped" in job["error"]
            assert c.get(f"/v1/jobs/{slow['id']}/result.png").status_code == 404
            assert c.get(f"/v1/jobs/{done['id']}").json()["state"] == "done"
            assert c.get(f"/v1/jobs/{done['id']}/result.png").content == png_before
        leftovers = [p for p in (tmp_path / "jobs").rglob("*") if p.name.startswith(".")]
        assert leftovers == []  # no partial temporary file left behind is served or kept
    finally:
        srv2.stop()


def test_hundred_concurrent_requests_with_a_small_queue(tmp_path):
    srv = Server(tmp_path, env={"RAYPATH_MAX_QUEUE": "3"}).start()
    try:
        def one(_):
            with httpx.Client(base_url=srv.url, timeout=60) as c:
                return c.post("/v1/coverage", json=SLOW)
        with concurrent.futures.ThreadPoolExecutor(max_workers=20) as ex:
            answers = list(ex.map(one, range(100)))
        codes = [a.status_code for a in answers]
        assert set(codes) <= {202, 429}
        assert 1 <= codes.count(202) <= 5
        assert all(a.headers.get("retry-after") for a in answers if a.status_code == 429)
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            assert c.get("/healthz").json()["status"] == "ok"
            for a in answers:
                if a.status_code == 202:
                    c.delete(f"/v1/jobs/{a.json()['id']}")
    finally:
        srv.stop()


def test_paths_small_request_is_synchronous_and_matches_the_solver(client):
    from raypath.simulator.io.scenes import load_scene
    from raypath.simulator.paths.solver import PathSolver

    body = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0],
            "receivers": [[40.0, 2.0, 1.5], [-20.0, -3.0, 1.5]], "frequency_hz": 3.5e9,
            "max_reflections": 2}
    r = client.post("/v1/paths", json=body)
    assert r.status_code == 200, r.text
    got = r.json()
    ref = PathSolver(max_num_reflections=2)(load_scene("street_canyon"), body["tx"],
                                            body["receivers"], 3.5e9)
    assert len(got["paths"]) == ref.num_paths > 2
    np.testing.assert_allclose([p["delay_s"] for p in got["paths"]], ref.delay_s, rtol=1e-12)
    assert got["paths"][0]["interactions"] == []


def test_results_carry_the_warnings_the_cli_gives(client):
    """A receiver inside a building: the synchronous answer and a job's result name it
    and say that no path reaches it; a map from a transmitter inside a building warns of
    both, as ``raypath paths`` and ``raypath coverage`` do."""
    body = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0],
            "receivers": [[40.0, 2.0, 1.5], [-50.0, 20.0, 1.5]], "frequency_hz": 3.5e9,
            "max_reflections": 1}
    got = client.post("/v1/paths", json=body).json()
    assert any("receivers[1]" in w and "inside a closed object" in w for w in got["warnings"])
    assert any(w.startswith("no path reaches receiver receivers[1]") for w in got["warnings"])
    assert {p["rx"] for p in got["paths"]} == {0}
    r = client.post("/v1/coverage", json={**COVERAGE, "scene": "street_canyon",
                                          "tx": [-50.0, 20.0, 5.0], "cell_m": 20.0,
                                          "max_reflections": 1})
    assert r.status_code == 202, r.text
    job = _wait(client, r.json()["id"])
    assert job["state"] == "done", job
    result = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert result["cells_with_signal"] == 0
    assert any("transmitter" in w and "inside a closed object" in w for w in result["warnings"])
    assert any(w.startswith("no cell of the map gets a path") for w in result["warnings"])


def test_paths_large_request_becomes_a_job(client):
    rx = [[x, 0.0, 1.5] for x in np.linspace(-90, 90, 40)]
    r = client.post("/v1/paths", json={"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0],
                                       "receivers": rx, "frequency_hz": 3.5e9,
                                       "max_reflections": 1})
    assert r.status_code == 202, r.text
    job = _wait(client, r.json()["id"])
    assert job["state"] == "done", job
    result = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert len(result["receivers"]) == 40 and {p["rx"] for p in result["paths"]} == set(range(40))
    assert client.get(f"/v1/jobs/{job['id']}/result.npz").status_code == 200
    r = client.post("/v1/paths", json={"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0],
                                       "receivers": [[0, 0, 500]], "frequency_hz": 3.5e9})
    assert r.status_code == 422 and "receivers[0]" in r.json()["detail"]


def test_optical_ir_job(client):
    r = client.post("/v1/optical-ir", json={"scene": "barry1993_a", "method": "receiver",
                                           "paths": 20000, "bounces": 2, "seed": 3})
    assert r.status_code == 202, r.text
    job = _wait(client, r.json()["id"])
    assert job["state"] == "done", job
    result = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert len(result["power_by_order_w"]) == 3
    # LOS of Barry configuration A, exact: 1.2318e-6 W (Barry et al. 1993 eq. 4)
    assert result["power_by_order_w"][0] == pytest.approx(1.2318e-6, rel=1e-3)
    npz = np.load(io.BytesIO(client.get(f"/v1/jobs/{job['id']}/result.npz").content))
    assert len(npz.files) > 0
    assert client.get(f"/v1/jobs/{job['id']}/result.png").content[:4] == b"\x89PNG"
    bad = client.post("/v1/optical-ir", json={"scene": "barry1993_a", "paths": 10 ** 12})
    assert bad.status_code == 422 and "RAYPATH_MAX_OPTICAL_PATHS" in bad.json()["detail"]
    bad = client.post("/v1/optical-ir", json={"scene": "barry1993_a",
                                             "receivers": [{"position": [50, 0, 0]}]})
    assert bad.status_code == 422 and "outside" in bad.json()["detail"]


def test_a_transmitter_on_a_mast_above_the_scene_is_accepted():
    """A rooftop site above the highest building is a normal request; far above is not."""
    from raypath.api.jobs import check_inside

    class Refused(Exception):
        def __init__(self, status, message):
            super().__init__(message)

    bounds = [[-100.0, -50.0, 0.0], [100.0, 50.0, 40.0]]
    check_inside("tx", [0.0, 0.0, 55.0], bounds, Refused)        # 15 m above the roofs
    for bad in ([0.0, 0.0, 61.0], [0.0, 0.0, -1.0], [103.0, 0.0, 10.0]):
        with pytest.raises(Refused):
            check_inside("tx", bad, bounds, Refused)
