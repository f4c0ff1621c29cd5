"""The one MAVLink dialect the link layer speaks: MAVLink 2, ``ardupilotmega`` (a superset of
``common``), pinned here in code rather than chosen by an environment variable.

Every module in ``gcs_planner.link`` builds and decodes messages through :data:`mavlink` so that a
message made by one backend is understood by every other.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: Dialect name passed to pymavlink's ``mavutil`` (it must agree with :data:`mavlink`).
DIALECT = "ardupilotmega"

#: MAV_MISSION_RESULT value -> (enum name, what it means for an operator).
MISSION_RESULTS: dict[int, tuple[str, str]] = {
    0: ("MAV_MISSION_ACCEPTED", "accepted"),
    1: ("MAV_MISSION_ERROR", "generic error / not accepting mission commands at all right now"),
    2: ("MAV_MISSION_UNSUPPORTED_FRAME", "coordinate frame is not supported"),
    3: ("MAV_MISSION_UNSUPPORTED", "command is not supported"),
    4: ("MAV_MISSION_NO_SPACE", "mission items exceed storage space"),
    5: ("MAV_MISSION_INVALID", "one of the parameters has an invalid value"),
    6: ("MAV_MISSION_INVALID_PARAM1", "param1 has an invalid value"),
    7: ("MAV_MISSION_INVALID_PARAM2", "param2 has an invalid value"),
    8: ("MAV_MISSION_INVALID_PARAM3", "param3 has an invalid value"),
    9: ("MAV_MISSION_INVALID_PARAM4", "param4 has an invalid value"),
    10: ("MAV_MISSION_INVALID_PARAM5_X", "x / param5 (latitude) has an invalid value"),
    11: ("MAV_MISSION_INVALID_PARAM6_Y", "y / param6 (longitude) has an invalid value"),
    12: ("MAV_MISSION_INVALID_PARAM7", "z / param7 (altitude) has an invalid value"),
    13: ("MAV_MISSION_INVALID_SEQUENCE", "item received out of sequence"),
    14: ("MAV_MISSION_DENIED", "not accepting any mission commands from this communication partner"),
    15: ("MAV_MISSION_OPERATION_CANCELLED", "the current mission operation was cancelled"),
}

#: MAV_RESULT (COMMAND_ACK.result) value -> enum name.
COMMAND_RESULTS: dict[int, str] = {
    0: "MAV_RESULT_ACCEPTED",
    1: "MAV_RESULT_TEMPORARILY_REJECTED",
    2: "MAV_RESULT_DENIED",
    3: "MAV_RESULT_UNSUPPORTED",
    4: "MAV_RESULT_FAILED",
    5: "MAV_RESULT_IN_PROGRESS",
    6: "MAV_RESULT_CANCELLED",
    7: "MAV_RESULT_COMMAND_LONG_ONLY",
    8: "MAV_RESULT_COMMAND_INT_ONLY",
    9: "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME",
}


def mission_result_name(code: int) -> str:
    """The MAV_MISSION_RESULT enum name for ``code`` (``"MAV_MISSION_RESULT_<n>"`` if unknown)."""
    return MISSION_RESULTS.get(int(code), (f"MAV_MISSION_RESULT_{int(code)}", ""))[0]


def mission_result_text(code: int) -> str:
    """A one-line description of a MAV_MISSION_RESULT for an operator."""
    return MISSION_RESULTS.get(int(code), ("", f"unknown result code {int(code)}"))[1]


def new_mav(source_system: int, source_component: int) -> Any:
    """A MAVLink 2 encoder/decoder (no file attached) with the given source ids."""
    mav = mavlink.MAVLink(None, srcSystem=int(source_system), srcComponent=int(source_component))
    mav.robust_parsing = True
    return mav
