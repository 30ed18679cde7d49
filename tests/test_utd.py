"""UTD wedge diffraction (physics/utd.py) against high-precision and exact references.

References used here, all independent of the module under test:

- mpmath (40+ digits) for the transition function F(x) (through the Fresnel
  integrals, not the Faddeeva function) and for the textbook coefficient of
  Kouyoumjian-Pathak away from the boundaries;
- Sommerfeld's exact half-plane solution and the wedge eigenfunction series
  (references/wedge_exact.py), themselves cross-checked below (n = 2 series vs
  Sommerfeld, n = 1 series vs geometrical optics, Helmholtz residual, boundary
  conditions, outgoing radiation).
"""

from __future__ import annotations

import sys
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from raypath.physics import utd  # noqa: E402
from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, get_material  # noqa: E402

from references import wedge_exact as exact  # noqa: E402

K = 2.0 * np.pi  # wavelength 1 m
POLS = ("soft", "hard")


def _boundaries(n, phi_prime):
    b = [phi_prime + np.pi, phi_prime - np.pi, np.pi - phi_prime,
         (2.0 * n - 1.0) * np.pi - phi_prime]
    return [x for x in b if 0.0 < x < n * np.pi]


# --------------------------------------------------------------------------------------
# mpmath references
# --------------------------------------------------------------------------------------

def _f_mp(x):
    """F(x) = 2j sqrt(x) e^{jx} int_{sqrt x}^inf e^{-j t^2} dt via mpmath Fresnel integrals."""
    x = mp.mpf(float(x))
    with mp.workdps(40 + int(max(0, mp.log10(x + 1)))):
        a = mp.sqrt(x)
        u = a * mp.sqrt(2 / mp.pi)
        tail = mp.sqrt(mp.pi / 2) * ((mp.mpf(1) / 2 - mp.fresnelc(u))
                                      - 1j * (mp.mpf(1) / 2 - mp.fresnels(u)))
        return 2j * a * mp.expj(x) * tail


def _d_mp(n, phi, phi_prime, beta0, big_l, k):
    """Textbook (Ds, Dh) of Kouyoumjian-Pathak, term by term, in 30-digit arithmetic."""
    with mp.workdps(30):
        n, phi, phi_prime = mp.mpf(n), mp.mpf(phi), mp.mpf(phi_prime)
        kl = mp.mpf(k) * mp.mpf(big_l)

        def pair(beta):
            n_p = mp.nint((beta + mp.pi) / (2 * mp.pi * n))
            n_m = mp.nint((beta - mp.pi) / (2 * mp.pi * n))
            a_p = 2 * mp.cos((2 * mp.pi * n * n_p - beta) / 2) ** 2
            a_m = 2 * mp.cos((2 * mp.pi * n * n_m - beta) / 2) ** 2
            return (mp.cot((mp.pi + beta) / (2 * n)) * _f_mp(kl * a_p)
                    + mp.cot((mp.pi - beta) / (2 * n)) * _f_mp(kl * a_m))

        pre = -mp.expj(-mp.pi / 4) / (2 * n * mp.sqrt(2 * mp.pi * mp.mpf(k)) * mp.sin(beta0))
        inc, ref = pair(phi - phi_prime), pair(phi + phi_prime)
        return complex(pre * (inc - ref)), complex(pre * (inc + ref))


# --------------------------------------------------------------------------------------
# Transition function
# --------------------------------------------------------------------------------------

def test_transition_function_matches_mpmath_from_1e_minus12_to_1e12():
    xs = np.concatenate([np.logspace(-12, 12, 73), [0.5, 1.0, 2.0, np.pi, 10.0, 123.456]])
    got = utd.transition_function(xs)
    ref = np.array([complex(_f_mp(x)) for x in xs])
    rel = np.abs(got - ref) / np.abs(ref)
    assert rel.max() < 1e-13, (rel.max(), xs[rel.argmax()])


def test_transition_function_limits_and_bad_input():
    assert utd.transition_function(0.0) == 0
    x = 1e-10
    # F ~ [sqrt(pi x) - 2 x e^{j pi/4} - (2/3) x^2 e^{-j pi/4}] e^{j (pi/4 + x)}
    small = (np.sqrt(np.pi * x) - 2 * x * np.exp(0.25j * np.pi)) * np.exp(1j * (np.pi / 4 + x))
    assert abs(utd.transition_function(x) - small) < 1e-14 * abs(small)
    x = 1e8  # F ~ 1 + j/(2x) - 3/(4x^2)
    assert abs(utd.transition_function(x) - (1 + 0.5j / x)) < 1e-15
    for bad in (-1e-30, np.nan, np.inf):
        with pytest.raises(utd.UtdDomainError):
            utd.transition_function(bad)


# --------------------------------------------------------------------------------------
# N+-, a+-, the cotangent terms and their limiting form
# --------------------------------------------------------------------------------------

def test_a_functions_equal_2_sin2_of_the_offsets():
    rng = np.random.default_rng(1)
    n = rng.uniform(1, 2, 500)
    phi, phi_prime = rng.uniform(0, 1, (2, 500)) * n * np.pi
    eps, m = utd.boundary_offsets(n, phi, phi_prime)
    a_pm_minus = utd.a_functions(phi - phi_prime, n)
    a_pm_plus = utd.a_functions(phi + phi_prime, n)
    a = np.stack([a_pm_minus[0], a_pm_minus[1], a_pm_plus[1], a_pm_plus[0]])
    np.testing.assert_allclose(a, 2 * np.sin(eps / 2) ** 2, atol=1e-13)
    assert np.all(np.abs(eps) <= n * np.pi + 1e-12)
    n_p, n_m = utd.n_integers(phi - phi_prime, n)
    np.testing.assert_array_equal(m[0], n_p)
    np.testing.assert_array_equal(m[1], n_m)


def test_coefficients_match_textbook_formula_in_high_precision():
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 40:
        n = rng.choice([1.0, 1.2, 1.5, 1.8, 2.0, rng.uniform(1, 2)])
        phi, phi_prime = rng.uniform(0, n * np.pi, 2)
        beta0 = rng.uniform(0.2, np.pi - 0.2)
        big_l, k = 10 ** rng.uniform(-3, 3), 10 ** rng.uniform(-1, 3)
        eps, _ = utd.boundary_offsets(n, phi, phi_prime)
        if np.min(np.abs(eps)) < 1e-3:  # the textbook product is 0 * inf there
            continue
        ds, dh = utd.utd_coefficients(n, phi, phi_prime, beta0, big_l, k)
        ref_s, ref_h = _d_mp(n, phi, phi_prime, beta0, big_l, k)
        scale = max(abs(ref_s), abs(ref_h), 1e-3 * np.sqrt(big_l))  # n = 1: D = 0
        assert abs(ds - ref_s) < 1e-11 * scale and abs(dh - ref_h) < 1e-11 * scale
        checked += 1


@pytest.mark.parametrize("n", [1.05, 1.5, 2.0])
@pytest.mark.parametrize("kl", [1e-2, 1.0, 50.0, 1e4])
def test_cot_f_term_follows_the_limiting_form_near_its_boundary(n, kl):
    eps = np.array([-1e-6, -1e-9, -1e-12, 1e-12, 1e-9, 1e-6])
    got = utd.cot_f_term(eps, n, kl)
    limit = n * (np.sqrt(2 * np.pi * kl) * np.sign(eps)
                 - 2 * kl * eps * np.exp(0.25j * np.pi)) * np.exp(0.25j * np.pi)
    tol = 10 * (kl + 1) * eps ** 2 + 1e-14
    assert np.all(np.abs(got - limit) <= tol * np.abs(limit))
    # exactly on the boundary: the mean of the one-sided limits
    assert utd.cot_f_term(0.0, n, kl) == 0
    # the textbook product in double precision agrees where it is still usable
    for e in (1e-6, -1e-6, 0.3):
        direct = 1 / np.tan(e / (2 * n)) * utd.transition_function(2 * kl * np.sin(e / 2) ** 2)
        assert abs(utd.cot_f_term(e, n, kl) - direct) < 1e-8 * abs(direct)


@pytest.mark.parametrize("n", [1.0, 1.01, 1.5, 1.99, 2.0])
def test_coefficients_finite_on_and_near_every_boundary(n):
    k = 2 * np.pi * 300e9 / SPEED_OF_LIGHT
    for phi_prime in (0.0, 1e-9, 0.4, np.pi / 2, n * np.pi - 0.3, n * np.pi):
        bounds = _boundaries(n, phi_prime) + [0.0, n * np.pi]
        phi = np.concatenate([[b, b + 1e-12, b - 1e-12, b + 1e-6, b - 1e-6] for b in bounds])
        phi = np.clip(phi, 0, n * np.pi)
        for big_l in (0.0, 1e-12, 1.0, 1e6):
            ds, dh = utd.utd_coefficients(n, phi, phi_prime, np.pi / 3, big_l, k)
            assert np.all(np.isfinite(ds)) and np.all(np.isfinite(dh))


def test_coefficient_one_sided_limits_and_continuity_at_a_boundary():
    """D jumps across a boundary by the GO jump; each side is continuous up to it."""
    n, phi_prime, big_l, k = 1.5, 0.7, 3.0, K
    b = phi_prime + np.pi  # incident shadow boundary
    ds = {d: utd.utd_coefficients(n, b + d, phi_prime, np.pi / 2, big_l, k)[0]
          for d in (-1e-6, -1e-12, 0.0, 1e-12, 1e-6)}
    slope = 2 * n * k * big_l / (2 * n * np.sqrt(2 * np.pi * k))  # |d D / d phi| bound
    for side in (-1, 1):
        assert abs(ds[side * 1e-12] - ds[side * 1e-6]) < 2 * slope * 1e-6
    assert abs(ds[0.0] - 0.5 * (ds[1e-12] + ds[-1e-12])) < 1e-12 * abs(ds[0.0])
    # phi < b is the lit side. Only the ISB term jumps, by 2 n sqrt(2 pi k L) e^{j pi/4},
    # so D jumps by -e^{-j pi/4}/(2n sqrt(2 pi k)) times that = -sqrt(L): with A = 1/sqrt(rho)
    # and L = rho this is -u_i, the opposite of the jump of the incident GO field.
    jump = ds[-1e-12] - ds[1e-12]
    assert abs(jump + np.sqrt(big_l)) < 1e-9 * np.sqrt(big_l)


def test_reciprocity():
    rng = np.random.default_rng(3)
    n = rng.uniform(1, 2, 300)
    n[:20] = 2.0
    phi, phi_prime = rng.uniform(0, 1, (2, 300)) * n * np.pi
    beta0, big_l = rng.uniform(0.1, 3.0, 300), 10 ** rng.uniform(-2, 3, 300)
    a = utd.utd_coefficients(n, phi, phi_prime, beta0, big_l, K)
    b = utd.utd_coefficients(n, phi_prime, phi, beta0, big_l, K)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------------------
# The exact references themselves
# --------------------------------------------------------------------------------------

def test_references_agree_with_each_other_and_with_geometrical_optics():
    phi = np.linspace(0, 2 * np.pi, 61)
    for pol in POLS:
        for rho in (0.3, 4.0):
            r = np.full_like(phi, rho)
            a = exact.sommerfeld_half_plane(K, r, phi, 1.1, pol)
            b = exact.wedge_series_plane_wave(2.0, K, r, phi, 1.1, pol)
            np.testing.assert_allclose(a, b, atol=1e-12)
        ph = np.linspace(0, np.pi, 31)  # n = 1: a flat face, exactly GO
        r = np.full_like(ph, 3.0)
        sign = -1 if pol == "soft" else 1
        go = np.exp(1j * K * r * np.cos(ph - 0.6)) + sign * np.exp(1j * K * r * np.cos(ph + 0.6))
        np.testing.assert_allclose(exact.wedge_series_plane_wave(1.0, K, r, ph, 0.6, pol), go,
                                   atol=1e-12)


def test_sommerfeld_reference_solves_the_problem():
    """Helmholtz equation, boundary conditions on both faces, outgoing diffracted wave."""
    h = 1e-3
    for pol in POLS:
        def u(x, y):
            rho, phi = np.hypot(x, y), np.mod(np.arctan2(y, x), 2 * np.pi)
            return exact.sommerfeld_half_plane(K, rho, phi, 0.9, pol)

        x0, y0 = np.array([1.3, -0.7, -2.1]), np.array([0.8, 1.9, -0.4])
        lap = (u(x0 + h, y0) + u(x0 - h, y0) + u(x0, y0 + h) + u(x0, y0 - h)
               - 4 * u(x0, y0)) / h ** 2
        assert np.all(np.abs(lap + K ** 2 * u(x0, y0)) < 1e-3 * K ** 2)
        rho = np.linspace(0.2, 5, 20)
        top, bottom = exact.sommerfeld_half_plane(K, rho, 0.0, 0.9, pol), \
            exact.sommerfeld_half_plane(K, rho, 2 * np.pi, 0.9, pol)
        d = 1e-6
        if pol == "soft":
            assert np.abs(top).max() < 1e-14 and np.abs(bottom).max() < 1e-14
        else:  # d u / d phi = 0 on both faces
            for p0, s in ((0.0, 1), (2 * np.pi, -1)):
                du = (exact.sommerfeld_half_plane(K, rho, p0 + s * d, 0.9, pol)
                      - exact.sommerfeld_half_plane(K, rho, p0, 0.9, pol)) / d
                assert np.abs(du).max() < 1e-4 * K * rho.max()
        # deep shadow: u ~ C exp(-j k rho)/sqrt(rho), so u sqrt(rho) exp(+j k rho) -> const
        far = np.array([200.0, 200.25, 200.5])
        v = exact.sommerfeld_half_plane(K, far, 0.9 + np.pi + 1.0, 0.9, pol) \
            * np.sqrt(far) * np.exp(1j * K * far)
        assert np.abs(v - v[0]).max() < 2e-3 * abs(v[0])


# --------------------------------------------------------------------------------------
# Half-plane: GO + UTD is the exact Sommerfeld solution
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("pol", POLS)
@pytest.mark.parametrize("phi_prime", [0.0, 1e-9, 0.5, np.pi / 2, 2.0, np.pi, 4.5,
                                       2 * np.pi])
def test_half_plane_total_field_equals_sommerfeld_everywhere(pol, phi_prime):
    bounds = _boundaries(2.0, phi_prime)
    phi = np.unique(np.concatenate([np.linspace(0, 2 * np.pi, 97), bounds,
                                    [b + d for b in bounds for d in (1e-12, -1e-12, 1e-6)]]))
    phi = np.clip(phi, 0, 2 * np.pi)
    rho = np.array([1e-6, 0.01, 0.1, 0.5, 1.0, 2.0, 5.0, 20.0, 100.0, 1000.0])
    rr, pp = np.meshgrid(rho, phi)
    ref = exact.sommerfeld_half_plane(K, rr, pp, phi_prime, pol)
    got = exact.utd_total_plane_wave(2.0, K, rr, pp, phi_prime, pol)
    err = np.abs(got - ref)
    assert err.max() < 1e-11  # incident amplitude 1
    big = np.abs(ref) > 1e-3  # (none for soft grazing incidence: u = 0 everywhere)
    assert np.all(err[big] / np.abs(ref[big]) < 1e-9)


@pytest.mark.parametrize("frequency_hz", [30e6, 300e9])
def test_half_plane_exact_at_30_mhz_and_300_ghz(frequency_hz):
    k = 2 * np.pi * frequency_hz / SPEED_OF_LIGHT
    phi_prime = 0.8
    bounds = _boundaries(2.0, phi_prime)
    phi = np.concatenate([np.linspace(0, 2 * np.pi, 61), bounds])
    for rho_m in (0.01, 1.0, 30.0):
        r = np.full_like(phi, rho_m)
        for pol in POLS:
            ref = exact.sommerfeld_half_plane(k, r, phi, phi_prime, pol)
            got = exact.utd_total_plane_wave(2.0, k, r, phi, phi_prime, pol)
            assert np.abs(got - ref).max() < 1e-10


def test_half_plane_oblique_incidence_through_the_edge_fixed_basis():
    """3-D: an oblique plane wave on a PEC half-plane, E_z and H_z through diag(-Ds, -Dh).

    The exact field is the 2-D Sommerfeld solution with k_t = k sin(beta0) times
    exp(-j k z cos(beta0)); the diffracted field is built from the vector formula
    E_d = M [E_beta0', E_phi'] A exp(-jks) with L = s sin^2(beta0), A = 1/sqrt(s).
    """
    beta0, phi_prime = 0.9, 1.2
    kt = K * np.sin(beta0)
    edge, n0 = np.array([0.0, 0, 1]), np.array([0.0, 1, 0])  # t0 = n0 x e = +x
    s_in = -np.array([np.sin(beta0) * np.cos(phi_prime), np.sin(beta0) * np.sin(phi_prime),
                      -np.cos(beta0)])
    phi = np.concatenate([np.linspace(0.05, 2 * np.pi - 0.05, 40), _boundaries(2.0, phi_prime)])
    rho = 1.7
    s = rho / np.sin(beta0)
    s_out = np.stack([np.sin(beta0) * np.cos(phi), np.sin(beta0) * np.sin(phi),
                      np.full_like(phi, np.cos(beta0))], axis=-1)
    basis = utd.edge_fixed_basis(edge, n0, np.broadcast_to(s_in, s_out.shape), s_out)
    np.testing.assert_allclose(basis.beta0, beta0, atol=1e-12)
    np.testing.assert_allclose(basis.phi_prime, phi_prime, atol=1e-12)
    np.testing.assert_allclose(basis.phi, phi, atol=1e-12)
    ds, dh = utd.utd_coefficients(2.0, basis.phi, basis.phi_prime, basis.beta0,
                                  utd.distance_parameter("plane", s, beta0=beta0), K)
    m = utd.diffraction_matrix(ds, dh) * utd.spreading_factor("plane", s) * np.exp(-1j * K * s)
    z_q = 0.4  # diffraction point on the edge; observer at z = z_q + s cos(beta0)
    phase_q = np.exp(-1j * K * z_q * np.cos(beta0))
    z_obs = z_q + s * np.cos(beta0)
    for pol in POLS:
        if pol == "soft":  # E along z at the edge: only the beta0' component
            e_inc = -np.cross(s_in, np.cross(s_in, [0, 0, 1.0]))  # TM_z, along beta0_hat'
            e_inc = e_inc / e_inc[2]
        else:  # TE_z: E along phi_hat', scaled so that H_z^i = (s' x E)_z = 1
            e_inc = basis.phi_hat_in[0] / np.cross(s_in, basis.phi_hat_in[0])[2]
        comp_in = np.stack([basis.beta0_hat_in @ e_inc, basis.phi_hat_in @ e_inc], -1) * phase_q
        comp_out = np.einsum("...ij,...j->...i", m, comp_in)
        e_d = comp_out[:, :1] * basis.beta0_hat_out + comp_out[:, 1:] * basis.phi_hat_out
        u_d = e_d[:, 2] if pol == "soft" else np.cross(s_out, e_d)[:, 2]
        u_i, u_r0, u_rn = utd.go_indicators(2.0, phi, phi_prime)
        r = -1 if pol == "soft" else 1
        z_phase = np.exp(-1j * K * z_obs * np.cos(beta0))
        go = (u_i * np.exp(1j * kt * rho * np.cos(phi - phi_prime))
              + r * (u_r0 + u_rn) * np.exp(1j * kt * rho * np.cos(phi + phi_prime))) * z_phase
        ref = exact.sommerfeld_half_plane(kt, rho, phi, phi_prime, pol) * z_phase
        np.testing.assert_allclose(go + u_d, ref, atol=1e-12)


# --------------------------------------------------------------------------------------
# Wedges: GO + UTD against the eigenfunction series
# --------------------------------------------------------------------------------------

def _wedge_errors(n, phi_prime, pol, distance):
    phi = exact.observation_angles(n, phi_prime, 181)
    rho = np.full_like(phi, distance)
    ref = exact.wedge_series_plane_wave(n, K, rho, phi, phi_prime, pol)
    got = exact.utd_total_plane_wave(n, K, rho, phi, phi_prime, pol)
    err = np.abs(got - ref)
    strong = np.abs(ref) >= 0.3
    return err.max(), (err[strong] / np.abs(ref[strong])).max()


@pytest.mark.parametrize("n", [1.01, 1.05, 1.5, 1.95, 1.99])
@pytest.mark.parametrize("pol", POLS)
def test_wedge_matches_eigenfunction_series(n, pol):
    """Error normalised by the incident amplitude: < 1e-2 at 2 wavelengths, falling with distance.

    Also the pointwise relative error where |u| >= 0.3. Measured (validation/README.md):
    <= 5e-3 at 2 wavelengths for every n and incidence tried; the pointwise relative
    error reaches ~1.5e-2 only in interference minima (|u| ~ 0.06), left out here.
    """
    for phi_prime in (0.05, 0.4 * n * np.pi, n * np.pi - 0.3):
        (e2, rel2), (e5, _), (e10, rel10) = (_wedge_errors(n, phi_prime, pol, d)
                                             for d in (2.0, 5.0, 10.0))
        assert e2 < 1e-2 and rel2 < 1e-2, (phi_prime, e2, rel2)
        assert e10 < e5 < e2 and e10 < 1.5e-3 and rel10 < 3e-3, (phi_prime, e2, e5, e10)


def test_wedge_grazing_incidence_matches_series():
    for n in (1.5, 2.0):
        for phi_prime in (0.0, n * np.pi):
            e_hard, _ = _wedge_errors(n, phi_prime, "hard", 5.0)
            assert e_hard < (1e-12 if n == 2.0 else 2e-3)
            phi = np.linspace(0, n * np.pi, 50)
            ds, _ = utd.utd_coefficients(n, phi, phi_prime, np.pi / 2, 5.0, K)
            assert np.abs(ds).max() < 1e-14  # soft: incident and reflected cancel


def test_line_source_with_cylindrical_distance_parameter():
    """Cylindrical L = rho rho'/(rho + rho') against the line-source series (n = 1.5)."""
    from scipy.special import hankel2
    n, phi_prime = 1.5, np.pi / 3
    phi = exact.observation_angles(n, phi_prime, 121)
    for rho_prime, rho in ((3.0, 2.0), (10.0, 5.0)):
        r = np.full_like(phi, rho)
        norm = abs(hankel2(0, K * rho_prime))
        for pol in POLS:
            ref = exact.wedge_series_line_source(n, K, r, phi, rho_prime, phi_prime, pol)
            got = exact.utd_total_line_source(n, K, r, phi, rho_prime, phi_prime, pol)
            assert np.abs(got - ref).max() < 3e-3 * norm
    # plane-wave L instead of the cylindrical one is visibly wrong near the boundaries
    ds_c, _ = utd.diffracted_amplitude(n, phi, phi_prime, np.pi / 2, K, r, 10.0, "cylindrical")
    ds_p, _ = utd.diffracted_amplitude(n, phi, phi_prime, np.pi / 2, K, r)
    assert np.abs(ds_c - ds_p).max() * norm > 3e-2 * norm


@pytest.mark.parametrize("n", [1.05, 1.5, 2.0])
@pytest.mark.parametrize("pol", POLS)
def test_total_field_continuous_across_both_boundaries(n, pol):
    phi_prime = 0.35 * n * np.pi
    for b in _boundaries(n, phi_prime):
        deltas = np.array([-1e-6, -1e-12, 0.0, 1e-12, 1e-6])
        u = exact.utd_total_plane_wave(n, K, np.full(5, 2.0), b + deltas, phi_prime, pol)
        assert np.abs(u[1:4] - u[2]).max() < 1e-10
        assert np.abs(u[[0, 4]] - u[2]).max() < 1e-4  # |du/dphi| <~ k rho


def test_flat_face_n_equal_1_has_no_diffraction():
    phi = np.linspace(0, np.pi, 41)
    for phi_prime in (0.0, 0.3, np.pi / 2, np.pi):
        ds, dh = utd.utd_coefficients(1.0, phi, phi_prime, 1.0, 2.0, K)
        assert np.abs(ds).max() < 1e-14 and np.abs(dh).max() < 1e-14


# --------------------------------------------------------------------------------------
# Stiff inputs
# --------------------------------------------------------------------------------------

def test_incidence_along_the_edge():
    with pytest.raises(utd.UtdDomainError, match="along the edge"):
        utd.utd_coefficients(1.5, 1.0, 0.5, 0.0, 1.0, K)
    with pytest.raises(utd.UtdDomainError, match="along the edge"):
        utd.utd_coefficients(1.5, 1.0, 0.5, np.pi, 1.0, K)
    with pytest.raises(utd.UtdDomainError, match="along the edge"):
        utd.edge_fixed_basis([0, 0, 1], [0, 1, 0], [0, 0, 1], [0, 0, 1])
    # finite limit of D A as beta0 -> 0 (L ~ s sin^2 beta0 cancels 1/sin beta0)
    phi = np.linspace(0, 1.5 * np.pi, 31)
    for inc, sp in (("plane", None), ("spherical", 3.0)):
        lim = utd.diffracted_amplitude(1.5, phi, 0.6, 0.0, K, 2.0, sp, inc)
        for b in (1e-8, 1e-5):
            big_l = utd.distance_parameter(inc, 2.0, sp, b)
            d = utd.utd_coefficients(1.5, phi, 0.6, b, big_l, K)
            a = utd.spreading_factor(inc, 2.0, sp)
            for x, y in zip(d, lim):
                assert np.all(np.isfinite(x))
                np.testing.assert_allclose(x * a, y, atol=20 * b * np.abs(y).max() + 1e-15)


def test_observation_on_the_edge():
    phi = np.linspace(0, 2 * np.pi, 37)
    for inc, sp in (("plane", None), ("cylindrical", 2.0), ("spherical", 2.0)):
        for pair in (utd.diffracted_amplitude(2.0, phi, 0.7, 1.1, K, 0.0, sp, inc),
                     utd.diffracted_amplitude(1.5, phi[phi <= 1.5 * np.pi], 0.7, 1.1, K, 0.0,
                                              sp, inc)):
            assert all(np.all(np.isfinite(x)) for x in pair)
    assert np.all(utd.utd_coefficients(1.5, phi[:20], 0.7, 1.1, 0.0, K)[0] == 0)
    # at the edge of a half-plane the exact total field is 0 (soft) and 1 (hard)
    for rho in (0.0, 1e-12):
        for pol, value in (("soft", 0.0), ("hard", 1.0)):
            u = exact.utd_total_plane_wave(2.0, K, np.full_like(phi, rho), phi, 0.7, pol)
            np.testing.assert_allclose(u, value, atol=1e-5)


def test_input_validation():
    with pytest.raises(utd.UtdDomainError, match="1 <= n <= 2"):
        utd.utd_coefficients(2.5, 1.0, 0.5, 1.0, 1.0, K)
    with pytest.raises(utd.UtdDomainError, match=r"\[0, n pi\]"):
        utd.utd_coefficients(1.5, 5.0, 0.5, 1.0, 1.0, K)
    with pytest.raises(utd.UtdDomainError, match="finite"):
        utd.utd_coefficients(1.5, np.nan, 0.5, 1.0, 1.0, K)
    with pytest.raises(utd.UtdDomainError):
        utd.utd_coefficients(1.5, 1.0, 0.5, 1.0, -1.0, K)
    with pytest.raises(utd.UtdDomainError):
        utd.utd_coefficients(1.5, 1.0, 0.5, 1.0, 1.0, 0.0)
    with pytest.raises(utd.UtdDomainError, match="s_prime"):
        utd.distance_parameter("spherical", 1.0)
    with pytest.raises(utd.UtdDomainError, match="unknown incidence"):
        utd.distance_parameter("conical-ish", 1.0)
    # angles a hair outside the exterior are clipped onto the face
    ds, _ = utd.utd_coefficients(1.5, 1.5 * np.pi + 1e-12, -1e-12, 1.0, 1.0, K)
    assert np.isfinite(ds)


def test_distance_parameter_forms():
    s, sp, b = 2.0, 3.0, 0.7
    assert utd.distance_parameter("plane", s, beta0=b) == pytest.approx(s * np.sin(b) ** 2)
    ss = s * sp / (s + sp) * np.sin(b) ** 2
    assert utd.distance_parameter("spherical", s, sp, b) == pytest.approx(ss)
    assert utd.distance_parameter("cylindrical", s, sp) == pytest.approx(s * sp / (s + sp))
    inf = np.inf
    assert utd.distance_parameter_astigmatic(s, inf, inf, inf, b) == pytest.approx(
        s * np.sin(b) ** 2)
    assert utd.distance_parameter_astigmatic(s, sp, sp, sp, b) == pytest.approx(ss)
    assert utd.distance_parameter_astigmatic(s, inf, sp, inf, b) == pytest.approx(ss)


# --------------------------------------------------------------------------------------
# Lossy wedges (Luebbers)
# --------------------------------------------------------------------------------------

def test_fresnel_half_space_known_values():
    eta = 4.0 - 0.0j
    r_s, r_h = utd.fresnel_half_space(1.0, eta)
    assert r_s == pytest.approx(-1 / 3) and r_h == pytest.approx(1 / 3)
    brewster = np.arctan(2.0)
    assert abs(utd.fresnel_half_space(np.cos(brewster), eta)[1]) < 1e-15
    for r in utd.fresnel_half_space(0.0, 5.0 - 3j):
        assert r == pytest.approx(-1.0)
    c = np.linspace(0, 1, 50)
    for r in utd.fresnel_half_space(c, get_material("itu_concrete").eta(3e9)):
        assert np.all(np.abs(r) <= 1 + 1e-15)


def test_luebbers_reduces_to_pec_for_a_very_good_conductor():
    metal = ConstantMaterial("m", relative_permittivity=1.0, conductivity_s_per_m=1e9)
    f = 3e9
    eta = metal.eta(f)
    phi = np.linspace(0.01, 1.5 * np.pi - 0.01, 40)
    r0, rn = utd.luebbers_reflection_coefficients(1.5, phi, 0.5, 1.2, eta, eta)
    k = 2 * np.pi * f / SPEED_OF_LIGHT
    lossy = utd.utd_coefficients(1.5, phi, 0.5, 1.2, 1.0, k, reflection_0=r0, reflection_n=rn)
    pec = utd.utd_coefficients(1.5, phi, 0.5, 1.2, 1.0, k)
    for x, y in zip(lossy, pec):
        np.testing.assert_allclose(x, y, rtol=2e-3, atol=2e-3 * np.abs(y).max())


def test_luebbers_weights_use_the_true_angle_of_incidence_on_each_face():
    """Oblique rays: R0 at cos(theta) = |s' . n0|, Rn at |s . nn| (the documented choice)."""
    n, beta0, phi_prime = 1.5, 0.6, 0.9
    phi = np.linspace(0.1, n * np.pi - 0.1, 17)
    eta0, eta_n = 5.0 - 0.4j, 3.0 - 2.0j
    n0 = np.array([0.0, 1, 0])
    nn = np.array([np.sin(n * np.pi), -np.cos(n * np.pi), 0.0])  # t0 = +x, e = +z
    s_in = -np.array([np.sin(beta0) * np.cos(phi_prime), np.sin(beta0) * np.sin(phi_prime),
                      -np.cos(beta0)])
    s_out = np.stack([np.sin(beta0) * np.cos(phi), np.sin(beta0) * np.sin(phi),
                      np.full_like(phi, np.cos(beta0))], -1)
    (r0s, r0h), (rns, rnh) = utd.luebbers_reflection_coefficients(n, phi, phi_prime, beta0,
                                                                  eta0, eta_n)
    e0 = utd.fresnel_half_space(abs(s_in @ n0), eta0)
    en = utd.fresnel_half_space(np.abs(s_out @ nn), eta_n)
    np.testing.assert_allclose(np.broadcast_to(r0s, phi.shape), e0[0], rtol=1e-13)
    np.testing.assert_allclose(np.broadcast_to(r0h, phi.shape), e0[1], rtol=1e-13)
    np.testing.assert_allclose(rns, en[0], rtol=1e-13)
    np.testing.assert_allclose(rnh, en[1], rtol=1e-13)


@pytest.mark.parametrize("frequency_hz", [30e6, 3e9, 300e9])
def test_luebbers_total_field_continuous_across_reflection_boundaries(frequency_hz):
    """GO reflected with the face's Fresnel coefficient + Luebbers UTD is continuous."""
    k = 2 * np.pi * frequency_hz / SPEED_OF_LIGHT
    glass = ConstantMaterial("g", relative_permittivity=6.3, conductivity_s_per_m=0.05)
    eta0 = eta_n = glass.eta(frequency_hz)
    n, rho = 1.5, 20 * 2 * np.pi / k
    for phi_prime in (0.7, 3.0):  # 0-face lit / n-face lit
        for b in _boundaries(n, phi_prime):
            phi = b + np.array([-1e-9, 0.0, 1e-9])
            r0, rn = utd.luebbers_reflection_coefficients(n, phi, phi_prime, np.pi / 2,
                                                          eta0, eta_n)
            u_i, u_r0, u_rn = utd.go_indicators(n, phi, phi_prime)
            g0 = utd.fresnel_half_space(np.sin(phi_prime), eta0)
            gn = utd.fresnel_half_space(np.abs(np.sin(n * np.pi - phi_prime - np.pi)), eta_n)
            d = utd.diffracted_amplitude(n, phi, phi_prime, np.pi / 2, k, rho,
                                         reflection_0=r0, reflection_n=rn)
            for p in range(2):
                u = (u_i * np.exp(1j * k * rho * np.cos(phi - phi_prime))
                     + g0[p] * u_r0 * np.exp(1j * k * rho * np.cos(phi + phi_prime))
                     + gn[p] * u_rn * np.exp(1j * k * rho * np.cos(phi + phi_prime
                                                                    - 2 * n * np.pi))
                     + d[p] * np.exp(-1j * k * rho))
                assert np.all(np.isfinite(u))
                assert np.abs(u - u[1]).max() < 1e-6, (frequency_hz, b, p)


def test_frequency_sweep_broadcasts_against_angles():
    """Angles (P, 1) against frequencies (F,): one call, same values as scalar calls."""
    f = np.array([30e6, 3e9, 300e9])
    k = 2 * np.pi * f / SPEED_OF_LIGHT
    eta = get_material("itu_glass").eta(np.clip(f, 1e8, None))
    phi = np.array([[0.2], [2.0], [4.0]])
    r0, rn = utd.luebbers_reflection_coefficients(1.5, phi, 0.8, 1.0, eta, eta)
    ds, dh = utd.utd_coefficients(1.5, phi, 0.8, 1.0, 2.0, k, reflection_0=r0, reflection_n=rn)
    assert ds.shape == dh.shape == (3, 3)
    for i in range(3):
        for j in range(3):
            r0_ij, rn_ij = utd.luebbers_reflection_coefficients(1.5, phi[i, 0], 0.8, 1.0,
                                                                eta[j], eta[j])
            one = utd.utd_coefficients(1.5, phi[i, 0], 0.8, 1.0, 2.0, k[j],
                                       reflection_0=r0_ij, reflection_n=rn_ij)
            assert one[0] == pytest.approx(ds[i, j], rel=1e-14)
            assert one[1] == pytest.approx(dh[i, j], rel=1e-14)


def test_luebbers_weights_bounded_at_extreme_frequencies():
    for f in (30e6, 300e9):
        eta = get_material("itu_concrete").eta(f)
        phi = np.linspace(0, 1.5 * np.pi, 30)
        for pair in utd.luebbers_reflection_coefficients(1.5, phi, 0.3, 0.4, eta, eta):
            for r in pair:
                assert np.all(np.isfinite(r)) and np.all(np.abs(r) <= 1 + 1e-15)


# --------------------------------------------------------------------------------------
# Edge-fixed basis
# --------------------------------------------------------------------------------------

def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_edge_fixed_basis_geometry_is_frame_independent():
    rng = np.random.default_rng(11)
    n = 1.5
    beta0 = rng.uniform(0.2, np.pi - 0.2, 64)
    phi_prime, phi = rng.uniform(0, n * np.pi, (2, 64))

    def direction(angle, b):
        return np.stack([np.sin(b) * np.cos(angle), np.sin(b) * np.sin(angle), np.cos(b)], -1)

    s_in = -direction(phi_prime, np.pi - beta0)  # from the source at phi' towards the edge
    s_out = direction(phi, beta0)
    rot = _random_rotation(rng)
    e, n0 = rot @ [0, 0, 1.0], rot @ [0, 1.0, 0]
    nn = rot @ [np.sin(n * np.pi), -np.cos(n * np.pi), 0.0]
    assert utd.exterior_wedge_n(e, n0, nn) == pytest.approx(n)
    with pytest.raises(utd.UtdDomainError, match="flip"):
        utd.exterior_wedge_n(-e, n0, nn)
    basis = utd.edge_fixed_basis(e, n0, s_in @ rot.T, s_out @ rot.T)
    np.testing.assert_allclose(basis.beta0, beta0, atol=1e-12)
    np.testing.assert_allclose(basis.phi_prime, phi_prime, atol=1e-12)
    np.testing.assert_allclose(basis.phi, phi, atol=1e-12)
    si, so = s_in @ rot.T, s_out @ rot.T
    for b_hat, p_hat, s in ((basis.beta0_hat_in, basis.phi_hat_in, si),
                            (basis.beta0_hat_out, basis.phi_hat_out, so)):
        for v in (b_hat, p_hat):
            np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 1, atol=1e-12)
            np.testing.assert_allclose(np.sum(v * s, -1), 0, atol=1e-12)
        np.testing.assert_allclose(np.cross(p_hat, b_hat), s, atol=1e-12)
        np.testing.assert_allclose(p_hat @ e, 0, atol=1e-12)
    assert utd.exterior_wedge_n([0, 0, 1], [0, 1, 0], [0, -1, 0]) == pytest.approx(2.0)
    assert utd.exterior_wedge_n([0, 0, 1], [0, 1, 0], [0, 1, 0]) == pytest.approx(1.0)


def test_edge_fixed_basis_rejects_bad_geometry():
    with pytest.raises(utd.UtdDomainError, match="Keller"):
        utd.edge_fixed_basis([0, 0, 1], [0, 1, 0], [-1, 0, 0], [0.6, 0, 0.8])
    with pytest.raises(utd.UtdDomainError, match="perpendicular"):
        utd.edge_fixed_basis([0, 0, 1], [0, 1, 1], [-1, 0, 0], [1, 0, 0])
    with pytest.raises(utd.UtdDomainError, match="non-zero"):
        utd.edge_fixed_basis([0, 0, 0], [0, 1, 0], [-1, 0, 0], [1, 0, 0])


def test_diffraction_matrix_shape_and_sign():
    m = utd.diffraction_matrix(np.array([1 + 2j, 3j]), np.array([4.0, -1j]))
    assert m.shape == (2, 2, 2)
    np.testing.assert_array_equal(m[0], [[-(1 + 2j), 0], [0, -4.0]])
    np.testing.assert_array_equal(m[1], [[-3j, 0], [0, 1j]])


# --------------------------------------------------------------------------------------
# Holm (2000)
# --------------------------------------------------------------------------------------

def _holm(n, phi, phi_prime, beta0, big_l, k, eta0, eta_n):
    w = utd.holm_weights(n, phi_prime, beta0, eta0, eta_n)
    return utd.utd_coefficients(n, phi, phi_prime, beta0, big_l, k, **w)


def _luebbers(n, phi, phi_prime, beta0, big_l, k, eta0, eta_n):
    r0, rn = utd.luebbers_reflection_coefficients(n, phi, phi_prime, beta0, eta0, eta_n)
    return utd.utd_coefficients(n, phi, phi_prime, beta0, big_l, k, reflection_0=r0,
                                reflection_n=rn)


@pytest.mark.parametrize("n", [1.0, 1.05, 1.5, 2.0])
def test_holm_pec_limit_is_kouyoumjian_pathak(n):
    """PEC face coefficients give KP bit for bit, on both sides of the bisector and at
    grazing; a near-perfect conductor through holm_weights agrees to rounding away from
    exact grazing (where R_hard = -1 for any finite eta; documented)."""
    phi = np.linspace(0.0, n * np.pi, 57)
    for phi_prime in (0.0, 0.3, 0.5 * n * np.pi, 0.9 * n * np.pi, n * np.pi):
        pec = utd.utd_coefficients(n, phi, phi_prime, 1.1, 2.0, K)
        w = utd.holm_term_weights(n, phi_prime, utd.PEC_REFLECTION, utd.PEC_REFLECTION)
        exact_pec = utd.utd_coefficients(n, phi, phi_prime, 1.1, 2.0, K, **w)
        for a, b in zip(pec, exact_pec):
            assert np.array_equal(a, b)
    for phi_prime in (0.3, 0.45 * n * np.pi, 0.55 * n * np.pi, 0.9 * n * np.pi):
        pec = utd.utd_coefficients(n, phi, phi_prime, 1.1, 2.0, K)
        holm = _holm(n, phi, phi_prime, 1.1, 2.0, K, 1 - 1e36j, 1 - 1e36j)
        for a, c in zip(pec, holm):
            np.testing.assert_allclose(c, a, rtol=1e-13, atol=1e-14)


def _crossing(b, h):
    """Four angles across ``b`` at spacing 2h, none on it: a jump J gives second
    differences ~J (three points centred on the boundary would not see it, the middle one
    taking the mean of the two sides)."""
    return b + h * np.array([-3.0, -1.0, 1.0, 3.0])


def _second_differences(u):
    return np.abs(u[2:] - 2 * u[1:-1] + u[:-2]).max() / np.abs(u).max()


@pytest.mark.parametrize("frequency_hz", [30e6, 3e9, 300e9])
@pytest.mark.parametrize("n", [1.05, 1.5, 2.0])
def test_holm_total_field_continuous_across_all_boundaries(frequency_hz, n):
    """GO (incident, R0 and Rn reflected) + Holm UTD: no jump at the ISB and both RSBs,
    on both sides of the bisector (second differences, as the solver tests)."""
    k = 2 * np.pi * frequency_hz / SPEED_OF_LIGHT
    glass = ConstantMaterial("g", relative_permittivity=6.3, conductivity_s_per_m=0.05)
    eta0, eta_n = glass.eta(frequency_hz), 3.0 - 2.0j
    rho = 20 * 2 * np.pi / k
    checked = 0
    for phi_prime in (0.3 * n, 0.45 * n * np.pi, 0.55 * n * np.pi, 0.93 * n * np.pi):
        g0 = utd.fresnel_half_space(np.abs(np.sin(phi_prime)), eta0)
        gn = utd.fresnel_half_space(np.abs(np.sin(n * np.pi - phi_prime)), eta_n)
        w = utd.holm_weights(n, phi_prime, np.pi / 2, eta0, eta_n)
        for b in _boundaries(n, phi_prime):
            for h in (1e-9, 1e-6):
                phi = _crossing(b, h)
                u_i, u_r0, u_rn = utd.go_indicators(n, phi, phi_prime)
                d = utd.diffracted_amplitude(n, phi, phi_prime, np.pi / 2, k, rho, **w)
                for p in range(2):
                    u = (u_i * np.exp(1j * k * rho * np.cos(phi - phi_prime))
                         + g0[p] * u_r0 * np.exp(1j * k * rho * np.cos(phi + phi_prime))
                         + gn[p] * u_rn * np.exp(1j * k * rho * np.cos(phi + phi_prime
                                                                        - 2 * n * np.pi))
                         + d[p] * np.exp(-1j * k * rho))
                    assert np.all(np.isfinite(u))
                    second = _second_differences(u)
                    assert second < 1e-6, (frequency_hz, n, phi_prime, b, h, p, second)
                    assert np.abs(d[p][2] - d[p][1]) > 1e-4 * np.abs(u).max()  # D jumps
                    checked += 1
    assert checked >= 24


def test_holm_and_luebbers_share_their_jumps_and_differ_by_a_smooth_field():
    """Derived relations: same R0 always; same Rn on the n-face RSB; the difference
    D_holm - D_luebbers = (R0 Rn - 1) T0 + (Rn(n pi - phi') - Rn(n pi - phi)) T3 is continuous
    across every boundary although each coefficient jumps there."""
    n, beta0, big_l = 1.5, 1.2, 3.0
    eta0, eta_n = 5.0 - 0.4j, 3.0 - 2.0j
    for phi_prime in (0.6, 2.9):
        w = utd.holm_weights(n, phi_prime, beta0, eta0, eta_n)
        phi = np.linspace(0.0, n * np.pi, 31)
        lr0, _ = utd.luebbers_reflection_coefficients(n, phi, phi_prime, beta0, eta0, eta_n)
        for p in range(2):
            np.testing.assert_allclose(np.broadcast_to(lr0[p], phi.shape),
                                       np.broadcast_to(w["reflection_0"][p], phi.shape),
                                       rtol=1e-14)
        rsb_n = (2 * n - 1) * np.pi - phi_prime
        if rsb_n < n * np.pi:
            _, lrn = utd.luebbers_reflection_coefficients(n, rsb_n, phi_prime, beta0, eta0,
                                                          eta_n)
            for p in range(2):
                assert lrn[p] == pytest.approx(complex(w["reflection_n"][p]), rel=1e-13)
        for b in _boundaries(n, phi_prime):
            phi = _crossing(b, 1e-7)
            h = _holm(n, phi, phi_prime, beta0, big_l, K, eta0, eta_n)
            lu = _luebbers(n, phi, phi_prime, beta0, big_l, K, eta0, eta_n)
            for p in range(2):
                scale = np.abs(h[p]).max()
                assert _second_differences(h[p] - lu[p]) * np.abs(h[p] - lu[p]).max() \
                    < 1e-6 * scale
                assert _second_differences(h[p]) > 1e-3  # each coefficient jumps
        # the closed form of the difference, away from boundaries
        phi = np.array([0.2, 1.0, 4.3])
        eps, _ = utd.boundary_offsets(n, phi, phi_prime)
        t = [utd.cot_f_term(e, n, K * big_l) for e in eps]
        pre = -np.exp(-0.25j * np.pi) / (2 * n * np.sqrt(2 * np.pi * K) * np.sin(beta0))
        _, lrn = utd.luebbers_reflection_coefficients(n, phi, phi_prime, beta0, eta0, eta_n)
        h = _holm(n, phi, phi_prime, beta0, big_l, K, eta0, eta_n)
        lu = _luebbers(n, phi, phi_prime, beta0, big_l, K, eta0, eta_n)
        far = phi_prime >= n * np.pi / 2
        for p in range(2):
            prod = w["reflection_0"][p] * w["reflection_n"][p]
            expected = pre * ((prod - 1) * t[1 if far else 0]
                              + (w["reflection_n"][p] - lrn[p]) * t[3])
            np.testing.assert_allclose(h[p] - lu[p], expected, rtol=1e-12,
                                       atol=1e-14 * np.abs(h[p]).max())


def test_holm_grazing_incidence_on_a_lossy_face_has_no_diffraction():
    """phi' -> 0: all Fresnel coefficients -> -1, T0 -> T3, T1 -> T2, so Holm's D -> 0
    linearly for both polarisations (the grazing incident and reflected fields cancel);
    Luebbers' stays finite. PEC (hard R0 = +1) keeps KP's doubled coefficient."""
    n, phi = 1.5, np.array([0.5, 2.0, 4.0])
    eta = get_material("itu_concrete").eta(3e9)
    sizes = {}
    for phi_prime in (1e-2, 1e-4, 1e-6, 1e-9, 0.0):
        ds, dh = _holm(n, phi, phi_prime, np.pi / 2, 2.0, K, eta, eta)
        assert np.all(np.isfinite(ds)) and np.all(np.isfinite(dh))
        sizes[phi_prime] = max(np.abs(ds).max(), np.abs(dh).max())
    slope = sizes[1e-4] / 1e-4
    for phi_prime in (1e-2, 1e-6, 1e-9):
        assert 0.5 * slope < sizes[phi_prime] / phi_prime < 2.0 * slope     # linear in phi'
    assert sizes[0.0] < 1e-15
    lu = _luebbers(n, phi, 0.0, np.pi / 2, 2.0, K, eta, eta)
    assert np.abs(lu[1]).min() > 1e-3 * slope


def test_holm_thin_screen_and_almost_flat_wedge():
    """n = 2 (screen) and n -> 1: finite everywhere in [0, n pi] including the boundaries;
    at n = 1 the heuristic leaves (1 - R0^2) T1 (documented: it does not vanish for a flat
    lossy face, unlike KP)."""
    eta = 5.0 - 1.0j
    for n in (2.0, 1.001, 1.0):
        phi = np.concatenate([np.linspace(0.0, n * np.pi, 61), _boundaries(n, 0.4)])
        d = _holm(n, phi, 0.4, 0.9, 2.0, K, eta, eta)
        assert all(np.all(np.isfinite(x)) for x in d)
    phi = np.linspace(0.0, np.pi, 21)
    w = utd.holm_weights(1.0, 0.4, np.pi / 2, eta, eta)
    d = utd.utd_coefficients(1.0, phi, 0.4, np.pi / 2, 2.0, K, **w)
    eps, _ = utd.boundary_offsets(1.0, phi, 0.4)
    t1 = utd.cot_f_term(eps[1], 1.0, K * 2.0)
    pre = -np.exp(-0.25j * np.pi) / (2 * np.sqrt(2 * np.pi * K))
    for p in range(2):
        r0 = w["reflection_0"][p]
        np.testing.assert_allclose(d[p], pre * (1 - r0 ** 2) * t1, rtol=1e-10,
                                   atol=1e-14 * np.abs(d[p]).max())


def test_holm_weights_broadcast_over_frequencies_and_are_bounded():
    f = np.array([30e6, 3e9, 300e9])
    eta = get_material("itu_glass").eta(np.clip(f, 1e8, None))
    phi_prime = np.array([[0.0], [0.8], [2.0], [4.7]])
    w = utd.holm_weights(1.5, phi_prime, 0.4, eta, eta)
    for key in ("incident_weights", "reflection_0", "reflection_n"):
        pairs = w[key] if key == "incident_weights" else (w[key],)
        for pair in pairs:
            for r in pair:
                r = np.broadcast_to(r, (4, 3))
                assert np.all(np.isfinite(r)) and np.all(np.abs(r) <= 1 + 1e-15)


# --------------------------------------------------------------------------------------
# Slope diffraction
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1.05, 1.5, 2.0])
@pytest.mark.parametrize("wrt", ["phi", "phi_prime"])
def test_coefficient_derivatives_match_finite_differences(n, wrt):
    phi = np.array([0.15, 0.5, 1.25, 1.45]) * n
    phi_prime, h = 0.3 * n, 1e-6
    got = utd.utd_coefficient_derivatives(n, phi, phi_prime, 1.0, 3.0, K, wrt)
    if wrt == "phi":
        up = utd.utd_coefficients(n, phi + h, phi_prime, 1.0, 3.0, K)
        dn = utd.utd_coefficients(n, phi - h, phi_prime, 1.0, 3.0, K)
    else:
        up = utd.utd_coefficients(n, phi, phi_prime + h, 1.0, 3.0, K)
        dn = utd.utd_coefficients(n, phi, phi_prime - h, 1.0, 3.0, K)
    for g, a, b in zip(got, up, dn):
        num = (a - b) / (2 * h)
        np.testing.assert_allclose(g, num, rtol=1e-7, atol=1e-7 * np.abs(num).max())


@pytest.mark.parametrize("n", [1.5, 2.0])
def test_coefficient_derivatives_continuous_through_every_boundary(n):
    """The derivative of each uniform term is continuous where the term jumps, on and at
    1e-12 rad from the boundary, and across the small-offset series switch (1e-4 rad)."""
    phi_prime = 0.35 * n * np.pi
    for b in _boundaries(n, phi_prime):
        for wrt in ("phi", "phi_prime"):
            offs = np.array([-1.01e-4, -0.99e-4, -1e-12, 0.0, 1e-12, 0.99e-4, 1.01e-4])
            d = utd.utd_coefficient_derivatives(n, b + offs, phi_prime, 1.0, 3.0, 50 * K, wrt)
            for x in d:
                assert np.all(np.isfinite(x))
                assert np.abs(np.diff(x[2:5])).max() < 1e-9 * np.abs(x).max()
                assert np.abs(x[1] - x[0]) < 1e-3 * np.abs(x).max()
                assert np.abs(x[6] - x[5]) < 1e-3 * np.abs(x).max()
