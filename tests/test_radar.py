"""Through-wall radar: echoes of the shipped scene at hand-computed delays (wall, targets,
target-wall ghosts), background subtraction, quasi-monostatic coupling, tracks, pattern tables,
meshed cylinders."""

from pathlib import Path

import numpy as np
import pytest

from raypath.physics.antennas import rotation_matrix
from raypath.physics.signals import frequency_grid
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.antenna_table import read_pattern_table
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.io.wideband_io import antenna_from_spec
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.wideband import radar as rd

C = 299792458.0
SCENES = Path(__file__).resolve().parents[1] / "scenes"
N_PLASTER, N_CONCRETE = np.sqrt(2.73), np.sqrt(5.24)   # ITU-R P.2040-3 Table 3, b = 0
D_PLASTER, D_CONCRETE = 0.01, 0.2                       # scenes/radar_wall.yaml
# excess delay of one crossing of the wall at normal incidence (the ray is not deflected
# and the wall adds no path length: the extra optical path is in T's phase)
WALL_EXCESS_S = (2 * (N_PLASTER - 1) * D_PLASTER + (N_CONCRETE - 1) * D_CONCRETE) / C
STANDOFF = 0.15                                         # radar at y = -0.15 m, wall at y = 0


def peak_near(t, amp_db, tau, half_width=0.15e-9):
    """(time, level) of the largest local maximum of amp_db within tau +- half_width."""
    is_max = (amp_db > np.roll(amp_db, 1)) & (amp_db >= np.roll(amp_db, -1))
    near = np.flatnonzero(is_max & (np.abs(t - tau) <= half_width))
    assert len(near), f"no echo within {half_width * 1e9:.2f} ns of {tau * 1e9:.3f} ns"
    k = near[np.argmax(amp_db[near])]
    return t[k], amp_db[k]


@pytest.fixture(scope="module")
def shipped():
    scene = load_scene(SCENES / "radar_wall.yaml")
    ant = antenna_from_spec("radar_horn_pattern.csv", SCENES)
    radar = rd.Radar(frequency_grid(1e9, 4e9, 1024), antenna=ant, oversampling=4)
    positions = np.array([[-0.55, -STANDOFF, 1.0], [0.55, -STANDOFF, 1.0]])   # cabinet, person
    return scene, radar, rd.acquire(scene, radar, positions)


def test_shipped_bscan_has_wall_target_and_ghost_echoes_at_hand_computed_delays(shipped):
    scene, radar, scan = shipped
    amp = scan.amplitude_db()
    t = scan.t_s
    top = amp.max()
    wall_front = 2 * STANDOFF / C
    wall_back = wall_front + 2 * (2 * N_PLASTER * D_PLASTER + N_CONCRETE * D_CONCRETE) / C
    cabinet_y = 1.2                                            # front face of the metal box
    person_y = 2.2 - 0.17 * np.cos(np.pi / 18)                 # facet of the 18-gon facing -y
    cases = {
        0: {"wall front": wall_front, "wall back": wall_back,
            "cabinet": 2 * (STANDOFF + cabinet_y) / C + 2 * WALL_EXCESS_S,
            "cabinet ghost": (2 * STANDOFF + 4 * cabinet_y) / C + 2 * WALL_EXCESS_S},
        1: {"wall front": wall_front, "wall back": wall_back,
            "person": 2 * (STANDOFF + person_y) / C + 2 * WALL_EXCESS_S,
            "person ghost": (2 * STANDOFF + 4 * person_y) / C + 2 * WALL_EXCESS_S},
    }
    for pos, echoes in cases.items():
        for what, tau in echoes.items():
            t_peak, level = peak_near(t, amp[pos], tau)
            assert abs(t_peak - tau) < 0.06e-9, (pos, what, t_peak * 1e9, tau * 1e9)
            assert level > top - 70.0, (pos, what, level - top)
            # an echo, not a sidelobe: well above the response 1 ns either side
            around = amp[pos][(np.abs(t - tau) > 0.8e-9) & (np.abs(t - tau) < 1.2e-9)]
            assert level > np.max(around) + 10.0, (pos, what)


def test_ghost_is_the_target_wall_multiple(shipped):
    """The ghost echo is the path T R R R T (wall, target, back of the wall, target, wall):
    with depth 3 it disappears."""
    scene, radar, scan = shipped
    pos = np.array([[-0.55, -STANDOFF, 1.0]])
    g = radar.solver.trace(scene, pos[0], pos)
    letters = ["".join("RTD"[c - 1] for c in g.types[i, :g.num_interactions[i]])
               for i in range(g.num_paths)]
    ghost = letters.index("TRRRT")
    assert g.lengths()[ghost] == pytest.approx(2 * STANDOFF + 4 * 1.2, abs=1e-9)
    shallow = rd.Radar(radar.frequency_hz, antenna=radar.antenna, oversampling=4,
                       solver=PathSolver(3, 2, max_depth=3, surface_model="multilayer"))
    low = rd.acquire(scene, shallow, pos)
    tau = (2 * STANDOFF + 4 * 1.2) / C + 2 * WALL_EXCESS_S
    k = np.argmin(np.abs(scan.t_s - tau))
    assert scan.amplitude_db()[0, k] - low.amplitude_db()[0, k] > 20.0


def small_scene(tmp_path, box_y=1.0):
    text = f"""name: small_radar
materials:
  wall: {{layers: [[itu_concrete, 0.2]]}}
objects:
  - name: wall
    quad: [[-1.5, 0, 0], [1.5, 0, 0], [1.5, 0, 2], [-1.5, 0, 2]]
    material: wall
  - name: plate
    box: {{min: [-0.3, {box_y}, 0.5], max: [0.3, {box_y + 0.1}, 1.5]}}
    material: itu_metal
"""
    p = tmp_path / "small_radar.yaml"
    p.write_text(text)
    return load_scene(p)


def fast_radar(**kw):
    return rd.Radar(frequency_grid(1e9, 4e9, 512),
                    solver=PathSolver(3, 2, max_depth=5, surface_model="multilayer"), **kw)


def test_background_subtraction_removes_static_echoes(tmp_path):
    scene = small_scene(tmp_path)
    moved = rd.moved_scene(scene, "plate", [0.0, 0.04, 0.0])
    assert len(moved.faces.normal) == len(scene.faces.normal)
    assert moved.content_hash != scene.content_hash
    radar = fast_radar(antenna=antenna_from_spec("tr38901", None))
    positions = rd.track_positions([-0.1, -0.15, 1.0], [0.1, -0.15, 1.0], 0.1)
    a, b = rd.acquire(scene, radar, positions), rd.acquire(moved, radar, positions)
    diff = rd.subtract(b, a)
    wall = np.argmin(np.abs(a.t_s - 2 * STANDOFF / C))
    # the wall's echo is the same in both: it cancels (what is left is the tails of the
    # target echoes); the target's echo stays
    assert np.all(np.abs(diff.r[:, wall]) < 1e-3 * np.abs(a.r[:, wall]))
    tau = 2 * (STANDOFF + 1.0) / C + 2 * (N_CONCRETE - 1) * D_CONCRETE / C
    target = np.argmin(np.abs(a.t_s - tau))
    assert np.all(np.abs(a.r[:, target]) > 30 * np.abs(a.r[:, target + 10]))   # an echo
    assert np.all(np.abs(diff.r[:, target]) > 0.3 * np.abs(a.r[:, target]))
    with pytest.raises(RaypathError, match="same radar positions"):
        rd.subtract(b, rd.acquire(scene, radar, positions[:2]))
    with pytest.raises(RaypathError, match="no object"):
        rd.moved_scene(scene, "sofa", [0, 0, 0.1])


def test_bscan_to_dict_and_save(tmp_path):
    import json

    scene = small_scene(tmp_path)
    positions = rd.track_positions([-0.1, -0.15, 1.0], [0.1, -0.15, 1.0], 0.1)
    scan = rd.acquire(scene, fast_radar(), positions)
    doc = json.loads(json.dumps(scan.to_dict(), allow_nan=False))
    assert np.array(doc["r"]["re"]).shape == scan.r.shape
    with np.load(scan.save(tmp_path / "scan.npz")) as z:
        np.testing.assert_array_equal(z["r"], scan.r)
    folder = scan.save(tmp_path / "scan")
    assert {p.name for p in folder.iterdir()} == {"bscan.npz", "bscan.png"}


def test_quasi_monostatic_radar_sees_the_direct_coupling(tmp_path):
    scene = small_scene(tmp_path)
    radar = fast_radar(baseline_m=0.1)
    positions = rd.track_positions([-0.1, -0.15, 1.0], [0.1, -0.15, 1.0], 0.1)
    tx, rx = radar.antennas(positions[1], np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(tx, [-0.05, -0.15, 1.0])
    np.testing.assert_allclose(rx, [0.05, -0.15, 1.0])
    scan = rd.acquire(scene, radar, positions)
    mono = rd.acquire(scene, fast_radar(), positions)
    direct = np.argmin(np.abs(scan.t_s - 0.1 / C))
    assert np.all(scan.amplitude_db()[:, direct] > mono.amplitude_db()[:, direct] + 20)
    assert np.all(scan.num_paths == mono.num_paths + 1)        # + the LOS coupling path


def test_track_positions_and_orientation():
    p = rd.track_positions([0, 0, 1], [1, 0, 1], 0.25)
    np.testing.assert_allclose(p[:, 0], [0, 0.25, 0.5, 0.75, 1.0])
    assert len(rd.track_positions([0, 0, 1], [1, 0, 1], 0.3)) == 4
    assert len(rd.track_positions([0, 0, 1], [0, 0, 1], 0.3)) == 1
    for b in ([0, 1, 0], [1, 1, 0], [0.2, -0.5, 0.7]):
        u = np.asarray(b, float) / np.linalg.norm(b)
        np.testing.assert_allclose(rotation_matrix(rd.boresight_orientation(b)) @ [1, 0, 0], u,
                                   atol=1e-12)
    with pytest.raises(RaypathError, match="step"):
        rd.track_positions([0, 0, 1], [1, 0, 1], 0.0)
    with pytest.raises(RaypathError, match="positions"):
        rd.track_positions([0, 0, 1], [1e6, 0, 1], 1e-3)
    with pytest.raises(RaypathError, match="finite"):
        rd.track_positions([0, np.nan, 1], [1, 0, 1], 0.1)
    with pytest.raises(RaypathError, match="boresight"):
        rd.boresight_orientation([0, 0, 0])
    with pytest.raises(RaypathError, match="baseline"):
        rd.Radar(frequency_grid(1e9, 2e9, 8), baseline_m=-1.0)
    with pytest.raises(RaypathError, match="2 frequencies"):
        rd.Radar(np.array([1e9]))


def test_pattern_table_reader(tmp_path):
    table = read_pattern_table(SCENES / "radar_horn_pattern.csv")
    c_t, c_p = table(np.array([np.pi / 2, np.pi / 2, np.pi]), np.array([0.0, np.pi, 0.0]))
    np.testing.assert_allclose(20 * np.log10(np.abs(c_t)), [10.0, -25.0, -25.0], atol=1e-9)
    assert 20 * np.log10(abs(c_p[0])) == pytest.approx(-20.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("theta_deg,phi_deg,gain_theta_dbi\n0,0,1\n")
    with pytest.raises(RaypathError, match="lacks columns"):
        read_pattern_table(bad)
    bad.write_text("theta_deg,phi_deg,gain_theta_dbi,gain_phi_dbi\n0,0,1,1\n90,0,1,1\n0,90,1,1\n")
    with pytest.raises(RaypathError, match="full theta x phi grid"):
        read_pattern_table(bad)
    with pytest.raises(RaypathError, match="not found"):
        read_pattern_table(tmp_path / "none.csv")
    with pytest.raises(RaypathError, match="neither a pattern"):
        antenna_from_spec("horn9000", tmp_path)


def test_cylinder_is_a_closed_prism(tmp_path):
    p = tmp_path / "pillar.yaml"
    p.write_text("objects:\n  - name: pillar\n    cylinder: {centre: [1, 2], radius: 0.5, "
                 "z: [0, 3], segments: 12}\n    material: itu_concrete\n")
    scene = load_scene(p)
    assert len(scene.faces.normal) == 14                       # 12 sides + 2 caps
    assert np.all(scene.triangle_closed)
    r = np.hypot(scene.vertices[:, 0] - 1, scene.vertices[:, 1] - 2)
    np.testing.assert_allclose(r, 0.5)
    side = np.abs(scene.faces.normal[:, 2]) < 0.5
    centre = np.array([1.0, 2.0, 1.5])
    # every side faces outward
    assert np.all(np.einsum("ij,ij->i", scene.faces.normal[side],
                            scene.faces.normal[side] * 0.5 + centre - centre) > 0)
    p.write_text("objects:\n  - name: pillar\n    cylinder: {centre: [1, 2], radius: -1, z: [0, 3]}\n")
    with pytest.raises(Exception, match="radius"):
        load_scene(p)
