"""Beam and Keller-cone pruning predicates: never exclude a reachable child."""

from __future__ import annotations

import numpy as np

from raypath.visibility.beams import (image_beam_excludes, keller_cone_excludes, keller_reaches,
                                      sector_excludes)


def _triangle_points(tri, n, rng):
    w = rng.dirichlet(np.ones(3), size=n)
    return w @ tri


def test_keller_region_matches_exact_diffraction_points():
    rng = np.random.default_rng(0)
    A, B = np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
    e = np.array([1.0, 0.0, 0.0])
    for c in (-0.7, -0.2, 0.0, 0.3, 0.9):
        y = rng.uniform(-4, 6, (1500, 3))
        reach = keller_reaches(A, B, c, y)
        # direct check: some s in [0, L] with (y - x(s)) . e = c |y - x(s)|
        s = np.linspace(0, 2, 2001)
        x = A + s[:, None] * e
        d = y[:, None, :] - x[None]
        g = d @ e - c * np.linalg.norm(d, axis=2)
        direct = (g.max(axis=1) >= 0) & (g.min(axis=1) <= 0)
        assert np.mean(reach == direct) > 0.995


def test_keller_exclusion_is_conservative_on_random_triangles():
    rng = np.random.default_rng(1)
    n = 3000
    A = rng.uniform(-1, 1, (n, 3))
    B = A + rng.normal(size=(n, 3))
    c = rng.uniform(-1, 1, n)
    centre = rng.uniform(-5, 5, (n, 3))
    tri = centre[:, None, :] + rng.normal(scale=1.5, size=(n, 3, 3))
    out = keller_cone_excludes(A, B, c, tri, 1e-9)
    assert 0.05 < out.mean() < 0.95
    for i in np.flatnonzero(out)[:500]:
        pts = np.concatenate([tri[i], _triangle_points(tri[i], 300, rng)])
        assert not keller_reaches(A[i], B[i], c[i], pts).any()


def test_image_beam_exclusion_is_conservative():
    rng = np.random.default_rng(2)
    n = 2000
    aperture = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    image = np.column_stack([rng.uniform(-1, 2, n), rng.uniform(-1, 2, n), rng.uniform(-3, -0.2, n)])
    centre = rng.uniform(-3, 4, (n, 3))
    tri = centre[:, None, :] + rng.normal(scale=0.7, size=(n, 3, 3))
    out = image_beam_excludes(image, np.broadcast_to(aperture, (n, 4, 3)),
                              np.broadcast_to([0.0, 0.0, 1.0], (n, 3)), np.zeros(n), tri, 1e-9)
    assert 0.2 < out.mean() < 0.98
    # rays from the image through the aperture never hit an excluded triangle
    for i in np.flatnonzero(out)[:200]:
        p = rng.uniform(0, 1, (300, 2))
        through = np.column_stack([p, np.zeros(300)])
        d = through - image[i]
        t0, e1, e2 = tri[i][0], tri[i][1] - tri[i][0], tri[i][2] - tri[i][0]
        pv = np.cross(d, e2)
        det = pv @ e1
        s = through - t0       # rays start on the aperture (the beam beyond the face)
        u = np.einsum("ij,ij->i", s, pv) / det
        q = np.cross(s, e1)
        v = np.einsum("ij,ij->i", d, q) / det
        t = (q @ e2) / det
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        assert not hit.any()


def test_solid_sector_of_a_box_edge():
    apex = np.zeros((2, 3))
    n0 = np.array([[0.0, 0.0, 1.0]] * 2)      # top face normal
    nn = np.array([[-1.0, 0.0, 0.0]] * 2)     # side face normal
    inside = np.array([[0.5, 0, -0.5], [0.5, 1, -0.5], [0.7, 0.3, -0.2]])
    straddle = np.array([[0.5, 0, -0.5], [-0.5, 1, -0.5], [0.7, 0.3, -0.2]])
    out = sector_excludes(apex, n0, nn, np.stack([inside, straddle]), 1e-12)
    assert out.tolist() == [True, False]
