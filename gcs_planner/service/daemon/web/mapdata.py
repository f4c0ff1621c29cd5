"""What the operator page draws, computed in the daemon: the city layers and the route profile.

:class:`CityLayers` holds the daemon's map once: every building footprint (WGS84) with its
resolved height and whether it is an obstacle above the cap, the merged obstacle outlines and
the planning area, all as GeoJSON for the page.  :meth:`CityLayers.route_profile` samples a
route every ``step_m`` and reports, per sample, the tallest building *under* the path (its
footprint contains the point) and *beside* it (within ``beside_m`` on either side), against the
cruise altitude, so the operator sees the vertical clearance along the way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.errors import ConfigError

#: default half-width of the strip "beside" the path (m)
DEFAULT_BESIDE_M = 30.0
#: default sample spacing along the route (m)
DEFAULT_STEP_M = 5.0
#: at most this many samples (the step grows on very long routes)
MAX_SAMPLES = 4000


def _ring_lonlat(coords) -> list[list[float]]:
    return [[round(float(x), 7), round(float(y), 7)] for x, y, *_ in coords]


def _polygon_geojson(geom) -> dict[str, Any]:
    if geom.geom_type == "Polygon":
        return {"type": "Polygon", "coordinates": [_ring_lonlat(geom.exterior.coords)]
                + [_ring_lonlat(r.coords) for r in geom.interiors]}
    return {"type": "MultiPolygon", "coordinates": [
        [_ring_lonlat(p.exterior.coords)] + [_ring_lonlat(r.coords) for r in p.interiors]
        for p in geom.geoms]}


@dataclass(frozen=True)
class ProfileSample:
    """One sample of the route profile (m)."""

    distance_m: float
    under_m: float | None
    beside_m: float | None


class CityLayers:
    """The daemon's city map prepared for the page (built once, read-only afterwards).

    Parameters
    ----------
    map_path : str
    preset : str or None
        The daemon's preset: its origin, area, cap and vertical margin.
    checker : EndpointChecker, optional
        The daemon's endpoint checker of the same map and preset (its obstacles are reused).
    """

    def __init__(self, map_path: str, preset: str | None, *, checker=None) -> None:
        from shapely import STRtree

        from gcs_planner.maps import load_map
        from gcs_planner.maps.obstacles import to_enu
        from gcs_planner.service.daemon.checks import EndpointChecker
        from gcs_planner.service.daemon.planwork import base_request

        base = base_request(map_path, preset)
        if checker is None or checker.map_path != map_path or checker.preset != preset:
            checker = EndpointChecker(map_path, preset)
        om = checker.obstacle_map
        self.frame = om.frame
        self.alt_cap_m = float(om.alt_cap_m)
        self.cutoff_m = float(om.cutoff_m)
        self.cruise_alt_m = float(base.cruise_alt_m if base.cruise_alt_m is not None
                                  else base.alt_cap_m)
        city = load_map(map_path)
        self.heights_m: list[float | None] = []
        self._enu = []
        features = []
        for b in city.buildings:
            h = b.height.resolve_m(base.level_height_m)
            obstacle = h is None or h > self.cutoff_m
            self.heights_m.append(h)
            self._enu.append(to_enu(b.footprint_lonlat, self.frame))
            features.append({
                "type": "Feature",
                "properties": {"index": b.index, "name": b.name,
                               "height_m": None if h is None else round(float(h), 2),
                               "obstacle": obstacle},
                "geometry": _polygon_geojson(b.footprint_lonlat),
            })
        self._tree = STRtree(self._enu)
        area = om.area
        xy = np.asarray(area.exterior.coords)
        lat, lon, _ = self.frame.enu_to_geodetic(xy[:, 0], xy[:, 1])
        start = goal = None
        if preset is not None:
            start, goal = (self._geo(*pos.to_enu(self.frame)) for pos in (base.start, base.goal))
        self._doc = {
            "name": city.name,
            "map": str(map_path),
            "preset": preset,
            "origin": {"lat_deg": self.frame.origin_lat_deg, "lon_deg": self.frame.origin_lon_deg},
            "alt_cap_m": self.alt_cap_m,
            "obstacle_cutoff_m": self.cutoff_m,
            "cruise_alt_m": self.cruise_alt_m,
            "max_height_m": max((h for h in self.heights_m if h is not None), default=0.0),
            "start": start,
            "goal": goal,
            "bbox_lonlat": list(city.bbox_lonlat),
            "area": {"type": "Polygon", "coordinates": [
                [[round(float(a), 7), round(float(b), 7)] for a, b in zip(lon, lat, strict=True)]]},
            "buildings": {"type": "FeatureCollection", "features": features},
            "obstacles": om.to_geojson(),
        }

    def _geo(self, x_m: float, y_m: float) -> dict[str, float]:
        lat, lon, _ = self.frame.enu_to_geodetic(x_m, y_m)
        return {"lat_deg": round(float(lat), 8), "lon_deg": round(float(lon), 8)}

    def to_json(self) -> dict[str, Any]:
        return self._doc

    # ----------------------------------------------------------------- profile
    def route_profile(self, route_lonlat: list[tuple[float, float]], *, cruise_alt_m: float,
                      step_m: float = DEFAULT_STEP_M, beside_m: float = DEFAULT_BESIDE_M
                      ) -> dict[str, Any]:
        """Building heights under and beside a route (lon/lat vertices), every ``step_m``.

        Raises
        ------
        ConfigError
            A route of fewer than two points, or a non-positive step or strip width.
        """
        import shapely
        from shapely.geometry import LineString

        if not (math.isfinite(step_m) and step_m > 0):
            raise ConfigError(f"step_m must be a positive length, got {step_m!r}")
        if not (math.isfinite(beside_m) and beside_m > 0):
            raise ConfigError(f"beside_m must be a positive length, got {beside_m!r}")
        pts = np.asarray(route_lonlat, dtype=float).reshape(-1, 2)
        if len(pts) < 2:
            raise ConfigError(f"route: need at least 2 points, got {len(pts)}")
        e, n, _ = self.frame.geodetic_to_enu(pts[:, 1], pts[:, 0], np.zeros(len(pts)))
        line = LineString(np.column_stack([e, n]))
        length = float(line.length)
        step = max(step_m, length / (MAX_SAMPLES - 1)) if length > 0 else step_m
        dist = np.append(np.arange(0.0, length, step), length)
        samples = shapely.line_interpolate_point(line, dist)
        heights = np.array([np.nan if h is None else h for h in self.heights_m])
        unknown_h = self.alt_cap_m  # a building of unknown height counts as reaching the cap
        under = np.full(len(dist), np.nan)
        beside = np.full(len(dist), np.nan)
        idx_in, idx_b = self._tree.query(samples, predicate="intersects")
        for i, b in zip(idx_in, idx_b, strict=True):
            h = unknown_h if np.isnan(heights[b]) else heights[b]
            under[i] = h if np.isnan(under[i]) else max(under[i], h)
        idx_near, idx_b = self._tree.query(samples, predicate="dwithin", distance=beside_m)
        for i, b in zip(idx_near, idx_b, strict=True):
            h = unknown_h if np.isnan(heights[b]) else heights[b]
            beside[i] = h if np.isnan(beside[i]) else max(beside[i], h)

        def _list(a):
            return [None if not math.isfinite(v) else round(float(v), 2) for v in a]

        clear = cruise_alt_m - under  # over the buildings the path crosses
        finite = clear[np.isfinite(clear)]
        return {
            "step_m": step,
            "beside_m": beside_m,
            "length_m": length,
            "cruise_alt_m": cruise_alt_m,
            "distance_m": [round(float(d), 2) for d in dist],
            "under_m": _list(under),
            "beside_max_m": _list(beside),
            "min_clearance_over_buildings_m": None if not finite.size else round(float(finite.min()), 2),
            "unknown_height_as_m": unknown_h,
        }


def route_of_geojson(doc: dict[str, Any]) -> tuple[str, list[tuple[float, float]]]:
    """The route of a plan's ``path.geojson``: the optimal path if any, else the seed."""
    lines = {f.get("properties", {}).get("kind"): f["geometry"]["coordinates"]
             for f in doc.get("features", [])
             if f.get("geometry", {}).get("type") == "LineString"}
    for kind in ("optimal", "seed"):
        if kind in lines and len(lines[kind]) >= 2:
            return kind, [(float(p[0]), float(p[1])) for p in lines[kind]]
    raise ConfigError("path.geojson: no optimal or seed LineString")
