"""Numerical modes of a tunnel cross-section with lossy walls (straight or curved).

The low-order modes of a tunnel many wavelengths across are nearly TEM hybrid modes,
linearly polarised (E along the lateral axis, ``"H"``, or vertical, ``"V"``), whose
transverse profile ``psi`` solves the scalar Helmholtz equation of the cross-section
with an impedance boundary condition [1]_ [2]_. Near grazing, a wall reflects a plane
wave with ``r ~ -1 + 2 psi_g nu`` (``psi_g`` the grazing angle), which is the Robin
condition ``d psi / dn_out = -j (k / nu) psi`` on the exterior normal, with
``nu = n_pol^2 nu_TM + t_pol^2 nu_TE`` for the share of the polarisation normal to
the wall (``n_pol``, TM) and along it (``t_pol``, TE); for a half-space
``nu_TE = 1 / sqrt(eta - 1)``, ``nu_TM = eta / sqrt(eta - 1)``. Here ``nu`` is read
off the material's own reflection coefficients at a grazing angle of 1e-4 rad, so
layer stacks work too. To first order in ``nu / (k a)`` this gives exactly the EH11
rates of Emslie et al. (rectangular) and Marcatili-Schmeltzer (circular); the
cross-polarised coupling at curved walls (second order) is left out.

Bends: in cylindrical coordinates about the centre of curvature (radius ``r``, axis
radius ``R``, ``rho = r / R``), a field ``psi(r, z) exp(-j beta s)`` with ``s`` the arc
length along the axis solves, in weak form,
``int rho grad psi . grad v - k^2 int rho psi v + beta^2 int psi v / rho
+ boundary = 0``, symmetric in ``psi`` and ``v``: the exact equivalent of the
"tilted index" ``n^2 = rho^2`` of the conformal mapping, which makes the low modes
cling to the outer wall (whispering-gallery modes) when ``a^3 >> lambda^2 R`` [3]_.

Discretisation: P1 finite elements on a Delaunay mesh of the (convex) profile, the arc
boundaries with their exact normals; the generalised eigenproblem
``A psi = (beta^2 - k^2) M psi`` (complex symmetric ``A``) by shift-invert ARPACK near
the least attenuated modes. Modes are normalised ``psi^T M psi = 1`` (unconjugated,
the biorthogonality of a complex symmetric problem), so that a field ``F`` on the
cross-section has the modal amplitudes ``c = psi^T M F``.

References
----------
.. [1] A. G. Emslie, R. L. Lagace, P. F. Strong, IEEE Trans. Antennas Propag. 23(2),
   192-205, 1975.
.. [2] E. A. J. Marcatili, R. A. Schmeltzer, Bell Syst. Tech. J. 43, 1783-1809, 1964.
.. [3] S. F. Mahmoud, J. R. Wait, "Guided electromagnetic waves in a curved rectangular
   mine tunnel", Radio Sci. 9(5), 567-572, 1974.
.. [4] D. G. Dudley, M. Lienard, S. F. Mahmoud, P. Degauque, "Wireless propagation in
   tunnels", IEEE Antennas Propag. Mag. 49(2), 11-26, 2007 (ray, mode and hybrid
   methods).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import Delaunay

from raypath.physics.materials import SPEED_OF_LIGHT, LayerStack
from raypath.physics.multilayer import fresnel_coefficients, stack_coefficients
from raypath.simulator.tunnel.rays import TunnelInputError
from raypath.visibility.tunnel_geometry import CircularProfile, RectangularProfile

FloatArray = npt.NDArray[np.float64]

GRAZING_RAD = 1e-4
"""Grazing angle at which the wall parameter ``nu = (1 + r) / (2 psi_g)`` is read [rad]."""


# -- meshes of the cross-section ----------------------------------------------------------

@dataclass(frozen=True)
class CrossSectionMesh:
    """A triangulated tunnel profile in ``(u, v)``: ``u`` lateral to the left of the
    axis [m], ``v`` the height above the floor [m] (z)."""

    nodes: FloatArray
    """Node coordinates (N, 2) [m]."""
    triangles: np.ndarray
    """Node indices of each triangle (T, 3), counter-clockwise."""
    edges: np.ndarray
    """Boundary edges (E, 2)."""
    edge_role: np.ndarray
    """Material role of each boundary edge (E,) str: walls, floor, ceiling."""
    edge_normal: FloatArray
    """Exterior unit normal of the wall at each edge midpoint (E, 2)."""
    delaunay: Delaunay

    @property
    def area(self) -> float:
        p = self.nodes[self.triangles]
        return float(0.5 * np.sum(np.abs(_cross2(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))))

    def interpolation(self, points: npt.ArrayLike) -> sp.csr_matrix:
        """Sparse (n, N) matrix of P1 interpolation weights at ``points`` (n, 2) [m];
        points outside the mesh (by rounding) take their nearest node."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        simplex = self.delaunay.find_simplex(pts)
        rows, cols, vals = [], [], []
        inside = np.flatnonzero(simplex >= 0)
        if inside.size:
            t = self.delaunay.transform[simplex[inside]]
            b = np.einsum("ijk,ik->ij", t[:, :2], pts[inside] - t[:, 2])
            bary = np.concatenate([b, 1.0 - b.sum(axis=1, keepdims=True)], axis=1)
            rows.append(np.repeat(inside, 3))
            cols.append(self.delaunay.simplices[simplex[inside]].ravel())
            vals.append(bary.ravel())
        outside = np.flatnonzero(simplex < 0)
        if outside.size:
            d = np.linalg.norm(pts[outside, None, :] - self.nodes[None, :, :], axis=2)
            rows.append(outside)
            cols.append(np.argmin(d, axis=1))
            vals.append(np.ones(outside.size))
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(pts.shape[0], self.nodes.shape[0]))


def _cross2(a: FloatArray, b: FloatArray) -> FloatArray:
    """z-component of the cross product of 2-D vectors (n, 2)."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _hex_lattice(u0, u1, v0, v1, h):
    rows = np.arange(v0, v1 + h, h * np.sqrt(3) / 2)
    pts = []
    for i, v in enumerate(rows):
        u = np.arange(u0 + (h / 2 if i % 2 else 0.0), u1 + h, h)
        pts.append(np.stack([u, np.full_like(u, v)], axis=1))
    return np.concatenate(pts)


def cross_section_mesh(profile: RectangularProfile | CircularProfile,
                       spacing: float) -> CrossSectionMesh:
    """A P1 mesh of the profile with node spacing about ``spacing`` [m]."""
    h = float(spacing)
    if not (np.isfinite(h) and h > 0):
        raise TunnelInputError(f"mesh spacing must be positive, got {spacing!r}")
    if isinstance(profile, RectangularProfile):
        hw, ht = profile.half_width, profile.height
        nu, nv = max(int(np.ceil(2 * hw / h)), 2), max(int(np.ceil(ht / h)), 2)
        us, vs = np.linspace(-hw, hw, nu + 1), np.linspace(0.0, ht, nv + 1)
        boundary = np.concatenate([np.stack([us, np.zeros_like(us)], 1),
                                   np.stack([us, np.full_like(us, ht)], 1),
                                   np.stack([np.full_like(vs, -hw), vs], 1)[1:-1],
                                   np.stack([np.full_like(vs, hw), vs], 1)[1:-1]])
        lat = _hex_lattice(-hw, hw, 0.0, ht, h)
        keep = (np.abs(lat[:, 0]) < hw - 0.45 * h) & (lat[:, 1] > 0.45 * h) & \
            (lat[:, 1] < ht - 0.45 * h)
    elif isinstance(profile, CircularProfile):
        a, zc = profile.radius, profile.axis_height
        if profile.floor_height > 0:
            c = np.sqrt(max(a * a - zc * zc, 0.0))
            phi0 = np.arctan2(-zc, c)                     # floor corner on the right
            phi1 = np.pi - phi0
            n_arc = max(int(np.ceil(a * (phi1 - phi0) / h)), 8)
            phi = np.linspace(phi0, phi1, n_arc + 1)
            arc = np.stack([a * np.cos(phi), zc + a * np.sin(phi)], 1)
            n_fl = max(int(np.ceil(2 * c / h)), 2)
            fl = np.stack([np.linspace(-c, c, n_fl + 1), np.zeros(n_fl + 1)], 1)[1:-1]
            boundary = np.concatenate([arc, fl])
        else:
            n_arc = max(int(np.ceil(2 * np.pi * a / h)), 16)
            phi = np.linspace(0.0, 2 * np.pi, n_arc, endpoint=False)
            boundary = np.stack([a * np.cos(phi), zc + a * np.sin(phi)], 1)
        lat = _hex_lattice(-a, a, zc - a, zc + a, h)
        keep = np.hypot(lat[:, 0], lat[:, 1] - zc) < a - 0.45 * h
        if profile.floor_height > 0:
            keep &= lat[:, 1] > 0.45 * h
    else:
        raise TunnelInputError(f"unknown profile {profile!r}")
    nodes = np.concatenate([boundary, lat[keep]])
    tri = Delaunay(nodes)
    t = tri.simplices
    p = nodes[t]
    cross = _cross2(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    good = np.abs(cross) > 1e-12 * h * h
    t = t[good]
    t = np.where((cross[good] < 0)[:, None], t[:, [0, 2, 1]], t)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(e, axis=0, return_counts=True)
    edges = uniq[counts == 1]
    mid = nodes[edges].mean(axis=1)
    role, normal = _edge_walls(profile, mid)
    return CrossSectionMesh(nodes=nodes, triangles=t, edges=edges, edge_role=role,
                            edge_normal=normal, delaunay=tri)


def _edge_walls(profile, mid: FloatArray) -> tuple[np.ndarray, FloatArray]:
    """Role and exterior unit normal of the wall at boundary points ``mid`` (E, 2)."""
    n = mid.shape[0]
    role = np.full(n, "walls", dtype=object)
    normal = np.zeros((n, 2))
    if isinstance(profile, RectangularProfile):
        hw, ht = profile.half_width, profile.height
        d = np.stack([mid[:, 1], ht - mid[:, 1], hw + mid[:, 0], hw - mid[:, 0]], 1)
        side = np.argmin(d, axis=1)
        normal[side == 0] = (0.0, -1.0)
        normal[side == 1] = (0.0, 1.0)
        normal[side == 2] = (-1.0, 0.0)
        normal[side == 3] = (1.0, 0.0)
        role[side == 0] = "floor"
        role[side == 1] = "ceiling"
        return role, normal
    zc = profile.axis_height
    r = np.stack([mid[:, 0], mid[:, 1] - zc], 1)
    normal[:] = r / np.linalg.norm(r, axis=1, keepdims=True)
    if profile.floor_height > 0:
        fl = np.abs(mid[:, 1]) < 1e-9 * profile.radius
        normal[fl] = (0.0, -1.0)
        role[fl] = "floor"
    return role, normal


# -- wall parameters -----------------------------------------------------------------------

def wall_nu(material, frequency_hz: float) -> tuple[complex, complex]:
    """Grazing-incidence wall parameters ``(nu_TE, nu_TM)`` [1] of a material:
    ``r ~ -1 + 2 psi_g nu`` at grazing angle ``psi_g`` (half-space:
    ``1 / sqrt(eta - 1)`` and ``eta / sqrt(eta - 1)``)."""
    theta = np.array([0.5 * np.pi - GRAZING_RAD])
    if isinstance(material, LayerStack):
        c = stack_coefficients(material, float(frequency_hz), theta)
    else:
        c = fresnel_coefficients(material.eta(float(frequency_hz)), theta)
    te = (1.0 + complex(np.ravel(c.r_te)[0])) / (2 * GRAZING_RAD)
    tm = (1.0 + complex(np.ravel(c.r_tm)[0])) / (2 * GRAZING_RAD)
    return te, tm


# -- the eigenproblem ------------------------------------------------------------------------

@dataclass(frozen=True)
class Bend:
    """A bend of axis radius ``radius`` [m] turning ``"left"`` or ``"right"``."""

    radius: float
    turn: str

    def rho(self, u: FloatArray) -> FloatArray:
        """``r / R`` at lateral offset ``u`` (to the left) [m]."""
        sign = -1.0 if self.turn == "left" else 1.0
        return 1.0 + sign * np.asarray(u) / self.radius


@dataclass(frozen=True)
class TunnelModes:
    """Vector modes of a tunnel cross-section at one frequency, straight or in a bend.

    ``beta`` (J,) complex propagation constants [rad/m] per unit axis (arc) length,
    ``exp(-j beta s)`` with ``Im(beta) < 0``, least attenuated first; ``psi`` (2N, J)
    the transverse field on the mesh nodes, lateral components (``E . left``) on the
    first N rows and vertical ones (``E . z``) on the last N, normalised
    ``psi^T M psi = 1`` with ``M`` (2N, 2N) the block mass matrix :attr:`mass`.
    """

    frequency_hz: float
    mesh: CrossSectionMesh
    beta: npt.NDArray[np.complex128]
    psi: npt.NDArray[np.complex128]
    mass: sp.csr_matrix
    bend: Bend | None = None

    @property
    def attenuation_db_per_m(self) -> FloatArray:
        """Power attenuation of each mode [dB/m] (``-20 log10(e) Im(beta)``)."""
        return -20.0 / np.log(10.0) * self.beta.imag

    @property
    def transverse_wavenumber(self) -> npt.NDArray[np.complex128]:
        """``sqrt(k^2 - beta^2)`` [rad/m] (straight guides)."""
        k = 2 * np.pi * self.frequency_hz / SPEED_OF_LIGHT
        return np.sqrt(k * k - self.beta ** 2)

    @property
    def vertical_share(self) -> FloatArray:
        """Share of each mode's power in its vertical component (J,) [0, 1]: near 1 for
        a V-polarised mode, near 0 for an H one, between for TE0m/TM0m-like modes."""
        n = self.mesh.nodes.shape[0]
        m1 = self.mass[:n, :n]
        pu = np.real(np.einsum("ij,ij->j", np.conj(self.psi[:n]), m1 @ self.psi[:n]))
        pv = np.real(np.einsum("ij,ij->j", np.conj(self.psi[n:]), m1 @ self.psi[n:]))
        return pv / (pu + pv)

    def polarization(self) -> np.ndarray:
        """``"V"`` or ``"H"`` by the dominant component of each mode (J,)."""
        return np.where(self.vertical_share >= 0.5, "V", "H")

    def evaluate(self, points_uv: npt.ArrayLike) -> npt.NDArray[np.complex128]:
        """Mode fields at cross-section points (n, 2) [m] -> (n, 2, J): lateral and
        vertical components."""
        interp = self.mesh.interpolation(points_uv)
        n = self.mesh.nodes.shape[0]
        return np.stack([interp @ self.psi[:n], interp @ self.psi[n:]], axis=1)

    def amplitudes(self, field_u: npt.ArrayLike, field_v: npt.ArrayLike,
                   mesh: CrossSectionMesh | None = None,
                   weights: sp.spmatrix | None = None) -> npt.NDArray[np.complex128]:
        """Modal amplitudes (J,) of a transverse field given by its lateral and vertical
        components at the nodes of ``mesh`` (default: the modes' own), by Galerkin
        projection ``G c = psi^T W F`` with ``G = psi^T W psi`` (so that degenerate
        modes, which ARPACK returns in any combination, are handled). ``weights``: the
        (N, N) mass matrix of ``mesh`` with the bend weight (default the modes')."""
        n = self.mesh.nodes.shape[0]
        if mesh is None:
            psi_u, psi_v = self.psi[:n], self.psi[n:]
            w = self.mass[:n, :n]
        else:
            interp = self.mesh.interpolation(mesh.nodes)
            psi_u, psi_v = interp @ self.psi[:n], interp @ self.psi[n:]
            w = weights
        rhs = psi_u.T @ (w @ np.asarray(field_u)) + psi_v.T @ (w @ np.asarray(field_v))
        return np.linalg.solve(self.gram(), rhs)

    def gram(self) -> npt.NDArray[np.complex128]:
        """``psi^T M psi`` (J, J): the identity up to degenerate clusters."""
        n = self.mesh.nodes.shape[0]
        w = self.mass[:n, :n]
        pu, pv = self.psi[:n], self.psi[n:]
        return pu.T @ (w @ pu) + pv.T @ (w @ pv)

    def amplitudes_from_integrals(self, points_uv: npt.ArrayLike, field_area_u: npt.ArrayLike,
                                  field_area_v: npt.ArrayLike) -> npt.NDArray[np.complex128]:
        """Modal amplitudes (J,) from a quadrature of the field: sample points (n, 2) [m]
        with the field times its area element (lateral and vertical, (n,) each), e.g. the
        ray-tube integral of :mod:`.aperture`: ``G c = sum_i F_i dA_i . psi(x_i)``."""
        ev = self.evaluate(points_uv)                           # (n, 2, J)
        rhs = ev[:, 0].T @ np.asarray(field_area_u) + ev[:, 1].T @ np.asarray(field_area_v)
        return np.linalg.solve(self.gram(), rhs)


def assemble_fem(mesh: CrossSectionMesh, rho_fn):
    """P1 stiffness ``int rho grad.grad``, masses ``int rho`` and ``int 1/rho`` (sparse)."""
    p = mesh.nodes[mesh.triangles]                        # (T, 3, 2)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    # gradients of the barycentric functions: rot90 of the opposite edge / (2A)
    opp = np.stack([p[:, 2] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 0]], axis=1)
    grad = np.stack([-opp[:, :, 1], opp[:, :, 0]], axis=2) / (2 * area)[:, None, None]
    mids = 0.5 * (p[:, [0, 1, 2]] + p[:, [1, 2, 0]])        # edge midpoints (T, 3, 2)
    rho_m = rho_fn(mids[..., 0])                           # (T, 3)
    rho_c = rho_m.mean(axis=1)                             # exact for linear rho
    ke = np.einsum("tid,tjd->tij", grad, grad) * (area * rho_c)[:, None, None]
    # edge-midpoint rule (degree 2): phi_i = 1/2 at the two midpoints next to node i
    phi = np.array([[0.5, 0.0, 0.5], [0.5, 0.5, 0.0], [0.0, 0.5, 0.5]])   # phi[i, q]

    def mass(w):
        return np.einsum("iq,jq,tq->tij", phi, phi, w) * (area / 3.0)[:, None, None]

    rows = np.repeat(mesh.triangles, 3, axis=1).ravel()
    cols = np.tile(mesh.triangles, (1, 3)).ravel()
    n = mesh.nodes.shape[0]

    def csr(x):
        return sp.csr_matrix((x.ravel(), (rows, cols)), shape=(n, n))

    return csr(ke), csr(mass(rho_m)), csr(mass(1.0 / rho_m))


def solve_modes(profile: RectangularProfile | CircularProfile, materials: dict,
                frequency_hz: float, n_modes: int = 60, spacing: float | None = None,
                bend: Bend | None = None) -> TunnelModes:
    """The ``n_modes`` least attenuated vector modes of a tunnel profile with walls of
    ``materials`` (by role) at ``frequency_hz`` [Hz], straight or in a ``bend``.

    The transverse field ``E = (E_u, E_v)`` has each component solve the Helmholtz
    equation, coupled by the tensor impedance condition of the walls,
    ``dE/dn_out = -j k N^-1 E`` with ``N = nu_TM n n^T + nu_TE t t^T`` (normal ``n`` and
    tangent ``t`` of the wall in the cross-section): to first order this gives the
    EH, TE0m and TM0m modes of Marcatili and Schmeltzer in a circle (TE01 with
    ``nu_TE`` only, the least attenuated for eps_r > 4.08) and Emslie's EH_mn in a
    rectangle (where the components decouple).

    ``spacing`` [m]: mesh node spacing (default: the smaller of ``a / 40`` for the
    half-width ``a`` and a tenth of the gallery-layer thickness
    ``(R / (2 k^2))^(1/3)`` in a bend).
    """
    f = float(frequency_hz)
    if not (np.isfinite(f) and f > 0):
        raise TunnelInputError(f"frequency must be positive and finite, got {frequency_hz!r}")
    k = 2 * np.pi * f / SPEED_OF_LIGHT
    a = profile.half_width
    if spacing is None:
        spacing = a / 40.0
        if bend is not None:
            spacing = min(spacing, 0.1 * (bend.radius / (2 * k * k)) ** (1 / 3))
    mesh = cross_section_mesh(profile, spacing)
    rho_fn = (lambda u: np.ones_like(u)) if bend is None else bend.rho
    stiff, m_rho, m_inv = assemble_fem(mesh, rho_fn)
    n = mesh.nodes.shape[0]
    # wall term: int rho j k E^T N^-1 W over the boundary edges (edge mass L/6 [2 1; 1 2])
    pe = mesh.nodes[mesh.edges]
    length = np.linalg.norm(pe[:, 1] - pe[:, 0], axis=1)
    inv_te = np.empty(mesh.edges.shape[0], dtype=np.complex128)
    inv_tm = np.empty(mesh.edges.shape[0], dtype=np.complex128)
    for role in np.unique(mesh.edge_role):
        sel = mesh.edge_role == role
        te, tm = wall_nu(materials[role], f)
        inv_te[sel], inv_tm[sel] = 1.0 / te, 1.0 / tm
    nrm = mesh.edge_normal
    tan = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
    tensor = (inv_tm[:, None, None] * nrm[:, :, None] * nrm[:, None, :]
              + inv_te[:, None, None] * tan[:, :, None] * tan[:, None, :])   # (E, 2, 2)
    scale = rho_fn(pe.mean(axis=1)[:, 0]) * 1j * k * length / 6.0
    local = np.array([[2.0, 1.0], [1.0, 2.0]])
    rows, cols, vals = [], [], []
    for ci in range(2):
        for cj in range(2):
            for a_ in range(2):
                for b_ in range(2):
                    rows.append(mesh.edges[:, a_] + ci * n)
                    cols.append(mesh.edges[:, b_] + cj * n)
                    vals.append(scale * tensor[:, ci, cj] * local[a_, b_])
    wall = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(2 * n, 2 * n))
    block = lambda x: sp.block_diag([x, x], format="csr")      # noqa: E731
    mass = block(m_inv)
    op = (k * k * (block(m_rho) - mass) - block(stiff) - wall).tocsc()
    sigma = 0.0 if bend is None else k * k * ((1.0 + a / bend.radius) ** 2 - 1.0)
    j = int(min(max(n_modes, 1), 2 * n - 2))
    lam, vec = spla.eigs(op, k=j, M=mass.tocsc(), sigma=sigma, which="LM")
    beta = np.sqrt(k * k + lam.astype(np.complex128))
    beta = np.where(beta.real < 0, -beta, beta)
    order = np.argsort(-beta.imag)                          # least attenuated first
    beta, vec = beta[order], vec[:, order]
    norm = np.sqrt(np.einsum("ij,ij->j", vec, mass @ vec))
    return TunnelModes(frequency_hz=f, mesh=mesh, beta=beta, psi=vec / norm[None, :],
                       mass=mass, bend=bend)
