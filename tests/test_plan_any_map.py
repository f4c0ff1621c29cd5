"""Any map, any input: default area, endpoint errors in lat/lon, CLI ergonomics, extreme inputs
that used to hang or allocate gigabytes (issue 12 and issue 18 items 8-9)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.errors import ConfigError, GeodataError, InputError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.plan import PlanStatus, plan_document
from gcs_planner.service.cli import main, normalize_argv
from gcs_planner.service.pipeline import PlanContext, run_plan
from gcs_planner.service.request import Method, PlanRequest, Position, chicago_paper_request

EMBEDDED = Path(__file__).resolve().parents[1] / "gcs_planner" / "geodata" / "chicago_loop.geojson"
CENTRE = GeoPoint(41.8840, -87.6280)


def _square(lat, lon, half_m, props):
    frame = LocalFrame(lat, lon)
    lat_c, lon_c, _ = frame.enu_to_geodetic(np.array([-1, 1, 1, -1, -1]) * half_m,
                                            np.array([-1, -1, 1, 1, -1]) * half_m)
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "Polygon",
                         "coordinates": [[[float(a), float(b)] for a, b in zip(lon_c, lat_c, strict=True)]]}}


def _write(tmp_path, features, name="map.geojson"):
    p = tmp_path / name
    p.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return p


def _towers(tmp_path):
    """Two tall towers 400 m apart, and low buildings around."""
    f = [_square(CENTRE.lat_deg, CENTRE.lon_deg, 40, {"name": "Tower A", "height": 250}),
         _square(CENTRE.lat_deg + 0.0036, CENTRE.lon_deg, 40, {"name": "Tower B",
                                                               "height": "800 ft"}),
         _square(CENTRE.lat_deg, CENTRE.lon_deg + 0.005, 30, {"height": 20})]
    return _write(tmp_path, f)


def test_default_area_contains_endpoints_outside_the_buildings(tmp_path):
    """The issue's failure: a start in open space south of the towers was 'outside the area'."""
    path = _towers(tmp_path)
    start = GeoPoint(CENTRE.lat_deg - 0.004, CENTRE.lon_deg - 0.002)  # ~450 m south of both
    goal = GeoPoint(CENTRE.lat_deg + 0.0075, CENTRE.lon_deg + 0.001)
    req = PlanRequest(map_path=path, start=Position(geo=start), goal=Position(geo=goal),
                      method=Method.SEED)
    o = run_plan(req, tmp_path / "out", write_figures=False)
    assert o.status is PlanStatus.OK, o.error
    pj = plan_document(o)
    assert pj["bounds_computation"]["lower_bound"]["computed"] is True
    assert pj["bounds_computation"]["lower_bound"]["proven_exact"] is True
    area = PlanContext.load(req).obstacle_map.area
    f = PlanContext.load(req).obstacle_map.frame
    margin = req.area_margin_m
    x0, y0, x1, y1 = area.bounds
    for p in (start, goal):
        x, y, _ = f.point_to_enu(p)
        assert x0 + margin - 1e-6 <= x <= x1 - margin + 1e-6
        assert y0 + margin - 1e-6 <= y <= y1 - margin + 1e-6
    assert margin >= 2 * req.profile.turn_radius_m
    # the origin is near the route, not at a corner of the map
    mid = ((start.lat_deg + goal.lat_deg) / 2, (start.lon_deg + goal.lon_deg) / 2)
    assert abs(f.origin_lat_deg - mid[0]) < 0.01 and abs(f.origin_lon_deg - mid[1]) < 0.01


def test_endpoint_inside_a_building_names_it(tmp_path):
    path = _towers(tmp_path)
    req = PlanRequest(map_path=path, start=Position(geo=CENTRE),
                      goal=Position(geo=GeoPoint(CENTRE.lat_deg + 0.0075, CENTRE.lon_deg)),
                      method=Method.SEED)
    with pytest.raises(InputError, match=r"start 41\.884000,-87\.628000 .*inside building "
                                         r"'Tower A' \(feature 0, height 250 m\)"):
        run_plan(req, tmp_path / "out", write_figures=False)
    near = GeoPoint(CENTRE.lat_deg + 0.0036 - 0.00045, CENTRE.lon_deg)  # ~10 m south of B
    req = req.with_(start=Position(geo=near))
    with pytest.raises(InputError, match=r"from building 'Tower B' \(feature 1, height 244 m\)"
                                         r", less than the clearance 25\.96 m"):
        run_plan(req, tmp_path / "out2", write_figures=False)


def test_far_endpoint_and_swapped_lat_lon(tmp_path):
    path = _towers(tmp_path)
    goal = Position(geo=GeoPoint(CENTRE.lat_deg + 0.0075, CENTRE.lon_deg))
    swapped = PlanRequest(map_path=path, start=Position(geo=GeoPoint(CENTRE.lon_deg / 2.1, 40.0)),
                          goal=goal)
    with pytest.raises(InputError, match=r"km outside the map \(the map covers lat 41\.88"):
        PlanContext.load(swapped)
    swapped = swapped.with_(start=Position(geo=GeoPoint(-87.6300, 41.8850)))
    with pytest.raises(InputError, match="look swapped: 41.885000,-87.630000 lies 0.1 km from the map"):
        PlanContext.load(swapped)


def test_cli_negative_coordinates_debug_after_subcommand_and_no_empty_folder(tmp_path, capsys):
    assert normalize_argv(["plan", "--start", "-33.86,151.21", "--goal", "-5m,-10m",
                           "--debug"]) == ["--debug", "plan", "--start=-33.86,151.21",
                                           "--goal=-5m,-10m"]
    out = tmp_path / "never"
    code = main(["plan", "--map", str(EMBEDDED), "--start", "-33.86,151.21", "--goal",
                 "41.885,-87.63", "--out", str(out), "--method", "seed", "--quiet"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "start -33.860000,151.210000 is" in err and "outside the map" in err
    assert not out.exists()
    with pytest.raises(InputError):
        main(["plan", "--map", str(EMBEDDED), "--start", "-33.86,151.21", "--goal",
              "41.885,-87.63", "--out", str(out), "--method", "seed", "--debug"])
    assert not out.exists()


def test_radius_1e10_and_1e308_fail_fast_with_a_clear_error(tmp_path):
    """Issue 18 item 9: grid queries were unbounded in the radius (minutes for 1e10 m)."""
    ctx = PlanContext.load(chicago_paper_request(method=Method.SEED))
    for r in (1e10, 1e308):
        req = chicago_paper_request(method=Method.SEED, radius_m=r)
        with pytest.raises(InputError, match="less than the clearance"):
            run_plan(req, tmp_path / "o", context=ctx, write_figures=False)


def test_grid_query_far_outside_costs_nothing():
    from gcs_planner.planning.grid import GridIndex

    lo = np.array([[0.0, 0.0], [10.0, 10.0]])
    g = GridIndex(lo, lo + 1.0, 1.0)
    assert sorted(set(g.query_cells(-10**15, -10**15, 10**15, 10**15).tolist())) == [0, 1]
    assert g.query_cells(10**12, 10**12, 10**15, 10**15).size == 0
    assert g.query_box(-1e300, -1e300, 1e300, 1e300).tolist() == [0, 1]


def test_huge_area_is_refused():
    """Issue 18 item 9: --area 1e9m,1e9m ran over 300 s and 3.4 GB."""
    req = chicago_paper_request(method=Method.SEED, area_size_m=(1e9, 1e9))
    with pytest.raises(ConfigError, match="--area width"):
        PlanContext.load(req)


@pytest.mark.parametrize("stray", [[0.0, 41.88], [0.0, 0.0]])
def test_stray_vertex_at_lon_0_is_a_clear_error(tmp_path, stray):
    """Issue 18 item 8: one vertex at lon 0 or (0, 0) made the planner allocate 1.4-4.2 GB."""
    f = [_square(CENTRE.lat_deg, CENTRE.lon_deg, 40, {"height": 250}),
         _square(CENTRE.lat_deg + 0.003, CENTRE.lon_deg, 40, {"height": 250})]
    ring = f[1]["geometry"]["coordinates"][0]
    ring.insert(2, stray)
    path = _write(tmp_path, f)
    req = PlanRequest(map_path=path, start=Position(geo=GeoPoint(CENTRE.lat_deg - 0.002,
                                                                 CENTRE.lon_deg)),
                      goal=Position(geo=GeoPoint(CENTRE.lat_deg + 0.005, CENTRE.lon_deg)),
                      method=Method.SEED)
    with pytest.raises(GeodataError, match=r"feature 1.*footprint spans \d+ km.*\[0, "):
        PlanContext.load(req)


def test_map_spanning_continents_names_the_outlier(tmp_path):
    f = [_square(CENTRE.lat_deg, CENTRE.lon_deg, 40, {"height": 250}),
         _square(CENTRE.lat_deg + 0.003, CENTRE.lon_deg, 40, {"height": 250}),
         _square(48.85, 2.35, 40, {"height": 250})]
    path = _write(tmp_path, f)
    req = PlanRequest(map_path=path, start=Position(geo=GeoPoint(CENTRE.lat_deg - 0.002,
                                                                 CENTRE.lon_deg)),
                      goal=Position(geo=GeoPoint(CENTRE.lat_deg + 0.005, CENTRE.lon_deg)))
    with pytest.raises(GeodataError, match=r"spans \d+ km.*feature 2 \(\d+ km from the median"):
        PlanContext.load(req)


def test_far_origin_is_refused():
    req = chicago_paper_request(method=Method.SEED).with_(
        start=Position(geo=GeoPoint(41.8800, -87.6350)),
        goal=Position(geo=GeoPoint(41.8850, -87.6250)),
        origin=GeoPoint(41.0, -87.63), area_size_m=None)
    with pytest.raises(ConfigError, match=r"km from the route's middle"):
        PlanContext.load(req)


def test_frame_round_trip_is_exact_far_from_the_origin():
    """The local frame's lat/lon <-> x/y conversion is one exact projection: a point 300 km
    away comes back where it was (a topocentric frame with z dropped moved it by ~350 m)."""
    from pyproj import Geod

    frame = LocalFrame(41.88, -87.63)
    rng = np.random.default_rng(3)
    x = rng.uniform(-300e3, 300e3, 200)
    y = rng.uniform(-300e3, 300e3, 200)
    lat, lon, _ = frame.enu_to_geodetic(x, y)
    x2, y2, _ = frame.geodetic_to_enu(lat, lon)
    assert float(np.max(np.hypot(x2 - x, y2 - y))) < 1e-6
    _, _, d = Geod(ellps="WGS84").inv(np.full(200, -87.63), np.full(200, 41.88), lon, lat)
    assert np.allclose(d, np.hypot(x, y), rtol=1e-9, atol=1e-6)  # exact distance from origin
    assert math.isclose(float(frame.geodetic_to_enu(41.88, -87.63, 12.0)[2]), 12.0)


def test_repair_never_shrinks_a_building(tmp_path):
    """Two swapped vertices of a tower's ring: make_valid kept the two lobes (half the area);
    the repair keeps at least the hull, and a route never starts inside the tower."""
    from gcs_planner.maps import load_map

    f = _square(CENTRE.lat_deg, CENTRE.lon_deg, 40, {"name": "Swapped", "height": 250})
    ring = f["geometry"]["coordinates"][0]
    ring[1], ring[2] = ring[2], ring[1]  # bow-tie
    ring[-1] = ring[0]
    hole = {"type": "Feature", "properties": {"height": 250}, "geometry": {
        "type": "Polygon", "coordinates": [
            _square(CENTRE.lat_deg + 0.003, CENTRE.lon_deg, 40, {})["geometry"]["coordinates"][0],
            _square(CENTRE.lat_deg + 0.003, CENTRE.lon_deg + 0.0004, 20,
                    {})["geometry"]["coordinates"][0]]}}  # a hole crossing the shell
    path = _write(tmp_path, [f, hole])
    city = load_map(path)
    assert city.repaired_count == 2
    frame = LocalFrame(CENTRE.lat_deg, CENTRE.lon_deg)
    from gcs_planner.maps import to_enu

    tower = to_enu(city.buildings[0].footprint_lonlat, frame)
    assert tower.area >= 80 * 80 * 0.999  # the whole square, not two triangles
    holed = to_enu(city.buildings[1].footprint_lonlat, frame)
    assert holed.area >= 80 * 80 * 0.999
    req = PlanRequest(map_path=path, start=Position(geo=GeoPoint(CENTRE.lat_deg,
                                                                 CENTRE.lon_deg + 0.0003)),
                      goal=Position(geo=GeoPoint(CENTRE.lat_deg + 0.008, CENTRE.lon_deg)),
                      method=Method.SEED)
    with pytest.raises(InputError, match="inside building 'Swapped'"):
        run_plan(req, tmp_path / "o", write_figures=False)
