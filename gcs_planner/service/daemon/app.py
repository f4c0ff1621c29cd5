"""The daemon's HTTP API (FastAPI): thin handlers over :class:`~.core.Daemon`.

Every route needs ``Authorization: Bearer <token>`` (401 otherwise), checked by
:class:`~.guard.RequestGuard` before the body is read; bodies over 64 KiB get 413 unread, and
JSON with NaN/Infinity, overflowing numbers or over-long integers 422.  Bodies are validated by
pydantic (strict types): a malformed JSON document or a bad field gives 422 whose ``detail``
lists each error with its ``loc`` (e.g. ``["body", "start"]``), a bounded message and its type,
never the input itself.  Unknown plans, uploads and files — including any file name that would
leave the plan's folder, or is longer than a file name can be — give 404.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI, HTTPException, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse

from gcs_planner import __version__ as _version
from gcs_planner.service.daemon.auth import token_matches
from gcs_planner.service.daemon.core import Conflict, Daemon, NotFound, RequestRejected
from gcs_planner.service.daemon.guard import MAX_BODY_BYTES, RequestGuard, bounded_validation_errors
from gcs_planner.service.daemon.models import PlanRequestBody, UploadRequestBody
from gcs_planner.service.daemon.store import PlanState

_MEDIA = {".json": "application/json", ".geojson": "application/geo+json", ".csv": "text/csv",
          ".png": "image/png", ".kml": "application/vnd.google-earth.kml+xml",
          ".plan": "application/json", ".waypoints": "text/plain"}


def create_app(
    daemon: Daemon,
    token: str,
    *,
    manage_lifecycle: bool = True,
    on_started: Callable[[], None] | None = None,
    max_body_bytes: int = MAX_BODY_BYTES,
) -> FastAPI:
    """The ASGI app.  With ``manage_lifecycle`` the app starts and stops the daemon;
    ``on_started`` runs once the daemon is up (the CLI announces the address then)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if manage_lifecycle:
            daemon.start()
        if on_started is not None:
            on_started()
        try:
            yield
        finally:
            if manage_lifecycle:
                daemon.stop()

    def require_token(request: Request) -> None:
        if not token_matches(token, request.headers.get("authorization")):
            raise HTTPException(
                status_code=status.HTTP_401_UNAUTHORIZED,
                detail="missing or wrong bearer token (see api-token in the data dir)",
                headers={"WWW-Authenticate": "Bearer"},
            )

    app = FastAPI(
        title="gcs-planner daemon",
        version=_version,
        description="Plan requests, vehicle sessions and mission uploads of a MAVLink ground "
        "station. Every request needs `Authorization: Bearer <token>`.",
        lifespan=lifespan,
        dependencies=[Depends(require_token)],
        openapi_url=None,  # served below, behind the token like every other route
        docs_url=None,
        redoc_url=None,
    )

    app.add_middleware(RequestGuard, token=token, max_body_bytes=max_body_bytes)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422,
                            content={"detail": bounded_validation_errors(exc.errors())})

    @app.exception_handler(NotFound)
    async def _not_found(request: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse(status_code=404, content={"detail": str(exc)})

    @app.exception_handler(RequestRejected)
    async def _rejected(request: Request, exc: RequestRejected) -> JSONResponse:
        detail = bounded_validation_errors(
            {"loc": ["body", field], "msg": msg, "type": "value_error"}
            for field, msg in exc.problems)
        return JSONResponse(status_code=422, content={"detail": detail})

    @app.exception_handler(Conflict)
    async def _conflict(request: Request, exc: Conflict) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    @app.post("/v1/plans", status_code=202, summary="Queue a plan request")
    async def post_plan(body: PlanRequestBody) -> dict[str, Any]:
        # on the event loop, no thread hop: a few ms of checks and one committed row, then the
        # pool's queue (planning itself runs in the worker processes); under load every hop to
        # a thread and back is another wait for a time slice
        rec = daemon.submit_plan(body.normalized(), source="api")
        return {"id": rec.id, "state": rec.state.value, "url": f"/v1/plans/{rec.id}"}

    @app.get("/v1/plans", summary="Plan requests, oldest first (optionally one state)")
    def list_plans(state: PlanState | None = None, limit: int = 1000) -> dict[str, Any]:
        limit = max(1, min(limit, 100_000))
        recs = daemon.store.list_plans(state=state, limit=limit + 1)
        return {"plans": [
            {"id": r.id, "state": r.state.value, "status": r.status, "verified": r.verified,
             "source": r.source, "created_s": r.created_s, "updated_s": r.updated_s}
            for r in recs[:limit]
        ], "truncated": len(recs) > limit}

    @app.get("/v1/plans/{plan_id}", summary="State, progress and plan.json of a plan")
    def get_plan(plan_id: str) -> dict[str, Any]:
        rec = daemon.store.get_plan(plan_id)
        if rec is None:
            raise NotFound(f"plan {plan_id}: no such plan")
        return daemon.plan_view(rec)

    @app.get("/v1/plans/{plan_id}/files/{name}", summary="One file the plan wrote")
    def get_plan_file(plan_id: str, name: str) -> FileResponse:
        path = daemon.plan_file(plan_id, name)
        return FileResponse(path, media_type=_MEDIA.get(path.suffix, "application/octet-stream"))

    @app.post("/v1/plans/{plan_id}/upload", status_code=202,
              summary="Upload a done, verified plan to a vehicle")
    def post_upload(plan_id: str, body: UploadRequestBody) -> dict[str, Any]:
        up = daemon.request_upload(plan_id, body.model_dump(), source="api")
        return {"id": up.id, "state": up.state.value, "url": f"/v1/uploads/{up.id}"}

    @app.get("/v1/uploads", summary="All upload jobs")
    def list_uploads() -> dict[str, Any]:
        return {"uploads": [daemon.upload_view(u) for u in daemon.store.list_uploads()]}

    @app.get("/v1/uploads/{upload_id}", summary="State, progress and result of an upload job")
    def get_upload(upload_id: str) -> dict[str, Any]:
        up = daemon.store.get_upload(upload_id)
        if up is None:
            raise NotFound(f"upload {upload_id}: no such upload")
        return daemon.upload_view(up)

    @app.get("/v1/vehicles", summary="Vehicles seen on the links, with their telemetry")
    def get_vehicles() -> dict[str, Any]:
        return {"vehicles": daemon.vehicles.vehicles(),
                "links": [{"name": lk.name, "conn": lk.conn, "sessions": lk.sessions,
                           "tlogs": [str(p) for p in lk.tlog_paths]}
                          for lk in daemon.vehicles.links]}

    @app.get("/v1/events", summary="Recent events (newest last)")
    def get_events(plan_id: str | None = None, upload_id: str | None = None,
                   limit: int = 200) -> dict[str, Any]:
        return {"events": daemon.store.list_events(plan_id=plan_id, upload_id=upload_id,
                                                   limit=max(1, min(limit, 5000)))}

    @app.get("/v1/health", summary="Liveness and a few counters")
    def health() -> dict[str, Any]:
        counts: dict[str, int] = {}
        for r in daemon.store.list_plans(limit=100000):
            counts[r.state.value] = counts.get(r.state.value, 0) + 1
        return {"ok": True, "version": _version, "plans": counts,
                "workers": daemon.settings.workers, "map": str(daemon.settings.map_path)}

    @app.get("/openapi.json", include_in_schema=False)
    def openapi() -> dict[str, Any]:
        return app.openapi()

    return app
