"""Exact image method for straight tunnels with flat walls (rectangular profile).

Between four planes the reflected paths are the straight lines from the transmitter
to the images of the receiver in the lattice of walls: the image ``(m, n)`` has
``|m|`` side-wall and ``|n|`` floor/ceiling reflections, and every image with
``|m| + |n| <= K`` gives exactly one path, so a receiver has ``2 K^2 + 2 K + 1`` paths
up to ``K`` reflections, complete by construction (the launcher needs about
``Omega L^2 / (w h)`` rays to find the same set, see :mod:`.solver`).

Unfolded coordinates: the lateral coordinate ``u = y + w/2`` in ``[0, w]`` and the
height ``v = z`` in ``[0, h]``; the image of ``u`` in cell ``m`` is ``m w + u`` for
even ``m`` and ``m w + w - u`` for odd ``m`` (the same for ``v`` with ``h``). The
straight line to an image crosses the lattice lines ``u = j w`` and ``v = j h``;
read in order of the line parameter they give the reflection sequence, the real
direction flips its lateral (vertical) component at each lateral (vertical)
crossing. Polarisation is carried by the same 3x3 operators as the launcher
(``r_TE s s^T + r_TM p_r p_i^T``, Sionna's bases; :func:`.results.reflection_jones`),
with the Fresnel (or layer-stack) coefficients of the wall hit; every side-wall
reflection of one path has the same angle of incidence, and so has every
floor/ceiling reflection. Spreading is ``lambda / (4 pi L)`` exactly.

The result, :class:`ImageTunnelPaths`, keeps per path only its receiver, image indices,
length and end directions (the reflection points of a million paths at order 50 would
take gigabytes) and materialises the full :class:`.results.TunnelPaths` geometry for
the receivers asked (:meth:`ImageTunnelPaths.materialise`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT, LayerStack
from raypath.physics.multilayer import fresnel_coefficients, stack_coefficients
from raypath.simulator.io.files import json_bytes, write_atomic
from raypath.simulator.tunnel.rays import TunnelInputError, check_max_reflections
from raypath.simulator.tunnel.results import Polarization, TunnelPaths, readonly
from raypath.visibility.compiled import jit, use
from raypath.visibility.tunnel_geometry import (RectangularProfile, StraightSection, Tunnel)

FloatArray = npt.NDArray[np.float64]

MAX_IMAGE_PATHS = 20_000_000
"""Most paths of one image-method run (receivers x (2 K^2 + 2 K + 1)); about 1 GB of
per-path arrays and of the (P, 2, 2) Jones matrices of one frequency."""

ROLE_WALLS, ROLE_FLOOR, ROLE_CEILING = 0, 1, 2


def image_method_applies(tunnel: Tunnel) -> tuple[bool, str]:
    """Whether the exact image method gives the tunnel's complete path set, and why."""
    if not isinstance(tunnel.profile, RectangularProfile):
        return False, (f"{type(tunnel.profile).__name__}: curved walls (the image method "
                       f"needs four flat walls)")
    if not all(isinstance(s, StraightSection) for s in tunnel.sections):
        return False, "curved sections (bends): walls are cylinders"
    return True, "straight sections with flat walls: the image method is exact and complete"


def paths_per_receiver(max_reflections: int) -> int:
    """Number of image paths of one receiver up to ``K`` reflections: ``2K^2 + 2K + 1``."""
    k = int(max_reflections)
    return 2 * k * k + 2 * k + 1


def _image_indices(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Every (m, n) with ``|m| + |n| <= k``, ordered by reflection count then m, n."""
    m, n = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    keep = np.abs(m) + np.abs(n) <= k
    m, n = m[keep], n[keep]
    order = np.lexsort((n, m, np.abs(m) + np.abs(n)))
    return m[order].astype(np.int32), n[order].astype(np.int32)


def _unfold(u: FloatArray, cell: np.ndarray, size: float) -> FloatArray:
    """Image coordinate of ``u`` in [0, size] in lattice cell ``cell``."""
    return cell * size + np.where(cell % 2 == 0, u, size - u)


def _surface_ids(tunnel: Tunnel) -> np.ndarray:
    """Canonical ids of (right wall y = -w/2, left wall y = +w/2, floor, ceiling)."""
    first = tunnel.cell_surfaces[0]
    by_name = {tunnel.surfaces[i].name.rsplit("/", 1)[-1]: tunnel.canonical[i] for i in first}
    return np.array([by_name["right"], by_name["left"], by_name["floor"], by_name["ceiling"]],
                    dtype=np.int64)


# -- compiled kernels -------------------------------------------------------------------

@jit
def _jones_kernel(tx_u, tx_v, img_u, img_v, dx, w, h, rte, rtm, e0, e1, out):
    """Reflect the two launch polarisation vectors ``e0``/``e1`` (P, 3) of each path
    through its reflections in order; the fields at the receiver go to ``out`` (P, 2, 3).

    ``rte``/``rtm`` (P, 3): coefficients on the side walls, floor, ceiling."""
    for p in range(tx_u.shape[0]):
        du = img_u[p] - tx_u[p]
        dv = img_v[p] - tx_v[p]
        ln = np.sqrt(dx[p] * dx[p] + du * du + dv * dv)
        kx = dx[p] / ln
        ku = du / ln
        kv = dv / ln
        # lattice crossings: lateral at j*w between tx_u and img_u, vertical at j*h
        nu = int(abs(np.floor(img_u[p] / w)))
        nv = int(abs(np.floor(img_v[p] / h)))
        step_u = 1 if du > 0 else -1
        step_v = 1 if dv > 0 else -1
        ju = 1 if du > 0 else 0
        jv = 1 if dv > 0 else 0
        iu = 0
        iv = 0
        su = 1.0
        sv = 1.0
        a = np.empty((2, 3), dtype=np.complex128)
        for c in range(3):
            a[0, c] = e0[p, c]
            a[1, c] = e1[p, c]
        while iu < nu or iv < nv:
            tu = (ju * w - tx_u[p]) / du if iu < nu else 2.0
            tv = (jv * h - tx_v[p]) / dv if iv < nv else 2.0
            # incident real direction
            k0 = kx
            k1 = su * ku
            k2 = sv * kv
            if tu <= tv:
                n0, n1, n2 = 0.0, (-1.0 if k1 > 0 else 1.0), 0.0
                wall = 0
                su = -su
                iu += 1
                ju += step_u
            else:
                n0, n1, n2 = 0.0, 0.0, (-1.0 if k2 > 0 else 1.0)
                wall = 2 if k2 > 0 else 1
                sv = -sv
                iv += 1
                jv += step_v
            cosi = -(k0 * n0 + k1 * n1 + k2 * n2)
            # s = k x n, p_i = k x s, k_r = k + 2 cos n, p_r = k_r x s
            s0 = k1 * n2 - k2 * n1
            s1 = k2 * n0 - k0 * n2
            s2 = k0 * n1 - k1 * n0
            sn = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
            if sn < 1e-12:          # normal incidence: any s across the normal
                s0, s1, s2 = (1.0, 0.0, 0.0) if abs(n0) < 0.9 else (0.0, 1.0, 0.0)
                d = s0 * n0 + s1 * n1 + s2 * n2
                s0, s1, s2 = s0 - d * n0, s1 - d * n1, s2 - d * n2
                sn = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
            s0 /= sn
            s1 /= sn
            s2 /= sn
            pi0 = k1 * s2 - k2 * s1
            pi1 = k2 * s0 - k0 * s2
            pi2 = k0 * s1 - k1 * s0
            r0 = k0 + 2 * cosi * n0
            r1 = k1 + 2 * cosi * n1
            r2 = k2 + 2 * cosi * n2
            pr0 = r1 * s2 - r2 * s1
            pr1 = r2 * s0 - r0 * s2
            pr2 = r0 * s1 - r1 * s0
            te = rte[p, wall]
            tm = rtm[p, wall]
            for t in range(2):
                es = te * (a[t, 0] * s0 + a[t, 1] * s1 + a[t, 2] * s2)
                ep = tm * (a[t, 0] * pi0 + a[t, 1] * pi1 + a[t, 2] * pi2)
                a[t, 0] = es * s0 + ep * pr0
                a[t, 1] = es * s1 + ep * pr1
                a[t, 2] = es * s2 + ep * pr2
        for t in range(2):
            for c in range(3):
                out[p, t, c] = a[t, c]


@jit
def _geometry_kernel(tx_x, tx_u, tx_v, rx_x, img_u, img_v, w, h, ids, prim, verts, kin,
                     nrm, cosv):
    """Reflection surfaces, points (real coordinates, y = u - w/2), incident directions,
    normals and cosines of each path (P, K[, 3]), in order along the path."""
    for p in range(img_u.shape[0]):
        dx = rx_x[p] - tx_x
        du = img_u[p] - tx_u
        dv = img_v[p] - tx_v
        ln = np.sqrt(dx * dx + du * du + dv * dv)
        nu = int(abs(np.floor(img_u[p] / w)))
        nv = int(abs(np.floor(img_v[p] / h)))
        step_u = 1 if du > 0 else -1
        step_v = 1 if dv > 0 else -1
        ju = 1 if du > 0 else 0
        jv = 1 if dv > 0 else 0
        iu = 0
        iv = 0
        su = 1.0
        sv = 1.0
        k = 0
        while iu < nu or iv < nv:
            tu = (ju * w - tx_u) / du if iu < nu else 2.0
            tv = (jv * h - tx_v) / dv if iv < nv else 2.0
            t = min(tu, tv)
            kin[p, k, 0] = dx / ln
            kin[p, k, 1] = su * du / ln
            kin[p, k, 2] = sv * dv / ln
            uu = tx_u + t * du
            vv = tx_v + t * dv
            cu = np.floor(uu / w)
            cv = np.floor(vv / h)
            ru = uu - cu * w
            rv = vv - cv * h
            if cu % 2 != 0:
                ru = w - ru
            if cv % 2 != 0:
                rv = h - rv
            verts[p, k, 0] = tx_x + t * dx
            nrm[p, k, 0] = 0.0
            if tu <= tv:
                left = kin[p, k, 1] > 0
                verts[p, k, 1] = 0.5 * w if left else -0.5 * w
                verts[p, k, 2] = rv
                nrm[p, k, 1] = -1.0 if left else 1.0
                nrm[p, k, 2] = 0.0
                prim[p, k] = ids[1] if left else ids[0]
                cosv[p, k] = abs(kin[p, k, 1])
                su = -su
                iu += 1
                ju += step_u
            else:
                up = kin[p, k, 2] > 0
                verts[p, k, 1] = ru - 0.5 * w
                verts[p, k, 2] = h if up else 0.0
                nrm[p, k, 1] = 0.0
                nrm[p, k, 2] = -1.0 if up else 1.0
                prim[p, k] = ids[3] if up else ids[2]
                cosv[p, k] = abs(kin[p, k, 2])
                sv = -sv
                iv += 1
                jv += step_v
            k += 1


def _pol_vectors(k: FloatArray) -> tuple[FloatArray, FloatArray]:
    from raypath.simulator.tunnel.results import pol_vector

    return pol_vector(k, "V"), pol_vector(k, "H")


# -- the solver ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ImageTunnelSolver:
    """Every path up to ``max_reflections`` reflections of a straight rectangular tunnel,
    by the image method (vectorised over receivers; see the module docstring)."""

    max_reflections: int = 60

    def __post_init__(self) -> None:
        check_max_reflections(self.max_reflections, 400)

    def __call__(self, tunnel: Tunnel, transmitters: npt.ArrayLike,
                 receivers: npt.ArrayLike, frequency_hz: float | None = None, *,
                 progress=None) -> "ImageTunnelPaths":
        """Every image path to each receiver (``frequency_hz`` is accepted for the
        interface of :class:`.solver.TunnelSolver` and not needed; ``progress(stage,
        fraction)`` is called at the start and the end)."""
        from raypath.simulator.tunnel.solver import check_devices

        t0 = time.perf_counter()
        report = progress or (lambda stage, frac: None)
        report("image paths", 0.0)
        ok, why = image_method_applies(tunnel)
        if not ok:
            raise TunnelInputError(f"the image method does not apply: {why}")
        tx, rxs = check_devices(tunnel, transmitters, receivers)
        k = int(self.max_reflections)
        per_rx = paths_per_receiver(k)
        total = per_rx * rxs.shape[0]
        if total > MAX_IMAGE_PATHS:
            raise TunnelInputError(
                f"{rxs.shape[0]} receivers x {per_rx} image paths ({k} reflections) = "
                f"{total:.3g} paths exceeds {MAX_IMAGE_PATHS:.0e}: split the receivers")
        w, h = tunnel.profile.width, tunnel.profile.height
        m, n = _image_indices(k)
        rx_i = np.repeat(np.arange(rxs.shape[0]), m.size)
        mm = np.tile(m, rxs.shape[0])
        nn = np.tile(n, rxs.shape[0])
        img_u = _unfold(rxs[rx_i, 1] + 0.5 * w, mm, w)
        img_v = _unfold(rxs[rx_i, 2], nn, h)
        dx = rxs[rx_i, 0] - tx[0]
        du = img_u - (tx[1] + 0.5 * w)
        dv = img_v - tx[2]
        length = np.sqrt(dx * dx + du * du + dv * dv)
        if np.any(length < 1e-9 * tunnel.size):
            raise TunnelInputError("a receiver coincides with the transmitter")
        d0 = np.stack([dx, du, dv], axis=1) / length[:, None]
        flip = np.stack([np.ones_like(dx), np.where(mm % 2 == 0, 1.0, -1.0),
                         np.where(nn % 2 == 0, 1.0, -1.0)], axis=1)
        report("image paths", 0.5)
        order = np.argsort(length, kind="stable")
        order = order[np.argsort(rx_i[order], kind="stable")]     # by receiver, then length
        report("done", 1.0)
        stats = {"method": "image", "max_reflections": k, "paths_per_receiver": per_rx,
                 "completeness": 1.0, "t_total_s": time.perf_counter() - t0}
        return ImageTunnelPaths(
            tunnel=tunnel, transmitters=readonly(tx[None, :]), receivers=readonly(rxs),
            rx=readonly(rx_i[order]), image_m=readonly(mm[order]), image_n=readonly(nn[order]),
            img_u=readonly(img_u[order]), img_v=readonly(img_v[order]),
            length_m=readonly(length[order]), d_launch=readonly(d0[order]),
            d_arrival=readonly(d0[order] * flip[order]),
            num_interactions=readonly((np.abs(mm) + np.abs(nn))[order].astype(np.int64)),
            stats=stats)


def _role_coefficients(tunnel: Tunnel, role: str, f: float, theta: FloatArray):
    mat = tunnel.materials[role]
    if isinstance(mat, LayerStack):
        c = stack_coefficients(mat, f, theta)
    else:
        c = fresnel_coefficients(mat.eta(f), theta)
    return np.asarray(c.r_te, np.complex128), np.asarray(c.r_tm, np.complex128)


@dataclass(frozen=True)
class ImageTunnelPaths:
    """Image-method paths of a straight rectangular tunnel (immutable), with the interface
    of :class:`.results.TunnelPaths` for the physical stage and the writers.

    Per path (sorted by receiver, then length): receiver ``rx``, image indices
    ``image_m`` (side walls) and ``image_n`` (floor/ceiling), ``length_m``, ``d_launch``
    and ``d_arrival``; the reflection geometry is made on demand by :meth:`materialise`.
    """

    tunnel: Tunnel
    transmitters: FloatArray
    receivers: FloatArray
    rx: np.ndarray
    image_m: np.ndarray
    image_n: np.ndarray
    img_u: FloatArray
    img_v: FloatArray
    length_m: FloatArray
    d_launch: FloatArray
    d_arrival: FloatArray
    num_interactions: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def num_paths(self) -> int:
        return int(self.rx.size)

    @property
    def delay_s(self) -> FloatArray:
        return self.length_m / SPEED_OF_LIGHT

    @property
    def caustics(self) -> np.ndarray:
        return np.zeros(self.num_paths, dtype=np.int64)

    @property
    def tube_det(self) -> FloatArray:
        return self.length_m ** 2

    def caustic_flags(self, frequency_hz: float) -> np.ndarray:
        """No caustics between planes (P,) bool."""
        return np.zeros(self.num_paths, dtype=bool)

    def jones(self, frequency_hz: float) -> np.ndarray:
        """Polarimetric path coefficients (P, 2, 2), as :meth:`.results.TunnelPaths.jones`."""
        f = float(frequency_hz)
        if not (np.isfinite(f) and f > 0.0):
            raise TunnelInputError(f"frequency must be positive and finite, got {frequency_hz!r}")
        if self.num_paths == 0:
            return np.zeros((0, 2, 2), dtype=np.complex128)
        th_u = np.arccos(np.clip(np.abs(self.d_launch[:, 1]), 0.0, 1.0))
        th_v = np.arccos(np.clip(np.abs(self.d_launch[:, 2]), 0.0, 1.0))
        rte = np.empty((self.num_paths, 3), np.complex128)
        rtm = np.empty((self.num_paths, 3), np.complex128)
        for col, role, th in ((0, "walls", th_u), (1, "floor", th_v), (2, "ceiling", th_v)):
            rte[:, col], rtm[:, col] = _role_coefficients(self.tunnel, role, f, th)
        ev, eh = _pol_vectors(self.d_launch)
        w, h = self.tunnel.profile.width, self.tunnel.profile.height
        tx = self.transmitters[0]
        dx = self.receivers[self.rx, 0] - tx[0]
        field_rx = np.empty((self.num_paths, 2, 3), np.complex128)
        use(_jones_kernel)(np.full(self.num_paths, tx[1] + 0.5 * w), np.full(self.num_paths, tx[2]),
                           self.img_u, self.img_v, dx, w, h, rte, rtm,
                           ev.astype(np.complex128), eh.astype(np.complex128), field_rx)
        rv, rh = _pol_vectors(self.d_arrival)
        basis = np.stack([rv, rh], axis=1)                      # (P, 2, 3)
        m = np.einsum("irj,itj->irt", basis, field_rx)
        lam = SPEED_OF_LIGHT / f
        return m * (lam / (4.0 * np.pi * self.length_m))[:, None, None]

    def coefficients(self, frequency_hz: float, polarization: Polarization = "V") -> np.ndarray:
        """Complex path coefficients ``a`` (P,) [1] (line of sight ``lambda / (4 pi d)``)."""
        if polarization not in ("V", "H"):
            raise TunnelInputError(f"polarization must be 'V' or 'H', got {polarization!r}")
        k = 0 if polarization == "V" else 1
        return self.jones(frequency_hz)[:, k, k]

    def received_gain(self, frequency_hz: float, polarization: Polarization = "V",
                      coherent: bool = True) -> FloatArray:
        """Narrowband path gain per receiver (M,) [1], as :meth:`.results.TunnelPaths.received_gain`."""
        return TunnelPaths.received_gain(self, frequency_hz, polarization, coherent)

    def for_receiver(self, i: int) -> np.ndarray:
        return np.flatnonzero(self.rx == i)

    def materialise(self, receivers: npt.ArrayLike | None = None) -> TunnelPaths:
        """The full :class:`.results.TunnelPaths` (reflection points, surfaces, incident
        directions) of the paths of ``receivers`` (indices; default all). Memory: about
        ``80 K`` bytes per path at ``K`` reflections."""
        if receivers is None:
            sel = np.arange(self.num_paths)
            keep_rx = np.arange(self.receivers.shape[0])
        else:
            keep_rx = np.unique(np.asarray(receivers, dtype=np.int64) % self.receivers.shape[0])
            sel = np.flatnonzero(np.isin(self.rx, keep_rx))
        kmax = max(int(self.stats.get("max_reflections", 0)), 1)
        p = sel.size
        prim = np.zeros((p, kmax), np.int64)
        verts = np.zeros((p, kmax, 3))
        kin = np.zeros((p, kmax, 3))
        nrm = np.zeros((p, kmax, 3))
        cosv = np.zeros((p, kmax))
        w, h = self.tunnel.profile.width, self.tunnel.profile.height
        tx = self.transmitters[0]
        use(_geometry_kernel)(tx[0], tx[1] + 0.5 * w, tx[2], self.receivers[self.rx[sel], 0],
                              self.img_u[sel], self.img_v[sel], w, h, _surface_ids(self.tunnel),
                              prim, verts, kin, nrm, cosv)
        remap = np.full(self.receivers.shape[0], -1)
        remap[keep_rx] = np.arange(keep_rx.size)
        return TunnelPaths(
            tunnel=self.tunnel, transmitters=self.transmitters,
            receivers=readonly(self.receivers[keep_rx]), rx=readonly(remap[self.rx[sel]]),
            num_interactions=readonly(self.num_interactions[sel]), primitives=readonly(prim),
            vertices=readonly(verts), k_in=readonly(kin), normals=readonly(nrm),
            cos_inc=readonly(cosv), d_launch=readonly(self.d_launch[sel]),
            d_arrival=readonly(self.d_arrival[sel]), length_m=readonly(self.length_m[sel]),
            tube_det=readonly(self.length_m[sel] ** 2), caustics=readonly(np.zeros(p, np.int64)),
            stats=dict(self.stats))

    def to_pathset(self, frequency_hz: float, polarization: Polarization = "V",
                   metadata: dict | None = None):
        """Every path as a :class:`raypath.simulator.paths.pathset.PathSet` (materialises the
        geometry of all paths: mind the memory at high orders)."""
        return self.materialise().to_pathset(frequency_hz, polarization, metadata)

    def sequences(self) -> list[tuple[int, ...]]:
        return self.materialise().sequences()

    def to_dict(self) -> dict:
        return self.materialise().to_dict()

    def save(self, path: str | Path, frequency_hz: float | None = None,
             polarization: Polarization = "V", cir_rx: int = -1) -> Path:
        """As :meth:`.results.TunnelPaths.save`."""
        from raypath.simulator.io import tunnel_io

        path = Path(path)
        if path.suffix.lower() == ".json":
            write_atomic(path, json_bytes(self.to_dict()))
            return path
        if frequency_hz is None:
            raise TunnelInputError("saving a tunnel result folder needs frequency_hz [Hz]")
        tunnel_io.write_tunnel_results(path, self, frequency_hz, polarization,
                                       cir_rx % len(self.receivers))
        return path
