"""``raypath paths SCENE``: deterministic radio paths (LOS, reflections, transmissions, diffractions).

Example::

    raypath paths sionna:simple_street_canyon --tx 0,0,10 --rx 30,5,1.5 --rx -40,-3,2 \\
        --frequency 3.5GHz --max-reflections 3 --max-transmissions 1 --out paths-out

Isotropic, vertically polarised antennas unless ``--antenna`` says otherwise; Sionna's
single-slab surface model by default. ``--out DIR`` writes ``paths.npz`` (every array),
``paths.json`` (the path list, shortened past
:data:`raypath.simulator.io.paths_io.MAX_JSON_PATHS` paths, and a summary per receiver),
``paths.csv`` and ``summary.json``. On a terminal a table of paths (type, delay [ns], gain [dB]) is printed; ``--json`` prints the summary.
"""

from __future__ import annotations

import math

import numpy as np
from rich.table import Table

from raypath.cli import options as opt
from raypath.cli.common import (Report, check_number, load_scene_cli, out_console, out_folder,
                                parse_frequency, user_errors)
from raypath.cli.devices import receivers, transmitters
from raypath.simulator.scene.checks import device_warnings, no_path_warnings

MAX_TABLE_ROWS = 200


def _print_table(ps, say) -> None:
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
    say(table)
    if ps.num_paths > MAX_TABLE_ROWS:
        say(f"... {ps.num_paths - MAX_TABLE_ROWS} more (see --out)")


def make_solver(max_reflections: int, max_transmissions: int, max_depth: int | None,
                max_diffractions: int, lit_region: bool, diffraction_model: str, pruning: str,
                surface_model: str):
    """The PathSolver of the shared order and model options (checked, one line each)."""
    from raypath.simulator.paths.solver import PathSolver

    opt.check_models(diffraction_model, pruning, surface_model)
    return PathSolver(max_reflections, max_transmissions, max_depth,
                      pruning=pruning, surface_model=surface_model,
                      max_num_diffractions=max_diffractions,
                      diffraction_lit_region=lit_region, diffraction_model=diffraction_model)


def per_receiver_summary(ps, labels: list[str]) -> list[dict]:
    """Per receiver: its label, number of paths, total path gain [dB] (incoherent) and
    the strongest path's gain [dB] and type."""
    out = []
    power = np.abs(ps.a) ** 2
    for r, label in enumerate(labels):
        idx = ps.of_rx(r)
        total = float(power[idx].sum())
        best = int(idx[np.argmax(power[idx])]) if len(idx) else None
        out.append({"receiver": label, "paths": int(len(idx)),
                    "path_gain_db": 10 * math.log10(total) if total > 0 else None,
                    "strongest_db": (10 * math.log10(power[best]) if best is not None
                                     and power[best] > 0 else None),
                    "strongest": "".join(ps.interaction_letters(best)) or "LOS"
                    if best is not None else None})
    return out


def write_paths_folder(ps, out, report: Report, labels: list[str]) -> None:
    """paths.npz, paths.csv and paths.json (summarised for big runs) into ``out``."""
    from raypath.simulator.io.files import json_bytes, write_atomic
    from raypath.simulator.io.paths_io import paths_csv_text, summarised_json, write_paths_npz

    files = {"npz": out / "paths.npz", "csv": out / "paths.csv", "json": out / "paths.json"}
    write_paths_npz(ps, files["npz"])
    write_atomic(files["csv"], paths_csv_text(ps).encode())
    doc, shortened = summarised_json(ps)
    if shortened:
        report.warn(shortened)
    doc["receivers_summary"] = per_receiver_summary(ps, labels)
    write_atomic(files["json"], json_bytes(doc))
    report.files += [str(p) for p in files.values()]
    size = sum(p.stat().st_size for p in files.values())
    report.say(f"wrote {', '.join(str(p) for p in files.values())} ({size / 1e6:.2f} MB)")


def paths(
    scene: opt.SceneArg,
    tx: opt.Tx = None,
    rx: opt.Rx = None,
    rx_file: opt.RxFile = None,
    rx_line: opt.RxLine = None,
    rx_grid: opt.RxGrid = None,
    frequency: opt.Frequency = "3.5e9",
    max_reflections: opt.MaxReflections = opt.DEFAULTS["max_reflections"],
    max_transmissions: opt.MaxTransmissions = opt.DEFAULTS["max_transmissions"],
    max_diffractions: opt.MaxDiffractions = opt.DEFAULTS["max_diffractions"],
    max_depth: opt.MaxDepth = opt.DEFAULTS["max_depth"],
    lit_region: opt.LitRegion = opt.DEFAULTS["lit_region"],
    diffraction_model: opt.DiffractionModel = opt.DEFAULTS["diffraction_model"],
    pruning: opt.Pruning = opt.DEFAULTS["pruning"],
    surface_model: opt.SurfaceModel = opt.DEFAULTS["surface_model"],
    antenna: opt.Antenna = None,
    budget: opt.Budget = None,
    out: opt.Out = None,
    as_json: opt.Json = False,
) -> None:
    """Deterministic paths from one transmitter to receivers: LOS, reflections, transmissions,
    UTD edge diffractions."""
    from raypath.cli.antennas import antenna_option
    from raypath.simulator.scene.devices import Receivers, Transmitter

    report = Report("paths", as_json)
    with user_errors():
        f = parse_frequency(frequency)
        check_number(budget, "--budget", "s", 0.0, low_open=True)
        solver = make_solver(max_reflections, max_transmissions, max_depth, max_diffractions,
                             lit_region, diffraction_model, pruning, surface_model)
        solver.budget_s = budget
        ant = antenna_option(antenna, None)
        folder = out_folder(out) if out is not None else None
        loaded = load_scene_cli(scene, report)
        tx_pos, tx_label = transmitters(loaded, tx)
        points, labels = receivers(loaded, rx, rx_file, rx_line, rx_grid)
        report.warn_all(device_warnings(loaded, tx_pos, "transmitter", tx_label))
        report.warn_all(device_warnings(loaded, points, "receiver", labels))
        result = solver(loaded, Transmitter(tuple(tx_pos[0]), antenna=ant),
                        Receivers(points, antenna=ant), f)
        report.warn_all(result.metadata.get("warnings", []))
        report.warn_all(no_path_warnings(result.rx, labels, len(points)))
        report.facts(result.metadata)
        if folder is not None:
            with report.stage("output"):
                write_paths_folder(result, folder, report, labels)
    if not as_json and out_console.is_terminal:
        _print_table(result, report.say)
    else:
        report.say(f"{result.num_paths} paths to {len(points)} receivers at {f:.6g} Hz")
    report.finish(folder, scene=loaded.name, frequency_hz=f, transmitter=tx_pos[0].tolist(),
                  paths=result.num_paths, receivers=per_receiver_summary(result, labels),
                  solver=result.metadata.get("solver"))
