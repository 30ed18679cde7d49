"""Diffraction test cases shared by tests/ and validation/: PEC screens and half-planes,
the two-screen scene, fields summed over paths, and the double knife-edge sweep against
the Fresnel-Kirchhoff reference (:mod:`references.knife_edge`).
"""

from __future__ import annotations


import numpy as np

from raypath.physics.antennas import Antenna
from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial
from raypath.simulator.interactions import InteractionType
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.scene.devices import Receivers, Transmitter
from raypath.simulator.scene.model import MeshObject, build_scene
from references.knife_edge import fresnel_kirchhoff_double


PEC = ConstantMaterial(name="pec", relative_permittivity=1.0, conductivity_s_per_m=1e18)


def quad(corners):
    return np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]])


def field(ps, keep=None):
    """Sum of a exp(-j 2 pi f tau) per receiver over the paths ``keep`` (all by default)."""
    u = np.zeros(len(ps.receivers), complex)
    idx = np.arange(ps.num_paths) if keep is None else np.flatnonzero(keep)
    np.add.at(u, ps.rx[idx], ps.a[idx] * np.exp(-2j * np.pi * ps.frequency_hz * ps.delay_s[idx]))
    return u


def on_edges(ps, wedge_ids):
    """Paths whose diffractions are all on ``wedge_ids``."""
    mask = ps.interaction_mask & (ps.types == InteractionType.DIFFRACTION)
    return ~np.any(mask & ~np.isin(ps.primitives, wedge_ids), axis=1)


# --------------------------------------------------------------------- two screens
def two_screens(d=100.0, heights=(3.0, 2.0), width=300.0, bottom=-60.0):
    objs = []
    for i, h in enumerate(heights):
        x = d * (i + 1)
        objs.append(MeshObject(f"screen{i}", *quad([[x, -width, bottom], [x, width, bottom],
                                                    [x, width, h], [x, -width, h]]), PEC))
    scene = build_scene("two_screens", objs)
    w = scene.wedges
    top = np.flatnonzero(np.isclose(w.start[:, 2], heights[0]) & np.isclose(w.end[:, 2], heights[0])
                         | np.isclose(w.start[:, 2], heights[1]) & np.isclose(w.end[:, 2], heights[1]))
    return scene, top


def two_screens_dd_sweep(pol="H", frequency_hz=30e9, heights_rx=np.linspace(-3.0, 3.0, 7)):
    """(h_rx, UTD DD field [dB], Fresnel-Kirchhoff [dB]) rows behind two PEC screens."""
    d, (h1, h2) = 100.0, (3.0, 2.0)
    scene, top = two_screens(d, (h1, h2))
    lam = SPEED_OF_LIGHT / frequency_hz
    rx = np.stack([np.full(len(heights_rx), 3 * d), np.zeros(len(heights_rx)), heights_rx], 1)
    ant = Antenna("iso", pol)
    ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(
        scene, Transmitter((0.0, 0.0, 0.0), antenna=ant), Receivers(rx, antenna=ant), frequency_hz)
    u = field(ps, on_edges(ps, top))
    free = lam / (4 * np.pi * np.linalg.norm(rx, axis=1))
    rows = []
    for j, h in enumerate(heights_rx):
        ref = fresnel_kirchhoff_double(lam, d, d, d, h1, h2, h)
        rows.append((float(h), float(20 * np.log10(abs(u[j]) / free[j])), float(20 * np.log10(abs(ref)))))
    return rows
