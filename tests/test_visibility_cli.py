"""``raypath visibility``: build, cache, reload, JSON export against the scene file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.io.visibility_cache import cached_graph, graph_key, load_graph, save_graph
from raypath.visibility.graph import GraphOptions, build_graph
from references.scene_builders import box, scene_of

runner = CliRunner()


@pytest.fixture()
def scene_file(tmp_path):
    text = """
name: two_boxes
objects:
  - name: room
    box: {min: [0, 0, 0], max: [6, 4, 3], sides: [west, east, south, north, floor], inward: true}
    material: itu_concrete
  - name: block
    box: {min: [2, 1, 0], max: [3, 3, 2]}
    material: itu_metal
"""
    p = tmp_path / "two_boxes.yaml"
    p.write_text(text)
    return p


def _stats(result) -> dict:
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)["stats"]


def test_build_then_load_from_out_and_cache(scene_file, tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "g"
    s1 = _stats(runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--json",
                                    "--workers", "1"]))
    assert s1["origin"] == "built" and (out / "graph.npz").is_file() and s1["arcs"] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stats"]["arcs"] == s1["arcs"] and summary["command"] == "visibility"
    again = _stats(runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--json"]))
    assert again["origin"] == f"loaded from {out / 'graph.npz'}"
    other = tmp_path / "h"
    third = _stats(runner.invoke(app, ["visibility", str(scene_file), "--out", str(other),
                                       "--json"]))
    assert third["origin"] == "loaded from cache"
    # other options -> other key -> rebuilt
    fourth = _stats(runner.invoke(app, ["visibility", str(scene_file), "--out", str(other),
                                        "--json", "--max-cells", "10"]))
    assert fourth["origin"] == "built"


def test_json_export_refers_to_file_triangles(scene_file, tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "g"
    result = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out),
                                 "--export-json"])
    assert result.exit_code == 0, result.output
    assert "arcs" in result.output
    data = json.loads((out / "graph.json").read_text())
    scene = load_scene(scene_file)
    assert set(data) == {"nodes", "arcs", "stats"}
    faces = [n for n in data["nodes"] if n["kind"] == "face"]
    wedges = [n for n in data["nodes"] if n["kind"] == "wedge"]
    assert len(faces) == len(scene.faces) and len(wedges) == len(scene.wedges)
    # every file triangle belongs to exactly one face node
    tris = sorted(t for n in faces for t in n["triangles"])
    assert tris == sorted(scene.source_triangle.tolist())
    for n in wedges:
        assert len(n["segment"]) == 2 and 1 <= len(n["triangles"]) <= 4
    caster = scene.raycaster
    F = len(scene.faces)
    w = [a for a in data["arcs"] if a["witness"] is not None]
    assert w and all(set(a) >= {"a", "b", "witness"} for a in data["arcs"])
    seg = np.array([a["witness"] for a in w])
    fa = np.array([a["a"] if a["a"] < F else -1 for a in w])
    fb = np.array([a["b"] if a["b"] < F else -1 for a in w])
    assert not caster.occluded(seg[:, 0], seg[:, 1], fa, fb).any()


def test_bad_scene_and_bad_out_are_one_line_errors(tmp_path):
    r = runner.invoke(app, ["visibility", str(tmp_path / "missing.yaml"), "--out",
                            str(tmp_path / "g")])
    assert r.exit_code == 2 and r.output.startswith("error:") and r.output.count("\n") == 1
    assert not (tmp_path / "g").exists()
    (tmp_path / "g.txt").write_text("a file")
    r = runner.invoke(app, ["visibility", "office", "--out", str(tmp_path / "g.txt")])
    assert r.exit_code == 2 and "is a file; give a folder" in r.output


def test_cache_key_depends_on_scene_and_options(tmp_path):
    a = scene_of(box([0, 0, 0], [1, 1, 1]))
    b = scene_of(box([0, 0, 0], [1, 1, 2]))
    o1, o2 = GraphOptions().key(), GraphOptions(samples_per_node=6).key()
    assert graph_key(a.content_hash, o1) != graph_key(b.content_hash, o1)
    assert graph_key(a.content_hash, o1) != graph_key(a.content_hash, o2)
    assert graph_key(a.content_hash, o1) == graph_key(a.content_hash, GraphOptions(workers=2).key())
    g, loaded = cached_graph(a, folder=tmp_path)
    assert not loaded
    g2, loaded = cached_graph(a, folder=tmp_path)
    assert loaded and np.array_equal(g2.src, g.src) and np.array_equal(g2.witness, g.witness)
    # a corrupt cache entry is rebuilt, not trusted
    for f in tmp_path.iterdir():
        f.write_bytes(b"garbage")
    g3, loaded = cached_graph(a, folder=tmp_path)
    assert not loaded and np.array_equal(g3.dst, g.dst)


def test_round_trip_keeps_everything(tmp_path):
    scene = scene_of(box([0, 0, 0], [4, 4, 3], inward=True), box([1, 1, 0], [2, 2, 1]))
    g = build_graph(scene)
    h = load_graph(save_graph(g, tmp_path / "x.npz"))
    for k in ("src", "dst", "src_side", "dst_side", "status", "witness"):
        assert np.array_equal(getattr(g, k), getattr(h, k))
    assert h.stats["arcs"] == g.stats["arcs"] and h.content_hash == g.content_hash
    assert h.successors(0, -1).tolist() == g.successors(0, -1).tolist()


def test_oracle_option_is_flagged_lossy_and_not_taken_for_the_exact_graph(scene_file, tmp_path,
                                                                          monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "o"
    r = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--oracle-rays",
                            "50"])
    assert r.exit_code == 0, r.output
    assert "lossy" in r.output
    assert load_graph(out / "graph.npz").stats["lossy"] is True
    exact = _stats(runner.invoke(app, ["visibility", str(scene_file), "--out", str(out),
                                       "--json", "--workers", "1"]))
    assert exact["origin"] == "built"      # the oracle file is not reused
