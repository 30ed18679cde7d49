"""Path solver against closed forms, independent geometry checks and stiff inputs."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.antennas import Antenna
from raypath.physics.materials import SPEED_OF_LIGHT, get_material
from raypath.physics.multilayer import sionna_slab_coefficients
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver, evaluate
from raypath.simulator.scene.devices import Receivers, Transmitter
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import quad_mesh
from references.path_checks import check_geometry_independently

F = 3.5e9
LAM = SPEED_OF_LIGHT / F


def plate_scene(corners, material="itu_concrete", thickness=0.1, name="plates"):
    objs = []
    for k, c in enumerate(corners):
        v, t = quad_mesh(np.asarray(c, float))
        objs.append(MeshObject(name=f"p{k}", vertices=v, triangles=t,
                               material=get_material(material, thickness_m=thickness)))
    return build_scene(name, objs)


def ground(size, z=0.0, **kw):
    s = size
    return plate_scene([[[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]]], **kw)


# ------------------------------------------------------------------ closed forms
def test_los_is_real_lambda_over_4pi_d_with_delay_d_over_c():
    scene = ground(1.0, z=-50.0)
    tx, rx = np.array([0.0, 0.0, 1.0]), np.array([[3.0, 4.0, 1.0], [0.3, 0.0, 11.0]])
    ps = PathSolver(0)(scene, tx, rx, F)
    assert ps.num_paths == 2 and np.all(ps.num_interactions == 0)
    d = np.linalg.norm(rx - tx, axis=1)[ps.rx]
    np.testing.assert_allclose(ps.a, LAM / (4 * np.pi * d), rtol=1e-12)
    assert np.all(ps.a.imag == 0)
    np.testing.assert_allclose(ps.delay_s, d / SPEED_OF_LIGHT, rtol=1e-14)


def test_los_on_the_vertical_axis_follows_the_pole_convention():
    """Along z, theta_hat(theta=0, phi=0) = +x but theta_hat(pi, 0) = -x: a = -lambda/(4 pi d).

    Sionna RT 2.2 gives the same sign (measured: -6.8162e-4 for d = 10 m at 3.5 GHz).
    """
    scene = ground(1.0, z=-50.0)
    ps = PathSolver(0)(scene, [0.0, 0.0, 1.0], [[0.0, 0.0, 11.0]], F)
    np.testing.assert_allclose(ps.a, -LAM / (4 * np.pi * 10.0), rtol=1e-12)


@pytest.mark.parametrize("pol,coef", [("V", "r_tm"), ("H", "r_te")])
def test_two_ray_ground_reflection_is_the_slab_coefficient(pol, coef):
    """a_R / a_LOS = Gamma d_LOS / d_R with Gamma the slab's TM (V) or TE (H) coefficient.

    (For H antennas facing each other both coefficients are negative: phi_hat of the
    departure and of the arrival direction are opposite, as in Sionna.)
    """
    scene = ground(200.0, material="itu_concrete", thickness=0.1)
    h1, h2, dist = 10.0, 1.5, 37.0
    ant = Antenna("iso", pol)
    ps = PathSolver(1)(scene, Transmitter((0.0, 0.0, h1), antenna=ant),
                       Receivers(np.array([[dist, 0.0, h2]]), antenna=ant), F)
    assert ps.num_paths == 2
    r = int(np.flatnonzero(ps.num_interactions == 1)[0])
    los = 1 - r
    length = np.hypot(dist, h1 + h2)
    d_los = np.hypot(dist, h1 - h2)
    np.testing.assert_allclose(ps.length_m[r], length, rtol=1e-12)
    np.testing.assert_allclose(ps.vertices[r, 0], [dist * h1 / (h1 + h2), 0, 0], atol=1e-12)
    np.testing.assert_allclose(abs(ps.a[los]), LAM / (4 * np.pi * d_los), rtol=1e-12)
    theta = np.arctan2(dist, h1 + h2)
    c = getattr(sionna_slab_coefficients(get_material("itu_concrete").eta(F), 0.1, F, theta), coef)
    np.testing.assert_allclose(ps.a[r] / ps.a[los], c * d_los / length, rtol=1e-9)


def test_two_ray_far_field_fourth_power_law_over_metal():
    """|a_LOS + a_R exp(-j k delta)| -> h1 h2 / d^2 when r_TE -> -1 at grazing (metal, H)."""
    scene = ground(1e5, material="itu_metal", thickness=0.1)
    h1, h2, d = 5.0, 2.0, 20_000.0
    ant = Antenna("iso", "H")
    ps = PathSolver(1)(scene, Transmitter((0, 0, h1), antenna=ant),
                       Receivers(np.array([[d, 0, h2]]), antenna=ant), F)
    assert ps.num_paths == 2
    total = np.sum(ps.a * np.exp(-2j * np.pi * F * ps.delay_s))
    np.testing.assert_allclose(abs(total), h1 * h2 / d ** 2, rtol=2e-3)


def corner_scene(size=10.0):
    s = size
    return plate_scene([[[0, 0, 0], [s, 0, 0], [s, s, 0], [0, s, 0]],
                        [[0, 0, 0], [0, s, 0], [0, s, s], [0, 0, s]],
                        [[0, 0, 0], [0, 0, s], [s, 0, s], [s, 0, 0]]], material="itu_metal")


@pytest.mark.parametrize("pruning", ["none", "beam"])
def test_corner_reflector_has_the_seven_images(pruning):
    scene = corner_scene()
    tx, rx = np.array([1.0, 2.0, 1.5]), np.array([[2.5, 1.2, 3.0]])
    ps = PathSolver(3, pruning=pruning)(scene, tx, rx, F)
    images = np.array([[sx * tx[0], sy * tx[1], sz * tx[2]]
                       for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)])
    expected = np.sort(np.linalg.norm(images - rx[0], axis=1))
    assert ps.num_paths == 8
    np.testing.assert_allclose(np.sort(ps.length_m), expected, rtol=1e-12)
    assert sorted(np.bincount(ps.num_interactions)) == [1, 1, 3, 3]
    for i in range(ps.num_paths):
        check_geometry_independently(scene, ps, i)


def _key(ps, i, reverse=False):
    f = tuple(ps.primitives[i, :ps.num_interactions[i]])
    return f[::-1] if reverse else f


def test_reciprocity_swapping_tx_and_rx():
    scene = load_scene("sionna:simple_street_canyon")
    a, b = np.array([0.0, 0.0, 10.0]), np.array([20.0, 30.0, 1.5])
    solver = PathSolver(3, 1, max_depth=3)
    fwd, bwd = solver(scene, a, [b], F), solver(scene, b, [a], F)
    assert fwd.num_paths == bwd.num_paths > 5
    back = {_key(bwd, i, reverse=True): i for i in range(bwd.num_paths)}
    for i in range(fwd.num_paths):
        j = back[_key(fwd, i)]
        np.testing.assert_allclose(fwd.delay_s[i], bwd.delay_s[j], rtol=1e-12)
        np.testing.assert_allclose(fwd.a[i], bwd.a[j], rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("max_r,max_t,depth", [(3, 0, 3), (2, 2, 3)])
def test_brute_force_and_beam_pruning_give_identical_path_sets(max_r, max_t, depth):
    scene = load_scene("sionna:simple_street_canyon")
    rng = np.random.default_rng(7)
    lo, hi = scene.bounds
    rx = np.column_stack([rng.uniform(lo[0], hi[0], 40), rng.uniform(lo[1], hi[1], 40),
                          rng.uniform(1.0, 3.0, 40)])
    tx = [5.0, 2.0, 12.0]
    brute = PathSolver(max_r, max_t, depth, pruning="none")(scene, tx, rx, F)
    beam = PathSolver(max_r, max_t, depth, pruning="beam")(scene, tx, rx, F)
    assert brute.num_paths == beam.num_paths > 40
    assert sum(beam.metadata["stats"]["candidates"]) < sum(brute.metadata["stats"]["candidates"])
    for name in ("rx", "num_interactions", "types", "primitives"):
        np.testing.assert_array_equal(getattr(brute, name), getattr(beam, name))
    np.testing.assert_array_equal(brute.a, beam.a)


def test_vectorised_over_receivers_equals_one_call_per_receiver():
    scene = load_scene("sionna:simple_street_canyon")
    rx = np.array([[30.0, 5.0, 1.5], [-40.0, -3.0, 2.0], [20.0, 30.0, 1.5]])
    solver = PathSolver(2, 1, 3)
    together = solver(scene, [0, 0, 10], rx, F)
    for r in range(3):
        alone = solver(scene, [0, 0, 10], rx[r:r + 1], F)
        sel = together.of_rx(r)
        np.testing.assert_array_equal(together.primitives[sel], alone.primitives)
        np.testing.assert_allclose(together.a[sel], alone.a, rtol=1e-13)


def test_found_paths_pass_the_independent_geometry_check():
    scene = load_scene("sionna:simple_street_canyon")
    ps = PathSolver(3, 1, 3)(scene, [0, 0, 10], [[30, 5, 1.5], [20, 30, 1.5]], F)
    for i in range(ps.num_paths):
        check_geometry_independently(scene, ps, i)


def test_physical_stage_reruns_without_tracing():
    scene = load_scene("sionna:floor_wall")
    solver = PathSolver(2, 1)
    geom = solver.trace(scene, [-1.0, 0.2, 1.5], [[1.5, -0.3, 1.0]])
    p1 = evaluate(scene, geom, 1e9)
    p2 = evaluate(scene, geom, 28e9)
    np.testing.assert_array_equal(p1.delay_s, p2.delay_s)
    assert not np.allclose(np.abs(p1.a) * 1e9, np.abs(p2.a) * 28e9)


def test_pathset_is_immutable_and_masked():
    scene = load_scene("sionna:simple_reflector")
    ps = PathSolver(1)(scene, [-0.5, 0, 1], [[0.5, 0, 1]], F)
    with pytest.raises(ValueError):
        ps.a[0] = 0
    v = ps.masked("vertices")
    los = int(np.flatnonzero(ps.num_interactions == 0)[0])
    assert v.mask[los].all()
    dense = ps.dense("delay_s")
    assert dense.shape == (1, 2) and not dense.mask.any()


def test_antenna_patterns_and_polarisation_mismatch():
    scene = ground(1.0, z=-50.0)
    tx = Transmitter((0.0, 0.0, 0.0), antenna=Antenna("iso", "V"))
    rx_h = Receivers(np.array([[10.0, 0.0, 0.0]]), antenna=Antenna("iso", "H"))
    ps = PathSolver(0)(scene, tx, rx_h, F)
    assert abs(ps.a[0]) < 1e-12 * LAM
    dip = Antenna("hw_dipole", "V")
    ps = PathSolver(0)(scene, Transmitter((0, 0, 0), antenna=dip),
                       Receivers(np.array([[10.0, 0, 0]]), antenna=dip), F)
    np.testing.assert_allclose(ps.a[0], 1.643 * LAM / (4 * np.pi * 10), rtol=1e-12)
    x45 = Antenna("iso", "+45")
    ps = PathSolver(0)(scene, Transmitter((0, 0, 0), antenna=x45),
                       Receivers(np.array([[10.0, 0, 0]]), antenna=Antenna("iso", "V")), F)
    np.testing.assert_allclose(ps.a[0], np.cos(np.pi / 4) * LAM / (4 * np.pi * 10), rtol=1e-12)


# ------------------------------------------------------------------ stiff cases
def test_receiver_on_a_face_gives_finite_paths():
    scene = load_scene("sionna:simple_street_canyon")
    ps = PathSolver(2, 1, 3)(scene, [0, 0, 10], [[30, 5, 0.0]], F)
    assert ps.num_paths >= 1 and np.all(np.isfinite(ps.a))
    # no reflection on the face the receiver stands on
    assert not np.any((ps.num_interactions > 0) &
                      np.any(ps.vertices[:, :, 2] == 0.0, axis=1) & (ps.types[:, -1] == 1)
                      & np.all(np.abs(ps.vertices[np.arange(ps.num_paths), ps.num_interactions - 1]
                                      - [30, 5, 0]) < 1e-9, axis=1))


def test_coincident_transmitter_and_receiver():
    scene = load_scene("sionna:box")
    p = [1.0, -1.0, 2.0]
    ps = PathSolver(2)(scene, p, [p], F)
    assert np.all(ps.num_interactions > 0)          # no zero-length LOS
    assert np.all(np.isfinite(ps.a)) and ps.num_paths >= 6


def test_collinear_with_an_edge():
    scene = load_scene("sionna:simple_reflector")
    ps = PathSolver(2)(scene, [-1.0, 0.5, 0.0], [[1.0, 0.5, 0.0]], F)
    assert np.all(np.isfinite(ps.a))
    assert np.all(ps.num_interactions == 0)         # grazing along the edge: no reflection


def test_grazing_incidence_89_99_degrees():
    scene = ground(1e4, material="itu_concrete")
    theta = np.deg2rad(89.99)
    h = 1.0
    x = 2 * h * np.tan(theta)
    ps = PathSolver(1)(scene, [0, 0, h], [[x, 0, h]], F)
    assert ps.num_paths == 2
    r = int(np.flatnonzero(ps.num_interactions == 1)[0])
    c = sionna_slab_coefficients(get_material("itu_concrete").eta(F), 0.1, F, theta).r_tm
    np.testing.assert_allclose(ps.a[r], LAM / (4 * np.pi * ps.length_m[r]) * c, rtol=1e-6)
    assert abs(c + 1) < 0.01


@pytest.mark.parametrize("point", [(0.0, 0.0), (0.5, 0.5), (0.5, 0.0), (-0.5, -0.5)])
def test_reflection_on_seam_edge_or_vertex_counted_once(point):
    scene = load_scene("sionna:simple_reflector")   # one square face, two triangles
    px, py = point
    tx, rx = [px - 0.3, py + 0.1, 1.0], [[px + 0.3, py - 0.1, 1.0]]
    ps = PathSolver(1)(scene, tx, rx, F)
    assert np.count_nonzero(ps.num_interactions == 1) == 1
    r = int(np.flatnonzero(ps.num_interactions == 1)[0])
    np.testing.assert_allclose(ps.vertices[r, 0], [px, py, 0.0], atol=1e-12)


@pytest.mark.parametrize("size", [1e-3, 1e5])
def test_tiny_and_huge_scenes(size):
    s = size / 2
    scene = plate_scene([[[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]],
                         [[-s, s, 0], [s, s, 0], [s, s, s], [-s, s, s]]], material="itu_metal")
    tx, rx = np.array([-0.2, -0.1, 0.3]) * size, np.array([[0.25, 0.2, 0.2]]) * size
    ps = PathSolver(2)(scene, tx, rx, 3e8 / size * 10)
    assert ps.num_paths == 4
    lengths = np.sort(ps.length_m) / size
    ref = PathSolver(2)(plate_scene([[[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
                                     [[-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, 0.5, 0.5],
                                      [-0.5, 0.5, 0.5]]], material="itu_metal"),
                        tx / size, rx / size, 3e9)
    np.testing.assert_allclose(lengths, np.sort(ref.length_m), rtol=1e-9)
    assert np.all(np.isfinite(ps.a))


@pytest.mark.parametrize("f,warns", [(30e6, True), (300e9, False)])
def test_extreme_frequencies_are_finite_and_warn_outside_validity(f, warns):
    scene = load_scene("sionna:floor_wall")      # P.2040 concrete/brick: 1-100 (40), 110-330 GHz
    ps = PathSolver(2, 1)(scene, [-1.0, 0.2, 1.5], [[1.5, -0.3, 1.0]], f)
    assert ps.num_paths >= 2 and np.all(np.isfinite(ps.a)) and np.all(ps.a != 0)
    assert bool(ps.metadata["warnings"]) == warns


def test_bad_input_is_refused():
    scene = load_scene("sionna:simple_reflector")
    with pytest.raises(RaypathError):
        PathSolver(1)(scene, [0, 0, np.nan], [[0, 0, 1]], F)
    with pytest.raises(RaypathError):
        PathSolver(-1)
    with pytest.raises(RaypathError):
        PathSolver(1)(scene, [0, 0, 1], [[0, 0, 2]], -5.0)
    with pytest.raises(RaypathError, match="unknown pruning"):
        PathSolver(1, pruning="magic")


def _room_image_counts(max_order):
    """Paths with exactly k reflections in a closed rectangular room (every image is valid):
    sum over kx + ky + kz = k of c(kx) c(ky) c(kz), with c(0) = 1 and c(k >= 1) = 2."""
    c = lambda k: 1 if k == 0 else 2  # noqa: E731
    return [sum(c(kx) * c(ky) * c(k - kx - ky) for kx in range(k + 1) for ky in range(k + 1 - kx))
            for k in range(max_order + 1)]


def test_rectangular_room_image_counts_up_to_six_reflections():
    scene = load_scene("sionna:box")            # closed metal box, 10 x 10 x 5 m
    tx, rx = [1.13, -0.71, 2.29], [[-2.37, 3.41, 1.53]]
    ps = PathSolver(6)(scene, tx, rx, F)
    assert list(np.bincount(ps.num_interactions)) == _room_image_counts(6) == \
        [1, 6, 18, 38, 66, 102, 146]
    brute = PathSolver(4, pruning="none")(scene, tx, rx, F)
    beam = PathSolver(4, pruning="beam")(scene, tx, rx, F)
    np.testing.assert_array_equal(brute.primitives, beam.primitives)
    np.testing.assert_array_equal(brute.a, beam.a)


def test_small_batches_give_the_same_paths(monkeypatch):
    import raypath.simulator.paths.candidates as cand
    import raypath.simulator.paths.image_method as paths_mod

    scene = load_scene("sionna:simple_street_canyon")
    rx = np.array([[30.0, 5.0, 1.5], [-40.0, -3.0, 2.0], [20.0, 30.0, 1.5], [5.0, -20.0, 1.5]])
    ref = PathSolver(3, 1, 3)(scene, [0, 0, 10], rx, F)
    monkeypatch.setattr(cand, "APERTURE_CHUNK", 7)
    monkeypatch.setattr(paths_mod, "BEAM_CHUNK", 37)
    small = PathSolver(3, 1, 3)(scene, [0, 0, 10], rx, F)
    np.testing.assert_array_equal(ref.primitives, small.primitives)
    np.testing.assert_array_equal(ref.a, small.a)


def test_multilayer_model_and_fallback_for_layer_stacks():
    """Exact stack vs Sionna's slab on one slab: same R; T differs by exp(+j k0 d cos theta)
    only (the stack's T is referred to the free-space path through the wall)."""
    scene = load_scene("sionna:floor_wall")
    tx, rx = [-1.0, 0.2, 1.5], [[1.5, -0.3, 1.0]]
    slab = PathSolver(1, 1)(scene, tx, rx, F)
    exact = PathSolver(1, 1, surface_model="multilayer")(scene, tx, rx, F)
    np.testing.assert_array_equal(slab.primitives, exact.primitives)
    k0 = 2 * np.pi / LAM
    for i in range(slab.num_paths):
        if slab.num_interactions[i] == 0:
            continue
        if slab.types[i, 0] == 1:
            np.testing.assert_allclose(exact.a[i], slab.a[i], rtol=1e-9)
        else:
            f = slab.primitives[i, 0]
            k = slab.vertices[i, 0] - slab.transmitters[0]
            cos_t = abs(k @ scene.faces.normal[f]) / np.linalg.norm(k)
            d = scene.material_of_face(f).thickness_m
            np.testing.assert_allclose(exact.a[i], slab.a[i] * np.exp(1j * k0 * d * cos_t),
                                       rtol=1e-9)
    stacked = load_scene("two_rooms")              # a 3-layer partition wall
    ps = PathSolver(1, 1)(stacked, stacked.transmitters[0].position,
                          [d.position for d in stacked.receivers], F)
    assert any("layers" in w for w in ps.metadata["warnings"])
    assert np.all(np.isfinite(ps.a))


@pytest.mark.slow
def test_one_hundred_thousand_receivers_in_one_call():
    scene = load_scene("sionna:simple_street_canyon")
    rng = np.random.default_rng(11)
    lo, hi = scene.bounds
    n = 100_000
    rx = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                          np.full(n, 1.5)])
    solver = PathSolver(2)
    ps = solver(scene, [0, 0, 10], rx, F)
    assert ps.num_rx == n and ps.num_paths > n // 2 and np.all(np.isfinite(ps.a))
    for r in rng.choice(n, 20, replace=False):
        alone = solver(scene, [0, 0, 10], rx[r:r + 1], F)
        np.testing.assert_array_equal(ps.primitives[ps.of_rx(r)], alone.primitives)


def test_jones_matrix_reproduces_a_for_v_and_h_antennas():
    """In the (theta_hat, phi_hat) bases: V/V gives a = J[0, 0]; H/H gives a = -J[1, 1]
    (the receiver's phi_hat of the arrival direction is minus that of the propagation)."""
    scene = load_scene("sionna:simple_street_canyon")
    rx = np.array([[30.0, 5.0, 1.5], [20.0, 30.0, 1.5]])
    v = PathSolver(3, 1, 3)(scene, [0, 0, 10], rx, F)
    np.testing.assert_allclose(v.a, v.jones[:, 0, 0], rtol=1e-12, atol=1e-18)
    h_ant = Antenna("iso", "H")
    h = PathSolver(3, 1, 3)(scene, Transmitter((0, 0, 10), antenna=h_ant),
                            Receivers(rx, antenna=h_ant), F)
    np.testing.assert_allclose(h.a, -h.jones[:, 1, 1], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(h.jones, v.jones, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("layout", ["spread", "line", "same_point"])
def test_receiver_tiles_do_not_change_the_paths(layout):
    scene = load_scene("sionna:simple_street_canyon")
    rng = np.random.default_rng(5)
    lo, hi = scene.bounds
    n = 600
    if layout == "spread":
        rx = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                              rng.uniform(0.5, 20.0, n)])
    elif layout == "line":
        rx = np.column_stack([np.linspace(-80, 80, n), np.full(n, 2.0), np.full(n, 1.5)])
    else:
        rx = np.tile([30.0, 5.0, 1.5], (n, 1))
    solver = PathSolver(3, 1, 3)
    ps = solver(scene, [0, 0, 10], rx, F)
    for r in rng.choice(n, 8, replace=False):
        alone = solver(scene, [0, 0, 10], rx[r:r + 1], F)
        np.testing.assert_array_equal(ps.primitives[ps.of_rx(r)], alone.primitives)
        np.testing.assert_allclose(ps.a[ps.of_rx(r)], alone.a, rtol=1e-12)


def test_no_path_slips_through_the_foot_of_a_wall():
    """A receiver inside a closed block whose ground reflection point falls exactly on the
    block's wall foot (the image method puts it on the line where the ground meets the
    wall): the path would enter the block through that line; the chord test at the
    interaction point blocks it. Without transmissions nothing reaches the inside."""
    from references.scene_builders import street_scene

    scene = street_scene()
    tx = np.array([-20.0, -1.0, 6.0])
    inside = np.array([[-13.75, 13.75, 1.5], [-13.75, 13.583333333333334, 1.5]])
    paths = PathSolver(max_num_reflections=2)(scene, tx, inside, 3.5e9)
    assert paths.num_paths == 0
    outside = PathSolver(max_num_reflections=2)(scene, tx, [[-16.25, 13.75, 1.5]], 3.5e9)
    assert outside.num_paths > 0
