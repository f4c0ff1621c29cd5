"""The daemon's planning worker keeps its plan contexts: a request is served by a context that
matches it (same map parameters, frame and area) instead of reloading the map.  On a map
without a preset the worker starts with two: the one x/y requests share (the map's south-west
frame) and the one lat/lon requests share (the map-centre frame: the operator page's), so
neither kind of request rebuilds (before, every lat/lon request reloaded the map)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_planner.maps import load_map
from gcs_planner.maps.synthetic import free_space_pairs, synthetic_city_geojson
from gcs_planner.service.daemon.models import PlanRequestBody
from gcs_planner.service.daemon.planwork import load_context, run_request


@pytest.fixture(scope="module")
def city_map(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("ctx") / "city.geojson"
    p.write_text(json.dumps(synthetic_city_geojson(5, n_segments=600, width_m=2200.0,
                                                   height_m=1800.0, properties="osm")))
    return p


def _body(start, goal) -> dict:
    return PlanRequestBody.model_validate({
        "start": start, "goal": goal, "method": "seed",
        "options": {"figures": False}}).normalized()


def _geo(p) -> dict:
    return {"lat_deg": p.lat_deg, "lon_deg": p.lon_deg}


def test_lat_lon_requests_reuse_the_workers_context(city_map, tmp_path):
    contexts = load_context(str(city_map), None)
    built = contexts.builds
    assert 1 <= built <= 2
    pairs = free_space_pairs(load_map(city_map), 3, seed=4, clearance_m=30.0,
                             min_m=300.0, max_m=900.0)
    for i, pr in enumerate(pairs):
        out = run_request(contexts, _body(_geo(pr.start), _geo(pr.goal)), tmp_path / f"g{i}",
                          lambda _p: None)
        stages = out["plan_json"]["stages"]
        assert out["status"] == "ok", out
        assert stages["load"].get("reused") is True and stages["mesh"].get("reused") is True
    assert contexts.builds == built  # no request rebuilt the map


def test_xy_requests_reuse_the_workers_context(city_map, tmp_path):
    from gcs_planner.errors import PlannerError

    contexts = load_context(str(city_map), None)
    built = contexts.builds
    body = _body({"x_m": 20.0, "y_m": 20.0}, {"x_m": 40.0, "y_m": 20.0})
    assert built == 2
    for i in range(2):
        try:  # the context is built (or reused) before the endpoints are checked
            run_request(contexts, body, tmp_path / f"x{i}", lambda _p: None)
        except PlannerError:
            pass
        assert contexts.builds == built, i
