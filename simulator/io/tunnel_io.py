"""Writers for tunnel results: paths JSON, received power along the axis, CIR, plot, mesh.

- ``paths.npz`` and ``paths.json``: the deterministic solver's schemas (written by
  :mod:`raypath.simulator.io.paths_io` from
  :meth:`raypath.simulator.tunnel.solver.TunnelPaths.to_pathset`; the JSON list is
  shortened past :data:`~raypath.simulator.io.paths_io.MAX_JSON_PATHS` paths).
- ``axis_power.csv``: columns ``distance_m`` (arc length along the tunnel axis
  from the transmitter's axial position to the receiver's [m], negative behind
  the transmitter) and ``path_gain_db`` (``10 log10 |sum a|^2`` [dB], ``nan``
  written as an empty field where no path reaches a receiver).
- ``cir.csv``: one row per path of one receiver: ``delay_s, a_re, a_im,
  gain_db, reflections``.
- a PNG with the axis power (and free space for reference) and the CIR.
- :func:`write_tunnel_mesh`: a facetted PLY of the walls (for mesh-based solvers).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from raypath.simulator.io.files import json_compatible, write_atomic

__all__ = ["axis_distance_m", "write_tunnel_results", "write_tunnel_mesh", "axis_csv_text",
           "cir_csv_text"]


def axis_distance_m(tunnel, tx, receivers) -> np.ndarray:
    """Arc length along the axis from the transmitter to each receiver [m] (M,)."""
    s_tx = tunnel.locate(np.asarray(tx, float)[None, :])["s"][0]
    return tunnel.locate(np.asarray(receivers, float))["s"] - s_tx


def _gain_db(gain: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(gain > 0, 10 * np.log10(np.where(gain > 0, gain, 1.0)), np.nan)


def axis_csv_text(distance_m: np.ndarray, gain_db: np.ndarray) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["distance_m", "path_gain_db"])
    for d, g in zip(distance_m, gain_db):
        w.writerow([f"{d:.6f}", "" if not np.isfinite(g) else f"{g:.6f}"])
    return buf.getvalue()


def cir_csv_text(paths, a: np.ndarray, rx_index: int) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["delay_s", "a_re", "a_im", "gain_db", "reflections"])
    for i in paths.for_receiver(rx_index):
        g = abs(a[i]) ** 2
        w.writerow([f"{paths.delay_s[i]:.12e}", f"{a[i].real:.9e}", f"{a[i].imag:.9e}",
                    f"{10 * np.log10(g):.6f}" if g > 0 else "", int(paths.num_interactions[i])])
    return buf.getvalue()


def write_tunnel_results(out_dir: str | Path, paths, frequency_hz: float, polarization: str,
                         cir_rx: int, metadata: dict | None = None) -> dict[str, Path]:
    """Write paths.npz (every path), paths.json (the path list, shortened past
    :data:`~raypath.simulator.io.paths_io.MAX_JSON_PATHS` paths), axis_power.csv, cir.csv
    and tunnel.png into ``out_dir``; returns the files by kind."""
    from raypath.simulator.io.paths_io import paths_npz_bytes, summarised_json

    out = Path(out_dir)
    ps = paths.to_pathset(frequency_hz, polarization, metadata)
    files = {"npz": out / "paths.npz", "paths": out / "paths.json",
             "axis": out / "axis_power.csv", "cir": out / "cir.csv", "plot": out / "tunnel.png"}
    write_atomic(files["npz"], paths_npz_bytes(ps))
    doc, _ = summarised_json(ps)
    write_atomic(files["paths"], (json.dumps(json_compatible(doc)) + "\n").encode())
    tot = np.zeros(paths.receivers.shape[0], dtype=np.complex128)
    np.add.at(tot, paths.rx, ps.a * np.exp(-2j * np.pi * frequency_hz * ps.delay_s))
    gain_db = _gain_db(np.abs(tot) ** 2)
    dist = axis_distance_m(paths.tunnel, paths.transmitters[0], paths.receivers)
    write_atomic(files["axis"], axis_csv_text(dist, gain_db).encode())
    write_atomic(files["cir"], cir_csv_text(paths, ps.a, cir_rx).encode())
    _plot(files["plot"], paths, ps.a, dist, gain_db, frequency_hz, polarization, cir_rx,
          (metadata or {}).get("name", ""))
    return files


PDP_RANGE_DB = 40.0
"""Dynamic range of the power-delay profile panel: paths weaker than the strongest by
more than this are left out of it."""


def tunnel_figure(paths, a, dist, gain_db, f, pol, cir_rx, name: str = ""):
    """Path gain along the axis [dB] against free space, and the power-delay profile of
    receiver ``cir_rx`` (paths within :data:`PDP_RANGE_DB` of the strongest), titled by
    its distance along the axis."""
    from raypath.physics.materials import SPEED_OF_LIGHT
    from raypath.simulator.io import figures

    fig = figures.new_figure(11.0, 4.2)
    ax = fig.subplots(1, 2)
    lam = SPEED_OF_LIGHT / f
    d_fs = np.linalg.norm(paths.receivers - paths.transmitters[0], axis=1)
    ax[0].plot(dist, gain_db, "-", lw=1, label=f"tunnel ({pol}-pol)")
    ax[0].plot(dist, 20 * np.log10(lam / (4 * np.pi * np.maximum(d_fs, 1e-9))), "--", lw=1,
               label="free space")
    ax[0].set_xlabel("distance along the axis [m]")
    ax[0].set_ylabel("path gain [dB]")
    ax[0].grid(True, alpha=0.3)
    ax[0].legend(fontsize=8)
    idx = paths.for_receiver(cir_rx)
    kept = 0
    if idx.size:
        g = 20 * np.log10(np.maximum(np.abs(a[idx]), 1e-300))
        floor = float(g.max()) - PDP_RANGE_DB
        strong = g >= floor
        kept = int(strong.sum())
        t_ns = paths.delay_s[idx][strong] * 1e9
        ax[1].vlines(t_ns, floor, g[strong], lw=0.8, color="C0")
        ax[1].plot(t_ns, g[strong], ".", color="C0", markersize=3)
        ax[1].set_ylim(floor, float(g.max()) + 3)
    else:
        ax[1].text(0.5, 0.5, "no path reaches this receiver", transform=ax[1].transAxes,
                   ha="center", va="center")
    ax[1].set_xlabel("delay [ns]")
    ax[1].set_ylabel("path power |a|^2 [dB]")
    ax[1].set_title(f"power-delay profile at {dist[cir_rx]:.0f} m ({kept} of {idx.size} paths "
                    f"within {PDP_RANGE_DB:g} dB)", fontsize=9)
    ax[1].grid(True, alpha=0.3)
    st = getattr(paths, "stats", {}) or {}
    launch = (f", up to {st['max_reflections']}R from {st['rays']:,} rays"
              if "rays" in st and "max_reflections" in st else "")
    tx = ", ".join(f"{c:g}" for c in paths.transmitters[0])
    fig.suptitle(f"{name + ': ' if name else ''}tx ({tx}) m, {figures.frequency_text(f)}, "
                 f"{pol} polarisation{launch}, {paths.num_paths:,} paths", fontsize=9)
    fig.tight_layout()
    return fig


def _plot(path: Path, paths, a, dist, gain_db, f, pol, cir_rx, name: str = "") -> None:
    from raypath.simulator.io import figures

    write_atomic(path, figures.png_bytes(tunnel_figure(paths, a, dist, gain_db, f, pol,
                                                       cir_rx, name)))


def write_tunnel_mesh(tunnel, path: str | Path, facets: int = 32,
                      max_angle_deg: float = 1.0) -> None:
    """Write a facetted mesh of the tunnel walls (PLY, normals into the air)."""
    import trimesh

    from raypath.visibility.tunnel_geometry import tunnel_mesh

    v, t, _, _ = tunnel_mesh(tunnel, facets, max_angle_deg)
    mesh = trimesh.Trimesh(v, t, process=False)
    write_atomic(Path(path), mesh.export(file_type="ply"))
