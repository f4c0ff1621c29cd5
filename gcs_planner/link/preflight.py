"""Pre-flight checks: is this vehicle, here and now, fit to fly this plan?

:func:`run_preflight` reads the vehicle's telemetry for a moment (HEARTBEAT, GLOBAL_POSITION_INT,
HOME_POSITION (requested), GPS_RAW_INT, SYS_STATUS, EKF_STATUS_REPORT (ArduPilot) /
ESTIMATOR_STATUS (PX4)) and :func:`evaluate` turns that snapshot into a
:class:`PreflightReport`, one :class:`PreflightCheck` per item:

========== ==================================================================================
check      fails when
========== ==================================================================================
position   the vehicle is farther than ``home_distance_limit_m`` from the plan's start
home       the vehicle's home is farther than that from the plan's start (mission altitudes
           and offboard setpoints are relative to home); the limit is ``--home-limit``, else
           100 m
range      a waypoint is farther from home than the profile's ``home_distance_limit_m`` (how
           far from home the vehicle may fly)
gps        GPS_RAW_INT reports less than a 3D fix
ekf        SYS_STATUS has an enabled sensor that is unhealthy, or the EKF / estimator does not
           report attitude, horizontal velocity and an absolute horizontal position
armed      the vehicle is armed in a mode the GCS does not command (a pilot may be flying it)
battery    SYS_STATUS ``battery_remaining`` below ``min_battery_pct`` (when reported)
firmware   the vehicle's autopilot or airframe differs from the plan's
capacity   the mission or fence has more items than the vehicle stores
========== ==================================================================================

Checks whose data the vehicle does not send are reported ``skipped``, never passed silently.
Capacities: neither ArduPilot nor PX4 reports its mission or fence storage over MAVLink (the
upload is NACKed with MAV_MISSION_NO_SPACE); the profile's ``mission_capacity_items`` /
``fence_capacity_items`` are used, or an explicit override.

The core is :func:`evaluate` (pure: a snapshot in, a report out); :func:`collect_snapshot`
is the only part that talks to the vehicle.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from gcs_planner.errors import ConfigError, LinkError, PreflightFailed
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.receive import is_from_target
from gcs_planner.mission.items import Firmware, MavCmd, VehicleKind

log = logging.getLogger(__name__)

#: Defaults when the vehicle profile does not say (metres, percent, items).
DEFAULT_HOME_DISTANCE_LIMIT_M = 100.0
DEFAULT_MIN_BATTERY_PCT = 30.0
#: Conservative storage when nothing better is known (the smallest common boards).
DEFAULT_MISSION_CAPACITY_ITEMS = 700
DEFAULT_FENCE_CAPACITY_ITEMS = 256

_EKF_REQUIRED = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_POS_HORIZ_ABS)
_ESTIMATOR_REQUIRED = (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_HORIZ
                       | mavlink.ESTIMATOR_POS_HORIZ_ABS)
_SENSOR_NAMES = {
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO: "gyro",
    mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL: "accelerometer",
    mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG: "magnetometer",
    mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE: "barometer",
    mavlink.MAV_SYS_STATUS_SENSOR_GPS: "GPS",
    mavlink.MAV_SYS_STATUS_AHRS: "AHRS/EKF",
    mavlink.MAV_SYS_STATUS_PREARM_CHECK: "pre-arm checks",
}


class CheckStatus(Enum):
    PASSED = "passed"
    WARNING = "warning"  # worth reading, not a refusal
    FAILED = "failed"
    SKIPPED = "skipped"  # the vehicle does not report it


@dataclass(frozen=True)
class PreflightCheck:
    """One check: its name (module table), outcome and a one-line reason."""

    name: str
    status: CheckStatus
    message: str

    def line(self) -> str:
        return f"{self.name:<9} {self.status.value:<7} {self.message}"


@dataclass(frozen=True)
class PreflightReport:
    """All checks of one pre-flight run; ``forced`` when ``--force`` overrode failures."""

    checks: tuple[PreflightCheck, ...]
    forced: bool = False

    @property
    def failures(self) -> tuple[PreflightCheck, ...]:
        return tuple(c for c in self.checks if c.status is CheckStatus.FAILED)

    @property
    def ok(self) -> bool:
        return not self.failures

    def lines(self) -> list[str]:
        return [c.line() for c in self.checks]

    def enforce(self, *, force: bool = False) -> PreflightReport:
        """Raise :class:`PreflightFailed` (exit 7) on failures unless ``force`` (then logged)."""
        if self.ok:
            return self
        reasons = [f"{c.name}: {c.message}" for c in self.failures]
        if not force:
            raise PreflightFailed(reasons)
        log.warning("pre-flight checks overridden with --force: %s", "; ".join(reasons))
        return PreflightReport(self.checks, forced=True)

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "forced": self.forced,
                "checks": [{"name": c.name, "status": c.status.value, "message": c.message}
                           for c in self.checks]}


@dataclass(frozen=True)
class PreflightLimits:
    """Thresholds of the checks (SI; items for capacities)."""

    home_distance_limit_m: float = DEFAULT_HOME_DISTANCE_LIMIT_M
    range_limit_m: float | None = None  # farthest plan point from home (profile's range)
    min_battery_pct: float = DEFAULT_MIN_BATTERY_PCT
    mission_capacity_items: int = DEFAULT_MISSION_CAPACITY_ITEMS
    fence_capacity_items: int = DEFAULT_FENCE_CAPACITY_ITEMS

    def __post_init__(self) -> None:
        if not (math.isfinite(self.home_distance_limit_m) and self.home_distance_limit_m > 0):
            raise ConfigError(f"home_distance_limit_m: expected > 0, got "
                              f"{self.home_distance_limit_m!r}")
        if not 0 <= self.min_battery_pct <= 100:
            raise ConfigError(f"min_battery_pct: expected 0..100, got {self.min_battery_pct!r}")
        for name in ("mission_capacity_items", "fence_capacity_items"):
            if int(getattr(self, name)) < 0:
                raise ConfigError(f"{name}: expected >= 0, got {getattr(self, name)!r}")

    @classmethod
    def from_profile(cls, profile: Any = None, **overrides: Any) -> PreflightLimits:
        """Limits from a :class:`gcs_planner.vehicle.VehicleProfile` (its
        ``home_distance_limit_m``, ``mission_capacity_items``, ``fence_capacity_items``), with
        ``overrides`` (``None`` values ignored) on top."""
        kw: dict[str, Any] = {}
        for name in ("mission_capacity_items", "fence_capacity_items", "min_battery_pct"):
            value = getattr(profile, name, None) if profile is not None else None
            if value is not None:
                kw[name] = value
        # the profile's home_distance_limit_m is how far from home the vehicle may fly: the
        # plan's farthest point is checked against it; the start must be near home regardless
        if getattr(profile, "home_distance_limit_m", None) is not None:
            kw["range_limit_m"] = float(profile.home_distance_limit_m)
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)


@dataclass
class VehicleSnapshot:
    """What the vehicle reported during :func:`collect_snapshot` (last message of each type)."""

    firmware: Firmware | None
    vehicle: VehicleKind
    armed: bool
    mode_name: str
    custom_mode: int
    messages: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PlanFacts:
    """What the checks need from the plan: start, firmware/airframe, item counts."""

    start: GeoPoint | None
    firmware: Firmware
    vehicle: VehicleKind
    mission_items: int
    fence_items: int
    positions: tuple[GeoPoint, ...] = ()

    @classmethod
    def of(cls, plan: Any, *, with_fence: bool = True) -> PlanFacts:
        """From a :class:`gcs_planner.link.plan_source.LoadedPlan` (or anything with
        ``mission``, ``fence`` and ``bundle``)."""
        firmware, vehicle = plan.mission.firmware, plan.mission.vehicle
        query = getattr(getattr(plan, "bundle", None), "query", None)
        if query is not None:  # what it was planned for (the files follow the vehicle)
            firmware = query.firmware or firmware
            vehicle = query.vehicle or vehicle
        nav = {int(MavCmd.NAV_TAKEOFF), int(MavCmd.NAV_WAYPOINT), int(MavCmd.NAV_LOITER_UNLIM),
               int(MavCmd.NAV_LAND)}
        first = 1 if plan.mission.firmware is Firmware.ARDUPILOT else 0
        positions = tuple(GeoPoint(it.x / 1e7, it.y / 1e7, 0.0)
                          for it in plan.mission.items[first:]
                          if int(it.command) in nav and (it.x or it.y))
        return cls(plan_start(plan), firmware, vehicle, len(plan.mission.items),
                   len(plan.fence.items) if (with_fence and plan.fence is not None) else 0,
                   positions)


def plan_start(plan: Any) -> GeoPoint | None:
    """The plan's start: ``plan.json`` ``start``, else the mission's planned home (a ``.plan``
    file's ``plannedHomePosition``), else its first position item (ArduPilot's seq-0 home item
    excluded)."""
    query = getattr(getattr(plan, "bundle", None), "query", None)
    if query is not None and query.start is not None:
        return GeoPoint(float(query.start.lat_deg), float(query.start.lon_deg), 0.0)
    mission = plan.mission
    if mission.home is not None and (mission.home.lat_deg or mission.home.lon_deg):
        return mission.home
    position_cmds = {int(MavCmd.NAV_TAKEOFF), int(MavCmd.NAV_WAYPOINT)}
    first = 1 if mission.firmware is Firmware.ARDUPILOT else 0
    for it in mission.items[first:]:
        if int(it.command) in position_cmds and (it.x or it.y):
            return GeoPoint(it.x / 1e7, it.y / 1e7, 0.0)
    return None


def distance_m(a: GeoPoint, b: GeoPoint) -> float:
    """Horizontal distance between two geodetic points (local ENU about ``a``), metres."""
    x, y, _ = LocalFrame(a.lat_deg, a.lon_deg).geodetic_to_enu(b.lat_deg, b.lon_deg, 0.0)
    return float(math.hypot(float(x), float(y)))


#: Modes (per :class:`gcs_planner.link.vehicle.FlightMode`) the GCS itself commands.
def _commanded_mode(firmware: Firmware | None, vehicle: VehicleKind, custom_mode: int) -> str | None:
    from gcs_planner.link.vehicle import FlightMode, mode_matches

    fw = firmware or Firmware.ARDUPILOT
    for mode in FlightMode:
        if mode_matches(fw, vehicle, mode, custom_mode):
            return mode.value
    return None


def evaluate(snap: VehicleSnapshot, plan: PlanFacts, limits: PreflightLimits) -> PreflightReport:
    """The checks of the module table on one snapshot (pure)."""
    m = snap.messages
    checks: list[PreflightCheck] = []

    def add(name: str, ok: bool | None, message: str, *, warn: bool = False) -> None:
        status = CheckStatus.SKIPPED if ok is None else (
            (CheckStatus.WARNING if warn else CheckStatus.PASSED) if ok else CheckStatus.FAILED)
        checks.append(PreflightCheck(name, status, message))

    limit = limits.home_distance_limit_m
    gpi, home = m.get("GLOBAL_POSITION_INT"), m.get("HOME_POSITION")
    for name, msg, what in (("position", gpi, "the vehicle"), ("home", home, "its home")):
        if plan.start is None:
            add(name, None, "the plan has no start position to compare with")
        elif msg is None:
            add(name, False, f"{what}: no {'GLOBAL_POSITION_INT' if name == 'position' else 'HOME_POSITION'} "
                             "received")
        else:
            lat = (msg.lat if name == "position" else msg.latitude) / 1e7
            lon = (msg.lon if name == "position" else msg.longitude) / 1e7
            if lat == 0 and lon == 0:
                add(name, False, f"{what} has no position (0, 0)")
                continue
            d = distance_m(plan.start, GeoPoint(lat, lon, 0.0))
            add(name, d <= limit, f"{what} is {d:.0f} m from the plan's start "
                                  f"(limit {limit:.0f} m)")

    if limits.range_limit_m is not None:
        if home is None or not plan.positions:
            add("range", None, "no home or no mission positions to compare")
        else:
            hp = GeoPoint(home.latitude / 1e7, home.longitude / 1e7, 0.0)
            far = max(distance_m(hp, p) for p in plan.positions)
            add("range", far <= limits.range_limit_m,
                f"farthest waypoint {far:.0f} m from home (the profile allows "
                f"{limits.range_limit_m:.0f} m)")

    gps = m.get("GPS_RAW_INT")
    if gps is None:
        add("gps", None, "no GPS_RAW_INT reported")
    else:
        fix = int(gps.fix_type)
        add("gps", fix >= mavlink.GPS_FIX_TYPE_3D_FIX,
            f"fix type {fix} ({_fix_name(fix)}), {int(gps.satellites_visible)} satellites")

    problems: list[str] = []
    sys_status, seen = m.get("SYS_STATUS"), []
    if sys_status is not None:
        seen.append("SYS_STATUS")
        enabled = int(sys_status.onboard_control_sensors_enabled)
        present = int(sys_status.onboard_control_sensors_present)
        health = int(sys_status.onboard_control_sensors_health)
        for bit, label in _SENSOR_NAMES.items():
            if present & enabled & bit and not health & bit:
                problems.append(f"{label} unhealthy")
    ekf = m.get("EKF_STATUS_REPORT")
    if ekf is not None:
        seen.append("EKF_STATUS_REPORT")
        flags = int(ekf.flags)
        if flags & _EKF_REQUIRED != _EKF_REQUIRED or flags & mavlink.EKF_CONST_POS_MODE:
            problems.append(f"EKF flags {flags:#x}: no absolute position/velocity solution")
    est = m.get("ESTIMATOR_STATUS")
    if est is not None:
        seen.append("ESTIMATOR_STATUS")
        flags = int(est.flags)
        if flags & _ESTIMATOR_REQUIRED != _ESTIMATOR_REQUIRED:
            problems.append(f"estimator flags {flags:#x}: no absolute position/velocity "
                            "solution")
    if not seen:
        add("ekf", None, "no SYS_STATUS or EKF/estimator status reported")
    else:
        add("ekf", not problems, "; ".join(problems) if problems
            else f"healthy ({', '.join(seen)})")

    commanded = _commanded_mode(snap.firmware, snap.vehicle, snap.custom_mode)
    if not snap.armed:
        add("armed", True, f"disarmed, mode {snap.mode_name}")
    else:
        add("armed", commanded is not None,
            f"armed in {snap.mode_name}" + ("" if commanded is not None else
                                            ": not a mode this GCS commands (a pilot may be "
                                            "flying it)"))

    if sys_status is None or int(sys_status.battery_remaining) < 0:
        add("battery", None, "battery remaining not reported")
    else:
        pct = int(sys_status.battery_remaining)
        volts = int(sys_status.voltage_battery)
        v = f", {volts / 1000.0:.1f} V" if 0 < volts < 65535 else ""
        add("battery", pct >= limits.min_battery_pct,
            f"{pct} % remaining{v} (minimum {limits.min_battery_pct:.0f} %)")

    notes = []
    if snap.firmware is None:
        notes.append(f"the vehicle does not say its autopilot; the plan's {plan.firmware.value} "
                     "conventions are used")
    elif snap.firmware is not plan.firmware:
        notes.append(f"the vehicle runs {snap.firmware.value}, the plan was made for "
                     f"{plan.firmware.value}: its mission is read with {snap.firmware.value}'s "
                     "conventions")
    if snap.vehicle is not plan.vehicle:
        add("firmware", False, f"the vehicle is a {snap.vehicle.value}, the plan is for a "
                               f"{plan.vehicle.value} (its turn radius and speeds)")
    else:
        add("firmware", True, "; ".join(notes) if notes else
            f"{plan.firmware.value} {plan.vehicle.value}, as planned", warn=bool(notes))

    cap = []
    if plan.mission_items > limits.mission_capacity_items:
        cap.append(f"mission {plan.mission_items} items > capacity "
                   f"{limits.mission_capacity_items}")
    if plan.fence_items > limits.fence_capacity_items:
        cap.append(f"fence {plan.fence_items} items > capacity {limits.fence_capacity_items} "
                   "(re-plan with --fence route)")
    add("capacity", not cap, "; ".join(cap) if cap else
        f"mission {plan.mission_items}/{limits.mission_capacity_items}, fence "
        f"{plan.fence_items}/{limits.fence_capacity_items} items")
    return PreflightReport(tuple(checks))


def _fix_name(fix: int) -> str:
    return {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float",
            6: "RTK fixed"}.get(fix, "unknown")


_WANTED = ("HEARTBEAT", "GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_RAW_INT", "SYS_STATUS",
           "EKF_STATUS_REPORT", "ESTIMATOR_STATUS")
_REQUIRED = ("HEARTBEAT", "GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_RAW_INT", "SYS_STATUS")


def _estimator_ready(got: dict[str, Any]) -> bool:
    ekf, est = got.get("EKF_STATUS_REPORT"), got.get("ESTIMATOR_STATUS")
    if ekf is not None:
        return int(ekf.flags) & _EKF_REQUIRED == _EKF_REQUIRED
    if est is not None:
        return int(est.flags) & _ESTIMATOR_REQUIRED == _ESTIMATOR_REQUIRED
    return False


def collect_snapshot(session: Any, *, wait_s: float = 5.0, settle_s: float = 1.5
                     ) -> VehicleSnapshot:
    """Read the vehicle's telemetry until every wanted message arrived and the EKF/estimator
    reports a position solution (an estimator still converging is waited for), or ``wait_s``
    passed (transport clock); a vehicle without estimator status gets ``settle_s`` more."""
    from gcs_planner.link.vehicle import send_command

    transport, info = session.transport, session.info
    clock = transport.clock
    got: dict[str, Any] = {}

    def keep(msg: Any) -> None:  # replies that arrive before the COMMAND_ACK
        if msg.get_type() in _WANTED and is_from_target(msg, info.system_id, info.component_id):
            got[msg.get_type()] = msg

    for msg_id in (mavlink.MAVLINK_MSG_ID_HOME_POSITION, mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                   mavlink.MAVLINK_MSG_ID_GPS_RAW_INT):
        try:
            send_command(transport, info.system_id, info.component_id,
                         mavlink.MAV_CMD_REQUEST_MESSAGE, (float(msg_id), 0, 0, 0, 0, 0, 0),
                         timeout_s=min(session.timeout_s, 1.0), retries=0, observer=keep)
        except LinkError as exc:  # not every vehicle implements REQUEST_MESSAGE
            log.info("REQUEST_MESSAGE %d: %s", msg_id, exc)
    deadline_s = clock.monotonic() + wait_s
    complete_s: float | None = None
    while clock.monotonic() < deadline_s:
        if complete_s is not None and clock.monotonic() > complete_s + settle_s and \
                not ("EKF_STATUS_REPORT" in got or "ESTIMATOR_STATUS" in got):
            break  # this vehicle reports no estimator status
        msg = transport.recv(min(0.2, max(0.0, deadline_s - clock.monotonic())))
        if msg is None or msg.get_type() not in _WANTED:
            continue
        if not is_from_target(msg, info.system_id, info.component_id):
            continue
        got[msg.get_type()] = msg
        if complete_s is None and all(k in got for k in _REQUIRED):
            complete_s = clock.monotonic()
        if complete_s is not None and _estimator_ready(got):
            break  # an estimator still converging (no position yet) is waited for
    hb = got.get("HEARTBEAT")
    base_mode = int(hb.base_mode) if hb is not None else info.base_mode
    custom = int(hb.custom_mode) if hb is not None else info.custom_mode
    armed = bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    vehicle = session.info.vehicle
    name = _commanded_mode(info.firmware, vehicle, custom) or f"custom mode {custom}"
    return VehicleSnapshot(info.firmware, vehicle, armed, name, custom, got)


def run_preflight(session: Any, plan: Any, profile: Any = None, *,
                  home_distance_limit_m: float | None = None,
                  mission_capacity_items: int | None = None,
                  fence_capacity_items: int | None = None,
                  with_fence: bool = True, wait_s: float = 5.0) -> PreflightReport:
    """Check the vehicle of ``session`` against ``plan`` (a ``LoadedPlan``) with the limits of
    ``profile`` (a VehicleProfile or ``None``) and the explicit overrides.  Does not raise on a
    failed check: call :meth:`PreflightReport.enforce`."""
    limits = PreflightLimits.from_profile(
        profile, home_distance_limit_m=home_distance_limit_m,
        mission_capacity_items=mission_capacity_items, fence_capacity_items=fence_capacity_items)
    snap = collect_snapshot(session, wait_s=wait_s)
    report = evaluate(snap, PlanFacts.of(plan, with_fence=with_fence), limits)
    for c in report.checks:
        log.info("pre-flight %s", c.line())
    return report


def plan_profile(plan: Any) -> Any:
    """The :class:`gcs_planner.vehicle.VehicleProfile` a plan directory was made for (its
    bundle's ``profile``); ``None`` for a bare mission file."""
    return getattr(getattr(plan, "bundle", None), "profile", None)
