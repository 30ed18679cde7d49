"""Radar and wideband result writers (npz + PNG, written atomically) and the scene's radar block.

The ``radar:`` block of a scene file (all keys optional; command-line options win)::

    radar:
      track: [[x0, y0, z0], [x1, y1, z1]]   # [m]
      step_m: 0.05
      band_hz: [1.0e9, 4.0e9]
      points: 1024
      baseline_m: 0.0                       # 0: monostatic
      antenna: radar_horn_pattern.csv       # pattern table (simulator/io/antenna_table.py),
                                            # relative to the scene file; or a pattern name
      boresight: [0, 1, 0]
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from raypath.physics.antennas import PATTERNS, Antenna
from raypath.physics.keys import unknown_key_message
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.antenna_table import read_pattern_table
from raypath.simulator.io.files import json_compatible, write_atomic

RADAR_KEYS = ("track", "step_m", "band_hz", "points", "baseline_m", "antenna", "boresight",
              "max_reflections", "max_transmissions", "max_diffractions", "max_depth",
              "surface_model", "pruning", "diffraction_model")


def radar_block(scene) -> dict:
    """The scene's ``radar:`` block (empty if none), checked for unknown keys."""
    block = scene.extras.get("radar") or {}
    if not isinstance(block, dict):
        raise RaypathError("the scene's radar block must be a mapping")
    message = unknown_key_message(block, RADAR_KEYS, "the scene's radar block")
    if message:
        raise RaypathError(message)
    return block


def antenna_from_spec(spec: str | None, base_dir: Path | None) -> Antenna:
    """An antenna from a registered pattern name (V-polarised) or a CSV pattern table path."""
    if spec is None:
        return Antenna()
    if spec in PATTERNS.names():
        return Antenna(spec)
    path = Path(spec)
    if not path.is_absolute() and base_dir is not None and not path.is_file():
        path = base_dir / path
    if not path.is_file():
        raise RaypathError(f"antenna {spec!r}: neither a pattern ({', '.join(PATTERNS.names())}) "
                           f"nor a pattern table file")
    return Antenna(read_pattern_table(path))


def bscan_npz_bytes(scan) -> bytes:
    """``positions`` (N, 3) [m], ``track_m`` (N,), ``t_s`` (T,) [s], complex ``r`` (N, T),
    ``amplitude_db`` (N, T), ``frequency_hz`` (K,), complex ``H`` (N, K), ``num_paths`` (N,),
    ``metadata`` (JSON string)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, positions=scan.positions, track_m=scan.track_m, t_s=scan.t_s,
                        r=scan.r, amplitude_db=scan.amplitude_db(),
                        frequency_hz=scan.frequency_hz, H=scan.H, num_paths=scan.num_paths,
                        metadata=json.dumps(json_compatible(scan.metadata)))
    return buf.getvalue()


def echo_window_s(t_s: np.ndarray, amplitude_db: np.ndarray, dynamic_range_db: float) -> float:
    """The delay [s] up to which the echoes reach within ``dynamic_range_db`` of the peak,
    with a 20 % margin (the whole axis when nothing is above the floor)."""
    finite = np.isfinite(amplitude_db)
    if not finite.any():
        return float(t_s[-1])
    peak = float(amplitude_db[finite].max())
    strong = np.any(np.where(finite, amplitude_db, -np.inf) >= peak - dynamic_range_db, axis=0)
    last = float(t_s[np.flatnonzero(strong)[-1]]) if strong.any() else float(t_s[-1])
    return min(float(t_s[-1]), 1.2 * last + 2 * (t_s[1] - t_s[0] if len(t_s) > 1 else 0.0))


def bscan_figure(scan, title: str, dynamic_range_db: float = 50.0,
                 max_delay_s: float | None = None):
    """|r| [dB] over the position along the track [m] and the two-way delay [ns]; the delay
    axis ends where the echoes do (:func:`echo_window_s`) unless ``max_delay_s`` is given."""
    from raypath.simulator.io import figures

    amp = scan.amplitude_db()
    finite = amp[np.isfinite(amp)]
    vmax = float(finite.max()) if finite.size else 0.0
    window = max_delay_s if max_delay_s is not None else echo_window_s(scan.t_s, amp,
                                                                        dynamic_range_db)
    keep = scan.t_s <= window
    t_ns = scan.t_s * 1e9
    fig = figures.new_figure(7.0, 5.0)
    ax = fig.subplots()
    x = scan.track_m
    dx = x[1] - x[0] if len(x) > 1 else 1.0
    dt = t_ns[1] - t_ns[0]
    tt = t_ns[keep]
    im = ax.imshow(np.where(np.isfinite(amp), amp, vmax - dynamic_range_db)[:, keep].T,
                   origin="upper", aspect="auto", cmap="inferno",
                   vmin=vmax - dynamic_range_db, vmax=vmax, interpolation="nearest",
                   extent=(x[0] - dx / 2, x[-1] + dx / 2, tt[-1] + dt / 2, tt[0] - dt / 2))
    ax.set_xlabel("position along the track [m]")
    ax.set_ylabel("two-way delay [ns]")
    ax.set_title(title, fontsize=9)
    figures.colorbar(fig, ax, im, f"|r| [dB] ({dynamic_range_db:g} dB range)")
    return fig


def bscan_png_bytes(scan, title: str, dynamic_range_db: float = 50.0,
                    max_delay_s: float | None = None) -> bytes:
    """PNG of :func:`bscan_figure`."""
    from raypath.simulator.io import figures

    return figures.png_bytes(bscan_figure(scan, title, dynamic_range_db, max_delay_s))


def write_bscan(scan, out_dir: Path, stem: str, title: str,
                max_delay_s: float | None = None) -> dict[str, Path]:
    """``{stem}.npz`` and ``{stem}.png`` in ``out_dir``."""
    out_dir = Path(out_dir)
    files = {"npz": out_dir / f"{stem}.npz", "png": out_dir / f"{stem}.png"}
    write_atomic(files["npz"], bscan_npz_bytes(scan))
    write_atomic(files["png"], bscan_png_bytes(scan, title, max_delay_s=max_delay_s))
    return files


def channel_npz_bytes(channel) -> bytes:
    """Every array of a :class:`~raypath.simulator.wideband.channel.WidebandChannel`:
    ``frequency_hz`` (K,), complex ``H`` (n_rx, K), the path list ``rx``, ``delay_s``, ``a``
    (at ``center_frequency_hz``), ``transmitters`` (1, 3), ``receivers`` (n_rx, 3) [m],
    ``frequency_flat`` and ``warnings`` (JSON string)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, frequency_hz=channel.frequency_hz, H=channel.H,
                        center_frequency_hz=channel.center_frequency_hz, rx=channel.rx,
                        delay_s=channel.delay_s, a=channel.a,
                        frequency_flat=channel.frequency_flat,
                        transmitters=channel.transmitters, receivers=channel.receivers,
                        warnings=json.dumps(list(channel.warnings)))
    return buf.getvalue()


def cir_figure(channel, t_s, r, title: str = "", floor_db: float = 80.0,
               labels: list[str] | None = None):
    """|H| [dB] over the band [GHz] and |r| [dB] over the delay [ns] per receiver
    (``labels``, default ``rx 0``, ...); the delay axis shows the paths' delays (not the
    whole alias-free axis), |r| down to ``floor_db`` below its peak. With no path the
    band is still the frequency axis and the panels say so."""
    from raypath.simulator.io import figures

    fig = figures.new_figure(7.0, 6.0)
    ax1, ax2 = fig.subplots(2, 1)
    f_ghz = channel.frequency_hz / 1e9
    with np.errstate(divide="ignore"):
        h_db = 20 * np.log10(np.abs(channel.H))
        r_db = 20 * np.log10(np.abs(r))
    names = labels or [f"rx {i}" for i in range(len(channel.H))]
    for i in range(len(channel.H)):
        if np.any(np.isfinite(h_db[i])):
            ax1.plot(f_ghz, h_db[i], lw=0.8, label=names[i])
            ax2.plot(t_s * 1e9, r_db[i], lw=0.8, label=names[i])
    ax1.set_xlim(f_ghz[0], f_ghz[-1])
    finite = r_db[np.isfinite(r_db)]
    if finite.size:
        ax2.set_ylim(finite.max() - floor_db, finite.max() + 5)
    if len(channel.delay_s):      # show the delays of the paths, not the whole alias-free axis
        span = channel.frequency_hz[-1] - channel.frequency_hz[0]
        last = 1.3 * float(channel.delay_s.max()) + 20.0 / span
        ax2.set_xlim(0.0, 1e9 * min(float(t_s[-1]), last))
    else:
        for ax in (ax1, ax2):
            ax.text(0.5, 0.5, "no path reaches any receiver", transform=ax.transAxes,
                    ha="center", va="center")
        ax2.set_xlim(0.0, 1e9 * float(t_s[-1]))
    ax1.set_xlabel("frequency [GHz]")
    ax1.set_ylabel("|H| [dB]")
    ax2.set_xlabel("delay [ns]")
    ax2.set_ylabel("|r| [dB]")
    if 0 < len(channel.H) <= 8 and len(channel.delay_s):
        ax1.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def write_cir(channel, t_s, r, out_dir: Path, metadata: dict, title: str = "",
              labels: list[str] | None = None) -> dict[str, Path]:
    """``cfr.npz`` (``frequency_hz`` (K,), complex ``H`` (n_rx, K)), ``cir.npz`` (``t_s`` (T,),
    complex ``r`` (n_rx, T), the path list ``path_rx``, ``path_delay_s``, ``path_a``) and
    ``cir.png`` (:func:`cir_figure`)."""
    from raypath.simulator.io import figures

    out_dir = Path(out_dir)
    meta = json.dumps(json_compatible(metadata))
    files = {"cfr": out_dir / "cfr.npz", "cir": out_dir / "cir.npz", "png": out_dir / "cir.png"}
    buf = io.BytesIO()
    np.savez_compressed(buf, frequency_hz=channel.frequency_hz, H=channel.H, metadata=meta)
    write_atomic(files["cfr"], buf.getvalue())
    buf = io.BytesIO()
    np.savez_compressed(buf, t_s=t_s, r=r, path_rx=channel.rx, path_delay_s=channel.delay_s,
                        path_a=channel.a, center_frequency_hz=channel.center_frequency_hz,
                        metadata=meta)
    write_atomic(files["cir"], buf.getvalue())
    write_atomic(files["png"], figures.png_bytes(cir_figure(channel, t_s, r, title,
                                                            labels=labels)))
    return files
