"""Typed mission items: exactly the fields of MAVLink's MISSION_ITEM_INT, validated.

Pure core: the MAVLink enum values used here are spelled as local ``IntEnum`` members (the
numbers are the MAVLink common dialect's), so the core never imports pymavlink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from gcs_planner.enums import ParseableEnum
from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint


class Firmware(ParseableEnum):
    """Autopilot firmware conventions."""

    __label__ = "firmware"

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class VehicleKind(ParseableEnum):
    """Airframe class: parameter meanings differ (ArduPilot Plane vs Copter)."""

    __label__ = "vehicle"

    PLANE = "plane"
    COPTER = "copter"


class MissionType(IntEnum):
    """MAV_MISSION_TYPE."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


class MavFrame(IntEnum):
    """MAV_FRAME values used by missions."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class MavCmd(IntEnum):
    """MAV_CMD values used by missions and fences."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_LOITER_TO_ALT = 31
    NAV_FENCE_RETURN_POINT = 5000
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
    NAV_FENCE_CIRCLE_INCLUSION = 5003
    NAV_FENCE_CIRCLE_EXCLUSION = 5004
    NAV_RALLY_POINT = 5100
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_JUMP = 177
    MISSION_START = 300


#: Frames whose x/y are latitude/longitude (degE7 in MISSION_ITEM_INT).
GLOBAL_FRAMES = frozenset(
    {
        MavFrame.GLOBAL, MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_INT,
        MavFrame.GLOBAL_RELATIVE_ALT_INT, MavFrame.GLOBAL_TERRAIN_ALT,
        MavFrame.GLOBAL_TERRAIN_ALT_INT,
    }
)

_INT32 = 2**31
#: Largest finite float32 (MAVLink params and z are float32 on the wire).
FLOAT32_MAX = 3.4028234663852886e38


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT.

    Parameters
    ----------
    seq : int
        Position in the list (0-based).
    frame : int
        MAV_FRAME (see :class:`MavFrame`).
    command : int
        MAV_CMD (see :class:`MavCmd`).
    current : int
        1 for the item the vehicle starts with, else 0.
    autocontinue : int
        1 to continue to the next item when this one completes.
    param1 .. param4 : float
        Command parameters (meaning per MAV_CMD; NaN means "unchanged/default" in MAVLink).
    x, y : int
        Latitude / longitude in degE7 for global frames; otherwise the command's x/y.
    z : float
        Altitude in metres in ``frame``'s datum (relative to home for ``GLOBAL_RELATIVE_ALT``).
    mission_type : MissionType
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: MissionType = MissionType.MISSION

    def __post_init__(self) -> None:
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(
                    f"MissionItem.{name}: expected an integer, got {type(value).__name__} {value!r}"
                )
        if not 0 <= self.seq < 65536:
            raise ConfigError(f"MissionItem.seq: expected 0..65535, got {self.seq}")
        if not 0 <= self.frame < 256:
            raise ConfigError(f"MissionItem.frame: expected a MAV_FRAME 0..255, got {self.frame}")
        if not 0 <= self.command < 65536:
            raise ConfigError(f"MissionItem.command: expected a MAV_CMD 0..65535, got "
                              f"{self.command}")
        if self.current not in (0, 1):
            raise ConfigError(f"MissionItem.current: expected 0 or 1, got {self.current}")
        if self.autocontinue not in (0, 1):
            raise ConfigError(f"MissionItem.autocontinue: expected 0 or 1, got {self.autocontinue}")
        for name in ("x", "y"):
            if not -_INT32 <= getattr(self, name) < _INT32:
                raise ConfigError(f"MissionItem.{name}: outside int32: {getattr(self, name)}")
        if self.frame in GLOBAL_FRAMES:
            if not -900_000_000 <= self.x <= 900_000_000:
                raise ConfigError(f"MissionItem.x: latitude degE7 out of range: {self.x}")
            if not -1_800_000_000 <= self.y <= 1_800_000_000:
                raise ConfigError(f"MissionItem.y: longitude degE7 out of range: {self.y}")
        object.__setattr__(self, "mission_type", MissionType(int(self.mission_type)))
        for name in ("param1", "param2", "param3", "param4", "z"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"MissionItem.{name}: expected a number, got "
                                  f"{type(value).__name__}")
            try:
                value = float(value)
            except OverflowError:
                raise ConfigError(f"MissionItem.{name}: outside float32") from None
            if name == "z" and not math.isfinite(value):
                raise ConfigError(f"MissionItem.z: must be finite, got {value!r}")
            # NaN is MAVLink's "unchanged/default" for params; infinities and values beyond
            # float32 cannot be sent
            if not math.isnan(value) and not abs(value) <= FLOAT32_MAX:
                raise ConfigError(f"MissionItem.{name}: {value!r} is outside float32")
            object.__setattr__(self, name, value)

    @property
    def is_global(self) -> bool:
        """True when x/y are latitude/longitude."""
        return self.frame in GLOBAL_FRAMES

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    def with_seq(self, seq: int, current: int | None = None) -> MissionItem:
        """A copy renumbered to ``seq`` (and optionally with a new ``current`` flag)."""
        from dataclasses import replace

        return replace(self, seq=seq, current=self.current if current is None else current)


@dataclass(frozen=True)
class MissionPlan:
    """An ordered list of items of one mission type, for one firmware convention.

    For ArduPilot missions, ``items[0]`` is the home position (seq 0), as the firmware stores it.
    For PX4 there is no home item.
    """

    items: tuple[MissionItem, ...]
    mission_type: MissionType = MissionType.MISSION
    firmware: Firmware = Firmware.ARDUPILOT
    vehicle: VehicleKind = VehicleKind.PLANE
    home: GeoPoint | None = None
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", tuple(self.items))
        for i, item in enumerate(self.items):
            if not isinstance(item, MissionItem):
                raise ConfigError(f"MissionPlan.items[{i}]: expected MissionItem, got {item!r}")
            if item.seq != i:
                raise ConfigError(f"MissionPlan.items[{i}]: seq is {item.seq}, expected {i}")
            if item.mission_type != self.mission_type:
                raise ConfigError(
                    f"MissionPlan.items[{i}]: mission_type {item.mission_type.name} differs "
                    f"from the plan's {self.mission_type.name}"
                )

    def __len__(self) -> int:
        return len(self.items)
