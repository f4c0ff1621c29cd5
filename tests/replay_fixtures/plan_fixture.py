"""A small hand-made plan directory (the ``plan --out`` files) for replay tests.

An L-shaped plan in the Chicago Loop: east 400 m at 10 m/s, then north 200 m; one 250 m
building 30 m north of the first leg; a ±20 m corridor of triangles; seed clearance 20 m.
Until the plan pipeline writes real plan directories these stand in for them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gcs_planner.frames import LocalFrame

ORIGIN = (41.8800, -87.6300)
FRAME = LocalFrame(*ORIGIN)
COLUMNS = ("t_s,x_m,y_m,lat_deg,lon_deg,heading_rad,heading_rate_rad_s,speed_m_s,"
           "u_heading_accel_rad_s2,u_accel_m_s2,phase")


def _lonlat_ring(xy):
    xy = np.asarray(xy, float)
    lat, lon, _ = FRAME.enu_to_geodetic(xy[:, 0], xy[:, 1], 0.0)
    return [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]


def _box(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]


def write_plan_dir(d: Path) -> Path:
    """An L-shaped plan: east 400 m at 10 m/s, then north 200 m; one building; a ±20 m
    corridor of triangles; seed clearance 20 m."""
    d.mkdir(parents=True, exist_ok=True)
    t = np.arange(0.0, 60.0 + 1e-9, 0.5)
    x = np.where(t <= 40, 10 * t, 400.0)
    y = np.where(t <= 40, 0.0, 10 * (t - 40))
    lat, lon, _ = FRAME.enu_to_geodetic(x, y, 0.0)
    rows = [COLUMNS] + [f"{a:.3f},{b:.3f},{c:.3f},{la:.8f},{lo:.8f},0,0,10,0,0,0"
                        for a, b, c, la, lo in zip(t, x, y, lat, lon, strict=True)]
    (d / "trajectory.csv").write_text("\n".join(rows) + "\n")
    plan = {"status": "ok", "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
            "seed": {"radius_m": 20.0, "length_m": 600.0}}
    (d / "plan.json").write_text(json.dumps(plan))
    feats = [{"type": "Feature", "properties": {"kind": "obstacle", "height_m": 250.0},
              "geometry": {"type": "Polygon", "coordinates": [_lonlat_ring(_box(150, 30, 250, 80))]}}]
    for x0, y0, x1, y1 in ((-20, -20, 420, 20), (380, 20, 420, 220)):
        for tri in ([(x0, y0), (x1, y0), (x1, y1), (x0, y0)], [(x0, y0), (x1, y1), (x0, y1), (x0, y0)]):
            feats.append({"type": "Feature", "properties": {"kind": "corridor", "phase": 0},
                          "geometry": {"type": "Polygon", "coordinates": [_lonlat_ring(tri)]}})
    feats.append({"type": "Feature", "properties": {"kind": "seed"}, "geometry": {
        "type": "LineString", "coordinates": _lonlat_ring([(0, 0), (400, 0), (400, 200)])}})
    (d / "path.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return d



#: The planned corners (ENU m) a mission through this plan visits.
CORNERS_XY_M = ((0.0, 0.0), (400.0, 0.0), (400.0, 200.0))
CLEARANCE_M = 20.0
