"""Wideband signal processing against closed forms: CFR, IFFT peaks, Parseval, pulses, taps."""

import numpy as np
import pytest

from raypath.physics.signals import (channel_frequency_response, frequency_grid,
                                     gaussian_monocycle_spectrum, gaussian_pulse_spectrum,
                                     impulse_response, raised_cosine_spectrum, sampled_spectrum,
                                     time_channel_taps)


def test_cfr_of_one_path_is_a_phase_ramp():
    f = frequency_grid(1e9, 6e9, 4096)
    h = channel_frequency_response([0.3 - 0.1j], [12.5e-9], f)
    np.testing.assert_allclose(h, (0.3 - 0.1j) * np.exp(-2j * np.pi * f * 12.5e-9), rtol=1e-12)


def test_cfr_masks_and_per_frequency_coefficients():
    f = frequency_grid(1e9, 2e9, 64)
    a = np.array([[1.0, 2.0], [0.5, 7.0]])
    tau = np.array([[1e-9, 3e-9], [2e-9, 4e-9]])
    mask = np.array([[True, True], [True, False]])
    h = channel_frequency_response(a, tau, f, mask=mask)
    np.testing.assert_allclose(h[1], 0.5 * np.exp(-2j * np.pi * f * 2e-9))
    a_f = np.broadcast_to(a[..., None], a.shape + (64,)) * np.linspace(1, 2, 64)
    h_f = channel_frequency_response(a_f, tau, f, mask=mask)
    np.testing.assert_allclose(h_f, h * np.linspace(1, 2, 64), rtol=1e-12)
    with pytest.raises(ValueError):
        channel_frequency_response(a, tau[:, :1], f)


def test_ifft_of_two_paths_peaks_at_delays_with_amplitudes():
    f = frequency_grid(1e9, 6e9, 2001)   # df = 2.5 MHz: unambiguous over 400 ns
    df = f[1] - f[0]
    tau = np.array([40.0, 130.0]) / (len(f) * df) * (len(f) * df) * 1e-9  # on the sample grid
    tau = np.round(tau * len(f) * df) / (len(f) * df)
    a = np.array([1e-3, -4e-4 + 2e-4j])
    t, r = impulse_response(channel_frequency_response(a, tau, f), f, window_name="rectangular")
    for ai, ti in zip(a, tau):
        k = np.argmin(np.abs(t - ti))
        assert t[k] == pytest.approx(ti, abs=1e-15)
        assert abs(r[k]) == pytest.approx(abs(ai), rel=1e-9)
        assert r[k] == pytest.approx(ai * np.exp(-2j * np.pi * f[0] * ti), rel=1e-9)
    # the two largest local maxima are the two paths
    peaks = np.argsort(np.abs(r))[-2:]
    assert sorted(t[peaks]) == pytest.approx(sorted(tau), abs=1e-15)


def test_windowed_and_oversampled_peak_keeps_amplitude():
    f = frequency_grid(3e9, 3.5e9, 512)
    tau = 33.3e-9
    t, r = impulse_response(channel_frequency_response([2.0], [tau], f), f, window_name="hann",
                            oversampling=8)
    k = np.argmax(np.abs(r))
    assert t[k] == pytest.approx(tau, abs=0.5 / (8 * 512 * (f[1] - f[0])) + 1e-15)
    # off-grid delay: the oversampled Hann peak is within its scalloping loss (< 0.3 %)
    assert abs(r[k]) == pytest.approx(2.0, rel=3e-3)


@pytest.mark.parametrize("win", ["rectangular", "hann", "blackman"])
def test_parseval(win):
    rng = np.random.default_rng(1)
    f = frequency_grid(1e9, 2e9, 300)
    R = rng.normal(size=(2, 300)) + 1j * rng.normal(size=(2, 300))
    t, r = impulse_response(R, f, window_name=win, oversampling=3)
    from raypath.physics.signals import window
    w = window(win, 300)
    n = 900
    # r = ifft(w R, n) * n / sum(w): sum |r|^2 = (n / sum(w)^2) sum |w R|^2
    np.testing.assert_allclose(np.sum(np.abs(r) ** 2, axis=-1),
                               n / w.sum() ** 2 * np.sum(np.abs(w * R) ** 2, axis=-1), rtol=1e-10)


def test_non_uniform_grid_rejected():
    with pytest.raises(ValueError):
        impulse_response(np.ones(3), [1e9, 2e9, 4e9])


def test_gaussian_pulse_spectrum_matches_fft_of_time_pulse():
    fc, bw = 3.5e9, 1.5e9
    s = bw / (2 * np.sqrt(np.log(2)))
    sigma_t = 1 / (2 * np.pi * s)
    dt = 1e-12
    t = np.arange(-4096, 4096) * dt
    pulse = np.exp(-0.5 * (t / sigma_t) ** 2) * np.exp(2j * np.pi * fc * t)
    spec = np.fft.fftshift(np.fft.fft(np.fft.ifftshift(pulse))) * dt
    freq = np.fft.fftshift(np.fft.fftfreq(t.size, dt))
    ref = np.abs(spec) / (sigma_t * np.sqrt(2 * np.pi))  # FT of the envelope, unit peak
    band = np.abs(freq - fc) < 2 * bw
    np.testing.assert_allclose(gaussian_pulse_spectrum(freq[band], fc, bw), ref[band], atol=1e-9)
    # -3 dB (power) at fc +- bw/2
    assert gaussian_pulse_spectrum(fc + bw / 2, fc, bw) ** 2 == pytest.approx(0.5)


def test_monocycle_and_raised_cosine_shapes():
    f = np.linspace(0.1e9, 10e9, 2000)
    m = np.abs(gaussian_monocycle_spectrum(f, 2e9))
    assert f[np.argmax(m)] == pytest.approx(2e9, rel=5e-3) and m.max() == pytest.approx(1, rel=1e-5)
    rc = raised_cosine_spectrum(f, 5e9, 2e9, rolloff=0.5)
    assert rc[np.argmin(np.abs(f - 5e9))] == 1.0
    assert np.all(rc[np.abs(f - 5e9) > 1.5e9] == 0.0)
    assert raised_cosine_spectrum(5e9 + 1e9, 5e9, 2e9, 0.5) == pytest.approx(0.5)
    np.testing.assert_allclose(sampled_spectrum([1.5, 2.5], [1, 2, 3], [0, 1j, 2]), [0.5j, 1 + 0.5j])


def test_taps_of_path_on_a_sample_are_a_single_tap():
    fs, fc = 100e6, 3.5e9
    tau = np.array([30e-9, 55e-9])  # 3 and 5.5 samples
    a = np.array([1.0, 0.5j])
    taps, h = time_channel_taps(a, tau, fs, fc, l_min=0, l_max=20, mask=[True, False])
    expect = np.zeros(21, complex)
    expect[3] = np.exp(-2j * np.pi * fc * 30e-9)
    np.testing.assert_allclose(h, expect, atol=1e-12)
    taps, h = time_channel_taps(a, tau, fs, fc, l_min=-2, l_max=20, normalize_delays=True,
                                mask=[True, False])
    assert h[taps == 0][0] == pytest.approx(np.exp(-2j * np.pi * fc * 30e-9))  # moved to tap 0
    assert np.sum(np.abs(h) ** 2) == pytest.approx(1.0)
    # a path between samples spreads over taps as a sinc; band-limited energy is kept
    taps, h = time_channel_taps([1.0], [55e-9], fs, fc, l_min=-200, l_max=300)
    assert np.sum(np.abs(h) ** 2) == pytest.approx(1.0, rel=2e-3)
