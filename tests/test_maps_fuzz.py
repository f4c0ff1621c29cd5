"""Hypothesis: malformed GeoJSON documents give GeodataError or a clean result, nothing else."""

from __future__ import annotations

import json
import os
import tempfile

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.errors import GeodataError
from gcs_planner.frames import LocalFrame
from gcs_planner.maps import ObstacleMap, build_obstacles, load_map, parse_feature_collection

finite = st.floats(min_value=-200, max_value=200, allow_nan=False)
near = st.tuples(st.floats(-87.64, -87.62), st.floats(41.87, 41.89))
weird_number = st.one_of(finite, st.floats(), st.integers(-10**6, 10**6), st.just(1e308))
json_leaf = st.one_of(st.none(), st.booleans(), weird_number, st.text(max_size=8))
json_any = st.recursive(json_leaf, lambda c: st.one_of(st.lists(c, max_size=4),
                                                        st.dictionaries(st.text(max_size=6),
                                                                        c, max_size=4)),
                        max_leaves=12)

position = st.one_of(
    near.map(list),
    st.lists(weird_number, min_size=0, max_size=4),
    json_leaf,
)
good_ring = st.lists(near.map(list), min_size=3, max_size=7).map(lambda r: r + [r[0]])
ring = st.one_of(
    good_ring, good_ring, good_ring,                                            # closed
    st.lists(near.map(list), min_size=0, max_size=6),                           # maybe open
    st.lists(position, max_size=6),
    json_any,
)
polygon = st.one_of(st.lists(good_ring, min_size=1, max_size=2),
                    st.lists(ring, min_size=1, max_size=3),
                    st.lists(ring, min_size=1, max_size=3), st.lists(ring, max_size=3), json_any)
polygon_geometry = st.fixed_dictionaries({"type": st.just("Polygon"), "coordinates": polygon})
geometry = st.one_of(
    polygon_geometry, polygon_geometry, polygon_geometry,
    st.fixed_dictionaries({"type": st.just("MultiPolygon"),
                           "coordinates": st.one_of(st.lists(polygon, max_size=3), json_any)}),
    st.fixed_dictionaries({"type": st.sampled_from(["Point", "LineString", "polygon", "", None]),
                           "coordinates": json_any}),
    json_any,
)
height_value = st.one_of(weird_number, st.text(max_size=8),
                         st.sampled_from(["550 ft", "167.6 m", "550'", "12 parsecs", "-3 m"]),
                         st.none(), st.booleans())
properties = st.one_of(
    st.dictionaries(st.sampled_from(["height_m", "levels"]), st.floats(0, 400), max_size=1),
    st.dictionaries(st.sampled_from(["height_m", "levels"]), st.floats(0, 400), max_size=1),
    st.dictionaries(st.sampled_from(["height", "height_m", "height_ft", "height_roof_ft",
                                     "render_height", "building:levels", "levels", "stories",
                                     "floors", "name"]), height_value, max_size=4),
    json_any,
)
good_feature = st.fixed_dictionaries({"type": st.just("Feature"), "geometry": geometry,
                                     "properties": properties})
feature = st.one_of(
    good_feature, good_feature, good_feature, good_feature, good_feature, good_feature,
    st.fixed_dictionaries({"type": st.sampled_from(["Feature", "feature", "Polygon"]),
                           "geometry": geometry}),
    json_any,
)
crs = st.one_of(
    st.just({"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}}),
    st.just({"type": "name", "properties": {"name": "EPSG:3857"}}),
    json_any,
)
collection = st.fixed_dictionaries({"type": st.just("FeatureCollection"),
                                   "features": st.lists(feature, min_size=1, max_size=5)},
                                  optional={"crs": crs})
document = st.one_of(
    collection, collection, collection, collection, collection, collection,
    st.fixed_dictionaries({"type": st.sampled_from(["FeatureCollection", "Feature", 3]),
                           "features": json_any}),
    json_any,
)


MUTATIONS = (
    "geometry_type", "drop_coordinates", "coordinate_leaf", "drop_last_position",
    "out_of_range", "bowtie", "duplicate_point", "height_leaf", "properties_leaf",
    "feature_type", "crs", "collection_type", "features_leaf", "empty_ring", "extra_nesting",
    "hole", "truncate_ring", "multipolygon",
)


def _mutate(doc: dict, kind: str, k: int, leaf) -> dict:
    feats = doc["features"]
    f = feats[k % len(feats)]
    geom = f.get("geometry") if isinstance(f, dict) else None
    coords = geom.get("coordinates") if isinstance(geom, dict) else None
    ring = coords[0] if isinstance(coords, list) and coords and isinstance(coords[0], list) \
        else None
    if kind == "geometry_type" and isinstance(geom, dict):
        geom["type"] = leaf if k % 2 else ["Point", "MultiPolygon", "LineString"][k % 3]
    elif kind == "drop_coordinates" and isinstance(geom, dict):
        geom.pop("coordinates", None)
    elif kind == "coordinate_leaf" and ring:
        ring[k % len(ring)] = leaf if k % 2 else [leaf, 41.88]
    elif kind == "drop_last_position" and ring:
        ring.pop()
    elif kind == "out_of_range" and ring and isinstance(ring[0], list) and ring[0]:
        ring[k % len(ring)] = [200.0 + k, 95.0] if k % 2 else [-87.63, -91.0]
    elif kind == "bowtie" and ring and len(ring) >= 4:
        ring[1], ring[2] = ring[2], ring[1]
    elif kind == "duplicate_point" and ring:
        ring.insert(1, ring[1] if len(ring) > 1 else ring[0])
    elif kind == "height_leaf" and isinstance(f, dict) and isinstance(f.get("properties"), dict):
        f["properties"][["height", "height_m", "levels", "floors", "height_ft"][k % 5]] = leaf
    elif kind == "properties_leaf" and isinstance(f, dict):
        f["properties"] = leaf
    elif kind == "feature_type" and isinstance(f, dict):
        f["type"] = leaf
    elif kind == "crs":
        doc["crs"] = {"type": "name", "properties": {"name": [
            "EPSG:3857", "EPSG:4326", "CRS84", leaf][k % 4]}}
    elif kind == "collection_type":
        doc["type"] = leaf
    elif kind == "features_leaf":
        doc["features"] = leaf
    elif kind == "empty_ring" and isinstance(coords, list):
        coords.append([])
    elif kind == "extra_nesting" and isinstance(geom, dict):
        geom["coordinates"] = [coords]
    elif kind == "hole" and ring:
        coords.append([list(p) if isinstance(p, list) else p for p in ring])
    elif kind == "truncate_ring" and ring:
        del ring[2:]
    elif kind == "multipolygon" and isinstance(geom, dict):
        geom["type"] = "MultiPolygon"
        if k % 2:
            geom["coordinates"] = [coords, coords]
    return doc


@st.composite
def mutated_document(draw) -> dict:
    n = draw(st.integers(1, 4))
    feats = []
    for i in range(n):
        x0 = -87.64 + 0.004 * i
        y0 = draw(st.floats(41.870, 41.889))
        w = draw(st.floats(1e-6, 0.002))
        h = draw(st.floats(1e-6, 0.002))
        ring = [[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h], [x0, y0]]
        feats.append({"type": "Feature", "properties": {"height_m": draw(st.floats(0, 400))},
                      "geometry": {"type": "Polygon", "coordinates": [ring]}})
    doc = {"type": "FeatureCollection", "features": feats}
    for kind, k, leaf in draw(st.lists(st.tuples(st.sampled_from(MUTATIONS), st.integers(0, 9),
                                                 json_leaf), max_size=3)):
        if isinstance(doc.get("features"), list) and doc["features"]:
            doc = _mutate(doc, kind, k, leaf)
    return doc


def _check(doc) -> None:
    try:
        city = parse_feature_collection(doc, path="fuzz.geojson")
        if not city.buildings:
            return
        min_lon, min_lat, _, _ = city.bbox_lonlat
        om = build_obstacles(city, frame=LocalFrame(min_lat, min_lon), area_m=None,
                             alt_cap_m=182.88, vertical_margin_m=15.24)
        assert isinstance(om, ObstacleMap)
        assert all(p.is_valid and not p.interiors for p in om.obstacles)
    except GeodataError as exc:
        assert str(exc)


@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(mutated_document())
def test_mutated_documents_raise_only_geodata_error(doc):
    _check(doc)


@settings(max_examples=600, deadline=None, suppress_health_check=list(HealthCheck))
@given(document)
def test_generated_documents_raise_only_geodata_error(doc):
    _check(doc)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.one_of(document.map(lambda d: json.dumps(d).encode()), st.binary(max_size=200)),
       st.integers(0, 400), st.binary(max_size=3))
def test_corrupted_files_raise_only_geodata_error(raw, cut, junk):
    data = raw[:cut] + junk + raw[cut:] if cut % 3 == 0 else raw[:cut]
    fd, name = tempfile.mkstemp(suffix=".geojson")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        try:
            city = load_map(name)
        except GeodataError as exc:
            assert name in str(exc)
            return
        assert city.features_read == len(city.buildings)
    finally:
        os.unlink(name)
