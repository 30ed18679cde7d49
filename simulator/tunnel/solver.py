"""Tunnel propagation: ray launching, reception spheres, exact-path refinement, ray tubes.

Modules: this one holds the solver (:class:`TunnelSolver`); ray transport is in
:mod:`raypath.simulator.tunnel.rays`, results and the physical stage in
:mod:`raypath.simulator.tunnel.results`, the analytic geometry in
:mod:`raypath.visibility.tunnel_geometry`.

The engine needs no visibility graph (in a tunnel almost every wall sees every
other one). It works in two stages, like the deterministic solver:

Geometric stage (:class:`TunnelSolver`, frequency-free except for the optional
power threshold)
    1. Launch ``rays`` directions from the transmitter on a Hammersley set over
       the sphere or a cone about the tunnel axis; trace them through the chain of
       cells with specular reflections on the analytic walls up to
       ``max_reflections`` (default 30) or until the product of reflection
       powers falls below ``min_power_db`` relative to line of sight.
    2. Reception: each receiver has a sphere of radius
       ``sphere_factor * alpha * max(L, sigma)``, with ``alpha = sqrt(Omega / N)``
       the angular spacing of the launch set [rad], ``L`` the unfolded length at
       the closest approach [m] and ``sigma`` the largest singular value of the ray
       tube's transverse Jacobian [m/rad] (``sigma = L`` in free space and between
       planes; larger behind convex walls, so the sphere grows where rays spread).
       Every ray segment that passes within it gives a candidate reflection
       sequence; candidates are reduced to one per receiver, sequence and launch
       direction bin.
    3. Refinement: Levenberg-Marquardt on the launch direction (steps in polar
       angle and azimuth about the tunnel axis at the transmitter, so that the ring
       of near-solutions next to a line caustic is a coordinate line), tracing the
       fixed sequence of analytic surfaces with ray differentials, until the miss
       distance at the receiver is below ``tolerance * L``; candidates that do not
       converge in ``max_iterations`` are discarded, and those that stopped within
       ``1e-6 L`` of their receiver are counted (``stats["not_converged_close"]``)
       and reported in ``stats["warnings"]``. Each converged path is traced
       again freely (no forced sequence); it is kept only if that trace meets the
       same walls in the same order and reaches the receiver before its next
       reflection (so a path that leaves its surfaces, crosses a wall or exits the
       tunnel is rejected). Duplicates (same receiver and sequence, lengths
       within ``merge_tolerance_m`` and launch directions within the converged
       band) are merged; paths are sorted by length.

Physical stage (:meth:`TunnelPaths.coefficients`)
    ``a = lambda / (4 pi) * (e_rx . M e_tx) * j^n_c / sqrt(|det J|)`` where ``M``
    is the product of the 3x3 reflection operators
    ``r_TE s s^T + r_TM p_r p_i^T`` (Sionna RT's bases, see
    :mod:`raypath.physics.multilayer`), ``J`` the 2x2 transverse Jacobian of the
    receiver position with respect to the launch direction [m^2/sr] (``L^2`` in
    free space, so the line of sight gives ``lambda / (4 pi L)``), and ``n_c``
    the number of caustics crossed (zeros of ``det J`` along the path; each adds
    +pi/2 of phase for the exp(+j 2 pi f t) convention). At a receiver on a
    caustic, ``det J -> 0``; the engine then uses ``max(|det J|, lambda L)``,
    a diffraction-limited tube cross-section of one wavelength times the length
    (a deliberate regularisation, not a uniform caustic asymptotic: it caps the
    focusing gain at ``L / lambda`` in power and leaves every path whose tube is
    wider than that exact), and flags such paths ``caustic``.

Limits (measured in validation/README.md, "Tunnels"): between planar walls the ray
sum is exact (straight rectangular tunnels agree with the image method to 0.1 dB and
with Emslie's EH11 rates within 10 %). On curved walls every path is exact geometrical
optics, but GO itself fails where the receiver lies inside the transverse caustic
zone of the ray families: the far zone of a circular tunnel (transverse wavenumber
``k_t a`` of 0.4-2.7 at 400-1000 m for a 2 m radius at 900 MHz: the sum is ~10 dB too
strong and its slope 2.1 instead of the 2.65 dB/100 m of EH11) and the gallery rays of
bends (V in a 200 m bend: 0.5 instead of 2.7 dB/100 m). In the circular tunnel the
uniform field of the axial caustic (the ring integral of :mod:`raypath.simulator.tunnel.ring`)
removes the ripple and most of the excess but not the slope: each ray of a near-axis
ring stays TE or TM over all its bounces, so the ray sum decays at the TE and TM rates
(each checked against the scalar mode sum), never at EH11's mean of the two, a
vector-wave effect outside ray optics (validation/tunnel_caustics.py); the ring is
therefore not part of the physical stage.

Walls are half-spaces of their material (Fresnel coefficients of
:func:`raypath.physics.multilayer.fresnel_coefficients`), as in the modal theory of
tunnels [1]_ [2]_; a layer-stack material is applied as an exact multilayer
with vacuum behind (:func:`raypath.physics.multilayer.stack_coefficients`).

Antennas are isotropic; ``"V"`` radiates along theta-hat of the departure
direction and receives along theta-hat of the arrival direction (the
propagation direction at the receiver), ``"H"`` along phi-hat, so that the line
of sight gives ``a = +lambda / (4 pi d)`` for both.

References
----------
.. [1] A. G. Emslie, R. L. Lagace, P. F. Strong, "Theory of the propagation of
   UHF radio waves in coal mine tunnels", IEEE Trans. Antennas Propag. 23(2),
   192-205, 1975.
.. [2] E. A. J. Marcatili, R. A. Schmeltzer, "Hollow metallic and dielectric
   waveguides for long distance optical transmission and lasers", Bell Syst.
   Tech. J. 43, 1783-1809, 1964.
.. [3] H. Igehy, "Tracing ray differentials", SIGGRAPH 1999 (transfer of ray
   differentials through reflections).
.. [4] S. Y. Seidel, T. S. Rappaport, "Site-specific propagation prediction for
   wireless in-building personal communication system design", IEEE Trans.
   Veh. Technol. 43(4), 1994 (reception spheres).
.. [5] R. G. Kouyoumjian, P. H. Pathak, Proc. IEEE 62(11), 1974 (caustic phase
   jumps of geometrical optics).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import numpy.typing as npt

from raypath.physics.materials import LayerStack
from raypath.physics.multilayer import fresnel_coefficients, stack_coefficients
from raypath.simulator import budget
from raypath.simulator.tunnel.rays import (TunnelInputError, check_max_reflections,
                                           transverse_basis, Segments, sigma_max,
                                           trace_free, trace_sequence, hammersley_directions)
from raypath.simulator.tunnel.results import Polarization, TunnelPaths, readonly
from raypath.visibility.tunnel_geometry import Tunnel

__all__ = ["TunnelSolver", "TunnelPaths", "TunnelInputError", "hammersley_directions",
           "Polarization"]

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[str, float], None]


# -- the solver -------------------------------------------------------------------------

@dataclass(frozen=True)
class TunnelSolver:
    """Configured tunnel path solver; call it on a tunnel, a transmitter and receivers.

    Parameters
    ----------
    max_reflections : int
        Maximum number of reflections per path (default 30).
    rays : int
        Number of launched directions (Hammersley set).
    cone_half_angle_deg : float or None
        Launch cone half-angle about the tunnel axis at the transmitter [deg], in
        both directions along the axis (None or 180: the whole sphere).
    min_power_db : float or None
        Stop a launched ray when the product of its reflection powers
        ``(|r_TE|^2 + |r_TM|^2)/2`` falls below this [dB] (needs
        ``frequency_hz`` in the call); None: no threshold.
    sphere_factor : float
        Reception sphere radius in units of ``alpha * max(L, sigma)`` (default 2.0).
        Since every candidate is refined, a large sphere only costs refinements; it
        makes any ray that lands in the right image cell count (the covering radius
        of the Hammersley set is about 0.8 alpha). Completeness is set by the ray
        density: a path of length L is found when some ray follows its reflection
        sequence, which needs about one ray per wall-cell cross-section at distance
        L, i.e. ``rays >~ Omega L^2 / (w h)`` (see validation/README.md).
    tolerance : float
        Convergence: miss distance below ``tolerance * L`` (default 1e-9).
    max_iterations : int
        Levenberg-Marquardt iterations per candidate (default 100; a receiver 1 um to
        1 mm from a line caustic converges in about 15).
    merge_tolerance_m : float
        Paths of one receiver with the same sequence and lengths closer than this
        [m] are one path (default 1e-6).
    direction_bin : float
        Candidates are kept one per receiver, reflection sequence and launch-direction
        bin of ``direction_bin * alpha`` (default 30): several exact paths with one
        sequence (possible on curved walls) are kept when their launch directions
        are that far apart.
    continuation : float
        Each segment is tested against the reception spheres over its length plus
        ``continuation`` times its length of straight continuation (default 1; 0
        tests the segment only, the classical reception-sphere test).
    budget_s : float, optional
        Refuse a launch estimated to take longer [s] (:mod:`raypath.simulator.budget`;
        default ``RAYPATH_BUDGET_S`` or one hour).
    completeness_threshold : float
        Warn (``stats["warnings"]``) when a receiver's estimated completeness
        (:func:`launch_completeness`) is below this (default 0.99).

    Notes
    -----
    The launch is made of two independent halves of ``rays`` (the second a shifted
    Hammersley set), whose paths are merged; the run's ``stats`` carry
    ``completeness_per_receiver``, ``completeness`` (its minimum), ``rays_rule`` (the ``Omega L^2 / A`` estimate of the rays that the
    farthest receiver needs, :func:`rays_needed`) and a warning when either falls short.
    """

    max_reflections: int = 30
    rays: int = 20000
    cone_half_angle_deg: float | None = None
    min_power_db: float | None = None
    sphere_factor: float = 2.0
    tolerance: float = 1e-9
    max_iterations: int = 100
    merge_tolerance_m: float = 1e-6
    continuation: float = 1.0
    direction_bin: float = 30.0
    budget_s: float | None = None
    completeness_threshold: float = 0.99

    def __post_init__(self) -> None:
        check_max_reflections(self.max_reflections, 200)
        if not (isinstance(self.rays, (int, np.integer)) and 1 <= self.rays <= 50_000_000):
            raise TunnelInputError(f"rays must be an integer in [1, 5e7], got {self.rays!r}")
        if not (self.sphere_factor > 0 and np.isfinite(self.sphere_factor)):
            raise TunnelInputError("sphere_factor must be positive")

    def __call__(self, tunnel: Tunnel, transmitters: npt.ArrayLike, receivers: npt.ArrayLike,
                 frequency_hz: float | None = None, *,
                 progress: Progress | None = None) -> TunnelPaths:
        """Every exact path from the transmitter to each receiver.

        Parameters
        ----------
        tunnel : Tunnel
            The tunnel (:func:`raypath.simulator.io.tunnel_file.load_tunnel`).
        transmitters : (3,) or (1, 3) float
            Transmitter position [m] (one per call).
        receivers : (M, 3) float
            Receiver positions [m].
        frequency_hz : float, optional
            Frequency [Hz] at which ``min_power_db`` is evaluated (needed only then).
            The result is frequency-free: evaluate it at any frequency with
            :meth:`TunnelPaths.coefficients` or :meth:`TunnelPaths.to_pathset`.
        progress : callable, optional
            ``progress(stage, fraction)``.
        """
        t_start = time.perf_counter()
        tx, rxs = check_devices(tunnel, transmitters, receivers)
        budget.check(budget.tunnel_segments(int(self.rays), int(self.max_reflections)),
                     self.budget_s)
        report = progress or (lambda stage, frac: None)
        stats: dict = {"rays": int(self.rays), "max_reflections": int(self.max_reflections)}

        # 1. launch: two independent halves (the second a shifted Hammersley set) whose
        # common paths give the completeness estimate (:func:`launch_completeness`)
        loc = tunnel.locate(tx[None, :])
        _, tangent = tunnel.axis_point(loc["s"])
        half = np.pi if self.cone_half_angle_deg is None else np.radians(self.cone_half_angle_deg)
        n_rays = int(self.rays)
        split = [n_rays] if n_rays < 4 else [(n_rays + 1) // 2, n_rays // 2]
        report("launching", 0.0)
        parts = []
        for tag, (n_part, shift) in enumerate(zip(split, [(0.0, 0.0), HALF_SHIFT])):
            dirs, omega = launch_directions(n_part, tangent[0], half, shift)
            alpha = np.sqrt(omega / dirs.shape[0])
            c = self._launch(tunnel, tx, rxs, dirs, alpha, frequency_hz, stats,
                             bin_alpha=np.sqrt(omega / n_rays))
            c["tag"] = np.full(c["rx"].size, 1 << tag, dtype=np.int64)
            parts.append(c)
            stats[f"candidates_launch{tag}"] = int(c["rx"].size)
        cands = {k: np.concatenate([c[k] for c in parts]) for k in parts[0]}
        stats["alpha_rad"] = float(np.sqrt(omega / n_rays))
        stats["t_launch_s"] = time.perf_counter() - t_start
        report("refining", 0.4)

        # 2. refine
        t1 = time.perf_counter()
        paths, found_by = self._refine(tunnel, tx, rxs, cands, stats, tangent[0])
        stats["t_refine_s"] = time.perf_counter() - t1
        stats["completeness_per_receiver"] = launch_completeness(
            rxs.shape[0], paths["rx"], found_by) if len(split) == 2 else \
            np.full(rxs.shape[0], np.nan)
        _completeness_report(tunnel, tx, rxs, omega, n_rays, self.completeness_threshold,
                             stats)
        stats["t_total_s"] = time.perf_counter() - t_start
        report("done", 1.0)
        return TunnelPaths(tunnel=tunnel, transmitters=readonly(tx[None, :]),
                           receivers=readonly(rxs), stats=stats, **{k: readonly(v) for k, v in paths.items()})

    # -- stage 1 --------------------------------------------------------------------
    def _launch(self, tunnel, tx, rxs, dirs, alpha, f_thr, stats, bin_alpha=None) -> dict:
        """Trace the launched rays freely and collect every (ray, receiver) whose
        reception sphere a segment (or its continuation) passes; one candidate per
        receiver, reflection sequence and direction bin, the nearest miss first."""
        n = dirs.shape[0]
        kmax = int(self.max_reflections)
        history = np.full((n, max(kmax, 1)), -1, dtype=np.int32)
        spheres = _ReceptionSpheres(rxs, self.sphere_factor * alpha, self.continuation)
        floor, power_fn = _power_threshold(tunnel, self.min_power_db, f_thr)
        width = self.direction_bin * (bin_alpha or alpha)
        raw = [0]
        # rays past the receivers' span along the axis (moving away) can reach none
        s_rx = tunnel.locate(rxs)["s"]
        margin = 2.0 * (tunnel.profile.half_width + tunnel.profile.axis_height) + \
            0.02 * float(np.ptp(s_rx))
        s_lo, s_hi = float(s_rx.min()) - margin, float(s_rx.max()) + margin
        finished = np.zeros(n, dtype=bool)

        def collect(sg: Segments) -> None:
            # keep the candidate list small: one per receiver, sequence and direction bin
            # (many receivers in each sphere, a cross-section grid, would fill memory)
            before = len(spheres.found)
            spheres.collect(sg)
            if len(spheres.found) > before:
                raw[0] += spheres.found[-1][0].size
            if sum(f[0].size for f in spheres.found) > COMPACT_CANDIDATES:
                spheres.found = [_best_candidates(spheres.found, dirs, width)]
            s_now = tunnel.locate(sg.o)["s"]
            ahead = np.einsum("ij,ij->i", sg.d, tunnel.axis_point(s_now)[1]) > 0
            finished[sg.ray[(ahead & (s_now > s_hi)) | (~ahead & (s_now < s_lo))]] = True

        tr = trace_free(tunnel, tx, dirs, np.full(n, kmax), collect, power_floor=floor,
                        power_fn=power_fn, history=history, finished=finished)
        stats["launch_past_receivers"] = stats.get("launch_past_receivers", 0) + \
            int(finished.sum())
        for k, v in tr.items():
            stats[f"launch_{k}"] = stats.get(f"launch_{k}", 0) + v
        stats["candidates_raw"] = stats.get("candidates_raw", 0) + raw[0]
        if not spheres.found:
            return {"ray": np.zeros(0, int), "rx": np.zeros(0, int), "order": np.zeros(0, int),
                    "seq": np.zeros((0, max(kmax, 1)), int), "dir": np.zeros((0, 3)),
                    "h1": np.zeros(0, np.uint64), "h2": np.zeros(0, np.uint64)}
        ray, rx_i, order, h1, h2, _ = _best_candidates(spheres.found, dirs, width)
        stats["candidates"] = stats.get("candidates", 0) + int(ray.size)
        return {"ray": ray, "rx": rx_i, "order": order, "seq": history[ray], "dir": dirs[ray],
                "h1": h1, "h2": h2}

    # -- stage 2 --------------------------------------------------------------------
    def _refine(self, tunnel, tx, rxs, c, stats, axis) -> dict:
        """Candidates ``c`` refined to exact paths: Levenberg-Marquardt on the launch
        direction, one candidate per converged direction, validation by free tracing,
        duplicates merged; the arrays of :class:`TunnelPaths`."""
        m = c["rx"].size
        kmax = max(int(self.max_reflections), 1)
        rx = rxs[c["rx"]]
        order = c["order"]
        d, err, J, L, conv = self._levenberg_marquardt(tunnel, tx, rx, c, axis, stats)
        self._report_unconverged(c, conv, err, L, stats)
        idx = np.flatnonzero(conv)
        # candidates that converged onto the same launch direction are one ray, hence
        # one path: keep one before the (costlier) validation
        qd = np.round(d[idx] / (1e-7 + 1e3 * self.tolerance)).astype(np.int64)
        key = np.stack([c["rx"][idx], order[idx], qd[:, 0], qd[:, 1], qd[:, 2]], axis=1)
        _, first, group = np.unique(key, axis=0, return_index=True, return_inverse=True)
        tags = np.zeros(first.size, dtype=np.int64)
        np.bitwise_or.at(tags, group.ravel(), c["tag"][idx])
        stats["same_direction"] = int(idx.size - first.size)
        srt_first = np.argsort(first)
        idx = idx[first[srt_first]]
        tags = tags[srt_first]
        # 3. validate by free tracing of the converged directions
        valid, hist, vh1, vh2 = self._validate(tunnel, tx, rx[idx], d[idx], order[idx], L[idx])
        stats["rejected_invalid"] = int((~valid).sum())
        stats["reordered"] = int(np.sum(valid & ((vh1 != c["h1"][idx]) | (vh2 != c["h2"][idx]))))
        seq = np.full((m, max(kmax, hist.shape[1])), -1, dtype=np.int64)
        seq[idx, :hist.shape[1]] = hist
        h1_all = np.zeros(m, dtype=np.uint64)
        h2_all = np.zeros(m, dtype=np.uint64)
        h1_all[idx], h2_all[idx] = vh1, vh2
        idx = idx[valid]
        tags = tags[valid]
        fin = trace_sequence(tunnel, tx, d[idx], seq[idx], order[idx], rx[idx], details=True)
        rx_i = c["rx"][idx]
        length = fin["length"]
        # 4. merge duplicates
        sel, grp = self._merge_duplicates(rx_i, h1_all[idx].view(np.int64),
                                          h2_all[idx].view(np.int64), order[idx], length,
                                          d[idx], L[idx], J[idx], stats)
        found_by = np.zeros(sel.size, dtype=np.int64)
        np.bitwise_or.at(found_by, grp, tags)
        stats["paths"] = int(sel.size)
        k = max(int(order[idx].max(initial=0)), 1) if idx.size else 1
        return {"rx": rx_i[sel], "num_interactions": order[idx][sel],
                "primitives": seq[idx][sel][:, :k], "vertices": fin["points"][sel][:, :k],
                "k_in": fin["k_in"][sel][:, :k],
                "normals": fin["normals"][sel][:, :k], "cos_inc": fin["cos_inc"][sel][:, :k],
                "d_launch": d[idx][sel], "d_arrival": fin["d_last"][sel],
                "length_m": length[sel], "tube_det": fin["det"][sel],
                "caustics": fin["caustics"][sel]}, found_by

    def _levenberg_marquardt(self, tunnel, tx, rx, c, axis, stats):
        """Launch directions ``d`` (m, 3) that send each candidate's reflection sequence
        through its receiver: damped Gauss-Newton steps (:func:`_lm_step`), accepted when
        the miss shrinks. Returns ``d``, the miss ``err`` [m], its Jacobian ``J``, the
        path lengths ``L`` [m] and the converged mask."""
        m = c["rx"].size
        d = c["dir"].copy()
        seq, order = c["seq"], c["order"]
        lam = np.full(m, 1e-3)
        tr = trace_sequence(tunnel, tx, d, seq, order, rx)
        err = np.where(tr["ok"], np.linalg.norm(tr["err"], axis=1), np.inf)
        L = np.where(tr["ok"], tr["length"], 1.0)
        conv = err <= self.tolerance * np.maximum(L, 1.0)
        active = np.flatnonzero(~conv & np.isfinite(err))
        J, e = tr["J"], tr["err"]
        b1, b2 = transverse_basis(axis[None, :])
        b1, b2 = b1[0], b2[0]
        it = 0
        while active.size and it < self.max_iterations:
            it += 1
            trial, good_step = _lm_step(J[active], e[active], d[active], lam[active], axis,
                                        b1, b2)
            tt = trace_sequence(tunnel, tx, trial, seq[active], order[active], rx[active])
            et = np.where(tt["ok"], np.linalg.norm(tt["err"], axis=1), np.inf)
            better = (et < err[active]) & good_step
            acc = active[better]
            d[acc] = trial[better]
            err[acc] = et[better]
            J[acc], e[acc] = tt["J"][better], tt["err"][better]
            L[acc] = tt["length"][better]
            lam[acc] *= 0.3
            lam[active[~better]] *= 10.0
            conv[acc] = err[acc] <= self.tolerance * np.maximum(L[acc], 1.0)
            active = active[~conv[active] & (lam[active] < 1e12)]
        stats["lm_iterations"] = it
        stats["converged"] = int(conv.sum())
        stats["not_converged"] = int(m - conv.sum())
        return d, err, J, L, conv

    def _report_unconverged(self, c, conv, err, L, stats) -> None:
        """Unconverged candidates are dropped. Most stalled far from any path (a ray that
        passed the sphere on the wrong side of a caustic, at a saddle of the miss); those
        that stopped within 1e-6 L of their receiver may be real paths that the iteration
        bound cut off: count them and say so."""
        close = ~conv & (err <= 1e-6 * np.maximum(L, 1.0))
        stats["not_converged_close"] = int(close.sum())
        if close.any():
            stats.setdefault("warnings", []).append(
                f"{int(close.sum())} candidates stopped within 1e-6 of their length from "
                f"receivers {sorted(set(int(i) for i in c['rx'][close]))[:10]} without "
                f"converging in {self.max_iterations} iterations; paths may be missing "
                f"there (raise max_iterations)")

    def _merge_duplicates(self, rx_i, h1, h2, order, length, d, L, J, stats
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the distinct paths, sorted by receiver then length, and for every
        input the position of its path in that list: paths of one receiver with the
        same sequence (hashes ``h1``, ``h2``), lengths within ``merge_tolerance_m`` and
        launch directions within the converged band are one."""
        srt = np.lexsort((length, h2, h1, order, rx_i))
        keep = np.ones(srt.size, dtype=bool)
        same = (rx_i[srt][1:] == rx_i[srt][:-1]) & (h1[srt][1:] == h1[srt][:-1]) & \
            (h2[srt][1:] == h2[srt][:-1]) & (order[srt][1:] == order[srt][:-1])
        close = np.diff(length[srt]) <= self.merge_tolerance_m
        # ... and leave in nearly the same direction: within a few micrometres of a line
        # caustic two distinct rays (on either side of the axis) have equal lengths to
        # well below the merge tolerance
        # (the converged band of directions is tolerance * L / sigma_min wide, sigma_min
        # the smallest singular value of the miss Jacobian: wide right at a caustic)
        dl = d[srt]
        band = self.tolerance * np.maximum(L[srt], 1.0) / np.maximum(_sigma_min(J[srt]),
                                                                     1e-300)
        band = np.maximum(1e-5, 3.0 * np.maximum(band[1:], band[:-1]))
        close &= np.linalg.norm(dl[1:] - dl[:-1], axis=1) <= band
        # a run of near-equal lengths collapses onto its first member
        keep[1:] = ~(same & close)
        stats["merged_duplicates"] = int((~keep).sum())
        sel = srt[keep]
        final = np.lexsort((length[sel], rx_i[sel]))
        position = np.empty(final.size, dtype=np.int64)
        position[final] = np.arange(final.size)
        group = np.empty(srt.size, dtype=np.int64)
        group[srt] = position[np.cumsum(keep) - 1]
        return sel[final], group

    def _validate(self, tunnel, tx, rx, d, order, L) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray, np.ndarray]:
        """Free-trace converged directions; a path is valid when its segment of the target
        order passes through the receiver (within 1e3 x the convergence tolerance).

        Returns ``valid`` (n,) and the actual reflection sequence of each path (its
        history and hashes). Near a tunnel edge two interleavings of the same reflections
        refine to the same exact path on planar walls; the free trace tells which order
        the real ray takes, and that order is the path's sequence.
        """
        n = d.shape[0]
        ok = np.zeros(n, dtype=bool)
        h1 = np.zeros(n, dtype=np.uint64)
        h2 = np.zeros(n, dtype=np.uint64)
        kmax = max(int(order.max(initial=0)), 1)
        history = np.full((n, kmax), -1, dtype=np.int64)
        tol = 1e3 * self.tolerance * np.maximum(L, 1.0) + 1e-9 * tunnel.size

        def on_segment(sg: Segments) -> None:
            m = sg.order == order[sg.ray]
            if not np.any(m):
                return
            r = sg.ray[m]
            rel = rx[r] - sg.o[m]
            s = np.einsum("ij,ij->i", rel, sg.d[m])
            dist = np.linalg.norm(rel - s[:, None] * sg.d[m], axis=1)
            inside = (s >= -tol[r]) & (s <= sg.length[m] + tol[r]) & (dist <= tol[r])
            ri = r[inside]
            ok[ri] = True
            h1[ri], h2[ri] = sg.h1[m][inside], sg.h2[m][inside]

        if n:
            trace_free(tunnel, tx, d, order.astype(np.int64), on_segment, history=history)
        return ok, history, h1, h2



class _ReceptionSpheres:
    """Reception spheres of the receivers, tested against every traced segment.

    Receivers are sorted along their principal direction for an interval search. A
    segment is tested with its straight continuation by ``continuation`` times its
    length: a ray near an exact path may be cut by another wall before it reaches the
    receiver; its continuation in the space unfolded by its reflections so far still
    passes near the receiver, and refinement then finds that path. The sphere radius is
    ``factor * max(L, sigma)`` (``factor`` = sphere factor times the launch spacing).
    """

    def __init__(self, rxs: FloatArray, factor: float, continuation: float) -> None:
        self.rxs, self.factor, self.continuation = rxs, factor, continuation
        self.centre = rxs.mean(axis=0)
        if rxs.shape[0] > 1:
            _, _, vt = np.linalg.svd(rxs - self.centre, full_matrices=False)
            self.axis = vt[0]
        else:
            self.axis = np.array([1.0, 0.0, 0.0])
        u = (rxs - self.centre) @ self.axis
        self.order = np.argsort(u)
        self.u_sorted = u[self.order]
        self.found: list[tuple[np.ndarray, ...]] = []

    def collect(self, sg: Segments) -> None:
        """Record (ray, receiver, order, hashes, relative miss) of the hits of ``sg``."""
        if sg.ray.size == 0:
            return
        factor, centre, axis = self.factor, self.centre, self.axis
        reach = (1.0 + self.continuation) * sg.length
        end_dx = sg.dX + reach[:, None, None] * sg.dD
        sig = np.maximum(sigma_max(sg.dX, sg.d), sigma_max(end_dx, sg.d))
        r_seg = factor * np.maximum(sg.l0 + reach, sig)
        uo = (sg.o - centre) @ axis
        u1 = uo + reach * (sg.d @ axis)
        lo = np.searchsorted(self.u_sorted, np.minimum(uo, u1) - r_seg, side="left")
        hi = np.searchsorted(self.u_sorted, np.maximum(uo, u1) + r_seg, side="right")
        cnt = hi - lo
        total = int(cnt.sum())
        if total == 0:
            return
        seg = np.repeat(np.arange(sg.ray.size), cnt)
        offs = np.cumsum(cnt) - cnt
        k = lo[seg] + (np.arange(total) - offs[seg])
        rx_i = self.order[k]
        rel = self.rxs[rx_i] - sg.o[seg]
        s = np.clip(np.einsum("ij,ij->i", rel, sg.d[seg]), 0.0, reach[seg])
        dist = np.linalg.norm(rel - s[:, None] * sg.d[seg], axis=1)
        r_pair = factor * np.maximum(sg.l0[seg] + s, sig[seg])
        hit = dist <= r_pair
        if not np.any(hit):
            return
        seg, rx_i, miss = seg[hit], rx_i[hit], dist[hit] / r_pair[hit]
        self.found.append((sg.ray[seg], rx_i, sg.order[seg], sg.h1[seg], sg.h2[seg], miss))


COMPACT_CANDIDATES = 2_000_000
"""Raw sphere hits held before they are reduced to the best per key (memory bound)."""


def _best_candidates(found: list, dirs: FloatArray, width: float) -> tuple[np.ndarray, ...]:
    """The hits ``found`` (lists of ray, receiver, order, hashes, relative miss) reduced to
    the nearest miss per receiver, reflection sequence and launch-direction bin of
    ``width`` [rad]."""
    ray, rx_i, order, h1, h2, miss = (np.concatenate(x) for x in zip(*found))
    dbin = np.floor(dirs[ray] / width).astype(np.int64)
    keys = np.stack([rx_i, order, h1.view(np.int64), h2.view(np.int64),
                     dbin[:, 0], dbin[:, 1], dbin[:, 2]], axis=1)
    srt = np.lexsort((miss,) + tuple(keys[:, c] for c in range(keys.shape[1] - 1, -1, -1)))
    ks = keys[srt]
    first = np.ones(srt.size, dtype=bool)
    first[1:] = np.any(ks[1:] != ks[:-1], axis=1)
    pick = srt[first]
    return ray[pick], rx_i[pick], order[pick], h1[pick], h2[pick], miss[pick]


RAYS_RULE_FACTOR = 4.0
"""Safety factor of :func:`rays_needed` over one ray per image cell."""

MAX_AUTO_RAYS = 4_000_000
"""Most rays that :func:`rays_needed` proposes as a default launch."""


def rays_needed(tunnel: Tunnel, tx: npt.ArrayLike, receivers: npt.ArrayLike,
                omega_sr: float) -> int:
    """Rays to launch into ``omega_sr`` [sr] so that the farthest receiver's paths are
    found: ``RAYS_RULE_FACTOR * Omega L^2 / A`` with ``L`` the largest transmitter-receiver
    distance [m] and ``A`` the profile's cross-section area [m^2] (one ray per image cell
    of the walls at distance L, times a safety factor)."""
    from raypath.simulator.tunnel.modes import cross_section_mesh

    rx = np.atleast_2d(np.asarray(receivers, dtype=np.float64))
    length = float(np.max(np.linalg.norm(rx - np.asarray(tx, float).reshape(1, 3), axis=1)))
    prof = tunnel.profile
    if hasattr(prof, "width"):
        area = prof.width * prof.height
    else:
        area = cross_section_mesh(prof, prof.radius / 10.0).area
    return int(np.ceil(RAYS_RULE_FACTOR * omega_sr * max(length, 1.0) ** 2 / area))


HALF_SHIFT = (0.5, 0.6180339887498949)
"""Cranley-Patterson shift of the second half of every launch (golden-ratio offset)."""


def launch_directions(n: int, axis: FloatArray, half: float, shift) -> tuple[FloatArray, float]:
    """``n`` launch directions over the sphere, or half each way in the two cones of
    half-angle ``half`` [rad] about ``axis``, and their total solid angle [sr]."""
    if half >= np.pi - 1e-12:
        return hammersley_directions(n, axis, np.pi, shift)
    n_fw = (n + 1) // 2
    d1, om = hammersley_directions(n_fw, axis, half, shift)
    if n == n_fw:
        return d1, om
    d2, _ = hammersley_directions(n - n_fw, -axis, half, shift)
    return np.concatenate([d1, d2]), 2.0 * om


def launch_completeness(n_rx: int, rx: np.ndarray, found_by: np.ndarray) -> FloatArray:
    """Estimated share of each receiver's exact paths that the launch found (M,) [0, 1].

    The launch is two independent halves (the second a shifted Hammersley set);
    ``found_by`` (P,) has bit 0 set for the paths the first half found and bit 1 for
    the second's. With ``n1``, ``n2`` and ``n12`` paths found by the first, the second
    and both, the capture-recapture (Lincoln-Petersen, Chapman's unbiased form)
    estimate of the number of paths is ``N = (n1 + 1)(n2 + 1) / (n12 + 1) - 1``, and
    the union's completeness is ``n_union / N`` (capped at 1). Paths that both halves
    find easily count once each; paths that only a denser launch would find show up as
    paths found by one half only. Paths that neither half could find at all (a
    sequence below the density of both) bias the estimate upwards, which is why the
    rule :func:`rays_needed` is checked as well.
    """
    n1 = np.bincount(rx, weights=(found_by & 1) > 0, minlength=n_rx)
    n2 = np.bincount(rx, weights=(found_by & 2) > 0, minlength=n_rx)
    n12 = np.bincount(rx, weights=found_by == 3, minlength=n_rx)
    union = np.bincount(rx, minlength=n_rx).astype(float)
    est = (n1 + 1.0) * (n2 + 1.0) / (n12 + 1.0) - 1.0
    out = np.where(est > 0, np.minimum(union / np.maximum(est, 1e-300), 1.0), 0.0)
    return np.where(union > 0, out, 0.0)


def _completeness_report(tunnel, tx, rxs, omega, rays, threshold, stats) -> None:
    """Completeness fields and warnings of a launch (see :class:`TunnelSolver`)."""
    cov = np.asarray(stats["completeness_per_receiver"])
    stats["completeness"] = float(np.nanmin(cov)) if np.any(np.isfinite(cov)) else None
    need = rays_needed(tunnel, tx, rxs, omega)
    stats["rays_rule"] = need
    low = np.flatnonzero(cov < threshold)
    if low.size:
        stats.setdefault("warnings", []).append(
            f"launch incomplete: estimated completeness below {threshold:g} at {low.size} of "
            f"{cov.size} receivers (lowest {cov.min():.3f} at receiver {int(np.argmin(cov))}); "
            f"paths are missing: the rule Omega L^2 / A asks for about {need:.3g} rays, "
            f"{rays:.3g} were launched")
    elif rays < need / RAYS_RULE_FACTOR:
        stats.setdefault("warnings", []).append(
            f"{rays:.3g} rays is below one per image cell at the farthest receiver "
            f"({need / RAYS_RULE_FACTOR:.3g}); the coverage estimate may be optimistic")


def _power_threshold(tunnel: Tunnel, min_power_db: float | None, frequency_hz: float | None):
    """``(floor, power_fn)`` for :func:`trace_free`: rays stop when the product of their
    reflection powers ``(|r_TE|^2 + |r_TM|^2) / 2`` at ``frequency_hz`` falls below
    ``min_power_db``; ``(None, None)`` without a threshold."""
    if min_power_db is None:
        return None, None
    if frequency_hz is None:
        raise TunnelInputError("min_power_db needs frequency_hz in the call")

    def power_fn(surf, cosi):
        mat = tunnel.materials[surf.role]
        th = np.arccos(np.clip(cosi, 0.0, 1.0))
        c = (stack_coefficients(mat, frequency_hz, th) if isinstance(mat, LayerStack)
             else fresnel_coefficients(mat.eta(frequency_hz), th))
        return 0.5 * (np.abs(c.r_te) ** 2 + np.abs(c.r_tm) ** 2)

    return 10.0 ** (min_power_db / 10.0), power_fn


def _lm_step(Ja, ea, da, lam, axis, b1, b2):
    """One damped Gauss-Newton step of the launch directions ``da`` (n, 3) from the miss
    ``ea`` (n, 2) and its Jacobian ``Ja`` (n, 2, 2) on the (e1, e2) basis of each
    direction, with damping ``lam`` (n,). Returns the trial directions and whether the
    step was finite.

    Steps are taken in (polar angle, azimuth) about the tunnel axis at the transmitter,
    not in the tangent plane of the launch direction: near a line caustic of a cylinder
    or torus (a receiver close to the image of the source on the axis) the
    near-solutions form a ring of launch directions at one polar angle, a curved valley
    in tangent-plane coordinates where LM crawls (over 100 iterations within 1 mm of
    the caustic), and a straight one in these coordinates.
    """
    e1, e2 = transverse_basis(da)
    ct = np.clip(da @ axis, -1.0, 1.0)
    st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
    phi = np.arctan2(da @ b2, da @ b1)
    radial = np.cos(phi)[:, None] * b1 + np.sin(phi)[:, None] * b2
    d_theta = ct[:, None] * radial - st[:, None] * axis
    d_phi = st[:, None] * (-np.sin(phi)[:, None] * b1 + np.cos(phi)[:, None] * b2)
    polar = st > 1e-6                      # near the axis: tangent-plane steps
    t1 = np.where(polar[:, None], d_theta, e1)
    t2 = np.where(polar[:, None], d_phi, e2)
    # Jacobian with respect to the step coordinates: J (e-basis) times the
    # components of the coordinate tangents on (e1, e2)
    c10 = np.einsum("ij,ij->i", e1, t1)
    c20 = np.einsum("ij,ij->i", e2, t1)
    c11 = np.einsum("ij,ij->i", e1, t2)
    c21 = np.einsum("ij,ij->i", e2, t2)
    g_a = Ja[:, :, 0] * c10[:, None] + Ja[:, :, 1] * c20[:, None]
    g_b = Ja[:, :, 0] * c11[:, None] + Ja[:, :, 1] * c21[:, None]
    n00 = np.einsum("ij,ij->i", g_a, g_a)
    n11 = np.einsum("ij,ij->i", g_b, g_b)
    n01 = np.einsum("ij,ij->i", g_a, g_b)
    g0 = np.einsum("ij,ij->i", g_a, ea)
    g1 = np.einsum("ij,ij->i", g_b, ea)
    a00 = n00 * (1.0 + lam)
    a11 = n11 * (1.0 + lam)
    det = a00 * a11 - n01 * n01
    with np.errstate(divide="ignore", invalid="ignore"):
        du0 = -(a11 * g0 - n01 * g1) / det
        du1 = -(a00 * g1 - n01 * g0) / det
    good_step = np.isfinite(du0) & np.isfinite(du1)
    du0 = np.where(good_step, du0, 0.0)
    du1 = np.where(good_step, du1, 0.0)
    th_new = np.arccos(ct) + du0
    ph_new = phi + du1
    on_sphere = (np.sin(th_new)[:, None] * (np.cos(ph_new)[:, None] * b1
                                             + np.sin(ph_new)[:, None] * b2)
                 + np.cos(th_new)[:, None] * axis)
    flat = da + du0[:, None] * e1 + du1[:, None] * e2
    trial = np.where(polar[:, None], on_sphere, flat)
    trial[~good_step] = da[~good_step]
    trial /= np.linalg.norm(trial, axis=1, keepdims=True)
    return trial, good_step

def _sigma_min(j: FloatArray) -> FloatArray:
    """Smallest singular value of (n, 3, 2) Jacobians [m/rad]."""
    g00 = np.einsum("ij,ij->i", j[:, :, 0], j[:, :, 0])
    g11 = np.einsum("ij,ij->i", j[:, :, 1], j[:, :, 1])
    g01 = np.einsum("ij,ij->i", j[:, :, 0], j[:, :, 1])
    disc = np.sqrt(np.maximum((g00 - g11) ** 2 + 4.0 * g01 * g01, 0.0))
    return np.sqrt(np.maximum(0.5 * (g00 + g11 - disc), 0.0))


def check_devices(tunnel: Tunnel, transmitters: npt.ArrayLike,
                  receivers: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """One transmitter (3,) and the receivers (M, 3) [m], both inside the tunnel, or a
    TunnelInputError saying what is wrong."""
    tx = np.asarray(transmitters, dtype=np.float64)
    if tx.size != 3:
        raise TunnelInputError("give one transmitter position (x, y, z) [m] per call, "
                               f"got shape {tx.shape}")
    tx = tx.reshape(3)
    rxs = np.atleast_2d(np.asarray(receivers, dtype=np.float64))
    if rxs.ndim != 2 or rxs.shape[1] != 3 or rxs.shape[0] == 0:
        raise TunnelInputError("receivers must be an (M, 3) array of positions, M >= 1")
    check_inside(tunnel, tx[None, :], "transmitter")
    check_inside(tunnel, rxs, "receiver")
    return tx, rxs


def check_inside(tunnel: Tunnel, pts: FloatArray, what: str) -> None:
    if not np.all(np.isfinite(pts)):
        raise TunnelInputError(f"{what} positions must be finite numbers")
    loc = tunnel.locate(pts)
    bad = np.flatnonzero(~loc["inside"])
    if bad.size:
        p = pts[bad[0]]
        raise TunnelInputError(
            f"{what} {int(bad[0])} at ({p[0]:g}, {p[1]:g}, {p[2]:g}) m lies outside the tunnel "
            f"({bad.size} of {pts.shape[0]} outside)")
