"""Up-front checks of a plan request's endpoints in the daemon process (fast 422s).

The planning workers would reject a start or goal outside the area, inside a tower or closer
than the clearance radius to one or to the area's boundary, but only after the request has
queued.  The daemon keeps the obstacles of its default context (map ingestion only, ~20 ms; no
mesh) and answers such requests at once with 422 naming ``start`` or ``goal`` and the distance,
by the seed's own rule (:func:`gcs_planner.planning.check_endpoint`, on the same obstacles the
seed plans around: the footprints grown by the safety margin), and a land end's touchdown point
by the workers' landing rule (:func:`gcs_planner.service.outputs.check_land_goal`, every
building of any height).  Requests with other map parameters (their own origin, cap or margin)
are left to the workers.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from gcs_planner.errors import InputError, PlannerError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EndpointProblem:
    """What is wrong with one request field."""

    field: str
    message: str


class EndpointChecker:
    """Obstacles of the daemon's default plan context, for endpoint checks.

    Parameters
    ----------
    map_path : str
    preset : str or None
    """

    def __init__(self, map_path: str, preset: str | None) -> None:
        from shapely import STRtree
        from shapely.geometry import box

        from gcs_planner.frames import LocalFrame
        from gcs_planner.maps import build_obstacles, load_map
        from gcs_planner.service.daemon.planwork import base_request
        from gcs_planner.service.pipeline import PlanContext, grow_obstacles

        self.map_path = map_path
        self.preset = preset
        base = base_request(map_path, preset)
        self.key = PlanContext.key_for(base)
        city = self.city = load_map(base.map_path)
        origin = base.origin
        if origin is None:
            from gcs_planner.service.pipeline import _map_south_west

            origin = _map_south_west(city)
        area = None if base.area_size_m is None else box(0.0, 0.0, *base.area_size_m)
        self.obstacle_map = build_obstacles(
            city, frame=LocalFrame(origin.lat_deg, origin.lon_deg), area_m=area,
            alt_cap_m=base.obstacle_cap_m, vertical_margin_m=base.vertical_margin_m,
            level_height_m=base.level_height_m)
        om = self.obstacle_map
        self.planning_obstacles = tuple(grow_obstacles(om.obstacles, om.area, base.safety_margin_m))
        self._tree = STRtree(list(self.planning_obstacles))
        # without a preset's fixed origin and size the planning area depends on the request's
        # endpoints (gcs_planner.maps.area): then only the obstacles are checked here
        self.area = om.area if base.origin is not None and base.area_size_m is not None else None

    def problems(self, req: dict[str, Any]) -> list[EndpointProblem]:
        """Problems of a normalised request (empty when fine or not checkable here)."""
        from gcs_planner.planning import check_endpoint
        from gcs_planner.service.daemon.planwork import to_plan_request
        from gcs_planner.service.outputs import check_land_goal
        from gcs_planner.service.pipeline import PlanContext, resolve_limits, seed_radius_m

        try:
            request = to_plan_request(self.map_path, self.preset, req)
        except PlannerError as exc:
            return [EndpointProblem("options", str(exc))]
        if PlanContext.key_for(request) != self.key:
            return []
        om = self.obstacle_map
        radius = seed_radius_m(request, resolve_limits(request))
        out = []
        for name, pos in (("start", request.start), ("goal", request.goal)):
            try:
                check_endpoint(name, pos.to_enu(om.frame), radius, area=self.area,
                               obstacles=self.planning_obstacles, tree=self._tree)
            except InputError as exc:
                out.append(EndpointProblem(name, f"{exc} ({pos.as_text()})"))
        if not out:
            try:
                check_land_goal(request, om, self.city, request.goal.to_enu(om.frame),
                                radius)
            except InputError as exc:
                out.append(EndpointProblem("goal", f"{exc} ({request.goal.as_text()})"))
        return out


def load_checker(map_path: str, preset: str | None) -> EndpointChecker | None:
    """The checker, or ``None`` (with a warning) when the map cannot be read here."""
    try:
        return EndpointChecker(map_path, preset)
    except Exception as exc:  # optional: the workers still check every request
        log.warning("endpoint checks disabled: %s: %s", type(exc).__name__, exc)
        return None
