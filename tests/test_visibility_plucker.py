"""Plücker line algebra: side product, quadric, normalisation, stabbing, exact signs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from raypath.visibility.plucker import (Frame, dual, is_real, line_through, normalize,
                                        orientation, orientation_sign, plane_side_sign,
                                        point_and_direction, quadric, side, stabs_convex_polygon)

coords = st.floats(-10, 10, allow_nan=False, width=64)
points = st.tuples(coords, coords, coords)


@settings(max_examples=200, deadline=None)
@given(points, points, points, points)
def test_side_is_the_orientation_determinant(a, b, c, e):
    s = side(line_through(a, b), line_through(c, e))
    o = orientation(a, b, c, e)
    assert s == pytest.approx(o, abs=1e-9 * (1 + abs(o)))


@settings(max_examples=200, deadline=None)
@given(points, points)
def test_lines_through_points_are_real_and_reverse_negates(p, q):
    if np.allclose(p, q):
        return
    line = line_through(p, q)
    assert is_real(line)
    assert np.allclose(line_through(q, p), -line)
    assert side(line, line) == pytest.approx(0.0, abs=1e-9 * np.dot(line, line))


def test_quadric_detects_non_real_vectors():
    x = line_through([0, 0, 0], [1, 0, 0]) + line_through([0, 1, 0], [0, 1, 1])
    # two skew lines: their sum is not a line (d . m = side(L1, L2) / 1 != 0)
    assert quadric(x) != 0.0
    assert not is_real(x)


def test_normalize_unit_sphere_and_refuses_zero():
    line = line_through([1e3, 2e3, 0.0], [1e3, 2e3, 1.0])  # moment dwarfs direction
    u = normalize(line)
    assert np.linalg.norm(u) == pytest.approx(1.0)
    assert np.sign(u[2]) == np.sign(line[2])
    with pytest.raises(ValueError):
        normalize(np.zeros(6))


def test_point_and_direction_round_trip():
    p, q = np.array([1.0, 2.0, 3.0]), np.array([4.0, -1.0, 0.5])
    x0, d = point_and_direction(5.0 * line_through(p, q))
    assert np.allclose(np.cross(x0 - p, d), 0.0)
    assert np.allclose(d, (q - p) / np.linalg.norm(q - p))
    assert abs(x0 @ d) < 1e-12


def test_crossing_ccw_polygon_along_normal_is_positive_against_every_edge():
    square = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)  # CCW about +z
    edges = line_through(square, np.roll(square, -1, axis=0))
    up = line_through([0.2, 0.1, -1], [0.3, -0.2, 1])
    assert np.all(up @ dual(edges).T > 0)
    assert np.all(-up @ dual(edges).T < 0)
    miss = line_through([2, 0, -1], [2.5, 0, 1])
    assert stabs_convex_polygon(np.stack([up, -up, miss]), square).tolist() == [True, True, False]


def test_stabbing_agrees_with_segment_plane_crossing():
    rng = np.random.default_rng(1)
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    a = rng.uniform(-1, 2, (2000, 3)); a[:, 2] = -1
    b = rng.uniform(-1, 2, (2000, 3)); b[:, 2] = 1
    t = 0.5
    x = a + t * (b - a)
    inside = (x[:, 0] > 0) & (x[:, 1] > 0) & (x[:, 0] + x[:, 1] < 1)
    stab = stabs_convex_polygon(line_through(a, b), tri)
    assert np.array_equal(stab, inside)


def test_exact_orientation_on_nearly_degenerate_points():
    a = np.array([0.1, 0.1, 0.1])
    b = np.array([0.3, 0.3, 0.3])
    c = np.array([0.7, 0.2, 0.9])
    e_on = a + 0.5 * (b - a) + 0.25 * (c - a)  # on the plane up to float rounding
    # float64 may give either sign; the exact predicate decides from the float inputs
    s = orientation_sign(a, b, c, e_on)
    from fractions import Fraction
    fa = [Fraction(x) for x in a]
    u = [Fraction(x) - y for x, y in zip(b, fa)]
    v = [Fraction(x) - y for x, y in zip(c, fa)]
    w = [Fraction(x) - y for x, y in zip(e_on, fa)]
    det = (u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0])
           + u[2] * (v[0] * w[1] - v[1] * w[0]))
    assert int(s[0]) == (det > 0) - (det < 0)
    # exactly coplanar integer points: exact zero
    assert orientation_sign([0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 7, 0])[0] == 0
    assert plane_side_sign([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1e-300], [0, 0, -1]]).tolist() == [1, -1]


def test_frame_normalises_scene_to_unit_ball():
    f = Frame.of_points([[100.0, 200.0, 0.0], [110.0, 230.0, 5.0]])
    x = f.to_local([[100.0, 200.0, 0.0], [110.0, 230.0, 5.0]])
    assert np.allclose(np.linalg.norm(x, axis=1), 0.5)
    assert np.allclose(f.to_world(x), [[100.0, 200.0, 0.0], [110.0, 230.0, 5.0]])
