"""Vehicle profiles: every limit the planner and the mission use, in one frozen value (SI).

A :class:`VehicleProfile` describes one aircraft: speed envelope, turn rate, heading and
longitudinal acceleration, climb and descent rates, cruise altitude (relative to home or AMSL),
the tracking error to assume, and what the autopilot can store (mission and fence items) and how
far from home it may fly.  The planner takes its seed radius and its optimal-control bounds from
it (:meth:`VehicleProfile.limits`), the mission its altitude and turn radius, and preflight
checks (issue 13) its tracking error, fence capacity and home distance limit.

Profiles come from the built-ins (:data:`BUILTIN_PROFILES`, sources in each docstring), from a
TOML file (``FILE.toml:NAME``, one ``[NAME]`` table per profile, keys are the field names, values
SI numbers or unit strings such as ``"30ft/s"``), and from CLI flags that override single fields.

Core module: plain values, no I/O except :func:`load_vehicle_profile` reading the TOML file.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from enum import Enum
from pathlib import Path
from typing import Any

from gcs_planner.enums import ParseableEnum
from gcs_planner.errors import ConfigError
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.units import (
    deg_to_rad,
    ft_to_m,
    parse_accel_m_s2,
    parse_angular_accel_rad_s2,
    parse_angular_rate_rad_s,
    parse_length_m,
    parse_speed_m_s,
)


class AltitudeDatum(ParseableEnum):
    """What a cruise altitude is measured from: the home position, or mean sea level."""

    __label__ = "altitude datum"

    HOME = "home"
    AMSL = "amsl"


#: Largest turn radius at max speed that still makes a plan among buildings meaningful (m).
#: A vehicle that needs more than 2 km to turn cannot thread a city; the error names the field.
TURN_RADIUS_MAX_M = 2000.0
#: Largest max speed accepted (m/s): well above any small UAS (Mach 0.5); beyond it the OCP's
#: scaling and the MAVLink speed fields stop making sense.
SPEED_MAX_LIMIT_M_S = 170.0
#: Largest altitude, climb/descent rate and tracking error accepted (SI): sanity caps, not physics.
ALTITUDE_LIMIT_M = 20_000.0
RATE_LIMIT_M_S = 100.0
TRACKING_ERROR_LIMIT_M = 1000.0
HOME_DISTANCE_LIMIT_M = 1_000_000.0
CAPACITY_LIMIT_ITEMS = 65_535  # MAVLink mission counts are uint16


_POSITIVE_FLOATS = (
    "speed_max_m_s", "speed_min_m_s", "turn_rate_max_rad_s", "heading_accel_max_rad_s2",
    "accel_max_m_s2", "climb_rate_max_m_s", "descent_rate_max_m_s", "home_distance_limit_m",
)
_UPPER = {
    "speed_max_m_s": SPEED_MAX_LIMIT_M_S, "speed_min_m_s": SPEED_MAX_LIMIT_M_S,
    "turn_rate_max_rad_s": 2 * math.pi, "heading_accel_max_rad_s2": 100.0,
    "accel_max_m_s2": 100.0, "climb_rate_max_m_s": RATE_LIMIT_M_S,
    "descent_rate_max_m_s": RATE_LIMIT_M_S, "home_distance_limit_m": HOME_DISTANCE_LIMIT_M,
}


@dataclass(frozen=True)
class VehicleProfile:
    """One aircraft's limits (SI).  Validated on construction; errors name the field.

    Parameters
    ----------
    name : str
        Profile name (``paper-group1``, or the TOML table name).
    vehicle_kind : VehicleKind
        Airframe class (plane or copter): mission conventions follow it.
    speed_max_m_s, speed_min_m_s : float
        Airspeed envelope, ``0 < min <= max``.  The heading scenario flies at max speed; the
        speed scenario may slow to min speed to turn tighter.
    turn_rate_max_rad_s : float
        Heading-rate limit |ω|; the turn radius at speed v is v / ω.
    heading_accel_max_rad_s2 : float
        |ω̇| limit (the paper's control u₁).
    accel_max_m_s2 : float
        |v̇| limit (the paper's control u₂).
    climb_rate_max_m_s, descent_rate_max_m_s : float
        Vertical speed limits (take-off climb to cruise, landing).
    cruise_alt_m : float or None
        Cruise altitude, measured from ``cruise_alt_datum``; ``None`` flies at the altitude cap.
    cruise_alt_datum : AltitudeDatum
        ``HOME`` (relative to the home position) or ``AMSL``.
    tracking_error_m : float
        Horizontal path-tracking error to assume (>= 0): a safety margin should exceed it.
    fence_capacity_items, mission_capacity_items : int
        How many fence / mission items the autopilot stores.
    home_distance_limit_m : float
        Farthest the vehicle may be from home (e.g. a fence radius or the link's range).
    firmware_hint : Firmware or None
        The autopilot this profile was written for, if any.
    source : str
        Where the numbers come from.
    """

    name: str
    vehicle_kind: VehicleKind
    speed_max_m_s: float
    speed_min_m_s: float
    turn_rate_max_rad_s: float
    heading_accel_max_rad_s2: float
    accel_max_m_s2: float
    climb_rate_max_m_s: float
    descent_rate_max_m_s: float
    cruise_alt_m: float | None = None
    cruise_alt_datum: AltitudeDatum = AltitudeDatum.HOME
    tracking_error_m: float = 0.0
    fence_capacity_items: int = 256
    mission_capacity_items: int = 700
    home_distance_limit_m: float = 5000.0
    firmware_hint: Firmware | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"vehicle profile: name must be a non-empty string, got {self.name!r}")
        where = f"vehicle profile {self.name!r}"
        object.__setattr__(self, "vehicle_kind", _enum(VehicleKind, self.vehicle_kind, where,
                                                        "vehicle_kind"))
        object.__setattr__(self, "cruise_alt_datum", AltitudeDatum.parse(self.cruise_alt_datum))
        if self.firmware_hint is not None:
            object.__setattr__(self, "firmware_hint", _enum(Firmware, self.firmware_hint, where,
                                                             "firmware_hint"))
        for name in _POSITIVE_FLOATS:
            value = _number(getattr(self, name), where, name)
            if not value > 0:
                raise ConfigError(f"{where}: {name} must be > 0, got {value!r}")
            if value > _UPPER[name]:
                raise ConfigError(f"{where}: {name} = {value!r} exceeds the sane limit "
                                  f"{_UPPER[name]!r} (SI units)")
            object.__setattr__(self, name, value)
        if self.speed_min_m_s > self.speed_max_m_s:
            raise ConfigError(f"{where}: speed_min_m_s ({self.speed_min_m_s:g} m/s) exceeds "
                              f"speed_max_m_s ({self.speed_max_m_s:g} m/s)")
        if self.turn_radius_m > TURN_RADIUS_MAX_M:
            raise ConfigError(
                f"{where}: turn_rate_max_rad_s ({self.turn_rate_max_rad_s:g} rad/s) gives a turn "
                f"radius of {self.turn_radius_m:.0f} m at speed_max_m_s "
                f"({self.speed_max_m_s:g} m/s), more than {TURN_RADIUS_MAX_M:.0f} m: such a "
                f"vehicle cannot plan among buildings; raise the turn rate or lower the speed")
        tracking = _number(self.tracking_error_m, where, "tracking_error_m")
        if not 0 <= tracking <= TRACKING_ERROR_LIMIT_M:
            raise ConfigError(f"{where}: tracking_error_m must be within [0, "
                              f"{TRACKING_ERROR_LIMIT_M:g}] m, got {tracking!r}")
        object.__setattr__(self, "tracking_error_m", tracking)
        if self.cruise_alt_m is not None:
            alt = _number(self.cruise_alt_m, where, "cruise_alt_m")
            low = 0.0 if self.cruise_alt_datum is AltitudeDatum.HOME else -500.0
            if not low < alt <= ALTITUDE_LIMIT_M:
                raise ConfigError(f"{where}: cruise_alt_m must be within ({low:g}, "
                                  f"{ALTITUDE_LIMIT_M:g}] m ({self.cruise_alt_datum.value}), "
                                  f"got {alt!r}")
            object.__setattr__(self, "cruise_alt_m", alt)
        for name in ("fence_capacity_items", "mission_capacity_items"):
            value = getattr(self, name)
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int) \
                    or not 1 <= value <= CAPACITY_LIMIT_ITEMS:
                raise ConfigError(f"{where}: {name} must be an integer within [1, "
                                  f"{CAPACITY_LIMIT_ITEMS}], got {value!r}")
            object.__setattr__(self, name, value)
        if not isinstance(self.source, str):
            raise ConfigError(f"{where}: source must be a string")

    # --- derived quantities -----------------------------------------------------------------
    @property
    def turn_radius_m(self) -> float:
        """Minimum turn radius at max speed, v_max / ω_max (m)."""
        return self.speed_max_m_s / self.turn_rate_max_rad_s

    @property
    def turn_radius_min_speed_m(self) -> float:
        """Minimum turn radius at min speed, v_min / ω_max (m)."""
        return self.speed_min_m_s / self.turn_rate_max_rad_s

    def limits(self):
        """The optimal-control bounds (:class:`gcs_planner.trajectory.VehicleLimits`)."""
        from gcs_planner.trajectory.limits import VehicleLimits

        return VehicleLimits(
            speed_max_m_s=self.speed_max_m_s,
            speed_min_m_s=self.speed_min_m_s,
            turn_rate_max_rad_s=self.turn_rate_max_rad_s,
            heading_accel_max_rad_s2=self.heading_accel_max_rad_s2,
            accel_max_m_s2=self.accel_max_m_s2,
        )

    def with_(self, **changes: Any) -> VehicleProfile:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(f"vehicle profile: unknown field(s) {sorted(unknown)}; valid: "
                              f"{', '.join(f.name for f in fields(self))}")
        return replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-ready dict (enums by value, SI numbers, units in the keys)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.value if isinstance(value, Enum) else value
        out["turn_radius_m"] = self.turn_radius_m
        out["turn_radius_min_speed_m"] = self.turn_radius_min_speed_m
        return out


def _number(value: Any, where: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {name} must be finite, got {value!r}")
    return value


def _enum(cls, value, where: str, name: str):
    from gcs_planner.enums import parse_enum

    return parse_enum(cls, value, f"{where}: {name}")


# --- built-in profiles ---------------------------------------------------------------------
PAPER_GROUP1 = VehicleProfile(
    name="paper-group1",
    vehicle_kind=VehicleKind.PLANE,
    speed_max_m_s=ft_to_m(30.0),
    speed_min_m_s=ft_to_m(10.0),
    turn_rate_max_rad_s=deg_to_rad(25.0),
    heading_accel_max_rad_s2=deg_to_rad(1.0),
    accel_max_m_s2=ft_to_m(2.0),
    climb_rate_max_m_s=2.5,
    descent_rate_max_m_s=1.5,
    tracking_error_m=3.0,
    fence_capacity_items=256,
    mission_capacity_items=700,
    home_distance_limit_m=5000.0,
    source=(
        "Zollars et al., 'Simplex Solutions for Optimal Control Flight Paths in Urban "
        "Environments' (constants in gcs_planner/presets.py): group-1 SUAS, 30 ft/s max, 10 ft/s min, "
        "25 deg/s turn rate, 1 deg/s^2 heading acceleration, 2 ft/s^2 speed rate.  Not in the "
        "paper (2D problem): climb 2.5 m/s, descent 1.5 m/s, 3 m tracking error, 256 fence / 700 "
        "mission items, 5 km from home: the small-multirotor figures below, as a stand-in."
    ),
)
"""The paper's group-1 SUAS (default of ``--preset chicago-paper`` and of ``plan``)."""


MULTIROTOR_SMALL = VehicleProfile(
    name="multirotor-small",
    vehicle_kind=VehicleKind.COPTER,
    speed_max_m_s=10.0,
    speed_min_m_s=1.0,
    turn_rate_max_rad_s=deg_to_rad(32.0),
    heading_accel_max_rad_s2=deg_to_rad(20.0),
    accel_max_m_s2=2.5,
    climb_rate_max_m_s=2.5,
    descent_rate_max_m_s=1.5,
    tracking_error_m=2.0,
    fence_capacity_items=256,
    mission_capacity_items=700,
    home_distance_limit_m=1000.0,
    firmware_hint=Firmware.ARDUPILOT,
    source=(
        "ArduCopter parameter defaults (ardupilot.org/copter/docs/parameters.html): WPNAV_SPEED "
        "1000 cm/s -> 10 m/s max, WPNAV_ACCEL 250 cm/s/s -> 2.5 m/s^2, WPNAV_SPEED_UP 250 cm/s "
        "-> 2.5 m/s climb, WPNAV_SPEED_DN 150 cm/s -> 1.5 m/s descent; turn rate from a "
        "coordinated turn at ANGLE_MAX 30 deg: g*tan(30 deg)/10 m/s = 0.566 rad/s ~ 32 deg/s "
        "(turn radius 17.9 m at 10 m/s); 1 m/s min speed (the point-mass model needs v > 0); "
        "20 deg/s^2 heading acceleration (full turn rate in 1.6 s); 2 m tracking error (GNSS "
        "plus WPNAV cross-track); 700 mission items (ArduPilot on 16 KiB storage boards) and "
        "256 fence items (conservative for the fence storage); 1 km from home (line of sight)."
    ),
)
"""A typical small multirotor flying ArduCopter's default waypoint navigation."""


FIXEDWING_SMALL = VehicleProfile(
    name="fixedwing-small",
    vehicle_kind=VehicleKind.PLANE,
    speed_max_m_s=22.0,
    speed_min_m_s=9.0,
    turn_rate_max_rad_s=deg_to_rad(25.5),
    heading_accel_max_rad_s2=deg_to_rad(10.0),
    accel_max_m_s2=1.5,
    climb_rate_max_m_s=5.0,
    descent_rate_max_m_s=5.0,
    tracking_error_m=5.0,
    fence_capacity_items=256,
    mission_capacity_items=700,
    home_distance_limit_m=5000.0,
    firmware_hint=Firmware.ARDUPILOT,
    source=(
        "ArduPlane parameter defaults (ardupilot.org/plane/docs/parameters.html): AIRSPEED_MAX "
        "(ARSPD_FBW_MAX) 22 m/s, AIRSPEED_MIN (ARSPD_FBW_MIN) 9 m/s, TECS_CLMB_MAX 5 m/s, "
        "TECS_SINK_MAX 5 m/s; turn rate from a coordinated turn at ROLL_LIMIT_DEG 45 deg at max "
        "speed: g*tan(45 deg)/22 m/s = 0.446 rad/s ~ 25.5 deg/s (turn radius 49 m); 10 deg/s^2 "
        "heading acceleration (roll-in to full bank in about 2.5 s); 1.5 m/s^2 speed rate "
        "(small electric airframe); 5 m tracking error (L1/TECS cross-track); storage and range "
        "as the multirotor."
    ),
)
"""A typical small fixed wing flying ArduPlane's defaults."""

BUILTIN_PROFILES: dict[str, VehicleProfile] = {
    p.name: p for p in (PAPER_GROUP1, MULTIROTOR_SMALL, FIXEDWING_SMALL)
}
DEFAULT_PROFILE = PAPER_GROUP1


#: How each profile field is read from a TOML value or a CLI string (unit strings accepted).
FIELD_PARSERS = {
    "speed_max_m_s": parse_speed_m_s,
    "speed_min_m_s": parse_speed_m_s,
    "turn_rate_max_rad_s": parse_angular_rate_rad_s,
    "heading_accel_max_rad_s2": parse_angular_accel_rad_s2,
    "accel_max_m_s2": parse_accel_m_s2,
    "climb_rate_max_m_s": parse_speed_m_s,
    "descent_rate_max_m_s": parse_speed_m_s,
    "cruise_alt_m": parse_length_m,
    "tracking_error_m": parse_length_m,
    "home_distance_limit_m": parse_length_m,
}


def parse_profile_field(name: str, value: Any, what: str | None = None) -> Any:
    """One field's value from a unit string or SI number (``"30ft/s"`` → 9.144)."""
    parser = FIELD_PARSERS.get(name)
    if parser is None:
        return value
    if isinstance(value, bool):
        raise ConfigError(f"{what or name}: expected a number with a unit, got {value!r}")
    return parser(value, what or name)


def parse_altitude(text: str, what: str = "--cruise-alt") -> tuple[float, AltitudeDatum]:
    """``"120m"`` (above home), ``"120m:home"`` or ``"350m:amsl"`` → (metres, datum)."""
    if not isinstance(text, str):
        return parse_length_m(text, what), AltitudeDatum.HOME
    head, sep, datum = text.rpartition(":")
    if not sep:
        return parse_length_m(text, what), AltitudeDatum.HOME
    try:
        parsed = AltitudeDatum.parse(datum)
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc} (write e.g. '120m:home' or '350m:amsl')") from None
    return parse_length_m(head, what), parsed


def profile_from_mapping(name: str, table: dict[str, Any], where: str) -> VehicleProfile:
    """A profile from a TOML table: an optional ``base`` (a builtin name) plus field values."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [{name}] must be a table of profile fields")
    data = dict(table)
    base_name = data.pop("base", None)
    valid = {f.name for f in fields(VehicleProfile)} - {"name"}
    unknown = sorted(set(data) - valid)
    if unknown:
        raise ConfigError(f"{where}: [{name}]: unknown key(s) {unknown}; valid: "
                          f"base, {', '.join(sorted(valid))}")
    values: dict[str, Any] = {}
    for key, value in data.items():
        values[key] = parse_profile_field(key, value, f"{where}: [{name}].{key}")
    if base_name is not None:
        if base_name not in BUILTIN_PROFILES:
            raise ConfigError(f"{where}: [{name}].base: unknown builtin {base_name!r}; valid: "
                              f"{', '.join(BUILTIN_PROFILES)}")
        base = BUILTIN_PROFILES[base_name]
        return base.with_(name=name, source=values.pop("source", f"{where} (base {base_name})"),
                          **values)
    missing = sorted(f.name for f in fields(VehicleProfile)
                     if f.name in _POSITIVE_FLOATS[:-1] + ("vehicle_kind",)
                     and f.name not in values)
    if missing:
        raise ConfigError(f"{where}: [{name}]: missing {missing} (or set base = a builtin name: "
                          f"{', '.join(BUILTIN_PROFILES)})")
    values.setdefault("source", where)
    try:
        return VehicleProfile(name=name, **values)
    except TypeError as exc:  # pragma: no cover - guarded by the key check above
        raise ConfigError(f"{where}: [{name}]: {exc}") from None


def load_vehicle_profile(spec: str | VehicleProfile | None) -> VehicleProfile:
    """A builtin name (``paper-group1``, ``multirotor-small``, ``fixedwing-small``), or
    ``FILE.toml:NAME`` (a ``[NAME]`` table in a TOML file); ``None`` → the default profile."""
    if spec is None:
        return DEFAULT_PROFILE
    if isinstance(spec, VehicleProfile):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"--vehicle-profile: expected a builtin name or FILE.toml:NAME, "
                          f"got {spec!r}")
    spec = spec.strip()
    if spec in BUILTIN_PROFILES:
        return BUILTIN_PROFILES[spec]
    path_text, sep, name = spec.rpartition(":")
    if not sep or not path_text or not name:
        raise ConfigError(f"--vehicle-profile: unknown profile {spec!r}; builtins: "
                          f"{', '.join(BUILTIN_PROFILES)}; or FILE.toml:NAME")
    path = Path(path_text)
    try:
        if not path.is_file():
            raise ConfigError(f"--vehicle-profile: no such file {path}")
        with open(path, "rb") as fh:
            data = tomllib.loads(fh.read(1_000_001).decode("utf-8"))
    except OSError as exc:
        raise ConfigError(f"--vehicle-profile: cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"--vehicle-profile: {path} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--vehicle-profile: {path}: invalid TOML: {exc}") from None
    if name not in data:
        raise ConfigError(f"--vehicle-profile: {path} has no profile [{name}]; it has: "
                          f"{', '.join(sorted(data)) or 'none'}")
    return profile_from_mapping(name, data[name], str(path))
