"""Read recorded logs into a :class:`LogReport`: ``.tlog`` (MAVLink 1 and 2, mixed), ArduPilot
DataFlash ``.bin`` and PX4 ``.ulg``.

A telemetry log (``.tlog``) is a sequence of records, each an 8-byte big-endian timestamp
(microseconds since the Unix epoch) followed by one MAVLink packet. We frame the records
ourselves rather than through ``mavutil`` so that

* the dialect is chosen here in code (``ardupilotmega``, a superset of ``common``; pymavlink's
  MAVLink 2 module decodes MAVLink 1 packets too), never by an environment variable;
* every packet's MAVLink version is known from its magic byte (0xFE v1, 0xFD v2);
* damage is reported by byte offset: a record whose magic, length, timestamp or CRC is wrong
  starts an unreadable stretch, we scan forward to the next record that decodes with a valid
  CRC, and one warning names the stretch (``bytes 1200..1450``). A truncated last record is
  reported with its offset. Nothing in a damaged log raises.

DataFlash logs are read with pymavlink's ``DFReader`` (CMD records give the stored mission,
MODE the modes, EV arming, POS the track); ULogs with pyulog (``vehicle_status``,
``mission_result``, ``vehicle_global_position``). Both are best effort: a failure stops the
reading with a warning.

The analysis of mission transfers is pure and lives in :mod:`gcs_planner.replay.transfers`.
"""

from __future__ import annotations

import logging
import re
import statistics
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_planner.errors import InputError
from gcs_planner.frames import GeoPoint
from gcs_planner.mission.items import GLOBAL_FRAMES, MavFrame, MissionItem, MissionType
from gcs_planner.replay.conformance import FlownTrack
from gcs_planner.replay.log_report import (
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_INVALID,
    AUTOPILOT_PX4,
    MAV_TYPE_GCS,
    ArmingChange,
    ItemEvent,
    LogFormat,
    LogReport,
    LogWarning,
    ModeChange,
    SystemSeen,
)
from gcs_planner.replay.transfers import (
    MissionMessage,
    MissionMsgKind,
    reconstruct_transfers,
)
from gcs_planner.units import cm_s_to_m_s, deg_to_dege7, dege7_to_deg, mm_to_m

log = logging.getLogger(__name__)

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_MAGIC_RE = re.compile(b"[\xfd\xfe]")
#: Plausible tlog timestamps: 2000-01-01 .. 2100-01-01, microseconds.
_TS_MIN_US = 946_684_800_000_000
_TS_MAX_US = 4_102_444_800_000_000
#: A record timestamp further than this from the log's median is replaced by its neighbour's.
_TS_OUTLIER_US = 2 * 86_400 * 1_000_000

MODE_FLAG_CUSTOM = 1
MODE_FLAG_ARMED = 128

_WANTED = {
    "HEARTBEAT", "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_CURRENT",
    "MISSION_ITEM_REACHED", "MISSION_SET_CURRENT", "GLOBAL_POSITION_INT", "HOME_POSITION",
    "STATUSTEXT", "AUTOPILOT_VERSION",
}
_KINDS = {k.value: k for k in MissionMsgKind}
_BANNER_RE = re.compile(r"^(Ardu\w+|APM:\w+|PX4\w*|Rover|AntennaTracker|Blimp)\s+V?\d+\.\d+")
_MAX_WARNINGS = 50


# --------------------------------------------------------------------------------- tlog framing
@dataclass
class _Rec:
    offset: int
    ts_us: int
    version: int
    src: tuple[int, int]
    name: str
    msg: Any | None  # decoded message for wanted types, else None


def _packet_length(data: bytes, at: int) -> int | None:
    """Length of the MAVLink packet whose magic is at ``at`` (``None`` if not a magic)."""
    magic = data[at]
    if magic == MAGIC_V1:
        return 6 + data[at + 1] + 2
    if magic == MAGIC_V2:
        return 10 + data[at + 1] + 2 + (13 if data[at + 2] & 0x01 else 0)
    return None


@dataclass
class _FrameStats:
    unreadable_bytes: int = 0


def _frame_tlog(data: bytes, warnings: list[LogWarning],
                stats: _FrameStats | None = None) -> Iterator[_Rec]:
    """Yield every readable record of a tlog image; damage goes to ``warnings``."""
    stats = stats if stats is not None else _FrameStats()
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    n = len(data)
    pos = 0
    bad_start: int | None = None

    stretches = 0

    def close_bad(end: int) -> None:
        nonlocal bad_start, stretches
        if bad_start is not None:
            stats.unreadable_bytes += end - bad_start
            stretches += 1
            if stretches <= _MAX_WARNINGS:
                warnings.append(LogWarning(
                    f"skipped {end - bad_start} unreadable bytes (bytes {bad_start}..{end}); "
                    f"resynchronised at byte {end}", bad_start))
            bad_start = None

    while pos < n:
        ok = False
        truncated = False
        if pos + 11 <= n:
            length = _packet_length(data, pos + 8)
            if length is not None:
                end = pos + 8 + length
                ts = struct.unpack_from(">Q", data, pos)[0]
                plausible = _TS_MIN_US <= ts <= _TS_MAX_US
                if end > n:
                    truncated = plausible
                elif plausible:
                    pkt = bytearray(data[pos + 8:end])
                    try:
                        msg = mav.decode(pkt)
                    except Exception:  # noqa: BLE001 - any decode failure is damage to skip
                        msg = None
                    if msg is not None:
                        name = msg.get_type()
                        if name in ("UNKNOWN", "BAD_DATA") or name.startswith("UNKNOWN_"):
                            # no CRC check possible: accept only if the next record lines up
                            nxt = end
                            ok = nxt == n or (
                                nxt + 11 <= n and _packet_length(data, nxt + 8) is not None
                                and _TS_MIN_US <= struct.unpack_from(">Q", data, nxt)[0]
                                <= _TS_MAX_US)
                            if ok:
                                name = f"UNKNOWN_{getattr(msg, '_msgId', getattr(msg, 'id', '?'))}"
                        else:
                            ok = True
                        if ok:
                            version = 1 if data[pos + 8] == MAGIC_V1 else 2
                            close_bad(pos)
                            yield _Rec(pos, ts, version,
                                       (msg.get_srcSystem(), msg.get_srcComponent()), name,
                                       msg if name in _WANTED else None)
                            pos = end
                            continue
        elif bad_start is None and (n - pos < 9 or data[pos + 8] in (MAGIC_V1, MAGIC_V2)):
            truncated = True  # in step with the records when the data ran out
        if truncated and bad_start is None:
            warnings.append(LogWarning(
                f"log truncated: the record at byte {pos} needs more bytes than the "
                f"{n - pos} left; read up to byte {pos}", pos))
            return
        if bad_start is None:
            bad_start = pos
        m = _MAGIC_RE.search(data, pos + 9)
        if m is None:
            break
        pos = m.start() - 8
    if stretches > _MAX_WARNINGS:
        warnings.append(LogWarning(f"{stretches - _MAX_WARNINGS} more unreadable stretches "
                                   "not listed"))
    if bad_start is not None:
        stats.unreadable_bytes += n - bad_start
        what = " (zero padding)" if not data[bad_start:].strip(b"\x00") else ""
        warnings.append(LogWarning(
            f"{n - bad_start} unreadable bytes at the end of the log (bytes {bad_start}..{n})"
            f"{what}", bad_start))


@dataclass(frozen=True)
class TlogRecord:
    """One readable tlog record: byte offset, timestamp (µs since the epoch), MAVLink version,
    and the decoded pymavlink message (``None`` for types this module does not interpret)."""

    offset_byte: int
    timestamp_us: int
    mavlink_version: int
    message: Any | None
    name: str


def iter_tlog_records(data: bytes, warnings: list[LogWarning] | None = None
                      ) -> Iterator[TlogRecord]:
    """Every readable record of a tlog image, in order; damage is appended to ``warnings``."""
    sink: list[LogWarning] = [] if warnings is None else warnings
    for r in _frame_tlog(data, sink):
        yield TlogRecord(r.offset, r.ts_us, r.version, r.msg, r.name)


# ----------------------------------------------------------------------------- conversions
def _enum_name(enum: str, value: int | None, prefix: str) -> str | None:
    if value is None:
        return None
    entry = mavlink.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("ENUM_END"):
        return f"{prefix}{int(value)}"
    return entry.name.removeprefix(prefix)


def custom_mode_name(autopilot: int, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
    """The flight mode name for a HEARTBEAT's autopilot, type and modes.

    ArduPilot custom modes are decoded with the table for the vehicle type (Copter, Plane,
    Rover, Sub, Tracker); PX4 custom modes by main/sub mode. Others give ``"MODE(<n>)"``.
    """
    from pymavlink import mavutil  # mode tables only; the dialect is not taken from mavutil

    if autopilot == AUTOPILOT_PX4:
        return str(mavutil.interpret_px4_mode(base_mode, custom_mode))
    if autopilot == AUTOPILOT_ARDUPILOT and base_mode & MODE_FLAG_CUSTOM:
        table = mavutil.mode_mapping_bynumber(vehicle_type) or {}
        return str(table.get(custom_mode, f"MODE({custom_mode})"))
    if base_mode & MODE_FLAG_CUSTOM:
        return f"MODE({custom_mode})"
    return f"BASE_MODE(0x{base_mode:02x})"


def _item_from_message(msg: Any, legacy: bool) -> MissionItem | None:
    """MISSION_ITEM / MISSION_ITEM_INT -> MissionItem (``None`` if its fields are invalid).

    Legacy float x/y become degE7 in global frames, x 1e4 in local frames and plain integers in
    MAV_FRAME_MISSION (the MISSION_ITEM_INT conventions). ``current``/``autocontinue`` values
    other than 0/1 are read as booleans.
    """
    try:
        frame = int(msg.frame)
        x, y = msg.x, msg.y
        if legacy:
            if frame in GLOBAL_FRAMES:
                xi, yi = deg_to_dege7(float(x)), deg_to_dege7(float(y))
            elif frame == MavFrame.MISSION:
                xi, yi = int(round(float(x))), int(round(float(y)))
            else:
                xi, yi = int(round(float(x) * 1e4)), int(round(float(y) * 1e4))
        else:
            xi, yi = int(x), int(y)
        return MissionItem(
            seq=int(msg.seq), frame=frame, command=int(msg.command),
            current=1 if msg.current else 0, autocontinue=1 if msg.autocontinue else 0,
            param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
            param4=float(msg.param4), x=xi, y=yi, z=float(msg.z),
            mission_type=MissionType(int(getattr(msg, "mission_type", 0) or 0)),
        )
    except (ValueError, OverflowError, TypeError):  # ConfigError is a ValueError
        return None


def _mission_message(t_s: float, rec: _Rec, warnings: list[LogWarning]) -> MissionMessage | None:
    msg = rec.msg
    kind = _KINDS.get(rec.name)
    if kind is None:
        return None
    common = dict(t_s=t_s, kind=kind, src_system=rec.src[0], src_component=rec.src[1],
                  target_system=int(getattr(msg, "target_system", 0)),
                  target_component=int(getattr(msg, "target_component", 0)),
                  mission_type=int(getattr(msg, "mission_type", 0) or 0),
                  offset_byte=rec.offset)
    if kind is MissionMsgKind.COUNT:
        return MissionMessage(count=int(msg.count), **common)
    if kind in (MissionMsgKind.REQUEST, MissionMsgKind.REQUEST_INT):
        return MissionMessage(seq=int(msg.seq), **common)
    if kind in (MissionMsgKind.ITEM, MissionMsgKind.ITEM_INT):
        item = _item_from_message(msg, legacy=kind is MissionMsgKind.ITEM)
        if item is None and len(warnings) < _MAX_WARNINGS:
            warnings.append(LogWarning(f"{rec.name} seq {msg.seq}: invalid field values",
                                       rec.offset))
        return MissionMessage(seq=int(msg.seq), item=item, **common)
    if kind is MissionMsgKind.ACK:
        return MissionMessage(result=int(msg.type), **common)
    return MissionMessage(**common)


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return str(value).split("\x00", 1)[0].strip()


def _version_string(sw: int) -> str:
    return f"{(sw >> 24) & 0xFF}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF}"


# ------------------------------------------------------------------------------ tlog analysis
def _fix_timestamps(recs: list[_Rec], warnings: list[LogWarning]) -> None:
    """Replace outlying timestamps (bit flips in the tlog header) by the previous good one."""
    if not recs:
        return
    med = statistics.median_low([r.ts_us for r in recs[:: max(1, len(recs) // 2000)]])
    prev = None
    fixed = 0
    for r in recs:
        if abs(r.ts_us - med) > _TS_OUTLIER_US:
            if fixed < 5:
                warnings.append(LogWarning("implausible record timestamp; using the previous "
                                           "record's time", r.offset))
            fixed += 1
            r.ts_us = prev if prev is not None else med
        prev = r.ts_us
    if fixed > 5:
        warnings.append(LogWarning(f"{fixed} implausible record timestamps in all"))


def analyse_tlog_bytes(data: bytes, *, path: str = "<bytes>") -> LogReport:
    """A :class:`LogReport` from the bytes of a ``.tlog`` (never raises on damaged data)."""
    warnings: list[LogWarning] = []
    stats = _FrameStats()
    recs = list(_frame_tlog(data, warnings, stats))
    _fix_timestamps(recs, warnings)
    t0 = min((r.ts_us for r in recs), default=0)
    counts: dict[str, int] = {}
    per_sys: dict[tuple[int, int], dict[str, Any]] = {}
    mission_msgs: list[MissionMessage] = []
    modes: list[ModeChange] = []
    arming: list[ArmingChange] = []
    reached: list[ItemEvent] = []
    started: list[ItemEvent] = []
    homes: dict[int, GeoPoint] = {}
    banners: list[str] = []
    track_rows: dict[tuple[int, int], list[tuple[float, ...]]] = {}
    last_mode: dict[tuple[int, int], str] = {}
    last_armed: dict[int, bool] = {}
    last_current: dict[int, int] = {}
    v1 = v2 = 0
    for r in recs:
        counts[r.name] = counts.get(r.name, 0) + 1
        s = per_sys.setdefault(r.src, {"v1": 0, "v2": 0, "hb": 0, "types": [], "ap": None,
                                       "type": None, "fw": None})
        if r.version == 1:
            s["v1"] += 1
            v1 += 1
        else:
            s["v2"] += 1
            v2 += 1
        msg = r.msg
        if msg is None:
            continue
        t_s = (r.ts_us - t0) / 1e6
        name = r.name
        try:
            if name == "HEARTBEAT":
                s["hb"] += 1
                s["ap"], s["type"] = int(msg.autopilot), int(msg.type)
                if s["type"] not in s["types"]:
                    s["types"].append(s["type"])
                if s["ap"] == AUTOPILOT_INVALID or s["type"] == MAV_TYPE_GCS:
                    continue
                mode = custom_mode_name(s["ap"], s["type"], int(msg.base_mode),
                                        int(msg.custom_mode))
                if last_mode.get(r.src) != mode:
                    last_mode[r.src] = mode
                    modes.append(ModeChange(t_s, r.src[0], r.src[1], mode, int(msg.custom_mode),
                                            int(msg.base_mode)))
                armed = bool(msg.base_mode & MODE_FLAG_ARMED)
                if last_armed.get(r.src[0]) != armed:
                    if r.src[0] in last_armed or armed:
                        arming.append(ArmingChange(t_s, r.src[0], armed))
                    last_armed[r.src[0]] = armed
            elif name in _KINDS:
                mm = _mission_message(t_s, r, warnings)
                if mm is not None:
                    mission_msgs.append(mm)
            elif name == "MISSION_ITEM_REACHED":
                reached.append(ItemEvent(t_s, r.src[0], int(msg.seq)))
            elif name == "MISSION_CURRENT":
                if last_current.get(r.src[0]) != int(msg.seq):
                    last_current[r.src[0]] = int(msg.seq)
                    started.append(ItemEvent(t_s, r.src[0], int(msg.seq)))
            elif name == "GLOBAL_POSITION_INT":
                if msg.lat == 0 and msg.lon == 0:
                    continue
                lat, lon = dege7_to_deg(msg.lat), dege7_to_deg(msg.lon)
                if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                    continue
                track_rows.setdefault(r.src, []).append((
                    t_s, lat, lon, mm_to_m(msg.alt), mm_to_m(msg.relative_alt),
                    cm_s_to_m_s(msg.vy), cm_s_to_m_s(msg.vx), -cm_s_to_m_s(msg.vz)))
            elif name == "HOME_POSITION":
                try:
                    homes[r.src[0]] = GeoPoint(dege7_to_deg(msg.latitude),
                                               dege7_to_deg(msg.longitude), mm_to_m(msg.altitude))
                except ValueError:
                    pass
            elif name == "STATUSTEXT":
                text = _text(msg.text)
                if _BANNER_RE.match(text) and text not in banners:
                    banners.append(text)
                    if s["fw"] is None:
                        s["fw"] = text
            elif name == "AUTOPILOT_VERSION":
                if s["fw"] is None:
                    s["fw"] = _version_string(int(msg.flight_sw_version))
        except (AttributeError, ValueError, TypeError, OverflowError) as exc:
            if len(warnings) < _MAX_WARNINGS:
                warnings.append(LogWarning(f"{name}: cannot interpret ({exc})", r.offset))

    systems = tuple(
        SystemSeen(
            system=k[0], component=k[1], autopilot=v["ap"],
            autopilot_name=_enum_name("MAV_AUTOPILOT", v["ap"], "MAV_AUTOPILOT_"),
            vehicle_type=v["type"], vehicle_type_name=_enum_name("MAV_TYPE", v["type"], "MAV_TYPE_"),
            vehicle_types=tuple(v["types"]),
            mavlink_versions=tuple(x for x, c in ((1, v["v1"]), (2, v["v2"])) if c),
            packets_v1=v["v1"], packets_v2=v["v2"], heartbeats=v["hb"], firmware=v["fw"])
        for k, v in sorted(per_sys.items()))
    gcs = {s.system for s in systems if s.is_gcs}
    vehicles = {s.system for s in systems if s.is_vehicle}
    ardupilot = {s.system for s in systems if s.autopilot == AUTOPILOT_ARDUPILOT}
    transfers = reconstruct_transfers(mission_msgs, gcs_systems=gcs, vehicle_systems=vehicles,
                                      ardupilot_systems=ardupilot)
    tracks = tuple(FlownTrack.from_rows(k[0], k[1], rows, "GLOBAL_POSITION_INT")
                   for k, rows in sorted(track_rows.items()) if k[0] not in gcs)
    last_end = 0
    if recs:
        last_end = recs[-1].offset + 8 + (_packet_length(data, recs[-1].offset + 8) or 0)
    return LogReport(
        path=path, format=LogFormat.TLOG, size_bytes=len(data),
        bytes_read=last_end,
        start_unix_s=t0 / 1e6 if recs else None,
        duration_s=(max(r.ts_us for r in recs) - t0) / 1e6 if recs else 0.0,
        packets=len(recs), packets_v1=v1, packets_v2=v2,
        message_counts=tuple(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
        systems=systems, transfers=transfers, mode_changes=tuple(modes), arming=tuple(arming),
        items_reached=tuple(reached), items_started=tuple(started), tracks=tracks,
        homes=tuple(sorted(homes.items())), banners=tuple(banners), warnings=tuple(warnings),
        unreadable_bytes=stats.unreadable_bytes,
    )


# ------------------------------------------------------------------------------ entry point
def detect_format(head: bytes, path: str = "") -> LogFormat:
    """From the first bytes (ULog magic, DataFlash 0xA3 0x95 header) or, failing that, suffix."""
    if head.startswith(b"ULog"):
        return LogFormat.ULOG
    if head[:2] == b"\xa3\x95":
        return LogFormat.DATAFLASH
    suffix = Path(path).suffix.lower()
    if suffix == ".ulg":
        return LogFormat.ULOG
    if suffix in (".bin", ".log") and head[:2] != b"\x00\x00":
        return LogFormat.DATAFLASH
    return LogFormat.TLOG


def read_log(path: str | Path) -> LogReport:
    """Read a ``.tlog``, DataFlash ``.bin`` or ``.ulg`` into a :class:`LogReport`.

    Raises
    ------
    InputError
        Only when the file cannot be opened; damage inside it gives warnings instead.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read the log: {exc.strerror or exc}") from None
    fmt = detect_format(data[:16], str(p))
    if fmt is LogFormat.TLOG:
        report = analyse_tlog_bytes(data, path=str(p))
    else:
        from gcs_planner.replay import logread_onboard

        report = (logread_onboard.read_dataflash(p, data) if fmt is LogFormat.DATAFLASH
                  else logread_onboard.read_ulog(p, data))
    if report.warnings:
        log.info("%s: %d warnings, first: %s", p.name, len(report.warnings), report.warnings[0])
    return report


__all__ = [
    "TlogRecord", "iter_tlog_records", "LogWarning", "SystemSeen", "ModeChange", "ArmingChange", "ItemEvent",
    "LogReport", "read_log", "analyse_tlog_bytes", "custom_mode_name", "detect_format",
    "LogFormat",
]
