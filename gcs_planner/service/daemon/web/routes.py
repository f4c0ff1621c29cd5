"""The API routes of the operator page (all behind the daemon's bearer token)."""

from __future__ import annotations

import json
import math
import secrets
import time
from typing import Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response, StreamingResponse

from gcs_planner.errors import PlannerError
from gcs_planner.service.daemon.core import NotFound
from gcs_planner.service.daemon.store import PlanState

#: telemetry pushed at most this often (s)
STREAM_PERIOD_S = 0.25
#: a comment line this often keeps proxies and tunnels from closing an idle stream (s)
STREAM_KEEPALIVE_S = 10.0
#: the replay view gets at most this many track samples
MAX_TRACK_POINTS = 3000


def _vehicle_profiles() -> list[dict[str, Any]]:
    """Builtin vehicle profiles (``gcs_planner.vehicle``), when that module exists."""
    try:
        from gcs_planner import vehicle as vp  # issue 12's profiles
    except ImportError:
        return []
    names = getattr(vp, "BUILTIN_PROFILES", None) or getattr(vp, "BUILTINS", None) or {}
    out = []
    for name in sorted(names):
        try:
            prof = vp.load_vehicle_profile(name)
        except Exception:  # a profile that cannot load is left out of the list
            continue
        out.append({"name": name, "speed_max_m_s": getattr(prof, "speed_max_m_s", None),
                    "cruise_alt_m": getattr(prof, "cruise_alt_m", None),
                    "vehicle_type": str(getattr(prof, "vehicle_type", "") or "")})
    return out


def _profile_field() -> str | None:
    """The name of the plan option that selects a vehicle profile, if the API has one."""
    from gcs_planner.service.daemon.models import PlanOptions

    for name in ("vehicle_profile", "profile"):
        if name in PlanOptions.model_fields:
            return name
    return None


def _decimate(n: int, limit: int) -> list[int]:
    if n <= limit:
        return list(range(n))
    step = (n - 1) / (limit - 1)
    return sorted({round(i * step) for i in range(limit)})


def add_routes(router: APIRouter, web) -> None:
    daemon = web.daemon

    @router.get("/v1/ui/config", summary="What the operator page offers (choices, defaults)")
    def ui_config() -> dict[str, Any]:
        return {
            "methods": ["optimal", "seed"],
            "scenarios": ["heading", "speed"],
            "vehicles": ["plane", "copter"],
            "firmwares": ["ardupilot", "px4"],
            "profiles": _vehicle_profiles(),
            "profile_field": _profile_field(),
            "preset": daemon.settings.preset,
            "basemap": None if web.basemap is None else web.basemap.to_json(),
            "defaults": {"method": "optimal", "scenario": "heading", "safety_margin_m": 5.0},
        }

    @router.get("/v1/map", summary="The city: buildings with heights, obstacles, planning area")
    def get_map() -> dict[str, Any]:
        return web.layers().to_json()

    @router.get("/v1/plans/{plan_id}/profile",
                summary="Building heights under and beside the planned route")
    def get_profile(plan_id: str, step_m: float = Query(5.0, gt=0, le=1000),
                    beside_m: float = Query(30.0, gt=0, le=1000)) -> dict[str, Any]:
        from gcs_planner.service.daemon.web.mapdata import route_of_geojson

        rec = daemon.store.get_plan(plan_id)
        if rec is None:
            raise NotFound(f"plan {plan_id}: no such plan")
        from gcs_planner.plan import read_bundle, read_path_geojson

        try:
            kind, route = route_of_geojson(read_path_geojson(daemon.plan_dir(plan_id)))
            cruise = read_bundle(daemon.plan_dir(plan_id),
                                 summary_only=True).query.cruise_alt_rel_home_m
        except (PlannerError, ValueError) as exc:
            raise NotFound(f"plan {plan_id}: no route ({exc})") from None
        cruise = cruise or web.layers().cruise_alt_m
        out = web.layers().route_profile(route, cruise_alt_m=float(cruise), step_m=step_m,
                                         beside_m=beside_m)
        out["route"] = kind
        return out

    @router.get("/v1/plans/{plan_id}/preflight",
                summary="Checks before uploading or flying a plan to a vehicle")
    def get_preflight(plan_id: str, system_id: int = Query(..., ge=1, le=255)) -> dict[str, Any]:
        from gcs_planner.service.daemon.flights import preflight_report

        if daemon.store.get_plan(plan_id) is None:
            raise NotFound(f"plan {plan_id}: no such plan")
        return preflight_report(daemon, plan_id, system_id)

    @router.get("/v1/stream", summary="Server-sent events: vehicles and daemon events")
    def stream(since: int | None = None) -> StreamingResponse:
        def events():
            last_seq = since
            if last_seq is None:
                recent = daemon.store.list_events(limit=1)
                last_seq = recent[-1]["seq"] if recent else 0
            last_vehicles = None
            last_beat = time.monotonic()
            yield "retry: 1000\n\n"
            while not web.stopping():
                for ev in daemon.store.list_events(limit=200):
                    if ev["seq"] > last_seq:
                        last_seq = ev["seq"]
                        yield f"event: daemon\nid: {ev['seq']}\ndata: {json.dumps(ev)}\n\n"
                vehicles = daemon.vehicles.vehicles()
                for v in vehicles:
                    v.pop("last_heartbeat_age_s", None)  # changes every time
                text = json.dumps(vehicles)
                if text != last_vehicles:
                    last_vehicles = text
                    yield f"event: vehicles\ndata: {text}\n\n"
                    last_beat = time.monotonic()
                elif time.monotonic() - last_beat > STREAM_KEEPALIVE_S:
                    last_beat = time.monotonic()
                    yield ": keep-alive\n\n"
                time.sleep(STREAM_PERIOD_S)

        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    @router.get("/v1/tlogs", summary="Telemetry logs the daemon recorded")
    def list_tlogs() -> dict[str, Any]:
        d = daemon.settings.tlog_dir
        files = sorted(d.glob("*.tlog"), key=lambda p: p.stat().st_mtime) if d.is_dir() else []
        return {"tlogs": [{"name": p.name, "size_bytes": p.stat().st_size,
                           "modified_s": p.stat().st_mtime} for p in files]}

    @router.post("/v1/replay", summary="Planned vs flown: a log's bytes (tlog, .bin, .ulg)")
    async def post_replay(request: Request, plan_id: str | None = None,
                          name: str = "upload.tlog") -> dict[str, Any]:
        from starlette.concurrency import run_in_threadpool

        from gcs_planner.service.daemon.web import MAX_REPLAY_BYTES

        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > MAX_REPLAY_BYTES:
                raise HTTPException(413, f"log larger than {MAX_REPLAY_BYTES} bytes")
            chunks.append(chunk)
        data = b"".join(chunks)
        if not data:
            raise HTTPException(422, "empty body: send the log's bytes")
        suffix = "".join(c for c in name.rsplit(".", 1)[-1].lower() if c.isalnum())[:8] or "tlog"
        folder = daemon.settings.data_dir / "replays"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"r-{secrets.token_hex(6)}.{suffix}"
        path.write_bytes(data)
        return await run_in_threadpool(_replay, daemon, path, plan_id, name)

    @router.get("/v1/tlogs/{tlog_name}/replay", summary="Planned vs flown of a recorded tlog")
    def replay_tlog(tlog_name: str, plan_id: str | None = None) -> dict[str, Any]:
        base = daemon.settings.tlog_dir.resolve()
        path = (base / tlog_name).resolve()
        if path.parent != base or not path.is_file() or path.suffix != ".tlog":
            raise NotFound(f"tlog {tlog_name!r}: no such log")
        return _replay(daemon, path, plan_id, tlog_name)

    @router.get("/v1/basemap/{z}/{x}/{y}", summary="One tile of the local MBTiles/PMTiles basemap")
    def basemap_tile(z: int, x: int, y: int) -> Response:
        reader = _tile_reader(web)
        data = None if reader is None else reader.tile(z, x, y)
        if data is None:
            raise NotFound(f"no basemap tile {z}/{x}/{y}")
        return Response(data, media_type=web.basemap.media_type,
                        headers={"Cache-Control": "private, max-age=3600"})


def _tile_reader(web):
    if web.basemap is None or web.basemap.path is None:
        return None
    reader = getattr(web, "_tiles", None)
    if reader is None:
        from gcs_planner.service.daemon.web.basemap import open_tiles

        reader = web._tiles = open_tiles(web.basemap)
    return reader


def _replay(daemon, path, plan_id: str | None, name: str) -> dict[str, Any]:
    """Read a log with the replay code; with a plan, compare planned and flown."""
    from gcs_planner.replay.conformance import compare_flight, load_planned_route
    from gcs_planner.replay.logread import read_log
    from gcs_planner.service.cmd_replay import report_to_json

    report = read_log(path)
    if report.packets == 0 and not report.tracks:
        first = f" ({report.warnings[0]})" if report.warnings else ""
        raise HTTPException(422, f"{name}: no readable records in this log{first}")
    conformance = None
    if plan_id:
        rec = daemon.store.get_plan(plan_id)
        if rec is None or rec.state is not PlanState.DONE:
            raise NotFound(f"plan {plan_id}: no such finished plan")
        route = load_planned_route(daemon.plan_dir(plan_id))
        conformance = compare_flight(route, report)
    out = report_to_json(report, conformance)
    out["log"] = name
    track = report.main_track()
    if track is not None and len(track):
        keep = _decimate(len(track), MAX_TRACK_POINTS)
        out["track"] = {
            "system": track.system,
            "t_s": [round(float(track.t_s[i]), 3) for i in keep],
            "lat_deg": [round(float(track.lat_deg[i]), 7) for i in keep],
            "lon_deg": [round(float(track.lon_deg[i]), 7) for i in keep],
            "alt_rel_home_m": [None if not math.isfinite(track.alt_rel_home_m[i])
                               else round(float(track.alt_rel_home_m[i]), 2) for i in keep],
        }
    else:
        out["track"] = None
    out["plan_id"] = plan_id
    return out
