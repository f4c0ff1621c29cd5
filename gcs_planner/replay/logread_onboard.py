"""Onboard logs into a :class:`~gcs_planner.replay.logread.LogReport`: ArduPilot DataFlash
``.bin`` (pymavlink ``DFReader``) and PX4 ``.ulg`` (pyulog). Best effort, never raising on a
damaged file: reading stops with a warning that gives the byte offset reached.

* DataFlash: the first complete run of CMD records (``CNum`` 0..``CTot``-1) is the stored
  mission (an :attr:`~gcs_planner.replay.transfers.TransferDirection.ONBOARD` transfer; item 0
  is home); later CMD records are items started; MODE gives mode changes (names from the
  vehicle type the log's banner implies); EV 10/11 arming; POS (else GPS) the track.
* ULog: ``vehicle_status`` (nav_state -> mode names, arming_state), ``mission_result``
  (``seq_reached``), ``vehicle_global_position`` (else ``vehicle_gps_position``) the track,
  ``home_position``. PX4 ULogs hold no mission items, only their count.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.frames import GeoPoint
from gcs_planner.mission.items import GLOBAL_FRAMES, MissionItem
from gcs_planner.replay.conformance import FlownTrack
from gcs_planner.replay.logread import (
    ArmingChange,
    ItemEvent,
    LogFormat,
    LogReport,
    LogWarning,
    ModeChange,
    SystemSeen,
)
from gcs_planner.replay.transfers import (
    MissionTransfer,
    TransferDirection,
    TransferEnd,
    is_home_item,
)
from gcs_planner.units import deg_to_dege7

_NAN = math.nan
EV_ARMED = 10
EV_DISARMED = 11

#: PX4 vehicle_status.nav_state -> name (PX4 v1.11 .. v1.15 numbering).
PX4_NAV_STATES = {
    0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL",
    6: "POSITION_SLOW", 10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD",
    15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF",
}
PX4_ARMING_ARMED = 2


def _report(path: Path, data: bytes, fmt: LogFormat, **kw: Any) -> LogReport:
    defaults: dict[str, Any] = dict(
        path=str(path), format=fmt, size_bytes=len(data), bytes_read=len(data),
        start_unix_s=None, duration_s=0.0, packets=0, packets_v1=0, packets_v2=0,
        message_counts=(), systems=(), transfers=(), mode_changes=(), arming=(),
        items_reached=(), items_started=(), tracks=())
    defaults.update(kw)
    return LogReport(**defaults)


def _cmd_item(m: Any) -> MissionItem | None:
    try:
        frame = int(m.Frame) if hasattr(m, "Frame") else 0
        lat, lng = float(m.Lat), float(m.Lng)
        if frame in GLOBAL_FRAMES or int(m.CNum) == 0:
            x, y = deg_to_dege7(lat), deg_to_dege7(lng)
        else:
            x, y = int(round(lat)), int(round(lng))
        return MissionItem(seq=int(m.CNum), frame=frame, command=int(m.CId),
                           param1=float(m.Prm1), param2=float(m.Prm2), param3=float(m.Prm3),
                           param4=float(m.Prm4), x=x, y=y, z=float(m.Alt))
    except (ValueError, OverflowError, TypeError, AttributeError):
        return None


_SKIPPED_RE = re.compile(r"Skipped (\d+) bad bytes in log at offset (\d+)")
_AT_OFFSET_RE = re.compile(r"(?:offset|at)[ :]+(\d+)", re.IGNORECASE)


def _quietly(reader: Callable[[Path, bytes], LogReport], path: Path, data: bytes,
             what: str) -> LogReport:
    """Run a third-party reader with its prints captured; they become offset warnings."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        report = reader(path, data)
    extra: list[LogWarning] = []
    header_errors = 0
    for line in (out.getvalue() + err.getvalue()).splitlines():
        line = line.strip()
        if not line:
            continue
        m = _SKIPPED_RE.search(line)
        if m:
            extra.append(LogWarning(f"{what}: skipped {m.group(1)} unreadable bytes at byte "
                                    f"{m.group(2)}", int(m.group(2))))
        elif line.startswith("bad header"):
            header_errors += 1
        elif len(extra) < 20:
            at = _AT_OFFSET_RE.search(line)
            extra.append(LogWarning(f"{what}: {line}", int(at.group(1)) if at else None))
    if header_errors:
        extra.append(LogWarning(f"{what}: {header_errors} bad record headers while resyncing"))
    if not extra:
        return report
    return dataclasses.replace(report, warnings=tuple(report.warnings) + tuple(extra[:50]))


def read_dataflash(path: Path, data: bytes) -> LogReport:
    """ArduPilot DataFlash ``.bin`` -> LogReport (see module docstring)."""
    return _quietly(_read_dataflash, path, data, "DataFlash")


def read_ulog(path: Path, data: bytes) -> LogReport:
    """PX4 ``.ulg`` -> LogReport (see module docstring)."""
    return _quietly(_read_ulog, path, data, "ULog")


def _read_dataflash(path: Path, data: bytes) -> LogReport:
    from pymavlink import DFReader, mavutil

    warnings: list[LogWarning] = []
    counts: dict[str, int] = {}
    listing: dict[int, MissionItem] = {}
    listing_total: int | None = None
    listing_done = False
    listing_t = [_NAN, _NAN]
    started: list[ItemEvent] = []
    modes: list[ModeChange] = []
    arming: list[ArmingChange] = []
    banners: list[str] = []
    pos_rows: list[tuple[float, ...]] = []
    gps_rows: list[tuple[float, ...]] = []
    t0: float | None = None
    t_last = 0.0
    offset = 0
    class _Reader(DFReader.DFReader_binary):
        """The Python indexer: its complaints go to ``sys.stderr`` (captured), not C stdio."""

        def init_arrays_fast(self, progress_callback=None):  # noqa: ANN001 - pymavlink's API
            self.init_arrays(progress_callback=progress_callback)

    try:
        reader = _Reader(str(path), zero_time_base=False)
    except Exception as exc:  # noqa: BLE001 - third-party parser on untrusted input
        return _report(path, data, LogFormat.DATAFLASH, bytes_read=0,
                       warnings=(LogWarning(f"cannot read as DataFlash: {exc}", 0),))
    while True:
        try:
            m = reader.recv_msg()
        except Exception as exc:  # noqa: BLE001
            warnings.append(LogWarning(f"DataFlash read stopped: {exc}", reader.offset))
            break
        if m is None:
            break
        offset = int(getattr(reader, "offset", offset))
        name = m.get_type()
        counts[name] = counts.get(name, 0) + 1
        try:
            ts = float(m._timestamp)
            if t0 is None and math.isfinite(ts) and ts > 0:
                t0 = ts
            t_s = ts - (t0 or 0.0)
            t_last = max(t_last, t_s)
            if name == "CMD":
                item = _cmd_item(m)
                if not listing_done and item is not None:
                    if listing_total is None:
                        listing_total = int(m.CTot)
                        listing_t[0] = t_s
                    if int(m.CNum) not in listing and int(m.CTot) == listing_total:
                        listing[item.seq] = item
                        listing_t[1] = t_s
                    if len(listing) >= listing_total:
                        listing_done = True
                elif item is not None:
                    started.append(ItemEvent(t_s, 0, item.seq))
            elif name == "MODE":
                num = int(getattr(m, "ModeNum", m.Mode))
                table = mavutil.mode_mapping_bynumber(reader.mav_type) or {}
                modes.append(ModeChange(t_s, 0, 0, str(table.get(num, f"MODE({num})")), num, 0))
            elif name == "EV" and int(m.Id) in (EV_ARMED, EV_DISARMED):
                arming.append(ArmingChange(t_s, 0, int(m.Id) == EV_ARMED))
            elif name == "MSG":
                text = str(m.Message)
                if text.startswith(("Ardu", "APM:")) and len(banners) < 5:
                    banners.append(text)
            elif name == "POS":
                if not (m.Lat == 0 and m.Lng == 0):
                    pos_rows.append((t_s, float(m.Lat), float(m.Lng), float(m.Alt),
                                     float(getattr(m, "RelHomeAlt", _NAN)), _NAN, _NAN, _NAN))
            elif name == "GPS":
                if int(getattr(m, "Status", 0)) >= 3 and not (m.Lat == 0 and m.Lng == 0):
                    gps_rows.append((t_s, float(m.Lat), float(m.Lng), float(m.Alt), _NAN,
                                     _NAN, _NAN, _NAN))
        except (AttributeError, ValueError, TypeError, OverflowError) as exc:
            if len(warnings) < 20:
                warnings.append(LogWarning(f"{name}: cannot interpret ({exc})", offset))
    if offset < len(data) - 1024 and not warnings:
        warnings.append(LogWarning(f"DataFlash reading ended at byte {offset} of {len(data)}",
                                   offset))
    transfers: tuple[MissionTransfer, ...] = ()
    if listing:
        items = tuple(listing[s] for s in sorted(listing))
        transfers = (MissionTransfer(
            direction=TransferDirection.ONBOARD, mission_type=0, vehicle_system=0,
            vehicle_component=0, gcs_system=0, gcs_component=0,
            start_s=listing_t[0], end_s=max(listing_t), count=listing_total, items=items,
            item_messages=(("CMD", len(items)),), ended_by=TransferEnd.COMPLETE_NO_ACK
            if listing_done else TransferEnd.END_OF_LOG,
            home_at_seq0=bool(items) and is_home_item(items[0]),
            notes=("stored mission as logged onboard (CMD records)",)),)
    rows, source = (pos_rows, "POS") if pos_rows else (gps_rows, "GPS")
    tracks = (FlownTrack.from_rows(0, 0, rows, source),) if rows else ()
    systems = (SystemSeen(0, 0, 3, "ARDUPILOTMEGA", int(reader.mav_type), None,
                          (int(reader.mav_type),), (), 0, 0, 0,
                          banners[0] if banners else None),)
    return _report(
        path, data, LogFormat.DATAFLASH, bytes_read=offset, start_unix_s=t0, duration_s=t_last,
        packets=sum(counts.values()),
        message_counts=tuple(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
        systems=systems, transfers=transfers, mode_changes=tuple(modes), arming=tuple(arming),
        items_started=tuple(started), tracks=tracks, banners=tuple(banners),
        warnings=tuple(warnings))


def _topic(ulog: Any, name: str) -> dict[str, np.ndarray] | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    return None


def _read_ulog(path: Path, data: bytes) -> LogReport:
    from pyulog import ULog

    topics = ["vehicle_status", "mission_result", "vehicle_global_position", "mission",
              "home_position", "vehicle_gps_position"]
    warnings: list[LogWarning] = []
    try:
        ulog = ULog(io.BytesIO(data), topics)
    except Exception as exc:  # noqa: BLE001 - third-party parser on untrusted input
        return _report(path, data, LogFormat.ULOG, bytes_read=0,
                       warnings=(LogWarning(f"cannot read as ULog: {exc}", 0),))
    if getattr(ulog, "file_corruption", False):
        warnings.append(LogWarning("ULog reports file corruption; data after it may be missing"))
    t0_us = float(ulog.start_timestamp)
    info = ulog.msg_info_dict
    fw = " ".join(str(info[k]) for k in ("sys_name", "ver_sw_branch", "ver_hw") if k in info)
    modes: list[ModeChange] = []
    arming: list[ArmingChange] = []
    reached: list[ItemEvent] = []
    started: list[ItemEvent] = []
    vt = None
    st = _topic(ulog, "vehicle_status")
    if st is not None:
        last_mode = last_arm = None
        for i in range(len(st["timestamp"])):
            t_s = (float(st["timestamp"][i]) - t0_us) / 1e6
            nav = int(st["nav_state"][i])
            if nav != last_mode:
                modes.append(ModeChange(t_s, 0, 0, PX4_NAV_STATES.get(nav, f"NAV_STATE({nav})"),
                                        nav, 0))
                last_mode = nav
            armed = int(st["arming_state"][i]) == PX4_ARMING_ARMED
            if armed != last_arm and (last_arm is not None or armed):
                arming.append(ArmingChange(t_s, 0, armed))
            last_arm = armed
    mr = _topic(ulog, "mission_result")
    if mr is not None:
        last_r = last_c = None
        for i in range(len(mr["timestamp"])):
            t_s = (float(mr["timestamp"][i]) - t0_us) / 1e6
            r, c = int(mr["seq_reached"][i]), int(mr["seq_current"][i])
            if r >= 0 and r != last_r:
                reached.append(ItemEvent(t_s, 0, r))
            if c != last_c:
                started.append(ItemEvent(t_s, 0, c))
            last_r, last_c = r, c
    tracks: tuple[FlownTrack, ...] = ()
    gp = _topic(ulog, "vehicle_global_position")
    gps = _topic(ulog, "vehicle_gps_position")
    if gp is not None and len(gp["timestamp"]):
        t = (gp["timestamp"].astype(float) - t0_us) / 1e6
        nan = np.full(t.shape, np.nan)
        tracks = (FlownTrack(0, 0, t, gp["lat"], gp["lon"], gp["alt"], nan, nan, nan, nan,
                             source="vehicle_global_position"),)
    elif gps is not None and len(gps["timestamp"]):
        t = (gps["timestamp"].astype(float) - t0_us) / 1e6
        if "latitude_deg" in gps:
            lat, lon, alt = gps["latitude_deg"], gps["longitude_deg"], gps["altitude_msl_m"]
        else:
            lat, lon, alt = gps["lat"] / 1e7, gps["lon"] / 1e7, gps["alt"] / 1e3
        keep = (np.asarray(lat) != 0) | (np.asarray(lon) != 0)
        nan = np.full(int(np.count_nonzero(keep)), np.nan)
        tracks = (FlownTrack(0, 0, t[keep], np.asarray(lat)[keep], np.asarray(lon)[keep],
                             np.asarray(alt)[keep], nan, nan, nan, nan,
                             source="vehicle_gps_position"),)
    homes: tuple[tuple[int, GeoPoint], ...] = ()
    hp = _topic(ulog, "home_position")
    if hp is not None and len(hp["timestamp"]):
        try:
            homes = ((0, GeoPoint(float(hp["lat"][-1]), float(hp["lon"][-1]),
                                  float(hp["alt"][-1]))),)
        except ValueError:
            pass
    notes = []
    ms = _topic(ulog, "mission")
    if ms is not None and len(ms["timestamp"]):
        notes.append(f"PX4 mission topic: {int(ms['count'][-1])} items (items are not logged)")
    counts = tuple(sorted(((d.name, len(d.data["timestamp"])) for d in ulog.data_list),
                          key=lambda kv: (-kv[1], kv[0])))
    systems = (SystemSeen(0, 0, 12, "PX4", vt, None, () if vt is None else (vt,), (), 0, 0, 0,
                          fw or None),)
    return _report(
        path, data, LogFormat.ULOG, start_unix_s=None,
        duration_s=(float(ulog.last_timestamp) - t0_us) / 1e6, packets=sum(c for _, c in counts),
        message_counts=counts, systems=systems, mode_changes=tuple(modes), arming=tuple(arming),
        items_reached=tuple(reached), items_started=tuple(started), tracks=tracks, homes=homes,
        banners=((fw,) if fw else ()) + tuple(notes), warnings=tuple(warnings))
