"""How each firmware stores a mission item, and what it reads back: the sim's copy of the rules.

The mission server keeps every uploaded item in the form the real firmware would read it back
(so the sim also *flies* what the firmware would fly: a loiter radius in whole metres, say).
The rules come from the firmwares' own source (the conformance table ``sim/CONFORMANCE.md``
lists each with its file and test); they are written here independently of the ground station's
read-back rules (``gcs_planner/link/firmware_rules.py``) so a test of one against the other means
something.

ArduPilot (``libraries/AP_Mission/AP_Mission.cpp``: ``mavlink_int_to_mission_cmd`` packs an item
into a 15-byte ``Mission_Command``; ``mission_cmd_to_mavlink_int`` unpacks it;
``libraries/GCS_MAVLink/MissionItemProtocol_Waypoints.cpp``: ``get_item``):

- ``sanity_check_params``: NaN is refused (MAV_MISSION_INVALID_PARAMn) except param4 of
  NAV_WAYPOINT / NAV_LAND / NAV_TAKEOFF; ±inf always refused; NaN or |z| ≥ 83 km altitude of a
  location command: MAV_MISSION_INVALID_PARAM7.
- Location commands (``stored_in_location``) keep lat/lon (int32 degE7) and the altitude in
  whole centimetres (``alt = z * 100``, truncated); frames 0/2/5 store "absolute", 3/6
  "relative", 10/11 "terrain"; any other frame: MAV_MISSION_UNSUPPORTED_FRAME.  They read back
  as frame GLOBAL (0) / GLOBAL_RELATIVE_ALT (3) / GLOBAL_TERRAIN_ALT (10): never the _INT numbers.
- Other commands keep no frame or position: they read back frame 0, x = y = z = 0.
- One 16-bit ``p1`` per command: NAV_WAYPOINT — Plane: param2 acceptance radius and param3
  pass-by distance as bytes (whole metres, at most 255), param1 dropped; Copter: param1 hold time
  in whole seconds, param2–4 dropped.  NAV_LOITER_UNLIM: |param3| in whole metres, sign kept as
  the direction.  NAV_TAKEOFF: param1 (pitch) in whole degrees.  NAV_LAND: param1 whole metres;
  param4 reads back ±1 (direction).  DO_CHANGE_SPEED: param1 as a byte, param2/param3 as float.
- ``autocontinue`` always reads back 1; seq 0 always reads back the vehicle's home
  (``read_cmd_from_storage(0)``: NAV_WAYPOINT, frame 0, altitude AMSL), whatever was uploaded.

PX4 (``src/modules/mavlink/mavlink_mission.cpp``: ``parse_mavlink_mission_item`` /
``format_mavlink_mission_item``):

- Position items in frames 0/3 (and 5/6 in int mode); DO items only in MAV_FRAME_MISSION (2);
  anything else MAV_MISSION_UNSUPPORTED_FRAME.  A command outside the branch's list:
  MAV_MISSION_UNSUPPORTED (e.g. DO_CHANGE_SPEED sent with a global frame, NAV_LOITER_TURNS).
- Position items read back with the _INT frame numbers in int mode (3 → 6), lat/lon exactly;
  only the parameters the item type keeps: NAV_WAYPOINT param1/2/4, NAV_LOITER_UNLIM param3/4,
  NAV_TAKEOFF param4 only (the pitch is dropped), NAV_LAND param2/4; yaw (param4) is stored in
  radians wrapped to [0, 2π) and reads back in degrees in [0, 360); NaN stays NaN.
- DO items keep all seven parameters (floats).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

if TYPE_CHECKING:
    from sim.mission_server import StoredItem

ACCEPTED = mav.MAV_MISSION_ACCEPTED
LOCATION_ALT_MAX_M = 83000.0

#: AP_Mission::stored_in_location (the commands that keep a Location).
AP_LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 189, 191, 201,
                                  84, 85, 94})
#: Commands AP_Mission::mavlink_int_to_mission_cmd knows (the rest: MAV_MISSION_UNSUPPORTED).
AP_COMMANDS = AP_LOCATION_COMMANDS | {20, 93, 112, 114, 115, 176, 177, 178, 181, 182, 183, 184,
                                      202, 203, 205, 206, 207, 208, 210, 211, 212, 213, 222,
                                      194, 215, 83, 3000, 42600}
_AP_NAN_OK_PARAM4 = frozenset({16, 21, 22, 84})
_AP_FRAME_KIND = {0: "abs", 2: "abs", 5: "abs", 3: "rel", 6: "rel", 10: "terrain", 11: "terrain"}

#: parse_mavlink_mission_item: commands of the position branch and of the MAV_FRAME_MISSION one.
PX4_POSITION_COMMANDS = frozenset({16, 17, 19, 21, 22, 31, 84, 85, 195, 201, 4501, 5000, 5001,
                                   5002, 5003, 5004, 5100})
PX4_MISSION_FRAME_COMMANDS = frozenset({177, 195, 201, 42600, 211, 178, 179, 189, 2003, 203, 204,
                                        205, 1000, 1001, 2000, 2001, 2500, 2501, 200, 206, 260,
                                        214, 530, 534, 3000, 93, 20, 196, 197, 112, 114, 187})
PX4_POSITION_FRAMES = frozenset({0, 3, 5, 6})


def _f32(value: float) -> float:
    return float(np.float32(value))


def _u16(value: float) -> int:
    """C's float → uint16_t for the in-range values a mission uses (truncation toward zero)."""
    if not math.isfinite(value) or value <= 0:
        return 0
    return int(value) & 0xFFFF


def _u8(value: float) -> int:
    return _u16(value) & 0xFF


def store(autopilot: str, vehicle: str, item: StoredItem) -> tuple[int, StoredItem]:
    """(MAV_MISSION_RESULT, the item as the firmware would read it back) for a MISSION item."""
    if autopilot == "ardupilot":
        return _store_ardupilot(vehicle, item)
    return _store_px4(item)


# --- ArduPilot --------------------------------------------------------------------------------
def _ap_param_check(it: StoredItem) -> int:
    params = (it.param1, it.param2, it.param3, it.param4)
    results = (mav.MAV_MISSION_INVALID_PARAM1, mav.MAV_MISSION_INVALID_PARAM2,
               mav.MAV_MISSION_INVALID_PARAM3, mav.MAV_MISSION_INVALID_PARAM4)
    for i, (value, result) in enumerate(zip(params, results, strict=True)):
        nan_ok = i == 3 and it.command in _AP_NAN_OK_PARAM4
        if math.isinf(value) or (math.isnan(value) and not nan_ok):
            return result
    return ACCEPTED


def _store_ardupilot(vehicle: str, it: StoredItem) -> tuple[int, StoredItem]:
    if it.command not in AP_COMMANDS:
        return mav.MAV_MISSION_UNSUPPORTED, it
    result = _ap_param_check(it)
    if result != ACCEPTED:
        return result, it
    c = it.command
    p = [0.0, 0.0, 0.0, 0.0]
    if c == 16:
        if vehicle == "plane":
            p[1], p[2] = float(min(255, _u16(it.param2))), float(min(255, _u16(it.param3)))
        else:
            p[0] = float(_u16(it.param1))
    elif c == 17:
        r = float(_u16(abs(it.param3)))
        p[2] = -r if it.param3 < 0 else r
    elif c == 18:
        turns, radius = _u8(it.param1), min(255, _u16(abs(it.param3)))
        p[0], p[2] = float(turns), float(-radius if it.param3 < 0 else radius)
        p[3] = 1.0 if it.param4 > 0 else 0.0
    elif c == 19:
        p[0] = float(_u16(it.param1))
        p[2] = -1.0 if it.param3 < 0 else 1.0
        p[3] = 1.0 if it.param4 > 0 else 0.0
    elif c == 21:
        p[0] = float(_u16(it.param1))
        p[3] = -1.0 if (math.isfinite(it.param4) and it.param4 < 0) else 1.0
    elif c in (22, 30, 82, 92, 176, 179, 201, 207):
        p[0] = float(_u16(it.param1))
    elif c == 31:
        r = float(_u16(abs(it.param2)))
        p[1] = -r if it.param2 < 0 else r
        p[3] = 1.0 if it.param4 > 0 else 0.0
    elif c == 178:
        p[0], p[1], p[2] = float(_u8(it.param1)), _f32(it.param2), _f32(it.param3)
    elif c == 177:
        p[0], p[1] = float(_u16(it.param1)), float(int(it.param2))
    elif c in (93, 112, 114):
        p[0] = _f32(it.param1)
    else:
        p = [_f32(it.param1), _f32(it.param2), _f32(it.param3), _f32(it.param4)]
    if c in AP_LOCATION_COMMANDS:
        kind = _AP_FRAME_KIND.get(it.frame)
        if kind is None:
            return mav.MAV_MISSION_UNSUPPORTED_FRAME, it
        if abs(it.x) > 900_000_000:
            return mav.MAV_MISSION_INVALID_PARAM5_X, it
        if abs(it.y) > 1_800_000_000:
            return mav.MAV_MISSION_INVALID_PARAM6_Y, it
        if not math.isfinite(it.z) or abs(it.z) >= LOCATION_ALT_MAX_M:
            return mav.MAV_MISSION_INVALID_PARAM7, it
        alt_cm = int(np.float32(it.z) * np.float32(100.0))    # truncated to whole centimetres
        frame = {"abs": mav.MAV_FRAME_GLOBAL, "rel": mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 "terrain": mav.MAV_FRAME_GLOBAL_TERRAIN_ALT}[kind]
        x, y, z = it.x, it.y, _f32(np.float32(alt_cm) / np.float32(100.0))
    else:
        frame, x, y, z = mav.MAV_FRAME_GLOBAL, 0, 0, 0.0
    return ACCEPTED, replace(it, frame=frame, param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                             x=x, y=y, z=z, autocontinue=1, current=0)


# --- PX4 --------------------------------------------------------------------------------------
def _yaw_deg(value: float) -> float:
    """param4 → wrap_2pi(radians(p4)) → degrees (float32), NaN kept."""
    if math.isnan(value):
        return math.nan
    rad = float(np.float32(math.radians(value)))
    rad = math.fmod(rad, 2 * math.pi)
    if rad < 0:
        rad += 2 * math.pi
    return _f32(math.degrees(_f32(rad)))


def _store_px4(it: StoredItem) -> tuple[int, StoredItem]:
    c = it.frame
    if c in PX4_POSITION_FRAMES:
        # a mission list holds no fence or rally items (those are their own mission types)
        if it.command not in PX4_POSITION_COMMANDS or it.command >= 5000:
            return mav.MAV_MISSION_UNSUPPORTED, it
        if abs(it.x) > 900_000_000:
            return mav.MAV_MISSION_INVALID_PARAM5_X, it
        if abs(it.y) > 1_800_000_000:
            return mav.MAV_MISSION_INVALID_PARAM6_Y, it
        p = [0.0, 0.0, 0.0, 0.0]
        cmd = it.command
        if cmd == 16:
            p[0], p[1], p[3] = _f32(it.param1), _f32(it.param2), _yaw_deg(it.param4)
        elif cmd == 17:
            p[2], p[3] = _f32(it.param3), _yaw_deg(it.param4)
        elif cmd == 19:
            p = [_f32(it.param1), 1.0 if it.param2 > 0 else 0.0, _f32(it.param3),
                 1.0 if it.param4 > 0 else 0.0]
        elif cmd == 21:
            p[1], p[3] = _f32(it.param2), _yaw_deg(it.param4)
        elif cmd in (22, 84, 85):
            p[3] = _yaw_deg(it.param4)
        elif cmd == 31:
            p = [1.0 if it.param1 > 0 else 0.0, _f32(it.param2), 0.0,
                 1.0 if it.param4 > 0 else 0.0]
        elif cmd in (5001, 5002):
            p[0] = float(int(it.param1 + 0.5))
        elif cmd in (5003, 5004):
            p[0] = _f32(it.param1)
        # stored as altitude_is_relative; read back in the int frames (MISSION_ITEM_INT)
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if it.frame in (3, 6) \
            else mav.MAV_FRAME_GLOBAL_INT
        return ACCEPTED, replace(it, frame=frame, param1=p[0], param2=p[1], param3=p[2],
                                 param4=p[3], z=_f32(it.z), current=0)
    if c == mav.MAV_FRAME_MISSION:
        if it.command not in PX4_MISSION_FRAME_COMMANDS:
            return mav.MAV_MISSION_UNSUPPORTED, it
        return ACCEPTED, replace(it, param1=_f32(it.param1), param2=_f32(it.param2),
                                 param3=_f32(it.param3), param4=_f32(it.param4), z=_f32(it.z),
                                 current=0)
    return mav.MAV_MISSION_UNSUPPORTED_FRAME, it


def legacy_frame(autopilot: str, frame: int) -> int:
    """The frame a legacy MISSION_ITEM download reports (PX4 outside int mode: 6 → 3, 5 → 0)."""
    if autopilot == "px4":
        return {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mav.MAV_FRAME_GLOBAL_INT: mav.MAV_FRAME_GLOBAL}.get(frame, frame)
    return frame


# --- PX4 mission feasibility ------------------------------------------------------------------
#: FeasibilityChecker::checkMissionItemValidity: the commands a mission may hold.
PX4_FEASIBLE_COMMANDS = frozenset({0, 16, 17, 19, 20, 21, 22, 31, 84, 85, 93, 4501, 42600, 211,
                                   177, 178, 179, 189, 2003, 203, 2000, 2001, 2500, 2501, 200,
                                   204, 205, 1000, 1001, 214, 201, 195, 196, 197, 206, 260, 530,
                                   531, 532, 3000})
#: checkTakeoff: items that do not count as "an item with a position" before the takeoff.
_PX4_NO_POSITION = frozenset({0, 93, 177, 178, 179, 189, 2003, 203, 2000, 2001, 2500, 2501,
                              200, 204, 205, 1000, 1001, 201, 195, 196, 197, 206, 260, 214,
                              530, 532, 531, 3000})


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Great-circle distance (PX4's get_distance_to_next_waypoint), metres."""
    r = 6371000.0
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.atan2(math.sqrt(a), math.sqrt(max(0.0, 1 - a)))


def px4_feasibility(items: list[StoredItem], *, vehicle: str, position_deg: tuple[float, float],
                    landed: bool, dist_1wp_m: float, takeoff_land_req: int = 0) -> str:
    """The first refusal PX4's FeasibilityChecker would print for this mission ("" if none).

    Checks (``src/modules/navigator/MissionFeasibility/FeasibilityChecker.cpp``):
    ``checkMissionItemValidity`` (unsupported command; starts with a landing while landed),
    ``checkTakeoff`` (takeoff altitude not above home; takeoff not the first position item),
    ``checkHorizontalDistanceToFirstWaypoint`` (the first position item at least
    ``MIS_DIST_1WP`` from the vehicle), ``checkTakeoffLandAvailable`` (``MIS_TKO_LAND_REQ`` 1:
    a takeoff is required).
    """
    found_position = False
    first_wp_checked = False
    has_takeoff = False
    for i, it in enumerate(items):
        n = i + 1
        if it.command not in PX4_FEASIBLE_COMMANDS:
            return f"Mission rejected: item {n}: unsupported cmd: {it.command}"
        if i == 0 and it.command == 21 and landed:
            return "Mission rejected: starts with landing"
        if it.command in (22, 84):
            if it.frame in (3, 6) and it.z < 1e-6:
                return "Mission rejected: Takeoff altitude below home altitude!"
            if found_position:
                return "Mission rejected: takeoff not first waypoint item"
            has_takeoff = True
        positional = it.frame in PX4_POSITION_FRAMES and it.command not in _PX4_NO_POSITION
        if not found_position:
            found_position = it.command not in _PX4_NO_POSITION
        if positional and not first_wp_checked and dist_1wp_m > 0:
            first_wp_checked = True
            d = _distance_m(it.x / 1e7, it.y / 1e7, *position_deg)
            if not d < dist_1wp_m:
                return f"First waypoint too far away: {int(d)}m, {int(dist_1wp_m)} max"
    if takeoff_land_req == 1 and not has_takeoff:
        return "Mission rejected: Takeoff waypoint required."
    del vehicle  # fixed-wing landing-pattern checks apply only to missions that land
    return ""


def px4_mission_check(items: list[StoredItem], params, position_deg: tuple[float, float],
                      landed: bool) -> str:
    """:func:`px4_feasibility` with the vehicle's parameters (MIS_DIST_1WP, MIS_TKO_LAND_REQ)."""
    return px4_feasibility(items, vehicle="", position_deg=position_deg, landed=landed,
                           dist_1wp_m=params.get("MIS_DIST_1WP"),
                           takeoff_land_req=int(params.get("MIS_TKO_LAND_REQ")))
