"""COMMAND_LONG / COMMAND_INT handling: every command gets a COMMAND_ACK.

Accepted: COMPONENT_ARM_DISARM (400; param2 21196 forces), NAV_TAKEOFF (22; ArduPilot param7
relative to home, PX4 param7 AMSL or NaN → MIS_TAKEOFF_ALT), MISSION_START (300), DO_SET_MODE
(176), DO_CHANGE_SPEED (178), DO_SET_MISSION_CURRENT (224), NAV_RETURN_TO_LAUNCH (20),
NAV_LAND (21), NAV_LOITER_UNLIM (17, hold), DO_REPOSITION (192), DO_SET_HOME (179),
SET_MESSAGE_INTERVAL (511), REQUEST_MESSAGE (512), REQUEST_AUTOPILOT_CAPABILITIES (520),
PREFLIGHT_REBOOT_SHUTDOWN (246, param1 = 1 reboots).  Anything else: MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.modes import Mode

if TYPE_CHECKING:
    from sim.autopilot import Autopilot

ACCEPTED = mav.MAV_RESULT_ACCEPTED
DENIED = mav.MAV_RESULT_DENIED
FAILED = mav.MAV_RESULT_FAILED
UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
TEMP_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
FORCE_MAGIC = 21196


def _i(value: float, default: int = 0) -> int:
    """Integer parameter; NaN/inf ("unset" in MAVLink) gives ``default``."""
    return int(value) if math.isfinite(value) else default


@dataclass(frozen=True)
class CommandArgs:
    """A command's parameters, COMMAND_LONG and COMMAND_INT alike (lat/lon in degrees)."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float   # latitude (deg) for positional commands
    p6: float   # longitude (deg)
    p7: float   # altitude (m)
    frame: int  # MAV_FRAME of p5–p7 (COMMAND_LONG: GLOBAL for AMSL commands)

    @classmethod
    def from_msg(cls, msg) -> CommandArgs:
        if msg.get_type() == "COMMAND_INT":
            scale = 1e7 if msg.frame in (0, 3, 5, 6, 10, 11) else 1.0
            return cls(int(msg.command), msg.param1, msg.param2, msg.param3, msg.param4,
                       msg.x / scale, msg.y / scale, msg.z, int(msg.frame))
        return cls(int(msg.command), msg.param1, msg.param2, msg.param3, msg.param4,
                   msg.param5, msg.param6, msg.param7, mav.MAV_FRAME_GLOBAL)


def handle_command(ap: Autopilot, a: CommandArgs) -> int:
    """Execute one command on the autopilot; returns the MAV_RESULT."""
    fc = ap.fc
    c = a.command
    if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
        ok, why = fc.arm(_i(a.p1) >= 1 or a.p1 >= 0.5, force=_i(a.p2) == FORCE_MAGIC)
        # ArduPilot answers a failed arming check with MAV_RESULT_FAILED
        # (GCS_Common.cpp handle_command_component_arm_disarm)
        return _result(ap, ok, why, FAILED if ap.cfg.autopilot == "ardupilot" else DENIED)
    if c == mav.MAV_CMD_NAV_TAKEOFF:
        alt = a.p7
        if ap.cfg.autopilot == "px4":
            alt = math.nan if not math.isfinite(alt) else alt - ap.home_alt_amsl_m()
        ok, why = fc.takeoff(alt if math.isfinite(alt) else 0.0)
        return _result(ap, ok, why, FAILED)
    if c == mav.MAV_CMD_MISSION_START:
        first = _i(a.p1)
        if fc.mission.has_items and first > 0:
            fc.mission.set_current(first)
        ok, why = fc.set_mode(Mode.MISSION)
        return _result(ap, ok, why, DENIED)
    if c == mav.MAV_CMD_DO_SET_MODE:
        mode = fc.codec.decode(_i(a.p1), _i(a.p2), _i(a.p3))
        if mode is None:
            ap.statustext(mav.MAV_SEVERITY_WARNING, f"Unsupported mode {a.p1:g}/{a.p2:g}/{a.p3:g}")
            return DENIED
        ok, why = fc.set_mode(mode)
        return _result(ap, ok, why, TEMP_REJECTED if mode == Mode.OFFBOARD else DENIED)
    if c == mav.MAV_CMD_DO_CHANGE_SPEED:
        if a.p2 > 0:
            fc.set_cruise(a.p2)
            return ACCEPTED
        return ACCEPTED if a.p2 == -1 else DENIED
    if c == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
        ok = fc.mission.set_current(_i(a.p1))
        if ok and _i(a.p2) >= 1:
            fc.mission.status = "not_started"
        return ACCEPTED if ok else DENIED
    if c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return _result(ap, *fc.set_mode(Mode.RTL), DENIED)
    if c == mav.MAV_CMD_NAV_LAND:
        if not fc.codec.supports(Mode.LAND):
            return UNSUPPORTED
        return _result(ap, *fc.set_mode(Mode.LAND), DENIED)
    if c == mav.MAV_CMD_NAV_LOITER_UNLIM:
        return _result(ap, *fc.set_mode(Mode.HOLD), DENIED)
    if c == mav.MAV_CMD_DO_REPOSITION:
        return _reposition(ap, a)
    if c == mav.MAV_CMD_DO_SET_HOME:
        if _i(a.p1) >= 1:
            fc.set_home_here()
        else:
            fc.set_home(a.p5, a.p6, a.p7)
        return ACCEPTED
    if c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
        return ACCEPTED if ap.telemetry.set_interval(_i(a.p1), a.p2) else UNSUPPORTED
    if c == mav.MAV_CMD_REQUEST_MESSAGE:
        return ACCEPTED if ap.send_requested_message(_i(a.p1), a) else UNSUPPORTED
    if c == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        ap.send_autopilot_version()
        return ACCEPTED
    if c == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
        if _i(a.p1) == 1:
            if fc.armed:
                return DENIED
            ap.schedule_reboot(ap.cfg.reboot_duration_s)
            return ACCEPTED
        return UNSUPPORTED
    return UNSUPPORTED


def _result(ap: Autopilot, ok: bool, why: str, fail: int) -> int:
    if ok:
        return ACCEPTED
    if why:
        ap.statustext(mav.MAV_SEVERITY_WARNING, why)
    return fail


def _reposition(ap: Autopilot, a: CommandArgs) -> int:
    """DO_REPOSITION: PX4 holds at the new point (AUTO.LOITER); ArduPilot flies there in GUIDED."""
    fc = ap.fc
    if not fc.armed or not math.isfinite(a.p5) or not math.isfinite(a.p6):
        return DENIED
    x, y = fc.latlon_to_xy(a.p5, a.p6)
    if not math.isfinite(a.p7):
        alt = fc.state.alt_rel_m
    elif a.frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        alt = a.p7 + fc.home_alt_rel_m
    else:
        alt = a.p7 - fc.origin_alt_amsl_m
    if math.isfinite(a.p1) and a.p1 > 0:
        fc.set_cruise(a.p1)
    if ap.cfg.autopilot == "px4":
        ok, why = fc.set_mode(Mode.HOLD)
        fc.hold_xy, fc.hold_alt_rel_m = (x, y), alt
    else:
        ok, why = fc.set_mode(Mode.OFFBOARD)
        fc.set_setpoint((x, y, alt), None)
    if ok and math.isfinite(a.p3) and a.p3 != 0 and not fc.profile.can_hover:
        fc.loiter_override = float(a.p3)  # plane loiter radius, m (negative: counter-clockwise)
    return _result(ap, ok, why, DENIED)


def on_local_setpoint(ap: Autopilot, msg) -> None:
    mask = msg.type_mask
    frame = msg.coordinate_frame
    s = ap.fc.state
    pos = vel = None
    if not mask & 0b111:
        if frame == mav.MAV_FRAME_LOCAL_OFFSET_NED or frame == mav.MAV_FRAME_BODY_OFFSET_NED:
            pos = (s.x_m + msg.y, s.y_m + msg.x, s.alt_rel_m - msg.z)
        else:
            pos = (msg.y, msg.x, -msg.z)
    if not mask & 0b111000:
        if frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            c, sn = math.cos(s.heading_rad), math.sin(s.heading_rad)
            vel = (msg.vx * c + msg.vy * sn, msg.vx * sn - msg.vy * c, -msg.vz)
        else:
            vel = (msg.vy, msg.vx, -msg.vz)
    if pos is None and vel is None:
        return
    ap.fc.set_setpoint(pos, vel)

def on_global_setpoint(ap: Autopilot, msg) -> None:
    mask = msg.type_mask
    pos = vel = None
    if not mask & 0b111:
        x, y = ap.fc.latlon_to_xy(msg.lat_int / 1e7, msg.lon_int / 1e7)
        if msg.coordinate_frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            alt = msg.alt - ap.cfg.home_alt_m
        else:
            alt = msg.alt + ap.fc.home_alt_rel_m
        pos = (x, y, alt)
    if not mask & 0b111000:
        vel = (msg.vy, msg.vx, -msg.vz)
    if pos is not None or vel is not None:
        ap.fc.set_setpoint(pos, vel)
