"""GeoJSON (RFC 7946, lon/lat) of a plan: the ``path.geojson`` of a plan directory.

Features carry ``properties.kind``: ``seed`` / ``optimal`` (LineString), ``corridor`` (Polygon
per triangle, ``phase``), ``obstacle`` (Polygon, ``height_m``), ``waypoint`` (Point, ``seq``,
``command``, ``alt_rel_home_m``) and ``home`` (Point, ArduPilot's seq-0 item or the plan's home).
Every argument is optional; the result is a plain dict for ``json.dumps``.

A map of more than :data:`OBSTACLES_ALL_MAX` obstacles is written with the obstacles within
:data:`OBSTACLES_NEAR_M` of the route (seed, optimal, corridor) only, and the collection then
says so in its foreign member ``obstacles_shown`` (``{"shown", "total", "within_m", "note"}``;
every feature's ``index`` is still the obstacle's index in the whole map): a 14,000-obstacle
city took ~0.4 s to project and write, for features nobody looks at kilometres away.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gcs_planner.frames import LocalFrame
from gcs_planner.mission.items import Firmware, MavCmd, MissionPlan

#: Commands drawn as waypoints (they carry a position).
POSITION_COMMANDS = frozenset({
    int(MavCmd.NAV_WAYPOINT), int(MavCmd.NAV_TAKEOFF), int(MavCmd.NAV_LOITER_UNLIM),
    int(MavCmd.NAV_LOITER_TURNS), int(MavCmd.NAV_LOITER_TIME), int(MavCmd.NAV_LAND),
})
DECIMALS = 9
#: Maps with more obstacles than this write only the obstacles near the route.
OBSTACLES_ALL_MAX = 2000
#: "Near the route": within this distance (m) of the seed, the trajectory or the corridor.
OBSTACLES_NEAR_M = 500.0


def _lonlat(frame: LocalFrame, xy: ArrayLike) -> list[list[float]]:
    arr = np.asarray(xy, float).reshape(-1, 2)
    lat, lon, _ = frame.enu_to_geodetic(arr[:, 0], arr[:, 1], 0.0)
    return [[round(float(a), DECIMALS), round(float(b), DECIMALS)]
            for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)]


def _ring(frame: LocalFrame, coords: ArrayLike) -> list[list[float]]:
    ring = _lonlat(frame, coords)
    if ring[0] != ring[-1]:
        ring.append(ring[0])
    return ring


def _polygon_rings_lonlat(frame: LocalFrame, polys: Sequence[Any]) -> list[list[list[list[float]]]]:
    """GeoJSON ``coordinates`` (rings of [lon, lat]) of every polygon in ``polys`` (ENU m), with
    one projection call for all of them (a map of 14,000 obstacles: one call, not 14,000)."""
    import shapely

    arr = np.asarray(polys, dtype=object)
    rings, ring_of = shapely.get_rings(arr, return_index=True)
    xy, pt_of = shapely.get_coordinates(rings, return_index=True)
    lat, lon, _ = frame.enu_to_geodetic(xy[:, 0], xy[:, 1], 0.0)
    lonlat = np.round(np.column_stack([lon, lat]), DECIMALS).tolist()
    cuts = np.flatnonzero(np.diff(pt_of)) + 1
    starts = np.concatenate([[0], cuts]).tolist()
    ends = np.concatenate([cuts, [len(lonlat)]]).tolist()
    out: list[list[list[list[float]]]] = [[] for _ in range(len(arr))]
    for a, b in zip(starts, ends, strict=True):
        out[int(ring_of[int(pt_of[a])])].append(lonlat[a:b])
    return out


def _feature(geometry: dict, **props: Any) -> dict:
    return {"type": "Feature", "geometry": geometry, "properties": props}


def waypoint_features(mission: MissionPlan) -> list[dict]:
    """Point features of the positioned mission items (home separately)."""
    out = []
    for item in mission.items:
        if not item.is_global or item.command not in POSITION_COMMANDS:
            continue
        point = {"type": "Point", "coordinates": [item.lon_deg, item.lat_deg]}
        if mission.firmware is Firmware.ARDUPILOT and item.seq == 0:
            out.append(_feature(point, kind="home", seq=0, alt_amsl_m=item.z))
        else:
            out.append(_feature(point, kind="waypoint", seq=item.seq, command=item.command,
                                alt_rel_home_m=item.z))
    if mission.firmware is Firmware.PX4 and mission.home is not None:
        out.insert(0, _feature({"type": "Point", "coordinates": [mission.home.lon_deg,
                                                                 mission.home.lat_deg]},
                               kind="home", alt_amsl_m=mission.home.alt_m))
    return out


def path_geojson(
    frame: LocalFrame,
    *,
    seed_xy_m: ArrayLike | None = None,
    optimal_xy_m: ArrayLike | None = None,
    corridor: Sequence[Any] | None = None,
    obstacles: Sequence[Any] | None = None,
    obstacle_heights_m: Sequence[float] | None = None,
    mission: MissionPlan | None = None,
    seed_properties: dict | None = None,
    optimal_properties: dict | None = None,
) -> dict:
    """A FeatureCollection of the plan (module docstring).

    Parameters
    ----------
    frame : LocalFrame
        ENU frame of every ``*_xy_m`` and polygon.
    seed_xy_m, optimal_xy_m : array (N, 2), optional
        Seed path / optimal trajectory samples, ENU metres.
    corridor : sequence, optional
        Triangles in order (``phase`` = position): objects with ``vertices_m`` (3, 2), or (3, 2)
        arrays.
    obstacles : sequence of shapely Polygon, optional
        ENU metres; ``obstacle_heights_m`` gives ``height_m`` per obstacle.
    mission : MissionPlan, optional
        Its positioned items become ``waypoint`` points (and ``home``).
    seed_properties, optimal_properties : dict, optional
        Extra properties of the two LineStrings (e.g. ``radius_m``, ``objective_s``).
    """
    features: list[dict] = []
    shown, note = _obstacles_shown(obstacles or (), seed_xy_m, optimal_xy_m, corridor)
    parts = [(int(i), part) for i in shown
             for part in getattr(obstacles[i], "geoms", [obstacles[i]])]
    part_rings = _polygon_rings_lonlat(frame, [p for _, p in parts]) if parts else []
    for (i, _), rings in zip(parts, part_rings, strict=True):
        props: dict[str, Any] = {"kind": "obstacle", "index": i}
        if obstacle_heights_m is not None:
            h = obstacle_heights_m[i]
            # unknown heights (kept as obstacles on the safe side) are JSON null
            props["height_m"] = None if h is None or not np.isfinite(h) else float(h)
        features.append(_feature({"type": "Polygon", "coordinates": rings}, **props))
    for k, tri in enumerate(corridor or ()):
        verts = np.asarray(getattr(tri, "vertices_m", tri), float)
        features.append(_feature({"type": "Polygon", "coordinates": [_ring(frame, verts)]},
                                 kind="corridor", phase=k))
    for kind, xy, extra in (("seed", seed_xy_m, seed_properties),
                            ("optimal", optimal_xy_m, optimal_properties)):
        if xy is None:
            continue
        features.append(_feature({"type": "LineString", "coordinates": _lonlat(frame, xy)},
                                 kind=kind, **(extra or {})))
    if mission is not None:
        features += waypoint_features(mission)
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if note is not None:
        doc["obstacles_shown"] = note
    return doc


def _obstacles_shown(obstacles: Sequence[Any], seed_xy_m, optimal_xy_m, corridor,
                     all_max: int = OBSTACLES_ALL_MAX, near_m: float = OBSTACLES_NEAR_M):
    """Indices of the obstacles to write, and the note saying they are a subset (None: all)."""
    n = len(obstacles)
    if n <= all_max:
        return range(n), None
    import shapely

    route = [shapely.linestrings(np.asarray(xy, float).reshape(-1, 2))
             for xy in (seed_xy_m, optimal_xy_m) if xy is not None and len(xy) > 1]
    verts = [np.asarray(getattr(t, "vertices_m", t), float) for t in corridor or ()]
    if verts:
        route.append(shapely.multipoints(np.concatenate(verts).reshape(-1, 2)))
    if not route:
        return range(n), None
    tree = shapely.STRtree(np.asarray(obstacles, dtype=object))
    _, hit = tree.query(np.asarray(route, dtype=object), predicate="dwithin", distance=near_m)
    shown = np.unique(hit)
    return shown.tolist(), {
        "shown": int(shown.size), "total": n, "within_m": near_m,
        "note": f"the map has {n} obstacles (more than {all_max}): only the {shown.size} within "
                f"{near_m:g} m of the route (seed, trajectory, corridor) are written; 'index' is "
                f"each one's index in the whole map"}
