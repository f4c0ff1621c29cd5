"""The embedded Chicago map and the paper preset: facts the planners rely on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from gcs_planner.maps import chicago_paper_obstacles, default_geodata_dir, load_map
from gcs_planner.presets import CHICAGO_PAPER, PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M

GEOJSON = default_geodata_dir() / "chicago_loop.geojson"


@pytest.fixture(scope="module")
def om():
    return chicago_paper_obstacles()


def test_every_feature_has_name_height_source():
    doc = json.loads(GEOJSON.read_text())
    assert doc["type"] == "FeatureCollection" and len(doc["features"]) >= 100
    for f in doc["features"]:
        p = f["properties"]
        assert isinstance(p["name"], str) and p["name"]
        assert 115.0 <= p["height_m"] <= 450.0
        assert isinstance(p["source"], str) and len(p["source"]) > 20
        assert f["geometry"]["type"] == "Polygon"
        assert len(f["geometry"]["coordinates"][0]) <= 40  # approximate shapes, not raw rings
    names = {f["properties"]["name"] for f in doc["features"]}
    for tower in ("Willis Tower", "Franklin Center", "110 North Wacker", "Chase Tower",
                  "Aon Center", "Trump International Hotel and Tower", "St. Regis Chicago"):
        assert tower in names


def test_willis_tower_footprint_is_about_right():
    city = load_map(GEOJSON)
    willis = next(b for b in city.buildings if b.name == "Willis Tower")
    assert willis.height.height_m == 442.0
    c = willis.footprint_lonlat.centroid
    assert abs(c.y - 41.8789) < 0.0003 and abs(c.x - -87.6359) < 0.0004
    from gcs_planner.frames import LocalFrame
    from gcs_planner.maps import to_enu
    area = to_enu(willis.footprint_lonlat, LocalFrame(c.y, c.x)).area
    assert 4000 < area < 6500  # ~69 m square plus the plaza edge


def test_preset_area_and_counts(om):
    assert om.area.bounds == pytest.approx((0, 0, 1706.88, 853.44))
    assert om.cutoff_m == pytest.approx(167.64)
    assert len(om.obstacles) >= 10
    assert om.summary.obstacles_before_merge >= 10


def test_start_goal_clear_and_line_blocked(om):
    union = shapely.unary_union(om.obstacles)
    start, goal = Point(CHICAGO_PAPER.start_xy_m), Point(CHICAGO_PAPER.goal_xy_m)
    assert union.distance(start) >= 21.0
    assert union.distance(goal) >= 21.0
    line = LineString([CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m])
    assert line.intersects(union)
    assert sum(p.intersects(line) for p in om.obstacles) >= 3


@pytest.mark.parametrize("radius_m", [PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M])
def test_both_paper_radii_connect_start_and_goal(om, radius_m):
    blocked = shapely.unary_union([p.buffer(radius_m) for p in om.obstacles])
    free = om.area.buffer(-radius_m).difference(blocked)
    parts = getattr(free, "geoms", [free])
    start, goal = Point(CHICAGO_PAPER.start_xy_m), Point(CHICAGO_PAPER.goal_xy_m)
    home = [p for p in parts if p.contains(start)]
    assert len(home) == 1 and home[0].contains(goal)


def test_gaps_narrow_for_big_radius_wide_for_small(om):
    polys = np.asarray(om.obstacles, dtype=object)
    i, j = np.triu_indices(len(polys), 1)
    gaps = shapely.distance(polys[i], polys[j])
    assert ((gaps > 2 * PAPER_RADIUS_MIN_SPEED_M) & (gaps < 2 * PAPER_RADIUS_MAX_SPEED_M)).sum() >= 5
    assert (gaps > 2 * PAPER_RADIUS_MAX_SPEED_M).any()


def test_small_radius_has_a_channel_the_big_one_lacks(om):
    """Free space at R = 6.99 m is connected where R = 20.96 m is not, near the straight line."""
    small = shapely.unary_union([p.buffer(PAPER_RADIUS_MIN_SPEED_M) for p in om.obstacles])
    big = shapely.unary_union([p.buffer(PAPER_RADIUS_MAX_SPEED_M) for p in om.obstacles])
    corridor = LineString([CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m]).buffer(120.0)
    assert corridor.difference(small).area > corridor.difference(big).area * 1.05


def test_readme_documents_origin():
    text = (Path(__file__).resolve().parents[1] / "geodata" / "README.md").read_text()
    assert f"{CHICAGO_PAPER.origin_lat_deg:.5f}" in text
    assert f"{CHICAGO_PAPER.origin_lon_deg:.5f}" in text
