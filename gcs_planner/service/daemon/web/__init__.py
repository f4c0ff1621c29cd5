"""The operator page served by ``gcs-planner serve`` at ``/`` and the API routes it uses.

Public (no token): ``/`` (the page), ``/ui/...`` (its static files and the vendored Leaflet)
and ``POST /ui/session`` (one-time code → API token, see :mod:`.login`).  Everything else is
under ``/v1/`` behind the app's bearer-token dependency like every other API route:

* ``GET /v1/ui/config`` — methods, scenarios, vehicle profiles, defaults, basemap;
* ``GET /v1/map`` — buildings with heights and the obstacle flag, obstacle outlines, area;
* ``GET /v1/plans/{id}/profile`` — building heights under and beside the route;
* ``GET /v1/plans/{id}/preflight?system_id=N`` — the pre-flight checks against the vehicle
  (the link layer's ``run_preflight``, as ``fly`` and a started upload job run them);
* ``GET /v1/stream`` — server-sent events: vehicle telemetry and every daemon event;
* ``POST /v1/replay`` (a log's bytes) and ``GET /v1/tlogs`` — planned-vs-flown replay;
* ``GET /v1/basemap/{z}/{x}/{y}`` — tiles of a local MBTiles basemap.
"""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from starlette.responses import FileResponse
from starlette.staticfiles import StaticFiles

from gcs_planner.errors import PlannerError
from gcs_planner.service.daemon.web.basemap import Basemap
from gcs_planner.service.daemon.web.login import LoginCodes

log = logging.getLogger(__name__)

WEB_DIR = Path(__file__).resolve().parent
STATIC_DIR = WEB_DIR / "static"
VENDOR_DIR = WEB_DIR / "vendor"
#: largest log accepted by POST /v1/replay
MAX_REPLAY_BYTES = 64 * 1024 * 1024


class WebUI:
    """State of the page's routes: login codes, the city layers (built on first use)."""

    def __init__(self, daemon: Any, token: str, *, basemap: Basemap | None = None) -> None:
        self.daemon = daemon
        self.token = token
        self.codes = LoginCodes()
        self.basemap = basemap
        self.server: Any = None  # the uvicorn server, when known: streams end at its shutdown
        self._layers = None
        self._layers_lock = threading.Lock()

    def layers(self):
        from gcs_planner.service.daemon.web.mapdata import CityLayers

        with self._layers_lock:
            if self._layers is None:
                s = self.daemon.settings
                self._layers = CityLayers(str(s.map_path), s.preset,
                                          checker=getattr(self.daemon, "checker", None))
            return self._layers

    def start_warm_up(self) -> None:
        """Build the city layers in the background, once the daemon has started (its start
        imports the geometry libraries; importing them from two threads at once is unsafe)."""
        threading.Thread(target=self.warm_up, name="web-layers", daemon=True).start()

    def warm_up(self) -> None:
        """Build the city layers ahead of the first page load (errors show on that request)."""
        try:
            self.layers()
        except Exception as exc:  # the /v1/map request reports it
            log.warning("operator page: city layers not built: %s: %s", type(exc).__name__, exc)

    def stopping(self) -> bool:
        if self.daemon._stopping.is_set():
            return True
        return bool(self.server is not None and getattr(self.server, "should_exit", False))

    def content_security_policy(self) -> str:
        img = "'self' data: blob:"
        if self.basemap is not None and self.basemap.origin:
            img += f" {self.basemap.origin}"
        return ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                f"img-src {img}; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; "
                "form-action 'self'")


def install_web(app: FastAPI, daemon: Any, token: str, *, basemap: Basemap | None = None) -> WebUI:
    """Add the page and its routes to the daemon's app; returns their state."""
    from gcs_planner.service.daemon.web import routes

    web = WebUI(daemon, token, basemap=basemap)
    app.state.web = web
    headers = {"Content-Security-Policy": web.content_security_policy(),
               "X-Frame-Options": "DENY", "Referrer-Policy": "no-referrer",
               "X-Content-Type-Options": "nosniff", "Cache-Control": "no-store"}

    async def index(request: Request) -> Response:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html", headers=headers)

    async def session(request: Request) -> Response:
        try:
            body = await request.json()
        except ValueError:
            body = None
        code = body.get("code") if isinstance(body, dict) else None
        if not isinstance(code, str) or not web.codes.redeem(code):
            return JSONResponse({"detail": "this one-time link was used or has expired; "
                                 "restart serve for a new one, or paste the API token"},
                                status_code=403, headers={"Cache-Control": "no-store"})
        return JSONResponse({"token": token}, headers={"Cache-Control": "no-store"})

    # plain Starlette routes: outside the API's bearer-token dependency
    app.add_route("/", index, methods=["GET"])
    app.add_route("/ui/session", session, methods=["POST"])
    app.mount("/ui/vendor", StaticFiles(directory=VENDOR_DIR), name="ui-vendor")
    app.mount("/ui", StaticFiles(directory=STATIC_DIR), name="ui")

    router = APIRouter()
    routes.add_routes(router, web)
    app.include_router(router)
    return web


def bad_request(exc: PlannerError | ValueError) -> HTTPException:
    return HTTPException(status_code=422, detail=str(exc))


def dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


__all__ = ["WebUI", "install_web", "StreamingResponse"]
