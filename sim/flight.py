"""The vehicle: flight modes, arming, offboard setpoints, RTL/land, fence, on the sim clock.

:class:`FlightController` owns the kinematic state (:mod:`sim.dynamics`) and decides every step
what guidance (:mod:`sim.guidance`) flies.  It knows nothing about sockets: it reports events
(``text``, ``reached``, ``current``, ``mode``, ``home``) into :attr:`FlightController.events`,
which the autopilot turns into MAVLink.

Offboard rule (PX4): while in OFFBOARD, a setpoint must arrive at least every ``COM_OF_LOSS_T``
(0.5 s of *simulated* time, i.e. ≥ 2 Hz); otherwise the vehicle fails safe (``COM_OBL_RC_ACT``:
3 RTL, 4 land, else hold) and says so in a STATUSTEXT.  Entering OFFBOARD needs a fresh setpoint.
ArduPilot GUIDED keeps position targets; velocity targets expire after ``GUID_TIMEOUT`` (3 s)
and the vehicle holds.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.frames import LocalFrame
from sim.dynamics import Command, VehicleProfile, VehicleState, step
from sim.fence import FenceGeometry
from sim.guidance import Leg, LegFollower, Steer, loiter_steer, velocity_steer, wrap
from sim.mission_exec import MissionExecutor
from sim.modes import Mode, ModeCodec
from sim.params import ParamStore

OFFBOARD_POS_GAIN_1_S = 0.4
FENCE_ACTIONS = ("report", "hold", "rtl", "land")


class FlightController:
    """One simulated vehicle (see module docstring)."""

    def __init__(self, profile: VehicleProfile, codec: ModeCodec, params: ParamStore,
                 frame: LocalFrame, origin_alt_amsl_m: float, *, t0_s: float = 0.0) -> None:
        self.profile = profile
        self.codec = codec
        self.params = params
        self.frame = frame
        self.origin_alt_amsl_m = origin_alt_amsl_m
        self.state = VehicleState(heading_rad=math.pi / 2)  # parked facing north
        self.t_s = t0_s
        self.boot_t_s = t0_s
        self.events: list[tuple] = []
        self.armed = False
        self.mode = Mode.MANUAL if codec.autopilot == "ardupilot" else Mode.HOLD
        self.home_xy = (0.0, 0.0)
        self.home_alt_rel_m = 0.0
        self.cruise_m_s = params.cruise_m_s()
        self.mission = MissionExecutor(self)
        self.hold_xy = (0.0, 0.0)
        self.hold_alt_rel_m = 0.0
        self.takeoff_alt_rel_m: float | None = None
        self.setpoint: dict | None = None
        self.offboard_failsafes = 0
        self.offboard_failsafe_t_s: float | None = None
        self._rtl_follower: LegFollower | None = None
        self._rtl_phase = ""
        self._ground_t_s: float | None = None
        self.fence = FenceGeometry([])
        self.fence_breached: list = []
        self.fence_breach_count = 0
        self.fence_breach_time_s = 0.0
        self.fence_action = "report"
        self.gps_fix_type = 3  # GPS_FIX_TYPE_3D_FIX; the "gps" fault lowers it
        self.gps_satellites = 14
        self.loiter_override: float | None = None  # DO_REPOSITION param3 (m; < 0 CCW)
        self.wind_m_s = (0.0, 0.0)  # the "wind" fault: position drift (east, north) while airborne
        #: sim time from which the EKF has a position (ArduPilot "Need Position Estimate" before)
        self.position_ready_t_s = t0_s

    # --- events and conversions ------------------------------------------------------------
    def emit(self, kind: str, *payload) -> None:
        self.events.append((kind, *payload))

    def text(self, severity: int, text: str) -> None:
        self.emit("text", severity, text)

    def latlon_to_xy(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        x, y, _ = self.frame.geodetic_to_enu(lat_deg, lon_deg, 0.0)
        return float(x), float(y)

    def home_geodetic(self) -> tuple[float, float, float]:
        """Home as (lat_deg, lon_deg, alt_amsl_m)."""
        lat, lon, _ = self.frame.enu_to_geodetic(self.home_xy[0], self.home_xy[1], 0.0)
        return float(lat), float(lon), self.origin_alt_amsl_m + self.home_alt_rel_m

    def acceptance_radius_m(self) -> float:
        return max(self.params.acceptance_radius_m(), 0.5)

    def _signed_loiter_radius_m(self) -> float:
        if self.loiter_override is not None:
            return self.loiter_override
        return self.params.loiter_radius_m()

    def loiter_radius_m(self) -> float:
        return abs(self._signed_loiter_radius_m())

    def loiter_direction(self) -> int:
        """-1 clockwise (default), +1 counter-clockwise: a negative loiter radius (DO_REPOSITION
        param3, or WP_LOITER_RAD / NAV_LOITER_RAD), as ArduPilot and PX4 use the sign."""
        return 1 if self._signed_loiter_radius_m() < 0 else -1

    @property
    def airborne(self) -> bool:
        return not self.state.on_ground

    def set_cruise(self, speed_m_s: float) -> None:
        p = self.profile
        self.cruise_m_s = min(p.speed_max_m_s, max(p.speed_min_m_s, speed_m_s, 0.5))
        self.params.set_cruise_m_s(self.cruise_m_s)
        self.text(mav.MAV_SEVERITY_INFO, f"Cruise speed {self.cruise_m_s:.1f} m/s")

    def set_home_here(self) -> None:
        self.home_xy = (self.state.x_m, self.state.y_m)
        self.home_alt_rel_m = self.state.alt_rel_m if self.state.on_ground else 0.0
        self.emit("home")

    def set_home(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        self.home_xy = self.latlon_to_xy(lat_deg, lon_deg)
        self.home_alt_rel_m = alt_amsl_m - self.origin_alt_amsl_m
        self.emit("home")

    # --- arming and modes --------------------------------------------------------------------
    @property
    def has_position_estimate(self) -> bool:
        return self.t_s >= self.position_ready_t_s

    def arming_refusal(self) -> str:
        """Why ArduCopter would refuse to arm now ("" if it would arm); see CONFORMANCE.md.

        ``AP_Arming_Copter::mandatory_gps_checks``: a mode that needs a position (GUIDED, LOITER,
        AUTO, RTL) is not armable before the EKF has one ("Need Position Estimate");
        ``ModeAuto::allows_arming``: AUTO arms only with AUTO_OPTIONS bit 0 (AllowArming).
        """
        if self.codec.autopilot != "ardupilot" or self.codec.vehicle != "copter":
            return ""
        if self.mode == Mode.MISSION and not int(self.params.get("AUTO_OPTIONS")) & 1:
            return "Arm: Auto mode not armable"
        needs_position = self.mode in (Mode.MISSION, Mode.OFFBOARD, Mode.HOLD, Mode.RTL)
        if needs_position and not self.has_position_estimate:
            return "PreArm: Need Position Estimate"
        return ""

    def arm(self, arm: bool, force: bool = False) -> tuple[bool, str]:
        if arm == self.armed:
            return True, ""
        if arm:
            why = self.arming_refusal()
            if why and not (force and why.startswith("PreArm")):
                return False, why
            self.armed = True
            if self.state.on_ground:
                self.set_home_here()
            self.text(mav.MAV_SEVERITY_INFO, "Armed")
            if self.mode == Mode.MISSION:
                self.mission.start()
            return True, ""
        if self.airborne and not force:
            return False, "Disarming denied: in the air"
        self.armed = False
        self.takeoff_alt_rel_m = None
        self.text(mav.MAV_SEVERITY_INFO, "Disarmed")
        return True, ""

    def set_mode(self, mode: Mode, *, reason: str = "") -> tuple[bool, str]:
        if not self.codec.supports(mode):
            return False, f"Mode {mode.value} not available"
        if mode == Mode.MISSION and not self.mission.has_items:
            return False, "Mission rejected: no mission uploaded"
        if mode == Mode.MISSION and self.mission.invalid_reason:
            # PX4's mode requirements: no valid mission (the health report repeats the
            # navigator's feasibility message)
            return False, self.mission.invalid_reason
        if (mode == Mode.MISSION and self.mode != Mode.MISSION and self.armed
                and self.state.on_ground and self.codec.autopilot == "ardupilot"
                and self.codec.vehicle == "copter" and not self.mission.starts_with_takeoff()):
            return False, "Auto: Missing Takeoff Cmd"   # ArduCopter/mode_auto.cpp ModeAuto::init
        if (mode == Mode.OFFBOARD and self.codec.autopilot == "px4"
                and not self._setpoint_fresh()):
            return False, "Offboard rejected: no setpoints received"
        previous = self.mode
        self.mode = mode
        self.loiter_override = None
        if mode == Mode.MISSION:
            if self.armed:
                self.mission.start()
        elif mode == Mode.HOLD:
            self.hold_here()
        elif mode == Mode.RTL:
            self.start_rtl_behaviour()
        elif mode == Mode.LAND:
            self.hold_xy = (self.state.x_m, self.state.y_m)
        elif mode == Mode.TAKEOFF:
            self.takeoff_alt_rel_m = self.params.takeoff_alt_m() + self.home_alt_rel_m
        elif mode == Mode.OFFBOARD and previous != Mode.OFFBOARD:
            self.hold_here()
        if mode != Mode.MISSION and previous == Mode.MISSION:
            self.mission.status = "not_started" if self.mission.status == "active" \
                else self.mission.status
        if mode != previous:
            name = self.codec.name(mode)
            self.text(mav.MAV_SEVERITY_INFO, f"Mode {name}{' (' + reason + ')' if reason else ''}")
            self.emit("mode", mode)
        return True, ""

    def takeoff(self, alt_rel_home_m: float) -> tuple[bool, str]:
        if not self.armed:
            return False, "Takeoff denied: not armed"
        target = (alt_rel_home_m if alt_rel_home_m > 0 else self.params.takeoff_alt_m()) \
            + self.home_alt_rel_m
        if self.codec.autopilot == "ardupilot" and self.codec.vehicle == "copter":
            if self.mode != Mode.OFFBOARD:
                return False, "Takeoff denied: copter must be in GUIDED"
            self.hold_here()
            self.hold_alt_rel_m = target
            self.takeoff_alt_rel_m = target
            self.setpoint = None
            return True, ""
        self.set_mode(Mode.TAKEOFF)
        self.takeoff_alt_rel_m = target
        return True, ""

    def hold_here(self) -> None:
        """Hold where the vehicle can stop: a copter's braking point ahead, a plane's position."""
        s = self.state
        ahead = 0.0
        if self.profile.can_hover and not s.on_ground:
            ahead = s.speed_m_s ** 2 / (2.0 * 0.7 * self.profile.accel_max_m_s2)
        self.hold_xy = (s.x_m + ahead * math.cos(s.heading_rad),
                        s.y_m + ahead * math.sin(s.heading_rad))
        self.hold_alt_rel_m = s.alt_rel_m

    def hold_steer(self) -> tuple[Steer, float]:
        steer = loiter_steer(self.state, self.profile, self.hold_xy[0], self.hold_xy[1],
                             self.loiter_radius_m(), self.cruise_m_s, self.loiter_direction())
        return steer, self.hold_alt_rel_m

    # --- RTL and land --------------------------------------------------------------------------
    def start_rtl_behaviour(self) -> None:
        self._rtl_phase = "return"
        leg = Leg(self.state.x_m, self.state.y_m, self.home_xy[0], self.home_xy[1],
                  stop_at_end=True)
        self._rtl_follower = LegFollower(leg, self.profile, self.cruise_m_s,
                                         self.acceptance_radius_m())
        rtl_alt = self.params.rtl_alt_m() + self.home_alt_rel_m
        self.hold_alt_rel_m = max(rtl_alt, self.state.alt_rel_m) if self.profile.can_hover \
            else rtl_alt
        self.text(mav.MAV_SEVERITY_INFO, "Returning to launch")

    def rtl_steer(self) -> tuple[Steer, float, bool]:
        """RTL guidance: (steer, altitude target, finished)."""
        if self._rtl_follower is None:
            self.start_rtl_behaviour()
        if self._rtl_phase == "return":
            assert self._rtl_follower is not None
            steer = self._rtl_follower.update(self.state)
            if not steer.reached:
                return steer, self.hold_alt_rel_m, False
            self._rtl_phase = "land" if self.profile.can_hover else "loiter"
            self.hold_xy = self.home_xy
        if self._rtl_phase == "land":
            steer, alt, landed = self.land_steer(*self.home_xy)
            return steer, alt, landed
        steer = loiter_steer(self.state, self.profile, self.home_xy[0], self.home_xy[1],
                             self.loiter_radius_m(), self.cruise_m_s)
        return steer, self.hold_alt_rel_m, True

    def land_steer(self, x_m: float, y_m: float) -> tuple[Steer, float, bool]:
        """Land at (x, y) (copter) or straight ahead (plane): (steer, alt target, landed)."""
        if self.state.on_ground:
            if self._ground_t_s is None:
                self._ground_t_s = self.t_s
                self.text(mav.MAV_SEVERITY_INFO, "Landed")
            if self.armed and self.t_s - self._ground_t_s > 1.0 and self.state.speed_m_s < 0.5:
                self.arm(False, force=True)
                return Steer(0.0, 0.0), 0.0, True
            return Steer(0.0, 0.0), 0.0, False
        self._ground_t_s = None
        if self.profile.can_hover:
            steer = loiter_steer(self.state, self.profile, x_m, y_m, 0.0, self.cruise_m_s)
            near = math.hypot(self.state.x_m - x_m, self.state.y_m - y_m) < 2.0
            return steer, (self.home_alt_rel_m if near else self.state.alt_rel_m), False
        return Steer(0.0, self.profile.speed_min_m_s), self.home_alt_rel_m, False

    # --- offboard ------------------------------------------------------------------------------
    def _setpoint_fresh(self) -> bool:
        return (self.setpoint is not None
                and self.t_s - self.setpoint["t"] <= self.params.offboard_loss_timeout_s())

    def set_setpoint(self, pos: tuple[float, float, float] | None,
                     vel: tuple[float, float, float] | None) -> None:
        """A new offboard setpoint: ENU position (x, y, alt rel origin) and/or ENU velocity."""
        ff = 0.0
        old = self.setpoint
        if vel is not None and old is not None and old.get("vel") is not None:
            dt = self.t_s - old["t"]
            v0, v1 = old["vel"], vel
            if dt > 1e-3 and math.hypot(v0[0], v0[1]) > 0.5 and math.hypot(v1[0], v1[1]) > 0.5:
                ff = wrap(math.atan2(v1[1], v1[0]) - math.atan2(v0[1], v0[0])) / dt
                ff = max(-self.profile.turn_rate_max_rad_s, min(self.profile.turn_rate_max_rad_s,
                                                                ff))
        self.setpoint = {"t": self.t_s, "pos": pos, "vel": vel, "ff": ff}

    def _offboard_steer(self) -> tuple[Steer, float]:
        sp = self.setpoint
        if sp is None:
            return self.hold_steer()
        age = self.t_s - sp["t"]
        pos, vel = sp["pos"], sp["vel"]
        if vel is not None and self.codec.autopilot == "ardupilot" and \
                age > self.params.offboard_loss_timeout_s():
            if pos is None:
                self.hold_here()
                self.setpoint = None
                return self.hold_steer()
            vel = None
        if pos is not None and vel is not None:
            vx = vel[0] + OFFBOARD_POS_GAIN_1_S * (pos[0] - self.state.x_m)
            vy = vel[1] + OFFBOARD_POS_GAIN_1_S * (pos[1] - self.state.y_m)
            return velocity_steer(self.state, self.profile, vx, vy, sp["ff"]), pos[2]
        if pos is not None:
            steer = loiter_steer(self.state, self.profile, pos[0], pos[1],
                                 self.loiter_radius_m(), self.cruise_m_s,
                                 self.loiter_direction())
            return steer, pos[2]
        assert vel is not None
        alt = self.state.alt_rel_m + vel[2] / 0.8
        return velocity_steer(self.state, self.profile, vel[0], vel[1], sp["ff"]), alt

    def _check_offboard_loss(self) -> None:
        if self.mode != Mode.OFFBOARD or self.codec.autopilot != "px4" or not self.armed:
            return
        if self._setpoint_fresh():
            return
        self.offboard_failsafes += 1
        self.offboard_failsafe_t_s = self.t_s
        action = int(self.params.get("COM_OBL_RC_ACT"))
        target = {3: Mode.RTL, 4: Mode.LAND}.get(action, Mode.HOLD)
        self.text(mav.MAV_SEVERITY_WARNING,
                  f"Failsafe: offboard setpoints lost, switching to {self.codec.name(target)}")
        self.set_mode(target, reason="offboard loss")

    # --- fence ---------------------------------------------------------------------------------
    def set_fence(self, fence: FenceGeometry) -> None:
        self.fence = fence
        self.fence_breached = []

    def _fence_enabled(self) -> bool:
        if self.codec.autopilot == "ardupilot":
            return self.params.get("FENCE_ENABLE") >= 1
        return True

    def _check_fence(self) -> None:
        if not self.fence or not self.armed or not self.airborne or not self._fence_enabled():
            if self.fence_breached and not self.fence:
                self.fence_breached = []
            return
        bad = self.fence.breaches(self.state.x_m, self.state.y_m)
        if bad and not self.fence_breached:
            self.fence_breach_count += 1
            self.fence_breach_time_s = self.t_s
            action = self.fence_action
            self.text(mav.MAV_SEVERITY_CRITICAL,
                      f"Fence breach: {bad[0].describe()}, action {action}")
            target = {"hold": Mode.HOLD, "rtl": Mode.RTL, "land": Mode.LAND}.get(action)
            if target is not None and self.mode != target:
                if not self.codec.supports(target):
                    target = Mode.RTL
                self.set_mode(target, reason="fence")
        elif not bad and self.fence_breached:
            self.text(mav.MAV_SEVERITY_INFO, "Fence breach cleared")
        self.fence_breached = bad

    # --- the step ------------------------------------------------------------------------------
    def _guidance(self) -> tuple[Steer, float]:
        mode = self.mode
        if not self.armed:
            return Steer(0.0, 0.0), 0.0
        if mode == Mode.MISSION:
            return self.mission.step()
        if mode == Mode.OFFBOARD:
            return self._offboard_steer()
        if mode == Mode.RTL:
            steer, alt, _ = self.rtl_steer()
            return steer, alt
        if mode == Mode.LAND:
            steer, alt, _ = self.land_steer(*self.hold_xy)
            return steer, alt
        if mode == Mode.TAKEOFF:
            target = self.takeoff_alt_rel_m or self.params.takeoff_alt_m()
            if self.airborne and self.state.alt_rel_m >= target - 1.0:
                self.text(mav.MAV_SEVERITY_INFO, "Takeoff complete")
                self.takeoff_alt_rel_m = None
                self.set_mode(Mode.HOLD)
                self.hold_alt_rel_m = target
                return self.hold_steer()
            speed = 0.0 if self.profile.can_hover else self.cruise_m_s
            return Steer(0.0, speed), target
        if mode == Mode.HOLD:
            if self.state.on_ground:
                return Steer(0.0, 0.0), 0.0
            return self.hold_steer()
        # MANUAL: hold course, speed and altitude
        speed = self.state.speed_m_s if self.airborne else 0.0
        return Steer(0.0, speed), self.state.alt_rel_m if self.airborne else 0.0

    def step(self, dt_s: float) -> None:
        """Advance the vehicle by ``dt_s`` of simulated time."""
        self.t_s += dt_s
        self._check_offboard_loss()
        steer, alt = self._guidance()
        was_ground = self.state.on_ground
        step(self.state, Command(steer.heading_rate_rad_s, steer.speed_m_s, alt), self.profile,
             dt_s, airborne_allowed=self.armed)
        if not self.state.on_ground and self.wind_m_s != (0.0, 0.0):
            self.state.x_m += self.wind_m_s[0] * dt_s
            self.state.y_m += self.wind_m_s[1] * dt_s
        if was_ground and not self.state.on_ground:
            self.text(mav.MAV_SEVERITY_INFO, "Takeoff")
        if not was_ground and self.state.on_ground and self.mode not in (Mode.LAND, Mode.RTL) \
                and not (self.mode == Mode.MISSION):
            self.text(mav.MAV_SEVERITY_WARNING, "Touched down")
        self._check_fence()
