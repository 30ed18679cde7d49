"""The ``raypath`` command line.

Every command that takes a SCENE accepts a file path, the name of a scene shipped
in ``scenes/`` or ``sionna:NAME`` for a scene inside the installed sionna-rt
package. Each command lives in its own module under ``simulator/commands/`` and
is registered here.
"""

from __future__ import annotations

import typer

from raypath.cli import cir, coverage, info, ir, paths, radar, serve, tunnel, visibility, wall

app = typer.Typer(
    name="raypath",
    help="raypath: radio and optical-wireless propagation simulator.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """raypath: radio and optical-wireless propagation simulator."""


app.command("info")(info.info)
app.command("paths")(paths.paths)
app.command("coverage")(coverage.coverage)
app.command("visibility")(visibility.visibility)
app.command("wall")(wall.wall)
app.command("tunnel")(tunnel.tunnel)
app.command("ir")(ir.ir)
app.command("cir")(cir.cir)
app.command("radar")(radar.radar)
app.command("serve")(serve.serve)


def main() -> None:
    """Console-script entry point."""
    app()
