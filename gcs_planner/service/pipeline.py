"""The plan pipeline: map → obstacles → mesh → seed → optimal → verify → mission → files.

One function, :func:`run_plan`, serves ``gcs-planner plan``, the demo and the daemon.  The
expensive, request-independent part (map ingestion and the navigation mesh) lives in a
:class:`PlanContext` that callers keep and reuse: the daemon builds it once per worker.

A trajectory that fails verification is never turned into a mission: the outcome is then
``seed-only`` and the mission files are written from the (always clearance-safe) seed path.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapely.geometry import box

from gcs_planner.errors import ConfigError, PlannerError, TrajectoryInfeasible
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.service.request import Method, PlanRequest, ScenarioName, SearchName

log = logging.getLogger(__name__)

#: progress(stage, fraction 0..1, message)
ProgressFn = Callable[[str, float, str], None]


def _noop_progress(stage: str, fraction: float, message: str) -> None:
    return None


@dataclass
class PlanContext:
    """A loaded map, its obstacles and navigation mesh: built once, reused by many requests."""

    map_path: Path
    key: tuple
    obstacle_map: Any
    mesh: Any
    build_time_s: float
    city: Any = None
    #: the obstacles the planner avoids: the footprints grown by the safety margin (the
    #: footprints themselves at margin 0); verification always uses the original footprints
    planning_obstacles: tuple = ()
    safety_margin_m: float = 0.0
    #: exact-reference graphs (tangent visibility graphs) per clearance radius, built on demand
    references: dict = field(default_factory=dict)

    def reference(self, radius_m: float):
        """The exact shortest-path reference at clearance ``radius_m`` (cached)."""
        from gcs_planner.planning import ExactReference

        key = round(float(radius_m), 9)
        if key not in self.references:
            om = self.obstacle_map
            obstacles = self.planning_obstacles or om.obstacles
            self.references[key] = ExactReference(obstacles, om.area, float(radius_m))
        return self.references[key]

    @staticmethod
    def key_for(request: PlanRequest) -> tuple:
        return (
            str(Path(request.map_path).resolve()),
            round(request.obstacle_cap_m, 6),
            round(request.vertical_margin_m, 6),
            round(request.level_height_m, 6),
            None if request.origin is None else (request.origin.lat_deg, request.origin.lon_deg),
            request.area_size_m,
            round(request.safety_margin_m, 6),
        )

    @classmethod
    def load(cls, request: PlanRequest) -> PlanContext:
        """Read the map, keep the obstacles above the cap less the margin, build the mesh."""
        from gcs_planner.maps import build_obstacles, load_map
        from gcs_planner.planning import NavMesh

        t0 = time.perf_counter()
        city = load_map(request.map_path)
        origin = request.origin
        if origin is None:
            origin = _map_south_west(city)
        frame = LocalFrame(origin.lat_deg, origin.lon_deg)
        area = None
        if request.area_size_m is not None:
            area = box(0.0, 0.0, request.area_size_m[0], request.area_size_m[1])
        obstacle_map = build_obstacles(
            city,
            frame=frame,
            area_m=area,
            alt_cap_m=request.obstacle_cap_m,
            vertical_margin_m=request.vertical_margin_m,
            level_height_m=request.level_height_m,
        )
        planning = grow_obstacles(obstacle_map.obstacles, obstacle_map.area,
                                  request.safety_margin_m)
        mesh = NavMesh.build(obstacle_map.area, planning)
        dt = time.perf_counter() - t0
        log.info("plan context for %s built in %.3f s", request.map_path, dt)
        return cls(Path(request.map_path), cls.key_for(request), obstacle_map, mesh, dt, city,
                   planning_obstacles=tuple(planning),
                   safety_margin_m=request.safety_margin_m)

    def matches(self, request: PlanRequest) -> bool:
        return self.key == self.key_for(request)


def grow_obstacles(obstacles, area, margin_m: float) -> list:
    """Footprints grown by ``margin_m`` (mitred, so every point outside is at least ``margin_m``
    from the original), merged where they meet, holes filled, clipped to the area."""
    if margin_m <= 0:
        return list(obstacles)
    import shapely
    from shapely.geometry import Polygon

    grown = shapely.unary_union([shapely.buffer(o, margin_m, join_style="mitre",
                                                mitre_limit=10.0) for o in obstacles])
    grown = shapely.intersection(grown, area)
    out = []
    for g in getattr(grown, "geoms", [grown]):
        if isinstance(g, Polygon) and not g.is_empty and g.area > 0:
            out.append(Polygon(g.exterior.coords))
    return out


def _map_south_west(city: Any) -> GeoPoint:
    """South-west corner of the map's bounding box (lon/lat)."""
    bounds = getattr(city, "bounds_lonlat", None)
    if bounds is None:
        bounds = city.bbox_lonlat
    west, south = float(bounds[0]), float(bounds[1])
    return GeoPoint(south, west)


@dataclass
class PlanOutcome:
    """What :func:`run_plan` produced.  ``plan_json`` is what ``plan.json`` holds."""

    status: str
    exit_code: int
    plan_json: dict
    out_dir: Path
    files: list[str] = field(default_factory=list)
    seed: Any = None
    seed_other: Any = None
    trajectory: Any = None
    seed_trajectory: Any = None
    mission: Any = None
    fence: Any = None
    error: str | None = None


def resolve_limits(request: PlanRequest):
    """The optimal-control bounds: from the request's vehicle profile (``extra["limits"]``, a
    ``VehicleLimits``, still overrides it for callers that built one)."""
    limits = request.extra.get("limits")
    return limits if limits is not None else request.profile.limits()


def seed_radius_m(request: PlanRequest, limits) -> float:
    """The seed's clearance radius: the request's, or the scenario's turn radius."""
    if request.radius_m is not None:
        return request.radius_m
    if request.scenario is ScenarioName.SPEED:
        return limits.turn_radius_m(limits.speed_min_m_s)
    return limits.turn_radius_m(limits.speed_max_m_s)


def run_plan(
    request: PlanRequest,
    out_dir: Path,
    *,
    progress: ProgressFn | None = None,
    context: PlanContext | None = None,
    write_figures: bool = True,
) -> PlanOutcome:
    """Plan one request and write every file ``plan --out`` writes into ``out_dir``.

    Raises
    ------
    PlannerError
        Bad input (map, positions), no path.  An optimal solve that fails or does not verify
        does not raise: the outcome is ``seed-only`` with exit code 5 and the files are written.
    """
    from gcs_planner.planning import SearchMode, plan_seed
    from gcs_planner.trajectory import Scenario, seed_trajectory

    report = progress or _noop_progress
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if context is None or not context.matches(request):
        report("map", 0.0, f"loading {request.map_path}")
        context = PlanContext.load(request)
    om = context.obstacle_map
    frame: LocalFrame = om.frame
    limits = resolve_limits(request)
    scenario = Scenario(request.scenario.value)
    start_xy = request.start.to_enu(frame)
    goal_xy = request.goal.to_enu(frame)
    radius = seed_radius_m(request, limits)
    mode = SearchMode.BEST if request.search is SearchName.BEST else SearchMode.FIRST

    report("seed", 0.1, f"seed path at clearance {radius:.2f} m")
    seed = plan_seed(context.mesh, start_xy, goal_xy, radius, mode=mode)
    seed_other = None
    if request.scenario is ScenarioName.SPEED and request.blend and request.method is Method.OPTIMAL:
        r_max = limits.turn_radius_m(limits.speed_max_m_s)
        if r_max > radius + 1e-9:
            try:
                seed_other = plan_seed(context.mesh, start_xy, goal_xy, r_max, mode=mode)
            except PlannerError as exc:
                log.info("no max-speed-radius seed for blending: %s", exc)
    seed_traj = seed_trajectory(seed, limits, scenario)
    exact_len, lower_bound_s, lower_bound_free_s = _lower_bounds(
        context, start_xy, goal_xy, radius, limits.speed_max_m_s)
    trajectory = None
    status, exit_code, error = "ok", 0, None
    optimal_json: dict | None = None
    if request.method is Method.OPTIMAL:
        report("optimal", 0.3, f"optimal control, {scenario.value} scenario")
        try:
            trajectory, optimal_json = _solve(seed, seed_other, limits, scenario, om, report,
                                              request.safety_margin_m)
        except TrajectoryInfeasible as exc:
            status, exit_code, error = "seed-only", exc.exit_code, str(exc)
            optimal_json = {"verified": False, "error": str(exc),
                            "solver_status": getattr(exc, "solver_status", None)}
            log.warning("optimal solve failed, keeping the seed: %s", exc)
        else:
            if not optimal_json["verified"]:
                status, exit_code = "seed-only", 5
                error = ("optimal trajectory failed independent verification: "
                         + describe_verification(trajectory.verification))
                optimal_json["error"] = error
                log.warning("%s; keeping the seed", error)
    flown = trajectory if (trajectory is not None and status == "ok") else seed_traj

    report("mission", 0.85, "mission, fence and files")
    from gcs_planner.service import outputs

    mission, fence = outputs.build_mission_and_fence(request, om, flown, seed, limits, radius)
    plan_json = outputs.plan_summary(
        request=request, status=status, om=om, seed=seed, seed_traj=seed_traj,
        trajectory=trajectory, optimal_json=optimal_json, limits=limits,
        start_xy=start_xy, goal_xy=goal_xy, lower_bound_s=lower_bound_s,
        lower_bound_free_s=lower_bound_free_s,
        exact_length_m=exact_len, mission=mission, fence=fence, error=error,
        seed_other=seed_other, context=context,
    )
    files = outputs.write_all(
        out_dir, plan_json=plan_json, om=om, seed=seed, seed_traj=seed_traj,
        trajectory=trajectory if status == "ok" else None, trajectory_rejected=trajectory
        if status != "ok" else None, flown=flown, mission=mission, fence=fence, limits=limits,
        write_figures=write_figures,
    )
    report("done", 1.0, f"{status}: files in {out_dir}")
    return PlanOutcome(
        status=status, exit_code=exit_code, plan_json=plan_json, out_dir=out_dir, files=files,
        seed=seed, seed_other=seed_other, trajectory=trajectory, seed_trajectory=seed_traj,
        mission=mission, fence=fence, error=error,
    )


#: Clearance used for the true lower bound: the shortest path that merely avoids the obstacles.
FREE_CLEARANCE_M = 1e-3


def _lower_bounds(context: PlanContext, start_xy, goal_xy, radius_m: float,
                  speed_max_m_s: float):
    """Exact shortest path at the seed's clearance, and two bounds on the flight time.

    ``lower_bound_s`` (INTERFACES.md) is the shortest clearance-r path over max speed: no path
    keeping the seed's clearance can be faster.  The optimal trajectory keeps only the corridor
    (clearance >= the safety margin), so its true bound is ``lower_bound_free_s``, the shortest
    obstacle-free path over max speed.
    """
    out: list[float | None] = []
    for r in (radius_m, FREE_CLEARANCE_M):
        try:
            out.append(float(context.reference(r).shortest_length_m(start_xy, goal_xy)))
        except PlannerError as exc:  # the reference is reported, never fatal
            log.warning("exact reference at r = %.3f m not computed: %s", r, exc)
            out.append(None)
    exact_r, exact_free = out
    return (exact_r, None if exact_r is None else exact_r / speed_max_m_s,
            None if exact_free is None else exact_free / speed_max_m_s)


def _solve(seed, seed_other, limits, scenario, om, report, safety_margin_m: float = 0.0):
    """Solve the optimal-control problem (blended over two seeds in the speed scenario)."""
    from gcs_planner import trajectory as traj

    def on_progress(p) -> None:
        label = f"{p.label}: " if getattr(p, "label", "") else ""
        report("optimal", 0.3 + 0.05 * min(10, int(p.refinement)),
               f"{label}mesh pass {p.refinement}, iteration {p.iteration}, objective "
               f"{float(p.objective_s):.2f} s, infeasibility {float(p.infeasibility):.1e}")

    options = traj.SolveOptions(safety_margin_m=safety_margin_m)
    if seed_other is not None:
        blended = traj.solve_blended(
            seed_other, seed, limits=limits, obstacles=om.obstacles, progress=on_progress,
            options=options,
        )
        result = blended.best
        extra = {"blend": {
            "chosen": blended.best_label,
            "candidates": [
                {"label": c.label, "seed_radius_m": c.seed_radius_m, "error": c.error}
                if c.result is None else
                {"label": c.label, "seed_radius_m": c.seed_radius_m,
                 "objective_s": float(c.result.objective_s),
                 "verified": bool(c.result.verification.verified),
                 "solve_time_s": float(c.result.solve_time_s)}
                for c in blended.candidates
            ],
        }}
    else:
        result = traj.solve_optimal(
            seed, limits=limits, scenario=scenario, obstacles=om.obstacles, progress=on_progress,
            options=options,
        )
        extra = {}
    v = result.verification
    optimal_json = {
        "objective_s": float(result.objective_s),
        "solve_time_s": float(result.solve_time_s),
        "iterations": int(result.iterations),
        "mesh_refinements": int(result.mesh_refinements),
        "max_reintegration_error_m": float(v.max_reintegration_error_m),
        "min_obstacle_distance_m": float(v.min_obstacle_distance_m),
        "bounds_ok": bool(v.bounds_ok),
        "verified": bool(v.verified),
        "solver_status": str(result.solver_status),
    }
    optimal_json.update(extra)
    return result, optimal_json


def describe_verification(v) -> str:
    """One line naming what failed: re-integration error, clearance or bounds."""
    parts = [f"max re-integration error {v.max_reintegration_error_m:.3f} m",
             f"min obstacle distance {v.min_obstacle_distance_m:.3f} m",
             f"bounds {'hold' if v.bounds_ok else 'violated'}"]
    details = dict(v.details) if v.details else {}
    extra = [f"{k} {float(val):.4g}" for k, val in details.items()
             if isinstance(val, (int, float)) and val]
    return "; ".join(parts + extra)


def check_request(request: PlanRequest) -> None:
    """Cheap validation before queueing (the daemon calls this in the request handler)."""
    if not Path(request.map_path).is_file():
        raise ConfigError(f"map: no such file {request.map_path}")
