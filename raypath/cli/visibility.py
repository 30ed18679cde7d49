"""``raypath visibility SCENE --out DIR``: the visibility graph.

Builds the graph of :mod:`raypath.visibility.graph` (or loads it: from ``DIR/graph.npz``
when that file holds the graph of the same scene content and options, else from the
cache in ``$RAYPATH_CACHE_DIR``), writes ``graph.npz`` and ``summary.json`` into
``--out`` (``graph.json`` too with ``--export-json``, for independent checking), and
prints its statistics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from raypath.cli import options as opt
from raypath.cli.common import Report, load_scene_cli, out_folder, progress_bar, user_errors


def visibility(
        scene: opt.SceneArg,
        out: Annotated[Path, typer.Option(
            "--out", metavar="DIR", help="Output folder (created): graph.npz, summary.json.")
        ] = Path("visibility-out"),
        export_json: Annotated[bool, typer.Option(
            "--export-json", help="Also write the graph as graph.json.")] = False,
        workers: opt.Workers = 2,
        no_cache: Annotated[bool, typer.Option(
            "--no-cache", help="Neither read nor write the cache.")] = False,
        max_cells: Annotated[int, typer.Option(
            "--max-cells", min=0, help="Line-space cells per pair before 'uncertain'.")] = 100,
        oracle_rays: Annotated[int, typer.Option(
            "--oracle-rays", min=0,
            help="LOSSY: mark face-face arcs by N rays per face side instead of the exact "
                 "graph (visibility/oracle.py); the graph is flagged lossy, never cached.")] = 0,
        as_json: opt.Json = False,
) -> None:
    """Build (or load) the visibility graph of SCENE and print its statistics."""
    from raypath.simulator.io.visibility_cache import (GraphFileError, cached_graph,
                                                       graph_matches, load_graph, save_graph,
                                                       write_graph_json)
    from raypath.visibility.exact import ExactOptions
    from raypath.visibility.graph import GraphOptions

    report = Report("visibility", as_json)
    with user_errors():
        folder = out_folder(out)
        graph_file = folder / "graph.npz"
        loaded_scene = load_scene_cli(scene, report)
        options = GraphOptions(exact=ExactOptions(max_cells=max_cells), workers=workers)
        graph, origin = None, "built"
        if oracle_rays:
            from raypath.visibility.oracle import oracle_graph

            graph, origin = oracle_graph(loaded_scene, oracle_rays), "oracle (LOSSY)"
            save_graph(graph, graph_file)
        elif graph_file.is_file():
            try:
                existing = load_graph(graph_file)
                if graph_matches(existing, loaded_scene, options):
                    graph, origin = existing, f"loaded from {graph_file}"
            except GraphFileError:
                graph = None
        if graph is None:
            with progress_bar("visibility graph") as progress:
                graph, from_cache = cached_graph(loaded_scene, options, use_cache=not no_cache,
                                                 progress=progress)
            origin = "loaded from cache" if from_cache else "built"
            save_graph(graph, graph_file)
        report.files.append(str(graph_file))
        if export_json:
            write_graph_json(loaded_scene, graph, folder / "graph.json")
            report.files.append(str(folder / "graph.json"))
    stats = dict(graph.stats, origin=origin)
    report.say(f"[bold]{escape(loaded_scene.name)}[/] visibility graph ({origin}) -> "
               f"{escape(str(graph_file))}")
    table = Table(show_header=False)
    keys = ("nodes", "faces", "wedges", "node_pairs", "side_rule_pairs", "visible",
            "uncertain", "invisible_rule", "invisible_proven", "arcs", "density",
            "build_seconds", "seconds_per_pair")
    if stats.get("lossy"):
        report.warn("lossy oracle graph: pairs no ray found are dropped")
        keys = ("nodes", "faces", "wedges", "rays", "arcs", "build_seconds")
    for key in keys:
        v = stats[key]
        table.add_row(key, f"{v:.4g}" if isinstance(v, float) else str(v))
    if "arcs_by_type" in stats:
        table.add_row("arcs by type",
                      ", ".join(f"{k} {v}" for k, v in stats["arcs_by_type"].items()))
    report.say(table)
    report.finish(folder, scene=loaded_scene.name, stats=stats)
