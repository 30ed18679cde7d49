"""Helpers shared by CLI commands: scene loading with a progress bar, one-line errors."""

from __future__ import annotations

import math
import sys
from contextlib import contextmanager
from typing import Iterator

import typer
from rich.console import Console

from raypath.physics.materials import MaterialParameterError, UnknownMaterialError
from raypath.simulator.errors import RaypathError

err_console = Console(stderr=True)
out_console = Console()

USER_ERRORS = (RaypathError, UnknownMaterialError, MaterialParameterError)


@contextmanager
def user_errors() -> Iterator[None]:
    """Report user-input errors as one line on stderr and exit with status 2."""
    try:
        yield
    except USER_ERRORS as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=2) from None


@contextmanager
def progress_bar(description: str) -> Iterator:
    """A rich progress callback ``(stage, fraction)`` on a terminal; silent otherwise."""
    if not err_console.is_terminal:
        yield None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  console=err_console, transient=True) as bar:
        task = bar.add_task(description, total=1.0)

        def update(stage: str, fraction: float) -> None:
            bar.update(task, completed=fraction, description=f"{description}: {stage}")

        yield update


def load_scene_cli(spec: str):
    """Load a scene for a command, with a progress bar on a terminal."""
    from raypath.simulator.io.scenes import load_scene

    with progress_bar(f"loading {spec}") as progress:
        return load_scene(spec, progress=progress)


def is_terminal() -> bool:
    return sys.stdout.isatty()


def parse_vector(text: str, option: str, n: int = 3) -> list[float]:
    """``"1,2,3"`` -> [1.0, 2.0, 3.0] for option ``option``; a RaypathError naming it otherwise."""
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        what = "X,Y,Z in metres" if n == 3 else f"{n} comma-separated numbers"
        raise RaypathError(f"{option} {text!r}: expected {n} finite numbers ({what})")
    return values


def devices(loaded, tx: str | None, receivers: list[list[float]],
            rx_hint: str = "--rx X,Y,Z") -> tuple[list[float], list[list[float]]]:
    """Transmitter and receiver positions [m]: the options', else the scene file's first
    transmitter and all its receivers; a RaypathError naming the missing option otherwise."""
    if tx is not None:
        tx_pos = parse_vector(tx, "--tx")
    elif loaded.transmitters:
        tx_pos = list(loaded.transmitters[0].position)
    else:
        raise RaypathError("give --tx X,Y,Z (the scene has no transmitter)")
    points = receivers or [list(d.position) for d in loaded.receivers]
    if not points:
        raise RaypathError(f"give {rx_hint} (the scene has no receiver)")
    return tx_pos, points
