"""``raypath coverage``: a deterministic path-gain map written as npz, PNG and JSON."""

from __future__ import annotations

from pathlib import Path

import typer

from raypath.cli.common import load_scene_cli, out_console, parse_vector, progress_bar, user_errors


def coverage(
        scene: str = typer.Argument(..., help="Scene file, shipped scene name, or sionna:NAME."),
        tx: list[str] = typer.Option(..., "--tx", help="Transmitter X,Y,Z [m]; repeat for several."),
        frequency: float = typer.Option(..., "--frequency", help="Frequency [Hz]."),
        height: float = typer.Option(1.5, "--height", help="Height of the receiver plane [m]."),
        cell: float = typer.Option(1.0, "--cell", help="Cell size [m]."),
        bounds: str | None = typer.Option(None, "--bounds",
                                          help="XMIN,YMIN,XMAX,YMAX [m] (default: the scene's)."),
        max_reflections: int = typer.Option(3, "--max-reflections", min=0),
        max_diffractions: int = typer.Option(0, "--max-diffractions", min=0),
        max_transmissions: int = typer.Option(0, "--max-transmissions", min=0),
        max_depth: int | None = typer.Option(None, "--max-depth", min=0,
                                             help="Most interactions in all (Sionna's max_depth)."),
        sub_samples: int = typer.Option(1, "--sub-samples", min=1, max=16,
                                        help="k: average each cell over k x k points."),
        coherent: bool = typer.Option(False, "--coherent", help="Coherent sum of path fields."),
        tx_power_dbm: float = typer.Option(0.0, "--tx-power-dbm", help="Transmit power [dBm]."),
        cell_average: str = typer.Option(
            "points", "--cell-average",
            help="points: k x k points per cell | adaptive: cell corners, refined with k x k "
                 "points only where a path's shadow or footprint boundary crosses the cell | "
                 "area: exact area average from each path's lit region on the grid plane "
                 "(lit fractions, no receiver rays; k x k points only next to the "
                 "transmitter)."),
        workers: int = typer.Option(1, "--workers", min=1, help="Processes for the tiles."),
        lit_region: bool = typer.Option(
            True, "--lit-region/--no-lit-region",
            help="Diffracted paths outside the incident shadow too (Sionna's "
                 "diffraction_lit_region)."),
        diffraction_model: str = typer.Option(
            "luebbers", "--diffraction-model",
            help="luebbers (textbook lossy wedge) | pec | sionna (Sionna RT's combination)."),
        pruning: str = typer.Option("auto", "--pruning",
                                    help="auto (graph when cached, else beam) | none | beam | graph"),
        out: Path = typer.Option(Path("coverage-out"), "--out", help="Output folder."),
) -> None:
    """Compute a coverage map of SCENE and write coverage.npz, coverage.png, summary.json."""
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.io.coverage_io import summary, write_coverage

    with user_errors():
        transmitters = [parse_vector(t, "--tx") for t in tx]
        box = parse_vector(bounds, "--bounds", 4) if bounds else None
        loaded = load_scene_cli(scene)
        if box is None:
            lo, hi = loaded.bounds
            box = [lo[0], lo[1], hi[0], hi[1]]
        grid = plane_grid(box, height, cell)
        solver = CoverageSolver(max_num_reflections=max_reflections,
                                max_num_transmissions=max_transmissions, max_depth=max_depth,
                                pruning=pruning, sub_samples=sub_samples, coherent=coherent,
                                cell_average=cell_average, workers=workers,
                                tx_power_dbm=tx_power_dbm,
                                max_num_diffractions=max_diffractions,
                                diffraction_lit_region=lit_region,
                                diffraction_model=diffraction_model)
        with progress_bar(f"coverage of {loaded.name}") as bar:
            cmap = solver(loaded, transmitters, grid, frequency,
                          progress=(lambda f: bar("solving", f)) if bar else None)
        files = write_coverage(cmap, out, loaded)
    s = summary(cmap)
    gain = s["path_gain_db"]
    out_console.print(f"{s['cells']} cells ({grid.shape[1]} x {grid.shape[0]}), "
                      f"{s['cells_with_signal']} with signal, {s['masked_cells']} masked, "
                      f"{cmap.metadata['seconds']:.2f} s")
    if gain:
        out_console.print(f"path gain \\[dB]: min {gain['min']:.1f}  median {gain['median']:.1f}  "
                          f"max {gain['max']:.1f}")
    out_console.print("wrote " + ", ".join(str(p) for p in files.values()))
