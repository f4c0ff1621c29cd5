"""Offboard streamer: type mask, rate, hold-before-start, and the ≥ 1 s pre-stream before the
mode request (in-memory transport)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from gcs_planner.errors import ConfigError
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.offboard import (
    TYPE_MASK_POS_VEL_YAW,
    TYPE_MASK_POS_YAW,
    OffboardStreamer,
    fly_offboard,
)
from gcs_planner.link.transport import SystemClock
from gcs_planner.link.vehicle import PX4_MAIN_OFFBOARD, VehicleCommander
from gcs_planner.mission.items import Firmware, VehicleKind


def line_schedule(duration_s: float = 2.0, rate_hz: float = 10.0):
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    n = 10.0 * t
    return SimpleNamespace(
        t_s=t, north_m=n, east_m=np.zeros_like(t), down_m=np.full_like(t, -50.0),
        vn_m_s=np.full_like(t, 10.0), ve_m_s=np.zeros_like(t), vd_m_s=np.zeros_like(t),
        yaw_rad=np.zeros_like(t), rate_hz=rate_hz)


def test_type_mask_is_position_velocity_yaw():
    # bits set = ignored: accelerations and yaw rate only
    assert TYPE_MASK_POS_VEL_YAW == 64 | 128 | 256 | 2048
    for bit in (1, 2, 4, 8, 16, 32, 1024):
        assert not TYPE_MASK_POS_VEL_YAW & bit


def test_tick_streams_at_rate_holds_first_until_begin_and_last_after_end():
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    got = []
    veh.handler = got.append
    s = OffboardStreamer(gcs, 1, 1, line_schedule(), rate_hz=10.0)
    for _ in range(200):  # 2 s of 10 ms steps before begin
        s.tick()
        clock.sleep(0.01)
    assert 19 <= len(got) <= 21
    assert all(m.x == 0.0 for m in got)
    m = got[0]
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    # before begin the first setpoint is held as a position only (no velocity to chase)
    assert m.type_mask == TYPE_MASK_POS_YAW
    assert (m.target_system, m.target_component) == (1, 1)
    assert m.z == pytest.approx(-50.0)
    s.begin()
    got.clear()
    for _ in range(300):
        s.tick()
        clock.sleep(0.01)
    assert got[0].type_mask == TYPE_MASK_POS_VEL_YAW and got[0].vx == pytest.approx(10.0)
    norths = [m.x for m in got]
    assert norths == sorted(norths)
    assert norths[-1] == pytest.approx(20.0)  # the last setpoint holds after the end
    assert s.finished
    assert s.max_gap_s() <= 0.1 + 1e-9


def test_setpoint_interpolation_and_time_scale():
    clock = FakeClock()
    gcs, _ = MemoryTransport.pair(clock)
    s = OffboardStreamer(gcs, 1, 1, line_schedule(), time_scale=4.0)
    assert s.period_s == pytest.approx(1 / 40)
    sp = s.setpoint_at(0.55)
    assert sp.north_m == pytest.approx(5.5)
    s.begin()
    clock.sleep(0.25)
    assert s.elapsed_s() == pytest.approx(1.0)


def test_mission_setpoint_schedule_shape_is_accepted():
    from gcs_planner.mission.setpoints import setpoints_from_arrays

    t = np.linspace(0, 5, 11)
    sched = setpoints_from_arrays(t, 10 * t, np.zeros_like(t), np.zeros_like(t),
                                  np.full_like(t, 10.0), alt_rel_home_m=50.0)
    clock = FakeClock()
    gcs, _ = MemoryTransport.pair(clock)
    s = OffboardStreamer(gcs, 1, 1, sched)
    sp = s.setpoint_at(2.0)
    # ENU x (east) 20 m -> NED east 20 m; heading 0 (east) -> NED yaw pi/2
    assert sp.east_m == pytest.approx(20.0) and sp.down_m == pytest.approx(-50.0)
    assert sp.yaw_rad == pytest.approx(math.pi / 2)
    assert sp.ve_m_s == pytest.approx(10.0, abs=1e-9)


def test_rate_below_2_hz_is_refused():
    gcs, _ = MemoryTransport.pair(FakeClock())
    with pytest.raises(ConfigError, match="2 Hz"):
        OffboardStreamer(gcs, 1, 1, line_schedule(), rate_hz=1.5)


@pytest.mark.parametrize("firmware", [Firmware.PX4, Firmware.ARDUPILOT])
def test_fly_offboard_prestreams_then_requests_mode_and_stops(firmware):
    gcs, veh = MemoryTransport.pair(SystemClock())
    vehicle = ScriptedVehicle(veh)
    streamer = OffboardStreamer(gcs, 1, 1, line_schedule(duration_s=1.0), rate_hz=10.0)
    cmd = VehicleCommander(gcs, 1, 1, firmware=firmware, vehicle=VehicleKind.COPTER)
    report = fly_offboard(streamer, cmd, prestream_s=1.0, takeoff_alt_m=50.0)
    times = gcs.sent_times_s
    kinds = [m.get_type() for m in gcs.sent]
    first_sp = times[kinds.index("SET_POSITION_TARGET_LOCAL_NED")]
    set_mode = [t for m, t in zip(gcs.sent, times, strict=True)
                if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE]
    assert set_mode[0] - first_sp >= 1.0
    assert report.max_gap_s < 0.5  # >= 2 Hz throughout
    assert report.setpoints_sent >= 15
    expected_mode = PX4_MAIN_OFFBOARD if firmware is Firmware.PX4 else 4  # copter GUIDED
    modes = [int(p[1]) for c, p in vehicle.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
    assert modes[0] == expected_mode
    assert vehicle.armed
    takeoffs = [c for c, _ in vehicle.commands if c == mavlink.MAV_CMD_NAV_TAKEOFF]
    assert len(takeoffs) == (1 if firmware is Firmware.ARDUPILOT else 0)
    n_after = len(gcs.sent)
    SystemClock().sleep(0.3)
    assert len(gcs.sent) == n_after  # stopped cleanly


def test_mode_matches_per_firmware():
    from gcs_planner.link.vehicle import FlightMode, mode_matches

    px4_offboard = 6 << 16
    px4_hold = (4 << 16) | (3 << 24)
    assert mode_matches(Firmware.PX4, VehicleKind.COPTER, FlightMode.OFFBOARD, px4_offboard)
    assert not mode_matches(Firmware.PX4, VehicleKind.COPTER, FlightMode.OFFBOARD, px4_hold)
    assert mode_matches(Firmware.PX4, VehicleKind.PLANE, FlightMode.HOLD, px4_hold)
    assert mode_matches(Firmware.ARDUPILOT, VehicleKind.PLANE, FlightMode.OFFBOARD, 15)
    assert mode_matches(Firmware.ARDUPILOT, VehicleKind.COPTER, FlightMode.OFFBOARD, 4)
    assert not mode_matches(Firmware.ARDUPILOT, VehicleKind.COPTER, FlightMode.OFFBOARD, 5)


def test_failsafe_during_offboard_is_reported_and_stream_stops():
    from gcs_planner.errors import LinkError
    from gcs_planner.link.session import VehicleSession
    from gcs_planner.link.vehicle import FlightMode, VehicleInfo

    gcs, veh = MemoryTransport.pair(SystemClock())
    vehicle = ScriptedVehicle(veh)
    base = vehicle._on_message
    count = {"sp": 0}

    def handler(msg):
        base(msg)
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            count["sp"] += 1
            mode = 6 << 16 if count["sp"] < 14 else (4 << 16) | (3 << 24)
            if count["sp"] == 14:
                veh.send(veh.mav.statustext_encode(4, b"Failsafe: offboard setpoints lost"))
            if count["sp"] % 3 == 0:
                veh.send(veh.mav.heartbeat_encode(2, mavlink.MAV_AUTOPILOT_PX4, 0, mode, 4))

    veh.handler = handler
    info = VehicleInfo(1, 1, mavlink.MAV_AUTOPILOT_PX4, 2, 0, 0)
    session = VehicleSession.attach(gcs, info)
    streamer = OffboardStreamer(gcs, 1, 1, line_schedule(duration_s=5.0), rate_hz=10.0)
    with pytest.raises(LinkError, match="left offboard mode.*offboard setpoints lost"):
        fly_offboard(streamer, session.commander(), prestream_s=1.0,
                     wait_step=session._watch_mode(FlightMode.OFFBOARD))
    n_after = len(gcs.sent)
    SystemClock().sleep(0.3)
    assert len(gcs.sent) == n_after  # the stream was stopped on the error path
