"""Warnings instead of silence: each case the CLI used to pass over without a word now
warns on stderr, in ``summary.json`` and in the ``--json`` summary (exit status 0)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from raypath.cli.app import app

runner = CliRunner()

CASES = [
    ("receiver inside a building",
     ["paths", "street_canyon", "--rx", "-50,20,1.5", "--max-reflections", "1"],
     ["receiver -50,20,1.5 (-50, 20, 1.5) is inside a closed object",
      "no path reaches receiver -50,20,1.5 (zero power)"]),
    ("transmitter inside a building",
     ["paths", "street_canyon", "--tx", "-50,20,5", "--rx", "40,2,1.5",
      "--max-reflections", "1"],
     ["transmitter -50,20,5 (-50, 20, 5) is inside a closed object",
      "no path reaches receiver 40,2,1.5"]),
    ("transmitter below the ground",
     ["paths", "street_canyon", "--tx", "0,0,-3", "--max-reflections", "1"],
     ["is below the floor"]),
    ("receiver outside the scene",
     ["paths", "street_canyon", "--rx", "500,0,1.5", "--max-reflections", "1"],
     ["receiver 500,0,1.5 (500, 0, 1.5) is outside the scene's footprint"]),
    ("map from inside a building",
     ["coverage", "street_canyon", "--tx", "-50,20,5", "--cell", "20", "--max-reflections", "1"],
     ["transmitter -50,20,5 (-50, 20, 5) is inside a closed object",
      "no cell of the map gets a path"]),
    ("CIR with no path",
     ["cir", "street_canyon", "--rx", "-50,20,1.5", "--points", "64", "--max-reflections", "1"],
     ["no path reaches receiver -50,20,1.5"]),
    ("optical receiver outside the room",
     ["ir", "barry1993_a", "--receiver",
      "{name: lost, position: [20, 20, 0.85], normal: [0, 0, 1], area_m2: 1.0e-4, fov_deg: 85}",
      "--paths", "2000", "--bounces", "1", "--seed", "1"],
     ["optical receiver lost outside the scene's bounds",
      "-> lost: zero DC gain"]),
    ("optical receiver facing away",
     ["ir", "barry1993_a", "--receiver",
      "{name: down, position: [2.5, 2.5, 0.85], normal: [0, 0, -1], area_m2: 1.0e-4, fov_deg: 85}",
      "--paths", "2000", "--bounces", "0", "--seed", "1"],
     ["-> down: zero DC gain"]),
]


@pytest.mark.parametrize("case,args,expected", CASES, ids=[c[0] for c in CASES])
def test_silent_cases_now_warn(tmp_path, case, args, expected):
    out = tmp_path / "out"
    result = runner.invoke(app, args + ["--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    stored = json.loads((out / "summary.json").read_text())
    for text in expected:
        assert any(text in w for w in summary["warnings"]), (text, summary["warnings"])
        assert any(text in line for line in result.stderr.splitlines()
                   if line.startswith("warning:")), (text, result.stderr)
    assert stored["warnings"] == summary["warnings"]


def test_a_good_run_has_no_warnings(tmp_path):
    result = runner.invoke(app, ["paths", "street_canyon", "--rx", "street", "--rx", "40,-5,2",
                                 "--max-reflections", "1", "--out",
                                 str(tmp_path / "o"), "--json"])
    assert result.exit_code == 0
    assert json.loads(result.stdout)["warnings"] == []
    assert "warning:" not in result.stderr


def test_tunnel_receivers_without_paths_warn(tmp_path):
    result = runner.invoke(app, ["tunnel", "tunnel_straight_rect", "--method", "rays",
                                 "--tx", "5,0,1.5",
                                 "--rx-line", "20,0,1.5:400,0,1.5:3", "--rays", "200",
                                 "--max-reflections", "2", "--out", str(tmp_path / "t"),
                                 "--json"])
    assert result.exit_code == 0, result.output
    warnings = json.loads(result.stdout)["warnings"]
    assert any("receivers got no path (raise --rays or --max-reflections)" in w
               for w in warnings), warnings
