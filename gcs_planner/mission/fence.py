"""Geofence plans: the area as an inclusion polygon, obstacles as exclusion polygons.

MAVLink fence items (``mission_type`` FENCE, uploaded with the mission protocol)::

    NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001)  p1 vertex count, p2 inclusion group, x/y lat/lon
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION (5002)  p1 vertex count, x/y lat/lon
    NAV_FENCE_CIRCLE_INCLUSION / EXCLUSION (5003/5004)  p1 radius m, x/y centre

A polygon is its vertices as consecutive items (no closing vertex), in ``MAV_FRAME_GLOBAL``
(altitude unused), as QGroundControl uploads them. seq 0 carries ``current = 1`` (MAVSDK's
server refuses uploads without exactly one current item; autopilots ignore it for fences).

Obstacles are *covered*, never cut: a polygon with more vertices than allowed is replaced by a
simplified copy of a small outward buffer (Douglas–Peucker of the buffered ring with the buffer
distance as tolerance stays outside the original), the tolerance doubling until the vertex limit
holds, then the convex hull, then the minimum rotated rectangle. Every result is checked with
``covers``. Holes are filled (a fence polygon has none).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from shapely.affinity import scale
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from gcs_planner.errors import ConfigError
from gcs_planner.frames import LocalFrame
from gcs_planner.mission.items import (
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
)
from gcs_planner.units import deg_to_dege7

log = logging.getLogger(__name__)

DEFAULT_MAX_VERTICES = 16


@dataclass(frozen=True)
class FencePolygon:
    """One fence polygon: inclusion flag and vertices as (lat, lon) degE7 pairs (open ring)."""

    inclusion: bool
    vertices_dege7: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices_dege7",
                           tuple((int(a), int(b)) for a, b in self.vertices_dege7))
        if len(self.vertices_dege7) < 3:
            raise ConfigError(
                f"FencePolygon.vertices_dege7: expected >= 3 vertices, got {len(self.vertices_dege7)}"
            )


@dataclass(frozen=True)
class FenceCircle:
    """One fence circle: inclusion flag, centre (lat, lon) degE7, radius metres."""

    inclusion: bool
    center_dege7: tuple[int, int]
    radius_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ConfigError(f"FenceCircle.radius_m: expected > 0, got {self.radius_m!r}")


def fence_plan(
    polygons: Sequence[FencePolygon],
    circles: Sequence[FenceCircle] = (),
    *,
    firmware: Firmware = Firmware.ARDUPILOT,
    vehicle: VehicleKind = VehicleKind.PLANE,
    notes: tuple[str, ...] = (),
) -> MissionPlan:
    """Fence items for ``polygons`` then ``circles`` (the canonical item form; see module doc)."""
    kw: list[dict] = []
    for poly in polygons:
        cmd = MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION if poly.inclusion \
            else MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        for lat, lon in poly.vertices_dege7:
            kw.append(dict(command=int(cmd), param1=float(len(poly.vertices_dege7)), x=lat, y=lon))
    for circ in circles:
        cmd = MavCmd.NAV_FENCE_CIRCLE_INCLUSION if circ.inclusion \
            else MavCmd.NAV_FENCE_CIRCLE_EXCLUSION
        kw.append(dict(command=int(cmd), param1=float(circ.radius_m),
                       x=int(circ.center_dege7[0]), y=int(circ.center_dege7[1])))
    items = tuple(
        MissionItem(seq=i, frame=int(MavFrame.GLOBAL), current=1 if i == 0 else 0,
                    mission_type=MissionType.FENCE, **k)
        for i, k in enumerate(kw)
    )
    return MissionPlan(items, MissionType.FENCE, Firmware(firmware), VehicleKind(vehicle), None,
                       tuple(notes))


def fence_shapes(plan: MissionPlan) -> tuple[list[FencePolygon], list[FenceCircle]]:
    """Inverse of :func:`fence_plan`: the polygons and circles of a fence plan.

    Raises
    ------
    ConfigError
        Vertex counts that do not add up, or unsupported fence commands (names the item).
    """
    polygons: list[FencePolygon] = []
    circles: list[FenceCircle] = []
    items = plan.items
    i = 0
    vertex_cmds = (MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    while i < len(items):
        it = items[i]
        if it.command in vertex_cmds:
            n = int(it.param1)
            if n < 3 or n != it.param1 or i + n > len(items):
                raise ConfigError(f"fence item {i}: bad vertex count {it.param1!r}")
            group = items[i : i + n]
            if any(g.command != it.command or g.param1 != it.param1 for g in group):
                raise ConfigError(f"fence item {i}: polygon of {n} vertices is interrupted")
            polygons.append(FencePolygon(
                it.command == MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                tuple((g.x, g.y) for g in group)))
            i += n
        elif it.command in (MavCmd.NAV_FENCE_CIRCLE_INCLUSION, MavCmd.NAV_FENCE_CIRCLE_EXCLUSION):
            circles.append(FenceCircle(it.command == MavCmd.NAV_FENCE_CIRCLE_INCLUSION,
                                       (it.x, it.y), it.param1))
            i += 1
        else:
            raise ConfigError(f"fence item {i}: unsupported fence command {it.command}")
    return polygons, circles


def _vertex_count(poly: Polygon) -> int:
    return len(poly.exterior.coords) - 1


def _parts(geom) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]


def cover_polygon(poly: Polygon, max_vertices: int, *, max_growth_m: float | None = None) -> Polygon:
    """A polygon with at most ``max_vertices`` vertices that covers ``poly`` (holes filled).

    Parameters
    ----------
    poly : Polygon
        ENU metres.
    max_vertices : int
        Vertex limit (≥ 4; the fallback is a rotated rectangle).
    max_growth_m : float, optional
        Largest simplification tolerance tried before falling back to the hull (default: the
        polygon's bounding-box diagonal).
    """
    if max_vertices < 4:
        raise ConfigError(f"max_vertices_per_polygon: expected >= 4, got {max_vertices}")
    solid = orient(Polygon(poly.exterior), 1.0)
    if _vertex_count(solid) <= max_vertices:
        return solid
    minx, miny, maxx, maxy = solid.bounds
    limit = max_growth_m if max_growth_m is not None else math.hypot(maxx - minx, maxy - miny)
    tol = max(0.05, 1e-4 * math.hypot(maxx - minx, maxy - miny))
    while tol <= limit:
        cand = solid.buffer(tol * 1.01, join_style="mitre", mitre_limit=2.0).simplify(
            tol, preserve_topology=True)
        if isinstance(cand, Polygon) and not cand.is_empty:
            cand = orient(Polygon(cand.exterior), 1.0)
            if _vertex_count(cand) <= max_vertices and cand.covers(solid):
                return cand
        tol *= 2.0
    hull = solid.convex_hull
    if isinstance(hull, Polygon) and _vertex_count(hull) <= max_vertices and hull.covers(solid):
        return orient(hull, 1.0)
    rect = Polygon(solid.minimum_rotated_rectangle.exterior)
    grow = 1e-9
    while not rect.covers(solid):  # vertices lie on the rectangle's edges: grow it a hair
        grow *= 10.0
        rect = scale(rect, 1.0 + grow, 1.0 + grow, origin="centroid")
    return orient(rect, 1.0)


def _to_fence_polygon(poly: Polygon, frame: LocalFrame, inclusion: bool) -> FencePolygon:
    xy = np.asarray(poly.exterior.coords, float)[:-1]
    lat, lon, _ = frame.enu_to_geodetic(xy[:, 0], xy[:, 1], 0.0)
    return FencePolygon(inclusion, tuple(
        (deg_to_dege7(float(a)), deg_to_dege7(float(b))) for a, b in zip(lat, lon, strict=True)))


def build_fence(
    obstacle_map=None,
    *,
    frame: LocalFrame | None = None,
    area: Polygon | None = None,
    obstacles: Sequence[Polygon] | None = None,
    max_vertices_per_polygon: int = DEFAULT_MAX_VERTICES,
    firmware: Firmware = Firmware.ARDUPILOT,
    vehicle: VehicleKind = VehicleKind.PLANE,
    include_area: bool = True,
) -> MissionPlan:
    """The fence plan of an obstacle map: area inclusion polygon, then one exclusion per obstacle.

    Parameters
    ----------
    obstacle_map : ObstacleMap, optional
        Anything with ``frame``, ``area`` and ``obstacles`` (ENU); or give those three directly.
    max_vertices_per_polygon : int
        Vertex limit per polygon (obstacles are covered by a simplified polygon when above it).
    firmware, vehicle : Firmware, VehicleKind
        Recorded on the plan (the fence items are the same for both).
    include_area : bool
        Add the area as an inclusion polygon (simplified *inside* the area when too detailed).

    Returns
    -------
    MissionPlan
        ``mission_type`` FENCE, ``home`` None; ``notes`` count simplified polygons.
    """
    if obstacle_map is not None:
        frame = obstacle_map.frame if frame is None else frame
        area = obstacle_map.area if area is None else area
        obstacles = obstacle_map.obstacles if obstacles is None else obstacles
    if frame is None:
        raise ConfigError("build_fence: a frame (or an obstacle_map) is required")
    polys: list[FencePolygon] = []
    notes: list[str] = []
    if include_area and area is not None and not area.is_empty:
        inc = orient(Polygon(area.exterior), 1.0)
        if _vertex_count(inc) > max_vertices_per_polygon:
            inc = _inner_polygon(inc, max_vertices_per_polygon)
            notes.append(f"area inclusion simplified to {_vertex_count(inc)} vertices")
        polys.append(_to_fence_polygon(inc, frame, inclusion=True))
    simplified = 0
    for poly in obstacles or ():
        for part in _parts(poly):
            cov = cover_polygon(part, max_vertices_per_polygon)
            if _vertex_count(cov) != _vertex_count(orient(Polygon(part.exterior), 1.0)):
                simplified += 1
            polys.append(_to_fence_polygon(cov, frame, inclusion=False))
    notes.append(f"exclusion polygons: {len(polys) - (1 if include_area and area is not None else 0)}"
                 f" ({simplified} simplified to <= {max_vertices_per_polygon} vertices)")
    log.info("fence: %d polygons, %d simplified", len(polys), simplified)
    return fence_plan(polys, firmware=firmware, vehicle=vehicle, notes=tuple(notes))


def _inner_polygon(area: Polygon, max_vertices: int) -> Polygon:
    """A polygon with ≤ ``max_vertices`` vertices inside ``area`` (for the inclusion fence)."""
    minx, miny, maxx, maxy = area.bounds
    tol = max(0.05, 1e-4 * math.hypot(maxx - minx, maxy - miny))
    while tol < math.hypot(maxx - minx, maxy - miny):
        cand = area.buffer(-tol * 1.01, join_style="mitre").simplify(tol, preserve_topology=True)
        if isinstance(cand, Polygon) and not cand.is_empty:
            cand = orient(Polygon(cand.exterior), 1.0)
            if _vertex_count(cand) <= max_vertices and area.covers(cand):
                return cand
        tol *= 2.0
    raise ConfigError(f"area: cannot reduce the inclusion polygon to {max_vertices} vertices")


@dataclass(frozen=True)
class FenceFit:
    """How a fence was chosen: which mode, how many obstacles it holds and what it left out.

    ``outside_route`` obstacles lie beyond the route buffer (mode ``route``); ``dropped`` ones
    did not fit the vehicle's fence capacity (the farthest from the route go first);
    ``dropped_nearest_m`` is the distance from the route of the nearest dropped one.
    """

    mode: str
    buffer_m: float | None
    obstacles_total: int
    kept: int
    outside_route: int
    dropped: int
    dropped_nearest_m: float | None
    capacity_items: int | None
    items: int

    @property
    def warning(self) -> str | None:
        """The warning ``plan`` prints when the fence exceeded the capacity (else None)."""
        if not self.dropped:
            return None
        return (f"fence: {self.obstacles_total - self.outside_route} obstacle polygons exceed "
                f"the vehicle's fence capacity ({self.capacity_items} items): dropped "
                f"{self.dropped}, the farthest from the route (the nearest dropped "
                f"{self.dropped_nearest_m:.1f} m from it); the fence keeps {self.kept} "
                f"({self.items} items)")

    def describe(self) -> str:
        where = (f"within {self.buffer_m:.1f} m of the route's corridor"
                 if self.mode == "route" else "all")
        text = (f"fence {self.mode}: {self.kept} of {self.obstacles_total} obstacles ({where}) "
                f"and the area, {self.items} items")
        if self.capacity_items is not None:
            text += f" of {self.capacity_items}"
        if self.dropped:
            text += f"; {self.dropped} dropped for capacity"
        return text


def build_route_fence(
    obstacle_map,
    *,
    route_xy,
    corridor: Sequence[Polygon] = (),
    buffer_m: float,
    mode: str = "route",
    capacity_items: int | None = None,
    max_vertices_per_polygon: int = DEFAULT_MAX_VERTICES,
    firmware: Firmware = Firmware.ARDUPILOT,
    vehicle: VehicleKind = VehicleKind.PLANE,
) -> tuple[MissionPlan, FenceFit]:
    """The fence of a route: the area as an inclusion polygon, plus the obstacles near the route
    (mode ``route``: those within ``buffer_m`` of the corridor or the route) or all of them
    (mode ``all``), nearest first, as many as ``capacity_items`` holds.

    Parameters
    ----------
    obstacle_map : ObstacleMap
        ``frame``, ``area`` and ``obstacles`` (ENU).
    route_xy : array (N, 2)
        The planned route, ENU metres.
    corridor : sequence of Polygon
        The route's corridor (the seed's triangles); the route itself is always included.
    buffer_m : float
        Growth of the corridor that selects obstacles (the corridor plus twice the turn radius).
    capacity_items : int, optional
        Fence items the vehicle stores; obstacles that do not fit are dropped, farthest first,
        and :attr:`FenceFit.warning` says so.
    """
    import shapely

    if mode not in ("route", "all"):
        raise ConfigError(f"fence: unknown mode {mode!r}; valid: route, all, none")
    frame, area = obstacle_map.frame, obstacle_map.area
    obstacles = [part for poly in obstacle_map.obstacles for part in _parts(poly)]
    route = shapely.LineString(np.asarray(route_xy, float))
    region = shapely.union_all([route, *corridor]).buffer(float(buffer_m))
    arr = np.asarray(obstacles, dtype=object)
    if mode == "route" and len(arr):  # the obstacles in the region, through a spatial tree
        cand = np.sort(shapely.STRtree(arr).query(region, predicate="intersects"))
    else:
        cand = np.arange(len(arr))
    # distances of those only (14,000 obstacles measured all: 0.6 s)
    cand_dist = shapely.distance(route, arr[cand]) if len(cand) else np.zeros(0)
    dist = dict(zip(cand.tolist(), cand_dist.tolist(), strict=True))
    chosen = cand[np.argsort(cand_dist, kind="stable")].tolist()  # nearest first
    base = build_fence(frame=frame, area=area, obstacles=(), firmware=firmware, vehicle=vehicle,
                       max_vertices_per_polygon=max_vertices_per_polygon)
    polys, _ = fence_shapes(base)
    used = sum(len(p.vertices_dege7) for p in polys)
    kept = dropped = 0
    dropped_nearest = None
    simplified = 0
    for i in chosen:
        part = obstacles[i]
        cov = cover_polygon(part, max_vertices_per_polygon)
        n = _vertex_count(cov)
        if capacity_items is not None and used + n > capacity_items:
            dropped += 1
            dropped_nearest = dist[i] if dropped_nearest is None else dropped_nearest
            continue
        if n != _vertex_count(orient(Polygon(part.exterior), 1.0)):
            simplified += 1
        polys.append(_to_fence_polygon(cov, frame, inclusion=False))
        used += n
        kept += 1
    fit = FenceFit(mode=mode, buffer_m=float(buffer_m) if mode == "route" else None,
                   obstacles_total=len(obstacles), kept=kept,
                   outside_route=len(obstacles) - len(chosen), dropped=dropped,
                   dropped_nearest_m=dropped_nearest, capacity_items=capacity_items, items=used)
    notes = list(base.notes[:-1]) + [fit.describe(),
                                     f"exclusion polygons: {kept} ({simplified} simplified to "
                                     f"<= {max_vertices_per_polygon} vertices)"]
    if fit.warning:
        log.warning("%s", fit.warning)
        notes.append("WARNING " + fit.warning)
    return fence_plan(polys, firmware=firmware, vehicle=vehicle, notes=tuple(notes)), fit
