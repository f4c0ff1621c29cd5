"""Positions that stay where they are (issue 12 item 7): on a map spanning 100 km, the path in
``path.geojson`` keeps the required clearance when measured in lat/lon with an independent
geodesic distance (pyproj.Geod on the WGS84 ellipsoid, no local frame at all).

The seed's path wraps tower corners at exactly its clearance radius, so its geodesic clearance
must be the radius (within the 1 cm that sampling and arc chords can take), not less and not
much more: a frame error of the kind the issue measured (20.58 m, 8.86 m against 20.96 m) fails
either bound."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod

from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.presets import CHICAGO_PAPER, geodata_dir
from gcs_planner.service.pipeline import run_plan
from gcs_planner.service.request import Method, PlanRequest, Position

GEOD = Geod(ellps="WGS84")
PATH_STEP_M = 0.5      #: geodesic sampling of the path (closest approach missed: < 2 mm)
BOUNDARY_STEP_M = 0.25  #: geodesic sampling of the footprint edges (< 0.5 mm)
TOLERANCE_M = 0.01


def _densify(lonlat: np.ndarray, step_m: float) -> np.ndarray:
    """Points every ``step_m`` (or closer) along the geodesics between consecutive vertices."""
    out = [lonlat[:1]]
    for (lo0, la0), (lo1, la1) in zip(lonlat[:-1], lonlat[1:], strict=True):
        if GEOD.inv(lo0, la0, lo1, la1)[2] <= step_m:  # short (or a repeated sample)
            out.append(np.array([[lo1, la1]]))
            continue
        r = GEOD.inv_intermediate(lo0, la0, lo1, la1, del_s=step_m, initial_idx=0,
                                  terminus_idx=0, return_back_azimuth=True)
        out.append(np.column_stack([r.lons, r.lats])[1:])
    return np.vstack(out)


def geodesic_clearance_m(path_lonlat: np.ndarray, rings_lonlat: list[np.ndarray],
                         reach_m: float) -> float:
    """Smallest geodesic distance (m) from the path to the rings' boundaries, among the pairs
    a rough (equirectangular) prefilter puts within ``reach_m``; inf when none is."""
    path = _densify(path_lonlat, PATH_STEP_M)
    lat0 = math.radians(float(np.mean(path[:, 1])))
    k = np.array([111_320.0 * math.cos(lat0), 110_574.0])
    best = math.inf
    for ring in rings_lonlat:
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        near = np.all((path >= lo - reach_m * 2 / k) & (path <= hi + reach_m * 2 / k), axis=1)
        if not near.any():
            continue
        pts = _densify(ring, BOUNDARY_STEP_M)
        sub = path[near]
        rough = np.hypot(*((sub[:, None, :] - pts[None, :, :]) * k).transpose(2, 0, 1))
        i, j = np.nonzero(rough < reach_m)
        if i.size:
            _, _, d = GEOD.inv(sub[i, 0], sub[i, 1], pts[j, 0], pts[j, 1])
            best = min(best, float(np.min(d)))
    return best


def _map_spanning_100_km(tmp_path: Path) -> tuple[Path, list[np.ndarray]]:
    """The embedded downtown map plus one tall tower about 100 km south-west of it; returns
    the file and the footprints (lon/lat rings) above the paper's 167.64 m cut-off."""
    doc = json.loads((geodata_dir() / CHICAGO_PAPER.map_file).read_text())
    far = LocalFrame(CHICAGO_PAPER.origin_lat_deg, CHICAGO_PAPER.origin_lon_deg)
    x = np.array([-1, 1, 1, -1, -1]) * 20.0 - 70_000.0
    y = np.array([-1, -1, 1, 1, -1]) * 20.0 - 70_000.0
    lat, lon, _ = far.enu_to_geodetic(x, y)
    doc["features"].append({"type": "Feature", "properties": {"name": "far tower",
                                                              "height_m": 250.0},
                            "geometry": {"type": "Polygon", "coordinates": [
                                [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]]}})
    p = tmp_path / "span_100km.geojson"
    p.write_text(json.dumps(doc))
    cutoff = 600 * 0.3048 - 50 * 0.3048
    rings = []
    for f in doc["features"]:
        h = f["properties"]["height_m"]  # every feature of the embedded map has it, in m
        if h > cutoff:
            g = f["geometry"]
            polys = [g["coordinates"]] if g["type"] == "Polygon" else g["coordinates"]
            rings.extend(np.asarray(poly[0], float) for poly in polys)
    span_km = GEOD.inv(float(lon[0]), float(lat[0]), -87.62, 41.89)[2] / 1000
    assert span_km > 95, span_km
    return p, rings


def _paper_endpoints() -> tuple[GeoPoint, GeoPoint]:
    frame = LocalFrame(CHICAGO_PAPER.origin_lat_deg, CHICAGO_PAPER.origin_lon_deg)
    out = []
    for xy in (CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m):
        lat, lon, _ = frame.enu_to_geodetic(*xy)
        out.append(GeoPoint(float(lat), float(lon)))
    return out[0], out[1]


def _line(plan_dir: Path, kind: str) -> np.ndarray:
    doc = json.loads((plan_dir / "path.geojson").read_text())
    (f,) = [f for f in doc["features"] if f["properties"].get("kind") == kind]
    return np.asarray(f["geometry"]["coordinates"], float)[:, :2]


@pytest.mark.parametrize("origin_km", [None, 40.0])
def test_seed_clearance_in_lat_lon_on_a_map_spanning_100_km(tmp_path, origin_km):
    """Default origin (near the route), and an explicit origin 40 km south-west of it."""
    path, rings = _map_spanning_100_km(tmp_path)
    start, goal = _paper_endpoints()
    origin = None
    if origin_km is not None:
        f = LocalFrame(start.lat_deg, start.lon_deg)
        lat, lon, _ = f.enu_to_geodetic(-origin_km * 707.1, -origin_km * 707.1)
        origin = GeoPoint(float(lat), float(lon))
    # no safety margin (flight plans default to one since issue 13): the seed then touches its
    # clearance radius exactly, which bounds the frame's error from both sides
    req = PlanRequest(map_path=path, start=Position(geo=start), goal=Position(geo=goal),
                      method=Method.SEED, origin=origin, safety_margin_m=0.0)
    bundle = run_plan(req, tmp_path / "plan", write_figures=False)
    radius = bundle.seed.radius_m
    assert radius == pytest.approx(9.144 / math.radians(25.0))  # the paper's 20.96 m
    clearance = geodesic_clearance_m(_line(tmp_path / "plan", "seed"), rings, radius + 10.0)
    assert radius - TOLERANCE_M <= clearance <= radius + 0.05, (clearance, radius)


@pytest.mark.slow
def test_optimal_path_clearance_in_lat_lon_agrees_with_the_verification(tmp_path):
    path, rings = _map_spanning_100_km(tmp_path)
    start, goal = _paper_endpoints()
    req = PlanRequest(map_path=path, start=Position(geo=start), goal=Position(geo=goal),
                      method=Method.OPTIMAL)
    bundle = run_plan(req, tmp_path / "plan", write_figures=False)
    assert bundle.verification is not None and bundle.verification.verified
    reported = bundle.verification.min_obstacle_distance_m
    clearance = geodesic_clearance_m(_line(tmp_path / "plan", "optimal"), rings, 40.0)
    assert clearance >= -TOLERANCE_M
    # the verification measures the re-integrated trajectory, path.geojson the solver's samples:
    # they differ by at most the re-integration error
    slack = bundle.verification.max_reintegration_error_m + TOLERANCE_M
    assert abs(clearance - reported) <= slack, (clearance, reported, slack)
