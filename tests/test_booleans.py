"""Polygon booleans that cannot fail a map (raypath.simulator.coverage.booleans)."""

import numpy as np
import pytest
import shapely

from raypath.simulator.coverage import booleans

# A self-intersecting ring (two triangles meeting at (1, 1)): GEOS throws
# "TopologyException: side location conflict" on any overlay with it, the error the
# etoile area maps met in the shadow subtraction.
BOWTIE = shapely.Polygon([(0, 0), (2, 2), (2, 0), (0, 2)])
SQUARE = shapely.box(0.5, 0.5, 1.5, 1.5)


def test_the_bowtie_makes_plain_geos_throw():
    with pytest.raises(shapely.errors.GEOSException):
        shapely.difference(SQUARE, BOWTIE)


def test_polygonal_drops_the_lines_an_intersection_leaves():
    two = shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 0, 3, 1)])
    mixed = shapely.intersection(two, shapely.box(1, 0, 2.5, 1))   # a line at x = 1 and a box
    assert shapely.get_type_id(mixed) == 7
    out = booleans.polygonal(np.array([mixed, shapely.LineString([(0, 0), (1, 1)]),
                                       shapely.box(0, 0, 1, 1), shapely.Polygon()], dtype=object))
    assert list(shapely.get_type_id(out)) == [3, 3, 3, 3]
    assert shapely.area(out) == pytest.approx([0.5, 0.0, 1.0, 0.0])
    assert shapely.equals(out[0], shapely.box(2, 0, 2.5, 1))
    assert shapely.is_empty(out[1])


def test_polygonal_keeps_every_polygon_of_a_collection():
    coll = shapely.GeometryCollection([shapely.box(0, 0, 1, 1), shapely.Point(5, 5),
                                       shapely.box(2, 0, 3, 2)])
    out = booleans.polygonal(np.array([coll], dtype=object))[0]
    assert shapely.get_type_id(out) == 6
    assert shapely.area(out) == pytest.approx(3.0)


def test_a_batch_that_throws_is_redone_pair_by_pair_and_repaired():
    stats: dict = {}
    lit = np.array([SQUARE, SQUARE, SQUARE], dtype=object)
    shadows = np.array([shapely.box(0, 0, 1, 1), BOWTIE, shapely.box(5, 5, 6, 6)], dtype=object)
    out, failed = booleans.overlay(shapely.difference, lit, shadows, 1.0, stats)
    assert not failed.any()
    # the repaired bowtie is its two triangles, which cover half the square
    assert shapely.area(out) == pytest.approx([0.75, 0.5, 1.0], abs=1e-8)
    assert stats == {"boolean_retries": 3, "boolean_snapped": 1, "boolean_failed": 0}
    assert shapely.is_valid(out).all()


def test_the_fast_path_leaves_no_count():
    stats: dict = {}
    out, failed = booleans.overlay(shapely.intersection, np.array([SQUARE], dtype=object),
                                   np.array([shapely.box(0, 0, 1, 1)], dtype=object), 1.0, stats)
    assert shapely.area(out[0]) == pytest.approx(0.25) and not failed.any() and stats == {}


def test_a_pair_that_fails_every_try_is_reported_not_raised():
    def broken(a, b, grid_size=None):
        raise shapely.errors.GEOSException("TopologyException: side location conflict")

    stats: dict = {}
    out, failed = booleans.overlay(broken, np.array([SQUARE, SQUARE], dtype=object),
                                   np.array([BOWTIE, BOWTIE], dtype=object), 1.0, stats)
    assert failed.all() and shapely.is_empty(out).all()
    assert stats["boolean_failed"] == 2


def test_union_repairs_an_invalid_member():
    stats: dict = {}
    merged = booleans.union(np.array([BOWTIE, SQUARE], dtype=object), 1.0, stats)
    assert shapely.is_valid(merged)
    assert shapely.area(merged) == pytest.approx(2.0 + 1.0 - 0.5, abs=1e-8)
    assert stats["boolean_snapped"] == 1
