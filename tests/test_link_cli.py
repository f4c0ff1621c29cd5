"""``gcs-planner upload`` / ``fly``: argument handling, the unverified-plan refusal, exit codes,
and a real upload through the CLI to the MAVSDK autopilot peer."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from gcs_planner.frames import GeoPoint
from gcs_planner.link.plan_source import load_plan
from gcs_planner.mission.fence import FencePolygon, fence_plan
from gcs_planner.mission.items import (
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    VehicleKind,
)
from gcs_planner.mission.qgc_plan import write_qgc_plan
from gcs_planner.service.cli import main

pytestmark = pytest.mark.integration

HOME = GeoPoint(41.8790, -87.6330, 180.0)


def _mission(firmware: Firmware) -> MissionPlan:
    items = []
    if firmware is Firmware.ARDUPILOT:
        items.append(MissionItem(0, MavFrame.GLOBAL_INT, MavCmd.NAV_WAYPOINT,
                                 x=418_790_000, y=-876_330_000, z=180.0))
    items.append(MissionItem(len(items), MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_TAKEOFF,
                             param1=15.0, x=418_790_000, y=-876_330_000, z=100.0))
    for k in range(1, 4):
        items.append(MissionItem(len(items), MavFrame.GLOBAL_RELATIVE_ALT_INT,
                                 MavCmd.NAV_WAYPOINT, x=418_790_000 + 3000 * k,
                                 y=-876_330_000 + 2000 * k, z=100.0))
    items = [i.with_seq(i.seq, current=1 if i.seq == 0 else 0) for i in items]
    return MissionPlan(tuple(items), firmware=firmware, vehicle=VehicleKind.PLANE, home=HOME)


def _fence(firmware: Firmware) -> MissionPlan:
    poly = FencePolygon(False, ((418_800_000, -876_320_000), (418_805_000, -876_320_000),
                                (418_805_000, -876_314_000)))
    return fence_plan([poly], firmware=firmware, vehicle=VehicleKind.PLANE)


def _plan_dir(tmp_path: Path, plan_json: dict, firmware=Firmware.PX4) -> Path:
    d = tmp_path / "out"
    d.mkdir()
    write_qgc_plan(d / "mission.plan", _mission(firmware), _fence(firmware), HOME)
    (d / "plan.json").write_text(json.dumps(plan_json))
    return d


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_both_subcommands_have_help(capsys):
    for cmd in ("upload", "fly"):
        with pytest.raises(SystemExit) as info:
            main([cmd, "--help"])
        assert info.value.code == 0
        assert "--connect" in capsys.readouterr().out


@pytest.mark.parametrize("method,status", [("optimal", "seed-only"), ("optimal", "failed"),
                                           ("seed", "failed")])
def test_unverified_plan_directory_is_refused_before_connecting(tmp_path, capsys, method,
                                                                 status):
    d = _plan_dir(tmp_path, {"status": status, "method": method,
                             "optimal": {"verified": False, "error": "reintegration 3 m"}})
    # the port is never opened: the refusal comes first
    code = main(["upload", "--connect", "udpin:127.0.0.1:9", str(d)])
    assert code == 5
    err = capsys.readouterr().err
    assert "not verified" in err or "failed" in err
    # the same plan file addressed directly is refused too
    assert main(["upload", "--connect", "udpin:127.0.0.1:9", str(d / "mission.plan")]) == 5


def test_bad_connection_string_is_usage_error(tmp_path, capsys):
    d = _plan_dir(tmp_path, {"status": "ok", "method": "optimal"})
    assert main(["upload", "--connect", "udpin:localhost", str(d)]) == 2
    assert "udpin:HOST:PORT" in capsys.readouterr().err


def test_missing_plan_is_input_error(tmp_path):
    assert main(["upload", "--connect", "udpin:127.0.0.1:9", str(tmp_path / "nope")]) == 3


def test_no_vehicle_is_link_error(tmp_path, capsys):
    d = _plan_dir(tmp_path, {"status": "ok", "method": "optimal"})
    port = _free_udp_port()
    code = main(["upload", "--connect", f"udpin:127.0.0.1:{port}", "--wait-s", "0.5", str(d)])
    assert code == 6
    assert "no vehicle heartbeat" in capsys.readouterr().err


def test_load_plan_reads_directory_plan_and_waypoints(tmp_path):
    from gcs_planner.mission.waypoints_file import write_waypoints

    d = _plan_dir(tmp_path, {"status": "ok", "method": "seed"})
    plan = load_plan(d)
    assert plan.plan_dir == d and plan.has_fence
    assert plan.mission.firmware is Firmware.PX4 and len(plan.mission.items) == 4
    # the same .plan converted for ArduPilot gets a home item at seq 0
    ap = load_plan(d / "mission.plan", firmware=Firmware.ARDUPILOT)
    assert len(ap.mission.items) == 5
    wp = write_waypoints(tmp_path / "m.waypoints", _mission(Firmware.ARDUPILOT))
    plan = load_plan(wp)
    assert plan.fence is None and len(plan.mission.items) == 5


@pytest.mark.sim
def test_cli_upload_mission_and_fence_to_mavsdk_autopilot(tmp_path, capsys):
    pytest.importorskip("mavsdk")
    from test_link_mavsdk_peer import FIELDS, MavsdkAutopilot

    d = _plan_dir(tmp_path, {"status": "ok", "method": "optimal"})
    port = _free_udp_port()
    peer = MavsdkAutopilot(port)
    try:
        peer.next_event("ready")
        code = main(["upload", "--connect", f"udpin:127.0.0.1:{port}", "--fence",
                     "--tlog", str(tmp_path / "s.tlog"), str(d)])
        out = capsys.readouterr().out
        assert code == 0, out
        assert "mission: 4 items uploaded and verified" in out
        assert "fence: 3 items uploaded and verified" in out
        plan = load_plan(d)
        got_mission = peer.next_event("incoming")["items"]
        got_fence = peer.next_event("incoming")["items"]
        for sent, got in ((plan.mission.items, got_mission), (plan.fence.items, got_fence)):
            assert len(got) == len(sent)
            for a, b in zip(sent, got, strict=True):
                for f in FIELDS:
                    assert float(getattr(a, f)) == pytest.approx(float(b[f]), rel=1e-6), f
        assert (tmp_path / "s.tlog").stat().st_size > 0
    finally:
        peer.stop()


@pytest.mark.parametrize("firmware", [Firmware.PX4, Firmware.ARDUPILOT])
def test_session_upload_and_fly_mission_on_memory_link(firmware):
    from gcs_planner.link.dialect import mavlink
    from gcs_planner.link.fake_vehicle import ScriptedVehicle
    from gcs_planner.link.memory import FakeClock, MemoryTransport
    from gcs_planner.link.plan_source import LoadedPlan
    from gcs_planner.link.session import VehicleSession
    from gcs_planner.link.vehicle import VehicleInfo

    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    vehicle = ScriptedVehicle(veh, fly_item_interval_s=2.0)
    autopilot = (mavlink.MAV_AUTOPILOT_PX4 if firmware is Firmware.PX4
                 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    info = VehicleInfo(1, 1, autopilot, mavlink.MAV_TYPE_FIXED_WING, 0, 0)
    session = VehicleSession.attach(gcs, info)
    assert session.firmware is firmware
    plan = LoadedPlan(_mission(firmware), _fence(firmware), Path("memory.plan"))
    results = session.upload(plan, fence=True)
    assert [r.verified for r in results] == [True, True]
    assert len(vehicle.mission) == len(plan.mission.items)
    events = []
    reached = session.fly_mission(plan.mission, progress=events.append)
    first = 1 if firmware is Firmware.ARDUPILOT else 0
    assert reached == list(range(first, len(plan.mission.items)))
    assert vehicle.armed
    cmds = [c for c, _ in vehicle.commands]
    assert cmds.index(mavlink.MAV_CMD_DO_SET_MODE) < cmds.index(mavlink.MAV_CMD_MISSION_START)
    assert session.read_home().lat_deg == pytest.approx(41.879)
