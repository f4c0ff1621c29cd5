"""How each firmware stores a mission item, as one table: what a read-back must equal.

A vehicle does not store MISSION_ITEM_INT as it was sent.  Each firmware packs an item into its
own structure and unpacks it again on download, keeping some parameters at a lower precision and
dropping others.  :func:`expected_readback` applies these rules to an uploaded item and says what
the vehicle's copy must be; :mod:`gcs_planner.link.readback` compares the real read-back with
that, so a real difference (a moved waypoint, another command, another altitude datum) still
fails while the firmware's documented storage does not.  Each field must read back as the
firmware stores it or exactly as sent (a vehicle that keeps more than the firmware does — the
MAVSDK mission server, an older firmware — is not wrong); any third value is a mismatch.

Each rule names the source file it was taken from:

ArduPilot — ``libraries/AP_Mission/AP_Mission.cpp`` (``mavlink_int_to_mission_cmd``,
``mission_cmd_to_mavlink_int``, ``stored_in_location``, ``sanity_check_params``,
``read_cmd_from_storage``) and ``libraries/GCS_MAVLink/MissionItemProtocol_Waypoints.cpp``
(``get_item``):

- seq 0 is home: ``read_cmd_from_storage(0)`` returns the vehicle's home (NAV_WAYPOINT, frame
  GLOBAL, altitude AMSL) whatever was uploaded there.
- commands with a location read back frame GLOBAL_RELATIVE_ALT (3) for 3/6, GLOBAL (0) for 0/5
  (and 2), GLOBAL_TERRAIN_ALT (10) for 10/11: the non-INT numbers; lat/lon exactly (int32 degE7);
  the altitude in whole centimetres (``alt = z * 100`` into an int32, truncated).
- commands without a location keep neither frame nor position: frame 0, x = y = z = 0.
- parameters kept per command (a 16-bit ``p1`` or a packed struct), everything else reads back
  0: see :data:`ARDUPILOT_COMMANDS` (e.g. Plane's NAV_WAYPOINT keeps param2/param3 as whole
  metres ≤ 255, Copter's keeps param1 in whole seconds; NAV_LOITER_UNLIM keeps |param3| in whole
  metres with its sign; DO_CHANGE_SPEED keeps param1 as a byte and param2/param3 as floats).
- NaN: only param4 of NAV_WAYPOINT / NAV_LAND / NAV_TAKEOFF may be NaN (it is not stored: 0).
- ``autocontinue`` always reads back 1.

PX4 — ``src/modules/mavlink/mavlink_mission.cpp`` (``parse_mavlink_mission_item``,
``format_mavlink_mission_item``):

- position items keep lat/lon (double) and the altitude (float) exactly and read back with the
  frame of the download (MISSION_ITEM_INT: 6 / 5; legacy MISSION_ITEM: 3 / 0).
- per item type only some parameters: NAV_WAYPOINT param1/2/4, NAV_LOITER_UNLIM param3/4,
  NAV_TAKEOFF param4 (the pitch, param1, is dropped), NAV_LAND param2/4, NAV_LOITER_TIME
  param1-4 (param2/param4 as booleans); the yaw (param4) is stored in radians wrapped to
  [0, 2π) and reads back in degrees in [0, 360); NaN stays NaN.
- items in MAV_FRAME_MISSION (DO commands, RTL) keep all seven parameters and frame 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

from gcs_planner.mission.items import Firmware, MissionItem, MissionType, VehicleKind

AP_MISSION = "libraries/AP_Mission/AP_Mission.cpp"
AP_WAYPOINTS = "libraries/GCS_MAVLink/MissionItemProtocol_Waypoints.cpp"
PX4_MISSION = "src/modules/mavlink/mavlink_mission.cpp"


class Store(Enum):
    """How one parameter is kept by the firmware (what it reads back as)."""

    FLOAT = "float"              # a float: as sent (float32 on the wire already)
    DROPPED = "dropped"          # not stored: reads back 0
    WHOLE = "whole"              # uint16: truncated toward zero (negative → 0)
    BYTE = "byte"                # uint8 / min(255, uint16): truncated, at most 255
    SIGNED_WHOLE = "signed"      # |v| truncated to uint16, the sign kept (loiter direction)
    SIGNED_BYTE = "signed_byte"  # |v| truncated, at most 255, the sign kept
    INT = "int"                  # a signed integer, truncated toward zero
    DIRECTION = "direction"      # reads back -1 if v < 0 else 1 (NaN: 1)
    BOOL = "bool"                # reads back 1 if v > 0 else 0
    YAW_DEG = "yaw"              # degrees → radians wrapped to [0, 2π) → degrees; NaN kept


@dataclass(frozen=True)
class CommandRule:
    """Storage of one MAV_CMD: param1-4 and whether it keeps a location (frame, x, y, z)."""

    params: tuple[Store, Store, Store, Store]
    location: bool
    meaning: tuple[str, str, str, str] = ("", "", "", "")
    source: str = ""


@dataclass(frozen=True)
class FirmwareRules:
    """One firmware (and vehicle) convention: the table :func:`expected_readback` applies."""

    firmware: Firmware
    vehicle: VehicleKind | None
    commands: dict[int, CommandRule]
    #: frame a location command reads back with, by datum of the frame sent
    location_frames: dict[str, int]
    #: altitude quantum of a location command (m) and how it is rounded ("trunc"), or None
    alt_step_m: float | None
    #: autocontinue as read back (None: as sent)
    autocontinue: int | None
    #: seq 0 of a mission is replaced by the vehicle's home
    home_at_seq0: bool
    source: str = ""
    notes: tuple[str, ...] = field(default=())

    def rule(self, command: int) -> CommandRule | None:
        return self.commands.get(int(command))


F, D, W, B = Store.FLOAT, Store.DROPPED, Store.WHOLE, Store.BYTE

_AP_COMMON: dict[int, CommandRule] = {
    17: CommandRule((D, D, Store.SIGNED_WHOLE, D), True,
                    ("", "", "loiter radius in whole metres (sign: direction)", ""), AP_MISSION),
    18: CommandRule((B, D, Store.SIGNED_BYTE, Store.BOOL), True,
                    ("turns, whole", "", "loiter radius in whole metres, at most 255",
                     "exit cross-track flag"), AP_MISSION),
    19: CommandRule((W, D, Store.DIRECTION, Store.BOOL), True,
                    ("loiter time in whole seconds", "", "direction only (±1)",
                     "exit cross-track flag"), AP_MISSION),
    20: CommandRule((D, D, D, D), False, source=AP_MISSION),
    21: CommandRule((W, D, D, Store.DIRECTION), True,
                    ("abort altitude in whole metres", "", "", "direction only (±1)"),
                    AP_MISSION),
    22: CommandRule((W, D, D, D), True, ("minimum pitch in whole degrees", "", "", ""),
                    AP_MISSION),
    31: CommandRule((D, Store.SIGNED_WHOLE, D, Store.BOOL), True,
                    ("", "loiter radius in whole metres (sign: direction)", "",
                     "exit cross-track flag"), AP_MISSION),
    93: CommandRule((F, Store.INT, Store.INT, Store.INT), False, source=AP_MISSION),
    112: CommandRule((F, D, D, D), False, ("delay in seconds", "", "", ""), AP_MISSION),
    177: CommandRule((W, Store.INT, D, D), False, ("target seq", "repeat count", "", ""),
                     AP_MISSION),
    178: CommandRule((B, F, F, D), False, ("speed type, a byte", "", "", ""), AP_MISSION),
    179: CommandRule((W, D, D, D), True, source=AP_MISSION),
    201: CommandRule((W, D, D, D), True, source=AP_MISSION),
}
ARDUPILOT_COMMANDS: dict[VehicleKind, dict[int, CommandRule]] = {
    VehicleKind.PLANE: {**_AP_COMMON, 16: CommandRule(
        (D, B, B, D), True,
        ("hold time (not kept by Plane)", "acceptance radius in whole metres, at most 255",
         "pass-by distance in whole metres, at most 255", ""), AP_MISSION)},
    VehicleKind.COPTER: {**_AP_COMMON, 16: CommandRule(
        (W, D, D, D), True,
        ("hold time in whole seconds", "acceptance radius (not kept by Copter: WPNAV_RADIUS)",
         "", ""), AP_MISSION)},
}
PX4_COMMANDS: dict[int, CommandRule] = {
    16: CommandRule((F, F, D, Store.YAW_DEG), True,
                    ("", "", "pass radius (not kept)", "yaw, wrapped to [0, 360)"), PX4_MISSION),
    17: CommandRule((D, D, F, Store.YAW_DEG), True, ("", "", "", "yaw, wrapped to [0, 360)"),
                    PX4_MISSION),
    19: CommandRule((F, Store.BOOL, F, Store.BOOL), True, source=PX4_MISSION),
    21: CommandRule((D, F, D, Store.YAW_DEG), True,
                    ("abort altitude (not kept)", "", "", "yaw, wrapped to [0, 360)"),
                    PX4_MISSION),
    22: CommandRule((D, D, D, Store.YAW_DEG), True,
                    ("pitch (not kept by PX4)", "", "", "yaw, wrapped to [0, 360)"), PX4_MISSION),
    31: CommandRule((Store.BOOL, F, D, Store.BOOL), True, source=PX4_MISSION),
}

_GENERIC = FirmwareRules(Firmware.PX4, None, {}, {}, None, None, False, source="MAVLink spec")


def rules_for(firmware: Firmware | None, vehicle: VehicleKind | None) -> FirmwareRules | None:
    """The storage rules of ``firmware`` (and vehicle, for ArduPilot); None: unknown firmware."""
    if firmware is Firmware.ARDUPILOT:
        kind = vehicle or VehicleKind.COPTER
        return FirmwareRules(
            Firmware.ARDUPILOT, kind, ARDUPILOT_COMMANDS[kind],
            {"absolute": 0, "relative": 3, "terrain": 10}, 0.01, 1, True,
            source=f"{AP_MISSION}; {AP_WAYPOINTS}")
    if firmware is Firmware.PX4:
        return FirmwareRules(Firmware.PX4, vehicle, PX4_COMMANDS,
                             {"absolute": 5, "relative": 6, "terrain": 11}, None, None, False,
                             source=PX4_MISSION)
    return None


#: datum of each MAV_FRAME (the _INT variant only changes the x/y encoding)
FRAME_DATUM = {0: "absolute", 5: "absolute", 3: "relative", 6: "relative", 10: "terrain",
               11: "terrain", 2: "mission"}
#: frames that say nothing about a position (accepted alike for commands without a location)
NO_POSITION_FRAMES = frozenset({0, 2})


def _trunc(v: float) -> float:
    return float(int(v)) if math.isfinite(v) else 0.0


def _whole(v: float) -> float:
    return float(int(v) & 0xFFFF) if math.isfinite(v) and v > 0 else 0.0


def stored_param(kind: Store, value: float) -> float:
    """What a parameter sent as ``value`` reads back as, stored as ``kind``."""
    if kind is Store.FLOAT:
        return value
    if kind is Store.DROPPED:
        return 0.0
    if kind is Store.WHOLE:
        return _whole(value)
    if kind is Store.BYTE:
        return min(255.0, _whole(value))
    if kind in (Store.SIGNED_WHOLE, Store.SIGNED_BYTE):
        r = _whole(abs(value)) if math.isfinite(value) else 0.0
        if kind is Store.SIGNED_BYTE:
            r = min(255.0, r)
        return -r if value < 0 else r
    if kind is Store.INT:
        return _trunc(value)
    if kind is Store.DIRECTION:
        return -1.0 if (math.isfinite(value) and value < 0) else 1.0
    if kind is Store.BOOL:
        return 1.0 if value > 0 else 0.0
    if kind is Store.YAW_DEG:
        if math.isnan(value):
            return value
        return math.degrees(math.radians(value) % (2 * math.pi))
    raise ValueError(kind)


@dataclass(frozen=True)
class Expected:
    """What the vehicle must read back for one uploaded item."""

    item: MissionItem            # the expected values (frame: one of ``frames``)
    frames: frozenset[int]       # frames that are the same as the expected one
    z_tolerance_m: float         # altitude quantum of the storage (0: float exact)
    yaw_params: frozenset[str]   # parameters compared modulo 360 degrees
    home: bool = False           # ArduPilot seq 0: only the command and a frame are checked
    losses: tuple[str, ...] = ()  # what the storage changed, for the upload's notes


def expected_readback(rules: FirmwareRules | None, item: MissionItem) -> Expected:
    """Apply ``rules`` to ``item`` (``rules`` None: the generic convention — every field as
    sent, frames by datum)."""
    datum = FRAME_DATUM.get(item.frame)
    same_datum = frozenset(f for f, d in FRAME_DATUM.items() if d == datum) if datum \
        else frozenset({item.frame})
    if rules is None or item.mission_type != MissionType.MISSION:
        return Expected(item, same_datum, 0.0, frozenset())
    if rules.home_at_seq0 and item.seq == 0:
        return Expected(item, frozenset({0, 5}), 0.0, frozenset(), home=True)
    rule = rules.rule(item.command)
    if rule is None:
        # a command outside the table: compared as sent (a firmware that does not know it
        # refuses the upload instead)
        return Expected(item, same_datum, 0.0, frozenset())
    params = {}
    losses = []
    yaw = set()
    for i, kind in enumerate(rule.params):
        name = f"param{i + 1}"
        sent = getattr(item, name)
        got = stored_param(kind, sent)
        params[name] = got
        if kind is Store.YAW_DEG:
            yaw.add(name)
        changed = not (math.isnan(sent) and math.isnan(got)) and (
            math.isnan(sent) != math.isnan(got) or abs(got - sent) > 1e-6 * max(1.0, abs(sent)))
        if changed and kind is not Store.YAW_DEG and not (kind is Store.DROPPED and sent == 0):
            why = rule.meaning[i] or f"stored as {kind.value}"
            losses.append(f"item {item.seq} param{i + 1} {sent:g} reads back {got:g} "
                          f"({rules.firmware.value}: {why}; {rule.source})")
    autocontinue = item.autocontinue if rules.autocontinue is None else rules.autocontinue
    if rule.location:
        datum = FRAME_DATUM.get(item.frame, "absolute")
        if datum == "mission":
            datum = "absolute"
        frame = rules.location_frames[datum]
        frames = frozenset(f for f, d in FRAME_DATUM.items() if d == datum)
        z, x, y = item.z, item.x, item.y
        z_tol = 0.0
        if rules.alt_step_m is not None:
            z = math.trunc(round(item.z / rules.alt_step_m, 3)) * rules.alt_step_m
            z_tol = rules.alt_step_m
    else:
        frame = 0 if rules.firmware is Firmware.ARDUPILOT else item.frame
        frames = NO_POSITION_FRAMES
        x, y, z, z_tol = (0, 0, 0.0, 0.0) if rules.firmware is Firmware.ARDUPILOT \
            else (item.x, item.y, item.z, 0.0)
    want = replace(item, frame=frame, autocontinue=autocontinue, x=x, y=y, z=z, **params)
    return Expected(want, frames, z_tol, frozenset(yaw), losses=tuple(losses))
