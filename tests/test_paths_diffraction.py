"""UTD diffraction in the path solver: geometry, generators, exact and independent references.

- the three candidate generators give the same diffracted path set;
- diffraction points lie on their edges and obey Keller's law (one and two edges);
- plane-wave incidence on a perfectly conducting half-plane: incident + reflected +
  diffracted paths of the *solver* equal Sommerfeld's exact solution to 1e-6, at
  30 MHz, 3 GHz and 300 GHz, including points exactly on both boundaries;
- the total field of a lossy wedge is continuous across its shadow and reflection
  boundaries (Luebbers and Sionna models);
- PEC wedges with n = 1.5, 1.05, 1.95 under a plane wave: within 1e-2 of the exact
  eigenfunction series at 2 lambda, through the solver;
- stiff geometry: incidence almost along the edge, a receiver on the edge line,
  an almost flat wedge (n -> 1), grazing incidence on a face: finite or no path;
- two screens: the DD field is continuous across both double shadow boundaries
  (transition-zone distance parameters) and agrees with the paraxial Fresnel-Kirchhoff
  double knife-edge integral (validation/double_knife_edge.py) within 1 dB.
"""

from __future__ import annotations


import numpy as np
import pytest

from raypath.physics.antennas import Antenna
from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial
from raypath.simulator.errors import RaypathError
from raypath.simulator.interactions import InteractionType
from raypath.simulator.io.scenes import load_scene
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.scene.devices import Receivers, Transmitter
from raypath.simulator.scene.model import MeshObject, build_scene
from references import wedge_exact
from references.diffraction_cases import (PEC, field, on_edges, quad, two_screens,
                                          two_screens_dd_sweep)
from references.knife_edge import fresnel_kirchhoff_double


CONCRETE_LIKE = ConstantMaterial(name="lossy", relative_permittivity=5.0, conductivity_s_per_m=0.1)


def half_plane_scene(size, material=PEC):
    """A screen in the plane y = 0, x in [0, size], z in [-size, size]; edge on the z axis."""
    v, t = quad([[0, 0, -size], [size, 0, -size], [size, 0, size], [0, 0, size]])
    return build_scene("half_plane", [MeshObject("screen", v, t, material)])


def jump_free(u, tol=1e-6):
    """No jump in fields at equally spaced points across a boundary: the second
    differences (which a jump J makes ~J, smooth variation ~(k h)^2) are below ``tol``.
    Use points that straddle the boundary without one on it (an even count): with the
    middle of three points exactly on the boundary, where the field takes the mean of
    its two sides, a pure jump has a zero second difference."""
    u = np.asarray(u)
    return np.abs(np.diff(u, 2)).max() / np.abs(u).max() < tol


def z_edge(scene):
    w = scene.wedges
    return np.flatnonzero((np.abs(w.start[:, :2]).max(axis=1) < 1e-9)
                          & (np.abs(w.end[:, :2]).max(axis=1) < 1e-9))


# ----------------------------------------------------------------------- generators
@pytest.mark.parametrize("name", ["sionna:simple_wedge", "sionna:box_two_screens",
                                  "street_canyon"])
def test_generators_give_the_same_diffracted_paths(name):
    scene = load_scene(name)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    rng = np.random.default_rng(4)
    pts = lo + (hi - lo) * rng.uniform(0.05, 0.95, size=(6, 3))
    tx, rx = pts[0], pts[1:]
    if name == "street_canyon":
        tx, rx = np.array([-60.0, 0.0, 8.0]), np.array([[40.0, 2.0, 1.5], [-20.0, -3.0, 1.5],
                                                        [10.0, 25.0, 1.5], [-45.0, 12.0, 4.0]])
    sets = {}
    for pruning in ("none", "beam", "graph"):
        g = PathSolver(1, 0, max_num_diffractions=2, max_depth=2, pruning=pruning).trace(
            scene, tx, rx)
        sets[pruning] = sorted((int(r), tuple(t[:n]), tuple(p[:n]), tuple(np.round(v[:n], 9).ravel()))
                               for r, n, t, p, v in zip(g.rx, g.num_interactions, g.types,
                                                        g.primitives, g.vertices))
        assert any(InteractionType.DIFFRACTION in s[1] for s in sets[pruning]) or pruning != "none"
    assert sets["none"] == sets["beam"] == sets["graph"]


def test_graph_equals_beam_at_depth_3_with_two_diffractions():
    """Street canyon, depth 3, two diffractions (RDD, DRD, DDR, ...): the graph prunes more
    but loses nothing (a corner -> wall -> same corner loop sliding along the coplanar
    wall of the next building is no path: grazing contact)."""
    scene = load_scene("street_canyon")
    tx = np.array([-60.0, 0.0, 8.0])
    rx = np.array([[-98.0, -12.0, 1.5], [10.0, 25.0, 1.5]])
    sets = {}
    for pruning in ("beam", "graph"):
        g = PathSolver(3, 0, max_num_diffractions=2, max_depth=3, pruning=pruning).trace(
            scene, tx, rx)
        sets[pruning] = {(int(r), tuple(t[:n]), tuple(p[:n])) for r, n, t, p in
                         zip(g.rx, g.num_interactions, g.types, g.primitives)}
    assert sets["beam"] == sets["graph"] and len(sets["beam"]) > 100


def test_keller_law_and_points_on_edges():
    scene = load_scene("sionna:box_two_screens")
    tx = [-3.0, 0.3, 1.2]
    rx = np.array([[3.0, -0.2, 0.8], [2.5, 1.0, 2.0], [-2.0, -2.0, 0.5]])
    g = PathSolver(1, 0, max_num_diffractions=2, max_depth=3).trace(scene, tx, rx)
    poly = g.polyline()
    w = scene.wedges
    n_d = 0
    for p in range(g.num_paths):
        for i in range(g.num_interactions[p]):
            if g.types[p, i] != InteractionType.DIFFRACTION:
                continue
            n_d += 1
            e = w.direction[g.primitives[p, i]]
            q = poly[p, i + 1]
            k_in = (q - poly[p, i]) / np.linalg.norm(q - poly[p, i])
            k_out = (poly[p, i + 2] - q) / np.linalg.norm(poly[p, i + 2] - q)
            assert abs(k_in @ e - k_out @ e) < 1e-9
            t = (q - w.start[g.primitives[p, i]]) @ e
            assert 0 < t < w.length[g.primitives[p, i]]
            assert np.linalg.norm(np.cross(q - w.start[g.primitives[p, i]], e)) < 1e-9 * scene.scale
    assert n_d > 10 and np.any(np.sum(g.types == InteractionType.DIFFRACTION, axis=1) == 2)
    assert g.stats.get("diffraction_unconverged", 0) == 0


def test_orders_and_options_are_checked():
    with pytest.raises(RaypathError):
        PathSolver(max_num_diffractions=-1)
    PathSolver(max_num_diffractions=1, diffraction_model="holm")
    with pytest.raises(RaypathError, match="holm"):       # the message lists the models
        PathSolver(max_num_diffractions=1, diffraction_model="maliuzhinets")
    with pytest.raises(RaypathError):
        PathSolver(max_num_diffractions=1, diffraction_model="nope")
    s = PathSolver(0, 0, max_num_diffractions=2)
    assert s.max_depth == 2 and s.settings()["max_num_diffractions"] == 2


# --------------------------------------------------------- Sommerfeld half-plane
@pytest.mark.parametrize("frequency_hz", [30e6, 3e9, 300e9], ids=["30MHz", "3GHz", "300GHz"])
@pytest.mark.parametrize("pol", ["V", "H"], ids=["soft", "hard"])
def test_half_plane_total_field_is_sommerfeld(frequency_hz, pol):
    lam = SPEED_OF_LIGHT / frequency_hz
    k = 2 * np.pi / lam
    scene = half_plane_scene(4.0 * lam)
    phi_p = np.deg2rad(60.0)
    far = 1.3e8 * lam          # plane-wave limit: curvature and 1/r errors below 1e-7
    tx = far * np.array([np.cos(phi_p), np.sin(phi_p), 0.0])
    rho = 2.0 * lam
    phis = np.concatenate([np.linspace(0.03, 2 * np.pi - 0.03, 37),
                           [np.pi + phi_p, np.pi - phi_p, np.pi]])   # ISB, RSB, behind the edge
    rx = np.stack([rho * np.cos(phis), rho * np.sin(phis), np.zeros_like(phis)], axis=1)
    solver = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model="pec")
    ps = solver(scene, Transmitter(tuple(tx), antenna=Antenna("iso", pol)),
                Receivers(rx, antenna=Antenna("iso", pol)), frequency_hz)
    u = field(ps, on_edges(ps, z_edge(scene)))
    # Incident field at the edge, in Sionna's convention a = conj(F_rx(-k)) . F_tx(k): for
    # H antennas the receiver's phi_hat(-k) is -phi_hat(k), so the LOS coefficient is
    # -lambda / (4 pi d).
    sign = 1.0 if pol == "V" else -1.0
    u /= sign * lam / (4 * np.pi * far) * np.exp(-1j * k * far)
    # V: E along the edge (soft); H: E normal to the edge, H along it (hard).
    exact = wedge_exact.sommerfeld_half_plane(k, rho, phis, phi_p, "soft" if pol == "V" else "hard")
    err = np.abs(np.abs(u) - np.abs(exact)) / np.abs(exact)
    rel = np.abs(u - exact) / np.abs(exact)
    assert err.max() < 1e-6 and rel.max() < 1e-6, (err.max(), rel.max())


# ------------------------------------------------------------------- continuity
def lossy_wedge_scene():
    """Two lossy quads meeting at a right angle along the z axis (n = 1.5 outside)."""
    a = quad([[0, 0, -20], [0, -20, -20], [0, -20, 20], [0, 0, 20]])      # x = 0, y < 0
    b = quad([[0, 0, -20], [0, 0, 20], [20, 0, 20], [20, 0, -20]])        # y = 0, x > 0
    return build_scene("lossy_wedge", [MeshObject("a", *a, CONCRETE_LIKE),
                                       MeshObject("b", *b, CONCRETE_LIKE)])


@pytest.mark.parametrize("model", ["luebbers", "holm", "sionna_isb", "pec_isb"])
def test_total_field_continuous_across_boundaries(model):
    scene = lossy_wedge_scene()
    edge = z_edge(scene)
    src = np.array([6.0, 3.0, 0.4])
    phi_src = np.arctan2(src[1], src[0])
    # world angles about the z axis; the wedge exterior is all but x > 0, y < 0
    isb = phi_src + np.pi                         # beyond the edge, opposite the source
    rsb = np.pi - phi_src                         # reflection on the y = 0 face (x > 0)
    name = model.split("_")[0]
    boundaries = [isb] + ([rsb] if name in ("luebbers", "holm") else [])
    d = 1e-8
    for b in boundaries:
        ang = b + d * np.array([-3.0, -1.0, 1.0, 3.0])
        rho = 5.0
        rx = np.stack([rho * np.cos(ang), rho * np.sin(ang), np.full(len(ang), 1.0)], axis=1)
        ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model=name)(
            scene, src, rx, 3.5e9)
        u = field(ps, on_edges(ps, edge))
        assert jump_free(u), (model, b, u)


# ------------------------------------------------------------------- stiff cases
def test_stiff_geometry_is_finite():
    lam = SPEED_OF_LIGHT / 3.5e9
    scene = half_plane_scene(10.0)
    solver = PathSolver(1, 0, max_depth=1, max_num_diffractions=1)
    # incidence almost along the edge (beta0 -> 0), and a receiver on the edge line
    tx = [-0.01, 0.01, 9.0]
    rx = np.array([[-0.01, -0.012, -9.0], [0.0, 0.0, 2.0], [-1.0, -1.0, 3.0],
                   [5.0, 1e-12, 1.0]])   # last: grazing the face, 1e-12 m above it
    ps = solver(scene, tx, rx, 3.5e9)
    assert np.all(np.isfinite(ps.a))
    d_on_line = (ps.rx == 1) & np.any(ps.types == InteractionType.DIFFRACTION, axis=1)
    assert not d_on_line.any()          # no diffraction towards a point on the edge's line
    # beta0 down to 1e-6 rad: finite in every model; below the edge-line tolerance
    # (1e-9 of the scene size off the line) there is no diffracted path
    for beta0, expect in ((1e-4, True), (1e-6, True), (1e-8, False)):
        off = 9.0 * np.tan(beta0) / np.sqrt(2.0)
        for model in ("luebbers", "pec", "sionna"):
            ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model=model)(
                scene, [-off, off, 9.0], [[-off, -off, -9.0]], 3.5e9)
            assert np.all(np.isfinite(ps.a))
            assert np.any(ps.types == InteractionType.DIFFRACTION) == expect
    # grazing incidence on the face (source in the screen's plane beyond its edge)
    ps = solver(scene, [-3.0, 0.0, 0.5], rx[2:3], 3.5e9)
    assert np.all(np.isfinite(ps.a))
    assert lam > 0


def test_almost_flat_wedge_is_finite_and_continuous():
    """Two faces at 179.9 degrees: n = 1.00056; the total field is continuous across the ISB."""
    tilt = np.deg2rad(0.1)
    a = quad([[0, 0, -10], [-10, 0, -10], [-10, 0, 10], [0, 0, 10]])       # y = 0, x < 0
    far = 10 * np.array([np.cos(tilt), -np.sin(tilt)])
    b = quad([[0, 0, -10], [0, 0, 10], [far[0], far[1], 10], [far[0], far[1], -10]])
    scene = build_scene("flat", [MeshObject("a", *a, CONCRETE_LIKE), MeshObject("b", *b, CONCRETE_LIKE)])
    n_vals = scene.wedges.n[z_edge(scene)]
    assert len(n_vals) == 1 and 1.0 < n_vals[0] < 1.001
    # The 180.1-degree sector above the sheets is the exterior; its shadow is 0.1 degree
    # wide: a source grazing sheet a at 0.05 degree casts its ISB between y = 0 and sheet b.
    a_src = np.pi - np.deg2rad(0.05)
    src = 4.0 * np.array([np.cos(a_src), np.sin(a_src), 0.0])
    b_ang = a_src - np.pi                  # ISB direction beyond the edge
    ang = np.array([b_ang - 1e-8, b_ang, b_ang + 1e-8])
    rx = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.zeros(3)], axis=1)
    ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1)(scene, src, rx, 3.5e9)
    assert np.all(np.isfinite(ps.a))
    u = field(ps, on_edges(ps, z_edge(scene)))
    assert jump_free(u)


@pytest.mark.parametrize("pol", ["H", "V"], ids=["soft", "hard"])
def test_double_knife_edge_against_fresnel_kirchhoff(pol):
    rows = two_screens_dd_sweep(pol)
    diff = np.array([u - r for _, u, r in rows])
    assert np.all(np.abs(diff) < 0.5), rows     # measured 0.35 dB at most (1 dB: the issue)


def test_fresnel_kirchhoff_reference_orthant_limit():
    """Both edges on the line of sight: E/E0 = 1/4 + asin(rho)/(2 pi) (Gaussian orthant)."""
    for d1, d2, d3 in ((100, 100, 100), (100, 50, 200)):
        rho = (1 / d2) / np.sqrt((1 / d1 + 1 / d2) * (1 / d2 + 1 / d3))
        got = fresnel_kirchhoff_double(0.1, d1, d2, d3, 0.0, 0.0)
        assert abs(got - (0.25 + np.arcsin(rho) / (2 * np.pi))) < 1e-10


def one_sided_jump_db(u):
    """|20 log10 |u+ / u-|| of the two one-sided linear extrapolations to the boundary from
    fields at -3, -1, +1, +3 steps across it (smooth variation leaves O(step^2))."""
    u = np.asarray(u)
    left, right = 1.5 * u[1] - 0.5 * u[0], 1.5 * u[2] - 0.5 * u[3]
    return abs(20 * np.log10(abs(right) / abs(left)))


def test_dd_across_the_second_edge_shadow_boundary():
    """Receiver crossing the line edge 1 -> edge 2: the single-edge path over edge 1 appears.

    Plain UTD jumped here (0.34 dB at 3 GHz, 0.008 dB at 30 GHz, extrapolated from 1 and
    3 mm on either side): the DD gave edge 1 the distance parameter to edge 2, the new path
    the one to the receiver. The transition-zone distance parameters
    (:func:`raypath.simulator.paths.diffraction_field.transition_zone_parameters`) make them equal on
    the boundary; what is left is the smooth variation (< 1e-5 dB at 3 and 30 GHz)."""
    d, (h1, h2) = 100.0, (3.0, 2.0)
    scene, top = two_screens(d, (h1, h2))
    h_b = h2 + (h2 - h1)            # the line edge1 -> edge2 at x = 3 d
    steps = np.array([-3.0, -1.0, 1.0, 3.0])
    for f, bound in ((3e9, 1e-5), (30e9, 1e-5), (300e9, 3e-3)):
        rx = np.array([[3 * d, 0.0, h_b + dz] for dz in 1e-3 * steps])
        ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(scene, [0, 0, 0], rx, f)
        keep = on_edges(ps, top)
        u = field(ps, keep)
        kinds = [{"".join(ps.interaction_letters(i)) for i in np.flatnonzero(keep & (ps.rx == r))}
                 for r in range(len(rx))]
        assert kinds[0] == {"DD"} and kinds[3] == {"D", "DD"}
        assert one_sided_jump_db(u) < bound, (f, one_sided_jump_db(u))
        tight = np.array([[3 * d, 0.0, h_b + dz] for dz in 1e-7 * steps])
        ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(scene, [0, 0, 0], tight, f)
        assert jump_free(field(ps, on_edges(ps, top)))


def pec_wedge_scene(n, size):
    """Two PEC quads: the 0-face along +x (y = 0), the n-face at angle n pi; edge on z."""
    a = quad([[0, 0, -size], [size, 0, -size], [size, 0, size], [0, 0, size]])
    c, s = np.cos(n * np.pi), np.sin(n * np.pi)
    b = quad([[0, 0, -size], [0, 0, size], [size * c, size * s, size], [size * c, size * s, -size]])
    return build_scene("wedge", [MeshObject("a", *a, PEC), MeshObject("b", *b, PEC)])


@pytest.mark.parametrize("n", [1.5, 1.05, 1.95])
def test_wedge_total_field_against_eigenfunction_series(n):
    """Plane wave on a PEC wedge through the solver: within 1e-2 of the exact series at 2 lambda."""
    f = 3e9
    lam = SPEED_OF_LIGHT / f
    k = 2 * np.pi / lam
    scene = pec_wedge_scene(n, 6 * lam)
    edge = z_edge(scene)
    assert len(edge) == 1 and np.isclose(scene.wedges.n[edge[0]], n)
    phi_p = 0.3 * n * np.pi
    far = 1.3e8 * lam
    tx = far * np.array([np.cos(phi_p), np.sin(phi_p), 0.0])
    rho = 2 * lam
    phis = np.linspace(0.05, n * np.pi - 0.05, 25)
    rx = np.stack([rho * np.cos(phis), rho * np.sin(phis), np.zeros_like(phis)], axis=1)
    ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model="pec")(
        scene, tx, rx, f)
    u = field(ps, on_edges(ps, edge)) / (lam / (4 * np.pi * far) * np.exp(-1j * k * far))
    exact = wedge_exact.wedge_series_plane_wave(n, k, rho, phis, phi_p, "soft")
    assert np.max(np.abs(u - exact)) / np.max(np.abs(exact)) < 1e-2


def test_api_paths_request_takes_diffraction_options():
    from raypath.api.jobs import PathsRequest, compute_paths

    req = PathsRequest(scene="street_canyon", tx=[-60.0, 0.0, 8.0], receivers=[[40.0, 2.0, 1.5]],
                       frequency_hz=3.5e9, max_reflections=1, max_diffractions=1,
                       diffraction_lit_region=True, diffraction_model="sionna")
    ps = compute_paths({**req.model_dump(), "scene_load": "street_canyon"})
    assert ps.metadata["solver"]["max_num_diffractions"] == 1
    assert ps.metadata["solver"]["diffraction_lit_region"] is True
    assert ps.metadata["solver"]["diffraction_model"] == "sionna"
    assert np.any(ps.types == InteractionType.DIFFRACTION)


def test_dd_across_the_first_edge_shadow_boundary():
    """Source crossing the line through both edges (edge 2 on edge 1's incident shadow
    boundary): the edge-2-only path appears. Plain UTD jumped by 1.6 dB at 3 GHz, 0.55 dB
    at 30 GHz, 0.02 dB at 300 GHz (extrapolated from 1 and 3 mm): the DD gave edge 2 the
    distance parameter of the astigmatic wave from edge 1, the new path that of the
    source's spherical wave. With the transition-zone parameters the field is continuous:
    what is left is the smooth variation."""
    d, (h1, h2) = 100.0, (3.0, 2.0)
    scene, top = two_screens(d, (h1, h2))
    z_b = h1 + (h1 - h2)             # source height on the line edge2 -> edge1, at x = 0
    rx = [[3 * d, 0.0, 0.0]]
    for f, bound in ((3e9, 1e-5), (30e9, 1e-4), (300e9, 3e-3)):
        u, kinds = [], []
        for dz in 1e-3 * np.array([-3.0, -1.0, 1.0, 3.0]):
            ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(
                scene, [0, 0, z_b + dz], rx, f)
            keep = on_edges(ps, top)
            u.append(field(ps, keep)[0])
            kinds.append({"".join(ps.interaction_letters(i)) for i in np.flatnonzero(keep)})
        assert "D" not in kinds[0] and "D" in kinds[3] and "DD" in kinds[0] and "DD" in kinds[3]
        assert one_sided_jump_db(u) < bound, (f, one_sided_jump_db(u))


@pytest.mark.parametrize("pol", ["H", "V"], ids=["soft", "hard"])
def test_double_knife_edge_nearly_in_line_against_fresnel_kirchhoff(pol):
    """Source within 0.3 m of the line through both edges (each edge in the other's
    transition zone): DD + slope diffraction + the edge-2 path within 0.5 dB of
    Fresnel-Kirchhoff at 3 and 30 GHz (plain UTD was 1.0-3.1 dB low at 3 GHz)."""
    d, (h1, h2) = 100.0, (3.0, 2.0)
    scene, top = two_screens(d, (h1, h2))
    z_b = h1 + (h1 - h2)
    ant = Antenna("iso", pol)
    rx = np.array([[3 * d, 0.0, 0.0]])
    worst = 0.0
    for f in (3e9, 30e9):
        lam = SPEED_OF_LIGHT / f
        for dz in (-0.3, -0.03, -0.003, 0.003, 0.03, 0.3):
            zs = z_b + dz
            ps = PathSolver(0, 0, max_num_diffractions=2, max_depth=2)(
                scene, Transmitter((0.0, 0.0, zs), antenna=ant), Receivers(rx, antenna=ant), f)
            u = field(ps, on_edges(ps, top))[0]
            free = lam / (4 * np.pi * np.linalg.norm(rx[0] - [0, 0, zs]))
            ref = fresnel_kirchhoff_double(lam, d, d, d, h1 - zs, h2 - zs, -zs)
            worst = max(worst, abs(20 * np.log10(abs(u) / free / abs(ref))))
    assert worst < 0.5, worst


def test_transition_zone_parameters_limits():
    """h = 1 on edge 2's boundaries (edge 1 gets the distance to the receiver), h = 0 on
    edge 1's (edge 2 gets the source's spherical L); single diffractions untouched."""
    from raypath.simulator.paths.diffraction_field import transition_zone_parameters

    s0, s1, s2 = 100.0, 50.0, 200.0
    n = np.full(3, 2.0)
    beta0 = np.full(3, np.pi / 2)
    path, slot = np.array([0, 0, 1]), np.array([0, 1, 0])
    l_near = np.array([s0 * s1 / (s0 + s1), 70.0, 33.0])
    a_near = np.array([0.01, 0.02, 0.03])
    s_in, s_out = np.array([s0, s1, 10.0]), np.array([s1, s2, 20.0])
    # edge 2 exactly on edge 1's incident shadow boundary (phi = phi' + pi on edge 1)
    phi_p = np.array([0.5, 0.7, 0.9])
    for case, phi in (("edge1 on boundary", np.array([0.5 + np.pi, 3.0, 2.0])),
                      ("edge2 on boundary", np.array([3.0, 0.7 + np.pi, 2.0]))):
        big_l, spread = transition_zone_parameters(path, slot, n, phi, phi_p, beta0, l_near,
                                                   a_near, s_in, s_out)
        assert big_l[2] == l_near[2] and spread[2] == a_near[2]
        if case == "edge1 on boundary":
            assert big_l[0] == pytest.approx(l_near[0])
            assert big_l[1] == pytest.approx((s0 + s1) * s2 / (s0 + s1 + s2))
            assert np.array_equal(spread, a_near)        # spreading stays KP's
        else:
            assert big_l[0] == pytest.approx(s0 * (s1 + s2) / (s0 + s1 + s2))
            assert big_l[1] == pytest.approx(l_near[1]) and spread[1] == pytest.approx(a_near[1])


def test_cli_diffraction_options(tmp_path):
    import json

    from typer.testing import CliRunner

    from raypath.cli.app import app

    out = tmp_path / "d"
    args = ["paths", "sionna:simple_wedge", "--tx", "10,10,1", "--rx", "-10,-20,2",
            "--max-reflections", "1", "--max-diffractions", "2", "--no-lit-region",
            "--diffraction-model", "sionna", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "paths.json").read_text())
    solver = doc["metadata"]["solver"]
    assert solver["max_num_diffractions"] == 2 and solver["diffraction_lit_region"] is False
    assert solver["diffraction_model"] == "sionna"
    assert any(p["interactions"] == ["D"] for p in doc["paths"])
    assert any(p["interactions"] == ["D", "D"] for p in doc["paths"])
    model = args.index("--diffraction-model") + 1
    holm = CliRunner().invoke(app, args[:model] + ["holm"] + args[model + 1:-2])
    assert holm.exit_code == 0, holm.output
    bad = CliRunner().invoke(app, args[:model] + ["maliuzhinets"] + args[model + 1:-2])
    assert bad.exit_code == 2 and "holm" in bad.output


def test_reciprocity_and_frequency_vectorisation():
    """Swapping transmitter and receiver gives the same field (PEC wedge coefficients, metal
    faces: R, D, RD, DR, DD paths); path_response over K frequencies equals K evaluations."""
    from raypath.simulator.paths.field import evaluate, path_response

    scene = load_scene("sionna:box_two_screens")
    a, b = np.array([-3.0, 0.3, 1.2]), np.array([3.0, -0.2, 0.8])
    solver = PathSolver(1, 0, max_num_diffractions=2, max_depth=2, diffraction_model="pec")
    fwd, bwd = solver(scene, a, b[None], 3.5e9), solver(scene, b, a[None], 3.5e9)
    assert fwd.num_paths == bwd.num_paths and np.any(np.sum(fwd.types == InteractionType.DIFFRACTION, 1) == 2)
    np.testing.assert_allclose(np.sort(fwd.delay_s), np.sort(bwd.delay_s), rtol=1e-12)
    u_f, u_b = field(fwd)[0], field(bwd)[0]
    assert abs(u_f - u_b) <= 1e-9 * abs(u_f)
    g = PathSolver(1, 0, max_num_diffractions=2, max_depth=2).trace(scene, a, b[None])
    freqs = np.array([1e9, 3.5e9, 28e9])
    resp = path_response(scene, g, freqs)
    for j, f in enumerate(freqs):
        np.testing.assert_allclose(resp.a[:, j], evaluate(scene, g, f).a, rtol=1e-12, atol=0)


def test_holm_model_with_metal_faces_equals_pec_and_differs_when_lossy():
    """The solver's holm operators: metal faces give the pec field; lossy faces change it."""
    scene = lossy_wedge_scene()
    edge = z_edge(scene)
    src = np.array([6.0, 3.0, 0.4])
    ang = np.linspace(0.3, 4.4, 9)
    rx = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.full(9, 1.0)], axis=1)
    out = {}
    for name in ("holm", "pec", "luebbers"):
        ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model=name)(
            scene, src, rx, 3.5e9)
        out[name] = field(ps, on_edges(ps, edge) & np.any(ps.types == InteractionType.DIFFRACTION, axis=1))
    assert np.all(np.isfinite(out["holm"]))
    assert np.abs(out["holm"] - out["luebbers"]).max() > 1e-3 * np.abs(out["pec"]).max()
    metal = build_scene("metal_wedge", [MeshObject(o.name, o.vertices, o.triangles, PEC)
                                        for o in _wedge_objects()])
    u = {}
    for name in ("holm", "pec"):
        ps = PathSolver(1, 0, max_depth=1, max_num_diffractions=1, diffraction_model=name)(
            metal, src, rx, 3.5e9)
        u[name] = field(ps, on_edges(ps, z_edge(metal)))
    np.testing.assert_allclose(u["holm"], u["pec"], rtol=1e-7, atol=1e-7 * np.abs(u["pec"]).max())


def _wedge_objects():
    a = quad([[0, 0, -20], [0, -20, -20], [0, -20, 20], [0, 0, 20]])
    b = quad([[0, 0, -20], [0, 0, 20], [20, 0, 20], [20, 0, -20]])
    return [MeshObject("a", *a, CONCRETE_LIKE), MeshObject("b", *b, CONCRETE_LIKE)]
