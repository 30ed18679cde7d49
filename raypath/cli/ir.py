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
from typing import Annotated, Any

import typer

from raypath.cli import options as opt
from raypath.cli.common import (Report, check_number, load_scene_cli, out_folder, parse_part,
                                progress_bar, user_errors)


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


def _batch_share(batch: str, paths: int, seed: int | None) -> tuple[int, list[int] | None]:
    """Paths and seed of batch K of N (``"K/N"``) of a run of ``paths`` paths."""
    k, n, start, stop = parse_part(batch, "--batch", paths, "paths")
    return stop - start, (None if seed is None else [seed, k, n])


def ir(scene: opt.SceneArg,
       source: Annotated[list[str] | None, typer.Option(
           "--source", metavar="MAPPING",
           help="Source mapping (position [m], direction, lambertian_order, power_w [W]); "
                "repeatable (default: the scene's optical sources).")] = None,
       receiver: Annotated[list[str] | None, typer.Option(
           "--receiver", metavar="MAPPING",
           help="Receiver mapping (position [m], normal, area_m2 [m^2], fov_deg [deg], "
                "filter_gain, concentrator, concentrator_index, surface); repeatable (default: "
                "the scene's optical receivers).")] = None,
       method: Annotated[str, typer.Option("--method", metavar="emitter|receiver",
                                           help="Trace from the emitters or the "
                                                "receivers.")] = "receiver",
       paths: Annotated[int, typer.Option(
           "--paths", min=1, max=10**10,
           help="Paths per source (emitter) or per receiver (receiver) [1-1e10].")] = 100_000,
       bounces: Annotated[int, typer.Option("--bounces", min=0, max=1000,
                                            help="Bounce budget K: orders 0..K "
                                                 "[0-1000].")] = 10,
       bin_width: Annotated[float, typer.Option("--bin-width",
                                                help="Histogram bin width [s].")] = 0.2e-9,
       t_max: Annotated[float | None, typer.Option(
           "--t-max", help="End of the time grid [s] (default: long enough for every path of "
                           "K bounces).")] = None,
       seed: Annotated[int | None, typer.Option("--seed",
                                                help="Seed (numpy SeedSequence).")] = None,
       roulette: Annotated[bool, typer.Option(
           "--roulette/--no-roulette", help="Russian roulette on the reflectance (else weights "
                                            "decay and every path runs K bounces).")] = True,
       default_reflectance: Annotated[float | None, typer.Option(
           "--default-reflectance",
           help="Lambertian reflectance [0-1] of objects without one.")] = None,
       pulse: Annotated[Path | None, typer.Option(
           "--pulse", metavar="CSV", help="t_s,power_w [s, W] of the transmitted pulse: writes "
                                          "the received waveform of pair (0, 0).")] = None,
       png: Annotated[bool, typer.Option("--png/--no-png", help="Write h.png.")] = True,
       batch: Annotated[str | None, typer.Option(
           "--batch", metavar="K/N", help="Trace only batch K of N (0-based) of the paths, with "
                                          "the seed sequence [seed, K, N]: one part of a run "
                                          "split across batch workers.")] = None,
       budget: opt.Budget = None,
       out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                         help="Output folder (created).")] = Path("ir-out"),
       as_json: opt.Json = False,
       ) -> None:
    """Compute the impulse response h(t) per bounce order of SCENE's optical links."""
    import dataclasses
    import importlib.util

    from raypath.simulator.io.optical_io import read_pulse, summary, write_ir
    from raypath.simulator.optical.montecarlo import impulse_response
    from raypath.simulator.optical.response import convolve_pulse
    from raypath.simulator.plan import Stages, build_structures, plan_optical
    from raypath.simulator.optical.setup import (OpticalError, device_warnings, make_grid,
                                                 parse_receiver, parse_source, prepare,
                                                 scene_devices)

    report = Report("ir", as_json)
    with user_errors():
        if method not in ("emitter", "receiver"):
            raise OpticalError(f"--method {method!r}: use emitter or receiver")
        check_number(bin_width, "--bin-width", "s", 0.0, 1e-3, low_open=True)
        check_number(t_max, "--t-max", "s", 0.0, 1.0, low_open=True)
        check_number(default_reflectance, "--default-reflectance", "1", 0.0, 1.0)
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        pulse_data = read_pulse(pulse) if pulse is not None else None
        if batch is not None:
            if pulse is not None:
                raise OpticalError("--batch: a run split in batches has no waveform; drop "
                                   "--pulse")
            paths, seed = _batch_share(batch, paths, seed)
        folder = out_folder(out)
        loaded = load_scene_cli(scene, report)
        sources, receivers = scene_devices(loaded)
        if source:
            sources = [parse_source(_mapping(s, "--source"), k) for k, s in enumerate(source)]
        if receiver:
            receivers = [parse_receiver(_mapping(r, "--receiver"), k)
                         for k, r in enumerate(receiver)]
        report.warn_all(device_warnings(loaded, sources, receivers))
        stages = Stages()
        with stages("plan"):
            plan = plan_optical(method, bounces)
        build_structures(loaded, plan, stages)
        optical = prepare(loaded, sources, receivers, default_reflectance=default_reflectance)
        grid = make_grid(loaded, sources, receivers, bin_width, bounces, t_max,
                         n_pairs=optical.n_pairs)
        with progress_bar(f"{method}-side paths") as bar:
            def progress(fraction: float, rel_err: float) -> None:
                bar(f"rel. std. error {100 * rel_err:.2f}%", fraction)

            with stages("geometric_and_physical"):
                res = impulse_response(optical, method, paths, bounces, grid, seed=seed,
                                       russian_roulette=roulette, progress=progress,
                                       budget_s=budget)
        res = dataclasses.replace(res, metadata={"plan": plan.as_dict(),
                                                 "timings_s": stages.as_dict()})
        waveform = None
        if pulse_data is not None:
            samples, step = pulse_data
            waveform = convolve_pulse(res.h_total[0, 0], grid.bin_width_s, samples,
                                      None if step != step else step)
        make_png = png and importlib.util.find_spec("matplotlib") is not None
        report.facts({**res.metadata, "errors": res.errors()})
        with report.stage("output"):
            files = write_ir(res, folder, png=make_png, waveform=waveform,
                             extra={"scene": loaded.name, "seed": seed,
                                    "russian_roulette": roulette})
        report.files += [str(p) for p in files.values() if p.name != "summary.json"]
    s = summary(res, {"scene": loaded.name, "seed": seed, "russian_roulette": roulette})
    report.warn_all(s["warnings"])
    report.say(f"{method} side: {res.paths:,} paths, {res.segments:,} segments in "
               f"{res.seconds:.2f} s ({res.segments / max(res.seconds, 1e-9):.3g} "
               f"segments/s)")
    for p in s["pairs"]:
        report.say(f"{p['source']} -> {p['receiver']}: DC gain {p['dc_gain']:.4g} "
                   f"+- {p['dc_gain_stderr']:.2g} (received {p['total_power_w']:.4g} W), "
                   f"mean delay {p['mean_delay_s'] * 1e9:.3f} ns, RMS delay spread "
                   f"{p['rms_delay_spread_s'] * 1e9:.3f} ns")
        orders = ", ".join(f"{k}: {v:.4g} +- {e:.2g}" for k, (v, e) in enumerate(
            zip(p["power_by_order_w"], p["stderr_by_order_w"])))
        report.say(f"  power by order \\[W] {orders}")
    if png and "png" not in files:
        report.warn("matplotlib is not installed (pip install matplotlib): no h.png")
    report.say("wrote " + ", ".join(str(p) for p in files.values()))
    report.data.update(s)
    report.finish(folder)
