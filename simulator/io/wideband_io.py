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
from raypath.simulator.errors import RaypathError
from raypath.simulator.io.antenna_table import read_pattern_table
from raypath.simulator.io.files import json_compatible, write_atomic

RADAR_KEYS = ("track", "step_m", "band_hz", "points", "baseline_m", "antenna", "boresight")


def radar_block(scene) -> dict:
    """The scene's ``radar:`` block (empty if none), checked for unknown keys."""
    block = scene.extras.get("radar") or {}
    if not isinstance(block, dict):
        raise RaypathError("the scene's radar block must be a mapping")
    unknown = sorted(set(block) - set(RADAR_KEYS))
    if unknown:
        raise RaypathError(f"unknown keys in the scene's radar block: {unknown}; "
                           f"known: {', '.join(RADAR_KEYS)}")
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


def bscan_png_bytes(scan, title: str, dynamic_range_db: float = 60.0,
                    max_delay_s: float | None = None) -> bytes:
    """PNG of the B-scan: |r| [dB] over distance along the track [m] and delay [ns]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    amp = scan.amplitude_db()
    finite = amp[np.isfinite(amp)]
    vmax = float(finite.max()) if finite.size else 0.0
    t_ns = scan.t_s * 1e9
    keep = slice(None) if max_delay_s is None else scan.t_s <= max_delay_s
    fig, ax = plt.subplots(figsize=(7, 5), dpi=110)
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
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="|r| [dB]")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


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


def write_cir(channel, t_s, r, out_dir: Path, metadata: dict) -> dict[str, Path]:
    """``cfr.npz`` (``frequency_hz`` (K,), complex ``H`` (n_rx, K)), ``cir.npz`` (``t_s`` (T,),
    complex ``r`` (n_rx, T), the path list ``path_rx``, ``path_delay_s``, ``path_a``) and
    ``cir.png`` (|H| [dB] and |r| [dB] per receiver)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), dpi=110)
    with np.errstate(divide="ignore"):
        h_db = 20 * np.log10(np.abs(channel.H))
        r_db = 20 * np.log10(np.abs(r))
    for i in range(len(channel.H)):
        ax1.plot(channel.frequency_hz / 1e9, h_db[i], lw=0.8, label=f"rx {i}")
        ax2.plot(t_s * 1e9, r_db[i], lw=0.8, label=f"rx {i}")
    finite = r_db[np.isfinite(r_db)]
    if finite.size:
        ax2.set_ylim(finite.max() - 80, finite.max() + 5)
    if len(channel.delay_s):      # show the delays of the paths, not the whole alias-free axis
        span = channel.frequency_hz[-1] - channel.frequency_hz[0]
        last = 1.3 * float(channel.delay_s.max()) + 20.0 / span
        ax2.set_xlim(0.0, 1e9 * min(float(t_s[-1]), last))
    ax1.set_xlabel("frequency [GHz]")
    ax1.set_ylabel("|H| [dB]")
    ax2.set_xlabel("delay [ns]")
    ax2.set_ylabel("|r| [dB]")
    if len(channel.H) <= 8:
        ax1.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(files["png"], buf.getvalue())
    return files
