"""Independent client: the ``mavsdk`` package (4.x, cmavsdk) as ground station against the sim.

MAVSDK discovers the autopilot, uploads a mission through mission_raw, arms through action,
starts the mission (it sets AUTO / AUTO.MISSION with DO_SET_MODE the way it does for real
ArduPilot / PX4), and MISSION_ITEM_REACHED for every navigation item arrives through
mavlink_direct.
"""

from __future__ import annotations

import json
import time

import pytest

from gcs_planner.frames import LocalFrame

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action.action import Action  # noqa: E402
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect  # noqa: E402
from mavsdk.plugins.mission_raw.mission_raw import MissionItem, MissionRaw  # noqa: E402

HOME = (41.8781, -87.6298, 180.0)

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def _mission(autopilot: str) -> list[MissionItem]:
    frame = LocalFrame(HOME[0], HOME[1])
    rows = []
    if autopilot == "ardupilot":  # ArduPilot: seq 0 is home
        rows.append((0, 16, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2]))
    # the takeoff item carries the home position: PX4's feasibility check measures its
    # distance from the vehicle (0/0 would be "10 000 km away")
    rows.append((3, 22, round(HOME[0] * 1e7), round(HOME[1] * 1e7), 30.0))
    for x, y in ((0.0, 150.0), (200.0, 150.0), (200.0, 350.0)):
        lat, lon, _ = frame.enu_to_geodetic(x, y, 0.0)
        rows.append((3, 16, round(float(lat) * 1e7), round(float(lon) * 1e7), 30.0))
    return [MissionItem(seq=i, frame=f, command=c, current=int(i == 0), autocontinue=1, x=x, y=y,
                        z=z, mission_type=0) for i, (f, c, x, y, z) in enumerate(rows)]


@pytest.mark.parametrize("autopilot, vehicle", [("ardupilot", "plane"), ("px4", "copter"),
                                                ("px4", "plane")])
def test_mavsdk_uploads_arms_starts_and_sees_every_item_reached(sim_factory, autopilot, vehicle):
    sim = sim_factory(autopilot, vehicle, speedup=25.0)
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(drone.add_any_connection(sim.mavsdk_connection)) == 0
        system = drone.first_autopilot(15.0)
        assert system is not None, "MAVSDK never discovered the sim"
        assert int(system.autopilot_type()) == (2 if autopilot == "ardupilot" else 1)
        assert int(system.vehicle_type()) == (2 if vehicle == "plane" else 3)
        mission_raw, action, direct = MissionRaw(system), Action(system), MavlinkDirect(system)
        reached: list[int] = []
        direct.subscribe_message("MISSION_ITEM_REACHED",
                                 lambda msg, _ud: reached.append(json.loads(msg.fields_json)["seq"]))
        items = _mission(autopilot)
        mission_raw.upload_mission(items)
        back = mission_raw.download_mission()
        assert [(i.command, i.x, i.y) for i in back][1:] == [(i.command, i.x, i.y)
                                                              for i in items][1:]
        action.arm()
        mission_raw.start_mission()
        first = 1 if autopilot == "ardupilot" else 0
        expected = list(range(first, len(items)))
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and sorted(set(reached)) != expected:
            time.sleep(0.1)
        assert sorted(set(reached)) == expected
        assert reached == sorted(reached)                 # in mission order
        state = sim.state()
        assert state["armed"] and state["mission_status"] == "complete"
    finally:
        drone.destroy()


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavsdk_action_takeoff_goto_rtl_copter(sim_factory, autopilot):
    sim = sim_factory(autopilot, "copter", speedup=20.0)
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        drone.add_any_connection(sim.mavsdk_connection)
        system = drone.first_autopilot(15.0)
        assert system is not None
        action = Action(system)
        action.arm()
        action.takeoff()                                  # GUIDED takeoff / AUTO.TAKEOFF
        sim.wait_for(lambda s: s["alt_rel_m"] > 1.5 and not s["on_ground"], 20.0)
        action.goto_location(41.8790, -87.6298, HOME[2] + 20.0, 0.0)   # DO_REPOSITION, ~100 m N
        st = sim.wait_for(lambda s: abs(s["y_m"] - 100.0) < 2.0 and abs(s["alt_rel_m"] - 20) < 1,
                          30.0)
        assert st["mode_name"] in ("GUIDED", "HOLD")
        action.return_to_launch()
        st = sim.wait_for(lambda s: not s["armed"], 40.0)  # copter RTL lands and disarms
        assert st["on_ground"] and abs(st["y_m"]) < 3.0
    finally:
        drone.destroy()
