"""Map ingestion: each bad-input case, repairs, and the obstacle construction rules."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely

from gcs_planner.errors import ConfigError, GeodataError
from gcs_planner.frames import LocalFrame
from gcs_planner.maps import (
    UnknownHeight,
    build_obstacles,
    load_map,
    parse_feature_collection,
)

FRAME = LocalFrame(41.88, -87.63)
CAP_M, MARGIN_M = 182.88, 15.24  # 600 ft, 50 ft → cut-off 167.64 m


def ring_lonlat(coords_m):
    """ENU metre ring (closed) → [[lon, lat], ...] in FRAME."""
    xy = np.asarray(coords_m, float)
    lat, lon, _ = FRAME.enu_to_geodetic(xy[:, 0], xy[:, 1])
    return [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]


def square(x0, y0, w, h=None):
    h = w if h is None else h
    return [(x0, y0), (x0 + w, y0), (x0 + w, y0 + h), (x0, y0 + h), (x0, y0)]


def feature(rings_m, **props):
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "Polygon", "coordinates": [ring_lonlat(r) for r in rings_m]}}


def collection(*features, **extra):
    return {"type": "FeatureCollection", "features": list(features), **extra}


def obstacles(doc, area=None, **kw):
    city = parse_feature_collection(doc, path="test.geojson")
    return build_obstacles(city, frame=FRAME, area_m=area, alt_cap_m=CAP_M,
                           vertical_margin_m=MARGIN_M, **kw)


# ----------------------------------------------------------------------------------- files
def test_missing_file(tmp_path):
    with pytest.raises(GeodataError) as exc:
        load_map(tmp_path / "nope.geojson")
    assert "nope.geojson" in str(exc.value) and "not found" in str(exc.value)


def test_directory_is_not_a_map(tmp_path):
    with pytest.raises(GeodataError):
        load_map(tmp_path)


@pytest.mark.parametrize("content, words", [
    (b'{"type": "FeatureCollection", "features": [', "line 1"),
    (b"\xff\xfe\x00garbage", "UTF-8"),
    (b'{"type": "FeatureCollection", "features": [], "x": NaN}', "NaN"),
    (b"", "bad JSON"),
])
def test_bad_json(tmp_path, content, words):
    p = tmp_path / "bad.geojson"
    p.write_bytes(content)
    with pytest.raises(GeodataError) as exc:
        load_map(p)
    assert words in str(exc.value) and "bad.geojson" in str(exc.value)


def test_load_map_reads_a_good_file(tmp_path):
    p = tmp_path / "ok.geojson"
    p.write_text(json.dumps(collection(feature([square(0, 0, 50)], height_m=200.0))))
    city = load_map(p)
    assert city.features_read == 1 and len(city.buildings) == 1
    assert city.path == str(p)


# ----------------------------------------------------------------------- document structure
@pytest.mark.parametrize("doc, field", [
    ([], "type"),
    ({"type": "Feature", "geometry": None}, "type"),
    ({"features": []}, "type"),
    ({"type": "FeatureCollection"}, "features"),
    ({"type": "FeatureCollection", "features": {}}, "features"),
])
def test_bad_top_level(doc, field):
    with pytest.raises(GeodataError) as exc:
        parse_feature_collection(doc, path="m.geojson")
    assert exc.value.field == field and exc.value.feature_index is None


@pytest.mark.parametrize("name", ["EPSG:3857", "urn:ogc:def:crs:EPSG::26916", "EPSG:4269"])
def test_non_wgs84_crs_rejected(name):
    doc = collection(crs={"type": "name", "properties": {"name": name}})
    with pytest.raises(GeodataError) as exc:
        parse_feature_collection(doc)
    assert exc.value.field == "crs" and name in str(exc.value)


@pytest.mark.parametrize("name", ["urn:ogc:def:crs:OGC:1.3:CRS84", "EPSG:4326"])
def test_wgs84_crs_accepted(name):
    doc = collection(feature([square(0, 0, 30)], height=200),
                     crs={"type": "name", "properties": {"name": name}})
    assert len(parse_feature_collection(doc).buildings) == 1


def test_feature_level_crs_rejected():
    f = feature([square(0, 0, 30)], height=200)
    f["crs"] = {"type": "name", "properties": {"name": "EPSG:2263"}}
    with pytest.raises(GeodataError) as exc:
        parse_feature_collection(collection(feature([square(100, 0, 10)]), f))
    assert exc.value.field == "crs" and exc.value.feature_index == 1


GOOD = [[-87.63, 41.88], [-87.629, 41.88], [-87.629, 41.881], [-87.63, 41.88]]


@pytest.mark.parametrize("bad_feature, field", [
    ("not a feature", "type"),
    ({"type": "Polygon", "coordinates": [GOOD]}, "type"),
    ({"type": "Feature", "properties": {}}, "geometry"),
    ({"type": "Feature", "properties": {}, "geometry": None}, "geometry"),
    ({"type": "Feature", "properties": {}, "geometry": [1, 2]}, "geometry"),
    ({"type": "Feature", "properties": [], "geometry": {"type": "Polygon",
                                                         "coordinates": [GOOD]}}, "properties"),
    ({"type": "Feature", "geometry": {"type": "Point", "coordinates": [-87.6, 41.8]}},
     "geometry.type"),
    ({"type": "Feature", "geometry": {"type": "LineString", "coordinates": GOOD}},
     "geometry.type"),
    ({"type": "Feature", "geometry": {"type": "GeometryCollection", "geometries": []}},
     "geometry.type"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": []}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "MultiPolygon", "coordinates": []}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "MultiPolygon", "coordinates": [[]]}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon"}}, "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[-87.63, 41.88], [-87.629, 41.88], [-87.63, 41.88]]]}}, "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[-187.63, 41.88], [-87.629, 41.88], [-87.629, 41.881], [-187.63, 41.88]]]}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[-87.63, 95.0], [-87.629, 41.88], [-87.629, 41.881], [-87.63, 95.0]]]}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[448000.0, 4636000.0], [448100.0, 4636000.0], [448100.0, 4636100.0],
         [448000.0, 4636000.0]]]}}, "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [["-87.63", 41.88], [-87.629, 41.88], [-87.629, 41.881], ["-87.63", 41.88]]]}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[-87.63], [-87.629, 41.88], [-87.629, 41.881], [-87.63]]]}}, "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[float("nan"), 41.88], [-87.629, 41.88], [-87.629, 41.881], [-87.63, 41.88]]]}},
     "geometry.coordinates"),
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[-87.63, 41.88], [-87.629, 41.88], [-87.628, 41.88], [-87.63, 41.88]]]}},
     "geometry.coordinates"),  # collinear: repairs to no area
    ({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [GOOD, "hole"]}},
     "geometry.coordinates"),
    ({"type": "Feature", "properties": {"height": "very"},
      "geometry": {"type": "Polygon", "coordinates": [GOOD]}}, "properties.height"),
])
def test_bad_feature_names_index_and_field(bad_feature, field):
    ok = feature([square(0, 0, 20)], height=10)
    with pytest.raises(GeodataError) as exc:
        parse_feature_collection(collection(ok, ok, bad_feature), path="city.geojson")
    assert exc.value.feature_index == 2
    assert exc.value.field == field
    assert str(exc.value).startswith("city.geojson: feature 2: field")


def test_bowtie_is_repaired_and_counted():
    bowtie = [(0, 0), (40, 40), (40, 0), (0, 40), (0, 0)]
    city = parse_feature_collection(collection(feature([bowtie], height=300),
                                               feature([square(100, 0, 20)], height=300)))
    assert city.repaired_count == 1
    assert city.buildings[0].repaired and city.buildings[0].footprint_lonlat.is_valid
    om = build_obstacles(city, frame=FRAME, area_m=shapely.box(-10, -10, 200, 100),
                         alt_cap_m=CAP_M, vertical_margin_m=MARGIN_M)
    assert om.summary.repaired == 1
    # never shrunk: the bow-tie's hull (1600 m2), not its two lobes (800 m2), plus the square
    assert sum(p.area for p in om.obstacles) == pytest.approx(1600 + 400, rel=1e-3)


def test_unclosed_ring_is_closed():
    ring = ring_lonlat(square(0, 0, 30))[:-1]
    doc = collection({"type": "Feature", "properties": {"height": 300},
                      "geometry": {"type": "Polygon", "coordinates": [ring]}})
    city = parse_feature_collection(doc)
    assert city.repaired_count == 1
    assert city.buildings[0].footprint_lonlat.is_valid


def test_clockwise_ring_and_altitude_accepted():
    ring = [[*p, 12.0] for p in ring_lonlat(square(0, 0, 30))[::-1]]
    doc = collection({"type": "Feature", "properties": {"height": 300},
                      "geometry": {"type": "Polygon", "coordinates": [ring]}})
    om = obstacles(doc)
    assert len(om.obstacles) == 1 and om.obstacles[0].exterior.is_ccw
    assert om.obstacles[0].area == pytest.approx(900.0, rel=1e-3)


# ------------------------------------------------------------------------------ obstacles
def test_cutoff_is_strictly_greater():
    doc = collection(feature([square(0, 0, 20)], height=167.0),
                     feature([square(50, 0, 20)], height=167.64),
                     feature([square(100, 0, 20)], height="551 ft"),
                     feature([square(150, 0, 20)], levels=42))
    om = obstacles(doc, area=shapely.box(-10, -10, 200, 50))
    assert om.cutoff_m == pytest.approx(167.64)
    assert len(om.obstacles) == 2
    assert sorted(om.heights_m) == pytest.approx([167.9448, 168.0])
    assert om.summary.below_cutoff == 2
    assert om.summary.heights_by_source["height"] == 3
    assert om.summary.heights_by_source["levels"] == 1


def test_level_height_changes_the_count():
    doc = collection(feature([square(0, 0, 20)], stories=44))
    assert len(obstacles(doc, level_height_m=4.0).obstacles) == 1
    assert len(obstacles(doc, level_height_m=3.5).obstacles) == 0


def test_holes_are_filled():
    doc = collection(feature([square(0, 0, 100), square(30, 30, 40)], height=300))
    om = obstacles(doc)
    assert len(om.obstacles) == 1
    assert not om.obstacles[0].interiors
    assert om.obstacles[0].area == pytest.approx(10_000, rel=1e-3)


def test_ring_of_buildings_encloses_courtyard_that_is_filled():
    walls = [square(0, 0, 100, 20), square(0, 80, 100, 20), square(0, 0, 20, 100),
             square(80, 0, 20, 100)]
    om = obstacles(collection(*[feature([w], height=200) for w in walls]))
    assert om.summary.obstacles_before_merge == 4
    assert len(om.obstacles) == 1 and om.summary.merged == 3
    assert om.obstacles[0].area == pytest.approx(10_000, rel=1e-3)


def test_overlapping_footprints_merge_and_keep_max_height():
    doc = collection(feature([square(0, 0, 50)], height=200),
                     feature([square(40, 0, 50)], height=250),
                     feature([square(300, 0, 50)], height=180))
    om = obstacles(doc)
    assert om.summary.obstacles_before_merge == 3
    assert om.summary.obstacles == 2 and om.summary.merged == 1
    big = max(range(2), key=lambda i: om.obstacles[i].area)
    assert om.obstacles[big].area == pytest.approx(90 * 50, rel=1e-3)
    assert om.heights_m[big] == pytest.approx(250)
    assert om.heights_m[1 - big] == pytest.approx(180)


def test_slivers_dropped_and_counted():
    doc = collection(feature([square(0, 0, 0.5)], height=300),
                     feature([square(10, 0, 30)], height=300))
    om = obstacles(doc, min_area_m2=1.0)
    assert om.summary.slivers_dropped == 1 and len(om.obstacles) == 1
    assert len(obstacles(doc, min_area_m2=0.0).obstacles) == 2


def test_clip_to_area_and_outside_counted():
    doc = collection(feature([square(-20, 0, 40)], height=300),   # straddles x = 0
                     feature([square(500, 0, 30)], height=300),   # outside
                     feature([square(50, 50, 30)], height=300))   # inside
    area = shapely.box(0, 0, 200, 200)
    om = obstacles(doc, area=area)
    assert om.summary.outside_area == 1
    assert len(om.obstacles) == 2
    assert all(area.buffer(1e-6).contains(p) for p in om.obstacles)
    assert sorted(p.area for p in om.obstacles) == pytest.approx([800, 900], rel=1e-3)


def test_clipped_fragment_below_min_area_dropped():
    doc = collection(feature([square(-29.9, 0, 30)], height=300))  # 0.1 m × 30 m inside
    om = obstacles(doc, area=shapely.box(0, 0, 100, 100), min_area_m2=5.0)
    assert len(om.obstacles) == 0 and om.summary.slivers_dropped == 1


def test_multipolygon_exploded():
    parts = [[ring_lonlat(square(0, 0, 20))], [ring_lonlat(square(100, 0, 20))]]
    doc = collection({"type": "Feature", "properties": {"height_ft": 700},
                      "geometry": {"type": "MultiPolygon", "coordinates": parts}})
    om = obstacles(doc)
    assert len(om.obstacles) == 2
    assert all(isinstance(p, shapely.Polygon) for p in om.obstacles)


@pytest.mark.parametrize("policy, n_obstacles", [("obstacle", 2), ("ignore", 1)])
def test_unknown_height_policy(policy, n_obstacles):
    doc = collection(feature([square(0, 0, 20)], name="no height"),
                     feature([square(100, 0, 20)], height=300))
    om = obstacles(doc, unknown_height=UnknownHeight.parse(policy))
    assert len(om.obstacles) == n_obstacles
    assert om.summary.heights_by_source["unknown"] == 1
    if policy == "obstacle":
        assert om.summary.unknown_height_as_obstacle == 1
        assert sum(math.isnan(h) for h in om.heights_m) == 1
    else:
        assert om.summary.unknown_height_ignored == 1


def test_unknown_height_error_names_feature():
    doc = collection(feature([square(100, 0, 20)], height=300), feature([square(0, 0, 20)]))
    with pytest.raises(GeodataError) as exc:
        obstacles(doc, unknown_height=UnknownHeight.ERROR)
    assert exc.value.feature_index == 1


def test_unknown_height_parse_lists_names():
    with pytest.raises(ConfigError) as exc:
        UnknownHeight.parse("maybe")
    assert "obstacle" in str(exc.value) and "ignore" in str(exc.value)


@pytest.mark.parametrize("kw", [{"alt_cap_m": 10.0, "vertical_margin_m": 20.0},
                                {"level_height_m": 0.0}, {"min_area_m2": -1.0},
                                {"alt_cap_m": float("nan")}])
def test_bad_parameters(kw):
    city = parse_feature_collection(collection(feature([square(0, 0, 20)], height=300)))
    args = {"frame": FRAME, "area_m": None, "alt_cap_m": CAP_M, "vertical_margin_m": MARGIN_M}
    args.update(kw)
    with pytest.raises(ConfigError):
        build_obstacles(city, **args)


def test_default_area_is_bbox_and_enu_scale():
    doc = collection(feature([square(0, 0, 100)], height=300),
                     feature([square(400, 300, 10)], height=20))
    om = obstacles(doc)
    assert om.area.bounds == pytest.approx((0, 0, 410, 310), abs=0.05)
    assert om.obstacles[0].area == pytest.approx(10_000, rel=1e-4)
    geo = om.to_geojson()
    assert geo["features"][0]["properties"]["height_m"] == 300.0
    lon, lat = geo["features"][0]["geometry"]["coordinates"][0][0]
    assert -87.64 < lon < -87.62 and 41.87 < lat < 41.89


@pytest.mark.parametrize("far_lon", [10.680257009931495, -20.0, 0.0, -150.0])
def test_footprint_that_folds_when_projected_gives_valid_obstacles(far_lon):
    """A vertex with a mistyped longitude: the ring is valid in lon/lat but folds in metres;
    the obstacles must still be valid polygons (found by the GeoJSON fuzz test, which failed
    with a GEOS TopologyException in the clip to the area)."""
    from gcs_planner.maps import build_obstacles, parse_feature_collection

    ring = [[far_lon, 41.88], [-87.63902292269606, 41.883584655606434],
            [-87.63902292269606, 41.885285634328156], [-87.64, 41.885285634328156],
            [-87.64, 41.883584655606434]]
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"height_m": 290.7},
         "geometry": {"type": "Polygon", "coordinates": [ring]}},
        {"type": "Feature", "properties": {"height_m": 250.0},
         "geometry": {"type": "Polygon", "coordinates": [[
             [-87.630, 41.880], [-87.629, 41.880], [-87.629, 41.881], [-87.630, 41.881],
             [-87.630, 41.880]]]}}]}
    try:
        city = parse_feature_collection(doc, path="typo.geojson")
    except GeodataError as exc:  # refusing the far vertex is fine too, if it says where
        assert "typo.geojson" in str(exc)
        return
    min_lon, min_lat, _, _ = city.bbox_lonlat
    try:
        om = build_obstacles(city, frame=LocalFrame(min_lat, min_lon), area_m=None,
                             alt_cap_m=182.88, vertical_margin_m=15.24)
    except GeodataError as exc:
        assert "typo.geojson" in str(exc)
        return
    assert om.obstacles and all(p.is_valid and not p.interiors for p in om.obstacles)
