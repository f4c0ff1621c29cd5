"""QGroundControl ``.plan`` files: mission + geoFence + rally points, JSON.

Document shape (QGroundControl's plan schema; ``fileType`` "Plan", version 1)::

    {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
     "mission": {"version": 2, "firmwareType": 3|12, "vehicleType": 1|2, "cruiseSpeed": ...,
                 "hoverSpeed": ..., "globalPlanAltitudeMode": 1,
                 "plannedHomePosition": [lat, lon, alt_amsl],
                 "items": [{"type": "SimpleItem", "autoContinue": true, "command": 16,
                            "doJumpId": 1, "frame": 6, "params": [p1..p4, lat, lon, alt],
                            "AMSLAltAboveTerrain": null, "Altitude": alt, "AltitudeMode": 1}]},
     "geoFence": {"version": 2, "circles": [...],
                  "polygons": [{"inclusion": true, "polygon": [[lat, lon], ...], "version": 1}]},
     "rallyPoints": {"version": 2, "points": []}}

``firmwareType`` is MAV_AUTOPILOT (3 ArduPilot, 12 PX4), ``vehicleType`` MAV_TYPE (1 fixed wing,
2 quadrotor). NaN params are written as ``null``. QGroundControl keeps ArduPilot's home out of
``items`` (it is ``plannedHomePosition``): writing an ArduPilot plan moves its seq-0 home item
there, reading re-inserts it (frame GLOBAL, NAV_WAYPOINT, current 1). The altitude keys are
written for items with a position (global frames), as QGroundControl does. ``current`` is not in
the file: seq 0 is read back as the current item. ``cruiseSpeed`` is the mission's first
DO_CHANGE_SPEED (QGroundControl's 15 m/s default otherwise), ``hoverSpeed`` that value for copters
(5 m/s otherwise), so a plan rewrites identically from its items.
"""

from __future__ import annotations

import json
import logging
import math
from os import PathLike
from pathlib import Path
from typing import Any

from gcs_planner.errors import ConfigError, PlanFileError
from gcs_planner.frames import GeoPoint
from gcs_planner.inputfiles import read_input_bytes
from gcs_planner.limits import check_range
from gcs_planner.mission.fence import FenceCircle, FencePolygon, fence_plan, fence_shapes
from gcs_planner.mission.items import (
    FLOAT32_MAX,
    GLOBAL_FRAMES,
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
)
from gcs_planner.mission.waypoints_file import LOCAL_XY_SCALE, MAX_PLAN_FILE_BYTES, home_item
from gcs_planner.units import deg_to_dege7

log = logging.getLogger(__name__)

MAV_AUTOPILOT = {Firmware.ARDUPILOT: 3, Firmware.PX4: 12}
MAV_TYPE = {VehicleKind.PLANE: 1, VehicleKind.COPTER: 2}
#: MAV_TYPE values read as copters (quad, coaxial, heli, hexa, octo, tri, dodeca, deca) / planes
#: (fixed wing, VTOL variants).
_COPTER_TYPES = {2, 3, 4, 13, 14, 15, 29, 35}
_PLANE_TYPES = {1, 16, 19, 20, 21, 22, 23, 24, 25}
QGC_DEFAULT_CRUISE_M_S = 15.0
QGC_DEFAULT_HOVER_M_S = 5.0
_RELATIVE_FRAMES = {int(MavFrame.GLOBAL_RELATIVE_ALT), int(MavFrame.GLOBAL_RELATIVE_ALT_INT)}
_TERRAIN_FRAMES = {int(MavFrame.GLOBAL_TERRAIN_ALT), int(MavFrame.GLOBAL_TERRAIN_ALT_INT)}


def _num(value: float) -> float | int | None:
    if math.isnan(value):
        return None
    return int(value) if value == int(value) and abs(value) < 2**53 else float(value)


def _altitude_mode(frame: int) -> int:
    if frame in _RELATIVE_FRAMES:
        return 1
    if frame in _TERRAIN_FRAMES:
        return 4
    return 2


def _item_json(item: MissionItem, jump_id: int) -> dict[str, Any]:
    g = item.frame in GLOBAL_FRAMES
    scale = 1e7 if g else LOCAL_XY_SCALE
    out: dict[str, Any] = {}
    if g:
        out["AMSLAltAboveTerrain"] = None
        out["Altitude"] = _num(item.z)
        out["AltitudeMode"] = _altitude_mode(item.frame)
    out.update({
        "autoContinue": bool(item.autocontinue),
        "command": int(item.command),
        "doJumpId": jump_id,
        "frame": int(item.frame),
        "params": [_num(item.param1), _num(item.param2), _num(item.param3), _num(item.param4),
                   _num(item.x / scale), _num(item.y / scale), _num(item.z)],
        "type": "SimpleItem",
    })
    return out


def _is_home_item(item: MissionItem) -> bool:
    return item.frame in GLOBAL_FRAMES and item.command == int(MavCmd.NAV_WAYPOINT)


def plan_document(
    mission: MissionPlan,
    fence: MissionPlan | None = None,
    home: GeoPoint | None = None,
    *,
    cruise_speed_m_s: float | None = None,
    hover_speed_m_s: float | None = None,
) -> dict[str, Any]:
    """The ``.plan`` JSON document (a dict) of a mission and optional fence."""
    if mission.mission_type != MissionType.MISSION:
        raise ConfigError(f"mission: expected a MISSION plan, got {mission.mission_type.name}")
    items = list(mission.items)
    planned_home: GeoPoint | None = None
    if mission.firmware is Firmware.ARDUPILOT:
        if not items or not _is_home_item(items[0]):
            raise ConfigError("mission: an ArduPilot plan must start with its seq-0 home item "
                              "(NAV_WAYPOINT in a global frame)")
        h = items.pop(0)
        planned_home = GeoPoint(h.lat_deg, h.lon_deg, h.z)
    else:
        planned_home = home or mission.home
    if planned_home is None:
        first = next((it for it in items if it.frame in GLOBAL_FRAMES), None)
        if first is None:
            raise ConfigError("mission: no home position (pass home=) and no positioned item")
        planned_home = GeoPoint(first.lat_deg, first.lon_deg, 0.0)
        log.warning("plan: no home given; plannedHomePosition taken from item %d", first.seq)
    speeds = [it.param2 for it in mission.items
              if it.command == int(MavCmd.DO_CHANGE_SPEED) and it.param2 > 0]
    cruise = cruise_speed_m_s if cruise_speed_m_s is not None else (
        speeds[0] if speeds else QGC_DEFAULT_CRUISE_M_S)
    hover = hover_speed_m_s if hover_speed_m_s is not None else (
        speeds[0] if speeds and mission.vehicle is VehicleKind.COPTER else QGC_DEFAULT_HOVER_M_S)
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    if fence is not None and fence.items:
        if fence.mission_type != MissionType.FENCE:
            raise ConfigError(f"fence: expected a FENCE plan, got {fence.mission_type.name}")
        polys, circs = fence_shapes(fence)
        polygons = [{"inclusion": p.inclusion,
                     "polygon": [[lat / 1e7, lon / 1e7] for lat, lon in p.vertices_dege7],
                     "version": 1} for p in polys]
        circles = [{"circle": {"center": [c.center_dege7[0] / 1e7, c.center_dege7[1] / 1e7],
                               "radius": _num(c.radius_m)},
                    "inclusion": c.inclusion, "version": 1} for c in circs]
    return {
        "fileType": "Plan",
        "geoFence": {"circles": circles, "polygons": polygons, "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": _num(float(cruise)),
            "firmwareType": MAV_AUTOPILOT[mission.firmware],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _num(float(hover)),
            "items": [_item_json(it, k + 1) for k, it in enumerate(items)],
            "plannedHomePosition": [planned_home.lat_deg, planned_home.lon_deg,
                                    _num(planned_home.alt_m)],
            "vehicleType": MAV_TYPE[mission.vehicle],
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def write_qgc_plan(
    path: str | PathLike,
    mission: MissionPlan,
    fence: MissionPlan | None = None,
    home: GeoPoint | None = None,
    **kwargs: Any,
) -> Path:
    """Write a QGroundControl ``.plan`` file; keyword arguments as :func:`plan_document`."""
    path = Path(path)
    doc = plan_document(mission, fence, home, **kwargs)
    path.write_text(json.dumps(doc, indent=4, allow_nan=False) + "\n", encoding="utf-8")
    log.info("wrote %s (%d mission items, %d fence polygons)", path,
             len(doc["mission"]["items"]), len(doc["geoFence"]["polygons"]))
    return path


def _get(obj: Any, key: str, kind: type | tuple[type, ...], where: str, path, item=None):
    if not isinstance(obj, dict) or key not in obj:
        raise PlanFileError(f"{where}: missing key {key!r}", path=path, item=item)
    value = obj[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) != (bool in kinds) or not isinstance(value, kinds):
        names = "/".join(k.__name__ for k in kinds)
        raise PlanFileError(f"{where}.{key}: expected {names}, got {type(value).__name__}",
                            path=path, item=item)
    return value


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _param(v: Any, where: str, path, item: int | None) -> float:
    """A JSON number as a float (``null`` → NaN); a number beyond float range is refused."""
    if v is None:
        return float("nan")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise PlanFileError(f"{where}: expected a number or null, got {_short(v)}",
                            path=path, item=item)
    try:
        return float(v)
    except OverflowError:
        raise PlanFileError(f"{where}: number {_short(v)} is out of range", path=path,
                            item=item) from None


def _altitude(v: Any, where: str, path, item: int | None) -> float:
    """A required, finite altitude within the sane range (``null``/NaN are refused)."""
    z = _param(v, where, path, item)
    if math.isnan(z):
        raise PlanFileError(f"{where}: altitude is null/NaN; an altitude is required",
                            path=path, item=item)
    try:
        return check_range("mission_alt", z, f"{where}: altitude", error=PlanFileError)
    except PlanFileError as exc:
        raise PlanFileError(str(exc), path=path, item=item) from None


def _latlon_dege7(pair: Any, where: str, path, item=None) -> tuple[int, int]:
    if (not isinstance(pair, list) or len(pair) < 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair[:2])):
        raise PlanFileError(f"{where}: expected [lat, lon], got {_short(pair)}", path=path,
                            item=item)
    lat, lon = _param(pair[0], where, path, item), _param(pair[1], where, path, item)
    if not (math.isfinite(lat) and -90 <= lat <= 90 and math.isfinite(lon) and -180 <= lon <= 180):
        raise PlanFileError(f"{where}: lat/lon out of range: {_short(pair)}", path=path,
                            item=item)
    return deg_to_dege7(lat), deg_to_dege7(lon)


def parse_plan_document(
    doc: Any, *, path: str | None = None, firmware: Firmware | None = None,
    vehicle: VehicleKind | None = None,
) -> tuple[MissionPlan, MissionPlan]:
    """(mission, fence) from a ``.plan`` document; ``firmware``/``vehicle`` override the file's."""
    if not isinstance(doc, dict):
        raise PlanFileError("top level: expected a JSON object", path=path)
    if doc.get("fileType") != "Plan":
        raise PlanFileError(f"fileType: expected 'Plan', got {doc.get('fileType')!r}", path=path)
    mission = _get(doc, "mission", dict, "plan", path)
    version = _get(mission, "version", int, "mission", path)
    if version != 2:
        raise PlanFileError(f"mission.version: expected 2, got {version}", path=path)
    fw_code = _get(mission, "firmwareType", int, "mission", path)
    if firmware is None:
        by_code = {v: k for k, v in MAV_AUTOPILOT.items()}
        if fw_code not in by_code:
            raise PlanFileError(f"mission.firmwareType: {fw_code} is neither ArduPilot (3) nor "
                                "PX4 (12); pass firmware= to choose", path=path)
        firmware = by_code[fw_code]
    if vehicle is None:
        vt = _get(mission, "vehicleType", int, "mission", path)
        if vt in _COPTER_TYPES:
            vehicle = VehicleKind.COPTER
        elif vt in _PLANE_TYPES:
            vehicle = VehicleKind.PLANE
        else:
            raise PlanFileError(f"mission.vehicleType: unsupported MAV_TYPE {vt}; pass vehicle=",
                                path=path)
    firmware, vehicle = Firmware(firmware), VehicleKind(vehicle)
    hp = _get(mission, "plannedHomePosition", list, "mission", path)
    lat7, lon7 = _latlon_dege7(hp, "mission.plannedHomePosition", path)
    alt = _altitude(hp[2] if len(hp) > 2 else 0.0, "mission.plannedHomePosition", path, None)
    home = GeoPoint(lat7 / 1e7, lon7 / 1e7, alt)
    raw_items = _get(mission, "items", list, "mission", path)
    if not raw_items:
        raise PlanFileError("mission.items is empty: uploading it would wipe the vehicle's "
                            "mission; refusing a plan without items", path=path)
    items: list[MissionItem] = []
    offset = 1 if firmware is Firmware.ARDUPILOT else 0
    if offset:
        items.append(home_item(home))
    for k, raw in enumerate(raw_items):
        items.append(_parse_item(raw, k, len(items), path))
    items = [it.with_seq(i, current=1 if i == 0 else 0) for i, it in enumerate(items)]
    plan = MissionPlan(tuple(items), MissionType.MISSION, firmware, vehicle, home)
    fence = _parse_fence(doc.get("geoFence"), path, firmware, vehicle)
    return plan, fence


def _parse_item(raw: Any, k: int, seq: int, path) -> MissionItem:
    where = f"mission.items[{k}]"
    if not isinstance(raw, dict):
        raise PlanFileError(f"{where}: expected an object", path=path, item=k)
    typ = raw.get("type")
    if typ != "SimpleItem":
        raise PlanFileError(f"{where}: type {typ!r} is not supported (only SimpleItem)",
                            path=path, item=k)
    command = _get(raw, "command", int, where, path, k)
    frame = _get(raw, "frame", int, where, path, k)
    auto = _get(raw, "autoContinue", bool, where, path, k)
    params = _get(raw, "params", list, where, path, k)
    if len(params) != 7:
        raise PlanFileError(f"{where}.params: expected 7 values, got {len(params)}",
                            path=path, item=k)
    p = [_param(v, f"{where}.params[{i}]", path, k) for i, v in enumerate(params)]
    g = frame in GLOBAL_FRAMES
    scale = 1e7 if g else LOCAL_XY_SCALE
    if g and (math.isnan(p[4]) or math.isnan(p[5])):
        raise PlanFileError(f"{where}.params: null latitude/longitude in a global frame",
                            path=path, item=k)
    for i in (4, 5):
        if not math.isnan(p[i]) and not (math.isfinite(p[i]) and abs(p[i] * scale) < 2**31):
            raise PlanFileError(f"{where}.params[{i}]: {p[i]!r} is out of range", path=path,
                                item=k)
    x = 0 if math.isnan(p[4]) else int(round(p[4] * scale))
    y = 0 if math.isnan(p[5]) else int(round(p[5] * scale))
    if g:  # a positioned item: its altitude is required and must be sane
        z = _altitude(params[6], f"{where}.params[6]", path, k)
    else:
        z = 0.0 if math.isnan(p[6]) else p[6]
    try:
        return MissionItem(seq=seq, frame=frame, command=command, autocontinue=int(auto),
                           param1=p[0], param2=p[1], param3=p[2], param4=p[3], x=x, y=y, z=z)
    except ConfigError as exc:
        raise PlanFileError(f"{where}: {exc}", path=path, item=k) from None


def _parse_fence(raw: Any, path, firmware, vehicle) -> MissionPlan:
    if raw is None:
        return fence_plan([], firmware=firmware, vehicle=vehicle)
    if not isinstance(raw, dict):
        raise PlanFileError("geoFence: expected an object", path=path)
    for key in ("polygons", "circles"):
        if raw.get(key) is not None and not isinstance(raw.get(key), list):
            raise PlanFileError(f"geoFence.{key}: expected a list, got "
                                f"{type(raw.get(key)).__name__}", path=path)
    polygons: list[FencePolygon] = []
    for k, entry in enumerate(raw.get("polygons", []) or []):
        where = f"geoFence.polygons[{k}]"
        inclusion = _get(entry, "inclusion", bool, where, path)
        verts = _get(entry, "polygon", list, where, path)
        if len(verts) < 3:
            raise PlanFileError(f"{where}.polygon: expected >= 3 vertices, got {len(verts)}",
                                path=path)
        polygons.append(FencePolygon(inclusion, tuple(
            _latlon_dege7(v, f"{where}.polygon[{i}]", path) for i, v in enumerate(verts))))
    circles: list[FenceCircle] = []
    for k, entry in enumerate(raw.get("circles", []) or []):
        where = f"geoFence.circles[{k}]"
        inclusion = _get(entry, "inclusion", bool, where, path)
        circ = _get(entry, "circle", dict, where, path)
        center = _latlon_dege7(_get(circ, "center", list, where + ".circle", path),
                               where + ".circle.center", path)
        radius = _param(_get(circ, "radius", (int, float), where + ".circle", path),
                        where + ".circle.radius", path, None)
        if not (math.isfinite(radius) and 0 < radius <= FLOAT32_MAX):
            raise PlanFileError(f"{where}.circle.radius: expected > 0, got {_short(radius)}",
                                path=path)
        circles.append(FenceCircle(inclusion, center, radius))
    try:
        return fence_plan(polygons, circles, firmware=firmware, vehicle=vehicle)
    except ConfigError as exc:
        raise PlanFileError(f"geoFence: {exc}", path=path) from None


def read_qgc_plan(
    path: str | PathLike, *, firmware: Firmware | None = None, vehicle: VehicleKind | None = None,
) -> tuple[MissionPlan, MissionPlan]:
    """Read a ``.plan`` file → (mission, fence).

    Parameters
    ----------
    path : path-like
    firmware, vehicle : optional
        Override the file's ``firmwareType``/``vehicleType`` (e.g. to upload a PX4 plan to
        ArduPilot: the home item is then inserted from ``plannedHomePosition``).

    Raises
    ------
    PlanFileError
        Unreadable or invalid JSON (line and column), wrong schema (names the key), unsupported
        items (names the item index).
    """
    p = str(path)
    try:
        text = read_input_bytes(path, max_bytes=MAX_PLAN_FILE_BYTES).decode("utf-8-sig")
    except OSError as exc:
        raise PlanFileError(f"cannot read: {exc.strerror or exc}", path=p) from None
    except UnicodeDecodeError as exc:
        raise PlanFileError(f"not UTF-8 text (byte {exc.start})", path=p) from None
    return parse_plan_text(text, path=p, firmware=firmware, vehicle=vehicle)


def parse_plan_text(
    text: str, *, path: str | None = None, firmware: Firmware | None = None,
    vehicle: VehicleKind | None = None,
) -> tuple[MissionPlan, MissionPlan]:
    """(mission, fence) from the text of a ``.plan`` file (see :func:`read_qgc_plan`)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}",
                            path=path) from None
    except (ValueError, RecursionError) as exc:  # over-long integers, absurd nesting
        raise PlanFileError(f"invalid JSON: {str(exc)[:80]}", path=path) from None
    return parse_plan_document(doc, path=path, firmware=firmware, vehicle=vehicle)
