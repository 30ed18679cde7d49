"""The ``raypath`` command line.

Every command that takes a SCENE accepts a file path, the name of a scene shipped with
raypath, or ``sionna:NAME`` for a scene inside the installed sionna-rt package. Each
command lives in its own module of :mod:`raypath.cli` and is registered here.

The vocabulary is one for all commands (README, "CLI vocabulary"): help is plain text
(units in brackets survive), every usage error is one ``error:`` line with exit status
2, and an option that takes one value refuses to be given twice.
"""

from __future__ import annotations

import sys
from collections import Counter

import typer
from rich.markup import escape
from typer import _click as click
from typer.core import TyperCommand, TyperGroup
from typer.exceptions import Abort

from raypath.cli import (batch, cir, coverage, info, ir, paths, radar, serve, tunnel, visibility,
                         wall)
from raypath.cli.common import err_console


class StrictCommand(TyperCommand):
    """A command whose single-valued options refuse repetition (``--tx A --tx B``)."""

    def parse_args(self, ctx, args):
        given: Counter = Counter()
        for arg in args:
            if arg == "--":
                break
            if arg.startswith("--"):
                given[arg.split("=", 1)[0]] += 1
        for param in self.params:
            if (getattr(param, "param_type_name", "") == "option"
                    and not getattr(param, "multiple", False)
                    and not getattr(param, "count", False)):
                names = [*param.opts, *param.secondary_opts]
                n = sum(given[o] for o in names)
                if n > 1:
                    raise click.exceptions.UsageError(
                        f"{' / '.join(names)} given {n} times; it takes one value", ctx)
        return super().parse_args(ctx, args)


class RaypathGroup(TyperGroup):
    """The top-level group: usage errors as one ``error:`` line, exit status 2."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                              standalone_mode=False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:
            exc.show()
            rv = 0
        except click.exceptions.ClickException as exc:
            where = f" (raypath {exc.ctx.info_name} --help)" if getattr(exc, "ctx", None) and \
                exc.ctx.parent is not None else " (raypath --help)"
            err_console.print(f"[bold red]error:[/] {escape(exc.format_message())}{where}")
            rv = exc.exit_code
        except Abort:
            err_console.print("aborted")
            rv = 1
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="raypath",
    help="raypath: radio and optical-wireless propagation simulator.",
    cls=RaypathGroup,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


@app.callback()
def _root() -> None:
    """raypath: radio and optical-wireless propagation simulator."""


for _name, _module in (("info", info), ("paths", paths), ("coverage", coverage),
                       ("visibility", visibility), ("wall", wall), ("tunnel", tunnel),
                       ("ir", ir), ("cir", cir), ("radar", radar), ("batch", batch),
                       ("serve", serve)):
    app.command(_name, cls=StrictCommand)(getattr(_module, _name))


def main() -> None:
    """Console-script entry point."""
    app()
