"""Heights the user's data actually has: known schemas (DoITT, OSM, Overture, render_height),
OSM strings, --height-field, --unknown-height, and the warning naming the file's keys."""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

from gcs_planner.errors import ConfigError
from gcs_planner.maps import HeightSource, build_obstacles, load_map, read_height
from gcs_planner.maps.heights import HeightField
from gcs_planner.maps.synthetic import generate_city, synthetic_city_geojson
from gcs_planner.units import M_PER_FT


@pytest.mark.parametrize("props, metres, source", [
    ({"height_roof": "650.5"}, 650.5 * M_PER_FT, HeightSource.HEIGHT_ROOF),  # DoITT strings
    ({"heightroof": 420}, 420 * M_PER_FT, HeightSource.HEIGHT_ROOF),
    ({"height_roof": "650.5", "ground_elevation": "35"}, 650.5 * M_PER_FT,
     HeightSource.HEIGHT_ROOF),
    ({"height": "245"}, 245.0, HeightSource.HEIGHT),  # OSM: metres by default
    ({"height": "245 m"}, 245.0, HeightSource.HEIGHT),
    ({"height": "800 ft"}, 800 * M_PER_FT, HeightSource.HEIGHT),
    ({"height": "800'"}, 800 * M_PER_FT, HeightSource.HEIGHT),
    ({"height": "12'6\""}, 12.5 * M_PER_FT, HeightSource.HEIGHT),
    ({"render_height_m": 33}, 33.0, HeightSource.RENDER_HEIGHT_M),
    ({"num_floors": 10}, 40.0, HeightSource.LEVELS),  # Overture
    ({"building:levels": "10", "roof:height": "3 m"}, 43.0, HeightSource.LEVELS),
    ({"num_floors": 10, "roof_height": 2.5}, 42.5, HeightSource.LEVELS),
])
def test_known_schemas(props, metres, source):
    info = read_height(props)
    assert info.source is source
    assert info.resolve_m(4.0) == pytest.approx(metres)


def test_height_field_precedence_and_units():
    props = {"ref_height_m": "310", "height_m_est": 20.0, "levels": 5, "h_ft": "1000"}
    fields = (HeightField.parse("ref_height_m"), HeightField.parse("height_m_est"))
    assert read_height(props, fields=fields).height_m == 310.0
    assert read_height({"height_m_est": 20.0, "levels": 5}, fields=fields).height_m == 20.0
    # the user's field wins over the known schemas
    assert read_height({"height_m_est": 20.0, "height": 300}, fields=fields).height_m == 20.0
    ft = (HeightField.parse("h_ft:ft"),)
    assert read_height(props, fields=ft).height_m == pytest.approx(304.8)
    assert HeightField.parse("building:height") == HeightField("building:height", 1.0)
    with pytest.raises(ConfigError):
        HeightField.parse("")


def _write(tmp_path, doc):
    p = tmp_path / "city.geojson"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize("style", ["height_m", "osm", "doitt"])
def test_synthetic_city_in_each_convention_gives_the_same_obstacles(tmp_path, style):
    city = generate_city(4, n_segments=400)
    doc = synthetic_city_geojson(4, n_segments=400, properties=style)
    cm = load_map(_write(tmp_path, doc))
    assert cm.unknown_height_count == 0
    om = build_obstacles(cm, frame=city.frame, area_m=city.area, alt_cap_m=city.alt_cap_m,
                         vertical_margin_m=0.0 + (city.alt_cap_m - city.cutoff_m))
    assert om.summary.obstacles_before_merge == int(city.is_obstacle.sum())
    got = np.sort(np.asarray(om.heights_m))
    want = np.sort(city.heights_m[city.is_obstacle])
    assert np.allclose(got, want, atol=0.05)  # feet strings are rounded to 0.1 ft


def test_no_heights_warns_loudly_naming_the_keys(tmp_path, caplog):
    doc = synthetic_city_geojson(5, n_segments=200, properties="none")
    for f in doc["features"]:
        f["properties"]["height_roof_m"] = "n/a"  # a key the file has that we do not read
    cm = load_map(_write(tmp_path, doc))
    report = cm.height_report()
    assert report.startswith(f"WARNING: {len(cm.buildings)} of {len(cm.buildings)} buildings")
    assert "building (" in report and "height_roof_m (" in report and "--height-field" in report
    # at plan time the pipeline logs it
    from gcs_planner.frames import GeoPoint
    from gcs_planner.service.pipeline import PlanContext
    from gcs_planner.service.request import PlanRequest, Position

    c = generate_city(5, n_segments=200)
    lat, lon, _ = c.frame.enu_to_geodetic(np.array([5.0, 30.0]), np.array([5.0, 30.0]))
    req = PlanRequest(map_path=tmp_path / "city.geojson",
                      start=Position(geo=GeoPoint(float(lat[0]), float(lon[0]))),
                      goal=Position(geo=GeoPoint(float(lat[1]), float(lon[1]))),
                      unknown_height="ignore")
    with caplog.at_level(logging.WARNING):
        ctx = PlanContext.load(req)
    assert any("no readable height" in r.getMessage() for r in caplog.records)
    assert ctx.obstacle_map.summary.unknown_height_ignored == len(cm.buildings)
    assert len(ctx.obstacle_map.obstacles) == 0


def test_unknown_height_value(tmp_path):
    doc = synthetic_city_geojson(6, n_segments=200, properties="none")
    cm = load_map(_write(tmp_path, doc))
    c = generate_city(6, n_segments=200)
    kw = dict(frame=c.frame, area_m=c.area, alt_cap_m=c.alt_cap_m,
              vertical_margin_m=c.alt_cap_m - c.cutoff_m)
    low = build_obstacles(cm, unknown_height=30.0, **kw)
    assert low.obstacles == () and low.summary.unknown_height_ignored == len(cm.buildings)
    tall = build_obstacles(cm, unknown_height=400.0, **kw)
    assert tall.summary.obstacles_before_merge == len(cm.buildings)
    assert all(math.isclose(h, 400.0) for h in tall.heights_m)
    with pytest.raises(ConfigError):
        build_obstacles(cm, unknown_height=-3.0, **kw)


def test_cli_flags(tmp_path):
    import argparse

    from gcs_planner.service.cmd_plan import add_plan_options, request_from_args

    p = argparse.ArgumentParser()
    add_plan_options(p)
    args = p.parse_args(["--preset", "chicago-paper", "--height-field", "ref_height_m",
                         "--height-field", "height_roof:ft", "--unknown-height", "30m"])
    req = request_from_args(args)
    assert req.height_fields == (HeightField("ref_height_m", 1.0),
                                 HeightField("height_roof", M_PER_FT))
    assert req.unknown_height == 30.0
    args = p.parse_args(["--preset", "chicago-paper", "--unknown-height", "ignore"])
    assert request_from_args(args).unknown_height == "ignore"
    with pytest.raises(ConfigError):
        request_from_args(p.parse_args(["--preset", "chicago-paper", "--unknown-height",
                                        "maybe"]))
