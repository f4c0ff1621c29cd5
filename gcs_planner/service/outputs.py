"""The plan pipeline's outputs: mission and fence from the flown trajectory, the
:class:`~gcs_planner.plan.PlanBundle` of a run, and its figures (the files themselves are
written by :func:`gcs_planner.plan.write_bundle`)."""

from __future__ import annotations

import logging
import math

import numpy as np
from shapely.geometry import LineString

from gcs_planner.frames import GeoPoint

log = logging.getLogger(__name__)

#: How much closer than the planned path the mission's straight legs may come to an obstacle.
CLEARANCE_SLACK_M = 1.0



def min_distance_m(xy: np.ndarray, obstacles) -> float:
    """Smallest distance from the polyline ``xy`` (N,2) to any obstacle polygon."""
    if len(obstacles) == 0:
        return math.inf
    line = LineString(xy) if len(xy) > 1 else None
    if line is None:
        return math.inf
    import shapely

    # the nearest obstacle through a spatial tree (exact distance; a map of 14,000 obstacles
    # took 0.5-2 s measured against every polygon)
    _, dist = shapely.STRtree(np.asarray(obstacles, dtype=object)).query_nearest(
        line, return_distance=True, all_matches=False)
    return float(dist.min())


def landing_footprints(request, om, city):
    """What a NAV_LAND end must clear: every building of the loaded map (any height: the
    obstacle map keeps only those above the cap less the margin), or, without the map, the
    obstacles (callers that give none have no other buildings)."""
    from gcs_planner.mission.landing import GroundFootprints

    if city is None or not city.buildings:
        return GroundFootprints.of(om.obstacles, om.heights_m)
    return GroundFootprints.from_city(city, om.frame, request.level_height_m)


def landing_clearance_m(request, radius_m: float) -> float:
    """A landing's clearance: the plan's (the seed's clearance radius plus the safety margin),
    the same as the endpoint check's."""
    return float(radius_m) + float(request.safety_margin_m)


def check_land_goal(request, om, city, goal_xy, radius_m: float) -> None:
    """A land end's touchdown point against every building, before planning (fail fast)."""
    from gcs_planner.mission.convert import EndAction
    from gcs_planner.mission.landing import check_landing

    if request.end_action is EndAction.LAND:
        check_landing(request.vehicle, goal_xy, landing_footprints(request, om, city),
                      clearance_m=landing_clearance_m(request, radius_m), frame=om.frame)


def build_mission_and_fence(request, om, flown, seed, limits, radius_m: float, city=None):
    """Mission items along the flown path, and the obstacles/area as a fence plan (a land end
    is checked against every building of ``city``, the loaded map: .mission.landing)."""
    from gcs_planner.mission import build_mission
    from gcs_planner.mission.convert import EndAction

    # one sample per time (trajectory samples hold both sides of control jumps at one time)
    keep = np.concatenate([[True], np.diff(np.asarray(flown.t_s, float)) > 0])
    xy = np.column_stack([flown.x_m, flown.y_m])[keep]
    home = _home(request, om)
    crossed = _straight_return_crossings(request, om, xy, home)
    clearance = min_distance_m(xy, om.obstacles)
    # A straight leg that cuts one of the path's arcs comes closer than the arc does: allow the
    # legs 1 m less than the path's own clearance (CLEARANCE_SLACK_M), never below zero.
    clearance = 0.0 if not math.isfinite(clearance) else max(0.0, clearance - CLEARANCE_SLACK_M)
    mission = build_mission(
        xy,
        np.asarray(flown.speed_m_s, float)[keep],
        frame=om.frame,
        obstacles=om.obstacles,
        clearance_m=clearance,
        turn_radius_m=limits.turn_radius_m(float(np.max(flown.speed_m_s))),
        cruise_alt_rel_home_m=request.cruise_alt_rel_home_m,
        firmware=request.firmware,
        vehicle=request.vehicle,
        home=home,
        end=request.end_action,
        return_via_route=bool(crossed),
        climb_gradient=request.profile.climb_rate_max_m_s / float(np.max(flown.speed_m_s)),
        ground_footprints=(landing_footprints(request, om, city)
                           if request.end_action is EndAction.LAND else None),
        landing_clearance_m=landing_clearance_m(request, radius_m),
    )
    mission = _with_return_note(mission, request, crossed)
    return mission, _route_fence(request, om, xy, seed, limits)


def _route_fence(request, om, xy, seed, limits):
    """The plan's fence (``request.fence``): None, or the route's/all obstacles that fit the
    profile's fence capacity (gcs_planner.mission.fence.build_route_fence)."""
    from shapely.geometry import Polygon

    from gcs_planner.mission.fence import build_route_fence

    mode = request.fence.value
    if mode == "none":
        return None
    corridor = [Polygon(np.asarray(t.vertices_m, float)) for t in getattr(seed, "corridor", ())]
    fence, _ = build_route_fence(
        om, route_xy=xy, corridor=corridor,
        buffer_m=2.0 * limits.turn_radius_m(limits.speed_max_m_s), mode=mode,
        capacity_items=request.profile.fence_capacity_items,
        firmware=request.firmware, vehicle=request.vehicle)
    return fence




def _straight_return_crossings(request, om, xy, home) -> list[float]:
    """Heights of the obstacles the straight line from the goal to home passes within the
    safety margin of (an RTL end flies it at the vehicle's RTL altitude, unplanned)."""
    if request.end_action.value != "rtl":
        return []
    hx, hy, _ = om.frame.geodetic_to_enu(home.lat_deg, home.lon_deg, 0.0)
    leg = LineString([tuple(xy[-1]), (float(hx), float(hy))]).buffer(
        float(request.safety_margin_m) + 1e-6)
    import shapely

    if not len(om.obstacles):
        return []
    hit = shapely.intersects(leg, np.asarray(om.obstacles, dtype=object))
    return [float(h) for h, x in zip(om.heights_m, hit, strict=True) if x]


def _with_return_note(mission, request, crossed: list[float]):
    """An RTL mission's notes: the straight return is clear (RTL at or above the cruise
    altitude), or it crosses obstacles and the mission returns along the route first."""
    from dataclasses import replace

    if request.end_action.value != "rtl":
        return mission
    from gcs_planner.link.watch import rtl_altitude_param

    param = rtl_altitude_param(request.firmware, request.vehicle, 1.0)[0]
    if not crossed:
        note = (f"RTL: the straight return from the goal to home keeps "
                f"{request.safety_margin_m:g} m from every obstacle at the cruise altitude: `fly` "
                f"sets the vehicle's RTL altitude ({param}) to "
                f"{request.cruise_alt_rel_home_m:.0f} m")
    else:
        note = (f"RTL: the straight line from the goal to home crosses {len(crossed)} "
                f"obstacle(s) up to {max(crossed):.0f} m tall, so the mission flies the route "
                f"back to the start (home) before its RTL item; RTL then climbs or descends "
                f"to the vehicle's RTL altitude ({param}) above home and lands or loiters "
                f"there")
    return replace(mission, notes=tuple(mission.notes) + (note,))


def _home(request, om) -> GeoPoint:
    x, y = request.start.to_enu(om.frame)
    lat, lon, _ = om.frame.enu_to_geodetic(x, y, 0.0)
    return GeoPoint(float(lat), float(lon), 0.0)


def _point(om, x, y):
    from gcs_planner.plan import PlanPoint

    lat, lon, _ = om.frame.enu_to_geodetic(x, y, 0.0)
    return PlanPoint(float(lat), float(lon), float(x), float(y))


#: Chord error (m) of the seed's arcs as drawn in ``path.geojson`` and the KML.
ARC_CHORD_ERROR_M = 5e-4


def seed_polyline_xy(seed) -> np.ndarray:
    """The seed as a polyline whose chords stay within :data:`ARC_CHORD_ERROR_M` of its arcs
    (ENU m): for radius R, a chord of angle θ is off the arc by R (1 - cos θ/2)."""
    r = float(seed.radius_m)
    theta = 2.0 * math.acos(max(-1.0, 1.0 - ARC_CHORD_ERROR_M / r)) if r > 0 else math.pi
    spacing = max(1e-3, r * theta * 0.999)
    s = seed.sample(spacing)
    return np.column_stack([s.x_m, s.y_m])


def seed_summary(seed, limits, request, seed_traj, violation):
    """The :class:`~gcs_planner.plan.SeedSummary` of a seed path and its re-timed trajectory."""
    from gcs_planner.plan import SeedSummary
    from gcs_planner.trajectory import seed_objective_of

    return SeedSummary(
        radius_m=float(seed.radius_m), length_m=float(seed.length_m),
        objective_s=seed_objective_of(seed, limits),
        retimed_objective_s=None if seed_traj is None else float(seed_traj.t_s[-1]),
        query_ms=float(seed.query_time_s * 1e3), corridor_triangles=len(seed.corridor),
        search=request.search if request is not None else None,
        dynamically_feasible=None if seed_traj is None else violation is None,
        worst_violation=violation)


def build_bundle(*, request, status, error, om, context, limits, seed, seed_other, seed_traj,
                 seed_violation, result, optimal_extra, bounds, mission, fence, flown,
                 start_xy, goal_xy):
    """The :class:`~gcs_planner.plan.PlanBundle` of one pipeline run (nothing written yet)."""
    from gcs_planner.plan import (
        BlendCandidate,
        Method,
        MissionSource,
        OptimalSummary,
        PlanBundle,
        PlanGeometry,
        PlanQuery,
        PlanRun,
        PlanStatus,
        PlanSummary,
        PlanVerification,
        TrajectorySamples,
    )
    from gcs_planner.plan.files import summary_with_mission
    from gcs_planner.trajectory import Scenario

    status = PlanStatus.parse(status)
    query = PlanQuery(
        method=Method.parse(request.method.value), scenario=Scenario.parse(request.scenario.value),
        search=request.search, firmware=request.firmware,
        vehicle=request.vehicle, preset=request.preset, map_path=str(request.map_path),
        start=_point(om, *start_xy), goal=_point(om, *goal_xy),
        alt_cap_m=float(request.alt_cap_m),
        cruise_alt_rel_home_m=float(request.cruise_alt_rel_home_m),
        obstacle_cutoff_m=float(request.obstacle_cutoff_m),
        safety_margin_m=float(request.safety_margin_m),
        end_action=request.end_action.value, fence_mode=request.fence.value)
    optimal = verification = None
    extra = optimal_extra or {}
    if request.method.value == "optimal":
        if result is not None:
            v = result.verification
            candidates = tuple(BlendCandidate(**c) for c in extra.get("candidates", ()))
            optimal = OptimalSummary(
                objective_s=float(result.objective_s), solve_time_s=float(result.solve_time_s),
                compute_time_s=extra.get("compute_time_s", float(result.solve_time_s)),
                iterations=int(result.iterations), mesh_refinements=int(result.mesh_refinements),
                solver_status=str(result.solver_status), blend_chosen=extra.get("chosen"),
                blend_candidates=candidates, blend_parallel=bool(extra.get("parallel", False)))
            verification = PlanVerification(
                verified=bool(v.verified), max_reintegration_error_m=float(v.max_reintegration_error_m),
                min_obstacle_distance_m=float(v.min_obstacle_distance_m), bounds_ok=bool(v.bounds_ok),
                error=error if status is not PlanStatus.OK else None,
                control_violation_rel=dict(v.details).get("control_violation_rel"),
                control_peak_excess_rel=dict(v.details).get("control_peak_excess_rel"))
        else:
            optimal = OptimalSummary(solver_status=extra.get("solver_status"),
                                     compute_time_s=extra.get("compute_time_s"))
            verification = PlanVerification(verified=False, error=error)
    kept = result if (result is not None and status is PlanStatus.OK) else None
    shown = kept if kept is not None else (result if status is PlanStatus.SEED_ONLY else None)
    geometry = PlanGeometry(
        seed_xy_m=seed_polyline_xy(seed),
        optimal_xy_m=None if shown is None else np.column_stack([shown.x_m, shown.y_m]),
        corridor=tuple(np.asarray(t.vertices_m, float) for t in seed.corridor),
        obstacles=tuple(om.obstacles), obstacle_heights_m=tuple(om.heights_m))
    summary = summary_with_mission(
        PlanSummary(obstacles_count=len(om.obstacles), mesh_build_s=float(context.build_time_s),
                    mission_source=MissionSource.OPTIMAL if kept is not None
                    else MissionSource.SEED, map_input=context.map_report() or None),
        mission, fence)
    if mission is None:
        summary = PlanSummary(obstacles_count=summary.obstacles_count,
                              mesh_build_s=summary.mesh_build_s, map_input=summary.map_input)
    return PlanBundle(
        status=status, query=query, profile=request.profile, limits=limits, frame=om.frame,
        seed=seed_summary(seed, limits, request, seed_traj, seed_violation),
        optimal=optimal, verification=verification, bounds=bounds,
        trajectory=None if flown is None else TrajectorySamples.of(flown),
        mission=mission, fence=fence, geometry=geometry, summary=summary,
        other_seed=None if seed_other is None else seed_summary(seed_other, limits, None, None,
                                                                None),
        error=error,
        run=PlanRun(seed=seed, seed_other=seed_other, trajectory=result,
                    seed_trajectory=seed_traj, obstacle_map=om))


def _title(bundle) -> str:
    q = bundle.query
    return (f"{q.method.value} · {q.scenario.value} scenario · "
            f"seed R = {bundle.seed.radius_m:.2f} m · status {bundle.status.value}")


def figure_writer(limits):
    """A ``write_bundle`` figure writer: ``plan.png`` and ``states.png`` from the bundle's run."""

    def write(layout, bundle) -> list[str]:
        from gcs_planner.figures.plan import plot_plan
        from gcs_planner.figures.states import plot_states
        from gcs_planner.plan import PlanStatus

        run = bundle.run
        ok = bundle.status is PlanStatus.OK
        shown = run.trajectory
        plot_plan(layout.plan_png, run.obstacle_map, seed=run.seed, trajectory=shown,
                  mission=bundle.mission, title=_title(bundle))
        if shown is None:
            label = "seed (re-timed)"
        elif not ok:
            label = "optimal (NOT verified)"
        else:
            label = "optimal"
        plot_states(layout.states_png, optimal=shown if shown is not None else run.seed_trajectory,
                    seed=run.seed_trajectory if shown is not None else None, limits=limits,
                    title=_title(bundle), optimal_label=label)
        return [layout.plan_png.name, layout.states_png.name]

    return write


def write_figures_detached(writer, bundle, out_dir) -> int | None:
    """Draw ``writer``'s figures (plan.png, states.png) in a detached process, each under a
    temporary name renamed into place when complete; draws them here when no detached process
    can be started safely.  Returns the renderer's pid (None: drawn here)."""
    import os
    from pathlib import Path
    from types import SimpleNamespace

    from gcs_planner.plan.layout import PlanLayout
    from gcs_planner.service.background import run_detached

    final = PlanLayout(Path(out_dir))
    tmp = SimpleNamespace(plan_png=final.root / f".{final.plan_png.name}.part.png",
                          states_png=final.root / f".{final.states_png.name}.part.png")

    def draw() -> None:
        writer(tmp, bundle)
        os.replace(tmp.plan_png, final.plan_png)
        os.replace(tmp.states_png, final.states_png)

    pid = run_detached(draw)
    if pid is None:
        writer(final, bundle)
    return pid
