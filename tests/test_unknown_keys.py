"""Unknown keys in scene, tunnel, radar, material and device mappings are errors that name
the key, suggest the closest allowed one and change nothing; a missing material is one
visible warning (README, "Scene files")."""

from __future__ import annotations

import pytest
import yaml
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.io.tunnel_file import tunnel_from_description

BOX = {"name": "b", "box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "material": "itu_glass"}


def _scene(**changes) -> dict:
    data = {"name": "keys", "objects": [dict(BOX)]}
    data.update(changes)
    return data


SCENE_CASES = [
    (_scene(objcts=[]), "unknown key 'objcts' (did you mean 'objects'?)"),
    (_scene(objects=[{**BOX, "materal": "itu_glass"}]),
     "object 'b': unknown key 'materal' (did you mean 'material'?)"),
    (_scene(objects=[{"name": "b", "box": {"min": [0, 0, 0], "maxx": [1, 1, 1]},
                      "material": "itu_glass"}]), "box: unknown key 'maxx' (did you mean 'max'?)"),
    (_scene(objects=[{"name": "c", "cylinder": {"centre": [0, 0], "radius": 1, "z": [0, 2],
                                                "segmnts": 8}, "material": "itu_glass"}]),
     "cylinder: unknown key 'segmnts' (did you mean 'segments'?)"),
    (_scene(objects=[{**BOX, "transform": {"translate": [1, 0, 0], "rotate_deg": 30}}]),
     "transform: unknown key 'rotate_deg' (did you mean 'rotate_z_deg'?)"),
    (_scene(transmitters=[{"name": "t", "positon": [0.5, 0.5, 2]}]),
     "transmitters[0]: unknown key 'positon' (did you mean 'position'?)"),
    (_scene(optical={"source": []}), "optical: unknown key 'source' (did you mean 'sources'?)"),
    (_scene(materials={"wall": {"eps_r": 4, "sigm": 0.01}}, objects=[{**BOX, "material": "wall"}]),
     "'sigm'"),
    (_scene(materials={"wall": {"eps_r": "four", "sigma": 0.01}},
            objects=[{**BOX, "material": "wall"}]), "eps_r"),
    (_scene(objects=[{**BOX, "material": "itu_glas"}]), "did you mean 'itu_glass'?"),
]


@pytest.mark.parametrize("data,message", SCENE_CASES)
def test_unknown_scene_keys_are_errors_with_a_suggestion(tmp_path, data, message):
    path = tmp_path / "keys.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RaypathError) as err:
        load_scene(path)
    assert message in str(err.value)
    assert "\n" not in str(err.value)
    # the CLI says it in one line, exit 2
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 2 and message in result.output
    assert result.output.count("\n") == 1 and "Traceback" not in result.output


def test_a_missing_material_is_concrete_with_a_warning(tmp_path):
    path = tmp_path / "bare.yaml"
    path.write_text(yaml.safe_dump(_scene(objects=[{"name": "b", "box": BOX["box"]}])))
    scene = load_scene(path)
    assert any("names no material: itu_concrete assumed" in w for w in scene.warnings)
    result = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert result.exit_code == 0 and "itu_concrete assumed" in result.stderr


TUNNEL = {"profile": {"shape": "rectangular", "width": 4, "height": 3},
          "sections": [{"kind": "straight", "length": 10}]}


@pytest.mark.parametrize("tunnel,message", [
    ({**TUNNEL, "sectons": []}, "unknown key 'sectons' (did you mean 'sections'?)"),
    ({**TUNNEL, "profile": {"shape": "rectangular", "width": 4, "heigth": 3}},
     "did you mean 'height'?"),
    ({**TUNNEL, "sections": [{"kind": "straight", "lenght": 10}]}, "did you mean 'length'?"),
    ({**TUNNEL, "materials": {"wals": "itu_concrete"}}, "did you mean 'walls'?"),
])
def test_unknown_tunnel_keys_are_errors_with_a_suggestion(tunnel, message):
    with pytest.raises(RaypathError, match=message.replace("(", r"\(").replace(")", r"\)")
                       .replace("?", r"\?")):
        tunnel_from_description({"tunnel": tunnel})


def test_unknown_radar_block_keys_are_errors_with_a_suggestion(tmp_path):
    path = tmp_path / "radar.yaml"
    path.write_text(yaml.safe_dump(_scene(radar={"tracks": [[0, -1, 1], [1, -1, 1]]})))
    result = CliRunner().invoke(app, ["radar", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "radar block: unknown key 'tracks' (did you mean 'track'?)" in result.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option,mapping,message", [
    ("--receiver", "{position: [2.5, 2.5, 0], normal: [0, 0, 1], area_m2: 1e-4, fov: 60}",
     "fov"),
    ("--source", "{position: [2.5, 2.5, 3], direction: [0, 0, -1], powr_w: 1}", "powr_w"),
])
def test_unknown_optical_device_keys_are_errors(tmp_path, option, mapping, message):
    result = CliRunner().invoke(app, ["ir", "barry1993_a", option, mapping, "--paths", "10",
                                      "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and message in result.output, result.output
    assert "did you mean" in result.output
