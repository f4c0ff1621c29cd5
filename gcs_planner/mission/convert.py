"""A flyable path (trajectory or seed samples) → a :class:`MissionPlan` for PX4 or ArduPilot.

Item layout (``seq`` in brackets)::

    ArduPilot: [0] home (frame GLOBAL, NAV_WAYPOINT, AMSL)  [1] NAV_TAKEOFF  [2] DO_CHANGE_SPEED
               [3..] NAV_WAYPOINT ... (DO_CHANGE_SPEED after the waypoint where a new speed starts)
               [last] end: NAV_LOITER_UNLIM / NAV_LAND (see .landing) at the goal, or goal + RTL
               (RTL returning along the route: the route's waypoints back to the start, then
               RTL, when the straight line home crosses an obstacle)
    PX4:       the same without the home item (home is the plan's ``home``)

Position items use ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (6, altitude relative to home); commands
without a position (DO_CHANGE_SPEED, RTL) use ``MAV_FRAME_MISSION`` (2), as QGroundControl does.
Exactly one item has ``current = 1``: seq 0 (MAVSDK refuses an upload otherwise).

Parameter meanings per firmware and vehicle (MAVLink common, ArduPilot and PX4 mission docs):

================  =====================================  =====================================
command           ArduPilot                              PX4
================  =====================================  =====================================
NAV_TAKEOFF       p1 pitch (deg, Plane; 0 for Copter);   p1 pitch (deg, fixed wing), p4 yaw NaN;
                  at the start (Plane climbs out on its  fixed wing: at the first waypoint
                  launch heading: see the plan's notes)  (climb-out on course along leg 1)
NAV_WAYPOINT      p1 hold s, p2 acceptance radius m      p1 hold s, p2 acceptance radius m,
                  (Plane; 0 = firmware's turn distance;  p4 yaw NaN (keep heading mode)
                  Copter uses WPNAV_RADIUS), ≤ 255 m
DO_CHANGE_SPEED   p1 speed type 0 airspeed (Plane),      p1 1 ground speed, p2 m/s, p3 −1
                  1 ground speed (Copter), p2 m/s,
                  p3 throttle −1 (no change)
NAV_LOITER_UNLIM  p3 radius m (+ clockwise)              p3 radius m (+ clockwise), p4 NaN
================  =====================================  =====================================

Both firmwares run the DO commands that follow a NAV command once that NAV command is reached
(ArduPilot's ``advance_current_nav_cmd`` starts them as it loads the next NAV command), so a
DO_CHANGE_SPEED placed after waypoint k sets the speed of the leg that leaves k.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from shapely.geometry import Point, Polygon

from gcs_planner.enums import ParseableEnum
from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint, LocalFrame, enu_yaw_to_compass_deg
from gcs_planner.mission.items import (
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
)
from gcs_planner.mission.waypoint_select import WaypointSelection, select_waypoints
from gcs_planner.units import deg_to_dege7

log = logging.getLogger(__name__)


NAN = float("nan")


class EndAction(ParseableEnum):
    """What the mission does at the goal."""

    __label__ = "end"

    LOITER = "loiter"  # NAV_LOITER_UNLIM at the goal
    LAND = "land"  # NAV_LAND at the goal
    RTL = "rtl"  # goal waypoint, then NAV_RETURN_TO_LAUNCH (the return leg is not obstacle-checked)


@dataclass(frozen=True)
class FirmwareProfile:
    """Parameter conventions of one firmware/vehicle pair (see the module table)."""

    firmware: Firmware
    vehicle: VehicleKind

    @property
    def has_home_item(self) -> bool:
        return self.firmware is Firmware.ARDUPILOT

    @property
    def speed_type(self) -> float:
        """DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed."""
        if self.firmware is Firmware.ARDUPILOT and self.vehicle is VehicleKind.PLANE:
            return 0.0
        return 1.0

    @property
    def yaw_param(self) -> float:
        """param4 (yaw) of position items: NaN (PX4: keep yaw mode), 0 (ArduPilot ignores)."""
        return NAN if self.firmware is Firmware.PX4 else 0.0

    def default_acceptance_radius_m(self, turn_radius_m: float) -> float:
        if self.firmware is Firmware.ARDUPILOT:
            return 0.0  # Plane: firmware's own turn distance; Copter: WPNAV_RADIUS
        return turn_radius_m if self.vehicle is VehicleKind.PLANE else 2.0


def _geo(frame: LocalFrame, x: float, y: float) -> tuple[int, int]:
    lat, lon, _ = frame.enu_to_geodetic(x, y, 0.0)
    return deg_to_dege7(float(lat)), deg_to_dege7(float(lon))


def build_mission(
    xy_m: ArrayLike,
    speed_m_s: ArrayLike,
    *,
    frame: LocalFrame,
    obstacles: Sequence[Polygon],
    clearance_m: float,
    turn_radius_m: float,
    cruise_alt_rel_home_m: float,
    firmware: Firmware,
    vehicle: VehicleKind,
    home: GeoPoint,
    end: EndAction = EndAction.LOITER,
    takeoff: bool = True,
    takeoff_pitch_deg: float = 15.0,
    acceptance_radius_m: float | None = None,
    loiter_radius_m: float | None = None,
    speed_change_threshold_m_s: float = 0.5,
    tracking_margin_m: float = 0.0,
    area: Polygon | None = None,
    return_via_route: bool = False,
    climb_gradient: float | None = None,
    ground_footprints=None,
    landing_clearance_m: float | None = None,
) -> MissionPlan:
    """Mission items that fly ``xy_m`` at ``cruise_alt_rel_home_m`` keeping ``clearance_m``.

    Parameters
    ----------
    xy_m : array (N, 2)
        The flyable path (trajectory or seed samples), local ENU metres in ``frame``.
    speed_m_s : array (N,)
        Planned speed at each sample, m/s (> 0).
    frame : LocalFrame
        The ENU frame of ``xy_m`` and ``obstacles``.
    obstacles : sequence of shapely Polygon
        Original obstacle footprints, ENU metres.
    clearance_m : float
        Distance every flown leg (widened by its turn allowance) keeps from every obstacle, m.
        Must be below the path's own clearance (see :mod:`.waypoint_select`).
    turn_radius_m : float
        The vehicle's turn radius at cruise speed, metres.
    cruise_alt_rel_home_m : float
        Altitude of takeoff target and waypoints, metres above home.
    firmware, vehicle : Firmware, VehicleKind
        Parameter conventions (module docstring).
    home : GeoPoint
        Home position (``alt_m`` AMSL goes into ArduPilot's seq-0 home item).
    end : EndAction
        Loiter (default), land or RTL at the goal.
    takeoff : bool
        Start with NAV_TAKEOFF at the path start. Without it, the first waypoint is the start.
    takeoff_pitch_deg : float
        NAV_TAKEOFF param1 for planes (degrees).
    acceptance_radius_m : float, optional
        NAV_WAYPOINT param2; default per profile (ArduPilot 0 = firmware default; PX4 plane the
        turn radius, PX4 copter 2 m).
    loiter_radius_m : float, optional
        NAV_LOITER_UNLIM param3; default the turn radius (planes), 0 (copters hover).
    speed_change_threshold_m_s : float
        Where the planned speed has moved by more than this (m/s), a waypoint is forced and a
        DO_CHANGE_SPEED follows it when the next leg's mean speed differs from the commanded
        one by more than this.
    tracking_margin_m : float
        Extra cross-track allowance on every leg, metres.
    area : shapely Polygon, optional
        When given, every leg must lie inside it.
    climb_gradient : float, optional
        Planes: climb rate over speed.  When given, the plane takes off to a low altitude along
        the first leg and climbs to cruise altitude on a NAV_LOITER_TO_ALT circle near the
        start that keeps ``clearance_m`` (:func:`climb_circle`), instead of climbing straight
        ahead (which crosses buildings on a route among them).
    return_via_route : bool
        ``end`` RTL: fly the route's legs back to the start before the RTL item (when the
        straight line home is not clear of obstacles), so the return is obstacle-checked too.
    ground_footprints, landing_clearance_m : GroundFootprints, float, optional
        ``end`` LAND: every building of the map (any height; default ``obstacles``) and the
        clearance (default ``clearance_m``) the landing keeps (:mod:`.landing`: else
        :class:`~gcs_planner.errors.LandingBlocked`).

    Returns
    -------
    MissionPlan
        ``mission_type`` MISSION; ``notes`` records the leg check and any caveat.
    """
    xy = np.asarray(xy_m, float)
    v = np.asarray(speed_m_s, float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
        raise ConfigError(f"xy_m: expected shape (N>=2, 2), got {xy.shape}")
    if v.shape != (len(xy),):
        raise ConfigError(f"speed_m_s: expected shape ({len(xy)},), got {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ConfigError("speed_m_s: expected finite speeds > 0")
    if not (math.isfinite(cruise_alt_rel_home_m) and cruise_alt_rel_home_m > 0):
        raise ConfigError(
            f"cruise_alt_rel_home_m: expected a finite altitude > 0, got {cruise_alt_rel_home_m!r}"
        )
    if speed_change_threshold_m_s < 0:
        raise ConfigError(f"speed_change_threshold_m_s: expected >= 0, got {speed_change_threshold_m_s}")
    firmware = Firmware(firmware)
    vehicle = VehicleKind(vehicle)
    end = EndAction(end)
    profile = FirmwareProfile(firmware, vehicle)
    acc = profile.default_acceptance_radius_m(turn_radius_m) if acceptance_radius_m is None \
        else float(acceptance_radius_m)
    if not (math.isfinite(acc) and acc >= 0):
        raise ConfigError(f"acceptance_radius_m: expected >= 0, got {acceptance_radius_m!r}")
    if firmware is Firmware.ARDUPILOT and acc > 255:
        raise ConfigError(f"acceptance_radius_m: ArduPilot stores it in one byte (<= 255 m), got {acc}")
    if loiter_radius_m is None:
        loiter_radius_m = turn_radius_m if vehicle is VehicleKind.PLANE else 0.0

    sel = select_waypoints(
        xy, obstacles, clearance_m=clearance_m, turn_radius_m=turn_radius_m,
        tracking_margin_m=tracking_margin_m, area=area,
        keep_indices=speed_breakpoints(v, speed_change_threshold_m_s),
    )
    leg_speeds = _leg_speeds(v, sel)
    notes = [
        f"legs: {len(sel.xy_m) - 1}, min clearance margin {sel.report.min_margin_m:.2f} m "
        f"(clearance_m {clearance_m:.2f}, turn_radius_m {turn_radius_m:.2f})"
    ]
    alt = float(cruise_alt_rel_home_m)
    rel = int(MavFrame.GLOBAL_RELATIVE_ALT_INT)
    items: list[dict] = []

    def add(**kw) -> None:
        items.append(kw)

    if profile.has_home_item:
        add(frame=int(MavFrame.GLOBAL), command=int(MavCmd.NAV_WAYPOINT),
            x=deg_to_dege7(home.lat_deg), y=deg_to_dege7(home.lon_deg), z=float(home.alt_m))
    start_lat, start_lon = _geo(frame, *sel.xy_m[0])
    if takeoff:
        pitch = float(takeoff_pitch_deg) if vehicle is VehicleKind.PLANE else 0.0
        tx, ty = start_lat, start_lon
        if vehicle is VehicleKind.PLANE:
            d = sel.xy_m[1] - sel.xy_m[0]
            bearing = float(enu_yaw_to_compass_deg(math.atan2(d[1], d[0])))
            if firmware is Firmware.PX4:
                # PX4 fixed wing climbs out on a course to the takeoff position: the first leg
                tx, ty = _geo(frame, *sel.xy_m[1])
                notes.append(f"takeoff climbs out along the first leg (bearing {bearing:.0f} deg)")
            else:
                notes.append(f"ArduPlane takes off on its launch heading: launch facing "
                             f"{bearing:.0f} deg so the climb-out follows the first leg")
        climb = None
        if vehicle is VehicleKind.PLANE and climb_gradient is not None:
            climb = climb_circle(sel.xy_m, obstacles, clearance_m=clearance_m,
                                 turn_radius_m=turn_radius_m, climb_gradient=climb_gradient,
                                 cruise_alt_m=alt)
            if climb is None:
                notes.append("WARNING climb-out: no circle near the start keeps the clearance; "
                             "the plane climbs straight ahead to cruise altitude")
            else:
                notes.append(climb.describe())
        add(frame=rel, command=int(MavCmd.NAV_TAKEOFF), param1=pitch, param4=profile.yaw_param,
            x=tx, y=ty, z=alt if climb is None else climb.takeoff_alt_m)
        if climb is not None:
            clat, clon = _geo(frame, *climb.center_xy_m)
            # p1 heading required 0, p2 radius (+ clockwise), p4 exit cross-track from the centre
            add(frame=rel, command=int(MavCmd.NAV_LOITER_TO_ALT), param1=0.0,
                param2=float(round(climb.radius_m * climb.direction, 1)), param3=0.0,
                param4=0.0, x=clat, y=clon, z=alt)

    def speed_item(speed: float) -> None:
        add(frame=int(MavFrame.MISSION), command=int(MavCmd.DO_CHANGE_SPEED),
            param1=profile.speed_type, param2=float(round(speed, 3)), param3=-1.0, param4=0.0)

    def waypoint(lat: int, lon: int) -> None:
        add(frame=rel, command=int(MavCmd.NAV_WAYPOINT), param1=0.0, param2=acc, param3=0.0,
            param4=profile.yaw_param, x=lat, y=lon, z=alt)

    def turn_around(back_xy: np.ndarray) -> None:
        """A plane turns back at the goal on one lap of a NAV_LOITER_TIME circle tangent to the
        last leg that keeps the clearance (a fly-by U-turn would swing wide toward buildings);
        ArduPilot flies it at WP_LOITER_RAD (it keeps only the direction), PX4 at param3."""
        radius = CLIMB_RADIUS_FACTOR * float(turn_radius_m)
        found = tangent_circle(back_xy[0], back_xy[1], obstacles, radius_m=radius,
                               clearance_m=clearance_m)
        if found is None:
            notes.append("WARNING turn-around: no circle at the goal keeps the clearance; the "
                         "plane turns back on its own")
            return
        (cx, cy), direction, d = found
        lap_s = 2.0 * math.pi * radius / float(np.max(leg_speeds))
        clat, clon = _geo(frame, cx, cy)
        add(frame=rel, command=int(MavCmd.NAV_LOITER_TIME), param1=float(math.ceil(lap_s)),
            param2=0.0, param3=float(round(radius * direction, 1)), param4=0.0,
            x=clat, y=clon, z=alt)
        notes.append(f"turn-around: one lap ({math.ceil(lap_s)} s) of a circle of radius "
                     f"{radius:.1f} m at the goal, {d:.2f} m from the nearest obstacle")

    commanded = leg_speeds[0]
    speed_item(commanded)

    def speed_return(current: float) -> float:
        """The return along the route flies at the slowest planned leg speed (every leg's
        turn allowance holds at it)."""
        slow = min(leg_speeds)
        if abs(slow - current) > speed_change_threshold_m_s:
            speed_item(slow)
            return slow
        return current

    n_changes = 0
    if not takeoff:
        waypoint(start_lat, start_lon)
    last = len(sel.xy_m) - 1
    for k in range(1, last + 1):
        lat, lon = _geo(frame, *sel.xy_m[k])
        if k < last:
            waypoint(lat, lon)
            if abs(leg_speeds[k] - commanded) > speed_change_threshold_m_s:
                commanded = leg_speeds[k]
                speed_item(commanded)
                n_changes += 1
            continue
        if end is EndAction.LOITER:
            add(frame=rel, command=int(MavCmd.NAV_LOITER_UNLIM), param3=float(loiter_radius_m),
                param4=profile.yaw_param, x=lat, y=lon, z=alt)
            notes += _loiter_note(sel.xy_m[k], loiter_radius_m, obstacles, clearance_m)
        elif end is EndAction.LAND:
            from gcs_planner.mission.landing import GroundFootprints, check_landing

            notes.append(check_landing(
                vehicle, sel.xy_m[k], ground_footprints or GroundFootprints.of(obstacles),
                clearance_m=clearance_m if landing_clearance_m is None else landing_clearance_m,
                approach_from_xy=sel.xy_m[k - 1], frame=frame))
            add(frame=rel, command=int(MavCmd.NAV_LAND), param4=profile.yaw_param,
                x=lat, y=lon, z=0.0)
        else:
            waypoint(lat, lon)
            if return_via_route:
                if vehicle is VehicleKind.PLANE:
                    turn_around(sel.xy_m[::-1])
                commanded = speed_return(commanded)
                # the outbound legs in reverse: the same legs and corners, so the same check
                for back in range(last - 1, -1, -1):
                    waypoint(*_geo(frame, *sel.xy_m[back]))
                notes.append(f"RTL: returns along the route's {last} legs to the start, then "
                             f"RTL")
            else:
                notes.append("RTL: the return leg to home is not obstacle-checked")
            add(frame=int(MavFrame.MISSION), command=int(MavCmd.NAV_RETURN_TO_LAUNCH))
    if n_changes:
        notes.append(f"speed changes: {n_changes}")
    built = tuple(
        MissionItem(seq=i, current=1 if i == 0 else 0, mission_type=MissionType.MISSION, **kw)
        for i, kw in enumerate(items)
    )
    log.info("mission: %d items (%d waypoints) for %s %s", len(built), len(sel.xy_m) - 1,
             firmware.value, vehicle.value)
    return MissionPlan(built, MissionType.MISSION, firmware, vehicle, home, tuple(notes))


@dataclass(frozen=True)
class ClimbCircle:
    """A plane's climb-out: NAV_TAKEOFF straight along the first leg to ``takeoff_alt_m``, then
    NAV_LOITER_TO_ALT on a circle (``center_xy_m``, ``radius_m``; ``direction`` +1 clockwise,
    −1 counter-clockwise, the MAVLink radius sign) up to cruise altitude, keeping
    ``clearance_m`` from every obstacle over the whole climb region."""

    center_xy_m: tuple[float, float]
    radius_m: float
    direction: int
    takeoff_alt_m: float
    takeoff_run_m: float
    clearance_m: float

    def describe(self) -> str:
        side = "clockwise" if self.direction > 0 else "counter-clockwise"
        return (f"climb-out: takeoff to {self.takeoff_alt_m:.1f} m along the first leg "
                f"(within {self.takeoff_run_m:.0f} m), then a {side} climb circle of radius "
                f"{self.radius_m:.1f} m to cruise altitude, {self.clearance_m:.2f} m from the "
                f"nearest obstacle")


#: Loiter radius of a climb circle over the turn radius (a plane circles below its bank limit).
CLIMB_RADIUS_FACTOR = 1.2
#: Growth of the checked climb region over the circle (overshoot entering and leaving it).
CLIMB_REGION_FACTOR = 1.25
#: Lowest takeoff altitude before the climb circle (m above home).
CLIMB_TAKEOFF_MIN_M = 5.0


def climb_circle(xy_m: np.ndarray, obstacles: Sequence[Polygon], *, clearance_m: float,
                 turn_radius_m: float, climb_gradient: float, cruise_alt_m: float
                 ) -> ClimbCircle | None:
    """The climb-out circle nearest the start that keeps ``clearance_m`` (None: none does).

    The takeoff climbs along the first leg at half ``climb_gradient`` (a conservative climb) to
    an altitude reached within the first leg (at least :data:`CLIMB_TAKEOFF_MIN_M`); the circle
    is tangent to the first leg (:func:`tangent_circle`).
    """
    a, b = np.asarray(xy_m[0], float), np.asarray(xy_m[1], float)
    leg = float(np.hypot(*(b - a)))
    if leg <= 0 or not climb_gradient > 0:
        return None
    slope = 0.5 * float(climb_gradient)
    takeoff_alt = min(float(cruise_alt_m), max(CLIMB_TAKEOFF_MIN_M, 0.5 * leg * slope))
    run = takeoff_alt / slope
    if run > leg:
        return None
    radius = CLIMB_RADIUS_FACTOR * float(turn_radius_m)
    found = tangent_circle(a, b, obstacles, radius_m=radius, clearance_m=clearance_m, run_m=run)
    if found is None:
        return None
    c, direction, d = found
    return ClimbCircle(c, radius, direction, float(takeoff_alt), float(run), d)


def tangent_circle(a, b, obstacles: Sequence[Polygon], *, radius_m: float, clearance_m: float,
                   run_m: float = 0.0) -> tuple[tuple[float, float], int, float] | None:
    """A circle of ``radius_m`` tangent to the leg a → b, nearest ``a`` (centre at most the
    leg's length along it, either side), whose flown region keeps ``clearance_m`` from every
    obstacle: the hull of the first ``run_m`` of the leg and the circle grown by
    :data:`CLIMB_REGION_FACTOR`, and the hull of that circle and ``b`` (the leg that leaves it).
    Returns (centre, direction +1 clockwise / −1 counter-clockwise, clearance) or None.
    """
    import shapely

    a, b = np.asarray(a, float), np.asarray(b, float)
    leg = float(np.hypot(*(b - a)))
    if leg <= 0:
        return None
    u = (b - a) / leg
    n = np.array([-u[1], u[0]])
    p = a + min(run_m, leg) * u
    # distance to the nearest obstacle through a spatial tree: the distance to their union,
    # without building the union (14,000 obstacles: 2 s per call)
    tree = shapely.STRtree(np.asarray(list(obstacles), dtype=object)) if len(obstacles) else None
    for t in np.linspace(0.0, max(0.0, min(leg, run_m + radius_m)), 6):
        best = None
        for side in (1, -1):
            c = a + t * u + side * radius_m * n
            disc = shapely.Point(*c).buffer(CLIMB_REGION_FACTOR * radius_m, quad_segs=16)
            start = shapely.LineString([a, p]) if run_m > 0 else shapely.Point(*a)
            region = shapely.union_all([
                shapely.convex_hull(shapely.union_all([disc, start])),
                shapely.convex_hull(shapely.union_all([disc, shapely.Point(*b)]))])
            d = math.inf if tree is None else float(
                tree.query_nearest(region, return_distance=True)[1].min())
            if d >= clearance_m and (best is None or d > best[2]):
                # n is to the left of the leg: a circle on the left turns counter-clockwise
                best = ((float(c[0]), float(c[1])), -side, d)
        if best is not None:
            return best
    return None


def speed_breakpoints(speed_m_s: np.ndarray, threshold_m_s: float) -> list[int]:
    """Sample indices where the speed has moved more than ``threshold_m_s`` from the last
    breakpoint's speed (waypoints are forced there so a DO_CHANGE_SPEED can follow them)."""
    out = []
    ref = float(speed_m_s[0])
    for i in range(1, len(speed_m_s) - 1):
        if abs(float(speed_m_s[i]) - ref) > threshold_m_s:
            out.append(i)
            ref = float(speed_m_s[i])
    return out


def _leg_speeds(v: np.ndarray, sel: WaypointSelection) -> list[float]:
    """Mean planned speed over the samples of each leg, end sample excluded (one per leg)."""
    out = []
    idx = sel.sample_index
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        out.append(float(np.mean(v[a : max(b, a + 1)])))
    return out


def _loiter_note(center_xy, radius_m, obstacles, clearance_m, what="loiter circle") -> list[str]:
    if radius_m <= 0 or not obstacles:
        return []
    ring = Point(float(center_xy[0]), float(center_xy[1])).buffer(radius_m, quad_segs=32).exterior
    d = min(float(ring.distance(o)) for o in obstacles)
    if d < clearance_m:
        msg = (f"WARNING {what} (radius {radius_m:.1f} m) at the goal comes {d:.2f} m from an "
               f"obstacle, below clearance_m {clearance_m:.2f}; consider another end action")
        log.warning(msg.removeprefix("WARNING "))
        return [msg]
    return []
