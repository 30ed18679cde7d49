"""The ray field on tunnel cross-sections as a ray-tube integral (modal projection).

A cross-section at arc length ``s`` is an aperture: the field crossing it is the sum
over ray tubes, and an integral of the field against a smooth function (a mode
profile) is a quadrature over the launch directions,

    int F . psi dA = sum_rays E_ray(x) . psi(x) |det J| dOmega / |d . t|,

with ``E_ray = lambda / (4 pi) (M e_tx) exp(-j k L) j^n_c / sqrt|det J|`` the ray's field
(:mod:`.results`), ``J`` its transverse tube Jacobian [m^2/sr], ``dOmega`` the solid angle
of one launched ray and ``d . t`` the cosine between the ray and the axis. The product
``E |det J|`` goes as ``sqrt|det J|``: finite at caustics, where the pointwise ray field
is not, so the projection needs no caustic correction and no exact-path refinement; its
cost is that of tracing the rays. This is the ray-to-mode conversion of hybrid tunnel
models (e.g. Dudley et al., IEEE Antennas Propag. Mag. 49(2), 2007).

Each launch is two independent halves (the second a shifted Hammersley set, as in
:mod:`.solver`); the difference of their two projections estimates the quadrature
error (:attr:`ApertureSamples.halves`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator import budget
from raypath.simulator.tunnel.rays import (Segments, hammersley_directions, trace_free,
                                           trace_sequence)
from raypath.simulator.tunnel.results import pol_vector, reflection_jones
from raypath.visibility.tunnel_geometry import Tunnel

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ApertureSamples:
    """Ray crossings of one cross-section, weighted for the tube integral.

    ``uv`` (n, 2): lateral (to the left of the axis) and height of each crossing [m];
    ``field_area`` (n, 2, 2) complex: ``E |det J| dOmega / |d . t|`` [V m] per unit
    source, for a V (0) and an H (1) transmitter, lateral (0) and vertical (1)
    components; ``half`` (n,): which half-launch (0 or 1) the ray belongs to.
    """

    s: float
    uv: FloatArray
    field_area: npt.NDArray[np.complex128]
    half: np.ndarray


def trace_apertures(tunnel: Tunnel, tx: FloatArray, s_list: list[float], frequency_hz: float,
                    rays: int, max_reflections: int, half_angle_rad: float,
                    budget_s: float | None = None) -> list[ApertureSamples]:
    """Launch ``rays`` (two shifted halves) into the forward cone of ``half_angle_rad``
    about the axis and record each ray's first forward crossing of the cross-sections at
    arc lengths ``s_list`` [m] (absolute, increasing), within ``max_reflections``
    reflections; a ray ends at the last section."""
    from raypath.simulator.tunnel.solver import HALF_SHIFT

    budget.check(budget.tunnel_segments(int(rays), int(max_reflections)), budget_s)
    f = float(frequency_hz)
    lam = SPEED_OF_LIGHT / f
    k0 = 2 * np.pi / lam
    loc = tunnel.locate(tx[None, :])
    _, tan0 = tunnel.axis_point(loc["s"])
    parts, halves = [], []
    for tag, (n_part, shift) in enumerate(zip([(rays + 1) // 2, rays // 2],
                                              [(0.0, 0.0), HALF_SHIFT])):
        dirs, omega = hammersley_directions(n_part, tan0[0], min(half_angle_rad, 0.5 * np.pi),
                                            shift)
        parts.append(dirs)
        halves.append(np.full(n_part, tag))
    dirs = np.concatenate(parts)
    half = np.concatenate(halves)
    d_omega = np.full(dirs.shape[0], omega / dirs.shape[0])    # both halves: one quadrature
    n = dirs.shape[0]
    planes = [tunnel.axis_point([s]) for s in s_list]
    centres = np.array([p[0][0] for p in planes])
    tangents = np.array([p[1][0] for p in planes])
    reach = 1.5 * tunnel.profile.half_width + tunnel.profile.axis_height
    m = len(s_list)
    hit = np.zeros((m, n), dtype=bool)
    x_hit = np.zeros((m, n, 3))
    order_hit = np.zeros((m, n), dtype=np.int64)
    history = np.full((n, max(int(max_reflections), 1)), -1, dtype=np.int32)
    done = np.zeros(n, dtype=bool)

    def on_segment(sg: Segments) -> None:
        for i in range(m):
            dn = sg.d @ tangents[i]
            with np.errstate(divide="ignore", invalid="ignore"):
                tau = ((centres[i] - sg.o) @ tangents[i]) / dn
            ok = (dn > 1e-12) & (tau >= 0.0) & (tau < sg.length) & ~hit[i, sg.ray]
            if not np.any(ok):
                continue
            x = sg.o[ok] + tau[ok, None] * sg.d[ok]
            near = np.linalg.norm(x - centres[i], axis=1) <= reach
            r = sg.ray[ok][near]
            hit[i, r] = True
            x_hit[i, r] = x[near]
            order_hit[i, r] = sg.order[ok][near]
            if i == m - 1:
                done[r] = True

    trace_free(tunnel, tx, dirs, np.full(n, int(max_reflections)), on_segment, history=history,
               finished=done)
    out = []
    for i, s in enumerate(s_list):
        r = np.flatnonzero(hit[i])
        left = np.array([-tangents[i, 1], tangents[i, 0], 0.0])
        if r.size == 0:
            out.append(ApertureSamples(s, np.zeros((0, 2)), np.zeros((0, 2, 2), complex),
                                       np.zeros(0, int)))
            continue
        seq = history[r].astype(np.int64)
        tr = trace_sequence(tunnel, tx, dirs[r], seq, order_hit[i, r], x_hit[i, r], details=True)
        good = tr["ok"]
        r, seq = r[good], seq[good]
        tr = {k: v[good] for k, v in tr.items()}
        jones = reflection_jones(tunnel, f, dirs[r], tr["d_last"], order_hit[i, r], seq,
                                 tr["k_in"], tr["normals"], tr["cos_inc"])      # (P, 2, 2)
        basis = np.stack([pol_vector(tr["d_last"], "V"), pol_vector(tr["d_last"], "H")],
                         axis=1)                                                 # (P, 2, 3)
        e = np.einsum("prt,prc->ptc", jones, basis)                              # (P, 2 tx, 3)
        cos_t = np.abs(tr["d_last"] @ tangents[i])
        scale = (lam / (4 * np.pi)) * np.exp(-1j * k0 * tr["length"]) * \
            np.exp(0.5j * np.pi * tr["caustics"]) * np.sqrt(np.abs(tr["det"])) * \
            d_omega[r] / cos_t
        e = e * scale[:, None, None]
        comps = np.stack([e @ left, e[:, :, 2]], axis=2)                        # (P, 2, 2)
        x = x_hit[i, r]
        uv = np.stack([(x - centres[i]) @ left, x[:, 2]], axis=1)
        out.append(ApertureSamples(float(s), uv, comps, half[r]))
    return out
