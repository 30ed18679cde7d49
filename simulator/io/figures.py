"""What every picture of raypath shares: figures without pyplot, titles, colour bars, outlines.

Figures are :class:`matplotlib.figure.Figure` objects built without pyplot (no global
state, safe in the service's worker threads), so that tests can read their titles,
labels, colour bars and data before :func:`png_bytes` renders them. Conventions, after
Sionna RT's radio-map plots and matplotlib's own: every figure is titled with scene,
device, frequency and orders; axes carry units; colour bars are as tall as their map
and labelled in dB; buildings are drawn as outlines; cells without a path, cells not
computed (inside buildings) and the background outside the map are three different
colours, named in the legend.
"""

from __future__ import annotations

import io

import numpy as np
import numpy.typing as npt

NO_PATH_COLOUR = "#e6e1d6"
"""Cells of the map that no path reaches (a deep fade is a colour; no signal is this)."""
UNBOUNDED_COLOUR = "#f2b8d2"
"""SINR map cells that only the serving transmitter reaches (no interference, no noise
floor given: the SINR is unbounded)."""
MASKED_COLOUR = "#6b6b6b"
"""Cells not computed: inside closed bodies (buildings)."""
BACKGROUND = "white"
"""Outside the map."""
OUTLINE_COLOUR = "black"


def new_figure(width_in: float = 7.5, height_in: float = 6.0, dpi: int = 110):
    """A matplotlib Figure (Agg canvas, no pyplot)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=dpi)


def png_bytes(fig) -> bytes:
    """The figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


def colorbar(fig, ax, mappable, label: str):
    """A colour bar as tall as ``ax`` (not the figure), labelled ``label``."""
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    cax = make_axes_locatable(ax).append_axes("right", size="4%", pad=0.12)
    return fig.colorbar(mappable, cax=cax, label=label)


def orders_text(solver: dict | None) -> str:
    """``"3R 1T 1D, depth 5"`` from a solver's settings (empty when unknown)."""
    if not solver:
        return ""
    parts = [f"{solver.get('max_num_reflections', 0)}R"]
    if solver.get("max_num_transmissions"):
        parts.append(f"{solver['max_num_transmissions']}T")
    if solver.get("max_num_diffractions"):
        parts.append(f"{solver['max_num_diffractions']}D")
    text = " ".join(parts)
    total = sum(int(solver.get(k) or 0) for k in ("max_num_reflections", "max_num_transmissions",
                                                  "max_num_diffractions"))
    depth = solver.get("max_depth")
    if depth is not None and depth < total:
        text += f", depth {depth}"
    return text


def band_text(f_lo_hz: float, f_hi_hz: float) -> str:
    """``"1-4 GHz"``, ``"900 MHz-2.4 GHz"``."""
    lo, hi = frequency_text(f_lo_hz), frequency_text(f_hi_hz)
    if lo.split()[1] == hi.split()[1]:
        return f"{lo.split()[0]}-{hi}"
    return f"{lo}-{hi}"


def frequency_text(frequency_hz: float) -> str:
    """``"3.5 GHz"``, ``"900 MHz"``."""
    f = float(frequency_hz)
    for scale, unit in ((1e12, "THz"), (1e9, "GHz"), (1e6, "MHz"), (1e3, "kHz")):
        if f >= scale:
            return f"{f / scale:.4g} {unit}"
    return f"{f:.4g} Hz"


def building_outlines(scene, z_above: float | None = None) -> list[npt.NDArray[np.float64]]:
    """Top-view outlines (closed rings (n, 2) [m]) of the roofs: the union of the
    upward faces above ``z_above`` (default just above the scene's lowest point)."""
    import shapely

    faces = scene.faces
    tri_normal = faces.normal[faces.triangle_face]
    corners = scene.corners
    if z_above is None:
        z_above = scene.bounds[0, 2] + 1e-6 * scene.scale
    up = (tri_normal[:, 2] > 0.5) & (corners[:, :, 2].min(axis=1) > z_above)
    if not up.any():
        return []
    tris = shapely.polygons(corners[up][:, :, :2])
    merged = shapely.union_all(shapely.buffer(tris, 1e-9 * scene.scale))
    rings = []
    for part in shapely.get_parts(merged):
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        rings.append(np.asarray(part.exterior.coords))
        rings.extend(np.asarray(r.coords) for r in part.interiors)
    return rings


def draw_outlines(ax, rings, label: str | None = "buildings") -> None:
    for k, ring in enumerate(rings):
        ax.plot(ring[:, 0], ring[:, 1], color=OUTLINE_COLOUR, linewidth=0.8,
                label=label if k == 0 else None, zorder=3)


def legend_patches(ax, entries: list[tuple[str, str]]):
    """Legend rectangles ``(colour, label)`` added to the axes' own handles."""
    from matplotlib.patches import Patch

    handles, labels = ax.get_legend_handles_labels()
    handles += [Patch(facecolor=c, edgecolor="0.4", label=lab) for c, lab in entries]
    return ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85)
