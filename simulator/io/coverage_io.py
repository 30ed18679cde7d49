"""Writers of coverage maps: coverage.npz, coverage.png (footprint, colour bar, transmitters)
and summary.json. Files are written atomically (temporary file, then rename)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic

if TYPE_CHECKING:
    from raypath.simulator.coverage.result import CoverageMap


def coverage_npz_bytes(cmap: CoverageMap) -> bytes:
    """``path_gain_db`` (ny, nx) of the best server (or (n_tx, ny, nx) per transmitter as
    ``path_gain_db_per_tx``), ``x`` (nx,), ``y`` (ny,) [m], ``mask``, ``num_paths``,
    ``strongest`` with ``path_types``, ``best_server``, ``sinr_db``, ``rx_power_dbm`` (and
    ``rx_power_dbm_per_tx``), ``cell_m``, ``height_m`` and ``metadata`` (JSON string):
    everything :func:`raypath.simulator.coverage.tiles.read_map_npz` needs to rebuild
    the map."""
    best = np.max(cmap.path_gain_db, axis=0)
    buf = io.BytesIO()
    np.savez_compressed(
        buf, path_gain_db=best, path_gain_db_per_tx=cmap.path_gain_db,
        rx_power_dbm=np.max(cmap.rx_power_dbm, axis=0), rx_power_dbm_per_tx=cmap.rx_power_dbm,
        cell_m=np.nan if cmap.grid.cell_m is None else cmap.grid.cell_m,
        height_m=np.nan if cmap.grid.height_m is None else cmap.grid.height_m,
        x=cmap.grid.x, y=cmap.grid.y,
        points=cmap.grid.points, mask=cmap.mask, num_paths=cmap.num_paths,
        strongest=cmap.strongest, path_types=np.array(cmap.path_types, dtype=str),
        best_server=cmap.best_server, sinr_db=cmap.sinr_db, transmitters=cmap.transmitters,
        frequency_hz=cmap.frequency_hz, metadata=json.dumps(json_compatible(cmap.metadata)))
    return buf.getvalue()


NO_SIGNAL = ("no cell of the map gets a path (a transmitter inside a building, or orders "
             "too low?)")


def summary(cmap: CoverageMap, warnings: Sequence[str] = ()) -> dict:
    """JSON summary: grid, statistics of the best-server path gain, run metadata and
    ``warnings`` (``warnings`` given, the solver's, and :data:`NO_SIGNAL` for an empty
    map); strict JSON: non-finite numbers, such as an absent noise floor, are null."""
    best = np.max(cmap.path_gain_db, axis=0)
    finite = np.isfinite(best) & ~cmap.mask
    reached = best[finite]
    out = {
        "frequency_hz": cmap.frequency_hz,
        "transmitters": cmap.transmitters.tolist(),
        "grid": {"shape": list(cmap.grid.shape), "cell_m": cmap.grid.cell_m,
                 "height_m": cmap.grid.height_m,
                 "x_range_m": [float(cmap.grid.x[0]), float(cmap.grid.x[-1])] if len(cmap.grid.x) else None,
                 "y_range_m": [float(cmap.grid.y[0]), float(cmap.grid.y[-1])] if len(cmap.grid.y) else None},
        "cells": int(best.size), "masked_cells": int(cmap.mask.sum()),
        "cells_with_signal": int(finite.sum()),
        "path_gain_db": ({"min": float(reached.min()), "median": float(np.median(reached)),
                          "max": float(reached.max())} if reached.size else None),
        "strongest_path_types": {t: int(np.sum(cmap.strongest == k))
                                 for k, t in enumerate(cmap.path_types)},
        "metadata": cmap.metadata,
        "warnings": [*warnings, *cmap.metadata.get("warnings", []),
                     *([NO_SIGNAL] if not reached.size else [])],
    }
    return json_compatible(out)


def footprint_polygons(scene, z_above: float) -> list[np.ndarray]:
    """Top-view (x, y) triangles of upward faces above ``z_above`` (roofs: building outlines)."""
    faces = scene.faces
    tri_normal = faces.normal[faces.triangle_face]
    corners = scene.corners
    up = (tri_normal[:, 2] > 0.5) & (corners[:, :, 2].min(axis=1) > z_above)
    return [c[:, :2] for c in corners[up]]


DYNAMIC_RANGE_DB = 80.0
"""Colour range of the maps: cells weaker than the strongest by more take the floor
colour (the bar then says so)."""
LAYERS = ("best", "best_server", "sinr")
"""Map layers drawn besides the per-transmitter ones (an int index)."""


def coverage_figure(cmap: CoverageMap, scene=None, layer: str | int = "best",
                    transmitter_names: list[str] | None = None, title: str | None = None):
    """The figure of one map layer: ``"best"`` (best-server path gain [dB]), a
    transmitter index (its path gain [dB]), ``"best_server"`` (which transmitter is
    strongest) or ``"sinr"`` [dB]. Cells without a path, masked cells and the background
    get distinct colours (named in the legend); buildings are outlines."""
    from matplotlib.colors import ListedColormap

    from raypath.simulator.io import figures

    n_tx = len(cmap.transmitters)
    names = transmitter_names or [f"tx {k}" for k in range(n_tx)]
    reached = np.any(np.isfinite(cmap.path_gain_db), axis=0)
    if layer == "best":
        values, label, what = np.max(cmap.path_gain_db, axis=0), "path gain [dB]", \
            "best-server path gain" if n_tx > 1 else "path gain"
    elif layer == "sinr":
        values, label, what = cmap.sinr_db, "SINR [dB]", "SINR of the best server"
    elif layer == "best_server":
        values, label, what = cmap.best_server.astype(float), "transmitter", "best server"
    else:
        k = int(layer)
        values, label, what = cmap.path_gain_db[k], "path gain [dB]", f"path gain of {names[k]}"
        reached = np.isfinite(values)
    mask = cmap.mask
    no_path = ~reached & ~mask
    shown = np.where(reached & ~mask & np.isfinite(values), values, np.nan)
    categories = [(no_path, figures.NO_PATH_COLOUR, "no path"),
                  (mask, figures.MASKED_COLOUR, "inside buildings (not computed)")]
    if layer == "sinr":
        unbounded = reached & ~mask & np.isposinf(values)
        if unbounded.any():
            categories.append((unbounded, figures.UNBOUNDED_COLOUR,
                               "no interferer (SINR unbounded)"))
    fig = figures.new_figure()
    ax = fig.subplots()
    finite = shown[np.isfinite(shown)]
    if layer == "best_server":
        cm, vmin, vmax = ListedColormap([f"C{k % 10}" for k in range(n_tx)]), -0.5, n_tx - 0.5
    else:
        vmax = float(finite.max()) if finite.size else 0.0
        vmin = max(float(finite.min()), vmax - DYNAMIC_RANGE_DB) if finite.size else -100.0
        if finite.size and finite.min() < vmin:
            label += f" ({DYNAMIC_RANGE_DB:g} dB range)"
        cm = "viridis"
    if len(cmap.grid.shape) == 2:
        x, y, c = cmap.grid.x, cmap.grid.y, cmap.grid.cell_m
        extent = (x[0] - c / 2, x[-1] + c / 2, y[0] - c / 2, y[-1] + c / 2)
        for cells, colour, _ in categories:
            ax.imshow(np.where(cells, 1.0, np.nan), origin="lower", extent=extent,
                      cmap=ListedColormap([colour]), vmin=0, vmax=1, interpolation="nearest")
        im = ax.imshow(np.ma.masked_invalid(shown), origin="lower", extent=extent, cmap=cm,
                       vmin=vmin, vmax=vmax, interpolation="nearest")
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
    else:
        p = cmap.grid.points
        for cells, colour, _ in categories:
            ax.scatter(p[cells, 0], p[cells, 1], c=colour, s=8)
        im = ax.scatter(p[:, 0], p[:, 1], c=np.ma.masked_invalid(shown), cmap=cm, vmin=vmin,
                        vmax=vmax, s=8)
    ax.set_facecolor(figures.BACKGROUND)
    if scene is not None:
        figures.draw_outlines(ax, figures.building_outlines(scene))
    ax.plot(cmap.transmitters[:, 0], cmap.transmitters[:, 1], "r^", markersize=9,
            markeredgecolor="k", zorder=4, label="transmitter" if n_tx == 1 else "transmitters")
    for k, t in enumerate(cmap.transmitters if n_tx > 1 else []):
        ax.annotate(names[k], t[:2], textcoords="offset points", xytext=(5, 5), fontsize=7,
                    zorder=5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    meta = cmap.metadata or {}
    scene_name = meta.get("scene") or (scene.name if scene is not None else "")
    height = cmap.grid.height_m
    orders = figures.orders_text(meta.get("solver"))
    ax.set_title(title or (f"{scene_name}: {what} at {figures.frequency_text(cmap.frequency_hz)}"
                           + (f", rx at {height:g} m" if height is not None else "")
                           + (f", {orders}" if orders else "")), fontsize=9)
    bar = figures.colorbar(fig, ax, im, label)
    if layer == "best_server":
        bar.set_ticks(range(n_tx))
        bar.set_ticklabels(names)
    figures.legend_patches(ax, [(colour, text) for _, colour, text in categories])
    return fig


def coverage_png_bytes(cmap: CoverageMap, scene=None, title: str | None = None,
                       layer: str | int = "best",
                       transmitter_names: list[str] | None = None) -> bytes:
    """PNG of one layer of the map (:func:`coverage_figure`)."""
    from raypath.simulator.io import figures

    return figures.png_bytes(coverage_figure(cmap, scene, layer, transmitter_names, title))


def write_coverage(cmap: CoverageMap, out_dir: Path, scene=None,
                   transmitter_names: list[str] | None = None) -> dict[str, Path]:
    """Write coverage.npz, coverage.png and summary.json into ``out_dir``; with several
    transmitters also coverage_tx<k>.png, best_server.png and sinr.png."""
    out_dir = Path(out_dir)
    files = {"npz": out_dir / "coverage.npz", "png": out_dir / "coverage.png",
             "json": out_dir / "summary.json"}
    write_atomic(files["npz"], coverage_npz_bytes(cmap))
    write_atomic(files["png"], coverage_png_bytes(cmap, scene,
                                                  transmitter_names=transmitter_names))
    if len(cmap.transmitters) > 1:
        layers = [*range(len(cmap.transmitters)), "best_server", "sinr"]
        for layer in layers:
            name = f"coverage_tx{layer}" if isinstance(layer, int) else str(layer)
            files[name] = out_dir / f"{name}.png"
            write_atomic(files[name], coverage_png_bytes(cmap, scene, layer=layer,
                                                         transmitter_names=transmitter_names))
    write_atomic(files["json"], json_bytes(summary(cmap)))
    return files
