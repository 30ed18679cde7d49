"""``raypath info SCENE``: counts, materials, bounds and content hash of a scene."""

from __future__ import annotations

from rich.markup import escape
from rich.table import Table

from raypath.cli import options as opt
from raypath.cli.common import Report, load_scene_cli, out_console, user_errors


def info(scene: opt.SceneArg, as_json: opt.Json = False) -> None:
    """Print triangles, faces, wedges, materials, bounds and the content hash of SCENE."""
    report = Report("info", as_json)
    with user_errors():
        loaded = load_scene_cli(scene, report)
        summary = loaded.summary()
    report.warn_all(summary.pop("warnings"))
    report.data.update(summary)
    if as_json:
        report.finish()
        return
    lo, hi = summary["bounds_m"]
    out_console.print(f"[bold]{escape(summary['name'])}[/]  hash {summary['content_hash']}")
    out_console.print(f"triangles {summary['triangles']}  faces {summary['faces']}  "
                      f"wedges {summary['wedges']}  objects {summary['objects']}")
    if summary["stats"].get("non_manifold_edges"):
        out_console.print(f"non-manifold edges {summary['stats']['non_manifold_edges']} "
                          f"(wedges pair angularly adjacent triangles)")
    if summary["wedge_n_histogram"]:
        hist = ", ".join(f"n={k}: {v}" for k, v in summary["wedge_n_histogram"].items())
        out_console.print(f"wedge exterior angles (n*pi): {hist}")
    out_console.print("bounds \\[m]  min (" + ", ".join(f"{x:.3f}" for x in lo) + ")  max ("
                      + ", ".join(f"{x:.3f}" for x in hi) + ")")
    table = Table(title=f"materials ({summary['material_table']})", title_justify="left")
    table.add_column("material")
    table.add_column("triangles", justify="right")
    table.add_column("thickness \\[m]", justify="right")
    for m in summary["materials"]:
        table.add_row(m["name"], str(m["triangles"]), f"{m['thickness_m']:g}")
    out_console.print(table)
    for d in ("transmitters", "receivers"):
        if summary[d]:
            out_console.print(f"{d}: {', '.join(summary[d])}")
    report.finish()
