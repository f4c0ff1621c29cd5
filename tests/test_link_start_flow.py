"""The start flow per firmware and vehicle (VehicleSession.start_mission), against the strict
sim over UDP: ArduCopter arms in GUIDED (waiting out "Need Position Estimate"), takes off, then
AUTO; ArduPlane's RTL item ends the flight in RTL; a vehicle already flying switches to the new
mission or is refused; a failed start leaves nothing half-started."""

from __future__ import annotations

import pytest

from gcs_planner.errors import LinkError
from gcs_planner.frames import LocalFrame
from gcs_planner.link.session import VehicleSession
from gcs_planner.link.start import StartRefused, StartStepKind
from gcs_planner.link.vehicle import FlightMode
from gcs_planner.mission.items import Firmware, MissionItem, MissionPlan, VehicleKind

pytestmark = [pytest.mark.sim, pytest.mark.slow]

HOME = (41.8781, -87.6298, 180.0)


def _mission(firmware: Firmware, vehicle: VehicleKind, *, rtl: bool = False,
             corners=((0, 0), (0, 150), (150, 150), (150, 0)), alt_m: float = 30.0,
             offset_m: float = 0.0) -> MissionPlan:
    frame = LocalFrame(HOME[0], HOME[1])

    def geo(x, y):
        lat, lon, _ = frame.enu_to_geodetic(x + offset_m, y + offset_m, 0.0)
        return round(float(lat) * 1e7), round(float(lon) * 1e7)

    rows = []
    if firmware is Firmware.ARDUPILOT:
        rows.append(dict(frame=0, command=16, x=round(HOME[0] * 1e7), y=round(HOME[1] * 1e7),
                         z=HOME[2]))
    x0, y0 = geo(*corners[0])
    rows.append(dict(frame=6, command=22, param1=15.0 if vehicle is VehicleKind.PLANE else 0.0,
                     x=x0, y=y0, z=alt_m))
    rows.append(dict(frame=2, command=178, param1=1.0, param2=12.0, param3=-1.0))
    for c in corners[1:]:
        x, y = geo(*c)
        rows.append(dict(frame=6, command=16, x=x, y=y, z=alt_m))
    if rtl:
        rows.append(dict(frame=2, command=20))
    else:
        x, y = geo(*corners[-1])
        rows.append(dict(frame=6, command=17, param3=40.0 if vehicle is VehicleKind.PLANE
                         else 0.0, x=x, y=y, z=alt_m))
    items = tuple(MissionItem(seq=i, current=int(i == 0), **r) for i, r in enumerate(rows))
    return MissionPlan(items, firmware=firmware, vehicle=vehicle)


def _upload(session: VehicleSession, mission: MissionPlan) -> None:
    session.mission_client().upload_verified(mission.items)


def test_arducopter_waits_for_its_position_then_guided_takeoff_auto(sim_factory):
    # 30 s of sim time at 5x: 6 s of wall time, far more than connecting and uploading take,
    # so the flow meets the refusal however busy the machine is
    sim = sim_factory("ardupilot", "copter", home=HOME, speedup=5.0,
                      extra_args=["--ekf-delay", "30"])
    mission = _mission(Firmware.ARDUPILOT, VehicleKind.COPTER)
    steps = []
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, mission)
        reached = session.fly_mission(mission, on_step=steps.append, stall_timeout_s=60.0,
                                      total_timeout_s=600.0)
    kinds = [s.kind for s in steps]
    assert reached[-1] == len(mission.items) - 1
    assert StartStepKind.ARM_WAIT in kinds, "the EKF delay was not seen"
    wait = next(s for s in steps if s.kind is StartStepKind.ARM_WAIT)
    assert "Need Position Estimate" in wait.detail
    order = [StartStepKind.SET_CURRENT, StartStepKind.MODE, StartStepKind.ARM,
             StartStepKind.TAKEOFF, StartStepKind.CLIMB, StartStepKind.MODE,
             StartStepKind.MISSION_START, StartStepKind.STARTED]
    assert [k for k in kinds if k in order] == order
    assert [s.detail for s in steps if s.kind is StartStepKind.MODE] == ["offboard mode",
                                                                         "mission mode"]
    assert "Arm: Auto mode not armable" not in sim.log_text()


def test_arducopter_arm_wait_is_bounded_in_vehicle_time_and_says_what_it_waited_for(
        sim_factory):
    sim = sim_factory("ardupilot", "copter", home=HOME, speedup=20.0,
                      extra_args=["--ekf-delay", "600"])
    mission = _mission(Firmware.ARDUPILOT, VehicleKind.COPTER)
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, mission)
        with pytest.raises(LinkError) as info:
            session.start_mission(mission, arm_wait_s=10.0)
    msg = str(info.value)
    assert "of vehicle time" in msg and "Need Position Estimate" in msg
    st = sim.state()
    assert not st["armed"] and st["sim_time_s"] < 120.0


def test_arduplane_rtl_item_switches_mode_and_the_flight_still_completes(sim_factory):
    sim = sim_factory("ardupilot", "plane", home=HOME, speedup=30.0)
    mission = _mission(Firmware.ARDUPILOT, VehicleKind.PLANE, rtl=True,
                       corners=((0, 0), (0, 300), (300, 300)))
    steps = []
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, mission)
        follower = session.mission_follower(mission, stall_timeout_s=60.0)
        report = session.start_mission(mission, on_step=steps.append)
        reached = follower.follow(total_timeout_s=600.0)
    assert report.path == "ground"
    assert [s.detail for s in steps if s.kind is StartStepKind.MODE] == ["mission mode"]
    assert follower.rtl_seen
    assert reached[-1] == len(mission.items) - 2     # the RTL item itself is never "reached"
    assert sim.state()["mode_name"] == "RTL"


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_and_start_on_a_vehicle_already_flying_a_mission(sim_factory, autopilot):
    fw = Firmware(autopilot)
    sim = sim_factory(autopilot, "copter", home=HOME, speedup=20.0)
    first = _mission(fw, VehicleKind.COPTER, corners=((0, 0), (0, 400), (400, 400)))
    second = _mission(fw, VehicleKind.COPTER, corners=((0, 0), (-100, 50), (-100, 150)),
                      alt_m=35.0)
    steps = []
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, first)
        session.start_mission(first)
        sim.wait_until(lambda s: s["mission_current"] >= first.items[-2].seq - 1
                       and s["alt_rel_m"] > 20.0, sim_s=300.0, what="first mission under way")
        _upload(session, second)
        report = session.start_mission(second, on_step=steps.append)
        reached = session.mission_follower(second).follow(total_timeout_s=600.0)
    assert report.path == "airborne"
    kinds = [s.kind for s in steps]
    assert StartStepKind.ARM not in kinds and StartStepKind.TAKEOFF not in kinds
    assert reached[-1] == len(second.items) - 1
    st = sim.state()
    assert st["armed"] and st["mission_status"] in ("active", "complete")


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_start_is_refused_on_a_vehicle_returning_home(sim_factory, autopilot):
    fw = Firmware(autopilot)
    sim = sim_factory(autopilot, "copter", home=HOME, speedup=20.0)
    mission = _mission(fw, VehicleKind.COPTER, corners=((0, 0), (0, 400), (400, 400)))
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, mission)
        session.start_mission(mission)
        sim.wait_until(lambda s: s["alt_rel_m"] > 20.0, sim_s=120.0, what="climb")
        session.commander().set_mode(FlightMode.RTL)
        with pytest.raises(StartRefused):  # what fly / upload --start ask before uploading
            session.check_startable(mission)
        with pytest.raises(StartRefused) as info:
            session.start_mission(mission)
    assert "RTL" in str(info.value) and "refusing" in str(info.value)
    assert sim.state()["mode"] == "rtl"        # left as it was


def test_px4_refusal_leaves_nothing_half_started(sim_factory):
    sim = sim_factory("px4", "plane", home=HOME, speedup=20.0)
    mission = _mission(Firmware.PX4, VehicleKind.PLANE, offset_m=1500.0)   # first WP 2 km away
    steps = []
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, mission)
        with pytest.raises(LinkError) as info:
            session.start_mission(mission, on_step=steps.append)
    assert "First waypoint too far away" in str(info.value)
    assert StartStepKind.ARM not in [s.kind for s in steps]
    st = sim.state()
    assert not st["armed"] and st["mode"] != "mission"


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_cli_upload_start_and_fly_on_a_vehicle_already_flying(sim_factory, tmp_path, capsys,
                                                              autopilot):
    """Issue 13 item 6 through the CLI: ``upload --start`` and then ``fly`` on a copter that is
    already flying a mission (near its start, so the pre-flight checks pass): each switches the
    airborne vehicle to its mission without arming or taking off again."""
    from gcs_planner.frames import GeoPoint
    from gcs_planner.mission import write_qgc_plan
    from gcs_planner.service.cli import main

    fw = Firmware(autopilot)
    sim = sim_factory(autopilot, "copter", home=HOME, speedup=5.0)
    first = _mission(fw, VehicleKind.COPTER, alt_m=30.0,
                     corners=((0, 0), (0, 50), (50, 50), (50, 0), (0, 0), (0, 50), (50, 50)))
    with VehicleSession.connect(sim.gcs_connection, wait_s=20.0) as session:
        _upload(session, first)
        session.start_mission(first)
    sim.wait_until(lambda s: s["alt_rel_m"] > 20.0, sim_s=120.0, what="airborne")
    missions = {"second": _mission(fw, VehicleKind.COPTER, alt_m=35.0,
                                   corners=((0, 0), (-40, 20), (-40, 50))),
                "third": _mission(fw, VehicleKind.COPTER, alt_m=32.0,
                                  corners=((0, 0), (30, -30), (30, -60)))}
    files = {name: write_qgc_plan(tmp_path / f"{name}.plan", m, None, GeoPoint(*HOME))
             for name, m in missions.items()}
    code = main(["upload", "--connect", sim.gcs_connection, "--start", "--yes",
                 str(files["second"])])
    out = capsys.readouterr()
    assert code == 0, out.err + out.out
    assert "mission started" in out.out and "pre-flight checks:" in out.out
    st = sim.state()
    assert st["armed"] and st["mode"] == "mission" and st["alt_rel_m"] > 20.0
    assert st["mission_count"] == len(missions["second"].items)
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", str(files["third"])])
    out = capsys.readouterr()
    assert code == 0, out.err + out.out
    assert "start: state: " in out.out and "airborne" in out.out
    assert "start: arm" not in out.out and "start: takeoff" not in out.out
    assert "start: started: mission running from item" in out.out and "(was airborne)" in out.out
    assert "mission complete" in out.out
