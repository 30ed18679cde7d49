"""The raypath HTTP service (FastAPI): scenes, jobs, materials and a map viewer page.

Create it with :func:`create_app` and serve it with uvicorn (``raypath serve``).
Endpoints are versioned under ``/v1`` and documented by the generated OpenAPI
schema at ``/openapi.json`` (``/docs`` renders it).

The API process does no heavy work: it validates requests, streams bodies (bounded
by :class:`BodyLimit`) and hands every computation, including the parsing of an
upload and the synchronous paths request, to a limited worker process
(:mod:`raypath.api.workers`). Every failure the request causes is a 4xx naming the
field; a 5xx is a server fault, logged with a request id and answered without
internals.
"""

from __future__ import annotations

import asyncio
import importlib.resources
import json
import logging
import re
import uuid
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response

from raypath.api import jobs as job_kinds
from raypath.api.auth import Keys
from raypath.api.models import (ErrorBody, JobAccepted, JobStatus, MaterialInfo, SceneByName,
                                SceneInfo)
from raypath.api.scenes import (UPLOAD_FORMATS, is_scene_id, named_scene_path, register_named,
                                register_upload, sionna_scene_names)
from raypath.api.settings import Settings
from raypath.api.store import JobStore, QuotaError
from raypath.api.workers import LimitedCallError, Limits, WorkerPool
from raypath.physics.materials import ITU_MATERIALS, ITU_P2040_REVISION
from raypath.simulator.errors import SceneError
from raypath.simulator.io.scenes import shipped_scenes

log = logging.getLogger("raypath.api")
_JOB_ID = re.compile(r"^[0-9a-f]{32}$")


class ApiError(Exception):
    """An error answered with ``status`` and a JSON body ``{"detail": message}``."""

    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None):
        super().__init__(message)
        self.status, self.message, self.headers = status, message, headers or {}


class BodyLimit:
    """ASGI middleware: 413 for a body over its limit, declared or streamed, before it is
    read whole. Scene uploads (POST /v1/scenes) get ``upload_limit``, every other
    request ``body_limit``."""

    def __init__(self, app, body_limit: int, upload_limit: int) -> None:
        self.app, self.body_limit, self.upload_limit = app, body_limit, upload_limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        upload = scope["method"] == "POST" and scope["path"].rstrip("/") == "/v1/scenes"
        limit = self.upload_limit if upload else self.body_limit
        variable = "RAYPATH_MAX_UPLOAD_BYTES" if upload else "RAYPATH_MAX_BODY_BYTES"
        declared = dict(scope.get("headers") or []).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > limit:
            return await _send_error(send, 413, f"the body of {int(declared):,} bytes exceeds "
                                                f"the limit of {limit:,} bytes ({variable})")
        seen = 0

        async def limited_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise HTTPException(413, f"the body exceeds the limit of "
                                                      f"{limit:,} bytes ({variable})")
            return message

        return await self.app(scope, limited_receive, send)


async def _send_error(send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


class Service:
    """The state one app instance serves from: settings, keys, job store, worker pool,
    and the helpers its routes share (owners, scenes, submission, job and result lookup)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.keys = Keys(settings.api_key, settings.api_keys_file)
        self.store = JobStore(settings.data_dir)
        if settings.scheduler:
            from raypath.api.cluster import ClusterPool

            self.pool = ClusterPool(self.store, settings.scheduler,
                                    settings.workers if settings.workers > 1 else None,
                                    Limits.for_jobs(settings), Limits.for_uploads(settings),
                                    retention_s=settings.retention_s, sweep_s=settings.sweep_s)
        else:
            self.pool = WorkerPool(self.store, settings.workers, Limits.for_jobs(settings),
                                   Limits.for_uploads(settings),
                                   retention_s=settings.retention_s, sweep_s=settings.sweep_s)
        self.scenes_dir = settings.data_dir / "scenes"
        self._parsing: asyncio.Semaphore | None = None
        self._waiting = 0

    def owner(self, request: Request) -> str:
        """The owner of the request's key (a dependency of every /v1 route); 401 without."""
        owner = self.keys.owner(request.headers.get("x-api-key"))
        if owner is None:
            raise ApiError(401, "missing or wrong API key (header X-API-Key)")
        return owner

    async def in_worker(self, target, *args):
        """``target(*args)`` in a limited process, at most ``workers`` at once; 429 when
        ``max_queue`` calls already wait, 422 when it fails on its input or a limit."""
        if self._parsing is None:
            self._parsing = asyncio.Semaphore(max(1, self.settings.workers))
        if self._waiting >= self.settings.max_queue:
            raise ApiError(429, "too many scenes are being parsed; retry later",
                           headers={"Retry-After": str(self.settings.retry_after_s)})
        self._waiting += 1
        try:
            async with self._parsing:
                return await self.pool.call(target, *args)
        except LimitedCallError as exc:
            if exc.kind == "internal":
                raise
            raise ApiError(422, str(exc)) from None
        finally:
            self._waiting -= 1

    async def named_scene(self, ref: str) -> dict[str, Any]:
        """The stored record of a shipped or Sionna scene, registered on first use."""
        try:
            named_scene_path(ref)  # checks the name against the lists before any file
        except SceneError as exc:
            raise ApiError(422, str(exc)) from None
        stored = self.store.named_scene(ref)
        if stored is None:
            record = await self.in_worker(register_named, ref, str(self.scenes_dir))
            self.store.put_scene(record["id"], record["name"], ref, record["file"],
                                 record["summary"])
            stored = self.store.get_scene(record["id"])
        return stored

    async def scene_for_request(self, ref: str, owner: str) -> dict[str, Any]:
        """The scene a job request names: its id, load reference and bounds."""
        if is_scene_id(ref):
            stored = self.store.get_scene(ref, owner)
            if stored is None:
                raise ApiError(422, f"scene: no scene with id {ref!r}")
            if stored["source"] == "upload" and not Path(stored["file"] or "").is_file():
                raise ApiError(422, f"scene: the stored file of scene {ref} is gone; "
                                    f"upload it again")
        else:
            try:
                stored = await self.named_scene(ref)
            except ApiError as exc:
                raise ApiError(exc.status, f"scene: {exc.message}", exc.headers) from None
        return {"id": stored["id"], "load": stored["file"],
                "bounds_m": stored["summary"]["bounds_m"],
                "branching": stored["summary"].get("branching")}

    def submit(self, kind: str, request: dict[str, Any], owner: str, scene_id: str) -> str:
        try:
            job_id = self.store.submit(kind, request, self.settings.max_queue, owner, scene_id,
                                       self.settings.queue_per_key if self.keys.enabled
                                       else None)
        except QuotaError as exc:
            raise ApiError(429, str(exc),
                           headers={"Retry-After": str(self.settings.retry_after_s)}) from None
        self.pool.wake()
        return job_id

    def accepted(self, job_id: str) -> JobAccepted:
        return JobAccepted(id=job_id, state="queued", status_url=f"/v1/jobs/{job_id}")

    def job_or_404(self, job_id: str, owner: str) -> dict[str, Any]:
        job = self.store.get(job_id, owner) if _JOB_ID.match(job_id) else None
        if job is None:
            shown = repr(job_id) if len(job_id) <= 40 else f"{job_id[:40]!r}..."
            raise ApiError(404, f"no job with id {shown}")
        return job

    def status(self, job: dict[str, Any]) -> JobStatus:
        return JobStatus(**{k: job[k] for k in JobStatus.model_fields})

    def result_file(self, job_id: str, name: str, owner: str) -> Path:
        job = self.job_or_404(job_id, owner)
        if job["state"] != "done":
            raise ApiError(404 if job["state"] in ("failed", "cancelled") else 409,
                           f"job {job_id} is {job['state']}: no result"
                           + (f" ({job['error']})" if job["error"] else ""))
        path = self.store.result_dir(job_id) / name
        if not path.is_file():
            raise ApiError(404, f"job {job_id} ({job['kind']}) has no {name}")
        return path


ERRORS = {401: {"model": ErrorBody}, 404: {"model": ErrorBody}, 413: {"model": ErrorBody},
          422: {"model": ErrorBody}}
"""Error responses every /v1 endpoint documents."""


def _links(**targets: dict) -> dict[str, Any]:
    """OpenAPI links to the operations (by id) that take what a response returns."""
    return {"links": {name: {"operationId": op, **spec} for name, (op, spec) in targets.items()}}


JOB_LINKS = _links(
    status=("get_job", {"parameters": {"job_id": "$response.body#/id"}}),
    cancel=("delete_job", {"parameters": {"job_id": "$response.body#/id"}}),
    result=("get_job_result", {"parameters": {"job_id": "$response.body#/id"}}),
    result_npz=("get_job_result_npz", {"parameters": {"job_id": "$response.body#/id"}}),
    result_png=("get_job_result_png", {"parameters": {"job_id": "$response.body#/id"}}))
"""Links from a submission (202) to the job's status, cancellation and results."""

SCENE_LINKS = _links(
    details=("get_scene", {"parameters": {"scene_id": "$response.body#/id"}}),
    footprint=("get_scene_footprint", {"parameters": {"scene_id": "$response.body#/id"}}),
    forget=("delete_scene", {"parameters": {"scene_id": "$response.body#/id"}}),
    coverage=("post_coverage", {"requestBody": {"scene": "$response.body#/id"}}),
    paths=("post_paths", {"requestBody": {"scene": "$response.body#/id"}}),
    optical_ir=("post_optical_ir", {"requestBody": {"scene": "$response.body#/id"}}))
"""Links from a registered scene (201) to what takes its id."""


def create_app(settings: Settings) -> FastAPI:
    """A service instance over ``settings.data_dir`` (created if missing)."""
    service = Service(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.recovered = service.pool.start()
        yield
        service.pool.stop()

    app = FastAPI(title="raypath", version="0.1.0", lifespan=lifespan,
                  description="Radio and optical-wireless propagation jobs. Units are SI and "
                              "appear in the field names (frequency_hz, height_m, ...).")
    app.state.settings, app.state.store, app.state.pool = settings, service.store, service.pool
    app.add_middleware(BodyLimit, body_limit=settings.max_body_bytes,
                       upload_limit=settings.max_upload_bytes)
    _add_error_handlers(app, settings)
    v1 = [Depends(service.owner)]
    _add_basic_routes(app, service, v1)
    _add_scene_routes(app, service, v1)
    _add_job_routes(app, service)
    return app


def _add_error_handlers(app: FastAPI, settings: Settings) -> None:
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return JSONResponse({"detail": job_kinds.public_message(exc.message, settings.data_dir)},
                            status_code=exc.status, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        messages = []
        for err in exc.errors()[:10]:
            where = ".".join(str(p) for p in err.get("loc", ()) if p != "body")
            messages.append(f"{where[:100] or 'body'}: {str(err.get('msg'))[:200]}")
        return JSONResponse({"detail": "; ".join(messages)}, status_code=422)

    @app.exception_handler(Exception)
    async def _server_fault(request: Request, exc: Exception):
        request_id = uuid.uuid4().hex[:12]
        log.error("request %s %s %s failed", request_id, request.method, request.url.path,
                  exc_info=exc)
        return JSONResponse({"detail": "internal server error", "request_id": request_id},
                            status_code=500, headers={"X-Request-ID": request_id})


def _add_basic_routes(app: FastAPI, service: Service, v1: list) -> None:
    """Liveness, the viewer page and the material library."""
    settings, store, pool = service.settings, service.store, service.pool

    @app.get("/healthz", operation_id="healthz", summary="Liveness (and, without API keys, the queue state)")
    def healthz() -> dict[str, Any]:
        if service.keys.enabled:
            return {"status": "ok"}
        return {"status": "ok", "jobs": store.counts(), "running": pool.running(),
                "workers": pool.workers, "kinds": sorted(job_kinds.RUNNERS),
                "executor": "dask" if settings.scheduler else "local"}

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def index() -> HTMLResponse:
        page = importlib.resources.files("raypath.api").joinpath("static/index.html").read_text()
        return HTMLResponse(page)

    @app.get("/v1/materials", dependencies=v1, responses=ERRORS, operation_id="materials",
             summary="The ITU-R P.2040-3 material library with validity ranges")
    def materials() -> list[MaterialInfo]:
        out = []
        for name, m in sorted(ITU_MATERIALS.items().items()):
            out.append(MaterialInfo(
                name=name, revision=ITU_P2040_REVISION,
                validity_hz=[[r.f_min_hz, r.f_max_hz] for r in m.validity],
                coefficients=[list(r[2:]) for r in m.ranges]))
        return out


def _add_scene_routes(app: FastAPI, service: Service, v1: list) -> None:
    """Scene registration (upload or name), listing, details, footprints and release."""
    settings, store = service.settings, service.store

    @app.post("/v1/scenes", status_code=201, operation_id="post_scene",
              responses={**ERRORS, 429: {"model": ErrorBody}, 201: SCENE_LINKS},
              summary="Register a scene: upload a file, or name a shipped or Sionna scene",
              openapi_extra={"requestBody": {"content": {
                  "application/json": {"schema": _scene_name_schema(),
                                       "example": {"name": "sionna:simple_street_canyon"}},
                  "application/octet-stream": {"schema": {"type": "string",
                                                          "format": "binary"}}}}})
    async def post_scene(request: Request, owner: str = Depends(service.owner),
                         format: str | None = Query(None, max_length=20, description=(
                             f"format of an uploaded file: {', '.join(UPLOAD_FORMATS)}"))
                         ) -> SceneInfo:
        content_type = request.headers.get("content-type", "")
        if content_type.startswith("application/json") and format is None:
            body = await _read_json_body(request, settings.max_body_bytes)
            try:
                ref = SceneByName.model_validate_json(body).name
            except ValueError as exc:
                raise ApiError(422, f"body: expected {{\"name\": SCENE}}: "
                                    f"{str(exc).splitlines()[0]}") from None
            try:
                stored = await service.named_scene(ref)
            except ApiError as exc:
                raise ApiError(exc.status, f"name: {exc.message}", exc.headers) from None
            return SceneInfo(**stored["summary"])
        if format is None:
            raise ApiError(422, "format: give ?format=... for an uploaded file "
                                f"({', '.join(UPLOAD_FORMATS)}), or a JSON body {{\"name\": ...}}")
        if format.lower().lstrip(".") not in UPLOAD_FORMATS:
            raise ApiError(422, f"format: unsupported upload format {format!r}; supported: "
                                f"{', '.join(UPLOAD_FORMATS)}")
        incoming = await _body_to_file(request, service.scenes_dir)
        try:
            record = await service.in_worker(register_upload, str(incoming), format,
                                             str(service.scenes_dir))
        except ApiError as exc:
            raise ApiError(exc.status, f"upload: {exc.message}", exc.headers) from None
        finally:
            incoming.unlink(missing_ok=True)
        try:
            store.put_scene(record["id"], record["name"], "upload", record["file"],
                            record["summary"], owner, record["bytes"], settings.max_scenes,
                            settings.max_scene_bytes)
        except QuotaError as exc:
            raise ApiError(429, f"quota: {exc}") from None
        return SceneInfo(**record["summary"])

    @app.get("/v1/scenes", dependencies=v1, responses=ERRORS, operation_id="list_scenes",
             summary="Shipped scene names and the scenes this key registered")
    def list_scenes(owner: str = Depends(service.owner)) -> dict[str, Any]:
        return {"shipped": shipped_scenes(), "registered": store.list_scenes(owner)}

    def stored_or_404(scene_id: str, owner: str) -> dict[str, Any]:
        stored = store.get_scene(scene_id, owner) if is_scene_id(scene_id) else None
        if stored is None:
            shown = repr(scene_id) if len(scene_id) <= 80 else f"{scene_id[:80]!r}..."
            raise ApiError(404, f"no scene with id {shown}")
        return stored

    @app.get("/v1/scenes/{scene_id}", responses=ERRORS, summary="A registered scene",
             operation_id="get_scene")
    def get_scene(scene_id: str, owner: str = Depends(service.owner)) -> SceneInfo:
        return SceneInfo(**stored_or_404(scene_id, owner)["summary"])

    @app.delete("/v1/scenes/{scene_id}", responses=ERRORS, operation_id="delete_scene",
                summary="Forget an uploaded scene (its file goes once no job needs it)")
    def delete_scene(scene_id: str, owner: str = Depends(service.owner)) -> dict[str, Any]:
        stored = stored_or_404(scene_id, owner)
        if stored["source"] != "upload":
            raise ApiError(422, f"scene {scene_id} is a shipped or Sionna scene: nothing to "
                                f"delete")
        store.release_scene(scene_id, owner)
        return {"id": scene_id, "deleted": True}

    @app.get("/v1/scenes/{scene_id}/footprint", responses=ERRORS,
             operation_id="get_scene_footprint",
             summary="Top view of a registered scene: roof triangles [[x, y] x 3] [m]")
    def scene_footprint(scene_id: str, owner: str = Depends(service.owner)) -> Response:
        stored = stored_or_404(scene_id, owner)
        path = service.scenes_dir / f"{stored['id']}.footprint.json"
        if not path.is_file():
            raise ApiError(404, f"the stored footprint of scene {scene_id} is gone; register "
                                f"the scene again")
        return Response(path.read_bytes(), media_type="application/json")


def _scene_name_schema() -> dict[str, Any]:
    """The JSON body of a registration by name, listing the names this server knows."""
    schema = SceneByName.model_json_schema()
    names = shipped_scenes() + [f"sionna:{n}" for n in sionna_scene_names()]
    schema["properties"]["name"]["enum"] = names
    return schema


async def _read_json_body(request: Request, limit: int) -> bytes:
    body = bytearray()
    async for chunk in request.stream():
        body.extend(chunk)
        if len(body) > limit:
            raise ApiError(413, f"the body exceeds the limit of {limit:,} bytes "
                                f"(RAYPATH_MAX_BODY_BYTES)")
    return bytes(body)


async def _body_to_file(request: Request, folder: Path) -> Path:
    """Stream the body into a server-named file (the upload limit is the middleware's)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f".incoming-{uuid.uuid4().hex}"
    try:
        with open(path, "wb") as f:
            async for chunk in request.stream():
                f.write(chunk)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path


def _add_job_routes(app: FastAPI, service: Service) -> None:
    """Job submission (coverage, paths, optical IR), status, cancellation and results."""
    settings = service.settings
    submit_errors = {**ERRORS, 429: {"model": ErrorBody}}

    @app.post("/v1/coverage", status_code=202, operation_id="post_coverage",
              responses={**submit_errors, 202: JOB_LINKS},
              summary="Submit a coverage-map job (poll GET /v1/jobs/{id})")
    async def post_coverage(req: job_kinds.CoverageRequest,
                            owner: str = Depends(service.owner)) -> JobAccepted:
        entry = await service.scene_for_request(req.scene, owner)
        request = job_kinds.check_coverage(req, settings, entry["bounds_m"], ApiError,
                                           entry["branching"])
        return service.accepted(service.submit("coverage", {**request, "scene_load":
                                                            entry["load"]}, owner, entry["id"]))

    @app.post("/v1/paths", operation_id="post_paths",
              responses={**submit_errors, 202: {"model": JobAccepted, **JOB_LINKS}},
              summary="Paths: answered at once when a small request's job ends within "
                      "RAYPATH_SYNC_WAIT_S, else a job (202)")
    async def post_paths(req: job_kinds.PathsRequest,
                         owner: str = Depends(service.owner)) -> Any:
        entry = await service.scene_for_request(req.scene, owner)
        request = {**job_kinds.check_paths(req, settings, entry["bounds_m"], ApiError,
                                           entry["branching"]),
                   "scene_load": entry["load"]}
        job_id = service.submit("paths", request, owner, entry["id"])
        accepted = JSONResponse(service.accepted(job_id).model_dump(), status_code=202)
        if len(req.receivers) > settings.sync_max_receivers:
            return accepted
        job = await _wait_for(service, job_id, settings.sync_wait_s)
        if job["state"] == "done":
            return JSONResponse(json.loads(
                service.result_file(job_id, "result.json", owner).read_text()))
        if job["state"] == "failed":
            if job["error_kind"] == "internal":
                raise RuntimeError(f"paths job {job_id} failed: {job['error']}")
            raise ApiError(422, job["error"] or "the paths job failed")
        return accepted

    @app.post("/v1/optical-ir", status_code=202, operation_id="post_optical_ir",
              responses={**submit_errors, 202: JOB_LINKS},
              summary="Submit an optical impulse-response job (Monte Carlo, per bounce order)")
    async def post_optical_ir(req: job_kinds.OpticalIrRequest,
                              owner: str = Depends(service.owner)) -> JobAccepted:
        entry = await service.scene_for_request(req.scene, owner)
        request = job_kinds.check_optical(req, settings, entry["bounds_m"], ApiError)
        return service.accepted(service.submit("optical-ir", {**request, "scene_load":
                                                              entry["load"]}, owner,
                                               entry["id"]))

    @app.get("/v1/jobs/{job_id}", responses=ERRORS, operation_id="get_job",
             summary="State, progress (0-1), timings and error of a job")
    def get_job(job_id: str, owner: str = Depends(service.owner)) -> JobStatus:
        return service.status(service.job_or_404(job_id, owner))

    @app.delete("/v1/jobs/{job_id}", responses=ERRORS, operation_id="delete_job",
                summary="Cancel a queued or running job; delete a finished job and its results")
    def delete_job(job_id: str, owner: str = Depends(service.owner)) -> JobStatus:
        job = service.job_or_404(job_id, owner)
        if job["state"] in ("queued", "running"):
            service.pool.cancel(job_id)
            return service.status(service.job_or_404(job_id, owner))
        service.store.delete_job(job_id)
        return service.status(job)

    _add_result_routes(app, service)


async def _wait_for(service: Service, job_id: str, wait_s: float) -> dict[str, Any]:
    """The job once it has ended, or as it is after ``wait_s`` seconds."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait_s
    while True:
        job = service.store.get(job_id)
        if job["state"] in ("done", "failed", "cancelled") or loop.time() > deadline:
            return job
        await asyncio.sleep(0.02)


def _add_result_routes(app: FastAPI, service: Service) -> None:
    result_errors = {**ERRORS, 409: {"model": ErrorBody}}

    @app.get("/v1/jobs/{job_id}/result", responses=result_errors, operation_id="get_job_result",
             summary="The result of a finished job (JSON)")
    def job_result(job_id: str, owner: str = Depends(service.owner)) -> Any:
        return Response(service.result_file(job_id, "result.json", owner).read_bytes(),
                        media_type="application/json")

    @app.get("/v1/jobs/{job_id}/result.npz", responses=result_errors,
             operation_id="get_job_result_npz",
             response_class=FileResponse, summary="The result arrays of a finished job (npz)")
    def job_result_npz(job_id: str, owner: str = Depends(service.owner)) -> Response:
        return FileResponse(service.result_file(job_id, "result.npz", owner),
                            media_type="application/zip", filename=f"{job_id}.npz")

    @app.get("/v1/jobs/{job_id}/result.png", responses=result_errors,
             operation_id="get_job_result_png",
             response_class=FileResponse, summary="The result picture of a finished job (PNG)")
    def job_result_png(job_id: str, owner: str = Depends(service.owner)) -> Response:
        return FileResponse(service.result_file(job_id, "result.png", owner),
                            media_type="image/png")
