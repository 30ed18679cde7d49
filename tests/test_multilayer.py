"""Multilayer walls against an independent characteristic-matrix reference, closed forms,
energy conservation, stiff inputs, and Sionna RT's single-slab model.

The reference (Born & Wolf's characteristic matrix of tangential E and H, in mpmath
with 40 digits so that exp(+|Im kz| d) cannot overflow) shares no code with
physics/multilayer.py: it propagates tangential fields forward through the layers,
where the module runs a reflection recursion backward, and its layer matrices are
even in kz, so they do not depend on the branch of the square root at all.
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, LayerStack, get_material
from raypath.physics.multilayer import (fresnel_coefficients, multilayer_coefficients,
                                        normal_wavenumber_ratio, sionna_slab_coefficients,
                                        stack_coefficients, surface_coefficients)

GHZ = 1e9
deg = np.deg2rad


# --------------------------------------------------------------------------------------
# Independent reference: characteristic (transfer) matrix of tangential fields.
# --------------------------------------------------------------------------------------

def _halfspace_kz(eta, kx2):
    """Decaying/outgoing normal wavenumber (Im <= 0, Re >= 0) in a half-space."""
    w = mp.sqrt(mp.mpc(eta) - kx2)
    if mp.im(w) > 0 or (mp.im(w) == 0 and mp.re(w) < 0):
        w = -w
    return w


def reference(etas, ds, f, theta, eta_in=1.0, eta_out=1.0, dps=40):
    """(R_TE, R_TM, T_TE, T_TM) as mpmath complex numbers, T referred to free space.

    Tangential fields: E_t = A + B, H_t = Y (A - B) with Y = kz (TE) or eta / kz (TM)
    (common constants dropped). [E, H](front) = M [E, H](back), M the product of
    [[cos d, j sin d / Y], [j Y sin d, cos d]] with d = kz h. TM amplitudes along
    p = k x s relate to tangential E by E_x = -cos(theta_j) a (forward) and
    +cos(theta_j) a (backward), so r_p = -r_x and t_p = t_x cos(theta_0) / cos(theta_N).
    """
    with mp.workdps(dps):
        k0 = 2 * mp.pi * mp.mpf(f) / mp.mpf(SPEED_OF_LIGHT)
        th = mp.mpf(theta)
        n_in = mp.sqrt(mp.mpf(eta_in))
        kx2 = mp.mpf(eta_in) * mp.sin(th) ** 2
        kz0 = k0 * n_in * mp.cos(th)
        kzs = k0 * _halfspace_kz(eta_out, kx2)
        out = []
        for pol in ("TE", "TM"):
            def adm(eta, kz):
                return kz if pol == "TE" else mp.mpc(eta) / kz
            m11, m12, m21, m22 = mp.mpc(1), mp.mpc(0), mp.mpc(0), mp.mpc(1)
            for eta, d in zip(etas, ds):
                kz = k0 * mp.sqrt(mp.mpc(eta) - kx2)       # any branch: M is even in kz
                y = adm(eta, kz)
                c, s = mp.cos(kz * d), mp.sin(kz * d)
                a11, a12, a21, a22 = c, 1j * s / y, 1j * y * s, c
                m11, m12, m21, m22 = (m11 * a11 + m12 * a21, m11 * a12 + m12 * a22,
                                      m21 * a11 + m22 * a21, m21 * a12 + m22 * a22)
            y0, ys = adm(eta_in, kz0), adm(eta_out, kzs)
            den = y0 * m11 + y0 * ys * m12 + m21 + ys * m22
            r = (y0 * m11 + y0 * ys * m12 - m21 - ys * m22) / den
            t = 2 * y0 / den
            if pol == "TM":
                cos0 = kz0 / (k0 * n_in)
                cos_s = kzs / (k0 * mp.sqrt(mp.mpc(eta_out)))
                r, t = -r, t * cos0 / cos_s
            out.append((r, t * mp.exp(1j * kz0 * sum(ds))))
        (r_te, t_te), (r_tm, t_tm) = out
        return r_te, r_tm, t_te, t_tm


def reference_numpy(etas, ds, f, theta, eta_in=1.0, eta_out=1.0):
    """The same characteristic matrix in numpy, vectorised over theta (no-overflow cases)."""
    theta = np.asarray(theta, float)
    k0 = 2 * np.pi * f / SPEED_OF_LIGHT
    kx2 = eta_in * np.sin(theta) ** 2
    kz0 = k0 * np.sqrt(eta_in) * np.cos(theta)
    w = np.sqrt(eta_out - kx2 + 0j)
    w = np.where(w.imag > 0, -w, w)
    kzs = k0 * w
    out = {}
    for pol in ("TE", "TM"):
        adm = (lambda eta, kz: kz) if pol == "TE" else (lambda eta, kz: eta / kz)
        m = np.broadcast_to(np.eye(2, dtype=complex), theta.shape + (2, 2)).copy()
        for eta, d in zip(etas, ds):
            kz = k0 * np.sqrt(eta - kx2 + 0j)
            y = adm(eta, kz)
            c, s = np.cos(kz * d), np.sin(kz * d)
            a = np.stack([np.stack([c, 1j * s / y], -1), np.stack([1j * y * s, c], -1)], -2)
            m = m @ a
        y0, ys = adm(eta_in, kz0), adm(eta_out, kzs)
        m11, m12, m21, m22 = m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1]
        den = y0 * m11 + y0 * ys * m12 + m21 + ys * m22
        r = (y0 * m11 + y0 * ys * m12 - m21 - ys * m22) / den
        t = 2 * y0 / den
        if pol == "TM":
            r, t = -r, t * (kz0 / np.sqrt(eta_in)) / (kzs / np.sqrt(eta_out + 0j))
        out[pol] = (r, t * np.exp(1j * kz0 * sum(ds)))
    return out["TE"][0], out["TM"][0], out["TE"][1], out["TM"][1]


def assert_close_to_reference(ours, ref, rtol=1e-9, atol=1e-13):
    for name, a, b in zip(("R_TE", "R_TM", "T_TE", "T_TM"), ours, ref):
        b = complex(b)
        assert np.isfinite(a), name
        assert abs(complex(a) - b) <= rtol * abs(b) + atol, (name, complex(a), b)


CONCRETE = get_material("itu_concrete")
BRICK = get_material("itu_brick")
PLASTER = get_material("itu_plasterboard")
METAL = get_material("itu_metal")
VACUUM = get_material("vacuum")


# --------------------------------------------------------------------------------------
# Against the reference
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("f_ghz", [1.0, 3.5, 10.0, 28.0, 60.0])
def test_concrete_slab_20cm_against_characteristic_matrix(f_ghz):
    f = f_ghz * GHZ
    angles = deg(np.array([0.0, 45.0, 85.0, 89.9]))
    c = stack_coefficients(CONCRETE.with_thickness(0.2), f, angles)
    eta = complex(CONCRETE.eta(f))
    for k, th in enumerate(angles):
        ref = reference([eta], [0.2], f, th)
        assert_close_to_reference([x[k] for x in c], ref)


def test_plaster_brick_plaster_wall_against_characteristic_matrix():
    stack = LayerStack("wall", ((PLASTER, 0.013), (BRICK, 0.1), (PLASTER, 0.013)))
    freqs = np.array([1.0, 2.4, 5.8, 28.0]) * GHZ
    angles = deg(np.array([0.0, 30.0, 60.0, 80.0, 89.9]))
    c = stack_coefficients(stack, freqs[:, None], angles[None, :])
    assert c.r_te.shape == (4, 5)
    for i, f in enumerate(freqs):
        etas = [complex(m.eta(f)) for m, _ in stack.layers]
        for k, th in enumerate(angles):
            ref = reference(etas, [0.013, 0.1, 0.013], f, th)
            assert_close_to_reference([x[i, k] for x in c], ref)


def test_asymmetric_half_spaces_against_reference():
    """Glass incident half-space, two layers, lossy ground as exit half-space."""
    eta_in, eta_out = 2.25, 15.0 - 3.0j
    etas, ds = [4.0 - 0.1j, 1.0], [0.03, 0.02]
    f = 5 * GHZ
    angles = deg(np.array([0.0, 20.0, 41.0, 50.0, 70.0, 89.0]))
    c = multilayer_coefficients(np.array(etas), ds, f, angles, eta_incident=eta_in,
                                eta_exit=eta_out)
    for k, th in enumerate(angles):
        ref = reference(etas, ds, f, th, eta_in=eta_in, eta_out=eta_out)
        assert_close_to_reference([x[k] for x in c], ref)


def test_total_internal_reflection_in_an_air_gap():
    """Frustrated TIR: glass | air gap | glass beyond the critical angle (41.8 deg)."""
    eta_g = 2.25
    f = 10 * GHZ
    lam = SPEED_OF_LIGHT / f
    angles = deg(np.array([30.0, 45.0, 60.0, 80.0]))
    for gap in (0.05 * lam, 0.3 * lam, 3.0 * lam):
        c = multilayer_coefficients(np.array([1.0]), [gap], f, angles, eta_incident=eta_g,
                                    eta_exit=eta_g)
        for k, th in enumerate(angles):
            assert_close_to_reference([x[k] for x in c],
                                      reference([1.0], [gap], f, th, eta_g, eta_g))
        # Same lossless medium on both sides: |R|^2 + |T|^2 = 1, tunnelling or not.
        for r, t in ((c.r_te, c.t_te), (c.r_tm, c.t_tm)):
            np.testing.assert_allclose(abs(r) ** 2 + abs(t) ** 2, 1.0, atol=1e-13)
    # A thick gap reflects totally; the transmitted (tunnelled) amplitude is tiny.
    c = multilayer_coefficients(np.array([1.0]), [20 * lam], f, deg(60.0), eta_incident=eta_g,
                                eta_exit=eta_g)
    kappa_d = 2 * np.pi * 20 * np.sqrt(eta_g * np.sin(deg(60.0)) ** 2 - 1.0)   # ~104
    assert 0 < abs(c.t_te) < 4 * np.exp(-kappa_d) and abs(abs(c.r_te) - 1.0) < 1e-15


def test_total_internal_reflection_closed_form():
    """Glass -> air half-space beyond the critical angle: |r| = 1 with the textbook phase."""
    n = 1.5
    th = deg(np.array([45.0, 60.0, 75.0, 89.0]))
    c = fresnel_coefficients(1.0, th, eta_incident=n * n)
    b = np.sqrt(n * n * np.sin(th) ** 2 - 1.0)
    # exp(+j omega t): kz2 = -j k0 b, r_s = (n cos + j b) / (n cos - j b)
    np.testing.assert_allclose(c.r_te, np.exp(2j * np.arctan(b / (n * np.cos(th)))), atol=1e-14)
    np.testing.assert_allclose(c.r_tm, np.exp(2j * np.arctan(n * b / np.cos(th))), atol=1e-14)
    # The evanescent branch decays into the air: Im(kz) < 0, Re(kz) = 0.
    u = normal_wavenumber_ratio(1.0, np.cos(th) ** 2, n * n)
    assert np.all(u.imag < 0) and np.all(u.real == 0)


# --------------------------------------------------------------------------------------
# Closed forms and identities
# --------------------------------------------------------------------------------------

def test_half_space_is_fresnel_itu_eq37():
    eta = complex(CONCRETE.eta(10 * GHZ))
    th = deg(np.linspace(0.0, 89.9, 30))
    c = fresnel_coefficients(eta, th)
    cos, a = np.cos(th), np.sqrt(eta - np.sin(th) ** 2)
    np.testing.assert_allclose(c.r_te, (cos - a) / (cos + a), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.r_tm, (eta * cos - a) / (eta * cos + a), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.t_te, 2 * cos / (cos + a), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.t_tm, 2 * np.sqrt(eta) * cos / (eta * cos + a), rtol=1e-12,
                               atol=1e-15)
    # A layer made of the exit medium is invisible: the stack is the bare interface.
    s = multilayer_coefficients(np.array([eta]), [0.2], 10 * GHZ, th, eta_exit=eta,
                                t_reference="interfaces")
    np.testing.assert_allclose(s.r_te, c.r_te, atol=1e-15)
    np.testing.assert_allclose(s.r_tm, c.r_tm, atol=1e-15)


def test_zero_thickness_layer_is_identity():
    base = LayerStack("a", ((PLASTER, 0.013), (BRICK, 0.1)))
    padded = LayerStack("b", ((CONCRETE, 0.0), (PLASTER, 0.013), (METAL, 0.0), (BRICK, 0.1),
                              (CONCRETE, 0.0)))
    f, th = np.array([2e9, 2.8e10])[:, None], deg(np.array([0.0, 40.0, 90.0]))[None, :]
    for x, y in zip(stack_coefficients(base, f, th), stack_coefficients(padded, f, th)):
        assert np.array_equal(x, y)
    # and continuity: a 1e-12 m concrete film changes nothing visible
    film = LayerStack("c", ((CONCRETE, 1e-12), (PLASTER, 0.013), (BRICK, 0.1)))
    for x, y in zip(stack_coefficients(base, f, th), stack_coefficients(film, f, th)):
        np.testing.assert_allclose(x, y, atol=1e-9)
    # a wall of nothing but zero-thickness layers is no wall
    none = stack_coefficients(LayerStack("d", ((CONCRETE, 0.0),)), f, th)
    assert np.all(none.r_te == 0) and np.all(none.t_te == 1) and np.all(none.t_tm == 1)


@pytest.mark.parametrize("thickness", [1e-3, 0.1, 3.7, 250.0])
def test_vacuum_wall_transmits_exactly_one(thickness):
    f = np.geomspace(1e6, 3e11, 7)[:, None]
    th = deg(np.array([0.0, 10.0, 45.0, 89.0, 89.999, 90.0]))[None, :]
    for wall in (VACUUM.with_thickness(thickness),
                 ConstantMaterial("air", thickness, relative_permittivity=1.0),
                 LayerStack("v", ((VACUUM, thickness), (VACUUM, thickness / 3)))):
        c = stack_coefficients(wall, f, th)
        assert np.all(c.t_te == 1.0) and np.all(c.t_tm == 1.0)
        assert np.all(c.r_te == 0.0) and np.all(c.r_tm == 0.0)


def test_brewster_angle_of_lossless_dielectric():
    theta_b = math.atan(2.0)                 # eps_r = 4
    c = fresnel_coefficients(4.0, theta_b)
    assert abs(c.r_tm) < 1e-15 and abs(c.r_te) > 0.3
    # A slab: both faces are at their Brewster angle, so R_TM = 0 at any thickness and
    # frequency and, lossless, |T_TM| = 1.
    slab = ConstantMaterial("eps4", 0.05, relative_permittivity=4.0)
    f = np.array([1.0, 3.0, 10.0, 60.0]) * GHZ
    s = stack_coefficients(slab, f, theta_b)
    assert np.all(abs(s.r_tm) < 1e-14)
    np.testing.assert_allclose(abs(s.t_tm), 1.0, atol=1e-14)
    off = stack_coefficients(slab, 3 * GHZ, theta_b + deg(np.array([-3.0, 3.0])))
    assert np.all(abs(off.r_tm) > 1e-3)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(1.0, 12.0), st.floats(0.0, 0.3)), min_size=1, max_size=6),
       st.floats(1e8, 1e11), st.floats(0.0, 89.99), st.floats(1.0, 4.0), st.floats(1.0, 9.0))
def test_energy_conservation_lossless_stacks(layers, f, angle_deg, eta_in, eta_out):
    etas = np.array([e for e, _ in layers], dtype=complex)
    ds = [d for _, d in layers]
    th = deg(angle_deg)
    c = multilayer_coefficients(etas, ds, f, th, eta_incident=eta_in, eta_exit=eta_out)
    kz_in = np.sqrt(eta_in) * np.cos(th)
    kz_out = np.sqrt(max(eta_out - eta_in * np.sin(th) ** 2, 0.0))   # 0: evanescent exit
    flux = kz_out / kz_in
    for r, t in ((c.r_te, c.t_te), (c.r_tm, c.t_tm)):
        assert abs(abs(r) ** 2 + flux * abs(t) ** 2 - 1.0) < 1e-9


def test_conventions_metal_and_normal_incidence():
    """Sionna RT's (s, p) bases: a metal gives r_TE ~ -1, r_TM ~ +1; at normal incidence
    r_TM = -r_TE and t_TM = t_TE for any stack."""
    c = surface_coefficients(METAL.with_thickness(0.01), 3.5 * GHZ, 0.0)
    assert abs(c[0] + 1) < 1e-3 and abs(c[1] - 1) < 1e-3
    stack = LayerStack("wall", ((PLASTER, 0.013), (BRICK, 0.1), (VACUUM, 0.04), (PLASTER, 0.013)))
    n = stack_coefficients(stack, np.array([1, 5, 20]) * GHZ, 0.0)
    np.testing.assert_allclose(n.r_tm, -n.r_te, atol=1e-15)
    np.testing.assert_allclose(n.t_tm, n.t_te, atol=1e-15)


# --------------------------------------------------------------------------------------
# Stiff and extreme inputs
# --------------------------------------------------------------------------------------

def test_one_metre_10_S_per_m_at_60_GHz():
    lossy = ConstantMaterial("lossy", 1.0, relative_permittivity=5.0, conductivity_s_per_m=10.0)
    f, th = 60 * GHZ, deg(np.array([0.0, 30.0, 60.0, 89.0, 89.9, 90.0]))
    c = stack_coefficients(lossy, f, th)
    half = fresnel_coefficients(lossy.eta(f), th)
    for x in c:
        assert np.all(np.isfinite(x))
    np.testing.assert_allclose(c.r_te, half.r_te, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c.r_tm, half.r_tm, rtol=0, atol=1e-9)
    assert np.all(abs(c.t_te) < 1e-300) and np.all(abs(c.t_tm) < 1e-300)
    # The true transmission, from the 40-digit reference, is far below -6000 dB.
    ref = reference([complex(lossy.eta(f))], [1.0], f, th[0])
    assert 20 * float(mp.log10(abs(ref[2]))) < -6000
    assert_close_to_reference([x[0] for x in c], ref, atol=1e-300)


def test_thousand_thin_layers():
    rng = np.random.default_rng(5)
    n = 1000
    etas = np.where(np.arange(n) % 2 == 0, 2.0, 4.5) - 1j * rng.uniform(0.0, 0.02, n)
    ds = rng.uniform(0.5e-3, 1.5e-3, n)
    f = 10 * GHZ
    th = deg(np.array([0.0, 30.0, 70.0, 89.9]))
    c = multilayer_coefficients(etas, ds, f, th)
    ref = reference_numpy(etas, ds, f, th)
    for a, b in zip(c, ref):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-12)
    # lossless version conserves energy
    c = multilayer_coefficients(etas.real.astype(complex), ds, f, th)
    for r, t in ((c.r_te, c.t_te), (c.r_tm, c.t_tm)):
        np.testing.assert_allclose(abs(r) ** 2 + abs(t) ** 2, 1.0, atol=1e-11)


def test_grazing_incidence():
    wall = LayerStack("wall", ((PLASTER, 0.013), (BRICK, 0.1), (PLASTER, 0.013)))
    f = np.array([1.0, 10.0, 28.0]) * GHZ
    for m in (CONCRETE.with_thickness(0.2), wall):
        exact = stack_coefficients(m, f, deg(90.0))
        assert np.all(exact.r_te == -1.0) and np.all(exact.r_tm == -1.0)
        assert np.all(exact.t_te == 0.0) and np.all(exact.t_tm == 0.0)
    s = sionna_slab_coefficients(CONCRETE.eta(f), 0.2, f, np.pi / 2)
    assert np.all(s.r_te == -1.0) and np.all(s.r_tm == -1.0)
    assert np.all(s.t_te == 0.0) and np.all(s.t_tm == 0.0)
    # 89.999 deg: close to, but not at, the grazing limit; matches the reference.
    th = deg(89.999)
    c = stack_coefficients(wall, f, th)
    for i, fi in enumerate(f):
        etas = [complex(m.eta(fi)) for m, _ in wall.layers]
        assert_close_to_reference([x[i] for x in c], reference(etas, [0.013, 0.1, 0.013], fi, th),
                                  rtol=1e-8)
    assert np.all(abs(c.r_te + 1) > 1e-6) and np.all(abs(c.r_te + 1) < 1e-3)


def test_frequencies_from_1_MHz_to_300_GHz():
    slab = CONCRETE.with_thickness(0.2)
    f = np.geomspace(1e6, 3e11, 61)
    th = deg(np.array([0.0, 45.0, 89.9]))
    c = stack_coefficients(slab, f[:, None], th[None, :])
    for x in c:
        assert np.all(np.isfinite(x))
    for r, t in ((c.r_te, c.t_te), (c.r_tm, c.t_tm)):    # passive, vacuum on both sides
        assert np.all(abs(r) ** 2 + abs(t) ** 2 <= 1.0 + 1e-12)
    for i in (0, 30, 60):
        ref = reference([complex(CONCRETE.eta(f[i]))], [0.2], f[i], th[1])
        assert_close_to_reference([x[i, 1] for x in c], ref)


def test_one_mm_metal_at_28_GHz_and_89_9_deg():
    f, th = 28 * GHZ, deg(89.9)
    c = stack_coefficients(METAL.with_thickness(1e-3), f, th)
    ref = reference([complex(METAL.eta(f))], [1e-3], f, th)
    assert_close_to_reference(c, ref, rtol=1e-9, atol=1e-300)
    # Not the perfect conductor (r_TE = -1, r_TM = +1): a finite conductivity at grazing
    # incidence passes its pseudo-Brewster angle and r_TM is far from +1.
    assert 1e-7 < abs(c.r_te + 1) < 1e-4
    assert abs(c.r_tm - 1) > 0.3 and 0.6 < abs(c.r_tm) < 0.85
    assert abs(c.t_te) < 1e-300          # about -9000 dB through 1 mm of metal


def test_bad_input():
    with pytest.raises(ValueError, match="angle"):
        stack_coefficients(CONCRETE, 1e9, deg(91.0))
    with pytest.raises(ValueError, match="angle"):
        stack_coefficients(CONCRETE, 1e9, -0.1)
    with pytest.raises(ValueError, match="frequency"):
        stack_coefficients(CONCRETE, 0.0, 0.3)
    with pytest.raises(ValueError, match="frequency"):
        multilayer_coefficients(np.array([4.0]), [0.1], np.nan, 0.3)
    with pytest.raises(ValueError, match="thickness"):
        multilayer_coefficients(np.array([4.0]), [-0.1], 1e9, 0.3)
    with pytest.raises(ValueError, match="active"):
        multilayer_coefficients(np.array([4.0 + 0.1j]), [0.1], 1e9, 0.3)
    with pytest.raises(ValueError, match="incident"):
        multilayer_coefficients(np.array([4.0]), [0.1], 1e9, 0.3, eta_incident=2 - 0.1j)
    with pytest.raises(ValueError, match="n_layers"):
        multilayer_coefficients(np.array([4.0, 2.0]), [0.1], 1e9, 0.3)


# --------------------------------------------------------------------------------------
# Sionna RT's single-slab model
# --------------------------------------------------------------------------------------

def test_sionna_slab_is_the_exact_single_slab_with_interface_reference():
    f = np.array([1.0, 3.5, 10.0, 28.0, 60.0])[:, None] * GHZ
    th = deg(np.array([0.0, 30.0, 60.0, 85.0, 89.9]))[None, :]
    for m, d in ((CONCRETE, 0.2), (BRICK, 0.1), (PLASTER, 0.0125), (METAL, 1e-4)):
        eta = m.eta(f)
        s = sionna_slab_coefficients(eta, d, f, th)
        x = multilayer_coefficients(eta[..., None], [d], f, th, t_reference="interfaces")
        for a, b in zip(s, x):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-14)
        # default reference: T differs by exp(+j k0 d cos(theta)) only
        free = multilayer_coefficients(eta[..., None], [d], f, th)
        k0 = 2 * np.pi * f / SPEED_OF_LIGHT
        np.testing.assert_allclose(free.t_te, s.t_te * np.exp(1j * k0 * d * np.cos(th)),
                                   rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(free.r_tm, s.r_tm, rtol=1e-10, atol=1e-14)


def test_sionna_slab_degenerate_cases():
    z = sionna_slab_coefficients(CONCRETE.eta(1e9), 0.0, 1e9, deg(np.array([0.0, 90.0])))
    assert np.all(z.r_te == 0) and np.all(z.t_te == 1) and np.all(z.t_tm == 1)
    v = sionna_slab_coefficients(1.0 + 0j, 0.3, 1e9, deg(90.0))
    assert v.r_te == 0 and v.t_te == 1


def test_surface_coefficients_modes():
    f, th = np.array([2e9, 3e10])[:, None], deg(np.array([10.0, 70.0]))[None, :]
    slab = BRICK.with_thickness(0.24)
    ml = surface_coefficients(slab, f, th)
    for a, b in zip(ml, stack_coefficients(LayerStack("b", ((BRICK, 0.24),)), f, th)):
        assert np.array_equal(a, b)
    sn = surface_coefficients(slab, f, th, mode="sionna_slab")
    for a, b in zip(sn, sionna_slab_coefficients(BRICK.eta(f), 0.24, f, th)):
        assert np.array_equal(a, b)
    one = surface_coefficients(LayerStack("b", ((BRICK, 0.24),)), f, th, mode="sionna_slab")
    for a, b in zip(one, sn):
        assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="sionna_slab"):
        surface_coefficients(LayerStack("w", ((PLASTER, 0.01), (BRICK, 0.1))), f, th,
                             mode="sionna_slab")
    with pytest.raises(ValueError, match="mode"):
        surface_coefficients(slab, f, th, mode="exact")  # type: ignore[arg-type]


@pytest.mark.sionna
def test_sionna_slab_matches_sionna_rt(sionna):
    """Our float64 eqs. 43-44 against Sionna RT's own (float32) implementation.

    Inputs are rounded to float32 first, so the two differ by Sionna's float32 rounding
    only. Its dominant term is the algebraic complex square root
    ``Im sqrt(z) = sqrt((|z| - Re z) / 2)``, which cancels for low-loss materials: an
    absolute error of about eps |z| on ``|z| - Re z`` gives ``eps |z| / (4 |Im a|)`` on
    ``Im a`` (at most ``sqrt(eps |z|)``), times ``k0 d`` on ``q``. The tolerance is twice
    that error model (the largest ratio measured was 0.47 of it).
    """
    import drjit as dr
    import mitsuba as mi
    from sionna.rt.utils import itu_coefficients_single_layer_slab

    eps = 2.0 ** -23
    cases = [(CONCRETE, 0.2), (BRICK, 0.1), (PLASTER, 0.013), (get_material("glass"), 0.006),
             (get_material("wood"), 0.05), (METAL, 1e-5)]
    freqs = np.array([1.0, 3.5, 10.0, 28.0, 60.0]) * GHZ
    cos32 = np.float32([1.0, 0.9, 0.5, 0.1, 0.01745])
    theta = np.arccos(cos32.astype(np.float64))
    n = cos32.size
    for m, d in cases:
        for f in freqs:
            eta32 = np.complex64(complex(m.eta(f)))
            d32, lam32 = np.float32(d), np.float32(SPEED_OF_LIGHT / f)
            sio = itu_coefficients_single_layer_slab(
                mi.Float(cos32), mi.Complex2f(mi.Float(np.full(n, eta32.real)),
                                              mi.Float(np.full(n, eta32.imag))),
                mi.Float(np.full(n, d32)), mi.Float(np.full(n, lam32)))
            dr.eval(sio)
            ours = sionna_slab_coefficients(complex(eta32), float(d32),
                                            SPEED_OF_LIGHT / float(lam32), theta)
            z = complex(eta32) - (1.0 - cos32.astype(np.float64) ** 2)
            a = np.sqrt(z)
            d_im = np.minimum(eps * abs(z) / (4 * np.maximum(abs(a.imag), 1e-300)),
                              np.sqrt(eps * abs(z)))
            d_q = 2 * np.pi * float(d32) / float(lam32) * (d_im + eps * abs(a)) + 4 * eps
            tol = 2 * (2 * d_q + 1e-6)
            for name, x, y in zip(("R_TE", "R_TM", "T_TE", "T_TM"), ours, sio):
                y = np.array(y.real, dtype=np.float64) + 1j * np.array(y.imag, dtype=np.float64)
                assert np.all(np.abs(x - y) <= tol), (m.name, f, name, np.abs(x - y), tol)
