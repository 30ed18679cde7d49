"""Which tunnel method runs, chosen from the geometry and the receivers, and why.

- ``image``: straight sections with flat walls (rectangular profile): the exact image
  method (:mod:`.images`), complete by construction, fast to order 60 and beyond.
- ``rays``: curved walls (circular or arched profiles, bends) with every receiver
  within the transition distance ``D^2 / lambda`` of the transmitter: ray launching
  refined to exact paths (:mod:`.solver`), with its completeness estimate.
- ``hybrid``: curved walls and receivers beyond the transition: rays up to it, the
  numerical modes of the cross-section excited by the ray field beyond it
  (:mod:`.hybrid`), where geometrical optics on curved walls fails (sub-wavelength
  focusing; validation/README.md, "Tunnels").

:func:`plan_tunnel` makes the choice (``auto``) or checks a requested method, and picks
the defaults that depend on it: the order (60 for the image method, where it is cheap,
30 for launching), the launched rays (:func:`.solver.rays_needed` for the farthest
receiver that rays must reach, within :data:`.solver.MAX_AUTO_RAYS`) and the launch
cone (:data:`DEFAULT_CURVED_CONE_DEG`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from raypath.simulator.paths.accuracy import summary, truncation_ratio
from raypath.simulator.plan import Stages, plan_tunnel_run
from raypath.simulator.tunnel.hybrid import HybridTunnelSolver, default_transition_m
from raypath.simulator.tunnel.images import ImageTunnelSolver, image_method_applies
from raypath.simulator.tunnel.rays import TunnelInputError
from raypath.simulator.tunnel.solver import MAX_AUTO_RAYS, TunnelSolver, launch_directions, \
    rays_needed
from raypath.visibility.tunnel_geometry import (CurvedSection, RectangularProfile, Tunnel,
                                                build_tunnel)

METHODS = ("auto", "image", "rays", "hybrid")
DEFAULT_CURVED_CONE_DEG = 20.0
"""Launch cone about the axis (both ways) of rays and hybrid runs when none is given:
on curved walls the steep rays make most of the exact paths (skew rays; in the
arched metro tunnel 86,000 paths per receiver within 30 reflections over the whole
sphere, 12 minutes of refinement for 7 receivers) and carry little power. ``cone``
180 launches the whole sphere."""
DEFAULT_ORDER = {"image": 60, "rays": 30, "hybrid": 30}
MIN_AUTO_RAYS = 20_000


@dataclass(frozen=True)
class TunnelPlan:
    """The method of a tunnel run and the settings it implies, with the reasons."""

    method: str
    reason: str
    max_reflections: int
    rays: int | None
    rays_reason: str | None
    transition_m: float | None
    cone_half_angle_deg: float | None
    near_zone: str | None = None
    """Hybrid: what gives the field up to the transition (``rays`` or ``image``)."""
    prefix: Tunnel | None = None

    def to_dict(self) -> dict:
        out = asdict(self)
        out.pop("prefix")
        return out

    def solver(self, budget_s: float | None = None, min_power_db: float | None = None,
               n_modes: int = 60, aperture_rays: int | None = None):
        """The configured solver of this plan: call it as
        ``solver(tunnel, tx, receivers, frequency_hz=...)``."""
        if self.method == "image":
            return ImageTunnelSolver(max_reflections=self.max_reflections)
        if self.near_zone == "image":
            return HybridTunnelSolver(PrefixImageSolver(self.prefix, self.max_reflections),
                                      transition_m=self.transition_m, n_modes=n_modes,
                                      continuity=False, projection="nodes")
        rays = TunnelSolver(max_reflections=self.max_reflections, rays=int(self.rays),
                            cone_half_angle_deg=self.cone_half_angle_deg,
                            min_power_db=min_power_db, budget_s=budget_s)
        if self.method == "rays":
            return rays
        return HybridTunnelSolver(rays, transition_m=self.transition_m, n_modes=n_modes,
                                  aperture_rays=aperture_rays)

    def run(self, tunnel: Tunnel, tx: npt.ArrayLike, receivers: npt.ArrayLike,
            frequency_hz: float, *, progress=None, **solver_options):
        """Run this plan's solver (:meth:`solver`, ``solver_options`` passed on) and
        record in the result's ``stats`` the plan
        (:func:`raypath.simulator.plan.plan_tunnel_run`: ``stats["plan"]``), the stage
        times (``stats["timings_s"]``) and the error estimates (:func:`tunnel_errors`:
        ``stats["errors"]``)."""
        stages = Stages()
        with stages("plan"):
            record = plan_tunnel_run(self)
            solver = self.solver(**solver_options)
        with stages("geometric_and_physical"):
            result = solver(tunnel, tx, receivers, frequency_hz=frequency_hz, progress=progress)
        result.stats.update(plan=record.as_dict(), timings_s=stages.as_dict(),
                            errors=tunnel_errors(result, frequency_hz, self.max_reflections))
        return result


def tunnel_errors(result, frequency_hz: float, max_reflections: int) -> dict:
    """The error estimates of a tunnel result: ``truncation`` (per receiver, the power of
    the paths of the last order allowed over the total, V polarisation), ``completeness``
    of a launch (Chapman's estimate, 1 for the exact image method), and for hybrid runs
    the ``aperture_error`` of the ray-to-mode projection and the rays-modes continuity
    difference [dB]."""
    paths = getattr(result, "ray_paths", result)
    n_rx = len(paths.receivers)
    power = np.abs(paths.coefficients(frequency_hz, "V")) ** 2 if paths.num_paths else \
        np.zeros(0)
    trunc = truncation_ratio(power, np.asarray(paths.num_interactions), np.asarray(paths.rx),
                             n_rx, max_reflections)
    out = {"truncation": {"per_receiver": trunc.tolist(), **summary(trunc),
                          "last_order": int(max_reflections),
                          "meaning": "power of the last order over the total"},
           "completeness": paths.stats.get("completeness", 1.0)}
    if paths is not result:
        out["aperture_error"] = result.stats.get("aperture_error")
        out["continuity_db"] = result.continuity.get("window_difference_db_V")
    return out


@dataclass(frozen=True)
class PrefixImageSolver:
    """The image method on the straight, flat-walled stretch that precedes the first bend
    (``prefix``: that stretch as a tunnel of its own): the exact near-zone field of a
    hybrid run in a rectangular tunnel with bends."""

    prefix: Tunnel
    max_reflections: int

    def __call__(self, tunnel, tx, receivers, frequency_hz=None, *, progress=None):
        return ImageTunnelSolver(self.max_reflections)(self.prefix, tx, receivers)


def _straight_prefix(tunnel: Tunnel) -> tuple[Tunnel | None, float]:
    """The straight sections before the first bend as a tunnel, and their length [m]."""
    straight = []
    for sec in tunnel.sections:
        if isinstance(sec, CurvedSection):
            break
        straight.append(sec)
    if not straight or len(straight) == len(tunnel.sections):
        return None, tunnel.length
    length = float(sum(sec.length for sec in straight))
    return build_tunnel(tunnel.profile, straight, tunnel.materials), length


def plan_tunnel(tunnel: Tunnel, tx: npt.ArrayLike, receivers: npt.ArrayLike,
                frequency_hz: float, method: str = "auto", *,
                max_reflections: int | None = None, rays: int | None = None,
                cone_half_angle_deg: float | None = None,
                transition_m: float | None = None) -> TunnelPlan:
    """Choose (``method="auto"``) or check the tunnel method and its defaults.

    ``max_reflections``, ``rays`` and ``transition_m`` [m] left None take the method's
    defaults (module docstring); a requested method that cannot run on this tunnel is
    a :class:`~raypath.simulator.tunnel.rays.TunnelInputError` naming the reason.
    """
    if method not in METHODS:
        raise TunnelInputError(f"tunnel method must be one of {', '.join(METHODS)}, "
                               f"got {method!r}")
    tx = np.asarray(tx, dtype=np.float64).reshape(3)
    rxs = np.atleast_2d(np.asarray(receivers, dtype=np.float64))
    flat, why_flat = image_method_applies(tunnel)
    s_t = float(default_transition_m(tunnel, frequency_hz)) if transition_m is None else \
        float(transition_m)
    s_tx = tunnel.locate(tx[None, :])["s"][0]
    dist = tunnel.locate(rxs)["s"] - s_tx
    beyond = int(np.sum(dist > s_t))
    origin = "D^2 / lambda" if transition_m is None else "as given"
    if method == "auto":
        if flat:
            method, reason = "image", why_flat
        elif beyond:
            method = "hybrid"
            reason = (f"curved walls ({why_flat}); {beyond} receivers lie beyond the "
                      f"transition {s_t:.1f} m ({origin}), where rays on curved walls "
                      f"fail: rays up to it, modes beyond")
        else:
            method = "rays"
            reason = (f"curved walls ({why_flat}); every receiver lies within the "
                      f"transition {s_t:.1f} m ({origin}), where rays are right")
    elif method == "image" and not flat:
        raise TunnelInputError(f"--method image: the image method does not apply ({why_flat})")
    else:
        reason = f"requested ({why_flat})"
    order = DEFAULT_ORDER[method] if max_reflections is None else int(max_reflections)
    if method == "image":
        return TunnelPlan(method, reason, order, None, None, None, None)
    if method == "hybrid" and not np.all(dist >= 0):
        raise TunnelInputError("the hybrid method needs every receiver ahead of the "
                               "transmitter along the axis")
    if method == "hybrid":
        prefix, bend_at = _straight_prefix(tunnel)
        if bend_at - s_tx < s_t and bend_at > s_tx:
            s_t = float(bend_at - s_tx)
            reason += f"; the transition moves to the first bend's entrance ({s_t:.1f} m)"
        if prefix is not None and isinstance(tunnel.profile, RectangularProfile) and \
                s_tx < bend_at and abs(s_tx + s_t - bend_at) < 1e-9 * tunnel.size + 1e-9:
            order = DEFAULT_ORDER["hybrid"] if max_reflections is None else order
            return TunnelPlan(method, reason + "; the straight flat stretch before it by the "
                              "image method", order, None, None, s_t, None, "image", prefix)
    rays_reason = "requested"
    if cone_half_angle_deg is None and not flat:
        cone_half_angle_deg = DEFAULT_CURVED_CONE_DEG
        reason += f"; launch cone {DEFAULT_CURVED_CONE_DEG:g} deg about the axis (default)"
    if rays is None:
        half = np.pi if cone_half_angle_deg is None else np.radians(cone_half_angle_deg)
        omega = launch_directions(2, tunnel.axis_point([s_tx])[1][0], half, (0.0, 0.0))[1]
        # rays must reach the farthest receiver, or the transition window (hybrid)
        reach = rxs
        if method == "hybrid":
            ax, _ = tunnel.axis_point([min(s_tx + s_t + 50.0, tunnel.length)])
            reach = np.concatenate([rxs[dist <= s_t], ax])
        need = rays_needed(tunnel, tx, reach, omega)
        rays = int(np.clip(need, MIN_AUTO_RAYS, MAX_AUTO_RAYS))
        rays_reason = (f"Omega L^2 / A rule for the farthest point rays must reach: "
                       f"{need:.3g} rays" + (f", capped at {MAX_AUTO_RAYS:.0e}"
                                             if need > MAX_AUTO_RAYS else "")
                       + (f", raised to {MIN_AUTO_RAYS:.0e}" if need < MIN_AUTO_RAYS else ""))
    return TunnelPlan(method, reason, order, int(rays), rays_reason,
                      s_t if method == "hybrid" else None, cone_half_angle_deg,
                      "rays" if method == "hybrid" else None)
