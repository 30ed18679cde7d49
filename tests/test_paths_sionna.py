"""raypath's path solver against Sionna RT 2.2's PathSolver, run side by side.

Same scene files, same devices (isotropic, V), depth 3. Every path Sionna finds
must be found by raypath with the same interaction sequence and vertices, a delay
within 1e-6 (relative), a gain within 0.05 dB and a phase of ``a`` within
0.01 rad. Paths raypath finds and Sionna misses (its candidates come from
shooting 1e6 rays) must pass the independent geometry check (law of reflection,
straight transmission, a ray cast per segment) and are counted in the report.
"""

from __future__ import annotations

import numpy as np
import pytest

from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.sionna_bridge import (flatten, match, run_path_solver, set_devices,
                                             sionna_scene)
from references.path_checks import check_geometry_independently
from references.sionna_paths import CASES, F, compare


@pytest.mark.sionna
@pytest.mark.parametrize("refraction", [False, True], ids=["specular", "with_transmission"])
@pytest.mark.parametrize("name", list(CASES))
def test_same_paths_as_sionna(sionna, name, refraction):
    scene, ours, theirs, pairs, only_ours, only_sionna = compare(sionna, name, refraction)
    missing = [(int(theirs.rx[j]), theirs.letters[j]) for j in only_sionna
               if abs(theirs.a[j]) > 0]
    assert not missing, f"raypath misses Sionna paths {missing}"
    assert len(pairs) >= len(CASES[name][1])
    for i, j in pairs:
        assert abs(ours.delay_s[i] / theirs.delay_s[j] - 1) < 1e-6
        if abs(theirs.a[j]) == 0:
            continue
        gain_db = 20 * np.log10(abs(ours.a[i]) / abs(theirs.a[j]))
        assert abs(gain_db) < 0.05, (ours.interaction_letters(i), gain_db)
        assert abs(np.angle(ours.a[i] / theirs.a[j])) < 0.01
    for i in only_ours:          # Sionna's shooting missed it: show it is a valid path
        check_geometry_independently(scene, ours, i)


@pytest.mark.sionna
@pytest.mark.parametrize("name", ["floor_wall", "simple_street_canyon"])
def test_antenna_patterns_polarisation_and_orientation_match_sionna(sionna, name):
    """TR 38.901 element, H-polarised and turned at the transmitter; a tilted V half-wave
    dipole at the receivers; transmissions on: Sionna's a for the same paths."""
    from raypath.physics.antennas import Antenna
    from raypath.simulator.scene.devices import Receivers, Transmitter

    tx_ant, rx_ant = Antenna("tr38901", "H"), Antenna("hw_dipole", "V")
    tx_ori, rx_ori = (0.6, -0.3, 0.2), (-1.1, 0.4, 0.0)
    tx, rx = CASES[name]
    scene = sionna_scene(sionna, name, F, tx_ant, rx_ant)
    set_devices(sionna, scene, tx, rx, tx_ori, rx_ori)
    theirs = flatten(run_path_solver(sionna, scene, 3, True))
    ours = PathSolver(3, 3, max_depth=3)(load_scene(f"sionna:{name}"),
                                         Transmitter(tuple(tx), tx_ori, tx_ant),
                                         Receivers(np.asarray(rx, float), rx_ori, rx_ant), F)
    pairs, _, only_sionna = match(ours, theirs, 1e-4 * load_scene(f"sionna:{name}").scale + 1e-4)
    assert not [j for j in only_sionna if abs(theirs.a[j]) > 0]
    assert len(pairs) >= 4
    for i, j in pairs:
        if abs(theirs.a[j]) < 1e-6 * np.max(np.abs(theirs.a)):
            continue          # Sionna's float32 pattern nulls: compare the others
        assert abs(20 * np.log10(abs(ours.a[i]) / abs(theirs.a[j]))) < 0.05
        assert abs(np.angle(ours.a[i] / theirs.a[j])) < 0.01
