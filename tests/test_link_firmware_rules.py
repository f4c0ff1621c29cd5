"""Firmware-aware read-back (gcs_planner.link.firmware_rules + readback.compare_items): the
storage rules of ArduPilot (AP_Mission.cpp) and PX4 (mavlink_mission.cpp) are accepted, and a
real difference still fails."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from gcs_planner.link.firmware_rules import expected_readback, rules_for
from gcs_planner.link.readback import compare_items, storage_notes
from gcs_planner.mission.items import Firmware, MissionItem, VehicleKind

LAT, LON = 418_781_000, -876_298_000
AP, PX4 = Firmware.ARDUPILOT, Firmware.PX4
PLANE, COPTER = VehicleKind.PLANE, VehicleKind.COPTER


def _mission(firmware: Firmware, *, loiter_m: float = 20.95650431470499) -> tuple:
    rows = []
    if firmware is AP:
        rows.append(dict(frame=0, command=16, x=LAT, y=LON, z=180.0))
    yaw = math.nan if firmware is PX4 else 0.0
    rows += [
        dict(frame=6, command=22, param1=15.0, param4=yaw, x=LAT, y=LON, z=55.88),
        dict(frame=2, command=178, param1=1.0, param2=8.533, param3=-1.0),
        dict(frame=6, command=16, param2=12.5, param4=yaw, x=LAT + 9000, y=LON, z=55.88),
        dict(frame=6, command=16, param4=yaw, x=LAT + 9000, y=LON + 12000, z=55.88),
        dict(frame=6, command=17, param3=loiter_m, param4=yaw, x=LAT, y=LON + 12000, z=55.88),
    ]
    return tuple(MissionItem(seq=i, current=int(i == 0), **r) for i, r in enumerate(rows))


def _stored(firmware, vehicle, items, *, home=(LAT + 50, LON - 50, 181.5)):
    """The read-back a real vehicle of this firmware gives (its own storage, home at seq 0)."""
    rules = rules_for(firmware, vehicle)
    out = [expected_readback(rules, i).item for i in items]
    if firmware is AP:
        out[0] = replace(items[0], x=home[0], y=home[1], z=home[2], frame=0)
    return tuple(out)


@pytest.mark.parametrize("firmware, vehicle", [(AP, PLANE), (AP, COPTER), (PX4, PLANE),
                                               (PX4, COPTER)])
def test_firmware_storage_is_accepted_and_was_a_mismatch_before(firmware, vehicle):
    items = _mission(firmware)
    back = _stored(firmware, vehicle, items)
    assert compare_items(items, back, firmware=firmware, vehicle=vehicle) == []
    # the generic (firmware-blind) comparison is what failed against the real autopilot
    naive = compare_items(items, back)
    assert naive, "the firmware's storage should differ from the upload somewhere"
    if firmware is AP:
        assert any(m.seq == 2 and m.field == "frame" and m.received == 0 for m in naive)
        if vehicle is PLANE:
            assert any(m.seq == 5 and m.field == "param3" and m.received == 20.0 for m in naive)


def test_ardupilot_reads_do_commands_back_with_frame_0_and_relative_frames_as_3():
    items = _mission(AP)
    back = _stored(AP, COPTER, items)
    assert back[2].frame == 0 and (back[2].x, back[2].y, back[2].z) == (0, 0, 0.0)
    assert {b.frame for b in back[1:] if b.command != 178} == {3}
    assert all(b.autocontinue == 1 for b in back)


def test_ardupilot_plane_loiter_radius_whole_metres_is_a_note():
    items = _mission(AP)
    notes = storage_notes(items, firmware=AP, vehicle=PLANE)
    assert any("item 5 param3 20.9565 reads back 20" in n and "whole metres" in n
               and "AP_Mission.cpp" in n for n in notes)


@pytest.mark.parametrize("firmware, vehicle", [(AP, PLANE), (AP, COPTER), (PX4, PLANE)])
@pytest.mark.parametrize("change", ["moved", "command", "datum", "radius", "altitude", "speed"])
def test_a_real_difference_still_fails(firmware, vehicle, change):
    items = _mission(firmware)
    back = list(_stored(firmware, vehicle, items))
    first = 1 if firmware is AP else 0
    k = first + 2  # a waypoint
    if change == "moved":
        back[k] = replace(back[k], x=back[k].x + 20)          # ~2 m north
        field = "x"
    elif change == "command":
        back[k] = replace(back[k], command=19)
        field = "command"
    elif change == "datum":
        back[k] = replace(back[k], frame=0)                   # AMSL instead of above home
        field = "frame"
    elif change == "radius":
        k = first + 4
        back[k] = replace(back[k], param3=35.0)
        field = "param3"
    elif change == "altitude":
        back[k] = replace(back[k], z=back[k].z + 0.5)
        field = "z"
    else:
        k = first + 1
        back[k] = replace(back[k], param2=12.0)
        field = "param2"
    got = compare_items(items, tuple(back), firmware=firmware, vehicle=vehicle)
    assert [(m.seq, m.field) for m in got] == [(k, field)]


def test_ardupilot_altitude_is_kept_in_whole_centimetres():
    items = _mission(AP)
    wp = replace(items[3], z=55.8849)
    exp = expected_readback(rules_for(AP, COPTER), wp)
    assert exp.item.z == pytest.approx(55.88)
    back = replace(wp, frame=3, param2=0.0, z=55.88)
    assert compare_items((wp,), (back,), firmware=AP, vehicle=COPTER) == []
    assert compare_items((wp,), (replace(back, z=55.86),), firmware=AP, vehicle=COPTER)


def test_px4_drops_takeoff_pitch_and_wraps_yaw():
    rules = rules_for(PX4, PLANE)
    take = MissionItem(seq=0, frame=6, command=22, param1=15.0, param4=-90.0, x=LAT, y=LON, z=30)
    exp = expected_readback(rules, take)
    assert exp.item.param1 == 0.0 and exp.item.param4 == pytest.approx(270.0)
    back = replace(take, param1=0.0, param4=270.0)
    assert compare_items((take,), (back,), firmware=PX4, vehicle=PLANE) == []
    assert compare_items((take,), (replace(back, param4=180.0),), firmware=PX4, vehicle=PLANE)
    nan_yaw = replace(take, param4=math.nan)
    assert compare_items((nan_yaw,), (replace(nan_yaw, param1=0.0),), firmware=PX4) == []
    assert compare_items((nan_yaw,), (replace(nan_yaw, param1=0.0, param4=0.0),), firmware=PX4)


def test_ardupilot_home_is_command_and_frame_only():
    items = _mission(AP)
    back = list(_stored(AP, COPTER, items))
    assert compare_items(items, tuple(back), firmware=AP, vehicle=COPTER) == []
    back[0] = replace(back[0], command=22)
    assert [(m.seq, m.field) for m in compare_items(items, tuple(back), firmware=AP,
                                                    vehicle=COPTER)] == [(0, "command")]


def test_unknown_vehicle_tries_both_ardupilot_vehicles():
    items = _mission(AP)
    for vehicle in (PLANE, COPTER):
        back = _stored(AP, vehicle, items)
        assert compare_items(items, back, firmware=AP) == []
