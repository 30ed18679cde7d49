"""``raypath paths SCENE``: deterministic radio paths (LOS, reflections, transmissions, diffractions).

Example::

    raypath paths sionna:simple_street_canyon --tx 0,0,10 --rx 30,5,1.5 --rx -40,-3,2 \\
        --frequency 3.5e9 --max-reflections 3 --max-transmissions 1 --out paths.json
    raypath paths sionna:simple_wedge --tx 10,10,1 --rx -10,-20,2 --max-reflections 1 \
        --max-diffractions 2 --no-lit-region --diffraction-model sionna

Isotropic, vertically polarised antennas (Sionna RT's defaults); Sionna's
single-slab surface model. The output format follows the suffix of ``--out``
(``.json``, ``.npz``, ``.csv``, see :mod:`raypath.simulator.io.paths_io`). On a terminal a
table of paths (type, delay, gain) is printed; otherwise, without ``--out``, the
JSON goes to stdout.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from raypath.cli.common import (devices, is_terminal, load_scene_cli, out_console, parse_vector,
                                user_errors)
from raypath.simulator.errors import RaypathError

MAX_TABLE_ROWS = 200


def parse_point(text: str, option: str) -> list[float]:
    """``"1,2,3"`` -> ``[1.0, 2.0, 3.0]``; a clear error otherwise."""
    return parse_vector(text, option)


def _print_table(ps) -> None:
    table = Table(title=f"{ps.num_paths} paths at {ps.frequency_hz:.6g} Hz", title_justify="left")
    for col in ("rx", "type", "faces/wedges", "delay \\[ns]", "gain \\[dB]", "phase \\[deg]"):
        table.add_column(col, justify="right", no_wrap=True)
    gain = ps.gain_db
    for i in range(min(ps.num_paths, MAX_TABLE_ROWS)):
        letters = "".join(ps.interaction_letters(i)) or "LOS"
        faces = ",".join(str(f) for f in ps.primitives[i, :ps.num_interactions[i]])
        table.add_row(str(ps.rx[i]), letters, faces, f"{ps.delay_s[i] * 1e9:.3f}",
                      "-inf" if not np.isfinite(gain[i]) else f"{gain[i]:.2f}",
                      f"{math.degrees(np.angle(ps.a[i])):+.1f}")
    out_console.print(table)
    if ps.num_paths > MAX_TABLE_ROWS:
        out_console.print(f"... {ps.num_paths - MAX_TABLE_ROWS} more (see --out)")


def paths(
    scene: Annotated[str, typer.Argument(help="Scene file, shipped scene name, or sionna:NAME.")],
    tx: Annotated[str | None, typer.Option(
        "--tx", help="Transmitter X,Y,Z [m] (default: the scene's first transmitter).")] = None,
    rx: Annotated[list[str] | None, typer.Option(
        "--rx", help="Receiver X,Y,Z [m]; repeat for several.")] = None,
    rx_file: Annotated[Path | None, typer.Option(
        "--rx-file", help="CSV of receiver points x,y,z [m], one per line.")] = None,
    frequency: Annotated[float, typer.Option("--frequency", help="Frequency [Hz].")] = 3.5e9,
    max_reflections: Annotated[int, typer.Option(
        "--max-reflections", help="Most specular reflections per path.")] = 3,
    max_transmissions: Annotated[int, typer.Option(
        "--max-transmissions", help="Most transmissions through faces per path.")] = 0,
    max_depth: Annotated[int | None, typer.Option(
        "--max-depth", help="Most interactions in all (as Sionna's max_depth).")] = None,
    max_diffractions: Annotated[int, typer.Option(
        "--max-diffractions", help="Most edge diffractions per path (UTD), in any "
                                   "position.")] = 0,
    lit_region: Annotated[bool, typer.Option(
        "--lit-region/--no-lit-region",
        help="Diffracted paths outside the incident shadow too (Sionna's "
             "diffraction_lit_region).")] = True,
    diffraction_model: Annotated[str, typer.Option(
        "--diffraction-model", help="luebbers (textbook lossy wedge), holm (Holm 2000 "
                                    "heuristic), pec, or sionna (Sionna RT's combination)."
    )] = "luebbers",
    pruning: Annotated[str, typer.Option(
        "--pruning", help="Candidate generator: none (brute force), beam, graph.")] = "beam",
    surface_model: Annotated[str, typer.Option(
        "--surface-model", help="sionna_slab (Sionna RT's single slab) or multilayer "
                                "(exact layer stack).")] = "sionna_slab",
    out: Annotated[Path | None, typer.Option(
        "--out", help="Output file: .json, .npz or .csv.")] = None,
) -> None:
    """Deterministic paths from one transmitter to receivers: LOS, reflections, transmissions,
    UTD edge diffractions."""
    from raypath.simulator.io.paths_io import pathset_to_json, read_points_csv, write_paths
    from raypath.simulator.paths.solver import PathSolver

    with user_errors():
        if not (math.isfinite(frequency) and frequency > 0):
            raise RaypathError(f"--frequency {frequency:g}: must be a positive frequency in Hz")
        if out is not None and out.suffix.lower() not in (".json", ".npz", ".csv"):
            raise RaypathError(f"--out {str(out)!r}: use a .json, .npz or .csv file")
        solver = PathSolver(max_reflections, max_transmissions, max_depth, pruning=pruning,
                            surface_model=surface_model, max_num_diffractions=max_diffractions,
                            diffraction_lit_region=lit_region,
                            diffraction_model=diffraction_model)
        points = [parse_point(r, "--rx") for r in (rx or [])]
        if rx_file is not None:
            if not rx_file.is_file():
                raise RaypathError(f"--rx-file {str(rx_file)!r}: no such file")
            points.extend(read_points_csv(rx_file).tolist())
        loaded = load_scene_cli(scene)
        tx_pos, points = devices(loaded, tx, points, "--rx X,Y,Z or --rx-file")
        result = solver(loaded, tx_pos, np.asarray(points, dtype=np.float64), frequency)
        if out is not None:
            try:
                write_paths(result, out)
            except OSError as exc:
                raise RaypathError(f"--out {str(out)!r}: cannot write ({exc.strerror or exc})") \
                    from None
    for w in result.metadata.get("warnings", []):
        typer.echo(f"warning: {w}", err=True)
    if is_terminal():
        _print_table(result)
    elif out is None:
        typer.echo(json.dumps(pathset_to_json(result), indent=1))
