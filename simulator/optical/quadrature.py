"""Deterministic optical terms: the exact line-of-sight response and the first bounce.

:func:`los_response` is order 0 of every run (Barry et al. 1993, eq. 4 for point
receivers; a converged quadrature over a surface detector). :func:`first_bounce_quadrature`
integrates order 1 over tessellated surfaces (convergent under refinement), the
deterministic reference the Monte-Carlo estimators are tested against.

References
----------
Barry et al., IEEE JSAC 11(3), 1993 (eqs. 2-8).
"""

from __future__ import annotations


import numpy as np
import numpy.typing as npt

from raypath.physics.optics import (SPEED_OF_LIGHT, brdf)
from raypath.simulator.optical.setup import (LOS_SUBDIVISION, OpticalError, OpticalScene, TimeGrid)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def los_response(opt: OpticalScene, grid: TimeGrid) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact LOS power (Barry eq. 4) with occlusion, per pair.

    Returns
    -------
    power : (n_src, n_rx) float64
        LOS power [W].
    hist : (n_src, n_rx, n_bins) float64
        Binned LOS power [W] (a delta at d / c; a surface receiver spreads over its area).
    moments : (n_src, n_rx, 2) float64
        ``sum power t``, ``sum power t^2``.
    """
    ns, nr = len(opt.sources), len(opt.receivers)
    power = np.zeros((ns, nr))
    hist = np.zeros((ns, nr, grid.n_bins))
    mom = np.zeros((ns, nr, 2))
    rc = opt.scene.raycaster
    for j, rx in enumerate(opt.receivers):
        if len(opt.receiver_triangles[j]):
            pts, nrm, area, faces = _tessellate(opt, opt.receiver_triangles[j], LOS_SUBDIVISION)
        else:
            pts, nrm = rx.position[None], rx.normal[None]
            area, faces = np.array([rx.area_m2]), np.array([opt.receiver_face[j]])
        for i, src in enumerate(opt.sources):
            v = pts - src.position
            d = np.linalg.norm(v, axis=1)
            ok = d > 0
            u = v / np.where(ok, d, 1.0)[:, None]
            val = np.where(ok, src.intensity(u @ src.direction) * rx.response(
                -np.einsum("ij,ij->i", u, nrm)) * area / np.where(ok, d * d, 1.0), 0.0)
            live = np.flatnonzero(val > 0)
            if len(live):
                blocked = rc.occluded(np.broadcast_to(src.position, (len(live), 3)), pts[live],
                                      start_faces=np.full(len(live), opt.source_face[i]),
                                      end_faces=faces[live])
                val[live[blocked]] = 0.0
            t = d / SPEED_OF_LIGHT
            power[i, j] = val.sum()
            mom[i, j] = [(val * t).sum(), (val * t * t).sum()]
            b = np.floor(t / grid.bin_width_s).astype(np.int64)
            inside = b < grid.n_bins
            np.add.at(hist[i, j], b[inside], val[inside])
    return power, hist, mom


# --------------------------------------------------------------------------- quadrature
def _tessellate(opt: OpticalScene, tris: IntArray, level: int):
    """Centroids, normals, areas and faces of ``level^2`` congruent pieces per triangle."""
    i, j = np.meshgrid(np.arange(level), np.arange(level), indexing="ij")
    up = (i + j) < level
    dn = (i + j) < level - 1
    bu = np.concatenate([(i[up] + 1 / 3) / level, (i[dn] + 2 / 3) / level])
    bv = np.concatenate([(j[up] + 1 / 3) / level, (j[dn] + 2 / 3) / level])
    c = opt.scene.corners[tris]
    pts = (c[:, None, 0] + bu[None, :, None] * (c[:, None, 1] - c[:, None, 0])
           + bv[None, :, None] * (c[:, None, 2] - c[:, None, 0]))
    k = len(bu)
    area = np.repeat(opt.triangle_areas[tris] / level ** 2, k)
    return (pts.reshape(-1, 3), np.repeat(opt.normal[tris], k, axis=0), area,
            np.repeat(opt.scene.faces.triangle_face[tris], k))


def first_bounce_quadrature(opt: OpticalScene, grid: TimeGrid, level: int = 64,
                            chunk: int = 1 << 18) -> tuple[FloatArray, FloatArray]:
    """Deterministic order-1 response by midpoint quadrature over tessellated surfaces.

    Every scene triangle is cut into ``level^2`` congruent pieces; each piece at x
    with area dA contributes (Barry eq. 5, general BRDF)
    ``I(phi) cos(theta_i) / d1^2 * f * cos(theta_o) * A_eff(psi) / d2^2 * dA``
    when both segments are free, at delay ``(d1 + d2) / c``. The error falls as
    ``level^-2`` for smooth integrands (tests check the convergence).

    Returns
    -------
    power : (n_src, n_rx) float64
        First-bounce power [W].
    hist : (n_src, n_rx, n_bins) float64
        Binned first-bounce power [W].
    """
    if any(len(t) for t in opt.receiver_triangles):
        raise OpticalError("the first-bounce quadrature supports point receivers only")
    ns, nr = len(opt.sources), len(opt.receivers)
    power = np.zeros((ns, nr))
    hist = np.zeros((ns, nr, grid.n_bins))
    rc = opt.scene.raycaster
    tris = np.flatnonzero(opt.diffuse + opt.specular > 0)
    per = max(1, chunk // (level * level))
    for s0 in range(0, len(tris), per):
        pts, _, area, faces = _tessellate(opt, tris[s0:s0 + per], level)
        tri_of = np.repeat(tris[s0:s0 + per], level * level)
        for i, src in enumerate(opt.sources):
            v1 = pts - src.position
            d1 = np.linalg.norm(v1, axis=1)
            u1 = v1 / d1[:, None]
            nrm = opt.shading_normals(tri_of, u1)
            inten = src.intensity(u1 @ src.direction)
            cos_i = -np.einsum("ij,ij->i", nrm, u1)
            for j, rx in enumerate(opt.receivers):
                v2 = rx.position - pts
                d2 = np.linalg.norm(v2, axis=1)
                u2 = v2 / d2[:, None]
                cos_o = np.einsum("ij,ij->i", nrm, u2)
                resp = rx.response(-(u2 @ rx.normal))
                live = np.flatnonzero((inten > 0) & (cos_i > 0) & (cos_o > 0) & (resp > 0))
                if not len(live):
                    continue
                t = tri_of[live]
                f = brdf(nrm[live], -u1[live], u2[live], opt.diffuse[t], opt.specular[t],
                         opt.exponent[t])
                val = (inten[live] * cos_i[live] / d1[live] ** 2 * f * cos_o[live] * resp[live]
                       * rx.area_m2 / d2[live] ** 2 * area[live])
                b1 = rc.occluded(np.broadcast_to(src.position, (len(live), 3)), pts[live],
                                 start_faces=np.full(len(live), opt.source_face[i]),
                                 end_faces=faces[live])
                b2 = rc.occluded(pts[live], np.broadcast_to(rx.position, (len(live), 3)),
                                 start_faces=faces[live],
                                 end_faces=np.full(len(live), opt.receiver_face[j]))
                val = np.where(b1 | b2, 0.0, val)
                delay = (d1[live] + d2[live]) / SPEED_OF_LIGHT
                power[i, j] += val.sum()
                b = np.floor(delay / grid.bin_width_s).astype(np.int64)
                inside = b < grid.n_bins
                np.add.at(hist[i, j], b[inside], val[inside])
    return power, hist
