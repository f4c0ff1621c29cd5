"""Request bodies of the daemon's API (pydantic), validated with messages naming the field.

Positions are accepted as ``"LAT,LON"`` in degrees, ``"X,Y"`` in the local ENU frame with
units (``"200ft,200ft"``, ``"61m,61m"``), ``{"lat_deg", "lon_deg"}`` or ``{"x_m", "y_m"}``;
they are normalised to one of the two objects.  Quantities in ``options`` accept unit strings
(``"68ft"``) or plain numbers (SI).

Every model is **strict** (the style other API fields follow): no coercion between types
(``true`` is not the integer 1, ``"no"`` is not a boolean, ``"1"`` is not a number), unknown
fields are refused, strings are bounded (:data:`MAX_TEXT_CHARS`), numbers must be finite, and
quantities must lie within the sane ranges of :mod:`gcs_planner.limits`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    field_validator,
    model_validator,
)

from gcs_planner.enums import Scenario
from gcs_planner.errors import ConfigError
from gcs_planner.limits import RANGES
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.plan.status import Method
from gcs_planner.service.request import PRESETS as _PRESET_REQUESTS
from gcs_planner.units import parse_length_m
from gcs_planner.vehicle import BUILTIN_PROFILES

#: Longest string accepted in any field (positions, quantities).
MAX_TEXT_CHARS = 100
_STRICT = ConfigDict(extra="forbid", strict=True)

Text = Annotated[str, StringConstraints(max_length=MAX_TEXT_CHARS)]
Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]
#: the presets and builtin vehicle profiles, by the names their homes give them
PRESETS = tuple(_PRESET_REQUESTS)
PROFILE_NAMES = tuple(BUILTIN_PROFILES)


def _choice(enum_cls: type) -> Any:
    """A field holding a member of the core's ``enum_cls``, given by its value (``"speed"``):
    the one place these models are not strict, as JSON has no enum type."""
    return Annotated[enum_cls, Field(strict=False)]


MethodChoice = _choice(Method)
ScenarioChoice = _choice(Scenario)
FirmwareChoice = _choice(Firmware)
VehicleChoice = _choice(VehicleKind)


def _finite(value: float, what: str) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return value


def _lat_lon(lat: float, lon: float) -> dict[str, float]:
    lat, lon = float(lat), float(lon)
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise ValueError(f"latitude must be within [-90, 90] degrees, got {lat!r}")
    if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
        raise ValueError(f"longitude must be within [-180, 180] degrees, got {lon!r}")
    return {"lat_deg": lat, "lon_deg": lon}


def _length(text: Any, what: str, range_name: str = "local_xy") -> float:
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ValueError(f"{what}: expected a length such as '61m' or '200ft', got "
                         f"{type(text).__name__}")
    if isinstance(text, str) and len(text) > MAX_TEXT_CHARS:
        raise ValueError(f"{what}: longer than {MAX_TEXT_CHARS} characters")
    try:
        metres = _finite(parse_length_m(text, what), what)
        return RANGES[range_name].check(metres, what)
    except (ConfigError, OverflowError) as exc:
        raise ValueError(str(exc)) from None


def normalize_position(value: Any) -> dict[str, float]:
    """A position in any accepted spelling → ``{"lat_deg", "lon_deg"}`` or ``{"x_m", "y_m"}``."""
    if isinstance(value, str):
        if len(value) > MAX_TEXT_CHARS:
            raise ValueError(f"longer than {MAX_TEXT_CHARS} characters")
        parts = [p.strip() for p in value.split(",")]
        if len(parts) != 2 or not all(parts):
            raise ValueError(f"expected 'LAT,LON' or 'X,Y' with units, got {value!r}")
        if any(c.isalpha() for c in "".join(parts)):
            return {"x_m": _length(parts[0], "x"), "y_m": _length(parts[1], "y")}
        try:
            return _lat_lon(float(parts[0]), float(parts[1]))
        except (ValueError, OverflowError) as exc:
            raise ValueError(f"{value!r}: {exc}") from None
    if isinstance(value, dict):
        keys = set(value)
        if keys == {"lat_deg", "lon_deg"}:
            for k in ("lat_deg", "lon_deg"):
                if isinstance(value[k], bool) or not isinstance(value[k], int | float):
                    raise ValueError(f"{k}: expected a number, got {type(value[k]).__name__}")
                if isinstance(value[k], int) and abs(value[k]) > 180:
                    raise ValueError(f"{k}: {str(value[k])[:20]} is out of range")
            return _lat_lon(value["lat_deg"], value["lon_deg"])
        if keys == {"x_m", "y_m"}:
            return {"x_m": _length(value["x_m"], "x_m"), "y_m": _length(value["y_m"], "y_m")}
        raise ValueError(
            f"expected keys {{lat_deg, lon_deg}} or {{x_m, y_m}}, got "
            f"{sorted(str(k)[:20] for k in keys)[:4]}"
        )
    raise ValueError(f"expected a string 'LAT,LON' / 'X,Y' or an object, got {type(value).__name__}")


#: API option → VehicleProfile field (the same names as the ``plan`` flags).
PROFILE_OPTIONS = {
    "max_speed": "speed_max_m_s", "min_speed": "speed_min_m_s",
    "turn_rate": "turn_rate_max_rad_s", "heading_accel": "heading_accel_max_rad_s2",
    "accel": "accel_max_m_s2", "climb_rate": "climb_rate_max_m_s",
    "descent_rate": "descent_rate_max_m_s", "tracking_error": "tracking_error_m",
    "fence_capacity": "fence_capacity_items",
}


def _profile_quantity(option: str, value: Any) -> float:
    from gcs_planner.vehicle import parse_profile_field

    if isinstance(value, bool):
        raise ValueError(f"{option}: expected a number or a unit string, got {value!r}")
    try:
        return _finite(parse_profile_field(PROFILE_OPTIONS[option], value, option), option)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None


class PlanOptions(BaseModel):
    """Optional planning parameters (unit strings or SI numbers)."""

    model_config = _STRICT

    radius: Text | Number | None = Field(default=None,
                                         description="seed clearance radius, e.g. '68ft'")
    alt_cap: Text | Number | None = Field(default=None, description="altitude cap, e.g. '600ft'")
    vertical_margin: Text | Number | None = Field(default=None, description="e.g. '50ft'")
    cruise_alt: Text | Number | None = Field(default=None,
                                             description="cruise altitude rel. home")
    safety_margin: Text | Number | None = Field(
        default=None, description="distance kept from every building, e.g. '8m' (default: "
        "the profile's tracking error + 2 m map error, at least 5 m; the chicago-paper "
        "preset 0 m, not for flight)")
    end_action: Literal["rtl", "land", "loiter"] | None = Field(
        default=None, description="what the mission does at the goal (default rtl)")
    fence: Literal["route", "all", "none"] | None = Field(
        default=None, description="geofence: obstacles near the route (default), all, none")
    origin: Text | dict[Text, Number] | None = Field(default=None,
                                                     description="ENU origin 'LAT,LON'")
    firmware: FirmwareChoice | None = None
    vehicle: VehicleChoice | None = None
    figures: bool = Field(default=True, description="write plan.png and states.png")
    vehicle_profile: Literal[PROFILE_NAMES] | None = \
        Field(default=None, description="builtin vehicle profile (default paper-group1)")
    max_speed: Text | Number | None = Field(default=None, description="e.g. '12m/s', '30ft/s'")
    min_speed: Text | Number | None = Field(default=None, description="e.g. '3m/s'")
    turn_rate: Text | Number | None = Field(default=None, description="e.g. '25deg/s'")
    heading_accel: Text | Number | None = Field(default=None, description="e.g. '1deg/s2'")
    accel: Text | Number | None = Field(default=None, description="e.g. '2ft/s2'")
    climb_rate: Text | Number | None = Field(default=None, description="e.g. '2.5m/s'")
    descent_rate: Text | Number | None = Field(default=None, description="e.g. '1.5m/s'")
    tracking_error: Text | Number | None = Field(default=None, description="e.g. '3m'")
    fence_capacity: int | None = Field(default=None, ge=1, le=65535, strict=True,
                                       description="fence items the autopilot stores")

    @field_validator("radius", "alt_cap", "vertical_margin", "cruise_alt", "safety_margin")
    @classmethod
    def _check_length(cls, value: Any, info) -> Any:
        if value is None:
            return None
        _length(value, info.field_name, info.field_name)
        return value

    @field_validator("max_speed", "min_speed", "turn_rate", "heading_accel", "accel",
                     "climb_rate", "descent_rate", "tracking_error")
    @classmethod
    def _check_profile_quantity(cls, value: Any, info) -> Any:
        if value is None:
            return None
        _profile_quantity(info.field_name, value)
        return value

    @model_validator(mode="after")
    def _check_profile(self) -> PlanOptions:
        self.profile()
        return self

    def profile_changes(self) -> dict[str, Any]:
        """The profile fields this body sets, SI, by profile field name."""
        out: dict[str, Any] = {}
        for option, name in PROFILE_OPTIONS.items():
            value = getattr(self, option)
            if value is not None:
                out[name] = (int(value) if name == "fence_capacity_items"
                             else _profile_quantity(option, value))
        return out

    def profile(self):
        """The vehicle profile these options describe (validated; errors name the field)."""
        from gcs_planner.vehicle import load_vehicle_profile

        try:
            profile = load_vehicle_profile(self.vehicle_profile)
            changes = self.profile_changes()
            if changes:
                profile = profile.with_(name=profile.name + "+options", **changes)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return profile

    @field_validator("origin")
    @classmethod
    def _check_origin(cls, value: Any) -> Any:
        if value is None:
            return None
        pos = normalize_position(value)
        if "lat_deg" not in pos:
            raise ValueError("origin must be 'LAT,LON' in degrees")
        return value

    def normalized(self) -> dict[str, Any]:
        """Options with lengths in metres (``radius_m`` ...), origin as lat/lon degrees."""
        out: dict[str, Any] = {}
        for name in ("radius", "alt_cap", "vertical_margin", "cruise_alt", "safety_margin"):
            value = getattr(self, name)
            if value is not None:
                out[f"{name}_m"] = _length(value, name, name)
        if self.origin is not None:
            out["origin"] = normalize_position(self.origin)
        if self.firmware is not None:
            out["firmware"] = self.firmware.value
        if self.vehicle is not None:
            out["vehicle"] = self.vehicle.value
        for name in ("end_action", "fence"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        if not self.figures:
            out["figures"] = False
        if self.vehicle_profile is not None:
            out["vehicle_profile"] = self.vehicle_profile
        changes = self.profile_changes()
        if changes:
            out["profile"] = changes
        return out


class PlanRequestBody(BaseModel):
    """``POST /v1/plans``: what to plan.  start/goal may be left out when a preset gives them."""

    model_config = _STRICT

    start: Text | dict[Text, Text | Number] | None = Field(
        default=None, description="'LAT,LON', 'X,Y' with units, {lat_deg, lon_deg} or {x_m, y_m}"
    )
    goal: Text | dict[Text, Text | Number] | None = Field(default=None, description="as start")
    method: MethodChoice = Method.OPTIMAL
    scenario: ScenarioChoice = Scenario.HEADING
    preset: Literal[PRESETS] | None = None
    options: PlanOptions = Field(default_factory=PlanOptions)

    @field_validator("start", "goal")
    @classmethod
    def _check_position(cls, value: Any) -> Any:
        if value is None:
            return None
        normalize_position(value)
        return value

    @model_validator(mode="after")
    def _need_endpoints(self) -> PlanRequestBody:
        if self.preset is None:
            for name in ("start", "goal"):
                if getattr(self, name) is None:
                    raise ValueError(f"{name}: required unless a preset gives it")
        return self

    def normalized(self) -> dict[str, Any]:
        """The request as stored and handed to the planning worker (SI, normalised positions)."""
        return {
            "start": None if self.start is None else normalize_position(self.start),
            "goal": None if self.goal is None else normalize_position(self.goal),
            "method": self.method.value,
            "scenario": self.scenario.value,
            "preset": self.preset,
            "options": self.options.normalized(),
        }


class UploadRequestBody(BaseModel):
    """``POST /v1/plans/{id}/upload``."""

    model_config = _STRICT

    system_id: int = Field(ge=1, le=255, description="MAVLink system id of the vehicle")
    mode: Literal["mission", "offboard"] = "mission"
    fence: bool = Field(default=False, description="also upload the obstacle fence")
    start: bool = Field(default=False, description="after the pre-flight checks: arm, start the "
                        "mission and follow it under the flight watch to its end")
    force: bool = Field(default=False, description="start although pre-flight checks failed "
                        "(the override is logged)")
    on_breach: Literal["hold", "rtl", "land"] = Field(
        default="hold", description="what the flight watch commands on a clearance or fence "
        "breach or a lost link")
    time_scale: Number = Field(
        default=1.0, gt=RANGES["time_scale"].lo, le=RANGES["time_scale"].hi,
        description="offboard only: schedule seconds per wall second (a SITL's --speedup)",
    )

    @model_validator(mode="after")
    def _offboard_needs_start(self) -> UploadRequestBody:
        if self.mode == "offboard" and not self.start:
            raise ValueError("start: offboard mode streams the trajectory, so start must be true")
        return self
