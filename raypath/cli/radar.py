"""``raypath radar SCENE``: an ultra-wideband radar moved along a track, B-scan PNG + npz.

Example::

    raypath radar radar_wall --track=-1.2,-0.15,1:1.2,-0.15,1 --step 0.05 --band 1e9:4e9 \\
        --points 1024 --move person:0,0.05,0 --out radar-out

Defaults come from the scene's ``radar:`` block (see ``simulator/io/wideband_io.py``),
then from the options. Writes ``bscan.npz`` and ``bscan.png``; with ``--move
NAME:DX,DY,DZ`` also the acquisition with that object moved (``moved.npz/png``) and
the background-subtracted B-scan (``difference.npz/png``: moved minus original).
Paths: 3 reflections, 2 transmissions, depth 5 (the first target-wall ghost),
graph pruning, exact multilayer walls, unless the order flags say otherwise.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from raypath.cli import options as opt
from raypath.cli.cir import (Oversampling, PulseOption, WindowOption, check_pulse, parse_band)
from raypath.cli.common import (Report, check_number, load_scene_cli, out_folder, parse_vector,
                                progress_bar, user_errors)
from raypath.cli.paths import make_solver
from raypath.simulator.errors import RaypathError

ORDER_KEYS = ("max_reflections", "max_transmissions", "max_diffractions", "max_depth",
              "surface_model", "pruning", "diffraction_model")
"""Order and model options a scene's radar block may set (the options still win)."""


def parse_track(text: str) -> tuple[list[float], list[float]]:
    """``"X0,Y0,Z0:X1,Y1,Z1"`` -> the two ends [m]."""
    parts = text.split(":")
    if len(parts) != 2:
        raise RaypathError(f"--track {text!r}: expected X0,Y0,Z0:X1,Y1,Z1 in metres")
    return parse_vector(parts[0], "--track"), parse_vector(parts[1], "--track")


def parse_move(text: str) -> tuple[str, list[float]]:
    """``"NAME:DX,DY,DZ"`` -> (object name, offset [m])."""
    name, sep, offset = text.rpartition(":")
    if not sep or not name:
        raise RaypathError(f"--move {text!r}: expected OBJECT:DX,DY,DZ (metres)")
    return name, parse_vector(offset, "--move")


def radar(
    scene: opt.SceneArg,
    track: Annotated[str | None, typer.Option(
        "--track", metavar="X0,Y0,Z0:X1,Y1,Z1",
        help="Radar track [m] (default: the scene's radar block).")] = None,
    step: Annotated[float | None, typer.Option("--step", help="Step along the track [m].")] = None,
    band: Annotated[str | None, typer.Option("--band", metavar="FMIN:FMAX",
                                             help="Band [Hz].")] = None,
    points: Annotated[int | None, typer.Option("--points", min=2,
                                               help="Frequencies K.")] = None,
    baseline: Annotated[float | None, typer.Option(
        "--baseline", help="Tx-rx separation along the track [m] (0: monostatic).")] = None,
    antenna: opt.Antenna = None,
    boresight: Annotated[str | None, typer.Option(
        "--boresight", metavar="X,Y,Z",
        help="Antenna pointing direction (default: the scene's, else 0,1,0).")] = None,
    pulse: PulseOption = "gaussian",
    window: WindowOption = "hann",
    oversampling: Oversampling = 1,
    move: Annotated[str | None, typer.Option(
        "--move", metavar="OBJECT:DX,DY,DZ",
        help="A second acquisition with that object moved [m], and the background-subtracted "
             "B-scan.")] = None,
    max_delay: Annotated[float | None, typer.Option(
        "--max-delay", help="Longest two-way delay shown in the PNGs [s] (default: from the "
                            "echoes; npz: all).")] = None,
    max_reflections: opt.MaxReflections = None,
    max_transmissions: opt.MaxTransmissions = None,
    max_diffractions: opt.MaxDiffractions = None,
    max_depth: opt.MaxDepth = None,
    lit_region: opt.LitRegion = opt.DEFAULTS["lit_region"],
    diffraction_model: opt.DiffractionModel = None,
    pruning: opt.Pruning = None,
    surface_model: opt.SurfaceModel = None,
    budget: opt.Budget = None,
    out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                      help="Output folder (created).")] = Path("radar-out"),
    as_json: opt.Json = False,
) -> None:
    """B-scan of a (quasi-)monostatic UWB radar along a track: bscan.npz, bscan.png."""
    import numpy as np

    from raypath.cli.antennas import antenna_option
    from raypath.simulator.io import figures
    from raypath.simulator.io.scenes import resolve_scene
    from raypath.simulator.io.wideband_io import radar_block, write_bscan
    from raypath.simulator.wideband import radar as rd

    report = Report("radar", as_json)
    given = {"max_reflections": max_reflections, "max_transmissions": max_transmissions,
             "max_diffractions": max_diffractions, "max_depth": max_depth,
             "surface_model": surface_model, "pruning": pruning,
             "diffraction_model": diffraction_model}
    with user_errors():
        check_pulse(pulse, window, oversampling)
        check_number(step, "--step", "m", 0.0, 1e4, low_open=True)
        check_number(baseline, "--baseline", "m", 0.0, 1e3)
        check_number(max_delay, "--max-delay", "s", 0.0, 1e-3, low_open=True)
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        moved = parse_move(move) if move else None
        folder = out_folder(out)
        loaded = load_scene_cli(scene, report)
        block = radar_block(loaded)
        orders = {k: (v if v is not None else block.get(k, opt.DEFAULTS[k]))
                  for k, v in given.items()}
        solver = make_solver(orders["max_reflections"], orders["max_transmissions"],
                             orders["max_depth"], orders["max_diffractions"], lit_region,
                             orders["diffraction_model"], orders["pruning"],
                             orders["surface_model"])
        solver.budget_s = budget
        if track is not None:
            start, end = parse_track(track)
        elif "track" in block:
            start, end = block["track"]
        else:
            raise RaypathError("give --track X0,Y0,Z0:X1,Y1,Z1 (the scene has no radar track)")
        step_m = float(step if step is not None else block.get("step_m", 0.05))
        lo_hi = block.get("band_hz", [1e9, 4e9])
        band_text = band if band is not None else f"{float(lo_hi[0])!r}:{float(lo_hi[1])!r}"
        freqs = parse_band(band_text, int(points if points is not None
                                          else block.get("points", 1024)))
        base_dir = resolve_scene(scene).parent if not scene.startswith("sionna:") else None
        ant = antenna_option(antenna if antenna is not None
                             else block.get("antenna", "tr38901"), base_dir)
        b = (parse_vector(boresight, "--boresight") if boresight is not None
             else [float(v) for v in block.get("boresight", [0.0, 1.0, 0.0])])
        positions = rd.track_positions(start, end, step_m)
        config = rd.Radar(np.asarray(freqs), antenna=ant, boresight=tuple(b),
                          baseline_m=float(baseline if baseline is not None
                                           else block.get("baseline_m", 0.0)),
                          pulse=pulse, window_name=window, oversampling=oversampling,
                          solver=solver)
        scenes = [("bscan", loaded)]
        if moved:
            scenes.append(("moved", rd.moved_scene(loaded, *moved)))
        scans = {}
        for stem, sc in scenes:
            with progress_bar(f"radar in {sc.name} ({stem})") as bar:
                scans[stem] = rd.acquire(sc, config, positions, progress=bar)
        report.facts(scans["bscan"].metadata)
        files = []
        setting = (f"{figures.band_text(freqs[0], freqs[-1])}, "
                   f"{figures.orders_text(solver.settings())}, {ant.label()} antenna")
        with report.stage("output"):
            try:
                for stem, scan in scans.items():
                    files += write_bscan(scan, folder, stem, f"B-scan of {loaded.name} ({stem}): "
                                                             f"{setting}", max_delay).values()
                if moved:
                    diff = rd.subtract(scans["moved"], scans["bscan"])
                    files += write_bscan(diff, folder, "difference",
                                         f"{loaded.name}: {moved[0]} moved by "
                                         f"({', '.join(f'{c:g}' for c in moved[1])}) m, "
                                         f"background subtracted", max_delay).values()
            except OSError as exc:
                raise RaypathError(f"--out {str(out)!r}: cannot write ({exc.strerror or exc})") \
                    from None
        report.files += [str(p) for p in files]
    report.warn_all(scans["bscan"].metadata["warnings"])
    if int(scans["bscan"].num_paths.max()) == 0:
        report.warn("no path at any radar position (inside an object, or orders too low?)")
    report.say(f"{len(positions)} positions, {len(freqs)} frequencies, paths per position "
               f"{int(scans['bscan'].num_paths.min())}-{int(scans['bscan'].num_paths.max())}; "
               f"wrote " + ", ".join(str(p) for p in files))
    report.finish(folder, scene=loaded.name, positions=len(positions), frequencies=len(freqs),
                  band_hz=[freqs[0], freqs[-1]], solver=solver.settings(),
                  paths_per_position=scans["bscan"].num_paths.tolist())
