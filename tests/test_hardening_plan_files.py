"""Issue 18: plan files are validated on load (altitudes, empty missions, huge numbers), mission
items are refused when they cannot go on the wire, and the sim NACKs a NaN legacy item."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from gcs_planner.errors import ConfigError, PlanFileError
from gcs_planner.mission.items import MissionItem
from gcs_planner.mission.qgc_plan import parse_plan_text, read_qgc_plan
from gcs_planner.mission.waypoints_file import parse_waypoints


def _plan(items, home_alt=180.0) -> dict:
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2,
                        "plannedHomePosition": [41.88, -87.63, home_alt], "items": items},
            "geoFence": {"version": 2, "circles": [], "polygons": []},
            "rallyPoints": {"version": 2, "points": []}}


def _wp(lat=41.881, lon=-87.631, alt=60.0, command=16, frame=3) -> dict:
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": 1,
            "frame": frame, "params": [0, 0, 0, None, lat, lon, alt]}


def test_a_good_plan_still_reads() -> None:
    mission, _ = parse_plan_text(json.dumps(_plan([_wp()])))
    assert len(mission.items) == 2 and mission.items[1].z == 60.0


@pytest.mark.parametrize("alt_text, why", [
    ("null", "null/NaN"), ("NaN", "null/NaN"), ("-500", "outside"), ("1e6", "outside"),
    ("-1e30", "outside"), ("Infinity", "outside"), ("1" + "0" * 400, "out of range"),
])
def test_bad_altitudes_are_refused_with_the_item(alt_text: str, why: str) -> None:
    text = json.dumps(_plan([_wp(), _wp(alt=12345.5)])).replace("12345.5", alt_text)
    with pytest.raises(PlanFileError) as info:
        parse_plan_text(text, path="m.plan")
    assert why in str(info.value) and info.value.item == 1
    assert "m.plan" in str(info.value) and "params[6]" in str(info.value)


def test_an_empty_mission_is_refused_not_uploaded_as_home_only() -> None:
    with pytest.raises(PlanFileError, match="empty.*wipe"):
        parse_plan_text(json.dumps(_plan([])))


@pytest.mark.parametrize("lat_text", ["Infinity", "-Infinity", "NaN", "4" + "1" * 400,
                                      "1e400", "91"])
def test_bad_latitudes_are_refused(lat_text: str) -> None:
    text = json.dumps(_plan([_wp(lat=12.25)])).replace("12.25", lat_text)
    with pytest.raises(PlanFileError) as info:
        parse_plan_text(text)
    assert len(str(info.value)) < 300  # the 400 digits are not echoed


@pytest.mark.parametrize("command", [10**12, -1, 65536, 10**400])
def test_commands_outside_uint16_are_refused(command: int) -> None:
    with pytest.raises(PlanFileError, match="command|out of range|int"):
        parse_plan_text(json.dumps(_plan([_wp(command=command)])))


def test_huge_home_altitude_and_fence_radius_are_refused() -> None:
    with pytest.raises(PlanFileError, match="plannedHomePosition"):
        parse_plan_text(json.dumps(_plan([_wp()], home_alt=1e30)))
    doc = _plan([_wp()])
    doc["geoFence"]["circles"] = [{"inclusion": True, "version": 1,
                                   "circle": {"center": [41.88, -87.63], "radius": 10**400}}]
    with pytest.raises(PlanFileError, match="radius"):
        parse_plan_text(json.dumps(doc))


def test_unparseable_json_numbers_are_plan_file_errors() -> None:
    with pytest.raises(PlanFileError, match="invalid JSON"):
        parse_plan_text('{"a": ' + "9" * 5000 + "}")
    with pytest.raises(PlanFileError, match="invalid JSON"):
        parse_plan_text("[" * 100_000)


GOOD_WPL = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t41.88\t-87.63\t180\t1\n"


def test_waypoints_home_only_is_refused_and_altitudes_checked() -> None:
    with pytest.raises(PlanFileError, match="only a home row"):
        parse_waypoints(GOOD_WPL)
    ok = parse_waypoints(GOOD_WPL + "1\t0\t3\t16\t0\t0\t0\t0\t41.881\t-87.631\t60\t1\n")
    assert len(ok.items) == 2
    for alt in ("-500", "1e6", "nan", "inf", "1" * 400):
        with pytest.raises(PlanFileError, match="line 3"):
            parse_waypoints(GOOD_WPL + f"1\t0\t3\t16\t0\t0\t0\t0\t41.881\t-87.631\t{alt}\t1\n")
    with pytest.raises(PlanFileError, match="line 3"):
        parse_waypoints(GOOD_WPL + "1\t0\t3\t16\t0\t0\t0\t0\t1e300\t-87.631\t60\t1\n")


def test_mission_items_refuse_what_cannot_be_packed() -> None:
    for kw in ({"command": 10**12}, {"frame": 256}, {"z": 1e308}, {"param1": 1e39},
               {"param2": math.inf}, {"z": math.nan}):
        with pytest.raises(ConfigError):
            MissionItem(seq=0, frame=kw.pop("frame", 3), command=kw.pop("command", 16), **kw)
    assert math.isnan(MissionItem(seq=0, frame=3, command=16, param4=math.nan).param4)


def test_plan_files_that_are_not_regular_files_are_refused(tmp_path: Path) -> None:
    import os

    fifo = tmp_path / "m.plan"
    os.mkfifo(fifo)
    with pytest.raises(PlanFileError, match="FIFO"):
        read_qgc_plan(fifo)
    with pytest.raises(PlanFileError, match="device"):
        read_qgc_plan("/dev/zero")


def test_sim_nacks_a_legacy_item_with_nan_or_inf_xy() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from sim.mission_server import MissionServer, StoredItem

    sent = []
    home = StoredItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 418800000, -876300000, 180.0, 0)
    server = MissionServer("ardupilot", sent.append, lambda: home, lambda t: None)
    peer = (255, 190)
    for bad_x, bad_y, code in ((math.nan, -87.63, mav.MAV_MISSION_INVALID_PARAM5_X),
                               (41.88, math.inf, mav.MAV_MISSION_INVALID_PARAM6_Y),
                               (1e30, -87.63, mav.MAV_MISSION_INVALID_PARAM5_X)):
        sent.clear()
        server.handle(mav.MAVLink_mission_count_message(1, 1, 2, 0), peer)
        server.handle(mav.MAVLink_mission_item_message(
            1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 41.88, -87.63, 50.0, 0), peer)
        server.handle(mav.MAVLink_mission_item_message(
            1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, bad_x, bad_y, 50.0, 0), peer)
        acks = [m for m in sent if m.get_type() == "MISSION_ACK"]
        assert [a.type for a in acks] == [code]
        assert not server.upload_in_progress
    assert len(server.items(0)) == 1  # nothing stored
