"""Safe defaults (issue 13): a flight plan's default safety margin, the paper preset's 0 m
(said in every output), the configurable mission end (RTL default, land, loiter, per firmware),
the route fence that fits the profile's capacity, and the fixed-wing climb-out circle."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely

from gcs_planner.mission.items import MavCmd
from gcs_planner.service.cli import main
from gcs_planner.service.request import (
    PAPER_MARGIN_NOTE,
    FenceMode,
    PlanRequest,
    Position,
    chicago_paper_request,
    flight_margin_m,
)
from gcs_planner.vehicle import FIXEDWING_SMALL, MULTIROTOR_SMALL, PAPER_GROUP1


def _req(**kw) -> PlanRequest:
    return PlanRequest(map_path="city.geojson", start=Position(xy_m=(0.0, 0.0)),
                       goal=Position(xy_m=(100.0, 0.0)), **kw)


def test_flight_plans_default_to_tracking_error_plus_map_error_at_least_5m():
    assert _req().safety_margin_m == 5.0  # paper-group1: 3 m + 2 m
    assert _req(profile=MULTIROTOR_SMALL).safety_margin_m == 5.0  # 2 + 2, raised to 5
    assert _req(profile=FIXEDWING_SMALL).safety_margin_m == 7.0  # 5 + 2
    assert _req(profile=FIXEDWING_SMALL, map_position_error_m=4.0).safety_margin_m == 9.0
    # the default follows a changed profile; a given margin is kept
    assert _req().with_(profile=FIXEDWING_SMALL).safety_margin_m == 7.0
    assert _req(safety_margin_m=1.5).with_(profile=FIXEDWING_SMALL).safety_margin_m == 1.5
    assert flight_margin_m(PAPER_GROUP1, 0.0) == 5.0


def test_the_paper_preset_keeps_0m_and_says_it_is_not_for_flight():
    r = chicago_paper_request()
    assert r.safety_margin_m == 0.0 and r.margin_note == PAPER_MARGIN_NOTE
    assert r.with_(scenario="speed").safety_margin_m == 0.0
    assert chicago_paper_request(safety_margin_m=5.0).margin_note == "margin 5 m"


@pytest.fixture(scope="module")
def paper_plan(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "plan"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--quiet",
                 "--figures", "none", "--out", str(out)]) == 0
    return out


def test_every_plan_output_of_the_paper_preset_says_margin_0_not_for_flight(paper_plan, capsys,
                                                                            tmp_path):
    doc = json.loads((paper_plan / "plan.json").read_text())
    assert doc["safety_margin_m"] == 0.0 and doc["safety_margin"] == PAPER_MARGIN_NOTE
    geo = json.loads((paper_plan / "path.geojson").read_text())
    seed = [f for f in geo["features"] if f["properties"].get("kind") == "seed"]
    assert seed and seed[0]["properties"]["safety_margin"] == PAPER_MARGIN_NOTE
    assert PAPER_MARGIN_NOTE in (paper_plan / "mission.kml").read_text()
    main(["plan", "--preset", "chicago-paper", "--method", "seed", "--quiet", "--figures",
          "none", "--out", str(tmp_path / "p")])
    assert f"safety     {PAPER_MARGIN_NOTE}" in capsys.readouterr().out


def _mission(plan_dir):
    from gcs_planner.link.plan_source import load_plan

    return load_plan(plan_dir).mission


def test_rtl_is_the_default_end_and_returns_along_the_route_when_home_is_behind_towers(
        paper_plan):
    doc = json.loads((paper_plan / "plan.json").read_text())
    assert doc["mission"]["end_action"] == "rtl" and doc["mission"]["fence"] == "route"
    items = _mission(paper_plan).items
    assert items[-1].command == MavCmd.NAV_RETURN_TO_LAUNCH
    # the straight line home crosses towers: the route's waypoints lead back to the start first
    assert any("crosses 5 obstacle(s)" in n for n in doc["mission"]["notes"])
    start = (items[1].x, items[1].y)
    assert (items[-2].x, items[-2].y) == start
    assert any(it.command == MavCmd.NAV_LOITER_TIME for it in items)  # the plane's turn-around


@pytest.mark.parametrize(("end", "last"), [("land", MavCmd.NAV_LAND),
                                           ("loiter", MavCmd.NAV_LOITER_UNLIM)])
@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_land_and_loiter_ends_per_firmware(tmp_path, end, last, firmware):
    out = tmp_path / "p"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--vehicle", "copter",
                 "--firmware", firmware, "--end-action", end, "--quiet", "--figures", "none",
                 "--out", str(out)]) == 0
    items = _mission(out).items
    assert items[-1].command == last
    assert items[0].command == (MavCmd.NAV_WAYPOINT if firmware == "ardupilot"
                                else MavCmd.NAV_TAKEOFF)  # ArduPilot's seq 0 is home
    assert json.loads((out / "plan.json").read_text())["mission"]["end_action"] == end
    # fly allows a landing's descent from cruise altitude (at 0.5 m/s) on the last item
    from gcs_planner.link.vehicle import landing_grace_s

    grace = landing_grace_s(_mission(out))
    assert grace == (pytest.approx(182.88 / 0.5) if end == "land" else 0.0)


def test_bad_end_action_and_fence_mode_name_the_flag(tmp_path, capsys):
    for flag, value in (("--end-action", "hover"), ("--fence", "some")):
        code = main(["plan", "--preset", "chicago-paper", "--method", "seed", flag, value,
                     "--quiet", "--out", str(tmp_path / "p")])
        assert code == 2
        assert f"{flag}: unknown '{value}'" in capsys.readouterr().err


def test_route_fence_holds_the_obstacles_near_the_route_and_all_holds_every_one(tmp_path):
    from gcs_planner.maps import chicago_paper_obstacles

    docs = {}
    for mode in ("route", "all", "none"):
        out = tmp_path / mode
        assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--fence", mode,
                     "--quiet", "--figures", "none", "--out", str(out)]) == 0
        docs[mode] = json.loads((out / "plan.json").read_text())["mission"]
    n = len(chicago_paper_obstacles().obstacles)
    assert docs["all"]["fence_polygons"] == n + 1  # every obstacle and the area
    assert 1 < docs["route"]["fence_polygons"] < n + 1
    assert docs["none"]["fence_items"] == 0


def test_route_fence_drops_the_farthest_obstacles_to_fit_the_capacity():
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.mission.fence import build_route_fence, fence_shapes

    om = chicago_paper_obstacles()
    route = np.array([[61.0, 61.0], [801.6, 807.7]])
    fence, fit = build_route_fence(om, route_xy=route, buffer_m=2000.0, mode="all",
                                   capacity_items=100)
    assert fit.dropped > 0 and len(fence.items) <= 100 and fit.items == len(fence.items)
    assert "dropped" in fit.warning and "farthest from the route" in fit.warning
    polygons, _ = fence_shapes(fence)
    assert polygons[0].inclusion and not any(p.inclusion for p in polygons[1:])
    # every kept obstacle is nearer the route than the nearest dropped one
    line = shapely.LineString(route)
    kept = [shapely.Polygon(np.column_stack(om.frame.geodetic_to_enu(
        np.array([v[0] / 1e7 for v in p.vertices_dege7]),
        np.array([v[1] / 1e7 for v in p.vertices_dege7]), 0.0)[:2])) for p in polygons[1:]]
    assert max(line.distance(k) for k in kept) <= fit.dropped_nearest_m + 1.0


def test_plane_climbs_out_on_a_circle_that_keeps_the_clearance(paper_plan):
    from gcs_planner.maps import chicago_paper_obstacles

    doc = json.loads((paper_plan / "plan.json").read_text())
    items = _mission(paper_plan).items
    climb = [it for it in items if it.command == MavCmd.NAV_LOITER_TO_ALT]
    assert len(climb) == 1 and climb[0].z == pytest.approx(doc["cruise_alt_rel_home_m"])
    takeoff = next(it for it in items if it.command == MavCmd.NAV_TAKEOFF)
    assert takeoff.z < 20.0  # a low takeoff along the first leg, then the circle
    om = chicago_paper_obstacles()
    x, y, _ = om.frame.geodetic_to_enu(climb[0].x / 1e7, climb[0].y / 1e7, 0.0)
    circle = shapely.Point(float(x), float(y)).buffer(abs(climb[0].param2))
    legs_clearance = float(doc["mission"]["notes"][0].split("clearance_m ")[1].split(",")[0])
    assert min(circle.distance(o) for o in om.obstacles) >= legs_clearance


def test_api_plan_options_take_end_action_and_fence():
    from gcs_planner.service.daemon.models import PlanOptions
    from gcs_planner.service.daemon.planwork import to_plan_request

    opts = PlanOptions(end_action="land", fence="all").normalized()
    assert opts["end_action"] == "land" and opts["fence"] == "all"
    req = to_plan_request("map.geojson", "chicago-paper",
                          {"method": "seed", "options": opts})
    assert req.end_action.value == "land" and req.fence is FenceMode.ALL
    assert req.safety_margin_m == 0.0  # the paper preset
    with pytest.raises(ValueError, match="end_action"):
        PlanOptions(end_action="hover")
