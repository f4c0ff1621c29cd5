"""Coordinates in a projected CRS (issue 12): a ``crs`` member naming one, or positions far
outside lon/lat ranges, are refused with an error that names the CRS and how to convert."""

from __future__ import annotations

import json

import pytest

from gcs_planner.errors import GeodataError
from gcs_planner.maps import load_map, parse_feature_collection
from gcs_planner.service.cli import main

#: a NYC DoITT-like footprint in EPSG:2263 (NY State Plane Long Island, US survey feet)
NYC_FEET_RING = [[987_654.3, 201_234.5], [987_754.3, 201_234.5], [987_754.3, 201_334.5],
                 [987_654.3, 201_334.5], [987_654.3, 201_234.5]]


def _doc(ring, **top):
    return {"type": "FeatureCollection", **top, "features": [
        {"type": "Feature", "properties": {"height_roof": "120.5"},
         "geometry": {"type": "Polygon", "coordinates": [ring]}}]}


@pytest.mark.parametrize("name", ["urn:ogc:def:crs:EPSG::2263", "EPSG:2263"])
def test_a_crs_member_is_named_with_its_description_and_the_conversion(name):
    with pytest.raises(GeodataError) as info:
        parse_feature_collection(_doc(NYC_FEET_RING, crs={"type": "name",
                                                          "properties": {"name": name}}),
                                 path="nyc.geojson")
    msg = str(info.value)
    assert info.value.field == "crs"
    assert "EPSG:2263" in msg and "New York Long Island" in msg and "foot" in msg
    assert "ogr2ogr -t_srs EPSG:4326" in msg
    assert "\n" not in msg and not msg.endswith("...")


def test_an_unknown_crs_is_named_as_given():
    with pytest.raises(GeodataError, match="'my-local-grid'.*ogr2ogr -t_srs EPSG:4326"):
        parse_feature_collection(_doc(NYC_FEET_RING, crs={"type": "name", "properties": {
            "name": "my-local-grid"}}))


def test_projected_coordinates_without_a_crs_member_are_detected():
    with pytest.raises(GeodataError) as info:
        parse_feature_collection(_doc(NYC_FEET_RING), path="nyc.geojson")
    msg = str(info.value)
    assert info.value.feature_index == 0 and info.value.field == "geometry.coordinates"
    assert "[987654.3, 201234.5] is not lon/lat" in msg and "projected" in msg
    assert "EPSG:2263" in msg and "ogr2ogr -t_srs EPSG:4326" in msg and "-s_srs" in msg
    assert not msg.endswith("...")


def test_the_cli_gives_one_error_line_and_exit_3(tmp_path, capsys):
    p = tmp_path / "nyc.geojson"
    p.write_text(json.dumps(_doc(NYC_FEET_RING, crs={"type": "name", "properties": {
        "name": "urn:ogc:def:crs:EPSG::2263"}})))
    code = main(["map", "info", str(p)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1, err
    assert "EPSG:2263" in err[0] and "ogr2ogr" in err[0]
    with pytest.raises(GeodataError):
        load_map(p)


def test_swapped_lat_lon_in_the_file_gets_the_swap_hint():
    lat_lon = [[41.88, 120.0], [41.881, 120.0], [41.881, 120.1], [41.88, 120.0]]
    with pytest.raises(GeodataError, match=r"\[lon, lat\], is the file \[lat, lon\]"):
        parse_feature_collection(_doc(lat_lon))
