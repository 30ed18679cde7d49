"""Layer-stack walls in the path solver: transmission and reflection use the stack's
coefficients (multilayer mode), Sionna's single slab in the compatibility mode."""

import numpy as np
import pytest

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, LayerStack, get_material
from raypath.physics.multilayer import surface_coefficients
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import quad_mesh

F = 3.5e9
LAM = SPEED_OF_LIGHT / F


def wall(material):
    """A vertical wall face in the plane x = 0 carrying ``material``."""
    v, t = quad_mesh(np.array([[0, -20, -10], [0, 20, -10], [0, 20, 10], [0, -20, 10]], float))
    return build_scene("wall", [MeshObject("wall", v, t, material)])


STACK = LayerStack("partition", ((get_material("itu_plasterboard"), 0.013),
                                 (get_material("itu_brick"), 0.1),
                                 (get_material("itu_plasterboard"), 0.013)))


@pytest.mark.parametrize("model", ["multilayer", "sionna_slab"])
def test_vacuum_wall_of_any_thickness_is_transparent(model):
    for thickness in (0.0, 0.05, 1.7):
        scene = wall(ConstantMaterial(name="air", relative_permittivity=1.0,
                                      conductivity_s_per_m=0.0, thickness_m=thickness))
        tx, rx = np.array([-3.0, 0.5, 1.0]), np.array([4.0, -1.0, 1.2])
        paths = PathSolver(max_num_reflections=0, max_num_transmissions=1, los=False,
                           surface_model=model)(scene, tx, [rx], F)
        assert paths.num_paths == 1 and paths.interaction_letters(0) == ["T"]
        d = np.linalg.norm(rx - tx)
        if model == "multilayer" or thickness == 0.0:
            assert paths.a[0] == pytest.approx(LAM / (4 * np.pi * d), rel=1e-12, abs=0)
        else:  # Sionna's slab carries the slab phase exp(-j k0 d cos(theta)) inside T
            assert abs(paths.a[0]) == pytest.approx(LAM / (4 * np.pi * d), rel=1e-12)


def test_transmission_through_a_stack_uses_the_stack_coefficient():
    scene = wall(STACK)
    tx, rx = np.array([-3.0, 0.5, 1.0]), np.array([4.0, -1.0, 1.0])   # equal heights: TE
    paths = PathSolver(max_num_reflections=0, max_num_transmissions=1, los=False,
                       surface_model="multilayer")(scene, tx, [rx], F)
    d = np.linalg.norm(rx - tx)
    theta = np.arccos(abs(rx[0] - tx[0]) / d)
    t_te = surface_coefficients(STACK, F, theta, "multilayer")[2]
    assert paths.a[0] == pytest.approx(LAM / (4 * np.pi * d) * t_te, rel=1e-10)


def test_reflection_from_a_stack_uses_the_stack_coefficient():
    scene = wall(STACK)
    tx, rx = np.array([-3.0, 0.5, 1.0]), np.array([-4.0, -1.0, 1.0])
    for model in ("multilayer", "sionna_slab"):
        paths = PathSolver(max_num_reflections=1, los=False, surface_model=model)(
            scene, tx, [rx], F)
        assert paths.num_paths == 1 and paths.interaction_letters(0) == ["R"]
        image = tx * [-1, 1, 1]
        d = np.linalg.norm(rx - image)
        theta = np.arccos(abs(rx[0] - image[0]) / d)
        if model == "multilayer":
            r_te = surface_coefficients(STACK, F, theta, "multilayer")[0]
            assert paths.a[0] == pytest.approx(LAM / (4 * np.pi * d) * r_te, rel=1e-10)
        else:  # a three-layer stack has no single-slab equivalent
            with pytest.raises(Exception):
                surface_coefficients(STACK, F, theta, "sionna_slab")
