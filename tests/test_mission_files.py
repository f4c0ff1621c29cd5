"""``.plan`` and ``.waypoints``: writers, readers, round trips, the shared square file, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from gcs_planner.errors import PlanFileError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission import (
    EndAction,
    FenceCircle,
    FencePolygon,
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
    build_fence,
    build_mission,
    fence_plan,
    parse_waypoints,
    plan_document,
    read_qgc_plan,
    read_waypoints,
    waypoints_text,
    write_qgc_plan,
    write_waypoints,
)

FRAME = LocalFrame(47.397742, 8.545594)
HOME = GeoPoint(47.397742, 8.545594, 488.0)
OBSTACLES = [box(40, -30, 80, 30), box(120, 90, 160, 120)]


def _key(item: MissionItem) -> tuple:
    """Item fields with NaN made comparable."""
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                 for v in (item.seq, item.frame, item.command, item.current, item.autocontinue,
                           item.param1, item.param2, item.param3, item.param4, item.x, item.y,
                           item.z, int(item.mission_type)))


def same_plan(a: MissionPlan, b: MissionPlan) -> bool:
    return ([_key(i) for i in a.items] == [_key(i) for i in b.items]
            and (a.mission_type, a.firmware, a.vehicle, a.home)
            == (b.mission_type, b.firmware, b.vehicle, b.home))


def built(fw: Firmware, veh: VehicleKind, end=EndAction.LOITER) -> MissionPlan:
    x = np.linspace(0.0, 200.0, 300)
    xy = np.column_stack([x, 70.0 * np.sin(np.pi * x / 200.0)])
    speed = np.where(x < 100, 10.0, 14.0)
    return build_mission(xy, speed, frame=FRAME, obstacles=OBSTACLES, clearance_m=5.0,
                         turn_radius_m=10.0, cruise_alt_rel_home_m=60.0, firmware=fw,
                         vehicle=veh, home=HOME, end=end)


def fence() -> MissionPlan:
    return build_fence(frame=FRAME, area=box(-50, -50, 300, 150), obstacles=OBSTACLES)


PROFILES = [(fw, veh) for fw in Firmware for veh in VehicleKind]


# --------------------------------------------------------------------- the shared square file


def test_square_waypoints_reads_six_items(shared_dir: Path):
    path = shared_dir / "mavlink_logs" / "local_peer_sessions" / "square.waypoints"
    plan = read_waypoints(path)
    assert len(plan.items) == 6
    home, takeoff, *wps, rtl = plan.items
    assert (home.frame, home.command, home.current, home.x, home.y, home.z) == (
        0, 16, 1, 473977420, 85455940, 488.0)
    assert (takeoff.frame, takeoff.command, takeoff.z) == (3, 22, 20.0)
    assert [(w.command, w.x, w.y, w.z) for w in wps] == [
        (16, 473986420, 85455940, 20.0), (16, 473986420, 85464940, 25.0),
        (16, 473977420, 85464940, 25.0)]
    assert (rtl.command, rtl.frame, rtl.x, rtl.y) == (20, 3, 0, 0)
    assert [it.current for it in plan.items] == [1, 0, 0, 0, 0, 0]
    assert plan.home == GeoPoint(47.397742, 8.545594, 488.0)


def test_square_waypoints_rewrites_byte_identical(shared_dir: Path, tmp_path: Path):
    path = shared_dir / "mavlink_logs" / "local_peer_sessions" / "square.waypoints"
    plan = read_waypoints(path)
    out = write_waypoints(tmp_path / "square.waypoints", plan)
    assert out.read_bytes() == path.read_bytes()
    assert same_plan(read_waypoints(out), plan)


def test_square_waypoints_as_px4_moves_home(shared_dir: Path, tmp_path: Path):
    path = shared_dir / "mavlink_logs" / "local_peer_sessions" / "square.waypoints"
    plan = read_waypoints(path, firmware=Firmware.PX4)
    assert len(plan.items) == 5 and plan.items[0].command == 22 and plan.items[0].current == 1
    assert plan.home == GeoPoint(47.397742, 8.545594, 488.0)
    out = write_waypoints(tmp_path / "px4.waypoints", plan)
    assert out.read_bytes() == path.read_bytes()


# --------------------------------------------------------------------- round trips


@pytest.mark.parametrize("fw,veh", PROFILES)
@pytest.mark.parametrize("end", list(EndAction))
def test_waypoints_round_trip(tmp_path, fw, veh, end):
    plan = built(fw, veh, end)
    text = waypoints_text(plan)
    back = parse_waypoints(text, firmware=fw, vehicle=veh)
    assert same_plan(back, plan)
    assert waypoints_text(back) == text
    write_waypoints(tmp_path / "m.waypoints", plan)
    assert (tmp_path / "m.waypoints").read_text() == text
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t")[2] == "0"  # home row first, frame 0
    assert all(len(line.split("\t")) == 12 for line in lines[1:])


@pytest.mark.parametrize("fw,veh", PROFILES)
def test_plan_round_trip(tmp_path, fw, veh):
    plan, fen = built(fw, veh), fence()
    p = write_qgc_plan(tmp_path / "m.plan", plan, fen)
    mission, fence_back = read_qgc_plan(p)
    assert same_plan(mission, plan)
    assert [_key(i) for i in fence_back.items] == [_key(i) for i in fen.items]
    p2 = write_qgc_plan(tmp_path / "m2.plan", mission, fence_back)
    assert json.loads(p.read_text()) == json.loads(p2.read_text())
    assert p.read_text() == p2.read_text()


def test_plan_schema_keys_and_ardupilot_home(tmp_path):
    plan = built(Firmware.ARDUPILOT, VehicleKind.PLANE)
    doc = plan_document(plan, fence())
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    m = doc["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 3, 1)
    assert m["plannedHomePosition"] == [47.397742, 8.545594, 488]
    assert len(m["items"]) == len(plan.items) - 1  # home is not an item in QGC's files
    assert m["cruiseSpeed"] == 10 and m["hoverSpeed"] == 5
    first = m["items"][0]
    assert first["type"] == "SimpleItem" and first["command"] == 22 and first["doJumpId"] == 1
    assert first["AltitudeMode"] == 1 and first["Altitude"] == 60 and first["frame"] == 6
    assert first["AMSLAltAboveTerrain"] is None and first["autoContinue"] is True
    assert len(first["params"]) == 7
    speed = next(i for i in m["items"] if i["command"] == 178)
    assert "Altitude" not in speed and speed["frame"] == 2
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    polys = doc["geoFence"]["polygons"]
    assert polys[0]["inclusion"] is True and all(not p["inclusion"] for p in polys[1:])
    assert doc["geoFence"]["version"] == 2 and doc["geoFence"]["circles"] == []


def test_plan_px4_nan_params_are_null_and_types(tmp_path):
    plan = built(Firmware.PX4, VehicleKind.COPTER)
    doc = plan_document(plan, None)
    assert (doc["mission"]["firmwareType"], doc["mission"]["vehicleType"]) == (12, 2)
    assert doc["mission"]["items"][0]["params"][3] is None  # yaw NaN
    assert doc["mission"]["plannedHomePosition"] == [47.397742, 8.545594, 488]
    assert len(doc["mission"]["items"]) == len(plan.items)
    assert doc["geoFence"]["polygons"] == []
    text = json.dumps(doc, allow_nan=False)  # strict JSON
    assert "NaN" not in text


def test_px4_plan_read_as_ardupilot_inserts_home(tmp_path):
    plan = built(Firmware.PX4, VehicleKind.PLANE)
    p = write_qgc_plan(tmp_path / "px4.plan", plan)
    ap, _ = read_qgc_plan(p, firmware=Firmware.ARDUPILOT)
    assert len(ap.items) == len(plan.items) + 1
    home = ap.items[0]
    assert (home.frame, home.command, home.current, home.z) == (0, 16, 1, 488.0)
    assert [it.current for it in ap.items].count(1) == 1
    assert [_key(i)[1:] for i in ap.items[2:]] == [
        _key(i.with_seq(0))[1:] for i in plan.items[1:]]


def test_fence_circles_round_trip(tmp_path):
    fen = fence_plan(
        [FencePolygon(True, ((473970000, 85450000), (473990000, 85450000), (473990000, 85470000)))],
        [FenceCircle(False, (473980000, 85460000), 25.5)])
    plan = built(Firmware.PX4, VehicleKind.COPTER)
    _, back = read_qgc_plan(write_qgc_plan(tmp_path / "c.plan", plan, fen))
    assert [_key(i) for i in back.items] == [_key(i) for i in fen.items]


# --------------------------------------------------------------------- Hypothesis properties

_lat = st.integers(-900_000_000, 900_000_000)
_lon = st.integers(-1_800_000_000, 1_800_000_000)
_param = st.one_of(st.floats(-1e6, 1e6, allow_nan=False, width=32), st.just(float("nan")),
                   st.integers(-100, 100).map(float))
_alt = st.floats(-450, 10_000, allow_nan=False, width=32)


@st.composite
def mission_items(draw):
    n = draw(st.integers(1, 12))
    items = []
    for i in range(n):
        kind = draw(st.sampled_from(["pos", "do"]))
        if kind == "pos":
            frame = draw(st.sampled_from([3, 6, 0, 5, 10]))
            x, y = draw(_lat), draw(_lon)
            cmd = draw(st.sampled_from([16, 17, 19, 21, 22]))
        else:
            frame, x, y = 2, draw(st.integers(-10**6, 10**6)), draw(st.integers(-10**6, 10**6))
            cmd = draw(st.sampled_from([178, 177, 20]))
        items.append(MissionItem(
            seq=i, frame=frame, command=cmd, current=1 if i == 0 else 0,
            autocontinue=draw(st.sampled_from([0, 1])),
            param1=draw(_param), param2=draw(_param), param3=draw(_param), param4=draw(_param),
            x=x, y=y, z=draw(_alt)))
    return items


_homes = st.builds(GeoPoint, st.floats(-89, 89), st.floats(-179, 179),
                   st.floats(-400, 5000, allow_nan=False))


@settings(max_examples=150, deadline=None)
@given(mission_items(), _homes, st.sampled_from(list(VehicleKind)))
def test_property_px4_round_trips(items, home, veh):
    home = GeoPoint(round(home.lat_deg, 7), round(home.lon_deg, 7), home.alt_m)
    plan = MissionPlan(tuple(items), MissionType.MISSION, Firmware.PX4, veh, home)
    wpl = parse_waypoints(waypoints_text(plan), firmware=Firmware.PX4, vehicle=veh)
    assert same_plan(wpl, plan)
    doc = plan_document(plan)
    back, _ = _parse(doc)
    assert same_plan(back, plan)
    assert plan_document(back) == doc


@settings(max_examples=150, deadline=None)
@given(mission_items(), _homes, st.sampled_from(list(VehicleKind)))
def test_property_ardupilot_round_trips(items, home, veh):
    from gcs_planner.mission import home_item

    h = home_item(home)
    plan = MissionPlan((h, *(it.with_seq(it.seq + 1, current=0) for it in items)),
                       MissionType.MISSION, Firmware.ARDUPILOT, veh,
                       GeoPoint(h.lat_deg, h.lon_deg, h.z))
    text = waypoints_text(plan)
    wpl = parse_waypoints(text, vehicle=veh)
    assert same_plan(wpl, plan) and waypoints_text(wpl) == text
    doc = plan_document(plan)
    back, _ = _parse(doc)
    assert same_plan(back, plan)
    assert plan_document(back) == doc


def _parse(doc):
    from gcs_planner.mission import parse_plan_document

    return parse_plan_document(json.loads(json.dumps(doc, allow_nan=False)))


# --------------------------------------------------------------------- bad input

GOOD_WPL = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.000000\t1\n" \
           "1\t0\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t20.000000\t1\n"


@pytest.mark.parametrize("text,match", [
    ("", "line 1: expected header"),
    ("QGC WPL 100\n", "line 1: expected header"),
    ("QGC WPL 110\n", "no items"),
    (GOOD_WPL + "2\t0\t3\t16\t0\t0\t0\n", "line 4: expected 12 fields"),
    (GOOD_WPL + "3\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t20\t1\n", "line 4: seq 3, expected 2"),
    (GOOD_WPL + "2\t0\t3\t16\tx\t0\t0\t0\t47.3\t8.5\t20\t1\n", "line 4: param1 is not a number"),
    (GOOD_WPL + "2\t0\t3\t16\t0\t0\t0\t0\t97.3\t8.5\t20\t1\n", "line 4: .*latitude"),
    (GOOD_WPL + "2\t2\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t20\t1\n", "line 4: .*current"),
    (GOOD_WPL + "2\t0\t3.5\t16\t0\t0\t0\t0\t47.3\t8.5\t20\t1\n", "line 4: frame must be an integer"),
    (GOOD_WPL + "2\t0\t3\t16\t0\t0\t0\t0\tnan\t8.5\t20\t1\n", "line 4: lat/lon must be finite"),
    ("QGC WPL 110\n0\t1\t2\t16\t0\t0\t0\t0\t0\t0\t0\t1\n", "home row must be in a global frame"),
])
def test_bad_waypoints_files(tmp_path, text, match):
    p = tmp_path / "bad.waypoints"
    p.write_text(text)
    with pytest.raises(PlanFileError, match=match) as info:
        read_waypoints(p)
    assert str(p) in str(info.value) and info.value.path == str(p)


def test_bad_waypoints_item_index_and_binary(tmp_path):
    p = tmp_path / "bad.waypoints"
    p.write_text(GOOD_WPL + "2\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\tz\t1\n")
    with pytest.raises(PlanFileError) as info:
        read_waypoints(p)
    assert "line 4" in str(info.value)
    p.write_text(GOOD_WPL + "3\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t20\t1\n")
    with pytest.raises(PlanFileError) as info:
        read_waypoints(p)
    assert info.value.item == 2
    p.write_bytes(b"QGC WPL 110\n\xff\xfe\x00")
    with pytest.raises(PlanFileError, match="not text"):
        read_waypoints(p)
    with pytest.raises(PlanFileError, match="cannot read"):
        read_waypoints(tmp_path / "missing.waypoints")


def _good_doc() -> dict:
    return plan_document(built(Firmware.PX4, VehicleKind.COPTER), fence())


def _mutations():
    def set_path(doc, keys, value):
        obj = doc
        for k in keys[:-1]:
            obj = obj[k]
        if value is KeyError:
            del obj[keys[-1]]
        else:
            obj[keys[-1]] = value
        return doc

    return [
        (lambda d: set_path(d, ["fileType"], "Mission"), "fileType"),
        (lambda d: set_path(d, ["mission"], KeyError), "missing key 'mission'"),
        (lambda d: set_path(d, ["mission", "version"], 1), "mission.version"),
        (lambda d: set_path(d, ["mission", "firmwareType"], 0), "firmwareType"),
        (lambda d: set_path(d, ["mission", "vehicleType"], 10), "vehicleType"),
        (lambda d: set_path(d, ["mission", "plannedHomePosition"], [95, 8, 0]), "out of range"),
        (lambda d: set_path(d, ["mission", "items", 2, "type"], "ComplexItem"),
         r"items\[2\]: type 'ComplexItem' is not supported"),
        (lambda d: set_path(d, ["mission", "items", 1, "params"], [0, 0, 0]),
         r"items\[1\].params: expected 7"),
        (lambda d: set_path(d, ["mission", "items", 1, "params", 0], "x"),
         r"items\[1\].params\[0\]: expected a number"),
        (lambda d: set_path(d, ["mission", "items", 1, "command"], "16"),
         r"items\[1\].command: expected int"),
        (lambda d: set_path(d, ["mission", "items", 1, "autoContinue"], 1),
         r"items\[1\].autoContinue: expected bool"),
        (lambda d: set_path(d, ["mission", "items", 2, "params", 4], 123.0),
         r"items\[2\]: .*latitude"),
        (lambda d: set_path(d, ["geoFence", "polygons", 0, "polygon"], [[1, 2], [3, 4]]),
         r"polygons\[0\].polygon: expected >= 3"),
        (lambda d: set_path(d, ["geoFence", "polygons", 1, "polygon", 0], [1]),
         r"polygons\[1\].polygon\[0\]"),
    ]


@pytest.mark.parametrize("mutate,match", _mutations())
def test_bad_plan_files(tmp_path, mutate, match):
    p = tmp_path / "bad.plan"
    p.write_text(json.dumps(mutate(_good_doc())))
    with pytest.raises(PlanFileError, match=match) as info:
        read_qgc_plan(p)
    assert info.value.path == str(p)


def test_bad_plan_item_index_json_errors(tmp_path):
    p = tmp_path / "bad.plan"
    doc = _good_doc()
    doc["mission"]["items"][3]["type"] = "ComplexItem"
    p.write_text(json.dumps(doc))
    with pytest.raises(PlanFileError) as info:
        read_qgc_plan(p)
    assert info.value.item == 3 and "item 3" in str(info.value)
    p.write_text('{"fileType": "Plan",\n "mission": [1, 2,, 3]}')
    with pytest.raises(PlanFileError, match="line 2 column"):
        read_qgc_plan(p)
    p.write_text("[]")
    with pytest.raises(PlanFileError, match="JSON object"):
        read_qgc_plan(p)


def test_unknown_firmware_accepted_with_override(tmp_path):
    doc = _good_doc()
    doc["mission"]["firmwareType"] = 0
    p = tmp_path / "generic.plan"
    p.write_text(json.dumps(doc))
    plan, _ = read_qgc_plan(p, firmware=Firmware.PX4)
    assert plan.firmware is Firmware.PX4 and plan.items[0].command == MavCmd.NAV_TAKEOFF
    assert plan.items[0].frame == MavFrame.GLOBAL_RELATIVE_ALT_INT
