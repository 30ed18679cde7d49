"""``raypath wall``: reflection and transmission coefficients of a layered wall.

Example::

    raypath wall --layer itu_plasterboard:0.013 --layer itu_brick:0.1 \\
        --layer itu_plasterboard:0.013 --frequency 3.5GHz --angle 0 --angle 45 --out wall-out

Layers are listed from the front face (the side the wave comes from) to the back
face, as ``MATERIAL:THICKNESS_M``; vacuum is on both sides. The coefficients are
those of :func:`raypath.physics.multilayer.stack_coefficients` (exact multilayer model,
Sionna RT's (s, p) bases, ``T`` referred to a straight free-space path through
the wall, so a wall of vacuum gives ``T = 1``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from raypath.cli import options as opt
from raypath.cli.common import Report, fail, out_console, out_folder, parse_frequency
from raypath.physics.materials import (LayerStack, MaterialParameterError, UnknownMaterialError,
                                       get_material)
from raypath.simulator.errors import RaypathError

_COEFFICIENTS = ("R_TE", "R_TM", "T_TE", "T_TM")


class WallInputError(ValueError):
    """Bad command-line input for ``raypath wall``."""


def parse_layer(spec: str) -> tuple:
    """``"itu_brick:0.1"`` -> ``(material, 0.1)``; raises WallInputError or material errors."""
    name, sep, thickness_text = spec.rpartition(":")
    if not sep or not name:
        raise WallInputError(f"--layer {spec!r}: expected MATERIAL:THICKNESS_M, "
                             f"e.g. itu_brick:0.1")
    try:
        thickness = float(thickness_text)
    except ValueError:
        raise WallInputError(f"--layer {spec!r}: thickness {thickness_text!r} is not a number "
                             f"(metres)") from None
    if not math.isfinite(thickness) or thickness < 0.0:
        raise WallInputError(f"--layer {spec!r}: thickness must be a finite value >= 0 m, "
                             f"got {thickness_text}")
    return get_material(name), thickness


def _validate(frequencies: list[float], angles: list[float]) -> None:
    for f in frequencies:
        if not (math.isfinite(f) and f > 0.0):
            raise WallInputError(f"--frequency {f:g}: must be a positive, finite frequency in Hz")
    for a in angles:
        if not (math.isfinite(a) and 0.0 <= a <= 90.0):
            raise WallInputError(f"--angle {a:g}: must lie in [0, 90] degrees from the normal")


def _db(x: complex) -> float | None:
    """20 log10 |x| [dB]; None (JSON null) when |x| is 0 (an underflowed transmission)."""
    magnitude = abs(x)
    return 20.0 * math.log10(magnitude) if magnitude > 0.0 else None


def wall_records(stack: LayerStack, frequencies_hz: list[float],
                 angles_deg: list[float]) -> list[dict]:
    """One record per (frequency, angle), frequency-major, as ``--json`` prints them."""
    from raypath.physics.multilayer import stack_coefficients

    f = np.asarray(frequencies_hz, dtype=np.float64)[:, None]
    theta = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))[None, :]
    c = stack_coefficients(stack, f, theta)
    records = []
    for i, fi in enumerate(frequencies_hz):
        for k, ak in enumerate(angles_deg):
            rec: dict = {"frequency_hz": float(fi), "angle_deg": float(ak)}
            for name, values in zip(_COEFFICIENTS, c):
                z = complex(values[i, k])
                rec[name] = [z.real, z.imag]
                rec[f"{name}_db"] = _db(z)
            records.append(rec)
    return records


def _print_table(stack: LayerStack, records: list[dict]) -> None:
    layers = " / ".join(f"{m.name} {t:g} m" for m, t in stack.layers)
    table = Table(title=f"wall: {layers}", title_justify="left",
                  caption="vacuum on both sides; Sionna RT (s, p) bases; T referred to the "
                          "free-space path through the wall", caption_justify="left")
    for col in ("f \\[Hz]", "θ \\[deg]", "coeff.", "complex", "|·| \\[dB]",
                "phase \\[deg]"):
        table.add_column(col, justify="right", no_wrap=True)
    for rec in records:
        for n, name in enumerate(_COEFFICIENTS):
            re, im = rec[name]
            db = rec[f"{name}_db"]
            table.add_row(f"{rec['frequency_hz']:.6g}" if n == 0 else "",
                          f"{rec['angle_deg']:g}" if n == 0 else "", name,
                          f"{re:+.5f}{im:+.5f}j",
                          "-inf" if db is None else f"{db:.3f}",
                          f"{math.degrees(math.atan2(im, re)):+.2f}",
                          end_section=n == len(_COEFFICIENTS) - 1)
    out_console.print(table)


def _write_plot(path: Path, stack: LayerStack, records: list[dict],
                frequencies_hz: list[float], angles_deg: list[float]) -> None:
    from raypath.simulator.io import figures
    from raypath.simulator.io.files import write_atomic

    by_freq = len(frequencies_hz) > 1
    x_values = frequencies_hz if by_freq else angles_deg
    series = angles_deg if by_freq else frequencies_hz
    fig = figures.new_figure(11, 4.2)
    axes = fig.subplots(1, 2, sharex=True)
    for s in series:
        rows = sorted((r for r in records
                       if (r["angle_deg"] if by_freq else r["frequency_hz"]) == s),
                      key=lambda r: r["frequency_hz"] if by_freq else r["angle_deg"])
        x = np.array([r["frequency_hz"] / 1e9 if by_freq else r["angle_deg"] for r in rows])
        label = f"{s:g}°" if by_freq else f"{s / 1e9:g} GHz"
        for ax, kind in zip(axes, ("R", "T")):
            for pol, style in (("TE", "-"), ("TM", "--")):
                y = np.array([np.nan if r[f"{kind}_{pol}_db"] is None else r[f"{kind}_{pol}_db"]
                              for r in rows])
                ax.plot(x, y, style, marker="o" if len(x) < 20 else None, markersize=3,
                        label=f"{pol} {label}")
    for ax, kind in zip(axes, ("|R|", "|T|")):
        ax.set_xlabel("frequency [GHz]" if by_freq else "angle of incidence [deg]")
        ax.set_ylabel(f"{kind} [dB]")
        ax.grid(True, alpha=0.3)
        if by_freq and min(x_values) > 0 and max(x_values) / min(x_values) > 50:
            ax.set_xscale("log")
    axes[1].legend(fontsize=7, ncol=2)
    fig.suptitle("reflection and transmission of " + " / ".join(
        f"{m.name} {t:g} m" for m, t in stack.layers) + " (vacuum on both sides)", fontsize=9)
    fig.tight_layout()
    write_atomic(path, figures.png_bytes(fig))


def wall(
    layer: Annotated[list[str] | None, typer.Option(
        "--layer", metavar="MATERIAL:THICKNESS_M",
        help="A layer, e.g. itu_brick:0.1 [m], front to back; repeat for each layer.")] = None,
    frequency: Annotated[list[str] | None, typer.Option(
        "--frequency", metavar="HZ",
        help="Frequency [Hz] (SI suffixes accepted: 3.5GHz); repeat for several.")] = None,
    angle: Annotated[list[float] | None, typer.Option(
        "--angle", help="Angle of incidence from the normal [deg], in [0, 90]; repeat for "
                        "several. Default 0.")] = None,
    out: opt.Out = None,
    as_json: opt.Json = False,
) -> None:
    """TE/TM reflection and transmission coefficients of a layered wall in vacuum.

    Prints R_TE, R_TM, T_TE, T_TM (complex, magnitude in dB, phase) for every
    frequency and angle; Sionna RT's polarisation bases (a metal gives
    R_TE = -1, R_TM = +1); T is referred to a straight free-space path through
    the wall (a vacuum wall gives T = 1). With --out, writes wall.png and summary.json.
    """
    report = Report("wall", as_json)
    try:
        if not layer:
            raise WallInputError("give at least one --layer MATERIAL:THICKNESS_M")
        if not frequency:
            raise WallInputError("give at least one --frequency in Hz")
        freqs = [parse_frequency(f) for f in frequency]
        angles = list(angle) if angle else [0.0]
        _validate(freqs, angles)
        stack = LayerStack(name="wall",
                           layers=tuple(parse_layer(s) for s in layer))
        records = wall_records(stack, freqs, angles)
        folder = out_folder(out) if out is not None else None
    except (WallInputError, UnknownMaterialError, MaterialParameterError, RaypathError) as exc:
        raise fail(str(exc)) from None
    report.warn_all(stack.validity_warnings(np.asarray(freqs, dtype=np.float64)))
    if not as_json:
        _print_table(stack, records)
    if folder is not None:
        path = folder / "wall.png"
        try:
            _write_plot(path, stack, records, freqs, angles)
        except OSError as exc:
            raise fail(f"--out {str(out)!r}: cannot write the plot ({exc.strerror or exc})") \
                from None
        report.files.append(str(path))
        report.say(f"wrote {path}")
    report.finish(folder, layers=[[m.name, t] for m, t in stack.layers], coefficients=records)
