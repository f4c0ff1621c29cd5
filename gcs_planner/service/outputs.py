"""The files ``plan --out DIR`` writes (INTERFACES.md), and the ``plan.json`` summary."""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import LineString

from gcs_planner.frames import GeoPoint, wrap_angle_rad

log = logging.getLogger(__name__)

#: How much closer than the planned path the mission's straight legs may come to an obstacle.
CLEARANCE_SLACK_M = 1.0

TRAJECTORY_COLUMNS = (
    "t_s", "x_m", "y_m", "lat_deg", "lon_deg", "heading_rad", "heading_rate_rad_s",
    "speed_m_s", "u_heading_accel_rad_s2", "u_accel_m_s2", "phase",
)


def min_distance_m(xy: np.ndarray, obstacles) -> float:
    """Smallest distance from the polyline ``xy`` (N,2) to any obstacle polygon."""
    if len(obstacles) == 0:
        return math.inf
    line = LineString(xy) if len(xy) > 1 else None
    if line is None:
        return math.inf
    import shapely

    return float(min(shapely.distance(line, np.asarray(obstacles, dtype=object))))


def build_mission_and_fence(request, om, flown, seed, limits, radius_m: float):
    """Mission items along the flown path, and the obstacles/area as a fence plan."""
    from gcs_planner.mission import build_fence, build_mission

    xy = np.column_stack([flown.x_m, flown.y_m])
    home = _home(request, om)
    clearance = min_distance_m(xy, om.obstacles)
    # A straight leg that cuts one of the path's arcs comes closer than the arc does: allow the
    # legs 1 m less than the path's own clearance (CLEARANCE_SLACK_M), never below zero.
    clearance = 0.0 if not math.isfinite(clearance) else max(0.0, clearance - CLEARANCE_SLACK_M)
    mission = build_mission(
        xy,
        np.asarray(flown.speed_m_s, float),
        frame=om.frame,
        obstacles=om.obstacles,
        clearance_m=clearance,
        turn_radius_m=limits.turn_radius_m(float(np.max(flown.speed_m_s))),
        cruise_alt_rel_home_m=request.cruise_alt_rel_home_m,
        firmware=request.firmware,
        vehicle=request.vehicle,
        home=home,
    )
    fence = build_fence(om, firmware=request.firmware, vehicle=request.vehicle)
    return mission, fence


def _home(request, om) -> GeoPoint:
    x, y = request.start.to_enu(om.frame)
    lat, lon, _ = om.frame.enu_to_geodetic(x, y, 0.0)
    return GeoPoint(float(lat), float(lon), 0.0)


def _latlon(om, x, y) -> dict:
    lat, lon, _ = om.frame.enu_to_geodetic(x, y, 0.0)
    return {"lat_deg": round(float(lat), 8), "lon_deg": round(float(lon), 8),
            "x_m": round(float(x), 4), "y_m": round(float(y), 4)}


def plan_summary(*, request, status, om, seed, seed_traj, trajectory, optimal_json, limits,
                 start_xy, goal_xy, lower_bound_s, lower_bound_free_s, exact_length_m, mission, fence, error,
                 seed_other, context) -> dict:
    """The ``plan.json`` content (INTERFACES.md keys, SI, unit in every key)."""
    from gcs_planner.trajectory import seed_objective_of

    seed_json = {
        "radius_m": float(seed.radius_m),
        "length_m": float(seed.length_m),
        # the paper's Triplanner objective: the seed flown at the one speed its radius allows
        "objective_s": seed_objective_of(seed, limits),
        # the seed re-timed by the guess recipe (max speed on straights): trajectory.csv's time
        "retimed_objective_s": float(seed_traj.t_s[-1]),
        "query_ms": float(seed.query_time_s * 1e3),
        "corridor_triangles": len(seed.corridor),
        "search": request.search.value,
    }
    out: dict[str, Any] = {
        "status": status,
        "method": request.method.value,
        "scenario": request.scenario.value,
        "firmware": request.firmware.value,
        "vehicle": request.vehicle.value,
        "preset": request.preset,
        "map": str(request.map_path),
        "origin": {"lat_deg": om.frame.origin_lat_deg, "lon_deg": om.frame.origin_lon_deg},
        "start": _latlon(om, *start_xy),
        "goal": _latlon(om, *goal_xy),
        "alt_cap_m": float(request.alt_cap_m),
        "cruise_alt_rel_home_m": float(request.cruise_alt_rel_home_m),
        "obstacle_cutoff_m": float(request.obstacle_cutoff_m),
        "obstacles_count": len(om.obstacles),
        "safety_margin_m": float(request.safety_margin_m),
        "mesh_build_s": float(context.build_time_s),
        "limits": {
            "speed_max_m_s": limits.speed_max_m_s,
            "speed_min_m_s": limits.speed_min_m_s,
            "turn_rate_max_rad_s": limits.turn_rate_max_rad_s,
            "heading_accel_max_rad_s2": limits.heading_accel_max_rad_s2,
            "accel_max_m_s2": limits.accel_max_m_s2,
        },
        "vehicle_profile": request.profile.to_json(),
        "seed": seed_json,
        "optimal": optimal_json,
        "lower_bound_s": lower_bound_s,
        "lower_bound_free_s": lower_bound_free_s,
        "exact_shortest_length_m": exact_length_m,
        "mission": {
            "items": len(mission.items),
            "fence_polygons": _count_fence_polygons(fence),
            "fence_items": len(fence.items),
            "source": "optimal" if (trajectory is not None and status == "ok") else "seed",
        },
    }
    if seed_other is not None:
        out["seed_max_speed_radius"] = {
            "radius_m": float(seed_other.radius_m),
            "length_m": float(seed_other.length_m),
            "query_ms": float(seed_other.query_time_s * 1e3),
            "corridor_triangles": len(seed_other.corridor),
        }
    if error:
        out["error"] = error
    return out


def _count_fence_polygons(fence) -> int:
    from gcs_planner.mission.fence import fence_shapes

    polygons, circles = fence_shapes(fence)
    return len(polygons) + len(circles)


def write_trajectory_csv(path: Path, om, traj) -> None:
    """``trajectory.csv``: one row per sample, INTERFACES.md columns."""
    lat, lon, _ = om.frame.enu_to_geodetic(traj.x_m, traj.y_m, 0.0)
    heading = wrap_angle_rad(traj.heading_rad)
    cols = [traj.t_s, traj.x_m, traj.y_m, lat, lon, heading, traj.heading_rate_rad_s,
            traj.speed_m_s, traj.u_heading_accel_rad_s2, traj.u_accel_m_s2]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRAJECTORY_COLUMNS)
        for i in range(len(traj.t_s)):
            row = [f"{float(c[i]):.9g}" for c in cols[:3]]
            row += [f"{float(lat[i]):.8f}", f"{float(lon[i]):.8f}"]
            row += [f"{float(c[i]):.9g}" for c in cols[5:]]
            row.append(str(int(traj.phase[i])))
            w.writerow(row)


def path_geojson(om, seed, trajectory, mission) -> dict:
    """``path.geojson``: kinds seed, optimal, corridor, obstacle, waypoint (lon/lat)."""
    from gcs_planner.mission import path_geojson as build

    s = seed.sample(2.0)
    opt_xy = opt_props = None
    if trajectory is not None:
        opt_xy = np.column_stack([trajectory.x_m, trajectory.y_m])
        opt_props = {"objective_s": float(trajectory.objective_s),
                     "verified": bool(trajectory.verification.verified)}
    heights = list(om.heights_m)
    return build(
        om.frame,
        seed_xy_m=np.column_stack([s.x_m, s.y_m]),
        optimal_xy_m=opt_xy,
        corridor=seed.corridor,
        obstacles=om.obstacles,
        obstacle_heights_m=heights,
        mission=mission,
        seed_properties={"radius_m": float(seed.radius_m), "length_m": float(seed.length_m)},
        optimal_properties=opt_props,
    )


def write_all(out_dir: Path, *, plan_json, om, seed, seed_traj, trajectory, trajectory_rejected,
              flown, mission, fence, limits=None,
              write_figures: bool = True) -> list[str]:
    """Write every output file; returns their names."""
    from gcs_planner.mission import write_kml, write_qgc_plan, write_waypoints

    out_dir = Path(out_dir)
    files: list[str] = []

    def done(name: str) -> None:
        files.append(name)

    write_trajectory_csv(out_dir / "trajectory.csv", om, flown)
    done("trajectory.csv")
    gj = path_geojson(om, seed, trajectory, mission)
    (out_dir / "path.geojson").write_text(json.dumps(gj))
    done("path.geojson")
    write_qgc_plan(out_dir / "mission.plan", mission, fence)
    done("mission.plan")
    write_waypoints(out_dir / "mission.waypoints", mission)
    done("mission.waypoints")
    s = seed.sample(2.0)
    write_kml(out_dir / "mission.kml", mission, frame=om.frame,
              path_xy_m=np.column_stack([flown.x_m, flown.y_m]),
              seed_xy_m=np.column_stack([s.x_m, s.y_m]),
              alt_rel_home_m=plan_json["cruise_alt_rel_home_m"],
              name=f"gcs-planner {plan_json['method']} {plan_json['scenario']}")
    done("mission.kml")
    if write_figures:
        from gcs_planner.figures.plan import plot_plan
        from gcs_planner.figures.states import plot_states

        plot_plan(out_dir / "plan.png", om, seed=seed,
                  trajectory=trajectory if trajectory is not None else trajectory_rejected,
                  mission=mission, title=_title(plan_json))
        done("plan.png")
        shown = trajectory if trajectory is not None else trajectory_rejected
        if shown is None:
            label = "seed (re-timed)"
        elif trajectory is None:
            label = "optimal (NOT verified)"
        else:
            label = "optimal"
        plot_states(out_dir / "states.png", optimal=shown if shown is not None else seed_traj,
                    seed=seed_traj if shown is not None else None, limits=limits,
                    title=_title(plan_json), optimal_label=label)
        done("states.png")
    plan_json["files"] = files + ["plan.json"]
    (out_dir / "plan.json").write_text(json.dumps(plan_json, indent=2, default=_json_default))
    files.append("plan.json")
    return files


def _title(plan_json: dict) -> str:
    return (f"{plan_json['method']} · {plan_json['scenario']} scenario · "
            f"seed R = {plan_json['seed']['radius_m']:.2f} m · status {plan_json['status']}")


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return str(obj)
