"""Antenna patterns and ray-fixed polarisation against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from raypath.physics.antennas import (PATTERNS, Antenna, TablePattern, rotation_matrix, theta_phi,
                                      world_field_vector)
from raypath.physics.polarization import interface_operator, jones_matrix, spherical_basis


def _directivity_integral(name):
    th = np.linspace(0, np.pi, 721)
    ph = np.linspace(-np.pi, np.pi, 721)
    t, p = np.meshgrid(th, ph, indexing="ij")
    c = PATTERNS.get(name)(t, p)
    integrand = np.abs(c) ** 2 * np.sin(t)
    return np.trapezoid(np.trapezoid(integrand, ph, axis=1), th) / (4 * np.pi)


@pytest.mark.parametrize("name,tol", [("iso", 1e-5), ("dipole", 1e-5), ("hw_dipole", 2e-3)])
def test_patterns_radiate_unit_power(name, tol):
    """Mean |C|^2 over the sphere is 1 (the half-wave dipole's 1.643 is Balanis' rounded
    1.6409, so it radiates 1.0013: kept as Sionna has it)."""
    assert abs(_directivity_integral(name) - 1.0) < tol


def test_tr38901_boresight_gain_and_floor():
    c = PATTERNS.get("tr38901")
    assert np.isclose(20 * np.log10(c(np.pi / 2, 0.0)), 8.0)
    assert np.isclose(20 * np.log10(c(np.pi / 2, np.pi)), 8.0 - 30.0)
    # 3 dB beamwidth 65 deg in azimuth: -3 dB at +-32.5 deg
    assert np.isclose(20 * np.log10(c(np.pi / 2, np.deg2rad(32.5))), 8.0 - 3.0)


@pytest.mark.parametrize("pol,zeta", [("V", 0.0), ("H", np.pi / 2), ("+45", np.pi / 4),
                                      ("-45", -np.pi / 4)])
def test_polarisation_slant(pol, zeta):
    ct, cp = Antenna("dipole", pol).field(np.pi / 3, 0.2)
    amp = np.sqrt(1.5) * np.sin(np.pi / 3)
    np.testing.assert_allclose([ct, cp], [np.cos(zeta) * amp, np.sin(zeta) * amp], atol=1e-15)


def test_table_pattern_reproduces_a_sampled_pattern():
    th = np.linspace(0, np.pi, 181)
    ph = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    c = PATTERNS.get("tr38901")(t, p)
    table = Antenna(TablePattern(th, ph, c.astype(complex), np.zeros_like(c, complex)))
    rng = np.random.default_rng(1)
    qt, qp = rng.uniform(0, np.pi, 500), rng.uniform(-np.pi, np.pi, 500)
    ct, cp = table.field(qt, qp)
    ref = PATTERNS.get("tr38901")(qt, qp)
    assert np.max(np.abs(20 * np.log10(np.abs(ct) / ref))) < 0.3
    assert np.all(cp == 0)
    # periodic in phi across the seam
    np.testing.assert_allclose(table.field(1.0, np.pi - 1e-9)[0], table.field(1.0, -np.pi)[0],
                               rtol=1e-6)
    with pytest.raises(ValueError):
        TablePattern(th, ph, c[:-1].astype(complex), c.astype(complex))


def test_orientation_turns_the_boresight():
    ant = Antenna("tr38901", "V")
    yaw = (np.pi / 2, 0.0, 0.0)
    f = world_field_vector(ant, yaw, np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]))
    gain_db = 20 * np.log10(np.linalg.norm(f, axis=1))
    np.testing.assert_allclose(gain_db, [8.0, 8.0 - 12 * (90 / 65) ** 2], atol=1e-9)
    r = rotation_matrix((0.3, -0.2, 0.7))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(r), 1.0)


def test_field_vectors_are_transverse_and_bases_right_handed():
    rng = np.random.default_rng(3)
    k = rng.normal(size=(200, 3))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    f = world_field_vector(Antenna("hw_dipole", "+45"), (0.4, 0.1, -0.3), k)
    assert np.max(np.abs(np.einsum("ij,ij->i", f, k))) < 1e-12
    th, ph = spherical_basis(k)
    np.testing.assert_allclose(np.cross(th, ph), k, atol=1e-12)
    t, p = theta_phi(k)
    assert np.all((t >= 0) & (t <= np.pi))


def test_metal_mirror_operator_and_basis_independence():
    k_in = np.array([[np.sin(0.5), 0.0, -np.cos(0.5)]])
    n = np.array([[0.0, 0.0, 1.0]])
    k_out = k_in * [1, 1, -1]
    op = interface_operator(k_in, k_out, n, np.array([-1.0 + 0j]), np.array([1.0 + 0j]))
    # a perfect mirror: tangential E flips, normal E kept (image of a dipole)
    e = np.cross(k_in, [[0.3, 1.0, 0.2]])
    out = op[0] @ e[0]
    np.testing.assert_allclose(out, [-e[0, 0], -e[0, 1], e[0, 2]], atol=1e-12)
    # the opposite normal gives the same operator
    op2 = interface_operator(k_in, k_out, -n, np.array([-1.0 + 0j]), np.array([1.0 + 0j]))
    np.testing.assert_allclose(op, op2, atol=1e-15)
    j = jones_matrix(op, k_in, k_out)
    assert j.shape == (1, 2, 2) and np.isclose(abs(np.linalg.det(j[0])), 1.0)


def test_normal_incidence_is_basis_free():
    k_in = np.array([[0.0, 0.0, -1.0]])
    r = np.array([-0.4 + 0.1j])
    op = interface_operator(k_in, -k_in, np.array([[0.0, 0.0, 1.0]]), r, -r)
    np.testing.assert_allclose(op[0][:2, :2], r[0] * np.eye(2), atol=1e-15)


def test_unknown_pattern_and_polarisation_are_refused():
    with pytest.raises(ValueError, match="unknown antenna pattern"):
        Antenna("yagi")
    with pytest.raises(ValueError, match="polarization"):
        Antenna("iso", "X")
