"""Coverage maps against Sionna RT's RadioMapSolver (cell-averaged, incoherent, reflections only).

Same scene, transmitter, frequency, thin-slab materials, grid and depth on both sides;
the RMSE [dB] over the cells where both maps have signal must stay under the issue's
1.5 dB (validation/coverage_vs_sionna.py and coverage_speed.py give the full tables).
"""

from __future__ import annotations

import numpy as np
import pytest

from raypath.simulator.coverage.grid import plane_grid
from raypath.simulator.coverage.solver import CoverageSolver
from raypath.simulator.io.scenes import load_scene

F = 3.5e9


def sionna_radio_map(rt, name, tx, center, size, cell, depth, rays, diffraction=False):
    import mitsuba as mi

    scene = rt.load_scene(getattr(rt.scene, name), merge_shapes=True)
    scene.frequency = F
    scene.tx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    scene.add(rt.Transmitter(name="tx", position=mi.Point3f(tx)))
    rm = rt.RadioMapSolver()(scene, center=mi.Point3f(center), orientation=mi.Point3f(0, 0, 0),
                             size=mi.Point2f(size), cell_size=mi.Point2f(cell, cell),
                             max_depth=depth, los=True, specular_reflection=True,
                             diffuse_reflection=False, refraction=False,
                             diffraction=diffraction, edge_diffraction=False,
                             samples_per_tx=int(rays), seed=1)
    return np.array(rm.path_gain)[0], np.array(rm.cell_centers)


def compare(rt, name, tx, center, size, cell, depth, rays, pruning, mode="adaptive", k=4):
    ref, centres = sionna_radio_map(rt, name, tx, center, size, cell, depth, rays)
    grid = plane_grid([center[0] - size[0] / 2, center[1] - size[1] / 2,
                       center[0] + size[0] / 2, center[1] + size[1] / 2], center[2], cell)
    assert grid.shape == ref.shape
    assert np.allclose(grid.points[:, :2], centres.reshape(-1, 3)[:, :2], atol=1e-3)
    cmap = CoverageSolver(max_num_reflections=depth, sub_samples=k, cell_average=mode,
                          mask_buildings=False, pruning=pruning)(
        load_scene(f"sionna:{name}"), [tx], grid, F)
    ours = np.where(np.isfinite(cmap.path_gain_db[0]), 10 ** (cmap.path_gain_db[0] / 10), 0.0)
    both = (ours > 0) & (ref > 0)
    d = 10 * np.log10(ours[both]) - 10 * np.log10(ref[both])
    return float(np.sqrt(np.mean(d ** 2))), both.mean(), ((ours > 0) != (ref > 0)).mean()


@pytest.mark.sionna
@pytest.mark.slow
def test_street_canyon_map_matches_sionna(sionna):
    rmse, both, differ = compare(sionna, "simple_street_canyon", [0.0, 0.0, 10.0],
                                 [0.0, 0.0, 1.5], [180.0, 120.0], 2.0, 3, 1e7, "auto")
    print("street canyon depth 3 RMSE [dB]", rmse, both, differ)
    assert rmse < 1.0, rmse          # measured 0.6 (Sionna's 1e7-ray map has ~0.4 dB noise)
    assert both > 0.45 and differ < 0.02


@pytest.mark.sionna
def test_street_canyon_area_map_matches_sionna(sionna):
    """Exact area averaging (lit regions) at depth 3 against Sionna's 1e7-ray map: 0.39 dB
    measured, which is Sionna's own noise at 1e7 rays (0.38 dB against its 1e8-ray map,
    where the area map is at 0.21 dB; validation/README.md)."""
    rmse, both, differ = compare(sionna, "simple_street_canyon", [0.0, 0.0, 10.0],
                                 [0.0, 0.0, 1.5], [180.0, 120.0], 2.0, 3, 1e7, "auto",
                                 mode="area", k=1)
    print("street canyon depth 3 area RMSE [dB]", rmse, both, differ)
    assert rmse < 0.5, rmse
    assert both > 0.45 and differ < 0.01


@pytest.mark.sionna
def test_etoile_map_matches_sionna(sionna):
    # depth 1 on 30 x 30 cells near the transmitter (a few seconds); depth 2 over the
    # full 75 x 75 cells gives 0.50 dB (validation/README.md), but takes minutes
    rmse, both, differ = compare(sionna, "etoile", [-160.0, 70.0, 20.0], [-150.0, 50.0, 1.5],
                                 [120.0, 120.0], 4.0, 1, 1e7, "beam")
    print("etoile depth 1 RMSE [dB]", rmse, both, differ)
    assert rmse < 1.5, rmse
    assert both > 0.3 and differ < 0.05


@pytest.mark.sionna
@pytest.mark.slow
def test_street_canyon_map_with_diffraction_matches_sionna(sionna):
    """Sionna's radio map with diffraction=True adds first-order diffraction from the
    transmitter only: raypath's reflection map plus its diffraction-only map (Sionna's
    lossy-wedge model), adaptive k = 8 (validation/README.md: 0.46 dB against 1e8 rays)."""
    tx, center, size, cell = [0.0, 0.0, 10.0], [0.0, 0.0, 1.5], [180.0, 120.0], 2.0
    ref, _ = sionna_radio_map(sionna, "simple_street_canyon", tx, center, size, cell, 3, 1e7,
                              diffraction=True)
    grid = plane_grid([-90.0, -60.0, 90.0, 60.0], 1.5, cell)
    scene = load_scene("sionna:simple_street_canyon")
    common = dict(sub_samples=8, cell_average="adaptive", mask_buildings=False)
    ours = 0.0
    for solver in (CoverageSolver(max_num_reflections=3, **common),
                   CoverageSolver(max_num_reflections=0, max_num_diffractions=1, max_depth=1,
                                  los=False, diffraction_model="sionna", **common)):
        g = solver(scene, [tx], grid, F).path_gain_db[0]
        ours = ours + np.where(np.isfinite(g), 10 ** (g / 10), 0.0)
    both = (ours > 0) & (ref > 0)
    rmse = float(np.sqrt(np.mean((10 * np.log10(ours[both] / ref[both])) ** 2)))
    print("street canyon depth 3 + diffraction RMSE [dB]", rmse, both.mean())
    assert rmse < 1.5, rmse          # Sionna's 1e7-ray map with diffraction has ~1 dB noise
    assert both.mean() > 0.6
