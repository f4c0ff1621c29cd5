"""The flight watch: follow a flying vehicle against its plan and act on a breach.

While ``fly`` (or the daemon) follows a mission or streams offboard setpoints, every telemetry
message the session reads goes through :meth:`FlightWatch.observe`; it computes live

* the cross-track error to the planned path (``trajectory.csv``, else the mission's legs),
* the distance to the nearest obstacle of the map (the plan bundle's obstacles from
  ``path.geojson``, else the fence's exclusion polygons),
* fence breaches (FENCE_STATUS), mode changes (HEARTBEAT) and link loss (no telemetry for
  ``link_timeout_s`` on the transport clock).

A breach — obstacle distance below ``clearance_limit_m`` (the planned clearance less the
tracking tolerance), a fence breach, a lost link, or the vehicle leaving the commanded mode —
makes :meth:`FlightWatch.check` command the configured :class:`WatchAction` (hold by default,
RTL or land) and raise :class:`gcs_planner.errors.FlightAborted` (exit 8).  Hold is a
DO_REPOSITION: a copter stops where it is; a plane circles a point set off from its position
*away from* the nearest obstacle, so the circle keeps the clearance it had.

Events are :class:`WatchEvent` (typed, with the vehicle's time), kept in order and passed to an
optional ``on_event`` callback (the daemon stores and serves them).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import nearest_points

from gcs_planner.errors import FlightAborted, LinkError
from gcs_planner.frames import LocalFrame

log = logging.getLogger(__name__)

DEFAULT_TRACKING_TOLERANCE_M = 3.0
#: Below this height above home the vehicle is taking off or landing (not watched for clearance).
WATCH_MIN_ALT_M = 5.0


class WatchAction(Enum):
    """What the watch commands on a breach."""

    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"


class WatchEventKind(Enum):
    CLEARANCE_BREACH = "clearance_breach"
    FENCE_BREACH = "fence_breach"
    MODE_CHANGE = "mode_change"
    LINK_LOST = "link_lost"
    STREAM_LAG = "stream_lag"
    ACTION = "action"


@dataclass(frozen=True)
class WatchEvent:
    """One event: kind, vehicle time (s since its boot; transport time when unknown), text."""

    kind: WatchEventKind
    time_s: float
    message: str
    distance_m: float | None = None
    cross_track_m: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "time_s": round(self.time_s, 3),
                "message": self.message, "distance_m": self.distance_m,
                "cross_track_m": self.cross_track_m}


@dataclass(frozen=True)
class WatchGeometry:
    """Planned path and obstacles in one ENU frame (metres)."""

    frame: LocalFrame
    path: LineString
    obstacles: tuple[Polygon, ...]
    planned_clearance_m: float

    @classmethod
    def build(cls, frame: LocalFrame, path_xy: np.ndarray, obstacles: list[Polygon]
              ) -> WatchGeometry:
        path = LineString(np.asarray(path_xy, float))
        if obstacles:
            clearance = float(min(shapely.distance(path, np.asarray(obstacles, dtype=object))))
        else:
            clearance = math.inf
        return cls(frame, path, tuple(obstacles), clearance)


@dataclass(frozen=True)
class WatchSettings:
    """How the watch judges and acts."""

    geometry: WatchGeometry
    action: WatchAction = WatchAction.HOLD
    tracking_tolerance_m: float = DEFAULT_TRACKING_TOLERANCE_M
    link_timeout_s: float = 5.0
    hold_radius_m: float = 0.0  # a plane's hold circle (its turn radius); 0: the vehicle's

    @property
    def clearance_limit_m(self) -> float:
        """Closest the vehicle may come to an obstacle (m; planned clearance − tolerance)."""
        return max(0.0, self.geometry.planned_clearance_m - self.tracking_tolerance_m)


def plan_geometry(plan: Any) -> WatchGeometry:
    """The watch geometry of a ``LoadedPlan``: its bundle's trajectory and map obstacles
    (``path.geojson``), else the mission's legs and the fence's exclusion polygons."""
    from gcs_planner.mission.fence import fence_shapes
    from gcs_planner.mission.items import MavCmd

    b = getattr(plan, "bundle", None)
    frame = getattr(b, "frame", None)
    path_xy = None
    traj = getattr(b, "trajectory", None)
    if traj is None and b is not None and plan.plan_dir is not None:
        from gcs_planner.plan import read_bundle

        b = read_bundle(plan.plan_dir, mission=False)
        traj = b.trajectory
    if traj is not None and frame is not None:
        path_xy = np.column_stack([traj.x_m, traj.y_m])
    nav = {int(MavCmd.NAV_WAYPOINT), int(MavCmd.NAV_TAKEOFF), int(MavCmd.NAV_LOITER_UNLIM),
           int(MavCmd.NAV_LAND)}
    first = 1 if plan.mission.firmware.value == "ardupilot" else 0
    pts = [(it.x / 1e7, it.y / 1e7) for it in plan.mission.items[first:]
           if int(it.command) in nav and (it.x or it.y)]
    if frame is None:
        if not pts:
            raise LinkError("flight watch: the plan has no positions to watch against")
        frame = LocalFrame(*pts[0])
    if path_xy is None:
        x, y, _ = frame.geodetic_to_enu(np.array([p[0] for p in pts]),
                                        np.array([p[1] for p in pts]), np.zeros(len(pts)))
        path_xy = np.column_stack([x, y])
        if len(path_xy) < 2:
            path_xy = np.vstack([path_xy, path_xy + 1e-3])
    geometry = getattr(b, "geometry", None)
    obstacles = list(geometry.obstacles) if geometry is not None and geometry.obstacles \
        else None
    if obstacles is None:
        obstacles = []
        if plan.fence is not None and plan.fence.items:
            polygons, _ = fence_shapes(plan.fence)
            for poly in polygons:
                if poly.inclusion:
                    continue
                lat = np.array([v[0] / 1e7 for v in poly.vertices_dege7])
                lon = np.array([v[1] / 1e7 for v in poly.vertices_dege7])
                x, y, _ = frame.geodetic_to_enu(lat, lon, np.zeros(len(lat)))
                obstacles.append(Polygon(np.column_stack([x, y])))
    return WatchGeometry.build(frame, path_xy, obstacles)


def watch_settings(plan: Any, *, action: WatchAction = WatchAction.HOLD,
                   tracking_tolerance: str | float | None = None,
                   link_timeout_s: float = 5.0, profile: Any = None) -> WatchSettings:
    """Settings for ``plan``: tolerance from the flag, else the profile's ``tracking_error_m``,
    else :data:`DEFAULT_TRACKING_TOLERANCE_M`; a plane's hold radius from the plan's limits."""
    from gcs_planner.units import parse_length_m

    if tracking_tolerance is None:
        tol = getattr(profile, "tracking_error_m", None) or DEFAULT_TRACKING_TOLERANCE_M
    elif isinstance(tracking_tolerance, str):
        tol = parse_length_m(tracking_tolerance, "--tracking-tolerance")
    else:
        tol = float(tracking_tolerance)
    radius = plan_turn_radius_m(plan)
    return WatchSettings(plan_geometry(plan), WatchAction(action), float(tol),
                         float(link_timeout_s), radius)


def plan_turn_radius_m(plan: Any) -> float:
    """The planned turn radius (the bundle's limits: max speed over max turn rate), m; 0 when
    the plan does not say (a bare mission file)."""
    b = getattr(plan, "bundle", None)
    lim = getattr(b, "limits", None)
    try:
        return float(lim.speed_max_m_s) / float(lim.turn_rate_max_rad_s)
    except (AttributeError, TypeError, ZeroDivisionError):
        prof = getattr(b, "profile", None)
        return float(getattr(prof, "turn_radius_m", 0.0) or 0.0)


@dataclass
class WatchSummary:
    max_cross_track_m: float = 0.0
    min_obstacle_distance_m: float = math.inf
    fence_breaches: int = 0
    events: list[WatchEvent] = field(default_factory=list)
    action_taken: WatchAction | None = None

    def to_json(self) -> dict[str, Any]:
        return {"max_cross_track_m": self.max_cross_track_m,
                "min_obstacle_distance_m": (None if math.isinf(self.min_obstacle_distance_m)
                                            else self.min_obstacle_distance_m),
                "fence_breaches": self.fence_breaches,
                "action_taken": self.action_taken.value if self.action_taken else None,
                "events": [e.to_json() for e in self.events]}


class FlightWatch:
    """Watches one session's vehicle against one plan (module docstring).

    Parameters
    ----------
    session : VehicleSession
    plan : LoadedPlan
    settings : WatchSettings
    on_event : callable, optional
        Called with every :class:`WatchEvent` as it happens.
    """

    def __init__(self, session: Any, plan: Any, settings: WatchSettings, *,
                 on_event: Callable[[WatchEvent], None] | None = None) -> None:
        self.session = session
        self.settings = settings
        self.geometry = settings.geometry
        self.on_event = on_event
        self._summary = WatchSummary()
        self._pending: WatchEvent | None = None
        self._obstacles = np.asarray(self.geometry.obstacles, dtype=object)
        self._last_rx_s = session.transport.clock.monotonic()
        self._vehicle_t_s = 0.0
        self._custom_mode: int | None = None
        self._expected_mode: Any = None
        self._fence_breached = False
        self._last_xy: tuple[float, float] | None = None
        self._last_v = (0.0, 0.0)
        self._stopped = False
        self.before_action: Callable[[], None] | None = None  # e.g. stop the offboard stream

    # -- description ---------------------------------------------------------------------------
    def describe(self) -> str:
        g, s = self.geometry, self.settings
        planned = "none" if math.isinf(g.planned_clearance_m) else f"{g.planned_clearance_m:.1f} m"
        return (f"planned clearance {planned}, tracking tolerance {s.tracking_tolerance_m:.1f} m "
                f"-> act below {s.clearance_limit_m:.1f} m; {len(g.obstacles)} obstacles; on "
                f"breach or link loss ({s.link_timeout_s:g} s): {s.action.value}")

    def summary(self) -> WatchSummary:
        return self._summary

    def expect_mode(self, mode: Any) -> None:
        """The mode the GCS put the vehicle in (a :class:`FlightMode`, or a tuple of them);
        leaving it is a breach.
        Watching starts now (the link timer too)."""
        self._expected_mode = mode
        self._custom_mode = None
        self._last_rx_s = self.session.transport.clock.monotonic()

    # -- events --------------------------------------------------------------------------------
    def _event(self, kind: WatchEventKind, message: str, **kw: Any) -> WatchEvent:
        ev = WatchEvent(kind, self._vehicle_t_s, message, **kw)
        self._summary.events.append(ev)
        log.warning("flight watch: %s", message) if kind is not WatchEventKind.MODE_CHANGE \
            else log.info("flight watch: %s", message)
        if self.on_event is not None:
            try:
                self.on_event(ev)
            except Exception:  # a sink must never break the watch
                log.exception("flight watch event sink failed")
        return ev

    def observe(self, msg: Any) -> None:
        """Feed one received message (any type; others than the vehicle's are ignored)."""
        info = self.session.info
        if msg is None or msg.get_srcSystem() != info.system_id:
            return
        self._last_rx_s = self.session.transport.clock.monotonic()
        kind = msg.get_type()
        if hasattr(msg, "time_boot_ms"):
            self._vehicle_t_s = msg.time_boot_ms / 1000.0
        if kind == "GLOBAL_POSITION_INT":
            self._position(msg)
        elif kind == "FENCE_STATUS":
            breached = bool(msg.breach_status)
            if breached and not self._fence_breached:
                self._summary.fence_breaches += 1
                ev = self._event(WatchEventKind.FENCE_BREACH,
                                 f"fence breach ({int(msg.breach_count)} so far)")
                self._pending = self._pending or ev
            self._fence_breached = breached
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == info.component_id:
            self._heartbeat(msg)

    def _heartbeat(self, msg: Any) -> None:
        from gcs_planner.link.vehicle import mode_matches

        custom = int(msg.custom_mode)
        if custom == self._custom_mode:
            return
        first = self._custom_mode is None
        self._custom_mode = custom
        if first:
            return
        name = _mode_name(self.session, custom)
        self._event(WatchEventKind.MODE_CHANGE, f"mode changed to {name}")
        exp = self._expected_mode
        fw = self.session.firmware
        modes = exp if isinstance(exp, tuple) else (exp,)
        if exp is not None and fw is not None and not self._stopped and \
                not any(mode_matches(fw, self.session.vehicle, m, custom) for m in modes):
            ev = self._event(WatchEventKind.MODE_CHANGE,
                             f"the vehicle left {modes[0].value} mode for {name} (a failsafe?)")
            self._pending = self._pending or ev

    def _position(self, msg: Any) -> None:
        g = self.geometry
        x, y, _ = g.frame.geodetic_to_enu(msg.lat / 1e7, msg.lon / 1e7, 0.0)
        x, y = float(x), float(y)
        self._last_xy = (x, y)
        self._last_v = (msg.vy / 100.0, msg.vx / 100.0)  # ENU (east, north), m/s
        if msg.relative_alt / 1000.0 < WATCH_MIN_ALT_M:
            return
        p = Point(x, y)
        xte = float(g.path.distance(p))
        s = self._summary
        s.max_cross_track_m = max(s.max_cross_track_m, xte)
        if not len(self._obstacles):
            return
        d = float(min(shapely.distance(p, self._obstacles)))
        s.min_obstacle_distance_m = min(s.min_obstacle_distance_m, d)
        limit = self.settings.clearance_limit_m
        if d < limit and self._pending is None and not self._stopped:
            self._pending = self._event(
                WatchEventKind.CLEARANCE_BREACH,
                f"{d:.1f} m from an obstacle, below the limit {limit:.1f} m (planned "
                f"{g.planned_clearance_m:.1f} m - tolerance {self.settings.tracking_tolerance_m:.1f}"
                f" m); cross-track {xte:.1f} m", distance_m=d, cross_track_m=xte)

    def observe_and_check(self, msg: Any) -> None:
        """:meth:`observe` then :meth:`check` (a receiver's ``observer``)."""
        self.observe(msg)
        self.check()

    # -- acting --------------------------------------------------------------------------------
    def check(self) -> None:
        """Raise :class:`FlightAborted` after commanding the action when something breached."""
        if self._stopped:
            return
        clock = self.session.transport.clock
        if self._pending is None and clock.monotonic() - self._last_rx_s > \
                self.settings.link_timeout_s:
            self._pending = self._event(
                WatchEventKind.LINK_LOST,
                f"no telemetry for {clock.monotonic() - self._last_rx_s:.1f} s (link lost)")
        if self._pending is None:
            return
        cause = self._pending
        self._stopped = True
        if self.before_action is not None:
            self.before_action()
        action = self.settings.action
        outcome = self._act(action, link_lost=cause.kind is WatchEventKind.LINK_LOST)
        self._summary.action_taken = action
        self._event(WatchEventKind.ACTION, outcome)
        raise FlightAborted(f"flight aborted: {cause.message}; {outcome}", action=action.value,
                            events=tuple(self._summary.events))

    def abort(self, kind: WatchEventKind, message: str, *,
              action: WatchAction | None = None) -> None:
        """Record ``message`` as a breach now and act (``action`` or the configured one);
        raises :class:`FlightAborted`."""
        self._pending = self._event(kind, message)
        self._stopped = False
        if action is not None:
            from dataclasses import replace

            self.settings = replace(self.settings, action=action)
        self.check()

    def stop(self) -> None:
        """The flight ended normally: no more actions."""
        self._stopped = True

    def _act(self, action: WatchAction, *, link_lost: bool) -> str:
        from gcs_planner.link.vehicle import FlightMode
        from gcs_planner.mission.items import Firmware, VehicleKind

        cmd = self.session.commander()
        if link_lost:  # one quick try each: the vehicle's own link-loss failsafe is configured
            cmd.timeout_s, cmd.retries = min(cmd.timeout_s, 0.5), 1
        try:
            if action is WatchAction.HOLD:
                self._hold(cmd)
                what = "hold commanded"
            elif action is WatchAction.RTL:
                cmd.set_mode(FlightMode.RTL)
                what = "RTL commanded"
            elif self.session.vehicle is VehicleKind.PLANE and \
                    self.session.firmware is Firmware.ARDUPILOT:
                cmd.set_mode(FlightMode.RTL)  # ArduPlane lands through a mission, not a mode
                what = "land requested: ArduPlane has no land mode, RTL commanded"
            else:
                cmd.set_mode(FlightMode.LAND)
                what = "land commanded"
            return what + " (acknowledged)"
        except LinkError as exc:
            tail = " (the vehicle's link-loss failsafe takes over)" if link_lost else ""
            log.warning("flight watch: %s not acknowledged: %s", action.value, exc)
            return f"{action.value} commanded, not acknowledged: {exc}{tail}"

    def _hold(self, cmd: Any) -> None:
        """DO_REPOSITION to a hold point (module docstring); LOITER mode when refused."""
        from gcs_planner.link.dialect import mavlink
        from gcs_planner.link.vehicle import CommandRejected, FlightMode
        from gcs_planner.mission.items import VehicleKind

        xy = self._last_xy
        if xy is None:
            cmd.set_mode(FlightMode.HOLD)
            return
        cx, cy = xy
        radius = 0.0
        # a hovering vehicle holds at its braking point; a plane circles off the obstacle side
        if self.session.vehicle is VehicleKind.PLANE and len(self._obstacles):
            radius = self.settings.hold_radius_m
            p = Point(cx, cy)
            near = min(self.geometry.obstacles, key=lambda o: o.distance(p))
            q = nearest_points(near, p)[0]
            away = np.array([cx - q.x, cy - q.y])
            n = float(np.hypot(*away))
            if n > 1e-6 and radius > 0:
                away /= n
                cx, cy = cx + 1.15 * radius * away[0], cy + 1.15 * radius * away[1]
                # circle on the side of the centre: counter-clockwise (negative) when it is left
                if self._last_v[0] * away[1] - self._last_v[1] * away[0] > 0:
                    radius = -radius
        lat, lon, _ = self.geometry.frame.enu_to_geodetic(cx, cy, 0.0)
        try:
            cmd.command(mavlink.MAV_CMD_DO_REPOSITION, -1.0,
                        float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), float(radius),
                        float("nan"), float(lat), float(lon), float("nan"))
        except CommandRejected as exc:
            log.info("DO_REPOSITION refused (%s); LOITER mode", exc)
            cmd.set_mode(FlightMode.HOLD)


def _mode_name(session: Any, custom_mode: int) -> str:
    from gcs_planner.link.vehicle import FlightMode, mode_matches

    fw = session.firmware
    if fw is not None:
        for mode in FlightMode:
            if mode_matches(fw, session.vehicle, mode, custom_mode):
                return mode.value
    return f"custom mode {custom_mode}"


#: The vehicle's own link-loss failsafe waits this much longer than the watch (s, at least), so
#: the watch's command comes first while any link is left.
FAILSAFE_TIMEOUT_MIN_S = 10.0


def link_loss_failsafe(firmware: Any, vehicle: Any, action: WatchAction, link_timeout_s: float
                       ) -> tuple[list[tuple[str, float, bool]], str]:
    """The parameters (name, value, integer) that make the vehicle itself take ``action`` when the ground station is
    lost (a lost link cannot carry the watch's command), and a line saying what they do.

    ArduCopter ``FS_GCS_ENABLE`` (1 RTL, 5 Land, 7 Brake: holds) and ``FS_GCS_TIMEOUT``;
    ArduPlane ``FS_GCS_ENABL`` 1 (heartbeat) with ``FS_LONG_ACTN`` (1 RTL; Plane has no hold
    or land on a long failsafe: RTL) and ``FS_LONG_TIMEOUT``; PX4 ``NAV_DLL_ACT`` (1 hold,
    2 return, 3 land) and ``COM_DL_LOSS_T``.  The timeout is twice the watch's, at least
    :data:`FAILSAFE_TIMEOUT_MIN_S`.
    """
    timeout = max(FAILSAFE_TIMEOUT_MIN_S, 2.0 * float(link_timeout_s))
    fw = getattr(firmware, "value", firmware)
    kind = getattr(vehicle, "value", vehicle)
    done = action.value
    if fw == "px4":
        params = [("NAV_DLL_ACT", {"hold": 1, "rtl": 2, "land": 3}[action.value]),
                  ("COM_DL_LOSS_T", timeout)]
    elif kind == "plane":
        params = [("FS_GCS_ENABL", 1), ("FS_LONG_ACTN", 1), ("FS_LONG_TIMEOUT", timeout)]
        done = "rtl" + ("" if action is WatchAction.RTL else
                        f" (ArduPlane has no {action.value} on a lost link)")
    else:
        params = [("FS_GCS_ENABLE", {"hold": 7, "rtl": 1, "land": 5}[action.value]),
                  ("FS_GCS_TIMEOUT", timeout)]
    # every one is an INT32 parameter but the timeouts
    return ([(n, float(v), "TIMEOUT" not in n and "LOSS_T" not in n) for n, v in params],
            f"link-loss failsafe: the vehicle itself takes {done} after {timeout:g} s without "
            f"the ground station ({', '.join(f'{n} = {v:g}' for n, v in params)})")


def straight_home_crossings(geometry: WatchGeometry, spacing_m: float = 10.0) -> int:
    """How many obstacles a straight flight home (to the path's start) from some point of the
    path crosses: what an RTL commanded mid-route, by the watch or a failsafe, may fly into."""
    path = geometry.path
    if not geometry.obstacles or path.length <= 0:
        return 0
    home = path.coords[0]
    n = max(2, int(path.length / spacing_m) + 1)
    lines = [LineString([home, path.interpolate(d).coords[0]])
             for d in np.linspace(0.0, path.length, n)]
    fan = shapely.union_all(lines)
    return int(sum(1 for o in geometry.obstacles if fan.intersects(o)))


def apply_link_loss_failsafe(session: Any, settings: WatchSettings) -> tuple[str, bool]:
    """Set the vehicle's own link-loss action to the watch's (:func:`link_loss_failsafe`);
    returns (the line to report, whether it was set).  A vehicle without those parameters is
    reported, not refused: on a lost link it then does what its own parameters say."""
    params, line = link_loss_failsafe(session.firmware, session.vehicle, settings.action,
                                      settings.link_timeout_s)
    try:
        for name, value, integer in params:
            session.commander().set_param(name, value, integer=integer)
    except LinkError as exc:
        return (f"link-loss failsafe not set ({exc}); on a lost link the vehicle does what its "
                f"own parameters say"), False
    return line, True


def rtl_altitude_param(firmware: Any, vehicle: Any, alt_rel_home_m: float
                       ) -> tuple[str, float, bool]:
    """The parameter (name, value in its unit, integer) that sets the altitude of a return to
    launch to ``alt_rel_home_m`` above home: ArduCopter ``RTL_ALT`` (cm; it returns at the
    higher of it and its altitude), ArduPlane ``RTL_ALTITUDE`` (m; it climbs *or descends* to
    it, default 100 m), PX4 ``RTL_RETURN_ALT`` (m; it climbs to it)."""
    fw = getattr(firmware, "value", firmware)
    kind = getattr(vehicle, "value", vehicle)
    if fw == "px4":
        return "RTL_RETURN_ALT", float(alt_rel_home_m), False
    if kind == "plane":
        return "RTL_ALTITUDE", float(alt_rel_home_m), False
    return "RTL_ALT", float(round(alt_rel_home_m * 100.0)), False


def apply_rtl_altitude(session: Any, plan: Any) -> tuple[str, bool]:
    """Set the vehicle's RTL altitude to the plan's cruise altitude (an RTL — the mission's
    end, the watch's action or a failsafe — then returns at the altitude the plan was checked
    at, never lower); returns (the line to report, whether it was set)."""
    b = getattr(plan, "bundle", None)
    alt = getattr(getattr(b, "query", None), "cruise_alt_rel_home_m", None)
    if alt is None:  # a bare mission file: its highest position item
        first = 1 if plan.mission.firmware.value == "ardupilot" else 0
        alt = max((float(it.z) for it in plan.mission.items[first:]), default=0.0)
    if not alt > 0:
        return "RTL altitude not set (the plan has no cruise altitude)", False
    name, value, integer = rtl_altitude_param(session.firmware, session.vehicle, alt)
    try:
        got = session.commander().set_param(name, value, integer=integer)
    except LinkError as exc:
        return f"RTL altitude not set ({exc}): the vehicle returns at its own", False
    return f"parameter {name} = {got:g} (RTL at the cruise altitude {alt:.0f} m)", True
