"""The service under heavy and hostile use: /healthz latency while a 50 MB upload is
parsed, and the server's peak memory under a mixed load.

Starts a real server on 127.0.0.1 (as the tests do), then:

1. uploads a binary PLY of about 50 MB (a terrain grid of ~2.4 million triangles)
   while a second client polls ``/healthz`` every 20 ms; reports the latency (median,
   p99, max) during the upload and its parsing, the answer and the time it took;
2. runs ``CLIENTS`` threads for ``SECONDS`` seconds, each sending a random mix of small
   synchronous paths requests, coverage submissions (202 or 429), scene
   registrations, uploads, status polls and bad requests; reports the answers by
   status, any 5xx, and the peak RSS of the server process alone and of the server
   with its fork server and job processes, sampled every 50 ms.

Usage: .venv/bin/python validation/api_hostile.py [CLIENTS] [SECONDS]
"""

from __future__ import annotations

import collections
import io
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references.api_server import Server, process_rss  # noqa: E402

PATHS = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "receivers": [[40.0, 2.0, 1.5]],
         "frequency_hz": 3.5e9, "max_reflections": 2}
COVERAGE = {"scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
            "cell_m": 4.0, "max_reflections": 2}
BOX = (b"objects: [{name: r, box: {min: [0, 0, 0], max: [%d, 4, 3], inward: true}, "
       b"material: itu_concrete}]")


def terrain_ply(n: int = 1170) -> bytes:
    """A binary PLY of an n x n terrain grid (2 (n-1)^2 triangles)."""
    x, y = np.meshgrid(np.linspace(0, 1000, n), np.linspace(0, 1000, n))
    z = 5 * np.sin(x / 37.0) * np.cos(y / 53.0)
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()]).astype(np.float32)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    buf = io.BytesIO()
    trimesh.Trimesh(vertices, faces, process=False).export(buf, file_type="ply", encoding="binary")
    return buf.getvalue()


def healthz_during_upload(srv: Server, data: bytes) -> dict:
    latencies, stop = [], threading.Event()

    def poll():
        with httpx.Client(base_url=srv.url, timeout=10) as c:
            while not stop.is_set():
                t0 = time.perf_counter()
                c.get("/healthz").raise_for_status()
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.02)

    poller = threading.Thread(target=poll)
    poller.start()
    time.sleep(0.5)
    t0 = time.perf_counter()
    with httpx.Client(base_url=srv.url, timeout=900) as c:
        r = c.post("/v1/scenes?format=ply", content=data,
                   headers={"content-type": "application/octet-stream"})
    took = time.perf_counter() - t0
    stop.set()
    poller.join()
    latencies.sort()
    return {"bytes": len(data), "status": r.status_code, "answer": r.text[:200], "took_s": took,
            "healthz_ms": {"n": len(latencies), "median": 1e3 * statistics.median(latencies),
                           "p99": 1e3 * latencies[int(0.99 * (len(latencies) - 1))],
                           "max": 1e3 * latencies[-1]}}


def mixed_load(srv: Server, clients: int, seconds: float) -> dict:
    codes: collections.Counter = collections.Counter()
    errors: list[str] = []
    peak = {"server": 0, "tree": 0}
    stop = threading.Event()

    def one(c: httpx.Client, rng: random.Random) -> httpx.Response:
        kind = rng.random()
        if kind < 0.3:
            return c.post("/v1/paths", json=PATHS)
        if kind < 0.5:
            r = c.post("/v1/coverage", json=COVERAGE)
            if r.status_code == 202 and rng.random() < 0.5:
                c.delete(f"/v1/jobs/{r.json()['id']}")
            return r
        if kind < 0.6:
            return c.post("/v1/scenes", json={"name": rng.choice(["office", "two_rooms"])})
        if kind < 0.7:
            return c.post("/v1/scenes?format=yaml", content=BOX % rng.randint(2, 400))
        if kind < 0.85:
            return c.get("/v1/scenes")
        return c.post("/v1/coverage", content=b'{"scene": "office", "cell_m": NaN}',
                      headers={"content-type": "application/json"})

    def client(seed: int):
        rng = random.Random(seed)
        with httpx.Client(base_url=srv.url, timeout=120) as c:
            while not stop.is_set():
                r = one(c, rng)
                codes[r.status_code] += 1
                if r.status_code >= 500:
                    errors.append(r.text[:200])

    def sample():
        while not stop.is_set():
            peak["server"] = max(peak["server"], process_rss(srv.proc.pid, descendants=False))
            peak["tree"] = max(peak["tree"], process_rss(srv.proc.pid))
            time.sleep(0.05)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    threads.append(threading.Thread(target=sample))
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()
    return {"answers": dict(sorted(codes.items())), "server_errors": errors,
            "peak_rss_mb": {k: v / 2 ** 20 for k, v in peak.items()}}


def main(clients: int = 8, seconds: float = 30.0) -> None:
    data = terrain_ply()
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(Path(tmp), env={"RAYPATH_WORKERS": "2", "RAYPATH_MAX_QUEUE": "4"}).start()
        try:
            upload = healthz_during_upload(srv, data)
            print(f"upload of {upload['bytes'] / 1e6:.1f} MB: {upload['status']} after "
                  f"{upload['took_s']:.1f} s ({upload['answer']})")
            h = upload["healthz_ms"]
            print(f"/healthz meanwhile: median {h['median']:.1f} ms, p99 {h['p99']:.1f} ms, "
                  f"max {h['max']:.1f} ms over {h['n']} requests")
            load = mixed_load(srv, clients, seconds)
            print(f"mixed load, {clients} clients x {seconds:g} s: answers {load['answers']}, "
                  f"5xx: {len(load['server_errors'])}")
            print(f"peak RSS: server {load['peak_rss_mb']['server']:.0f} MB, with fork server "
                  f"and jobs {load['peak_rss_mb']['tree']:.0f} MB")
        finally:
            srv.stop()


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 8, float(args[1]) if len(args) > 1 else 30.0)
