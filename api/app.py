"""The raypath HTTP service (FastAPI): scenes, jobs, materials and a map viewer page.

Create it with :func:`create_app` and serve it with uvicorn (``raypath serve``).
Endpoints are versioned under ``/v1`` and documented by the generated OpenAPI
schema at ``/openapi.json`` (``/docs`` renders it).
"""

from __future__ import annotations

import importlib.resources
import json
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from raypath.api import jobs as job_kinds
from raypath.api.models import (ErrorBody, JobAccepted, JobStatus, MaterialInfo, SceneByName,
                                SceneInfo)
from raypath.api.scenes import UPLOAD_FORMATS, load_upload, resolve_reference
from raypath.api.settings import Settings
from raypath.api.store import JobStore
from raypath.api.workers import WorkerPool
from raypath.physics.materials import ITU_MATERIALS, ITU_P2040_REVISION
from raypath.simulator.errors import SceneError
from raypath.simulator.io.coverage_io import footprint_polygons
from raypath.simulator.io.scenes import load_scene, shipped_scenes


class ApiError(Exception):
    """An error answered with ``status`` and a JSON body ``{"detail": message}``."""

    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None):
        super().__init__(message)
        self.status, self.message, self.headers = status, message, headers or {}


class Service:
    """The state one app instance serves from: settings, job store, worker pool, and the
    helpers its routes share (scene lookup, submission, job and result lookup)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store = JobStore(settings.data_dir)
        self.pool = WorkerPool(self.store, settings.workers)
        self.scene_cache: dict[str, dict[str, Any]] = {}

    def require_key(self, request: Request) -> None:
        key = self.settings.api_key
        if key is not None and request.headers.get("x-api-key") != key:
            raise ApiError(401, "missing or wrong API key (header X-API-Key)")

    def scene_for_request(self, ref: str) -> dict[str, Any]:
        """The stored or shipped scene a job request names: its load reference and bounds."""
        stored = self.store.get_scene(ref)
        if ref in self.scene_cache and stored is None:
            return self.scene_cache[ref]
        try:
            target = resolve_reference(ref, stored)
        except SceneError as exc:
            raise ApiError(422, f"scene: {exc}") from None
        if stored is not None:
            entry = {"load": target, "bounds_m": stored["summary"]["bounds_m"]}
        else:
            try:
                scene = load_scene(target)
            except SceneError as exc:
                raise ApiError(422, f"scene: {exc}") from None
            entry = {"load": target, "bounds_m": scene.bounds.tolist()}
            self.scene_cache[ref] = entry
        return entry

    def submit(self, kind: str, request: dict[str, Any]) -> JobAccepted:
        job_id = self.store.submit(kind, request, self.settings.max_queue)
        if job_id is None:
            raise ApiError(429, f"the job queue is full ({self.settings.max_queue} queued); "
                                f"retry later",
                           headers={"Retry-After": str(self.settings.retry_after_s)})
        self.pool.wake()
        return JobAccepted(id=job_id, state="queued", status_url=f"/v1/jobs/{job_id}")

    def job_or_404(self, job_id: str) -> dict[str, Any]:
        job = self.store.get(job_id)
        if job is None:
            raise ApiError(404, f"no job with id {job_id!r}")
        return job

    def status(self, job_id: str) -> JobStatus:
        job = self.job_or_404(job_id)
        return JobStatus(**{k: job[k] for k in JobStatus.model_fields})

    def result_file(self, job_id: str, name: str) -> Path:
        job = self.job_or_404(job_id)
        if job["state"] != "done":
            raise ApiError(404 if job["state"] in ("failed", "cancelled") else 409,
                           f"job {job_id} is {job['state']}: no result"
                           + (f" ({job['error']})" if job["error"] else ""))
        path = self.store.job_dir(job_id) / name
        if not path.is_file():
            raise ApiError(404, f"job {job_id} ({job['kind']}) has no {name}")
        return path


ERRORS = {401: {"model": ErrorBody}, 404: {"model": ErrorBody}, 422: {"model": ErrorBody}}
"""Error responses every /v1 endpoint documents."""


def create_app(settings: Settings) -> FastAPI:
    """A service instance over ``settings.data_dir`` (created if missing)."""
    service = Service(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.recovered = service.store.recover()
        service.pool.start()
        yield
        service.pool.stop()

    app = FastAPI(title="raypath", version="0.1.0", lifespan=lifespan,
                  description="Radio and optical-wireless propagation jobs. Units are SI and "
                              "appear in the field names (frequency_hz, height_m, ...).")
    app.state.settings, app.state.store, app.state.pool = settings, service.store, service.pool
    _add_error_handlers(app)
    v1 = [Depends(service.require_key)]
    _add_basic_routes(app, service, v1)
    _add_scene_routes(app, service, v1)
    _add_job_routes(app, service, v1)
    return app


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return JSONResponse({"detail": exc.message}, status_code=exc.status, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        messages = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err.get("loc", ()) if p != "body")
            messages.append(f"{where or 'body'}: {err.get('msg')}")
        return JSONResponse({"detail": "; ".join(messages)}, status_code=422)


def _add_basic_routes(app: FastAPI, service: Service, v1: list) -> None:
    """Liveness, the viewer page and the material library."""
    settings, store, pool = service.settings, service.store, service.pool

    @app.get("/healthz", summary="Liveness and queue state")
    def healthz() -> dict[str, Any]:
        return {"status": "ok", "jobs": store.counts(), "running": pool.running(),
                "workers": settings.workers, "kinds": sorted(job_kinds.RUNNERS)}

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def index() -> HTMLResponse:
        page = importlib.resources.files("raypath.api").joinpath("static/index.html").read_text()
        return HTMLResponse(page)

    @app.get("/v1/materials", dependencies=v1, responses=ERRORS,
             summary="The ITU-R P.2040-3 material library with validity ranges")
    def materials() -> list[MaterialInfo]:
        out = []
        for name, m in sorted(ITU_MATERIALS.items().items()):
            out.append(MaterialInfo(
                name=name, revision=ITU_P2040_REVISION,
                validity_hz=[[r.f_min_hz, r.f_max_hz] for r in m.validity],
                coefficients=[list(r[2:]) for r in m.ranges]))
        return out


def _scene_info(scene, source: str) -> SceneInfo:
    summary = scene.summary()
    return SceneInfo(id=scene.content_hash, name=scene.name, source=source,
                     triangles=summary["triangles"], faces=summary["faces"],
                     wedges=summary["wedges"], bounds_m=summary["bounds_m"],
                     materials=[m["name"] for m in summary["materials"]],
                     warnings=summary["warnings"])


async def _read_body(request: Request, limit: int) -> bytes:
    """The request body, refused with 413 past ``limit`` bytes (declared or streamed)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise ApiError(413, f"upload of {declared} bytes exceeds the limit of "
                            f"{limit} bytes (RAYPATH_MAX_UPLOAD_BYTES)")
    body = bytearray()
    async for chunk in request.stream():
        body.extend(chunk)
        if len(body) > limit:
            raise ApiError(413, f"upload exceeds the limit of {limit} "
                                f"bytes (RAYPATH_MAX_UPLOAD_BYTES)")
    return bytes(body)


async def _scene_by_name(service: Service, body: bytes) -> SceneInfo:
    try:
        ref = SceneByName.model_validate_json(body).name
    except ValueError as exc:
        raise ApiError(422, f"body: expected {{\"name\": SCENE}}: "
                            f"{str(exc).splitlines()[0]}") from None
    try:
        path = resolve_reference(ref, None)
        scene = await run_in_threadpool(load_scene, path)
    except SceneError as exc:
        raise ApiError(422 if "unknown scene" in str(exc) or "sionna" in str(exc) else 404,
                       f"name: {exc}") from None
    info = _scene_info(scene, source=ref)
    service.store.put_scene(info.id, scene.name, ref, None, info.model_dump())
    return info


def _add_scene_routes(app: FastAPI, service: Service, v1: list) -> None:
    """Scene registration (upload or name), listing, details and footprints."""
    settings, store = service.settings, service.store

    @app.post("/v1/scenes", dependencies=v1, status_code=201,
              responses={**ERRORS, 413: {"model": ErrorBody}},
              summary="Register a scene: upload a file, or name a shipped or Sionna scene",
              openapi_extra={"requestBody": {"content": {
                  "application/json": {"schema": SceneByName.model_json_schema(),
                                       "example": {"name": "sionna:simple_street_canyon"}},
                  "application/octet-stream": {"schema": {"type": "string",
                                                          "format": "binary"}}}}})
    async def post_scene(request: Request,
                         format: str | None = Query(None, description=f"format of an uploaded "
                                                    f"file: {', '.join(UPLOAD_FORMATS)}")
                         ) -> SceneInfo:
        content_type = request.headers.get("content-type", "")
        body = await _read_body(request, settings.max_upload_bytes)
        if content_type.startswith("application/json") and format is None:
            return await _scene_by_name(service, body)
        if format is None:
            raise ApiError(422, "format: give ?format=... for an uploaded file "
                                f"({', '.join(UPLOAD_FORMATS)}), or a JSON body {{\"name\": ...}}")
        try:
            scene, file = await run_in_threadpool(load_upload, body, format,
                                                  settings.data_dir / "scenes")
        except SceneError as exc:
            raise ApiError(422, f"upload: {exc}") from None
        info = _scene_info(scene, source="upload")
        store.put_scene(info.id, scene.name, "upload", str(file), info.model_dump())
        return info

    @app.get("/v1/scenes", dependencies=v1, responses=ERRORS,
             summary="Shipped scene names and registered scenes")
    def list_scenes() -> dict[str, Any]:
        return {"shipped": shipped_scenes(), "registered": store.list_scenes()}

    @app.get("/v1/scenes/{scene_id}", dependencies=v1, responses=ERRORS,
             summary="A registered scene")
    def get_scene(scene_id: str) -> SceneInfo:
        stored = store.get_scene(scene_id)
        if stored is None:
            raise ApiError(404, f"no scene with id {scene_id!r}")
        return SceneInfo(**stored["summary"])

    @app.get("/v1/scenes/{scene_id}/footprint", dependencies=v1, responses=ERRORS,
             summary="Top view of a registered scene: roof triangles [[x, y] x 3] [m]")
    def scene_footprint(scene_id: str) -> dict[str, Any]:
        stored = store.get_scene(scene_id)
        if stored is None:
            raise ApiError(404, f"no scene with id {scene_id!r}")
        scene = load_scene(resolve_reference(scene_id, stored))
        polys = footprint_polygons(scene, scene.bounds[0, 2] + 1e-6 * scene.scale)
        return {"bounds_m": scene.bounds.tolist(),
                "triangles": [[[round(float(x), 3), round(float(y), 3)] for x, y in p]
                              for p in polys[:20000]]}


def _add_job_routes(app: FastAPI, service: Service, v1: list) -> None:
    """Job submission (coverage, paths, optical IR), status, cancellation and results."""
    settings = service.settings

    @app.post("/v1/coverage", dependencies=v1, status_code=202,
              responses={**ERRORS, 429: {"model": ErrorBody}},
              summary="Submit a coverage-map job (poll GET /v1/jobs/{id})")
    def post_coverage(req: job_kinds.CoverageRequest) -> JobAccepted:
        entry = service.scene_for_request(req.scene)
        request = job_kinds.check_coverage(req, settings, entry["bounds_m"], ApiError)
        return service.submit("coverage", {**request, "scene_load": entry["load"]})

    @app.post("/v1/paths", dependencies=v1,
              responses={**ERRORS, 202: {"model": JobAccepted}, 429: {"model": ErrorBody}},
              summary="Paths to a few receivers (answered at once) or many (a job, 202)")
    async def post_paths(req: job_kinds.PathsRequest) -> Any:
        entry = service.scene_for_request(req.scene)
        request = {**job_kinds.check_paths(req, settings, entry["bounds_m"], ApiError),
                   "scene_load": entry["load"]}
        if len(req.receivers) > settings.sync_max_receivers:
            return JSONResponse(service.submit("paths", request).model_dump(), status_code=202)
        try:
            paths = await run_in_threadpool(job_kinds.compute_paths, request)
        except job_kinds.JobInputError as exc:
            raise ApiError(422, str(exc)) from None
        return JSONResponse(job_kinds.paths_result(paths))

    @app.post("/v1/optical-ir", dependencies=v1, status_code=202,
              responses={**ERRORS, 429: {"model": ErrorBody}},
              summary="Submit an optical impulse-response job (Monte Carlo, per bounce order)")
    def post_optical_ir(req: job_kinds.OpticalIrRequest) -> JobAccepted:
        entry = service.scene_for_request(req.scene)
        request = job_kinds.check_optical(req, settings, entry["bounds_m"], ApiError)
        return service.submit("optical-ir", {**request, "scene_load": entry["load"]})

    @app.get("/v1/jobs/{job_id}", dependencies=v1, responses=ERRORS,
             summary="State, progress (0-1), timings and error of a job")
    def get_job(job_id: str) -> JobStatus:
        return service.status(job_id)

    @app.delete("/v1/jobs/{job_id}", dependencies=v1, responses=ERRORS,
                summary="Cancel a queued or running job")
    def cancel_job(job_id: str) -> JobStatus:
        service.job_or_404(job_id)
        service.pool.cancel(job_id)
        return service.status(job_id)

    _add_result_routes(app, service, v1)


def _add_result_routes(app: FastAPI, service: Service, v1: list) -> None:
    result_errors = {**ERRORS, 409: {"model": ErrorBody}}

    @app.get("/v1/jobs/{job_id}/result", dependencies=v1, responses=result_errors,
             summary="The result of a finished job (JSON)")
    def job_result(job_id: str) -> Any:
        return JSONResponse(json.loads(service.result_file(job_id, "result.json").read_text()))

    @app.get("/v1/jobs/{job_id}/result.npz", dependencies=v1, responses=result_errors,
             response_class=FileResponse, summary="The result arrays of a finished job (npz)")
    def job_result_npz(job_id: str) -> Response:
        return FileResponse(service.result_file(job_id, "result.npz"),
                            media_type="application/zip", filename=f"{job_id}.npz")

    @app.get("/v1/jobs/{job_id}/result.png", dependencies=v1, responses=result_errors,
             response_class=FileResponse, summary="The result picture of a finished job (PNG)")
    def job_result_png(job_id: str) -> Response:
        return FileResponse(service.result_file(job_id, "result.png"), media_type="image/png")
