"""``raypath visibility SCENE --out graph.npz [--json graph.json]``: the visibility graph.

Builds the graph of :mod:`raypath.visibility.graph` (or loads it: from ``--out`` when that
file holds the graph of the same scene content and options, else from the cache in
``$RAYPATH_CACHE_DIR``), writes it to ``--out``, optionally exports JSON for
independent checking, and prints its statistics.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table

from raypath.cli.common import load_scene_cli, out_console, progress_bar, user_errors
from raypath.simulator.errors import RaypathError


def visibility(
        scene: str = typer.Argument(..., help="Scene file, shipped scene name, or sionna:NAME."),
        out: Path = typer.Option(..., "--out", help="Graph file to write (npz)."),
        json_out: Path | None = typer.Option(None, "--json", help="Also export the graph as JSON."),
        workers: int = typer.Option(2, "--workers", min=1, help="Processes for the exact stage."),
        no_cache: bool = typer.Option(False, "--no-cache", help="Neither read nor write the cache."),
        max_cells: int = typer.Option(100, "--max-cells", min=0,
                                      help="Line-space cells per pair before 'uncertain'."),
        as_json: bool = typer.Option(False, "--stats-json", help="Print the statistics as JSON."),
        oracle_rays: int = typer.Option(
            0, "--oracle-rays", min=0,
            help="LOSSY: mark face-face arcs by N rays per face side instead of the exact "
                 "graph (visibility/oracle.py); the graph is flagged lossy, never cached."),
) -> None:
    """Build (or load) the visibility graph of SCENE and print its statistics."""
    from raypath.simulator.io.visibility_cache import (GraphFileError, cached_graph,
                                                       graph_matches, load_graph, save_graph,
                                                       write_graph_json)
    from raypath.visibility.exact import ExactOptions
    from raypath.visibility.graph import GraphOptions

    with user_errors():
        if out.suffix.lower() != ".npz":
            raise RaypathError(f"--out must name an .npz file, got {out}")
        loaded_scene = load_scene_cli(scene)
        options = GraphOptions(exact=ExactOptions(max_cells=max_cells), workers=workers)
        graph, origin = None, "built"
        if oracle_rays:
            from raypath.visibility.oracle import oracle_graph

            graph, origin = oracle_graph(loaded_scene, oracle_rays), "oracle (LOSSY)"
            save_graph(graph, out)
        elif out.is_file():
            try:
                existing = load_graph(out)
                if graph_matches(existing, loaded_scene, options):
                    graph, origin = existing, f"loaded from {out}"
            except GraphFileError:
                graph = None
        if graph is None:
            with progress_bar("visibility graph") as progress:
                graph, from_cache = cached_graph(loaded_scene, options, use_cache=not no_cache,
                                                 progress=progress)
            origin = "loaded from cache" if from_cache else "built"
            save_graph(graph, out)
        if json_out is not None:
            write_graph_json(loaded_scene, graph, json_out)
    stats = dict(graph.stats, origin=origin, out=str(out))
    if as_json:
        typer.echo(json.dumps(stats, indent=2))
        return
    out_console.print(f"[bold]{loaded_scene.name}[/] visibility graph ({origin}) -> {out}")
    table = Table(show_header=False)
    keys = ("nodes", "faces", "wedges", "node_pairs", "side_rule_pairs", "visible",
            "uncertain", "invisible_rule", "invisible_proven", "arcs", "density",
            "build_seconds", "seconds_per_pair")
    if stats.get("lossy"):
        out_console.print("[bold red]lossy oracle graph[/]: pairs no ray found are dropped")
        keys = ("nodes", "faces", "wedges", "rays", "arcs", "build_seconds")
    for key in keys:
        v = stats[key]
        table.add_row(key, f"{v:.4g}" if isinstance(v, float) else str(v))
    if "arcs_by_type" in stats:
        table.add_row("arcs by type",
                      ", ".join(f"{k} {v}" for k, v in stats["arcs_by_type"].items()))
    out_console.print(table)
