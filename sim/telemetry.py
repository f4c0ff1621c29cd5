"""Telemetry: the streamed messages, encoded from the vehicle state, on the sim clock.

Default rates (Hz of simulated time): HEARTBEAT 1, SYS_STATUS 1, GPS_RAW_INT 1,
GLOBAL_POSITION_INT 5, LOCAL_POSITION_NED 5, ATTITUDE 5, VFR_HUD 2, EXTENDED_SYS_STATE 1,
MISSION_CURRENT 1, HOME_POSITION 0.2, FENCE_STATUS 1 (only with a fence), EKF_STATUS_REPORT
(ArduPilot) / ESTIMATOR_STATUS (PX4) 1.  MAV_CMD_SET_MESSAGE_
INTERVAL changes them.  Intervals are also floored so that no stream exceeds
:data:`MAX_WALL_RATE_HZ` of wall time at high speedups.  HEARTBEAT additionally goes out at least
once per wall second.

Frames at this edge: LOCAL_POSITION_NED is NED about the boot home (the local origin); attitude
yaw is NED (clockwise from north); bank is the coordinated-turn angle atan(v ω / g).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.frames import enu_yaw_to_compass_deg, enu_yaw_to_ned_yaw
from gcs_planner.units import deg_to_dege7, m_s_to_cm_s, m_to_mm
from sim.flight import FlightController
from sim.modes import Mode

G_M_S2 = 9.80665
MAX_WALL_RATE_HZ = 100.0
DEFAULT_INTERVALS_S = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GPS_RAW_INT": 1.0, "GLOBAL_POSITION_INT": 0.2,
    "LOCAL_POSITION_NED": 0.2, "ATTITUDE": 0.2, "VFR_HUD": 0.5, "EXTENDED_SYS_STATE": 1.0,
    "MISSION_CURRENT": 1.0, "HOME_POSITION": 5.0, "FENCE_STATUS": 1.0, "EKF_STATUS_REPORT": 1.0,
}
MSG_IDS = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "GPS_RAW_INT": 24, "ATTITUDE": 30,
    "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "MISSION_CURRENT": 42, "VFR_HUD": 74,
    "FENCE_STATUS": 162, "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245,
    "EKF_STATUS_REPORT": 193,  # PX4 flavour: ESTIMATOR_STATUS (230) in its place
}
#: EKF_STATUS_REPORT flags of a healthy ArduPilot EKF (attitude, velocities, positions).
EKF_HEALTHY_FLAGS = (mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT
                     | mav.EKF_POS_HORIZ_REL | mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS)
#: ESTIMATOR_STATUS flags of a healthy PX4 estimator.
ESTIMATOR_HEALTHY_FLAGS = (mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ
                           | mav.ESTIMATOR_VELOCITY_VERT | mav.ESTIMATOR_POS_HORIZ_REL
                           | mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_POS_VERT_ABS)
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_AHRS)
MISSION_STATE = {"not_started": 2, "active": 3, "complete": 5}


class Telemetry:
    """Builds telemetry messages and decides which are due."""

    def __init__(self, fc: FlightController, speedup: float) -> None:
        self.fc = fc
        self.speedup = speedup
        self.intervals_s = dict(DEFAULT_INTERVALS_S)
        self._next_due = {name: 0.0 for name in self.intervals_s}
        self._last_heartbeat_wall = -1e9
        self._geo_cache: tuple[float, tuple[float, float, float]] | None = None

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        names = [n for n, i in MSG_IDS.items() if i == msg_id]
        if not names:
            return False
        name = names[0]
        if interval_us == 0 or not math.isfinite(interval_us):
            self.intervals_s[name] = DEFAULT_INTERVALS_S[name]
        elif interval_us < 0:
            self.intervals_s[name] = math.inf
        else:
            self.intervals_s[name] = max(interval_us / 1e6, 0.02)
        self._next_due[name] = self.fc.t_s
        return True

    def due(self, wall_s: float) -> list[object]:
        """Messages to send now."""
        t = self.fc.t_s
        out = []
        floor = self.speedup / MAX_WALL_RATE_HZ
        for name, interval in self.intervals_s.items():
            if not math.isfinite(interval):
                continue
            if name == "FENCE_STATUS" and not self.fc.fence:
                continue
            if name == "EKF_STATUS_REPORT" and self.fc.codec.autopilot != "ardupilot":
                continue
            heartbeat_wall = name == "HEARTBEAT" and wall_s - self._last_heartbeat_wall >= 1.0
            if t + 1e-9 >= self._next_due[name] or heartbeat_wall:
                self._next_due[name] = t + max(interval, floor)
                if name == "HEARTBEAT":
                    self._last_heartbeat_wall = wall_s
                out.append(self.build(name))
        return out

    # --- encoders --------------------------------------------------------------------------
    def due_heartbeat(self, wall_s: float) -> list[object]:
        """The once-per-wall-second HEARTBEAT alone (while lockstep holds the vehicle)."""
        if wall_s - self._last_heartbeat_wall < 1.0:
            return []
        self._last_heartbeat_wall = wall_s
        return [self.heartbeat()]

    def time_boot_ms(self) -> int:
        return int((self.fc.t_s - self.fc.boot_t_s) * 1000) & 0xFFFFFFFF

    def geodetic(self) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of the vehicle, cached per step."""
        fc = self.fc
        if self._geo_cache is None or self._geo_cache[0] != fc.t_s:
            lat, lon, _ = fc.frame.enu_to_geodetic(fc.state.x_m, fc.state.y_m, 0.0)
            self._geo_cache = (fc.t_s, (float(lat), float(lon),
                                        fc.origin_alt_amsl_m + fc.state.alt_rel_m))
        return self._geo_cache[1]

    def home_geodetic(self) -> tuple[float, float, float]:
        return self.fc.home_geodetic()

    def heartbeat(self):
        fc = self.fc
        if fc.offboard_failsafes and fc.mode != Mode.OFFBOARD and fc.armed:
            status = mav.MAV_STATE_ACTIVE
        else:
            status = mav.MAV_STATE_ACTIVE if fc.armed else mav.MAV_STATE_STANDBY
        return mav.MAVLink_heartbeat_message(
            fc.codec.mav_type, fc.codec.mav_autopilot, fc.codec.base_mode(fc.mode, fc.armed),
            fc.codec.custom_mode(fc.mode), status, 3)

    def mission_current(self):
        ex = self.fc.mission
        state = MISSION_STATE[ex.status] if ex.has_items else 1
        return mav.MAVLink_mission_current_message(max(ex.current, 0), ex.count, state,
                                                   1 if self.fc.mode == Mode.MISSION else 0)

    def home_position(self):
        lat, lon, alt = self.home_geodetic()
        fc = self.fc
        return mav.MAVLink_home_position_message(
            deg_to_dege7(lat), deg_to_dege7(lon), m_to_mm(alt), fc.home_xy[1], fc.home_xy[0],
            -fc.home_alt_rel_m, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int((fc.t_s - fc.boot_t_s) * 1e6))

    def build(self, name: str):
        fc = self.fc
        s = fc.state
        vx_e, vy_n = s.speed_m_s * math.cos(s.heading_rad), s.speed_m_s * math.sin(s.heading_rad)
        if name == "HEARTBEAT":
            return self.heartbeat()
        if name == "MISSION_CURRENT":
            return self.mission_current()
        if name == "HOME_POSITION":
            return self.home_position()
        if name == "EKF_STATUS_REPORT":
            gps_ok = fc.gps_fix_type >= mav.GPS_FIX_TYPE_3D_FIX
            if fc.codec.autopilot == "px4":
                flags = ESTIMATOR_HEALTHY_FLAGS if gps_ok else (
                    mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_GPS_GLITCH)
                return mav.MAVLink_estimator_status_message(
                    int((fc.t_s - fc.boot_t_s) * 1e6), flags, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1,
                    0.5, 0.5)
            # ArduPilot's EKF flags; the absolute position bits only once it has a position
            flags = (mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT
                     | mav.EKF_POS_HORIZ_REL | mav.EKF_POS_VERT_ABS | mav.EKF_PRED_POS_HORIZ_REL)
            if not gps_ok:
                flags = mav.EKF_ATTITUDE
            elif fc.has_position_estimate:
                flags |= mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_ABS
            var = 0.1 if gps_ok else 1.2
            return mav.MAVLink_ekf_status_report_message(flags, var, var, var, 0.05, 0.0, 0.0)
        if name == "SYS_STATUS":
            present = SENSORS | (mav.MAV_SYS_STATUS_GEOFENCE if fc.fence else 0)
            health = SENSORS | (0 if fc.fence_breached else mav.MAV_SYS_STATUS_GEOFENCE)
            if fc.gps_fix_type < mav.GPS_FIX_TYPE_3D_FIX:
                health &= ~(mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_AHRS)
            if fc.codec.autopilot == "ardupilot":
                # the pre-arm bit can read healthy while arming is still refused (the EKF's
                # position arrives later): a GCS must not take it as "ready to arm"
                present |= mav.MAV_SYS_STATUS_PREARM_CHECK
                health |= mav.MAV_SYS_STATUS_PREARM_CHECK
            remaining = max(0, 100 - int((fc.t_s - fc.boot_t_s) / 36.0))
            return mav.MAVLink_sys_status_message(present, present, health, 100, 12600,
                                                  500 if fc.armed else 50, remaining,
                                                  0, 0, 0, 0, 0, 0)
        if name == "EXTENDED_SYS_STATE":
            if s.on_ground:
                landed = mav.MAV_LANDED_STATE_ON_GROUND
            elif fc.mode == Mode.LAND or (s.climb_m_s < -0.3 and fc.mode == Mode.RTL):
                landed = mav.MAV_LANDED_STATE_LANDING
            elif fc.mode == Mode.TAKEOFF:
                landed = mav.MAV_LANDED_STATE_TAKEOFF
            else:
                landed = mav.MAV_LANDED_STATE_IN_AIR
            return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "FENCE_STATUS":
            return mav.MAVLink_fence_status_message(
                1 if fc.fence_breached else 0, fc.fence_breach_count & 0xFFFF,
                mav.FENCE_BREACH_BOUNDARY if fc.fence_breached else mav.FENCE_BREACH_NONE,
                int((fc.fence_breach_time_s - fc.boot_t_s) * 1000) & 0xFFFFFFFF, 0)
        lat, lon, alt_amsl = self.geodetic()
        compass = float(enu_yaw_to_compass_deg(s.heading_rad))
        if name == "GLOBAL_POSITION_INT":
            return mav.MAVLink_global_position_int_message(
                self.time_boot_ms(), deg_to_dege7(lat), deg_to_dege7(lon), m_to_mm(alt_amsl),
                m_to_mm(s.alt_rel_m - fc.home_alt_rel_m), m_s_to_cm_s(vy_n), m_s_to_cm_s(vx_e),
                m_s_to_cm_s(-s.climb_m_s), int(round(compass * 100)) % 36000)
        if name == "LOCAL_POSITION_NED":
            return mav.MAVLink_local_position_ned_message(
                self.time_boot_ms(), s.y_m, s.x_m, -s.alt_rel_m, vy_n, vx_e, -s.climb_m_s)
        if name == "ATTITUDE":
            roll = math.atan(s.speed_m_s * -s.heading_rate_rad_s / G_M_S2)
            pitch = math.atan2(s.climb_m_s, max(s.speed_m_s, 1.0)) if fc.codec.vehicle == "plane" \
                else 0.0
            return mav.MAVLink_attitude_message(
                self.time_boot_ms(), roll, pitch, float(enu_yaw_to_ned_yaw(s.heading_rad)),
                0.0, 0.0, -s.heading_rate_rad_s)
        if name == "VFR_HUD":
            throttle = 0 if not fc.armed else int(30 + 50 * s.speed_m_s / fc.profile.speed_max_m_s)
            return mav.MAVLink_vfr_hud_message(s.speed_m_s, s.speed_m_s, int(round(compass)) % 360,
                                               throttle, alt_amsl, s.climb_m_s)
        if name == "GPS_RAW_INT":
            return mav.MAVLink_gps_raw_int_message(
                int((fc.t_s - fc.boot_t_s) * 1e6), fc.gps_fix_type, deg_to_dege7(lat),
                deg_to_dege7(lon), m_to_mm(alt_amsl), 80 if fc.gps_fix_type >= 3 else 9999,
                120 if fc.gps_fix_type >= 3 else 9999, m_s_to_cm_s(s.speed_m_s),
                int(round(compass * 100)) % 36000, fc.gps_satellites)
        raise KeyError(name)


def autopilot_version_message(autopilot: str, sysid: int, version: tuple[int, int, int]):
    """AUTOPILOT_VERSION: capabilities (parameter encoding per flavour) and firmware version."""
    major, minor, patch = version
    sw = (major << 24) | (minor << 16) | (patch << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL
    caps = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
    caps |= (mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if autopilot == "px4"
             else mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    return mav.MAVLink_autopilot_version_message(
        caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5349_4D00 + sysid, [0] * 18)
