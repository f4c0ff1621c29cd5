"""The loader's bulk paths (issue 12: a 60K-segment city loads faster) give what the
per-feature paths give: the same buildings, repairs and errors (file, feature index, field).

``gcs_planner.maps.bulkrings`` validates the plain one-ring polygons together, and
``gcs_planner.maps.fastjson`` decodes with orjson where that equals ``json.loads``; each test
runs the loader with and without them and compares."""

from __future__ import annotations

import json
import random

import pytest

import gcs_planner.maps.citymap as citymap
from gcs_planner.errors import GeodataError
from gcs_planner.maps import fastjson, load_map, parse_feature_collection
from gcs_planner.maps.bulkrings import plain_rings

SQ = [[-87.63, 41.88], [-87.629, 41.88], [-87.629, 41.881], [-87.63, 41.881], [-87.63, 41.88]]


def feat(coords, gtype="Polygon", props=None, **extra):
    return {"type": "Feature", "properties": props if props is not None else {"height": 200},
            "geometry": {"type": gtype, "coordinates": coords}, **extra}


#: rings that the bulk path must accept or leave to the per-feature path, each as the file has it
CASES = {
    "closed": feat([SQ]),
    "open": feat([SQ[:-1]]),
    "ints": feat([[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]]),
    "multi_of_one": feat([[SQ]], "MultiPolygon"),
    "multi_of_two": feat([[SQ], [[[x + 0.01, y] for x, y in SQ]]], "MultiPolygon"),
    "hole": feat([SQ, [[-87.6298, 41.8802], [-87.6292, 41.8802], [-87.6292, 41.8808],
                       [-87.6298, 41.8802]]]),
    "z": feat([[p + [10.0] for p in SQ]]),
    "bool": feat([[[True, 41.88]] + SQ[1:]]),
    "string": feat([[["-87.63", 41.88]] + SQ[1:]]),
    "tuple_len_1": feat([[[-87.63]] + SQ[1:]]),
    "lon_out_of_range": feat([[[-187.63, 41.88]] + SQ[1:]]),
    "lat_out_of_range": feat([[[-87.63, 91.0]] + SQ[1:]]),
    "huge_int": feat([[[10 ** 400, 41.88]] + SQ[1:]]),
    "big_int": feat([[[10 ** 30, 41.88]] + SQ[1:]]),
    "two_distinct": feat([[SQ[0], SQ[1], SQ[0], SQ[1], SQ[0]]]),
    "one_position": feat([[SQ[0]]]),
    "empty_ring": feat([[]]),
    "no_rings": feat([]),
    "bow_tie": feat([[SQ[0], SQ[2], SQ[1], SQ[3], SQ[0]]]),
    "collinear": feat([[SQ[0], SQ[1], [-87.628, 41.88], SQ[0]]]),
    "crs": feat([SQ], crs={"type": "name", "properties": {"name": "EPSG:2263"}}),
    "props_list": {"type": "Feature", "properties": [1],
                   "geometry": {"type": "Polygon", "coordinates": [SQ]}},
    "props_null": {"type": "Feature", "properties": None,
                   "geometry": {"type": "Polygon", "coordinates": [SQ]}},
    "point": feat([-87.63, 41.88], "Point"),
    "not_feature": {"type": "feature", "geometry": {"type": "Polygon", "coordinates": [SQ]}},
    "bad_height": feat([SQ], props={"height": "tall"}),
}


def _per_feature(monkeypatch):
    monkeypatch.setattr(citymap, "plain_rings", lambda features: {})


def _outcome(doc):
    try:
        city = parse_feature_collection(doc, path="t.geojson")
    except GeodataError as exc:
        return ("error", str(exc))
    return ("ok", city.repaired_count, dict(city.property_keys),
            [(b.index, b.footprint_lonlat.wkb, b.height, b.name, b.repaired)
             for b in city.buildings])


def _both(doc, monkeypatch):
    bulk = _outcome(doc)
    with monkeypatch.context() as m:
        _per_feature(m)
        one_by_one = _outcome(doc)
    return bulk, one_by_one


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_case_alone_and_among_good_ones(name, monkeypatch):
    for features in ([CASES[name]], [feat([SQ]), CASES[name], feat([SQ[:-1]])]):
        bulk, one_by_one = _both({"type": "FeatureCollection", "features": features},
                                 monkeypatch)
        assert bulk == one_by_one


def test_bulk_path_takes_the_plain_rings_only():
    names = sorted(set(CASES) - {"huge_int"})
    got = plain_rings([CASES[n] for n in names])
    taken = {names[k] for k in got}
    assert taken == {"closed", "open", "ints", "multi_of_one", "bow_tie", "collinear",
                     "bad_height", "props_null"}
    ring, xy, unclosed = got[names.index("open")]
    assert ring is CASES["open"]["geometry"]["coordinates"][0] and unclosed
    assert xy.tolist() == SQ  # closed with its first position again
    # an integer too large for a float: every feature is left to the per-feature path
    assert plain_rings([CASES["closed"], CASES["huge_int"]]) == {}


def test_error_order_is_the_files(monkeypatch):
    """The first bad feature is named, whichever path each one takes."""
    for bad in ("two_distinct", "bool", "lon_out_of_range", "not_feature", "bad_height"):
        features = [feat([SQ]) for _ in range(5)]
        features[3] = CASES[bad]
        features[1] = CASES["point"] if bad != "lon_out_of_range" else feat([SQ])
        bulk, one_by_one = _both({"type": "FeatureCollection", "features": features},
                                 monkeypatch)
        assert bulk == one_by_one and bulk[0] == "error"


def test_random_mixed_maps(monkeypatch):
    rng = random.Random(12)
    names = sorted(CASES)
    good = ["closed", "open", "ints", "multi_of_one", "bow_tie", "props_null", "hole",
            "multi_of_two", "z"]
    for _ in range(40):
        pool = good if rng.random() < 0.5 else names
        features = []
        for _k in range(rng.randint(1, 12)):
            f = json.loads(json.dumps(CASES[rng.choice(pool)], default=str))
            if f.get("geometry") and isinstance(f["geometry"].get("coordinates"), list):
                dx = rng.uniform(-0.01, 0.01)
                f = json.loads(json.dumps(f).replace("-87.63", f"{-87.63 + dx:.6f}"))
            features.append(f)
        bulk, one_by_one = _both({"type": "FeatureCollection", "features": features},
                                 monkeypatch)
        assert bulk == one_by_one


# ---------------------------------------------------------------------------- fastjson
@pytest.mark.parametrize("text", [
    '{"type": "FeatureCollection", "features": []}',
    '\ufeff{"a": [1, -0, -0.0, 1E2, 0.1, 1e-7, "x\\u00e9\\n"], "a": {"b": null}}',
    '[9999999999999999999, -9223372036854775808, 9007199254740993]',
])
def test_fastjson_decodes_as_json_does(text):
    raw = text.encode("utf-8")
    got = fastjson.decode(raw)
    assert got is not fastjson.FALLBACK
    want = json.loads(raw.decode("utf-8-sig"))
    assert got == want and json.dumps(got) == json.dumps(want)


@pytest.mark.parametrize("raw", [
    b'[123456789012345678901234567890]',  # beyond 64 bits: json keeps the int
    b'[1.00000000000000000000001]',       # 20 digits in a row: left to json (same value)
    b'[NaN]', b'[Infinity]', b'[1e400]', b'["\\ud800"]', b'{"a": 1,}', b'\xff\xfe[]', b'',
])
def test_fastjson_leaves_the_rest_to_json(raw):
    assert fastjson.decode(raw) is fastjson.FALLBACK


@pytest.mark.parametrize("raw", [
    b'{"type": "FeatureCollection", "features": [}', b'\xff\xfe[]', b'[NaN]',
    b'{"type": "FeatureCollection",\n "features": [1e400]}', b'', b'\xef\xbb\xbf[1,]',
    b'{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": '
    b'{"height": -123456789012345678901234567890}, "geometry": {"type": "Polygon", '
    b'"coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}]}',
])
def test_load_map_errors_unchanged(raw, tmp_path, monkeypatch):
    path = tmp_path / "m.geojson"
    path.write_bytes(raw)
    with pytest.raises(GeodataError) as fast:
        load_map(path)
    monkeypatch.setattr(fastjson, "decode", lambda raw: fastjson.FALLBACK)
    with pytest.raises(GeodataError) as slow:
        load_map(path)
    assert str(fast.value) == str(slow.value)


def test_load_map_same_city_both_decoders(tmp_path, monkeypatch):
    doc = {"type": "FeatureCollection", "name": "t", "features": [
        feat([SQ]), feat([SQ[:-1]], props={"height": "245 m", "name": "A"}),
        feat([[SQ]], "MultiPolygon", props={"building:levels": 3})]}
    path = tmp_path / "m.geojson"
    path.write_text(json.dumps(doc))
    a = load_map(path)
    monkeypatch.setattr(fastjson, "decode", lambda raw: fastjson.FALLBACK)
    b = load_map(path)
    assert [(x.footprint_lonlat.wkb, x.height, x.name, x.repaired) for x in a.buildings] == \
        [(x.footprint_lonlat.wkb, x.height, x.name, x.repaired) for x in b.buildings]
    assert (a.name, a.repaired_count, a.property_keys) == (b.name, b.repaired_count,
                                                          b.property_keys)
