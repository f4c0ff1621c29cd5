"""Plan requests: what a user asks for, validated, with positions and units resolved.

Shared by ``gcs-planner plan``, the demo and the daemon, so that all three accept the same
inputs and give the same errors.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from gcs_planner.enums import ParseableEnum, Scenario, SearchMode
from gcs_planner.errors import ConfigError, PlannerError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission.convert import EndAction
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.plan.status import Method
from gcs_planner.units import parse_length_m
from gcs_planner.vehicle import DEFAULT_PROFILE, AltitudeDatum, VehicleProfile


class FenceMode(ParseableEnum):
    """Which obstacles the geofence holds: those near the route (default), all, or no fence."""

    __label__ = "fence"

    ROUTE = "route"
    ALL = "all"
    NONE = "none"


#: Horizontal position error assumed of a building map (m): surveyed city footprints (City of
#: Chicago, NYC DoITT) are within about 1 m, imagery-traced OSM outlines within a few metres;
#: 2 m is the default ``map_position_error_m`` (``--map-error``).
DEFAULT_MAP_POSITION_ERROR_M = 2.0
#: The smallest default safety margin of a plan made for flight (m).
FLIGHT_MARGIN_MIN_M = 5.0
#: What every output says of a plan with no safety margin (the paper's setting).
PAPER_MARGIN_NOTE = "margin 0 m (paper setting; not for flight)"


def flight_margin_m(profile: VehicleProfile, map_position_error_m: float) -> float:
    """Default safety margin of a plan made for flight: the profile's tracking error plus the
    map's position error, at least :data:`FLIGHT_MARGIN_MIN_M`."""
    return max(FLIGHT_MARGIN_MIN_M, float(profile.tracking_error_m) + float(map_position_error_m))


def margin_text(margin_m: float) -> str:
    """``margin 5 m`` / :data:`PAPER_MARGIN_NOTE` (a zero margin is never shown without it)."""
    return PAPER_MARGIN_NOTE if margin_m <= 0 else f"margin {margin_m:g} m"


@dataclass(frozen=True)
class Position:
    """A start or goal: either geodetic (``geo``) or local ENU metres (``xy_m``), exactly one."""

    geo: GeoPoint | None = None
    xy_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if (self.geo is None) == (self.xy_m is None):
            raise ConfigError("Position: give exactly one of a lat/lon or a local x/y")
        if self.xy_m is not None:
            x, y = (float(v) for v in self.xy_m)
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ConfigError(f"Position: local x/y must be finite, got {self.xy_m!r}")
            object.__setattr__(self, "xy_m", (x, y))

    def to_enu(self, frame: LocalFrame) -> tuple[float, float]:
        """ENU (x_m, y_m) of this position in ``frame``."""
        if self.xy_m is not None:
            return self.xy_m
        assert self.geo is not None
        x, y, _ = frame.point_to_enu(self.geo)
        return x, y

    def as_text(self) -> str:
        if self.xy_m is not None:
            return f"{self.xy_m[0]:.3f}m,{self.xy_m[1]:.3f}m"
        assert self.geo is not None
        return f"{self.geo.lat_deg:.7f},{self.geo.lon_deg:.7f}"


_NUMBER_ONLY = re.compile(r"^\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*$")


def parse_position(text: str, what: str = "position") -> Position:
    """``"LAT,LON"`` (degrees) or ``"X,Y"`` in local ENU with units (``"200ft,200ft"``, ``"61m,61m"``).

    Two bare numbers are latitude and longitude in degrees (README, Command line); local coordinates
    must carry a unit on both numbers.
    """
    if not isinstance(text, str) or text.count(",") != 1:
        raise ConfigError(
            f"{what}: expected 'LAT,LON' in degrees or 'X,Y' with units such as '200ft,200ft', "
            f"got {text!r}"
        )
    a, b = (part.strip() for part in text.split(","))
    bare = [bool(_NUMBER_ONLY.match(p)) for p in (a, b)]
    if all(bare):
        lat, lon = float(a), float(b)
        try:
            return Position(geo=GeoPoint(lat, lon))
        except ConfigError as exc:
            raise ConfigError(f"{what}: {exc}") from None
    if any(bare):
        raise ConfigError(
            f"{what}: {text!r} mixes a bare number with a unit; write 'LAT,LON' (two bare "
            f"numbers, degrees) or 'X,Y' with a unit on both (e.g. '200ft,200ft')"
        )
    x = parse_length_m(a, f"{what} x")
    y = parse_length_m(b, f"{what} y")
    return Position(xy_m=(x, y))


@dataclass(frozen=True)
class PlanRequest:
    """Everything one plan needs, SI.  ``None`` fields take the preset's (or the default) value.

    Parameters
    ----------
    map_path : Path
        GeoJSON city map.
    start, goal : Position
    method : Method
    scenario : Scenario
    radius_m : float or None
        Seed clearance radius; ``None`` → the scenario's turn radius (v_max/ω_max for heading,
        v_min/ω_max for speed).
    alt_cap_m, vertical_margin_m, cruise_alt_m : float
        Altitude cap, margin below it (obstacles are buildings taller than cap − margin), and the
        cruise altitude relative to home.
    origin : GeoPoint or None
        ENU origin (south-west corner of the area); ``None`` → the preset's or the map's.
    area_size_m : (width, height) or None
        Area of interest east/north extent from the origin; ``None`` → preset's or map bbox.
    safety_margin_m : float or None
        Horizontal distance every part of the plan keeps from the buildings, on top of the
        seed's clearance radius: planning uses the footprints grown by this margin, and
        verification requires it against the original footprints.  ``None`` (default): the
        flight default :func:`flight_margin_m` (profile tracking error + ``map_position_error_m``,
        at least 5 m); the ``chicago-paper`` preset keeps the paper's 0 m (not for flight).
    map_position_error_m : float
        Horizontal position error assumed of the map's footprints (m), part of the default
        margin.
    end_action : EndAction
        What the mission does at the goal: RTL (default), land or loiter.
    fence : FenceMode
        The geofence: obstacles near the route plus the area (default), all, or none.
    profile : VehicleProfile
        The aircraft: speed/turn/acceleration limits (the seed radius and the OCP bounds follow
        from them), cruise altitude and its datum, tracking error, storage capacities.
    home_elevation_m : float or None
        Ground elevation of home above mean sea level; needed only when the profile's cruise
        altitude is AMSL (it is converted to the relative-to-home altitude the plan uses).
    """

    map_path: Path
    start: Position
    goal: Position
    method: Method = Method.OPTIMAL
    scenario: Scenario = Scenario.HEADING
    search: SearchMode = SearchMode.BEST
    radius_m: float | None = None
    alt_cap_m: float = parse_length_m("600ft")
    vertical_margin_m: float = parse_length_m("50ft")
    cruise_alt_m: float | None = None
    origin: GeoPoint | None = None
    area_size_m: tuple[float, float] | None = None
    firmware: Firmware = Firmware.ARDUPILOT
    vehicle: VehicleKind | None = None  #: None → the profile's vehicle kind
    preset: str | None = None
    blend: bool = True
    level_height_m: float = 4.0
    safety_margin_m: float | None = None
    profile: VehicleProfile = DEFAULT_PROFILE
    home_elevation_m: float | None = None
    #: user height properties, in precedence order (``--height-field NAME[:UNIT]``)
    height_fields: tuple = ()
    #: buildings without a readable height: "obstacle" (default), "ignore", or a height in m
    unknown_height: str | float = "obstacle"
    map_position_error_m: float = DEFAULT_MAP_POSITION_ERROR_M
    end_action: EndAction = EndAction.RTL
    fence: FenceMode = FenceMode.ROUTE
    #: "default" when ``safety_margin_m`` is the flight default (recomputed by :meth:`with_`)
    margin_source: str = "given"
    #: per-stage time budgets overriding the defaults, ((stage, seconds), ...)
    #: (gcs_planner.service.stages; ``--stage-budget STAGE=SECONDS``)
    stage_budgets_s: tuple = ()
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "map_path", Path(self.map_path))
        object.__setattr__(self, "end_action", EndAction.parse(self.end_action))
        object.__setattr__(self, "fence", FenceMode.parse(self.fence))
        v = self.map_position_error_m
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                       and 0 <= v <= 1000):
            raise ConfigError(f"PlanRequest.map_position_error_m: expected a length within "
                              f"[0, 1000] m, got {v!r}")
        if self.safety_margin_m is None:
            if not isinstance(self.profile, VehicleProfile):
                raise ConfigError(f"PlanRequest.profile: expected a VehicleProfile, got "
                                  f"{type(self.profile).__name__}")
            object.__setattr__(self, "safety_margin_m",
                               flight_margin_m(self.profile, float(v)))
            object.__setattr__(self, "margin_source", "default")
        for name in ("alt_cap_m", "vertical_margin_m", "level_height_m", "safety_margin_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"PlanRequest.{name}: expected a finite length >= 0, got {v!r}")
        if self.radius_m is not None and not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ConfigError(f"PlanRequest.radius_m: expected > 0, got {self.radius_m!r}")
        if self.vertical_margin_m > self.alt_cap_m:
            raise ConfigError(
                f"PlanRequest.vertical_margin_m ({self.vertical_margin_m:.1f} m) exceeds the "
                f"altitude cap ({self.alt_cap_m:.1f} m)"
            )
        from gcs_planner.maps.heights import HeightField
        from gcs_planner.service.stages import parse_stage_budgets

        object.__setattr__(self, "stage_budgets_s", parse_stage_budgets(
            [f"{k}={v}" for k, v in (self.stage_budgets_s.items()
                                     if isinstance(self.stage_budgets_s, dict)
                                     else self.stage_budgets_s)],
            "PlanRequest.stage_budgets_s"))
        object.__setattr__(self, "height_fields", tuple(
            f if isinstance(f, HeightField) else HeightField.parse(f) for f in self.height_fields))
        if isinstance(self.unknown_height, str):
            from gcs_planner.maps.obstacles import UnknownHeight

            object.__setattr__(self, "unknown_height",
                               UnknownHeight.parse(self.unknown_height).value)
        elif isinstance(self.unknown_height, bool) or not (
                isinstance(self.unknown_height, (int, float))
                and math.isfinite(self.unknown_height) and 0 <= self.unknown_height <= 1000):
            raise ConfigError(f"PlanRequest.unknown_height: expected obstacle, ignore, error or "
                              f"a height within [0, 1000] m, got {self.unknown_height!r}")
        if not isinstance(self.profile, VehicleProfile):
            raise ConfigError(f"PlanRequest.profile: expected a VehicleProfile, got "
                              f"{type(self.profile).__name__}")
        if self.vehicle is None:
            object.__setattr__(self, "vehicle", self.profile.vehicle_kind)
        if self.home_elevation_m is not None and not (
                isinstance(self.home_elevation_m, (int, float))
                and math.isfinite(self.home_elevation_m)
                and -500.0 <= self.home_elevation_m <= 9000.0):
            raise ConfigError(f"PlanRequest.home_elevation_m: expected within [-500, 9000] m "
                              f"AMSL, got {self.home_elevation_m!r}")
        p = self.profile
        if (self.cruise_alt_m is None and p.cruise_alt_m is not None
                and p.cruise_alt_datum is AltitudeDatum.AMSL and self.home_elevation_m is None):
            raise ConfigError(
                f"cruise altitude {p.cruise_alt_m:.1f} m is AMSL (profile {p.name!r}): give the "
                f"home's ground elevation AMSL (--home-elevation) to convert it, or use a cruise "
                f"altitude relative to home")
        alt = self.cruise_alt_rel_home_m
        if not (0 < alt <= self.alt_cap_m + 1e-9):
            field_name = "cruise_alt_m" if self.cruise_alt_m is not None \
                else f"profile {p.name!r} cruise_alt_m"
            raise ConfigError(
                f"PlanRequest.{field_name}: the cruise altitude above home ({alt:.1f} m) must be "
                f"within (0, alt cap {self.alt_cap_m:.1f} m]"
            )

    @property
    def cruise_alt_rel_home_m(self) -> float:
        """Cruise altitude above home: the request's, else the profile's (converted from AMSL
        with ``home_elevation_m``), else the altitude cap."""
        if self.cruise_alt_m is not None:
            return float(self.cruise_alt_m)
        p = self.profile
        if p.cruise_alt_m is None:
            return float(self.alt_cap_m)
        if p.cruise_alt_datum is AltitudeDatum.AMSL:
            return float(p.cruise_alt_m - (self.home_elevation_m or 0.0))
        return float(p.cruise_alt_m)

    @property
    def obstacle_cap_m(self) -> float:
        """The altitude obstacles are judged against: the cap, or the cruise altitude when lower
        (a building the aircraft cannot overfly at cruise altitude is an obstacle)."""
        return min(float(self.alt_cap_m), self.cruise_alt_rel_home_m)

    @property
    def obstacle_cutoff_m(self) -> float:
        """Buildings taller than this are obstacles (cap or cruise altitude, less the margin)."""
        return self.obstacle_cap_m - float(self.vertical_margin_m)

    @property
    def area_margin_m(self) -> float:
        """Margin of the default area around the map and the endpoints: twice the largest
        clearance a seed of this request keeps (radius or max-speed turn radius, plus margin)."""
        radius = max(self.radius_m or 0.0, self.profile.turn_radius_m)
        return 2.0 * (radius + float(self.safety_margin_m))

    @property
    def margin_note(self) -> str:
        """``margin 5 m`` or the paper's ``margin 0 m (paper setting; not for flight)``."""
        return margin_text(float(self.safety_margin_m))

    def with_(self, **changes) -> PlanRequest:
        """A copy with ``changes``; a default margin follows a changed profile or map error."""
        if self.margin_source == "default" and "safety_margin_m" not in changes:
            changes["safety_margin_m"] = None
        if "safety_margin_m" in changes and changes["safety_margin_m"] is not None:
            changes.setdefault("margin_source", "given")
        return replace(self, **changes)


def chicago_paper_request(**overrides) -> PlanRequest:
    """The paper's query on the embedded map (``--preset chicago-paper``)."""
    from gcs_planner.presets import CHICAGO_PAPER as P
    from gcs_planner.presets import geodata_dir

    base = dict(
        map_path=geodata_dir() / P.map_file,
        start=Position(xy_m=P.start_xy_m),
        goal=Position(xy_m=P.goal_xy_m),
        alt_cap_m=P.alt_cap_m,
        vertical_margin_m=P.vertical_margin_m,
        origin=GeoPoint(P.origin_lat_deg, P.origin_lon_deg),
        area_size_m=(P.width_m, P.height_m),
        preset=P.name,
        safety_margin_m=0.0,  # the paper's setting (reproduces Table 2); not for flight
        margin_source="paper",
    )
    if overrides.get("safety_margin_m") is not None:
        base["margin_source"] = "given"
    base.update(overrides)
    return PlanRequest(**base)


PRESETS = {"chicago-paper": chicago_paper_request}


def _endpoints(request: PlanRequest) -> tuple[list[GeoPoint], list[tuple[float, float]]]:
    geo = [p.geo for p in (request.start, request.goal) if p.geo is not None]
    local = [p.xy_m for p in (request.start, request.goal) if p.xy_m is not None]
    return geo, local


def request_planning_area(request: PlanRequest, city):
    """The frame and area of interest of ``request`` on ``city`` (gcs_planner.maps.area):
    given ones, or the map's extent grown to contain the endpoints with twice the clearance.

    Raises
    ------
    InputError
        An endpoint in lat/lon far outside the map (with the extent and a lat/lon swap hint).
    ConfigError
        An origin far from the route, an area too large.
    """
    from gcs_planner.maps.area import grow_to_contain, map_extent, resolve_planning_area
    from gcs_planner.maps.endpoints import check_geo_endpoint

    geo, local = _endpoints(request)
    extent = map_extent(city)
    if request.area_size_m is None:
        for name, p in (("start", request.start), ("goal", request.goal)):
            if p.geo is not None:
                check_geo_endpoint(name, p.geo, extent)
    pa = resolve_planning_area(city, origin=request.origin, area_size_m=request.area_size_m,
                               endpoints_geo=geo, endpoints_local=bool(local),
                               margin_m=request.area_margin_m)
    return grow_to_contain(pa, local, request.area_margin_m)


def area_fits(pa, request: PlanRequest) -> bool:
    """True when ``request`` would choose the same frame, and its endpoints lie in the area
    with the margin (so a context built for another request serves this one)."""
    from gcs_planner.maps.area import choose_origin

    geo, local = _endpoints(request)
    try:
        origin, _ = choose_origin(pa.extent, origin=request.origin,
                                  area_size_m=request.area_size_m, endpoints_geo=geo,
                                  endpoints_local=bool(local))
    except PlannerError:
        return False
    f = pa.frame
    if (origin.lat_deg, origin.lon_deg) != (f.origin_lat_deg, f.origin_lon_deg):
        return False
    if pa.area_source == "given":
        return True
    m = request.area_margin_m
    x0, y0, x1, y1 = pa.area_m.bounds
    for p in (request.start, request.goal):
        x, y = p.to_enu(f)
        if not (x0 + m <= x <= x1 - m and y0 + m <= y <= y1 - m):
            return False
    return True
