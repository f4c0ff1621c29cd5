"""The plan pipeline: map → obstacles → mesh → seed → optimal → verify → mission → files.

One function, :func:`run_plan`, serves ``gcs-planner plan``, the demo and the daemon.  The
expensive, request-independent part (map ingestion and the navigation mesh) lives in a
:class:`PlanContext` that callers keep and reuse: the daemon builds it once per worker.

A trajectory that fails verification is never turned into a mission: the bundle is then
``seed-only`` and the mission files are written from the (always clearance-safe) seed path.
:func:`run_plan` returns a :class:`~gcs_planner.plan.PlanBundle` and writes it with
:func:`~gcs_planner.plan.write_bundle`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, is_dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs_planner.enums import Scenario
from gcs_planner.errors import (
    ConfigError,
    LandingBlocked,
    PlannerError,
    StageBudgetExceeded,
    TrajectoryInfeasible,
)
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.service.request import (
    Method,
    PlanRequest,
    area_fits,
    request_planning_area,
)
from gcs_planner.service.stages import StageClock

if TYPE_CHECKING:
    from gcs_planner.plan import PlanBundle

log = logging.getLogger(__name__)

#: progress(stage, fraction 0..1, message)
ProgressFn = Callable[[str, float, str], None]


def check_endpoints(context: PlanContext, request: PlanRequest, start_xy, goal_xy,
                    radius_m: float) -> None:
    """Endpoint errors in lat/lon naming the building (gcs_planner.maps.endpoints); a land end's
    touchdown point against every building of the map, before planning (the mission checks the
    whole landing again: gcs_planner.mission.landing)."""
    from gcs_planner.maps.endpoints import check_enu_endpoint
    from gcs_planner.service.outputs import check_land_goal

    pa = context.planning_area
    for name, xy in (("start", start_xy), ("goal", goal_xy)):
        check_enu_endpoint(name, xy, om=context.obstacle_map, city=context.city,
                           clearance_m=radius_m + request.safety_margin_m,
                           level_height_m=request.level_height_m,
                           extent=None if pa is None else pa.extent)
    check_land_goal(request, context.obstacle_map, context.city, goal_xy, radius_m)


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
    #: the frame and area of interest, and how they were chosen (gcs_planner.maps.area)
    planning_area: Any = None
    #: the ``load`` and ``mesh`` stages' records (service.stages) of the build
    stage_record: dict = field(default_factory=dict)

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
            request.height_fields,
            request.unknown_height,
        )

    @classmethod
    def load(cls, request: PlanRequest, stages: StageClock | None = None) -> PlanContext:
        """Read the map, keep the obstacles above the cap less the margin, build the mesh:
        stages ``load`` and ``mesh`` of ``stages`` (a fresh :class:`StageClock` with the
        request's budgets when None), each within its time budget."""
        from gcs_planner.maps import build_obstacles, load_map
        from gcs_planner.planning import NavMesh

        if stages is None:
            stages = StageClock(dict(request.stage_budgets_s))
        t0 = time.perf_counter()
        with stages.stage("load", 0.0, f"reading {request.map_path}"):
            city = load_map(request.map_path, height_fields=request.height_fields)
            planning_area = request_planning_area(request, city)
            frame, area = planning_area.frame, planning_area.area_m
            obstacle_map = build_obstacles(
                city,
                frame=frame,
                area_m=area,
                alt_cap_m=request.obstacle_cap_m,
                vertical_margin_m=request.vertical_margin_m,
                level_height_m=request.level_height_m,
                unknown_height=request.unknown_height,
            )
            report = city.height_report()
            if report:
                log.warning("%s: %s", request.map_path, report)
            if city.repaired_count:
                log.warning("%s: %d footprint(s) repaired (never shrunk: hull or union of "
                            "their parts)", request.map_path, city.repaired_count)
            planning = grow_obstacles(obstacle_map.obstacles, obstacle_map.area,
                                      request.safety_margin_m)
        with stages.stage("mesh", 0.05, f"navigation mesh of {len(planning)} obstacles"):
            mesh = NavMesh.build(obstacle_map.area, planning)
        dt = time.perf_counter() - t0
        log.info("plan context for %s built in %.3f s", request.map_path, dt)
        return cls(Path(request.map_path), cls.key_for(request), obstacle_map, mesh, dt, city,
                   planning_obstacles=tuple(planning),
                   safety_margin_m=request.safety_margin_m, planning_area=planning_area,
                   stage_record={k: dict(stages.record[k]) for k in ("load", "mesh")})

    def map_report(self) -> dict:
        """What the map gave (plan.json ``map_input``): features read, buildings, footprints
        repaired (never shrunk), buildings without a readable height, the height warning."""
        city = self.city
        if city is None:
            return {}
        return {"features_read": int(city.features_read), "buildings": len(city.buildings),
                "repaired": int(city.repaired_count),
                "unknown_heights": int(city.unknown_height_count),
                "height_report": city.height_report()}

    def matches(self, request: PlanRequest) -> bool:
        """Same map parameters, and (default area) the request's endpoints fit this area."""
        if self.key != self.key_for(request):
            return False
        return self.planning_area is None or area_fits(self.planning_area, request)


def grow_obstacles(obstacles, area, margin_m: float) -> list:
    """Footprints grown by ``margin_m`` (mitred, so every point outside is at least ``margin_m``
    from the original), merged where they meet, holes filled, clipped to the area."""
    if margin_m <= 0 or not len(obstacles):
        return list(obstacles)
    import numpy as np
    import shapely

    from gcs_planner.maps.obstacles import _merge_and_clip

    grown = shapely.buffer(np.asarray(list(obstacles), dtype=object), margin_m,
                           join_style="mitre", mitre_limit=10.0)
    # only grown footprints that meet are united (one spatial query, not a union of 14,000)
    out, _, _ = _merge_and_clip(list(grown), [math.nan] * len(grown), area, 1e-9)
    return out


def _map_south_west(city: Any) -> GeoPoint:
    """South-west corner of the map's bounding box (lon/lat)."""
    bounds = getattr(city, "bounds_lonlat", None)
    if bounds is None:
        bounds = city.bbox_lonlat
    west, south = float(bounds[0]), float(bounds[1])
    return GeoPoint(south, west)


def resolve_limits(request: PlanRequest):
    """The optimal-control bounds: from the request's vehicle profile (``extra["limits"]``, a
    ``VehicleLimits``, still overrides it for callers that built one)."""
    limits = request.extra.get("limits")
    return limits if limits is not None else request.profile.limits()


def seed_radius_m(request: PlanRequest, limits) -> float:
    """The seed's clearance radius: the request's, or the scenario's turn radius."""
    if request.radius_m is not None:
        return request.radius_m
    if request.scenario is Scenario.SPEED:
        return limits.turn_radius_m(limits.speed_min_m_s)
    return limits.turn_radius_m(limits.speed_max_m_s)


def run_plan(
    request: PlanRequest,
    out_dir: Path,
    *,
    progress: ProgressFn | None = None,
    context: PlanContext | None = None,
    write_figures: bool = True,
    figures: str = "wait",
) -> PlanBundle:
    """Plan one request, write its plan directory into ``out_dir``, return its bundle.

    ``figures``: ``wait`` (plan.png / states.png drawn before plan.json), ``background`` (drawn
    by a detached process once every other file is written: see :mod:`.background`) or ``none``;
    ``write_figures=False`` is ``none``.

    Raises
    ------
    PlannerError
        Bad input (map, positions), no path.  An optimal solve that fails or does not verify
        does not raise: the bundle is ``seed-only`` (exit code 5) and the files are written.
        A seed that no mission can fly (fly-by turns at the profile's radius would leave the
        clearance) gives a ``failed`` bundle with the reason, and no mission files.
    """
    from gcs_planner.plan import PlanStatus, write_bundle
    from gcs_planner.plan.feasibility import dynamic_violation
    from gcs_planner.planning import plan_seed
    from gcs_planner.service import outputs
    from gcs_planner.trajectory import seed_trajectory

    report = progress or _noop_progress
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stages = StageClock(dict(request.stage_budgets_s), progress=report)
    if context is None or not context.matches(request):
        report("map", 0.0, f"loading {request.map_path}")
        context = PlanContext.load(request, stages)
    else:  # built before (the daemon's worker): its build stages, marked as reused
        stages.record.update({k: {**v, "reused": True} for k, v in context.stage_record.items()})
    om = context.obstacle_map
    frame: LocalFrame = om.frame
    limits = resolve_limits(request)
    scenario = request.scenario
    start_xy = request.start.to_enu(frame)
    goal_xy = request.goal.to_enu(frame)
    radius = seed_radius_m(request, limits)
    mode = request.search

    report("seed", 0.1, f"seed path at clearance {radius:.2f} m")
    with stages.stage("seed", 0.1, "seed path"):
        check_endpoints(context, request, start_xy, goal_xy, radius)
        seed = plan_seed(context.mesh, start_xy, goal_xy, radius, mode=mode)
        # query_ms as bench/seed.py measures it: the median of repeated queries (the first
        # query of a process also pays one-time set-up, which is not the query's cost)
        times = [seed.query_time_s] + [
            plan_seed(context.mesh, start_xy, goal_xy, radius, mode=mode).query_time_s
            for _ in range(2)]
        seed = replace(seed, query_time_s=sorted(times)[1]) if is_dataclass(seed) else seed
        seed_other = None
        if (request.scenario is Scenario.SPEED and request.blend
                and request.method is Method.OPTIMAL):
            r_max = limits.turn_radius_m(limits.speed_max_m_s)
            if r_max > radius + 1e-9:
                try:
                    seed_other = plan_seed(context.mesh, start_xy, goal_xy, r_max, mode=mode)
                except StageBudgetExceeded:
                    raise
                except PlannerError as exc:
                    log.info("no max-speed-radius seed for blending: %s", exc)
        seed_traj = seed_trajectory(seed, limits, scenario)
        seed_violation = dynamic_violation(seed_traj, limits)
    trajectory = None
    status, error = PlanStatus.OK, None
    optimal_extra: dict = {}
    if request.method is Method.OPTIMAL:
        report("optimal", 0.3, f"optimal control, {scenario.value} scenario")
        t0 = time.perf_counter()
        with stages.stage("optimal", 0.3, "optimal control", fatal=False):
            try:
                trajectory, optimal_extra = _solve(seed, seed_other, limits, scenario, om,
                                                   report, request.safety_margin_m,
                                                   wall_time_s=stages.budget_s("optimal"))
            except TrajectoryInfeasible as exc:
                status, error = PlanStatus.SEED_ONLY, str(exc)
                optimal_extra = {"solver_status": getattr(exc, "solver_status", None)}
                log.warning("optimal solve failed, keeping the seed: %s", exc)
            else:
                if not trajectory.verification.verified:
                    status = PlanStatus.SEED_ONLY
                    error = ("optimal trajectory failed independent verification: "
                             + describe_verification(trajectory.verification))
                    log.warning("%s; keeping the seed", error)
        if stages.record["optimal"]["status"] == "exceeded":
            over = (f"stage 'optimal' exceeded its time budget of "
                    f"{stages.budget_s('optimal'):g} s ({stages.elapsed_s('optimal'):.1f} s); "
                    f"raise it with --stage-budget optimal=SECONDS")
            status, error = PlanStatus.SEED_ONLY, over + (f" (and: {error})" if error else "")
            log.warning("%s; keeping the seed", over)
        optimal_extra["compute_time_s"] = time.perf_counter() - t0
    flown = trajectory if (trajectory is not None and status is PlanStatus.OK) else seed_traj
    kept_seed = _seed_of(trajectory, seed, seed_other) if flown is trajectory else seed
    report("bounds", 0.8, "exact shortest paths near the route (lower bounds)")
    with stages.stage("bounds", 0.8, "exact references and bounds", fatal=False):
        bounds = _bounds(context, start_xy, goal_xy, radius, limits.speed_max_m_s, kept_seed,
                         upper_bound_m=float(seed.length_m), method=request.method)

    report("mission", 0.85, "mission, fence and files")
    with stages.stage("outputs", 0.85, "mission, fence and plan"):
        mission = fence = None
        try:
            mission, fence = outputs.build_mission_and_fence(request, om, flown, seed, limits,
                                                             radius, city=context.city)
        except (StageBudgetExceeded, LandingBlocked):  # a refusal, whichever path is flown
            raise
        except PlannerError as exc:
            if flown is not seed_traj:
                raise
            why = (f"the seed is not dynamically feasible ({seed_violation.describe()}) and "
                   if seed_violation is not None else "")
            error = (f"{why}no mission with fly-by turns at the profile's turn radius keeps its "
                     f"clearance: {exc}") + (f" (after: {error})" if error else "")
            status = PlanStatus.FAILED
            log.warning("plan refused: %s", error)
        bundle = outputs.build_bundle(
            request=request, status=status, error=error, om=om, context=context,
            limits=limits, seed=seed, seed_other=seed_other, seed_traj=seed_traj,
            seed_violation=seed_violation, result=trajectory, optimal_extra=optimal_extra,
            bounds=bounds, mission=mission, fence=fence, flown=flown, start_xy=start_xy,
            goal_xy=goal_xy)
    # the files themselves are written after the record closes (plan.json holds the record)
    bundle = replace(bundle, summary=replace(bundle.summary, stages=dict(stages.record)))
    if not write_figures:
        figures = "none"
    if figures not in ("wait", "background", "none"):
        raise ConfigError(f"figures: expected wait, background or none, got {figures!r}")
    writer = outputs.figure_writer(limits)
    if figures == "wait":
        bundle = write_bundle(bundle, out_dir, figures=writer)
    elif figures == "none":
        bundle = write_bundle(bundle, out_dir, figures=None)
    else:  # the files list names the figures; a detached process draws them afterwards
        bundle = write_bundle(bundle, out_dir, figures=lambda layout, b: [layout.plan_png.name,
                                                                         layout.states_png.name])
        outputs.write_figures_detached(writer, bundle, out_dir)
    report("done", 1.0, f"{bundle.status.value}: files in {out_dir}")
    return bundle


def _seed_of(trajectory, seed, seed_other):
    """The seed whose corridor the kept trajectory was solved in (blending picks one)."""
    label_radius = getattr(trajectory, "seed_radius_m", None)
    if seed_other is not None and trajectory is not None:
        if getattr(trajectory, "label", "") == "max-speed-radius":
            return seed_other
        if label_radius is not None and abs(label_radius - seed_other.radius_m) < 1e-9:
            return seed_other
    return seed


#: Clearance used for the lower bound: the shortest path that merely avoids the obstacles
#: (the exact reference needs r > 0; 1 mm changes a length by micrometres per corner).
FREE_CLEARANCE_M = 1e-6
#: Corner budgets of the exact references (their build grows faster than the square of the
#: corners near the route: 400 corners take 0.5-1.5 s on one core): an optimal plan gives both
#: the full budget and, past it, computes
#: them over the obstacles nearest the route only (a relaxation: still lower bounds, recorded as
#: not proven exact); a seed plan (which solves no optimum to bound: the references are its
#: report, not its route) gives both a small one and skips them past it, so that they stay a
#: fraction of the plan's time (``computation`` says how each was computed, or why not).
REFERENCE_CORNER_BUDGET = 400
SEED_REFERENCE_CORNER_BUDGET = 300


def _bounds(context: PlanContext, start_xy, goal_xy, radius_m: float, speed_max_m_s: float,
            kept_seed, *, upper_bound_m: float | None = None, method: Method = Method.OPTIMAL):
    """The plan's bounds (see :class:`gcs_planner.plan.PlanBounds`); never fatal.

    The exact references are built over the obstacles near the route only (the ellipse of the
    seed's length around start and goal, grown until the result is proven exact:
    :func:`gcs_planner.planning.reference.bounded_shortest_length_m`); ``computation`` records
    how each was computed, or why it was not (a corner budget)."""
    from gcs_planner.plan import PlanBounds
    from gcs_planner.planning.corridor_bound import corridor_shortest_length_m
    from gcs_planner.planning.reference import bounded_shortest_length_m

    obstacles = context.planning_obstacles or context.obstacle_map.obstacles
    area = context.obstacle_map.area
    computation: dict = {}
    lengths: list[float | None] = []
    budget = (REFERENCE_CORNER_BUDGET if method is Method.OPTIMAL
              else SEED_REFERENCE_CORNER_BUDGET)
    for key, r in (("seed_clearance_shortest", radius_m), ("lower_bound", FREE_CLEARANCE_M)):
        t0 = time.perf_counter()
        try:
            length, info = bounded_shortest_length_m(obstacles, area, start_xy, goal_xy, r,
                                                     upper_bound_m=upper_bound_m,
                                                     corner_budget=budget,
                                                     relax=method is Method.OPTIMAL)
            lengths.append(float(length))
            info = {"computed": True, **info}
        except PlannerError as exc:  # the reference is reported, never fatal
            log.warning("exact reference at r = %.3g m not computed: %s", r, exc)
            lengths.append(None)
            info = {"computed": False, "reason": str(exc)}
        info.update(radius_m=float(r), time_s=round(time.perf_counter() - t0, 6))
        computation[key] = info
    exact_r, exact_free = lengths
    t0 = time.perf_counter()
    try:
        corridor_len = corridor_shortest_length_m(kept_seed.corridor, start_xy, goal_xy)
        computation["corridor_bound"] = {
            "computed": True, "method": "shortest zero-clearance path inside the kept "
            "corridor's triangles", "time_s": round(time.perf_counter() - t0, 6)}
    except (PlannerError, ValueError) as exc:
        log.warning("corridor bound not computed: %s", exc)
        corridor_len = None
        computation["corridor_bound"] = {"computed": False, "reason": str(exc)}
    return PlanBounds(
        lower_bound_s=None if exact_free is None else exact_free / speed_max_m_s,
        corridor_bound_s=None if corridor_len is None else corridor_len / speed_max_m_s,
        seed_clearance_shortest_length_m=exact_r,
        seed_clearance_shortest_s=None if exact_r is None else exact_r / speed_max_m_s,
        computation=computation)


def _solve(seed, seed_other, limits, scenario, om, report, safety_margin_m: float = 0.0,
           wall_time_s: float | None = None):
    """Solve the optimal-control problem (blended over two seeds in the speed scenario).

    ``wall_time_s`` bounds each NLP solve (IPOPT's ``max_wall_time``: a solve past it stops,
    and the plan keeps the seed); the stage's total is checked by the caller.
    Returns the kept result and the blend's description (``chosen``, ``candidates``)."""
    from gcs_planner import trajectory as traj

    def on_progress(p) -> None:
        label = f"{p.label}: " if getattr(p, "label", "") else ""
        report("optimal", 0.3 + 0.05 * min(10, int(p.refinement)),
               f"{label}mesh pass {p.refinement}, iteration {p.iteration}, objective "
               f"{float(p.objective_s):.2f} s, infeasibility {float(p.infeasibility):.1e}")

    ipopt = () if wall_time_s is None else (("max_wall_time", float(wall_time_s)),)
    options = traj.SolveOptions(safety_margin_m=safety_margin_m, ipopt_options=ipopt)
    if seed_other is None:
        result = traj.solve_optimal(
            seed, limits=limits, scenario=scenario, obstacles=om.obstacles, progress=on_progress,
            options=options,
        )
        return result, {}
    blended = traj.solve_blended(
        seed_other, seed, limits=limits, obstacles=om.obstacles, progress=on_progress,
        options=options,
    )
    candidates = []
    for c in blended.candidates:  # solve_time_s: the candidate's wall time (0 when pruned)
        if c.result is None:
            candidates.append({"label": c.label, "seed_radius_m": float(c.seed_radius_m),
                               "solve_time_s": float(c.solve_time_s),
                               "error": f"skipped: {c.skipped}" if c.skipped else c.error})
        else:
            candidates.append({"label": c.label, "seed_radius_m": float(c.seed_radius_m),
                               "objective_s": float(c.result.objective_s),
                               "verified": bool(c.result.verification.verified),
                               "solve_time_s": float(c.solve_time_s)})
    return blended.best, {"chosen": blended.best_label, "candidates": candidates,
                          "parallel": bool(blended.parallel)}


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
