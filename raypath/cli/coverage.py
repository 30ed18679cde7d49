"""``raypath coverage SCENE``: a deterministic path-gain map written as npz, PNG and JSON.

Writes ``coverage.npz``, ``coverage.png`` (the best server's path gain) and
``summary.json``; with several ``--tx`` also ``coverage_tx<k>.png`` per transmitter,
``best_server.png`` and ``sinr.png``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from raypath.cli import options as opt
from raypath.cli.common import (Report, check_number, load_scene_cli, out_folder, parse_frequency,
                                parse_part, parse_vector, progress_bar, user_errors)
from raypath.cli.devices import transmitters
from raypath.simulator.errors import RaypathError

CELL_AVERAGES = ("points", "adaptive", "area")


def _tile_rows(grid, tile: str, cell_average: str):
    if cell_average != "points":
        raise RaypathError(f"--tile: only points cell averaging splits into bands of rows "
                           f"(got --cell-average {cell_average}; the adaptive and area methods "
                           f"split their work across --workers instead)")
    _, _, start, stop = parse_part(tile, "--tile", grid.shape[0], "rows of the grid")
    return grid.rows(start, stop)


def coverage(
        scene: opt.SceneArg,
        tx: opt.TxList = None,
        frequency: opt.Frequency = "3.5e9",
        height: Annotated[float, typer.Option(
            "--height", help="Height of the receiver plane [m].")] = 1.5,
        cell: Annotated[float, typer.Option("--cell", help="Cell size [m].")] = 1.0,
        bounds: Annotated[str | None, typer.Option(
            "--bounds", metavar="XMIN,YMIN,XMAX,YMAX",
            help="Map rectangle [m] (default: the scene's footprint).")] = None,
        max_reflections: opt.MaxReflections = opt.DEFAULTS["max_reflections"],
        max_transmissions: opt.MaxTransmissions = opt.DEFAULTS["max_transmissions"],
        max_diffractions: opt.MaxDiffractions = opt.DEFAULTS["max_diffractions"],
        max_depth: opt.MaxDepth = opt.DEFAULTS["max_depth"],
        lit_region: opt.LitRegion = opt.DEFAULTS["lit_region"],
        diffraction_model: opt.DiffractionModel = opt.DEFAULTS["diffraction_model"],
        pruning: opt.Pruning = opt.DEFAULTS["pruning"],
        surface_model: opt.SurfaceModel = opt.DEFAULTS["surface_model"],
        cell_average: Annotated[str, typer.Option(
            "--cell-average", metavar="points|adaptive|area",
            help="points: k x k points per cell; adaptive: cell corners, refined with k x k "
                 "points where a path's shadow or footprint boundary crosses the cell; area: "
                 "exact area average from each path's lit region on the plane.")] = "points",
        sub_samples: Annotated[int, typer.Option(
            "--sub-samples", min=1, max=16, help="k: points per cell side [1-16].")] = 1,
        coherent: Annotated[bool, typer.Option(
            "--coherent", help="Coherent sum of the path fields (points only).")] = False,
        tx_power_dbm: Annotated[float, typer.Option(
            "--tx-power-dbm", help="Transmit power [dBm] (received power and SINR).")] = 0.0,
        workers: opt.Workers = 1,
        tile: Annotated[str | None, typer.Option(
            "--tile", metavar="K/N", help="Compute only band K of N (0-based) of the grid's "
                                          "rows: one tile of a map split across batch "
                                          "workers (points cell averaging).")] = None,
        budget: opt.Budget = None,
        out: Annotated[Path, typer.Option(
            "--out", metavar="DIR", help="Output folder (created).")] = Path("coverage-out"),
        as_json: opt.Json = False,
) -> None:
    """Compute a coverage map of SCENE: coverage.npz, coverage.png, summary.json."""

    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.io.coverage_io import summary, write_coverage

    report = Report("coverage", as_json)
    with user_errors():
        f = parse_frequency(frequency)
        opt.check_models(diffraction_model, pruning, surface_model)
        opt.check_choice(cell_average, CELL_AVERAGES, "--cell-average")
        check_number(height, "--height", "m", -1e6, 1e6)
        check_number(cell, "--cell", "m", 0.0, 1e5, low_open=True)
        check_number(tx_power_dbm, "--tx-power-dbm", "dBm", -200.0, 200.0)
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        box = parse_vector(bounds, "--bounds", 4, "XMIN,YMIN,XMAX,YMAX [m]") if bounds else None
        folder = out_folder(out)
        loaded = load_scene_cli(scene, report)
        txs, names = transmitters(loaded, tx, many=True)
        if box is None:
            lo, hi = loaded.bounds
            box = [lo[0], lo[1], hi[0], hi[1]]
        grid = plane_grid(box, height, cell)
        if tile is not None:
            grid = _tile_rows(grid, tile, cell_average)
        solver = CoverageSolver(max_num_reflections=max_reflections,
                                max_num_transmissions=max_transmissions, max_depth=max_depth,
                                pruning=pruning, surface_model=surface_model,
                                sub_samples=sub_samples, coherent=coherent,
                                cell_average=cell_average, workers=workers,
                                tx_power_dbm=tx_power_dbm,
                                max_num_diffractions=max_diffractions,
                                diffraction_lit_region=lit_region,
                                diffraction_model=diffraction_model, budget_s=budget)
        with progress_bar(f"coverage of {loaded.name}") as bar:
            cmap = solver(loaded, txs, grid, f, progress=lambda x: bar("solving", x),
                          transmitter_names=names)
        report.facts(cmap.metadata)
        with report.stage("output"):
            files = write_coverage(cmap, folder, loaded, transmitter_names=names)
        report.files += [str(p) for p in files.values() if p.name != "summary.json"]
    s = summary(cmap)
    report.warn_all(s.pop("warnings"))
    gain = s["path_gain_db"]
    report.say(f"{s['cells']} cells ({grid.shape[1]} x {grid.shape[0]}), "
               f"{s['cells_with_signal']} with signal, {s['masked_cells']} masked, "
               f"{cmap.metadata['seconds']:.2f} s")
    if gain:
        report.say(f"path gain \\[dB]: min {gain['min']:.1f}  median {gain['median']:.1f}  "
                   f"max {gain['max']:.1f}")
    report.say("wrote " + ", ".join(str(p) for p in files.values()))
    report.data.update(s)
    report.finish(folder, transmitter_names=names)
