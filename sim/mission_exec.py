"""Mission execution: walks the stored items, flies them, reports progress.

Supported: NAV_WAYPOINT (16; param2 acceptance radius if > 0, param1 hold time), NAV_LOITER_UNLIM
(17), NAV_LOITER_TURNS (18), NAV_LOITER_TIME (19), NAV_RETURN_TO_LAUNCH (20), NAV_LAND (21),
NAV_TAKEOFF (22), NAV_LOITER_TO_ALT (31), NAV_DELAY (93) / CONDITION_DELAY (112), DO_JUMP (177),
DO_CHANGE_SPEED (178), DO_SET_HOME (179); other stored commands are skipped.  Navigation items
report MISSION_ITEM_REACHED when done (loiter-unlimited: on arrival); DO items do not.

Altitudes: frames GLOBAL_RELATIVE_ALT(_INT) are relative to home, GLOBAL(_INT) are AMSL; a
latitude/longitude of 0/0 means "here".  The ArduPilot flavour starts at seq 1 (seq 0 is home).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.units import dege7_to_deg
from sim.guidance import Leg, LegFollower, Steer, loiter_steer
from sim.modes import Mode

if TYPE_CHECKING:
    from sim.flight import FlightController
    from sim.mission_server import StoredItem

POSITION_TARGETS = {16, 17, 18, 19, 21, 31}
NAV_COMMANDS = POSITION_TARGETS | {20, 22, 93}
RELATIVE_FRAMES = {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                   mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}

NOT_STARTED, ACTIVE, COMPLETE = "not_started", "active", "complete"


class MissionExecutor:
    """Runs the mission for a :class:`sim.flight.FlightController`."""

    def __init__(self, fc: FlightController) -> None:
        self.fc = fc
        self.items: list[StoredItem] = []
        self.first_seq = 1 if fc.codec.autopilot == "ardupilot" else 0
        self.current = self.first_seq
        self.status = NOT_STARTED
        self._follower: LegFollower | None = None
        self._item_t0 = 0.0
        self._phase = ""
        self._jumps: dict[int, int] = {}
        self._prev_xy: tuple[float, float] | None = None
        self._carry: tuple | None = None   # (entry arc, tangent distance) from a turn start
        #: PX4: why the feasibility check refused the stored mission ("" when valid)
        self.invalid_reason = ""

    # --- list management -------------------------------------------------------------------
    def load(self, items: list[StoredItem]) -> None:
        """A new mission was stored: start over at the first item."""
        self.items = items
        self.current = self.first_seq
        self.status = NOT_STARTED
        self._reset_item()
        self._jumps.clear()
        self._prev_xy = None
        self.fc.emit("current", self.current)
        if self.fc.armed and self.fc.mode.value == "mission" and self.has_items:
            self.start()              # replaced while flying it: fly the new one

    @property
    def count(self) -> int:
        return len(self.items)

    @property
    def has_items(self) -> bool:
        return len(self.items) > self.first_seq

    def starts_with_takeoff(self) -> bool:
        """AP_Mission::starts_with_takeoff_cmd: the first NAV command from the current item
        (NAV_DELAY skipped) is a takeoff."""
        for it in self.items[max(self.current, self.first_seq):]:
            if it.command == 93 or it.command not in NAV_COMMANDS:
                continue
            return it.command == 22
        return False

    def _plane_rtl_next(self) -> bool:
        """ArduPlane: the next item is NAV_RETURN_TO_LAUNCH, which switches the mode to RTL."""
        fc = self.fc
        return (fc.codec.autopilot == "ardupilot" and fc.codec.vehicle == "plane"
                and self.status == ACTIVE and self.current < len(self.items)
                and self.items[self.current].command == 20)

    def set_current(self, seq: int) -> bool:
        if not self.first_seq <= seq < len(self.items) and not (
                seq == 0 and self.first_seq == 1 and self.has_items):
            return False
        self.current = max(seq, self.first_seq)
        if self.status == COMPLETE:
            self.status = NOT_STARTED
        self._reset_item()
        self._prev_xy = None
        self.fc.emit("current", self.current)
        return True

    def start(self) -> None:
        """Entering MISSION/AUTO: resume at the current item (restart after completion)."""
        if self.status == COMPLETE or self.current >= len(self.items):
            self.current = self.first_seq
            self._jumps.clear()
            self.fc.emit("current", self.current)
        self.status = ACTIVE
        self._reset_item()

    def _reset_item(self) -> None:
        self._here: tuple[int, float, float] | None = None
        self._follower = None
        self._phase = ""
        self._item_t0 = self.fc.t_s
        self._carry = None

    # --- geometry helpers ------------------------------------------------------------------
    def target_xy(self, it: StoredItem) -> tuple[float, float]:
        """Item position in ENU; 0/0 means "where the vehicle was when the item began"."""
        if it.x == 0 and it.y == 0:
            if self._here is None or self._here[0] != it.seq:
                self._here = (it.seq, self.fc.state.x_m, self.fc.state.y_m)
            return self._here[1], self._here[2]
        return self.fc.latlon_to_xy(dege7_to_deg(it.x), dege7_to_deg(it.y))

    def target_alt_rel(self, it: StoredItem) -> float:
        """Item altitude relative to the local origin (metres)."""
        if it.frame in RELATIVE_FRAMES:
            return it.z + self.fc.home_alt_rel_m
        return it.z - self.fc.origin_alt_amsl_m

    def _next_position_target(self, seq: int) -> tuple[float, float] | None:
        for it in self.items[seq + 1:]:
            if it.command in POSITION_TARGETS and not (it.x == 0 and it.y == 0):
                return self.target_xy(it)
            if it.command in NAV_COMMANDS or it.command == 177:
                return None
        return None

    def _advance(self, reached_seq: int | None) -> None:
        if reached_seq is not None:
            self.fc.emit("reached", reached_seq)
        carry = self._carry if reached_seq is not None else None
        self.current += 1
        self._reset_item()
        self._carry = carry
        if self.current >= len(self.items):
            self.current = len(self.items) - 1
            self.status = COMPLETE
            self.fc.emit("text", mav.MAV_SEVERITY_INFO, "Mission complete")
            self.fc.hold_here()
        self.fc.emit("current", self.current)

    # --- the step ----------------------------------------------------------------------------
    def step(self) -> tuple[Steer, float]:
        """Guidance for this step: (steer, altitude target relative to origin)."""
        fc = self.fc
        for _ in range(len(self.items) + 1):  # DO items execute instantly, in a chain
            if self.status != ACTIVE:
                return fc.hold_steer()
            it = self.items[self.current]
            if it.command in NAV_COMMANDS:
                return self._nav(it)
            self._do(it)
        return fc.hold_steer()

    def _do(self, it: StoredItem) -> None:
        fc = self.fc
        if it.command == 178 and it.param2 > 0:
            fc.set_cruise(it.param2)
        elif it.command == 179:
            if it.param1 >= 1:
                fc.set_home_here()
            else:
                fc.set_home(dege7_to_deg(it.x), dege7_to_deg(it.y), it.z)
        elif it.command == 177:
            target, repeat = int(it.param1), int(it.param2)
            left = self._jumps.setdefault(it.seq, repeat)
            if (left != 0) and self.first_seq <= target < len(self.items):
                if left > 0:
                    self._jumps[it.seq] = left - 1
                self.current = target
                self._reset_item()
                fc.emit("current", self.current)
                return
        self._advance(None)

    def _leg_for(self, it: StoredItem, stop: bool) -> LegFollower:
        fc = self.fc
        end = self.target_xy(it)
        start = self._prev_xy if self._prev_xy is not None else (fc.state.x_m, fc.state.y_m)
        if math.hypot(end[0] - start[0], end[1] - start[1]) < 1.0:
            start = (fc.state.x_m, fc.state.y_m)
        nxt = None if stop else self._next_position_target(it.seq)
        arc, tangent = self._carry if self._carry else (None, 0.0)
        acc = it.param2 if (it.command == 16 and it.param2 > 0) else fc.acceptance_radius_m()
        leg = Leg(start[0], start[1], end[0], end[1], next_xy=nxt, entry_arc=arc,
                  entry_tangent_m=tangent, stop_at_end=stop)
        return LegFollower(leg, fc.profile, fc.cruise_m_s, acc)

    def _nav(self, it: StoredItem) -> tuple[Steer, float]:
        fc = self.fc
        cmd = it.command
        alt = self.target_alt_rel(it)
        if cmd == 22:  # takeoff: climb here (copter) or straight ahead (plane)
            if fc.state.alt_rel_m >= alt - 1.0 and not fc.state.on_ground:
                self._prev_xy = (fc.state.x_m, fc.state.y_m)
                self._advance(it.seq)
                return self.step()
            if fc.profile.can_hover:
                return Steer(0.0, 0.0), alt
            return Steer(0.0, fc.cruise_m_s), alt
        if cmd == 93:
            if fc.t_s - self._item_t0 >= it.param1:
                self._advance(it.seq)
                return self.step()
            return fc.hold_steer()
        if cmd == 20 and self._plane_rtl_next():
            # ArduPlane/commands_logic.cpp start_command: set_mode(mode_rtl, MISSION_CMD); the
            # mission stops there and this item is never reported reached
            fc.set_mode(Mode.RTL, reason="Mission command")
            steer, alt_t, _ = fc.rtl_steer()
            return steer, alt_t
        if cmd == 20:
            if self._phase == "":
                fc.start_rtl_behaviour()
                self._phase = "rtl"
            steer, alt_t, done = fc.rtl_steer()
            if done:
                self._advance(it.seq)
            return steer, alt_t
        stop = (cmd != 16) or (it.param1 > 0 and fc.profile.can_hover) or cmd == 21
        if self._phase == "":
            self._follower = self._leg_for(it, stop)
            self._phase = "leg"
        if self._phase == "leg":
            assert self._follower is not None
            steer = self._follower.update(fc.state)
            if fc.state.on_ground or fc.state.alt_rel_m < 3.0 + fc.home_alt_rel_m:
                steer = Steer(0.0, steer.speed_m_s if not fc.profile.can_hover else 0.0,
                              reached=False)
            if steer.reached:
                end = self.target_xy(it)
                self._prev_xy = end
                if cmd == 16 and not (it.param1 > 0 and fc.profile.can_hover):
                    if steer.turn_started:
                        self._carry = (self._follower.next_arc, self._follower.turn_distance_m)
                    self._advance(it.seq)
                    if self._plane_rtl_next():
                        return self.step()      # the RTL item starts in the same loop
                    return steer, alt
                self._phase = "arrived"
                self._item_t0 = fc.t_s
                if cmd == 17:
                    fc.emit("reached", it.seq)
            else:
                return steer, alt
        # arrived at a loiter/land/hold point
        tx, ty = self.target_xy(it)
        if cmd == 21:
            steer, alt_t, landed = fc.land_steer(tx, ty)
            if landed:
                self._advance(it.seq)
            return steer, alt_t
        # NAV_LOITER_TO_ALT keeps its radius in param2, the other loiters in param3 (MAVLink
        # common: positive clockwise, negative counter-clockwise)
        p_radius = it.param2 if cmd == 31 else it.param3
        radius = abs(p_radius) if cmd in (18, 19, 31) and abs(p_radius) > 0 \
            else fc.loiter_radius_m()
        direction = -1 if (p_radius >= 0 or cmd == 17) else 1
        steer = loiter_steer(fc.state, fc.profile, tx, ty, radius, fc.cruise_m_s, direction)
        elapsed = fc.t_s - self._item_t0
        done = False
        if cmd == 19 or cmd == 16:
            done = elapsed >= it.param1
        elif cmd == 18:
            lap_s = 2 * math.pi * max(radius, 1.0) / max(fc.cruise_m_s, 0.5)
            done = elapsed >= it.param1 * (lap_s if not fc.profile.can_hover else 2.0)
        elif cmd == 31:
            done = abs(fc.state.alt_rel_m - alt) < 1.0
        if done:
            self._prev_xy = (tx, ty)
            self._advance(it.seq)
        return steer, alt
