"""The watch's hold, deterministically (no link, no clock): what it commands for each case the
module documents — LOITER mode when it has read no position yet; a DO_REPOSITION (changing the
mode) to the braking point for a hovering vehicle; for a plane, a circle centred off the
obstacle side so that the circle keeps the clearance the plane had; LOITER mode when the vehicle
refuses the DO_REPOSITION."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from shapely.geometry import Point, box

from gcs_planner.errors import FlightAborted
from gcs_planner.frames import LocalFrame
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.memory import FakeClock
from gcs_planner.link.vehicle import CommandRejected, FlightMode
from gcs_planner.link.watch import (
    FlightWatch,
    WatchAction,
    WatchEventKind,
    WatchGeometry,
    WatchSettings,
)
from gcs_planner.mission.items import Firmware, VehicleKind

FRAME = LocalFrame(41.88, -87.63)
TOWER = box(0.0, 40.0, 60.0, 100.0)  # the plane flies east along y = 0, 40 m south of it


class RecordingCommander:
    def __init__(self, refuse_reposition: bool = False) -> None:
        self.sent: list[tuple] = []
        self.refuse = refuse_reposition
        self.timeout_s, self.retries = 1.5, 5

    def command(self, command, *params, observer=None) -> None:
        self.sent.append(("command", int(command), params))
        if self.refuse and int(command) == mavlink.MAV_CMD_DO_REPOSITION:
            raise CommandRejected("refused", command=int(command),
                                  result_code=mavlink.MAV_RESULT_UNSUPPORTED)

    def set_mode(self, mode: FlightMode) -> None:
        self.sent.append(("mode", mode))


def watch_for(vehicle: VehicleKind, commander: RecordingCommander) -> FlightWatch:
    clock = FakeClock()
    session = SimpleNamespace(
        info=SimpleNamespace(system_id=1, component_id=1), vehicle=vehicle,
        firmware=Firmware.ARDUPILOT, transport=SimpleNamespace(clock=clock),
        commander=lambda: commander)
    geometry = WatchGeometry.build(FRAME, np.array([[-500.0, 0.0], [500.0, 0.0]]), [TOWER])
    return FlightWatch(session, None, WatchSettings(geometry, WatchAction.HOLD,
                                                    tracking_tolerance_m=5.0,
                                                    hold_radius_m=25.0))


def position(x: float, y: float, ve: float = 10.0, vn: float = 0.0):
    lat, lon, _ = FRAME.enu_to_geodetic(x, y, 0.0)
    return mavlink.MAVLink_global_position_int_message(
        1000, int(round(lat * 1e7)), int(round(lon * 1e7)), 200_000, 100_000,
        int(vn * 100), int(ve * 100), 0, 9000)


def fence_breach():
    return mavlink.MAVLink_fence_status_message(1, 1, mavlink.FENCE_BREACH_BOUNDARY, 0)


def feed(watch: FlightWatch, *msgs) -> None:
    for m in msgs:
        m._header = SimpleNamespace(srcSystem=1, srcComponent=1)
        watch.observe(m)


def breach(watch: FlightWatch) -> None:
    feed(watch, fence_breach())
    with pytest.raises(FlightAborted, match="fence breach"):
        watch.check()
    assert watch.summary().events[-1].kind is WatchEventKind.ACTION


def reposition_target(sent) -> tuple[float, float, float]:
    (_, cmd, p), = sent
    assert cmd == mavlink.MAV_CMD_DO_REPOSITION
    assert p[1] == float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
    x, y, _ = FRAME.geodetic_to_enu(p[4], p[5], 0.0)
    return float(x), float(y), float(p[2])


def test_no_position_read_yet_is_loiter_mode():
    cmd = RecordingCommander()
    breach(watch_for(VehicleKind.PLANE, cmd))
    assert cmd.sent == [("mode", FlightMode.HOLD)]


def test_a_copter_repositions_to_where_it_is():
    cmd = RecordingCommander()
    w = watch_for(VehicleKind.COPTER, cmd)
    feed(w, position(30.0, 0.0))
    breach(w)
    x, y, radius = reposition_target(cmd.sent)
    assert math.hypot(x - 30.0, y - 0.0) < 0.05 and radius == 0.0


def test_a_plane_circles_off_the_obstacle_side_keeping_its_clearance():
    cmd = RecordingCommander()
    w = watch_for(VehicleKind.PLANE, cmd)
    feed(w, position(30.0, 0.0))  # 40 m south of the tower, flying east
    breach(w)
    x, y, radius = reposition_target(cmd.sent)
    assert y < -25.0 and abs(x - 30.0) < 0.05  # centred south, away from the tower
    # the whole circle is at least as far from the tower as the plane was
    assert TOWER.distance(Point(x, y)) - abs(radius) >= 40.0 - 0.05
    assert radius == 25.0  # the centre is right of an eastbound plane: clockwise (positive)


def test_a_refused_reposition_falls_back_to_loiter_mode():
    cmd = RecordingCommander(refuse_reposition=True)
    w = watch_for(VehicleKind.COPTER, cmd)
    feed(w, position(30.0, 0.0))
    breach(w)
    assert [s[0] for s in cmd.sent] == ["command", "mode"]
    assert cmd.sent[-1] == ("mode", FlightMode.HOLD)
