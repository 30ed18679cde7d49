"""``raypath wall``: JSON and table output, the plot, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.physics.materials import LayerStack, get_material
from raypath.physics.multilayer import stack_coefficients

runner = CliRunner()
WALL = ["--layer", "itu_plasterboard:0.013", "--layer", "itu_brick:0.1",
        "--layer", "itu_plasterboard:0.013"]


def test_json_output_matches_the_physics():
    result = runner.invoke(app, ["wall", *WALL, "--frequency", "3.5e9", "--angle", "0",
                                 "--angle", "45", "--angle", "90", "--json"])
    assert result.exit_code == 0, result.output
    records = json.loads(result.stdout)["coefficients"]
    assert [(r["frequency_hz"], r["angle_deg"]) for r in records] == [
        (3.5e9, 0.0), (3.5e9, 45.0), (3.5e9, 90.0)]
    stack = LayerStack("w", ((get_material("itu_plasterboard"), 0.013),
                             (get_material("itu_brick"), 0.1),
                             (get_material("itu_plasterboard"), 0.013)))
    expected = stack_coefficients(stack, 3.5e9, np.deg2rad([0.0, 45.0, 90.0]))
    for k, rec in enumerate(records):
        assert set(rec) == {"frequency_hz", "angle_deg", "R_TE", "R_TM", "T_TE", "T_TM",
                            "R_TE_db", "R_TM_db", "T_TE_db", "T_TM_db"}
        for name, values in zip(("R_TE", "R_TM", "T_TE", "T_TM"), expected):
            z = complex(*rec[name])
            assert z == pytest.approx(complex(values[k]), abs=1e-15)
            if abs(z) > 0:
                assert rec[f"{name}_db"] == pytest.approx(20 * math.log10(abs(z)), abs=1e-12)
            else:
                assert rec[f"{name}_db"] is None      # exact 0 (grazing): JSON null, not -inf
    assert records[2]["R_TE"] == [-1.0, 0.0] and records[2]["T_TE_db"] is None


def test_table_output():
    result = runner.invoke(app, ["wall", "--layer", "itu_concrete:0.2", "--frequency", "1e9",
                                 "--angle", "30"])
    assert result.exit_code == 0, result.output
    for word in ("R_TE", "R_TM", "T_TE", "T_TM", "phase", "dB", "itu_concrete"):
        assert word in result.stdout


def test_several_frequencies_write_a_plot(tmp_path):
    out = tmp_path / "wall-out"
    result = runner.invoke(app, ["wall", *WALL, "--frequency", "1GHz", "--frequency", "5e9",
                                 "--frequency", "20 GHz", "--angle", "0", "--angle", "60",
                                 "--json", "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)                  # stdout stays pure JSON
    assert len(summary["coefficients"]) == 6
    assert {r["frequency_hz"] for r in summary["coefficients"]} == {1e9, 5e9, 2e10}
    assert (out / "wall.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(out / "wall.png") in result.stderr
    assert json.loads((out / "summary.json").read_text())["coefficients"] == \
        summary["coefficients"]


def test_no_out_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["wall", "--layer", "itu_glass:0.006", "--frequency", "1e9",
                                 "--frequency", "2e9"])
    assert result.exit_code == 0, result.output
    assert list(tmp_path.iterdir()) == []


def test_validity_warning_goes_to_stderr():
    result = runner.invoke(app, ["wall", "--layer", "itu_brick:0.1", "--frequency", "6e10",
                                 "--json"])
    assert result.exit_code == 0
    json.loads(result.stdout)
    assert "outside its validity range" in result.stderr


@pytest.mark.parametrize("args,message", [
    (["--layer", "itu_bricks:0.1", "--frequency", "1e9"], "unknown material 'itu_bricks'"),
    (["--layer", "itu_brick:-0.1", "--frequency", "1e9"], "thickness"),
    (["--layer", "itu_brick:nan", "--frequency", "1e9"], "thickness"),
    (["--layer", "itu_brick:abc", "--frequency", "1e9"], "not a number"),
    (["--layer", "itu_brick", "--frequency", "1e9"], "MATERIAL:THICKNESS_M"),
    (["--layer", "itu_brick:0.1", "--frequency", "1e9", "--angle", "90.5"], "[0, 90]"),
    (["--layer", "itu_brick:0.1", "--frequency", "1e9", "--angle", "-1"], "[0, 90]"),
    (["--layer", "itu_brick:0.1", "--frequency", "0"], "positive"),
    (["--layer", "itu_brick:0.1", "--frequency", "-3e9"], "positive"),
    (["--layer", "itu_brick:0.1", "--frequency", "inf"], "positive"),
    (["--frequency", "1e9"], "--layer"),
    (["--layer", "itu_brick:0.1"], "--frequency"),
])
def test_bad_input_is_one_line_and_exit_code_2(args, message):
    result = runner.invoke(app, ["wall", *args])
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.stderr
    assert message in lines[0]
    assert result.stdout == ""
