"""Endpoint checks that speak the user's language: lat/lon, the map's extent, the building's
name and height, and a hint when latitude and longitude look swapped."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Point

from gcs_planner.errors import InputError
from gcs_planner.frames import GeoPoint
from gcs_planner.maps.area import MapExtent, haversine_m

#: An endpoint farther than this beyond the map's extent is refused (the default area would
#: otherwise grow to reach it): max(FAR_OUTSIDE_MIN_M, the map's span).
FAR_OUTSIDE_MIN_M = 5_000.0


def _latlon_text(lat: float, lon: float) -> str:
    return f"{lat:.6f},{lon:.6f}"


def _distance_outside_m(extent: MapExtent, lat: float, lon: float) -> float:
    clat = min(max(lat, extent.south), extent.north)
    clon = min(max(lon, extent.west), extent.east)
    return float(haversine_m(lat, lon, clat, clon))


def swap_hint(extent: MapExtent, lat: float, lon: float) -> str:
    """A hint when (lon, lat) would be a position on or near the map."""
    if not (-90.0 <= lon <= 90.0):
        return ""
    swapped = _distance_outside_m(extent, lon, lat)
    here = _distance_outside_m(extent, lat, lon)
    if swapped < max(FAR_OUTSIDE_MIN_M, 0.1 * here):
        return (f"; latitude and longitude look swapped: {_latlon_text(lon, lat)} lies "
                f"{'on' if swapped == 0 else f'{swapped / 1000:.1f} km from'} the map (positions "
                f"are LAT,LON)")
    return ""


def check_geo_endpoint(name: str, point: GeoPoint, extent: MapExtent) -> None:
    """Refuse an endpoint far outside the map, in lat/lon, with the extent and a swap hint."""
    lat, lon = point.lat_deg, point.lon_deg
    d = _distance_outside_m(extent, lat, lon)
    limit = max(FAR_OUTSIDE_MIN_M, extent.span_m())
    if d > limit:
        raise InputError(
            f"{name} {_latlon_text(lat, lon)} is {d / 1000:.1f} km outside the map (the map "
            f"covers {extent.text()}){swap_hint(extent, lat, lon)}")


def _building_label(b, height_m: float | None) -> str:
    label = f"building {b.name!r}" if b.name else "a building"
    h = "unknown height" if height_m is None else f"height {height_m:.0f} m"
    return f"{label} (feature {b.index}, {h})"


def check_enu_endpoint(name: str, xy: tuple[float, float], *, om, city, clearance_m: float,
                       level_height_m: float, extent: MapExtent | None = None) -> None:
    """Refuse an endpoint outside the area, inside a building or closer than the clearance to
    one, naming the building (name, height) and speaking lat/lon."""
    frame = om.frame
    lat, lon, _ = frame.enu_to_geodetic(xy[0], xy[1], 0.0)
    lat, lon = float(lat), float(lon)
    where = f"{name} {_latlon_text(lat, lon)} (local {xy[0]:.1f} m, {xy[1]:.1f} m)"
    p = Point(xy)
    if not om.area.covers(p):
        d = om.area.exterior.distance(p)
        x0, y0, x1, y1 = om.area.bounds
        la0, lo0, _ = frame.enu_to_geodetic(x0, y0, 0.0)
        la1, lo1, _ = frame.enu_to_geodetic(x1, y1, 0.0)
        hint = "" if extent is None else swap_hint(extent, lat, lon)
        raise InputError(
            f"{where} is outside the area of interest by {d:.1f} m (the area covers lat "
            f"{float(la0):.6f} to {float(la1):.6f}, lon {float(lo0):.6f} to {float(lo1):.6f}"
            + ("" if extent is None else f"; the map covers {extent.text()}") + f"){hint}")
    if not om.obstacles:
        return
    d = shapely.distance(p, np.asarray(om.obstacles, dtype=object))
    i = int(np.argmin(d))
    dmin = float(d[i])
    if dmin >= clearance_m:
        return
    culprit = _nearest_building(city, frame, lat, lon, xy, clearance_m, om.cutoff_m,
                                level_height_m)
    if culprit is not None:
        b, dist_b = culprit
        label = _building_label(b, b.height.resolve_m(level_height_m))
    else:
        label = f"obstacle {i}"
        h = om.heights_m[i]
        label += "" if math.isnan(h) else f" (height {h:.0f} m)"
    if dmin <= 0.0:
        raise InputError(f"{where} is inside {label}")
    raise InputError(f"{where} is {dmin:.2f} m from {label}, less than the clearance "
                     f"{clearance_m:.2f} m (clearance radius plus safety margin)")


def _nearest_building(city, frame, lat, lon, xy, reach_m, cutoff_m, level_height_m):
    """The obstacle building (taller than the cut-off, or of unknown height) nearest to the
    point among those within ``reach_m`` (or None)."""
    if city is None or not city.buildings:
        return None
    tree = shapely.STRtree([b.footprint_lonlat for b in city.buildings])  # error path only
    dlat = (reach_m + 1.0) / 111_000.0
    dlon = dlat / max(0.01, math.cos(math.radians(lat)))
    cand = tree.query(shapely.box(lon - dlon, lat - dlat, lon + dlon, lat + dlat))
    best = None
    from gcs_planner.maps.obstacles import to_enu

    for j in cand.tolist():
        b = city.buildings[j]
        h = b.height.resolve_m(level_height_m)
        if h is not None and h <= cutoff_m:
            continue
        d = float(to_enu(b.footprint_lonlat, frame).distance(Point(xy)))
        if best is None or d < best[1]:
            best = (b, d)
    return best
