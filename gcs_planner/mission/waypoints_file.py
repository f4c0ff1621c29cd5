"""QGC WPL 110 ``.waypoints`` files (Mission Planner's and MAVProxy's mission text format).

Layout: the header line ``QGC WPL 110``, then one tab-separated row per item::

    seq  current  frame  command  p1  p2  p3  p4  lat  lon  alt  autocontinue

Row 0 is always the home position (frame 0, absolute altitude), as Mission Planner writes it and
as ArduPilot stores it at seq 0. A PX4 plan (no home item) is written with its ``home`` as row 0
and its items from row 1; reading with ``firmware=PX4`` drops row 0 into ``MissionPlan.home``.

Numbers: lat/lon (global frames) are degE7 written with 7 decimals, or 6 when the seventh is 0
(Mission Planner's ``%f`` style, so files it wrote rewrite byte for byte); non-global x/y are the
MISSION_ITEM_INT values × 1e-4 (MAVLink's local scaling); params and alt use the shortest text
that reads back to the same float (``0``, ``15``, ``488.000000``-style for alt). Round trips are
lossless.
"""

from __future__ import annotations

import logging
import math
from os import PathLike
from pathlib import Path

from gcs_planner.errors import ConfigError, PlanFileError
from gcs_planner.frames import GeoPoint
from gcs_planner.inputfiles import read_input_bytes
from gcs_planner.limits import check_range
from gcs_planner.mission.items import (
    GLOBAL_FRAMES,
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
)
from gcs_planner.units import deg_to_dege7

log = logging.getLogger(__name__)

HEADER = "QGC WPL 110"
#: Largest mission file read (a 65535-item mission is about 6 MB of text).
MAX_PLAN_FILE_BYTES = 32 * 1024 * 1024
LOCAL_XY_SCALE = 1e4  # MISSION_ITEM_INT x/y for non-global frames: value * 1e4


def format_param(value: float) -> str:
    """Shortest text for a float that reads back identically (``0``, ``1.5``, ``nan``)."""
    if math.isnan(value):
        return "nan"
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))


def format_alt(value: float) -> str:
    """``%.6f`` when exact (Mission Planner style), else the shortest exact text."""
    text = f"{value:.6f}"
    return text if float(text) == value else repr(float(value))


def format_coord(value: int, is_global: bool) -> str:
    """degE7 (global) or ×1e4 (local) integer as decimal text with exactly-recoverable digits."""
    if is_global:
        text = f"{value / 1e7:.7f}"
        return text[:-1] if text.endswith("0") else text
    return f"{value / LOCAL_XY_SCALE:.6f}"


def home_item(home: GeoPoint, mission_type: MissionType = MissionType.MISSION) -> MissionItem:
    """The canonical seq-0 home item (frame GLOBAL, NAV_WAYPOINT, AMSL altitude, current 1)."""
    return MissionItem(
        seq=0, frame=int(MavFrame.GLOBAL), command=int(MavCmd.NAV_WAYPOINT), current=1,
        autocontinue=1, x=deg_to_dege7(home.lat_deg), y=deg_to_dege7(home.lon_deg),
        z=float(home.alt_m), mission_type=mission_type,
    )


def _row(item: MissionItem, seq: int, current: int) -> str:
    g = item.frame in GLOBAL_FRAMES
    fields = [str(seq), str(current), str(item.frame), str(item.command),
              format_param(item.param1), format_param(item.param2),
              format_param(item.param3), format_param(item.param4),
              format_coord(item.x, g), format_coord(item.y, g), format_alt(item.z),
              str(item.autocontinue)]
    return "\t".join(fields)


def waypoints_text(mission: MissionPlan) -> str:
    """The ``.waypoints`` text of a mission plan (see the module docstring)."""
    if mission.mission_type != MissionType.MISSION:
        raise ConfigError(
            f"waypoints file: only MISSION plans can be written, got {mission.mission_type.name}"
        )
    lines = [HEADER]
    if mission.firmware is Firmware.ARDUPILOT:
        if not mission.items:
            raise ConfigError("waypoints file: an ArduPilot plan needs its seq-0 home item")
        lines += [_row(it, it.seq, it.current) for it in mission.items]
    else:
        if mission.home is None:
            raise ConfigError("waypoints file: a PX4 plan needs MissionPlan.home for row 0")
        lines.append(_row(home_item(mission.home), 0, 1))
        lines += [_row(it, it.seq + 1, 0) for it in mission.items]
    return "\n".join(lines) + "\n"


def write_waypoints(path: str | PathLike, mission: MissionPlan) -> Path:
    """Write ``mission`` as a QGC WPL 110 file; returns the path."""
    path = Path(path)
    path.write_text(waypoints_text(mission), encoding="ascii")
    log.info("wrote %s (%d items)", path, len(mission.items))
    return path


def _int(text: str, what: str, path, line_no: int) -> int:
    try:
        value = float(text)
    except ValueError:
        raise PlanFileError(f"line {line_no}: {what} is not a number: {text!r}", path=path) from None
    if not math.isfinite(value) or value != int(value):
        raise PlanFileError(f"line {line_no}: {what} must be an integer, got {text!r}", path=path)
    return int(value)


def _float(text: str, what: str, path, line_no: int) -> float:
    try:
        return float(text)
    except ValueError:
        raise PlanFileError(f"line {line_no}: {what} is not a number: {text!r}", path=path) from None


def parse_waypoints(
    text: str,
    *,
    path: str | None = None,
    firmware: Firmware = Firmware.ARDUPILOT,
    vehicle: VehicleKind = VehicleKind.PLANE,
) -> MissionPlan:
    """Parse QGC WPL 110 text; errors name the line (and the item seq)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip() if lines else ""
        raise PlanFileError(f"line 1: expected header {HEADER!r}, got {first[:40]!r}", path=path)
    items: list[MissionItem] = []
    names = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
             "lat/x", "lon/y", "alt", "autocontinue")
    for line_no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = line.split()
        if len(cols) != 12:
            raise PlanFileError(f"line {line_no}: expected 12 fields, got {len(cols)}", path=path,
                                item=len(items))
        seq = _int(cols[0], "seq", path, line_no)
        if seq != len(items):
            raise PlanFileError(f"line {line_no}: seq {seq}, expected {len(items)}", path=path,
                                item=len(items))
        current = _int(cols[1], names[1], path, line_no)
        frame = _int(cols[2], names[2], path, line_no)
        command = _int(cols[3], names[3], path, line_no)
        params = [_float(cols[4 + k], names[4 + k], path, line_no) for k in range(4)]
        xf = _float(cols[8], names[8], path, line_no)
        yf = _float(cols[9], names[9], path, line_no)
        z = _float(cols[10], names[10], path, line_no)
        autocontinue = _int(cols[11], names[11], path, line_no)
        scale = 1e7 if frame in GLOBAL_FRAMES else LOCAL_XY_SCALE
        if not (math.isfinite(xf) and math.isfinite(yf)
                and abs(xf * scale) < 2**31 and abs(yf * scale) < 2**31):
            raise PlanFileError(f"line {line_no}: lat/lon must be finite and in range",
                                path=path, item=seq)
        if frame in GLOBAL_FRAMES:  # a positioned item: its altitude must be sane
            z = check_range("mission_alt", z, f"line {line_no}: altitude", error=PlanFileError)
        try:
            items.append(MissionItem(
                seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
                param1=params[0], param2=params[1], param3=params[2], param4=params[3],
                x=int(round(xf * scale)), y=int(round(yf * scale)), z=z,
                mission_type=MissionType.MISSION,
            ))
        except ConfigError as exc:
            raise PlanFileError(f"line {line_no}: {exc}", path=path, item=seq) from None
    if not items:
        raise PlanFileError("no items after the header (a home row is expected)", path=path)
    home_row = items[0]
    if home_row.frame not in GLOBAL_FRAMES:
        raise PlanFileError(f"line 2: the home row must be in a global frame, got frame "
                            f"{home_row.frame}", path=path, item=0)
    home = GeoPoint(home_row.lat_deg, home_row.lon_deg, home_row.z)
    firmware = Firmware(firmware)
    if len(items) < 2:
        raise PlanFileError("only a home row: uploading it would wipe the vehicle's mission; "
                            "refusing a plan without items", path=path)
    if firmware is Firmware.PX4:
        rest = items[1:]
        items = [it.with_seq(i, current=1 if i == 0 else 0) for i, it in enumerate(rest)]
    return MissionPlan(tuple(items), MissionType.MISSION, firmware, VehicleKind(vehicle), home)


def read_waypoints(
    path: str | PathLike,
    *,
    firmware: Firmware = Firmware.ARDUPILOT,
    vehicle: VehicleKind = VehicleKind.PLANE,
) -> MissionPlan:
    """Read a QGC WPL 110 file.

    Parameters
    ----------
    path : path-like
    firmware : Firmware
        ARDUPILOT (default) keeps row 0 as the seq-0 home item; PX4 moves it to ``home``.
    vehicle : VehicleKind
        Recorded on the plan (the file does not say).

    Raises
    ------
    PlanFileError
        Unreadable file, bad header, wrong field count, non-numbers, out-of-sequence rows,
        invalid item values (names the line and item).
    """
    p = str(path)
    try:
        raw = read_input_bytes(path, max_bytes=MAX_PLAN_FILE_BYTES)
    except OSError as exc:
        raise PlanFileError(f"cannot read: {exc.strerror or exc}", path=p) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PlanFileError(f"not text (byte {exc.start})", path=p) from None
    return parse_waypoints(text, path=p, firmware=firmware, vehicle=vehicle)
