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

__all__ = ["axis_distance_m", "write_tunnel_results", "write_hybrid_results",
           "write_tunnel_mesh", "axis_csv_text", "cir_csv_text"]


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


MAX_SAVED_REFLECTIONS = 20_000_000
"""Most reflection entries (paths x reflection columns) written to paths.npz: beyond it
(an image-method run of hundreds of receivers at order 50 holds a million paths) the
path files hold the CIR receiver's paths only, and summary.json says so."""


def write_tunnel_results(out_dir: str | Path, paths, frequency_hz: float, polarization: str,
                         cir_rx: int, metadata: dict | None = None) -> dict[str, Path]:
    """Write paths.npz (every path, or the CIR receiver's past
    :data:`MAX_SAVED_REFLECTIONS`), paths.json (the path list, shortened past
    :data:`~raypath.simulator.io.paths_io.MAX_JSON_PATHS` paths), axis_power.csv, cir.csv
    and tunnel.png into ``out_dir``; returns the files by kind. ``paths`` is a
    :class:`~raypath.simulator.tunnel.results.TunnelPaths` or an image-method result
    (``materialise``)."""
    from raypath.simulator.io.paths_io import paths_npz_bytes, summarised_json

    out = Path(out_dir)
    files = {"npz": out / "paths.npz", "paths": out / "paths.json",
             "axis": out / "axis_power.csv", "cir": out / "cir.csv", "plot": out / "tunnel.png"}
    saved, cir_local = paths, cir_rx
    meta = dict(metadata or {})
    if hasattr(paths, "materialise"):
        k = int(paths.num_interactions.max(initial=0)) if paths.num_paths else 0
        if paths.num_paths * max(k, 1) > MAX_SAVED_REFLECTIONS:
            saved, cir_local = paths.materialise([cir_rx]), 0
            meta["saved_receivers"] = [int(cir_rx)]
            meta["saved_note"] = (f"{paths.num_paths} paths x {k} reflections exceed "
                                  f"{MAX_SAVED_REFLECTIONS:.0e}: the path files hold "
                                  f"receiver {cir_rx}'s paths only")
        else:
            saved = paths.materialise()
    ps = saved.to_pathset(frequency_hz, polarization, meta)
    write_atomic(files["npz"], paths_npz_bytes(ps))
    doc, _ = summarised_json(ps)
    write_atomic(files["paths"], (json.dumps(json_compatible(doc)) + "\n").encode())
    gain_db = _gain_db(paths.received_gain(frequency_hz, polarization))
    dist = axis_distance_m(paths.tunnel, paths.transmitters[0], paths.receivers)
    write_atomic(files["axis"], axis_csv_text(dist, gain_db).encode())
    write_atomic(files["cir"], cir_csv_text(saved, ps.a, cir_local).encode())
    idx = saved.for_receiver(cir_local)
    _plot(files["plot"], paths, dist, gain_db, frequency_hz, polarization, cir_rx,
          saved.delay_s[idx], ps.a[idx], meta.get("name", ""))
    return files


def write_hybrid_results(out_dir: str | Path, result, tunnel, tx, frequency_hz: float,
                         polarization: str, cir_rx: int, name: str = "") -> dict[str, Path]:
    """Files of a hybrid ray-mode run: axis_power.csv (with a ``method`` column),
    cir.csv (the CIR receiver's paths, or its modal arrivals: one row per mode at its
    group delay, ``reflections`` empty), modes.csv (per mode: dominant polarisation,
    attenuation [dB/m], group delay per metre [s/m], amplitude at the transition) and
    tunnel.png."""
    out = Path(out_dir)
    files = {"axis": out / "axis_power.csv", "cir": out / "cir.csv",
             "modes": out / "modes.csv", "plot": out / "tunnel.png"}
    gain_db = _gain_db(result.received_gain(frequency_hz, polarization))
    dist = result.distance_m
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["distance_m", "path_gain_db", "method"])
    for d, g, m in zip(dist, gain_db, result.method):
        w.writerow([f"{d:.6f}", "" if not np.isfinite(g) else f"{g:.6f}", m])
    write_atomic(files["axis"], buf.getvalue().encode())
    md = result.mode_delays(polarization)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["mode", "polarization", "attenuation_db_per_m", "group_delay_s_per_m",
                "amplitude_re", "amplitude_im"])
    for j, (p, att, gd, c) in enumerate(zip(md["polarization"], md["attenuation_db_per_m"],
                                            md["group_delay_s_per_m"], md["amplitude"])):
        w.writerow([j, p, f"{att:.9e}", f"{gd:.12e}", f"{c.real:.9e}", f"{c.imag:.9e}"])
    write_atomic(files["modes"], buf.getvalue().encode())
    delays, amps, refl = result.arrivals(cir_rx, polarization)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["delay_s", "a_re", "a_im", "gain_db", "reflections"])
    for t, a, r in zip(delays, amps, refl):
        g = abs(a) ** 2
        w.writerow([f"{t:.12e}", f"{a.real:.9e}", f"{a.imag:.9e}",
                    f"{10 * np.log10(g):.6f}" if g > 0 else "", "" if r < 0 else int(r)])
    write_atomic(files["cir"], buf.getvalue().encode())
    from raypath.simulator.io import figures

    fig = _figure(np.asarray(tx, float), result.receivers, dist, gain_db, frequency_hz,
                  polarization, cir_rx, delays, amps,
                  f"{name + ': ' if name else ''}hybrid: rays to {result.transition_m:.0f} m, "
                  f"{result.modes.beta.size} modes beyond", result.transition_m)
    write_atomic(files["plot"], figures.png_bytes(fig))
    return files


PDP_RANGE_DB = 40.0
"""Dynamic range of the power-delay profile panel: paths weaker than the strongest by
more than this are left out of it."""


def tunnel_figure(paths, a, dist, gain_db, f, pol, cir_rx, name: str = ""):
    """Path gain along the axis [dB] against free space, and the power-delay profile of
    receiver ``cir_rx`` (paths within :data:`PDP_RANGE_DB` of the strongest), titled by
    its distance along the axis."""
    idx = paths.for_receiver(cir_rx)
    return _figure(paths.transmitters[0], paths.receivers, dist, gain_db, f, pol, cir_rx,
                   paths.delay_s[idx], a[idx], _title(paths, name))


def _title(paths, name: str) -> str:
    st = getattr(paths, "stats", {}) or {}
    if st.get("method") == "image":
        how = f", image method up to {st['max_reflections']}R"
    elif "rays" in st and "max_reflections" in st:
        how = f", up to {st['max_reflections']}R from {st['rays']:,} rays"
    else:
        how = ""
    return f"{name + ': ' if name else ''}{how.lstrip(', ')}, {paths.num_paths:,} paths"


def _figure(tx, receivers, dist, gain_db, f, pol, cir_rx, delays, amps, title: str,
            transition_m: float | None = None):
    from raypath.physics.materials import SPEED_OF_LIGHT
    from raypath.simulator.io import figures

    fig = figures.new_figure(11.0, 4.2)
    ax = fig.subplots(1, 2)
    lam = SPEED_OF_LIGHT / f
    d_fs = np.linalg.norm(receivers - np.asarray(tx)[None, :], axis=1)
    ax[0].plot(dist, gain_db, "-", lw=1, label=f"tunnel ({pol}-pol)")
    ax[0].plot(dist, 20 * np.log10(lam / (4 * np.pi * np.maximum(d_fs, 1e-9))), "--", lw=1,
               label="free space")
    if transition_m is not None:
        ax[0].axvline(transition_m, color="0.5", lw=0.8, ls=":", label="rays | modes")
    ax[0].set_xlabel("distance along the axis [m]")
    ax[0].set_ylabel("path gain [dB]")
    ax[0].grid(True, alpha=0.3)
    ax[0].legend(fontsize=8)
    kept = 0
    if len(delays):
        g = 20 * np.log10(np.maximum(np.abs(amps), 1e-300))
        floor = float(g.max()) - PDP_RANGE_DB
        strong = g >= floor
        kept = int(strong.sum())
        t_ns = np.asarray(delays)[strong] * 1e9
        ax[1].vlines(t_ns, floor, g[strong], lw=0.8, color="C0")
        ax[1].plot(t_ns, g[strong], ".", color="C0", markersize=3)
        ax[1].set_ylim(floor, float(g.max()) + 3)
    else:
        ax[1].text(0.5, 0.5, "no path reaches this receiver", transform=ax[1].transAxes,
                   ha="center", va="center")
    ax[1].set_xlabel("delay [ns]")
    ax[1].set_ylabel("arrival power |a|^2 [dB]")
    ax[1].set_title(f"power-delay profile at {dist[cir_rx]:.0f} m ({kept} of {len(delays)} "
                    f"arrivals within {PDP_RANGE_DB:g} dB)", fontsize=9)
    ax[1].grid(True, alpha=0.3)
    txs = ", ".join(f"{c:g}" for c in tx)
    fig.suptitle(f"tx ({txs}) m, {figures.frequency_text(f)}, {pol} polarisation; {title}",
                 fontsize=9)
    fig.tight_layout()
    return fig


def _plot(path: Path, paths, dist, gain_db, f, pol, cir_rx, delays, amps,
          name: str = "") -> None:
    from raypath.simulator.io import figures

    write_atomic(path, figures.png_bytes(_figure(paths.transmitters[0], paths.receivers, dist,
                                                 gain_db, f, pol, cir_rx, delays, amps,
                                                 _title(paths, name))))


def write_tunnel_mesh(tunnel, path: str | Path, facets: int = 32,
                      max_angle_deg: float = 1.0) -> None:
    """Write a facetted mesh of the tunnel walls (PLY, normals into the air)."""
    import trimesh

    from raypath.visibility.tunnel_geometry import tunnel_mesh

    v, t, _, _ = tunnel_mesh(tunnel, facets, max_angle_deg)
    mesh = trimesh.Trimesh(v, t, process=False)
    write_atomic(Path(path), mesh.export(file_type="ply"))
