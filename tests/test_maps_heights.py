"""Every height source, the precedence order, and unreadable height values."""

from __future__ import annotations

import pytest

from gcs_planner.errors import GeodataError
from gcs_planner.maps import HeightSource, read_height


@pytest.mark.parametrize("props, metres, source", [
    ({"height": 167.6}, 167.6, HeightSource.HEIGHT),
    ({"height": 170}, 170.0, HeightSource.HEIGHT),
    ({"height": "167.6 m"}, 167.6, HeightSource.HEIGHT),
    ({"height": "167.6"}, 167.6, HeightSource.HEIGHT),
    ({"height": "550 ft"}, 167.64, HeightSource.HEIGHT),
    ({"height": "550ft"}, 167.64, HeightSource.HEIGHT),
    ({"height": "550'"}, 167.64, HeightSource.HEIGHT),
    ({"height_m": 200.5}, 200.5, HeightSource.HEIGHT_M),
    ({"height_m": "200.5"}, 200.5, HeightSource.HEIGHT_M),
    ({"height_ft": 1000}, 304.8, HeightSource.HEIGHT_FT),
    ({"height_roof_ft": 600}, 182.88, HeightSource.HEIGHT_ROOF_FT),
    ({"render_height": 45}, 45.0, HeightSource.RENDER_HEIGHT),
])
def test_direct_height_sources(props, metres, source):
    info = read_height(props)
    assert info.source is source
    assert info.resolve_m(4.0) == pytest.approx(metres)
    assert info.resolve_m(3.0) == pytest.approx(metres)  # level height does not matter


@pytest.mark.parametrize("key", ["building:levels", "levels", "stories", "floors"])
def test_storey_sources_scale_with_level_height(key):
    info = read_height({key: 42})
    assert info.source is HeightSource.LEVELS
    assert info.resolve_m(4.0) == pytest.approx(168.0)
    assert info.resolve_m(3.5) == pytest.approx(147.0)
    assert read_height({key: "10"}).resolve_m(4.0) == pytest.approx(40.0)


def test_precedence_order():
    full = {"height": 1.0, "height_m": 2.0, "height_ft": 10.0, "height_roof_ft": 20.0,
            "render_height": 5.0, "building:levels": 6, "levels": 7, "stories": 8, "floors": 9}
    expected = [(HeightSource.HEIGHT, 1.0), (HeightSource.HEIGHT_M, 2.0),
                (HeightSource.HEIGHT_FT, 3.048), (HeightSource.HEIGHT_ROOF_FT, 6.096),
                (HeightSource.RENDER_HEIGHT, 5.0), (HeightSource.LEVELS, 24.0),
                (HeightSource.LEVELS, 28.0), (HeightSource.LEVELS, 32.0),
                (HeightSource.LEVELS, 36.0)]
    props = dict(full)
    for (source, metres), key in zip(expected, list(full), strict=True):
        info = read_height(props)
        assert info.source is source, key
        assert info.resolve_m(4.0) == pytest.approx(metres), key
        del props[key]
    assert read_height(props).source is HeightSource.UNKNOWN


def test_null_values_fall_through_and_unknown():
    info = read_height({"height": None, "height_m": None, "levels": 3})
    assert info.source is HeightSource.LEVELS
    for props in (None, {}, {"name": "x"}, {"height": None}):
        info = read_height(props)
        assert info.source is HeightSource.UNKNOWN
        assert info.resolve_m(4.0) is None


@pytest.mark.parametrize("props, field", [
    ({"height": "tall"}, "properties.height"),
    ({"height": "12 parsecs"}, "properties.height"),
    ({"height": -5}, "properties.height"),
    ({"height": "-5 m"}, "properties.height"),
    ({"height": True}, "properties.height"),
    ({"height": [1]}, "properties.height"),
    ({"height_m": "abc"}, "properties.height_m"),
    ({"height_ft": float("inf")}, "properties.height_ft"),
    ({"height_roof_ft": {"v": 1}}, "properties.height_roof_ft"),
    ({"render_height": float("nan")}, "properties.render_height"),
    ({"building:levels": "ten"}, "properties.building:levels"),
    ({"levels": -1}, "properties.levels"),
    ({"stories": False}, "properties.stories"),
    ({"floors": "3;4"}, "properties.floors"),
])
def test_unreadable_height_names_field(props, field):
    with pytest.raises(GeodataError) as exc:
        read_height(props, index=7, path="city.geojson")
    assert exc.value.field == field
    assert exc.value.feature_index == 7
    assert "city.geojson" in str(exc.value) and "feature 7" in str(exc.value)
