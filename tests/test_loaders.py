"""Loaders: shipped scenes, Sionna RT's XML scenes (against Sionna's own loader), mesh formats,
and every kind of bad input."""

import numpy as np
import pytest
import trimesh

from raypath.simulator.errors import SceneError
from raypath.simulator.io.scenes import load_scene, resolve_scene, shipped_scenes, sionna_scene_dir
from raypath.simulator.scene.shapes import box_mesh

SIONNA_SCENES = ["simple_reflector", "double_reflector", "triple_reflector", "floor_wall", "box",
                 "box_one_screen", "box_two_screens", "box_knife", "simple_wedge",
                 "simple_street_canyon", "simple_street_canyon_with_cars", "etoile", "munich"]


def test_required_scenes_are_shipped():
    assert {"office", "street_canyon", "barry1993_a", "two_rooms"} <= set(shipped_scenes())


@pytest.mark.parametrize("name", shipped_scenes())
def test_every_shipped_scene_loads(name):
    s = load_scene(name)
    summary = s.summary()
    assert summary["triangles"] > 0 and summary["faces"] > 0
    assert len(summary["content_hash"]) == 64
    assert np.all(s.bounds[1] > s.bounds[0])
    assert load_scene(name).content_hash == s.content_hash  # stable across loads


def test_shipped_scene_contents():
    office = load_scene("office")
    assert {"desk_1", "cabinet", "glass_partition"} <= set(office.object_names)
    assert [d.name for d in office.transmitters] == ["ap"]
    barry = load_scene("barry1993_a")
    np.testing.assert_allclose(barry.bounds, [[0, 0, 0], [5, 5, 3]])
    assert sorted(r for r in barry.object_reflectance) == [0.3, 0.8, 0.8]
    assert barry.extras["optical"]["sources"][0]["position"] == [2.5, 2.5, 3.0]
    walls = load_scene("two_rooms")
    partition = [m for m in walls.materials if m.name == "partition"][0]
    assert len(partition.layers) == 3 and partition.thickness_m == pytest.approx(0.126)


@pytest.mark.sionna
@pytest.mark.parametrize("name", SIONNA_SCENES)
def test_sionna_scenes_match_sionna_loader(sionna, name):
    ours = load_scene(f"sionna:{name}")
    theirs = sionna.load_scene(getattr(sionna.scene, name), merge_shapes=False)
    n_theirs = sum(s.face_count() for s in theirs.mi_scene.shapes())
    assert ours.stats["file_triangles"] == n_theirs
    assert ours.num_triangles == n_theirs - ours.stats["degenerate_removed"] - \
        ours.stats["duplicates_removed"]
    bbox = theirs.mi_scene.bbox()
    np.testing.assert_allclose(ours.bounds[0], np.array(bbox.min), atol=1e-4 * ours.scale)
    np.testing.assert_allclose(ours.bounds[1], np.array(bbox.max), atol=1e-4 * ours.scale)
    assert len(ours.object_names) == len(theirs.objects)
    # materials and thicknesses as Sionna reads them
    for obj in theirs.objects.values():
        k = ours.object_names.index(obj.name)
        tri = np.flatnonzero(ours.triangle_object == k)
        if not len(tri):
            continue
        mat = ours.materials[ours.triangle_material[tri[0]]]
        rm = obj.radio_material
        assert mat.name == f"itu_{rm.itu_type}"
        assert mat.thickness_m == pytest.approx(float(rm.thickness[0]), rel=1e-6)


def test_sionna_scene_without_sionna_installed(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "sionna" else real(name, *a))
    with pytest.raises(SceneError, match="validation extra"):
        resolve_scene("sionna:box")


def test_unknown_sionna_scene_lists_shipped():
    pytest.importorskip("sionna")
    with pytest.raises(SceneError, match="simple_street_canyon"):
        resolve_scene("sionna:no_such_scene")
    assert (sionna_scene_dir() / "box" / "box.xml").is_file()


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl", ".glb", ".off"])
def test_mesh_formats(tmp_path, suffix):
    v, t = box_mesh(np.zeros(3), np.array([2.0, 1.0, 1.0]))
    path = tmp_path / f"itu_brick{suffix}"
    trimesh.Trimesh(v, t, process=False).export(path)
    s = load_scene(path)
    assert s.num_triangles == 12 and len(s.faces) == 6 and len(s.wedges) == 12
    np.testing.assert_allclose(s.bounds, [[0, 0, 0], [2, 1, 1]], atol=1e-6)
    assert s.materials[0].name == "itu_brick"  # material from the object's name


def test_mesh_without_material_name_gets_default_with_warning(tmp_path):
    v, t = box_mesh(np.zeros(3), np.ones(3))
    path = tmp_path / "thing.ply"
    trimesh.Trimesh(v, t, process=False).export(path)
    s = load_scene(path)
    assert s.materials[0].name == "itu_concrete"
    assert any("itu_concrete" in w for w in s.warnings)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_yaml_scene_with_mesh_transform_and_user_materials(tmp_path):
    v, t = box_mesh(np.zeros(3), np.ones(3))
    trimesh.Trimesh(v, t, process=False).export(tmp_path / "cube.ply")
    p = _write(tmp_path, "s.yaml", """
name: custom
materials:
  paint: {eps_r: 4.0, sigma: 0.01, thickness: 0.05}
objects:
  - {name: cube, mesh: cube.ply, material: paint, transform: {scale: 2, rotate_z_deg: 90, translate: [10, 0, 0]}}
  - {name: plate, quad: [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], material: {material: itu_glass, thickness: 0.004}}
transmitters: [{name: tx, position: [0, 0, 5], power_dbm: 20}]
""")
    s = load_scene(p)
    assert s.name == "custom"
    np.testing.assert_allclose(s.bounds, [[0, 0, 0], [10, 2, 2]], atol=1e-12)
    names = {m.name: m for m in s.materials}
    assert names["paint"].eta(1e9).real == 4.0
    assert names["itu_glass"].thickness_m == 0.004
    assert s.transmitters[0].properties == {"power_dbm": 20}


def test_mitsuba_transforms_and_radio_material(tmp_path):
    v, t = box_mesh(np.zeros(3), np.ones(3))
    trimesh.Trimesh(v, t, process=False).export(tmp_path / "cube.ply")
    p = _write(tmp_path, "s.xml", """<scene version="2.1.0">
  <default name="th" value="0.3"/>
  <bsdf type="twosided" id="wall"><bsdf type="radio-material">
    <float name="relative_permittivity" value="4.5"/><float name="conductivity" value="0.2"/>
    <float name="thickness" value="$th"/></bsdf></bsdf>
  <shape type="ply" id="mesh-cube"><string name="filename" value="cube.ply"/>
    <ref id="wall" name="bsdf"/>
    <transform name="to_world"><scale value="2"/><rotate z="1" angle="90"/><translate x="5"/></transform>
  </shape>
  <shape type="rectangle" id="ground"><bsdf type="itu-radio-material"><string name="type" value="wet_ground"/></bsdf>
    <transform name="to_world"><scale x="10" y="10"/></transform></shape>
</scene>""")
    s = load_scene(p)
    np.testing.assert_allclose(s.bounds, [[-10, -10, 0], [10, 10, 2]], atol=1e-12)
    cube = s.materials[s.triangle_material[np.flatnonzero(s.triangle_object == 0)[0]]]
    assert cube.eta(1e9).real == 4.5 and cube.thickness_m == 0.3
    assert s.object_names == ("cube", "ground")
    # after scale 2, rotation by 90 degrees about z and translation by 5 along x
    cube_v = s.vertices[np.unique(s.triangles[s.triangle_object == 0])]
    np.testing.assert_allclose(cube_v.min(0), [3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cube_v.max(0), [5, 2, 2], atol=1e-12)


BAD_INPUTS = [
    ("missing.yaml", None, "not found"),
    ("scene.dwg", "x", "unsupported"),
    ("bad.yaml", "objects: [{name: a, box: {min: [0,0,0], max: [1,1,1]}, material: adamantium}]",
     "unknown material 'adamantium'; known materials: itu_asphalt_concrete"),
    ("broken.yaml", "objects: [unclosed", "cannot parse"),
    ("nobox.yaml", "objects: [{name: a, box: {min: [0,0,0], max: [0,1,1]}}]", "min < max"),
    ("two.yaml", "objects: [{name: a, quad: [[0,0,0],[1,0,0],[1,1,0],[0,1,0]], "
                 "box: {min: [0,0,0], max: [1,1,1]}}]", "exactly one"),
    ("empty.yaml", "objects: []", "non-empty"),
    ("refl.yaml", "objects: [{name: a, quad: [[0,0,0],[1,0,0],[1,1,0],[0,1,0]], reflectance: 2}]",
     "reflectance"),
    ("thick.yaml", "objects: [{name: a, quad: [[0,0,0],[1,0,0],[1,1,0],[0,1,0]], thickness: -1}]",
     "thickness"),
    ("dev.yaml", "objects: [{name: a, quad: [[0,0,0],[1,0,0],[1,1,0],[0,1,0]]}]\n"
                 "transmitters: [{name: t, position: [0, .nan, 0]}]", "finite"),
    ("broken.ply", "ply\nformat ascii 1.0\nelement vertex 3\n", "cannot read mesh"),
    ("nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "NaN or infinite"),
    ("bad.xml", "<scene version='2.1.0'><bsdf type='diffuse' id='x'/></scene>",
     "supported: itu-radio-material"),
    ("badref.xml", "<scene version='2.1.0'><shape type='rectangle' id='r'><ref id='nope'/></shape>"
                   "</scene>", "unknown bsdf 'nope'"),
    ("notxml.xml", "<scene", "cannot parse XML"),
    ("huge.obj", "v 0 0 0\nv 2e6 0 0\nv 0 1 0\nf 1 2 3\n", "max_extent_m"),
]


@pytest.mark.parametrize("name,text,message", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_gives_clear_error(tmp_path, name, text, message):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    assert message in str(err.value)
    assert "\n" not in str(err.value)
