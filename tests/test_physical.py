"""The physical stage vectorised over frequencies equals the one-frequency evaluation."""

import numpy as np
import pytest

from raypath.physics.antennas import Antenna
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.field import path_response
from raypath.simulator.paths.solver import PathSolver, evaluate
from raypath.simulator.scene.devices import Receivers, Transmitter


@pytest.fixture(scope="module")
def canyon():
    scene = load_scene("street_canyon")
    solver = PathSolver(max_num_reflections=2, max_num_transmissions=2, max_depth=2)
    rx = np.array([[10.0, 3.0, 1.5], [25.0, -4.0, 1.5], [-30.0, 2.0, 2.0], [0.0, 40.0, 1.5], [0.0, 30.0, 1.5]])
    return scene, solver.trace(scene, [-40.0, 0.0, 8.0], rx)


@pytest.mark.parametrize("model", ["sionna_slab", "multilayer"])
def test_many_frequencies_equal_one_at_a_time(canyon, model):
    scene, geometry = canyon
    tx = Transmitter((-40.0, 0.0, 8.0), (0.3, 0.1, 0.0), Antenna("tr38901", "+45"))
    rxs = Receivers(geometry.receivers, (0.0, 0.2, 0.0), Antenna("dipole", "V"))
    freqs = np.array([0.9e9, 2.4e9, 3.5e9, 28e9])
    resp = path_response(scene, geometry, freqs, tx, rxs, model)
    assert resp.a.shape == (geometry.num_paths, 4) and geometry.num_paths > 10
    kinds = {tuple(row[:n]) for row, n in zip(geometry.types, geometry.num_interactions)}
    assert {(2, 2), (1, 2), (1, 1)} <= kinds   # through a building, mixed, double
    for k, f in enumerate(freqs):
        one = evaluate(scene, geometry, f, tx, rxs, model)
        np.testing.assert_allclose(resp.a[:, k], one.a, rtol=1e-13, atol=0)
        np.testing.assert_allclose(resp.jones[:, k], one.jones, rtol=1e-13, atol=1e-300)
    # frequency-dependent ITU materials: the reflected paths' |a| f is not constant
    refl = np.flatnonzero(geometry.num_interactions == 1)
    ratio = np.abs(resp.a[refl]) * freqs
    assert np.ptp(ratio / ratio[:, :1], axis=1).max() > 1e-3


def test_bad_frequencies_are_refused(canyon):
    scene, geometry = canyon
    for bad in ([], [1e9, -1.0], [np.nan], [[1e9]]):
        with pytest.raises(RaypathError, match="frequenc"):
            path_response(scene, geometry, bad)


def test_apply_interface_equals_the_operator_product():
    from raypath.physics.polarization import apply_interface, interface_operator
    rng = np.random.default_rng(3)
    k_in = rng.normal(size=(50, 3))
    k_in /= np.linalg.norm(k_in, axis=1, keepdims=True)
    normal = rng.normal(size=(50, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    k_out = k_in - 2 * np.einsum("ij,ij->i", k_in, normal)[:, None] * normal
    k_in[0] = normal[0]                                   # normal incidence: fallback TE vector
    k_out[0] = -normal[0]
    c_s, c_p = rng.normal(size=(2, 50)) + 1j * rng.normal(size=(2, 50))
    fields = rng.normal(size=(50, 3, 2)) + 1j * rng.normal(size=(50, 3, 2))
    np.testing.assert_allclose(apply_interface(k_in, k_out, normal, c_s, c_p, fields),
                               interface_operator(k_in, k_out, normal, c_s, c_p) @ fields,
                               rtol=1e-13, atol=1e-14)
