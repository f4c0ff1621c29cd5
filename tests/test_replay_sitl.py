"""Against the real SITL process: the golden recorder still produces replayable sessions, and a
flight of a plan directory, recorded to tlog by the sim, replays with ``--plan``.

The plan is the small hand-made L-shaped plan of ``replay_fixtures/plan_fixture.py`` until the
plan pipeline's Chicago plan is wired in (the same calls apply: ``compare_flight(plan_dir,
read_log(tlog))``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from replay_fixtures.plan_fixture import CLEARANCE_M, CORNERS_XY_M, FRAME, ORIGIN, write_plan_dir
from replay_fixtures.record import fixture_mission, record

from gcs_planner.link.mission_client import MissionClient
from gcs_planner.link.replay import ReplayTransport, load_session
from gcs_planner.mission.items import MissionItem
from gcs_planner.replay.conformance import compare_flight
from gcs_planner.replay.logread import read_log
from gcs_planner.service import cli

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def test_recorder_output_replays(tmp_path: Path) -> None:
    summary = record("sitl_px4_copter", out_dir=tmp_path)
    session = load_session(tmp_path / "sitl_px4_copter.tlog")
    transport = ReplayTransport(session)
    result = MissionClient(transport, summary["vehicle_system"], 1).upload(fixture_mission("px4"))
    transport.assert_replayed()
    assert result.count == summary["upload"]["count"] == 5


def _plan_mission(alt_m: float) -> tuple[MissionItem, ...]:
    lat0, lon0 = int(round(ORIGIN[0] * 1e7)), int(round(ORIGIN[1] * 1e7))
    items = [MissionItem(seq=0, frame=0, command=16, x=lat0, y=lon0, z=180.0),
             MissionItem(seq=1, frame=3, command=22, x=lat0, y=lon0, z=alt_m, current=1)]
    for x, y in CORNERS_XY_M[1:]:
        lat, lon, _ = FRAME.enu_to_geodetic(x, y, 0.0)
        items.append(MissionItem(seq=len(items), frame=3, command=16, x=int(round(float(lat) * 1e7)),
                                 y=int(round(float(lon) * 1e7)), z=alt_m))
    return tuple(items)


def test_sitl_flight_of_a_plan_replays_with_plan(tmp_path: Path, capsys) -> None:
    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport
    from gcs_planner.link.vehicle import FlightMode, MissionFollower, VehicleCommander, wait_vehicle
    from gcs_planner.mission.items import Firmware, VehicleKind
    from sim.testing import SimProcess

    plan_dir = write_plan_dir(tmp_path / "plan")
    tlog = tmp_path / "flight.tlog"
    items = _plan_mission(60.0)
    with SimProcess(autopilot="ardupilot", vehicle="copter", home=(ORIGIN[0], ORIGIN[1], 180.0),
                    speedup=25.0, tlog=tlog,
                    extra_args=["--auto-options", "1"]) as sim:  # arms in AUTO (AUTO_OPTIONS)
        transport = open_transport(sim.gcs_connection)
        try:
            with HeartbeatSender(transport):
                info = wait_vehicle(transport, timeout_s=20.0)
                MissionClient(transport, info.system_id, info.component_id).upload(items)
                cmd = VehicleCommander(transport, info.system_id, info.component_id,
                                       firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.COPTER)
                cmd.set_mode(FlightMode.MISSION)
                cmd.arm()
                cmd.start_mission()
                MissionFollower(transport, info.system_id, info.component_id,
                                last_seq=len(items) - 1, stall_timeout_s=30.0
                                ).follow(total_timeout_s=120.0)
        finally:
            transport.close()
    report = read_log(tlog)
    assert [t.count for t in report.uploads()] == [len(items)]
    assert report.items_reached and report.items_reached[-1].seq == len(items) - 1
    conf = compare_flight(plan_dir, report)
    assert conf.reached_goal
    assert conf.min_obstacle_distance_m >= CLEARANCE_M - 1.0
    assert conf.cross_track_max_m < 15.0
    out = tmp_path / "out"
    assert cli.main(["replay", str(tlog), "--plan", str(plan_dir), "--json",
                     "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["conformance"]["min_obstacle_distance_m"] >= CLEARANCE_M - 1.0
    assert (out / "replay.png").exists()
