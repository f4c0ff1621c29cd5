"""Connection strings, the pymavlink transport over UDP loopback (MAVLink 2, GCS ids, heartbeat,
tlog of both directions), and the vehicle command helpers."""

from __future__ import annotations

import socket

import pytest

from gcs_planner.errors import ConfigError, LinkError
from gcs_planner.link.connection import LinkKind, parse_connection
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.vehicle import (
    CommandRejected,
    FlightMode,
    MissionFollower,
    VehicleCommander,
    mode_parameters,
    wait_vehicle,
)
from gcs_planner.mission.items import Firmware, VehicleKind

pytestmark = pytest.mark.integration


@pytest.mark.parametrize(
    ("text", "kind", "host", "port"),
    [("udpin:0.0.0.0:14550", LinkKind.UDPIN, "0.0.0.0", 14550),
     ("udpout:127.0.0.1:14551", LinkKind.UDPOUT, "127.0.0.1", 14551),
     ("udp:127.0.0.1:14552", LinkKind.UDPIN, "127.0.0.1", 14552),
     ("tcp:127.0.0.1:5760", LinkKind.TCP, "127.0.0.1", 5760),
     ("tcpin:localhost:5761", LinkKind.TCPIN, "localhost", 5761)],
)
def test_network_forms(text, kind, host, port):
    spec = parse_connection(text)
    assert (spec.kind, spec.host, spec.port) == (kind, host, port)
    assert spec.to_pymavlink() == f"{kind.value}:{host}:{port}"


def test_serial_form():
    spec = parse_connection("/dev/ttyUSB0,57600")
    assert (spec.kind, spec.device, spec.baud) == (LinkKind.SERIAL, "/dev/ttyUSB0", 57600)
    assert str(spec) == "/dev/ttyUSB0,57600"
    assert parse_connection("COM3,115200").device == "COM3"


@pytest.mark.parametrize(
    ("text", "why"),
    [("", "empty"), ("udpin:0.0.0.0", "PORT"), ("udpout:127.0.0.1:0", "outside"),
     ("udpin:127.0.0.1:70000", "outside"), ("tcp:127.0.0.1:abc", "not a number"),
     ("ftp:host:21", "unknown scheme"), ("/dev/ttyUSB0", "baud"), ("/dev/ttyUSB0,fast", "baud"),
     ("/dev/ttyUSB0,-5", "baud"), ("udpin::14550", "bad host"), ("udpin:bad host:1", "bad host"),
     ("hello", "not a connection")],
)
def test_bad_strings_give_config_error_listing_forms(text, why):
    with pytest.raises(ConfigError) as info:
        parse_connection(text)
    assert why in str(info.value) and "udpin:HOST:PORT" in str(info.value)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_pymavlink_transport_loopback_mavlink2_ids_heartbeat_and_tlog(tmp_path):
    from pymavlink import mavutil

    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport

    port = _free_udp_port()
    tlog = tmp_path / "session.tlog"
    gcs = open_transport(f"udpin:127.0.0.1:{port}", tlog_path=tlog)
    veh = open_transport(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        veh.send(veh.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                          mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0))
        info = wait_vehicle(gcs, timeout_s=5.0)
        assert (info.system_id, info.component_id) == (1, 1)
        assert info.firmware is Firmware.PX4 and info.vehicle is VehicleKind.COPTER
        hb = HeartbeatSender(gcs)
        assert hb.tick() and not hb.tick()  # 1 Hz: the second one is not due yet
        got = None
        for _ in range(20):
            got = veh.recv(0.5)
            if got is not None and got.get_type() == "HEARTBEAT":
                break
        assert got is not None and got.get_type() == "HEARTBEAT"
        assert (got.get_srcSystem(), got.get_srcComponent()) == (255, 190)
        assert got.type == mavlink.MAV_TYPE_GCS
        assert got.get_msgbuf()[0] == 253  # MAVLink 2 magic
    finally:
        gcs.close()
        veh.close()
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    kinds = []
    while (m := log.recv_match()) is not None:
        kinds.append((m.get_type(), m.get_srcSystem()))
    log.close()
    assert ("HEARTBEAT", 1) in kinds and ("HEARTBEAT", 255) in kinds  # both directions


def test_open_transport_rejects_bad_strings_before_opening():
    from gcs_planner.link.pymavlink_transport import open_transport

    with pytest.raises(ConfigError):
        open_transport("udpin:127.0.0.1")


def test_mode_parameters_per_firmware():
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert mode_parameters(Firmware.PX4, VehicleKind.PLANE, FlightMode.OFFBOARD) == (flag, 6, 0)
    assert mode_parameters(Firmware.PX4, VehicleKind.PLANE, FlightMode.MISSION) == (flag, 4, 4)
    assert mode_parameters(Firmware.ARDUPILOT, VehicleKind.PLANE, FlightMode.OFFBOARD)[1] == 15
    assert mode_parameters(Firmware.ARDUPILOT, VehicleKind.COPTER, FlightMode.OFFBOARD)[1] == 4
    assert mode_parameters(Firmware.ARDUPILOT, VehicleKind.PLANE, FlightMode.MISSION)[1] == 10
    assert mode_parameters(Firmware.ARDUPILOT, VehicleKind.COPTER, FlightMode.MISSION)[1] == 3


def test_commands_arm_mode_start_and_rejection():
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    vehicle = ScriptedVehicle(veh)
    cmd = VehicleCommander(gcs, 1, 1, firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.PLANE)
    cmd.arm()
    assert vehicle.armed
    cmd.set_mode(FlightMode.MISSION)
    assert vehicle.custom_mode == 10
    cmd.start_mission(0, 5)
    assert vehicle.commands[-1][0] == mavlink.MAV_CMD_MISSION_START
    cmd.disarm()
    assert not vehicle.armed

    def refuse(msg):
        if msg.get_type() == "COMMAND_LONG":
            veh.send(veh.mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_DENIED, 0, 0,
                                                255, 190))

    veh.handler = refuse
    with pytest.raises(CommandRejected, match="MAV_RESULT_DENIED"):
        cmd.arm()
    veh.handler = lambda msg: None
    with pytest.raises(LinkError, match="no COMMAND_ACK"):
        VehicleCommander(gcs, 1, 1, retries=2).arm()
    confirmations = [m.confirmation for m in gcs.sent[-3:]]
    assert confirmations == [0, 1, 2]


def test_mission_follower_until_last_item():
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    for seq in range(5):
        clock.call_at(1.0 + seq, lambda s=seq: veh.send(veh.mav.mission_current_encode(s)))
        clock.call_at(1.5 + seq, lambda s=seq: veh.send(veh.mav.mission_item_reached_encode(s)))
    events = []
    reached = MissionFollower(gcs, 1, 1, last_seq=4).follow(events.append)
    assert reached == [0, 1, 2, 3, 4]
    assert events[-1].reached == 4 and events[-1].last == 4


def test_mission_follower_stall_is_a_link_error():
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    clock.call_at(1.0, lambda: veh.send(veh.mav.mission_item_reached_encode(0)))
    with pytest.raises(LinkError, match="no mission progress"):
        MissionFollower(gcs, 1, 1, last_seq=3, stall_timeout_s=5.0).follow()


def test_set_param_roundtrip_and_refusal():
    from gcs_planner.link.vehicle import set_param

    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    vehicle = ScriptedVehicle(veh)
    assert set_param(gcs, 1, 1, "COM_OF_LOSS_T", 1.0) == pytest.approx(1.0)
    assert vehicle.params["COM_OF_LOSS_T"] == pytest.approx(1.0)
    with pytest.raises(LinkError, match="keeps 0"):
        set_param(gcs, 1, 1, "RO_THING", 3.0, retries=1)
    with pytest.raises(ConfigError):
        set_param(gcs, 1, 1, "A_NAME_FAR_TOO_LONG", 1.0)
