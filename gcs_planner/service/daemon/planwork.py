"""What a planning worker process runs: the daemon's request → the plan pipeline.

:func:`load_context` is the worker initializer's job (map and navigation mesh built once per
worker); :func:`run_request` turns a stored, normalised request into a
:class:`~gcs_planner.service.request.PlanRequest` and runs
:func:`~gcs_planner.service.pipeline.run_plan` with the worker's context.  Requests whose map
parameters differ from the daemon's (another altitude cap, origin...) get their own context,
cached per worker (a few at most).
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from pathlib import Path
from typing import Any

from gcs_planner.errors import ConfigError

log = logging.getLogger(__name__)

_MAX_CONTEXTS = 4


class WorkerContexts:
    """Plan contexts of one worker (LRU, a few entries): a request is served by a cached
    context that :meth:`~gcs_planner.service.pipeline.PlanContext.matches` it (the same map
    parameters, frame and area), else by one built for it and kept."""

    def __init__(self, map_path: str, preset: str | None) -> None:
        self.map_path = map_path
        self.preset = preset
        self._cache: OrderedDict[tuple, Any] = OrderedDict()
        #: contexts built (not served from the cache)
        self.builds = 0

    def get(self, request) -> Any:
        from gcs_planner.service.pipeline import PlanContext

        for key in reversed(self._cache):
            ctx = self._cache[key]
            if ctx.matches(request):
                self._cache.move_to_end(key)
                return ctx
        ctx = PlanContext.load(request)
        self.builds += 1
        f = ctx.obstacle_map.frame
        key = (ctx.key, f.origin_lat_deg, f.origin_lon_deg, ctx.obstacle_map.area.bounds)
        self._cache[key] = ctx
        while len(self._cache) > _MAX_CONTEXTS:
            self._cache.popitem(last=False)
        return ctx


def base_request(map_path: str, preset: str | None):
    """The request that defines the daemon's default context (the preset's, or the map's)."""
    from gcs_planner.service.request import PRESETS, PlanRequest, Position

    if preset is not None:
        try:
            factory = PRESETS[preset]
        except KeyError:
            raise ConfigError(f"preset: unknown {preset!r}; valid: {', '.join(PRESETS)}") from None
        return factory(map_path=Path(map_path))
    return PlanRequest(map_path=Path(map_path), start=Position(xy_m=(0.0, 0.0)),
                       goal=Position(xy_m=(0.0, 0.0)))


def load_context(map_path: str, preset: str | None) -> WorkerContexts:
    """Worker initializer: load the map and build the mesh of the daemon's default context —
    the preset's, or (no preset) the one lat/lon requests on this map share (the map-centre
    frame, as the operator page's requests choose it); a request in x/y metres builds its own
    on first use (the map's south-west frame), kept for the next."""
    contexts = WorkerContexts(map_path, preset)
    base = base_request(map_path, preset)
    ctx = contexts.get(base)
    if preset is None and ctx.planning_area is not None:
        from dataclasses import replace

        from gcs_planner.service.request import Position

        centre = ctx.planning_area.extent.centre
        geo = replace(base, start=Position(geo=centre), goal=Position(geo=centre))
        if not ctx.matches(geo):
            contexts.get(geo)
    return contexts


def to_plan_request(map_path: str, default_preset: str | None, req: dict[str, Any]):
    """A stored request (``PlanRequestBody.normalized()``) → ``PlanRequest``."""
    from gcs_planner.enums import Scenario
    from gcs_planner.frames import GeoPoint
    from gcs_planner.mission.items import Firmware, VehicleKind
    from gcs_planner.service.request import Method, Position

    preset = req.get("preset") or default_preset
    base = base_request(map_path, preset)
    changes: dict[str, Any] = {
        "method": Method.parse(req.get("method", "optimal")),
        "scenario": Scenario.parse(req.get("scenario", "heading")),
    }
    for name in ("start", "goal"):
        pos = req.get(name)
        if pos is None:
            if preset is None:
                raise ConfigError(f"{name}: required unless a preset gives it")
            continue
        if "lat_deg" in pos:
            changes[name] = Position(geo=GeoPoint(pos["lat_deg"], pos["lon_deg"]))
        else:
            changes[name] = Position(xy_m=(pos["x_m"], pos["y_m"]))
    opts = req.get("options") or {}
    for key in ("radius_m", "alt_cap_m", "vertical_margin_m", "cruise_alt_m", "safety_margin_m"):
        if key in opts:
            changes[key] = float(opts[key])
    if "origin" in opts:
        changes["origin"] = GeoPoint(opts["origin"]["lat_deg"], opts["origin"]["lon_deg"])
    if "firmware" in opts:
        changes["firmware"] = Firmware.parse(opts["firmware"])
    if "end_action" in opts:
        changes["end_action"] = opts["end_action"]  # parsed (and checked) by PlanRequest
    if "fence" in opts:
        changes["fence"] = opts["fence"]
    if "vehicle_profile" in opts or "profile" in opts:
        from gcs_planner.vehicle import load_vehicle_profile

        profile = load_vehicle_profile(opts.get("vehicle_profile") or base.profile)
        if opts.get("profile"):
            profile = profile.with_(name=profile.name + "+options", **opts["profile"])
        changes["profile"] = profile
        if "vehicle" not in opts:
            changes["vehicle"] = profile.vehicle_kind
    if "vehicle" in opts:
        changes["vehicle"] = VehicleKind.parse(opts["vehicle"])
    return base.with_(**changes)


def run_request(
    contexts: WorkerContexts, req: dict[str, Any], out_dir: Path, progress
) -> dict[str, Any]:
    """Plan one stored request into ``out_dir``; returns ``{status, verified, plan_json, files}``
    (``verified`` is the bundle's :meth:`~gcs_planner.plan.PlanBundle.uploadable`)."""
    from gcs_planner.plan import plan_document
    from gcs_planner.service.pipeline import run_plan

    request = to_plan_request(contexts.map_path, contexts.preset, req)
    context = contexts.get(request)
    figures = bool((req.get("options") or {}).get("figures", True))

    def report(stage: str, fraction: float, message: str) -> None:
        progress({"stage": stage, "fraction": round(float(fraction), 3), "message": message})

    bundle = run_plan(request, out_dir, progress=report, context=context, write_figures=figures)
    return {
        "status": bundle.status.value,
        "verified": bundle.uploadable(),
        "plan_json": plan_document(bundle),
        "files": sorted(bundle.summary.files),
        "error": bundle.error,
        "exit_code": bundle.exit_code,
    }
