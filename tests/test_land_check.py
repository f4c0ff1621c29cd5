"""The landing rule (gcs_planner.mission.landing): ``--end-action land`` descends below the roofs,
so it is refused (exit 3, no plan directory, naming the building) when the copter's vertical
descent, or the plane's straight-in approach, touchdown or rollout, comes within the plan's
clearance of any building of the map, also of those below the altitude cap (which are no
obstacles at cruise altitude).  RTL and loiter ends are unaffected."""

from __future__ import annotations

import json

import pytest
from shapely.geometry import box

from gcs_planner.errors import LandingBlocked
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission.items import Firmware, MavCmd, VehicleKind
from gcs_planner.mission.landing import LANDING_ROLLOUT_M, GroundFootprints, check_landing
from gcs_planner.service.cli import main
from gcs_planner.service.pipeline import run_plan
from gcs_planner.service.request import Method, PlanRequest, Position
from gcs_planner.vehicle import FIXEDWING_SMALL, MULTIROTOR_SMALL

FRAME = LocalFrame(41.88, -87.63)
TOWER = ("Tower", 250.0, box(300, 300, 400, 400))  # above the cap: an obstacle at cruise alt


def _geo(x: float, y: float) -> GeoPoint:
    lat, lon, _ = FRAME.enu_to_geodetic(x, y, 0.0)
    return GeoPoint(float(lat), float(lon))


def _write_map(path, buildings) -> str:
    feats = []
    for name, h, poly in buildings:
        ring = [[_geo(x, y).lon_deg, _geo(x, y).lat_deg] for x, y in poly.exterior.coords]
        feats.append({"type": "Feature", "properties": {"name": name, "height": h},
                      "geometry": {"type": "Polygon", "coordinates": [ring]}})
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return str(path)


def _request(map_path, goal_xy, profile, end="land", start_xy=(0.0, 100.0)) -> PlanRequest:
    return PlanRequest(map_path=map_path, start=Position(geo=_geo(*start_xy)),
                       goal=Position(geo=_geo(*goal_xy)), method=Method.SEED, profile=profile,
                       end_action=end)


def _plan(tmp_path, req):
    return run_plan(req, tmp_path / "plan", write_figures=False)


# a low shed (12 m, far below the 168 m obstacle cut-off) next to the copter's goal
SHED = ("Shed", 12.0, box(600, 60, 640, 80))


@pytest.fixture()
def shed_map(tmp_path):
    return _write_map(tmp_path / "shed.geojson", [TOWER, SHED])


@pytest.mark.parametrize(("goal", "words"), [
    ((620.0, 70.0), "descent at the land point is inside building 'Shed' (feature 1, height 12 m)"),
    ((620.0, 95.0), "descent at the land point is 15.00 m from building 'Shed'"),
])
def test_copter_landing_on_or_near_a_low_building_is_refused(tmp_path, shed_map, goal, words):
    req = _request(shed_map, goal, MULTIROTOR_SMALL)
    assert req.vehicle is VehicleKind.COPTER
    with pytest.raises(LandingBlocked) as exc:
        _plan(tmp_path, req)
    msg = str(exc.value)
    assert words in msg, msg
    assert "--end-action rtl or loiter" in msg and exc.value.exit_code == 3
    assert exc.value.building.startswith("building 'Shed'")
    assert not (tmp_path / "plan" / "mission.plan").exists()


def test_copter_landing_clear_of_every_building_ends_with_nav_land(tmp_path, shed_map):
    bundle = _plan(tmp_path, _request(shed_map, (620.0, 130.0), MULTIROTOR_SMALL))
    assert bundle.uploadable() and bundle.mission.items[-1].command == MavCmd.NAV_LAND
    assert any(n.startswith("land: descent at the land point keep") for n in bundle.mission.notes)


@pytest.mark.parametrize("end", ["rtl", "loiter"])
def test_rtl_and_loiter_ends_are_not_held_to_the_landing_rule(tmp_path, shed_map, end):
    """The goal over the low shed is fine at cruise altitude: nothing descends there."""
    bundle = _plan(tmp_path, _request(shed_map, (620.0, 70.0), MULTIROTOR_SMALL, end=end))
    assert bundle.uploadable()
    last = bundle.mission.items[-1].command
    assert last == (MavCmd.NAV_RETURN_TO_LAUNCH if end == "rtl" else MavCmd.NAV_LOITER_UNLIM)


def test_the_cli_refuses_a_blocked_landing_with_exit_3(tmp_path, shed_map, capsys):
    g = _geo(620.0, 70.0)
    s = _geo(0.0, 100.0)
    code = main(["plan", "--map", shed_map, "--start", f"{s.lat_deg},{s.lon_deg}",
                 "--goal", f"{g.lat_deg},{g.lon_deg}", "--vehicle", "copter", "--method",
                 "seed", "--end-action", "land", "--quiet", "--figures", "none",
                 "--out", str(tmp_path / "cli")])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "inside building 'Shed'" in err and "--end-action rtl or loiter" in err
    assert not (tmp_path / "cli" / "plan.json").exists()


def test_the_daemon_refuses_a_blocked_landing_up_front_and_in_its_workers(tmp_path, shed_map):
    from gcs_planner.service.daemon.checks import EndpointChecker
    from gcs_planner.service.daemon.models import PlanRequestBody
    from gcs_planner.service.daemon.planwork import load_context, run_request

    def body(goal_xy, end):
        g, s = _geo(*goal_xy), _geo(0.0, 100.0)
        return PlanRequestBody.model_validate({
            "start": {"lat_deg": s.lat_deg, "lon_deg": s.lon_deg},
            "goal": {"lat_deg": g.lat_deg, "lon_deg": g.lon_deg}, "method": "seed",
            "options": {"end_action": end, "vehicle_profile": "multirotor-small",
                        "figures": False}}).normalized()

    checker = EndpointChecker(shed_map, None)
    problems = checker.problems(body((620.0, 70.0), "land"))
    assert [p.field for p in problems] == ["goal"]
    assert "inside building 'Shed'" in problems[0].message
    assert checker.problems(body((620.0, 70.0), "loiter")) == []
    assert checker.problems(body((620.0, 130.0), "land")) == []
    # a request that skipped the up-front check: the worker's pipeline refuses it too
    with pytest.raises(LandingBlocked, match="inside building 'Shed'"):
        run_request(load_context(shed_map, None), body((620.0, 70.0), "land"),
                    tmp_path / "d", lambda _p: None)


# the plane flies east along y = 100 to the goal (900, 100) and lands heading east
PLANE_GOAL = (900.0, 100.0)


@pytest.mark.parametrize(("low", "words"), [
    (("Garage", 8.0, box(450, 90, 470, 110)),
     "straight-in approach from the last waypoint crosses building 'Garage'"),
    (("Depot", 8.0, box(980, 90, 1000, 110)),
     f"rollout ({LANDING_ROLLOUT_M:.0f} m beyond the land point) crosses building 'Depot'"),
])
@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_plane_landing_whose_approach_or_rollout_crosses_a_low_building_is_refused(
        tmp_path, low, words, firmware):
    path = _write_map(tmp_path / "m.geojson", [TOWER, low])
    req = _request(path, PLANE_GOAL, FIXEDWING_SMALL).with_(firmware=Firmware(firmware))
    with pytest.raises(LandingBlocked) as exc:
        _plan(tmp_path, req)
    assert words in str(exc.value), str(exc.value)
    assert "plane's" in str(exc.value) and "height 8 m" in str(exc.value)
    assert not (tmp_path / "plan" / "plan.json").exists()
    # a loiter end over the same route is fine: the plane stays at cruise altitude
    assert _plan(tmp_path, req.with_(end_action="loiter")).uploadable()


def test_plane_landing_clear_of_every_building_ends_with_nav_land(tmp_path):
    path = _write_map(tmp_path / "m.geojson", [TOWER, ("Depot", 8.0, box(1100, 90, 1120, 110))])
    bundle = _plan(tmp_path, _request(path, PLANE_GOAL, FIXEDWING_SMALL))
    assert bundle.uploadable() and bundle.mission.items[-1].command == MavCmd.NAV_LAND
    note = [n for n in bundle.mission.notes if n.startswith("land:")]
    assert note and "straight-in approach" in note[0] and "rollout" in note[0]


def test_check_landing_geometry_directly():
    """The rule on its own: a point for a copter, approach + rollout for a plane."""
    fp = GroundFootprints.of([box(110, -5, 120, 5)], [6.0])
    # copter at the origin: 110 m from the footprint
    assert check_landing("copter", (0, 0), fp, clearance_m=20.0).startswith("land: descent")
    # plane approaching from the west: its 100 m rollout reaches 100 m, 10 m short of it
    check_landing("plane", (0, 0), fp, clearance_m=5.0, approach_from_xy=(-300, 0))
    with pytest.raises(LandingBlocked, match=r"passes 10.00 m from obstacle 0 \(height 6 m\)"):
        check_landing("plane", (0, 0), fp, clearance_m=20.0, approach_from_xy=(-300, 0))
    # a longer rollout crosses it; landing from the east, the approach does
    with pytest.raises(LandingBlocked, match="rollout"):
        check_landing("plane", (0, 0), fp, clearance_m=5.0, approach_from_xy=(-300, 0),
                      rollout_m=150.0)
    with pytest.raises(LandingBlocked, match="approach"):
        check_landing("plane", (0, 0), fp, clearance_m=5.0, approach_from_xy=(300, 0))
