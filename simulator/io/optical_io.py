"""Writers of optical impulse responses: h.csv, h.npz, summary.json, h.png, waveform.csv;
and the reader of a user pulse (CSV). Files are written atomically (temporary file,
then rename).

Conventions: ``h`` is in 1/s per watt of source power, times in seconds, powers in
watts; order 0 is the LOS term.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from raypath.simulator.errors import RaypathError
from raypath.simulator.io.files import json_compatible, write_atomic

if TYPE_CHECKING:
    from raypath.simulator.optical.response import ImpulseResponse


class PulseFileError(RaypathError, ValueError):
    """A pulse file that cannot be read."""


def pair_summary(res: ImpulseResponse, i: int, j: int) -> dict[str, Any]:
    """The per-pair quantities of summary.json for source i and receiver j."""
    return {
        "source": res.transmitter_names[i], "receiver": res.receiver_names[j],
        "power_by_order_w": res.power_w[i, j].tolist(),
        "stderr_by_order_w": res.power_stderr_w[i, j].tolist(),
        "total_power_w": float(res.power_w[i, j].sum()),
        "total_stderr_w": float(res.total_stderr_w[i, j]),
        "dc_gain": float(res.dc_gain[i, j]),
        "dc_gain_stderr": float(res.total_stderr_w[i, j] / res.source_power_w[i]),
        "dc_gain_by_order": (res.power_w[i, j] / res.source_power_w[i]).tolist(),
        "mean_delay_s": float(res.mean_delay_s[i, j]),
        "rms_delay_spread_s": float(res.rms_delay_spread_s[i, j]),
        "power_outside_grid_w": float(res.power_outside_grid_w[i, j].sum()),
    }


def zero_gain_warnings(pairs: list[dict[str, Any]]) -> list[str]:
    """A warning for each pair of :func:`pair_summary` that received no light."""
    return [f"{p['source']} -> {p['receiver']}: zero DC gain (the receiver sees no light: "
            f"outside the room, facing away, or beyond its field of view)"
            for p in pairs if p["dc_gain"] == 0]


def summary(res: ImpulseResponse, extra: dict[str, Any] | None = None,
            warnings: Sequence[str] = ()) -> dict[str, Any]:
    """summary.json: the quantities of pair (0, 0) at the top level, every pair in ``pairs``.

    Keys: ``power_by_order_w`` and ``stderr_by_order_w`` (lists indexed by bounce
    order, 0 = LOS) [W], ``mean_delay_s``, ``rms_delay_spread_s``, ``paths`` (per
    source for the emitter method, per receiver for the receiver method),
    ``seconds``, plus totals, DC gains (dimensionless, with their standard errors),
    ``segments``, ``segments_per_second`` and ``warnings`` (``warnings`` given, the
    estimator's, and pairs with zero DC gain).
    """
    pairs = [pair_summary(res, i, j) for i in range(len(res.transmitter_names))
             for j in range(len(res.receiver_names))]
    out: dict[str, Any] = dict(pairs[0])
    out.update({
        "method": res.method, "bounces": res.bounces, "bin_width_s": res.grid.bin_width_s,
        "n_bins": res.grid.n_bins, "t_max_s": res.grid.t_max_s, "paths": res.paths,
        "seconds": res.seconds, "segments": res.segments,
        "segments_per_second": res.segments / res.seconds if res.seconds > 0 else None,
        "sources": list(res.transmitter_names), "receivers": list(res.receiver_names),
        "pairs": pairs, "warnings": [*warnings, *res.warnings, *zero_gain_warnings(pairs)],
        "units": {"h": "1/s per W of source power", "power": "W", "time": "s"},
    })
    out["errors"] = res.errors()
    out.update({k: res.metadata[k] for k in ("plan", "timings_s") if k in res.metadata})
    if extra:
        out.update(extra)
    return json_compatible(out)


def h_csv_text(res: ImpulseResponse) -> str:
    """One row per (source, receiver, bin): bin start and centre [s], h per order and
    total [1/s per W], and the standard error of the total."""
    k = res.bounces
    head = (["source", "receiver", "t_start_s", "t_centre_s"]
            + [f"h_order{o}_per_s" for o in range(k + 1)] + ["h_total_per_s",
                                                              "h_total_stderr_per_s"])
    lines = [",".join(head)]
    t0 = res.grid.edges_s[:-1]
    tc = res.grid.centres_s
    for i, s in enumerate(res.transmitter_names):
        for j, r in enumerate(res.receiver_names):
            cols = np.column_stack([t0, tc, res.h[i, j].T, res.h_total[i, j],
                                    res.h_total_stderr[i, j]])
            for row in cols:
                lines.append(f"{s},{r}," + ",".join(f"{v:.10g}" for v in row))
    return "\n".join(lines) + "\n"


def h_npz_bytes(res: ImpulseResponse) -> bytes:
    """``t_s`` (n_bins,) bin centres, ``edges_s``, ``h``/``h_stderr`` (n_src, n_rx, K+1,
    n_bins), ``h_total``/``h_total_stderr`` (n_src, n_rx, n_bins) [1/s per W],
    ``power_w``/``power_stderr_w`` (n_src, n_rx, K+1) [W], names, ``method``, and the rest
    :func:`raypath.simulator.optical.batches.read_response_npz` needs to rebuild the response (positions, source powers, delay
    moments, power beyond the grid, path and segment counts, run time, warnings)."""
    buf = io.BytesIO()
    np.savez_compressed(
        buf, t_s=res.grid.centres_s, edges_s=res.grid.edges_s, h=res.h, h_stderr=res.h_stderr,
        h_total=res.h_total, h_total_stderr=res.h_total_stderr, power_w=res.power_w,
        power_stderr_w=res.power_stderr_w, total_stderr_w=res.total_stderr_w,
        mean_delay_s=res.mean_delay_s, rms_delay_spread_s=res.rms_delay_spread_s,
        sources=np.array(res.transmitter_names, dtype=str),
        receivers=np.array(res.receiver_names, dtype=str),
        method=res.method, bin_width_s=res.grid.bin_width_s,
        source_positions=res.transmitters, receiver_positions=res.receivers,
        source_power_w=res.source_power_w, delay_moments=res.delay_moments,
        power_outside_grid_w=res.power_outside_grid_w, paths=res.paths, segments=res.segments,
        shadow_segments=res.shadow_segments, seconds=res.seconds,
        warnings=np.array(res.warnings, dtype=str))
    return buf.getvalue()


MAX_PANELS = 16
"""Pairs drawn one panel each (a grid of sources x receivers); beyond, the first ones."""


def ir_figure(res: ImpulseResponse, title: str = "", max_orders: int = 6, scene: str = ""):
    """h(t) per bounce order and in total, one panel per (source, receiver) pair (a grid,
    up to :data:`MAX_PANELS`), linear axes in ns as Barry's figures; the LOS delay and
    power are marked in each panel."""
    from raypath.simulator.io import figures

    n_src, n_rx = res.h.shape[:2]
    pairs = [(i, j) for i in range(n_src) for j in range(n_rx)][:MAX_PANELS]
    cols = min(len(pairs), 4)
    rows = -(-len(pairs) // cols)
    fig = figures.new_figure(4.2 * cols if cols > 1 else 8.0, 3.2 * rows if cols > 1 else 4.5)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    t_ns = res.grid.centres_s * 1e9
    for ax, (i, j) in zip(axes, pairs):
        h = res.h[i, j]
        for k in range(1, min(res.bounces, max_orders) + 1):
            ax.plot(t_ns, h[k], lw=1.0, label=f"order {k} ({res.power_w[i, j, k]:.3g} W)")
        if res.bounces > max_orders:
            ax.plot(t_ns, h[max_orders + 1:].sum(axis=0), lw=1.0,
                    label=f"orders {max_orders + 1}-{res.bounces}")
        ax.plot(t_ns, h[1:].sum(axis=0), "k", lw=1.2, label="diffuse total")
        if res.power_w[i, j, 0] > 0:
            t_los = res.delay_moments[i, j, 0, 0] / res.power_w[i, j, 0] * 1e9
            ax.axvline(t_los, color="red", ls=":", lw=1.2,
                       label=f"LOS at {t_los:.2f} ns ({res.power_w[i, j, 0]:.3g} W)")
        else:
            ax.text(0.98, 0.95, "no LOS", transform=ax.transAxes, ha="right", va="top",
                    fontsize=7)
        ax.set_xlabel("t [ns]")
        ax.set_ylabel("h(t) [1/s]")
        ax.set_title(f"{res.transmitter_names[i]} -> {res.receiver_names[j]}", fontsize=9)
        nz = np.flatnonzero(h.sum(axis=0) > 0)
        if len(nz):
            ax.set_xlim(0, t_ns[min(len(t_ns) - 1, nz[-1] + 1)])
        ax.legend(fontsize=6 if cols > 1 else 8)
        ax.grid(alpha=0.3)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    shown = "" if len(pairs) == n_src * n_rx else f", first {len(pairs)} of {n_src * n_rx} pairs"
    fig.suptitle(title or f"{scene + ': ' if scene else ''}impulse responses ({res.method} "
                          f"side, {res.paths:,} paths, {res.bounces} bounces{shown})",
                 fontsize=10)
    fig.tight_layout()
    return fig


def plot_png_bytes(res: ImpulseResponse, title: str = "", max_orders: int = 6,
                   scene: str = "") -> bytes:
    """PNG of :func:`ir_figure`."""
    from raypath.simulator.io import figures

    return figures.png_bytes(ir_figure(res, title, max_orders, scene))


def read_pulse(path: Path) -> tuple[np.ndarray, float]:
    """A transmitted power waveform from CSV: columns ``t_s, power_w`` (uniform steps;
    a header line is allowed). Returns (samples [W], step [s])."""
    path = Path(path)
    if not path.is_file():
        raise PulseFileError(f"pulse file not found: {path}")
    try:
        data = np.genfromtxt(path, delimiter=",", comments="#", dtype=np.float64)
    except ValueError as exc:
        raise PulseFileError(f"cannot read pulse file {path}: {exc}") from None
    data = np.atleast_2d(data)
    if data.ndim != 2 or data.shape[1] != 2:
        raise PulseFileError(f"pulse file {path}: need two columns t_s, power_w")
    data = data[~np.isnan(data).all(axis=1)]
    if len(data) < 1 or not np.all(np.isfinite(data)):
        raise PulseFileError(f"pulse file {path}: empty, or non-numeric values")
    if len(data) == 1:
        return data[:, 1], math.nan
    steps = np.diff(data[:, 0])
    if np.any(steps <= 0) or np.ptp(steps) > 1e-6 * steps.mean():
        raise PulseFileError(f"pulse file {path}: times must increase in uniform steps")
    return data[:, 1], float(steps.mean())


def waveform_csv_text(y: np.ndarray, dt: float) -> str:
    lines = ["t_s,received_power_w"] + [f"{k * dt:.10g},{v:.10g}" for k, v in enumerate(y)]
    return "\n".join(lines) + "\n"


def write_ir(res: ImpulseResponse, out_dir: Path, *, extra: dict[str, Any] | None = None,
             png: bool = True, waveform: np.ndarray | None = None) -> dict[str, Path]:
    """Write h.csv, h.npz, summary.json (and h.png, waveform.csv) into ``out_dir``."""
    out_dir = Path(out_dir)
    files = {"csv": out_dir / "h.csv", "npz": out_dir / "h.npz",
             "summary": out_dir / "summary.json"}
    write_atomic(files["csv"], h_csv_text(res).encode())
    write_atomic(files["npz"], h_npz_bytes(res))
    if waveform is not None:
        files["waveform"] = out_dir / "waveform.csv"
        write_atomic(files["waveform"], waveform_csv_text(waveform, res.grid.bin_width_s).encode())
    if png:
        files["png"] = out_dir / "h.png"
        write_atomic(files["png"], plot_png_bytes(res, scene=str((extra or {}).get("scene", ""))))
    write_atomic(files["summary"], (json.dumps(summary(res, extra), indent=2) + "\n").encode())
    return files
