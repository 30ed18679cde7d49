"""Stiff and extreme cases the test suite exercises, with what the engine does on them now.

Run ``python validation/stiff_cases.py`` from the repository root (about a minute on two
cores). For every case it runs one small computation, prints a markdown table

    | case | tests | observed | verdict |

and writes ``validation/out/stiff_cases.json``: a list of dicts with keys ``case`` (name),
``tests`` (the pytest node ids that cover it, ``tests/test_x.py::test_name``; the script
checks that each exists), ``observed`` (the value found, with its error against the
stated reference, or the exact error message) and ``verdict``:

``"error bound"``
    finite, and compared with an independent reference (closed form, exact solution,
    a bound); ``observed`` gives the error.
``"finite"``
    finite (or a definite empty result) where no reference value applies.
``"clear error"``
    refused with a :class:`RaypathError` (or the named error), ``observed`` is its message.

``rows()`` returns the same list without printing or writing anything, so another script
can import this module (importing it runs nothing).
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

F = 3.5e9
VERDICTS = ("finite", "error bound", "clear error")


def _c():
    from raypath.physics.materials import SPEED_OF_LIGHT
    return SPEED_OF_LIGHT


def _plates(corners, material="itu_concrete", thickness=0.1):
    from raypath.physics.materials import get_material
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import quad_mesh

    objs = [MeshObject(f"p{k}", *quad_mesh(np.asarray(c, float)),
                       get_material(material, thickness_m=thickness))
            for k, c in enumerate(corners)]
    return build_scene("plates", objs)


def _ground(size, z=0.0, **kw):
    s = size
    return _plates([[[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]]], **kw)


def _box_room(lo, hi, material="itu_metal"):
    from raypath.physics.materials import get_material
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import box_mesh

    v, t = box_mesh(np.asarray(lo, float), np.asarray(hi, float), inward=True)
    return build_scene("box", [MeshObject("box", v, t, get_material(material), inward=True)])


def _error_message(fn: Callable[[], object]) -> str:
    from raypath.simulator.errors import RaypathError

    try:
        fn()
    except (RaypathError, ValueError) as err:
        return f"{type(err).__name__}: {err}"
    raise AssertionError("expected an error, the call succeeded")


# ----------------------------------------------------------------------------- cases
def grazing_89_99():
    from raypath.physics.materials import get_material
    from raypath.physics.multilayer import sionna_slab_coefficients
    from raypath.simulator.paths.solver import PathSolver

    theta, h = np.deg2rad(89.99), 1.0
    ps = PathSolver(1)(_ground(1e4), [0, 0, h], [[2 * h * np.tan(theta), 0, h]], F)
    r = int(np.flatnonzero(ps.num_interactions == 1)[0])
    c = sionna_slab_coefficients(get_material("itu_concrete").eta(F), 0.1, F, theta).r_tm
    ref = _c() / F / (4 * np.pi * ps.length_m[r]) * c
    err = abs(ps.a[r] - ref) / abs(ref)
    return (f"R path over concrete at 89.99 deg: r_TM = {c.real:+.5f}{c.imag:+.5f}j, "
            f"|a - slab closed form| / |a| = {err:.1e}", "error bound")


def grazing_exactly_90():
    from raypath.physics.materials import LayerStack, get_material
    from raypath.physics.multilayer import stack_coefficients

    wall = LayerStack("wall", ((get_material("itu_plasterboard"), 0.013),
                               (get_material("itu_brick"), 0.1),
                               (get_material("itu_plasterboard"), 0.013)))
    c = stack_coefficients(wall, np.array([1e9, 28e9]), np.pi / 2)
    exact = bool(np.all(c.r_te == -1) and np.all(c.r_tm == -1) and np.all(c.t_te == 0)
                 and np.all(c.t_tm == 0))
    return (f"3-layer wall at exactly 90 deg: R_TE = R_TM = -1, T = 0 exactly: {exact}",
            "error bound" if exact else "finite")


@lru_cache(maxsize=1)
def _half_plane():
    from raypath.physics.antennas import Antenna
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.devices import Receivers, Transmitter
    from raypath.simulator.scene.model import MeshObject, build_scene

    from references import wedge_exact
    from references.diffraction_cases import PEC, field, on_edges, quad

    f = 3e9
    lam = _c() / f
    k = 2 * np.pi / lam
    size = 4 * lam
    scene = build_scene("half_plane", [MeshObject("screen", *quad(
        [[0, 0, -size], [size, 0, -size], [size, 0, size], [0, 0, size]]), PEC)])
    phi_p = np.deg2rad(60.0)
    far = 1.3e8 * lam
    tx = far * np.array([np.cos(phi_p), np.sin(phi_p), 0.0])
    rho = 2 * lam
    phis = np.array([np.pi + phi_p, np.pi - phi_p, np.pi + phi_p + 1e-9, np.pi - phi_p - 1e-9])
    rx = np.stack([rho * np.cos(phis), rho * np.sin(phis), np.zeros(4)], axis=1)
    solver = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model="pec")
    ps = solver(scene, Transmitter(tuple(tx), antenna=Antenna("iso", "V")),
                Receivers(rx, antenna=Antenna("iso", "V")), f)
    w = scene.wedges
    z_edge = np.flatnonzero((np.abs(w.start[:, :2]).max(axis=1) < 1e-9)
                            & (np.abs(w.end[:, :2]).max(axis=1) < 1e-9))
    u = field(ps, on_edges(ps, z_edge)) / (lam / (4 * np.pi * far) * np.exp(-1j * k * far))
    exact = wedge_exact.sommerfeld_half_plane(k, rho, phis, phi_p, "soft")
    return np.abs(u - exact) / np.abs(exact)


def shadow_boundary():
    e = _half_plane()
    return (f"PEC half-plane, receiver on the incident shadow boundary (and 1e-9 rad off): "
            f"|u - Sommerfeld| / |u| = {max(e[0], e[2]):.1e}", "error bound")


def reflection_boundary():
    e = _half_plane()
    return (f"PEC half-plane, receiver on the reflection boundary (and 1e-9 rad off): "
            f"|u - Sommerfeld| / |u| = {max(e[1], e[3]):.1e}", "error bound")


def _lossy_wedge_scene():
    from raypath.physics.materials import ConstantMaterial
    from raypath.simulator.scene.model import MeshObject, build_scene

    from references.diffraction_cases import quad

    m = ConstantMaterial(name="lossy", relative_permittivity=5.0, conductivity_s_per_m=0.1)
    a = quad([[0, 0, -20], [0, -20, -20], [0, -20, 20], [0, 0, 20]])
    b = quad([[0, 0, -20], [0, 0, 20], [20, 0, 20], [20, 0, -20]])
    return build_scene("lossy_wedge", [MeshObject("a", *a, m), MeshObject("b", *b, m)])


def lossy_wedge_boundaries():
    from raypath.simulator.paths.solver import PathSolver

    from references.diffraction_cases import field

    scene = _lossy_wedge_scene()
    src = np.array([6.0, 3.0, 0.4])
    phi_src = np.arctan2(src[1], src[0])
    worst = 0.0
    for b in (phi_src + np.pi, np.pi - phi_src):            # ISB, RSB of the y = 0 face
        ang = b + 1e-8 * np.array([-3.0, -1.0, 1.0, 3.0])
        rx = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.ones(4)], axis=1)
        ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1)(scene, src, rx, F)
        u = field(ps)
        worst = max(worst, float(np.abs(np.diff(u, 2)).max() / np.abs(u).max()))
    return (f"Luebbers lossy wedge, 4 receivers straddling ISB and RSB by 1e-8 rad: largest "
            f"second difference of the total field / |u| = {worst:.1e} (a jump would be ~1)",
            "error bound")


def along_the_edge():
    from raypath.simulator.interactions import InteractionType
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.model import MeshObject, build_scene

    from references.diffraction_cases import PEC, quad

    scene = build_scene("half_plane", [MeshObject("screen", *quad(
        [[0, 0, -10], [10, 0, -10], [10, 0, 10], [0, 0, 10]]), PEC)])
    out = []
    for beta0 in (1e-6, 1e-8):
        off = 9.0 * np.tan(beta0) / np.sqrt(2.0)
        ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1)(
            scene, [-off, off, 9.0], [[-off, -off, -9.0]], F)
        assert np.all(np.isfinite(ps.a))
        d = ps.types == InteractionType.DIFFRACTION
        amp = np.abs(ps.a[np.any(d, axis=1)])
        out.append(f"beta0 = {beta0:g} rad: {int(np.any(d, axis=1).sum())} D path(s)"
                   + (f", |a_D| = {amp.max():.2e}" if len(amp) else ""))
    return "; ".join(out) + " (finite; below 1e-9 of the scene off the edge line no D path)", \
        "finite"


def almost_flat_wedge():
    from raypath.physics.materials import ConstantMaterial
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.model import MeshObject, build_scene

    from references.diffraction_cases import field, quad

    m = ConstantMaterial(name="lossy", relative_permittivity=5.0, conductivity_s_per_m=0.1)
    tilt = np.deg2rad(0.1)
    far = 10 * np.array([np.cos(tilt), -np.sin(tilt)])
    scene = build_scene("flat", [
        MeshObject("a", *quad([[0, 0, -10], [-10, 0, -10], [-10, 0, 10], [0, 0, 10]]), m),
        MeshObject("b", *quad([[0, 0, -10], [0, 0, 10], [far[0], far[1], 10],
                               [far[0], far[1], -10]]), m)])
    a_src = np.pi - np.deg2rad(0.05)
    src = 4.0 * np.array([np.cos(a_src), np.sin(a_src), 0.0])
    ang = (a_src - np.pi) + 1e-8 * np.array([-3.0, -1.0, 1.0, 3.0])
    rx = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.zeros(4)], axis=1)
    ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1)(scene, src, rx, F)
    u = field(ps)
    jump = float(np.abs(np.diff(u, 2)).max() / np.abs(u).max())
    return (f"n = {scene.wedges.n.min():.5f}, across the 0.1-deg ISB: finite, second "
            f"difference / |u| = {jump:.1e}", "error bound")


def tunnel_caustic():
    from raypath.physics.materials import ConstantMaterial
    from raypath.simulator.tunnel.solver import TunnelSolver
    from raypath.visibility.tunnel_geometry import (
        CircularProfile,
        StraightSection,
        build_tunnel,
    )

    rock = ConstantMaterial(name="rock", relative_permittivity=5.0, conductivity_s_per_m=0.01)
    tun = build_tunnel(CircularProfile(2.0), [StraightSection(100.0)],
                       {"walls": rock, "floor": rock, "ceiling": rock})
    zc = tun.profile.axis_height
    p = TunnelSolver(max_reflections=1, rays=20000, cone_half_angle_deg=90)(
        tun, np.array([10.0, 0.0, zc]), np.array([[30.0, 1e-2, zc]]))
    a = p.coefficients(9e8, "V")
    flagged = p.caustic_flags(9e8)
    lam = _c() / 9e8
    cap = lam / (4 * np.pi * np.sqrt(lam * p.length_m[flagged]))
    return (f"receiver 1 cm off the axis focus of a circular tunnel: {int(flagged.sum())} "
            f"caustic paths flagged, all finite, |a| / diffraction-limited cap = "
            f"{np.max(np.abs(a[flagged]) / cap):.3f} (<= 1)", "error bound")


def thick_lossy_layer():
    from raypath.physics.materials import ConstantMaterial
    from raypath.physics.multilayer import fresnel_coefficients, stack_coefficients

    lossy = ConstantMaterial("lossy", 1.0, relative_permittivity=5.0, conductivity_s_per_m=10.0)
    f, th = 60e9, np.deg2rad(np.array([0.0, 60.0, 89.9]))
    c = stack_coefficients(lossy, f, th)
    half = fresnel_coefficients(lossy.eta(f), th)
    d_r = max(np.abs(c.r_te - half.r_te).max(), np.abs(c.r_tm - half.r_tm).max())
    return (f"1 m of 10 S/m at 60 GHz: |T| = {np.abs(c.t_te).max():.1e} (underflow, true "
            f"value below -6000 dB), |R - half-space Fresnel| = {d_r:.1e}", "error bound")


def thin_metal_grazing():
    from raypath.physics.materials import get_material
    from raypath.physics.multilayer import stack_coefficients

    c = stack_coefficients(get_material("itu_metal").with_thickness(1e-3), 28e9,
                           np.deg2rad(89.9))
    return (f"1 mm metal, 28 GHz, 89.9 deg: |r_TE + 1| = {abs(c.r_te + 1):.1e}, "
            f"|r_TM| = {abs(c.r_tm):.3f}, |t_TE| = {abs(c.t_te):.1e}", "finite")


def thousand_layers():
    from raypath.physics.multilayer import multilayer_coefficients

    rng = np.random.default_rng(5)
    n = 1000
    etas = np.where(np.arange(n) % 2 == 0, 2.0, 4.5).astype(complex)
    ds = rng.uniform(0.5e-3, 1.5e-3, n)
    c = multilayer_coefficients(etas, ds, 10e9, np.deg2rad(np.array([0.0, 70.0, 89.9])))
    err = max(np.abs(np.abs(c.r_te) ** 2 + np.abs(c.t_te) ** 2 - 1).max(),
              np.abs(np.abs(c.r_tm) ** 2 + np.abs(c.t_tm) ** 2 - 1).max())
    return f"1000 lossless layers at 10 GHz: | |R|^2 + |T|^2 - 1 | = {err:.1e}", "error bound"


def slit_visibility():
    from raypath.visibility.exact import Status, VisibilityScene, pair_visibility

    from references.visibility_scenes import slit

    v = pair_visibility(VisibilityScene(slit(1e-4)), 0, -1, 1, -1)
    p, q = v.witness
    t = -p[1] / (q[1] - p[1])
    z = (p + t * (q - p))[2]
    return (f"plates behind a 0.1 mm slit: {Status(v.status).name}, {v.cells} line-space "
            f"cells, witness crosses the slit {abs(z - 0.3137):.1e} m from its centre "
            f"(half-width 5e-5)", "error bound")


def nearly_coplanar_visibility():
    from raypath.visibility.exact import Status, VisibilityScene, pair_visibility

    from references.visibility_scenes import nearly_coplanar

    vs = VisibilityScene(nearly_coplanar(1e-6))
    coplanar = Status(pair_visibility(vs, 0, 1, 2, 1).status).name
    tilted = Status(pair_visibility(vs, 0, 1, 1, 1).status).name
    return f"coplanar plates: {coplanar}; tilted by 1e-6 rad: {tilted}", "finite"


def seam_vertex_reflection():
    from raypath.simulator.paths.solver import PathSolver

    scene = _plates([[[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]]])
    out = []
    for px, py in ((0.0, 0.0), (0.5, 0.5), (0.5, 0.0)):
        ps = PathSolver(1)(scene, [px - 0.3, py + 0.1, 1.0], [[px + 0.3, py - 0.1, 1.0]], F)
        r = np.flatnonzero(ps.num_interactions == 1)
        err = np.abs(ps.vertices[r[0], 0] - [px, py, 0]).max() if len(r) else np.nan
        out.append(f"{len(r)} (vertex error {err:.0e})")
    return ("reflection on the diagonal seam, a corner, an edge of one face: "
            + ", ".join(out) + " reflection(s)", "error bound")


def grazing_along_an_edge():
    from raypath.simulator.paths.solver import PathSolver

    scene = _plates([[[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]]])
    ps = PathSolver(2)(scene, [-1.0, 0.5, 0.0], [[1.0, 0.5, 0.0]], F)
    return (f"devices in the plane of a face, ray along its edge: {ps.num_paths} path(s), "
            f"interactions {ps.num_interactions.tolist()}, finite: "
            f"{bool(np.all(np.isfinite(ps.a)))}", "finite")


def receiver_on_a_face():
    from raypath.simulator.paths.solver import PathSolver

    scene = _box_room([-5, -5, 0], [5, 5, 5], "itu_concrete")
    ps = PathSolver(2)(scene, [1.0, -1.0, 2.0], [[2.0, 3.0, 0.0]], F)
    on_floor = [(i, k) for i in range(ps.num_paths) for k in range(ps.num_interactions[i])
                if abs(ps.vertices[i, k, 2]) < 1e-12
                and np.allclose(ps.vertices[i, k], [2.0, 3.0, 0.0], atol=1e-9)]
    return (f"receiver on the floor of a room: {ps.num_paths} finite paths, "
            f"{len(on_floor)} reflection(s) at the receiver itself", "finite")


def coincident_devices():
    from raypath.simulator.paths.solver import PathSolver

    scene = _box_room([-5, -5, 0], [5, 5, 5])
    p = [1.0, -1.0, 2.0]
    ps = PathSolver(2)(scene, p, [p], F)
    return (f"transmitter = receiver in a metal box: {ps.num_paths} paths, no zero-length "
            f"LOS ({int(np.sum(ps.num_interactions == 0))}), finite: "
            f"{bool(np.all(np.isfinite(ps.a)))}", "finite")


def extreme_frequencies():
    from raypath.simulator.paths.solver import PathSolver

    scene = _plates([[[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]],
                     [[2, -5, 0], [2, 5, 0], [2, 5, 3], [2, -5, 3]]], material="itu_brick")
    out = []
    for f in (1e8, 30e6, 1e11, 3e11):
        ps = PathSolver(2, 1)(scene, [-1.0, 0.2, 1.5], [[1.5, -0.3, 1.0]], f)
        fs = _c() / f / (4 * np.pi * ps.length_m)
        rt = ps.num_interactions > 0
        assert np.all(np.isfinite(ps.a)) and rt.any()
        ratio = float(np.max(np.abs(ps.a[rt]) / fs[rt]))
        out.append(f"{f:.0e} Hz: {ps.num_paths} paths, max |a| / (lambda/4 pi L) of R/T paths "
                   f"{ratio:.3f}, {len(ps.metadata['warnings'])} validity warning(s)")
    return "; ".join(out) + " (bound: 1)", "error bound"


def far_receiver():
    from raypath.physics.antennas import Antenna
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.devices import Receivers, Transmitter

    h1, h2, d = 5.0, 2.0, 20_000.0
    ant = Antenna("iso", "H")
    ps = PathSolver(1)(_ground(1e5, material="itu_metal"), Transmitter((0, 0, h1), antenna=ant),
                       Receivers(np.array([[d, 0, h2]]), antenna=ant), F)
    total = abs(np.sum(ps.a * np.exp(-2j * np.pi * F * ps.delay_s)))
    return (f"two-ray over metal at 20 km: |H| / (h1 h2 / d^2) - 1 = "
            f"{total / (h1 * h2 / d ** 2) - 1:.1e}", "error bound")


def tiny_and_huge_scenes():
    from raypath.simulator.paths.solver import PathSolver

    def corner(s):
        h = s / 2
        return _plates([[[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]],
                        [[-h, h, 0], [h, h, 0], [h, h, h], [-h, h, h]]], material="itu_metal")
    tx, rx = np.array([-0.2, -0.1, 0.3]), np.array([[0.25, 0.2, 0.2]])
    ref = np.sort(PathSolver(2)(corner(1.0), tx, rx, 3e9).length_m)
    out = []
    for size in (1e-3, 1e5):
        ps = PathSolver(2)(corner(size), tx * size, rx * size, 3e8 / size * 10)
        err = np.abs(np.sort(ps.length_m) / size - ref).max() / ref.max()
        out.append(f"{size:g} m: {ps.num_paths} paths, scaled lengths within {err:.0e}")
    return "; ".join(out), "error bound"


def tiny_optical_receiver():
    from raypath.physics.materials import get_material
    from raypath.physics.optics import LambertianSource, Receiver
    from raypath.simulator.optical.montecarlo import trace_receiver
    from raypath.simulator.optical.setup import make_grid, prepare
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import box_mesh

    objs = []
    for side, rho in (("west", 0.8), ("east", 0.8), ("south", 0.8), ("north", 0.8),
                      ("floor", 0.3), ("ceiling", 0.8)):
        v, t = box_mesh(np.zeros(3), np.array([5.0, 5.0, 3.0]), sides=[side], inward=True)
        objs.append(MeshObject(side, v, t, get_material("itu_concrete"), reflectance=rho,
                               inward=True))
    room = build_scene("room", objs)
    src = LambertianSource("led", [2.5, 2.5, 3.0], [0, 0, -1], 1.0, 1.0)
    rx = Receiver("pd", position=[0.5, 1.0, 0.0], normal=[0, 0, 1], area_m2=1e-4, fov_deg=0.5)
    grid = make_grid(room, [src], [rx], 0.2e-9, 2)
    res = trace_receiver(prepare(room, [src], [rx]), 20_000, 2, grid, seed=23)
    p, s = res.power_w[0, 0], res.power_stderr_w[0, 0]
    return (f"1 cm^2 photodiode with a 0.5-deg field of view: LOS {p[0]:.1e} W, first "
            f"bounce {p[1]:.1e} W, second {p[2]:.2e} +- {s[2]:.1e} W (Monte-Carlo stderr)",
            "error bound")


def _room_image_counts(k_max):
    c = lambda k: 1 if k == 0 else 2
    return [sum(c(kx) * c(ky) * c(k - kx - ky) for kx in range(k + 1) for ky in range(k + 1 - kx))
            for k in range(k_max + 1)]


def high_order_room():
    from raypath.simulator.paths.solver import PathSolver

    scene = _box_room([-5, -5, 0], [5, 5, 5])
    ps = PathSolver(6)(scene, [1.13, -0.71, 2.29], [[-2.37, 3.41, 1.53]], F)
    got = np.bincount(ps.num_interactions).tolist()
    ref = _room_image_counts(6)
    return (f"closed metal box, 6 reflections: paths per order {got}, closed-form image "
            f"counts {ref}: {'equal' if got == ref else 'DIFFERENT'}", "error bound")


def high_order_tunnel():
    from raypath.physics.materials import get_material
    from raypath.simulator.tunnel.solver import TunnelSolver
    from raypath.visibility.tunnel_geometry import (
        RectangularProfile,
        StraightSection,
        build_tunnel,
    )

    tun = build_tunnel(RectangularProfile(4, 3), [StraightSection(1000.0)],
                       {r: get_material("itu_concrete") for r in ("walls", "floor", "ceiling")})
    p = TunnelSolver(max_reflections=30, rays=20000, cone_half_angle_deg=8)(
        tun, np.array([2.0, 0.0, 1.5]), np.array([[999.0, 0.0, 1.5]]))
    a = p.coefficients(2.4e9, "V")
    return (f"straight concrete tunnel, 1 km, up to 30 grazing reflections: {p.num_paths} "
            f"paths, highest order {int(p.num_interactions.max())}, all finite: "
            f"{bool(np.all(np.isfinite(a)))}", "finite")


def inside_a_building():
    from raypath.simulator.paths.solver import PathSolver

    from references.scene_builders import street_scene

    scene = street_scene()
    inside = np.array([[-13.75, 13.75, 1.5], [-13.75, 13.583333333333334, 1.5], [0.0, 9.0, 6.0]])
    ps = PathSolver(2)(scene, [-20.0, -1.0, 6.0], inside, F)
    warn = [w for w in ps.metadata["warnings"] if "inside" in w]
    return (f"3 receivers inside a closed block, reflections only: {ps.num_paths} paths "
            f"(the ground reflection on the wall foot does not slip in)"
            + (f"; warning: {warn[0]}" if warn else ""), "finite")


def pole_los():
    from raypath.simulator.paths.solver import PathSolver

    ps = PathSolver(0)(_ground(1.0, z=-50.0), [0.0, 0.0, 1.0], [[0.0, 0.0, 11.0]], F)
    ref = -_c() / F / (4 * np.pi * 10.0)
    return (f"LOS along +z (pole of the antenna basis): a = {ps.a[0].real:.4e}, "
            f"|a / (-lambda/4 pi d) - 1| = {abs(ps.a[0] / ref - 1):.0e}", "error bound")


def dd_nearly_in_line():
    from raypath.physics.antennas import Antenna
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.devices import Receivers, Transmitter

    from references.diffraction_cases import field, on_edges, two_screens
    from references.knife_edge import fresnel_kirchhoff_double

    d, (h1, h2) = 100.0, (3.0, 2.0)
    scene, top = two_screens(d, (h1, h2))
    z_line = h1 + (h1 - h2)                   # the source height in line with both edges
    ant = Antenna("iso", "H")
    rx = np.array([[3 * d, 0.0, 0.0]])
    worst = 0.0
    f = 30e9
    lam = _c() / f
    for dz in (-0.3, -0.003, 0.003, 0.3):
        zs = z_line + dz
        ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(
            scene, Transmitter((0.0, 0.0, zs), antenna=ant), Receivers(rx, antenna=ant), f)
        u = field(ps, on_edges(ps, top))[0]
        free = lam / (4 * np.pi * np.linalg.norm(rx[0] - [0, 0, zs]))
        ref = fresnel_kirchhoff_double(lam, d, d, d, h1 - zs, h2 - zs, -zs)
        worst = max(worst, abs(20 * np.log10(abs(u) / free / abs(ref))))
    return (f"two PEC screens, source 3 mm to 0.3 m off the line through both edges, 30 GHz: "
            f"DD + slope + single-edge paths within {worst:.2f} dB of Fresnel-Kirchhoff",
            "error bound")


def lossy_wedge_reciprocity():
    from raypath.physics.materials import ConstantMaterial
    from raypath.simulator.interactions import InteractionType
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import box_mesh

    m = ConstantMaterial(name="lossy", relative_permittivity=5.0, conductivity_s_per_m=0.1)
    scene = build_scene("wedge", [MeshObject("block", *box_mesh(np.array([0.0, 0.0, -20.0]),
                                                                 np.array([20.0, 20.0, 20.0])), m)])
    a, b = np.array([-3.0, 8.0, 0.4]), np.array([8.0, -2.0, 1.1])
    out = []
    for model in ("pec", "luebbers", "holm", "sionna"):
        s = PathSolver(0, 0, 1, max_num_diffractions=1, diffraction_model=model)
        fw, bw = s(scene, a, [b], F), s(scene, b, [a], F)
        d_f = np.any(fw.types == InteractionType.DIFFRACTION, axis=1)
        d_b = np.any(bw.types == InteractionType.DIFFRACTION, axis=1)
        x, y = np.abs(fw.a[d_f][0]), np.abs(bw.a[d_b][0])
        out.append(f"{model} {abs(x - y) / x:.0e}")
    return ("single diffraction at a lossy 90-deg wedge, | |a_fwd| - |a_bwd| | / |a_fwd|: "
            + ", ".join(out) + " (heuristics weight by one end's angles)", "error bound")


def skew_dd_reciprocity():
    from raypath.physics.materials import get_material
    from raypath.simulator.interactions import InteractionType
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import box_mesh, quad_mesh

    objs = [MeshObject("g", *quad_mesh(np.array([[-60.0, -60, 0], [60, -60, 0], [60, 60, 0],
                                                  [-60, 60, 0]])), get_material("itu_concrete"))]
    for i, (lo, hi) in enumerate((([-30, 5, 0], [-5, 20, 15]), ([0, -25, 0], [20, -6, 10]),
                                  ([10, 8, 0], [30, 25, 20]))):
        objs.append(MeshObject(f"b{i}", *box_mesh(np.array(lo, float), np.array(hi, float)),
                               get_material("itu_brick")))
    scene = build_scene("street", objs)
    a, b = np.array([-20.0, 0.0, 6.0]), np.array([25.0, 1.0, 1.5])
    s = PathSolver(0, 0, 2, max_num_diffractions=2, diffraction_model="pec")
    fw, bw = s(scene, a, [b], F), s(scene, b, [a], F)

    def key(ps, i, rev=False):
        k = tuple(ps.primitives[i, :ps.num_interactions[i]].tolist())
        return k[::-1] if rev else k
    back = {key(bw, j, True): j for j in range(bw.num_paths)}
    fs = _c() / F / (4 * np.pi * fw.length_m)
    two = np.sum(fw.types == InteractionType.DIFFRACTION, axis=1) == 2
    err = [abs(abs(fw.a[i]) - abs(bw.a[back[key(fw, i)]])) / fs[i] for i in np.flatnonzero(two)]
    return (f"PEC DD paths on block edges ({int(two.sum())}): largest | |a_fwd| - |a_bwd| | / "
            f"(lambda/4 pi L) = {max(err):.1e} (the transition functions' L at skew edges is "
            f"not swapped by reversal; spreading reciprocal)", "error bound")


def grazing_contact_along_a_wall():
    from raypath.physics.materials import get_material
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.model import MeshObject, build_scene
    from raypath.simulator.scene.shapes import box_mesh, quad_mesh

    y = 2.56940543
    ground = np.array([[-60.0, -60, 0], [60, -60, 0], [60, 60, 0], [-60, 60, 0]])
    scene = build_scene("street", [
        MeshObject("ground", *quad_mesh(ground), get_material("itu_concrete")),
        MeshObject("block", *box_mesh(np.array([-12.0, y, 0.0]), np.array([-7.0, y + 5.0, 3.0])),
                   get_material("itu_concrete"))])
    a, b = np.array([0.0, 0.0, 1.0]), np.array([0.0, y, 1.0])
    s = PathSolver(0, 0, 2, max_num_diffractions=2, diffraction_model="pec")
    fw, bw = s(scene, a, [b], F), s(scene, b, [a], F)
    return (f"receiver in the plane of a wall, DD candidates sliding along it: {fw.num_paths} "
            f"paths forward, {bw.num_paths} backward (22 vs 21 before the exact grazing test)",
            "finite")


def nan_coordinates():
    from raypath.simulator.paths.solver import PathSolver

    scene = _ground(1.0)
    return _error_message(lambda: PathSolver(1)(scene, [0, 0, np.nan], [[0, 0, 1]], F)), \
        "clear error"


def nan_mesh():
    from raypath.physics.materials import get_material
    from raypath.simulator.scene.model import MeshObject, build_scene

    v = np.array([[0.0, 0, 0], [1, 0, 0], [np.nan, 1, 0]])
    return _error_message(lambda: build_scene("bad", [MeshObject(
        "o", v, np.array([[0, 1, 2]]), get_material("itu_concrete"))])), "clear error"


def bad_frequency():
    from raypath.simulator.paths.solver import PathSolver

    scene = _ground(1.0)
    return _error_message(lambda: PathSolver(1)(scene, [0, 0, 1], [[0, 0, 2]], -5.0)), \
        "clear error"


def runaway_order():
    from raypath.simulator.io.scenes import load_scene
    from raypath.simulator.paths.solver import PathSolver

    scene = load_scene("office")
    return _error_message(lambda: PathSolver(max_num_reflections=40).trace(
        scene, [2.0, 2.0, 2.5], [[5.0, 3.0, 1.5]])), "clear error"


CASES: list[tuple[str, list[str], Callable[[], tuple[str, str]]]] = [
    ("grazing incidence 89.99 deg (reflection path)",
     ["tests/test_paths.py::test_grazing_incidence_89_99_degrees",
      "tests/test_multilayer.py::test_grazing_incidence"], grazing_89_99),
    ("exactly grazing 90 deg (layer stack)",
     ["tests/test_multilayer.py::test_grazing_incidence",
      "tests/test_multilayer.py::test_sionna_slab_degenerate_cases"], grazing_exactly_90),
    ("incident shadow boundary (PEC half-plane)",
     ["tests/test_paths_diffraction.py::test_half_plane_total_field_is_sommerfeld",
      "tests/test_utd.py::test_coefficients_finite_on_and_near_every_boundary",
      "tests/test_utd.py::test_coefficient_one_sided_limits_and_continuity_at_a_boundary"],
     shadow_boundary),
    ("reflection boundary (PEC half-plane)",
     ["tests/test_paths_diffraction.py::test_half_plane_total_field_is_sommerfeld",
      "tests/test_utd.py::test_total_field_continuous_across_both_boundaries"],
     reflection_boundary),
    ("shadow and reflection boundaries of a lossy wedge",
     ["tests/test_paths_diffraction.py::test_total_field_continuous_across_boundaries",
      "tests/test_utd.py::test_luebbers_total_field_continuous_across_reflection_boundaries",
      "tests/test_utd.py::test_holm_total_field_continuous_across_all_boundaries"],
     lossy_wedge_boundaries),
    ("incidence almost along the edge (beta0 -> 0)",
     ["tests/test_paths_diffraction.py::test_stiff_geometry_is_finite",
      "tests/test_utd.py::test_incidence_along_the_edge"], along_the_edge),
    ("almost flat wedge (n -> 1)",
     ["tests/test_paths_diffraction.py::test_almost_flat_wedge_is_finite_and_continuous",
      "tests/test_utd.py::test_holm_thin_screen_and_almost_flat_wedge"], almost_flat_wedge),
    ("caustic: receiver at a tunnel's axis focus",
     ["tests/test_tunnel_curved.py::test_caustic_receiver_gives_finite_flagged_paths",
      "tests/test_tunnel_curved.py::test_receiver_next_to_a_line_caustic_converges_quickly",
      "tests/test_tunnel_ring.py::test_ring_is_finite_on_the_axis_and_continuous"],
     tunnel_caustic),
    ("thick very lossy layer (1 m, 10 S/m, 60 GHz)",
     ["tests/test_multilayer.py::test_one_metre_10_S_per_m_at_60_GHz"], thick_lossy_layer),
    ("thin metal at grazing incidence (1 mm, 89.9 deg)",
     ["tests/test_multilayer.py::test_one_mm_metal_at_28_GHz_and_89_9_deg"], thin_metal_grazing),
    ("a thousand thin layers",
     ["tests/test_multilayer.py::test_thousand_thin_layers"], thousand_layers),
    ("near-degenerate visibility: 0.1 mm slit",
     ["tests/test_visibility_exact.py::test_slit_of_0_1_mm_is_found_in_line_space",
      "tests/test_visibility_graph.py::test_slit_and_closed_slit_differ_only_where_the_slit_is"],
     slit_visibility),
    ("near-degenerate visibility: coplanar and 1e-6 tilted faces",
     ["tests/test_visibility_exact.py::test_coplanar_faces_do_not_see_each_other_but_a_tilt_of_1e_6_does"],
     nearly_coplanar_visibility),
    ("reflection on a seam, an edge or a vertex",
     ["tests/test_paths.py::test_reflection_on_seam_edge_or_vertex_counted_once",
      "tests/test_raycast.py::test_rays_through_shared_edges_and_vertices_hit"],
     seam_vertex_reflection),
    ("ray grazing along a face's edge",
     ["tests/test_paths.py::test_collinear_with_an_edge",
      "tests/test_raycast.py::test_grazing_rays_along_a_face_and_past_an_edge"],
     grazing_along_an_edge),
    ("receiver on a face",
     ["tests/test_paths.py::test_receiver_on_a_face_gives_finite_paths"], receiver_on_a_face),
    ("coincident transmitter and receiver",
     ["tests/test_paths.py::test_coincident_transmitter_and_receiver"], coincident_devices),
    ("huge and tiny frequencies (30 MHz .. 300 GHz), outside material validity",
     ["tests/test_paths.py::test_extreme_frequencies_are_finite_and_warn_outside_validity",
      "tests/test_multilayer.py::test_frequencies_from_1_MHz_to_300_GHz",
      "tests/test_properties.py::test_energy_bounds_rooms",
      "tests/test_properties.py::test_energy_bounds_streets"], extreme_frequencies),
    ("far receiver (two-ray, 20 km)",
     ["tests/test_paths.py::test_two_ray_far_field_fourth_power_law_over_metal"], far_receiver),
    ("tiny (1 mm) and huge (100 km) scenes",
     ["tests/test_paths.py::test_tiny_and_huge_scenes",
      "tests/test_scene.py::test_tiny_and_huge_scenes"], tiny_and_huge_scenes),
    ("tiny optical receiver (0.5 deg field of view)",
     ["tests/test_optical.py::test_receiver_fov_near_zero"], tiny_optical_receiver),
    ("high order: 6 reflections in a closed room",
     ["tests/test_paths.py::test_rectangular_room_image_counts_up_to_six_reflections",
      "tests/test_properties.py::test_energy_bounds_rooms_slow"], high_order_room),
    ("high order: 30 grazing reflections in a 1 km tunnel",
     ["tests/test_tunnel_curved.py::test_concrete_material_at_grazing_high_order_is_finite"],
     high_order_tunnel),
    ("receivers inside buildings",
     ["tests/test_paths.py::test_no_path_slips_through_the_foot_of_a_wall",
      "tests/test_coverage.py::test_inside_closed_bodies"], inside_a_building),
    ("line of sight along the pole of the antenna basis",
     ["tests/test_paths.py::test_los_on_the_vertical_axis_follows_the_pole_convention"],
     pole_los),
    ("double diffraction, edges nearly in line",
     ["tests/test_paths_diffraction.py::test_double_knife_edge_nearly_in_line_against_fresnel_kirchhoff",
      "tests/test_paths_diffraction.py::test_double_knife_edge_against_fresnel_kirchhoff"],
     dd_nearly_in_line),
    ("reciprocity of lossy-wedge diffraction heuristics",
     ["tests/test_properties.py::test_single_diffraction_reciprocity_by_model"],
     lossy_wedge_reciprocity),
    ("reciprocity of double diffraction on skew edges",
     ["tests/test_properties.py::test_double_diffraction_reciprocity",
      "tests/test_paths_diffraction.py::test_reciprocity_and_frequency_vectorisation"],
     skew_dd_reciprocity),
    ("segment sliding along a wall (receiver in the wall's plane)",
     ["tests/test_properties.py::test_regression_grazing_contact_between_sample_points",
      "tests/test_paths.py::test_collinear_with_an_edge"], grazing_contact_along_a_wall),
    ("NaN device coordinates",
     ["tests/test_paths.py::test_bad_input_is_refused"], nan_coordinates),
    ("NaN mesh coordinates",
     ["tests/test_scene.py::test_nonfinite_coordinates_rejected"], nan_mesh),
    ("negative frequency",
     ["tests/test_paths.py::test_bad_input_is_refused",
      "tests/test_physical.py::test_bad_frequencies_are_refused"], bad_frequency),
    ("runaway order (40 reflections)",
     ["tests/test_budgets.py::test_python_solvers_refuse_the_same_way"], runaway_order),
]


def missing_tests(cases=None) -> list[str]:
    """The node ids of :data:`CASES` whose test function is not defined in its file."""
    out = []
    for _, tests, _ in cases or CASES:
        for node in tests:
            path, name = node.split("::")
            text = (ROOT / path).read_text() if (ROOT / path).is_file() else ""
            if not re.search(rf"^def {re.escape(name)}\(", text, re.MULTILINE):
                out.append(node)
    return out


def rows() -> list[dict]:
    """Run every case once: ``[{"case", "tests", "observed", "verdict"}, ...]``."""
    out = []
    for name, tests, fn in CASES:
        observed, verdict = fn()
        assert verdict in VERDICTS, verdict
        out.append({"case": name, "tests": list(tests), "observed": observed, "verdict": verdict})
    return out


def markdown(table: list[dict]) -> str:
    lines = ["| case | tests | observed | verdict |", "|---|---|---|---|"]
    for r in table:
        cell = lambda s: str(s).replace("|", "\\|").replace("\n", " ")
        lines.append(f"| {cell(r['case'])} | {'<br>'.join(r['tests'])} | {cell(r['observed'])} "
                     f"| {r['verdict']} |")
    return "\n".join(lines)


def main() -> None:
    missing = missing_tests()
    if missing:
        raise SystemExit(f"cases name tests that do not exist: {missing}")
    t0 = time.perf_counter()
    table = rows()
    print(markdown(table))
    out = ROOT / "validation" / "out" / "stiff_cases.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(table, indent=1) + "\n")
    counts = {v: sum(r["verdict"] == v for r in table) for v in VERDICTS}
    print(f"\n{len(table)} cases ({', '.join(f'{n} {v}' for v, n in counts.items())}) in "
          f"{time.perf_counter() - t0:.0f} s; wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
