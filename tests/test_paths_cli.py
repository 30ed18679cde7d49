"""``raypath paths`` and the PathSet writers (JSON schema, npz round trip, CSV)."""

from __future__ import annotations

import csv
import json

import numpy as np
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator.io.paths_io import paths_csv_text, write_paths_npz
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.pathset import PathSet
from raypath.simulator.paths.solver import PathSolver

runner = CliRunner()
ARGS = ["paths", "sionna:floor_wall", "--tx", "-1,0.2,1.5", "--rx", "1.5,-0.3,1",
        "--rx", "-1.5,1,2", "--frequency", "3.5e9", "--max-reflections", "2",
        "--max-transmissions", "1"]


def test_json_output_follows_the_schema(tmp_path):
    out = tmp_path / "p"
    result = runner.invoke(app, ARGS + ["--out", str(out)])
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == {"paths.json", "paths.npz", "paths.csv",
                                              "summary.json"}
    doc = json.loads((out / "paths.json").read_text())
    assert set(doc) == {"frequency_hz", "tx", "receivers", "paths", "metadata",
                        "receivers_summary"}
    assert doc["frequency_hz"] == 3.5e9 and doc["tx"] == [-1.0, 0.2, 1.5]
    assert doc["receivers"] == [[1.5, -0.3, 1.0], [-1.5, 1.0, 2.0]]
    ref = PathSolver(2, 1)(load_scene("sionna:floor_wall"), [-1, 0.2, 1.5],
                           [[1.5, -0.3, 1], [-1.5, 1, 2]], 3.5e9)
    assert len(doc["paths"]) == ref.num_paths
    for i, p in enumerate(doc["paths"]):
        assert set(p) == {"rx", "interactions", "primitives", "vertices", "delay_s", "a", "gain_db"}
        assert p["interactions"] == ref.interaction_letters(i)
        assert len(p["vertices"]) == len(p["primitives"]) == len(p["interactions"])
        assert complex(*p["a"]) == ref.a[i]
        assert abs(p["gain_db"] - 20 * np.log10(abs(ref.a[i]))) < 1e-9
    assert "T" in {x for p in doc["paths"] for x in p["interactions"]}
    assert doc["metadata"]["solver"]["max_num_transmissions"] == 1


def test_json_summary_on_stdout_with_an_rx_file(tmp_path):
    pts = tmp_path / "rx.csv"
    pts.write_text("x,y,z\n1.5,-0.3,1\n-1.5,1,2\n")
    result = runner.invoke(app, ARGS[:4] + ["--rx-file", str(pts), "--max-depth", "1",
                                            "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert len(doc["receivers"]) == 2 and doc["command"] == "paths"
    assert doc["receivers"][0]["receiver"] == "rx.csv:1"
    assert doc["paths"] == sum(r["paths"] for r in doc["receivers"]) > 0
    assert all(r["strongest"] in ("LOS", "R", "T") for r in doc["receivers"])


def test_csv_and_npz_writers(tmp_path):
    ps = PathSolver(2, 1)(load_scene("sionna:floor_wall"), [-1, 0.2, 1.5], [[1.5, -0.3, 1]], 3.5e9)
    rows = list(csv.DictReader(paths_csv_text(ps).splitlines()))
    assert len(rows) == ps.num_paths
    assert complex(float(rows[0]["a_re"]), float(rows[0]["a_im"])) == ps.a[0]
    write_paths_npz(ps, tmp_path / "p.npz")
    back = PathSet.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.a, ps.a)
    np.testing.assert_array_equal(back.vertices, ps.vertices)
    assert back.metadata["solver"] == ps.metadata["solver"]


def test_errors_are_one_line_with_exit_code_2(tmp_path):
    (tmp_path / "a_file").write_text("x")
    for extra, message in ((["--tx", "1,2"], "X,Y,Z"), (["--pruning", "magic"], "use one of"),
                           (["--frequency", "-1"], "positive"),
                           (["--frequency", "3.5 parsecs"], "SI suffix"),
                           (["--tx", "nowhere"], "no transmitter of that name"),
                           (["--out", str(tmp_path / "a_file")], "is a file")):
        args = ARGS[:2] + ([] if "--tx" in extra else ["--tx", "0,0,1"]) + ["--rx", "1,1,1"] \
            + extra
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (extra, result.output)
        assert message in result.output
        assert "Traceback" not in result.output


def test_table_on_a_terminal(monkeypatch, tmp_path):
    from rich.console import Console

    import raypath.cli.paths as cmd

    monkeypatch.setattr(cmd, "out_console", Console(force_terminal=True))
    result = runner.invoke(app, ARGS + ["--out", str(tmp_path / "p")], terminal_width=160)
    assert result.exit_code == 0, result.output
    assert "delay" in result.output and "gain" in result.output
    assert "T" in result.output and "R" in result.output
    assert (tmp_path / "p" / "paths.npz").is_file()
