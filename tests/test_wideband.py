"""Wideband channels against closed forms: free space, two paths, a frequency-dependent slab,
the frequency-flat approximation, Parseval, chunking, taps and bad input."""

import numpy as np
import pytest

from raypath.physics.signals import frequency_grid, time_channel_taps, window
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.wideband import channel as wb

C = 299792458.0
EPS0 = 8.8541878128e-12


def wall_scene(tmp_path, material="itu_metal", thickness=None):
    """One vertical 20 m x 10 m quad in the plane x = 5 (a reflector beside the devices)."""
    extra = f"\n    thickness: {thickness}" if thickness is not None else ""
    text = f"""name: wall
objects:
  - name: wall
    quad: [[5, -10, -5], [5, 10, -5], [5, 10, 5], [5, -10, 5]]
    material: {material}{extra}
"""
    p = tmp_path / f"wall_{material}.yaml"
    p.write_text(text)
    return load_scene(p)


TX, RX = np.array([0.0, 0.0, 0.0]), np.array([2.0, 3.0, 0.0])


def traced(scene, reflections=1, rx=RX):
    return PathSolver(reflections, 0).trace(scene, TX, np.atleast_2d(rx))


def test_single_los_is_exactly_free_space(tmp_path):
    scene = wall_scene(tmp_path)
    g = traced(scene, reflections=0)
    assert g.num_paths == 1
    f = frequency_grid(1e9, 6e9, 4097)
    d = np.linalg.norm(RX - TX)
    free = C / (4 * np.pi * f * d) * np.exp(-2j * np.pi * f * d / C)
    ch = wb.channel(scene, g, f)
    np.testing.assert_allclose(ch.H[0], free, rtol=1e-12, atol=0)
    assert ch.delay_s[0] == pytest.approx(d / C, rel=1e-15)
    assert ch.a[0] == pytest.approx(C / (4 * np.pi * 3.5e9 * d), rel=1e-12)   # at the centre


def _slab_r_te(f_hz, theta, a, b, c, d, thickness):
    """ITU-R P.2040-3 single slab (eqs. 37, 43-44), TE, written out independently."""
    f_ghz = f_hz / 1e9
    eta = a * f_ghz ** b - 1j * (c * f_ghz ** d) / (2 * np.pi * f_hz * EPS0)
    root = np.sqrt(eta - np.sin(theta) ** 2)
    r = (np.cos(theta) - root) / (np.cos(theta) + root)
    q = 2 * np.pi * f_hz / C * thickness * root
    ph = np.exp(-2j * q)
    return r * (1 - ph) / (1 - r * r * ph)


def test_frequency_dependent_material_changes_h_as_the_model_predicts(tmp_path):
    """Concrete (eps_r = 5.24, sigma = 0.0462 f^0.7822 [S/m], f in GHz), 5 cm slab: the
    reflected path's H(f) is R_TE(f) lambda / (4 pi L) exp(-j 2 pi f tau) (V antennas, a
    horizontal plane of incidence: TE)."""
    scene = wall_scene(tmp_path, "itu_concrete", thickness=0.05)
    g = traced(scene)
    refl = np.flatnonzero(g.num_interactions == 1)
    assert len(refl) == 1
    f = frequency_grid(1e9, 6e9, 501)
    ch = wb.channel(scene, g, f)
    image = np.array([10.0, 0.0, 0.0])
    length = np.linalg.norm(RX - image)
    theta = np.arccos(abs((RX - image)[0]) / length)
    expected_r = _slab_r_te(f, theta, 5.24, 0.0, 0.0462, 0.7822, 0.05)
    d = np.linalg.norm(RX - TX)
    los = C / (4 * np.pi * f * d) * np.exp(-2j * np.pi * f * d / C)
    reflected = (ch.H[0] - los) * np.exp(2j * np.pi * f * length / C) * 4 * np.pi * f * length / C
    np.testing.assert_allclose(reflected, expected_r, rtol=1e-9, atol=1e-12)
    assert np.ptp(np.abs(expected_r)) > 0.1            # the slab really is frequency selective
    # The frequency-flat approximation keeps R at the centre frequency only.
    flat = wb.channel(scene, g, f, frequency_flat=True)
    k = np.argmin(np.abs(f - 3.5e9))
    assert abs(flat.H[0, k] - ch.H[0, k]) < 1e-12 * abs(ch.H[0, k])
    assert np.max(np.abs(flat.H[0] - ch.H[0])) > 0.05 * np.max(np.abs(ch.H[0]))


def test_frequency_flat_equals_full_at_the_centre_frequency():
    scene = load_scene("two_rooms")
    g = PathSolver(2, 1).trace(scene, [2.0, 2.0, 1.5], [[4.0, 1.0, 1.5], [8.0, 2.5, 1.5]])
    f = frequency_grid(2e9, 5e9, 301)          # odd: the centre 3.5 GHz is a grid point
    full = wb.channel(scene, g, f, surface_model="multilayer")
    flat = wb.channel(scene, g, f, surface_model="multilayer", frequency_flat=True)
    k = 150
    assert f[k] == pytest.approx(3.5e9)
    np.testing.assert_allclose(flat.H[:, k], full.H[:, k], rtol=1e-12)
    np.testing.assert_array_equal(flat.a, full.a)
    assert full.center_frequency_hz == pytest.approx(3.5e9)


def test_two_path_ifft_peaks_at_the_delays_with_the_right_amplitudes(tmp_path):
    scene = wall_scene(tmp_path, "itu_metal")
    g = traced(scene)
    assert g.num_paths == 2
    f = frequency_grid(3e9, 4e9, 1024)         # df ~ 0.98 MHz: unambiguous over 1 us
    ch = wb.channel(scene, g, f)
    t, r = wb.impulse_response(ch, window_name="hann", oversampling=16)
    w = window("hann", len(f))
    lengths = np.array([np.linalg.norm(RX - TX), np.linalg.norm(RX - [10.0, 0.0, 0.0])])
    dt = t[1] - t[0]
    for i, L in enumerate(lengths):
        tau = L / C
        # window-weighted mean coefficient over the band (|R| of the metal ~ 1)
        amp = np.sum(w * C / (4 * np.pi * f * L)) / w.sum()
        near = np.abs(t - tau) < 3 * dt
        k = np.flatnonzero(near)[np.argmax(np.abs(r[0, near]))]
        assert abs(t[k] - tau) <= 0.5 * dt + 1e-15
        assert abs(r[0, k]) == pytest.approx(amp, rel=3e-3)
    # the two largest local maxima are the two paths
    mag = np.abs(r[0])
    peaks = np.flatnonzero((mag > np.roll(mag, 1)) & (mag >= np.roll(mag, -1)))
    top = peaks[np.argsort(mag[peaks])[-2:]]
    np.testing.assert_allclose(np.sort(t[top]), lengths / C, atol=dt)


@pytest.mark.parametrize("win,over", [("rectangular", 1), ("hann", 4), ("blackman", 2)])
def test_parseval_on_the_impulse_response(win, over):
    scene = load_scene("two_rooms")
    g = PathSolver(2, 1).trace(scene, [2.0, 2.0, 1.5], [[8.0, 2.5, 1.5]])
    f = frequency_grid(1e9, 6e9, 2048)
    ch = wb.channel(scene, g, f, surface_model="multilayer")
    t, r = wb.impulse_response(ch, "gaussian", window_name=win, oversampling=over)
    w = window(win, len(f))
    spectrum = ch.H * wb.pulse_spectrum("gaussian", f)
    n = len(t)
    energy_t = np.sum(np.abs(r) ** 2, axis=-1)
    energy_f = n / w.sum() ** 2 * np.sum(np.abs(w * spectrum) ** 2, axis=-1)
    np.testing.assert_allclose(energy_t, energy_f, rtol=1e-10)
    if win == "rectangular":      # sum over time of |r|^2 = band-average of |S H|^2
        np.testing.assert_allclose(energy_t, np.mean(np.abs(spectrum) ** 2, axis=-1), rtol=1e-10)


def test_chunking_gives_identical_results():
    scene = load_scene("two_rooms")
    g = PathSolver(2, 1).trace(scene, [2.0, 2.0, 1.5], [[4.0, 1.0, 1.5], [8.0, 2.5, 1.5]])
    f = frequency_grid(1e9, 6e9, 150)
    ref = wb.channel(scene, g, f, surface_model="multilayer", chunk_frequencies=150)
    for chunk in (1, 7, 149, 5000):
        other = wb.channel(scene, g, f, surface_model="multilayer", chunk_frequencies=chunk)
        np.testing.assert_array_equal(other.H, ref.H)
    small = wb.channel(scene, g, f, surface_model="multilayer", max_chunk_elements=3)   # one frequency a chunk
    np.testing.assert_array_equal(small.H, ref.H)


def test_receivers_without_paths_and_path_list(tmp_path):
    scene = wall_scene(tmp_path)
    rx = np.array([[2.0, 3.0, 0.0], [7.0, 0.0, 0.0], [1.0, -2.0, 1.0]])   # rx 1 behind the wall
    g = PathSolver(1, 0).trace(scene, TX, rx)
    f = frequency_grid(1e9, 2e9, 64)
    ch = wb.channel(scene, g, f)
    assert ch.H.shape == (3, 64)
    np.testing.assert_array_equal(ch.H[1], 0)
    for r in (0, 2):
        sel = ch.rx == r
        direct = np.sum(ch.a[sel, None] * np.exp(-2j * np.pi * ch.delay_s[sel, None] * 1.5e9), 0)
        flat = wb.channel(scene, g, [1.5e9], frequency_flat=True, center_frequency_hz=1.5e9)
        assert flat.H[r, 0] == pytest.approx(direct, rel=1e-12)
    a, tau, mask = ch.per_receiver()
    assert mask.sum(axis=1).tolist() == [2, 0, 2]
    l, h = wb.taps(ch, 200e6, 0, 10)
    l2, h2 = time_channel_taps(a, tau, 200e6, ch.center_frequency_hz, 0, 10, mask=mask)
    np.testing.assert_array_equal(h, h2)
    assert h.shape == (3, 11) and np.all(h[1] == 0)


def test_no_paths_gives_a_zero_response(tmp_path):
    scene = wall_scene(tmp_path)
    g = PathSolver(1, 0).trace(scene, TX, [[7.0, 0.0, 0.0]])
    ch = wb.channel(scene, g, frequency_grid(1e9, 2e9, 16))
    assert ch.H.shape == (1, 16) and not np.any(ch.H)


def test_bad_input_gives_clear_errors(tmp_path):
    scene = wall_scene(tmp_path)
    g = traced(scene)
    with pytest.raises(RaypathError, match="frequenc"):
        wb.channel(scene, g, [1e9, -2e9])
    with pytest.raises(RaypathError, match="frequenc"):
        wb.channel(scene, g, [np.nan])
    with pytest.raises(RaypathError, match="at most"):
        wb.channel(scene, g, np.ones(wb.MAX_FREQUENCIES + 1))
    with pytest.raises(RaypathError, match="chunk_frequencies"):
        wb.channel(scene, g, [1e9, 2e9], chunk_frequencies=0)
    with pytest.raises(RaypathError, match="frequenc"):
        wb.channel(scene, g, [1e9, 2e9], center_frequency_hz=-1.0)
    ch = wb.channel(scene, g, [1e9, 1.5e9, 3e9])
    with pytest.raises(RaypathError, match="uniformly"):
        wb.impulse_response(ch)
    ch = wb.channel(scene, g, frequency_grid(1e9, 2e9, 8))
    with pytest.raises(RaypathError, match="pulse"):
        wb.impulse_response(ch, "square")
    with pytest.raises(RaypathError, match="pulse spectrum"):
        wb.impulse_response(ch, np.ones(3))
    with pytest.raises(RaypathError, match="sampling"):
        wb.taps(ch, -1.0)


def test_wideband_equals_the_narrowband_stage_at_each_frequency_with_diffraction():
    """Every path type the solver traces (here LOS, reflections and UTD diffraction on
    Sionna's wedge scene), with antennas: H at each frequency is the sum of the
    one-frequency PathSet's a exp(-j 2 pi f tau)."""
    from raypath.physics.antennas import Antenna
    from raypath.simulator.scene.devices import Receivers, Transmitter
    from raypath.simulator.paths.solver import evaluate

    scene = load_scene("sionna:simple_wedge")
    solver = PathSolver(1, 0, max_num_diffractions=1)
    rx = np.array([[-10.0, -20.0, 2.0], [5.0, -15.0, 1.0]])
    g = solver.trace(scene, [10.0, 10.0, 1.0], rx)
    assert np.any(g.types == 3)                            # diffracted paths present
    tx = Transmitter((10.0, 10.0, 1.0), (0.2, 0.0, 0.0), Antenna("hw_dipole", "V"))
    rxs = Receivers(rx, (0.0, 0.1, 0.0), Antenna("dipole", "V"))
    f = np.array([1e9, 2.4e9, 3.5e9])
    ch = wb.channel(scene, g, f, transmitter=tx, receivers=rxs, diffraction_model="luebbers")
    for k, fk in enumerate(f):
        ps = evaluate(scene, g, fk, tx, rxs)
        for r in range(2):
            sel = ps.rx == r
            expected = np.sum(ps.a[sel] * np.exp(-2j * np.pi * fk * ps.delay_s[sel]))
            assert ch.H[r, k] == pytest.approx(expected, rel=1e-12)
