"""The options every command shares: one name, one default and one help text each.

See README, "CLI vocabulary". Orders and models have the same defaults in
``paths``, ``cir``, ``coverage`` and ``radar`` (``radar`` takes a scene's ``radar:``
block first); ``tunnel`` keeps its own reflection default (a tunnel needs tens).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from raypath.simulator.paths.models import DIFFRACTION_MODELS, SURFACE_MODELS

DIFFRACTION_CHOICES = tuple(DIFFRACTION_MODELS)
PRUNING_CHOICES = ("auto", "none", "beam", "graph")
SURFACE_CHOICES = tuple(SURFACE_MODELS)

SceneArg = Annotated[str, typer.Argument(
    metavar="SCENE", help="Scene file, shipped scene name, or sionna:NAME.")]

Tx = Annotated[str | None, typer.Option(
    "--tx", metavar="X,Y,Z|NAME",
    help="Transmitter position [m], or the name of a scene transmitter (default: the "
         "scene's first).")]
TxList = Annotated[list[str] | None, typer.Option(
    "--tx", metavar="X,Y,Z|NAME",
    help="Transmitter position [m] or scene transmitter name; repeat for several (default: "
         "the scene's transmitters).")]
Rx = Annotated[list[str] | None, typer.Option(
    "--rx", metavar="X,Y,Z|NAME",
    help="Receiver position [m] or scene receiver name; repeat for several (default: the "
         "scene's receivers).")]
RxFile = Annotated[Path | None, typer.Option(
    "--rx-file", metavar="CSV", help="Receiver positions x,y,z [m], one per line.")]
RxLine = Annotated[str | None, typer.Option(
    "--rx-line", metavar="X0,Y0,Z0:X1,Y1,Z1:N",
    help="N receivers evenly spaced from the first point to the second, both included [m].")]
RxGrid = Annotated[str | None, typer.Option(
    "--rx-grid", metavar="XMIN,YMIN,XMAX,YMAX:NX,NY:Z",
    help="NX x NY receivers on a horizontal grid (edges included) at height Z [m].")]

Frequency = Annotated[str, typer.Option(
    "--frequency", metavar="HZ",
    help="Carrier frequency [Hz]; SI suffixes accepted (3.5e9, 3.5GHz, 900MHz).")]

MaxReflections = Annotated[int, typer.Option(
    "--max-reflections", min=0, max=100, help="Most specular reflections per path [0-100].")]
MaxTransmissions = Annotated[int, typer.Option(
    "--max-transmissions", min=0, max=100,
    help="Most transmissions through faces per path [0-100].")]
MaxDiffractions = Annotated[int, typer.Option(
    "--max-diffractions", min=0, max=4,
    help="Most UTD edge diffractions per path, in any position [0-4].")]
MaxDepth = Annotated[int | None, typer.Option(
    "--max-depth", min=0, max=100,
    help="Most interactions per path in all, as Sionna's max_depth (default: the sum of "
         "the orders).")]
LitRegion = Annotated[bool, typer.Option(
    "--lit-region/--no-lit-region",
    help="Diffracted paths outside the incident shadow too (Sionna's "
         "diffraction_lit_region).")]
DiffractionModel = Annotated[str, typer.Option(
    "--diffraction-model", metavar="|".join(DIFFRACTION_CHOICES),
    help="Lossy-wedge diffraction coefficient: luebbers (textbook), holm (Holm 2000), pec, "
         "sionna (Sionna RT's combination).")]
Pruning = Annotated[str, typer.Option(
    "--pruning", metavar="|".join(PRUNING_CHOICES),
    help="Candidate generator: auto (the planner's choice: the visibility graph where its "
         "cost model says it pays, cached or built, else beam pruning, with the "
         "transmitter's exact visibility at the root for large scenes), none (brute "
         "force), beam, graph. Every choice gives the same paths.")]
SurfaceModel = Annotated[str, typer.Option(
    "--surface-model", metavar="|".join(SURFACE_CHOICES),
    help="Wall coefficients: sionna_slab (Sionna RT's single slab) or multilayer (the exact "
         "layer stack).")]
Antenna = Annotated[str | None, typer.Option(
    "--antenna", metavar="PATTERN[:POL]|CSV",
    help="Antenna at both ends: iso, dipole, hw_dipole or tr38901 with polarisation V, H, "
         "+45 or -45 (e.g. tr38901:+45; default iso:V), or a pattern table CSV.")]

Out = Annotated[Path | None, typer.Option(
    "--out", metavar="DIR", help="Output folder (created): result files and summary.json.")]
Json = Annotated[bool, typer.Option(
    "--json", help="Print the summary as JSON on stdout (the human summary goes to stderr).")]
Budget = Annotated[float | None, typer.Option(
    "--budget", metavar="SECONDS",
    help="Refuse runs estimated to take longer than this [s] (default RAYPATH_BUDGET_S or "
         "3600).")]
Workers = Annotated[int, typer.Option("--workers", min=1, max=256,
                                      help="Worker processes [1-256].")]

DEFAULTS = {"max_reflections": 3, "max_transmissions": 0, "max_diffractions": 0,
            "max_depth": None, "lit_region": True, "diffraction_model": "luebbers",
            "pruning": "auto", "surface_model": "sionna_slab"}
"""The shared defaults of the orders and models (paths, cir, coverage, radar)."""


def check_choice(value: str, choices: tuple[str, ...], option: str) -> str:
    """``value`` when it is one of ``choices``; a RaypathError naming ``option`` otherwise."""
    from raypath.simulator.errors import RaypathError

    if value not in choices:
        raise RaypathError(f"{option} {value!r}: use one of {', '.join(choices)}")
    return value


def check_models(diffraction_model: str, pruning: str, surface_model: str) -> None:
    check_choice(diffraction_model, DIFFRACTION_CHOICES, "--diffraction-model")
    check_choice(pruning, PRUNING_CHOICES, "--pruning")
    check_choice(surface_model, SURFACE_CHOICES, "--surface-model")
