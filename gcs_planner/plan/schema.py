"""``plan.json``: the bundle's summary as JSON, schema version 2 (the only module that knows its keys).

Every key is SI with the unit in its name.  Top level:

- ``schema_version`` (2), ``status`` (``ok`` | ``seed-only`` | ``failed``), ``error`` (when not ok);
- the query: ``method``, ``scenario``, ``search`` (under ``seed``), ``firmware``, ``vehicle``,
  ``preset``, ``map``, ``origin`` / ``start`` / ``goal`` (``lat_deg``, ``lon_deg``, and ``x_m``,
  ``y_m`` in the ENU frame at ``origin``), ``alt_cap_m``, ``cruise_alt_rel_home_m``,
  ``obstacle_cutoff_m``, ``safety_margin_m`` and ``safety_margin`` (its text: ``margin 5 m``, or
  ``margin 0 m (paper setting; not for flight)``);
- ``vehicle_profile``: the :class:`~gcs_planner.vehicle.VehicleProfile` (its ``to_json``);
- ``limits``: the optimal-control bounds used (``speed_max_m_s``, ``speed_min_m_s``, ``turn_rate_max_rad_s``,
  ``heading_accel_max_rad_s2``, ``accel_max_m_s2``);
- ``seed``: ``radius_m``, ``length_m``, ``objective_s`` (flown at the speed its radius allows),
  ``retimed_objective_s``, ``query_ms``, ``corridor_triangles``, ``search``,
  ``dynamically_feasible`` and ``worst_violation`` (``quantity``, ``value``, ``limit``, ``t_s``);
- ``optimal`` (null for a seed plan): ``objective_s``, ``solve_time_s`` (the kept solve),
  ``compute_time_s`` (wall time of all solves, both blended candidates included; with
  ``blend.parallel`` the second ran in a worker process beside the first), ``iterations``,
  ``mesh_refinements``, ``solver_status``, the verification (``verified``,
  ``max_reintegration_error_m``, ``min_obstacle_distance_m``, ``bounds_ok``, ``error``,
  ``control_violation_rel``, ``control_peak_excess_rel``) and, in
  the speed scenario, ``blend`` (``chosen``, ``candidates``);
- bounds: ``lower_bound_s`` (shortest obstacle-free path over max speed), ``corridor_bound_s``
  (shortest zero-clearance path inside the optimum's corridor over max speed),
  ``seed_clearance_shortest_length_m`` / ``seed_clearance_shortest_s`` (exact shortest path at
  the seed's clearance radius, or a lower bound of it where ``bounds_computation`` says
  ``proven_exact`` false; not a bound on the optimum), ``gap_to_lower_bound`` and
  ``gap_to_corridor_bound`` (``objective / bound - 1``);
- ``obstacles_count``, ``mesh_build_s``, ``mission`` (``items``, ``fence_polygons``,
  ``fence_items``, ``source``, ``end_action`` rtl | land | loiter, ``fence`` route | all | none,
  ``notes``: the mission's and fence's notes, warnings prefixed ``WARNING``),
  ``seed_max_speed_radius`` (speed scenario), ``files``.

Version 1 (files without ``schema_version``) is read too: there ``lower_bound_s`` was the
clearance-r shortest path over max speed, ``lower_bound_free_s`` the true lower bound and
``exact_shortest_length_m`` the clearance-r length; an ``ok`` optimal plan was verified.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from gcs_planner.enums import SearchMode
from gcs_planner.errors import ConfigError, PlanFileError
from gcs_planner.frames import LocalFrame
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.plan.bundle import (
    SCHEMA_VERSION,
    BlendCandidate,
    DynamicViolation,
    Method,
    MissionSource,
    OptimalSummary,
    PlanBounds,
    PlanBundle,
    PlanPoint,
    PlanQuery,
    PlanStatus,
    PlanSummary,
    PlanVerification,
    SeedSummary,
)
from gcs_planner.trajectory.limits import Scenario, VehicleLimits

LIMIT_FIELDS = ("speed_max_m_s", "speed_min_m_s", "turn_rate_max_rad_s",
                "heading_accel_max_rad_s2", "accel_max_m_s2")


def _num(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _point(p: PlanPoint | None) -> dict | None:
    if p is None:
        return None
    return {"lat_deg": p.lat_deg, "lon_deg": p.lon_deg, "x_m": p.x_m, "y_m": p.y_m}


def _profile_json(profile: Any) -> dict | None:
    if profile is None:
        return None
    return {k: float(getattr(profile, k)) for k in LIMIT_FIELDS if hasattr(profile, k)}


def _seed_json(s: SeedSummary) -> dict:
    v = s.worst_violation
    return {
        "radius_m": s.radius_m,
        "length_m": s.length_m,
        "objective_s": s.objective_s,
        "retimed_objective_s": s.retimed_objective_s,
        "query_ms": s.query_ms,
        "corridor_triangles": s.corridor_triangles,
        "search": None if s.search is None else s.search.value,
        "dynamically_feasible": s.dynamically_feasible,
        "worst_violation": None if v is None else {
            "quantity": v.quantity, "value": v.value, "limit": v.limit, "t_s": v.t_s,
            "ratio": v.ratio},
    }


def _optimal_json(o: OptimalSummary, v: PlanVerification | None) -> dict:
    out: dict[str, Any] = {
        "objective_s": o.objective_s,
        "solve_time_s": o.solve_time_s,
        "compute_time_s": o.compute_time_s,
        "iterations": o.iterations,
        "mesh_refinements": o.mesh_refinements,
        "solver_status": o.solver_status,
    }
    if v is not None:
        out.update({"verified": v.verified,
                    "max_reintegration_error_m": v.max_reintegration_error_m,
                    "min_obstacle_distance_m": v.min_obstacle_distance_m,
                    "bounds_ok": v.bounds_ok})
        for key in ("control_violation_rel", "control_peak_excess_rel"):
            if getattr(v, key) is not None:
                out[key] = getattr(v, key)
        if v.error:
            out["error"] = v.error
    if o.blend_candidates:
        out["blend"] = {"chosen": o.blend_chosen, "parallel": o.blend_parallel, "candidates": [
            {k: val for k, val in (("label", c.label), ("seed_radius_m", c.seed_radius_m),
                                   ("objective_s", c.objective_s), ("verified", c.verified),
                                   ("solve_time_s", c.solve_time_s), ("error", c.error))
             if val is not None} for c in o.blend_candidates]}
    return out


def bundle_to_json(b: PlanBundle) -> dict[str, Any]:
    """The ``plan.json`` document of ``b`` (module docstring)."""
    q = b.query
    frame = b.frame
    out: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "status": b.status.value,
        "method": None if q.method is None else q.method.value,
        "scenario": None if q.scenario is None else q.scenario.value,
        "firmware": None if q.firmware is None else q.firmware.value,
        "vehicle": None if q.vehicle is None else q.vehicle.value,
        "preset": q.preset,
        "map": q.map_path,
        "origin": None if frame is None else {"lat_deg": frame.origin_lat_deg,
                                              "lon_deg": frame.origin_lon_deg},
        "start": _point(q.start),
        "goal": _point(q.goal),
        "alt_cap_m": q.alt_cap_m,
        "cruise_alt_rel_home_m": q.cruise_alt_rel_home_m,
        "obstacle_cutoff_m": q.obstacle_cutoff_m,
        "obstacles_count": b.summary.obstacles_count,
        "safety_margin_m": q.safety_margin_m,
        "safety_margin": q.margin_note,
        "mesh_build_s": b.summary.mesh_build_s,
        "limits": _profile_json(b.limits),
        "vehicle_profile": None if b.profile is None else b.profile.to_json(),
        "seed": None if b.seed is None else _seed_json(b.seed),
        "optimal": None if b.optimal is None else _optimal_json(b.optimal, b.verification),
        "lower_bound_s": b.bounds.lower_bound_s,
        "corridor_bound_s": b.bounds.corridor_bound_s,
        "seed_clearance_shortest_length_m": b.bounds.seed_clearance_shortest_length_m,
        "seed_clearance_shortest_s": b.bounds.seed_clearance_shortest_s,
        "bounds_computation": None if b.bounds.computation is None
        else dict(b.bounds.computation),
        "gap_to_lower_bound": b.gap_to_lower_bound,
        "gap_to_corridor_bound": b.gap_to_corridor_bound,
        "mission": {
            "items": b.summary.mission_items,
            "fence_polygons": b.summary.fence_polygons,
            "fence_items": b.summary.fence_items,
            "source": None if b.summary.mission_source is None else b.summary.mission_source.value,
            "end_action": q.end_action,
            "fence": q.fence_mode,
            "notes": list(b.mission.notes if b.mission is not None else ())
            + list(b.fence.notes if b.fence is not None else ()),
        },
        "files": list(b.summary.files),
    }
    if b.summary.map_input is not None:
        out["map_input"] = dict(b.summary.map_input)
    if b.summary.stages is not None:
        out["stages"] = {k: dict(v) for k, v in b.summary.stages.items()}
    if b.other_seed is not None:
        s = b.other_seed
        out["seed_max_speed_radius"] = {"radius_m": s.radius_m, "length_m": s.length_m,
                                        "query_ms": s.query_ms,
                                        "corridor_triangles": s.corridor_triangles}
    if b.error:
        out["error"] = b.error
    return out


# ---------------------------------------------------------------------- reading
def _get(doc: Mapping, key: str, where: str):
    v = doc.get(key)
    if v is not None and not isinstance(v, Mapping):
        raise PlanFileError(f"plan.json: {key!r} must be an object, got {type(v).__name__}",
                            path=where)
    return v


def _enum(cls, value, key: str, where: str):
    if value is None:
        return None
    try:
        return cls.parse(value) if hasattr(cls, "parse") else cls(value)
    except (ConfigError, ValueError):
        raise PlanFileError(f"plan.json: {key}: unknown value {value!r}", path=where) from None


def _read_point(p: Mapping | None, frame: LocalFrame | None, key: str, where: str):
    if p is None:
        return None
    try:
        lat, lon = float(p["lat_deg"]), float(p["lon_deg"])
        if "x_m" in p:
            x, y = float(p["x_m"]), float(p["y_m"])
        elif frame is not None:
            xe, yn, _ = frame.geodetic_to_enu(lat, lon, 0.0)
            x, y = float(xe), float(yn)
        else:
            x = y = 0.0
        return PlanPoint(lat, lon, x, y)
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanFileError(f"plan.json: {key}: needs lat_deg and lon_deg ({exc})",
                            path=where) from None


def _read_seed(s: Mapping | None, where: str, key: str = "seed") -> SeedSummary | None:
    if s is None or s.get("radius_m") is None:
        return None
    try:
        wv = s.get("worst_violation")
        violation = None if not wv else DynamicViolation(
            str(wv["quantity"]), float(wv["value"]), float(wv["limit"]), float(wv["t_s"]))
        return SeedSummary(
            radius_m=float(s["radius_m"]),
            length_m=float(s.get("length_m") or 0.0),
            objective_s=_num(s.get("objective_s")),
            retimed_objective_s=_num(s.get("retimed_objective_s")),
            query_ms=_num(s.get("query_ms")),
            corridor_triangles=int(s.get("corridor_triangles") or 0),
            search=_enum(SearchMode, s.get("search"), f"{key}.search", where),
            dynamically_feasible=s.get("dynamically_feasible"),
            worst_violation=violation,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanFileError(f"plan.json: {key}: {exc}", path=where) from None


def _read_optimal(o: Mapping | None, status: PlanStatus, version: int, where: str):
    if o is None:
        return None, None
    try:
        blend = o.get("blend") or {}
        candidates = tuple(
            BlendCandidate(label=str(c.get("label", "")),
                           seed_radius_m=float(c.get("seed_radius_m") or 0.0),
                           objective_s=_num(c.get("objective_s")),
                           verified=c.get("verified"), solve_time_s=_num(c.get("solve_time_s")),
                           error=c.get("error"))
            for c in blend.get("candidates") or ())
        solve = _num(o.get("solve_time_s"))
        compute = _num(o.get("compute_time_s"))
        if compute is None and solve is not None:
            compute = solve + sum(c.solve_time_s or 0.0 for c in candidates
                                  if c.label != blend.get("chosen"))
        opt = OptimalSummary(
            objective_s=_num(o.get("objective_s")), solve_time_s=solve, compute_time_s=compute,
            iterations=None if o.get("iterations") is None else int(o["iterations"]),
            mesh_refinements=None if o.get("mesh_refinements") is None
            else int(o["mesh_refinements"]),
            solver_status=None if o.get("solver_status") is None else str(o["solver_status"]),
            blend_chosen=blend.get("chosen"), blend_candidates=candidates,
            blend_parallel=bool(blend.get("parallel", False)))
    except (TypeError, ValueError, AttributeError) as exc:
        raise PlanFileError(f"plan.json: optimal: {exc}", path=where) from None
    verified = o.get("verified")
    if verified is None and version < 2:
        # version 1 wrote status "ok" for an optimal plan only after it verified
        verified = status is PlanStatus.OK
    verification = PlanVerification(
        verified=verified is True,
        max_reintegration_error_m=_num(o.get("max_reintegration_error_m")),
        min_obstacle_distance_m=_num(o.get("min_obstacle_distance_m")),
        bounds_ok=o.get("bounds_ok"), error=o.get("error"),
        control_violation_rel=_num(o.get("control_violation_rel")),
        control_peak_excess_rel=_num(o.get("control_peak_excess_rel")))
    return opt, verification


def _read_profile(p: Mapping | None, where: str):
    if not p:
        return None
    from dataclasses import fields

    from gcs_planner.vehicle import VehicleProfile, parse_profile_field

    names = {f.name for f in fields(VehicleProfile)}
    try:
        values = {k: parse_profile_field(k, v, f"plan.json: vehicle_profile.{k}")
                  for k, v in p.items() if k in names and k != "name" and v is not None}
        return VehicleProfile(name=str(p.get("name", "plan")), **values)
    except (ConfigError, TypeError, ValueError) as exc:
        raise PlanFileError(f"plan.json: vehicle_profile: {exc}", path=where) from None


def bundle_from_json(doc: Any, where: str = "plan.json") -> PlanBundle:
    """The bundle a ``plan.json`` document describes (without the samples, mission and
    geometry, which live in the directory's other files).

    Raises
    ------
    PlanFileError
        Not an object, an unknown status or enum value, a malformed field (named).
    """
    if not isinstance(doc, Mapping):
        raise PlanFileError("plan.json: expected a JSON object", path=where)
    version = int(doc.get("schema_version") or 1)
    if version > SCHEMA_VERSION:
        raise PlanFileError(f"plan.json: schema_version {version} is newer than this "
                            f"gcs-planner reads ({SCHEMA_VERSION})", path=where)
    status = _enum(PlanStatus, doc.get("status"), "status", where)
    if status is None:
        if version >= 2:
            raise PlanFileError("plan.json: missing 'status'", path=where)
        status = PlanStatus.FAILED  # an old file without a status is never uploadable
    origin = _get(doc, "origin", where)
    frame = None
    if origin is not None:
        try:
            frame = LocalFrame(float(origin["lat_deg"]), float(origin["lon_deg"]))
        except (KeyError, TypeError, ValueError, ConfigError) as exc:
            raise PlanFileError(f"plan.json: origin: needs lat_deg and lon_deg ({exc})",
                                path=where) from None
    seed_doc = _get(doc, "seed", where)
    seed = _read_seed(seed_doc, where)
    query = PlanQuery(
        method=_enum(Method, doc.get("method"), "method", where),
        scenario=_enum(Scenario, doc.get("scenario"), "scenario", where),
        search=seed.search if seed is not None else None,
        firmware=_enum(Firmware, doc.get("firmware"), "firmware", where),
        vehicle=_enum(VehicleKind, doc.get("vehicle"), "vehicle", where),
        preset=doc.get("preset"),
        map_path=doc.get("map"),
        start=_read_point(_get(doc, "start", where), frame, "start", where),
        goal=_read_point(_get(doc, "goal", where), frame, "goal", where),
        alt_cap_m=_num(doc.get("alt_cap_m")),
        cruise_alt_rel_home_m=_num(doc.get("cruise_alt_rel_home_m")),
        obstacle_cutoff_m=_num(doc.get("obstacle_cutoff_m")),
        safety_margin_m=float(doc.get("safety_margin_m") or 0.0),
        end_action=(doc.get("mission") or {}).get("end_action"),
        fence_mode=(doc.get("mission") or {}).get("fence"),
    )
    limits_doc = _get(doc, "limits", where)
    limits = None
    if limits_doc and all(k in limits_doc for k in LIMIT_FIELDS):
        try:
            limits = VehicleLimits(**{k: float(limits_doc[k]) for k in LIMIT_FIELDS})
        except (ConfigError, TypeError, ValueError) as exc:
            raise PlanFileError(f"plan.json: limits: {exc}", path=where) from None
    profile = _read_profile(_get(doc, "vehicle_profile", where), where)
    optimal, verification = _read_optimal(_get(doc, "optimal", where), status, version, where)
    if (version < 2 and verification is None and query.method is Method.OPTIMAL
            and status is PlanStatus.OK):
        verification = PlanVerification(verified=True)  # version 1: "ok" meant verified
    if version >= 2:
        bounds = PlanBounds(lower_bound_s=_num(doc.get("lower_bound_s")),
                            corridor_bound_s=_num(doc.get("corridor_bound_s")),
                            seed_clearance_shortest_length_m=_num(
                                doc.get("seed_clearance_shortest_length_m")),
                            seed_clearance_shortest_s=_num(doc.get("seed_clearance_shortest_s")),
                            computation=doc.get("bounds_computation")
                            if isinstance(doc.get("bounds_computation"), Mapping) else None)
    else:
        bounds = PlanBounds(lower_bound_s=_num(doc.get("lower_bound_free_s")),
                            seed_clearance_shortest_length_m=_num(
                                doc.get("exact_shortest_length_m")),
                            seed_clearance_shortest_s=_num(doc.get("lower_bound_s")))
    mission = _get(doc, "mission", where) or {}
    summary = PlanSummary(
        obstacles_count=int(doc.get("obstacles_count") or 0),
        mesh_build_s=_num(doc.get("mesh_build_s")),
        mission_items=int(mission.get("items") or 0),
        fence_polygons=int(mission.get("fence_polygons") or 0),
        fence_items=int(mission.get("fence_items") or 0),
        mission_source=_enum(MissionSource, mission.get("source"), "mission.source", where),
        files=tuple(str(f) for f in doc.get("files") or ()),
        map_input=_get(doc, "map_input", where),
        stages=_get(doc, "stages", where),
    )
    return PlanBundle(
        status=status, query=query, profile=profile, limits=limits, frame=frame, seed=seed, optimal=optimal,
        verification=verification, bounds=bounds, summary=summary,
        other_seed=_read_seed(_get(doc, "seed_max_speed_radius", where), where,
                              "seed_max_speed_radius"),
        error=doc.get("error"), schema_version=version,
    )
