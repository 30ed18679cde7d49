"""Job kinds of the service: request models, checks against the limits, and runners.

A runner is ``runner(request: dict, out_dir: Path, progress: Callable[[float], None])
-> dict of timings [s]``; it runs in a job process (:mod:`raypath.api.workers`), writes its
result files atomically into ``out_dir`` (``result.json``, and ``result.npz`` /
``result.png`` where the kind has them) and raises :class:`JobInputError` for input
that can only be checked once the scene is loaded.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Runner = Callable[[dict, Path, Callable[[float], None]], dict]

MAX_COORDINATE_M = 1e7
Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M,
                                    allow_inf_nan=False, description="[m]")]
Point = tuple[Coordinate, Coordinate, Coordinate]
Frequency = Annotated[float, Field(ge=1e6, le=1e12, allow_inf_nan=False,
                                   description="Frequency [Hz], 1 MHz to 1 THz.")]
STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)
"""Request models: no unknown field, no NaN or infinity in any number."""
MAX_TIME_BINS = 10_000_000
"""Most histogram bins of one optical impulse response (per pair and order)."""
C0 = 299_792_458.0

_ABSOLUTE_PATH = re.compile(r"(?<![\w.])/(?:[^\s'\"():,;]+/)+([^\s'\"():,;/]*)")


def public_message(message: str, data_dir: str | Path | None = None) -> str:
    """``message`` without server paths: every absolute path becomes its last part."""
    text = str(message)
    if data_dir is not None:
        text = text.replace(str(Path(data_dir).resolve()), "").replace(str(data_dir), "")
    return _ABSOLUTE_PATH.sub(lambda m: m.group(1) or "<path>", text)


class JobInputError(ValueError):
    """Input that fails once the job runs (reported as the job's error, state failed)."""


class CoverageRequest(BaseModel):
    """A coverage-map job: the parameters of ``raypath coverage``, units in the names."""

    model_config = ConfigDict(**STRICT, json_schema_extra={"examples": [{
        "scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "frequency_hz": 3.5e9,
        "height_m": 1.5, "cell_m": 2.0, "max_reflections": 2}]})

    scene: str = Field(description="Scene id from POST /v1/scenes, shipped name or sionna:NAME.",
                       min_length=1, max_length=200)
    tx: Point | None = Field(None, description="Transmitter position [m].")
    transmitters: list[Point] | None = Field(None, description="Several transmitters [m].",
                                             max_length=16)
    frequency_hz: Frequency
    height_m: float = Field(1.5, ge=-1e5, le=1e5, description=(
        "Height of the receiver plane [m], within the scene's height range (widened by "
        "its height, at least 100 m)."))
    cell_m: float = Field(1.0, ge=1e-3, le=1e5, description="Cell size [m], 1 mm to 100 km.")
    bounds_m: tuple[Coordinate, Coordinate, Coordinate, Coordinate] | None = Field(
        None, description="[xmin, ymin, xmax, ymax] [m]; default: the scene's footprint.")
    max_reflections: int = Field(3, ge=0)
    max_diffractions: int = Field(0, ge=0, le=2, description=(
        "Most edge diffractions per path (at most RAYPATH_MAX_COVERAGE_DIFFRACTIONS)."))
    max_transmissions: int = Field(0, ge=0)
    max_depth: int | None = Field(None, ge=0)
    diffraction_lit_region: bool = Field(True, description="Diffraction outside the shadow too.")
    diffraction_model: Literal["luebbers", "holm", "pec", "sionna"] = Field(
        "luebbers", description="Lossy-wedge diffraction coefficient.")
    sub_samples: int = Field(1, ge=1, le=8, description="k x k points averaged per cell.")
    cell_average: Literal["points", "adaptive", "area"] = Field("points", description=(
        "points: k x k points per cell; adaptive: cell corners, refined with k x k points at "
        "shadow and footprint boundaries; area: exact area average from each path's lit "
        "region on the grid plane (k x k points only next to the transmitter)."))
    tx_power_dbm: float = Field(0.0, ge=-100, le=100, description="Transmit power [dBm].")

    @model_validator(mode="after")
    def _one_way_to_give_transmitters(self):
        if (self.tx is None) == (self.transmitters is None):
            raise ValueError("give exactly one of tx and transmitters")
        if self.transmitters is not None and not self.transmitters:
            raise ValueError("transmitters must not be empty")
        return self

    def positions(self) -> list[Point]:
        return [self.tx] if self.tx is not None else list(self.transmitters or [])


def check_coverage(req: CoverageRequest, settings, bounds_m: list[list[float]], ApiError,
                   branching: dict | None = None) -> dict:
    """Limits that need the scene: positions inside it, grid size, orders, and the
    a-priori cost (with the scene's ``branching``)."""
    check_orders(req, settings, ApiError)
    if req.max_diffractions > settings.max_coverage_diffractions:
        raise ApiError(422, f"max_diffractions: {req.max_diffractions} exceeds the limit of "
                            f"{settings.max_coverage_diffractions} for coverage maps "
                            f"(RAYPATH_MAX_COVERAGE_DIFFRACTIONS)")
    for k, p in enumerate(req.positions()):
        check_inside("tx" if req.tx is not None else f"transmitters[{k}]", p, bounds_m, ApiError)
    lo, hi = bounds_m
    margin = max(100.0, hi[2] - lo[2])
    if not lo[2] - margin <= req.height_m <= hi[2] + margin:
        raise ApiError(422, f"height_m: {req.height_m:g} m is outside the scene's height range "
                            f"[{lo[2]:g}, {hi[2]:g}] m widened by {margin:g} m")
    box = list(req.bounds_m) if req.bounds_m else [lo[0], lo[1], hi[0], hi[1]]
    if not (box[2] > box[0] and box[3] > box[1]):
        raise ApiError(422, "bounds_m: need xmin < xmax and ymin < ymax [m]")
    # counted in float (finite: coordinates and cell size are bounded) before any int()
    cells = math.ceil((box[2] - box[0]) / req.cell_m) * math.ceil((box[3] - box[1]) / req.cell_m)
    if req.cell_average == "points":
        cells *= req.sub_samples ** 2
    if not cells <= settings.max_cells:
        raise ApiError(422, f"cell_m: the grid has {float(cells):.4g} points (cells x "
                            f"sub_samples^2), over the limit of {settings.max_cells:,} "
                            f"(RAYPATH_MAX_CELLS)")
    if branching is not None:
        from raypath.simulator import budget

        levels = _tree_levels(req, branching)
        points = int(cells) * len(req.positions())
        if req.cell_average == "area":
            estimate = budget.area_cells(int(min(sum(levels), 1e18)), points)
        else:
            estimate = budget.tree_pairs(levels, points)
        check_a_priori(estimate, levels, settings, ApiError)
    return {**req.model_dump(), "bounds_m": box, "transmitters": req.positions()}


FAR_OVER = 100.0
"""A request is refused before any job when its a-priori estimate exceeds this many
times the job's wall-time limit, or its tree this many times the candidate cap (the
estimate may be off by a factor of tens; the job's own projection is finer)."""


def _tree_levels(req, branching: dict) -> list[float]:
    from raypath.simulator.paths.cost_model import Branching, level_sizes

    return level_sizes(Branching(**branching), req.max_reflections, req.max_transmissions,
                       req.max_diffractions, req.max_depth)


def check_a_priori(estimate, levels: list[float], settings, ApiError) -> None:
    """422 when the a-priori tree or time is far over the limits (:data:`FAR_OVER`)."""
    from raypath.simulator.paths.candidates import MAX_CANDIDATES

    total = sum(levels)
    if total > FAR_OVER * MAX_CANDIDATES:
        raise ApiError(422, f"max_reflections, max_transmissions, max_diffractions, max_depth: "
                            f"the path tree would have about {total:.2g} candidate sequences "
                            f"in this scene (a-priori estimate), far over the limit of "
                            f"{MAX_CANDIDATES:,}; lower the orders")
    if settings.job_wall_s and estimate.seconds > FAR_OVER * settings.job_wall_s:
        raise ApiError(422, f"the request would take about {estimate.seconds:.3g} s "
                            f"({estimate.work}; a-priori estimate), far over the job limit of "
                            f"{settings.job_wall_s:g} s (RAYPATH_JOB_WALL_S); lower the "
                            f"orders, receivers or cells")


def check_orders(req, settings, ApiError) -> None:
    """422 when an interaction order of the request exceeds RAYPATH_MAX_ORDER."""
    for name in ("max_reflections", "max_transmissions", "max_depth"):
        value = getattr(req, name)
        if value is not None and value > settings.max_order * (2 if name == "max_depth" else 1):
            limit = settings.max_order * (2 if name == "max_depth" else 1)
            raise ApiError(422, f"{name}: {value} exceeds the limit of {limit} "
                                f"(RAYPATH_MAX_ORDER)")


MAST_FRACTION = 0.1
"""How far above the scene's highest point a device may stand, as a fraction of the
scene's larger horizontal extent (a mast on the highest roof of a city)."""


def check_inside(name: str, point, bounds_m: list[list[float]], ApiError) -> None:
    """422 unless ``point`` lies inside the scene's bounding box (1 % margin), or above
    it by at most :data:`MAST_FRACTION` of its larger horizontal extent."""
    lo, hi = bounds_m
    margin = [0.01 * (h - l) + 1e-9 for l, h in zip(lo, hi)]
    above = max(margin[2], MAST_FRACTION * max(hi[0] - lo[0], hi[1] - lo[1]))
    top = [hi[0] + margin[0], hi[1] + margin[1], hi[2] + above]
    if not all(l - m <= p <= t for p, l, t, m in zip(point, lo, top, margin)):
        raise ApiError(422, f"{name}: position {list(point)} is outside the scene bounds "
                            f"{bounds_m} m")


def run_coverage(request: dict[str, Any], out_dir: Path, progress) -> dict[str, float]:
    from raypath.simulator.coverage.solver import CoverageSolver
    from raypath.simulator.coverage.grid import plane_grid
    from raypath.simulator.errors import RaypathError
    from raypath.api.warm import job_scene
    from raypath.simulator.io.coverage_io import coverage_npz_bytes, coverage_png_bytes, summary
    from raypath.simulator.io.files import write_atomic

    t0 = time.perf_counter()
    try:
        scene = job_scene(request["scene_load"])
        grid = plane_grid(request["bounds_m"], request["height_m"], request["cell_m"])
        solver = CoverageSolver(max_num_reflections=request["max_reflections"],
                                max_num_transmissions=request["max_transmissions"],
                                max_depth=request["max_depth"],
                                sub_samples=request["sub_samples"],
                                cell_average=request.get("cell_average", "points"),
                                tx_power_dbm=request["tx_power_dbm"],
                                max_num_diffractions=request.get("max_diffractions", 0),
                                diffraction_lit_region=request.get("diffraction_lit_region",
                                                                   True),
                                diffraction_model=request.get("diffraction_model", "luebbers"))
    except RaypathError as exc:
        raise JobInputError(str(exc)) from None
    t1 = time.perf_counter()
    cmap = solver(scene, request["transmitters"], grid, request["frequency_hz"],
                  progress=lambda f: progress(0.95 * f))
    t2 = time.perf_counter()
    write_atomic(out_dir / "result.npz", coverage_npz_bytes(cmap))
    write_atomic(out_dir / "result.png", coverage_png_bytes(cmap, scene))
    write_atomic(out_dir / "result.json", json.dumps(summary(cmap), allow_nan=False).encode())
    return {"load_s": t1 - t0, "solve_s": t2 - t1, "write_s": time.perf_counter() - t2}


class PathsRequest(BaseModel):
    """A paths request: the parameters of ``raypath paths``, units in the names."""

    model_config = ConfigDict(**STRICT, json_schema_extra={"examples": [{
        "scene": "street_canyon", "tx": [-60.0, 0.0, 8.0], "receivers": [[40.0, 2.0, 1.5]],
        "frequency_hz": 3.5e9, "max_reflections": 2}]})

    scene: str = Field(description="Scene id from POST /v1/scenes, shipped name or sionna:NAME.",
                       min_length=1, max_length=200)
    tx: Point = Field(description="Transmitter position [m].")
    receivers: list[Point] = Field(min_length=1, description="Receiver positions [m].")
    frequency_hz: Frequency
    max_reflections: int = Field(3, ge=0)
    max_diffractions: int = Field(0, ge=0, le=2, description="Most edge diffractions per path.")
    max_transmissions: int = Field(0, ge=0)
    max_depth: int | None = Field(None, ge=0)
    diffraction_lit_region: bool = Field(True, description="Diffraction outside the shadow too.")
    diffraction_model: Literal["luebbers", "holm", "pec", "sionna"] = Field(
        "luebbers", description="Lossy-wedge diffraction coefficient.")


def check_paths(req: PathsRequest, settings, bounds_m: list[list[float]], ApiError,
                branching: dict | None = None) -> dict:
    """Limits that need the scene: positions, receivers, orders, a-priori cost."""
    check_orders(req, settings, ApiError)
    if len(req.receivers) > settings.max_receivers:
        raise ApiError(422, f"receivers: {len(req.receivers):,} exceed the limit of "
                            f"{settings.max_receivers:,} (RAYPATH_MAX_RECEIVERS)")
    check_inside("tx", req.tx, bounds_m, ApiError)
    for k, p in enumerate(req.receivers):
        check_inside(f"receivers[{k}]", p, bounds_m, ApiError)
    if branching is not None:
        from raypath.simulator import budget

        levels = _tree_levels(req, branching)
        check_a_priori(budget.tree_pairs(levels, len(req.receivers)), levels, settings,
                       ApiError)
    return req.model_dump()


def compute_paths(request: dict[str, Any]):
    """The PathSet of a checked paths request (raises JobInputError on bad geometry); its
    ``metadata["warnings"]`` also names devices inside buildings and receivers no path
    reaches."""
    from raypath.simulator.errors import RaypathError
    from raypath.api.warm import job_scene
    from raypath.simulator.paths.solver import PathSolver
    from raypath.simulator.scene.checks import device_warnings, no_path_warnings

    try:
        scene = job_scene(request["scene_load"])
        solver = PathSolver(max_num_reflections=request["max_reflections"],
                            max_num_transmissions=request["max_transmissions"],
                            max_depth=request["max_depth"],
                            max_num_diffractions=request.get("max_diffractions", 0),
                            diffraction_lit_region=request.get("diffraction_lit_region", True),
                            diffraction_model=request.get("diffraction_model", "luebbers"))
        paths = solver(scene, request["tx"], request["receivers"], request["frequency_hz"])
    except RaypathError as exc:
        raise JobInputError(str(exc)) from None
    labels = [f"receivers[{k}]" for k in range(len(request["receivers"]))]
    paths.metadata["warnings"] = [
        *device_warnings(scene, [request["tx"]], "transmitter", ["tx"]),
        *device_warnings(scene, request["receivers"], "receiver", labels),
        *no_path_warnings(paths.rx, labels, len(labels)), *paths.metadata.get("warnings", [])]
    return paths


def paths_result(paths) -> dict[str, Any]:
    """The JSON result of a paths request: the path set's document and its ``warnings``."""
    from raypath.simulator.io.paths_io import pathset_to_json

    return {**pathset_to_json(paths), "warnings": list(paths.metadata.get("warnings", []))}


def run_paths(request: dict[str, Any], out_dir: Path, progress) -> dict[str, float]:
    from raypath.simulator.io.files import write_atomic
    from raypath.simulator.io.paths_io import paths_npz_bytes

    t0 = time.perf_counter()
    paths = compute_paths(request)
    t1 = time.perf_counter()
    write_atomic(out_dir / "result.npz", paths_npz_bytes(paths))
    write_atomic(out_dir / "result.json", json.dumps(paths_result(paths),
                                                     allow_nan=False).encode())
    return {"solve_s": t1 - t0, "write_s": time.perf_counter() - t1}


class OpticalIrRequest(BaseModel):
    """An optical impulse-response job: the parameters of ``raypath ir``."""

    model_config = ConfigDict(**STRICT, json_schema_extra={"examples": [{
        "scene": "barry1993_a", "method": "receiver", "paths": 100000, "bounces": 5,
        "bin_width_s": 2e-10, "seed": 1}]})

    scene: str = Field(description="Scene id, shipped name (e.g. barry1993_a) or sionna:NAME.",
                       min_length=1, max_length=200)
    sources: list[dict[str, Any]] | None = Field(
        None, max_length=16, description="Sources {position [m], direction, lambertian_order, "
                                         "power_w [W]}; default: the scene's.")
    receivers: list[dict[str, Any]] | None = Field(
        None, max_length=64, description="Receivers {position [m], normal, area_m2 [m^2], "
                                         "fov_deg [deg], ...}; default: the scene's.")
    method: Literal["emitter", "receiver"] = "receiver"
    paths: int = Field(100_000, ge=1, description="Paths per source (emitter) or receiver.")
    bounces: int = Field(5, ge=0, le=100, description="Bounce budget K (orders 0..K).")
    bin_width_s: float = Field(2e-10, ge=1e-13, le=1e-6,
                               description="Histogram bin width [s], 0.1 ps to 1 us.")
    seed: int | None = Field(None, ge=0)
    default_reflectance: float | None = Field(None, ge=0, le=1)


def check_optical(req: OpticalIrRequest, settings, bounds_m, ApiError) -> dict:
    """Limits that need the scene: path count, devices (parsed as the job will parse
    them, positions inside the scene) and the histogram's size."""
    from raypath.simulator.optical.setup import OpticalError, parse_receiver, parse_source

    if req.paths > settings.max_optical_paths:
        raise ApiError(422, f"paths: {req.paths:,} exceed the limit of "
                            f"{settings.max_optical_paths:,} (RAYPATH_MAX_OPTICAL_PATHS)")
    for kind, parse in (("sources", parse_source), ("receivers", parse_receiver)):
        for k, spec in enumerate(getattr(req, kind) or []):
            try:
                device = parse(spec, k)
            except OpticalError as exc:
                raise ApiError(422, f"{kind}[{k}]: {exc}") from None
            if "position" in spec:
                check_inside(f"{kind}[{k}].position", device.position, bounds_m, ApiError)
    lo, hi = bounds_m
    diagonal = math.dist(lo, hi)
    bins = (req.bounces + 2) * diagonal / C0 / req.bin_width_s
    if not bins <= MAX_TIME_BINS:
        raise ApiError(422, f"bin_width_s: {req.bin_width_s:g} s gives about {bins:.3g} bins over "
                            f"{req.bounces} bounces in this scene, over {MAX_TIME_BINS:,}; use "
                            f"wider bins [s]")
    return req.model_dump()


def run_optical_ir(request: dict[str, Any], out_dir: Path, progress) -> dict[str, float]:
    from raypath.api.warm import job_scene
    from raypath.simulator.io.files import write_atomic
    from raypath.simulator.io.optical_io import h_npz_bytes, plot_png_bytes, summary
    from raypath.simulator.optical.setup import (OpticalError, device_warnings, make_grid,
                                                 parse_receiver, parse_source, prepare,
                                                 scene_devices)
    from raypath.simulator.optical.montecarlo import impulse_response
    from raypath.simulator.plan import plan_optical

    t0 = time.perf_counter()
    try:
        scene = job_scene(request["scene_load"])
        sources, receivers = scene_devices(scene)
        if request["sources"]:
            sources = [parse_source(s, k) for k, s in enumerate(request["sources"])]
        if request["receivers"]:
            receivers = [parse_receiver(r, k) for k, r in enumerate(request["receivers"])]
        opt = prepare(scene, sources, receivers,
                      default_reflectance=request["default_reflectance"])
        grid = make_grid(scene, sources, receivers, request["bin_width_s"], request["bounces"],
                         None, n_pairs=opt.n_pairs)
    except OpticalError as exc:
        raise JobInputError(str(exc)) from None
    t1 = time.perf_counter()
    plan = plan_optical(request["method"], request["bounces"])
    res = impulse_response(opt, request["method"], request["paths"], request["bounces"], grid,
                           seed=request["seed"], progress=lambda f, _err: progress(0.95 * f))
    t2 = time.perf_counter()
    res = dataclasses.replace(res, metadata={
        "plan": plan.as_dict(),
        "timings_s": {"load": round(t1 - t0, 6), "geometric_and_physical": round(t2 - t1, 6)}})
    write_atomic(out_dir / "result.npz", h_npz_bytes(res))
    write_atomic(out_dir / "result.png", plot_png_bytes(res, scene=scene.name))
    write_atomic(out_dir / "result.json",
                 json.dumps(summary(res, {"scene": scene.name},
                                    device_warnings(scene, sources, receivers)),
                            allow_nan=False).encode())
    return {"load_s": t1 - t0, "solve_s": t2 - t1, "write_s": time.perf_counter() - t2}


RUNNERS: dict[str, Runner] = {"coverage": run_coverage, "paths": run_paths,
                              "optical-ir": run_optical_ir}
"""Job kind -> runner."""
