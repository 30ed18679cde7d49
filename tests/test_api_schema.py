"""Schemathesis against the generated OpenAPI schema: no request, alone or chained
through the schema's links (upload -> job -> result), may cause a server error."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from references.api_server import Server


def _schemathesis(tmp_path: Path, phases: str, examples: int, timeout_s: float) -> str:
    exe = Path(sys.executable).parent / "schemathesis"
    if not exe.exists() and shutil.which("schemathesis") is None:
        pytest.skip("schemathesis not installed (dev extra)")
    srv = Server(tmp_path / "data", env={"RAYPATH_MAX_QUEUE": "2", "RAYPATH_MAX_CELLS": "20000",
                                         "RAYPATH_JOB_WALL_S": "30"}).start()
    try:
        run = subprocess.run(
            [str(exe) if exe.exists() else "schemathesis", "run", f"{srv.url}/openapi.json",
             "--checks", "not_a_server_error", "--phases", phases, "--max-examples",
             str(examples), "--workers", "1", "--request-timeout", "60", "--seed", "1"],
            capture_output=True, text=True, timeout=timeout_s, cwd=tmp_path)
        assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:]
        assert httpx.get(f"{srv.url}/healthz").json()["status"] == "ok"
        assert srv.proc.poll() is None
        return run.stdout
    finally:
        srv.stop()


def test_no_server_error_found_by_schemathesis(tmp_path):
    out = _schemathesis(tmp_path, "examples,coverage,fuzzing", 12, 400)
    assert "passed" in out


def test_no_server_error_in_chained_calls(tmp_path):
    out = _schemathesis(tmp_path, "stateful", 30, 400)
    assert "Stateful" in out and "passed" in out


@pytest.mark.slow
def test_no_server_error_over_a_thousand_examples(tmp_path):
    out = _schemathesis(tmp_path, "examples,coverage,fuzzing,stateful", 1000, 3600)
    assert "Stateful" in out
