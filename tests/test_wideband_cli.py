"""``raypath cir`` and ``raypath radar``: files, contents against the library, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.wideband import channel as wb

runner = CliRunner()
CIR = ["cir", "sionna:floor_wall", "--tx", "-1,0.2,1.5", "--rx", "1.5,-0.3,1",
       "--rx", "-1.5,1,2", "--band", "3e9:4e9", "--points", "257", "--max-reflections", "2",
       "--max-transmissions", "1"]


def test_cir_writes_cfr_cir_and_png_matching_the_library(tmp_path):
    result = runner.invoke(app, CIR + ["--pulse", "gaussian", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    cfr, cir = np.load(tmp_path / "cfr.npz"), np.load(tmp_path / "cir.npz")
    assert (tmp_path / "cir.png").stat().st_size > 1000
    f = np.linspace(3e9, 4e9, 257)
    np.testing.assert_array_equal(cfr["frequency_hz"], f)
    assert cfr["H"].shape == (2, 257) and cfr["H"].dtype == np.complex128
    scene = load_scene("sionna:floor_wall")
    g = PathSolver(2, 1).trace(scene, [-1, 0.2, 1.5], [[1.5, -0.3, 1], [-1.5, 1, 2]])
    ch = wb.channel(scene, g, f)
    np.testing.assert_allclose(cfr["H"], ch.H, rtol=1e-12)
    t, r = wb.impulse_response(ch, "gaussian")
    np.testing.assert_allclose(cir["t_s"], t)
    np.testing.assert_allclose(cir["r"], r, rtol=1e-10, atol=1e-300)
    assert cir["r"].shape == (2, 257)
    assert len(cir["path_delay_s"]) == g.num_paths
    meta = json.loads(str(cfr["metadata"]))
    assert meta["pulse"] == "gaussian" and meta["solver"]["max_num_transmissions"] == 1


def test_cir_frequency_flat_option(tmp_path):
    result = runner.invoke(app, CIR + ["--frequency-flat", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    full_dir = tmp_path / "full"
    assert runner.invoke(app, CIR + ["--out", str(full_dir)]).exit_code == 0
    flat, full = np.load(tmp_path / "cfr.npz")["H"], np.load(full_dir / "cfr.npz")["H"]
    np.testing.assert_allclose(flat[:, 128], full[:, 128], rtol=1e-12)   # 3.5 GHz


@pytest.mark.parametrize("args,message", [
    (["--band", "6e9:1e9"], "--band"),
    (["--band", "1e9"], "--band"),
    (["--points", "1"], "--points"),
    (["--points", "10000000"], "--points"),
    (["--pulse", "square"], "--pulse"),
    (["--window", "kaiser"], "--window"),
    (["--rx", "1,2"], "--rx"),
    (["--antenna", "nothing.csv"], "antenna"),
])
def test_cir_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    result = runner.invoke(app, CIR + args + ["--out", str(tmp_path / "x")])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "x").exists()


RADAR_SCENE = """name: cli_radar
materials:
  wall: {layers: [[itu_plasterboard, 0.01], [itu_concrete, 0.2]]}
objects:
  - name: wall
    quad: [[-1.5, 0, 0], [1.5, 0, 0], [1.5, 0, 2], [-1.5, 0, 2]]
    material: wall
  - name: plate
    box: {min: [-0.3, 1.0, 0.5], max: [0.3, 1.1, 1.5]}
    material: itu_metal
radar:
  track: [[-0.1, -0.15, 1.0], [0.1, -0.15, 1.0]]
  step_m: 0.1
  band_hz: [1.0e9, 3.0e9]
  points: 256
  antenna: tr38901
  max_transmissions: 2
  max_depth: 5
"""


def test_radar_writes_bscans_and_the_background_subtraction(tmp_path):
    scene = tmp_path / "cli_radar.yaml"
    scene.write_text(RADAR_SCENE)
    out = tmp_path / "out"
    result = runner.invoke(app, ["radar", str(scene), "--move", "plate:0,0.03,0", "--pruning",
                                 "beam", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for stem in ("bscan", "moved", "difference"):
        assert (out / f"{stem}.png").stat().st_size > 1000
    scan = np.load(out / "bscan.npz")
    assert scan["r"].shape == (3, 256) and scan["amplitude_db"].shape == (3, 256)
    np.testing.assert_allclose(scan["track_m"], [0.0, 0.1, 0.2])
    assert scan["H"].shape == (3, 256)
    diff = np.load(out / "difference.npz")
    np.testing.assert_allclose(diff["r"], np.load(out / "moved.npz")["r"] - scan["r"])
    meta = json.loads(str(scan["metadata"]))
    # the orders come from the scene's radar block (through the wall and back: 2 T)
    assert meta["solver"]["max_depth"] == 5 and meta["solver"]["max_num_transmissions"] == 2
    assert meta["antenna"]["pattern"] == "tr38901"
    assert np.abs(diff["r"]).max() > 1e-3 * np.abs(scan["r"]).max()
    # options override the scene's radar block
    result = runner.invoke(app, ["radar", str(scene), "--track=-0.1,-0.15,1:0.1,-0.15,1",
                                 "--step", "0.2", "--points", "64", "--pruning", "beam",
                                 "--max-depth", "3", "--out", str(tmp_path / "o2")])
    assert result.exit_code == 0, result.output
    assert np.load(tmp_path / "o2" / "bscan.npz")["r"].shape == (2, 64)


@pytest.mark.parametrize("args,message", [
    (["--track", "0,0,1"], "--track"),
    (["--step", "0"], "step"),
    (["--move", "sofa:0,0,1"], "sofa"),
    (["--move", "plate"], "--move"),
    (["--baseline", "-1"], "baseline"),
    (["--boresight", "0,0,0"], "boresight"),
])
def test_radar_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    scene = tmp_path / "cli_radar.yaml"
    scene.write_text(RADAR_SCENE)
    result = runner.invoke(app, ["radar", str(scene), "--points", "16", "--max-depth", "1",
                                 "--pruning", "beam"] + args + ["--out", str(tmp_path / "x")])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "x").exists()


def test_radar_without_a_track_says_so(tmp_path):
    scene = tmp_path / "no_track.yaml"
    scene.write_text(RADAR_SCENE.split("radar:")[0])
    result = runner.invoke(app, ["radar", str(scene), "--out", str(tmp_path / "x")])
    assert result.exit_code == 2 and "--track" in result.output
