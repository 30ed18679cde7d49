"""What every command shares: one vocabulary of parsing, errors, warnings, progress and outputs.

- User errors are one line on stderr, ``error: OPTION VALUE: what is wrong (unit, range)``,
  exit status 2 (:func:`user_errors`); no traceback and no class name.
- Warnings are printed as ``warning: ...`` lines and kept for the summary (:class:`Report`).
- Long operations show a rich bar with the elapsed and remaining time on a terminal,
  and log ``progress`` lines to stderr otherwise, every ``RAYPATH_PROGRESS_S`` seconds
  (default 10) at most (:func:`progress_bar`).
- Every command that writes files writes them into ``--out DIR`` together with
  ``summary.json``; ``--json`` prints that summary on stdout (:meth:`Report.finish`).
- Frequencies accept SI suffixes: ``3.5e9``, ``3.5GHz``, ``900 MHz``, ``2.4g`` are all
  hertz values (:func:`parse_frequency`).
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import typer
from rich.console import Console
from rich.markup import escape

from raypath.physics.materials import MaterialParameterError, UnknownMaterialError
from raypath.simulator.errors import RaypathError

err_console = Console(stderr=True, highlight=False, soft_wrap=True)
out_console = Console(highlight=False, soft_wrap=True)
"""Both soft-wrap: a line piped into a file or ``grep`` is never cut at 80 columns."""

USER_ERRORS = (RaypathError, UnknownMaterialError, MaterialParameterError)


def fail(message: str) -> typer.Exit:
    """Print one ``error:`` line and return the exit (status 2) to raise."""
    err_console.print(f"[bold red]error:[/] {escape(message)}")
    return typer.Exit(code=2)


@contextmanager
def user_errors() -> Iterator[None]:
    """Report user-input errors as one line on stderr and exit with status 2."""
    try:
        yield
    except USER_ERRORS as exc:
        raise fail(str(exc)) from None


def warn(message: str) -> None:
    """One ``warning:`` line on stderr."""
    err_console.print(f"[yellow]warning:[/] {escape(message)}")


def is_terminal() -> bool:
    return sys.stdout.isatty()


def _clock(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, sec = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{sec:02d}" if hours else f"{minutes}:{sec:02d}"


class _ProgressLog:
    """Progress lines for logs (not a terminal): the first after ``interval`` seconds, then
    at most one every ``interval`` seconds, and a last one at 100 % (quick runs say
    nothing)."""

    def __init__(self, description: str, interval: float) -> None:
        self.description, self.interval = description, interval
        self.t0 = time.monotonic()
        self.last = self.t0
        self.spoke = False

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if fraction >= 1.0 and not self.spoke:
            return
        if now - self.last < self.interval and fraction < 1.0:
            return
        self.last, self.spoke = now, True
        elapsed = now - self.t0
        left = ""
        if 0.0 < fraction < 1.0:
            left = f", about {_clock(elapsed * (1.0 - fraction) / fraction)} left"
        print(f"progress: {self.description}: {stage} {100 * fraction:.0f}% "
              f"(elapsed {_clock(elapsed)}{left})", file=sys.stderr, flush=True)


PROGRESS_S = 10.0
"""Seconds between progress lines off a terminal (``RAYPATH_PROGRESS_S``)."""


def progress_interval() -> float:
    """``RAYPATH_PROGRESS_S`` [s] (>= 0), else :data:`PROGRESS_S`; a RaypathError when it
    is not a number."""
    from raypath.simulator.budget import env_seconds

    return env_seconds("RAYPATH_PROGRESS_S", PROGRESS_S, allow_zero=True)


@contextmanager
def progress_bar(description: str) -> Iterator:
    """A progress callback ``(stage, fraction)``: a rich bar with elapsed time and ETA on
    a terminal, rate-limited ``progress:`` lines on stderr otherwise."""
    if not err_console.is_terminal:
        yield _ProgressLog(description, progress_interval())
        return
    from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  TextColumn("left"), TimeRemainingColumn(), console=err_console,
                  transient=True) as bar:
        task = bar.add_task(escape(description), total=1.0)

        def update(stage: str, fraction: float) -> None:
            bar.update(task, completed=fraction, description=escape(f"{description}: {stage}"))

        yield update


def load_scene_cli(spec: str, report: "Report | None" = None):
    """Load a scene for a command, with progress on a long load; the loader's warnings
    (an object without a material, ...) go to ``report``."""
    from raypath.simulator.io.scenes import load_scene

    t0 = time.perf_counter()
    with progress_bar(f"loading {spec}") as progress:
        scene = load_scene(spec, progress=progress)
    if report is not None:
        report.stages["load"] = report.stages.get("load", 0.0) + time.perf_counter() - t0
        report.warn_all(scene.warnings)
    return scene


_SI = {"": 1.0, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12}
_FREQUENCY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([kKmMgGtT]?)"
                        r"(?:[hH][zZ])?\s*$")


def parse_frequency(text: str | float, option: str = "--frequency") -> float:
    """A frequency in hertz from ``3.5e9``, ``3.5GHz``, ``3.5 GHz``, ``900MHz``, ``2.4g``.

    The suffix letter scales (k, M, G, T, any case: a frequency has no milli); ``Hz`` is
    optional. The value must be finite and positive (a RaypathError naming ``option``).
    """
    if isinstance(text, (int, float)):
        value = float(text)
    else:
        match = _FREQUENCY.match(str(text))
        if not match:
            raise RaypathError(f"{option} {text!r}: not a positive, finite frequency; give "
                               f"hertz (3.5e9) or an SI suffix (3.5GHz, 900MHz)")
        value = float(match.group(1)) * _SI[match.group(2).lower()]
    if not (math.isfinite(value) and value > 0):
        raise RaypathError(f"{option} {text!r}: must be a positive, finite frequency [Hz]")
    return value


def parse_vector(text: str, option: str, n: int = 3, names: str = "X,Y,Z [m]") -> list[float]:
    """``"1,2,3"`` -> [1.0, 2.0, 3.0] for option ``option`` (``names``: what the ``n``
    numbers are, with their unit); a RaypathError naming the option otherwise."""
    parts = [p for p in str(text).replace(" ", "").split(",") if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise RaypathError(f"{option} {text!r}: expected {n} finite numbers {names}")
    return values


def parse_part(text: str, option: str, items: int, what: str) -> tuple[int, int, int, int]:
    """``"K/N"``: part K of N (0-based) of ``items`` items (grid rows, paths): returns
    ``(k, n, start, stop)`` with the part's items ``start .. stop - 1``; a RaypathError
    naming ``option`` otherwise."""
    k_text, _, n_text = str(text).partition("/")
    try:
        k, n = int(k_text), int(n_text)
    except ValueError:
        k, n = -1, 0
    if not (n >= 1 and 0 <= k < n):
        raise RaypathError(f"{option} {text!r}: give K/N with 0 <= K < N")
    if n > items:
        raise RaypathError(f"{option} {text!r}: more parts than the {items} {what}")
    return k, n, items * k // n, items * (k + 1) // n


def parse_count(text: str, option: str, low: int, high: int, given: str | None = None) -> int:
    """An integer in ``[low, high]`` for ``option`` (``given``: the whole option value, for
    the message), else a RaypathError with the range."""
    shown = repr(given if given is not None else text)
    try:
        n = int(text)
    except ValueError:
        raise RaypathError(f"{option} {shown}: N must be an integer, got {text!r}") from None
    if not low <= n <= high:
        raise RaypathError(f"{option} {shown}: N must lie in [{low}, {high:,}], got {n}")
    return n


def check_number(value: float | None, option: str, unit: str, low: float = -math.inf,
                 high: float = math.inf, low_open: bool = False) -> float | None:
    """``value`` when it is finite and in ``[low, high]`` (``(low, high]`` with
    ``low_open``); a RaypathError naming ``option``, its unit and the range otherwise.
    None passes (an option not given)."""
    if value is None:
        return None
    inside = math.isfinite(value) and (value > low if low_open else value >= low) \
        and value <= high
    if not inside:
        if math.isfinite(low) and math.isfinite(high):
            rng = f" in {'(' if low_open else '['}{low:g}, {high:g}]"
        elif math.isfinite(low):
            rng = f" {'>' if low_open else '>='} {low:g}"
        elif math.isfinite(high):
            rng = f" <= {high:g}"
        else:
            rng = ""
        raise RaypathError(f"{option} {value!r}: must be a finite number{rng} [{unit}]")
    return value


class Report:
    """The summary of one command run: its figures, the files it wrote and its warnings.

    Warnings are printed when added and kept; :meth:`finish` writes ``summary.json``
    into the output folder (when there is one) and prints the summary as JSON on
    stdout with ``--json``.
    """

    def __init__(self, command: str, as_json: bool = False) -> None:
        self.command, self.as_json = command, as_json
        self.data: dict[str, Any] = {"command": command}
        self.warnings: list[str] = []
        self.files: list[str] = []
        self.stages: dict[str, float] = {}
        self.t0 = time.perf_counter()

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time a stage of the command itself (``output``: writing the files)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.stages[name] = self.stages.get(name, 0.0) + time.perf_counter() - t0

    def facts(self, metadata: dict | None) -> None:
        """A result's plan, stage times and error estimates (``metadata["plan"]``,
        ``["timings_s"]``, ``["errors"]``): one line each in the summary, and kept for
        summary.json (the command's own load and output times are added by
        :meth:`finish`)."""
        metadata = metadata or {}
        plan, errors = metadata.get("plan"), metadata.get("errors")
        if plan:
            self.data["plan"] = plan
            skipped = ", ".join(plan.get("skipped", {})) or "nothing"
            self.say(f"plan: {plan['solver']}; built {', '.join(plan['used'])}; "
                     f"skipped {skipped}")
        if metadata.get("timings_s"):
            self.data["timings_s"] = dict(metadata["timings_s"])
        if errors is not None:
            self.data["errors"] = errors
            self.say(f"errors: {describe_errors(errors)}")

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)
            warn(message)

    def warn_all(self, messages) -> None:
        """Add each of ``messages`` (None entries skipped)."""
        for m in messages or ():
            if m is not None:
                self.warn(str(m))

    def say(self, text: str) -> None:
        """A line of the human-readable summary (stdout; stderr with ``--json``)."""
        (err_console if self.as_json else out_console).print(text)

    def finish(self, out_dir: Path | None = None, **figures: Any) -> dict[str, Any]:
        """Write ``summary.json`` (into ``out_dir``) and print it with ``--json``."""
        from raypath.simulator.io.files import json_bytes, write_atomic

        self.data.update(figures)
        if self.stages or "timings_s" in self.data:
            timings = {**self.data.get("timings_s", {}),
                       **{k: round(v, 6) for k, v in self.stages.items()}}
            order = ("load", "plan", "structures", "geometric", "physical", "output")
            self.data["timings_s"] = dict(sorted(
                timings.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else 99))
        self.data["warnings"] = list(self.warnings)
        self.data["seconds"] = round(time.perf_counter() - self.t0, 3)
        if out_dir is not None:
            path = Path(out_dir) / "summary.json"
            self.data["files"] = [*self.files, str(path)]
            write_atomic(path, json_bytes(self.data))
        if self.as_json:
            typer.echo(json_bytes(self.data).decode())
        return self.data


def _short(value: Any) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def describe_errors(errors: dict) -> str:
    """One line of a result's error estimates: each field's worst value (and median)."""
    parts = []
    for name, value in errors.items():
        if value is None or value == [] or value == {}:
            continue
        if isinstance(value, dict):
            if "bound_db" in value and "max" not in value:
                parts.append(f"{name} {_short(value['bound_db'])} dB")
            elif "max" in value:
                unit = " dB" if name == "cell_averaging" else ""
                parts.append(f"{name} max {_short(value['max'])}{unit} "
                             f"(median {_short(value['median'])})")
            elif value.get("min_ks") is not None:
                parts.append(f"{name} min k*s {_short(value['min_ks'])}"
                             f" ({value.get('paths_below', 0)} paths under "
                             f"{_short(value.get('threshold'))})")
            continue
        if isinstance(value, list):
            if all(isinstance(v, str) for v in value):
                parts.append(f"{name} {', '.join(value)}")
            continue
        parts.append(f"{name} {_short(value)}")
    return "; ".join(parts) or "none reported"


def out_folder(out: Path) -> Path:
    """``--out DIR``, checked before any work: a RaypathError naming it when it is a file or
    cannot be made. The folder itself is made by the first file written into it, so a run
    that fails on its input leaves nothing behind."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RaypathError(f"--out {str(out)!r}: is a file; give a folder")
    ancestor = out.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise RaypathError(f"--out {str(out)!r}: cannot create the folder "
                           f"({str(ancestor)!r} is a file)")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise RaypathError(f"--out {str(out)!r}: cannot create the folder "
                           f"({str(ancestor)!r} is not writable)")
    return out
