"""Limits and estimates: runaway runs are refused before the heavy work, with the
estimate and the way to raise the limit; the same checks serve the CLI, Python and
the API (raypath.simulator.budget)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator import budget
from raypath.simulator.budget import BudgetError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.candidates import TreeTooLarge, projected_levels
from raypath.simulator.paths.solver import PathSolver

RAYPATH = str(Path(sys.executable).parent / "raypath")
runner = CliRunner()


@pytest.mark.parametrize("args,words", [
    # ran the machine out of memory (killed at 12 GB): now refused at depth 3
    (["coverage", "street_canyon", "--max-reflections", "50"],
     ["path tree would exceed", "depths 3-50 would add", "RAYPATH_MAX_CANDIDATES"]),
    (["paths", "office", "--max-reflections", "30", "--max-transmissions", "5"],
     ["path tree would exceed", "--max-reflections"]),
    # accepted before: 1e10 paths are 15 days
    (["ir", "barry1993_a", "--paths", "10000000000"],
     ["estimated 15.", "days", "10,000,000,000 paths", "--budget SECONDS", "RAYPATH_BUDGET_S"]),
    (["tunnel", "tunnel_straight_rect", "--method", "rays", "--rays", "50000000",
      "--max-reflections", "200", "--rx-line", "20,0,1.5:400,0,1.5:5"],
     ["estimated", "50,000,000 rays", "--budget"]),
    (["tunnel", "tunnel_straight_rect", "--max-reflections", "200",
      "--rx-line", "20,0,1.5:400,0,1.5:500"], ["image paths", "split the receivers"]),
    (["paths", "office", "--max-reflections", "6", "--budget", "5"],
     ["estimated", "candidate sequences x 3 receiver points", "over the budget of 5 s"]),
    (["coverage", "street_canyon", "--cell", "0.5", "--max-reflections", "6", "--cell-average",
      "area", "--budget", "2"], ["estimated", "cells (lit regions)", "over the budget of 2 s"]),
])
def test_runaway_runs_are_refused_with_an_estimate(tmp_path, args, words):
    """As a user types it (subprocess, so that a regression shows as a timeout here
    rather than as a machine out of memory)."""
    out = tmp_path / "o"
    proc = subprocess.run([RAYPATH, *args, "--out", str(out)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "RAYPATH_CACHE_DIR": str(tmp_path)})
    assert proc.returncode == 2, proc.stderr
    errors = [x for x in proc.stderr.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and all(x.startswith(("error:", "warning:"))
                                    for x in proc.stderr.splitlines()), proc.stderr
    line = errors[0]
    for w in words:
        assert w in line, (w, line)
    assert not out.exists()


def test_the_environment_sets_the_budget(tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_BUDGET_S", "0.001")
    result = runner.invoke(app, ["coverage", "office", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "over the budget of 0.001 s" in result.output
    # --budget wins over the environment
    result = runner.invoke(app, ["coverage", "office", "--budget", "600", "--out",
                                 str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    monkeypatch.setenv("RAYPATH_BUDGET_S", "soon")
    result = runner.invoke(app, ["coverage", "office", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "RAYPATH_BUDGET_S='soon'" in result.output


def test_python_solvers_refuse_the_same_way():
    scene = load_scene("office")
    solver = PathSolver(max_num_reflections=6, budget_s=0.5)
    with pytest.raises(BudgetError, match="over the budget of 0.5 s"):
        solver.trace(scene, [2.0, 2.0, 2.5], [[5.0, 3.0, 1.5]])
    with pytest.raises(TreeTooLarge, match="depths 3-40"):
        PathSolver(max_num_reflections=40).trace(scene, [2.0, 2.0, 2.5], [[5.0, 3.0, 1.5]])


def test_the_estimate_follows_the_run():
    """The time estimate is within a factor of ten of the run (office, 4 reflections, 3
    receivers; the estimate is a guard against runaways, not a benchmark)."""
    import time

    scene = load_scene("office")
    rx = np.array([d.position for d in scene.receivers])
    estimates = []

    def record(level_sizes, factor):
        if factor == 1.0:
            estimates.append(budget.tree_pairs(level_sizes, len(rx)).seconds)

    solver = PathSolver(max_num_reflections=4)
    t0 = time.perf_counter()
    geometry = solver.trace(scene, scene.transmitters[0].position, rx)
    seconds = time.perf_counter() - t0
    from raypath.simulator.paths.candidates import FaceGeometry
    from raypath.simulator.paths.pruning import get_generator

    groups = get_generator("beam").generate(FaceGeometry.from_scene(scene),
                                            np.array(scene.transmitters[0].position), 4, 0, 4,
                                            cost_check=record)
    final = budget.tree_pairs([float(len(g)) for g in groups], len(rx)).seconds
    assert sum(geometry.stats["candidates"]) == sum(len(g) for g in groups)
    assert seconds / 10 < final < seconds * 10, (final, seconds)
    assert estimates == sorted(estimates)     # each depth's projection grows


def test_projected_levels_never_overflow():
    assert projected_levels(10, 2.0, 3) == [20.0, 40.0, 80.0]
    assert projected_levels(10, 0.5, 2) == [5.0, 2.5]
    far = projected_levels(1000, 30.0, 300)
    assert all(np.isfinite(far)) and far[-1] == 1e300


def test_api_jobs_over_the_budget_fail_with_the_estimate(tmp_path):
    import time

    import httpx

    from references.api_server import Server

    srv = Server(tmp_path / "data", env={"RAYPATH_BUDGET_S": "0.001"})
    srv.start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30.0) as client:
            r = client.post("/v1/coverage", json={
                "scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
                "height_m": 1.5, "cell_m": 5.0, "max_reflections": 2})
            assert r.status_code == 202, r.text
            for _ in range(600):
                job = client.get(f"/v1/jobs/{r.json()['id']}").json()
                if job["state"] in ("done", "failed"):
                    break
                time.sleep(0.1)
            assert job["state"] == "failed", job
            assert job["error"].startswith("estimated") and "over the budget" in job["error"]
            assert "Error" not in job["error"]
    finally:
        srv.stop()
