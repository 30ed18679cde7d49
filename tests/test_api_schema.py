"""Schemathesis against the generated OpenAPI schema: no request may cause a server error."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from references.api_server import Server


def test_no_server_error_found_by_schemathesis(tmp_path):
    exe = Path(sys.executable).parent / "schemathesis"
    if not exe.exists() and shutil.which("schemathesis") is None:
        pytest.skip("schemathesis not installed (dev extra)")
    srv = Server(tmp_path, env={"RAYPATH_MAX_QUEUE": "2", "RAYPATH_MAX_CELLS": "20000"}).start()
    try:
        run = subprocess.run(
            [str(exe) if exe.exists() else "schemathesis", "run", f"{srv.url}/openapi.json",
             "--checks", "not_a_server_error", "--max-examples", "12", "--workers", "1",
             "--request-timeout", "30", "--seed", "1"],
            capture_output=True, text=True, timeout=400, cwd=tmp_path)
        assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
        assert "passed" in run.stdout
        assert httpx.get(f"{srv.url}/healthz").json()["status"] == "ok"
    finally:
        srv.stop()
