"""``raypath cir SCENE``: wideband channel frequency and impulse responses.

Example::

    raypath cir two_rooms --tx 2,2,1.5 --rx 4,1,1.5 --rx 8,2.5,1.5 --band 1GHz:6GHz \\
        --points 4096 --pulse gaussian --max-reflections 2 --max-transmissions 1 --out cir-out

Traces the paths once (the order options are those of ``raypath paths``) and
evaluates them at every frequency of the band (:mod:`raypath.simulator.wideband.channel`).
Writes ``cfr.npz`` (``frequency_hz`` (K,), complex ``H`` (n_rx, K)), ``cir.npz`` (``t_s``
(T,), complex baseband ``r`` (n_rx, T), the path list ``path_rx``, ``path_delay_s``,
``path_a`` at the centre frequency), ``cir.png`` and ``summary.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from raypath.cli import options as opt
from raypath.cli.common import (Report, check_number, load_scene_cli, out_folder, parse_frequency,
                                progress_bar, user_errors)
from raypath.cli.devices import receivers, transmitters
from raypath.cli.paths import make_solver
from raypath.simulator.errors import RaypathError
from raypath.simulator.scene.checks import device_warnings, no_path_warnings

Band = Annotated[str, typer.Option(
    "--band", metavar="FMIN:FMAX", help="Band [Hz], e.g. 1e9:6e9 or 1GHz:6GHz.")]
Points = Annotated[int, typer.Option("--points", min=2,
                                     help="Number of frequencies K of the uniform grid.")]
PulseOption = Annotated[str, typer.Option(
    "--pulse", metavar="none|gaussian|monocycle|raised_cosine", help="Pulse spectrum.")]
WindowOption = Annotated[str, typer.Option(
    "--window", metavar="rectangular|hann|hamming|blackman",
    help="Spectral window of the inverse FFT.")]
Oversampling = Annotated[int, typer.Option(
    "--oversampling", min=1, max=64, help="Zero-padding factor of the time axis [1-64].")]


def parse_band(text: str, points: int) -> list[float]:
    """``"1e9:6e9"`` (or ``1GHz:6GHz``) and K -> the K uniform frequencies [Hz]."""
    import numpy as np

    from raypath.simulator.wideband.channel import MAX_FREQUENCIES

    parts = text.split(":")
    if len(parts) != 2:
        raise RaypathError(f"--band {text!r}: expected FMIN:FMAX in hertz (e.g. 1e9:6e9)")
    lo, hi = (parse_frequency(p, "--band") for p in parts)
    if not lo < hi:
        raise RaypathError(f"--band {text!r}: need FMIN < FMAX [Hz]")
    if not 2 <= points <= MAX_FREQUENCIES:
        raise RaypathError(f"--points {points}: need 2 to {MAX_FREQUENCIES:,} frequencies")
    return np.linspace(lo, hi, points).tolist()


def check_pulse(pulse: str, window: str, oversampling: int) -> None:
    """A RaypathError naming the option for an unknown pulse or window or a bad oversampling."""
    from raypath.simulator.wideband import channel as wideband

    opt.check_choice(pulse, tuple(wideband.PULSES), "--pulse")
    opt.check_choice(window, ("rectangular", "hann", "hamming", "blackman"), "--window")
    if not 1 <= oversampling <= 64:
        raise RaypathError(f"--oversampling {oversampling}: need 1 to 64")


def cir(
    scene: opt.SceneArg,
    tx: opt.Tx = None,
    rx: opt.Rx = None,
    rx_file: opt.RxFile = None,
    rx_line: opt.RxLine = None,
    rx_grid: opt.RxGrid = None,
    band: Band = "1e9:6e9",
    points: Points = 4096,
    pulse: PulseOption = "none",
    window: WindowOption = "hann",
    oversampling: Oversampling = 1,
    frequency_flat: Annotated[bool, typer.Option(
        "--frequency-flat", help="Path coefficients at the centre frequency only.")] = False,
    antenna: opt.Antenna = None,
    max_reflections: opt.MaxReflections = opt.DEFAULTS["max_reflections"],
    max_transmissions: opt.MaxTransmissions = opt.DEFAULTS["max_transmissions"],
    max_diffractions: opt.MaxDiffractions = opt.DEFAULTS["max_diffractions"],
    max_depth: opt.MaxDepth = opt.DEFAULTS["max_depth"],
    lit_region: opt.LitRegion = opt.DEFAULTS["lit_region"],
    diffraction_model: opt.DiffractionModel = opt.DEFAULTS["diffraction_model"],
    pruning: opt.Pruning = opt.DEFAULTS["pruning"],
    surface_model: opt.SurfaceModel = opt.DEFAULTS["surface_model"],
    budget: opt.Budget = None,
    out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                      help="Output folder (created).")] = Path("cir-out"),
    as_json: opt.Json = False,
) -> None:
    """Channel frequency response over a band and impulse response: cfr.npz, cir.npz, cir.png."""
    import numpy as np

    from raypath.cli.antennas import antenna_option
    from raypath.simulator.io import figures
    from raypath.simulator.io.wideband_io import write_cir
    from raypath.simulator.scene.devices import Receivers, Transmitter
    from raypath.simulator.wideband import channel as wideband

    report = Report("cir", as_json)
    with user_errors():
        freqs = parse_band(band, points)
        check_pulse(pulse, window, oversampling)
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        solver = make_solver(max_reflections, max_transmissions, max_depth, max_diffractions,
                             lit_region, diffraction_model, pruning, surface_model)
        solver.budget_s = budget
        ant = antenna_option(antenna, None)
        folder = out_folder(out)
        loaded = load_scene_cli(scene, report)
        tx_pos, tx_label = transmitters(loaded, tx)
        rx_arr, labels = receivers(loaded, rx, rx_file, rx_line, rx_grid)
        report.warn_all(device_warnings(loaded, tx_pos, "transmitter", tx_label))
        report.warn_all(device_warnings(loaded, rx_arr, "receiver", labels))
        with progress_bar(f"paths in {loaded.name}") as bar:
            bar("geometric stage", 0.0)
            geometry = solver.trace(loaded, tx_pos[0], rx_arr)
            bar("physical stage", 0.5)
            ch = wideband.channel(loaded, geometry, freqs,
                                  transmitter=Transmitter(tuple(tx_pos[0]), antenna=ant),
                                  receivers=Receivers(rx_arr, antenna=ant),
                                  surface_model=solver.surface_model,
                                  frequency_flat=frequency_flat,
                                  diffraction_model=diffraction_model if max_diffractions
                                  else None)
            t_s, r = wideband.impulse_response(ch, pulse, window_name=window,
                                               oversampling=oversampling)
            bar("done", 1.0)
        report.warn_all(ch.warnings)
        report.warn_all(no_path_warnings(geometry.rx, labels, len(rx_arr)))
        meta = {"scene": loaded.name, "scene_hash": loaded.content_hash,
                "tx": tx_pos[0].tolist(), "rx": rx_arr.tolist(), "solver": solver.settings(),
                "pruning_used": geometry.stats.get("pruning"), "pulse": pulse, "window": window, "oversampling": oversampling,
                "frequency_flat": frequency_flat, "antenna": ant.describe(),
                "warnings": ch.warnings}
        report.facts(ch.metadata)
        output = report.stage("output")
        try:
            title = (f"{loaded.name}: {tx_label[0]} -> {len(labels)} receiver(s), "
                     f"{figures.band_text(freqs[0], freqs[-1])}, "
                     f"{figures.orders_text(solver.settings())}, {ant.label()} antennas")
            with output:
                files = write_cir(ch, t_s, r, folder, meta, title=title, labels=labels)
        except OSError as exc:
            raise RaypathError(f"--out {str(out)!r}: cannot write ({exc.strerror or exc})") \
                from None
        report.files += [str(p) for p in files.values()]
    report.say(f"{geometry.num_paths} paths to {len(rx_arr)} receivers, {len(freqs)} frequencies "
               f"{freqs[0]:.6g}-{freqs[-1]:.6g} Hz; wrote "
               + ", ".join(str(p) for p in files.values()))
    power = np.abs(ch.H) ** 2
    report.finish(folder, scene=loaded.name, band_hz=[freqs[0], freqs[-1]], frequencies=len(freqs),
                  paths=geometry.num_paths,
                  receivers=[{"receiver": lab, "paths": int(np.sum(geometry.rx == k)),
                              "mean_path_gain_db": (float(10 * np.log10(power[k].mean()))
                                                    if power[k].mean() > 0 else None)}
                             for k, lab in enumerate(labels)])
