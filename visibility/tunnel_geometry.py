"""Analytic tunnel geometry: planes, cylinders and tori, and robust ray intersection.

A tunnel is a chain of sections along a horizontal axis curve that starts at the
origin along +x. Each section is straight (a length) or curved (a radius of
curvature and an angle, turning left or right), and every section has the same
cross-section profile:

- rectangular (width ``w``, height ``h``): floor ``z = 0``, ceiling ``z = h``,
  side walls at lateral offsets ``+-w/2``; the axis runs at ``z = h/2``. In a
  curved section the side walls are vertical cylinders about the centre of
  curvature (radii ``R -+ w/2``) and floor and ceiling are planes;
- circular (radius ``a``, optional flat floor ``floor_height`` above the lowest
  point of the circle): the arch is a cylinder (straight section) or a torus
  (curved section) whose tube centre runs at ``z = a - floor_height``, so the
  floor (when present) is the plane ``z = 0``.

Every wall is an analytic surface; a section is the cell bounded by its walls
and two end caps (planes through the section's end points, normal to the axis).
Cells are convex except for the inner (convex) wall of a curved rectangular
section and the inner side of a torus, so the exit of a ray from a cell is the
nearest positive crossing of its boundary surfaces where the ray moves outwards:
no bounds test is needed. Sections longer than 90 degrees are split internally
so that every cell's caps bound a convex wedge.

Conventions: SI units (metres, radians); right-handed frame, z up; "left" is
+y for the initial heading +x. Arrays of rays are ``(n, 3)`` float64.

Intersection with a torus is a quartic in the ray parameter. Its coefficients
are formed in a factored form free of the cancellation that ruins the textbook
form for large ratios R/a (the constant term ``c0^2 - 4 R^2 rho^2`` is computed
as ``[(rho - R)^2 + z^2 - a^2] [(rho + R)^2 + z^2 - a^2]``), its roots are the
eigenvalues of the companion matrix (vectorised LAPACK), a root at the origin
of a ray that starts on the torus is deflated exactly, and every real root is
polished by Newton steps on the exact signed distance to the torus, which has a
unit gradient and therefore no ill-conditioning away from tangency.

References
----------
.. [1] J. Kajiya, "Ray tracing parametric patches", SIGGRAPH 1982 (quartic for
   the torus); W. H. Press et al., "Numerical Recipes", 3rd ed., Sect. 5.6
   (stable quadratic roots) and Sect. 9.5 (roots as companion eigenvalues).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "RectangularProfile",
    "CircularProfile",
    "StraightSection",
    "CurvedSection",
    "Surface",
    "Cap",
    "Tunnel",
    "TunnelGeometryError",
    "build_tunnel",
    "solve_quartic",
    "torus_distance",
    "tunnel_mesh",
    "facet_tunnel",
]

FloatArray = npt.NDArray[np.float64]
SurfaceKind = Literal["plane", "cylinder", "torus", "facet"]
Role = Literal["walls", "floor", "ceiling"]

_MAX_CELL_ANGLE = 0.5 * np.pi


class TunnelGeometryError(ValueError):
    """A tunnel description that does not define a valid tunnel."""


@dataclass(frozen=True)
class RectangularProfile:
    """Rectangular cross-section: ``width`` [m] (along y), ``height`` [m] (along z)."""

    width: float
    height: float

    @property
    def axis_height(self) -> float:
        return 0.5 * self.height

    @property
    def half_width(self) -> float:
        return 0.5 * self.width


@dataclass(frozen=True)
class CircularProfile:
    """Circular cross-section of ``radius`` [m]; flat floor ``floor_height`` [m] above the
    lowest point of the circle (0: no floor), at z = 0."""

    radius: float
    floor_height: float = 0.0

    @property
    def axis_height(self) -> float:
        return self.radius - self.floor_height

    @property
    def half_width(self) -> float:
        return self.radius


@dataclass(frozen=True)
class StraightSection:
    length: float
    """Axis length [m]."""


@dataclass(frozen=True)
class CurvedSection:
    radius: float
    """Radius of curvature of the axis [m]."""
    angle_rad: float
    """Turning angle [rad], > 0."""
    turn: Literal["left", "right"]


@dataclass(frozen=True)
class Surface:
    """An analytic wall surface of one cell.

    ``kind == "plane"``: ``point`` on the plane, ``axis`` its unit normal pointing
    into the air. ``"cylinder"``: ``point`` on its axis, ``axis`` the unit axis
    direction, ``radius``; ``air_inside`` tells whether the air is at distances
    below the radius (a concave wall) or above it (the convex inner wall of a bend).
    ``"torus"``: ``point`` its centre, ``axis`` +z, ``radius`` the major radius and
    ``minor_radius`` the tube radius, air inside the tube.
    """

    index: int
    kind: SurfaceKind
    cell: int
    section: int
    role: Role
    name: str
    point: FloatArray
    axis: FloatArray
    radius: float = 0.0
    minor_radius: float = 0.0
    air_inside: bool = True
    shading: tuple | None = None
    """``"facet"`` only: a flat facet (geometry of a plane, ``point`` and ``axis``) whose
    reflection uses a shading normal interpolated bilinearly between the analytic
    normals at its four corners: ``(origin, across, width, along, length, n00, n10,
    n01, n11)`` with ``u = (x - origin) . across / width`` and ``v = (x - origin) .
    along / length`` in [0, 1]. With equal corner normals it is a plain flat facet."""


@dataclass(frozen=True)
class Cap:
    """End plane of a cell: ``point``, ``normal`` into the cell, and the neighbour cell
    beyond it (None at the open ends of the tunnel)."""

    point: FloatArray
    normal: FloatArray
    neighbour: int | None


@dataclass(frozen=True)
class _Cell:
    section: int
    s0: float                     # arc length of the axis at the cell start [m]
    length: float                 # axis length of the cell [m]
    start: FloatArray             # axis start point (3,)
    heading: float                # heading of the axis at the start [rad]
    centre: FloatArray | None     # centre of curvature (curved cells), on the axis plane
    turn: int                     # +1 left, -1 right, 0 straight
    radius: float                 # radius of curvature (curved cells)
    angle: float                  # turning angle of the cell (curved cells)


def _left(heading: float) -> FloatArray:
    return np.array([-np.sin(heading), np.cos(heading), 0.0])


def _tangent(heading: float) -> FloatArray:
    return np.array([np.cos(heading), np.sin(heading), 0.0])


@dataclass(frozen=True)
class Tunnel:
    """A tunnel: profile, sections, cells, wall surfaces and materials by role.

    Build it with :func:`build_tunnel`. Immutable; shared by every solver call.
    """

    profile: RectangularProfile | CircularProfile
    sections: tuple[StraightSection | CurvedSection, ...]
    materials: dict = field(default_factory=dict)
    cells: tuple[_Cell, ...] = ()
    surfaces: tuple[Surface, ...] = ()
    caps: tuple[tuple[Cap, Cap], ...] = ()
    cell_surfaces: tuple[tuple[int, ...], ...] = ()
    canonical: tuple[int, ...] = ()
    """For each surface, the index of the first surface with the same analytic geometry
    (the floor plane of every cell, the pieces of one bend's cylinder or torus): reflection
    sequences are written with these ids, so a reflection point may move across cells."""

    # -- axis ------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Total axis length [m]."""
        last = self.cells[-1]
        return last.s0 + last.length

    @property
    def size(self) -> float:
        """A length scale of the tunnel [m] (for tolerances)."""
        return max(self.length, 2.0 * self.profile.half_width)

    def axis_point(self, s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Axis points (n, 3) and unit tangents (n, 3) at arc lengths ``s`` [m]."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        pts = np.empty(s.shape + (3,))
        tan = np.empty(s.shape + (3,))
        starts = np.array([c.s0 for c in self.cells])
        idx = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(self.cells) - 1)
        for k, c in enumerate(self.cells):
            m = idx == k
            if not np.any(m):
                continue
            u = s[m] - c.s0
            if c.turn == 0:
                t = _tangent(c.heading)
                pts[m] = c.start + u[:, None] * t
                tan[m] = t
            else:
                h = c.heading + c.turn * u / c.radius
                left = np.stack([-np.sin(h), np.cos(h), np.zeros_like(h)], axis=1)
                pts[m] = c.centre - c.turn * c.radius * left
                tan[m] = np.stack([np.cos(h), np.sin(h), np.zeros_like(h)], axis=1)
        pts[:, 2] = self.profile.axis_height
        return pts, tan

    def locate(self, points: npt.ArrayLike) -> dict[str, np.ndarray]:
        """Cell, arc length, lateral offset and height of points, and whether they are inside.

        Returns a dict of arrays of shape (n,): ``cell`` (int, -1 outside every cell),
        ``s`` arc length of the nearest axis point [m], ``y`` lateral offset to the
        left of the axis [m], ``z`` [m], ``inside`` (bool, inside the air volume with a
        margin of 1e-9 of the tunnel size).
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        n = p.shape[0]
        cell = np.full(n, -1)
        s = np.full(n, np.nan)
        y = np.full(n, np.nan)
        best = np.full(n, np.inf)
        z = p[:, 2]
        tol = 1e-9 * self.size
        prof = self.profile
        for k, c in enumerate(self.cells):
            if c.turn == 0:
                t = _tangent(c.heading)
                u = (p - c.start) @ t
                lat = (p - c.start) @ _left(c.heading)
            else:
                v = p[:, :2] - c.centre[:2]
                rho = np.hypot(v[:, 0], v[:, 1])
                ang0 = np.arctan2(*(c.start[:2] - c.centre[:2])[::-1])
                ang = np.arctan2(v[:, 1], v[:, 0])
                du = np.angle(np.exp(1j * (ang - ang0))) * c.turn
                u = du * c.radius
                lat = c.turn * (c.radius - rho)
            # distance outside the cell: along the axis, and outside the cross-section
            over = np.maximum(np.maximum(-u, u - c.length), 0.0)
            if isinstance(prof, RectangularProfile):
                out_xs = np.maximum.reduce([np.abs(lat) - prof.half_width, -z,
                                            z - prof.height, np.zeros_like(z)])
            else:
                out_xs = np.maximum.reduce([np.hypot(lat, z - prof.axis_height) - prof.radius,
                                            -z, np.zeros_like(z)])
            score = over + out_xs
            better = score < best - tol * 1e-3
            cell = np.where(better, k, cell)
            s = np.where(better, c.s0 + np.clip(u, 0.0, c.length), s)
            y = np.where(better, lat, y)
            best = np.where(better, score, best)
        inside = best <= tol
        return {"cell": np.where(inside, cell, -1), "s": s, "y": y, "z": z, "inside": inside}

    # -- surfaces --------------------------------------------------------------
    def exit_distance(self, surface: Surface, origins: FloatArray, directions: FloatArray,
                      on_surface: npt.NDArray[np.bool_] | None = None) -> FloatArray:
        """Distance along each ray to the point where it leaves the air through ``surface``.

        ``origins`` and ``directions`` are (n, 3), unit directions; ``on_surface`` (n,)
        marks rays that start on this surface (just reflected there). Returns (n,)
        distances [m], ``inf`` where the ray does not leave through the surface.
        The surface is taken as its whole analytic extension (infinite plane or
        cylinder, full torus).
        """
        if surface.kind in ("plane", "facet"):
            return plane_exit(surface.point, surface.axis, origins, directions)
        if surface.kind == "cylinder":
            return _cylinder_exit(surface, origins, directions)
        return _torus_exit(surface, origins, directions, on_surface)

    def normals(self, surface: Surface, points: FloatArray) -> FloatArray:
        """Unit normals (n, 3) of ``surface`` at ``points``, pointing into the air."""
        if surface.kind == "plane":
            return np.broadcast_to(surface.axis, points.shape).copy()
        if surface.kind == "facet":
            raw, _ = _facet_shading(surface, points)
            return raw / np.linalg.norm(raw, axis=1, keepdims=True)
        if surface.kind == "cylinder":
            v = points - surface.point
            v = v - (v @ surface.axis)[:, None] * surface.axis
            u = v / np.linalg.norm(v, axis=1, keepdims=True)
            return -u if surface.air_inside else u
        v = points - surface.point
        rho = np.hypot(v[:, 0], v[:, 1])
        u = np.zeros_like(v)
        u[:, 0] = v[:, 0] / rho
        u[:, 1] = v[:, 1] / rho
        w = v - surface.radius * u
        return -w / np.linalg.norm(w, axis=1, keepdims=True)

    def normal_derivative(self, surface: Surface, points: FloatArray,
                          normals: FloatArray) -> FloatArray:
        """Shape operator: ``dn = S dx`` for displacements ``dx`` along the surface.

        Returns (n, 3, 3); zero for planes. ``normals`` are those of :meth:`normals`
        (into the air); ``S`` is the derivative of that field.
        """
        n = points.shape[0]
        eye = np.broadcast_to(np.eye(3), (n, 3, 3))
        if surface.kind == "plane":
            return np.zeros((n, 3, 3))
        if surface.kind == "facet":
            raw, grad = _facet_shading(surface, points)
            norm = np.linalg.norm(raw, axis=1)
            pm = eye - normals[:, :, None] * normals[:, None, :]
            return (pm @ grad) / norm[:, None, None]
        if surface.kind == "cylinder":
            a = surface.axis
            v = points - surface.point
            v = v - (v @ a)[:, None] * a
            rho = np.linalg.norm(v, axis=1)
            u = v / rho[:, None]
            proj = eye - a[None, :, None] * a[None, None, :] - u[:, :, None] * u[:, None, :]
            sign = -1.0 if surface.air_inside else 1.0
            return sign * proj / rho[:, None, None]
        v = points - surface.point
        rho = np.hypot(v[:, 0], v[:, 1])
        u = np.zeros_like(v)
        u[:, 0] = v[:, 0] / rho
        u[:, 1] = v[:, 1] / rho
        zhat = np.array([0.0, 0.0, 1.0])
        horiz = eye - zhat[None, :, None] * zhat[None, None, :] - u[:, :, None] * u[:, None, :]
        w = v - surface.radius * u
        r = np.linalg.norm(w, axis=1)
        m = -normals                                       # outward unit normal of the tube
        pm = eye - m[:, :, None] * m[:, None, :]
        inner = eye - (surface.radius / rho)[:, None, None] * horiz
        return -(pm @ inner) / r[:, None, None]

    def surface_material(self, surface: Surface):
        return self.materials[surface.role]

    def describe(self) -> dict:
        prof = self.profile
        if isinstance(prof, RectangularProfile):
            p = {"shape": "rectangular", "width": prof.width, "height": prof.height}
        else:
            p = {"shape": "circular", "radius": prof.radius, "floor_height": prof.floor_height}
        secs = []
        for s in self.sections:
            if isinstance(s, StraightSection):
                secs.append({"kind": "straight", "length": s.length})
            else:
                secs.append({"kind": "curved", "radius": s.radius,
                             "angle_deg": float(np.degrees(s.angle_rad)), "turn": s.turn})
        return {"profile": p, "sections": secs,
                "materials": {k: getattr(v, "name", str(v)) for k, v in self.materials.items()},
                "surfaces": len(self.surfaces), "cells": len(self.cells)}


# -- intersections ------------------------------------------------------------------

def _facet_shading(s: Surface, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unnormalised bilinear shading normal (n, 3) and its gradient (n, 3, 3)."""
    origin, across, width, along, length, n00, n10, n01, n11 = s.shading
    rel = x - origin
    u = np.clip(rel @ across / width, 0.0, 1.0)[:, None]
    v = np.clip(rel @ along / length, 0.0, 1.0)[:, None]
    raw = (1 - u) * (1 - v) * n00 + u * (1 - v) * n10 + (1 - u) * v * n01 + u * v * n11
    dn_du = (1 - v) * (n10 - n00) + v * (n11 - n01)
    dn_dv = (1 - u) * (n01 - n00) + u * (n11 - n10)
    grad = dn_du[:, :, None] * (across / width)[None, None, :] + \
        dn_dv[:, :, None] * (along / length)[None, None, :]
    return raw, grad


def plane_exit(point: FloatArray, normal: FloatArray, o: FloatArray, d: FloatArray) -> FloatArray:
    """Ray parameters t (n,) where rays ``o + t d`` (n, 3) leave through the plane of
    ``point`` and outward ``normal`` (inf where they run parallel or away from it)."""
    dn = d @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((point - o) @ normal) / dn
    return np.where((dn < 0.0) & np.isfinite(t), np.maximum(t, 0.0), np.inf)


def _cylinder_exit(s: Surface, o: FloatArray, d: FloatArray) -> FloatArray:
    a = s.axis
    v = o - s.point
    vp = v - (v @ a)[:, None] * a
    dp = d - (d @ a)[:, None] * a
    qa = np.einsum("ij,ij->i", dp, dp)
    qb = np.einsum("ij,ij->i", vp, dp)
    rho = np.linalg.norm(vp, axis=1)
    qc = (rho - s.radius) * (rho + s.radius)            # no cancellation near the wall
    disc = qb * qb - qa * qc
    out = np.full(o.shape[0], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if s.air_inside:
            sq = np.sqrt(np.maximum(disc, 0.0))
            q = -(qb + np.where(qb >= 0.0, sq, -sq))
            t = np.where(qb < 0.0, q / qa, qc / q)       # the positive (far) root
            ok = (qa > 0.0) & np.isfinite(t)
            out = np.where(ok, np.maximum(t, 0.0), np.inf)
        else:
            hit = (qa > 0.0) & (qb < 0.0) & (disc >= 0.0)
            sq = np.sqrt(np.maximum(disc, 0.0))
            t = qc / (-qb + sq)                          # the near root, ray approaching
            out = np.where(hit & np.isfinite(t), np.maximum(t, 0.0), np.inf)
    return out


def torus_distance(points: FloatArray, centre: FloatArray, major: float, minor: float
                   ) -> tuple[FloatArray, FloatArray]:
    """Signed distance to a torus about +z (negative inside the tube) and its gradient.

    Returns ``(f, grad)`` with shapes (n,) and (n, 3); ``|grad| = 1``.
    """
    v = points - centre
    rho = np.hypot(v[:, 0], v[:, 1])
    dr = rho - major
    r = np.hypot(dr, v[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.stack([dr * v[:, 0] / (rho * r), dr * v[:, 1] / (rho * r), v[:, 2] / r], axis=1)
    return r - minor, np.nan_to_num(g)


def solve_quartic(coeffs: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Roots of monic polynomials ``t^m + c[0] t^(m-1) + ... + c[m-1]`` (m = 3 or 4).

    ``coeffs`` is (n, m). Returns ``(re, im)``, each (n, m): the real and imaginary
    parts of the companion-matrix eigenvalues (LAPACK geev with balancing).
    """
    n, m = coeffs.shape
    comp = np.zeros((n, m, m))
    comp[:, 0, :] = -coeffs
    comp[:, np.arange(1, m), np.arange(m - 1)] = 1.0
    good = np.all(np.isfinite(coeffs), axis=1)
    roots = np.full((n, m), np.nan + 0j)
    if np.any(good):
        roots[good] = np.linalg.eigvals(comp[good])
    return roots.real, roots.imag


def _torus_exit(s: Surface, o: FloatArray, d: FloatArray,
                on_surface: npt.NDArray[np.bool_] | None) -> FloatArray:
    R, a = s.radius, s.minor_radius
    v = o - s.point
    rho = np.hypot(v[:, 0], v[:, 1])
    pz = v[:, 2]
    hp = v[:, 0] * d[:, 0] + v[:, 1] * d[:, 1]
    b = hp + pz * d[:, 2]
    dm = (rho - R) * (rho + R)                              # rho^2 - R^2
    d1 = (rho - R) ** 2 + pz * pz - a * a                   # ~ 2 a f, small near the wall
    d2 = (rho + R) ** 2 + pz * pz - a * a
    c0 = 0.5 * (d1 + d2)
    c3 = 4.0 * b
    c2 = 4.0 * b * b + 2.0 * dm + 2.0 * pz * pz - 2.0 * a * a + 4.0 * R * R * d[:, 2] ** 2
    c1 = 4.0 * hp * (dm + pz * pz - a * a) + 4.0 * pz * d[:, 2] * c0
    c0t = d1 * d2
    n = o.shape[0]
    # Scale t by the tube radius so that the coefficients are O(1)..O((R/a)^2).
    sc = a
    on = np.zeros(n, dtype=bool) if on_surface is None else np.asarray(on_surface, dtype=bool)
    re = np.full((n, 4), np.nan)
    im = np.full((n, 4), np.nan)
    if np.any(~on):
        k = ~on
        q = np.stack([c3[k] / sc, c2[k] / sc**2, c1[k] / sc**3, c0t[k] / sc**4], axis=1)
        r4, i4 = solve_quartic(q)
        re[k], im[k] = r4 * sc, i4 * sc
    if np.any(on):
        k = on
        q = np.stack([c3[k] / sc, c2[k] / sc**2, c1[k] / sc**3], axis=1)
        r3, i3 = solve_quartic(q)
        re[k, :3], im[k, :3] = r3 * sc, i3 * sc
    scale = np.maximum(np.abs(re), a)
    real = np.isfinite(re) & (np.abs(im) <= 1e-6 * scale)
    t = np.where(real, re, np.nan)
    t = _polish_torus_roots(s, o, d, t)
    tmin = 1e-9 * max(a, 1.0) + np.where(on, 1e-7 * a, 0.0)
    t = np.where(t > tmin[:, None], t, np.inf)
    return np.min(t, axis=1)


def _polish_torus_roots(s: Surface, o: FloatArray, d: FloatArray, t: FloatArray) -> FloatArray:
    """Newton steps on the exact signed distance along each ray; a step is kept only if
    it reduces |f| (so a near-tangent double root, where f' ~ 0, is never made worse)."""
    n, m = t.shape
    oo = np.repeat(o, m, axis=0)
    dd = np.repeat(d, m, axis=0)
    tt = t.reshape(-1).copy()
    ok = np.isfinite(tt)
    if not np.any(ok):
        return t
    oo, dd, t0 = oo[ok], dd[ok], tt[ok]
    f, g = torus_distance(oo + t0[:, None] * dd, s.point, s.radius, s.minor_radius)
    for _ in range(4):
        slope = np.einsum("ij,ij->i", g, dd)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(np.abs(slope) > 1e-12, f / slope, 0.0)
        t1 = t0 - step
        f1, g1 = torus_distance(oo + t1[:, None] * dd, s.point, s.radius, s.minor_radius)
        better = np.abs(f1) < np.abs(f)
        t0 = np.where(better, t1, t0)
        f = np.where(better, f1, f)
        g = np.where(better[:, None], g1, g)
    tt[ok] = t0
    return tt.reshape(n, m)


# -- building ------------------------------------------------------------------------

def build_tunnel(profile: RectangularProfile | CircularProfile,
                 sections: list[StraightSection | CurvedSection] | tuple,
                 materials: dict) -> Tunnel:
    """Build a :class:`Tunnel` from a profile, a chain of sections and materials by role.

    ``materials`` maps ``"walls"``, ``"floor"`` and ``"ceiling"`` to materials (for a
    circular profile the arch takes ``"walls"`` and the floor ``"floor"``; ``"ceiling"``
    is not used). Raises :class:`TunnelGeometryError` on invalid sizes.
    """
    _check_profile(profile)
    if not sections:
        raise TunnelGeometryError("a tunnel needs at least one section")
    for k, sec in enumerate(sections):
        _check_section(sec, k, profile)
    need = ("walls", "floor", "ceiling") if isinstance(profile, RectangularProfile) else (
        ("walls", "floor") if profile.floor_height > 0 else ("walls",))
    for role in need:
        if role not in materials:
            raise TunnelGeometryError(f"tunnel materials: missing {role!r}")
    cells, length = _cells(sections)
    surfaces: list[Surface] = []
    cell_surfaces: list[tuple[int, ...]] = []
    caps: list[tuple[Cap, Cap]] = []
    for ci, c in enumerate(cells):
        own = []
        for kw in _cell_walls(profile, c, f"section{c.section}/cell{ci}"):
            surfaces.append(Surface(index=len(surfaces), cell=ci, section=c.section, **kw))
            own.append(len(surfaces) - 1)
        cell_surfaces.append(tuple(own))
        end_heading = c.heading + c.turn * c.angle
        if c.turn == 0:
            end = c.start + c.length * _tangent(c.heading)
        else:
            end = c.centre - c.turn * c.radius * _left(end_heading)
        caps.append((Cap(c.start.copy(), _tangent(c.heading), ci - 1 if ci > 0 else None),
                     Cap(end, -_tangent(end_heading), ci + 1 if ci + 1 < len(cells) else None)))
    return Tunnel(profile=profile, sections=tuple(sections), materials=dict(materials),
                  cells=tuple(cells), surfaces=tuple(surfaces), caps=tuple(caps),
                  cell_surfaces=tuple(cell_surfaces),
                  canonical=_canonical_ids(surfaces, max(length, 1.0)))


def _cells(sections) -> tuple[list[_Cell], float]:
    """The convex cells of the axis, section after section (bends split into pieces of at
    most ``_MAX_CELL_ANGLE``), and the axis length [m]."""
    cells: list[_Cell] = []
    start = np.array([0.0, 0.0, 0.0])
    heading = 0.0
    s0 = 0.0
    for k, sec in enumerate(sections):
        if isinstance(sec, StraightSection):
            cells.append(_Cell(k, s0, sec.length, start.copy(), heading, None, 0, 0.0, 0.0))
            start = start + sec.length * _tangent(heading)
            s0 += sec.length
            continue
        turn = 1 if sec.turn == "left" else -1
        pieces = int(np.ceil(sec.angle_rad / _MAX_CELL_ANGLE - 1e-12))
        piece = sec.angle_rad / pieces
        for _ in range(pieces):
            centre = start + turn * sec.radius * _left(heading)
            cells.append(_Cell(k, s0, sec.radius * piece, start.copy(), heading, centre, turn,
                               sec.radius, piece))
            heading = heading + turn * piece
            start = centre - turn * sec.radius * _left(heading)
            s0 += sec.radius * piece
    return cells, s0


def _cell_walls(profile: RectangularProfile | CircularProfile, c: _Cell, base: str) -> list[dict]:
    """The surfaces of one cell (keyword arguments of :class:`Surface`): floor, ceiling and
    side walls (planes, or cylinders in a bend) of a rectangular profile; the arch
    (cylinder, or torus in a bend) and the floor of a circular one."""
    zc = profile.axis_height
    out: list[dict] = []
    if isinstance(profile, RectangularProfile):
        hw = profile.half_width
        out.append(dict(kind="plane", role="floor", name=f"{base}/floor", point=np.zeros(3),
                        axis=np.array([0.0, 0.0, 1.0])))
        out.append(dict(kind="plane", role="ceiling", name=f"{base}/ceiling",
                        point=np.array([0.0, 0.0, profile.height]),
                        axis=np.array([0.0, 0.0, -1.0])))
        if c.turn == 0:
            left = _left(c.heading)
            out.append(dict(kind="plane", role="walls", name=f"{base}/left",
                            point=c.start + hw * left, axis=-left))
            out.append(dict(kind="plane", role="walls", name=f"{base}/right",
                            point=c.start - hw * left, axis=left))
        else:
            ctr = np.array([c.centre[0], c.centre[1], 0.0])
            zax = np.array([0.0, 0.0, 1.0])
            out.append(dict(kind="cylinder", role="walls", name=f"{base}/inner", point=ctr,
                            axis=zax, radius=c.radius - hw, air_inside=False))
            out.append(dict(kind="cylinder", role="walls", name=f"{base}/outer", point=ctr,
                            axis=zax, radius=c.radius + hw, air_inside=True))
        return out
    if c.turn == 0:
        p = c.start.copy()
        p[2] = zc
        out.append(dict(kind="cylinder", role="walls", name=f"{base}/arch", point=p,
                        axis=_tangent(c.heading), radius=profile.radius, air_inside=True))
    else:
        ctr = np.array([c.centre[0], c.centre[1], zc])
        out.append(dict(kind="torus", role="walls", name=f"{base}/arch", point=ctr,
                        axis=np.array([0.0, 0.0, 1.0]), radius=c.radius,
                        minor_radius=profile.radius))
    if profile.floor_height > 0:
        out.append(dict(kind="plane", role="floor", name=f"{base}/floor", point=np.zeros(3),
                        axis=np.array([0.0, 0.0, 1.0])))
    return out


def _canonical_ids(surfaces: list[Surface], size: float) -> tuple[int, ...]:
    tol = 1e-9 * size
    keys: dict[tuple, int] = {}
    out = []
    for s in surfaces:
        if s.kind == "plane":
            geo = (*np.round(s.axis, 12), round(float(s.axis @ s.point) / tol))
        elif s.kind == "cylinder":
            foot = s.point - (s.point @ s.axis) * s.axis
            geo = (*np.round(np.abs(s.axis), 12), *np.round(foot / tol), round(s.radius / tol),
                   s.air_inside)
        elif s.kind == "facet":
            geo = (s.index,)
        else:
            geo = (*np.round(s.point / tol), round(s.radius / tol), round(s.minor_radius / tol))
        key = (s.kind, s.role, geo)
        out.append(keys.setdefault(key, s.index))
    return tuple(out)


def _positive(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TunnelGeometryError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise TunnelGeometryError(f"{what} must be a positive, finite length, got {value!r}")
    if v > 1e6:
        raise TunnelGeometryError(f"{what} = {v:g} m is absurdly large (limit 1e6 m)")
    return v


def _check_profile(profile) -> None:
    if isinstance(profile, RectangularProfile):
        _positive(profile.width, "profile width")
        _positive(profile.height, "profile height")
    elif isinstance(profile, CircularProfile):
        _positive(profile.radius, "profile radius")
        fh = profile.floor_height
        if not np.isfinite(fh) or fh < 0.0 or fh >= 2.0 * profile.radius:
            raise TunnelGeometryError(
                f"profile floor_height must lie in [0, 2 radius), got {fh!r}")
    else:
        raise TunnelGeometryError(f"unknown profile {profile!r}")


def _check_section(sec, k: int, profile) -> None:
    if isinstance(sec, StraightSection):
        _positive(sec.length, f"section {k} length")
    elif isinstance(sec, CurvedSection):
        _positive(sec.radius, f"section {k} radius")
        if sec.radius <= profile.half_width * (1.0 + 1e-9):
            raise TunnelGeometryError(
                f"section {k}: radius of curvature {sec.radius:g} m must exceed the half-width "
                f"{profile.half_width:g} m of the profile")
        if not (np.isfinite(sec.angle_rad) and 0.0 < sec.angle_rad <= 2.0 * np.pi):
            raise TunnelGeometryError(f"section {k}: angle must lie in (0, 360] degrees")
        if sec.turn not in ("left", "right"):
            raise TunnelGeometryError(f"section {k}: turn must be 'left' or 'right'")
    else:
        raise TunnelGeometryError(f"section {k}: unknown section {sec!r}")


# -- facetted meshes ---------------------------------------------------------------------

def _profile_strips(profile, facets: int) -> list[tuple[str, FloatArray, FloatArray]]:
    """Cross-section polylines (role, (m, 2) points (y_left, z), (m, 2) unit normals into
    the air) in the profile plane, one per wall strip."""
    if isinstance(profile, RectangularProfile):
        hw, h = profile.half_width, profile.height
        return [("floor", np.array([[-hw, 0.0], [hw, 0.0]]), np.array([[0.0, 1.0]] * 2)),
                ("walls", np.array([[hw, 0.0], [hw, h]]), np.array([[-1.0, 0.0]] * 2)),
                ("ceiling", np.array([[hw, h], [-hw, h]]), np.array([[0.0, -1.0]] * 2)),
                ("walls", np.array([[-hw, h], [-hw, 0.0]]), np.array([[1.0, 0.0]] * 2))]
    a, zc = profile.radius, profile.axis_height
    if profile.floor_height > 0:
        # the floor z = 0 cuts the circle at angles -pi/2 +- beta from the lowest point
        beta = np.arccos(np.clip(zc / a, -1.0, 1.0))
        start, stop = -np.pi / 2 + beta, 3 * np.pi / 2 - beta
    else:
        start, stop = -np.pi / 2, 3 * np.pi / 2
    ang = np.linspace(start, stop, facets + 1)
    pts = np.stack([a * np.cos(ang), zc + a * np.sin(ang)], axis=1)
    nrm = -np.stack([np.cos(ang), np.sin(ang)], axis=1)
    strips = [("walls", pts, nrm)]
    if profile.floor_height > 0:
        strips.append(("floor", np.array([pts[-1], pts[0]]), np.array([[0.0, 1.0]] * 2)))
    return strips


def tunnel_mesh(tunnel: Tunnel, facets: int = 32, max_angle_deg: float = 1.0
                ) -> tuple[FloatArray, npt.NDArray[np.int64], FloatArray, list[str]]:
    """A facetted triangle mesh of the tunnel walls.

    The circle of a circular profile becomes ``facets`` flat strips; a bend is cut
    into slices of at most ``max_angle_deg``. Returns vertices (V, 3) [m], triangles
    (T, 3) wound so that their normals point into the air, the analytic unit normals
    at the vertices (V, 3) (for normal interpolation), and the role of each triangle.
    Vertices are not shared between strips, so each strip keeps its own normals.
    """
    if facets < 3:
        raise TunnelGeometryError("facets must be >= 3")
    s_list = []
    for c in tunnel.cells:
        n = 1 if c.turn == 0 else max(1, int(np.ceil(np.degrees(c.angle) / max_angle_deg)))
        s_list.append(c.s0 + np.linspace(0.0, c.length, n + 1)[:-1])
    s = np.concatenate(s_list + [np.array([tunnel.length])])
    axis, tan = tunnel.axis_point(s)
    left = np.stack([-tan[:, 1], tan[:, 0], np.zeros_like(s)], axis=1)
    verts, tris, norms, roles = [], [], [], []
    base = 0
    for role, pts, nrm in _profile_strips(tunnel.profile, facets):
        m = pts.shape[0]
        p3 = (axis[:, None, :2] + pts[None, :, 0:1] * left[:, None, :2])
        v = np.concatenate([p3, np.broadcast_to(pts[None, :, 1:2], (s.size, m, 1))], axis=2)
        nn = np.concatenate([nrm[None, :, 0:1] * left[:, None, :2],
                             np.broadcast_to(nrm[None, :, 1:2], (s.size, m, 1))], axis=2)
        idx = base + np.arange(s.size * m).reshape(s.size, m)
        a0, a1 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        b0, b1 = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        t = np.concatenate([np.stack([a0, b0, b1], 1), np.stack([a0, b1, a1], 1)])
        verts.append(v.reshape(-1, 3))
        norms.append(nn.reshape(-1, 3))
        tris.append(t)
        roles += [role] * t.shape[0]
        base += s.size * m
    v = np.concatenate(verts)
    t = np.concatenate(tris)
    vn = np.concatenate(norms)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    # wind every triangle so that its geometric normal agrees with the air side
    g = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    flip = np.einsum("ij,ij->i", g, vn[t].sum(axis=1)) < 0
    t[flip] = t[flip][:, ::-1]
    return v, t, vn, roles


def facet_tunnel(tunnel: Tunnel, facets: int = 32, max_angle_deg: float = 1.0,
                 interpolate_normals: bool = True) -> Tunnel:
    """The same tunnel with flat facets instead of curved walls (comparison mode).

    A circular profile becomes a polygon of ``facets`` sides inscribed in the circle;
    a bend becomes a chain of straight prisms along chords of at most
    ``max_angle_deg``, joined by mitred caps (the bisector planes). With
    ``interpolate_normals`` every facet reflects with a normal interpolated
    bilinearly between the analytic normals at its corners (Phong shading, as mesh
    renderers and some tunnel ray tracers do), else with its flat normal. Reflection
    points and path lengths are those of the flat facets in both cases.
    """
    if facets < 3:
        raise TunnelGeometryError("facets must be >= 3")
    # axis polyline: straight cells as they are, bends cut into chords
    knots = [0.0]
    for c in tunnel.cells:
        n = 1 if c.turn == 0 else max(1, int(np.ceil(np.degrees(c.angle) / max_angle_deg)))
        knots += list(c.s0 + np.linspace(0.0, c.length, n + 1)[1:])
    s_k = np.array(knots)
    pts, tans = tunnel.axis_point(s_k)
    pts[:, 2] = 0.0
    strips = _profile_strips(tunnel.profile, facets)
    zhat = np.array([0.0, 0.0, 1.0])
    cells, surfaces, cell_surfaces, caps = [], [], [], []
    n_cells = s_k.size - 1
    chords = pts[1:] - pts[:-1]
    lengths = np.linalg.norm(chords, axis=1)
    heads = chords / lengths[:, None]
    for k in range(n_cells):
        t = heads[k]
        heading = float(np.arctan2(t[1], t[0]))
        left = np.array([-t[1], t[0], 0.0])
        cells.append(_Cell(section=-1, s0=float(s_k[k]), length=float(lengths[k]),
                           start=pts[k].copy(), heading=heading, centre=None, turn=0,
                           radius=0.0, angle=0.0))
        left0 = np.array([-tans[k, 1], tans[k, 0], 0.0])
        left1 = np.array([-tans[k + 1, 1], tans[k + 1, 0], 0.0])
        own = []
        for role, p2, n2 in strips:
            for j in range(p2.shape[0] - 1):
                a2, b2 = p2[j], p2[j + 1]
                pa = pts[k] + a2[0] * left + a2[1] * zhat
                pb = pts[k] + b2[0] * left + b2[1] * zhat
                across = pb - pa
                width = float(np.linalg.norm(across))
                across = across / width
                geo = np.cross(t, across)
                mid2 = 0.5 * (n2[j] + n2[j + 1])
                inward = mid2[0] * left + mid2[1] * zhat
                if geo @ inward < 0:
                    geo = -geo
                if interpolate_normals:
                    corner = [n2[j][0] * l + n2[j][1] * zhat for l in (left0,)] + \
                        [n2[j + 1][0] * left0 + n2[j + 1][1] * zhat,
                         n2[j][0] * left1 + n2[j][1] * zhat,
                         n2[j + 1][0] * left1 + n2[j + 1][1] * zhat]
                else:
                    corner = [geo, geo, geo, geo]
                shading = (pa, across, width, t, float(lengths[k]), *corner)
                surfaces.append(Surface(index=len(surfaces), kind="facet", cell=k, section=-1,
                                        role=role, name=f"cell{k}/{role}/facet{j}", point=pa,
                                        axis=geo, shading=shading))
                own.append(len(surfaces) - 1)
        cell_surfaces.append(tuple(own))
    for k in range(n_cells):
        if k == 0:
            start = Cap(pts[0].copy(), heads[0].copy(), None)
        else:
            bis = heads[k - 1] + heads[k]
            start = Cap(pts[k].copy(), bis / np.linalg.norm(bis), k - 1)
        if k == n_cells - 1:
            end = Cap(pts[-1].copy(), -heads[-1], None)
        else:
            bis = heads[k] + heads[k + 1]
            end = Cap(pts[k + 1].copy(), -bis / np.linalg.norm(bis), k + 1)
        caps.append((start, end))
    faceted = Tunnel(profile=tunnel.profile, sections=tunnel.sections,
                     materials=dict(tunnel.materials), cells=tuple(cells),
                     surfaces=tuple(surfaces), caps=tuple(caps),
                     cell_surfaces=tuple(cell_surfaces),
                     canonical=_canonical_ids(surfaces, max(float(s_k[-1]), 1.0)))
    return faceted
