"""``raypath batch``: many impulse responses, channels, paths, maps, tunnel and radar runs
from one job file, on local processes or a Dask cluster.

Example::

    raypath batch examples/batch_example.yaml --out batch-out
    raypath batch jobs.yaml --out batch-out --scheduler tcp://10.0.0.5:8786

Each job runs the CLI command of its kind (``ir`` for optical-ir, ``cir``, ``paths``,
``coverage``, ``tunnel``, ``radar``) with the job's parameters as its options, and its
folder ``OUT/jobs/<name>-<key>/`` holds the files that command writes (plus
``job.log``, the command's output, and ``job.json``). ``OUT/summary.csv`` and
``OUT/summary.json`` have one row per job. A re-run skips complete results.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

import typer

from raypath.cli import options as opt
from raypath.cli.common import Report, check_number, err_console, out_folder, user_errors

COMMANDS = {"optical-ir": "ir", "cir": "cir", "paths": "paths", "coverage": "coverage",
            "tunnel": "tunnel", "radar": "radar"}
"""Job kind -> the CLI command it runs."""
RESERVED = ("out", "json", "help", "tile", "batch")
"""Options a job may not set (the batch chooses them)."""


@functools.lru_cache(maxsize=1)
def _commands():
    """The click commands of the job kinds (built here, not taken from raypath.cli.app,
    which imports this module)."""
    from typer.main import get_command

    from raypath.cli import cir, coverage, ir, paths, radar, tunnel

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False,
                      rich_markup_mode=None)
    for module in (cir, coverage, ir, paths, radar, tunnel):
        name = module.__name__.rsplit(".", 1)[1]
        app.command(name)(getattr(module, name))
    return get_command(app).commands


def _command(kind: str):
    return _commands()[COMMANDS[kind]]


def kind_options() -> dict[str, dict[str, str]]:
    """For each kind, its command's options: name -> "flag", "switch", "multiple" or
    "value" (what :mod:`raypath.simulator.jobs.spec` checks a job's values against)."""
    out = {}
    for kind in COMMANDS:
        options = {}
        for param in _command(kind).params:
            if getattr(param, "param_type_name", "") != "option":
                continue
            name = param.opts[0].lstrip("-")
            if name in RESERVED:
                continue
            if getattr(param, "is_flag", False):
                options[name] = "flag" if param.secondary_opts else "switch"
            elif getattr(param, "multiple", False):
                options[name] = "multiple"
            else:
                options[name] = "value"
        out[kind] = options
    return out


def run_job(task: dict[str, Any], shared: dict[str, bytes] | None) -> dict[str, Any]:
    """Run one job on a worker: its command into a temporary folder; returns the files
    (name -> bytes), the command's summary and its run time, or the error line."""
    from raypath.simulator.io.scenes import remember_scenes

    remember_scenes()
    argv = list(task["argv"])
    if task.get("tile"):
        argv.append(f"--{'batch' if task['kind'] == 'optical-ir' else 'tile'}={task['tile']}")
    if shared is not None:
        argv[0] = str(_materialise(task["scene_hash"], shared, Path(argv[0]).name))
    with tempfile.TemporaryDirectory(prefix="raypath-job-") as tmp:
        out = Path(tmp) / "out"
        log = io.StringIO()
        t0 = time.perf_counter()
        code = 0
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            try:
                result = _command(task["kind"]).main([*argv, "--out", str(out)],
                                                     prog_name=f"raypath {COMMANDS[task['kind']]}",
                                                     standalone_mode=False)
                code = result if isinstance(result, int) else 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except typer.Exit as exc:
                code = exc.exit_code
            except Exception as exc:  # a usage error the command did not format
                print(f"error: {exc}")
                code = 2
        seconds = time.perf_counter() - t0
        text = log.getvalue()
        if code:
            lines = [ln for ln in text.splitlines() if ln.startswith("error:")]
            return {"error": (lines[-1] if lines else f"exit status {code}").removeprefix(
                "error: "), "seconds": seconds, "log": text}
        files = {p.relative_to(out).as_posix(): p.read_bytes()
                 for p in sorted(out.rglob("*")) if p.is_file()}
        files["job.log"] = text.encode()
        summary = json.loads(files.get("summary.json", b"{}") or b"{}")
    return {"files": files, "summary": summary, "seconds": seconds,
            "worker": {"host": platform.node(), "pid": os.getpid(), "cpu_count": os.cpu_count()}}


def combine_tiles(spec, values: list[dict[str, Any]]) -> dict[str, Any]:
    """One job's answer from its tiles, in order, written as the job's command writes it:
    a coverage map joined from its bands of rows (equal bit for bit to the map solved in
    one piece), an optical run merged from its batches of paths (independent runs). The
    tiles' logs follow one another in ``job.log``."""
    from raypath.simulator.io.files import json_bytes

    with tempfile.TemporaryDirectory(prefix="raypath-tiles-") as tmp:
        if spec.kind == "coverage":
            extra = _join_coverage(spec, values, Path(tmp))
        else:
            extra = _merge_optical(values, Path(tmp))
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}
    summary = {**json.loads(files["summary.json"]), "command": values[0]["summary"].get(
        "command"), "tiles": len(values), **extra,
        "warnings": sorted({w for v in values for w in v["summary"].get("warnings", [])})}
    files["summary.json"] = json_bytes(summary)
    files["job.log"] = b"".join(f"--- tile {k}/{len(values)}\n".encode() + v["files"]["job.log"]
                                for k, v in enumerate(values))
    return {"files": files, "summary": summary}


def _join_coverage(spec, values, folder: Path) -> dict[str, Any]:
    from raypath.simulator.coverage.tiles import join_rows, read_map_npz
    from raypath.simulator.io.coverage_io import write_coverage
    from raypath.simulator.io.scenes import load_scene

    cmap = join_rows([read_map_npz(v["files"]["coverage.npz"]) for v in values])
    names = values[0]["summary"].get("transmitter_names")
    write_coverage(cmap, folder, load_scene(spec.scene), transmitter_names=names)
    return {"transmitter_names": names}


def _merge_optical(values, folder: Path) -> dict[str, Any]:
    from raypath.simulator.io.optical_io import write_ir
    from raypath.simulator.optical.batches import merge_runs, read_response_npz

    first = values[0]["summary"]
    seed = first.get("seed")
    extra = {"scene": first.get("scene"), "seed": seed[0] if isinstance(seed, list) else seed,
             "russian_roulette": first.get("russian_roulette"),
             "seed_scheme": "batch K of N: numpy SeedSequence([seed, K, N])"}
    res = merge_runs([read_response_npz(v["files"]["h.npz"]) for v in values])
    write_ir(res, folder, extra=extra, png="h.png" in values[0]["files"])
    return extra


_MATERIALISED: dict[str, Path] = {}


def _materialise(scene_hash: str, files: dict[str, bytes], main: str) -> Path:
    """The scene files shipped to this worker, written once per scene and process."""
    if scene_hash not in _MATERIALISED:
        folder = Path(tempfile.mkdtemp(prefix=f"raypath-scene-{scene_hash[:12]}-"))
        for name, data in files.items():
            target = folder / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        _MATERIALISED[scene_hash] = folder
    return _MATERIALISED[scene_hash] / main


def batch(jobs: Annotated[Path, typer.Argument(metavar="JOBS",
                                               help="Job file (YAML or JSON) with a top-level "
                                                    "jobs list (README: Batch jobs).")],
          out: Annotated[Path, typer.Option("--out", metavar="DIR",
                                            help="Output folder (created).")] = Path("batch-out"),
          scheduler: Annotated[str | None, typer.Option(
              "--scheduler", metavar="tcp://HOST:PORT",
              help="Dask scheduler to run the jobs on (default: RAYPATH_SCHEDULER, else "
                   "local processes).")] = None,
          workers: Annotated[int | None, typer.Option(
              "--workers", min=1, max=4096,
              help="Local processes (default: every core).")] = None,
          dry_run: Annotated[bool, typer.Option(
              "--dry-run", help="Check the file and list the jobs; run nothing.")] = False,
          budget: opt.Budget = None,
          as_json: opt.Json = False,
          ) -> None:
    """Run the jobs of JOBS (sweeps expanded), skipping complete results in --out."""
    from raypath.simulator.jobs.batch import run_batch
    from raypath.simulator.jobs.executors import make_executor
    from raypath.simulator.jobs.spec import expand, read_job_file, to_argv

    report = Report("batch", as_json)
    with user_errors():
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        options = kind_options()
        specs = expand(read_job_file(jobs), options, base_dir=jobs.resolve().parent)
        if budget is not None:  # each job's own budget wins
            specs = [s if "budget" in s.params else replace(s, params={**s.params,
                                                                        "budget": budget})
                     for s in specs]
        folder = out_folder(out)
        if dry_run:
            for s in specs:
                report.say(f"{s.name}: raypath {COMMANDS[s.kind]} "
                           + " ".join(to_argv(s, options[s.kind])))
            report.finish(None, jobs=len(specs))
            return
        executor = make_executor(scheduler, workers)
    try:
        with _progress(len(specs), as_json) as update:
            records = run_batch(specs, folder, run_job,
                                lambda s: to_argv(s, options[s.kind]), executor,
                                str(jobs), update, combine_tiles)
        described = executor.describe()["executor"]
    finally:
        executor.close()
    counts: dict[str, int] = {}
    for r in records:
        counts[r.status] = counts.get(r.status, 0) + 1
        if r.status == "failed":
            report.warn(f"job {r.spec.name} failed: {r.error}")
    report.say(f"{len(records)} jobs: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
               + f"; summary in {folder / 'summary.csv'}")
    report.finish(folder, jobs=len(records), counts=counts,
                  executor=described)
    if counts.get("failed"):
        raise typer.Exit(code=1)


@contextlib.contextmanager
def _progress(total: int, quiet: bool):
    """A progress bar over jobs (elapsed time, estimate of the rest) on stderr."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    if quiet or not err_console.is_terminal:
        t0 = time.perf_counter()

        def log(record, done, n):
            if not quiet:
                err_console.print(f"[{done}/{n}] {record.spec.name}: {record.status} "
                                  f"({time.perf_counter() - t0:.1f} s)", highlight=False)
        yield log
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                  console=err_console) as bar:
        task = bar.add_task("jobs", total=total)

        def update(record, done, n):
            bar.update(task, completed=done, description=f"jobs (last: {record.spec.name} "
                                                          f"{record.status})")
        yield update

