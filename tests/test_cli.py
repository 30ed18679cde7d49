"""The raypath command line: help, info on every kind of SCENE argument, clear errors."""

import json
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from raypath.cli.app import app

runner = CliRunner()


def test_help_lists_commands():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "info" in result.output


def test_info_shipped_scene():
    result = runner.invoke(app, ["info", "office"])
    assert result.exit_code == 0, result.output
    assert "faces 35" in result.output and "hash" in result.output
    assert "itu_plasterboard" in result.output


def test_info_json_sionna_scene():
    import pytest
    pytest.importorskip("sionna")
    result = runner.invoke(app, ["info", "sionna:box", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["triangles"] == 12 and summary["faces"] == 6 and summary["wedges"] == 12
    assert summary["wedge_n_histogram"] == {"1.5": 12}


def test_info_file_path(tmp_path):
    scene = tmp_path / "plate.yaml"
    scene.write_text("objects: [{name: p, quad: [[0,0,0],[1,0,0],[1,1,0],[0,1,0]]}]\n")
    result = runner.invoke(app, ["info", str(scene), "--json"])
    assert result.exit_code == 0
    summary = json.loads(result.stdout)
    assert summary["wedges"] == 4
    assert summary["warnings"] == ["object 'p' names no material: itu_concrete assumed"]
    assert "itu_concrete assumed" in result.stderr


def test_errors_are_one_line_with_status_2(tmp_path):
    for arg in ["no_such_scene", str(tmp_path / "x.ply"), "sionna:no_such"]:
        result = runner.invoke(app, ["info", arg])
        assert result.exit_code == 2
        assert "Traceback" not in result.output
        assert "error:" in result.output


def test_console_script_quiet_when_not_a_terminal():
    exe = Path(sys.executable).parent / "raypath"
    out = subprocess.run([str(exe), "info", "two_rooms"], capture_output=True, text=True,
                         check=True)
    assert "progress:" not in out.stderr  # a quick load logs no progress when piped
    assert "partition" in out.stdout
