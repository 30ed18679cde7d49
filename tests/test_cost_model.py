"""The a-priori tree size against the beam-pruned tree the path solver builds."""

from __future__ import annotations

import pytest

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.cost_model import Branching, level_sizes, measure_branching
from raypath.simulator.paths.solver import PathSolver

CASES = [  # scene, transmitter (None: the centre), orders, allowed ratio estimate / tree
    ("street_canyon", [-60.0, 0.0, 8.0], dict(max_num_reflections=4), (0.5, 2.0)),
    ("street_canyon", [-60.0, 0.0, 8.0],
     dict(max_num_reflections=2, max_num_transmissions=2, max_depth=4), (0.5, 2.0)),
    ("street_canyon", [-60.0, 0.0, 8.0],
     dict(max_num_reflections=2, max_num_diffractions=1), (0.5, 2.0)),
    ("office", None, dict(max_num_reflections=4), (0.5, 2.0)),
    ("two_rooms", None, dict(max_num_reflections=3, max_num_transmissions=1), (0.5, 2.0)),
    ("radar_wall", None, dict(max_num_reflections=3, max_num_transmissions=1), (0.5, 50.0)),
]


@pytest.mark.parametrize("name,tx,orders,band", CASES)
def test_estimate_follows_the_tree(name, tx, orders, band):
    scene = load_scene(name)
    branching = measure_branching(scene)
    tx = scene.bounds.mean(axis=0).tolist() if tx is None else tx
    tree = PathSolver(**orders)(scene, tx, [tx], 3.5e9).metadata["stats"]["candidates"]
    estimate = level_sizes(branching, orders.get("max_num_reflections", 0),
                           orders.get("max_num_transmissions", 0),
                           orders.get("max_num_diffractions", 0), orders.get("max_depth"))
    assert len(estimate) == len(tree)
    ratio = sum(estimate) / sum(tree)
    assert band[0] < ratio < band[1], (estimate, tree)


def test_level_sizes_edge_cases():
    b = Branching(faces=10, wedges=0, seen_per_face=4.0)
    assert level_sizes(b, 0, 0, 0, None) == []
    assert level_sizes(Branching(0, 0, 0.0), 3, 0, 0, None) == []
    assert level_sizes(b, 0, 0, 2, None) == [0.0, 0.0]  # no wedges: no diffraction
    r3 = level_sizes(b, 3, 0, 0, None)
    assert r3 == pytest.approx([10, 60, 360])  # F, F g, F g^2 with g = 1.5 * 4
    assert level_sizes(b, 3, 1, 0, 3)[2] > r3[2]  # a transmission adds sequences
    huge = level_sizes(Branching(10**6, 10**6, 1e6), 50, 50, 50, 150)
    assert all(x < float("inf") for x in huge)  # capped, never overflows
