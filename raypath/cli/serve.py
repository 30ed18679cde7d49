"""``raypath serve``: the HTTP API under uvicorn."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import typer

from raypath.cli.common import err_console


def serve(host: str = typer.Option("127.0.0.1", help="Address to listen on."),
          port: int = typer.Option(8000, help="TCP port."),
          data_dir: Path = typer.Option(Path("raypath-data"), "--data-dir",
                                        help="Job store, scenes and results (created if missing)."),
          workers: int = typer.Option(None, help="Jobs run at once (default RAYPATH_WORKERS or 1; "
                                                 "on a cluster: its threads)."),
          scheduler: str = typer.Option(None, "--scheduler", metavar="tcp://HOST:PORT",
                                        help="Run the jobs on this Dask scheduler (default: "
                                             "RAYPATH_SCHEDULER, else local processes).")
          ) -> None:
    """Serve the raypath HTTP API (see README: endpoints, limits and their variables)."""
    missing = [m for m in ("fastapi", "uvicorn", "pydantic") if importlib.util.find_spec(m) is None]
    if missing:
        err_console.print(f"[bold red]error:[/] raypath serve needs {', '.join(missing)}: "
                          "pip install 'raypath[api]'", highlight=False)
        raise typer.Exit(code=2)
    import uvicorn

    from raypath.api.app import create_app
    from raypath.api.auth import KeysError
    from raypath.api.settings import Settings, SettingsError

    try:
        app = create_app(Settings.from_env(data_dir, workers=workers, scheduler=scheduler))
    except (SettingsError, KeysError, OSError, ImportError) as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False)
        raise typer.Exit(code=2) from None
    uvicorn.run(app, host=host, port=port, log_level="info")
