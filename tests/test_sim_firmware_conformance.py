"""The sim's ArduPilot and PX4 flavours behave as the real firmwares do (sim/CONFORMANCE.md), over
real UDP: the three failures seen against the real ArduPilot SITL are reproduced here, and the
client copes with each.

1. ``upload`` of an ArduCopter mission: DO_CHANGE_SPEED reads back with frame 0.
2. ``fly`` set AUTO then armed: ArduCopter refuses ("Arm: Auto mode not armable",
   MAV_RESULT_FAILED) unless AUTO_OPTIONS allows it, and again 20 s later.
3. ``upload`` of an ArduPlane mission: the loiter radius reads back in whole metres.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from gcs_planner.link.dialect import mavlink
from gcs_planner.link.mission_client import MissionClient
from gcs_planner.link.plan_source import load_plan
from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport
from gcs_planner.link.readback import compare_items
from gcs_planner.link.receive import TargetReceiver
from gcs_planner.link.vehicle import CommandRejected, FlightMode, VehicleCommander, wait_vehicle
from gcs_planner.mission.items import Firmware, MissionItem, VehicleKind
from gcs_planner.service.cli import main

pytestmark = [pytest.mark.sim]

HOME_ALT_M = 180.0


@pytest.fixture(scope="module")
def seed_plans(tmp_path_factory) -> dict[tuple[str, str], Path]:
    """``plan --preset chicago-paper --method seed`` per firmware and vehicle, ending in
    NAV_LOITER_UNLIM as the missions of the reported failures did (``--end-action loiter``)."""
    out = {}
    root = tmp_path_factory.mktemp("plans")
    for fw, veh in (("ardupilot", "copter"), ("ardupilot", "plane"), ("px4", "plane")):
        d = root / f"{fw}-{veh}"
        assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--firmware", fw,
                     "--vehicle", veh, "--end-action", "loiter", "--out", str(d)]) == 0
        out[(fw, veh)] = d
    return out


def _home(plan_dir: Path) -> tuple[float, float, float]:
    plan = load_plan(plan_dir)
    first = next(i for i in plan.mission.items if i.command == 22)
    return first.x / 1e7, first.y / 1e7, HOME_ALT_M


class _Link:
    def __init__(self, sim) -> None:
        self.transport = open_transport(sim.gcs_connection)
        self.hb = HeartbeatSender(self.transport).start()
        self.info = wait_vehicle(self.transport, timeout_s=20.0)

    def client(self, firmware=None, vehicle=None) -> MissionClient:
        return MissionClient(self.transport, self.info.system_id, self.info.component_id,
                             firmware=firmware, vehicle=vehicle)

    def commander(self, firmware, vehicle) -> VehicleCommander:
        return VehicleCommander(self.transport, self.info.system_id, self.info.component_id,
                                firmware=firmware, vehicle=vehicle)

    def close(self) -> None:
        self.hb.stop()
        self.transport.close()


@pytest.fixture
def link_to():
    links = []

    def connect(sim) -> _Link:
        link = _Link(sim)
        links.append(link)
        return link

    yield connect
    for link in links:
        link.close()


@pytest.mark.parametrize("vehicle", ["copter", "plane"])
def test_ardupilot_read_back_reproduces_both_reported_failures(sim_factory, seed_plans, link_to,
                                                                capsys, vehicle):
    plan_dir = seed_plans[("ardupilot", vehicle)]
    sim = sim_factory("ardupilot", vehicle, home=_home(plan_dir), speedup=10.0)
    link = link_to(sim)
    plan = load_plan(plan_dir)
    items = plan.mission.items
    kind = VehicleKind(vehicle)
    result = link.client().upload(items)
    assert result.legacy_requests, "ArduPilot requests uploads with the legacy MISSION_REQUEST"
    back = link.client().download()
    # what the firmware-blind comparison said against the real autopilot
    naive = [str(m) for m in compare_items(items, back)]
    speed = next(i for i in items if i.command == 178)
    assert f"item {speed.seq} frame: sent 2, vehicle has 0" in naive
    if vehicle == "plane":
        loiter = next(i for i in items if i.command == 17)
        assert loiter.param3 == pytest.approx(20.95650431470499)
        assert f"item {loiter.seq} param3: sent {loiter.param3!r}, vehicle has 20.0" in naive
    assert back[0].frame == 0 and back[0].z == pytest.approx(HOME_ALT_M, abs=0.01)
    assert {b.frame for b in back[1:] if b.command != 178} == {3}   # 6 reads back as 3
    # the firmware-aware comparison accepts exactly this read-back
    assert compare_items(items, back, firmware=Firmware.ARDUPILOT, vehicle=kind) == []
    # and the CLI upload (mission and fence, verified) now succeeds
    code = main(["upload", "--connect", sim.gcs_connection, "--fence", str(plan_dir)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "mission: " in out.out and "uploaded and verified" in out.out


def test_arducopter_refuses_to_arm_in_auto_and_before_its_position(sim_factory, seed_plans,
                                                                    link_to):
    plan_dir = seed_plans[("ardupilot", "copter")]
    sim = sim_factory("ardupilot", "copter", home=_home(plan_dir), speedup=10.0,
                      extra_args=["--ekf-delay", "60"])   # 6 s of wall time at 10x
    link = link_to(sim)
    cmd = link.commander(Firmware.ARDUPILOT, VehicleKind.COPTER)
    link.client().upload(load_plan(plan_dir).mission.items)
    rx = TargetReceiver(link.transport, link.info.system_id, link.info.component_id)
    # before the EKF has a position the pre-arm bit already reads healthy ...
    status = rx.wait_for(("SYS_STATUS",), time.monotonic() + 5.0)
    assert status is not None
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_health & prearm
    # ... but GUIDED does not arm: "Need Position Estimate"
    cmd.set_mode(FlightMode.OFFBOARD)
    with pytest.raises(CommandRejected) as info:
        cmd.arm()
    assert info.value.result_name == "MAV_RESULT_FAILED"
    assert sim.state()["sim_time_s"] < 60.0
    assert "STATUSTEXT PreArm: Need Position Estimate" in sim.log_text()
    # AUTO (the old fly flow: upload, AUTO, arm) is refused, and still 20 s later
    cmd.set_mode(FlightMode.MISSION)
    sim.wait_until(lambda s: s["sim_time_s"] > 61.0, sim_s=70.0, what="the EKF position")
    for _ in range(2):
        with pytest.raises(CommandRejected) as info:
            cmd.arm()
        assert info.value.result_name == "MAV_RESULT_FAILED"
        t0 = sim.state()["sim_time_s"]
        sim.wait_until(lambda s, t0=t0: s["sim_time_s"] > t0 + 20.0, sim_s=30.0,
                       what="20 s of sim time")
    assert "STATUSTEXT Arm: Auto mode not armable" in sim.log_text()
    assert not sim.state()["armed"]
    # GUIDED once the position is there: armed
    cmd.set_mode(FlightMode.OFFBOARD)
    cmd.arm()
    assert sim.wait_until(lambda s: s["armed"], sim_s=10.0, what="armed")["mode_name"] == "GUIDED"


def test_px4_stores_do_items_in_the_mission_frame_and_drops_the_takeoff_pitch(sim_factory,
                                                                              seed_plans,
                                                                              link_to):
    plan_dir = seed_plans[("px4", "plane")]
    sim = sim_factory("px4", "plane", home=_home(plan_dir), speedup=10.0)
    link = link_to(sim)
    items = load_plan(plan_dir).mission.items
    take = next(i for i in items if i.command == 22)
    assert take.param1 == 15.0
    client = link.client(Firmware.PX4, VehicleKind.PLANE)
    result = client.upload_verified(items)
    assert result.verified
    back = {b.seq: b for b in result.readback}
    assert back[take.seq].param1 == 0.0 and math.isnan(back[take.seq].param4)
    assert any(f"item {take.seq} param1 15 reads back 0" in n for n in result.notes)
    # a DO command in a global frame is refused by PX4's parser
    bad = tuple(MissionItem(**{**i.__dict__, "frame": 6}) if i.command == 178 else i
                for i in items)
    from gcs_planner.errors import UploadRejected

    with pytest.raises(UploadRejected) as info:
        client.upload(bad)
    assert info.value.result_name == "MAV_MISSION_UNSUPPORTED"


def test_px4_refuses_mission_mode_when_the_first_waypoint_is_too_far(sim_factory, seed_plans,
                                                                     link_to):
    plan_dir = seed_plans[("px4", "plane")]
    lat, lon, alt = _home(plan_dir)
    sim = sim_factory("px4", "plane", home=(lat + 0.0125, lon, alt), speedup=10.0)  # ~1.4 km
    link = link_to(sim)
    link.client().upload(load_plan(plan_dir).mission.items)
    cmd = link.commander(Firmware.PX4, VehicleKind.PLANE)
    with pytest.raises(CommandRejected):
        cmd.set_mode(FlightMode.MISSION)
    log = sim.log_text()
    assert "STATUSTEXT First waypoint too far away: 13" in log and "m, 900 max" in log, log[-2000:]


def _square(firmware: Firmware, lat: float, lon: float, *, takeoff_first: bool = True):
    from gcs_planner.frames import LocalFrame

    frame = LocalFrame(lat, lon)
    rows = []
    if firmware is Firmware.ARDUPILOT:
        rows.append(dict(frame=0, command=16, x=round(lat * 1e7), y=round(lon * 1e7), z=180.0))
    pts = []
    for x, y in ((0, 100), (100, 100), (100, 0)):
        la, lo, _ = frame.enu_to_geodetic(x, y, 0.0)
        pts.append((round(float(la) * 1e7), round(float(lo) * 1e7)))
    take = dict(frame=6, command=22, x=round(lat * 1e7), y=round(lon * 1e7), z=30.0)
    wps = [dict(frame=6, command=16, x=x, y=y, z=30.0) for x, y in pts]
    rows += [take, *wps] if takeoff_first else [wps[0], take, *wps[1:]]
    return tuple(MissionItem(seq=i, current=int(i == 0), **r) for i, r in enumerate(rows))


def test_ardupilot_refuses_nan_params_and_auto_without_a_takeoff(sim_factory, link_to):
    from gcs_planner.errors import UploadRejected

    lat, lon, alt = 41.8781, -87.6298, HOME_ALT_M
    sim = sim_factory("ardupilot", "copter", home=(lat, lon, alt), speedup=10.0)
    link = link_to(sim)
    items = _square(Firmware.ARDUPILOT, lat, lon)
    # AP_Mission::sanity_check_params: NaN only in param4 of NAV_WAYPOINT/LAND/TAKEOFF
    nan_ok = tuple(i if i.command != 16 or i.seq == 0 else
                   MissionItem(**{**i.__dict__, "param4": math.nan}) for i in items)
    link.client().upload(nan_ok)
    bad = tuple(MissionItem(**{**i.__dict__, "param1": math.nan}) if i.seq == 2 else i
                for i in items)
    with pytest.raises(UploadRejected) as info:
        link.client().upload(bad)
    assert info.value.result_name == "MAV_MISSION_INVALID_PARAM1"
    # ModeAuto::init: AUTO entered armed on the ground needs a takeoff first
    no_takeoff = tuple(MissionItem(**{**i.__dict__, "seq": k}) for k, i in
                       enumerate(x for x in items if x.command != 22))
    link.client().upload(no_takeoff)
    cmd = link.commander(Firmware.ARDUPILOT, VehicleKind.COPTER)
    cmd.set_mode(FlightMode.OFFBOARD)
    cmd.arm()
    with pytest.raises(CommandRejected):
        cmd.set_mode(FlightMode.MISSION)
    assert "STATUSTEXT Auto: Missing Takeoff Cmd" in sim.log_text()


def test_px4_feasibility_and_parser_refusals(sim_factory, link_to):
    from gcs_planner.errors import UploadRejected

    lat, lon, alt = 41.8781, -87.6298, HOME_ALT_M
    sim = sim_factory("px4", "copter", home=(lat, lon, alt), speedup=10.0)
    link = link_to(sim)
    client = link.client(Firmware.PX4, VehicleKind.COPTER)
    # position items read back in the _INT frames (int-mode download)
    good = client.upload_verified(_square(Firmware.PX4, lat, lon))
    assert {b.frame for b in good.readback} == {6}
    # NAV_LOITER_TURNS is not a PX4 mission item (parse_mavlink_mission_item)
    turns = tuple(MissionItem(**{**i.__dict__, "command": 18, "param1": 2.0})
                  if i.seq == 2 else i for i in _square(Firmware.PX4, lat, lon))
    with pytest.raises(UploadRejected) as info:
        client.upload(turns)
    assert info.value.result_name == "MAV_MISSION_UNSUPPORTED"
    # checkTakeoff: the takeoff must be the first item with a position
    client.upload(_square(Firmware.PX4, lat, lon, takeoff_first=False))
    with pytest.raises(CommandRejected):
        link.commander(Firmware.PX4, VehicleKind.COPTER).set_mode(FlightMode.MISSION)
    assert "STATUSTEXT Mission rejected: takeoff not first waypoint item" in sim.log_text()
