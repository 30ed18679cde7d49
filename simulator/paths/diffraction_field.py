"""Physical stage of diffracted paths: UTD operators, spreading, lossy-wedge models.

For every diffraction of every traced path (rows ``(path, slot)`` with type
``D``) this module computes, once and frequency-free (:func:`diffraction_geometry`):

- the wedge orientation: the 0-face is the face whose front side the incident
  ray comes from (Sionna RT's rule, ``swap_faces`` in ``utils/wedges.py``; if
  both faces are lit the scene's own 0-face is kept), the edge direction
  flipped with it so that ``t0 = n0 x e`` still points into the 0-face;
- the edge-fixed bases and angles ``beta0, phi', phi`` (:func:`raypath.physics.utd.edge_fixed_basis`);
- the distance parameter ``L`` and spreading factor ``A`` from the unfolded
  distances: ``s'`` from the previous source (the transmitter or the previous
  edge) and ``s`` to the next one (the next edge or the receiver). At a first
  diffraction the incident wave is spherical: ``L = s s' sin^2(beta0) / (s + s')``,
  ``A = sqrt(s' / (s (s + s')))``. At a later one it is astigmatic, with
  principal radii ``rho_1 = s'`` (caustic on the previous edge, across its
  ``phi_hat``) and ``rho_2 = rho_c + s'`` (across its ``beta0_hat``, mirrored by
  the reflections between), ``rho_c`` the previous caustic distance; the radius
  ``rho_e`` in the new edge-fixed plane of incidence follows from Euler's
  formula, ``L`` from the general astigmatic form of Kouyoumjian-Pathak
  (:func:`raypath.physics.utd.distance_parameter_astigmatic`) and ``A = sqrt(rho_e / (s
  (rho_e + s)))`` (straight edge: ``rho_c = rho_e``).

With ``1/s_1`` (``s_1`` the unfolded length to the first edge) as the path's
spreading instead of ``1/L``, a path with one diffraction gets Sionna RT's
``1/sqrt(s s' (s + s'))``; two parallel edges give ``1/sqrt(s1 s2 s3 (s1 + s2 + s3))``.

Paths with exactly two diffractions get two transition-zone corrections, so that
their field is continuous across the double shadow boundaries (where the path over
one edge alone appears) and right when source and edges are nearly in line:
:func:`transition_zone_parameters` blends each edge's ``L`` between its plain value and
the single-edge path's, and :func:`diffraction_slope_operators` adds
Kouyoumjian-Pathak slope diffraction at the second edge
(``raypath.simulator.paths.field.interaction_operators`` carries it along the path).

Per frequency (:func:`diffraction_operators`, vectorised over rows x
frequencies) the 3 x 3 world operator of each diffraction, ``D A`` included:

``"pec"``
    Kouyoumjian-Pathak for a perfect conductor, ``M = -Ds A b b'^T - Dh A p p'^T``
    (``b, p`` the ``beta0_hat`` and ``phi_hat`` vectors, primes incident).
``"luebbers"`` (default)
    Luebbers' heuristic: the reflection-boundary terms weighted by the 0-face
    reflection at the incident ray's angle and the n-face reflection at the
    diffracted ray's angle (the angles of
    :func:`raypath.physics.utd.luebbers_reflection_coefficients`), with the coefficients
    of the solver's own surface model (Sionna's single slab or the exact stack).
    Deliberate generalisation: the weight is the face's full reflection operator
    expressed in the edge-fixed bases (``-W`` of :func:`_face_weight`), which at
    ``beta0 = pi/2`` is Luebbers' ``diag(R_TE, R_TM)`` and at oblique incidence
    keeps the TE/TM coupling that Luebbers neglects; so the diffracted field
    cancels the jump of the solver's reflected paths on both reflection
    boundaries at any ``beta0``.
``"sionna"``
    Sionna RT 2.2's combination (``RadioMaterial._diffraction_matrix``):
    ``B_out [R_0 (T0 - T2) + R_n (T1 - T3)] B_in^T`` times its prefactor, where
    ``T0..T3`` are the cotangent terms (ISB-, ISB+, 0-face and n-face RSB, as in
    :func:`raypath.physics.utd.boundary_offsets`), ``R_0`` and ``R_n`` the single-slab
    reflection matrices of the faces at the *incident* ray's angle on each face,
    rotated from the incident ``phi_hat'`` basis to the ``phi_hat`` basis of the
    face's reflection-shadow-boundary direction, ``R_n = -I`` when ``n pi > pi +
    phi'``, and the components in the shadow-boundary basis used unchanged in the
    diffracted ray's basis (Hashimoto's approach, as Sionna). Deviation: exactly
    on a boundary raypath's uniform term takes the mean of the one-sided limits
    (Sionna takes the positive side); the two differ only there.
``"holm"``
    Holm's heuristic (IEEE TAP 48(8), 2000, in the form of
    :func:`raypath.physics.utd.holm_weights`): ``R0 T2 + Rn T3`` with both faces' reflection
    operators at the *incident* ray's angle on each face (the angles of the
    geometrical-optics reflected rays), and the incident term that is not singular
    (``T0`` while ``phi' < n pi / 2``, else ``T1``) weighted by the product
    ``F_n F_0`` of the two face weights (2 x 2, edge-fixed components; at ``beta0 =
    pi/2`` Holm's ``diag(R0_TE Rn_TE, R0_TM Rn_TM)``). Perfect conductors give
    ``F = diag(-1, 1)``, ``F_n F_0 = I``: exactly ``"pec"``.

References
----------
.. [1] R. G. Kouyoumjian, P. H. Pathak, Proc. IEEE 62(11), 1974 (D, L, A, astigmatic
   incidence, caustic distance of a straight edge).
.. [2] R. J. Luebbers, IEEE Trans. Antennas Propag. 32(1), 1984.
.. [3] Sionna RT 2.2.0, ``radio_materials/radio_material.py`` (``_diffraction_matrix``),
   ``path_solvers/field_calculator.py`` (spreading of diffracted paths).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from raypath.physics import utd
from raypath.physics.polarization import interface_operator
from raypath.simulator.errors import RaypathError
from raypath.simulator.interactions import InteractionType
from raypath.simulator.paths.models import DIFFRACTION_MODELS, DiffractionModel
from raypath.simulator.paths.surfaces import face_coefficients

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IntArray = npt.NDArray[np.int64]
NEAR_BOUNDARY_RAD = 1e-6
NEAR_BOUNDARY_SCALE = 1e-6
"""Within this angle [rad] of a shadow or reflection boundary the side of a UTD term is
taken from the presence of the matching geometrical-optics path, so that the total
field is continuous whatever the tolerances that decided that path."""


def check_model(name: str) -> str:
    """The model name, or a clear error naming the models."""
    if name not in DIFFRACTION_MODELS:
        raise RaypathError(f"diffraction model must be one of {', '.join(DIFFRACTION_MODELS)}, "
                           f"got {name!r}")
    return name


@dataclass(frozen=True, eq=False)
class DiffractionGeometry:
    """Frequency-free quantities of every diffraction (Q rows) of P traced paths.

    Attributes
    ----------
    path, slot, wedge : (Q,) int64
        Path index, interaction slot and wedge id of each diffraction.
    n, beta0, phi_prime, phi : (Q,) float64
        Exterior angle / pi [1] and the edge-fixed angles [rad] (0-face as oriented here).
    distance_parameter : (Q,) float64
        ``L`` [m].
    spreading : (Q,) float64
        ``A`` [m^-1/2].
    k_in, k_out, e, n0, nn : (Q, 3) float64
        Ray directions, oriented edge and face normals (into the exterior).
    beta_in, phi_in, beta_out, phi_out : (Q, 3) float64
        Edge-fixed unit vectors (:class:`raypath.physics.utd.EdgeFixedBasis`).
    face0, facen : (Q,) int64
        Face ids of the oriented 0-face and n-face.
    first_length : (P,) float64
        Unfolded length [m] from the transmitter to the first diffraction (the whole
        length for paths without one): the path spreading is ``1 / first_length``.
    boundary_side : (Q, 4) float64
        For terms within ``NEAR_BOUNDARY_RAD`` of their shadow or reflection boundary
        (or whose boundary ray passes within ``NEAR_BOUNDARY_SCALE`` times the scene
        size of the edge):
        +1 if the solver found the geometrical-optics path of that boundary (the same
        sequence without this diffraction, or with a reflection on the 0-face or the
        n-face in its place), -1 if not; 0 elsewhere (the side follows the angles).
    slope_role : (Q,) int64
        1 for the first and 2 for the second diffraction of a path with exactly two, 0
        otherwise (slope diffraction, :func:`diffraction_slope_operators`).
    slope_scale : (Q,) float64
        On role-2 rows ``(phi_hat'_2 . phi_hat_1) / (s1 sin(beta0_1) sin(beta0_2))`` [1/m]
        (``phi_hat_1`` carried through the reflections between, ``s1`` the unfolded
        distance between the edges): ``d phi_1 / dn`` along edge 2's ``phi_hat'``, over
        ``sin(beta0_2)``; 0 elsewhere.
    """

    path: IntArray
    slot: IntArray
    wedge: IntArray
    n: FloatArray
    beta0: FloatArray
    phi_prime: FloatArray
    phi: FloatArray
    distance_parameter: FloatArray
    spreading: FloatArray
    k_in: FloatArray
    k_out: FloatArray
    e: FloatArray
    n0: FloatArray
    nn: FloatArray
    beta_in: FloatArray
    phi_in: FloatArray
    beta_out: FloatArray
    phi_out: FloatArray
    face0: IntArray
    facen: IntArray
    first_length: FloatArray
    boundary_side: FloatArray
    slope_role: IntArray | None = None
    slope_scale: FloatArray | None = None

    def rows_at(self, slot: int) -> IntArray:
        return np.flatnonzero(self.slot == slot)


def diffraction_geometry(scene, geometry, kinematics) -> DiffractionGeometry:
    """Frequency-free diffraction quantities of traced paths (see the module docstring)."""
    g, kin = geometry, kinematics
    pending, first = _edge_passes(scene, g, kin)
    seg = kin.segment_length                                  # (P, w + 1)
    p_count = g.vertices.shape[0]
    # s: unfolded distance from each diffraction to the next source point (the next
    # diffraction or the receiver), from cumulative lengths along the polyline.
    cum = np.concatenate([np.zeros((p_count, 1)), np.cumsum(seg, axis=1)], axis=1)
    cols = _edge_columns(scene.wedges, pending, cum, _next_anchors(g))

    def cat(key, shape=()):
        return (np.concatenate(cols[key]) if cols[key] else np.zeros((0,) + shape))

    first = np.where(np.isnan(first), kin.length, first)
    n_all, phi_all, phip_all = cat("n"), cat("phi"), cat("phi_prime")
    big_l_all, spread_all = transition_zone_parameters(
        cat("path").astype(np.int64), cat("slot").astype(np.int64), n_all, phi_all, phip_all,
        cat("beta0"), cat("L"), cat("A"), cat("s_in"), cat("s_out"))
    cols["L"], cols["A"] = [big_l_all], [spread_all]
    role = _slope_roles(cat("path").astype(np.int64), cat("slot").astype(np.int64))
    slope_scale = np.where(role == 2, cat("slope"), 0.0)
    offset_m = cat("L") / np.maximum(np.sin(cat("beta0")), 1e-300)   # ~ s s' / (s + s')
    side = _boundary_sides(g, cat("path").astype(np.int64), cat("slot").astype(np.int64),
                           n_all, phi_all, phip_all, cat("f0").astype(np.int64),
                           cat("fn").astype(np.int64), offset_m, float(scene.scale))
    return DiffractionGeometry(
        path=cat("path").astype(np.int64), slot=cat("slot").astype(np.int64),
        wedge=cat("wedge").astype(np.int64), n=cat("n"), beta0=cat("beta0"),
        phi_prime=cat("phi_prime"), phi=cat("phi"), distance_parameter=cat("L"),
        spreading=cat("A"), k_in=cat("k_in", (3,)), k_out=cat("k_out", (3,)), e=cat("e", (3,)),
        n0=cat("n0", (3,)), nn=cat("nn", (3,)), beta_in=cat("b_in", (3,)),
        phi_in=cat("p_in", (3,)), beta_out=cat("b_out", (3,)), phi_out=cat("p_out", (3,)),
        face0=cat("f0").astype(np.int64), facen=cat("fn").astype(np.int64), first_length=first,
        boundary_side=side, slope_role=role, slope_scale=slope_scale)



def _edge_passes(scene, g, kin) -> tuple[list[dict], FloatArray]:
    """Walk every path's interactions in order, carrying the unfolded distance since the
    last source point, the caustic distance of the last edge and its wavefront
    directions (mirrored by reflections since). Per diffraction slot: the edge-fixed
    bases, the incident wavefront radii (``rho_e``, ``rho_1``, ``rho_2``) and the slope
    scale of a following diffraction; and per path the unfolded length to its first
    diffraction (NaN where it has none)."""
    p_count, w = g.vertices.shape[0], g.vertices.shape[1]
    wd = scene.wedges
    faces = scene.faces
    seg = kin.segment_length                                  # (P, w + 1)
    since = np.zeros(p_count)                                  # unfolded distance since source
    rho_c = np.full(p_count, np.nan)                           # caustic distance of last edge
    beta_dir = np.zeros((p_count, 3))                          # its beta0_hat, mirrored since
    phi_dir = np.zeros((p_count, 3))
    first = np.full(p_count, np.nan)
    prev_sin_b = np.full(p_count, np.nan)
    pending: list[dict] = []
    for i in range(w + 1):
        live = np.flatnonzero(g.num_interactions >= i)
        since[live] += seg[live, i]
        if i == w:
            break
        live = np.flatnonzero(g.num_interactions > i)
        t = g.types[live, i]
        refl = live[t == InteractionType.REFLECTION]
        if len(refl):
            nrm = faces.normal[g.primitives[refl, i]]
            for v in (beta_dir, phi_dir):
                v[refl] -= 2.0 * np.einsum("ij,ij->i", v[refl], nrm)[:, None] * nrm
        rows = live[t == InteractionType.DIFFRACTION]
        if not len(rows):
            continue
        wid = g.primitives[rows, i]
        k_in, k_out = kin.k[rows, i], kin.k[rows, i + 1]
        e, n0, nn = wd.direction[wid].copy(), wd.n0[wid].copy(), wd.nn[wid].copy()
        f0, fn = wd.face0[wid].copy(), wd.facen[wid].copy()
        swap = np.einsum("ij,ij->i", k_in, n0) > 0            # source behind the 0-face
        e[swap] = -e[swap]
        n0[swap], nn[swap] = wd.nn[wid][swap], wd.n0[wid][swap]
        f0[swap], fn[swap] = wd.facen[wid][swap], wd.face0[wid][swap]
        basis = utd.edge_fixed_basis(e, n0, k_in, k_out, keller_tol=1e-6)
        s_in = since[rows].copy()
        first_d = np.isnan(rho_c[rows])
        first[rows[first_d]] = s_in[first_d]
        # Incident wavefront radii at this edge.
        rho_1 = s_in
        rho_2 = np.where(first_d, s_in, rho_c[rows] + s_in)
        u = e - np.einsum("ij,ij->i", e, k_in)[:, None] * k_in
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        cos2 = np.where(first_d, 1.0, np.einsum("ij,ij->i", u, beta_dir[rows]) ** 2)
        inv_rho_e = cos2 / rho_2 + (1.0 - cos2) / rho_1
        rho_e = np.where(first_d, s_in, 1.0 / inv_rho_e)
        sigma = np.einsum("ij,ij->i", basis.phi_hat_in, phi_dir[rows])
        slope_scale = np.where(first_d, 0.0, sigma / (s_in * prev_sin_b[rows]
                                                      * np.sin(basis.beta0)))
        prev_sin_b[rows] = np.sin(basis.beta0)
        pending.append(dict(rows=rows, slot=i, wid=wid, e=e, n0=n0, nn=nn, f0=f0, fn=fn,
                            basis=basis, k_in=k_in, k_out=k_out, s_in=s_in, first_d=first_d,
                            rho_e=rho_e, rho_1=rho_1, rho_2=rho_2, slope_scale=slope_scale))
        rho_c[rows] = rho_e
        beta_dir[rows] = basis.beta0_hat_out
        phi_dir[rows] = basis.phi_hat_out
        since[rows] = 0.0
    return pending, first


def _next_anchors(g) -> IntArray:
    """(P, max(w, 1)): for each interaction slot, the polyline index of the next source
    point after it (the next diffraction, else the receiver)."""
    p_count, w = g.vertices.shape[0], g.vertices.shape[1]
    anchor_after = np.zeros((p_count, max(w, 1)), np.int64)
    nxt = g.num_interactions + 1
    for i in range(w - 1, -1, -1):
        anchor_after[:, i] = nxt
        is_d = (g.num_interactions > i) & (g.types[:, i] == InteractionType.DIFFRACTION)
        nxt = np.where(is_d, i + 1, nxt)
    return anchor_after


def _edge_columns(wd, pending: list[dict], cum: FloatArray, anchor_after: IntArray
                  ) -> dict[str, list]:
    """Per diffraction (one list entry per slot): path, slot, wedge, angles, distance
    parameter ``L`` and spreading ``A`` (before the transition-zone correction),
    directions, bases, faces, distances and slope scale."""
    cols: dict[str, list] = {k: [] for k in ("path", "slot", "wedge", "n", "beta0", "phi_prime",
                                             "phi", "L", "A", "k_in", "k_out", "e", "n0", "nn",
                                             "b_in", "p_in", "b_out", "p_out", "f0", "fn",
                                             "s_in", "s_out", "slope")}
    for item in pending:
        rows, i, b = item["rows"], item["slot"], item["basis"]
        s_out = cum[rows, anchor_after[rows, i]] - cum[rows, i + 1]
        sin2 = np.sin(b.beta0) ** 2
        big_l = np.where(item["first_d"], s_out * item["s_in"] * sin2 / (s_out + item["s_in"]),
                         utd.distance_parameter_astigmatic(s_out, item["rho_e"], item["rho_1"],
                                                           item["rho_2"], b.beta0))
        rho_e = item["rho_e"]
        spread = np.sqrt(rho_e / (s_out * (rho_e + s_out)))
        n_w = wd.n[item["wid"]]
        for key, val in (("path", rows), ("slot", np.full(len(rows), i)), ("wedge", item["wid"]),
                         ("n", n_w), ("beta0", b.beta0),
                         ("phi_prime", np.clip(b.phi_prime, 0.0, n_w * np.pi)),
                         ("phi", np.clip(b.phi, 0.0, n_w * np.pi)), ("L", big_l), ("A", spread),
                         ("k_in", item["k_in"]), ("k_out", item["k_out"]), ("e", item["e"]),
                         ("n0", item["n0"]), ("nn", item["nn"]), ("b_in", b.beta0_hat_in),
                         ("p_in", b.phi_hat_in), ("b_out", b.beta0_hat_out),
                         ("p_out", b.phi_hat_out), ("f0", item["f0"]), ("fn", item["fn"]),
                         ("s_in", item["s_in"]), ("s_out", s_out),
                         ("slope", item["slope_scale"])):
            cols[key].append(val)
    return cols

def _pair_rows(path, slot):
    """Row indices (first, second) of the paths with exactly two diffractions."""
    order = np.lexsort((slot, path))
    p_sorted = path[order]
    if not len(p_sorted):
        return order, order
    counts = np.bincount(p_sorted)
    two = counts[p_sorted] == 2
    starts = np.r_[True, p_sorted[1:] != p_sorted[:-1]]
    return order[two & starts], order[two & ~starts]


def _slope_roles(path, slot) -> IntArray:
    role = np.zeros(len(path), np.int64)
    i, j = _pair_rows(path, slot)
    role[i], role[j] = 1, 2
    return role


def _boundary_closeness(n, phi, phi_prime, big_l):
    """``min_i L a_i`` [m] over the terms whose boundary lies in the wedge's exterior:
    ``k`` times it is the squared Fresnel parameter of the nearest shadow or reflection
    boundary (0 on it)."""
    eps, m = utd.boundary_offsets(n, phi, phi_prime)                       # (4, Q)
    a = 2.0 * np.sin(eps / 2.0) ** 2
    real = m == np.array([0, 0, 0, 1])[:, None]
    return big_l * np.min(np.where(real, a, np.inf), axis=0)


def transition_zone_parameters(path, slot, n, phi, phi_prime, beta0, big_l, spread, s_in,
                               s_out) -> tuple[FloatArray, FloatArray]:
    """Distance parameters ``L`` [m] and spreading factors ``A`` [m^-1/2] of paths with two
    diffractions, made continuous across the double shadow boundaries.

    For a path source -> edge 1 -> edge 2 -> observer (unfolded distances ``s0, s1, s2``;
    reflections in between allowed) plain UTD uses the *near* values: ``L1 = s0 s1 /
    (s0 + s1) sin^2 b1`` and, for the astigmatic wave from edge 1, ``L2``, ``A2`` of the
    general Kouyoumjian-Pathak form. Where the observer crosses a shadow or reflection
    boundary of edge 2 (``X2 = 0`` below), the path over edge 1 alone appears; it carries
    ``L1`` with ``s = s1 + s2``, so continuity needs the *far* value ``L1f = s0 (s1 + s2) /
    (s0 + s1 + s2) sin^2 b1`` there (edge 2's own jump already matches with the near
    ``L2``, ``A2``). Where edge 2 crosses a boundary of edge 1 (``X1 = 0``), the path over
    edge 2 alone appears, lit by the source's spherical wave: continuity needs edge 2's
    ``L2f = (s0 + s1) s2 / (s0 + s1 + s2) sin^2 b2`` there (edge 1's own jump matches with
    its near ``L1``). Both are met by::

        h = X1 / (X1 + X2)
        L1 = L1n + h (L1f - L1n),   L2 = L2f + h (L2n - L2f)

    with ``X_i = min_t L_i a_t`` over the edge's terms (:func:`_boundary_closeness`;
    ``k X_i`` is the squared Fresnel parameter of its nearest boundary, so ``h`` is
    frequency-free): ``h = 1`` on every boundary of edge 2, ``h = 0`` on every boundary of
    edge 1, and ``h = 1/2`` where both hold at once (source, both edges and observer in
    line, where no choice of ``L`` is continuous). Outside both transition zones ``F(k L a)
    -> 1`` whatever ``L``, so the result tends to plain UTD there. The construction (length
    parameters chosen per edge so that the field is continuous, cf. Andersen 1997, whose own
    choice was not at hand) is this module's; ``validation/double_knife_edge.py`` compares
    it with the Fresnel-Kirchhoff double integral. Paths with one or three or more
    diffractions keep the plain values.

    The spreading factors stay Kouyoumjian-Pathak's. For parallel edges (the double knife
    edge) the astigmatic ``A2`` equals the spherical one of the edge-2 path on edge 1's
    boundaries, so the field is exactly continuous there; for skew edges they differ by
    the ratio of the wavefront radii along edge 2 (``rho_e`` by Euler's formula against
    ``s0 + s1``), and replacing ``A2`` there too was tried and dropped: it broke
    reciprocity (13 % on a DD path of simple_wedge, 3e-8 without).

    Parameters
    ----------
    path, slot : (Q,) int64
        Path and slot of each diffraction row.
    n, phi, phi_prime, beta0 : (Q,) float64
        Wedge angle / pi [1] and edge-fixed angles [rad].
    big_l, spread : (Q,) float64
        Plain UTD ``L`` [m] and ``A`` [m^-1/2].
    s_in, s_out : (Q,) float64
        Unfolded distances [m] from the previous source point (transmitter or edge) and to
        the next one (edge or receiver).

    Returns
    -------
    (big_l, spread) : tuple of (Q,) float64
    """
    big_l, spread = big_l.copy(), spread.copy()
    q = len(path)
    if q < 2:
        return big_l, spread
    first_idx, second_idx = _pair_rows(path, slot)
    if not len(first_idx):
        return big_l, spread
    i, j = first_idx, second_idx
    s0, s1, s2 = s_in[i], s_out[i], s_out[j]
    x1 = _boundary_closeness(n[i], phi[i], phi_prime[i], big_l[i])
    x2 = _boundary_closeness(n[j], phi[j], phi_prime[j], big_l[j])
    tot = x1 + x2
    h = np.where(tot > 0, x1 / np.where(tot > 0, tot, 1.0), 0.5)
    l1f = s0 * (s1 + s2) / (s0 + s1 + s2) * np.sin(beta0[i]) ** 2
    l2f = (s0 + s1) * s2 / (s0 + s1 + s2) * np.sin(beta0[j]) ** 2
    big_l[i] = big_l[i] + h * (l1f - big_l[i])
    big_l[j] = l2f + h * (big_l[j] - l2f)
    return big_l, spread


def _path_keys(rx, n, types, prims) -> npt.NDArray[np.int64]:
    """(P, w + 2) int64 rows identifying paths: receiver, count, then type/primitive codes."""
    w = types.shape[1]
    codes = (types.astype(np.int64) << 40) | prims.astype(np.int64)
    codes = np.where(np.arange(w)[None, :] < n[:, None], codes, -1)
    return np.concatenate([rx[:, None], n[:, None], codes], axis=1)


def _boundary_sides(g, path, slot, n, phi, phi_prime, face0, facen, offset_m, scale
                    ) -> FloatArray:
    """``boundary_side`` of :class:`DiffractionGeometry` (Q, 4), by vectorised key lookup.

    A term is near its boundary within ``NEAR_BOUNDARY_RAD``, or where the boundary
    ray passes the edge closer than ``NEAR_BOUNDARY_SCALE * scale`` (about ``|eps| s s' /
    (s + s')``): the occlusion test of the geometrical-optics path is decided to about
    1e-7 of the scene size, so near an edge its decision may differ from the angles.
    """
    q = len(path)
    side = np.zeros((q, 4))
    if q == 0:
        return side
    eps, m = utd.boundary_offsets(n, phi, phi_prime)                # (4, Q)
    close = (np.abs(eps) < NEAR_BOUNDARY_RAD) | (np.abs(eps) * offset_m[None, :]
                                                 < NEAR_BOUNDARY_SCALE * scale)
    near = close & (m == np.array([0, 0, 0, 1])[:, None])
    rows = np.flatnonzero(near.any(axis=0))
    if not len(rows):
        return side
    w = g.types.shape[1]
    keys = _path_keys(g.rx, g.num_interactions, g.types, g.primitives)
    p, i = path[rows], slot[rows]
    t, pr, cnt = g.types[p].copy(), g.primitives[p].copy(), g.num_interactions[p]
    queries = []
    # ISB: the same sequence without this diffraction
    keep = np.arange(w)[None, :] != i[:, None]
    t_isb = np.zeros_like(t)
    p_isb = np.zeros_like(pr)
    order = np.argsort(~keep, axis=1, kind="stable")
    t_isb = np.take_along_axis(np.where(keep, t, 0), order, axis=1)
    p_isb = np.take_along_axis(np.where(keep, pr, 0), order, axis=1)
    queries.append(_path_keys(g.rx[p], cnt - 1, t_isb, p_isb))
    for face in (face0[rows], facen[rows]):
        tt, pp = t.copy(), pr.copy()
        tt[np.arange(len(rows)), i] = InteractionType.REFLECTION
        pp[np.arange(len(rows)), i] = face
        queries.append(_path_keys(g.rx[p], cnt, tt, pp))
    allk = np.concatenate([keys] + queries)
    _, inv = np.unique(allk, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    existing = np.zeros(inv.max() + 1, dtype=bool)
    existing[inv[:len(keys)]] = True
    found = [existing[inv[len(keys) + k * len(rows): len(keys) + (k + 1) * len(rows)]]
             for k in range(3)]
    lit = np.stack([found[0], found[0], found[1], found[2]])     # terms 0-3
    sign = np.where(lit, 1.0, -1.0)
    side[rows] = np.where(near[:, rows], sign, 0.0).T
    return side


def _terms(dg: DiffractionGeometry, kl: FloatArray) -> list[ComplexArray]:
    """The four cotangent terms ``T_i = cot(.) F(kL a_i)`` (Q, K), sides as in ``boundary_side``.

    Where a side is forced, the term is the analytic continuation of that side's branch
    (``sgn * G(sgn * eps)`` with the signed ``sin(eps/2)`` in the Faddeeva argument), so it
    stays smooth in ``eps`` through the boundary instead of mirroring ``|eps|``.
    """
    from scipy.special import wofz

    eps, _ = utd.boundary_offsets(dg.n, dg.phi, dg.phi_prime)        # (4, Q)
    n = dg.n[:, None]
    out = []
    for i in range(4):
        t = utd.cot_f_term(eps[i][:, None], n, kl)
        forced = np.flatnonzero(dg.boundary_side[:, i] != 0)
        if len(forced):
            sgn = dg.boundary_side[forced, i][:, None]
            e = sgn * eps[i][forced][:, None]
            nf = n[forced]
            ratio = nf * np.cos(e / (2.0 * nf)) * np.sinc(e / (2.0 * np.pi)) / np.sinc(
                e / (2.0 * np.pi * nf))
            z = np.sqrt(2.0 * kl[forced]) * np.sin(e / 2.0) * np.exp(0.75j * np.pi)
            t = np.array(np.broadcast_to(t, np.broadcast_shapes(t.shape, kl.shape)))
            t[forced] = (sgn * np.sqrt(kl[forced]) * np.sqrt(2.0 * np.pi) * np.exp(0.25j * np.pi)
                         * ratio * wofz(z))
        out.append(t)
    return out


def _face_reflection(scene, face: IntArray, cos_theta: FloatArray, f: FloatArray,
                     surface_model: str) -> tuple[ComplexArray, ComplexArray]:
    """TE and TM reflection coefficients (Q, K) of faces ``face`` at ``cos_theta`` (Q,)."""
    theta = np.arccos(np.clip(cos_theta, 0.0, 1.0))
    r_te, r_tm, _, _ = face_coefficients(scene, face, theta, f, surface_model)
    return r_te, r_tm


def _outer(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[:, None, :, None] * b[:, None, None, :]


def diffraction_operators(scene, dg: DiffractionGeometry, frequencies_hz: FloatArray,
                          model: DiffractionModel = "luebbers",
                          surface_model: str = "sionna_slab") -> ComplexArray:
    """3 x 3 world operators ``D A`` (Q, K, 3, 3) of every diffraction at K frequencies [Hz]."""
    from raypath.physics.materials import SPEED_OF_LIGHT

    check_model(model)
    f = np.asarray(frequencies_hz, dtype=np.float64)
    q = len(dg.path)
    if q == 0:
        return np.zeros((0, len(f), 3, 3), np.complex128)
    k = 2.0 * np.pi * f[None, :] / SPEED_OF_LIGHT                  # (1, K)
    big_l = dg.distance_parameter[:, None]
    spread = dg.spreading[:, None, None, None]
    if model == "sionna":
        return spread * _sionna_operator(scene, dg, f, k, surface_model)
    return spread * _operator_from_terms(scene, dg, f, k, model, surface_model,
                                         _terms(dg, k * big_l))


def _operator_from_terms(scene, dg, f, k, model, surface_model, terms) -> ComplexArray:
    """The world operator (Q, K, 3, 3) of the non-Sionna models from the four terms, no A."""
    pre = _prefactor(dg, k)[..., None, None]
    b_in = np.stack([dg.beta_in, dg.phi_in], axis=-1)[:, None]           # (Q, 1, 3, 2)
    b_out = np.stack([dg.beta_out, dg.phi_out], axis=-1)[:, None]
    b_in_t = np.swapaxes(b_in, -1, -2)
    incident = (terms[0] + terms[1])[..., None, None] * (b_out @ b_in_t)
    if model == "pec":
        weights = [np.diag([-1.0, 1.0]), np.diag([-1.0, 1.0])]
        faces = [b_out @ w @ b_in_t for w in weights]
    else:
        sin_b = np.sin(dg.beta0)
        cos0 = sin_b * np.abs(np.sin(dg.phi_prime))
        # Luebbers: n-face at the diffracted ray's angle; Holm: at the incident ray's.
        psi_n = dg.phi_prime if model == "holm" else dg.phi
        cosn = sin_b * np.abs(np.sin(dg.n * np.pi - psi_n))
        w2 = [_face_weight(scene, dg, normal, face, cos_i, f, surface_model, b_in)
              for normal, face, cos_i in ((dg.n0, dg.face0, cos0), (dg.nn, dg.facen, cosn))]
        faces = [b_out @ w @ b_in_t for w in w2]
        if model == "holm":
            far = (dg.phi_prime >= 0.5 * dg.n * np.pi)[:, None, None, None]
            both = b_out @ (w2[1] @ w2[0]) @ b_in_t              # R0 Rn
            plain = b_out @ b_in_t
            incident = (terms[0][..., None, None] * np.where(far, plain, both)
                        + terms[1][..., None, None] * np.where(far, both, plain))
    return -pre * (incident + terms[2][..., None, None] * faces[0]
                   + terms[3][..., None, None] * faces[1])


def _term_derivatives(dg: DiffractionGeometry, kl: FloatArray, wrt: str) -> list[ComplexArray]:
    """d T_i / d phi or d phi' (Q, K) of the four terms (continuous through the boundaries)."""
    eps, _ = utd.boundary_offsets(dg.n, dg.phi, dg.phi_prime)        # (4, Q)
    n = dg.n[:, None]
    slope = utd.D_EPS_D_PHI if wrt == "phi" else utd.D_EPS_D_PHI_PRIME
    return [slope[i] * np.sqrt(kl) * utd.scaled_cot_f_derivative(
        eps[i][:, None], n, kl, utd.BOUNDARY_TOL_RAD) for i in range(4)]


def diffraction_slope_operators(scene, dg: DiffractionGeometry, frequencies_hz: FloatArray,
                                model: DiffractionModel = "luebbers",
                                surface_model: str = "sionna_slab") -> ComplexArray:
    """Slope-diffraction operators (Q, K, 3, 3) of the paths with two diffractions.

    Kouyoumjian-Pathak slope diffraction [1]: an incident field whose derivative across the
    ray (along ``phi_hat'``) is ``du/dn`` adds ``(1 / (j k sin b0)) (du/dn) dD/dphi' A
    exp(-j k s)`` to the diffracted field. Edge 2 of a DD path is lit by the field diffracted
    by edge 1, whose transverse derivative at edge 2 is ``(d phi_1 / dn) dD_1/dphi_1 A_1``;
    so the path operator ``M2 ... M1`` gains ``S2 ... S1`` with

    - role 1 (edge 1): ``S1 = dM1/dphi`` (the operator of ``dD/dphi``, ``A`` included);
    - role 2 (edge 2): ``S2 = slope_scale / (j k) * dM2/dphi'``;

    (``...`` the reflections between, applied to both). This is a first-order effect where
    edge 2 lies in edge 1's transition zone, where ``dD_1/dphi`` is of order ``k L`` (the
    double knife edge with source and edges nearly in line: Andersen 1997, Tzaras-Saunders
    2001 add it for the same reason); it is continuous (the terms' derivatives are), so
    it keeps the field continuous. Face weights of the lossy models are held at their
    values (their angle dependence is heuristic); ``"sionna"`` has no slope term (zeros).
    Rows of other paths are zero.
    """
    from raypath.physics.materials import SPEED_OF_LIGHT

    check_model(model)
    f = np.asarray(frequencies_hz, dtype=np.float64)
    q = len(dg.path)
    out = np.zeros((q, len(f), 3, 3), np.complex128)
    role = dg.slope_role if dg.slope_role is not None else np.zeros(q, np.int64)
    if q == 0 or model == "sionna" or not np.any(role):
        return out
    k = 2.0 * np.pi * f[None, :] / SPEED_OF_LIGHT
    kl = k * dg.distance_parameter[:, None]
    spread = dg.spreading[:, None, None, None]
    for r, wrt in ((1, "phi"), (2, "phi_prime")):
        rows = np.flatnonzero(role == r)
        if not len(rows):
            continue
        sub = _subset(dg, rows)
        op = spread[rows] * _operator_from_terms(scene, sub, f, k, model, surface_model,
                                                 _term_derivatives(sub, kl[rows], wrt))
        if r == 2:
            op = op * (dg.slope_scale[rows][:, None] / (1j * k))[..., None, None]
        out[rows] = op
    return out


def _subset(dg: DiffractionGeometry, rows: IntArray) -> DiffractionGeometry:
    """The rows ``rows`` of ``dg`` (per-path ``first_length`` kept whole)."""
    from dataclasses import fields, replace

    per_row = {fl.name: getattr(dg, fl.name)[rows] for fl in fields(dg)
               if fl.name != "first_length" and getattr(dg, fl.name) is not None}
    return replace(dg, **per_row)


def _face_weight(scene, dg, normal, face, cos_i, f, surface_model, b_in):
    """Edge-fixed weight (Q, K, 2, 2) of a reflection-boundary term: the face's reflection.

    ``-W``, ``W = B_sb^T M_refl B_in`` with ``M_refl`` the face's
    reflection operator from the incident direction to its mirror image ``k_sb`` and
    ``B_sb`` the edge-fixed basis of ``k_sb``. At ``beta0 = pi/2`` this is Luebbers'
    ``diag(R_TE, R_TM)``; at oblique incidence it keeps the TE/TM coupling that [2]
    neglects, so that the term's jump equals the reflected path's field exactly.
    """
    ki, e = dg.k_in, dg.e
    k_sb = ki - 2.0 * np.einsum("ij,ij->i", ki, normal)[:, None] * normal
    k_sb /= np.linalg.norm(k_sb, axis=1, keepdims=True)
    p_sb = np.cross(e, k_sb)
    p_sb /= np.linalg.norm(p_sb, axis=1, keepdims=True)
    b_sb = np.stack([np.cross(k_sb, p_sb), p_sb], axis=-1)[:, None]       # (Q, 1, 3, 2)
    r_te, r_tm = _face_reflection(scene, face, cos_i, f, surface_model)
    refl = interface_operator(ki[:, None], k_sb[:, None], normal[:, None], r_te, r_tm)
    w = np.swapaxes(b_sb, -1, -2) @ refl @ b_in                           # (Q, K, 2, 2)
    return -w


def _sionna_operator(scene, dg: DiffractionGeometry, f: FloatArray, k: FloatArray,
                     surface_model: str) -> ComplexArray:
    """Sionna RT 2.2's lossy-wedge diffraction matrix as a world operator (Q, K, 3, 3), no A."""
    terms = _terms(dg, k * dg.distance_parameter[:, None])
    pre = _prefactor(dg, k)
    d14 = pre * (terms[0] - terms[2])
    d23 = pre * (terms[1] - terms[3])
    ki, ko, e = dg.k_in, dg.k_out, dg.e

    def unit(v):
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    def basis(k_dir, first):      # (Q, 3, 2): columns s and p = s x k (Sionna's convention)
        return np.stack([first, np.cross(first, k_dir)], axis=-1)

    phi_hat_p = unit(np.cross(ki, e))
    b_in = basis(ki, phi_hat_p)
    b_out = basis(ko, -unit(np.cross(ko, e)))
    mats = []
    for normal, face in ((dg.n0, dg.face0), (dg.nn, dg.facen)):
        k_sb = unit(ki - 2.0 * np.einsum("ij,ij->i", ki, normal)[:, None] * normal)
        b_sb = basis(k_sb, -unit(np.cross(k_sb, e)))
        cos_i = np.abs(np.einsum("ij,ij->i", ki, normal))
        r_te, r_tm = _face_reflection(scene, face, cos_i, f, surface_model)
        iop = interface_operator(ki[:, None], k_sb[:, None], normal[:, None], r_te, r_tm)
        mats.append(np.swapaxes(b_sb, 1, 2)[:, None] @ iop @ b_in[:, None])   # (Q, K, 2, 2)
    r0, rn = mats
    wide = dg.n * np.pi > np.pi + dg.phi_prime
    rn = np.where(wide[:, None, None, None], -np.eye(2), rn)
    x = r0 * d14[..., None, None] + rn * d23[..., None, None]
    return b_out[:, None] @ x @ np.swapaxes(b_in, 1, 2)[:, None]


def _prefactor(dg: DiffractionGeometry, k: FloatArray) -> ComplexArray:
    """``-exp(-j pi/4) / (2 n sqrt(2 pi k) sin(beta0))`` (Q, K) [m^1/2] of [1]."""
    return -np.exp(-0.25j * np.pi) / (2.0 * dg.n[:, None] * np.sqrt(2.0 * np.pi * k)
                                      * np.sin(dg.beta0)[:, None])


def path_spreading(dg: DiffractionGeometry) -> FloatArray:
    """Spreading (P,) [1/m] before the per-edge factors: ``1 / s_1`` (``1 / L`` without edges)."""
    return 1.0 / dg.first_length
