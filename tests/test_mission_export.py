"""GeoJSON and KML exports of a plan."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
from shapely.geometry import box

from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission import (
    EndAction,
    Firmware,
    VehicleKind,
    build_mission,
    kml_document,
    path_geojson,
    write_kml,
)

FRAME = LocalFrame(41.8799, -87.63795)
HOME = GeoPoint(41.8799, -87.63795, 180.0)
OBSTACLES = [box(40, -30, 80, 30), box(120, 90, 160, 120)]
KML = "{http://www.opengis.net/kml/2.2}"


def path_xy() -> np.ndarray:
    x = np.linspace(0.0, 200.0, 300)
    return np.column_stack([x, 70.0 * np.sin(np.pi * x / 200.0)])


def mission(fw=Firmware.ARDUPILOT):
    xy = path_xy()
    return build_mission(xy, np.full(len(xy), 12.0), frame=FRAME, obstacles=OBSTACLES,
                         clearance_m=5.0, turn_radius_m=10.0, cruise_alt_rel_home_m=100.0,
                         firmware=fw, vehicle=VehicleKind.PLANE, home=HOME, end=EndAction.LAND)


class Tri:
    def __init__(self, v):
        self.vertices_m = np.asarray(v, float)


def test_path_geojson_kinds_and_coordinates():
    xy = path_xy()
    corridor = [Tri([[0, 0], [10, 0], [0, 10]]), np.array([[10, 0], [10, 10], [0, 10]])]
    plan = mission()
    doc = path_geojson(FRAME, seed_xy_m=xy, optimal_xy_m=xy[::2], corridor=corridor,
                       obstacles=OBSTACLES, obstacle_heights_m=[200.0, 250.0], mission=plan,
                       seed_properties={"radius_m": 20.7})
    json.dumps(doc, allow_nan=False)
    assert doc["type"] == "FeatureCollection"
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds.count("obstacle") == 2 and kinds.count("corridor") == 2
    assert kinds.count("seed") == 1 and kinds.count("optimal") == 1 and kinds.count("home") == 1
    obstacle = next(f for f in doc["features"] if f["properties"]["kind"] == "obstacle")
    assert obstacle["properties"]["height_m"] == 200.0
    ring = obstacle["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == 5
    phases = [f["properties"]["phase"] for f in doc["features"]
              if f["properties"]["kind"] == "corridor"]
    assert phases == [0, 1]
    seed = next(f for f in doc["features"] if f["properties"]["kind"] == "seed")
    assert seed["properties"]["radius_m"] == 20.7
    lon, lat = seed["geometry"]["coordinates"][-1]  # RFC 7946: [lon, lat]
    x, y, _ = FRAME.geodetic_to_enu(lat, lon, 0.0)
    assert abs(float(x) - 200.0) < 0.01 and abs(float(y)) < 0.01
    wps = [f for f in doc["features"] if f["properties"]["kind"] == "waypoint"]
    seqs = [f["properties"]["seq"] for f in wps]
    assert seqs == sorted(seqs) and 0 not in seqs  # seq 0 is ArduPilot's home
    assert wps[-1]["properties"]["command"] == 21  # land at the goal


def test_path_geojson_px4_home_and_empty():
    doc = path_geojson(FRAME, mission=mission(Firmware.PX4))
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds[0] == "home" and "waypoint" in kinds
    assert path_geojson(FRAME) == {"type": "FeatureCollection", "features": []}


def test_path_geojson_of_a_big_map_holds_the_obstacles_near_the_route_and_says_so():
    from shapely.geometry import LineString

    from gcs_planner.mission.geojson import OBSTACLES_ALL_MAX, OBSTACLES_NEAR_M

    grid = [box(x, y, x + 10, y + 10) for x in range(-2497, 2500, 100)
            for y in range(-2503, 2500, 100)]
    assert len(grid) > OBSTACLES_ALL_MAX
    xy = path_xy()
    doc = path_geojson(FRAME, seed_xy_m=xy, obstacles=grid, obstacle_heights_m=[9.0] * len(grid))
    shown = [f["properties"]["index"] for f in doc["features"]
             if f["properties"]["kind"] == "obstacle"]
    note = doc["obstacles_shown"]
    assert note["total"] == len(grid) and note["shown"] == len(shown) < len(grid)
    assert note["within_m"] == OBSTACLES_NEAR_M and "index" in note["note"]
    route = LineString(xy)
    near = {i for i, g in enumerate(grid) if g.distance(route) <= OBSTACLES_NEAR_M}
    assert set(shown) == near  # every obstacle near the route, none farther
    # a small map keeps every obstacle and no note
    small = path_geojson(FRAME, seed_xy_m=xy, obstacles=grid[:10])
    assert "obstacles_shown" not in small
    assert sum(f["properties"]["kind"] == "obstacle" for f in small["features"]) == 10


def test_kml_is_valid_xml_with_path_and_waypoints(tmp_path):
    plan = mission()
    p = write_kml(tmp_path / "m.kml", plan, frame=FRAME, path_xy_m=path_xy(),
                  seed_xy_m=path_xy(), name="test <&> plan")
    root = ET.parse(p).getroot()
    doc = root.find(f"{KML}Document")
    assert doc.find(f"{KML}name").text == "test <&> plan"
    marks = doc.iter(f"{KML}Placemark")
    names = [m.find(f"{KML}name").text for m in marks]
    assert names[:3] == ["flown path", "seed path", "mission legs"]
    assert "home" in names and any(n.endswith("NAV_LAND") for n in names)
    line = next(doc.iter(f"{KML}LineString"))
    assert line.find(f"{KML}altitudeMode").text == "relativeToGround"
    first = line.find(f"{KML}coordinates").text.split()[0].split(",")
    lon, lat, alt = map(float, first)
    assert abs(lat - 41.8799) < 1e-6 and abs(lon + 87.63795) < 1e-6 and alt == 100.0
    assert kml_document(None, frame=FRAME).count("<Placemark>") == 0
