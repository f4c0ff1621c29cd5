"""The operator page's server side in-process: login codes, public vs token routes, the city
layers, the route profile (buildings under and beside a route), pre-flight checks, replay and
the basemap (FastAPI TestClient; the browser tests are in test_web_browser.py)."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from gcs_planner.errors import ConfigError
from gcs_planner.frames import LocalFrame
from gcs_planner.service.daemon.app import create_app
from gcs_planner.service.daemon.auth import load_or_create_token
from gcs_planner.service.daemon.core import Daemon
from gcs_planner.service.daemon.settings import DaemonSettings
from gcs_planner.service.daemon.web import install_web
from gcs_planner.service.daemon.web.basemap import parse_basemap
from gcs_planner.service.daemon.web.login import LoginCodes
from gcs_planner.service.daemon.web.mapdata import CityLayers, route_of_geojson

FRAME = LocalFrame(41.0, -87.0)


def square(x0: float, y0: float, w: float, h: float) -> list[list[float]]:
    xs = np.array([x0, x0 + w, x0 + w, x0, x0])
    ys = np.array([y0, y0, y0 + h, y0 + h, y0])
    lat, lon, _ = FRAME.enu_to_geodetic(xs, ys)
    return [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]


def lonlat(x: float, y: float) -> tuple[float, float]:
    lat, lon, _ = FRAME.enu_to_geodetic(x, y)
    return float(lon), float(lat)


@pytest.fixture()
def city_file(tmp_path: Path) -> Path:
    """Under the route y = 0: A (40 m, x 100..140); beside it, 15 m north: B (120 m,
    x 200..240); far (100 m south): C (300 m, an obstacle above any cap); D (unknown height)
    10 m south of the route at x 300..320; a corner building E so the map spans the area."""
    feats = [
        ("A", square(100, -20, 40, 40), {"height_m": 40}),
        ("B", square(200, 15, 40, 20), {"height_m": 120}),
        ("C", square(150, -140, 40, 40), {"height_m": 300}),
        ("D", square(300, -30, 20, 20), {}),
        ("E", square(-60, -200, 10, 10), {"height_m": 10}),
        ("F", square(600, 200, 10, 10), {"height_m": 10}),
    ]
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": n, **props},
         "geometry": {"type": "Polygon", "coordinates": [ring]}} for n, ring, props in feats]}
    p = tmp_path / "city.geojson"
    p.write_text(json.dumps(doc))
    return p


def test_login_codes_are_single_use_and_expire() -> None:
    codes = LoginCodes()
    a, b = codes.new_code(), codes.new_code()
    assert a != b and len(a) >= 24
    assert not codes.redeem("") and not codes.redeem(a[:-1]) and not codes.redeem(None)
    assert codes.redeem(a)
    assert not codes.redeem(a), "a code works once"
    assert codes.redeem(b)
    short = LoginCodes(lifetime_s=0.05)
    c = short.new_code()
    time.sleep(0.1)
    assert not short.redeem(c), "an expired code is refused"
    url = codes.url("0.0.0.0", 8765)
    assert url.startswith("http://127.0.0.1:8765/#code=")
    assert codes.url("::1", 1).startswith("http://[::1]:1/#code=")
    with pytest.raises(ValueError, match="lifetime_s"):
        LoginCodes(lifetime_s=0)


def test_city_layers_colour_data_and_obstacles(city_file: Path) -> None:
    layers = CityLayers(str(city_file), None)
    doc = layers.to_json()
    by_name = {f["properties"]["name"]: f["properties"] for f in doc["buildings"]["features"]}
    assert by_name["A"]["height_m"] == 40 and not by_name["A"]["obstacle"]
    assert by_name["C"]["height_m"] == 300 and by_name["C"]["obstacle"]
    assert by_name["D"]["height_m"] is None and by_name["D"]["obstacle"], "unknown = obstacle"
    assert doc["max_height_m"] == 300
    assert doc["alt_cap_m"] == pytest.approx(182.88)
    # the obstacle outlines are the merged obstacles of the planner (C and D here)
    assert len(doc["obstacles"]["features"]) == 2
    assert doc["area"]["type"] == "Polygon"


def test_route_profile_under_and_beside(city_file: Path) -> None:
    layers = CityLayers(str(city_file), None)
    route = [lonlat(0.0, 0.0), lonlat(250.0, 0.0), lonlat(400.0, 0.0)]
    prof = layers.route_profile(route, cruise_alt_m=150.0, step_m=5.0, beside_m=30.0)
    d = np.array(prof["distance_m"])
    assert prof["length_m"] == pytest.approx(400.0, abs=0.5)
    assert d[0] == 0 and d[-1] == pytest.approx(prof["length_m"])
    under = {round(x): u for x, u in zip(d, prof["under_m"], strict=True)}
    beside = {round(x): u for x, u in zip(d, prof["beside_max_m"], strict=True)}
    assert under[120] == 40 and under[50] is None and under[220] is None
    assert beside[220] == 120, "B is 15 m north of the path"
    assert beside[120] == 40, "the building under the path is also within the strip"
    assert beside[50] is None
    # D's height is unknown: counted as reaching the cap (the planner treats it as an obstacle)
    assert beside[310] == pytest.approx(182.88)
    assert 300 not in [v for v in prof["under_m"] + prof["beside_max_m"] if v is not None]
    assert prof["min_clearance_over_buildings_m"] == pytest.approx(110.0)
    narrow = layers.route_profile(route, cruise_alt_m=150.0, beside_m=10.0)
    assert 120 not in narrow["beside_max_m"], "B is outside a 10 m strip"
    with pytest.raises(ConfigError, match="at least 2"):
        layers.route_profile(route[:1], cruise_alt_m=150.0)
    with pytest.raises(ConfigError, match="step_m"):
        layers.route_profile(route, cruise_alt_m=150.0, step_m=0)


def test_route_of_geojson_prefers_optimal() -> None:
    line = {"type": "LineString", "coordinates": [[1, 2], [3, 4]]}
    doc = {"features": [{"geometry": line, "properties": {"kind": "seed"}},
                        {"geometry": {**line, "coordinates": [[5, 6], [7, 8]]},
                         "properties": {"kind": "optimal"}}]}
    assert route_of_geojson(doc) == ("optimal", [(5.0, 6.0), (7.0, 8.0)])
    assert route_of_geojson({"features": doc["features"][:1]})[0] == "seed"
    with pytest.raises(ConfigError, match="no optimal or seed"):
        route_of_geojson({"features": []})


# --------------------------------------------------------------------------- the app
def standin_init(map_path: str, preset: str | None) -> dict:
    return {}


def standin_run(context: dict, request: dict, out_dir: Path, progress) -> dict:
    """A verified 'plan' along y = 0 with the files the page reads."""
    progress({"stage": "seed", "fraction": 0.5, "message": "stand-in"})
    coords = [list(lonlat(0, 0)), list(lonlat(250, 0)), list(lonlat(400, 0))]
    (out_dir / "path.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "optimal"},
         "geometry": {"type": "LineString", "coordinates": coords}}]}))
    lon, lat = coords[0]
    plan_json = {"status": "ok", "method": "optimal", "cruise_alt_rel_home_m": 150.0,
                 "start": {"lat_deg": lat, "lon_deg": lon}, "mission": {"items": 3},
                 "optimal": {"verified": True}}
    (out_dir / "plan.json").write_text(json.dumps(plan_json))
    return {"status": "ok", "verified": True, "plan_json": plan_json,
            "files": ["plan.json", "path.geojson"]}


@pytest.fixture()
def web_api(tmp_path: Path, city_file: Path):
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    token, _ = load_or_create_token(data_dir)
    settings = DaemonSettings(map_path=city_file, data_dir=data_dir, workers=1)
    daemon = Daemon(settings, init_fn=standin_init, run_fn=standin_run, check_endpoints=False)
    app = create_app(daemon, token)
    web = install_web(app, daemon, token)
    with TestClient(app) as client:
        yield client, web, token, daemon


def test_page_is_public_api_needs_token_and_codes_work_once(web_api) -> None:
    client, web, token, _ = web_api
    r = client.get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    assert "default-src 'self'" in r.headers["content-security-policy"]
    assert r.headers["x-frame-options"] == "DENY"
    assert token not in r.text
    for path in ("/ui/app.js", "/ui/view3d.js", "/ui/vendor/leaflet-1.9.4/leaflet.js",
                 "/ui/vendor/leaflet-1.9.4/leaflet.css"):
        assert client.get(path).status_code == 200, path
    r = client.get("/ui/../api-token")
    assert r.status_code in (401, 404) and token not in r.text
    for path in ("/v1/map", "/v1/ui/config", "/v1/stream", "/v1/tlogs", "/v1/plans/p-x/profile",
                 "/v1/basemap/1/0/0"):
        assert client.get(path).status_code == 401, path
    assert client.post("/v1/replay", content=b"x").status_code == 401
    code = web.codes.new_code()
    assert client.post("/ui/session", json={"code": "nope"}).status_code == 403
    r = client.post("/ui/session", json={"code": code})
    assert r.status_code == 200 and r.json() == {"token": token}
    assert r.headers["cache-control"] == "no-store"
    assert client.post("/ui/session", json={"code": code}).status_code == 403
    assert client.post("/ui/session", content=b"{bad").status_code in (403, 422)
    auth = {"Authorization": f"Bearer {token}"}
    cfg = client.get("/v1/ui/config", headers=auth).json()
    assert cfg["methods"] == ["optimal", "seed"] and cfg["basemap"] is None
    city = client.get("/v1/map", headers=auth).json()
    assert len(city["buildings"]["features"]) == 6


def wait_done(client, plan_id, auth) -> dict:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        body = client.get(f"/v1/plans/{plan_id}", headers=auth).json()
        if body["state"] in ("done", "failed"):
            return body
        time.sleep(0.05)
    raise AssertionError(f"plan {plan_id} did not finish in 60 s")


def test_profile_preflight_and_replay_endpoints(web_api, shared_dir: Path) -> None:
    client, _web, token, _ = web_api
    auth = {"Authorization": f"Bearer {token}"}
    r = client.post("/v1/plans", headers=auth, json={"start": "1m,1m", "goal": "300m,1m"})
    assert r.status_code == 202, r.text
    plan_id = r.json()["id"]
    assert wait_done(client, plan_id, auth)["state"] == "done"
    prof = client.get(f"/v1/plans/{plan_id}/profile", headers=auth).json()
    assert prof["route"] == "optimal" and prof["cruise_alt_m"] == 150.0
    assert max(v for v in prof["under_m"] if v is not None) == 40
    assert max(v for v in prof["beside_max_m"] if v is not None) == pytest.approx(182.88)
    assert client.get(f"/v1/plans/{plan_id}/profile?step_m=0", headers=auth).status_code == 422
    assert client.get("/v1/plans/p-nope/profile", headers=auth).status_code == 404
    pf = client.get(f"/v1/plans/{plan_id}/preflight?system_id=7", headers=auth).json()
    # the link layer's pre-flight checks (run_preflight); no vehicle 7: one failed check
    assert not pf["ok"] and [c["name"] for c in pf["checks"]] == ["vehicle"], pf
    assert pf["checks"][0]["status"] == "failed" and "vehicle 7" in pf["checks"][0]["message"]
    assert client.get(f"/v1/plans/{plan_id}/preflight", headers=auth).status_code == 422
    # a recorded log, sent as bytes: the replay code reads it and returns its track
    log = shared_dir / "mavlink_logs" / "ArduPilot_UAVLogViewer" / "vtol.tlog"
    binary = {**auth, "Content-Type": "application/octet-stream"}
    r = client.post("/v1/replay?name=vtol.tlog", headers=binary, content=log.read_bytes())
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["format"] == "tlog" and body["track"] is not None
    assert 10 < len(body["track"]["lat_deg"]) <= 3000
    assert all(-90 <= v <= 90 for v in body["track"]["lat_deg"] if v is not None)
    assert client.post("/v1/replay", headers=binary, content=b"").status_code == 422
    assert client.post("/v1/replay", headers=binary,
                       content=b"\xfe" * (70 * 1024)).status_code == 422, "not a log: 422"
    assert client.get("/v1/tlogs/..%2Fapi-token/replay", headers=auth).status_code == 404
    assert client.get("/v1/tlogs", headers=auth).json() == {"tlogs": []}


def test_basemap_specs(tmp_path: Path) -> None:
    url = parse_basemap("https://tiles.example.org/{z}/{x}/{y}.png")
    assert url.kind == "url" and url.origin == "https://tiles.example.org"
    with pytest.raises(ConfigError, match=r"lacks \{y\}"):
        parse_basemap("https://tiles.example.org/{z}/{x}.png")
    with pytest.raises(ConfigError, match="no such file"):
        parse_basemap(str(tmp_path / "none.mbtiles"))
    with pytest.raises(ConfigError, match="expected a tile URL"):
        parse_basemap(str(tmp_path / "tiles.tiff"))
    path = tmp_path / "base.mbtiles"
    db = sqlite3.connect(path)
    db.executescript("CREATE TABLE metadata (name text, value text);"
                     "CREATE TABLE tiles (zoom_level integer, tile_column integer, "
                     "tile_row integer, tile_data blob);")
    db.execute("INSERT INTO metadata VALUES ('format', 'png')")
    db.execute("INSERT INTO tiles VALUES (1, 0, 1, ?)", (b"\x89PNG-top-left",))
    db.commit()
    db.close()
    bm = parse_basemap(str(path))
    assert bm.kind == "mbtiles" and bm.min_zoom == 1 and bm.max_zoom == 1
    from gcs_planner.service.daemon.web.basemap import MBTilesReader

    reader = MBTilesReader(bm.path)
    assert reader.tile(1, 0, 0) == b"\x89PNG-top-left", "XYZ y=0 is the TMS row 1 at z=1"
    assert reader.tile(1, 0, 1) is None and reader.tile(1, 5, 0) is None
    bad = tmp_path / "vector.mbtiles"
    db = sqlite3.connect(bad)
    db.executescript("CREATE TABLE metadata (name text, value text);"
                     "CREATE TABLE tiles (zoom_level integer, tile_column integer, "
                     "tile_row integer, tile_data blob);"
                     "INSERT INTO metadata VALUES ('format', 'pbf');")
    db.commit()
    db.close()
    with pytest.raises(ConfigError, match="pbf"):
        parse_basemap(str(bad))


def write_pmtiles(path: Path, tiles: dict[tuple[int, int, int], bytes], tile_type: int = 2) -> None:
    from pmtiles.tile import Compression, TileType, zxy_to_tileid
    from pmtiles.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        for (z, x, y), data in sorted(tiles.items(), key=lambda kv: zxy_to_tileid(*kv[0])):
            w.write_tile(zxy_to_tileid(z, x, y), data)
        zs = [k[0] for k in tiles]
        w.finalize({"tile_type": TileType(tile_type), "tile_compression": Compression.NONE,
                    "min_zoom": min(zs), "max_zoom": max(zs), "min_lon_e7": -1800000000,
                    "min_lat_e7": -850000000, "max_lon_e7": 1800000000,
                    "max_lat_e7": 850000000, "center_zoom": min(zs), "center_lon_e7": 0,
                    "center_lat_e7": 0}, {"attribution": "test"})


def test_pmtiles_basemap_served_behind_the_token(tmp_path: Path, city_file: Path) -> None:
    path = tmp_path / "base.pmtiles"
    tiles = {(0, 0, 0): b"\x89PNG-world", (2, 1, 3): b"\x89PNG-2-1-3", (2, 3, 1): b"\x89PNG-2-3-1"}
    write_pmtiles(path, tiles)
    bm = parse_basemap(str(path))
    assert bm.kind == "pmtiles" and (bm.min_zoom, bm.max_zoom) == (0, 2)
    assert bm.media_type == "image/png"
    vector = tmp_path / "vector.pmtiles"
    write_pmtiles(vector, {(0, 0, 0): b"mvt"}, tile_type=1)
    with pytest.raises(ConfigError, match="not raster"):
        parse_basemap(str(vector))
    junk = tmp_path / "junk.pmtiles"
    junk.write_bytes(b"not a pmtiles file at all" * 10)
    with pytest.raises(ConfigError, match="not a readable PMTiles"):
        parse_basemap(str(junk))
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    token, _ = load_or_create_token(data_dir)
    settings = DaemonSettings(map_path=city_file, data_dir=data_dir, workers=1)
    daemon = Daemon(settings, init_fn=standin_init, run_fn=standin_run, check_endpoints=False)
    app = create_app(daemon, token)
    install_web(app, daemon, token, basemap=bm)
    auth = {"Authorization": f"Bearer {token}"}
    with TestClient(app) as client:
        assert client.get("/v1/basemap/2/1/3").status_code == 401
        for (z, x, y), data in tiles.items():
            r = client.get(f"/v1/basemap/{z}/{x}/{y}", headers=auth)
            assert r.status_code == 200 and r.content == data, (z, x, y)
            assert r.headers["content-type"] == "image/png"
        assert client.get("/v1/basemap/2/0/0", headers=auth).status_code == 404
        assert client.get("/v1/basemap/2/9/0", headers=auth).status_code == 404
        cfg = client.get("/v1/ui/config", headers=auth).json()
        assert cfg["basemap"]["kind"] == "pmtiles" and cfg["basemap"]["url"].startswith("v1/")
