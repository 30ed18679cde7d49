"""``raypath cir SCENE``: wideband channel frequency and impulse responses.

Example::

    raypath cir two_rooms --tx 2,2,1.5 --rx 4,1,1.5 --rx 8,2.5,1.5 --band 1e9:6e9 \\
        --points 4096 --pulse gaussian --max-reflections 2 --max-transmissions 1 --out cir-out

Traces the paths once (the order flags are those of ``raypath paths``) and
evaluates them at every frequency of the band (``raypath.simulator.wideband.channel``). Writes
``cfr.npz`` (``frequency_hz`` (K,), complex ``H`` (n_rx, K)), ``cir.npz`` (``t_s``
(T,), complex baseband ``r`` (n_rx, T), the path list ``path_rx``,
``path_delay_s``, ``path_a`` at the centre frequency) and ``cir.png``.
Isotropic V antennas unless ``--antenna`` names a pattern or a pattern table.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from raypath.cli.common import devices, load_scene_cli, parse_vector, progress_bar, user_errors
from raypath.simulator.errors import RaypathError

MaxReflections = Annotated[int, typer.Option(
    "--max-reflections", help="Most specular reflections per path.")]
MaxTransmissions = Annotated[int, typer.Option(
    "--max-transmissions", help="Most transmissions through faces per path.")]
MaxDepth = Annotated[int | None, typer.Option(
    "--max-depth", help="Most interactions in all (as Sionna's max_depth).")]
MaxDiffractions = Annotated[int, typer.Option(
    "--max-diffractions", help="Most edge diffractions per path (UTD).")]
LitRegion = Annotated[bool, typer.Option(
    "--lit-region/--no-lit-region",
    help="Diffracted paths outside the incident shadow too (Sionna's diffraction_lit_region).")]
DiffractionModel = Annotated[str, typer.Option(
    "--diffraction-model", help="luebbers (textbook lossy wedge), pec, or sionna.")]
Pruning = Annotated[str, typer.Option(
    "--pruning", help="Candidate generator: none (brute force), beam, graph.")]
SurfaceModelOption = Annotated[str, typer.Option(
    "--surface-model", help="sionna_slab (Sionna RT's single slab) or multilayer "
                            "(exact layer stack).")]
Band = Annotated[str, typer.Option("--band", help="FMIN:FMAX [Hz], e.g. 1e9:6e9.")]
Points = Annotated[int, typer.Option("--points", help="Number of frequencies K (uniform grid).")]
PulseOption = Annotated[str, typer.Option(
    "--pulse", help="Pulse spectrum: none, gaussian, monocycle, raised_cosine.")]
WindowOption = Annotated[str, typer.Option(
    "--window", help="Spectral window of the inverse FFT: rectangular, hann, hamming, blackman.")]
Oversampling = Annotated[int, typer.Option(
    "--oversampling", help="Zero-padding factor of the time axis.")]


def parse_band(text: str, points: int) -> list[float]:
    """``"1e9:6e9"`` and K -> the K uniform frequencies [Hz]; a RaypathError naming --band otherwise."""
    import numpy as np

    parts = text.split(":")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise RaypathError(f"--band {text!r}: expected FMIN:FMAX in hertz (e.g. 1e9:6e9)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise RaypathError(f"--band {text!r}: need 0 < FMIN < FMAX, finite, in hertz")
    from raypath.simulator.wideband.channel import MAX_FREQUENCIES

    if not 2 <= points <= MAX_FREQUENCIES:
        raise RaypathError(f"--points {points}: need 2 to {MAX_FREQUENCIES:,} frequencies")
    return np.linspace(lo, hi, points).tolist()


def make_solver(max_reflections: int, max_transmissions: int, max_depth: int | None,
                max_diffractions: int, lit_region: bool, diffraction_model: str, pruning: str,
                surface_model: str):
    """The PathSolver of the order flags (diffraction options only when diffractions are asked)."""
    from raypath.simulator.paths.solver import PathSolver

    extra = {}
    if max_diffractions:
        extra = {"max_num_diffractions": max_diffractions, "diffraction_lit_region": lit_region,
                 "diffraction_model": diffraction_model}
    return PathSolver(max_reflections, max_transmissions, max_depth, pruning=pruning,
                      surface_model=surface_model, **extra)


def check_pulse(pulse: str, window: str, oversampling: int) -> None:
    """A RaypathError naming the option for an unknown pulse or window or a bad oversampling."""
    from raypath.simulator.wideband import channel as wideband

    if pulse not in wideband.PULSES:
        raise RaypathError(f"--pulse {pulse!r}: use one of {', '.join(wideband.PULSES)}")
    if window not in ("rectangular", "hann", "hamming", "blackman"):
        raise RaypathError(f"--window {window!r}: use rectangular, hann, hamming or blackman")
    if not 1 <= oversampling <= 64:
        raise RaypathError(f"--oversampling {oversampling}: need 1 to 64")


def cir(
    scene: Annotated[str, typer.Argument(help="Scene file, shipped scene name, or sionna:NAME.")],
    tx: Annotated[str | None, typer.Option(
        "--tx", help="Transmitter X,Y,Z [m] (default: the scene's first transmitter).")] = None,
    rx: Annotated[list[str] | None, typer.Option(
        "--rx", help="Receiver X,Y,Z [m]; repeat for several (default: the scene's).")] = None,
    band: Band = "1e9:6e9",
    points: Points = 4096,
    pulse: PulseOption = "none",
    window: WindowOption = "hann",
    oversampling: Oversampling = 1,
    frequency_flat: Annotated[bool, typer.Option(
        "--frequency-flat", help="Path coefficients at the centre frequency only.")] = False,
    antenna: Annotated[str | None, typer.Option(
        "--antenna", help="Pattern name (iso, dipole, hw_dipole, tr38901) or a pattern table "
                          "CSV, at both ends (default iso).")] = None,
    max_reflections: MaxReflections = 3,
    max_transmissions: MaxTransmissions = 0,
    max_depth: MaxDepth = None,
    max_diffractions: MaxDiffractions = 0,
    lit_region: LitRegion = True,
    diffraction_model: DiffractionModel = "luebbers",
    pruning: Pruning = "beam",
    surface_model: SurfaceModelOption = "sionna_slab",
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("cir-out"),
) -> None:
    """Channel frequency response over a band and impulse response: cfr.npz, cir.npz, cir.png."""
    import numpy as np

    from raypath.simulator.wideband import channel as wideband
    from raypath.simulator.io.wideband_io import antenna_from_spec, write_cir
    from raypath.simulator.scene.devices import Receivers, Transmitter

    with user_errors():
        freqs = parse_band(band, points)
        check_pulse(pulse, window, oversampling)
        solver = make_solver(max_reflections, max_transmissions, max_depth, max_diffractions,
                             lit_region, diffraction_model, pruning, surface_model)
        ant = antenna_from_spec(antenna, None)
        points_rx = [parse_vector(r, "--rx") for r in (rx or [])]
        loaded = load_scene_cli(scene)
        tx_pos, points_rx = devices(loaded, tx, points_rx)
        rx_arr = np.asarray(points_rx, dtype=np.float64)
        with progress_bar(f"paths in {loaded.name}") as bar:
            if bar:
                bar("geometric stage", 0.0)
            geometry = solver.trace(loaded, tx_pos, rx_arr)
            if bar:
                bar("physical stage", 0.5)
            ch = wideband.channel(loaded, geometry, freqs,
                                  transmitter=Transmitter(tuple(tx_pos), antenna=ant),
                                  receivers=Receivers(rx_arr, antenna=ant),
                                  surface_model=solver.surface_model,
                                  frequency_flat=frequency_flat,
                                  diffraction_model=diffraction_model if max_diffractions
                                  else None)
            t_s, r = wideband.impulse_response(ch, pulse, window_name=window,
                                               oversampling=oversampling)
        meta = {"scene": loaded.name, "scene_hash": loaded.content_hash, "tx": tx_pos,
                "rx": rx_arr.tolist(), "solver": solver.settings(), "pulse": pulse,
                "window": window, "oversampling": oversampling,
                "frequency_flat": frequency_flat, "antenna": ant.describe(),
                "warnings": ch.warnings}
        try:
            files = write_cir(ch, t_s, r, out, meta)
        except OSError as exc:
            raise RaypathError(f"--out {str(out)!r}: cannot write ({exc.strerror or exc})") from None
    for w in ch.warnings:
        typer.echo(f"warning: {w}", err=True)
    typer.echo(f"{geometry.num_paths} paths to {len(rx_arr)} receivers, {len(freqs)} frequencies "
               f"{freqs[0]:.6g}-{freqs[-1]:.6g} Hz; wrote "
               + ", ".join(str(p) for p in files.values()))
