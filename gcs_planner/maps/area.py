"""The planning frame and area of interest of a map: where the local origin is and what the
planner covers by default.

* Default area: the extent of the whole map (every footprint, not only obstacles), grown to
  contain the start and goal, with a margin of at least twice the clearance all round.
* Default origin: the centre of the map's extent, or the middle of the route when the route is
  far from it; the map's south-west corner when positions are given as local x/y (they are
  measured from it) or an area size is given (``--area`` is east/north of the origin).
* An origin far from the route is refused: the local frame's scale error grows as (d / R)².
* A map spanning more than :data:`MAP_SPAN_LIMIT_M` is refused unless an area is given, naming the
  outlying features (a stray vertex at lon 0 made a 7000 km map and a 4 GB mesh).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from gcs_planner.errors import ConfigError, GeodataError
from gcs_planner.frames import GeoPoint, LocalFrame

#: Largest map extent planned as a whole (m); beyond it an explicit area is needed.
MAP_SPAN_LIMIT_M = 300_000.0
#: Largest area side accepted (m).  Also the bound that keeps a mesh's boundary finite.
AREA_SIDE_LIMIT_M = 300_000.0
#: Farthest an origin may be from the route's middle (m): the frame's relative scale error there
#: is (d / R)² / 6 = 1e-5 (1 cm per km of route).
ORIGIN_DISTANCE_LIMIT_M = 50_000.0
#: The default origin stays at the map's centre while the route's middle is within this (m).
ORIGIN_RECENTRE_M = 20_000.0
#: Smallest margin around the map's extent (m).
MIN_MARGIN_M = 30.0
EARTH_RADIUS_M = 6_371_008.8


def haversine_m(lat1: float, lon1: float, lat2, lon2):
    """Great-circle distance (m) on the mean sphere; arrays broadcast (for coarse checks)."""
    p1, p2 = math.radians(lat1), np.radians(lat2)
    dl = np.radians(np.asarray(lon2, float) - lon1)
    a = np.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


@dataclass(frozen=True)
class MapExtent:
    """The lon/lat box of every footprint, in degrees."""

    west: float
    south: float
    east: float
    north: float

    @property
    def centre(self) -> GeoPoint:
        return GeoPoint((self.south + self.north) / 2, (self.west + self.east) / 2)

    @property
    def south_west(self) -> GeoPoint:
        return GeoPoint(self.south, self.west)

    def contains(self, lat: float, lon: float) -> bool:
        return self.south <= lat <= self.north and self.west <= lon <= self.east

    def span_m(self) -> float:
        """The box's diagonal (m), its longitude width never wrapped across lon ±180 (a map
        on both sides of the antimeridian spans the whole globe here: it is refused)."""
        diag = float(haversine_m(self.south, self.west, self.north, self.east))
        lat = min(abs(self.south), abs(self.north)) if self.south * self.north > 0 else 0.0
        width = math.radians(self.east - self.west) * EARTH_RADIUS_M * math.cos(
            math.radians(lat))
        return max(diag, width)

    @property
    def crosses_antimeridian(self) -> bool:
        """Footprints on both sides of lon ±180 (the box then spans more than 180 degrees)."""
        return self.east - self.west > 180.0

    def text(self) -> str:
        return (f"lat {self.south:.6f} to {self.north:.6f}, lon {self.west:.6f} to "
                f"{self.east:.6f}")


def map_extent(city) -> MapExtent:
    """The extent of every footprint of ``city`` (a :class:`~gcs_planner.maps.CityMap`)."""
    w, s, e, n = city.bbox_lonlat
    return MapExtent(w, s, e, n)


def check_map_span(city, extent: MapExtent) -> None:
    """Refuse a map whose footprints span more than :data:`MAP_SPAN_LIMIT_M`, naming outliers."""
    span = extent.span_m()
    if span <= MAP_SPAN_LIMIT_M:
        return
    if extent.crosses_antimeridian:
        raise GeodataError(
            f"the map has footprints on both sides of the antimeridian (lon -180/180: "
            f"{extent.text()}); planning across it is not supported: split the map, or shift "
            f"its longitudes into one range", path=city.path, field="features")
    centroids = shapely.centroid([b.footprint_lonlat for b in city.buildings])
    lon, lat = shapely.get_x(centroids), shapely.get_y(centroids)
    mlat, mlon = float(np.median(lat)), float(np.median(lon))
    d = haversine_m(mlat, mlon, lat, lon)
    far = np.argsort(-d)[:3]
    named = ", ".join(f"feature {city.buildings[i].index} ({d[i] / 1000:.0f} km from the "
                      f"median at {mlat:.4f},{mlon:.4f})" for i in far if d[i] > 1000)
    raise GeodataError(
        f"the map spans {span / 1000:.0f} km ({extent.text()}), more than "
        f"{MAP_SPAN_LIMIT_M / 1000:.0f} km; farthest: {named or 'none'}; remove or fix those "
        f"footprints, or give --origin and --area", path=city.path, field="features")


@dataclass(frozen=True)
class PlanningArea:
    """The local frame and the area of interest (ENU m) a plan uses, and how they were chosen."""

    frame: LocalFrame
    area_m: Polygon
    origin_source: str   #: "given", "map south-west corner", "map centre", "route middle"
    area_source: str     #: "given" or "map extent grown by M m"
    extent: MapExtent

    def as_json(self) -> dict:
        x0, y0, x1, y1 = self.area_m.bounds
        return {"origin_source": self.origin_source, "area_source": self.area_source,
                "area_bounds_m": [round(v, 3) for v in (x0, y0, x1, y1)],
                "map_extent_deg": {"west": self.extent.west, "south": self.extent.south,
                                   "east": self.extent.east, "north": self.extent.north}}


def resolve_planning_area(
    city,
    *,
    origin: GeoPoint | None,
    area_size_m: tuple[float, float] | None,
    endpoints_geo: list[GeoPoint],
    endpoints_local: bool,
    margin_m: float,
) -> PlanningArea:
    """Choose the frame and area (see the module docstring).

    ``endpoints_geo`` are the endpoints given in lat/lon (the others, if ``endpoints_local``,
    are local x/y, which pins the default origin to the map's south-west corner).
    """
    extent = map_extent(city)
    lons = [p.lon_deg for p in endpoints_geo]
    if lons and max(lons) - min(lons) > 180.0:
        raise ConfigError(
            f"start and goal lie on both sides of the antimeridian (lon {min(lons):.6f} and "
            f"{max(lons):.6f}); planning across lon -180/180 is not supported")
    if area_size_m is not None:
        for side, what in zip(area_size_m, ("width", "height"), strict=True):
            if not (math.isfinite(side) and 0 < side <= AREA_SIDE_LIMIT_M):
                raise ConfigError(f"--area {what}: expected within (0, "
                                  f"{AREA_SIDE_LIMIT_M / 1000:.0f} km], got {side!r} m")
    else:
        check_map_span(city, extent)
    origin, origin_source = choose_origin(extent, origin=origin, area_size_m=area_size_m,
                                          endpoints_geo=endpoints_geo,
                                          endpoints_local=endpoints_local)
    frame = LocalFrame(origin.lat_deg, origin.lon_deg)
    if area_size_m is not None:
        return PlanningArea(frame, shapely.box(0.0, 0.0, *area_size_m), origin_source, "given",
                            extent)
    margin = max(float(margin_m), MIN_MARGIN_M)
    bounds = shapely.total_bounds(footprints_enu(city, frame))
    x0, y0, x1, y1 = (float(v) for v in bounds)
    for p in endpoints_geo:
        x, y, _ = frame.point_to_enu(p)
        x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x), max(y1, y)
    if max(x1 - x0, y1 - y0) + 2 * margin > AREA_SIDE_LIMIT_M:
        raise ConfigError(
            f"the map and the endpoints span {max(x1 - x0, y1 - y0) / 1000:.0f} km in the "
            f"local frame at {origin.lat_deg:.6f},{origin.lon_deg:.6f}, more than "
            f"{AREA_SIDE_LIMIT_M / 1000:.0f} km (a map over a pole?); give --origin and --area")
    area = shapely.box(x0 - margin, y0 - margin, x1 + margin, y1 + margin)
    return PlanningArea(frame, area, origin_source,
                        f"map extent and endpoints grown by {margin:.1f} m", extent)


def footprints_enu(city, frame: LocalFrame) -> np.ndarray:
    """Every building's footprint of ``city`` projected into ``frame`` ENU metres, in building
    order: one vectorised projection, kept on the map for the same frame (the default area
    and the obstacles both need it)."""
    got = city._enu.get(frame)
    if got is None:
        from gcs_planner.maps.obstacles import to_enu

        got = to_enu(np.asarray([b.footprint_lonlat for b in city.buildings], dtype=object)
                     .reshape(-1), frame)
        city._enu.clear()
        city._enu[frame] = got
    return got


def choose_origin(extent: MapExtent, *, origin: GeoPoint | None,
                  area_size_m: tuple[float, float] | None, endpoints_geo: list[GeoPoint],
                  endpoints_local: bool) -> tuple[GeoPoint, str]:
    """The frame origin and how it was chosen (cheap: no footprint is projected)."""
    if origin is not None:
        origin_source = "given"
    elif endpoints_local or area_size_m is not None:
        origin, origin_source = extent.south_west, "map south-west corner"
    else:
        origin, origin_source = extent.centre, "map centre"
        if endpoints_geo:
            mid = _middle(endpoints_geo)
            if haversine_m(origin.lat_deg, origin.lon_deg, mid.lat_deg, mid.lon_deg) \
                    > ORIGIN_RECENTRE_M:
                origin, origin_source = mid, "route middle"
    if endpoints_geo:
        mid = _middle(endpoints_geo)
        d = float(haversine_m(origin.lat_deg, origin.lon_deg, mid.lat_deg, mid.lon_deg))
        if d > ORIGIN_DISTANCE_LIMIT_M:
            raise ConfigError(
                f"origin {origin.lat_deg:.6f},{origin.lon_deg:.6f} ({origin_source}) is "
                f"{d / 1000:.1f} km from the route's middle ({mid.lat_deg:.6f},"
                f"{mid.lon_deg:.6f}); the local frame's scale error would reach "
                f"{(d / EARTH_RADIUS_M) ** 2 / 6 * 1e5:.1f} cm per km; leave --origin out (the "
                f"default is near the route) or give one within "
                f"{ORIGIN_DISTANCE_LIMIT_M / 1000:.0f} km")
    return origin, origin_source


def grow_to_contain(area: PlanningArea, points_xy_m: list[tuple[float, float]],
                    margin_m: float) -> PlanningArea:
    """The default area grown to hold local x/y endpoints with the margin (given areas stay)."""
    if area.area_source == "given" or not points_xy_m:
        return area
    x0, y0, x1, y1 = area.area_m.bounds
    m = max(float(margin_m), MIN_MARGIN_M)
    for x, y in points_xy_m:
        x0, y0, x1, y1 = min(x0, x - m), min(y0, y - m), max(x1, x + m), max(y1, y + m)
    if max(x1 - x0, y1 - y0) > AREA_SIDE_LIMIT_M:
        raise ConfigError(f"the endpoints lie {max(x1 - x0, y1 - y0) / 1000:.0f} km apart "
                          f"with the map; more than {AREA_SIDE_LIMIT_M / 1000:.0f} km")
    return PlanningArea(area.frame, shapely.box(x0, y0, x1, y1), area.origin_source,
                        area.area_source, area.extent)


def _middle(points: list[GeoPoint]) -> GeoPoint:
    lat = sum(p.lat_deg for p in points) / len(points)
    lon = sum(p.lon_deg for p in points) / len(points)
    return GeoPoint(lat, lon)
