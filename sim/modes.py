"""Flight modes: one internal set, encoded the way each autopilot flavour reports it.

Internal modes (:class:`Mode`) are what the sim flies.  At the MAVLink edge they become

- **PX4**: ``custom_mode = (main_mode << 16) | (sub_mode << 24)`` (px4_custom_mode.h):
  main MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub-modes
  READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6.
- **ArduPilot Plane**: MANUAL 0, CIRCLE 1, STABILIZE 2, FBWA 5, AUTO 10, RTL 11, LOITER 12,
  TAKEOFF 13, GUIDED 15.  **ArduPilot Copter**: STABILIZE 0, ALT_HOLD 2, AUTO 3, GUIDED 4,
  LOITER 5, RTL 6, LAND 9, BRAKE 17.

HEARTBEAT ``base_mode`` always carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, plus SAFETY_ARMED when
armed and the AUTO/GUIDED/STABILIZE flags that match the mode.
"""

from __future__ import annotations

from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mav

PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
            "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


class Mode(Enum):
    """What the sim is doing (flavour-neutral)."""

    MANUAL = "manual"      # PX4 MANUAL / Plane MANUAL / Copter STABILIZE: holds course & alt
    MISSION = "mission"    # PX4 AUTO.MISSION / ArduPilot AUTO
    HOLD = "hold"          # PX4 AUTO.LOITER / ArduPilot LOITER
    OFFBOARD = "offboard"  # PX4 OFFBOARD / ArduPilot GUIDED (setpoints and reposition targets)
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"    # PX4 AUTO.TAKEOFF / Plane TAKEOFF (Copter uses GUIDED takeoff)


_PLANE = {Mode.MANUAL: 0, Mode.MISSION: 10, Mode.RTL: 11, Mode.HOLD: 12, Mode.TAKEOFF: 13,
          Mode.OFFBOARD: 15}
_PLANE_ALIASES = {1: Mode.HOLD, 2: Mode.MANUAL, 5: Mode.MANUAL, 6: Mode.MANUAL, 7: Mode.MANUAL}
_COPTER = {Mode.MANUAL: 0, Mode.MISSION: 3, Mode.OFFBOARD: 4, Mode.HOLD: 5, Mode.RTL: 6,
           Mode.LAND: 9}
_COPTER_ALIASES = {2: Mode.MANUAL, 16: Mode.HOLD, 17: Mode.HOLD, 7: Mode.HOLD}
_PX4 = {Mode.MANUAL: ("MANUAL", None), Mode.MISSION: ("AUTO", "MISSION"),
        Mode.HOLD: ("AUTO", "LOITER"), Mode.OFFBOARD: ("OFFBOARD", None),
        Mode.RTL: ("AUTO", "RTL"), Mode.LAND: ("AUTO", "LAND"),
        Mode.TAKEOFF: ("AUTO", "TAKEOFF")}

_PX4_NAMES = {Mode.MANUAL: "MANUAL", Mode.MISSION: "MISSION", Mode.HOLD: "HOLD",
              Mode.OFFBOARD: "OFFBOARD", Mode.RTL: "RTL", Mode.LAND: "LAND",
              Mode.TAKEOFF: "TAKEOFF"}
_AP_PLANE_NAMES = {0: "MANUAL", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 15: "GUIDED"}
_AP_COPTER_NAMES = {0: "STABILIZE", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND"}


class ModeCodec:
    """Encode/decode :class:`Mode` for one flavour (``px4``/``ardupilot``) and vehicle."""

    def __init__(self, autopilot: str, vehicle: str) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")
        if vehicle not in ("plane", "copter"):
            raise ValueError(f"vehicle must be plane or copter, got {vehicle!r}")
        self.autopilot = autopilot
        self.vehicle = vehicle

    @property
    def mav_autopilot(self) -> int:
        return (mav.MAV_AUTOPILOT_PX4 if self.autopilot == "px4"
                else mav.MAV_AUTOPILOT_ARDUPILOTMEGA)

    @property
    def mav_type(self) -> int:
        return mav.MAV_TYPE_FIXED_WING if self.vehicle == "plane" else mav.MAV_TYPE_QUADROTOR

    def supports(self, mode: Mode) -> bool:
        if self.autopilot == "px4":
            return True
        table = _PLANE if self.vehicle == "plane" else _COPTER
        return mode in table

    def custom_mode(self, mode: Mode) -> int:
        """The HEARTBEAT ``custom_mode`` for ``mode``."""
        if self.autopilot == "px4":
            main, sub = _PX4[mode]
            return (PX4_MAIN[main] << 16) | ((PX4_AUTO_SUB[sub] if sub else 0) << 24)
        table = _PLANE if self.vehicle == "plane" else _COPTER
        if mode not in table:  # e.g. Copter has no TAKEOFF mode: it takes off in GUIDED
            mode = Mode.OFFBOARD
        return table[mode]

    def base_mode(self, mode: Mode, armed: bool) -> int:
        flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if armed:
            flags |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if mode == Mode.MANUAL:
            flags |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            flags |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
            if mode != Mode.OFFBOARD:
                flags |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        return flags

    def name(self, mode: Mode) -> str:
        """The mode name the flavour would print (for STATUSTEXT)."""
        if self.autopilot == "px4":
            return _PX4_NAMES[mode]
        names = _AP_PLANE_NAMES if self.vehicle == "plane" else _AP_COPTER_NAMES
        return names.get(self.custom_mode(mode), mode.value.upper())

    def decode(self, base_mode: int, custom_main: float, custom_sub: float) -> Mode | None:
        """DO_SET_MODE params (param1 base mode, param2 custom mode, param3 sub mode) → Mode.

        Returns None for a mode this sim does not fly.
        """
        base = int(base_mode)
        if not base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if base & mav.MAV_MODE_FLAG_AUTO_ENABLED:
                return Mode.MISSION
            if base & mav.MAV_MODE_FLAG_GUIDED_ENABLED:
                return Mode.OFFBOARD
            return Mode.MANUAL if base & mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED else None
        main = int(custom_main)
        if self.autopilot == "px4":
            sub = int(custom_sub)
            if main == PX4_MAIN["AUTO"]:
                by_sub = {PX4_AUTO_SUB["MISSION"]: Mode.MISSION, PX4_AUTO_SUB["LOITER"]: Mode.HOLD,
                          PX4_AUTO_SUB["RTL"]: Mode.RTL, PX4_AUTO_SUB["LAND"]: Mode.LAND,
                          PX4_AUTO_SUB["TAKEOFF"]: Mode.TAKEOFF,
                          PX4_AUTO_SUB["READY"]: Mode.HOLD}
                return by_sub.get(sub)
            if main == PX4_MAIN["OFFBOARD"]:
                return Mode.OFFBOARD
            if main in (PX4_MAIN["MANUAL"], PX4_MAIN["STABILIZED"], PX4_MAIN["ALTCTL"],
                        PX4_MAIN["POSCTL"], PX4_MAIN["ACRO"]):
                return Mode.MANUAL
            return None
        table = _PLANE if self.vehicle == "plane" else _COPTER
        aliases = _PLANE_ALIASES if self.vehicle == "plane" else _COPTER_ALIASES
        for mode, number in table.items():
            if number == main:
                return mode
        return aliases.get(main)
