"""Writers of coverage maps: coverage.npz, coverage.png (footprint, colour bar, transmitters)
and summary.json. Files are written atomically (temporary file, then rename)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from raypath.simulator.io.files import json_bytes, json_compatible, write_atomic

if TYPE_CHECKING:
    from raypath.simulator.coverage.result import CoverageMap


def coverage_npz_bytes(cmap: CoverageMap) -> bytes:
    """``path_gain_db`` (ny, nx) of the best server (or (n_tx, ny, nx) per transmitter as
    ``path_gain_db_per_tx``), ``x`` (nx,), ``y`` (ny,) [m], ``mask``, ``num_paths``,
    ``strongest`` with ``path_types``, ``best_server``, ``sinr_db``, ``rx_power_dbm`` and
    ``metadata`` (JSON string)."""
    best = np.max(cmap.path_gain_db, axis=0)
    buf = io.BytesIO()
    np.savez_compressed(
        buf, path_gain_db=best, path_gain_db_per_tx=cmap.path_gain_db,
        rx_power_dbm=np.max(cmap.rx_power_dbm, axis=0), x=cmap.grid.x, y=cmap.grid.y,
        points=cmap.grid.points, mask=cmap.mask, num_paths=cmap.num_paths,
        strongest=cmap.strongest, path_types=np.array(cmap.path_types, dtype=str),
        best_server=cmap.best_server, sinr_db=cmap.sinr_db, transmitters=cmap.transmitters,
        frequency_hz=cmap.frequency_hz, metadata=json.dumps(json_compatible(cmap.metadata)))
    return buf.getvalue()


def summary(cmap: CoverageMap) -> dict:
    """JSON summary: grid, statistics of the best-server path gain, run metadata
    (strict JSON: non-finite numbers, such as an absent noise floor, are null)."""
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
    }
    return json_compatible(out)


def footprint_polygons(scene, z_above: float) -> list[np.ndarray]:
    """Top-view (x, y) triangles of upward faces above ``z_above`` (roofs: building outlines)."""
    faces = scene.faces
    tri_normal = faces.normal[faces.triangle_face]
    corners = scene.corners
    up = (tri_normal[:, 2] > 0.5) & (corners[:, :, 2].min(axis=1) > z_above)
    return [c[:, :2] for c in corners[up]]


def coverage_png_bytes(cmap: CoverageMap, scene=None, title: str | None = None) -> bytes:
    """PNG of the best-server path gain with a dB colour bar, footprint and transmitters."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    best = np.max(cmap.path_gain_db, axis=0)
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    finite = best[np.isfinite(best)]
    vmax = float(finite.max()) if finite.size else 0.0
    vmin = max(float(finite.min()), vmax - 80.0) if finite.size else -100.0
    shown = np.ma.masked_invalid(np.where(cmap.mask, np.nan, best))
    if len(cmap.grid.shape) == 2:
        x, y, c = cmap.grid.x, cmap.grid.y, cmap.grid.cell_m
        im = ax.imshow(shown, origin="lower", extent=(x[0] - c / 2, x[-1] + c / 2,
                                                      y[0] - c / 2, y[-1] + c / 2),
                       cmap="viridis", vmin=vmin, vmax=vmax, interpolation="nearest")
    else:
        p = cmap.grid.points
        im = ax.scatter(p[:, 0], p[:, 1], c=shown, cmap="viridis", vmin=vmin, vmax=vmax, s=8)
    if scene is not None:
        z0 = scene.bounds[0, 2] + 1e-6 * scene.scale
        polys = footprint_polygons(scene, z0)
        if polys:
            ax.add_collection(PolyCollection(polys, facecolor="0.85", edgecolor="0.4",
                                             linewidth=0.2, zorder=2))
    ax.plot(cmap.transmitters[:, 0], cmap.transmitters[:, 1], "r^", markersize=9,
            markeredgecolor="k", zorder=3, label="transmitter")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_title(title or f"path gain at {cmap.frequency_hz / 1e9:g} GHz")
    fig.colorbar(im, ax=ax, label="path gain [dB]", shrink=0.85)
    ax.legend(loc="upper right", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def write_coverage(cmap: CoverageMap, out_dir: Path, scene=None) -> dict[str, Path]:
    """Write coverage.npz, coverage.png and summary.json into ``out_dir``."""
    out_dir = Path(out_dir)
    files = {"npz": out_dir / "coverage.npz", "png": out_dir / "coverage.png",
             "json": out_dir / "summary.json"}
    write_atomic(files["npz"], coverage_npz_bytes(cmap))
    write_atomic(files["png"], coverage_png_bytes(cmap, scene))
    write_atomic(files["json"], json_bytes(summary(cmap)))
    return files
