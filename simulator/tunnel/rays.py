"""Ray transport for the tunnel engine: launch sets, reflections with ray differentials,
free tracing through the cells and tracing of a fixed reflection sequence.

Conventions and references: see :mod:`raypath.simulator.tunnel.solver`. Arrays are over rays
``(n, ...)``; ray differentials ``dX``, ``dD`` are ``(n, 3, 2)`` derivatives of position
[m/rad] and direction [1/rad] with respect to the two launch parameters along
:func:`transverse_basis` of the launch direction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import numpy.typing as npt

from raypath.simulator.errors import RaypathError
from raypath.visibility.tunnel_geometry import Surface, Tunnel, plane_exit

FloatArray = npt.NDArray[np.float64]

_H1 = np.uint64(1_000_003)
_H2 = np.uint64(0x9E3779B97F4A7C15)


class TunnelInputError(RaypathError, ValueError):
    """Bad input to the tunnel solver (positions outside the tunnel, bad parameters)."""


# -- launching -------------------------------------------------------------------------

def check_max_reflections(value, limit: int) -> None:
    """A TunnelInputError unless ``value`` is an integer in [0, limit]."""
    if not (isinstance(value, (int, np.integer)) and 0 <= value <= limit):
        raise TunnelInputError(f"max_reflections must be an integer in [0, {limit}], "
                               f"got {value!r}")


def _radical_inverse_base2(i: npt.NDArray[np.int64]) -> FloatArray:
    x = i.astype(np.uint64)
    x = ((x >> np.uint64(1)) & np.uint64(0x5555555555555555)) | \
        ((x & np.uint64(0x5555555555555555)) << np.uint64(1))
    x = ((x >> np.uint64(2)) & np.uint64(0x3333333333333333)) | \
        ((x & np.uint64(0x3333333333333333)) << np.uint64(2))
    x = ((x >> np.uint64(4)) & np.uint64(0x0F0F0F0F0F0F0F0F)) | \
        ((x & np.uint64(0x0F0F0F0F0F0F0F0F)) << np.uint64(4))
    x = ((x >> np.uint64(8)) & np.uint64(0x00FF00FF00FF00FF)) | \
        ((x & np.uint64(0x00FF00FF00FF00FF)) << np.uint64(8))
    x = ((x >> np.uint64(16)) & np.uint64(0x0000FFFF0000FFFF)) | \
        ((x & np.uint64(0x0000FFFF0000FFFF)) << np.uint64(16))
    x = (x >> np.uint64(32)) | (x << np.uint64(32))
    return (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def transverse_basis(d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Orthonormal e1, e2 (n, 3) with e1 x e2 = d for unit d (n, 3)."""
    helper = np.zeros_like(d)
    use_x = np.abs(d[:, 2]) > 0.9
    helper[use_x, 0] = 1.0
    helper[~use_x, 2] = 1.0
    e1 = np.cross(helper, d)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    return e1, e2


def hammersley_directions(n: int, axis: npt.ArrayLike = (1.0, 0.0, 0.0),
                          half_angle_rad: float = np.pi,
                          shift: tuple[float, float] = (0.0, 0.0)) -> tuple[FloatArray, float]:
    """``n`` unit directions (n, 3) of a Hammersley set, uniform in solid angle over the
    cone of ``half_angle_rad`` about ``axis`` (pi: the whole sphere), and its solid
    angle [sr]. ``shift`` (in [0, 1)^2) rotates the unit-square points modulo 1
    (Cranley-Patterson): a shifted set is an independent set of the same quality."""
    if n < 1:
        raise TunnelInputError(f"rays must be >= 1, got {n}")
    if not (0.0 < half_angle_rad <= np.pi):
        raise TunnelInputError("cone half-angle must lie in (0, 180] degrees")
    i = np.arange(n, dtype=np.int64)
    u = np.mod((i + 0.5) / n + shift[0], 1.0)
    v = np.mod(_radical_inverse_base2(i) + shift[1], 1.0)
    cmin = np.cos(half_angle_rad)
    cos_t = 1.0 - u * (1.0 - cmin)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * np.pi * v
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    e1, e2 = transverse_basis(a[None, :])
    d = (cos_t[:, None] * a[None, :] + (sin_t * np.cos(phi))[:, None] * e1
         + (sin_t * np.sin(phi))[:, None] * e2)
    return d, 2.0 * np.pi * (1.0 - cmin)


# -- ray transport ----------------------------------------------------------------------

def _reflect(tunnel: Tunnel, surf: Surface, o, d, dX, dD, t):
    """Move rays to their hit on ``surf`` and reflect them, with their differentials.

    ``dX``, ``dD`` (n, 3, 2) are derivatives of position and direction with respect to
    the two launch parameters; the hit point's derivative is constrained to the
    tangent plane (Igehy 1999). Returns x, r, dXh, dR, normal, cos_incidence.
    """
    x = o + t[:, None] * d
    nrm = tunnel.normals(surf, x)
    if surf.kind == "plane":
        return _reflect_flat(o, d, dX, dD, t, nrm)
    if surf.kind == "facet":
        # a shading normal may send a grazing ray into the wall: reflect those on the
        # facet's flat normal (the usual guard of normal-interpolated meshes)
        dn0 = np.einsum("ij,ij->i", d, nrm)
        r0 = d - 2.0 * dn0[:, None] * nrm
        bad = (r0 @ surf.axis <= 0.0) | (dn0 >= 0.0)
        if np.any(bad):
            out = list(_reflect_generic(tunnel, surf, o, d, dX, dD, t, x, nrm))
            flat = _reflect_flat(o[bad], d[bad], dX[bad], dD[bad], t[bad],
                                 np.broadcast_to(surf.axis, (int(bad.sum()), 3)).copy())
            for k in range(6):
                out[k] = out[k].copy()
                out[k][bad] = flat[k]
            return tuple(out)
    return _reflect_generic(tunnel, surf, o, d, dX, dD, t, x, nrm)


def _reflect_generic(tunnel, surf, o, d, dX, dD, t, x, nrm):
    dn = np.einsum("ij,ij->i", d, nrm)                      # < 0: towards the wall
    a = dX + t[:, None, None] * dD
    # an exactly tangent touch (dn = 0, a shadow boundary of a convex wall) makes the
    # tube infinitely wide; keep it finite and huge instead of inf/NaN
    dn_safe = np.minimum(dn, -1e-12)
    dt = -np.einsum("ij,ijk->ik", nrm, a) / dn_safe[:, None]
    xh = a + d[:, :, None] * dt[:, None, :]
    r = d - 2.0 * dn[:, None] * nrm
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    dnrm = tunnel.normal_derivative(surf, x, nrm) @ xh
    t1 = np.einsum("ij,ijk->ik", nrm, dD) + np.einsum("ij,ijk->ik", d, dnrm)
    dr = dD - 2.0 * (nrm[:, :, None] * t1[:, None, :] + dn[:, None, None] * dnrm)
    return x, r, xh, dr, nrm, -dn


def _reflect_flat(o, d, dX, dD, t, nrm):
    """:func:`_reflect` on planes, with one unit normal (n, 3) per ray (no curvature)."""
    x = o + t[:, None] * d
    dn = np.einsum("ij,ij->i", d, nrm)
    a = dX + t[:, None, None] * dD
    dn_safe = np.where(np.abs(dn) < 1e-12, np.where(dn < 0, -1e-12, 1e-12), dn)
    dt = -np.einsum("ij,ijk->ik", nrm, a) / dn_safe[:, None]
    xh = a + d[:, :, None] * dt[:, None, :]
    r = d - 2.0 * dn[:, None] * nrm
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    dr = dD - 2.0 * nrm[:, :, None] * np.einsum("ij,ijk->ik", nrm, dD)[:, None, :]
    return x, r, xh, dr, nrm, np.abs(dn)


def sigma_max(a: FloatArray, d: FloatArray) -> FloatArray:
    """Largest singular value of the transverse part of a (n, 3, 2) [m/rad]."""
    ap = a - d[:, :, None] * np.einsum("ij,ijk->ik", d, a)[:, None, :]
    g00 = np.einsum("ij,ij->i", ap[:, :, 0], ap[:, :, 0])
    g11 = np.einsum("ij,ij->i", ap[:, :, 1], ap[:, :, 1])
    g01 = np.einsum("ij,ij->i", ap[:, :, 0], ap[:, :, 1])
    tr = g00 + g11
    disc = np.sqrt(np.maximum((g00 - g11) ** 2 + 4.0 * g01 * g01, 0.0))
    return np.sqrt(0.5 * (tr + disc))


def _tube_det(dX: FloatArray, dD: FloatArray, d: FloatArray, s: FloatArray) -> FloatArray:
    """Signed transverse tube determinant ((A0 x A1) . d), A = dX + s dD [m^2/sr]."""
    a = dX + s[:, None, None] * dD
    return np.einsum("ij,ij->i", np.cross(a[:, :, 0], a[:, :, 1]), d)


def caustics_on_segment(dX, dD, d, length) -> npt.NDArray[np.int64]:
    """Number of zeros of det(dX + s dD) for s in (0, length): caustics crossed."""
    x0, x1 = dX[:, :, 0], dX[:, :, 1]
    v0, v1 = dD[:, :, 0], dD[:, :, 1]
    c0 = np.einsum("ij,ij->i", np.cross(x0, x1), d)
    c1 = np.einsum("ij,ij->i", np.cross(x0, v1) + np.cross(v0, x1), d)
    c2 = np.einsum("ij,ij->i", np.cross(v0, v1), d)
    count = np.zeros(d.shape[0], dtype=np.int64)
    scale = np.maximum(np.abs(c0) + np.abs(c1) * length + np.abs(c2) * length**2, 1e-300)
    quad = np.abs(c2) * length**2 > 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = c1 * c1 - 4.0 * c2 * c0
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (c1 + np.where(c1 >= 0.0, sq, -sq))
        r1 = np.where(quad, q / c2, -c0 / c1)
        r2 = np.where(quad, c0 / q, np.nan)
    for r in (r1, r2):
        inside = np.isfinite(r) & (r > 1e-9 * length) & (r < length * (1 - 1e-9))
        inside &= np.where(quad, disc > 0.0, np.abs(c1) > 0.0)
        count += inside
    return count


@dataclass
class Segments:
    """Ray segments of one tracing step (subset ``ray`` of the launched rays)."""

    ray: np.ndarray
    o: FloatArray
    d: FloatArray
    length: FloatArray
    l0: FloatArray
    dX: FloatArray
    dD: FloatArray
    order: np.ndarray
    h1: np.ndarray
    h2: np.ndarray


def trace_free(tunnel: Tunnel, origin: FloatArray, dirs: FloatArray, max_order: np.ndarray,
                on_segment: Callable[[Segments], None], *, power_floor: float | None = None,
                power_fn: Callable | None = None, history: np.ndarray | None = None,
                finished: np.ndarray | None = None) -> dict[str, int]:
    """Trace rays through the cells with specular reflections (no forced sequence).

    ``max_order`` (n,) is the number of reflections after which a ray stops (its last
    segment, of that order, is still reported). ``on_segment`` receives each step's
    segments. ``history`` (n, K) int, when given, receives the canonical surface ids.
    ``finished`` (n,) bool, when given, may be set by ``on_segment``: those rays end there.
    Returns counters (escaped through the open ends, lost by rounding, cut by power).
    """
    n = dirs.shape[0]
    o = np.repeat(origin[None, :], n, axis=0)
    d = dirs.copy()
    e1, e2 = transverse_basis(d)
    dX = np.zeros((n, 3, 2))
    dD = np.stack([e1, e2], axis=2)
    loc = tunnel.locate(origin[None, :])
    cell = np.full(n, int(loc["cell"][0]))
    alive = np.ones(n, dtype=bool)
    order = np.zeros(n, dtype=np.int64)
    length = np.zeros(n)
    last = np.full(n, -1)
    power = np.ones(n)
    h1 = np.zeros(n, dtype=np.uint64)
    h2 = np.zeros(n, dtype=np.uint64)
    canon = np.asarray(tunnel.canonical)
    stats = {"escaped": 0, "lost": 0, "power_cut": 0}
    neighbours, flat_walls, curved_walls = _cell_walls(tunnel)
    max_steps = int(np.max(max_order, initial=0)) + 4 * len(tunnel.cells) + 8
    for _ in range(max_steps):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        t_best, what = _next_exits(tunnel, idx, cell, o, d, last, canon, flat_walls,
                                   curved_walls)
        lost = ~np.isfinite(t_best)
        if np.any(lost):
            stats["lost"] += int(lost.sum())
            alive[idx[lost]] = False
            idx, t_best, what = idx[~lost], t_best[~lost], what[~lost]
        on_segment(Segments(idx, o[idx], d[idx], t_best, length[idx], dX[idx], dD[idx],
                             order[idx], h1[idx], h2[idx]))
        if finished is not None:
            ended = finished[idx]
            if np.any(ended):
                alive[idx[ended]] = False
                keep = ~ended
                idx, t_best, what = idx[keep], t_best[keep], what[keep]
        # caps: move into the neighbour cell or leave the tunnel
        capm = what <= -2
        if np.any(capm):
            ci = idx[capm]
            tc = t_best[capm]
            side = -2 - what[capm]
            nb = neighbours[cell[ci], side]
            o[ci] = o[ci] + tc[:, None] * d[ci]
            dX[ci] = dX[ci] + tc[:, None, None] * dD[ci]
            length[ci] += tc
            cell[ci] = nb
            out = nb < 0
            stats["escaped"] += int(out.sum())
            alive[ci[out]] = False
        wall = ~capm
        wi = idx[wall]
        stop = order[wi] >= max_order[wi]
        alive[wi[stop]] = False
        wi, tw, sw = wi[~stop], t_best[wall][~stop], what[wall][~stop]
        for si in np.unique(sw):
            m = sw == si
            ri = wi[m]
            surf = tunnel.surfaces[si]
            x, r, xh, dr, _, cosi = _reflect(tunnel, surf, o[ri], d[ri], dX[ri], dD[ri], tw[m])
            length[ri] += tw[m]
            o[ri], d[ri], dX[ri], dD[ri] = x, r, xh, dr
            cid = canon[si]
            if history is not None:
                history[ri, order[ri]] = cid
            h1[ri] = h1[ri] * _H1 + np.uint64(cid + 1)
            h2[ri] = h2[ri] * _H2 + np.uint64(cid + 1)
            last[ri] = cid
            order[ri] += 1
            if power_fn is not None and power_floor is not None:
                power[ri] *= power_fn(surf, cosi)
                cut = power[ri] < power_floor
                stats["power_cut"] += int(cut.sum())
                alive[ri[cut]] = False
    stats["unfinished"] = int(alive.sum())
    return stats


def _cell_walls(tunnel: Tunnel):
    """Per cell: the neighbour across each end cap (-1: open end), its flat walls as one
    (ids, normals, offsets) block for a vectorised exit test, and its curved walls."""
    neighbours = np.array([[-1 if cap.neighbour is None else cap.neighbour for cap in pair]
                           for pair in tunnel.caps], dtype=np.int64)
    flat_walls, curved_walls = [], []
    for ids in tunnel.cell_surfaces:
        flat = [i for i in ids if tunnel.surfaces[i].kind in ("plane", "facet")]
        nrm = np.array([tunnel.surfaces[i].axis for i in flat]).reshape(-1, 3)
        off = np.array([tunnel.surfaces[i].axis @ tunnel.surfaces[i].point for i in flat])
        flat_walls.append((np.array(flat, dtype=np.int64), nrm, off.reshape(-1)))
        curved_walls.append([i for i in ids if i not in flat])
    return neighbours, flat_walls, curved_walls


def _next_exits(tunnel: Tunnel, idx, cell, o, d, last, canon, flat_walls, curved_walls):
    """Distance to the next wall or cap of rays ``idx`` in their cells, and what they hit:
    a surface index, or ``-2 - k`` for cap ``k`` of the cell (inf, -1: nothing)."""
    t_best = np.full(idx.size, np.inf)
    what = np.full(idx.size, -1)
    for c in np.unique(cell[idx]):
        m = cell[idx] == c
        sub = idx[m]
        tb = np.full(sub.size, np.inf)
        wb = np.full(sub.size, -1)
        flat_ids, flat_n, flat_off = flat_walls[c]
        if flat_ids.size:
            # every flat wall of the cell at once: (rays, walls) exit distances
            dn = d[sub] @ flat_n.T
            with np.errstate(divide="ignore", invalid="ignore"):
                tt = (flat_off[None, :] - o[sub] @ flat_n.T) / dn
            tt = np.where((dn < 0.0) & np.isfinite(tt), np.maximum(tt, 0.0), np.inf)
            k = np.argmin(tt, axis=1)
            tb = tt[np.arange(sub.size), k]
            wb = np.where(np.isfinite(tb), flat_ids[k], -1)
        for si in curved_walls[c]:
            surf = tunnel.surfaces[si]
            on = last[sub] == canon[si]
            ts = tunnel.exit_distance(surf, o[sub], d[sub], on)
            better = ts < tb
            tb = np.where(better, ts, tb)
            wb = np.where(better, si, wb)
        for k, cap in enumerate(tunnel.caps[c]):
            tc = plane_exit(cap.point, cap.normal, o[sub], d[sub])
            better = tc < tb
            tb = np.where(better, tc, tb)
            wb = np.where(better, -2 - k, wb)
        t_best[m] = tb
        what[m] = wb
    return t_best, what


def trace_sequence(tunnel: Tunnel, tx: FloatArray, d0: FloatArray, seqs: np.ndarray,
                    orders: np.ndarray, rx: FloatArray, details: bool = False) -> dict:
    """Trace rays through a fixed sequence of surfaces (analytic extensions) with
    differentials, and evaluate the miss at the receiver.

    Returns ``ok`` (the sequence could be followed), ``err`` (m, 3) miss vector
    (perpendicular to the last direction), ``J`` (m, 3, 2) its Jacobian with respect
    to the launch parameters along ``transverse_basis(d0)``, ``s`` distance along the last
    segment to the closest approach, ``length`` unfolded length; with
    ``details=True`` also reflection points, incident directions, normals, cosines,
    the tube determinant at the receiver and the caustic count. ``dD`` (m, 3, 2) is the
    derivative of the last direction and ``dX_last`` (m, 3, 2) that of the last vertex
    (the last reflection point, or the transmitter) with respect to the same parameters.
    """
    m = d0.shape[0]
    kmax = seqs.shape[1] if seqs.ndim == 2 else 0
    o = np.repeat(tx[None, :], m, axis=0)
    d = d0 / np.linalg.norm(d0, axis=1, keepdims=True)
    e1, e2 = transverse_basis(d)
    dX = np.zeros((m, 3, 2))
    dD = np.stack([e1, e2], axis=2)
    ok = np.ones(m, dtype=bool)
    length = np.zeros(m)
    caust = np.zeros(m, dtype=np.int64)
    out: dict = {}
    if details:
        pts = np.zeros((m, kmax, 3))
        kin = np.zeros((m, kmax, 3))
        nrm = np.zeros((m, kmax, 3))
        cosi = np.zeros((m, kmax))
    planar = np.array([sf.kind == "plane" for sf in tunnel.surfaces])
    plane_n = np.array([sf.axis for sf in tunnel.surfaces])
    plane_p = np.array([sf.point for sf in tunnel.surfaces])
    for j in range(kmax):
        act = np.flatnonzero(ok & (orders > j))
        if act.size == 0:
            break
        col = seqs[act, j]
        flat = planar[col]
        if np.any(flat):
            # All planar reflections of this column at once. Signed distance: on planar
            # walls the sequence is followed on the image line even where a reflection
            # falls behind (two reflections near an edge in the other order); the
            # free-trace validation decides the real order.
            ri, cj = act[flat], col[flat]
            nn = plane_n[cj]
            dn = np.einsum("ij,ij->i", d[ri], nn)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.einsum("ij,ij->i", plane_p[cj] - o[ri], nn) / dn
            good = np.isfinite(t) & (np.abs(dn) > 1e-15)
            ok[ri[~good]] = False
            ri, t, nn = ri[good], t[good], nn[good]
            if details and ri.size:
                caust[ri] += caustics_on_segment(dX[ri], dD[ri], d[ri], t)
                kin[ri, j] = d[ri]
            x, r, xh, dr, nn, ci = _reflect_flat(o[ri], d[ri], dX[ri], dD[ri], t, nn)
            length[ri] += t
            o[ri], d[ri], dX[ri], dD[ri] = x, r, xh, dr
            if details:
                pts[ri, j], nrm[ri, j], cosi[ri, j] = x, nn, ci
        for si in np.unique(col[~flat]):
            ri = act[col == si]
            surf = tunnel.surfaces[si]
            on = (seqs[ri, j - 1] == si) if j > 0 else np.zeros(ri.size, dtype=bool)
            t = tunnel.exit_distance(surf, o[ri], d[ri], on)
            good = np.isfinite(t) & (t > 0.0)
            ok[ri[~good]] = False
            ri, t = ri[good], t[good]
            if ri.size == 0:
                continue
            if details:
                caust[ri] += caustics_on_segment(dX[ri], dD[ri], d[ri], t)
                kin[ri, j] = d[ri]
            x, r, xh, dr, nn, ci = _reflect(tunnel, surf, o[ri], d[ri], dX[ri], dD[ri], t)
            length[ri] += t
            o[ri], d[ri], dX[ri], dD[ri] = x, r, xh, dr
            if details:
                pts[ri, j], nrm[ri, j], cosi[ri, j] = x, nn, ci
    s = np.einsum("ij,ij->i", rx - o, d)
    err = o + s[:, None] * d - rx
    J = dX + s[:, None, None] * dD
    J = J - d[:, :, None] * np.einsum("ij,ijk->ik", d, J)[:, None, :]
    ok &= s > 0.0
    out.update(ok=ok, err=err, J=J, s=s, length=length + s, d_last=d, dD=dD, dX_last=dX)
    if details:
        caust += caustics_on_segment(dX, dD, d, np.maximum(s, 0.0))
        out.update(points=pts, k_in=kin, normals=nrm, cos_inc=cosi,
                   det=_tube_det(dX, dD, d, s), caustics=caust)
    return out
