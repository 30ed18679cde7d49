"""Property-based invariants of the deterministic path solver over random geometry.

Hypothesis draws random box rooms (walls of random ITU or constant materials or layer
stacks, an optional floating partition to transmit through, an optional closed box of
furniture with diffracting edges) and random street-canyon-like layouts (a ground plane
with two to four closed blocks of random footprint and height), random device positions and
random frequencies, and checks:

- **Reciprocity** (:func:`test_reciprocity_rooms`, :func:`test_reciprocity_streets`):
  swapping transmitter and receiver gives the same path set, each sequence of
  interactions reversed, with the same unfolded lengths and delays (1e-12), the same
  gains ``|a|^2`` for isotropic V antennas and the reciprocal Jones matrix. In this
  convention the Jones matrix has columns in the departure direction's ``(theta_hat,
  phi_hat)`` and rows in the arrival *propagation* direction's basis. The world
  operator of a reciprocal path is transposed by the swap (``M_b = M_f^T``, the
  dyadic Green's function of reciprocal media) and the ray-fixed bases of a reversed
  direction are ``(theta_hat(-k), phi_hat(-k)) = (theta_hat(k), -phi_hat(k))``, so

      J_backward = S J_forward^T S,   S = diag(1, -1):

  the transpose with its off-diagonal entries negated, ``J[0, 0]`` (V to V, hence
  ``a``) and ``J[1, 1]`` unchanged; checked to 1e-9 of the path's free-space amplitude
  ``lambda / (4 pi L)``, and ``|a|^2`` to 2e-9 of its square. It holds for
  reflections, transmissions (Sionna's slab and the exact multilayer stack, asymmetric
  stacks included: a stack's ``T`` is the same from both sides) and for first-order
  edge diffraction with the ``"pec"`` coefficient. It does *not* hold, and is not
  claimed, for:

  * the lossy-wedge heuristics (``"luebbers"``, ``"holm"``, ``"sionna"``): each
    weights the reflection-boundary terms by a face reflection coefficient evaluated
    at the angle of one end of the path only (Luebbers: the 0-face at the incident
    angle ``phi'``, the n-face at the diffracted angle ``n pi - phi``; Holm and Sionna:
    both faces at the incident angles; Sionna's ``R_n = -I`` switch depends on
    ``phi'``), and the 0-face itself is chosen from the incident side; swapping the
    ends swaps those angles. :func:`test_single_diffraction_reciprocity_by_model`
    shows it (xfail, strict) on one wedge.
  * two diffractions on *skew* edges, inside a transition zone: the spreading factors
    are exactly reciprocal (Kouyoumjian-Pathak's astigmatic ``A`` with Euler's
    formula), but the distance parameter ``L`` of the transition function at the
    second edge is the astigmatic one and at the first the spherical one, and the two
    are not swapped by reversal unless the edges are parallel (then they are, exactly).
    :func:`test_double_diffraction_reciprocity` checks the spreading to 1e-9,
    parallel-edge DD paths to 1e-9 and bounds the skew-edge discrepancy by
    ``SKEW_DD_TOLERANCE`` of the free-space amplitude (hypothesis ``target`` drives the
    search towards the worst case; up to 35 % of the path's own amplitude was seen).

  The same search found a real bug, fixed in ``simulator/paths/diffraction.py``: a
  diffracted path whose segment slid along a face between the grazing test's five
  sample points was kept in one direction only
  (:func:`test_regression_grazing_contact_between_sample_points`).

- **Pruning is lossless** (:func:`test_pruning_modes_rooms`,
  :func:`test_pruning_modes_streets`): ``pruning="beam"``, ``"visible"`` and ``"graph"``
  (the scene's visibility graph, built into a temporary ``RAYPATH_CACHE_DIR``) give
  exactly the path set of ``pruning="none"``: same receivers, sequences, types and
  primitives, vertices within 1e-9 of the scene scale.

- **Energy bounds** (:func:`test_energy_bounds_rooms`, :func:`test_energy_bounds_streets`):
  at random frequencies over 1e8 .. 1e11 Hz (most ITU materials are then outside their
  validity ranges, which must be said in the warnings), every ``a`` and Jones entry
  is finite; every path of reflections and transmissions (passive, ``|R|, |T| <= 1``)
  has ``|a| <= lambda / (4 pi L)`` for its unfolded length ``L`` (and so has the largest
  singular value of its Jones matrix; relative slack 1e-12), so the received
  power ``sum |a|^2`` is at most ``sum (lambda / (4 pi L))^2`` and the coherent
  narrowband ``|H(f)|`` at most ``sum lambda / (4 pi L)``; a diffracted path is finite.
  Any failure must be a :class:`RaypathError`, never NaN.

Profiles: the default suite runs ``QUICK`` examples per property (``derandomize=True``,
no example database, so CI draws the same cases every run); the ``@pytest.mark.slow``
twins run ``SLOW`` examples of the same properties.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import (HealthCheck, assume, currently_in_test_context, event, given, settings,
                        target)
from hypothesis import strategies as st

from raypath.physics.materials import SPEED_OF_LIGHT, ConstantMaterial, LayerStack, get_material
from raypath.simulator.errors import RaypathError
from raypath.simulator.interactions import InteractionType
from raypath.simulator.paths.diffraction_field import diffraction_geometry
from raypath.simulator.paths.field import PathKinematics
from raypath.simulator.paths.solver import PathSolver
from raypath.simulator.scene.model import MeshObject, build_scene
from raypath.simulator.scene.shapes import box_mesh, quad_mesh

QUICK = 8
SLOW = 200
SKEW_DD_TOLERANCE = 0.25
"""Largest ``| |a_fwd| - |a_bwd| |`` of a skew-edge DD path (PEC), over ``lambda/(4 pi L)``:
about the largest ``|a|`` of a DD path (a quarter of free space, half at each edge's
shadow boundary). Seen: 0.072 (the slow profile's targeted search), 0.026 (1,000 random
streets)."""

COMMON = dict(deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                     HealthCheck.data_too_large])
quick = settings(max_examples=QUICK, **COMMON)
slow = settings(max_examples=SLOW, **COMMON)

D = int(InteractionType.DIFFRACTION)
S = np.diag([1.0, -1.0])

ITU = ["itu_concrete", "itu_brick", "itu_glass", "itu_wood", "itu_metal", "itu_plasterboard",
       "itu_marble", "itu_floorboard", "itu_medium_dry_ground", "itu_ceiling_board"]


# ----------------------------------------------------------------------------- strategies
frequencies = st.floats(1e8, 1e11)
"""Frequencies [Hz], uniform over 1e8 .. 1e11 (mostly above 10 GHz)."""
log_frequencies = st.floats(8.0, 11.0).map(lambda e: float(10.0 ** e))
"""Frequencies [Hz], log-uniform over 1e8 .. 1e11."""


@st.composite
def materials(draw, stacks=True):
    kind = draw(st.sampled_from(["itu", "itu", "constant"] + (["stack"] if stacks else [])))
    thickness = draw(st.floats(0.005, 0.5))
    if kind == "itu":
        return get_material(draw(st.sampled_from(ITU)), thickness_m=thickness)
    if kind == "constant":
        return ConstantMaterial(name="user", relative_permittivity=draw(st.floats(1.0, 30.0)),
                                conductivity_s_per_m=draw(st.sampled_from([0.0, 1e-3, 0.1, 10.0])),
                                thickness_m=thickness)
    layers = draw(st.lists(st.tuples(st.sampled_from(ITU[:7]), st.floats(0.0, 0.2)),
                           min_size=2, max_size=3))
    return LayerStack(name="stack", layers=tuple((get_material(m), t) for m, t in layers))


def _inside(p, lo, hi, margin):
    return bool(np.all(p > np.asarray(lo) - margin) and np.all(p < np.asarray(hi) + margin))


@st.composite
def rooms(draw):
    """(scene, points): an inward box room, maybe a floating partition and a box inside."""
    dims = np.array([draw(st.floats(3.0, 12.0)), draw(st.floats(3.0, 10.0)),
                     draw(st.floats(2.4, 4.5))])
    objs = [MeshObject("room", *box_mesh(np.zeros(3), dims, inward=True), draw(materials()),
                       inward=True)]
    blocked = []
    if draw(st.sampled_from([True, True, True, False])):   # a partition (3 rooms in 4)
        x = draw(st.floats(0.3, 0.7)) * dims[0]
        y0, z0 = draw(st.floats(0.02, 0.6)), draw(st.floats(0.02, 0.6))
        y1 = min(y0 + draw(st.floats(0.15, 0.9)), 0.98)
        z1 = min(z0 + draw(st.floats(0.15, 0.9)), 0.98)
        c = np.array([[x, y0 * dims[1], z0 * dims[2]], [x, y1 * dims[1], z0 * dims[2]],
                      [x, y1 * dims[1], z1 * dims[2]], [x, y0 * dims[1], z1 * dims[2]]])
        objs.append(MeshObject("partition", *quad_mesh(c), draw(materials())))
        blocked.append(("plane", x))
    if draw(st.sampled_from([True, False])):    # furniture: a closed box, diffracting edges
        lo = np.array([draw(st.floats(0.1, 0.6)) * dims[0], draw(st.floats(0.1, 0.6)) * dims[1],
                       0.0])
        hi = lo + np.array([draw(st.floats(0.3, 1.5)), draw(st.floats(0.3, 1.5)),
                            draw(st.floats(0.4, 1.2))])
        hi = np.minimum(hi, dims - 0.2)          # at least 0.3 m in every direction
        objs.append(MeshObject("box", *box_mesh(lo, hi), draw(materials(stacks=False))))
        blocked.append(("box", lo, hi))
    scene = build_scene("room", objs)
    event("room with " + (" and ".join(b[0] for b in blocked) or "bare walls"))

    def point():
        p = np.array([draw(st.floats(0.02, 0.98)) for _ in range(3)]) * dims
        for b in blocked:
            if b[0] == "plane":
                assume(abs(p[0] - b[1]) > 0.02)
            else:
                assume(not _inside(p, b[1], b[2], 0.02))
        return p

    return scene, [point(), point()]


@st.composite
def streets(draw, n_points=2, max_blocks=4):
    """(scene, points): a ground plane with 2 to ``max_blocks`` closed blocks in the four
    quadrants (streets along both axes between them), devices outside the blocks."""
    half = 60.0
    ground = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0],
                       [-half, half, 0.0]])
    objs = [MeshObject("ground", *quad_mesh(ground), draw(materials(stacks=False)))]
    quadrants = draw(st.lists(st.sampled_from([(-1, -1), (-1, 1), (1, -1), (1, 1)]),
                              min_size=2, max_size=max_blocks, unique=True))
    blocks = []
    for k, (sx, sy) in enumerate(quadrants):
        a = np.array([draw(st.floats(2.0, 20.0)), draw(st.floats(2.0, 20.0))])
        b = a + np.array([draw(st.floats(5.0, 30.0)), draw(st.floats(5.0, 30.0))])
        xs = sorted([sx * a[0], sx * b[0]])
        ys = sorted([sy * a[1], sy * b[1]])
        lo = np.array([xs[0], ys[0], 0.0])
        hi = np.array([xs[1], ys[1], draw(st.floats(3.0, 25.0))])
        blocks.append((lo, hi))
        objs.append(MeshObject(f"block{k}", *box_mesh(lo, hi), draw(materials(stacks=False))))
    scene = build_scene("street", objs)

    def point():
        p = np.array([draw(st.floats(-55.0, 55.0)), draw(st.floats(-55.0, 55.0)),
                      draw(st.floats(0.5, 20.0))])
        for lo, hi in blocks:
            assume(not _inside(p, lo, hi, 0.05))
        return p

    return scene, [point() for _ in range(n_points)]


# ----------------------------------------------------------------------------- helpers
def note_types(ps) -> None:
    """Record which interaction types the example exercised (``--hypothesis-show-statistics``)."""
    letters = {1: "R", 2: "T", 3: "D"}
    mask = np.arange(ps.types.shape[1])[None, :] < ps.num_interactions[:, None]
    present = sorted({letters[int(t)] for t in ps.types[mask]})
    if currently_in_test_context():
        event(f"{'paths' if ps.num_paths else 'no path'} with {''.join(present) or 'LOS only'}")


def keys(ps) -> list[tuple]:
    """Per path the ((type, primitive), ...) sequence in propagation order."""
    return [tuple(zip(ps.types[i, :ps.num_interactions[i]].tolist(),
                      ps.primitives[i, :ps.num_interactions[i]].tolist()))
            for i in range(ps.num_paths)]


def free_space(ps) -> np.ndarray:
    return SPEED_OF_LIGHT / (4 * np.pi * ps.frequency_hz * ps.length_m)


def reversed_pairs(fwd, bwd) -> list[tuple[int, int]]:
    """(i, j) with path j of ``bwd`` the reverse of path i of ``fwd``; checks the sets match."""
    kf, kb = keys(fwd), keys(bwd)
    assert len(set(kf)) == len(kf) and len(set(kb)) == len(kb), "duplicate paths"
    back = {k[::-1]: j for j, k in enumerate(kb)}
    missing = [k for k in kf if k not in back]
    extra = sorted(set(back) - set(kf))
    assert not missing and not extra, (missing, extra)
    return [(i, back[k]) for i, k in enumerate(kf)]


def check_reciprocal(fwd, bwd, exact=lambda i: True):
    """Lengths and delays to 1e-12; ``a`` and the Jones matrix (J_b = S J_f^T S) to 1e-9
    of the path's free-space amplitude, for the pairs ``exact`` selects."""
    note_types(fwd)
    fs = free_space(fwd)
    for i, j in reversed_pairs(fwd, bwd):
        np.testing.assert_allclose(bwd.length_m[j], fwd.length_m[i], rtol=1e-12)
        np.testing.assert_allclose(bwd.delay_s[j], fwd.delay_s[i], rtol=1e-12)
        if not exact(i):
            continue
        tol = 1e-9 * fs[i]
        assert abs(abs(bwd.a[j]) ** 2 - abs(fwd.a[i]) ** 2) <= 2 * tol * fs[i], (i, keys(fwd)[i])
        assert abs(bwd.a[j] - fwd.a[i]) <= tol, (i, keys(fwd)[i], fwd.a[i], bwd.a[j])
        np.testing.assert_allclose(bwd.jones[j], S @ fwd.jones[i].T @ S, rtol=0, atol=tol)


def solve_both(solver, scene, a, b, f):
    return solver(scene, a, [b], f), solver(scene, b, [a], f)


# ----------------------------------------------------------------------------- reciprocity
def _reciprocity_rooms(case, f, surface_model, max_r, max_t):
    scene, (a, b) = case
    solver = PathSolver(max_r, max_t, max_r + max_t, surface_model=surface_model)
    fwd, bwd = solve_both(solver, scene, a, b, f)
    assert fwd.num_paths >= 1
    check_reciprocal(fwd, bwd)


@quick
@given(rooms(), log_frequencies, st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0), (2, 1), (1, 2)]))
def test_reciprocity_rooms(case, f, surface_model, orders):
    _reciprocity_rooms(case, f, surface_model, *orders)


@pytest.mark.slow
@slow
@given(rooms(), log_frequencies, st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0), (2, 1), (1, 2), (4, 0)]))
def test_reciprocity_rooms_slow(case, f, surface_model, orders):
    _reciprocity_rooms(case, f, surface_model, *orders)


def _reciprocity_streets(case, f, surface_model, max_r, max_t, max_d):
    scene, (a, b) = case
    solver = PathSolver(max_r, max_t, max(max_r + max_t, max_d), surface_model=surface_model,
                        max_num_diffractions=max_d, diffraction_model="pec")
    fwd, bwd = solve_both(solver, scene, a, b, f)
    check_reciprocal(fwd, bwd)


@quick
@given(streets(), log_frequencies, st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0, 0), (1, 2, 0), (1, 0, 1), (2, 0, 1)]))
def test_reciprocity_streets(case, f, surface_model, orders):
    _reciprocity_streets(case, f, surface_model, *orders)


@pytest.mark.slow
@slow
@given(streets(), log_frequencies, st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0, 0), (1, 2, 0), (1, 0, 1), (2, 0, 1), (2, 2, 0)]))
def test_reciprocity_streets_slow(case, f, surface_model, orders):
    _reciprocity_streets(case, f, surface_model, *orders)


def _parallel_edges(scene, ps, i):
    w = ps.primitives[i, :ps.num_interactions[i]][ps.types[i, :ps.num_interactions[i]] == D]
    e = scene.wedges.direction[w]
    return abs(abs(e[0] @ e[1]) - 1.0) < 1e-12


def _spreading(scene, solver, a, b):
    """Per path key, the spreading of the path ((1/s_1) * prod A) from the diffraction
    geometry of the traced paths."""
    g = solver.trace(scene, a, [b])
    kin = PathKinematics.of(g)
    dg = diffraction_geometry(scene, g, kin)
    out = {}
    for p in range(g.num_paths):
        k = tuple(zip(g.types[p, :g.num_interactions[p]].tolist(),
                      g.primitives[p, :g.num_interactions[p]].tolist()))
        out[k] = np.prod(dg.spreading[dg.path == p]) / dg.first_length[p]
    return out


def _double_diffraction(case, max_r=1):
    scene, (a, b) = case
    solver = PathSolver(max_r, 0, 2, max_num_diffractions=2, diffraction_model="pec")
    fwd, bwd = solve_both(solver, scene, a, b, 3.5e9)
    n_d = np.sum(fwd.types == D, axis=1)
    two = n_d == 2
    parallel = np.array([two[i] and _parallel_edges(scene, fwd, i) for i in range(fwd.num_paths)],
                        bool)
    check_reciprocal(fwd, bwd, exact=lambda i: not two[i] or parallel[i])
    fs = free_space(fwd)
    sf, sb = _spreading(scene, solver, a, b), _spreading(scene, solver, b, a)
    worst = 0.0
    for i, j in reversed_pairs(fwd, bwd):
        k = keys(fwd)[i]
        np.testing.assert_allclose(sb[k[::-1]], sf[k], rtol=1e-9)
        if two[i] and not parallel[i]:
            worst = max(worst, abs(abs(fwd.a[i]) - abs(bwd.a[j])) / fs[i])
    if currently_in_test_context():
        target(worst, label="skew DD |a| discrepancy / free space")
    assert worst <= SKEW_DD_TOLERANCE, worst


@quick
@given(streets())
def test_double_diffraction_reciprocity(case):
    _double_diffraction(case)


@pytest.mark.slow
@slow
@given(streets())
def test_double_diffraction_reciprocity_slow(case):
    _double_diffraction(case)


def test_regression_grazing_contact_between_sample_points():
    """Found by :func:`test_double_diffraction_reciprocity` (random search): the receiver
    in the plane of a block's south face, a DD path (block corner, then the far ground
    edge) whose last segment slides along that face. The grazing test sampled 5 points of
    each segment and all missed the face (it spans x in [-12, -7], the samples x = -54,
    -42, -30, -18, -6); the ray cast in the face's plane then kept the path from the
    transmitter but not from the receiver. Now the contact is decided exactly
    (``simulator/paths/diffraction.py``: ``_grazing`` clips the segment by the face's
    triangles): no such path either way."""
    y = 2.56940543
    ground = np.array([[-60.0, -60, 0], [60, -60, 0], [60, 60, 0], [-60, 60, 0]])
    scene = build_scene("street", [
        MeshObject("ground", *quad_mesh(ground), get_material("itu_concrete")),
        MeshObject("block", *box_mesh(np.array([-12.0, y, 0.0]), np.array([-7.0, y + 5.0, 3.0])),
                   get_material("itu_concrete"))])
    a, b = np.array([0.0, 0.0, 1.0]), np.array([0.0, y, 1.0])
    _double_diffraction((scene, [a, b]), max_r=0)   # same path sets both ways (was 22 vs 21)
    solver = PathSolver(0, 0, 2, max_num_diffractions=2, diffraction_model="pec")
    fwd, bwd = solve_both(solver, scene, a, b, 3.5e9)
    assert fwd.num_paths == bwd.num_paths == 21
    for ps, src, dst in ((fwd, a, b), (bwd, b, a)):
        for i in range(ps.num_paths):
            pts = np.vstack([src, ps.vertices[i, :ps.num_interactions[i]], dst])
            for p, q in zip(pts[:-1], pts[1:]):
                in_plane = abs(p[1] - y) < 1e-9 and abs(q[1] - y) < 1e-9
                s = np.linspace(0.0, 1.0, 2001)[:, None]
                x = p + s * (q - p)
                over = (x[:, 0] > -12) & (x[:, 0] < -7) & (x[:, 2] < 3)
                assert not (in_plane and over.any()), (i, keys(ps)[i])


def _lossy_wedge():
    m = ConstantMaterial(name="lossy", relative_permittivity=5.0, conductivity_s_per_m=0.1)
    return build_scene("wedge", [MeshObject("block", *box_mesh(np.array([0.0, 0.0, -20.0]),
                                                                np.array([20.0, 20.0, 20.0])), m)])


@pytest.mark.parametrize("model", [
    pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=(
        "lossy-wedge heuristics weight the reflection-boundary terms by face reflection "
        "coefficients at one end's angles only; not reciprocal by construction")))
    for m in ("luebbers", "holm", "sionna")] + ["pec"])
def test_single_diffraction_reciprocity_by_model(model):
    """Single diffraction at the z edge of a lossy block: reciprocal with "pec" only."""
    scene = _lossy_wedge()
    a, b = np.array([-3.0, 8.0, 0.4]), np.array([8.0, -2.0, 1.1])
    solver = PathSolver(0, 0, 1, max_num_diffractions=1, diffraction_model=model)
    fwd, bwd = solve_both(solver, scene, a, b, 3.5e9)
    assert np.any(fwd.types == D)
    check_reciprocal(fwd, bwd)


# ----------------------------------------------------------------------------- pruning
@pytest.fixture(scope="module", autouse=True)
def private_graph_cache(tmp_path_factory):
    """``pruning="graph"`` builds each random scene's graph into a temporary cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAYPATH_CACHE_DIR", str(tmp_path_factory.mktemp("raypath-cache")))
        yield


MODES = ("beam", "visible", "graph")


def _pruning_modes(scene, tx, rx, max_r, max_t, max_d):
    kw = dict(max_num_reflections=max_r, max_num_transmissions=max_t,
              max_depth=max_r + max_t + max_d, max_num_diffractions=max_d)
    ref = PathSolver(pruning="none", **kw).trace(scene, tx, rx)
    note_types(ref)
    for mode in MODES:
        got = PathSolver(pruning=mode, **kw).trace(scene, tx, rx)
        assert got.stats["pruning"] == mode
        assert got.num_paths == ref.num_paths, (mode, got.num_paths, ref.num_paths)
        for name in ("rx", "num_interactions", "types", "primitives"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=mode)
        np.testing.assert_allclose(got.vertices, ref.vertices, rtol=0,
                                   atol=1e-9 * scene.scale, err_msg=mode)
        assert sum(got.stats["candidates"]) <= sum(ref.stats["candidates"])
    return ref


@quick
@given(rooms(), st.sampled_from([(3, 0, 0), (2, 1, 0), (1, 1, 1)]))
def test_pruning_modes_rooms(case, orders):
    scene, (a, b) = case
    _pruning_modes(scene, a, [b], *orders)


@pytest.mark.slow
@slow
@given(rooms(), st.sampled_from([(3, 0, 0), (2, 1, 0), (1, 1, 1), (4, 0, 0), (2, 0, 1)]))
def test_pruning_modes_rooms_slow(case, orders):
    scene, (a, b) = case
    _pruning_modes(scene, a, [b], *orders)


@quick
@given(streets(n_points=4, max_blocks=3), st.sampled_from([(3, 0, 0), (1, 2, 0), (1, 0, 1)]))
def test_pruning_modes_streets(case, orders):
    scene, points = case
    _pruning_modes(scene, points[0], points[1:], *orders)


@pytest.mark.slow
@slow
@given(streets(n_points=4), st.sampled_from([(3, 0, 0), (1, 2, 0), (1, 0, 1), (2, 0, 1),
                                             (0, 0, 2)]))
def test_pruning_modes_streets_slow(case, orders):
    scene, points = case
    _pruning_modes(scene, points[0], points[1:], *orders)


# ----------------------------------------------------------------------------- energy


def _energy(scene, tx, rx, f, surface_model, max_r, max_t, max_d):
    solver = PathSolver(max_r, max_t, max_r + max_t + max_d, surface_model=surface_model,
                        max_num_diffractions=max_d)
    try:
        ps = solver(scene, tx, rx, f)
    except RaypathError as err:              # allowed, if clear
        assert str(err)
        event(f"RaypathError: {err}")
        return None
    note_types(ps)
    event("outside validity" if any("validity" in w for w in ps.metadata["warnings"])
          else "inside validity")
    assert np.all(np.isfinite(ps.a)) and np.all(np.isfinite(ps.jones))
    assert np.all(np.isfinite(ps.delay_s)) and np.all(ps.length_m > 0)
    fs = free_space(ps)
    passive = ~np.any(ps.types == D, axis=1)
    mag = np.abs(ps.a)
    assert np.all(mag[passive] <= fs[passive] * (1 + 1e-12)), (mag / fs)[passive].max()
    jones_norm = np.linalg.norm(ps.jones, ord=2, axis=(1, 2))
    assert np.all(jones_norm[passive] <= fs[passive] * (1 + 1e-12))
    for r in range(ps.num_rx):
        sel = ps.of_rx(r)
        sel = sel[passive[sel]]
        power = np.sum(mag[sel] ** 2)
        assert power <= np.sum(fs[sel] ** 2) * (1 + 1e-12)
        h = np.sum(ps.a[sel] * np.exp(-2j * np.pi * f * ps.delay_s[sel]))
        assert abs(h) <= np.sum(fs[sel]) * (1 + 1e-12)
    # every material used outside its validity range is named in the warnings
    used = {int(scene.faces.material[p]) for i in range(ps.num_paths)
            for t, p in zip(ps.types[i, :ps.num_interactions[i]],
                            ps.primitives[i, :ps.num_interactions[i]]) if t != D}
    for m in used:
        for w in scene.materials[m].validity_warnings([f]):
            assert w in ps.metadata["warnings"], w
    return ps


@quick
@given(rooms(), log_frequencies, st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0, 0), (2, 2, 0), (1, 1, 1)]))
def test_energy_bounds_rooms(case, f, surface_model, orders):
    scene, (a, b) = case
    _energy(scene, a, [b], f, surface_model, *orders)


@pytest.mark.slow
@slow
@given(rooms(), st.one_of(log_frequencies, frequencies),
       st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0, 0), (2, 2, 0), (1, 1, 1), (5, 0, 0)]))
def test_energy_bounds_rooms_slow(case, f, surface_model, orders):
    scene, (a, b) = case
    _energy(scene, a, [b], f, surface_model, *orders)


@quick
@given(streets(n_points=3), log_frequencies, st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0, 0), (1, 2, 0), (1, 0, 1)]))
def test_energy_bounds_streets(case, f, surface_model, orders):
    scene, points = case
    _energy(scene, points[0], points[1:], f, surface_model, *orders)


@pytest.mark.slow
@slow
@given(streets(n_points=3), st.one_of(log_frequencies, frequencies),
       st.sampled_from(["sionna_slab", "multilayer"]),
       st.sampled_from([(3, 0, 0), (1, 2, 0), (1, 0, 1), (2, 0, 1), (0, 0, 2)]))
def test_energy_bounds_streets_slow(case, f, surface_model, orders):
    scene, points = case
    _energy(scene, points[0], points[1:], f, surface_model, *orders)
