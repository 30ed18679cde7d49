"""Latency of a small synchronous paths request and throughput of small coverage jobs.

Starts a real server on 127.0.0.1 (as the tests do), warms it up, then measures:
- the round-trip time of POST /v1/paths with 2 receivers, depth 2 (median, p90);
- how many small coverage jobs (street canyon, 5 m cells, depth 1) per minute the
  default worker pool finishes, from submission to the last `done`.

With ``--etoile``: one coverage job on Sionna's etoile end to end (:func:`etoile_job`).

Usage: .venv/bin/python validation/api_latency.py [N_REQUESTS] [N_JOBS] [WORKERS]
       .venv/bin/python validation/api_latency.py --etoile
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references.api_server import Server  # noqa: E402

PATHS = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0],
         "receivers": [[40.0, 2.0, 1.5], [-20.0, -3.0, 1.5]], "frequency_hz": 3.5e9,
         "max_reflections": 2}
COVERAGE = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
            "cell_m": 5.0, "max_reflections": 1}


ETOILE = {"scene": "sionna:etoile", "tx": [0.0, 0.0, 60.0], "frequency_hz": 3.5e9,
          "cell_m": 4.0, "height_m": 1.5, "max_reflections": 2, "cell_average": "area",
          "sub_samples": 4}


def etoile_job(workers: int = 1) -> None:
    """One etoile coverage job end to end (whole footprint, 4 m cells, depth 2, area
    averaging) on a fresh server: the time from submission to ``done`` (scene loaded
    by the job) and of a second job from another transmitter (scene warm)."""
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(Path(tmp), env={"RAYPATH_WORKERS": str(workers)}).start()
        try:
            with httpx.Client(base_url=srv.url, timeout=600) as c:
                for tx in ([0.0, 0.0, 60.0], [-160.0, 70.0, 20.0]):
                    t0 = time.perf_counter()
                    r = c.post("/v1/coverage", json={**ETOILE, "tx": tx})
                    if r.status_code >= 400:
                        raise SystemExit(f"{r.status_code}: {r.text}")
                    job_id = r.json()["id"]
                    while True:
                        job = c.get(f"/v1/jobs/{job_id}").json()
                        if job["state"] in ("done", "failed", "cancelled"):
                            break
                        time.sleep(0.2)
                    elapsed = time.perf_counter() - t0
                    assert job["state"] == "done", job
                    result = c.get(f"/v1/jobs/{job_id}/result").json()
                    print(f"etoile coverage job, tx {tx}: {elapsed:.1f} s from POST to done, "
                          f"{result.get('cells_with_signal')} cells with signal, "
                          f"warnings {result.get('warnings')}", flush=True)
        finally:
            srv.stop()


def main(n_requests: int = 30, n_jobs: int = 10, workers: int = 2) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(Path(tmp), env={"RAYPATH_WORKERS": str(workers),
                                     "RAYPATH_MAX_QUEUE": str(n_jobs + 1)}).start()
        try:
            with httpx.Client(base_url=srv.url, timeout=120) as c:
                c.post("/v1/paths", json=PATHS).raise_for_status()  # warm-up (scene cache)
                times = []
                for _ in range(n_requests):
                    t0 = time.perf_counter()
                    c.post("/v1/paths", json=PATHS).raise_for_status()
                    times.append(time.perf_counter() - t0)
                times.sort()
                t0 = time.perf_counter()
                ids = [c.post("/v1/coverage", json=COVERAGE).json()["id"] for _ in range(n_jobs)]
                pending = set(ids)
                while pending:
                    for job_id in list(pending):
                        state = c.get(f"/v1/jobs/{job_id}").json()["state"]
                        if state in ("done", "failed", "cancelled"):
                            assert state == "done", state
                            pending.discard(job_id)
                    time.sleep(0.05)
                elapsed = time.perf_counter() - t0
        finally:
            srv.stop()
    print(f"POST /v1/paths (2 receivers, depth 2): median {1e3 * statistics.median(times):.1f} ms, "
          f"p90 {1e3 * times[int(0.9 * len(times))]:.1f} ms over {n_requests} requests")
    print(f"small coverage jobs (800 cells, depth 1), {workers} workers: {n_jobs} jobs in "
          f"{elapsed:.1f} s = {60 * n_jobs / elapsed:.1f} jobs/min")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--etoile"]:
        etoile_job()
    else:
        main(*[int(a) for a in sys.argv[1:]])
