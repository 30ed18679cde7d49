"""``raypath ir``: Monte-Carlo impulse response h(t) of an indoor optical-wireless channel.

Example::

    raypath ir barry1993_a --method receiver --paths 200000 --bounces 10 \\
        --bin-width 0.2e-9 --seed 1 --out ir-out

Sources and receivers come from the scene's ``optical:`` block unless ``--source`` /
``--receiver`` are given (each a YAML/JSON mapping with the same keys, e.g.
``--source "{position: [2.5, 2.5, 3], direction: [0, 0, -1], lambertian_order: 1}"``
and ``--receiver "{position: [0.5, 1, 0], normal: [0, 0, 1], area_m2: 1e-4,
fov_deg: 85}"``); repeat them for several (SIMO/MIMO). Writes ``h.csv``, ``h.npz``,
``summary.json`` and ``h.png`` (and ``waveform.csv`` with ``--pulse``) into ``--out``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from raypath.cli.common import load_scene_cli, out_console, progress_bar, user_errors


def _mapping(text: str, what: str) -> dict[str, Any]:
    import yaml

    from raypath.simulator.optical.setup import OpticalError

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise OpticalError(f"{what} {text!r} is not a YAML/JSON mapping: "
                           f"{' '.join(str(exc).split())}") from None
    if not isinstance(value, dict):
        raise OpticalError(f"{what} {text!r} must be a mapping such as "
                           "\"{position: [x, y, z], ...}\"")
    return value


def ir(scene: str = typer.Argument(..., help="Scene file, shipped scene name, or sionna:NAME."),
       source: list[str] = typer.Option(None, "--source",
                                        help="Source mapping (position, direction, "
                                             "lambertian_order, power_w); repeatable."),
       receiver: list[str] = typer.Option(None, "--receiver",
                                          help="Receiver mapping (position, normal, area_m2, "
                                               "fov_deg, filter_gain, concentrator, "
                                               "concentrator_index, surface); repeatable."),
       method: str = typer.Option("receiver", "--method", help="emitter | receiver"),
       paths: int = typer.Option(100_000, "--paths", min=1,
                                 help="Paths per source (emitter) or per receiver (receiver)."),
       bounces: int = typer.Option(10, "--bounces", min=0, max=10_000,
                                   help="Bounce budget K: orders 0..K."),
       bin_width: float = typer.Option(0.2e-9, "--bin-width", help="Histogram bin width [s]."),
       t_max: float | None = typer.Option(None, "--t-max",
                                          help="End of the time grid [s] (default: long enough "
                                               "for every path of K bounces)."),
       seed: int | None = typer.Option(None, "--seed", help="Seed (numpy SeedSequence)."),
       roulette: bool = typer.Option(True, "--roulette/--no-roulette",
                                     help="Russian roulette on the reflectance (else weights "
                                          "decay and every path runs K bounces)."),
       default_reflectance: float | None = typer.Option(
           None, "--default-reflectance", help="Lambertian reflectance of objects without one."),
       pulse: Path | None = typer.Option(None, "--pulse",
                                         help="CSV t_s,power_w of the transmitted pulse: writes "
                                              "the received waveform (pair 0, 0)."),
       png: bool = typer.Option(True, "--png/--no-png", help="Write h.png (needs matplotlib)."),
       out: Path = typer.Option(Path("ir-out"), "--out", help="Output folder."),
) -> None:
    """Compute the impulse response h(t) per bounce order of SCENE's optical links."""
    import importlib.util

    from raypath.simulator.io.optical_io import read_pulse, summary, write_ir
    from raypath.simulator.optical.setup import (OpticalError, make_grid, parse_receiver,
                                                 parse_source, prepare, scene_devices)
    from raypath.simulator.optical.response import convolve_pulse
    from raypath.simulator.optical.montecarlo import impulse_response

    with user_errors():
        if method not in ("emitter", "receiver"):
            raise OpticalError(f"--method {method!r}: use emitter or receiver")
        pulse_data = read_pulse(pulse) if pulse is not None else None
        loaded = load_scene_cli(scene)
        sources, receivers = scene_devices(loaded)
        if source:
            sources = [parse_source(_mapping(s, "--source"), k) for k, s in enumerate(source)]
        if receiver:
            receivers = [parse_receiver(_mapping(r, "--receiver"), k)
                         for k, r in enumerate(receiver)]
        opt = prepare(loaded, sources, receivers, default_reflectance=default_reflectance)
        grid = make_grid(loaded, sources, receivers, bin_width, bounces, t_max,
                         n_pairs=opt.n_pairs)
        with progress_bar(f"{method}-side paths") as bar:
            progress = None
            if bar is not None:
                def progress(fraction: float, rel_err: float) -> None:
                    bar(f"rel. std. error {100 * rel_err:.2f}%", fraction)
            res = impulse_response(opt, method, paths, bounces, grid, seed=seed,
                                   russian_roulette=roulette, progress=progress)
        waveform = None
        if pulse_data is not None:
            samples, step = pulse_data
            waveform = convolve_pulse(res.h_total[0, 0], grid.bin_width_s, samples,
                                      None if step != step else step)
        make_png = png and importlib.util.find_spec("matplotlib") is not None
        files = write_ir(res, out, png=make_png, waveform=waveform,
                         extra={"scene": loaded.name, "seed": seed, "russian_roulette": roulette})
    s = summary(res)
    out_console.print(f"{method} side: {res.paths:,} paths, {res.segments:,} segments in "
                      f"{res.seconds:.2f} s ({res.segments / max(res.seconds, 1e-9):.3g} "
                      f"segments/s)")
    for p in s["pairs"]:
        out_console.print(f"{p['source']} -> {p['receiver']}: DC gain {p['dc_gain']:.4g} "
                          f"(+- {p['total_stderr_w']:.2g} W), mean delay "
                          f"{p['mean_delay_s'] * 1e9:.3f} ns, RMS delay spread "
                          f"{p['rms_delay_spread_s'] * 1e9:.3f} ns", highlight=False)
        orders = ", ".join(f"{k}: {v:.4g} +- {e:.2g}" for k, (v, e) in enumerate(
            zip(p["power_by_order_w"], p["stderr_by_order_w"])))
        out_console.print(f"  power by order [W] {orders}", highlight=False)
    for w in res.warnings:
        out_console.print(f"[yellow]warning:[/] {w}", highlight=False)
    if png and "png" not in files:
        out_console.print("[yellow]warning:[/] matplotlib is not installed (pip install matplotlib): "
                          "no h.png", highlight=False)
    out_console.print("wrote " + ", ".join(str(p) for p in files.values()))
