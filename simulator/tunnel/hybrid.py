"""Hybrid ray-mode model: rays in the near zone, modes excited by the ray field beyond.

Near the source many modes interfere and ray optics is right; far away only a few
modes survive and the modal description is exact, while geometrical optics on curved
walls fails there (sub-wavelength focusing: the circular far zone and the gallery rays
of bends, see :mod:`.solver`). The hybrid model splits the tunnel at a transition arc
length ``s_t`` from the transmitter, as the published hybrid models do [1]_ [2]_:

1. the exact ray paths (:class:`.solver.TunnelSolver`) give the field at the receivers
   up to ``s_t``;
2. the ray field crossing the section at ``s_t`` is projected on the numerical vector
   modes of the section (:mod:`.modes`: EH, TE0m, TM0m-like), ``G c = int F . psi dA``,
   by the ray-tube integral over the launched rays (:mod:`.aperture`: finite at
   caustics, the cost of tracing the rays), or, with ``projection="nodes"``, from the
   exact paths to the nodes of a cross-section mesh (used with the image method);
3. the modes propagate, ``exp(-j beta (s - s_t))``, and are re-projected where a
   section of another curvature begins (mode matching on the common profile);
4. a receiver beyond ``s_t`` gets ``E = sum c psi(rx) exp(-j beta (s - s_t))``, received
   along ``theta``-hat of the axis (V, -z) or ``phi``-hat (H, the left).

The transition defaults to ``D^2 / lambda`` (``D`` the width or diameter of the profile),
the distance beyond which the higher modes excited by a point source have spread over
the whole cross-section (the break point of Zhang's model [1]_). The two descriptions are
compared over a window of :data:`CONTINUITY_WINDOW_M` beyond ``s_t``
(:attr:`HybridTunnelResult.continuity`): on five sections 0, 12.5, ..., 50 m past it,
the power in the modes projected from the rays there against that of the modes
propagated from ``s_t`` (``section_difference_db_*``, their mean
``window_difference_db_*``), and the mean power at the receivers in the window.
(Modes cannot be compared before ``s_t``: propagated backwards, the lossy high-order
ones grow without bound.)

Group delays: mode ``j`` arrives after ``(s - s_t) k / (c Re beta_j)`` beyond the
transition (its group velocity ``c Re(beta) / k`` in a straight guide), plus the
transition's own delay ``s_t / c``; :meth:`HybridTunnelResult.mode_delays` gives them.

References
----------
.. [1] Y. P. Zhang, "Novel model for propagation loss prediction in tunnels", IEEE
   Trans. Veh. Technol. 52(5), 1308-1314, 2003 (ray optics before, waveguide modes
   beyond a break point).
.. [2] D. G. Dudley, M. Lienard, S. F. Mahmoud, P. Degauque, "Wireless propagation in
   tunnels", IEEE Antennas Propag. Mag. 49(2), 11-26, 2007.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import SPEED_OF_LIGHT
from raypath.simulator.tunnel.aperture import trace_apertures
from raypath.simulator.tunnel.modes import (Bend, TunnelModes, assemble_fem, cross_section_mesh,
                                            solve_modes)
from raypath.simulator.tunnel.rays import TunnelInputError
from raypath.simulator.tunnel.results import pol_vector
from raypath.visibility.tunnel_geometry import (CircularProfile, CurvedSection,
                                                RectangularProfile, Tunnel)

FloatArray = npt.NDArray[np.float64]

APERTURE_CONE_FACTOR = 1.5
"""The aperture launch cone: this times the steepest angle of the retained modes."""

APERTURE_ERROR_WARN = 0.1
"""Warn when the two half-launches of the aperture integral differ by more (relative)."""

DEFAULT_APERTURE_RAYS = 100_000
"""Default rays of the aperture integral (the projection of the ray field on the modes)."""

CONTINUITY_WINDOW_M = 50.0
"""Length of the window beyond the transition where rays and modes are compared [m]."""


def profile_span(profile: RectangularProfile | CircularProfile) -> float:
    """Largest transverse dimension of the profile [m] (width, or the diameter)."""
    if isinstance(profile, RectangularProfile):
        return max(profile.width, profile.height)
    return 2.0 * profile.radius


def default_transition_m(tunnel: Tunnel, frequency_hz: float) -> float:
    """``D^2 / lambda`` [m] for the profile span ``D``."""
    lam = SPEED_OF_LIGHT / float(frequency_hz)
    return profile_span(tunnel.profile) ** 2 / lam


def _section_bends(tunnel: Tunnel) -> list[tuple[float, float, Bend | None]]:
    """Per section: axis arc-length start, end [m] and its :class:`Bend` (None: straight)."""
    out = []
    s = 0.0
    for sec in tunnel.sections:
        if isinstance(sec, CurvedSection):
            length = sec.radius * sec.angle_rad
            out.append((s, s + length, Bend(sec.radius, sec.turn)))
        else:
            length = sec.length
            out.append((s, s + length, None))
        s += length
    return out


def _local_frame(tunnel: Tunnel, s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Axis point, tangent and left unit vector at arc length ``s``."""
    p, t = tunnel.axis_point([s])
    t = t[0]
    return p[0], t, np.array([-t[1], t[0], 0.0])


@dataclass(frozen=True)
class HybridTunnelResult:
    """Received field of a hybrid run at one frequency, both polarisations.

    ``gain(pol)`` is ``|H|^2`` per receiver (M,), with ``H`` the ray sum up to the
    transition and the mode sum beyond it (``method`` (M,) says which).
    """

    receivers: FloatArray
    distance_m: FloatArray
    """Arc length from the transmitter to each receiver [m]."""
    method: np.ndarray
    """``"rays"`` or ``"modes"`` per receiver."""
    field_v: npt.NDArray[np.complex128]
    field_h: npt.NDArray[np.complex128]
    transition_m: float
    modes: TunnelModes
    """The vector modes of the section at the transition."""
    amplitudes: dict
    """Modal amplitudes (J,) at the transition of the field of a V and of an H
    transmitter (``{"V": ..., "H": ...}``)."""
    ray_paths: object
    """The ray result of the near-zone receivers (:class:`.results.TunnelPaths`)."""
    frequency_hz: float = 0.0
    mode_terms: dict = field(default_factory=dict)
    """Per polarisation, each mode's received term at the modal receivers (n_far, J)."""
    mode_delay_s: FloatArray | None = None
    """Group delay of each mode at the modal receivers (n_far, J) [s]: ``s_t / c`` plus
    ``(s - s_t) k / (c Re beta)`` with the modes of the receiver's section."""
    continuity: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def arrivals(self, i: int, polarization: str = "V"
                 ) -> tuple[FloatArray, npt.NDArray[np.complex128], np.ndarray]:
        """The impulse response of receiver ``i``: delays [s], complex coefficients ``a``
        (``H = sum a exp(-j 2 pi f tau)``) and reflection counts (-1 for modes): its ray
        paths up to the transition, one arrival per mode (at its group delay) beyond."""
        i = int(i) % self.receivers.shape[0]
        if self.method[i] == "rays":
            j = int(np.sum(self.method[:i] == "rays"))
            idx = self.ray_paths.for_receiver(j)
            a = self.ray_paths.coefficients(self.frequency_hz, polarization)[idx]
            return (self.ray_paths.delay_s[idx], a,
                    np.asarray(self.ray_paths.num_interactions)[idx])
        j = int(np.sum(self.method[:i] == "modes"))
        tau = self.mode_delay_s[j]
        a = self.mode_terms[polarization][j] * np.exp(2j * np.pi * self.frequency_hz * tau)
        order = np.argsort(tau)
        return tau[order], a[order], np.full(tau.size, -1)

    def field(self, polarization: str) -> npt.NDArray[np.complex128]:
        return self.field_v if polarization == "V" else self.field_h

    def received_gain(self, frequency_hz: float | None = None, polarization: str = "V"
                      ) -> FloatArray:
        """``|H|^2`` per receiver (M,) [1] (the frequency is that of the run)."""
        return np.abs(self.field(polarization)) ** 2

    def mode_delays(self, polarization: str = "V") -> dict:
        """Per mode: amplitude at the transition (for a transmitter of ``polarization``),
        dominant polarisation, attenuation [dB/m] and group delay per metre beyond the
        transition [s/m] (``k / (c Re beta)``)."""
        m: TunnelModes = self.modes
        k = 2 * np.pi * m.frequency_hz / SPEED_OF_LIGHT
        return {"amplitude": self.amplitudes[polarization], "polarization": m.polarization(),
                "attenuation_db_per_m": m.attenuation_db_per_m,
                "group_delay_s_per_m": k / (SPEED_OF_LIGHT * m.beta.real),
                "transition_delay_s": self.transition_m / SPEED_OF_LIGHT}


@dataclass(frozen=True)
class HybridTunnelSolver:
    """Rays up to ``transition_m`` from the transmitter, modes beyond (module docstring).

    Parameters
    ----------
    ray_solver : callable
        ``ray_solver(tunnel, tx, receivers, frequency_hz=...)`` giving a result with
        ``jones`` and ``delay_s`` (:class:`.solver.TunnelSolver`).
    transition_m : float, optional
        Transition arc length from the transmitter [m] (default ``D^2 / lambda``).
    n_modes : int
        Modes per polarisation (default 60).
    projection_spacing_m : float, optional
        Node spacing of the projection cross-section [m] (default ``lambda``, at most a
        twentieth of the profile span).
    mode_spacing_m : float, optional
        Mesh spacing of the mode solver (default :func:`.modes.solve_modes`'s).
    continuity : bool
        Project the ray field on two sections of the window beyond the transition too,
        and compare it with the propagated modes (default True; off when the ray solver
        cannot reach the window, e.g. the image method of the straight part before a
        bend).
    projection : ``"aperture"`` or ``"nodes"``
        How the ray field is projected on the modes. ``"aperture"`` (default): the
        ray-tube integral over the launched rays (:mod:`.aperture`; cost of tracing
        ``aperture_rays``, finite at caustics). ``"nodes"``: the exact paths to the nodes
        of a cross-section mesh of spacing ``projection_spacing_m`` (thousands of
        receivers; used with the image method, where those are cheap).
    aperture_rays : int, optional
        Rays of the aperture integral (default the larger of the ray solver's rays and
        :data:`DEFAULT_APERTURE_RAYS`); the two half-launches' difference is reported
        as ``stats["aperture_error"]``.

    Notes
    -----
    A transition at the junction of two sections projects the ray field on the modes of
    the section that begins there: a straight rectangular stretch before a bend is
    exact by the image method, and its field at the bend's entrance excites the bend's
    modes (mode matching, the classical treatment of a straight-curved junction).
    """

    ray_solver: object
    transition_m: float | None = None
    n_modes: int = 60
    projection_spacing_m: float | None = None
    mode_spacing_m: float | None = None
    continuity: bool = True
    projection: str = "aperture"
    aperture_rays: int | None = None

    def __call__(self, tunnel: Tunnel, transmitters: npt.ArrayLike, receivers: npt.ArrayLike,
                 frequency_hz: float, *, progress=None) -> HybridTunnelResult:
        t0 = time.perf_counter()
        f = float(frequency_hz)
        if not (np.isfinite(f) and f > 0):
            raise TunnelInputError(f"frequency must be positive and finite, got {frequency_hz!r}")
        tx = np.asarray(transmitters, dtype=np.float64).reshape(3)
        rxs = np.atleast_2d(np.asarray(receivers, dtype=np.float64))
        lam = SPEED_OF_LIGHT / f
        loc_tx = tunnel.locate(tx[None, :])
        loc = tunnel.locate(rxs)
        if not (loc_tx["inside"][0] and np.all(loc["inside"])):
            raise TunnelInputError("the transmitter and every receiver must lie inside the tunnel")
        s_tx = float(loc_tx["s"][0])
        dist = loc["s"] - s_tx
        if np.any(dist < 0):
            raise TunnelInputError("the hybrid model needs every receiver ahead of the "
                                   "transmitter along the axis (arc length > 0)")
        s_t = default_transition_m(tunnel, f) if self.transition_m is None else \
            float(self.transition_m)
        if not (np.isfinite(s_t) and s_t > 0):
            raise TunnelInputError(f"transition distance must be positive, got {s_t!r}")
        s_t = min(s_t, tunnel.length - s_tx - 1e-6 * tunnel.size)
        near = dist <= s_t
        stats: dict = {"method": "hybrid", "transition_m": s_t, "n_modes": int(self.n_modes)}

        # 1. modes of the section at the transition
        sections = _section_bends(tunnel)
        s_abs = s_tx + s_t
        k_sec = next(i for i, (a, b, _) in enumerate(sections) if s_abs <= b + 1e-9)
        if s_abs >= sections[k_sec][1] - 1e-6 * tunnel.size and k_sec + 1 < len(sections):
            k_sec += 1                 # a transition at a junction: the next section's modes
        t1 = time.perf_counter()
        mode_cache: dict = {}

        def modes_of(sec: int) -> TunnelModes:
            if sec not in mode_cache:
                mode_cache[sec] = solve_modes(tunnel.profile, tunnel.materials, f,
                                              self.n_modes, self.mode_spacing_m,
                                              bend=sections[sec][2])
            return mode_cache[sec]

        modes = modes_of(k_sec)
        stats["t_modes_s"] = time.perf_counter() - t1

        # 2. modal amplitudes at the transition (and at two sections of the window
        # beyond it, for the continuity check) from the ray field
        s_hi = min(s_abs + CONTINUITY_WINDOW_M, tunnel.length - 1e-6 * tunnel.size) \
            if self.continuity else s_abs
        s_secs = [s_abs + q * (s_hi - s_abs) for q in (0.0, 0.25, 0.5, 0.75, 1.0)] \
            if s_hi > s_abs + 1e-9 else [s_abs]
        win = (dist > s_t) & (dist <= s_hi - s_tx)
        bend = sections[k_sec][2]
        rho = (lambda u: np.ones_like(u)) if bend is None else bend.rho
        t2 = time.perf_counter()
        if self.projection == "aperture":
            sec_amps, quad_err = self._aperture_amplitudes(tunnel, tx, s_secs, f, modes, stats)
            ray_rx = [rxs[near], rxs[win]]
            rays = self.ray_solver(tunnel, tx, np.concatenate(ray_rx), frequency_hz=f) \
                if sum(r.shape[0] for r in ray_rx) else _NoRays()
            fields = _ray_fields(rays, f, sum(r.shape[0] for r in ray_rx))
            stats["aperture_error"] = quad_err
            if quad_err is not None and quad_err > APERTURE_ERROR_WARN:
                stats.setdefault("warnings", []).append(
                    f"the aperture integral's two half-launches differ by {quad_err:.0%} "
                    f"in the strongest modes: raise aperture_rays (now "
                    f"{stats['aperture_rays']:,}) or narrow the cone")
        else:
            h_p = self.projection_spacing_m or min(lam, profile_span(tunnel.profile) / 20.0)
            pmesh = cross_section_mesh(tunnel.profile, h_p)
            n_p = pmesh.nodes.shape[0]
            ray_rx = [rxs[near]] + [_section_points(tunnel, pmesh, x) for x in s_secs] + \
                [rxs[win]]
            rays = self.ray_solver(tunnel, tx, np.concatenate(ray_rx), frequency_hz=f)
            fields = _ray_fields(rays, f, sum(r.shape[0] for r in ray_rx))   # (n, 2 tx, 3)
            m_proj = assemble_fem(pmesh, rho)[2]
            n0 = int(near.sum())
            sec_amps = []
            for i, s_sec in enumerate(s_secs):
                fs = fields[n0 + i * n_p:n0 + (i + 1) * n_p]
                _, _, l_i = _local_frame(tunnel, s_sec)
                sec_amps.append({pol: modes.amplitudes(fs[:, col] @ l_i, fs[:, col, 2],
                                                       mesh=pmesh, weights=m_proj)
                                 for pol, col in (("V", 0), ("H", 1))})
            stats["projection_nodes"] = n_p
        stats["t_rays_s"] = time.perf_counter() - t2
        n_near = int(near.sum())
        win_fields = fields[fields.shape[0] - int(win.sum()):]
        # modal amplitudes of the field of a V and an H transmitter at the transition
        amps = sec_amps[0]

        # 3. receivers: rays up to the transition, modes beyond (co-polar reception:
        # V along theta-hat of the axis, -z; H along phi-hat, the left)
        out, terms = {}, {}
        coef = {pol: rays.coefficients(f, pol) * np.exp(-2j * np.pi * f * rays.delay_s)
                for pol in ("V", "H")}
        far = np.flatnonzero(~near)
        for pol in ("V", "H"):
            out[pol] = np.zeros(rxs.shape[0], np.complex128)
            tot = np.zeros(fields.shape[0], np.complex128)
            np.add.at(tot, rays.rx, coef[pol])
            out[pol][near] = tot[:n_near]
            e, terms[pol], betas = self._propagate(
                sections, k_sec, s_abs, amps[pol], modes_of, loc["s"][far], loc["y"][far],
                loc["z"][far], per_mode=True)
            out[pol][far] = -e[:, 1] if pol == "V" else e[:, 0]
            terms[pol] = -terms[pol][:, 1] if pol == "V" else terms[pol][:, 0]
        k0 = 2 * np.pi * f / SPEED_OF_LIGHT
        mode_delay = (s_t + (dist[far, None] - s_t) * k0 / betas.real) / SPEED_OF_LIGHT

        # 4. continuity: the power in the modes projected from the rays on five sections
        # of the window (its mean over them) against the modes propagated from the
        # transition, and the receivers in the window
        cont: dict = {"window_m": [float(s_t), float(s_hi - s_tx)],
                      "sections_m": [float(x - s_tx) for x in s_secs]}
        for pol in ("V", "H"):
            diffs = []
            for s_sec, a_sec in zip(s_secs, sec_amps):
                prop = amps[pol] * np.exp(-1j * modes.beta * (s_sec - s_abs))
                diffs.append(_db_ratio(float(np.sum(np.abs(prop) ** 2)),
                                       float(np.sum(np.abs(a_sec[pol]) ** 2))))
            cont[f"section_difference_db_{pol}"] = diffs
            done = [d for d in diffs if d is not None]
            cont[f"window_difference_db_{pol}"] = float(np.mean(done)) if done else None
            w_rx = np.flatnonzero(win)
            if w_rx.size:
                tot = np.zeros(fields.shape[0], np.complex128)
                np.add.at(tot, rays.rx, coef[pol])
                ray_w = tot[fields.shape[0] - win_fields.shape[0]:]
                cont[f"receiver_difference_db_{pol}"] = _db_ratio(
                    float(np.mean(np.abs(out[pol][w_rx]) ** 2)),
                    float(np.mean(np.abs(ray_w) ** 2)))
            cont["receivers"] = int(w_rx.size)
        stats["t_total_s"] = time.perf_counter() - t0
        stats["ray_stats"] = {k: v for k, v in getattr(rays, "stats", {}).items()
                              if k != "warnings"}
        return HybridTunnelResult(
            receivers=rxs, distance_m=dist, method=np.where(near, "rays", "modes"),
            field_v=out["V"], field_h=out["H"], transition_m=s_t, modes=modes,
            amplitudes=amps, ray_paths=rays, frequency_hz=f,
            mode_terms={pol: terms[pol] for pol in ("V", "H")}, mode_delay_s=mode_delay,
            continuity=cont, stats=stats)

    def _aperture_amplitudes(self, tunnel, tx, s_secs, f, modes, stats):
        """Modal amplitudes on each section from the ray-tube integral (:mod:`.aperture`)
        and the quadrature error at the transition: the largest relative difference,
        over the modes holding 99 % of the power, between the two half-launches."""
        solver = self.ray_solver
        cone = getattr(solver, "cone_half_angle_deg", None)
        half = np.pi if cone is None else np.radians(cone)
        # rays steeper than the retained modes' angles only feed modes left out (kt = k
        # sin(theta) in a straight guide): launch within 1.5 times that angle
        k0 = 2 * np.pi * f / SPEED_OF_LIGHT
        kt_max = float(np.max(modes.transverse_wavenumber.real))
        half = min(half, float(np.arcsin(min(1.0, APERTURE_CONE_FACTOR * kt_max / k0))))
        stats["aperture_cone_deg"] = float(np.degrees(half))
        n = int(self.aperture_rays or max(getattr(solver, "rays", 0), DEFAULT_APERTURE_RAYS))
        samples = trace_apertures(tunnel, tx, s_secs, f, n,
                                  int(getattr(solver, "max_reflections", 30)), half,
                                  getattr(solver, "budget_s", None))
        stats["aperture_rays"] = n
        out, err = [], None
        for i, ap in enumerate(samples):
            stats.setdefault("aperture_crossings", []).append(int(ap.uv.shape[0]))
            amps = {}
            for pol, col in (("V", 0), ("H", 1)):
                fa = ap.field_area[:, col]
                amps[pol] = modes.amplitudes_from_integrals(ap.uv, fa[:, 0], fa[:, 1])
                if i == 0:
                    h = [modes.amplitudes_from_integrals(ap.uv[ap.half == k],
                                                         2 * fa[ap.half == k, 0],
                                                         2 * fa[ap.half == k, 1])
                         for k in (0, 1)]
                    p = np.abs(amps[pol]) ** 2
                    keep = np.argsort(-p)[:max(int(np.searchsorted(
                        np.cumsum(np.sort(p)[::-1]) / max(p.sum(), 1e-300), 0.99)) + 1, 1)]
                    e = float(np.max(np.abs(h[0][keep] - h[1][keep]) /
                                     np.maximum(np.abs(amps[pol][keep]), 1e-300)))
                    err = e if err is None else max(err, e)
            out.append(amps)
        return out, err

    @staticmethod
    def _propagate(sections, k_sec, s_abs, c, modes_of, s_pts, u_pts, v_pts,
                   per_mode: bool = False):
        """Transverse field (n, 2) (lateral, vertical) of the mode sum at points (arc
        length ``s_pts`` >= ``s_abs`` [m], lateral ``u_pts``, height ``v_pts``) from
        amplitudes ``c`` at ``s_abs`` in section ``k_sec``; with ``per_mode`` also each
        mode's term (n, 2, J) and the propagation constants of the point's section
        (n, J)."""
        s_pts = np.asarray(s_pts, float)
        uv = np.stack([u_pts, v_pts], axis=1)
        res = np.zeros((s_pts.size, 2), np.complex128)
        amp = np.asarray(c, np.complex128)
        terms = np.zeros((s_pts.size, 2, amp.size), np.complex128)
        betas = np.ones((s_pts.size, amp.size), np.complex128)
        sec, s0 = k_sec, s_abs
        while True:
            m = modes_of(sec)
            end = sections[sec][1]
            here = (s_pts <= end + 1e-9) & (s_pts >= s0 - 1e-9)
            if np.any(here):
                prop = np.exp(-1j * np.outer(s_pts[here] - s0, m.beta)) * amp[None, :]
                t = m.evaluate(uv[here]) * prop[:, None, :]
                res[here] = t.sum(axis=2)
                terms[here] = t
                betas[here] = m.beta[None, :]
            if sec + 1 >= len(sections) or not np.any(s_pts > end + 1e-9):
                return (res, terms, betas) if per_mode else res
            # mode matching at the junction: the field on the nodes, on the next modes
            nodes_field = m.psi @ (amp * np.exp(-1j * m.beta * (end - s0)))
            n = m.mesh.nodes.shape[0]
            nxt = modes_of(sec + 1)
            fu, fv = nodes_field[:n], nodes_field[n:]
            if nxt.mesh is not m.mesh:
                interp = m.mesh.interpolation(nxt.mesh.nodes)
                fu, fv = interp @ fu, interp @ fv
            amp = nxt.amplitudes(fu, fv)
            sec, s0 = sec + 1, end


class _NoRays:
    """The ray result of a hybrid run without near-zone or window receivers."""

    num_paths = 0
    rx = np.zeros(0, dtype=np.int64)
    delay_s = np.zeros(0)
    num_interactions = np.zeros(0, dtype=np.int64)
    stats: dict = {}

    def coefficients(self, frequency_hz: float, polarization: str = "V") -> np.ndarray:
        return np.zeros(0, np.complex128)

    def for_receiver(self, i: int) -> np.ndarray:
        return np.zeros(0, dtype=np.int64)


def _db_ratio(a: float, b: float) -> float | None:
    return float(10 * np.log10(a / b)) if a > 0 and b > 0 else None


def _section_points(tunnel: Tunnel, mesh, s: float) -> FloatArray:
    """3-D points of the cross-section mesh nodes at arc length ``s``, moved inside the
    walls by 1e-6 of their size."""
    centre, _, left = _local_frame(tunnel, s)
    za = tunnel.profile.axis_height
    uv = mesh.nodes * (1.0 - 1e-6)
    uv[:, 1] += 1e-6 * za
    pts = centre[None, :] + uv[:, :1] * left[None, :]
    pts[:, 2] = uv[:, 1]
    return pts


def _ray_fields(rays, frequency_hz: float, n_rx: int) -> npt.NDArray[np.complex128]:
    """Field vectors at each receiver (n, 2, 3) for a V (0) and an H (1) transmitter:
    ``sum_paths (J e_tx)`` in Cartesian components, with the phase of each delay."""
    out = np.zeros((n_rx, 2, 3), np.complex128)
    if rays.num_paths == 0:
        return out
    jon = rays.jones(frequency_hz)                           # (P, 2 rx, 2 tx)
    ph = np.exp(-2j * np.pi * frequency_hz * rays.delay_s)
    basis = np.stack([pol_vector(rays.d_arrival, "V"), pol_vector(rays.d_arrival, "H")],
                     axis=1)                                 # (P, 2, 3)
    vec = np.einsum("prt,prc->ptc", jon, basis) * ph[:, None, None]
    for t in range(2):
        for c in range(3):
            np.add.at(out[:, t, c], rays.rx, vec[:, t, c])
    return out
