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


def test_build_then_load_from_out_and_cache(scene_file, tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "g.npz"
    first = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--stats-json",
                                "--workers", "1"])
    assert first.exit_code == 0, first.output
    s1 = json.loads(first.output)
    assert s1["origin"] == "built" and out.is_file() and s1["arcs"] > 0
    again = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--stats-json"])
    assert json.loads(again.output)["origin"] == f"loaded from {out}"
    other = tmp_path / "h.npz"
    third = runner.invoke(app, ["visibility", str(scene_file), "--out", str(other), "--stats-json"])
    assert json.loads(third.output)["origin"] == "loaded from cache"
    # other options -> other key -> rebuilt
    fourth = runner.invoke(app, ["visibility", str(scene_file), "--out", str(other), "--stats-json",
                                 "--max-cells", "10"])
    assert json.loads(fourth.output)["origin"] == "built"


def test_json_export_refers_to_file_triangles(scene_file, tmp_path, monkeypatch):
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))
    out, js = tmp_path / "g.npz", tmp_path / "g.json"
    result = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--json", str(js)])
    assert result.exit_code == 0, result.output
    assert "arcs" in result.output
    data = json.loads(js.read_text())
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
    r = runner.invoke(app, ["visibility", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "g.npz")])
    assert r.exit_code == 2 and "error" in r.output
    r = runner.invoke(app, ["visibility", "office", "--out", str(tmp_path / "g.txt")])
    assert r.exit_code == 2 and ".npz" in r.output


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
    out = tmp_path / "o.npz"
    r = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--oracle-rays",
                            "50"])
    assert r.exit_code == 0, r.output
    assert "lossy" in r.output
    assert load_graph(out).stats["lossy"] is True
    exact = runner.invoke(app, ["visibility", str(scene_file), "--out", str(out), "--stats-json",
                                "--workers", "1"])
    assert json.loads(exact.output)["origin"] == "built"      # the oracle file is not reused
