"""Tunnel files, shipped tunnels, writers and the ``raypath tunnel`` command."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator.errors import SceneError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.io.tunnel_file import load_tunnel, tunnel_from_description
from raypath.visibility.tunnel_geometry import CircularProfile, tunnel_mesh

SHIPPED = ("tunnel_straight_rect", "tunnel_straight_circ", "tunnel_curved", "tunnel_curved_circ",
           "tunnel_metro_arched")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_tunnels_load_and_match_their_meshes(name):
    tun, info = load_tunnel(name)
    assert info["warnings"] == []
    scene = load_scene(name)                 # the facetted copy for mesh-based solvers
    from scipy.spatial import cKDTree

    mv, tris, _, _ = tunnel_mesh(tun)
    dist, _ = cKDTree(mv).query(scene.vertices)
    assert dist.max() < 1e-4                 # PLY stores float32 coordinates
    lo, hi = scene.bounds
    axis, _ = tun.axis_point([0.0, tun.length])
    prof = tun.profile
    top = prof.height if hasattr(prof, "height") else 2 * prof.radius - prof.floor_height
    assert np.allclose(lo[2], 0.0) and hi[2] == pytest.approx(top)
    if isinstance(tun.profile, CircularProfile):
        assert scene.summary()["triangles"] == tris.shape[0]


def test_issue_format_and_user_materials():
    data = {"tunnel": {"profile": {"shape": "circular", "radius": 2.0, "floor_height": 0.5},
                       "sections": [{"kind": "straight", "length": 500},
                                    {"kind": "curved", "radius": 500, "angle_deg": 30,
                                     "turn": "left"}],
                       "materials": {"eps_r": 5, "sigma": 0.01}}}
    tun, warnings = tunnel_from_description(data)
    assert warnings == []
    assert tun.materials["walls"].relative_permittivity == 5
    assert [s.kind for s in tun.surfaces] == ["cylinder", "plane", "torus", "plane"]
    assert tun.length == pytest.approx(500 + 500 * np.pi / 6)


@pytest.mark.parametrize("tunnel,match", [
    ({"profile": {"shape": "oval"}, "sections": [{"kind": "straight", "length": 1}]}, "shape"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": 3}, "sections": []}, "non-empty"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": "x"},
      "sections": [{"kind": "straight", "length": 1}]}, "number"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": 3},
      "sections": [{"kind": "bent", "length": 1}]}, "kind"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": 3},
      "sections": [{"kind": "curved", "radius": 1, "angle_deg": 10}]}, "half-width"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": 3},
      "sections": [{"kind": "straight", "length": 10}], "materials": {"walls": "itu_cheese"}},
     "itu_cheese"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": 3},
      "sections": [{"kind": "straight", "length": 10}], "materials": {"roof": "itu_glass"}},
     "unknown key 'roof'"),
    ({"profile": {"shape": "rectangular", "width": 4, "height": 3, "radius": 2},
      "sections": [{"kind": "straight", "length": 10}]}, "unknown key"),
])
def test_bad_tunnel_descriptions(tunnel, match):
    with pytest.raises(SceneError, match=match):
        tunnel_from_description({"tunnel": tunnel})


def test_missing_tunnel_file():
    with pytest.raises(SceneError, match="not found"):
        load_tunnel("no_such_tunnel")


def _run(args):
    return CliRunner().invoke(app, args)


def test_cli_writes_paths_axis_power_cir_and_plot(tmp_path):
    out = tmp_path / "run"
    r = _run(["tunnel", "tunnel_straight_rect", "--frequency", "2.4e9", "--tx", "5,0.3,1.7",
              "--rx-line", "30,-0.5,1.2:60,-0.5,1.2:4", "--max-reflections", "4",
              "--rays", "8000", "--cone", "60", "--antenna", "iso:H", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads((out / "paths.json").read_text())
    assert set(data) == {"frequency_hz", "tx", "receivers", "paths", "metadata"}
    assert data["frequency_hz"] == 2.4e9 and data["tx"] == [5.0, 0.3, 1.7]
    assert len(data["receivers"]) == 4
    per_rx = np.bincount([p["rx"] for p in data["paths"]], minlength=4)
    assert np.all(per_rx == 2 * 16 + 8 + 1)
    p = data["paths"][1]
    assert set(p) == {"rx", "interactions", "primitives", "vertices", "delay_s", "a", "gain_db"}
    assert p["interactions"] == ["R"] * len(p["vertices"])
    assert data["metadata"]["polarization"] == "H"
    rows = list(csv.DictReader((out / "axis_power.csv").open()))
    assert [float(x["distance_m"]) for x in rows] == pytest.approx([25, 35, 45, 55])
    # axis power is the coherent sum of the JSON paths
    for i, row in enumerate(rows):
        a = sum(complex(*q["a"]) * np.exp(-2j * np.pi * 2.4e9 * q["delay_s"])
                for q in data["paths"] if q["rx"] == i)
        assert float(row["path_gain_db"]) == pytest.approx(10 * np.log10(abs(a) ** 2), abs=1e-5)
    cir = list(csv.DictReader((out / "cir.csv").open()))
    assert len(cir) == per_rx[-1]
    assert (out / "tunnel.png").stat().st_size > 1000
    # paths.npz holds the same paths; summary.json lists the files and the settings
    from raypath.simulator.paths.pathset import PathSet

    full = PathSet.load(out / "paths.npz")
    assert full.num_paths == len(data["paths"]) and "truncated" not in data
    summary = json.loads((out / "summary.json").read_text())
    assert summary["polarization"] == "H" and summary["paths"] == full.num_paths
    assert {Path(f).name for f in summary["files"]} == {
        "paths.npz", "paths.json", "axis_power.csv", "cir.csv", "tunnel.png", "summary.json"}


def test_big_tunnel_runs_shorten_paths_json_and_say_so(tmp_path, monkeypatch):
    from raypath.simulator.io import paths_io

    monkeypatch.setattr(paths_io, "MAX_JSON_PATHS", 10)
    monkeypatch.setattr(paths_io.summarised_json, "__defaults__", (10,))
    monkeypatch.setattr(paths_io.shortened_note, "__defaults__", (10,))
    out = tmp_path / "big"
    r = _run(["tunnel", "tunnel_straight_rect", "--frequency", "900MHz", "--tx", "5,0,1.5",
              "--rx-line", "20,0,1.5:40,0,1.5:3", "--max-reflections", "4", "--rays", "4000",
              "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads((out / "paths.json").read_text())
    assert len(data["paths"]) == 10 and data["truncated"]["paths"] > 10
    summary = json.loads(r.stdout)
    assert any("paths.json lists the first 10" in w for w in summary["warnings"])


@pytest.mark.parametrize("args,match", [
    (["--tx", "5,0,9"], "outside the tunnel"),
    (["--tx", "5,0"], "X,Y,Z"),
    (["--rx-line", "1,0,1:2,0,1"], "X0,Y0,Z0:X1,Y1,Z1:N"),
    (["--frequency", "-1"], "frequency"),
    (["--antenna", "iso:X"], "--antenna"),
    (["--antenna", "tr38901"], "iso:V or iso:H"),
    (["--cone", "0"], "cone"),
    (["--method", "modal"], "tunnel method must be one of"),
    (["--transition", "-5"], "--transition"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, args, match):
    base = {"--frequency": "9e8", "--tx": "5,0,1.5", "--rx-line": "20,0,1.5:40,0,1.5:3",
            "--out": str(tmp_path / "o")}
    argv = ["tunnel", "tunnel_straight_rect", "--rays", "100", "--max-reflections", "1"]
    given = dict(zip(args[::2], args[1::2]))
    for k, v in {**base, **given}.items():
        argv += [k, v]
    r = _run(argv)
    assert r.exit_code == 2
    assert match in r.output
    assert not (tmp_path / "o").exists()


def test_cli_receivers_along_a_curved_axis(tmp_path):
    out = tmp_path / "bend"
    r = _run(["tunnel", "tunnel_curved", "--frequency", "9e8", "--tx", "5,0,1.5",
              "--rx-axis", "190:260:3:0.2,1.4", "--max-reflections", "6", "--rays", "20000",
              "--cone", "30", "--method", "rays", "--out", str(out)])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader((out / "axis_power.csv").open()))
    assert [float(x["distance_m"]) for x in rows] == pytest.approx([185, 220, 255], abs=1e-6)
    assert all(x["path_gain_db"] for x in rows)
    data = json.loads((out / "paths.json").read_text())
    assert any(any("outer" in data["metadata"]["surfaces"][i] or "inner" in
                   data["metadata"]["surfaces"][i] for i in p["primitives"])
               for p in data["paths"])
    r = _run(["tunnel", "tunnel_curved", "--frequency", "9e8", "--tx", "5,0,1.5",
              "--rx-axis", "0:2000:3", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "arc lengths" in r.output
    r = _run(["tunnel", "tunnel_curved", "--frequency", "9e8", "--tx", "5,0,1.5",
              "--out", str(tmp_path / "y")])
    assert r.exit_code == 2 and "give --rx X,Y,Z, --rx-line" in r.output


def test_cli_torus_bend_end_to_end(tmp_path):
    out = tmp_path / "torus"
    r = _run(["tunnel", "tunnel_curved_circ", "--frequency", "2.4e9", "--tx", "5,0.3,1.6",
              "--rx-axis", "110:150:3", "--max-reflections", "5", "--rays", "20000",
              "--cone", "40", "--method", "rays", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads((out / "paths.json").read_text())
    names = data["metadata"]["surfaces"]
    assert any("arch" in names[i] and "section1" in names[i]
               for p in data["paths"] for i in p["primitives"])      # torus reflections
    assert all(np.isfinite(p["gain_db"]) for p in data["paths"])


def test_tunnel_file_devices_by_name_and_by_default(tmp_path):
    path = tmp_path / "t_rx.yaml"
    path.write_text("""name: t_rx
tunnel:
  profile: {shape: rectangular, width: 4, height: 3}
  sections: [{kind: straight, length: 200}]
transmitters: [{name: antenna, position: [5, 0, 1.5]}]
receivers: [{name: train, position: [100, 0, 1.5]}, {name: far, position: [150, 0.5, 1.2]}]
""")
    base = ["tunnel", str(path), "--rays", "3000", "--max-reflections", "3", "--json"]
    both = json.loads(_run(base + ["--out", str(tmp_path / "a")]).stdout)
    assert len(both["paths_per_receiver"]) == 2
    one = json.loads(_run(base + ["--tx", "antenna", "--rx", "train", "--out",
                                  str(tmp_path / "b")]).stdout)
    assert one["paths_per_receiver"] == both["paths_per_receiver"][:1]
    bad = _run(base + ["--rx", "platform", "--out", str(tmp_path / "c")])
    assert bad.exit_code == 2 and "--rx 'platform'" in bad.output


def test_cli_hybrid_writes_modes_and_says_what_it_did(tmp_path):
    """``--method auto`` on a circular tunnel with far receivers runs the hybrid: rays to
    the transition, modes beyond; the files say which receiver got which."""
    out = tmp_path / "hyb"
    r = _run(["tunnel", "tunnel_straight_circ", "--frequency", "9e8", "--tx", "5,0.3,1.6",
              "--rx-line", "20,0.1,1.5:400,0.1,1.5:20", "--cone", "14", "--rays", "20000",
              "--modes", "30", "--transition", "40", "--aperture-rays", "30000", "--out", str(out),
              "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["method"]["method"] == "hybrid" and summary["transition_m"] == 40.0
    assert summary["receivers_by_method"] == {"rays": 2, "modes": 18}
    assert abs(summary["continuity"]["window_difference_db_V"]) < 3.0
    assert summary["modes"]["count"] == 30
    rows = list(csv.DictReader((out / "axis_power.csv").open()))
    assert [x["method"] for x in rows].count("rays") == 2
    assert all(x["path_gain_db"] for x in rows)
    modes = list(csv.DictReader((out / "modes.csv").open()))
    assert len(modes) == 30 and {m["polarization"] for m in modes} <= {"V", "H"}
    cir = list(csv.DictReader((out / "cir.csv").open()))
    assert len(cir) == 30 and all(c["reflections"] == "" for c in cir)
    assert (out / "tunnel.png").stat().st_size > 1000 and not (out / "paths.json").exists()
    bad = _run(["tunnel", "tunnel_straight_circ", "--method", "image", "--tx", "5,0.3,1.6",
                "--rx", "50,0,1.5", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "image method does not apply" in bad.output
    assert not (tmp_path / "bad").exists()
    behind = _run(["tunnel", "tunnel_straight_circ", "--method", "hybrid", "--tx", "50,0.3,1.6",
                   "--rx", "20,0,1.5", "--out", str(tmp_path / "behind")])
    assert behind.exit_code == 2 and "ahead of the transmitter" in behind.output
