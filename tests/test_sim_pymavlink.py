"""A plain pymavlink ground station against the sim: identity, parameters, capabilities,
commands, the mission protocol (MISSION_ITEM_INT and legacy), and a flown mission."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.frames import LocalFrame
from sim.gcs import MiniGcs

pytestmark = [pytest.mark.sim]

HOME = (41.8781, -87.6298, 180.0)


def _wp(frame: LocalFrame, x: float, y: float, alt: float, cmd: int = 16) -> tuple:
    lat, lon, _ = frame.enu_to_geodetic(x, y, 0.0)
    return (3, cmd, 0.0, 0.0, 0.0, 0.0, round(float(lat) * 1e7), round(float(lon) * 1e7), alt)


def test_identity_params_capabilities_and_acks(sim_factory):
    sim = sim_factory("px4", "copter", speedup=5.0)
    with MiniGcs(sim.gcs_connection) as gcs:
        hb = gcs.connect()
        assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR
        assert hb.get_msgbuf()[0] == 0xFD                         # MAVLink 2 on the wire
        ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, 148)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        ver = (gcs.seen["AUTOPILOT_VERSION"] or [gcs.wait("AUTOPILOT_VERSION", 3.0)])[-1]
        assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert gcs.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == 0
        assert gcs.command(31337).result == mav.MAV_RESULT_UNSUPPORTED
        # parameters: full list, read one, set one
        gcs.m.mav.param_request_list_send(1, 1)
        first = gcs.wait("PARAM_VALUE", 3.0)
        names = {first.param_id}
        while len(names) < first.param_count:
            msg = gcs.wait("PARAM_VALUE", 2.0)
            assert msg is not None, f"parameter list stalled at {sorted(names)}"
            names.add(msg.param_id)
        assert {"NAV_ACC_RAD", "MPC_XY_CRUISE", "MAV_SYS_ID"} <= names
        gcs.m.mav.param_set_send(1, 1, b"NAV_ACC_RAD", 4.5, mav.MAV_PARAM_TYPE_REAL32)
        echo = gcs.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == "NAV_ACC_RAD")
        assert echo.param_value == pytest.approx(4.5)
        gcs.m.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
        assert gcs.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == "MPC_XY_CRUISE") is not None
        # modes: PX4 custom main/sub mode packing in the heartbeat
        frame = LocalFrame(HOME[0], HOME[1])
        assert gcs.upload([_wp(frame, 0, 0, 10, 22), _wp(frame, 30, 0, 10)]).result == 0
        ack = gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4)      # AUTO.MISSION
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        hb = gcs.wait("HEARTBEAT", 3.0, lambda m: m.custom_mode == (4 << 16) | (4 << 24))
        assert hb is not None
        ack = gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)      # OFFBOARD without setpoints
        assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
        for kind in ("SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE",
                     "VFR_HUD", "HOME_POSITION", "EXTENDED_SYS_STATE", "GPS_RAW_INT"):
            assert gcs.wait(kind, 6.0) is not None, kind


def test_ardupilot_legacy_client_full_flight(sim_factory):
    sim = sim_factory("ardupilot", "copter", speedup=25.0)
    frame = LocalFrame(HOME[0], HOME[1])
    items = [(0, 16, 0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2]),
             _wp(frame, 0, 0, 15, 22), _wp(frame, 0, 60, 15), _wp(frame, 60, 60, 20),
             _wp(frame, 60, 0, 20), (3, 20, 0, 0, 0, 0, 0, 0, 0.0)]
    with MiniGcs(sim.gcs_connection) as gcs:
        hb = gcs.connect()
        assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
        out = gcs.upload(items, legacy=True)
        assert out.result == mav.MAV_MISSION_ACCEPTED
        assert gcs.seen["MISSION_REQUEST"], "ArduPilot flavour should switch to MISSION_REQUEST"
        legacy = gcs.download(legacy=True)
        assert [m.command for m in legacy] == [16, 22, 16, 16, 16, 20]
        assert legacy[0].frame == mav.MAV_FRAME_GLOBAL and legacy[0].z == pytest.approx(180.0)
        ints = gcs.download()
        for got, sent in zip(ints[2:5], items[2:5], strict=True):  # legacy float32: ~0.5 m
            assert abs(got.x - sent[6]) <= 60 and abs(got.y - sent[7]) <= 60
        # set current, then back to the first item
        gcs.m.mav.mission_set_current_send(1, 1, 3)
        assert gcs.wait("MISSION_CURRENT", 3.0, lambda m: m.seq == 3) is not None
        ack = gcs.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 1)
        assert ack.result == 0
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        ack = gcs.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
        assert ack.result == 0
        reached = []
        while len(reached) < 5:
            msg = gcs.wait("MISSION_ITEM_REACHED", 30.0 * sim.speedup, sim=sim)
            assert msg is not None, f"stalled after {reached}; {sim.state()}"
            reached.append(msg.seq)
        assert reached == [1, 2, 3, 4, 5]
        st = sim.wait_for(lambda s: not s["armed"], 30.0)     # RTL lands and disarms
        assert st["on_ground"] and abs(st["x_m"]) < 3 and abs(st["y_m"]) < 3
        texts = [m.text for m in gcs.seen["STATUSTEXT"]]
        assert "Armed" in texts and "Disarmed" in texts
        # clear-all keeps home at seq 0
        gcs.m.mav.mission_clear_all_send(1, 1, 0)
        assert gcs.wait("MISSION_ACK", 3.0).type == 0
        assert len(gcs.download()) == 1


def test_mission_nacks_over_the_wire(sim_factory):
    sim = sim_factory("px4", "plane", speedup=5.0, extra_args=["--max-items", "8"])
    frame = LocalFrame(HOME[0], HOME[1])
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        too_many = [_wp(frame, 10 * i, 0, 30) for i in range(9)]
        assert gcs.upload(too_many).result == mav.MAV_MISSION_NO_SPACE
        bad_cmd = [_wp(frame, 0, 0, 30), (2, 31337, 0, 0, 0, 0, 0, 0, 0.0)]
        assert gcs.upload(bad_cmd).result == mav.MAV_MISSION_UNSUPPORTED
        bad_frame = [_wp(frame, 0, 0, 30), (1, 16, 0, 0, 0, 0, 100, 100, -30.0)]
        assert gcs.upload(bad_frame).result == mav.MAV_MISSION_UNSUPPORTED_FRAME
        # out of sequence: answer the request for 0 with item 1
        gcs.m.mav.mission_count_send(1, 1, 2, 0)
        assert gcs.wait("MISSION_REQUEST_INT", 3.0).seq == 0
        gcs.m.mav.mission_item_int_send(1, 1, 1, *_wp(frame, 0, 0, 30)[:2], 0, 1, 0, 0, 0, 0,
                                        *_wp(frame, 0, 0, 30)[6:], 0)
        assert gcs.wait("MISSION_ACK", 3.0).type == mav.MAV_MISSION_INVALID_SEQUENCE
        assert sim.state()["mission_count"] == 0                 # nothing stored
        # fence and rally have their own storage
        fence = [(0, 5003, 50.0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), 0.0)]
        assert gcs.upload(fence, mission_type=1).result == 0
        rally = [(3, 5100, 0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), 40.0)]
        assert gcs.upload(rally, mission_type=2).result == 0
        st = sim.state()
        assert (st["fence_count"], st["rally_count"], st["mission_count"]) == (1, 1, 0)
        assert len(gcs.download(mission_type=1)) == 1


def test_reverse_topology_sim_sends_to_a_listening_gcs(sim_factory):
    with MiniGcs("udpin:127.0.0.1:0") as gcs:
        port = gcs.m.port.getsockname()[1]
        sim = sim_factory("px4", "plane", speedup=5.0,
                          extra_args=["--connect", f"udpout:127.0.0.1:{port}"])
        assert sim.gcs_connection == f"udpin:127.0.0.1:{port}"
        hb = gcs.wait("HEARTBEAT", 10.0)
        assert hb is not None and hb.autopilot == mav.MAV_AUTOPILOT_PX4
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0


def test_cli_help_and_bad_arguments():
    import subprocess
    import sys
    ok = subprocess.run([sys.executable, "-m", "sim", "--help"], capture_output=True, text=True,
                        timeout=60)
    assert ok.returncode == 0 and "--autopilot" in ok.stdout and "udpin" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "sim", "--connect", "tcp:1.2.3.4:5"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "udpin" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "sim", "--loss", "1.5"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2


def test_signing_key_signs_replies_and_drops_unsigned(sim_factory):
    key = bytes(range(32))
    sim = sim_factory("ardupilot", "copter", speedup=5.0, signing_key=key)
    with MiniGcs(sim.gcs_connection) as unsigned:
        unsigned.connect()                                   # the vehicle still talks...
        assert unsigned.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=1) is None
    assert sim.state()["signing_rejected"] > 0 and not sim.state()["armed"]
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.m.setup_signing(key, sign_outgoing=True)
        hb = gcs.connect()
        assert hb.get_signed()                               # ...and signs what it sends
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert sim.state()["armed"]


def test_fixtures_start_two_sims_on_free_ports_and_stop_them(sim_ardupilot, sim_px4):
    assert sim_ardupilot.port != sim_px4.port
    for sim, autopilot in ((sim_ardupilot, mav.MAV_AUTOPILOT_ARDUPILOTMEGA),
                           (sim_px4, mav.MAV_AUTOPILOT_PX4)):
        with MiniGcs(sim.gcs_connection) as gcs:
            assert gcs.connect().autopilot == autopilot
    pid = sim_px4.pid
    assert sim_px4.stop() == 0 and not sim_px4.running()
    import os
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_guided_global_int_position_and_local_velocity_setpoints(sim_factory):
    sim = sim_factory("ardupilot", "copter", speedup=10.0)
    frame = LocalFrame(HOME[0], HOME[1])
    lat, lon, _ = frame.enu_to_geodetic(40.0, 30.0, 0.0)
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4).result == 0          # GUIDED
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10).result == 0
        sim.wait_for(lambda s: s["alt_rel_m"] > 9.0, 20.0)
        gcs.m.mav.set_position_target_global_int_send(
            0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b0000_1111_1111_1000,
            round(float(lat) * 1e7), round(float(lon) * 1e7), 15.0, 0, 0, 0, 0, 0, 0, 0, 0)
        st = sim.wait_for(lambda s: abs(s["x_m"] - 40) < 1 and abs(s["y_m"] - 30) < 1
                          and abs(s["alt_rel_m"] - 15) < 0.5, 30.0)
        assert st["mode_name"] == "GUIDED"
        # velocity in LOCAL_NED: 3 m/s north, held by repeating it (GUIDED expires it after 3 s)
        end = sim.sim_time_s() + 10.0          # 10 s of sim time, however loaded the machine
        while sim.sim_time_s() < end:
            gcs.m.mav.set_position_target_local_ned_send(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000_1111_1100_0111, 0, 0, 0, 3.0, 0, 0,
                0, 0, 0, 0, 0)
            gcs.poll(0.05)
        st = sim.state()
        assert st["speed_m_s"] == pytest.approx(3.0, abs=0.3)
        assert abs(math.sin(st["heading_rad"]) - 1.0) < 0.02               # ENU heading north
        st = sim.wait_for(lambda s: s["speed_m_s"] < 0.2, 20.0)            # expired: it stops
        assert st["mode_name"] == "GUIDED"
