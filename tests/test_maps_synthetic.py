"""Synthetic cities: seeded, sized by segments, valid disjoint obstacles, GeoJSON round trip."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from gcs_planner.errors import ConfigError
from gcs_planner.frames import LocalFrame
from gcs_planner.maps import build_obstacles, parse_feature_collection
from gcs_planner.maps.synthetic import synthetic_city, synthetic_city_geojson


@pytest.mark.parametrize("n", [50, 1_000, 10_000])
def test_segment_count_and_validity(n):
    om = synthetic_city(7, n_segments=n)
    assert n <= om.segment_count <= n + 5
    assert om.summary.segments == om.segment_count
    polys = np.asarray(om.obstacles, dtype=object)
    assert shapely.is_valid(polys).all()
    assert all(p.exterior.is_ccw and not p.interiors for p in om.obstacles)
    assert all(om.area.contains(p) for p in om.obstacles)
    assert all(h > om.cutoff_m for h in om.heights_m)
    # disjoint: the union's area equals the sum of areas
    assert shapely.unary_union(polys).area == pytest.approx(sum(p.area for p in polys), rel=1e-9)


def test_sixty_thousand_segments():
    om = synthetic_city(1, n_segments=60_000)
    assert 60_000 <= om.segment_count <= 60_005


def test_deterministic_per_seed():
    a = synthetic_city(3, n_segments=2_000)
    b = synthetic_city(3, n_segments=2_000)
    c = synthetic_city(4, n_segments=2_000)
    assert [p.wkb for p in a.obstacles] == [p.wkb for p in b.obstacles]
    assert a.heights_m == b.heights_m
    assert [p.wkb for p in a.obstacles] != [p.wkb for p in c.obstacles]


def test_shapes_include_rotated_and_l_shapes_and_varied_gaps():
    om = synthetic_city(11, n_segments=5_000)
    n_vertices = [len(p.exterior.coords) - 1 for p in om.obstacles]
    assert 6 in n_vertices  # L-shapes
    rotated = 0
    for p in om.obstacles:
        xy = np.asarray(p.exterior.coords)
        d = np.diff(xy, axis=0)
        if np.all(np.abs(d).min(axis=1) > 1e-6):
            rotated += 1
    assert rotated > 0.05 * len(om.obstacles)
    tree = shapely.STRtree(om.obstacles)
    pairs = tree.query(om.obstacles, predicate="dwithin", distance=60.0)
    gaps = shapely.distance(np.asarray(om.obstacles)[pairs[0]], np.asarray(om.obstacles)[pairs[1]])
    gaps = gaps[pairs[0] < pairs[1]]
    assert (gaps < 14.0).any() and ((gaps > 20) & (gaps < 42)).any()


def test_explicit_size_and_too_many_segments():
    om = synthetic_city(2, n_segments=400, width_m=1200.0, height_m=800.0)
    assert om.area.bounds == (0.0, 0.0, 1200.0, 800.0)
    with pytest.raises(ConfigError):
        synthetic_city(2, n_segments=60_001)
    with pytest.raises(ConfigError):
        synthetic_city(2, n_segments=5_000, width_m=300.0, height_m=300.0)
    with pytest.raises(ConfigError):
        synthetic_city(2, n_segments=0)


def test_geojson_round_trip_matches_obstacle_map():
    om = synthetic_city(5, n_segments=1_500)
    doc = synthetic_city_geojson(5, n_segments=1_500)
    city = parse_feature_collection(doc, path="synthetic")
    frame = LocalFrame(doc["origin_lat_deg"], doc["origin_lon_deg"])
    again = build_obstacles(city, frame=frame, area_m=om.area, alt_cap_m=om.alt_cap_m,
                            vertical_margin_m=om.alt_cap_m - om.cutoff_m)
    assert len(city.buildings) == om.summary.features_read
    assert again.summary.obstacles == len(om.obstacles)
    assert again.segment_count == om.segment_count
    assert sum(p.area for p in again.obstacles) == pytest.approx(
        sum(p.area for p in om.obstacles), rel=1e-6)
    a = shapely.unary_union(om.obstacles)
    b = shapely.unary_union(again.obstacles)
    assert a.symmetric_difference(b).area < 1e-3 * a.area
