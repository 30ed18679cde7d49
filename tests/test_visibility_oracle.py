"""The lossy ray-marking oracle: flagged lossy, real arcs only, misses measured."""

from __future__ import annotations

import numpy as np

from raypath.visibility.graph import build_graph
from raypath.visibility.oracle import miss_rate, oracle_graph
from references.visibility_scenes import boxes_in_room, check_witnesses, wall_with_window


def _keys(g, witnessed_only=False):
    k = zip(g.src.tolist(), g.src_side.tolist(), g.dst.tolist(), g.dst_side.tolist(),
            g.status.tolist())
    return {x[:4] for x in k if not witnessed_only or x[4] == 0}


def test_oracle_is_flagged_lossy_and_its_arcs_are_real():
    scene = boxes_in_room()
    oracle, exact = oracle_graph(scene, 300, seed=1), build_graph(scene)
    assert oracle.stats["lossy"] is True and oracle.options["mode"] == "oracle"
    assert oracle.options != exact.options                     # never cached as exact
    assert check_witnesses(scene, oracle) == int(oracle.has_witness.sum()) > 0
    # every arc the rays found is in the exact graph (an independent losslessness check)
    assert _keys(oracle, witnessed_only=True) <= _keys(exact)
    m = miss_rate(oracle, exact)
    assert 0.0 <= m["miss_rate"] < 0.5 and m["exact_rr_arcs"] > 0


def test_oracle_misses_a_small_window_that_the_exact_graph_keeps():
    scene = wall_with_window(0.01)
    oracle, exact = oracle_graph(scene, 200, seed=0), build_graph(scene)
    assert exact.has_arc(0, 1, -1, -1) and not oracle.has_arc(0, 1, -1, -1)
    assert miss_rate(oracle, exact)["missed"] >= 2                # both directions
    same = oracle_graph(scene, 200, seed=0)
    assert np.array_equal(same.src, oracle.src) and np.array_equal(same.witness, oracle.witness)
