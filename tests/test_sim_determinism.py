"""In-process flight tests (no sockets): determinism of the fixed-step model, offboard tracking,
and the mission executor's item handling."""

from __future__ import annotations

import math

import pytest

from gcs_planner.frames import LocalFrame
from sim.dynamics import VehicleProfile
from sim.flight import FlightController
from sim.mission_server import StoredItem
from sim.modes import Mode, ModeCodec
from sim.params import ParamStore

HOME = (41.8781, -87.6298, 180.0)
FRAME = LocalFrame(HOME[0], HOME[1])


def _vehicle(autopilot="px4", vehicle="plane") -> FlightController:
    profile = VehicleProfile.plane() if vehicle == "plane" else VehicleProfile.copter()
    params = ParamStore(autopilot, vehicle, 1, profile.cruise_m_s)
    return FlightController(profile, ModeCodec(autopilot, vehicle), params, FRAME, HOME[2])


def _item(seq, x, y, alt, cmd=16, p1=0.0) -> StoredItem:
    lat, lon, _ = FRAME.enu_to_geodetic(x, y, 0.0)
    return StoredItem(seq, 3, cmd, 0, 1, p1, 0.0, 0.0, 0.0, round(float(lat) * 1e7),
                      round(float(lon) * 1e7), alt, 0)


def _fly(fc: FlightController, seconds: float, dt: float = 0.02) -> list[tuple]:
    track = []
    for _ in range(int(round(seconds / dt))):
        fc.step(dt)
        track.append((fc.state.x_m, fc.state.y_m, fc.state.alt_rel_m, fc.state.heading_rad))
    return track


def _mission_run():
    fc = _vehicle()
    fc.mission.load([_item(0, 0, 0, 30, 22), _item(1, 0, 200, 30), _item(2, 200, 200, 40),
                     _item(3, 200, 0, 30), _item(4, 0, 0, 30, 17)])
    fc.arm(True)
    assert fc.set_mode(Mode.MISSION)[0]
    track = _fly(fc, 150.0)
    reached = [e[1] for e in fc.events if e[0] == "reached"]
    return track, reached


def test_fixed_step_flight_is_deterministic():
    a, ra = _mission_run()
    b, rb = _mission_run()
    assert a == b and ra == rb == [0, 1, 2, 3, 4]


def test_copter_offboard_tracks_a_moving_position_velocity_setpoint():
    fc = _vehicle("px4", "copter")
    fc.arm(True)
    radius, omega, dt = 30.0, 0.1, 0.02
    errors = []
    t = 0.0
    fc.set_setpoint((radius, 0.0, 10.0), (0.0, 0.0, 0.0))
    assert fc.set_mode(Mode.OFFBOARD)[0]
    for k in range(int(120 / dt)):
        t = k * dt
        if k % 5 == 0:     # 10 Hz setpoints on a circle at 3 m/s
            pos = (radius * math.cos(omega * t), radius * math.sin(omega * t), 10.0)
            vel = (-radius * omega * math.sin(omega * t), radius * omega * math.cos(omega * t), 0.0)
            fc.set_setpoint(pos, vel)
        fc.step(dt)
        if t > 60:
            errors.append(math.hypot(fc.state.x_m - pos[0], fc.state.y_m - pos[1]))
    assert fc.mode == Mode.OFFBOARD and fc.offboard_failsafes == 0
    assert max(errors) < 2.0
    assert abs(fc.state.alt_rel_m - 10.0) < 0.5


def test_plane_offboard_velocity_setpoints_and_loss_failsafe_action():
    fc = _vehicle("px4", "plane")
    fc.params.set("COM_OBL_RC_ACT", 3)             # RTL on offboard loss
    fc.arm(True)
    fc.set_setpoint(None, (8.0, 0.0, 2.0))         # ENU: east at 8 m/s, climbing 2 m/s
    assert fc.set_mode(Mode.OFFBOARD)[0]
    for k in range(int(30 / 0.02)):
        if k % 10 == 0:
            fc.set_setpoint(None, (8.0, 0.0, 2.0) if k < 1000 else (8.0, 0.0, 0.0))
        fc.step(0.02)
    assert abs(math.cos(fc.state.heading_rad) - 1.0) < 0.01
    assert fc.state.speed_m_s == pytest.approx(8.0, abs=0.1)
    assert fc.state.alt_rel_m > 20
    _fly(fc, 0.6)
    assert fc.mode == Mode.RTL and fc.offboard_failsafes == 1
    texts = [e[2] for e in fc.events if e[0] == "text"]
    assert any("offboard" in t.lower() for t in texts)


def test_ardupilot_copter_guided_takeoff_and_land_disarms():
    fc = _vehicle("ardupilot", "copter")
    fc.arm(True)
    assert not fc.takeoff(10.0)[0]                 # not in GUIDED
    assert fc.set_mode(Mode.OFFBOARD)[0]
    assert fc.takeoff(10.0)[0]
    _fly(fc, 15.0)
    assert fc.state.alt_rel_m == pytest.approx(10.0, abs=0.5)
    assert not fc.arm(False)[0]                    # no disarming in the air
    assert fc.set_mode(Mode.LAND)[0]
    _fly(fc, 30.0)
    assert fc.state.on_ground and not fc.armed


def test_mission_do_items_jump_and_speed():
    fc = _vehicle("px4", "copter")
    jump = StoredItem(3, 2, 177, 0, 1, 1.0, 1.0, 0, 0, 0, 0, 0.0, 0)     # back to seq 1, once
    speed = StoredItem(1, 2, 178, 0, 1, 1.0, 8.0, -1, 0, 0, 0, 0.0, 0)
    fc.mission.load([_item(0, 0, 0, 10, 22), speed, _item(2, 0, 40, 10), jump,
                     _item(4, 40, 40, 10)])
    fc.arm(True)
    fc.set_mode(Mode.MISSION)
    _fly(fc, 120.0)
    reached = [e[1] for e in fc.events if e[0] == "reached"]
    assert reached == [0, 2, 2, 4]
    assert fc.cruise_m_s == pytest.approx(8.0)
    assert fc.mission.status == "complete"


def test_copter_hold_from_full_speed_converges_instead_of_orbiting():
    fc = _vehicle("px4", "copter")
    fc.arm(True)
    fc.set_setpoint(None, (0.0, 5.0, 1.0))
    fc.set_mode(Mode.OFFBOARD)
    for k in range(int(10 / 0.02)):
        if k % 5 == 0:
            fc.set_setpoint(None, (0.0, 5.0, 1.0))
        fc.step(0.02)
    assert fc.state.speed_m_s == pytest.approx(5.0, abs=0.1)
    fc.set_mode(Mode.HOLD)
    _fly(fc, 20.0)
    assert fc.state.speed_m_s < 0.05
    assert math.hypot(fc.state.x_m - fc.hold_xy[0], fc.state.y_m - fc.hold_xy[1]) < 0.5


def test_plane_loiter_here_item_circles_a_fixed_point():
    fc = _vehicle("px4", "plane")
    here = StoredItem(1, 3, 17, 0, 1, 0, 0, 0, 0, 0, 0, 30.0, 0)   # loiter unlimited at 0/0
    fc.mission.load([_item(0, 0, 0, 30, 22), here])
    fc.arm(True)
    fc.set_mode(Mode.MISSION)
    _fly(fc, 40.0)
    track = _fly(fc, 120.0)
    xs = [p[0] for p in track]
    ys = [p[1] for p in track]
    assert max(xs) - min(xs) < 2 * 80 + 20 and max(ys) - min(ys) < 2 * 80 + 20  # NAV_LOITER_RAD
